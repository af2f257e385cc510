"""The log CSV (auvjax.logchannels, logfile, logwriter, logreader) and its reader
(identification.logs): metadata, multirate channels, bench mode, errors that name file, line
and column."""

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import postprocess
from auvjax.logchannels import log_columns
from auvjax.logwriter import write_log
from identification.logs import LogError, read_log

# --------------------------------------------------------------------------------------------
# Log reader


def _write(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """# vehicle: AUViking
# mode: free
t,V1,V2,V3,z,psi,Omega1
0,0,0,0,0.0,0.0,0
0.01,1,0,0,,0.001,
0.02,2,0,0,0.002,,3.5
"""


def test_reads_metadata_blanks_and_channels(tmp_path, auviking):
    log = read_log(_write(tmp_path, GOOD), auviking)
    assert log.mode == "free" and log.metadata["vehicle"] == "AUViking"
    assert log.thrusters == (0, 1, 2)
    np.testing.assert_array_equal(log.t, [0.0, 0.01, 0.02])
    assert set(log.channels) == {"z", "psi", "Omega1"}
    assert np.isnan(log.channels["z"][1]) and log.channels["z"][2] == 0.002
    t, y = log.samples("Omega1")
    np.testing.assert_array_equal(t, [0.0, 0.02])
    np.testing.assert_array_equal(y, [0.0, 3.5])
    np.testing.assert_array_equal(log.lines, [4, 5, 6])


def test_multirate_voltage_is_linear_between_its_own_samples(tmp_path, auviking):
    text = "# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n1,,4,0,0\n2,10,8,0,0\n"
    log = read_log(_write(tmp_path, text), auviking)
    prof = log.voltage_profile(3)
    v = np.asarray(prof.at(jnp.asarray([0.5, 1.0, 1.5])))
    np.testing.assert_allclose(v[:, 0], [2.5, 5.0, 7.5])  # V1 from (0, 0) to (2, 10)
    np.testing.assert_allclose(v[:, 1], [2.0, 4.0, 6.0])


@pytest.mark.slow
def test_simulate_log_reads_back(tmp_path, auviking, seed_runs):
    """A log written the way ``auvjax simulate --out`` writes it is a valid free-mode log."""
    _, traj, out = seed_runs["turn"]
    path = tmp_path / "turn.csv"
    write_log(path, out, {"vehicle": "AUViking", "mode": "free", "generator": "auvjax simulate"},
              log_columns(3))
    log = read_log(path, auviking)
    for c in ("x", "psi", "u", "r", "Omega1", "Ua3", "thrust1", "current2"):
        np.testing.assert_allclose(log.channels[c], out[c], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(log.t, out["t"], rtol=0, atol=1e-12)


def test_bench_mode_thrusters_inflow_and_ignored_columns(tmp_path, auviking):
    text = ("# mode: bench\nt,V2,U2,Omega2,thrust2,x,comment\n0,0,0,0,0,5,a\n"
            "0.01,1,0.2,1,0.1,5,b\n")
    log = read_log(_write(tmp_path, text), auviking)
    assert log.mode == "bench" and log.thrusters == (1,)
    assert set(log.channels) == {"Omega2", "thrust2"}
    assert "x" in log.other and log.other["comment"] == ["a", "b"]
    inp = log.bench_inputs()
    np.testing.assert_allclose(np.asarray(inp.inflow[:, 0]), [0.0, 0.2])
    # No U column: zero inflow.
    text2 = "# mode: bench\nt,V1,thrust1\n0,0,0\n0.01,1,0.1\n"
    inp2 = read_log(_write(tmp_path, text2, "b2.csv"), auviking).bench_inputs()
    np.testing.assert_array_equal(np.asarray(inp2.inflow), 0.0)


BAD = {
    "t not strictly increasing": (
        "# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n0.02,0,0,0,0\n0.01,0,0,0,0\n", 5, "t"),
    "missing V column": ("# mode: free\nt,V1,V3,z\n0,0,0,0\n0.1,0,0,0\n", 2, "V2"),
    "unparsable cell": ("# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n0.1,0,0,0,abc\n", 4, "z"),
    "ragged row": ("# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n0.1,0,0,0\n", 4, None),
    "unknown mode": ("# mode: towing\nt,V1,V2,V3,z\n0,0,0,0,0\n", 1, None),
    "no measured channel": ("# mode: free\nt,V1,V2,V3,rpm1\n0,0,0,0,0\n0.1,0,0,0,1\n", 2, None),
    "measured channel never sampled": (
        "# mode: free\nt,V1,V2,V3,z\n0,0,0,0,\n0.1,0,0,0,\n", 2, None
    ),
    "non-finite cell": ("t,V1,V2,V3,z\n0,0,0,0,inf\n", 2, "z"),
    "missing time": ("t,V1,V2,V3,z\n0,0,0,0,1\n,0,0,0,1\n", 3, "t"),
    "thruster out of range": ("t,V1,V2,V3,V4,z\n0,0,0,0,0,1\n", 1, "V4"),
    "bench channel off the bench": ("# mode: bench\nt,V1,thrust2\n0,0,0\n", 2, "thrust2"),
    "bench without thrusters": ("# mode: bench\nt,thrust1\n0,0\n", 2, None),
    "duplicate column": ("t,V1,V2,V3,z,z\n0,0,0,0,1,1\n", 1, "z"),
    "voltage and command for one thruster": ("t,V1,C1,V2,V3,z\n0,0,1500,0,0,1\n", 1, "C1"),
    "commands in a bench log": ("# mode: bench\nt,C1,thrust1\n0,1500,0\n", 2, "C1"),
    "supply not a voltage": ("# supply: lots\nt,C1,C2,C3,p\n0,1500,1500,1500,0\n", 1, None),
    "command never sampled": ("t,C1,V2,V3,p\n0,,0,0,0\n", 1, "C1"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_logs_name_file_line_and_column(tmp_path, auviking, kind):
    text, line, column = BAD[kind]
    path = _write(tmp_path, text, "bad.csv")
    with pytest.raises(LogError) as info:
        read_log(path, auviking)
    msg = str(info.value)
    assert msg.startswith(f"{path}:{line}:"), msg
    assert info.value.line == line
    if column is not None:
        assert f"column {column!r}" in msg and info.value.column == column
    assert "\n" not in msg


def test_commands_are_held_until_the_next_sample(tmp_path, auviking):
    """C<k> pulse widths hold (zero-order) from their sample to the next one, next to a
    voltage that stays linear; the instrument channels are measured channels."""
    text = ("# supply: 15.2\n# t0: 1460984219.279509\nt,C1,C2,V3,p,ax,depth\n"
            "0,1500,1600,0,0.1,0,1.0\n0.5,,,2,0.1,0.1,\n1.0,1700,,4,0.2,,1.1\n"
            "2.0,,1400,4,0.2,0,1.2\n")
    log = read_log(_write(tmp_path, text), auviking)
    assert log.supply == 15.2 and log.metadata["t0"] == "1460984219.279509"
    assert set(log.commands) == {0, 1} and set(log.volts) == {2}
    assert set(log.channels) == {"p", "ax", "depth"}
    prof, held = log.input_profile(3)
    assert held == (True, True, False)
    t = np.array([0.0, 0.25, 0.5, 0.999, 1.0, 1.5, 1.999, 2.0, 3.0])
    u = np.asarray(prof.at(t))
    np.testing.assert_array_equal(u[:, 0], [1500, 1500, 1500, 1500, 1700, 1700, 1700, 1700,
                                            1700])
    np.testing.assert_array_equal(u[:, 1], [1600] * 7 + [1400, 1400])
    np.testing.assert_allclose(u[:, 2], [0, 1, 2, 3.996, 4, 4, 4, 4, 4], atol=1e-12)
    with pytest.raises(LogError, match="C1.*pulse-width"):
        log.voltage_profile(3)


def test_unreadable_log_is_a_user_error(tmp_path, auviking):
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "nope.csv", auviking)


def test_one_log_format_module_and_its_old_names():
    """The log format lives in auvjax.logchannels, logfile, logreader and logwriter (each
    name in one of them only); identification.logs and identification give the same objects
    under the names they always had; auvjax.io has no log writer."""
    import identification
    from auvjax import io, logchannels, logfile, logreader
    from identification import logs

    assert logs.read_log is logreader.read_log is identification.read_log
    assert logs.Log is logfile.Log and logs.LogError is logfile.LogError
    assert logs.BODY_CHANNELS is logchannels.BODY_CHANNELS
    assert not hasattr(io, "write_log") and not hasattr(io, "format_log")  # logwriter's alone
    assert not hasattr(logfile, "read_log") and not hasattr(logfile, "write_log")  # no shims
    assert not hasattr(logfile, "BODY_CHANNELS") and not hasattr(logreader, "write_log")
    assert logchannels.LOG_COLUMNS == log_columns(3)
    assert logchannels.bench_log_columns((0, 2)) == [
        "t", "V1", "V3", "U1", "U3", "Omega1", "Omega3", "Ua1", "Ua3", "thrust1", "thrust3",
        "current1", "current3"]
    # every channel a log may hold is one the channel function computes
    assert set(logchannels.measured_channels("free", range(3))) <= set(postprocess.channel_names(3))


def test_until_and_without_cut_a_log_by_time_and_by_channel(tmp_path, auviking):
    """Log.until keeps the rows up to a time (a held command stays in force: it holds past
    its last sample); Log.without leaves measured channels out, refusing an unknown one."""
    text = ("t,C1,V2,V3,p,depth\n0,1500,0,0,0.1,1.0\n0.5,1600,1,0,0.2,\n1.0,,2,0,0.3,1.1\n"
            "1.5,1700,3,0,0.4,1.2\n")
    log = read_log(_write(tmp_path, text), auviking)
    head = log.until(1.0)
    np.testing.assert_array_equal(head.t, [0.0, 0.5, 1.0])
    assert head.commands[0][-1] != head.commands[0][-1]  # NaN: no new command at 1.0 s
    prof, _ = head.input_profile(3)
    assert float(prof.at(np.array([1.0]))[0, 0]) == 1600.0
    np.testing.assert_array_equal(head.samples("depth")[1], [1.0, 1.1])
    less = log.without(["depth"])
    assert set(less.channels) == {"p"} and any("depth: left out" in n for n in less.notes)
    with pytest.raises(LogError, match="'ax'"):
        log.without(["ax"])
    with pytest.raises(LogError, match="no measured channel"):
        log.without(["p", "depth"])
    with pytest.raises(LogError, match="no rows"):
        log.until(-1.0)


def test_third_differences_estimate_noise_whatever_the_spacing():
    """The scaled third divided differences: on even spacing they are the classic
    [-1, 3, -3, 1] / sqrt(20) ones; on an IMU's jittering 8/9 ms clock their median still
    gives the noise's std; a quadruple across a dropout (intervals 1.5x apart) is left out."""
    from auvjax.logfile import third_differences

    rng = np.random.default_rng(2)
    t = np.arange(4000) * 0.01
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    d = third_differences(t, y)
    classic = (y[3:] - 3 * y[2:-1] + 3 * y[1:-2] - y[:-3]) / np.sqrt(20.0)
    np.testing.assert_allclose(np.abs(d), np.abs(classic), rtol=1e-9, atol=1e-12)
    tj = np.cumsum(rng.choice([0.008, 0.009], 8000))
    yj = np.sin(tj) + 0.01 * rng.standard_normal(tj.size)
    assert abs(1.4826 * np.median(np.abs(third_differences(tj, yj))) - 0.01) < 0.0005
    gap = np.concatenate([t[:100], t[120:200]])
    assert third_differences(gap, np.sin(gap)).size == gap.size - 3 - 3

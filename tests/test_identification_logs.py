"""Identification, the parts without a fit: log reader, parameter space, bench physics and
synthetic logs (the optimisers' tests are tests/test_optimize.py)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import postprocess
from auvjax import state as st
from auvjax import thruster as thr
from auvjax.logfile import log_columns, write_log
from auvjax.stand import BenchInputs, bench_outputs, simulate_bench
from auvjax.vehicle import VehicleError, get_value
from identification import synthetic
from identification.logs import LogError, read_log
from identification.parameters import ParameterSpace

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


def test_unreadable_log_is_a_user_error(tmp_path, auviking):
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "nope.csv", auviking)


# --------------------------------------------------------------------------------------------
# Parameter space


def test_paths_globs_and_ties(auviking):
    sp = ParameterSpace(auviking, "drag.cd,thrusters.*.gamma", tie="thrusters.*.gamma")
    assert sp.names == ["drag.cd[0]", "drag.cd[1]", "drag.cd[2]", "thrusters.*.gamma"]
    assert sp.params[3].paths == ("thrusters.port.gamma", "thrusters.starboard.gamma",
                                  "thrusters.vertical.gamma")
    theta = jnp.asarray([0.1, 0.0, -0.2, 0.3])
    v = sp.apply(auviking, theta)
    for name in ("port", "starboard", "vertical"):
        assert float(get_value(v, f"thrusters.{name}.gamma")) == pytest.approx(math.exp(0.3))
    assert float(get_value(v, "drag.cd[0]")) == pytest.approx(1.07 * math.exp(0.1))
    # Everything not freed keeps the file's value.
    assert float(get_value(v, "drag.cd[1]")) == pytest.approx(1.07)
    assert float(get_value(v, "thrusters.port.dbeta")) == 1.0


@pytest.mark.parametrize("tf, bounds", [("log", None), ("softplus", None), ("bounded", (0.2, 3.0)),
                                        ("upper", (None, 5.0)), ("linear", None)])
def test_transforms_invert_and_keep_bounds_without_clipping(auviking, tf, bounds):
    sp = ParameterSpace(auviking, "drag.cd[0]", transforms={"drag.cd[0]": tf},
                        bounds={"drag.cd[0]": bounds} if bounds else None)
    prm = sp.params[0]
    assert prm.transform == tf
    assert float(prm.value(prm.theta0())) == pytest.approx(1.07)
    for th in (-30.0, -3.0, -0.5, 0.0, 0.7, 4.0, 30.0):
        p = float(prm.value(jnp.asarray(th)))
        if abs(th) <= 4:
            assert prm.theta_of(p) == pytest.approx(th, abs=1e-9)
        if bounds:
            lo, hi = bounds
            assert (lo is None or p >= lo) and (hi is None or p <= hi)
        if tf in ("log", "softplus"):
            assert p >= 0.0
        # The map never goes flat the way a clip would (only asymptotically at a bound).
        if abs(th) <= 4:
            assert float(jax.grad(prm.value)(jnp.asarray(th))) > 0.0


def test_default_transforms_by_sign(auviking):
    sp = ParameterSpace(
        auviking, "drag.cd[0],drag.cp_pos[0][2],body.inertia[0][1],thrusters.port.position[1]"
    )
    assert [p.transform for p in sp.params] == ["log", "linear", "linear", "linear"]


@pytest.mark.parametrize("kw, match", [
    (dict(free="drag.nope"), "unknown field"),
    (dict(free="drag.cd", tie="thrusters.*.gamma"), "not a free parameter"),
    (dict(free="drag.cd[0]", bounds={"drag.cd[0]": (2.0, 3.0)}), "not strictly inside"),
    (dict(free="drag.cd[0]", bounds={"drag.cd[0]": (3.0, 2.0)}), "not below"),
    (dict(free="drag.cd[0]", transforms={"drag.cd[0]": "cube"}), "unknown"),
    (dict(free="drag.cp_pos[0][1]", transforms={"drag.cp_pos[0][1]": "log"}), "above 0"),
    (dict(free=""), "no free parameters"),
])
def test_bad_parameter_specs(auviking, kw, match):
    with pytest.raises(VehicleError, match=match):
        ParameterSpace(auviking, **kw)


# --------------------------------------------------------------------------------------------
# Bench physics


@pytest.mark.parametrize(
    "V, U", [(12.0, 0.0), (8.0, 0.6), (8.0, -0.6), (-10.0, 0.5), (-10.0, -0.5)]
)
@pytest.mark.slow
def test_bench_steady_state_is_the_thruster_equilibrium(auviking, V, U):
    """Held at constant voltage and inflow, the bench run settles where Uadot = Omegadot = 0
    (model.md thruster equations), the point thruster.bollard solves for by Newton."""
    th = auviking.thrusters[0]
    inp = BenchInputs.sampled([0.0, 1.0], [[V], [V]], [[U], [U]])
    traj = simulate_bench(auviking, (0,), inp, 4.0, 1e-3, 0.1)
    Ua, Om, T, _, I = thr.bollard(th, auviking.rho, jnp.asarray([V]), U)
    np.testing.assert_allclose(np.asarray(traj.z[-1]), [float(Ua[0]), float(Om[0])], rtol=1e-7)
    out = bench_outputs(auviking, traj)
    assert out["thrust1"][-1] == pytest.approx(float(T[0]), rel=1e-6)
    assert out["current1"][-1] == pytest.approx(float(I[0]), rel=1e-6)


def test_one_log_format_module_and_its_old_names():
    """The log format lives in auvjax.logfile; identification.logs, identification and
    auvjax.io give the same objects under the names they always had."""
    import identification
    from auvjax import io, logfile
    from identification import logs

    assert logs.read_log is logfile.read_log is identification.read_log
    assert logs.Log is logfile.Log and logs.LogError is logfile.LogError
    assert logs.BODY_CHANNELS is logfile.BODY_CHANNELS
    assert io.write_log is logfile.write_log and io.format_log is logfile.format_log
    assert logfile.LOG_COLUMNS == log_columns(3)
    assert logfile.bench_log_columns((0, 2)) == [
        "t", "V1", "V3", "U1", "U3", "Omega1", "Omega3", "Ua1", "Ua3", "thrust1", "thrust3",
        "current1", "current3"]
    # every channel a log may hold is one the channel function computes
    assert set(logfile.measured_channels("free", range(3))) <= set(postprocess.channel_names(3))


def test_channels_by_name_subset_and_bench_agree(auviking):
    """compute_channels gives a subset exactly as the full set has it; a held thruster's
    channels from the stand layout are those of the same (Ua, Omega, V) in a free state."""
    rng = np.random.default_rng(0)
    T = 5
    x = jnp.asarray(rng.normal(size=(T, st.size(3))) * 0.3)
    x = x.at[:, st.ua_index(0):].multiply(50.0)
    volts = jnp.asarray(rng.normal(size=(T, 3)) * 8.0)
    full = postprocess.channels(auviking, x, volts)
    assert list(full) == sorted(postprocess.channel_names(3))
    some = ["current2", "z", "torque1", "q", "inflow3"]
    part = postprocess.channels(auviking, x, volts, some)
    assert list(part) == sorted(some)
    for c in some:
        np.testing.assert_array_equal(np.asarray(part[c]), np.asarray(full[c]))
    # tau_L = 0.7 R F_p through the thruster's own constant; powers from it
    c0 = thr.coefficients(auviking.thrusters[0], auviking.rho)
    _, Fp = thr.propeller_forces(x[:, st.ua_index(0)], x[:, st.omega_index(0)], c0)
    np.testing.assert_allclose(np.asarray(full["torque1"]), 0.7 * 0.0381 * np.asarray(Fp),
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(full["power_shaft1"]),
                               np.asarray(full["torque1"] * full["Omega1"]), rtol=1e-12)
    # the bench layout: thruster 3 alone, z = [Ua3, Omega3], inputs = [V3, U3]
    z = jnp.stack([x[:, st.ua_index(2)], x[:, st.omega_index(2)]])
    inputs = jnp.stack([volts[:, 2], jnp.full(T, 0.4)])
    names = ["thrust3", "current3", "Omega3", "Ua3", "rpm3", "torque3", "inflow3"]
    bench = postprocess.bench_channels(auviking, (2,), z, inputs, names)
    for c, v in zip(names[:-1], bench[:-1], strict=True):
        np.testing.assert_allclose(np.asarray(v), np.asarray(full[c]), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(np.asarray(bench[-1]), 0.4)
    with pytest.raises(ValueError, match="unknown channel 'thrust4'"):
        s = st.split(x.T)
        postprocess.compute_channels(auviking, ["thrust4"], s.Ua, s.Omega, volts.T)
    with pytest.raises(ValueError, match="body channels need"):
        postprocess.bench_channels(auviking, (2,), z, inputs, ["u"])


def test_bench_matches_the_vehicle_thruster_when_the_vehicle_cannot_move(auviking):
    """With an (effectively) immovable vehicle, the free simulation's thruster states follow
    the bench model exactly: same equations, same RK4."""
    from auvjax import VoltageProfile, set_values, simulate
    from auvjax import state as st

    heavy = set_values(auviking, {"body.mass": 1e12, "body.buoyancy": 1e12 * 9.81})
    for i in range(3):
        heavy = set_values(heavy, {f"body.inertia[{i}][{i}]": 1e12})
    prof = VoltageProfile.piecewise_linear({0: [(0, 0), (0.2, 12), (0.6, -6)]}, 3)
    free = simulate(heavy, prof, 1.0, 1e-3, 0.01)
    inp = BenchInputs.sampled([0.0, 0.2, 0.6], [[0.0], [12.0], [-6.0]])
    bench = simulate_bench(heavy, (0,), inp, 1.0, 1e-3, 0.01)
    np.testing.assert_allclose(np.asarray(bench.z[:, 0]), np.asarray(free.x[:, st.ua_index(0)]),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(bench.z[:, 1]), np.asarray(free.x[:, st.omega_index(0)]),
                               rtol=1e-9, atol=1e-9)


def test_bench_profile_visits_all_four_quadrants():
    t, V, U = synthetic.bench_profile()
    q = synthetic.quadrant_fractions(V, U)
    assert set(q) == {"V+U+", "V+U-", "V-U+", "V-U-"}
    assert all(f > 0.15 for f in q.values()), q


def test_zigzag_alternates_differential_thrust(auviking):
    prof = synthetic.SCENARIOS["zigzag"].profile(auviking)
    v = np.asarray(prof.at(jnp.asarray([3.0, 8.0, 13.0, 18.0])))
    diff = v[:, 0] - v[:, 1]
    assert np.all(np.abs(diff) == 6.0) and np.all(np.sign(diff) == [1, -1, 1, -1])
    assert np.all(v[:, 2] == 0.0)


def test_degrade_thins_noises_and_gaps():
    t = np.arange(0, 10.01, 0.01)
    clean = {"z": np.sin(t)}
    out = synthetic.degrade(t, clean, {"z": synthetic.Sensor(20, 0.01)}, np.random.default_rng(0),
                            gaps=2, gap_length=(0.5, 0.5))
    have = ~np.isnan(out["z"])
    assert have[0] and not have[1]  # 20 Hz of a 100 Hz log
    assert abs(have.sum() - (201 - 2 * 10)) <= 2  # two 0.5 s gaps at 20 Hz
    assert np.std(out["z"][have] - clean["z"][have]) == pytest.approx(0.01, rel=0.15)

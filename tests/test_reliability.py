"""Issue 16: what auvjax refuses before computing, and what it promises about files.

Each test names the item of the issue it covers. Everything refused is refused before any
compute (the compute functions are replaced by ones that fail the test); the few real runs are
tiny (0.05 s) and share one compiled sweep program.
"""

import hashlib
import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import identification
from auvjax import BUILTIN_SCENARIOS, set_values
from auvjax.cli import main
from auvjax.design import sweep as sw
from auvjax.errors import UserError
from auvjax.io import OutputError, atomic_write_text
from auvjax.vehicle import VehicleError
from auvjax.vehicle_file import check_vehicle, dump_vehicle, load_vehicle

SHORT = ["--duration", "0.05"]


def one_line_error(capsys, *words) -> str:
    err = capsys.readouterr().err.strip()
    lines = [ln for ln in err.splitlines() if "warning:" not in ln]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, err)
    return lines[0]


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def no_compute(monkeypatch):
    """Every command's compute replaced by a failure: a refusal must come first. The modules
    that bind one of these names at import are imported first (a first import while patched
    would keep the failure for the rest of the session: planning's make_free_log did)."""
    import auvjax.design.gradient
    import auvjax.design.planning  # noqa: F401
    import auvjax.integrate
    import auvjax.studies.calibration
    import auvjax.studies.reproduction
    import identification.synthetic

    def fail(*a, **k):
        raise AssertionError("compute started")

    monkeypatch.setattr(auvjax.integrate, "simulate", fail)
    monkeypatch.setattr(sw, "sweep", fail)
    monkeypatch.setattr(identification, "fit", fail)
    monkeypatch.setattr(auvjax.design.gradient, "optimize", fail)
    monkeypatch.setattr(identification.synthetic, "make_free_log", fail)
    monkeypatch.setattr(identification.synthetic, "make_bench_log", fail)
    monkeypatch.setattr(auvjax.studies.calibration, "calibrate", fail)
    monkeypatch.setattr(auvjax.studies.reproduction, "reproduce", fail)
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")


def write_free_log(path, rows=200, channels=("z", "theta"), seed=0):
    """A free-mode log of the AUViking (3 thrusters) at 100 Hz with noisy channels."""
    rng = np.random.default_rng(seed)
    t = np.arange(rows) * 0.01
    cols = {"t": t, "V1": 0 * t, "V2": 0 * t, "V3": np.minimum(t, 1.0) * 12}
    for c in channels:
        cols[c] = 0.01 * t + 0.001 * rng.standard_normal(rows)
    lines = ["# mode: free", ",".join(cols)]
    lines += [",".join(f"{cols[c][i]:.9g}" for c in cols) for i in range(rows)]
    Path(path).write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------------------------
# 1. --set goes through the vehicle-file checks, in every command

BAD_SETS = [
    ("body.mass=-32", "body.mass: must be > 0"),
    ("body.inertia[0][1]=0.9", "not positive definite"),
    ("thrusters.port.direction[0]=0", "zero-length thruster direction"),
    ("thrusters.*.radius=-1", "thrusters.port.radius: must be > 0"),
    ("drag.cd[1]=-0.5", "drag.cd[1]: must be >= 0"),
]


@pytest.mark.parametrize("command", ["simulate", "sweep", "fit", "make-logs", "optimize"])
@pytest.mark.parametrize("item, words", BAD_SETS)
def test_set_is_checked_like_a_vehicle_file(command, item, words, tmp_path, capsys, no_compute):
    log = write_free_log(tmp_path / "log.csv")
    argv = {
        "simulate": ["simulate", *SHORT, "--out", str(tmp_path / "a.csv")],
        "sweep": ["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out", str(tmp_path / "s.csv")],
        "fit": ["fit", "auviking", str(log), "--free", "drag.cd[0]"],
        "make-logs": ["make-logs", "--out-dir", str(tmp_path / "logs")],
        "optimize": ["optimize", *SHORT, "--design", "drag.cd[0]=0.5:2", "--objective", "pitch"],
    }[command]
    assert main([*argv, "--set", item]) == 2
    one_line_error(capsys, "--set", words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def unchecked(vehicle, values):
    """set_values without its checks (traced values are not checked): a vehicle the rules
    refuse, as a fit or an optimiser could make one."""
    import jax

    return jax.jit(lambda v: set_values(vehicle, dict(zip(values, v, strict=True))))(
        [float(x) for x in values.values()])


def test_check_vehicle_is_the_file_rules(auviking):
    check_vehicle(auviking)
    for path, value, words in [
        ("drag.cd[0]", -0.1, "drag.cd: must be >= 0"),
        ("body.mass", math.nan, "body.mass: non-finite"),
        ("thrusters.vertical.K1", 0.0, "thrusters.vertical.K1: must be > 0"),
        ("body.inertia[1][2]", 2.0, "body.inertia: must be positive definite"),
    ]:
        with pytest.raises(VehicleError, match="fitted vehicle: " + words.replace(".", r"\.")):
            check_vehicle(unchecked(auviking, {path: value}), "fitted vehicle")


def test_save_vehicle_never_writes_a_vehicle_load_would_refuse(auviking, tmp_path):
    from auvjax.vehicle_file import save_vehicle

    path = tmp_path / "v.toml"
    with pytest.raises(VehicleError, match=r"v\.toml \(not written\): drag\.rotational"):
        save_vehicle(unchecked(auviking, {"drag.rotational[1]": -1.0}), path)
    assert not path.exists() and not list(tmp_path.iterdir())
    save_vehicle(auviking, path)
    assert load_vehicle(path).body.mass == auviking.body.mass


# --------------------------------------------------------------------------------------------
# 2. An output never overwrites an input, and two outputs never name one file


def test_outputs_equal_to_inputs_are_refused(tmp_path, capsys, no_compute, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("in.toml").write_text(dump_vehicle(load_vehicle("auviking")))
    Path("tab.csv").write_text("body.mass\n31\n32\n")
    write_free_log("log.csv")
    Path("sc.toml").write_text("duration = 0.05\n[voltages]\nV1 = [[0, 12]]\n")
    Path("truth.toml").write_text(Path("in.toml").read_text())
    before = {p: digest(p) for p in ("in.toml", "tab.csv", "log.csv", "sc.toml", "truth.toml")}
    cases = [
        (["simulate", "in.toml", "--out", "in.toml"], "--out in.toml", "the vehicle file"),
        (["simulate", "--scenario", "sc.toml", "--plot", "sc.toml"], "--plot", "figure"),
        (["simulate", "--scenario", "sc.toml", "--out", "./sc.toml"], "--out", "scenario file"),
        (["sweep", "--variants", "tab.csv", "--out", "tab.csv"], "--out tab.csv", "--variants"),
        (["fit", "auviking", "log.csv", "--free", "drag.cd", "--report", "log.csv"],
         "--report log.csv", "a log"),
        (["fit", "in.toml", "log.csv", "--free", "drag.cd", "--out", "in.toml"], "--out",
         "vehicle"),
        (["fit", "auviking", "log.csv", "--free", "drag.cd", "--truth", "in.toml",
          "--report", "in.toml"], "--report", "--truth"),
        (["make-logs", "truth.toml", "--out-dir", ".", "--scenarios", ""], "truth.toml",
         "the vehicle file"),
        (["estimate", "--box", "0.5", "0.4", "0.1", "--mass", "20", "--thrusters", "in.toml",
          "--out", "in.toml"], "--out in.toml", "--thrusters"),
    ]
    for argv, *words in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys, *words)
    assert {p: digest(p) for p in before} == before
    assert sorted(os.listdir(".")) == sorted(before)  # nothing else written, no temp files


def test_two_outputs_naming_one_file_are_refused(tmp_path, capsys, no_compute):
    log = write_free_log(tmp_path / "log.csv")
    x = str(tmp_path / "x.png")
    assert main(["simulate", *SHORT, "--out", x, "--plot", x]) == 2
    one_line_error(capsys, "--plot", "--out writes the same file")
    f = str(tmp_path / "f.toml")
    assert main(["fit", "auviking", str(log), "--free", "drag.cd", "--out", f,
                 "--report", f]) == 2
    one_line_error(capsys, "--report", "--out writes the same file")
    # the per-log figures of --plot are outputs too
    assert main(["fit", "auviking", str(log), "--free", "drag.cd", "--plot",
                 str(tmp_path / "fit.png"), "--report", str(tmp_path / "fit-log.png")]) == 2
    one_line_error(capsys, "fit-log.png", "writes the same file")


# --------------------------------------------------------------------------------------------
# 3. A new sweep leaves the old file as it is until the new one replaces it; --resume


MASS = "body.mass"
TINY = BUILTIN_SCENARIOS["surge"].with_times(0.05)


@pytest.mark.slow
def test_killed_new_sweep_keeps_the_old_file_and_resumes(auviking, tmp_path):
    """One compiled program (16 variants, blocks of 8, 1 device) for every sweep here."""
    old = sw.parse_vary(auviking, [f"{MASS}=30:34:16"])
    new = sw.parse_vary(auviking, [f"{MASS}=30:33:16"])
    out = tmp_path / "s.csv"
    sw.sweep(auviking, TINY, old, out=out, block=8, devices=1)
    old_bytes = out.read_bytes()
    ref = tmp_path / "ref.csv"
    sw.sweep(auviking, TINY, new, out=ref, block=8, devices=1)

    def kill_after_first_chunk(done, total, chunk, n_chunks):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sw.sweep(auviking, TINY, new, out=out, block=8, devices=1,
                 progress=kill_after_first_chunk)
    assert out.read_bytes() == old_bytes  # the earlier complete file is intact
    unfinished = sw.unfinished_path(out)
    _, _, rows = sw.read_sweep(unfinished)
    assert len(rows) == 8
    res = sw.sweep(auviking, TINY, new, out=out, block=8, devices=1, resume=True)
    assert res.computed == 8
    assert out.read_bytes() == ref.read_bytes() and not unfinished.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []

    # 9: --resume with another --chunk keeps the rows (here every one: nothing to compute)
    res = sw.sweep(auviking, TINY, new, out=out, block=4, devices=1, resume=True)
    assert res.computed == 0
    _, _, a = sw.read_sweep(out)
    _, _, b = sw.read_sweep(ref)
    assert a == b


@pytest.mark.slow
def test_cli_resume_with_another_chunk_is_the_same_sweep(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")
    out = tmp_path / "s.csv"
    args = ["sweep", *SHORT, "--vary", f"{MASS}=30:34:16", "--devices", "1", "--out", str(out)]
    assert main([*args, "--chunk", "8", "--quiet"]) == 0
    assert main([*args, "--chunk", "4", "--resume"]) == 0
    assert "nothing left to compute" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# 4. A fit refuses data too short to fit, and never writes a vehicle the checks refuse


def test_fit_refuses_a_three_row_log(tmp_path, capsys, no_compute):
    log = tmp_path / "short.csv"
    log.write_text("# mode: free\nt,V1,V2,V3,z,u\n0,0,0,0,0,0\n0.01,0,0,1,0.001,0.01\n"
                   "0.02,0,0,2,0.003,0.02\n")
    assert main(["fit", "auviking", str(log), "--free", "drag.cd", "--out",
                 str(tmp_path / "f.toml")]) == 2
    one_line_error(capsys, str(log), "6 measured samples for 15 free values")
    assert main(["fit", "auviking", str(log), "--free", "drag.cd[2]", "--free-initial",
                 "none"]) == 2
    one_line_error(capsys, str(log), "column 'z'", "too few to estimate its noise", "--noise")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.csv"]


@pytest.mark.slow
def test_fit_noise_given_lets_a_short_channel_through(tmp_path, capsys, monkeypatch):
    log = write_free_log(tmp_path / "log.csv", rows=10, channels=("z",))

    def reached(*a, **k):
        raise UserError("reached the fit")

    monkeypatch.setattr(identification, "fit", reached)
    argv = ["fit", "auviking", str(log), "--free", "drag.cd[2]", "--free-initial", "none"]
    assert main(argv) == 2
    one_line_error(capsys, "column 'z'", "10 samples give 7 third differences")
    assert main([*argv, "--noise", "z=0.001"]) == 2
    one_line_error(capsys, "reached the fit")


@pytest.mark.slow
def test_fit_never_writes_a_vehicle_the_checks_refuse(tmp_path, capsys, monkeypatch, auviking):
    import identification.report

    log = write_free_log(tmp_path / "log.csv")

    class Result:
        vehicle = unchecked(auviking, {"drag.cd[2]": -0.25})
        converged = True

    monkeypatch.setattr(identification, "fit", lambda *a, **k: Result())
    monkeypatch.setattr(identification.report, "save_fitted_vehicle",
                        lambda *a, **k: pytest.fail("wrote the fitted vehicle"))
    out, rep = tmp_path / "f.toml", tmp_path / "f.json"
    status = main(["fit", "auviking", str(log), "--free", "drag.cd", "--out", str(out),
                   "--report", str(rep)])
    assert status == 1
    one_line_error(capsys, "fitted vehicle: drag.cd: must be >= 0", "nothing is written")
    assert not out.exists() and not rep.exists()


# --------------------------------------------------------------------------------------------
# 5. Output paths and sizes checked before the compute, one line instead of a traceback


UNWRITABLE = "/proc/auvjax-test/out"  # no one (not even root) can create files under /proc


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", *SHORT, "--out", UNWRITABLE + ".csv"],
        ["simulate", *SHORT, "--plot", UNWRITABLE + ".png"],
        ["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out", UNWRITABLE + ".csv"],
        ["fit", "auviking", "LOG", "--free", "drag.cd", "--out", UNWRITABLE + ".toml"],
        ["fit", "auviking", "LOG", "--free", "drag.cd", "--report", UNWRITABLE + ".json"],
        ["estimate", "--box", "0.5", "0.4", "0.1", "--mass", "20", "--out", UNWRITABLE],
        ["make-logs", "--out-dir", UNWRITABLE],
        ["optimize", *SHORT, "--design", "drag.cd[0]=0.5:2", "--objective", "pitch",
         "--out", UNWRITABLE + ".toml"],
        ["calibrate", "--out", UNWRITABLE + ".toml"],
        ["reproduce", "--out", UNWRITABLE],
    ],
)
def test_unwritable_output_is_refused_before_compute(argv, tmp_path, capsys, no_compute):
    log = write_free_log(tmp_path / "log.csv")
    argv = [str(log) if a == "LOG" else a for a in argv]
    assert main(argv) == 2
    one_line_error(capsys, "not writable")


def test_output_folder_suffix_and_file_in_the_way(tmp_path, capsys, no_compute):
    log = write_free_log(tmp_path / "log.csv")
    (tmp_path / "dir").mkdir()
    a_file = tmp_path / "file"
    a_file.write_text("x")
    cases = [
        (["simulate", *SHORT, "--out", str(tmp_path / "dir")], "is a folder"),
        (["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out", str(tmp_path)], "is a folder"),
        (["simulate", *SHORT, "--plot", str(tmp_path / "x.xyz")], "cannot write a '.xyz' figure"),
        (["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out", str(tmp_path / "s.csv"),
          "--plot", str(tmp_path / "s.xyz")], "'.xyz' figure"),
        (["fit", "auviking", str(log), "--free", "drag.cd", "--report", str(tmp_path / "r.json"),
          "--plot", str(tmp_path / "fit.xyz")], "'.xyz' figure"),
        (["make-logs", "--out-dir", str(a_file)], "exists and is not a folder"),
        (["simulate", *SHORT, "--out", str(a_file / "x.csv")], "is a file, not a folder"),
    ]
    for argv, words in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys, words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "file", "log.csv"]
    assert not list((tmp_path / "dir").iterdir())


def test_fit_start_outside_its_domain(tmp_path, capsys, no_compute):
    log = write_free_log(tmp_path / "log.csv")
    argv = ["fit", "auviking", str(log), "--free", "drag.cd"]
    assert main([*argv, "--start", "drag.cd[0]=-1"]) == 2
    one_line_error(capsys, "--start drag.cd[0]=-1", "must be >= 0")
    assert main([*argv, "--start", "drag.cd[0]=0"]) == 2
    one_line_error(capsys, "--start drag.cd[0]=0", "must be above 0", "log transform")
    assert main([*argv, "--bound", "drag.cd=0.5:2", "--start", "drag.cd[1]=3"]) == 2
    one_line_error(capsys, "--start drag.cd[1]=3", "strictly inside (0.5, 2)")
    assert main([*argv, "--start", "drag.rotational[0]=1"]) == 2
    one_line_error(capsys, "--start drag.rotational[0]=1", "not a free parameter")


def test_sizes_are_estimated_and_refused_up_front(tmp_path, capsys, no_compute, monkeypatch):
    sc = tmp_path / "long.toml"
    sc.write_text("duration = 1e9\n[voltages]\nV1 = [[0, 12]]\n")
    assert main(["simulate", "--scenario", str(sc), "--yes"]) == 2
    one_line_error(capsys, str(sc), "RK4 steps", "TiB of memory, more than this machine's")
    assert main(["sweep", "--vary", "body.mass=30:34:100000000000", "--out",
                 str(tmp_path / "s.csv"), "--yes"]) == 2
    one_line_error(capsys, "--vary: 100,000,000,000 variants", "of memory")
    # A big grid that fits in memory but takes hours: refused with the estimate unless --yes.
    argv = ["sweep", "--vary", "body.mass=30:34:1000", "--vary", "drag.cd[0]=1:2:1000",
            "--out", str(tmp_path / "s.csv"), "--devices", "1", "--dt", "0.001"]
    assert main(argv) == 2
    one_line_error(capsys, "--vary: 1,000,000 variants x 30,000 RK4 steps", " h ", "--yes")

    def reached(*a, **k):
        raise UserError("reached the sweep")

    monkeypatch.setattr(sw, "sweep", reached)
    assert main([*argv, "--yes"]) == 2
    one_line_error(capsys, "reached the sweep")
    assert main(["make-logs", "--out-dir", str(tmp_path / "l"), "--dt", "1e-9"]) == 2
    one_line_error(capsys, "--scenarios dive at --dt 1e-09", "RK4 steps")
    assert main(["fit", "auviking", str(write_free_log(tmp_path / "log.csv")), "--free",
                 "drag.cd", "--dt", "1e-10"]) == 2
    one_line_error(capsys, "the logs", "--dt 1e-10", "memory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv", "long.toml"]


def test_a_write_that_fails_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="cannot write"):
        atomic_write_text(blocker / "out.csv", "text")
    assert OutputError.exit_code == 1 and issubclass(OutputError, UserError)


# --------------------------------------------------------------------------------------------
# 6. make-logs perturbs any vehicle's thrusters, by index


def five_thruster_vehicle(tmp_path) -> Path:
    text = dump_vehicle(load_vehicle("auviking"))
    head, first, *rest = text.split("[[thrusters]]")
    tables = [first, *rest]
    names = ["bow", "stern", "left", "right", "down"]
    new = [tables[k % 3].replace(f'name = "{n}"', f'name = "{names[k]}"')
           for k, n in zip(range(5), ["port", "starboard", "vertical"] * 2, strict=False)]
    path = tmp_path / "five.toml"
    path.write_text(head + "".join("[[thrusters]]" + t for t in new))
    return path


def test_make_logs_perturbs_every_thruster_of_any_vehicle(tmp_path, capsys):
    from identification import synthetic

    veh = five_thruster_vehicle(tmp_path)
    v = load_vehicle(veh)
    assert v.thruster_names == ("bow", "stern", "left", "right", "down")
    out = tmp_path / "logs"
    assert main(["make-logs", str(veh), "--out-dir", str(out), "--scenarios", "", "--quiet"]) == 0
    t = load_vehicle(out / "truth.toml")
    gammas = [float(th.gamma) for th in t.thrusters]
    dbetas = [float(th.dbeta) for th in t.thrusters]
    assert gammas == [1.30, 0.80, 1.15, 1.30, 0.80] and dbetas == [0.85, 1.20, 0.92, 0.85, 1.20]
    assert main(["make-logs", str(veh), "--out-dir", str(out), "--scenarios", "",
                 "--unperturbed", "--quiet"]) == 0
    t = load_vehicle(out / "truth.toml")
    assert [float(th.gamma) for th in t.thrusters] == [1.0] * 5
    # AUViking's values are the ones it always had
    auv = load_vehicle("auviking")
    assert synthetic.perturbation(auv) == synthetic.PERTURBATION
    assert synthetic.PERTURBATION["thrusters.starboard.gamma"] == 0.80
    assert synthetic.PERTURBATION["thrusters.vertical.dbeta"] == 0.92


# --------------------------------------------------------------------------------------------
# 7. A corrupt compile-cache entry is replaced


CACHE_SCRIPT = textwrap.dedent("""
    import sys, warnings
    from pathlib import Path
    import auvjax, jax, jax.numpy as jnp
    from auvjax.xla import enable_compilation_cache
    enable_compilation_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        jax.jit(lambda x: jnp.sin(x) * 3.0 + x ** 2)(jnp.arange(5.0)).block_until_ready()
    print(sum("persistent compilation cache" in str(x.message) for x in w))
""")


@pytest.mark.slow
def test_corrupt_cache_entry_is_rewritten(tmp_path):
    cache = tmp_path / "xla"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | {
        "AUVJAX_CACHE_DIR": str(cache)}

    def run() -> int:
        res = subprocess.run([sys.executable, "-c", CACHE_SCRIPT], capture_output=True,
                             text=True, env=env, timeout=120)
        assert res.returncode == 0, res.stderr
        return int(res.stdout.strip().splitlines()[-1])

    assert run() == 0
    entries = list(cache.glob("*-cache"))
    assert entries
    for e in entries:
        e.write_bytes(b"not an executable")
    assert run() > 0  # JAX warns once about the bad entry ...
    assert all(e.read_bytes() != b"not an executable" for e in entries)
    assert run() == 0  # ... which was replaced: no warning and no recompile again


# --------------------------------------------------------------------------------------------
# 8. Output files get the user's permissions


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_outputs_get_the_umask_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        path = tmp_path / "out.csv"
        atomic_write_text(path, "a\n")
        assert (path.stat().st_mode & 0o777) == 0o666 & ~umask
        path.chmod(0o640)  # a file replaced keeps its permissions
        atomic_write_text(path, "b\n")
        assert (path.stat().st_mode & 0o777) == 0o640 and path.read_text() == "b\n"
    finally:
        os.umask(old)


# --------------------------------------------------------------------------------------------
# 9. Smaller items


def test_time_errors_name_the_file_and_the_real_problem(tmp_path, capsys, no_compute):
    sc = tmp_path / "sc.toml"
    sc.write_text("duration = 0.005\n[voltages]\nV1 = [[0, 12]]\n")
    assert main(["simulate", "--scenario", str(sc)]) == 2
    one_line_error(capsys, str(sc), "output_dt = 0.01 s is longer than the duration 0.005 s")
    sc.write_text("duration = 1.005\n[voltages]\nV1 = [[0, 12]]\n")
    assert main(["simulate", "--scenario", str(sc)]) == 2
    one_line_error(capsys, str(sc), "not a whole multiple of the output interval")
    assert main(["simulate", "--dt", "2", "--duration", "1"]) == 2
    one_line_error(capsys, "scenario 'surge'", "--dt 2", "dt = 2 s is longer than the duration")
    assert main(["simulate", "--dt", "0.003"]) == 2
    one_line_error(capsys, "scenario 'surge' (with --dt 0.003)", "not a whole multiple of dt")


def test_nan_text_in_a_log_is_refused(tmp_path, auviking):
    from identification.logs import LogError, read_log

    log = tmp_path / "l.csv"
    for column, row in (("V2", "0.01,0,nan,0,0.1"), ("z", "0.01,0,0,0,NaN")):
        log.write_text(f"# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n{row}\n0.02,0,0,0,\n")
        with pytest.raises(LogError, match=f"{log}:4: column '{column}': non-finite value"):
            read_log(log, auviking)
    log.write_text("# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n0.01,0,0,0,\n0.02,0,0,0,1\n")
    assert np.isnan(read_log(log, auviking).channels["z"][1])  # an empty cell is missing


def test_nan_scenario_voltage_says_so(tmp_path, capsys, no_compute):
    sc = tmp_path / "sc.toml"
    sc.write_text("duration = 1.0\n[voltages]\nV1 = [[0, 0], [1, nan]]\n")
    assert main(["simulate", "--scenario", str(sc)]) == 2
    one_line_error(capsys, str(sc), "voltages.V1: point 2", "non-finite voltage")


def test_noise_scale_must_be_non_negative(tmp_path, capsys, no_compute):
    assert main(["make-logs", "--out-dir", str(tmp_path / "l"), "--noise-scale", "-1"]) == 2
    one_line_error(capsys, "--noise-scale", "must be a number >= 0 (0: noise-free)")


@pytest.mark.slow
def test_optimize_failed_start_exits_1(capsys, monkeypatch):
    """The real optimiser up to its start, with the compiled objective replaced by one whose
    run of the starting design failed (status code 1)."""
    import jax.numpy as jnp

    from auvjax.design import gradient as ds

    class Compiled:
        def __call__(self, p, *args):
            return jnp.asarray(1.0), jnp.zeros_like(p), jnp.asarray(1)

    class Lowered:
        def compile(self):
            return Compiled()

    class Fake:
        def lower(self, *a, **k):
            return Lowered()

    monkeypatch.setattr(ds, "_value_and_grad", Fake())
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")
    assert main(["optimize", *SHORT, "--design", "drag.cd[0]=0.5:2", "--objective", "pitch",
                 "--quiet"]) == 1
    one_line_error(capsys, "the run of the starting design failed")


def test_nan_metric_fails_the_variant_with_a_reason(auviking):
    """The rows of a chunk whose user metric is NaN: failed, reason, read back on resume."""
    variants = sw.parse_vary(auviking, [f"{MASS}=30:31:2"])
    plan = sw._plan(auviking, TINY, variants, {"mine": lambda traj, v: traj.x[-1, 0]}, 2, 89.0)
    m = len(plan.names)
    values = np.ones((m, 2))
    values[-1, 1] = np.nan  # variant 1's user metric
    recs = sw._collect(plan, [0], (values, np.zeros(2, int), np.zeros(2, int)), 1e-3)
    assert recs[0][0] == 0 and recs[1][0] == sw.NAN_METRIC + m - 1
    text = plan.format_rows(recs)
    row0, row1 = (r.split(",") for r in text.splitlines())
    assert row0[2] == "ok" and "" not in row0[3:-2]
    assert row1[2] == "failed" and row1[-1] == "metric 'mine' is NaN" and set(row1[3:-1]) == {""}
    i, rec = plan.parse_row(row1, "here")
    assert i == 1 and rec[0] == recs[1][0]


def test_estimate_refuses_a_cb_outside_the_box(tmp_path, capsys):
    out = tmp_path / "v.toml"
    assert main(["estimate", "--box", "0.1", "0.1", "0.1", "--mass", "1", "--cb", "0", "0", "5",
                 "--out", str(out)]) == 2
    one_line_error(capsys, "--cb: 0 0 5 lies outside the box")
    assert main(["estimate", "--box", "0.5", "0.4", "0.03", "--mass", "5", "--out",
                 str(out)]) == 2
    one_line_error(capsys, "--cb", "the default")
    assert not out.exists()


@pytest.mark.slow
def test_implausible_voltage_and_current_are_warned_about(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")
    sc = tmp_path / "kv.toml"
    sc.write_text("duration = 0.05\n[voltages]\nV1 = [[0, 1000]]\n")
    assert main(["simulate", "--scenario", str(sc), "--out", str(tmp_path / "a.csv"),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "voltages.V1 reaches 1000 V" in err and "thruster port: peak motor current" in err
    assert "Traceback" not in err


def test_summary_prints_no_negative_zero():
    from auvjax.commands.outputs import format_summary

    s = {k: -1e-6 for k in ("distance", "dx", "dy", "dz", "rise", "top_speed", "final_speed",
                            "descent_speed", "yaw_change", "max_abs_roll", "max_abs_pitch")}
    for k in ("thrust", "current", "peak_current", "power_elec", "power_shaft", "rpm"):
        s[f"{k}1"] = -1e-6
    text = format_summary(s, ["port"])
    assert "-0.0" not in text and "0.00 W electrical" in text and "+0.000" in text


# ---- the second bad-input probe (stop 17): each a case it found ---------------------------

PLAN = ["plan", "auviking", "--free", "drag.cd", "--sensors", "typical", "--tank", "20x8x4",
        "--runs", "1", "--duration", "5", "--iterations", "0", "--starts", "2"]


@pytest.fixture
def no_plan(monkeypatch):
    from auvjax.design import experiment

    def fail(*a, **k):
        raise AssertionError("compute started")

    monkeypatch.setattr(experiment, "optimize_inputs", fail)


@pytest.mark.parametrize("value, words", [
    ("0", "--knot-dt must be a positive number"),
    ("nan", "--knot-dt must be a positive number"),
    ("1e-300", "must be at least the planner's step"),  # it once built 5e300 knots
    ("0.001", "must be at least the planner's step"),
])
def test_plan_knot_dt_is_checked_before_anything_is_built(value, words, tmp_path, capsys,
                                                          no_plan):
    assert main([*PLAN, "--knot-dt", value, "--out", str(tmp_path / "p")]) == 2
    one_line_error(capsys, "--knot-dt", words)
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("value", ["0.3", "0", "nan"])
def test_plan_attitude_limit_error_names_the_option(value, tmp_path, capsys, no_plan):
    assert main([*PLAN, "--attitude-limit", value, "--out", str(tmp_path / "p")]) == 2
    one_line_error(capsys, "--attitude-limit")


@pytest.mark.parametrize("argv", [
    ["make-logs", "--out-dir", "LOGS", "--seed=-1"],
    [*PLAN, "--seed=-1", "--out", "LOGS"],
    ["fit", "auviking", "LOGS/x.csv", "--free", "drag.cd", "--seed=-1"],
])
def test_negative_seed_is_refused_by_the_parser(argv, tmp_path, capsys, no_compute, no_plan):
    argv = [a.replace("LOGS", str(tmp_path / "logs")) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "must be >= 0" in err and "Traceback" not in err


@pytest.mark.parametrize("name", ["a\nb", "a\x01b", 'q"\\z', "tab\tx"])
def test_a_name_with_control_characters_is_written_as_valid_toml(name, tmp_path, capsys):
    out = tmp_path / "v.toml"
    assert main(["estimate", "--box", "0.5", "0.4", "0.1", "--mass", "32", "--name", name,
                 "--out", str(out)]) == 0
    assert load_vehicle(out).name == name  # the comment echoing the command line too
    assert "Traceback" not in capsys.readouterr().err


def test_thruster_fit_refuses_a_name_its_own_files_cannot_hold(tmp_path, capsys):
    sheet = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "t200"
    out = tmp_path / "t.toml"
    assert main(["thruster", "fit", "--format", "bluerobotics", str(sheet / "t200_12V.csv"),
                 "--no-compare", "--name", "t\nx", "--out", str(out)]) == 2
    one_line_error(capsys, "--name", "letters, digits")
    assert not out.exists()


def test_a_bench_sheet_without_signal_is_refused(tmp_path):
    from identification.steady import BenchFormatError, read_bluerobotics

    rows = ["pwm_us,rpm,current_A,voltage_V,power_W,force_kgf,efficiency_g_per_W"]
    rows += [f"{1100 + 40 * i},0,0,12,0,0,0" for i in range(8)]
    path = tmp_path / "zero.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(BenchFormatError, match=r"zero.csv: column 'rpm': 0 on every row"):
        read_bluerobotics(path)


def test_a_byte_order_mark_is_read_past(tmp_path, auviking):
    from auvjax.logreader import read_log

    src = Path(__file__).resolve().parents[1] / "auvjax" / "data" / "auviking.toml"
    veh = tmp_path / "bom.toml"
    veh.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    assert load_vehicle(veh).name == auviking.name
    log = tmp_path / "bom.csv"
    rows = ["t,V1,V2,V3,z"] + [f"{0.1 * i:.1f},0,0,0,{0.01 * i}" for i in range(12)]
    log.write_bytes(b"\xef\xbb\xbf" + ("\n".join(rows) + "\n").encode())
    assert read_log(log, auviking).channels["z"].size == 12


def test_log_warnings_group_the_notes_and_name_another_vehicle(tmp_path, auviking):
    from auvjax.logfile import log_warnings
    from auvjax.logreader import read_log

    rows = ["# mode: bench", "# vehicle: Nautilus", "t,V1,Omega1,x,y,z"]
    rows += [f"{0.1 * i:.1f},1,{i},0,0,0" for i in range(12)]
    path = tmp_path / "held.csv"
    path.write_text("\n".join(rows) + "\n")
    warnings = log_warnings(read_log(path, auviking), auviking.name)
    assert "x, y, z: the vehicle is held in bench mode; column ignored" in warnings
    assert "logged with vehicle 'Nautilus', read for 'AUViking'" in warnings


def test_fit_refuses_a_log_given_twice_and_a_truth_without_the_free_path(tmp_path, capsys,
                                                                           no_compute):
    rows = ["t,V1,V2,V3,z"] + [f"{0.1 * i:.1f},0,0,0,{0.01 * i}" for i in range(40)]
    log = tmp_path / "a.csv"
    log.write_text("\n".join(rows) + "\n")
    (tmp_path / "b").mkdir()
    other = tmp_path / "b" / "a.csv"
    other.write_text(log.read_text())
    for second, words in ((log, "the same log given twice"),
                          (other, "another log has the same name")):
        assert main(["fit", "auviking", str(log), str(second), "--free", "drag.cd"]) == 2
        one_line_error(capsys, words)
    src = (Path(__file__).resolve().parents[1] / "auvjax" / "data" / "auviking.toml").read_text()
    one = tmp_path / "one.toml"
    one.write_text(src[: src.index("[[thrusters]]", src.index("[[thrusters]]") + 1)])
    assert main(["fit", "auviking", str(log), "--free", "thrusters.vertical.gamma",
                 "--truth", str(one), "--out", str(tmp_path / "f.toml")]) == 2
    one_line_error(capsys, f"--truth {one}", "thrusters.vertical.gamma")
    assert not (tmp_path / "f.toml").exists()


def test_vehicle_rules_added_by_the_probe(auviking, tmp_path):
    with pytest.raises(VehicleError, match="no rigid body has these principal moments"):
        check_vehicle(set_values(auviking, {"body.inertia[2][2]": 1.47699 * 100}))
    src = (Path(__file__).resolve().parents[1] / "auvjax" / "data" / "auviking.toml").read_text()
    i = src.index("[[thrusters]]")
    j = src.index("\n", i)
    esc = tmp_path / "esc.toml"
    esc.write_text(src[: j + 1] + "esc_span = 400.0\nesc_deadband = 500.0\n" + src[j + 1:])
    with pytest.raises(VehicleError, match="esc_deadband: 500 us is not below esc_span"):
        load_vehicle(esc)


@pytest.mark.slow
def test_resume_of_a_file_no_sweep_wrote_says_so(tmp_path, capsys):
    out = tmp_path / "s.csv"
    out.write_text("a,b\n1,2\n")
    assert main(["sweep", "--scenario", "dive", "--vary", "body.mass=31:33:3", "--out",
                 str(out), "--resume", "--dt", "0.01", *SHORT]) == 2
    one_line_error(capsys, str(out), "not a sweep file")
    assert out.read_text() == "a,b\n1,2\n"


def test_a_description_must_be_text(tmp_path):
    src = (Path(__file__).resolve().parents[1] / "auvjax" / "data" / "auviking.toml").read_text()
    bad = tmp_path / "d.toml"
    bad.write_text("description = 5\n" + src)
    with pytest.raises(VehicleError, match="description: expected a string, got 5"):
        load_vehicle(bad)


def test_a_diverging_step_counts_as_failed(auviking):
    """An explicit step far past RK4's limit: finite but absurd states (1e83 m) once passed the
    non-finite check, and their squares made NaN thrust; past 1e12 is divergence."""
    from auvjax.integrate import simulate
    from auvjax.rollouts import SimulationError

    sc = BUILTIN_SCENARIOS["dive"]
    with pytest.raises(SimulationError, match=r"non-finite \(or diverged past 1e12\)"):
        simulate(auviking, sc.profile(auviking), 3.0, 1.5)


@pytest.mark.slow
def test_a_sweep_whose_every_variant_fails_exits_1_with_its_file(tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["sweep", "--scenario", "dive", "--vary", "body.added_mass[2]=0:121:2",
                 "--vary", "body.mass=0.5:32:2", "--duration", "3", "--dt", "0.05",
                 "--output-dt", "0.05", "--out", str(out), "--quiet"]) == 1
    one_line_error(capsys, "every one of the 4 variants failed", str(out))
    assert out.read_text().count(",failed,") == 4


@pytest.mark.slow
def test_a_run_that_diverges_at_every_step_does_not_blame_tol(tmp_path, capsys):
    sc = tmp_path / "big.toml"
    sc.write_text("duration = 2.0\n[voltages]\nV1 = [[0, 0], [1, 12]]\n[initial]\nxdot = 1e6\n")
    assert main(["simulate", "--scenario", str(sc), "--out", str(tmp_path / "b.csv"),
                 "--quiet"]) == 1  # a failed run (issue 28: it was 2, a bad input)
    line = one_line_error(capsys, "does not stay finite at any step", "no --tol or --dt helps")
    assert "looser --tol" not in line


# ---- issue 28: the third probe (a fresh clone, ~250 commands): each numbered item -----------

T200_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "t200"


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


HOLD_LOCK = textwrap.dedent("""
    import fcntl, os, sys, time
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, str(os.getpid()).encode())
    print("held", flush=True)
    time.sleep(60)
""")


# 1. An output is locked for the command's life; a second writer is refused by name


def test_a_second_writer_of_an_output_is_refused_by_name(tmp_path, capsys):
    out = tmp_path / "v.toml"
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, f"{out}.lock"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        argv = ["estimate", "--box", "0.5", "0.4", "0.1", "--mass", "32", "--out", str(out)]
        assert main(argv) == 2
        line = one_line_error(capsys, "--out", str(out), "another auvjax command",
                              f"process {holder.pid}")
        assert "is writing it" in line and not out.exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder died: its lock file is left, and it no longer blocks (the kernel dropped the
    # lock); the command removes the lock file when it ends
    assert Path(f"{out}.lock").exists()
    assert main(argv) == 0
    assert out.exists() and not Path(f"{out}.lock").exists()


def test_a_folder_output_is_locked_beside_it(tmp_path, capsys, no_compute):
    logs = tmp_path / "logs"
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, f"{logs}.lock"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["make-logs", "--out-dir", str(logs)]) == 2
        one_line_error(capsys, "--out-dir", str(logs), "another auvjax command")
    finally:
        holder.kill()
        holder.wait()


def test_lock_output_holds_until_released_and_removes_its_file(tmp_path):
    from auvjax.io import lock_output, release_output_locks

    out = tmp_path / "new" / "deeper" / "s.csv"  # its folders are made, and removed again
    lock_output(out, "--out")
    lock_output(out, "--out")  # the same process may ask twice
    probe = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import fcntl, os
        fd = os.open({str(out) + '.lock'!r}, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            print("free")
        except BlockingIOError:
            print("held")
    """)], capture_output=True, text=True)
    assert probe.stdout.strip() == "held"
    release_output_locks()
    assert not (tmp_path / "new").exists()


@pytest.mark.slow
def test_two_sweeps_on_one_file_at_once_the_second_is_refused(tmp_path):
    out = tmp_path / "sw.csv"
    argv = [sys.executable, "-m", "auvjax.cli", "sweep", "--vary", "drag.cd[0]=1:2:8",
            "--duration", "2", "--dt", "0.01", "--out", str(out), "--quiet"]
    env = dict(os.environ, AUVJAX_CACHE_DIR="")
    first = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    lock = Path(f"{out}.lock")
    for _ in range(600):  # until the first holds its lock
        if lock.exists() and lock.read_text().strip() == str(first.pid):
            break
        time.sleep(0.05)
    second = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert first.wait(timeout=300) == 0, first.stderr.read()
    assert second.returncode == 2, second.stderr
    assert "another auvjax command" in second.stderr and str(out) in second.stderr
    assert "wrote" not in second.stdout
    assert out.read_text().count("\n") > 8 and not lock.exists()


# 2. Noise whose samples overflow, and log cells whose squares overflow, are refused


def test_sensor_noise_and_log_cells_beyond_what_a_log_holds_are_refused(tmp_path, capsys,
                                                                        no_compute, auviking):
    from auvjax.logfile import LogError
    from auvjax.logreader import read_log
    from auvjax.logwriter import format_log

    suite = tmp_path / "s.toml"
    suite.write_text("[channels]\nz = { rate = 100, noise = 1e308 }\n")
    assert main(["make-logs", "--sensors", str(suite), "--out-dir", str(tmp_path / "L")]) == 2
    one_line_error(capsys, "channels.z.noise", "at most")
    assert main(["make-logs", "--noise-scale", "1e300", "--out-dir", str(tmp_path / "L")]) == 2
    one_line_error(capsys, "--noise-scale", "a log could not hold")
    log = write_free_log(tmp_path / "log.csv")
    lines = log.read_text().splitlines()
    lines[50] = ",".join(lines[50].split(",")[:-1] + ["1e308"])
    log.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"log\.csv:51: column 'theta': '1e308' is beyond 1e\+150"):
        read_log(log, auviking)
    # the writer never writes "-0", nor an infinite value
    text = format_log({"t": [0.0, 0.01], "x": [-0.0, 1.0]})
    assert text.splitlines()[1] == "0,0" and "-0" not in text
    with pytest.raises(ValueError, match="infinite"):
        format_log({"t": [0.0, 0.01], "x": [math.inf, 1.0]})


# 3. Bench sheets: implausible values and duplicated columns refused by name


def sheet_text(**mutate) -> str:
    text = (T200_DIR / "t200_12V.csv").read_text()
    for old, new in mutate.items():
        text = text.replace(old, new, 1)
    return text


@pytest.mark.parametrize("old, new, words", [
    ("1100,2975", "1.1e303,2975", "column 'pwm_us': '1.1e303' is outside 500..2500"),
    (",12,204.38", ",1e308,204.38", "column 'voltage_V': '1e308' is outside 0..1000"),
    ("pwm_us,rpm,current_A", "pwm_us,rpm,rpm", "column 'rpm': appears twice"),
])
def test_thruster_sheets_with_implausible_values_are_refused(old, new, words, tmp_path, capsys,
                                                             monkeypatch):
    from identification import steady

    monkeypatch.setattr(steady, "fit_steady", lambda *a, **k: pytest.fail("fitted"))
    sheet = tmp_path / "s.csv"
    sheet.write_text(sheet_text(**{old: new}))
    assert main(["thruster", "fit", str(sheet), "--format", "bluerobotics",
                 "--no-compare"]) == 2
    one_line_error(capsys, str(sheet), words)
    t200 = Path(__file__).resolve().parents[1] / "auvjax" / "data" / "thrusters" / "t200.toml"
    assert main(["thruster", "predict", str(t200), str(sheet), "--format", "bluerobotics",
                 "--out", str(tmp_path / "p.csv")]) == 2
    one_line_error(capsys, str(sheet), words)
    assert not (tmp_path / "p.csv").exists()


# 4. Durations too long to count are refused in one line, in every command and the API


@pytest.mark.parametrize("argv", [
    ["simulate", "--duration", "1e308", "--out", "D/a.csv"],
    ["simulate", "--output-dt", "1e308", "--out", "D/a.csv"],
    ["sweep", "--duration", "1e308", "--vary", "drag.cd[0]=1:2:2", "--out", "D/s.csv"],
    ["optimize", "--duration", "1e308", "--design", "drag.cd[0]=0.5:2", "--objective", "pitch"],
    ["make-logs", "--bench", "port", "--bench-duration", "1e308", "--out-dir", "D/L"],
    ["simulate", "--scenario", "D/big.toml", "--out", "D/a.csv"],
    ["plan", "auviking", "--free", "drag.cd", "--sensors", "typical", "--evaluate",
     "D/big.toml"],
    [*PLAN[:-6], "--duration", "1e308", "--out", "D/p"],
])
def test_an_enormous_duration_is_refused_in_one_line(argv, tmp_path, capsys, no_compute,
                                                     no_plan):
    (tmp_path / "big.toml").write_text("duration = 1e308\n[voltages]\nV1 = [[0, 0], [5, 12]]\n")
    argv = [a.replace("D/", f"{tmp_path}/") for a in argv]
    assert main(argv) == 2
    line = one_line_error(capsys)
    assert "1e+308" in line and ("more than" in line or "longer than" in line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.toml"]


def test_the_api_refuses_an_enormous_duration(auviking):
    from auvjax.inputs import InputError

    sc = BUILTIN_SCENARIOS["surge"]
    with pytest.raises(InputError, match="more than 1e\\+15 steps"):
        identification_free_simulate(auviking, sc, 1e308)


def identification_free_simulate(vehicle, sc, duration):
    from auvjax import simulate

    return simulate(vehicle, sc.profile(vehicle), duration, 1e-3, 0.01)


# 5. A log whose time column is not in seconds: one line, before the step is probed


def test_a_log_in_microseconds_is_refused_before_the_step_is_chosen(tmp_path, capsys,
                                                                    monkeypatch):
    from identification import steps

    monkeypatch.setattr(steps, "choose_fit_step", lambda *a, **k: pytest.fail("probed"))
    monkeypatch.setattr(identification, "fit", lambda *a, **k: pytest.fail("fitted"))
    log = write_free_log(tmp_path / "us.csv", rows=300)
    lines = log.read_text().splitlines()
    for i in range(2, len(lines)):
        cells = lines[i].split(",")
        cells[0] = repr(float(cells[0]) * 1e6)
        lines[i] = ",".join(cells)
    log.write_text("\n".join(lines) + "\n")
    assert main(["fit", "auviking", str(log), "--free", "drag.cd[2]"]) == 2
    one_line_error(capsys, str(log), "spans 831 h in 300 rows", "is its time column in seconds?")


# 6. --coordinator: HOST:PORT and the port checked, a coordinator that does not answer


@pytest.mark.parametrize("extra, words", [
    (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "1"],
     "expected HOST:PORT"),
    (["--coordinator", "localhost:99999", "--num-processes", "2", "--process-id", "1"],
     "port 99999 is not in 1..65535"),
    (["--coordinator", "localhost:4711", "--num-processes", "0", "--process-id", "0"],
     "--num-processes 0: the number of processes must be at least 1"),
    (["--coordinator", "localhost:4711", "--num-processes", "2", "--process-id", "1",
      "--coordinator-timeout", "0"], "--coordinator-timeout must be at least 1 s"),
])
def test_coordinator_address_and_counts_are_checked(extra, words, tmp_path, capsys, no_compute):
    assert main(["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out",
                 str(tmp_path / "s.csv"), *extra]) == 2
    one_line_error(capsys, words)


def test_a_coordinator_that_does_not_answer_times_out_with_a_message(tmp_path, capsys,
                                                                     no_compute):
    port = free_port()
    t0 = time.perf_counter()
    assert main(["sweep", *SHORT, "--vary", "drag.cd[0]=1:2:2", "--out",
                 str(tmp_path / "s.csv"), "--coordinator", f"127.0.0.1:{port}",
                 "--num-processes", "2", "--process-id", "1",
                 "--coordinator-timeout", "1"]) == 2
    assert time.perf_counter() - t0 < 30
    one_line_error(capsys, f"127.0.0.1:{port}", "no answer within 1 s", "is process 0 running")


# 7. SIGINT in fit exits 130 (it aborted with 134 while a program compiled ahead)


@pytest.mark.slow
def test_sigint_in_fit_exits_130(tmp_path, interruptible):
    import signal

    logs = tmp_path / "logs"
    assert main(["make-logs", "--out-dir", str(logs), "--scenarios", "dive,surge",
                 "--quiet"]) == 0
    proc = interruptible(
        [sys.executable, "-m", "auvjax.cli", "fit", "auviking", str(logs / "dive.csv"),
         str(logs / "surge.csv"), "--free", "drag.cd,thrusters.*.gamma", "--out",
         str(tmp_path / "f.toml")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, AUVJAX_CACHE_DIR=""))
    for line in proc.stdout:  # the step is chosen: the main thread now waits for the fit's
        if "chosen for an error" in line:  # program, compiling ahead in a thread
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "terminate called" not in err
    assert not (tmp_path / "f.toml").exists() and not list(tmp_path.glob("*.lock"))


# 8. Checked late or named wrongly


def test_thruster_fit_refuses_out_for_yoerger_before_the_fit(tmp_path, capsys, monkeypatch):
    from identification import steady

    monkeypatch.setattr(steady, "fit_steady", lambda *a, **k: pytest.fail("fitted"))
    assert main(["thruster", "fit", str(T200_DIR / "t200_12V.csv"), "--format", "bluerobotics",
                 "--model", "yoerger", "--out", str(tmp_path / "a.toml")]) == 2
    one_line_error(capsys, "--out", "yoerger")


def test_thruster_fit_names_both_sheets_of_one_supply_voltage(tmp_path, capsys, monkeypatch):
    from identification import steady

    monkeypatch.setattr(steady, "fit_steady", lambda *a, **k: pytest.fail("fitted"))
    copy = tmp_path / "again.csv"
    copy.write_text((T200_DIR / "t200_12V.csv").read_text())
    assert main(["thruster", "fit", str(T200_DIR / "t200_12V.csv"), str(copy), "--format",
                 "bluerobotics", "--no-compare"]) == 2
    one_line_error(capsys, str(copy), "t200_12V.csv", "12 V")


@pytest.mark.parametrize("key, value, words", [
    ("cl_max", "nan", "cl_max: non-finite value nan"),
    ("esc_min_duty", "1.5", "esc_min_duty: must be in [0, 1)"),
    ("esc_idle_current", "-1", "esc_idle_current: must be >= 0"),
])
def test_a_thruster_file_error_names_its_key(key, value, words, tmp_path, capsys):
    t200 = Path(__file__).resolve().parents[1] / "auvjax" / "data" / "thrusters" / "t200.toml"
    text = "\n".join(f"{key} = {value}" if ln.startswith(f"{key} = ") else ln
                     for ln in t200.read_text().splitlines())
    bad = tmp_path / "t.toml"
    bad.write_text(text + "\n")
    assert main(["thruster", "predict", str(bad), str(T200_DIR / "t200_12V.csv"), "--format",
                 "bluerobotics", "--out", str(tmp_path / "p.csv")]) == 2
    line = one_line_error(capsys, str(bad), words)
    assert "missing required key" not in line


def test_a_full_disk_in_a_sweep_names_the_file_and_keeps_whole_rows(tmp_path, monkeypatch):
    import errno

    from auvjax.design import sweep_file

    path = tmp_path / "s.csv.unfinished"
    sweep_file.append_rows(path, "1,2\n")
    real = os.write

    def short_write(fd, data):
        real(fd, data[:3])
        raise OSError(errno.EFBIG, "File too large")

    monkeypatch.setattr(sweep_file.os, "write", short_write)
    with pytest.raises(OutputError, match=r"s\.csv\.unfinished: cannot append .*File too large"):
        sweep_file.append_rows(path, "3,4\n5,6\n")
    assert path.read_text() == "1,2\n"  # the partial rows taken out again


@pytest.mark.parametrize("text, vehicle, words", [
    ("duration = 5\nsupply = 16\n[commands]\nC0 = [[0, 1500]]\n", "t200-box",
     "commands.C0: vehicle 't200-box' has 4 thrusters, numbered from 1 (C1..C4)"),
    ("duration = 5\n[voltages]\nV0 = [[0, 3]]\n", "auviking", "numbered from 1 (V1..V3)"),
    ("duration = 5\nsupply = 16\n[voltages]\nV1 = [[0, 3]]\n", "auviking",
     "supply: the battery voltage of ESC [commands], but the scenario has none"),
])
def test_scenario_numbering_and_a_stray_supply(text, vehicle, words, tmp_path, capsys,
                                               no_compute):
    sc = tmp_path / "sc.toml"
    sc.write_text(text)
    assert main(["simulate", vehicle, "--scenario", str(sc), "--out",
                 str(tmp_path / "a.csv")]) == 2
    one_line_error(capsys, str(sc), words)


@pytest.mark.parametrize("argv, what", [
    (["simulate", "FIFO", "--out", "D/a.csv"], "vehicle file"),
    (["simulate", "--scenario", "FIFO", "--out", "D/a.csv"], "scenario file"),
    (["thruster", "fit", "FIFO", "--format", "bluerobotics"], "cannot read"),
    (["make-logs", "--sensors", "FIFO", "--out-dir", "D/L"], "sensor suite"),
    (["fit", "auviking", "FIFO", "--free", "drag.cd"], "log"),
    (["sweep", "--variants", "FIFO", "--out", "D/s.csv"], "variants table"),
])
def test_a_fifo_as_an_input_is_refused_instead_of_blocking(argv, what, tmp_path, capsys,
                                                           no_compute):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    argv = [a.replace("FIFO", str(fifo)).replace("D/", f"{tmp_path}/") for a in argv]
    assert main(argv) == 2
    one_line_error(capsys, str(fifo), what, "not a regular file")


@pytest.mark.parametrize("extra, words", [
    (["--tank", "1e308x8x4"], "--tank: length must be a positive number of metres, at most"),
    (["--robust", "0"], "--robust 0: the number of coefficient draws"),
])
def test_plan_refuses_an_absurd_tank_and_no_robust_draws(extra, words, tmp_path, capsys,
                                                         no_plan):
    argv = [*PLAN, "--out", str(tmp_path / "p")]
    if extra[0] == "--tank":
        argv[argv.index("--tank") + 1] = extra[1]
    else:
        argv += extra
    assert main(argv) == 2
    one_line_error(capsys, words)


# 9. The Python API


def test_simulate_takes_a_builtin_name_and_says_what_else_it_takes(auviking):
    from auvjax import simulate
    from auvjax.inputs import InputError

    sc = BUILTIN_SCENARIOS["surge"]
    a = simulate("auviking", sc.profile(auviking), 0.02, 1e-3, 0.01)
    b = simulate(auviking, sc.profile(auviking), 0.02, 1e-3, 0.01)
    assert np.array_equal(np.asarray(a.x), np.asarray(b.x))
    with pytest.raises(InputError, match="expected a Vehicle .*builtin name"):
        simulate(3, sc.profile(auviking), 0.02, 1e-3, 0.01)


def test_set_values_checks_known_values_but_not_traced_ones(auviking):
    import jax

    for values, words in [({"body.mass": -1}, "body.mass: must be > 0"),
                          ({"drag.cd[0]": math.nan}, "drag.cd[0]: non-finite")]:
        with pytest.raises(VehicleError) as exc:
            set_values(auviking, values)
        assert str(exc.value).startswith(f"set_values: {words}"), exc.value
    grad = jax.grad(lambda m: set_values(auviking, {"body.mass": m}).body.mass * 2.0)(32.0)
    assert float(grad) == 2.0


def test_stage_voltages_and_choose_step_check_their_numbers_first(auviking, monkeypatch):
    from auvjax import stepsize
    from auvjax.inputs import InputError
    from auvjax.runs import stage_voltages

    prof = BUILTIN_SCENARIOS["surge"].profile(auviking)
    with pytest.raises(InputError, match="dt must be a positive number"):
        stage_voltages(prof, -1e-3, 100)
    with pytest.raises(InputError, match="n_steps must be a whole number"):
        stage_voltages(prof, 1e-3, 0)
    monkeypatch.setattr(stepsize, "_probe", lambda *a, **k: pytest.fail("probed"))
    x0 = np.zeros((18, 1))
    for kw, words in [({"tol": (-1, 1e-4)}, "tol must be"), ({"method": "euler"}, "method"),
                      ({"tol": (1e-3,)}, "tol must be")]:
        with pytest.raises(UserError, match=words):
            stepsize.choose_step(auviking, [prof], 1.0, x0, 0.01, **kw)


# 10. Noise-free logs, and times too large for float64 to resolve


@pytest.mark.slow
def test_a_noise_free_log_at_its_own_vehicle_is_no_misfit(tmp_path, auviking):
    """A simulated log without noise: its third differences are round-off, so the noise
    weights come from the residuals (the integration's error) and the fit says so, instead of
    misfits of 1000x 'the noise'."""
    from auvjax.logwriter import write_log
    from identification import read_log
    from identification.synthetic import SCENARIOS, make_free_log

    sc = dataclasses_replace(SCENARIOS["dive"], duration=6.0)
    cols, meta, order = make_free_log(auviking, sc, seed=0, noise_scale=0.0, gaps=0)
    write_log(tmp_path / "dive.csv", cols, meta, order)
    log = read_log(tmp_path / "dive.csv", auviking)
    res = identification.fit(auviking, [log], "drag.cd[2]", progress=None)
    assert res.converged and not res.misfit, [c for c in res.checks if not c.ok]
    assert any("the data look noise-free" in w for w in res.warnings), res.warnings
    assert res.estimate("drag.cd[2]").value == pytest.approx(1.07, rel=1e-3)


def dataclasses_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_times_too_large_to_resolve_are_warned_of(tmp_path, auviking):
    from auvjax.logfile import log_warnings
    from auvjax.logreader import read_log

    log = write_free_log(tmp_path / "late.csv")
    lines = log.read_text().splitlines()
    for i in range(2, len(lines)):
        cells = lines[i].split(",")
        cells[0] = f"{1e12 + float(cells[0]):.17g}"
        lines[i] = ",".join(cells)
    log.write_text("\n".join(lines) + "\n")
    (line,) = [w for w in log_warnings(read_log(log, auviking)) if w.startswith("t:")]
    assert "resolved only to 0.00012 s" in line and "subtract the first time" in line
    assert not [w for w in log_warnings(read_log(write_free_log(tmp_path / "ok.csv"), auviking))
                if w.startswith("t:")]


def test_a_huge_thruster_direction_is_normalised_not_zeroed(tmp_path):
    """Found by the magnitudes family of tests/test_fuzz.py: |(1e300, 0, 0)| overflowed, so the
    direction was divided by inf and the thruster pushed nowhere."""
    src = dump_vehicle(load_vehicle("auviking"))
    path = tmp_path / "v.toml"
    path.write_text(src.replace("direction = [1.0, 0.0, 0.0]", "direction = [1e300, 0.0, 0.0]",
                                1))
    assert np.asarray(load_vehicle(path).thrusters[0].direction).tolist() == [1.0, 0.0, 0.0]

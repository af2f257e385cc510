"""Test configuration: float64 and strict rank promotion everywhere, shared compiled runs.

JAX compiles dominate the suite's time, so the seed cases are simulated once per session
(``seed_runs``) and reused by every test that looks at them; so are the fit problems that
tests/test_objective.py checks and tests/test_fit.py fits (``bench_fit``,
``shooting_problem``), with the constants of their design.
"""

import os

import jax

import auvjax  # noqa: E402

auvjax.configure_xla()  # XLA's loop folding, as the CLI has it (before any JAX work)
os.environ.setdefault("AUVJAX_CACHE_DIR", "")  # no persistent XLA cache from CLI calls in tests
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

import pytest  # noqa: E402

from auvjax import BUILTIN_SCENARIOS, load_vehicle, outputs, set_values, simulate  # noqa: E402
from auvjax.logwriter import write_log  # noqa: E402
from identification import Settings, fit, read_log, synthetic  # noqa: E402
from identification.objective import FitProblem  # noqa: E402
from identification.parameters import ParameterSpace  # noqa: E402

CP_2IN = -0.0508  # fore-plane CP 2 in above the CG (the seed's second surge case)


@pytest.fixture(scope="session")
def auviking():
    return load_vehicle("auviking")


@pytest.fixture(scope="session")
def seed_runs(auviking):
    """The seed's three cases (and surge with the CP 2 in above the CG), at dt 1 ms.

    Returns {name: (vehicle, trajectory, outputs)}.
    """
    runs = {}
    cases = {
        "dive": (auviking, "dive"),
        "surge": (auviking, "surge"),
        "surge_2in": (set_values(auviking, {"drag.cp_pos[0][2]": CP_2IN}), "surge"),
        "turn": (auviking, "turn"),
    }
    for name, (veh, sc_name) in cases.items():
        sc = BUILTIN_SCENARIOS[sc_name]
        traj = simulate(veh, sc.profile(veh), sc.duration, sc.dt, sc.output_dt)
        runs[name] = (veh, traj, outputs(veh, traj))
    return runs


# ---- the synthetic fits' design (tests/test_fit.py, tests/test_objective.py) ----------------

DT_BENCH = 1e-3  # the bench truth runs' RK4 step [s], and the fits'
SHOOT_FREE = "thrusters.port.gamma,thrusters.port.dbeta,thrusters.port.cl_max"
BENCH_FREE = "thrusters.port.gamma,thrusters.port.dbeta"
TRUE_VALUES = {**synthetic.PERTURBATION, "thrusters.port.cl_max": 0.48}


def perturbed(vehicle, free):
    """The vehicle with the free parameters (only those) moved off the file's values."""
    names = [p.strip() for p in free.split(",")]
    return synthetic.perturbed_vehicle(vehicle, {p: TRUE_VALUES[p] for p in names})


@pytest.fixture(scope="session")
def shoot_truth(auviking):
    return perturbed(auviking, SHOOT_FREE)


@pytest.fixture(scope="session")
def bench_truth(auviking):
    return perturbed(auviking, BENCH_FREE)


@pytest.fixture(scope="session")
def shooting_problem(tmp_path_factory, shoot_truth, auviking):
    """Multiple shooting over two bench logs (the same pieces / sources / continuity machinery
    as a free-swimming fit, on the cheap-to-compile thruster model)."""
    folder = tmp_path_factory.mktemp("shoot")
    logs = []
    for i, d in enumerate((2.0, 1.5)):
        cols, meta, order = synthetic.make_bench_log(
            shoot_truth, 0, seed=20 + i, duration=d, dt=DT_BENCH, step=0.4, tow_period=0.9,
            noise_scale=0.0, gaps=1)
        write_log(folder / f"b{i}.csv", cols, meta, order)
        logs.append(read_log(folder / f"b{i}.csv", auviking))
    space = ParameterSpace(auviking, SHOOT_FREE)
    settings = Settings(dt=DT_BENCH, segment=0.25, free_initial=("thrusters",))
    prob = FitProblem(auviking, logs, space, settings)
    prob.initialise_segments()
    return prob, logs, space, settings


@pytest.fixture(scope="session")
def bench_log(tmp_path_factory, bench_truth, auviking):
    folder = tmp_path_factory.mktemp("bench")
    cols, meta, order = synthetic.make_bench_log(bench_truth, 0, seed=3, duration=8.0, dt=DT_BENCH,
                                                 step=1.0, tow_period=2.0)
    path = folder / "bench-port.csv"
    write_log(path, cols, meta, order)
    return path


@pytest.fixture(scope="session")
def bench_fit(bench_log, auviking):
    log = read_log(bench_log, auviking)
    return fit(auviking, [log], BENCH_FREE,
               settings=Settings(dt=DT_BENCH, piece=2.0), progress=None)


@pytest.fixture
def saved_figures(monkeypatch):
    """Every figure saved through :func:`auvjax.plotting.save_figure` during the test, as
    [(matplotlib Figure, path)] in order; each is still written to its file."""
    from pathlib import Path

    import auvjax.plotting
    from auvjax.studies import reproduction_plots

    saved = []
    original = auvjax.plotting.save_figure

    def record(fig, path, *args, **kw):
        saved.append((fig, Path(path)))
        original(fig, path, *args, **kw)

    monkeypatch.setattr(auvjax.plotting, "save_figure", record)
    monkeypatch.setattr(reproduction_plots, "save_figure", record)
    return saved


def _interruptible(argv, **kw):
    """subprocess.Popen of a child that SIGINT interrupts: started while this process's SIGINT
    is not ignored (a child inherits an ignored SIGINT across exec, as from a shell's
    background job), without ``preexec_fn`` (a fork in a threaded process)."""
    import signal
    import subprocess

    old = signal.getsignal(signal.SIGINT)
    if old == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(argv, **kw)
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.fixture
def interruptible():
    """Start a child process that SIGINT can interrupt (tests/test_reliability.py,
    tests/test_fuzz.py): ``interruptible(argv, **Popen keywords)``."""
    return _interruptible

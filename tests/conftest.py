"""Test configuration: float64 and strict rank promotion everywhere, shared compiled runs.

JAX compiles dominate the suite's time, so the seed cases are simulated once per session
(``seed_runs``) and reused by every test that looks at them.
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

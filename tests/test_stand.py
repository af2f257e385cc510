"""auvjax.stand: the thruster test stand (held thrusters in an imposed inflow)."""

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import state as st
from auvjax import thruster as thr
from auvjax.stand import BenchInputs, bench_outputs, simulate_bench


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


def test_bench_matches_the_vehicle_thruster_when_the_vehicle_cannot_move(auviking):
    """With an (effectively) immovable vehicle, the free simulation's thruster states follow
    the bench model exactly: same equations, same RK4."""
    from auvjax import VoltageProfile, set_values, simulate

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

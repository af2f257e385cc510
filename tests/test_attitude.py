"""The attitude charts (auvjax.attitude): MRP kinematics against the Bryant angles, a tumble
through the vertical that the Euler chart cannot integrate, energy, gradients at rest."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import auvjax
from auvjax import attitude as at
from auvjax import dynamics
from auvjax import kinematics as kin
from auvjax import state as st
from auvjax.fields import expand_paths, set_values
from auvjax.inputs import VoltageProfile
from auvjax.rollouts import SimulationError
from auvjax.vehicle import Vehicle

RNG = np.random.default_rng(7)


def _R_euler(e):
    return np.asarray(kin.rotation(kin.Trig(*(f(a) for a in e for f in (np.sin, np.cos)))))


@pytest.mark.parametrize("e", RNG.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1], (6, 3)))
def test_mrp_rotation_is_the_bryant_rotation_and_round_trips(e):
    s = at.mrp_from_euler(*e)
    R = np.asarray(at.mrp_rotation(tuple(s)))
    np.testing.assert_allclose(R, _R_euler(e), atol=1e-14)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.norm(s) <= 1.0 + 1e-15  # the canonical set
    np.testing.assert_allclose(at.euler_from_mrp(s), e, atol=1e-12)
    # the shadow set is the same rotation, and canonical() maps it back
    shadow = -s / (s @ s)
    np.testing.assert_allclose(np.asarray(at.mrp_rotation(tuple(shadow))), R, atol=1e-13)
    np.testing.assert_allclose(np.asarray(at.canonical(at.MRP, shadow)), s, atol=1e-14)


def test_mrp_rate_gives_rdot_equal_r_times_omega_cross():
    """sigmadot = 1/4 ((1 - s.s) I + 2[s] + 2 s s^T) w makes dR/dt = R [w] (w in body axes)."""
    s, w = np.array([0.2, -0.3, 0.1]), np.array([0.5, -1.0, 2.0])
    att = at.attitude(at.MRP, tuple(w), tuple(s))
    sd = np.asarray(at.angle_slots_dot(att, tuple(w)))
    h = 1e-6
    Rdot = (np.asarray(at.mrp_rotation(tuple(s + h * sd)))
            - np.asarray(at.mrp_rotation(tuple(s - h * sd)))) / (2 * h)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    np.testing.assert_allclose(Rdot, np.asarray(att.R) @ W, atol=1e-9)


def test_state_conversions_round_trip():
    x = np.zeros(18)
    x[:12] = [0.3, -0.1, 0.2, 0.4, -0.2, 0.6, 1, 2, 3, 0.3, -0.7, 2.9]
    xm = at.state_from_euler(x, at.MRP)
    w = np.asarray(kin.matvec(kin.euler_rate_map_inv(kin.Trig(
        *(f(a) for a in x[9:12] for f in (np.sin, np.cos)))), tuple(x[3:6])))
    np.testing.assert_allclose(xm[3:6], w, atol=1e-14)  # body rates in the rate slots
    np.testing.assert_allclose(at.state_to_euler(xm[None], at.MRP)[0], x, atol=1e-12)


@pytest.fixture(scope="module")
def auviking_mrp():
    return dataclasses.replace(auvjax.load_vehicle("auviking"), attitude=at.MRP)


def test_mrp_run_equals_the_euler_run_where_both_apply(auviking_mrp):
    """The same surge from a tilted, rotating start: the charts differ only in kinematics."""
    v = auvjax.load_vehicle("auviking")
    prof = auvjax.BUILTIN_SCENARIOS["surge"].profile(v)
    x0 = np.zeros(18)
    x0[[3, 5, 9, 10]] = [0.1, -0.05, 0.3, -0.2]
    t1 = auvjax.simulate(v, prof, 8.0, 2e-3, 0.1, x0=x0)
    t2 = auvjax.simulate(auviking_mrp, prof, 8.0, 2e-3, 0.1, x0=at.state_from_euler(x0, at.MRP))
    np.testing.assert_allclose(at.state_to_euler(np.asarray(t2.x), at.MRP), np.asarray(t1.x),
                               atol=1e-9)
    o1, o2 = auvjax.outputs(v, t1), auvjax.outputs(auviking_mrp, t2)
    for c in ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "thrust1", "depth", "az"):
        np.testing.assert_allclose(o2[c], o1[c], atol=1e-9, err_msg=c)


def _free_rigid_body(v: Vehicle) -> Vehicle:
    """No drag, no restoring moment, no thrusters: only the rigid body and added mass."""
    v = set_values(v, {p: 0.0 for p in expand_paths(v, "drag.cd,drag.rotational,"
                                                       "body.center_of_buoyancy")})
    return dataclasses.replace(v, thrusters=())


def test_tumble_through_the_vertical(auviking_mrp):
    """Pitching over at 3 rad/s (through theta = 90 deg, where phi and psi flip by 180 deg):
    the Euler chart stops at its singularity; the MRP chart goes
    through, conserves 1/2 nu^T M nu, and its body motion equals that of the Euler chart run
    in a world rolled by 90 deg (without gravity and buoyancy moments the body-frame motion
    does not depend on the world's orientation, and in that world the pitch-over is a yaw
    about NED's horizontal axis, far from the singularity)."""
    vm = _free_rigid_body(auviking_mrp)
    ve = dataclasses.replace(vm, attitude=at.EULER)
    prof = VoltageProfile.piecewise_linear([], 0)
    w0, u0 = np.array([0.01, 3.0, 0.01]), np.array([0.3, 0.0, 0.1])
    x0 = np.zeros(12)
    x0[3:6], x0[0:3] = w0, u0  # level start: v_I = v_B
    xm = at.state_from_euler(x0, at.MRP)
    xm[3:6] = w0
    tm = auvjax.simulate(vm, prof, 4.0, 1e-3, 0.01, x0=xm)
    ang = at.state_to_euler(np.asarray(tm.x), at.MRP)[:, 9:12]
    assert np.max(np.abs(ang[:, 1])) > np.radians(89.5)  # it went over the top
    with pytest.raises(SimulationError, match="singularity"):
        auvjax.simulate(ve, prof, 4.0, 1e-3, 0.01, x0=x0)
    # the same motion from a world rolled by 90 deg (R' = Rx(90) R), integrated in Euler angles
    Rw = _R_euler([np.pi / 2, 0.0, 0.0])
    e0 = at.euler_from_mrp(at.mrp_from_euler(np.pi / 2, 0.0, 0.0))
    xe = np.zeros(12)
    xe[9:12] = e0
    xe[0:3] = Rw @ u0
    xe[3:6] = np.asarray(kin.matvec(kin.euler_rate_map(kin.Trig(
        *(f(a) for a in e0 for f in (np.sin, np.cos)))), tuple(w0)))
    te = auvjax.simulate(ve, prof, 4.0, 1e-3, 0.01, x0=xe)
    om, oe = auvjax.outputs(vm, tm), auvjax.outputs(ve, te)
    for c in ("u", "v", "w", "p", "q", "r"):
        np.testing.assert_allclose(om[c], oe[c], atol=1e-9, err_msg=c)
    M = np.concatenate([vm.body.mass + np.asarray(vm.body.added_mass[:3]),
                        np.diag(vm.body.inertia) + np.asarray(vm.body.added_mass[3:])])
    nu = np.stack([om[c] for c in ("u", "v", "w", "p", "q", "r")], axis=1)
    E = 0.5 * np.sum(M * nu * nu, axis=1)
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-9
    s = np.asarray(tm.x)[:, 9:12]
    assert np.max(np.linalg.norm(s, axis=1)) <= 1.0 + 1e-12  # kept in the canonical set


def test_mrp_gradients_finite_at_rest_and_match_finite_differences(auviking_mrp):
    """At rest (sigma = 0, props stopped) the derivative's gradients are finite; along a run
    from rest the gradient of the final depth in a drag coefficient equals central
    differences."""
    f = lambda x, veh: dynamics.state_derivative(x, veh, jnp.zeros(3))
    J, Jv = jax.jacfwd(f, argnums=(0, 1))(st.zeros(3), auviking_mrp)
    for leaf in jax.tree.leaves((J, Jv)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    prof = auvjax.BUILTIN_SCENARIOS["surge"].profile(auviking_mrp)
    vf, vh = auvjax.stage_voltages(prof, 1e-2, 300)

    def depth(cd):
        veh = set_values(auviking_mrp, {"drag.cd[0]": cd})
        xs, _ = auvjax.rollout(veh, st.zeros(3), vf, vh, 1e-2, 300)
        return xs[-1, 8]

    g = float(jax.grad(depth)(1.07))
    h = 1e-6
    fd = (float(depth(1.07 + h)) - float(depth(1.07 - h))) / (2 * h)
    assert np.isfinite(g) and abs(g - fd) <= 1e-6 * max(abs(fd), 1e-8)

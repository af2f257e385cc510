"""A Fossen-form parameter set as an auvjax vehicle (``auvjax import-vehicle``).

The inverse of :mod:`auvjax.export.fossen`, for a set from a paper (von Benzon et al. 2022's
BlueROV2 Heavy, say) or another tool. What carries over exactly, and the approximations (each
written into the vehicle file's comments and returned as notes):

- the rigid body: m = M_RB[0][0], the inertia about the CG from M_RB's lower block (Fossen
  eq. 3.44 with the file's r_g), every position moved to be from the CG;
- added mass: the diagonal of M_A (moved to the CG by H(-r_g)); its off-diagonal terms are
  dropped (auvjax's added mass is diagonal, model.md);
- quadratic damping: the diagonal gives the translational drag ``kd_i = 1/2 rho A_i Cd_i`` (the
  areas the box's faces, Cd = 2 kd / (rho A)) and the rotational drag K_i; a coupling
  ``D_quadratic[3 + j][i]`` (a moment from a translational |nu| nu) becomes the centre of
  pressure's offset (the same point for both flow directions, so exactly Fossen's odd term);
  any other off-diagonal term is dropped;
- linear damping: auvjax's optional ``drag.linear`` / ``drag.rotational_linear`` keys carry
  its diagonal exactly where this auvjax has them; otherwise it is folded into the quadratic
  coefficient by least squares over 0..``fold_speed`` (``c = b + 1.25 a / U``: the quadratic
  nearest ``a nu + b nu|nu|`` there), which overstates the drag below about U/2 and
  understates it above;
- restoring: W = m g (g = W / m), B, r_b - r_g;
- thrusters: copies of a template thruster (default the shipped T200, fitted to Blue
  Robotics' bench sheets) at the file's positions and directions; the file's own thrust curve
  is not a Healey thruster's, so the notes compare the two at full command.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from auvjax.errors import UserError
from auvjax.export.fossen import FossenForm, skew, transform
from auvjax.vehicle import Body, Drag, Thruster, Vehicle
from auvjax.vehicle_file import check_vehicle

__all__ = ["VehicleImportError", "vehicle_from_fossen", "has_linear_damping", "FOLD_SPEED"]

FOLD_SPEED = 1.0  # [m/s] (and rad/s): the least-squares range of a folded linear term


class VehicleImportError(UserError):
    """A Fossen-form set that cannot become an auvjax vehicle."""


def has_linear_damping() -> bool:
    """Whether this auvjax's vehicle files have the optional linear-damping keys."""
    return "linear" in {f.name for f in dataclasses.fields(Drag)}


def _body(ff: FossenForm, notes: dict, box) -> Body:
    m = float(ff.M_RB[0, 0])
    S = skew(ff.r_g)
    I_cg = ff.M_RB[3:, 3:] + m * S @ S
    H = transform(-ff.r_g)  # the origin's matrices to the CG (H(r)^-1 = H(-r))
    M_A = H.T @ ff.M_A @ H
    off = M_A - np.diag(np.diag(M_A))
    if np.any(np.abs(off) > 1e-12):
        notes["body.added_mass"] = (f"diagonal of M_A; off-diagonal terms dropped (largest "
                                    f"{np.max(np.abs(off)):.4g})")
    else:
        notes["body.added_mass"] = "diagonal of M_A (X_udot ... N_rdot magnitudes)"
    notes["body.mass"] = "M_RB[0][0]"
    notes["body.inertia"] = "about the CG, from M_RB's lower block (Fossen eq. 3.44)"
    notes["body.buoyancy"] = "B"
    notes["body.center_of_buoyancy"] = "r_b - r_g (from the CG)"
    notes["body.dimensions"] = "hull box (the file's dimensions, or --box)"
    return Body(mass=jnp.asarray(m), inertia=jnp.asarray((I_cg + I_cg.T) / 2),
                added_mass=jnp.asarray(np.diag(M_A).copy()), buoyancy=jnp.asarray(ff.B),
                center_of_buoyancy=jnp.asarray(ff.r_b - ff.r_g), dimensions=jnp.asarray(box))


def _couplings(Dq, kd, box):
    """cp_pos, cp_neg (3, 3): the face centres, offset to carry Dq[3:, i] = kd_i (r x e_i)."""
    L, W, H = box
    cp_pos = np.diag([L / 2, W / 2, H / 2])
    cp_neg = -cp_pos.copy()
    dropped = []
    for i in range(3):
        col = Dq[3:, i]
        if not np.any(col):
            continue
        if kd[i] <= 0:
            dropped.append(f"D_quadratic[3:][{i}] (no D_quadratic[{i}][{i}] to act through)")
            continue
        # r x e_i = col / kd: e_x -> (0, r_z, -r_y); e_y -> (-r_z, 0, r_x); e_z -> (r_y, -r_x, 0)
        a = col / kd[i]
        r = {0: {2: a[1], 1: -a[0 + 2]}, 1: {2: -a[0], 0: a[2]}, 2: {1: a[0], 0: -a[1]}}[i]
        if abs(a[i]) > 1e-12:
            dropped.append(f"D_quadratic[{3 + i}][{i}] (a moment about the force's own axis)")
        for j, value in r.items():
            cp_pos[i][j] = cp_neg[i][j] = value
    return cp_pos + 0.0, cp_neg + 0.0, dropped  # + 0.0: no negative zeros


def _fold(a, b, speed):
    """The quadratic coefficient nearest a s + b s|s| over 0..speed (least squares)."""
    return b + 1.25 * a / speed


def _drag(ff: FossenForm, notes: dict, box, fold_speed: float) -> Drag:
    L, W, H = box
    area = np.array([W * H, L * H, L * W])
    H = transform(-ff.r_g)  # about the CG (exact for D_linear; D_quadratic as the export)
    Dq, Dl = H.T @ ff.D_quadratic @ H, H.T @ ff.D_linear @ H
    kd, K = np.diag(Dq)[:3].copy(), np.diag(Dq)[3:].copy()
    linear = np.diag(Dl).copy()
    extra = {}
    if has_linear_damping():
        extra = {"linear": jnp.asarray(linear[:3]), "rotational_linear": jnp.asarray(linear[3:])}
        notes["drag.linear"] = "diagonal of D_linear (X_u Y_v Z_w magnitudes)"
        notes["drag.rotational_linear"] = "diagonal of D_linear (K_p M_q N_r magnitudes)"
    elif np.any(linear):
        kd, K = _fold(linear[:3], kd, fold_speed), _fold(linear[3:], K, fold_speed)
        notes["drag.linear_folded"] = (
            f"this auvjax has no linear damping: D_linear's diagonal {np.round(linear, 4)} "
            f"folded into the quadratic terms by least squares over 0..{fold_speed:g} m/s "
            "(c = b + 1.25 a / U)")
    cp_pos, cp_neg, dropped = _couplings(Dq, np.diag(Dq)[:3], box)
    rest = Dq.copy()
    rest[np.diag_indices(6)] = 0.0
    rest[3:, :3] = 0.0
    if np.any(rest) or dropped:
        notes["drag.dropped"] = ("dropped off-diagonal damping: " + "; ".join(
            dropped + ([f"largest other D_quadratic term {np.max(np.abs(rest)):.4g}"]
                       if np.any(rest) else [])))
    if np.any(Dl - np.diag(np.diag(Dl))):
        notes["drag.dropped_linear"] = "off-diagonal D_linear terms dropped"
    notes["drag.cd"] = "2 D_quadratic[i][i] / (rho A_i), with A the box's faces"
    notes["drag.area"] = "the hull box's faces W H, L H, L W"
    notes["drag.cp_pos"] = "face centres, offset to carry D_quadratic's moment couplings"
    notes["drag.rotational"] = "diagonal of D_quadratic (K_|p|p M_|q|q N_|r|r magnitudes)"
    return Drag(cd=jnp.asarray(2.0 * kd / (ff.rho * area)), area=jnp.asarray(area),
                cp_pos=jnp.asarray(cp_pos), cp_neg=jnp.asarray(cp_neg), rotational=jnp.asarray(K),
                **extra)


def vehicle_from_fossen(ff: FossenForm, template: Thruster, box=None,
                        fold_speed: float = FOLD_SPEED) -> tuple[Vehicle, dict]:
    """The auvjax vehicle of a Fossen-form set, and ``{key path: note}`` of how each part
    was obtained (the comments of its file).

    Args:
        ff: the set (:func:`~auvjax.export.fossen.load_fossen`).
        template: the thruster model every thruster copies (name, position and direction
            replaced).
        box: (L, W, H) of the hull box [m]; default the file's ``dimensions``.
        fold_speed: the least-squares range of a folded linear damping term [m/s].

    Raises:
        VehicleImportError: no box; VehicleError: a result the vehicle-file rules refuse.
    """
    box = ff.dimensions if box is None else np.asarray(box, float)
    if box is None:
        raise VehicleImportError("the set has no dimensions: give the hull box (--box L W H), "
                                 "which the drag areas need")
    notes: dict = {}
    m = float(ff.M_RB[0, 0])
    notes["g"] = f"W / m = {ff.W:g} / {m:g}"
    notes["rho"] = "the set's rho" if ff.rho else "1000 (fresh water)"
    thrusters = tuple(
        dataclasses.replace(template, name=t.name, position=jnp.asarray(t.position - ff.r_g),
                            direction=jnp.asarray(t.direction / np.linalg.norm(t.direction)))
        for t in ff.thrusters)
    vehicle = Vehicle(name=ff.name, rho=jnp.asarray(ff.rho), g=jnp.asarray(ff.W / m),
                      body=_body(ff, notes, box), drag=_drag(ff, notes, box, fold_speed),
                      thrusters=thrusters)
    check_vehicle(vehicle, f"imported {ff.name!r}")
    return vehicle, notes

"""Hull coefficients of a box from its geometry (seed eqs. 12-15, Figs. 8-11; model.md).

A team with only a CAD box L x W x H and a mass gets every hull number of a vehicle file:
strip-theory added mass (all six diagonal terms), drag areas and face centres of pressure,
rotational drag K, and a uniform-box rigid body. Each of the seed's choices is a default
that can be overridden.

Conventions:
    Box: L along body x (forward), W along y (starboard), H along z (down), SI units.
    Box coordinates: origin at the box centre, body axes. Every position an estimate takes
    as input (CG, CB, fore-plane centre of pressure, thruster positions) is in box
    coordinates; every position in the :class:`~auvjax.vehicle.Vehicle` it returns is
    relative to the CG, as the vehicle file defines them. With the default CG (the box
    centre, as in the seed) the two coincide.
    Tables: the two 2D tables of model.md, interpolated linearly in ``jnp`` so that every
    coefficient is differentiable with respect to L, W, H. Outside a table's range the end
    value is held (constant extrapolation, zero slope there): ``Ca(a/b < 0.1) = 2.23``,
    ``Ca(a/b > 10) = 1.14``, ``Cd(r < 0.1) = 1.9``, ``Cd(r > 6) = 0.9``.
    Kinks: both tables are piecewise linear, so the derivative jumps where a ratio crosses
    a table point; between points it is exact.

Strip theory (model.md): a 2D section has added mass per unit length
``Ca(a/b) rho pi a^2``, where 2a is the section's width normal to the motion and 2b its width
along it (:func:`section_added_mass`). The six diagonal terms are sums of strips:

    X_udot = W  A_x(H | L)                      x-z sections (H normal, L along), over W (eq. 12)
    Y_vdot = L  A_y(H | W)                      y-z sections (H normal, W along), over L
    Z_wdot = L  A_z(W | H)                      y-z sections (W normal, H along), over L
    K_pdot = W^3/12 A(L | H) + H^3/12 A(L | W)  eq. (13)
    M_qdot = L^3/12 A(W | H) + H^3/12 A(W | L)  pitch analogue
    N_rdot = L^3/12 A(H | W) + W^3/12 A(H | L)  yaw analogue

``A(n | b)`` is the section added mass with normal width n and width b along the motion. The
rotational rows are eq. (13)'s parallel-axis sums: in a rotation omega about axis i, the strip
at distance s from the axis (thickness ds, spanning the box's full length along the other
in-plane direction) translates at omega s, so it contributes ``s^2 A ds`` and
``int_{-D/2}^{D/2} s^2 ds = D^3/12``. For roll (p about x): the point (x, y, z) moves with
omega x r = (0, -p z, p y), so the strips at station y are x-z sections (L x H) heaving
(normal width L, along H), integrated over W, and the strips at station z are x-y sections
(L x W) swaying (normal L, along W), integrated over H. Pitch: strips at x are y-z sections
heaving (W | H) over L, strips at z are x-y sections surging (W | L) over H. Yaw: strips at x
are y-z sections swaying (H | W) over L, strips at y are x-z sections surging (H | L) over W.
The yaw term ``W^3/12 A(H | L)`` uses the same section as surge, and so the same Ca: the seed's
F = 2.0 (``ca_surge``, default) gives model.md's N_rdot = 0.7975 kg m^2; with the table's
1.938 it would be 0.78990. For AUViking (0.5969 x 0.4445 x 0.14605 m, rho 1000) this
reproduces model.md's 14.893, 18.600, 121.14 kg and 2.6775, 3.6615, 0.7975 kg m^2.

Rotational drag (seed eq. 15, Figs. 9-11, model.md): for the axis along body dimension h,
each face pair parallel to the axis whose dimension perpendicular to the axis is d gets the
2D rectangular-cylinder coefficient ``Cd(d/h)``; only the 4 leading half faces count, each
contributing ``1/2 Cd h rho omega^2 (d/2)^4 / 4``, so
``K = 2 * (1/2) rho h / 4 * sum over the two face pairs of Cd(d/h) (d/2)^4``. About x this uses
``Cd(H/L)`` (the seed's CDL1 = 2.093) and ``Cd(W/L)`` (CDL2 = 2.646).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.errors import UserError
from auvjax.vehicle import Body, Drag, Thruster, Vehicle
from auvjax.vehicle_file import load_vehicle

__all__ = [
    "HullError",
    "ADDED_MASS_TABLE",
    "CYLINDER_DRAG_TABLE",
    "SEED_CA_SURGE",
    "SEED_CD",
    "SEED_FORE_CP_Z",
    "SEED_CB",
    "RHO",
    "G",
    "rectangle_added_mass_coefficient",
    "rectangular_cylinder_drag_coefficient",
    "section_added_mass",
    "added_mass",
    "drag_areas",
    "centres_of_pressure",
    "rotational_drag",
    "box_inertia",
    "HullCoefficients",
    "hull_coefficients",
    "Estimate",
    "estimate_vehicle",
]


class HullError(UserError):
    """An estimate input that cannot be used (non-positive size, CG outside the box, ...)."""


# --------------------------------------------------------------------------------------------
# The seed's tables and choices (model.md)

#: 2D added-mass coefficient Ca of a rectangle against a/b (Fossen, seed Fig. 8).
ADDED_MASS_TABLE = (
    (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0),
    (2.23, 1.98, 1.70, 1.51, 1.36, 1.21, 1.14),
)
#: 2D drag coefficient of a rectangular cylinder against its side ratio (White, seed Fig. 11).
CYLINDER_DRAG_TABLE = (
    (0.1, 0.4, 0.7, 1.2, 2.0, 2.5, 3.0, 6.0),
    (1.9, 2.3, 2.7, 2.1, 1.8, 1.4, 1.3, 0.9),
)

SEED_CA_SURGE = 2.0  # the seed's F, read off Fig. 8 for the surge section (table: 1.938)
SEED_CD = 1.07  # translational Cd of a cube (White), each axis
SEED_FORE_CP_Z = -0.0254  # fore-plane centre of pressure 1 in above the centre (z down) [m]
SEED_CB = (0.0, 0.0, -0.02)  # centre of buoyancy 2 cm above the centre [m] (model.md estimate)
RHO = 1000.0  # [kg/m^3], the seed's
G = 9.81  # [m/s^2]


def _interp(x, table):
    xp, fp = (jnp.asarray(t, dtype=jnp.result_type(x, float)) for t in table)
    return jnp.interp(x, xp, fp)  # holds fp[0] / fp[-1] outside [xp[0], xp[-1]]


def rectangle_added_mass_coefficient(a_over_b):
    """Ca of a rectangular 2D section against a/b (model.md table), linear, ends held.

    Args:
        a_over_b: half-width normal to the motion over half-width along it; any shape.
    """
    return _interp(a_over_b, ADDED_MASS_TABLE)


def rectangular_cylinder_drag_coefficient(ratio):
    """2D Cd of a rectangular cylinder against its side ratio (model.md table), linear, ends held.

    Args:
        ratio: the side ratio d/h of model.md's rotational-drag rule; any shape.
    """
    return _interp(ratio, CYLINDER_DRAG_TABLE)


def section_added_mass(normal, along, rho=RHO, ca=None):
    """Added mass per unit length of a rectangular 2D section, ``Ca rho pi (normal/2)^2`` [kg/m].

    Args:
        normal: the section's width normal to the motion, 2a [m].
        along: its width along the motion, 2b [m].
        rho: fluid density [kg/m^3].
        ca: the coefficient to use; None interpolates the table at a/b = normal/along.
    """
    if ca is None:
        ca = rectangle_added_mass_coefficient(normal / along)
    return ca * rho * jnp.pi * (normal / 2) ** 2


def _dims(dimensions):
    d = jnp.asarray(dimensions)
    d = d.astype(jnp.result_type(d, float))
    return d[0], d[1], d[2]


def added_mass(dimensions, rho=RHO, ca_surge: float | None = SEED_CA_SURGE) -> jax.Array:
    """Strip-theory added mass of a box: (X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot).

    See the module docstring for the strips (seed eqs. 12-13 and their analogues).

    Args:
        dimensions: (L, W, H) [m].
        rho: fluid density [kg/m^3].
        ca_surge: Ca of the x-z section in surge (a/b = H/L), used by X_udot and by N_rdot's
            ``W^3/12 A(H | L)`` strips. Default: the seed's F = 2.0 read off its chart;
            None: the table (1.938 for AUViking).

    Returns:
        Positive magnitudes [kg, kg, kg, kg m^2, kg m^2, kg m^2], shape (6,).
    """
    L, W, H = _dims(dimensions)
    A = lambda normal, along, ca=None: section_added_mass(normal, along, rho, ca)
    A_surge = A(H, L, ca_surge)
    X_udot = W * A_surge
    Y_vdot = L * A(H, W)
    Z_wdot = L * A(W, H)
    K_pdot = W**3 / 12 * A(L, H) + H**3 / 12 * A(L, W)
    M_qdot = L**3 / 12 * A(W, H) + H**3 / 12 * A(W, L)
    N_rdot = L**3 / 12 * A(H, W) + W**3 / 12 * A_surge
    return jnp.stack([X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot])


def drag_areas(dimensions) -> jax.Array:
    """Reference areas, the face normal to each axis: (W H, L H, L W) [m^2], shape (3,)."""
    L, W, H = _dims(dimensions)
    return jnp.stack([W * H, L * H, L * W])


def centres_of_pressure(dimensions, fore_cp_z=SEED_FORE_CP_Z, cg=(0.0, 0.0, 0.0)):
    """Where each translational drag force acts, relative to the CG [m].

    ``cp_pos[i]`` is the centre of the face that meets the flow when nu_i > 0 (the +i face),
    ``cp_neg[i]`` that of the -i face; the fore plane's (``cp_pos[0]``) is raised to
    ``fore_cp_z`` (the seed: 1 in above the centre).

    Args:
        dimensions: (L, W, H) [m].
        fore_cp_z: z of the fore-plane centre of pressure in box coordinates [m] (z down).
        cg: the CG in box coordinates [m], shape (3,).

    Returns:
        (cp_pos, cp_neg), each of shape (3, 3): row i for axis i.
    """
    L, W, H = _dims(dimensions)
    cg = jnp.asarray(cg, dtype=L.dtype)
    zero = jnp.zeros_like(L)
    fore_cp_z = jnp.asarray(fore_cp_z, dtype=L.dtype)
    cp_pos = jnp.stack(
        [
            jnp.stack([L / 2, zero, fore_cp_z]),
            jnp.stack([zero, W / 2, zero]),
            jnp.stack([zero, zero, H / 2]),
        ]
    )
    cp_neg = jnp.stack(
        [
            jnp.stack([-L / 2, zero, zero]),
            jnp.stack([zero, -W / 2, zero]),
            jnp.stack([zero, zero, -H / 2]),
        ]
    )
    return cp_pos - cg[None, :], cp_neg - cg[None, :]


def rotational_drag(dimensions, rho=RHO) -> jax.Array:
    """Rotational drag K_p, K_q, K_r of a box, M_i = -K_i w_i |w_i| (seed eq. 15) [N m s^2].

    For the axis along dimension h with the two perpendicular dimensions d1, d2:
    ``K = 2 * (1/2) rho h / 4 * (Cd(d1/h) (d1/2)^4 + Cd(d2/h) (d2/2)^4)`` (module docstring).

    Returns:
        Shape (3,).
    """
    L, W, H = _dims(dimensions)
    Cd = rectangular_cylinder_drag_coefficient

    def K(h, d1, d2):
        return 2 * 0.5 * rho * h / 4 * (Cd(d1 / h) * (d1 / 2) ** 4 + Cd(d2 / h) * (d2 / 2) ** 4)

    return jnp.stack([K(L, H, W), K(W, L, H), K(H, L, W)])


def box_inertia(dimensions, mass) -> jax.Array:
    """Inertia of a uniform box about its centre, body axes [kg m^2], shape (3, 3).

    ``diag(m (W^2 + H^2), m (L^2 + H^2), m (L^2 + W^2)) / 12``.
    """
    L, W, H = _dims(dimensions)
    return jnp.diag(jnp.stack([W**2 + H**2, L**2 + H**2, L**2 + W**2])) * mass / 12


class HullCoefficients(NamedTuple):
    """Every geometry-derived number of a vehicle file (differentiable in the dimensions)."""

    added_mass: jax.Array  # (6,)
    area: jax.Array  # (3,)
    cp_pos: jax.Array  # (3, 3), relative to the CG
    cp_neg: jax.Array  # (3, 3), relative to the CG
    rotational: jax.Array  # (3,)
    inertia: jax.Array  # (3, 3), uniform box


def hull_coefficients(
    dimensions,
    mass,
    rho=RHO,
    ca_surge: float | None = SEED_CA_SURGE,
    fore_cp_z=SEED_FORE_CP_Z,
    cg=(0.0, 0.0, 0.0),
) -> HullCoefficients:
    """All of the above for one box; pure ``jnp``, so ``jax.grad``/``jacfwd``/``vmap`` apply."""
    cp_pos, cp_neg = centres_of_pressure(dimensions, fore_cp_z, cg)
    return HullCoefficients(
        added_mass=added_mass(dimensions, rho, ca_surge),
        area=drag_areas(dimensions),
        cp_pos=cp_pos,
        cp_neg=cp_neg,
        rotational=rotational_drag(dimensions, rho),
        inertia=box_inertia(dimensions, mass),
    )


# --------------------------------------------------------------------------------------------
# A whole vehicle, with notes on where each number comes from


class Estimate(NamedTuple):
    """:func:`estimate_vehicle`'s result: the vehicle and where each of its numbers came from.

    Attributes:
        vehicle: the estimated :class:`~auvjax.vehicle.Vehicle`.
        provenance: ``{key path: how the number was obtained}``; the command that writes the
            vehicle file puts each note at the end of its key's line
            (:func:`~auvjax.vehicle_file.dump_vehicle`'s ``comments``).
    """

    vehicle: Vehicle
    provenance: dict[str, str]


class _Inputs(NamedTuple):
    """The estimate's inputs, checked and made numbers (box coordinates, SI units)."""

    dims: np.ndarray  # (3,) L, W, H
    mass: float
    rho: float
    g: float
    ca_surge: float | None
    cd: np.ndarray  # (3,)
    fore_cp_z: float
    cg: np.ndarray  # (3,)
    cb: np.ndarray  # (3,)
    inertia: np.ndarray | None  # (3, 3), or None for the uniform box
    buoyancy: float
    cg_given: bool
    cb_given: bool
    buoyancy_given: bool


def _vector(name: str, value, n: int, rule: str = "finite") -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise HullError(f"{name}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise HullError(f"{name}: expected {n} number{'s' if n > 1 else ''}, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise HullError(f"{name}: must be finite, got {_show(arr)}")
    if rule == "positive" and not np.all(arr > 0):
        raise HullError(f"{name}: must be > 0, got {_show(arr)}")
    if rule == "non-negative" and not np.all(arr >= 0):
        raise HullError(f"{name}: must be >= 0, got {_show(arr)}")
    return arr


def _show(arr) -> str:
    arr = np.asarray(arr).reshape(-1)
    return " ".join(f"{x:g}" for x in arr) if arr.size > 1 else f"{arr[0]:g}"


def _inertia(value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 3:
        arr = np.diag(arr.reshape(-1))
    elif arr.size == 9:
        arr = arr.reshape(3, 3)
    else:
        raise HullError(
            f"inertia: expected 3 numbers (Ixx Iyy Izz) or 9 (a 3x3 tensor), got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise HullError(f"inertia: must be finite, got {_show(arr)}")
    if not np.allclose(arr, arr.T, rtol=1e-9, atol=1e-12):
        raise HullError(f"inertia: must be symmetric, got {_show(arr)}")
    if not np.all(np.linalg.eigvalsh(arr) > 0):
        raise HullError(f"inertia: must be positive definite, got {_show(arr)}")
    return arr


def _f(x, digits: int = 4) -> str:
    return f"{float(x):.{digits}g}"


def _check(
    dimensions, mass, rho, g, ca_surge, cd, fore_cp_z, cg, cb, inertia, buoyancy
) -> _Inputs:
    """:func:`estimate_vehicle`'s arguments checked (HullError names the first bad one)."""
    L, W, H = _vector("dimensions (L W H)", dimensions, 3, "positive")
    (m,) = _vector("mass", mass, 1, "positive")
    (rho,) = _vector("rho", rho, 1, "positive")
    (g,) = _vector("g", g, 1, "positive")
    if ca_surge is not None:
        (ca_surge,) = _vector("ca_surge", ca_surge, 1, "positive")
    if np.ndim(cd) == 0 or np.size(cd) == 1:
        cd = np.repeat(np.asarray(cd, dtype=np.float64).reshape(-1), 3)
    cd_arr = _vector("cd", cd, 3, "non-negative")
    (fore_cp_z,) = _vector("fore_cp_z", fore_cp_z, 1)
    cg_given = cg is not None
    cg = _vector("cg", (0.0, 0.0, 0.0) if cg is None else cg, 3)
    half = np.array([L, W, H]) / 2
    if np.any(np.abs(cg) > half):
        raise HullError(f"cg: {_show(cg)} lies outside the box (half sizes {_show(half)})")
    cb_given = cb is not None
    cb = _vector("cb", SEED_CB if cb is None else cb, 3)
    if np.any(np.abs(cb) > half):
        default = "" if cb_given else " (the default 2 cm above the centre: give cb inside it)"
        raise HullError(
            f"cb: {_show(cb)} lies outside the box (half sizes {_show(half)}){default}"
        )
    if buoyancy is None:
        B = m * g
    else:
        (B,) = _vector("buoyancy", buoyancy, 1, "non-negative")
    I = None if inertia is None else _inertia(inertia)
    return _Inputs(
        dims=np.array([L, W, H]),
        mass=m,
        rho=rho,
        g=g,
        ca_surge=ca_surge,
        cd=cd_arr,
        fore_cp_z=fore_cp_z,
        cg=cg,
        cb=cb,
        inertia=I,
        buoyancy=B,
        cg_given=cg_given,
        cb_given=cb_given,
        buoyancy_given=buoyancy is not None,
    )


def _vehicle(inp: _Inputs, name: str, thrusters: tuple[Thruster, ...]) -> Vehicle:
    """The vehicle of checked inputs; ``thrusters`` already relative to the CG."""
    hc = hull_coefficients(inp.dims, inp.mass, inp.rho, inp.ca_surge, inp.fore_cp_z, inp.cg)
    I = hc.inertia if inp.inertia is None else jnp.asarray(inp.inertia)
    body = Body(
        mass=jnp.asarray(inp.mass),
        inertia=jnp.asarray(I),
        added_mass=hc.added_mass,
        buoyancy=jnp.asarray(inp.buoyancy),
        center_of_buoyancy=jnp.asarray(inp.cb - inp.cg),
        dimensions=jnp.asarray(inp.dims),
    )
    drag = Drag(
        cd=jnp.asarray(inp.cd),
        area=hc.area,
        cp_pos=hc.cp_pos,
        cp_neg=hc.cp_neg,
        rotational=hc.rotational,
    )
    return Vehicle(
        name=name,
        rho=jnp.asarray(inp.rho),
        g=jnp.asarray(inp.g),
        body=body,
        drag=drag,
        thrusters=thrusters,
    )


def _added_mass_note(inp: _Inputs) -> str:
    L, W, H = inp.dims
    Ca = lambda n, b: float(rectangle_added_mass_coefficient(n / b))
    ca_surge = inp.ca_surge
    ca_x = (
        "F = 2.0 (seed's chart)"
        if ca_surge is not None and ca_surge == SEED_CA_SURGE
        else f"Ca = {_f(ca_surge)} (given)"
        if ca_surge is not None
        else f"Ca(H/L={_f(H / L, 3)}) = {_f(Ca(H, L))}"
    )
    return (
        f"strip theory (model.md): X_udot {ca_x} x rho pi (H/2)^2 W; "
        f"Y_vdot Ca(H/W={_f(H / W, 3)})={_f(Ca(H, W))} over L; "
        f"Z_wdot Ca(W/H={_f(W / H, 3)})={_f(Ca(W, H))} over L; "
        "K_pdot M_qdot N_rdot parallel-axis strip sums, eq. (13)"
        + ("; N_rdot's surge strips use the surge Ca" if ca_surge is not None else "")
    )


def _rotational_note(inp: _Inputs) -> str:
    L, W, H = inp.dims
    Cd = lambda r: float(rectangular_cylinder_drag_coefficient(r))
    return (
        "seed eq. (15), 4 leading half faces, 2D Cd (White): "
        f"x Cd(H/L)={_f(Cd(H / L))} Cd(W/L)={_f(Cd(W / L))}; "
        f"y Cd(L/W)={_f(Cd(L / W))} Cd(H/W)={_f(Cd(H / W))}; "
        f"z Cd(L/H)={_f(Cd(L / H))} Cd(W/H)={_f(Cd(W / H))}"
    )


def _provenance(
    inp: _Inputs, thrusters: Sequence[Thruster], thrusters_source: str | None
) -> dict[str, str]:
    """``{key path: how the number was obtained}`` for a vehicle of these inputs."""
    at_cg = "" if not inp.cg_given else ", relative to the CG"
    notes = {
        "rho": "seed" if inp.rho == RHO else "given",
        "g": "model.md" if inp.g == G else "given",
        "body.mass": "given",
        "body.inertia": (
            "given (about the CG)"
            if inp.inertia is not None
            else "uniform box about its centre: m (W^2+H^2)/12, m (L^2+H^2)/12, m (L^2+W^2)/12"
            + (" (kept about the moved CG)" if inp.cg_given else "")
        ),
        "body.added_mass": _added_mass_note(inp),
        "body.buoyancy": "given" if inp.buoyancy_given else "neutral: B = m g",
        "body.center_of_buoyancy": (
            ("given" if inp.cb_given else "CB 2 cm above the box centre (model.md estimate)")
            + (", relative to the CG" if inp.cg_given else "")
        ),
        "body.dimensions": "L W H of the hull box (given)",
        "drag.cd": ("cube (White), seed" if np.all(inp.cd == SEED_CD) else "given"),
        "drag.area": "face normal to the flow: W H, L H, L W",
        "drag.cp_pos": (
            "face centres; fore plane "
            + (
                "1 in above the centre (seed)"
                if inp.fore_cp_z == SEED_FORE_CP_Z
                else f"z = {_f(inp.fore_cp_z)} m (given)"
            )
            + at_cg
        ),
        "drag.cp_neg": "face centres" + at_cg,
        "drag.rotational": _rotational_note(inp),
    }
    if thrusters_source:
        for t in thrusters:
            notes[f"thrusters.{t.name}.name"] = thrusters_source
            if inp.cg_given:
                notes[f"thrusters.{t.name}.position"] = "relative to the CG"
    return {k: v for k, v in notes.items() if v}


def _thrusters_about_cg(thrusters, source: str | None, cg) -> tuple[tuple, str | None]:
    """The thrusters (default AUViking's) with their box-coordinate positions made relative to
    the CG, and where they came from (for the provenance notes).

    Raises:
        HullError: no thruster.
    """
    if thrusters is None:
        thrusters = load_vehicle("auviking").thrusters
        source = "the AUViking thrusters (shipped auviking.toml)"
    thrusters = tuple(
        dataclasses.replace(t, position=jnp.asarray(t.position) - jnp.asarray(cg))
        for t in thrusters
    )
    if not thrusters:
        raise HullError("thrusters: at least one thruster is needed")
    return thrusters, source


def estimate_vehicle(
    dimensions: Sequence[float],
    mass: float,
    *,
    name: str = "estimate",
    rho: float = RHO,
    g: float = G,
    ca_surge: float | None = SEED_CA_SURGE,
    cd: float | Sequence[float] = SEED_CD,
    fore_cp_z: float = SEED_FORE_CP_Z,
    cg: Sequence[float] | None = None,
    cb: Sequence[float] | None = None,
    inertia=None,
    buoyancy: float | None = None,
    thrusters: Sequence[Thruster] | None = None,
    thrusters_source: str | None = None,
) -> Estimate:
    """A complete vehicle from a box and a mass, with the seed's choices as defaults.

    Args:
        dimensions: (L, W, H) of the hull box [m], each > 0.
        mass: m [kg], > 0 (a measured mass, or the design's).
        name: the vehicle's name.
        rho, g: fluid density [kg/m^3] and gravity [m/s^2].
        ca_surge: Ca of the surge section (X_udot and N_rdot's surge strips); default the
            seed's 2.0, None for the table's value.
        cd: translational drag coefficient, one for all axes or three (default 1.07, cube).
        fore_cp_z: z of the fore-plane centre of pressure in box coordinates [m] (default
            -0.0254: 1 in above the centre; the seed's variant is -0.0508).
        cg: CG in box coordinates [m] (default the centre); must lie inside the box. Every
            position in the result is relative to it. The inertia estimate does not move with
            it (see ``inertia``); added mass and rotational drag are about the box's axes and
            stay as they are (the model has no off-diagonal terms that a shift would create).
        cb: centre of buoyancy in box coordinates [m] (default 2 cm above the centre, model.md).
        inertia: measured inertia about the CG [kg m^2], 3 numbers (diagonal) or a 3x3
            tensor. Default: the uniform box about its centre, used as the estimate about the
            CG even when ``cg`` is moved (a moved CG means a non-uniform body, whose inertia a
            box cannot tell; give the measured one).
        buoyancy: B [N] (default m g, neutral).
        thrusters: the thrusters, positions in box coordinates (default AUViking's, from the
            shipped vehicle file); their positions are shifted to be relative to the CG.
        thrusters_source: where ``thrusters`` came from, for the provenance notes.

    Returns:
        The vehicle and its provenance, ``{key path: note}`` (the ``comments`` a command gives
        :func:`~auvjax.vehicle_file.dump_vehicle`).

    Raises:
        HullError: a non-positive or non-finite size, mass, rho, g, ca_surge, a negative cd or
            buoyancy, a CG outside the box, an inertia that is not symmetric positive definite.
    """
    inp = _check(dimensions, mass, rho, g, ca_surge, cd, fore_cp_z, cg, cb, inertia, buoyancy)
    thrusters, thrusters_source = _thrusters_about_cg(thrusters, thrusters_source, inp.cg)
    vehicle = _vehicle(inp, name, thrusters)
    return Estimate(vehicle, _provenance(inp, thrusters, thrusters_source))

"""Vehicle parameters: the frozen pytree types, with each coefficient's shape and sign rule.

Conventions (``shared/reference/model.md``, ``formats.md``): SI units, body frame at the CG with
x forward, y starboard, z down. Every coefficient is an array leaf so that any of them can be
differentiated, fitted or vmapped over; only the names (vehicle and thrusters) are static.

A leaf may carry trailing batch axes (``drag.cd`` of shape ``(3, B)``): the dynamics index
components from the front, so a "batch-last" vehicle runs B variants at once
(see :func:`auvjax.fields.batch_vehicle`).

Each coefficient field carries its schema shape and sign rule as dataclass metadata
(:func:`coefficient`), the one place the vehicle file's rules are written: the reader and
writer (:mod:`auvjax.vehicle_file`) and the field paths (:mod:`auvjax.fields`) read them from
there. An optional coefficient defaults to None: the file has no such key (model.md: no such
term).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from auvjax.errors import UserError

__all__ = [
    "Body",
    "Drag",
    "Instruments",
    "Thruster",
    "Vehicle",
    "VehicleError",
    "ATTITUDES",
    "POSITIVE",
    "NON_NEGATIVE",
    "ANY",
    "INERTIA",
    "DIRECTION",
    "FRACTION",
    "coefficient",
    "coefficient_fields",
    "spec",
]


class VehicleError(UserError):
    """A vehicle file or field path that cannot be used; the message names file and key."""


# Sign rules of the coefficients (formats.md); the values are the words error messages use.
POSITIVE = "positive"  # > 0
NON_NEGATIVE = "non-negative"  # >= 0
ANY = "any"
INERTIA = "inertia"  # symmetric, positive definite, a rigid body's principal moments
DIRECTION = "direction"  # non-zero length (normalised on load)
FRACTION = "fraction"  # in [0, 1)
ATTITUDES = ("euler", "mrp")


def _static(**kwargs):
    return field(metadata=dict(static=True), **kwargs)


def coefficient(shape: tuple[int, ...], rule: str, optional: bool = False, **file):
    """A coefficient field: an array leaf of schema ``shape`` with its sign ``rule``.

    Args:
        optional: the file may leave it out; then it is None.
        file: further metadata for the reader: ``group`` (an optional thruster group: present
            when any of its keys is) and ``fill`` (the value of a group's missing key: a
            number, or the name of the forward key it repeats).
    """
    metadata = dict(shape=tuple(shape), rule=rule, optional=optional, **file)
    if optional:
        return field(default=None, metadata=metadata)
    return field(metadata=metadata)


def coefficient_fields(cls) -> tuple[dataclasses.Field, ...]:
    """The coefficient fields of a parameter class (or instance), in file order."""
    return tuple(f for f in dataclasses.fields(cls) if "shape" in f.metadata)


def spec(f: dataclasses.Field) -> tuple[tuple[int, ...], str]:
    """(schema shape, sign rule) of a coefficient field."""
    return f.metadata["shape"], f.metadata["rule"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True, kw_only=True)
class Body:
    """Rigid body and hydrostatics.

    Attributes:
        mass: m [kg], shape ().
        inertia: I about the CG in body axes [kg m^2], shape (3, 3).
        added_mass: magnitudes (X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot)
            [kg, kg, kg, kg m^2, kg m^2, kg m^2], shape (6,).
        buoyancy: B [N], shape ().
        center_of_buoyancy: r_B from the CG [m], shape (3,).
        dimensions: L, W, H of the hull box [m], shape (3,) (used by hull estimates only).
    """

    mass: jax.Array = coefficient((), POSITIVE)
    inertia: jax.Array = coefficient((3, 3), INERTIA)
    added_mass: jax.Array = coefficient((6,), NON_NEGATIVE)
    buoyancy: jax.Array = coefficient((), NON_NEGATIVE)
    center_of_buoyancy: jax.Array = coefficient((3,), ANY)
    dimensions: jax.Array = coefficient((3,), POSITIVE)


@jax.tree_util.register_dataclass
@dataclass(frozen=True, kw_only=True)
class Drag:
    """Translational (seed eq. 14) and rotational (eq. 15) drag.

    Attributes:
        cd: drag coefficients per body axis, shape (3,).
        area: reference areas A_i, the face normal to axis i [m^2], shape (3,).
        cp_pos: cp_pos[i] is where F_i acts when nu_i > 0 [m from the CG], shape (3, 3).
        cp_neg: cp_neg[i] is where F_i acts when nu_i < 0, shape (3, 3).
        rotational: K_p, K_q, K_r in M_i = -K_i w_i |w_i| [N m s^2], shape (3,).
        linear: optional linear damping X_u, Y_v, Z_w in F_i = -X_u nu_i at the CG [N s/m],
            shape (3,); None (no term, model.md) when the file has none.
        rotational_linear: optional K_p, M_q, N_r in M_i = -K_i w_i [N m s], shape (3,);
            None when absent.
    """

    cd: jax.Array = coefficient((3,), NON_NEGATIVE)
    area: jax.Array = coefficient((3,), POSITIVE)
    cp_pos: jax.Array = coefficient((3, 3), ANY)
    cp_neg: jax.Array = coefficient((3, 3), ANY)
    rotational: jax.Array = coefficient((3,), NON_NEGATIVE)
    # Optional [drag] keys (README "Model options"): absent means no such term (model.md).
    linear: jax.Array = coefficient((3,), NON_NEGATIVE, optional=True)
    rotational_linear: jax.Array = coefficient((3,), NON_NEGATIVE, optional=True)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Instruments:
    """Where the instruments sit on the hull (optional ``[instruments]`` table), for the
    observation model of fits (``identification``): what a gyro, an accelerometer and a
    pressure sensor read.

    Attributes:
        imu_position: the accelerometer's position from the CG, body axes [m], shape (3,).
        imu_rotation: Bryant angles (roll, pitch, yaw) of the IMU's axes relative to the body
            axes [rad], shape (3,): the IMU reads R_imu^T times the body-axis vector.
        depth_position: the pressure sensor's position from the CG, body axes [m], shape (3,).
        gyro_bias, accel_bias: optional constant offsets of the gyro [rad/s] and the
            accelerometer [m/s^2] readings, IMU axes, shape (3,) (a sensor's own, the same in
            every log; a fit may free them); None: unknown (a prediction estimates them).
        depth_offset: optional constant offset of the pressure sensor's depth [m], shape ().
        time_offset: how much later than the commands the measurements are stamped [s]
            (static: where each sample reads the simulation, not a fitted field).
    """

    # The file may leave out any key of the table: a missing position is at the CG, a missing
    # rotation aligned (``fill``); a missing bias is None, unknown, not 0.
    imu_position: jax.Array = coefficient((3,), ANY, fill=0.0)
    imu_rotation: jax.Array = coefficient((3,), ANY, fill=0.0)
    depth_position: jax.Array = coefficient((3,), ANY, fill=0.0)
    gyro_bias: jax.Array = coefficient((3,), ANY, optional=True)
    accel_bias: jax.Array = coefficient((3,), ANY, optional=True)
    depth_offset: jax.Array = coefficient((), ANY, optional=True)
    time_offset: float = _static(default=0.0)


def _reverse(forward: str):
    """An optional reverse blade-map coefficient; a missing one repeats the ``forward`` key."""
    return coefficient((), NON_NEGATIVE, optional=True, group="reverse", fill=forward)


def _esc(rule: str, fill: float, group: str = "esc"):
    """An optional ESC key of ``group``; a missing one (the group present) is ``fill``."""
    return coefficient((), rule, optional=True, group=group, fill=fill)


@jax.tree_util.register_dataclass
@dataclass(frozen=True, kw_only=True)
class Thruster:
    """One Healey four-quadrant thruster (seed eqs. 18-34).

    Attributes:
        name: static label (``port``); used in field paths.
        position: r_k from the CG [m], shape (3,).
        direction: unit d_k, thrust acts along +d_k, shape (3,). Normalised on load.
        K1: back-emf coefficient [1/s]; K2: voltage gain [rad/(V s^2)]; Kh: 1/J [1/(kg m^2)].
        radius: propeller R [m]; pitch: p [rad].
        duct_area: A [m^2]; duct_length: L [m].
        gamma, dbeta: duct coefficients, K3 = rho A L gamma, K4 = rho A dbeta.
        cl_max, cd_max: peak lift and drag coefficients of the blade map.
    """

    name: str = _static()
    position: jax.Array = coefficient((3,), ANY)
    direction: jax.Array = coefficient((3,), DIRECTION)
    K1: jax.Array = coefficient((), POSITIVE)
    K2: jax.Array = coefficient((), POSITIVE)
    Kh: jax.Array = coefficient((), POSITIVE)
    radius: jax.Array = coefficient((), POSITIVE)
    pitch: jax.Array = coefficient((), ANY)
    duct_area: jax.Array = coefficient((), POSITIVE)
    duct_length: jax.Array = coefficient((), POSITIVE)
    gamma: jax.Array = coefficient((), POSITIVE)
    dbeta: jax.Array = coefficient((), NON_NEGATIVE)
    cl_max: jax.Array = coefficient((), NON_NEGATIVE)
    cd_max: jax.Array = coefficient((), NON_NEGATIVE)
    # Optional keys (README "Thruster options"), in groups: a group is present when any of its
    # keys is, and its missing keys take their ``fill``. Files without them mean exactly what
    # they meant before (model.md's symmetric map, voltage inputs).
    cl_max_reverse: jax.Array = _reverse("cl_max")  # CLmax when the propeller turns backwards
    cd_max_reverse: jax.Array = _reverse("cd_max")
    esc_neutral: jax.Array = _esc(ANY, 1500.0)  # pulse width of zero output [us]
    esc_span: jax.Array = _esc(POSITIVE, 400.0)  # pulse width from neutral to full output [us]
    # +- pulse width around neutral with no output [us]
    esc_deadband: jax.Array = _esc(NON_NEGATIVE, 0.0)
    esc_min_duty: jax.Array = _esc(FRACTION, 0.0)  # duty just outside the dead band, in [0, 1)
    # supply current of a running ESC + motor at no load [A]
    esc_idle_current: jax.Array = _esc(NON_NEGATIVE, 0.0)
    # raw command x supply the motor starts at [V], and where that raw command starts [us]
    # (auvjax.esc)
    esc_start_voltage: jax.Array = _esc(NON_NEGATIVE, 0.0, "esc_start")
    esc_start_deadband: jax.Array = _esc(NON_NEGATIVE, 0.0, "esc_start")

    @property
    def asymmetric(self) -> bool:
        """Whether the blade map has its own reverse coefficients (static)."""
        return self.cl_max_reverse is not None

    @property
    def has_esc(self) -> bool:
        """Whether the thruster is driven through an ESC (static)."""
        return self.esc_deadband is not None


@jax.tree_util.register_dataclass
@dataclass(frozen=True, kw_only=True)
class Vehicle:
    """A whole vehicle: fluid, body, drag and an ordered tuple of thrusters (state order).

    Optional parts (None, or the default, when the file has none): ``attitude``, the state's
    attitude chart (static: ``euler``, model.md's Bryant angles, or ``mrp``, see
    :mod:`auvjax.attitude`); ``supply``, the battery voltage [V] that ESC-driven thrusters
    switch (pulse-width commands become motor voltages through it, :mod:`auvjax.esc`);
    ``instruments``, where the sensors sit (:class:`Instruments`).
    """

    name: str = _static()
    rho: jax.Array = coefficient((), POSITIVE)
    g: jax.Array = coefficient((), POSITIVE)
    body: Body
    drag: Drag
    thrusters: tuple[Thruster, ...] = ()
    attitude: str = _static(default="euler")
    supply: jax.Array = coefficient((), POSITIVE, optional=True)
    instruments: Instruments | None = None

    @property
    def n_thrusters(self) -> int:
        return len(self.thrusters)

    @property
    def thruster_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.thrusters)

    def astype(self, dtype) -> Vehicle:
        """The same vehicle with every leaf cast to ``dtype`` (e.g. float32 for speed)."""
        return jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), self)

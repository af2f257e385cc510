"""How a fit simulates and compares its logs: :class:`Settings`, its shorthands and checks.

The options of :class:`~identification.objective.FitProblem` (the RK4 step, interpolation
between steps, the pieces and shooting segments logs are cut into, free initial states,
fitted biases, the measurements' time offset, workers), the shorthands for free initial
states (:func:`expand_state_names`) and bias channels (:func:`expand_bias`, their units
:data:`BIAS_SCALES`), and :class:`FitSetupError`, raised for options that do not fit the logs
or the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass

from auvjax import state as st
from auvjax.errors import UserError

__all__ = [
    "Settings",
    "FitSetupError",
    "STATE_GROUPS",
    "BIAS_SCALES",
    "expand_state_names",
    "expand_bias",
]


class FitSetupError(UserError):
    """Options that do not fit the logs or the vehicle (bad dt, unknown state name, ...)."""


@dataclass(frozen=True)
class Settings:
    """How the logs are simulated and compared.

    Attributes:
        dt: RK4 step [s].
        interpolation: ``cubic`` or ``linear``, for samples between steps.
        piece: length of the pieces logs are cut into [s] (single shooting).
        segment: multiple-shooting segment length [s]; None for single shooting.
        free_initial: state element names (``auvjax.state.names``) or shorthands (``all``,
            ``pose``, ``velocities``, ``body``, ``thrusters``, ``none``; ``auto``, the
            default, is ``body``) whose initial values are fitted in every log; the rest come
            from the first samples (0 where not measured).
        initial_window: a channel's sample within this many seconds of a start gives its
            value there (interpolated between samples on either side) [s].
        continuity: std of a continuity residual, as a fraction of the element's typical
            magnitude (:data:`identification.models.STATE_SCALES`).
        checkpoint: rematerialise each RK4 step in reverse mode (BFGS with reverse gradients).
        max_stride_time: longest interval between kept states [s] (plots use them).
        stage_loop: RK4's stages as a loop (much less to compile) or unrolled; the same
            method (:func:`auvjax.rollouts.fixed_step_rollout`).
        method: the free-swimming logs' integrator, ``rk4`` or ``imex``
            (:func:`auvjax.integrate.rollout`; bench logs always RK4).
        bias: channels (of :data:`BIAS_SCALES`) whose per-log constant offset is fitted
            (``p q r ax ay az depth``), in every log that measures them.
        time_offset: how much later than the commands the measurements are stamped [s];
            None (the default): the vehicle's ``[instruments] time_offset``, else 0.
        workers: the logs of one kind are split into up to this many groups, balanced by
            duration, whose simulations and Jacobians run in as many threads (XLA:CPU runs
            one compiled loop on one core): about that many times faster per iteration on
            as many cores, at one compile per group (compiled in parallel too); 1 (the
            default) keeps each kind's logs in one group.
    """

    dt: float = 2e-3
    interpolation: str = "cubic"
    piece: float = 5.0
    segment: float | None = None
    free_initial: tuple = ("auto",)
    initial_window: float = 0.25
    continuity: float = 1e-4
    checkpoint: bool = True
    max_stride_time: float = 0.02
    stage_loop: bool = True
    method: str = "rk4"
    bias: tuple = ()
    time_offset: float | None = None
    workers: int = 1


# The unit of a fitted bias's entry in the parameter vector, per channel (its channel's unit).
BIAS_SCALES = {"p": 0.01, "q": 0.01, "r": 0.01, "ax": 0.1, "ay": 0.1, "az": 0.1, "depth": 0.01}


# Shorthands for groups of state elements (free initial states).
STATE_GROUPS = {
    "pose": ("x", "y", "z", "phi", "theta", "psi"),
    "velocities": ("xdot", "ydot", "zdot", "phidot", "thetadot", "psidot"),
    "body": ("x", "y", "z", "phi", "theta", "psi",
             "xdot", "ydot", "zdot", "phidot", "thetadot", "psidot"),
}
# The default: a free-swimming log's pose and velocities at its start are fitted (taken from
# its noisy first samples instead, a 1 mrad pitch or 1 cm/s heave error starts a motion that
# the fit then blames on the coefficients); the thruster states settle within tens of ms.
STATE_GROUPS["auto"] = STATE_GROUPS["body"]
STATE_GROUPS["none"] = ()


def expand_state_names(names, n_thrusters: int, chart: str = "euler") -> tuple:
    """Element names from names and shorthands (``all``, ``pose``, ``velocities``, ``body``,
    ``thrusters``), checked against the state of a vehicle with n thrusters (its attitude
    chart's names: ``pose`` is the position and the angle slots, ``velocities`` the velocity
    and the rate slots)."""
    known = st.names(n_thrusters, chart)
    body = known[:st.BODY]
    groups = {"pose": body[6:12], "velocities": body[0:6], "body": body[6:12] + body[0:6],
              "auto": body[6:12] + body[0:6], "none": []}
    out = []
    for name in names:
        if name == "all":
            out += known
        elif name == "thrusters":
            out += [name for name in known if name not in body]  # the thrusters
        elif name in groups:
            out += list(groups[name])
        elif name in known:
            out.append(name)
        else:
            raise FitSetupError(
                f"free initial state {name!r}: unknown (use auto, none, all, pose, velocities, "
                f"body, thrusters or one of {', '.join(known)})"
            )
    return tuple(dict.fromkeys(out))


def expand_bias(names) -> tuple:
    """The bias channels from names and shorthands (``gyro`` = p q r, ``accelerometer`` =
    ax ay az, ``imu`` = both, ``none``), checked against :data:`BIAS_SCALES`."""
    short = {"gyro": ("p", "q", "r"), "accelerometer": ("ax", "ay", "az"),
             "imu": ("p", "q", "r", "ax", "ay", "az"), "none": ()}
    out = []
    for name in names:
        name = name.strip()
        if name in short:
            out += short[name]
        elif name in BIAS_SCALES:
            out.append(name)
        elif name:
            raise FitSetupError(f"bias {name!r}: not a channel with a bias (use gyro, "
                                f"accelerometer, imu, none or one of {', '.join(BIAS_SCALES)})")
    return tuple(dict.fromkeys(out))

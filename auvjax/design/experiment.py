"""Optimal tank-test inputs: thruster voltages chosen for the most information per run.

The design problem (issue 13): R runs of fixed length, each from rest at a start point in a
tank; each thruster's voltage is piecewise linear on a knot grid (0 V at t = 0, |V| <= vmax);
the logs are sampled by a sensor suite (:mod:`identification.sensors`). The information of
the free coefficients is the Gauss-Newton (Fisher) information of the weighted residuals that
``auvjax fit`` minimises, in the fitted variables (log of each coefficient: the information's
inverse is the relative covariance), with each run's initial pose and velocities free as
nuisance (marginalised: the Schur complement), the same as :func:`auvjax.design.planning.predict`
computes from simulated logs. Everything here is traceable: the criterion is differentiable in
the knots (reverse mode over the forward-mode sensitivities), and the optimiser is gradient
descent (Adam) with a batched multistart over random designs: white noise on the knots and
designs that rock the vehicle at its roll and pitch frequencies (the restoring moment's), which
roll and pitch damping need and white noise rarely gives.

Criteria: ``D`` (log det of the information, maximised), ``A`` (trace of the relative
covariance, minimised), ``worst`` (the largest relative standard error, as a smooth maximum).
Constraints, on the predicted path at the planning values and, with ``robust``, at coefficient
values drawn around them: the vehicle inside the tank's box less a margin (and within a
depth range if given), |roll| and |pitch| below a limit; enforced by a quadratic penalty
that grows until they hold. With a final rest (``InputGrid.rest``), the last seconds of
every run at 0 V and the run at rest at its end: each trial design's last free knots are
corrected by Levenberg-Marquardt on the end state (:meth:`DesignObjective.settle`, a
projection, not differentiated), so that the criterion compares designs that can be
stopped, and a light penalty holds what the correction leaves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import integrate, timegrid
from auvjax import state as st
from auvjax.errors import UserError
from auvjax.vehicle import Vehicle
from identification.models import FreeModel
from identification.parameters import ParameterSpace
from identification.sensors import Sensor, expand_sensors
from identification.statistics import correlation, covariance

__all__ = ["Tank", "InputGrid", "ExperimentModel", "PlanSettings", "PlanResult", "parse_tank",
           "optimize_inputs", "criterion_value", "relative_std_errors", "path_margins",
           "coefficient_draws", "DesignObjective", "modal_frequencies", "verdict_excess",
           "violation", "constraint_penalty", "end_rest_penalty", "not_at_rest"]

CRITERIA = ("D", "A", "worst")
NUISANCE = ("x", "y", "z", "phi", "theta", "psi",
            "xdot", "ydot", "zdot", "phidot", "thetadot", "psidot")


@dataclass(frozen=True)
class Tank:
    """A tank as a box, and where each run starts in it.

    Coordinates (the vehicle's inertial frame, model.md: x forward along the tank's length,
    y to starboard across it, z down): the tank spans 0..length, 0..width, 0..depth (z = 0 the
    surface); every run starts at ``start`` at rest, heading along +x.

    Attributes:
        length, width, depth: [m].
        start: (x, y, z) of the start point [m]; default the tank's centre.
        margin: the distance the predicted path keeps from every wall, the floor and the
            surface [m].
        depth_range: (shallowest, deepest) depth [m] the CG keeps to besides (``--depth``:
            a camera's field, a tether, a sensor that must stay submerged); None: the floor and
            the surface less the margin only.
    """

    length: float
    width: float
    depth: float
    start: tuple | None = None
    margin: float = 0.5
    depth_range: tuple | None = None

    def start_point(self) -> tuple[float, float, float]:
        if self.start is not None:
            return tuple(float(s) for s in self.start)
        return (0.5 * self.length, 0.5 * self.width, 0.5 * self.depth)

    def box(self) -> np.ndarray:
        """(3, 2): the allowed displacement from the start point, (lo, hi) per axis [m]."""
        s = self.start_point()
        size = (self.length, self.width, self.depth)
        box = np.array([[self.margin - s[i], size[i] - self.margin - s[i]] for i in range(3)])
        if self.depth_range is not None:
            box[2] = (max(box[2, 0], self.depth_range[0] - s[2]),
                      min(box[2, 1], self.depth_range[1] - s[2]))
        return box

    def check(self) -> None:
        for name in ("length", "width", "depth"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= TANK_MAX_M):
                raise UserError(f"--tank: {name} must be a positive number of metres, at most "
                                f"{TANK_MAX_M:g} (a tank, a lake's test area), got {v!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise UserError(f"--tank-margin must be >= 0, got {self.margin!r}")
        if self.depth_range is not None:
            d0, d1 = self.depth_range
            if not (math.isfinite(d0) and math.isfinite(d1) and 0 <= d0 < d1 <= self.depth):
                raise UserError(f"--depth {d0:g},{d1:g}: need 0 <= shallowest < deepest <= the "
                                f"tank's depth {self.depth:g} m")
            z = self.start_point()[2]
            if not d0 < z < d1:
                raise UserError(f"--depth {d0:g},{d1:g}: the start depth {z:g} m is outside "
                                "it (--start X,Y,Z)")
        lo, hi = self.box().T
        if np.any(lo >= 0) or np.any(hi <= 0):
            s = self.start_point()
            raise UserError(f"--start {s[0]:g},{s[1]:g},{s[2]:g}: closer than the margin "
                            f"{self.margin:g} m to a wall, the floor or the surface of the "
                            f"{self.length:g} x {self.width:g} x {self.depth:g} m tank")


TANK_MAX_M = 1e5  # the largest tank side [m]: 100 km, any test area (1e308 is a typo)


def _numbers(text: str, sep: str, n: int) -> tuple | None:
    """``n`` numbers separated by ``sep``, or None if the text is not that."""
    try:
        out = tuple(float(p) for p in text.split(sep))
    except ValueError:
        return None
    return out if len(out) == n else None


def parse_tank(text: str, start: str | None = None, margin: float = 0.5,
               depth: str | None = None) -> Tank:
    """``LxWxD`` (metres), an optional ``X,Y,Z`` start point and an optional ``MIN,MAX`` depth
    range -> :class:`Tank` (checked)."""
    dims = _numbers(text.lower().replace(" ", ""), "x", 3)
    if dims is None:
        raise UserError(f"--tank {text!r}: expected LENGTHxWIDTHxDEPTH in metres, e.g. 20x8x4")
    st_pt = None if start is None else _numbers(start, ",", 3)
    if start is not None and (st_pt is None or not all(math.isfinite(v) for v in st_pt)):
        raise UserError(f"--start {start!r}: expected X,Y,Z in metres")
    rng = None if depth is None else _numbers(depth, ",", 2)
    if depth is not None and rng is None:
        raise UserError(f"--depth {depth!r}: expected SHALLOWEST,DEEPEST in metres, e.g. 1,3")
    tank = Tank(*dims, start=st_pt, margin=float(margin), depth_range=rng)
    tank.check()
    return tank


@dataclass(frozen=True)
class InputGrid:
    """Piecewise-linear voltages on a knot grid: knots at 0, h, 2h, ..., duration.

    The voltage at t = 0 is 0 (every run starts at rest); the others are free within
    [-vmax, vmax] through V = vmax tanh(a) (a unconstrained), except those of the last ``rest``
    seconds, which are 0 (the run ends with the thrusters off; ``--rest``).
    """

    duration: float
    knot_dt: float
    vmax: float
    n_thrusters: int
    rest: float = 0.0

    @property
    def times(self) -> np.ndarray:
        n = int(round(self.duration / self.knot_dt))
        return np.linspace(0.0, self.duration, n + 1)

    @property
    def n_knots(self) -> int:
        return len(self.times)

    @property
    def free_knots(self) -> np.ndarray:
        """(K,) True at the knots whose voltage is free: not t = 0, not in the final rest."""
        t = self.times
        if not self.rest > 0:
            return t > 0
        return (t > 0) & (t < self.duration - self.rest - 1e-9 * self.duration)

    def check(self) -> None:
        if not (math.isfinite(self.knot_dt) and self.knot_dt > 0):
            raise UserError(f"--knot-dt must be a positive number of seconds, got "
                            f"{self.knot_dt!r}")
        if not (math.isfinite(self.duration) and 0 < self.duration / 0.01 < timegrid.MAX_STEPS):
            raise UserError(f"--duration {self.duration:g} s: must be a positive number of "
                            f"seconds, not more than {timegrid.MAX_STEPS:.0e} of the planner's "
                            "0.01 s steps")
        n = self.duration / self.knot_dt
        if not (abs(n - round(n)) < 1e-9 * max(n, 1) and round(n) >= 1):
            raise UserError(f"--knot-dt {self.knot_dt:g} s does not divide the run's "
                            f"{self.duration:g} s into a whole number of intervals")
        if not (math.isfinite(self.vmax) and self.vmax > 0):
            raise UserError(f"--vmax must be a positive voltage, got {self.vmax!r}")
        k = self.rest / self.knot_dt
        # a free knot needs duration - rest > knot_dt (a knot strictly inside)
        if not (math.isfinite(self.rest) and 0 <= self.rest < self.duration - self.knot_dt
                - 1e-9 * self.duration and abs(k - round(k)) < 1e-9 * max(k, 1)):
            raise UserError(f"--rest {self.rest:g} s: must be a whole number of --knot-dt "
                            f"({self.knot_dt:g} s) intervals, >= 0 and leaving at least one "
                            f"free knot in the {self.duration:g} s run")

    def volts(self, a):
        """Knot voltages (K, n) from the free values a (K - 1, n)."""
        v = self.vmax * jnp.tanh(a)
        if self.rest > 0:
            v = v * jnp.asarray(self.free_knots[1:], v.dtype)[:, None]
        return jnp.concatenate([jnp.zeros((1, self.n_thrusters), v.dtype), v], axis=0)

    def interpolation(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Matrices (N + 1, K) and (N, K) giving the voltages at every step's start and middle
        from the knot voltages (linear interpolation is linear in the knot values)."""
        n_steps = int(round(self.duration / dt))
        eye = np.eye(self.n_knots)
        tk = self.times
        i = np.arange(n_steps + 1, dtype=np.float64)

        def at(t):
            return np.stack([np.interp(t, tk, eye[j]) for j in range(self.n_knots)], axis=1)

        return at(i * dt), at((i[:-1] + 0.5) * dt)

    def breakpoints(self, v_knots, digits: int = 3) -> dict[int, tuple]:
        """{thruster number (1-based): ((t, V), ...)} for a scenario, voltages rounded to
        ``digits`` decimals (mV: what a thruster driver resolves)."""
        v = np.round(np.asarray(v_knots, np.float64), digits)
        return {k + 1: tuple((float(t), float(v[j, k])) for j, t in enumerate(self.times))
                for k in range(self.n_thrusters)}


@dataclass
class ExperimentModel:
    """The traceable pieces of the design problem for one vehicle, suite and free set.

    ``information(a_run)`` gives one run's marginalised information (P, P) and its path;
    every function here is built once and reused (compiled on first call).
    """

    vehicle: Vehicle
    free: object
    suite: Mapping[str, Sensor]
    grid: InputGrid
    dt: float = 0.01
    tie: object = None
    space: ParameterSpace = field(init=False)

    def __post_init__(self):
        self.space = ParameterSpace(self.vehicle, self.free, tie=self.tie)
        n = self.vehicle.n_thrusters
        self.model = FreeModel(self.vehicle)
        sensors = expand_sensors(self.suite, range(n))
        avail = set(self.model.channels_available())
        self.channels = [c for c in sensors if c in avail]
        unknown = [c for c in sensors if c not in avail]
        if unknown:
            raise UserError(f"--sensors: channel(s) {', '.join(unknown)} cannot be predicted "
                            "for a free run")
        if not self.grid.knot_dt >= self.dt * (1 - 1e-9):
            raise UserError(f"--knot-dt {self.grid.knot_dt:g} s: must be at least the planner's "
                            f"step, {self.dt:g} s")
        steps = int(round(self.duration / self.dt))
        self.n_steps = steps
        # weights (C, T): 1/sigma at the samples each sensor takes, 0 elsewhere
        t = np.arange(steps + 1) * self.dt
        w = np.zeros((len(self.channels), steps + 1))
        for i, c in enumerate(self.channels):
            stride = 1.0 / (sensors[c].rate * self.dt)  # steps between two samples
            if abs(stride - round(stride)) > 1e-9 or round(stride) < 1:
                raise UserError(f"--sensors: {c} at {sensors[c].rate:g} Hz is not sampled on "
                                f"the {self.dt:g} s step")
            w[i, ::round(stride)] = 1.0 / sensors[c].noise
        self.weights = jnp.asarray(w)
        self.times = t
        W_full, W_half = self.grid.interpolation(self.dt)
        self.W_full, self.W_half = jnp.asarray(W_full), jnp.asarray(W_half)
        names = st.names(n)
        self.nuisance_index = np.array([names.index(q) for q in NUISANCE])
        self.x_rest = jnp.zeros(st.size(n))
        self.theta0 = jnp.asarray(self.space.theta0())

    @property
    def duration(self) -> float:
        return self.grid.duration

    def _rollout(self, veh, x0, v_knots):
        """States (T, S) and step-start voltages of one run from its knot voltages. No
        checkpointing: the reverse pass keeps every step's tangents (about half a GB for a
        30 s run) rather than recomputing them, which was several times slower."""
        v_full = self.W_full @ v_knots
        xs, _ = integrate.rollout(veh, x0, v_full, self.W_half @ v_knots,
                                  jnp.asarray(self.dt), 1, checkpoint=False, stage_loop=True)
        return xs, v_full

    def _channels(self, vehicle, theta, q, v_knots):
        """Weighted channels (C, T) of the run at coefficients theta and nuisance q."""
        veh = self.space.apply(vehicle, theta)
        xs, v_full = self._rollout(veh, self.x_rest.at[self.nuisance_index].add(q), v_knots)
        y = self.model.channels(veh, xs, v_full, self.channels)
        return y * self.weights, xs

    def run_information(self, vehicle, theta, v_knots):
        """(S (P, P), xs (T, S)): the run's information with the nuisance marginalised, and its
        states."""
        q0 = jnp.zeros(len(NUISANCE))

        def f(th, q):
            return self._channels(vehicle, th, q, v_knots)

        (Jt, Jq), xs = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(theta, q0)
        P, Q = Jt.shape[-1], Jq.shape[-1]
        Jt = Jt.reshape(-1, P)
        Jq = Jq.reshape(-1, Q)
        Ftt, Ftq, Fqq = Jt.T @ Jt, Jt.T @ Jq, Jq.T @ Jq
        ridge = 1e-12 * jnp.trace(Fqq) * jnp.eye(Q)
        S = Ftt - Ftq @ jnp.linalg.solve(Fqq + ridge, Ftq.T)
        return S, xs

    def paths(self, vehicle, theta, v_knots):
        """States (T, S) of one run, without sensitivities (for the constraints)."""
        return self._rollout(self.space.apply(vehicle, theta), self.x_rest, v_knots)[0]


def _regularised(F):
    """F plus a ridge of 1e-12 of its mean diagonal, so that its inverse exists."""
    P = F.shape[0]
    return F + 1e-12 * jnp.trace(F) / P * jnp.eye(P)


def criterion_value(F, kind: str, temperature: float = 0.05):
    """The design criterion to minimise from the information F (P, P) in log variables:
    D: -log det F; A: trace F^-1 (sum of squared relative standard errors); worst: a smooth
    maximum of the relative standard errors (log-sum-exp with relative ``temperature``)."""
    Fr = _regularised(F)
    if kind == "D":
        return -jnp.linalg.slogdet(Fr)[1]
    cov = jnp.linalg.inv(Fr)
    var = jnp.diagonal(cov)
    if kind == "A":
        return jnp.sum(var)
    rse = jnp.sqrt(jnp.maximum(var, 1e-300))
    top = jax.lax.stop_gradient(jnp.max(rse))
    return top * (1.0 + temperature * jax.nn.logsumexp((rse / top - 1.0) / temperature))


def verdict_excess(F, rse_target: float, corr_target: float):
    """How far the information F (P, P) in log variables is from the fit's identifiability
    verdict, with margins: sum over coefficients of (1 - rse_target / rse)^2 where positive,
    plus over pairs of ((|correlation| - corr_target) / (1 - corr_target))^2 where positive.
    0 when every relative standard error is below ``rse_target`` and every correlation within
    ``corr_target``; at most 1 per coefficient and per pair, and flat far from the targets, so
    that a design far from the verdict is steered by the criterion and the constraints (near
    the target, 1 - target / rse ~ rse / target - 1); smooth (C1) in F."""
    P = F.shape[0]
    cov = jnp.linalg.inv(_regularised(F))
    var = jnp.maximum(jnp.diagonal(cov), 1e-300)
    rse = jnp.sqrt(var)
    corr = cov / jnp.sqrt(var[:, None] * var[None, :])
    off = 1.0 - jnp.eye(P)
    e_rse = jnp.maximum(1.0 - rse_target / rse, 0.0)
    e_corr = jnp.maximum(jnp.abs(corr) - corr_target, 0.0) / (1.0 - corr_target) * off
    return jnp.sum(e_rse * e_rse) + 0.5 * jnp.sum(e_corr * e_corr)


def relative_std_errors(F) -> np.ndarray:
    """sqrt(diag(F^-1)) in log variables: the relative standard errors, with the fit's handling
    of unconstrained directions (:func:`identification.statistics.covariance`: infinite)."""
    return np.sqrt(np.diag(covariance(np.asarray(F))))


@dataclass(frozen=True)
class PlanSettings:
    """How :func:`optimize_inputs` searches.

    Attributes:
        runs: number of runs (each its own knot profile).
        criterion: ``D`` (default), ``A`` or ``worst`` (see :func:`criterion_value`).
        iterations: sweeps of block-coordinate descent (an Adam step on each run's knots);
            0 keeps the best screened starts.
        starts: designs screened per run (their criterion and penalty, no gradient): white
            noise on the knots and, every other one, rocking at a natural frequency
            (:func:`modal_frequencies`; white noise only when the vehicle has none).
        learning_rate: Adam's first step in the knots' free values (V = vmax tanh a).
        max_learning_rate: the largest it grows to (x 1.2 after each step that lowers the
            objective; halved after one that does not).
        attitude_limit_deg: the largest |roll| and |pitch| allowed on the path.
        robust: coefficient draws the criterion is averaged over (0: the planning values).
        spread: the draws' relative spread: log-uniform within x/(1 + spread), and the
            constraints also hold at ``constraint_draws`` such draws plus the two corners
            (every coefficient x (1 - spread) and x (1 + spread)).
        penalty: the constraint penalty's initial weight; it grows x 4 while the path breaks
            a constraint at a check (every ``check_every`` iterations).
        verdict_weight: the weight of :func:`verdict_excess` added to the criterion during the
            descent (0: the criterion alone), which steers the plan towards the fit's verdict
            (relative standard error at most 2%, no correlation beyond 0.95), aimed at with a
            margin: every relative standard error below ``rse_aim`` and every correlation
            within ``corr_aim``. Log det alone trades a pair's correlation for the volume of
            information.
        rest_tolerance: with a final rest (``InputGrid.rest``), the largest |velocity| [m/s] and
            |Euler rate| [rad/s] allowed at the run's end (at the planning values); each trial
            design's last free knots are corrected towards it (``DesignObjective.settle``)
            and a penalty acts from 80% of it.
        rest_weight: that penalty's weight relative to the tank's [s^2]: small, because the
            correction does most of the work and a heavy penalty makes the screening prefer
            starts that barely move over informative ones that can be stopped.
        slack, slack_deg: the penalty acts from this far inside the tank's box [m] and the
            attitude limit [deg], so that the optimiser, which settles where the penalty and
            the criterion balance, settles inside the limits themselves.
        seed: the screened starts and the draws.
    """

    runs: int = 4
    criterion: str = "D"
    iterations: int = 60
    starts: int = 32
    learning_rate: float = 0.05
    max_learning_rate: float = 0.4
    attitude_limit_deg: float = 30.0
    robust: int = 0
    spread: float = 0.3
    constraint_draws: int = 6
    penalty: float = 10.0
    check_every: int = 10
    verdict_weight: float = 10.0
    rse_aim: float = 0.018
    corr_aim: float = 0.9
    slack: float = 0.05
    slack_deg: float = 0.5
    rest_tolerance: float = 0.05
    rest_weight: float = 2.0
    seed: int = 0

    def check(self) -> None:
        if self.criterion not in CRITERIA:
            raise UserError(f"--criterion {self.criterion!r}: expected one of "
                            f"{', '.join(CRITERIA)}")
        for name in ("runs", "starts"):
            if getattr(self, name) < 1:
                raise UserError(f"--{name}: must be at least 1, got {getattr(self, name)}")
        if self.iterations < 0:
            raise UserError(f"--iterations: must be >= 0 (0: the best random start), got "
                            f"{self.iterations}")
        if not 0 < self.learning_rate <= self.max_learning_rate:
            raise UserError(f"learning rates: need 0 < learning_rate <= max_learning_rate, got "
                            f"{self.learning_rate!r} and {self.max_learning_rate!r}")
        if not (self.verdict_weight >= 0 and self.rse_aim > 0 and 0 < self.corr_aim < 1):
            raise UserError(f"verdict settings: need verdict_weight >= 0, rse_aim > 0 and "
                            f"0 < corr_aim < 1, got {self.verdict_weight!r}, "
                            f"{self.rse_aim!r}, {self.corr_aim!r}")
        if not self.rest_tolerance > 0:
            raise UserError(f"--rest-tolerance must be > 0 (m/s and rad/s), got "
                            f"{self.rest_tolerance!r}")
        if not 0 < self.attitude_limit_deg < 89:
            raise UserError(f"--attitude-limit must be in (0, 89) deg, got "
                            f"{self.attitude_limit_deg!r}")
        if not self.attitude_limit_deg > self.slack_deg:
            raise UserError(f"--attitude-limit {self.attitude_limit_deg:g} deg: must be above the "
                            f"attitude penalty's slack, {self.slack_deg:g} deg")
        if not (0 <= self.slack and 0 <= self.slack_deg):
            raise UserError(f"penalty slack must be >= 0, got "
                            f"{self.slack!r} m and {self.slack_deg!r} deg")
        if self.robust < 0 or self.constraint_draws < 0:
            raise UserError("--robust and the constraint draws must be >= 0")
        if not 0 <= self.spread < 1:
            raise UserError(f"--spread must be in [0, 1), got {self.spread!r}")


@dataclass(frozen=True)
class PlanResult:
    """The optimised inputs and what they are predicted to give.

    Attributes:
        volts: knot voltages (R, K, n); times: the knots (K,) [s].
        information: the coefficients' information (P, P) at the planning values.
        rse: predicted relative standard errors (P,); names: the free values.
        criterion: the criterion's value (see :func:`criterion_value`).
        history: per iteration (criterion, penalty, largest violation [m or rad]).
        paths: states (R, T, S) at the planning values; t: their times.
        margins: per run, the least distance to the tank's walls, floor and surface over the
            path [m] at the planning values, and the same over every constraint draw.
        attitude: per run, the largest |roll| and |pitch| [deg] (planning values).
        end_rates: per run, the largest |velocity| [m/s] and |Euler rate| [rad/s] at the
            run's end (planning values); end_rates_draws: the same, largest over the
            constraint draws and the planning values (the rest is planned at the latter:
            open-loop inputs stop a vehicle whose coefficients differ only roughly).
    """

    volts: np.ndarray
    times: np.ndarray
    information: np.ndarray
    rse: np.ndarray
    names: list
    criterion: float
    history: list
    paths: np.ndarray
    t: np.ndarray
    margins: np.ndarray
    margins_draws: np.ndarray
    attitude: np.ndarray
    seconds: float
    end_rates: np.ndarray
    end_rates_draws: np.ndarray


def coefficient_draws(space: ParameterSpace, n: int, spread: float, seed: int,
                      corners: bool) -> np.ndarray:
    """Fitted-variable values (n [+ 2], P) of coefficients drawn log-uniformly within
    x/(1 + spread) around the planning values (for log-transformed values; others move by the
    same relative amount), with the two corners first when ``corners``."""
    theta0 = np.asarray(space.theta0())
    vals0 = np.asarray(space.values(theta0))
    rng = np.random.default_rng(seed)
    facs = []
    if corners:
        facs += [np.full(space.n, 1.0 - spread), np.full(space.n, 1.0 + spread)]
    for _ in range(n):
        facs.append(np.exp(rng.uniform(-1, 1, space.n) * math.log1p(spread)))
    out = [space.theta_of({nm: vals0[i] * f[i] for i, nm in enumerate(space.names)})
           for f in facs]
    return np.asarray(out).reshape(len(facs), space.n)


def violation(xs, box, lim, slack_m=0.0, slack_rad=0.0):
    """Per state (..., 5): how far the position is outside the box (3,) less ``slack_m`` [m]
    per axis, and |roll|, |pitch| above ``lim`` less ``slack_rad``, in units of ``lim`` (1: the
    limit exceeded by 100%). xs (..., S), displacements from the start; box (3, 2)."""
    pos = xs[..., st.POS]
    ang = xs[..., st.ANGLES][..., :2]
    lead = (1,) * (pos.ndim - 1)
    lo = (box[:, 0] + slack_m).reshape(lead + (3,))
    hi = (box[:, 1] - slack_m).reshape(lead + (3,))
    over = jnp.maximum(pos - hi, 0.0) + jnp.maximum(lo - pos, 0.0)
    tilt = jnp.maximum(jnp.abs(ang) - (lim - slack_rad), 0.0) / lim
    return jnp.concatenate([over, tilt], axis=-1)


def end_rest_penalty(xs, tol, weight=100.0):
    """(the penalty on the final state's |velocities| and |Euler rates| (the state's first six)
    above 0.8 tol, squared, x ``weight`` [s^2] (100: a speed 0.1 m/s too high at the end weighs
    as much as a path 1 m outside the tank for 1 s); the largest excess over tol itself [m/s
    or rad/s]). xs (..., T, S)."""
    rates = jnp.abs(xs[..., -1, :6])
    over = jnp.maximum(rates - 0.8 * tol, 0.0)
    return weight * jnp.sum(over * over), jnp.max(jnp.maximum(rates - tol, 0.0))


def constraint_penalty(xs, box, lim, dt, slack_m=0.0, slack_rad=0.0):
    """(the quadratic penalty dt x sum of squared violations, acting from ``slack`` inside the
    limits; the largest violation of the limits themselves)."""
    viol = violation(xs, box, lim, slack_m, slack_rad)
    return jnp.sum(viol * viol) * dt, jnp.max(violation(xs, box, lim))


class DesignObjective:
    """The compiled pieces of one design problem, per run (one program whatever the number of
    runs): a run's information and constraint penalty (screening), and the value and gradient
    of the criterion in that run's knots with the other runs' information held."""

    def __init__(self, em: ExperimentModel, tank: Tank, ps: PlanSettings):
        self.em, self.tank, self.ps = em, tank, ps
        box = jnp.asarray(tank.box())
        lim = math.radians(ps.attitude_limit_deg)
        grid = em.grid
        veh = em.vehicle
        thetas = jnp.asarray(coefficient_draws(em.space, ps.robust, ps.spread, ps.seed + 1,
                                               corners=False)) if ps.robust else \
            em.theta0[None]
        draws = jnp.asarray(coefficient_draws(em.space, ps.constraint_draws, ps.spread,
                                              ps.seed + 2, corners=ps.spread > 0))
        self.draws = draws
        dt = em.dt

        # never more than half the way from the start point to the box's nearest side
        slack = (min(ps.slack, 0.5 * float(np.min(np.abs(tank.box())))),
                 math.radians(ps.slack_deg))

        def penalty(xs):
            return constraint_penalty(xs, box, lim, dt, *slack)

        def draws_penalty(v):
            if not draws.shape[0]:
                return jnp.zeros(()), jnp.zeros(())
            return penalty(jax.vmap(lambda th: em.paths(veh, th, v))(draws))

        def own_penalty(xs0):
            p, vmax = penalty(xs0)
            if grid.rest > 0:  # the run must end at rest (at the planning values)
                pr, vr = end_rest_penalty(xs0, ps.rest_tolerance, ps.rest_weight)
                p, vmax = p + pr, jnp.maximum(vmax, vr)
            return p, vmax

        def aimed(F, wv):
            """wv x the distance from the verdict (at the planning values)."""
            return wv * verdict_excess(F, ps.rse_aim, ps.corr_aim)

        def run(a, F_rest, mu, wv):
            v = grid.volts(a)
            Ss, xss = jax.vmap(lambda th: em.run_information(veh, th, v))(thetas)
            c = jnp.mean(jax.vmap(lambda S: criterion_value(F_rest + S, ps.criterion))(Ss))
            c = c + aimed(F_rest + Ss[0], wv)
            p, vmax = own_penalty(xss[0])
            return c + mu * p, (c, p, vmax, Ss[0])

        def at_draws(a, mu):
            p, vmax = draws_penalty(grid.volts(a))
            return mu * p, (p, vmax)

        # Two gradient programs (the criterion with the path at the planning values, and the
        # paths at the draws), compiled side by side: XLA compiles each on one core.
        self.value_and_grad = jax.jit(jax.value_and_grad(run, has_aux=True))
        self.draws_value_and_grad = jax.jit(jax.value_and_grad(at_draws, has_aux=True))
        self._compiled = {}
        self._threads = []

        def screen(a, F_rest, mu, wv):
            v = grid.volts(a)
            S, xs0 = em.run_information(veh, em.theta0, v)
            p0, v0 = own_penalty(xs0)
            p1, v1 = draws_penalty(v)
            c = criterion_value(F_rest + S, ps.criterion) + aimed(F_rest + S, wv)
            return c + mu * (p0 + p1), c, jnp.maximum(v0, v1), S

        self._screen = jax.jit(screen)
        self.states = jax.jit(lambda a: jax.vmap(lambda th: em.paths(veh, th, grid.volts(a)))(
            jnp.concatenate([em.theta0[None], draws])))

        self._rows, self._end = self._end_program() if grid.rest > 0 else (None, None)

    def _end_program(self):
        """With a final rest: (the rows of a that brake: the last free knots, up to three;
        the program giving the end state's velocities and Euler rates and their Jacobian in
        those rows, by forward mode), for the braking correction (``settle``)."""
        em, grid = self.em, self.em.grid
        free = np.flatnonzero(grid.free_knots[1:])
        rows = jnp.asarray(free[-min(3, len(free)):])

        def end_state(b, a):
            v = grid.volts(a.at[rows].set(b))
            r = em.paths(em.vehicle, em.theta0, v)[-1, :6]
            return r, r

        def end_and_jacobian(a):
            J, r = jax.jacfwd(end_state, has_aux=True)(a[rows], a)
            return r, J.reshape(r.shape[0], -1)

        return rows, jax.jit(end_and_jacobian)

    def settle(self, a, iterations: int = 8):
        """The knots a with their last free ones (up to three per thruster) corrected so that
        the run ends at rest, as far as the thrusters can bring it there: Levenberg-Marquardt
        on the end state's velocities and Euler rates (at the planning values) in those
        knots; a unchanged without a final rest. Not differentiated: a projection that the
        descent applies to each trial and the screening to each start, so that the criterion
        compares designs that end at rest (with a penalty alone the descent braked by small
        steps: on AUViking's four 30 s runs, --rest 2.5, from 0.38 to 0.13 m/s in 40
        iterations, and the screening, ranking starts by that penalty, chose ones that barely
        rocked: roll damping 42%)."""
        if self._end is None:
            return a
        tol = 0.5 * self.ps.rest_tolerance
        r, J = (np.asarray(x) for x in self._end(a))
        cost, lam = float(r @ r), 1e-3
        for _ in range(iterations):
            if np.max(np.abs(r)) <= tol:
                break
            JtJ = J.T @ J
            step = np.linalg.solve(JtJ + lam * (np.diag(np.diag(JtJ)) + 1e-12 * np.trace(JtJ)
                                                * np.eye(len(JtJ))), J.T @ r)
            b = np.clip(np.asarray(a[self._rows]) - step.reshape(len(self._rows), -1),
                        -3.0, 3.0)
            a1 = a.at[self._rows].set(jnp.asarray(b, a.dtype))
            r1, J1 = (np.asarray(x) for x in self._end(a1))
            if np.all(np.isfinite(r1)) and float(r1 @ r1) < cost:
                a, r, J, cost, lam = a1, r1, J1, float(r1 @ r1), lam / 3.0
            else:
                lam *= 4.0
        return a

    def compile_in_background(self, a, F_rest, mu) -> None:
        """Start compiling the gradient programs in threads (XLA releases the GIL), so that
        they compile side by side while the starts are screened."""
        import threading

        mu = jnp.asarray(mu)
        wv = jnp.asarray(0.0)
        jobs = {"run": lambda: self._compile(self.value_and_grad, a, F_rest, mu, wv),
                "draws": lambda: self._compile(self.draws_value_and_grad, a, mu)}

        def work(key, job):
            self._compiled[key] = job()

        # not daemons: a process ending while they compile waits (a daemon killed inside
        # XLA's compile aborts the process)
        self._threads = [threading.Thread(target=work, args=kv, daemon=False)
                         for kv in jobs.items()]
        for t in self._threads:
            t.start()

    @staticmethod
    def _compile(f, *args):
        """f compiled for args without LLVM's expensive passes: the reverse-over-forward
        program is the largest auvjax compiles, and on the test objective they took 30-50 s
        of its 174-191 s of compile for no gain in its run time (``benchmarks/plan_compile.py``)."""
        return f.lower(*args).compile(compiler_options={"xla_llvm_disable_expensive_passes":
                                                         True})

    def screen(self, a, F_rest, mu, aim: bool = False):
        """(value, criterion, largest violation, S) of one run without gradients: the
        criterion with the other runs' information F_rest held (plus the verdict term when
        ``aim``), value = that + mu x the constraint penalty."""
        wv = self.ps.verdict_weight if aim else 0.0
        return self._screen(a, F_rest, jnp.asarray(mu), jnp.asarray(wv))

    def gradient(self, a, F_rest, mu, aim: bool = False):
        """(value, (criterion, penalty, largest violation, S)), gradient in a: the criterion
        with the other runs' information F_rest held (plus the verdict term when ``aim``),
        plus mu x the constraint penalty."""
        wv = jnp.asarray(self.ps.verdict_weight if aim else 0.0)
        for t in self._threads:
            t.join()
        self._threads = []
        mu = jnp.asarray(mu)
        if "run" not in self._compiled:
            self._compiled["run"] = self._compile(self.value_and_grad, a, F_rest, mu, wv)
            self._compiled["draws"] = self._compile(self.draws_value_and_grad, a, mu)
        f_run, f_draws = self._compiled["run"], self._compiled["draws"]
        (val, (c, p, vmax, S)), g = f_run(a, F_rest, mu, wv)
        (val1, (p1, vmax1)), g1 = f_draws(a, mu)
        return (val + val1, (c, p + p1, jnp.maximum(vmax, vmax1), S)), g + g1


class _Adam:
    """Adam on one run's knots (state kept between the visits of block-coordinate descent),
    with a step that must lower the objective: a trial step that does not is refused, the
    run's step size halves and its moments are forgotten (the step grows by 1.2 after a step
    that does, up to ``lr_max``)."""

    def __init__(self, a, lr, lr_max=None):
        self.a, self.lr = a, lr
        self.lr_max = lr if lr_max is None else lr_max
        self.m = jnp.zeros_like(a)
        self.v = jnp.zeros_like(a)
        self.i = 0

    def trial(self, g):
        """(the trial knots, the moments they would leave)."""
        b1, b2 = 0.9, 0.999
        i = self.i + 1
        m = b1 * self.m + (1 - b1) * g
        v = b2 * self.v + (1 - b2) * g * g
        mh = m / (1 - b1 ** i)
        vh = v / (1 - b2 ** i)
        return self.a - self.lr * mh / (jnp.sqrt(vh) + 1e-8), (m, v, i)

    def accept(self, a, state) -> None:
        self.a = a
        self.m, self.v, self.i = state
        self.lr = min(self.lr * 1.2, self.lr_max)

    def refuse(self) -> None:
        self.lr *= 0.5
        # the moments too: a trial from the same knots would otherwise repeat most of the
        # refused direction (0.9 of the old momentum), which may point uphill whatever the
        # step size; from fresh moments the first step is along -sign(gradient), a descent
        # direction for a small enough step
        self.m = jnp.zeros_like(self.a)
        self.v = jnp.zeros_like(self.a)
        self.i = 0


def _random_design(rng, shape):
    """Knot values of a random start: voltages of random sign and size at every knot."""
    return jnp.asarray(rng.normal(0.0, 0.8, shape))


def modal_frequencies(vehicle: Vehicle) -> np.ndarray:
    """The roll and pitch natural frequencies [rad/s] of the restoring moment, small angles:
    sqrt(B h / (I + added inertia)) with h the height of the centre of buoyancy above the CG
    (model.md's restoring and mass matrix); empty when the CB is not above the CG."""
    b = vehicle.body
    h = -float(np.asarray(b.center_of_buoyancy)[2])
    if not h > 0:
        return np.zeros(0)
    inertia = np.diag(np.asarray(b.inertia, np.float64))[:2]
    added = np.asarray(b.added_mass, np.float64)[3:5]
    return np.sqrt(float(b.buoyancy) * h / (inertia + added))


def _modal_design(rng, grid: InputGrid, freqs, directions):
    """Knot values of a start that rocks the vehicle at one of its natural frequencies: each
    thruster a steady part and a sine at that frequency (x 0.8 to 1.05), random amplitudes and
    phases. Roll and pitch damping act only while the vehicle rocks, and the restoring moment
    makes rocking at resonance the cheapest way to large angles; white-noise starts reach it
    rarely. A thruster that pushes vertically gets a small steady part: a neutral vehicle under
    a steady vertical thrust reaches the floor or the surface within a run.

    With a final rest (``grid.rest``) the run must end still, and the rocking decays slowly by
    itself (quadratic damping; AUViking's thrusters have no arm about roll or pitch to stop
    it): the sine's phase flips at 50-75% of the time before the rest, so that the same input
    that built the rocking up takes it out again, and the steady part reverses for the last
    10-20% of it, to brake."""
    t = grid.times[1:, None]
    n = grid.n_thrusters
    w = float(rng.choice(freqs)) * rng.uniform(0.8, 1.05)
    vertical = np.abs(np.asarray(directions, np.float64)[:, 2])
    steady = rng.uniform(-1.0, 1.0, n) * (2.0 / 3.0 * (1.0 - vertical) + 0.125 * vertical)
    amp = rng.uniform(0.0, 5.0 / 6.0, n)
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    flip = np.ones_like(t)
    brake = np.ones_like(t)
    if grid.rest > 0:
        free = grid.duration - grid.rest
        flip = np.where(t < rng.uniform(0.5, 0.75) * free, 1.0, -1.0)
        brake = np.where(t < rng.uniform(0.8, 0.9) * free, 1.0, -1.0)
    v = np.clip(steady * brake + amp * flip * np.sin(w * t + phase), -0.96, 0.96)
    return jnp.asarray(np.arctanh(v))


def optimize_inputs(em: ExperimentModel, tank: Tank, ps: PlanSettings,
                    progress=print, objective: DesignObjective | None = None) -> PlanResult:
    """The runs' knot voltages that optimise the criterion within the tank (see module).

    Runs are chosen one after another from ``starts`` screened designs each (white noise and
    modal; the one that adds most to the runs before it, penalty included), then improved by
    block-coordinate descent:
    ``iterations`` sweeps, each an Adam step on every run's knots with the others' information
    held, taken only where it lowers the objective (criterion + penalty; else the run's step
    halves). The information carries a weak prior (relative standard error 100% on every free
    value) so that the first run's criterion is finite. ``objective``: the compiled pieces
    of an earlier call with the same model, tank and settings (reused, not compiled again).
    """
    import time

    t0 = time.perf_counter()
    ps.check()
    tank.check()
    obj = objective if objective is not None else DesignObjective(em, tank, ps)
    grid = em.grid
    P = em.space.n
    prior = jnp.eye(P)
    rng = np.random.default_rng(ps.seed)
    shape = (grid.n_knots - 1, em.vehicle.n_thrusters)
    mu = ps.penalty
    if ps.iterations and objective is None:
        obj.compile_in_background(_random_design(np.random.default_rng(0), shape),
                                  jnp.zeros((P, P)), mu)
    A, S = _screen_starts(obj, ps, shape, prior, mu, rng, progress)
    A, history, mu = _descend(obj, ps, A, S, prior, mu, progress)
    outs = [obj.screen(a, jnp.zeros((P, P)), mu) for a in A]
    F = np.asarray(sum(o[3] for o in outs))
    xs_all = np.stack([np.asarray(obj.states(a)) for a in A], axis=1)  # (draws, R, T, S)
    return PlanResult(
        volts=np.stack([np.asarray(grid.volts(a)) for a in A]), times=grid.times,
        information=F, rse=relative_std_errors(F), names=list(em.space.names),
        criterion=float(criterion_value(jnp.asarray(F), ps.criterion)), history=history,
        paths=xs_all[0], t=em.times, margins=path_margins(xs_all[0], tank),
        margins_draws=path_margins(xs_all, tank).min(axis=0),
        attitude=np.degrees(np.abs(xs_all[0][..., st.ANGLES][..., :2]).max(axis=1)),
        seconds=time.perf_counter() - t0,
        end_rates=_end_rates(xs_all[0]), end_rates_draws=_end_rates(xs_all).max(axis=0))


def _end_rates(xs) -> np.ndarray:
    """(..., R, 2): each run's largest |velocity| and |Euler rate| at its end."""
    end = np.abs(np.asarray(xs)[..., -1, :6])
    return np.stack([end[..., :3].max(axis=-1), end[..., 3:].max(axis=-1)], axis=-1)


def not_at_rest(end_rates, tol: float) -> list[int]:
    """The runs (indices) whose end speed or Euler rate, (R, 2) as ``PlanResult.end_rates``,
    is above ``tol``."""
    return [r for r, (v, w) in enumerate(np.asarray(end_rates)) if max(v, w) > tol]


def _screen_starts(obj, ps, shape, prior, mu, rng, progress):
    """Each run in turn: the best of ``starts`` designs (white noise, and modal every other
    one) given the runs before it."""
    P = prior.shape[0]
    em = obj.em
    freqs = modal_frequencies(em.vehicle)
    directions = np.stack([np.asarray(t.direction) for t in em.vehicle.thrusters])
    A, S = [], []
    for r in range(ps.runs):
        F_rest = prior + sum(S, jnp.zeros((P, P)))
        best = None
        for j in range(ps.starts):
            if j % 2 and len(freqs):
                a = _modal_design(rng, em.grid, freqs, directions)
            else:
                a = _random_design(rng, shape)
            a = obj.settle(a)
            val, c, vmax, Sj = obj.screen(a, F_rest, mu)
            if best is None or float(val) < best[0]:
                best = (float(val), a, Sj, float(c), float(vmax))
        A.append(best[1])
        S.append(best[2])
        if progress:
            progress(f"run {r + 1}/{ps.runs}: best of {ps.starts} starts: criterion "
                     f"{best[3]:.5g}, largest constraint violation {best[4]:.3g}")
    return A, S


def _descend(obj, ps, A, S, prior, mu, progress):
    """Block-coordinate descent from the screened runs: (the best knots that keep every
    constraint, or the last ones if none did; the history; the final penalty weight)."""
    P = prior.shape[0]
    opt = [_Adam(a, ps.learning_rate, ps.max_learning_rate) for a in A]
    history = []
    best = (math.inf, list(A))
    for it in range(1, ps.iterations + 1):
        worst_v = 0.0
        for r in range(ps.runs):
            F_rest = prior + sum((S[q] for q in range(ps.runs) if q != r), jnp.zeros((P, P)))
            (val, (c, p, vmax, Sr)), g = obj.gradient(opt[r].a, F_rest, mu, aim=True)
            if np.all(np.isfinite(np.asarray(g))):
                a_new, state = opt[r].trial(g)
                a_new = obj.settle(a_new)
                val1, _, vmax1, S1 = obj.screen(a_new, F_rest, mu, aim=True)
                if float(val1) < float(val):
                    opt[r].accept(a_new, state)
                    Sr, vmax = S1, vmax1
                else:
                    opt[r].refuse()
            S[r] = Sr
            worst_v = max(worst_v, float(vmax))
        F = prior + sum(S)
        c = float(criterion_value(F, ps.criterion))
        aim = c + ps.verdict_weight * float(verdict_excess(F, ps.rse_aim, ps.corr_aim))
        history.append((c, worst_v, mu))
        if worst_v <= 0 and aim < best[0]:
            best = (aim, [o.a for o in opt])
        if progress:
            cov = covariance(np.asarray(F))
            rse = np.sqrt(np.diag(cov))
            corr = np.abs(correlation(cov)) - np.eye(P)
            progress(f"iteration {it}/{ps.iterations}: criterion {c:.5g}, largest predicted "
                     f"rel. std error {100 * float(np.max(rse)):.3g}%, largest |correlation| "
                     f"{float(np.nanmax(corr)):.3f}, largest constraint violation "
                     f"{worst_v:.3g}, penalty weight {mu:g}")
        if it % ps.check_every == 0 and worst_v > 0:
            mu *= 4.0
    return (best[1] if math.isfinite(best[0]) else [o.a for o in opt]), history, mu


def path_margins(xs, tank: Tank) -> np.ndarray:
    """The least distance of each run's path to the walls, floor and surface [m] (..., R):
    negative where the path leaves the tank. xs (..., R, T, S), displacements from the start."""
    s = np.asarray(tank.start_point())
    size = np.array([tank.length, tank.width, tank.depth])
    p = np.asarray(xs)[..., st.POS] + s
    return np.minimum(p, size - p).min(axis=(-1, -2))

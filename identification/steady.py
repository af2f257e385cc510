"""Steady-state bench data: fit a thruster model to points of constant command and inflow.

Published thruster data (Blue Robotics' T200 sheets: ``../shared/data/t200/``) are steady
points: at each ESC command and supply voltage the propeller speed, the supply current and the
thrust once everything has settled, at zero inflow (bollard). A model is fitted to them
through its *equilibrium*: for the Healey model, the (Ua, Omega) where Uadot = Omegadot = 0
(:func:`auvjax.thruster.steady_state`, solved for every point at once inside the
differentiable program, gradients by the implicit-function theorem), then thrust from the
four-quadrant map and the supply current through the ESC (:mod:`auvjax.esc`).

Models (:data:`MODELS`), each with the same ESC (dead band, minimum duty, idle current):

- ``healey``: model.md's thruster (armature motor, symmetric blade map, duct momentum);
- ``healey-asym``: the same with separate blade coefficients in reverse (``cl_max_reverse``,
  ``cd_max_reverse``: the T200 gives about 20% less thrust backwards at the same speed);
- ``yoerger``: Yoerger's one-state model (seed eqs. 16-17), Omegadot = beta tau -
  alpha Omega|Omega| with the armature motor's torque tau = Km (V - Kb Omega) / Ra, and
  thrust Ct Omega|Omega|; at steady state a quadratic in Omega.

At zero inflow the motor's rotor inertia (Kh) and the duct's gamma and length do not enter a
steady point, and the blade map's pitch, dbeta, CLmax and CDmax enter through two numbers per
direction (thrust and torque per Omega^2), so those are held at the template's values and
CLmax, CDmax (and their reverse values) carry the fit.

Weights: each channel (rpm, current, thrust) is weighted by 1 / sigma_c with sigma_c the
larger of the scatter the points themselves show (third differences along the command, as
for logs) and ``floor`` (default 1%) of the channel's largest magnitude: steady averages
scatter far less than any model of them is accurate, and the floor makes the three channels
count alike. The same weights serve every model, so their costs, AIC and BIC compare.
"""

from __future__ import annotations

import csv
import dataclasses
import io as _io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import esc
from auvjax import thruster as thr
from auvjax.errors import UserError
from auvjax.io import read_input
from auvjax.transforms import theta_start, transform_value
from auvjax.vehicle import Thruster

__all__ = [
    "BenchPoints",
    "BenchFormatError",
    "read_bluerobotics",
    "MODELS",
    "SteadyModel",
    "SteadyFit",
    "fit_steady",
    "predict",
    "heldout",
    "t200_template",
    "RPM",
    "KGF",
]

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
KGF = 9.80665  # N per kgf
CHANNELS = ("omega", "current", "thrust")


class BenchFormatError(UserError):
    """A bench data file that cannot be used: ``FILE:LINE: column 'C': what is wrong``."""


@dataclass(frozen=True)
class BenchPoints:
    """Steady points of one thruster (arrays of shape (N,); NaN where not measured).

    Attributes:
        name: the file's stem.
        pwm: ESC command [us]; supply: supply voltage [V]; inflow: water speed along the
            thruster axis [m/s] (0 on a bollard).
        omega: propeller rate [rad/s], signed like the command; current: supply current [A];
            thrust: [N], negative in reverse.
    """

    name: str
    pwm: np.ndarray
    supply: np.ndarray
    inflow: np.ndarray
    omega: np.ndarray
    current: np.ndarray
    thrust: np.ndarray

    def __len__(self) -> int:
        return int(self.pwm.size)


_BR_COLUMNS = ("pwm_us", "rpm", "current_A", "voltage_V", "force_kgf")
# What a thruster on a bench can show: a cell outside its column's range is a scaled or
# mislabelled column (pwm in seconds, a voltage of 1e308), refused by name.
_BR_RANGES = {"pwm_us": (500.0, 2500.0, "us (a servo pulse)"),
              "rpm": (0.0, 1e6, "rpm, unsigned in this format"),
              "current_A": (-1e4, 1e4, "A"), "voltage_V": (0.0, 1000.0, "V"),
              "force_kgf": (-1e4, 1e4, "kgf")}


def read_bluerobotics(path: str | os.PathLike, neutral: float = 1500.0) -> BenchPoints:
    """One sheet of Blue Robotics' published thruster data (CSV, the T200 README's columns).

    ``rpm`` is unsigned in the sheets: its sign is taken from the command (above ``neutral``
    forward). kgf -> N, rpm -> rad/s. Raises :class:`BenchFormatError` for a missing column, a
    non-numeric or non-finite cell, a ragged row, a supply voltage that varies within the
    sheet, or fewer than 4 rows.
    """
    path = str(path)
    try:
        rows = list(csv.reader(_io.StringIO(read_input(path).decode("utf-8-sig"), newline="")))
    except OSError as exc:
        raise BenchFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise BenchFormatError(f"{path}: not a text (UTF-8) file") from None
    if not rows:
        raise BenchFormatError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    arr = _br_sheet(path, _br_rows(path, header, rows[1:]))
    n = len(arr["pwm_us"])
    sign = np.sign(arr["pwm_us"] - neutral)
    return BenchPoints(
        name=os.path.splitext(os.path.basename(path))[0],
        pwm=arr["pwm_us"], supply=arr["voltage_V"], inflow=np.zeros(n),
        omega=sign * arr["rpm"] * RPM, current=arr["current_A"], thrust=arr["force_kgf"] * KGF,
    )


def _br_rows(path: str, header: list, rows: list) -> dict:
    """{column: values} of a sheet's data rows, each cell checked (a number, finite, in its
    column's range); the header checked first (no column twice, none missing)."""
    twice = [c for i, c in enumerate(header) if c in header[:i]]
    if twice:
        raise BenchFormatError(f"{path}:1: column {twice[0]!r}: appears twice in the header")
    missing = [c for c in _BR_COLUMNS if c not in header]
    if missing:
        raise BenchFormatError(f"{path}:1: column {missing[0]!r}: missing (the Blue Robotics "
                               f"format has {', '.join(_BR_COLUMNS)})")
    idx = {c: header.index(c) for c in _BR_COLUMNS}
    data = {c: [] for c in _BR_COLUMNS}
    for line, row in enumerate(rows, start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise BenchFormatError(f"{path}:{line}: {len(row)} cells, the header has "
                                   f"{len(header)}")
        for c in _BR_COLUMNS:
            text = row[idx[c]].strip()
            try:
                v = float(text)
            except ValueError:
                raise BenchFormatError(f"{path}:{line}: column {c!r}: {text!r} is not a "
                                       "number") from None
            if not math.isfinite(v):
                raise BenchFormatError(f"{path}:{line}: column {c!r}: {text!r} is not finite")
            lo, hi, unit = _BR_RANGES[c]
            if not lo <= v <= hi:
                raise BenchFormatError(f"{path}:{line}: column {c!r}: {text!r} is outside "
                                       f"{lo:g}..{hi:g} {unit}: not a bench thruster's value")
            data[c].append(v)
    return data


def _br_sheet(path: str, data: dict) -> dict:
    """The columns as arrays, after the checks of the sheet as a whole: at least 4 rows, one
    supply voltage > 0, and rpm, thrust and current not 0 throughout."""
    n = len(data["pwm_us"])
    if n < 4:
        raise BenchFormatError(f"{path}: {n} data rows; a fit needs at least 4")
    arr = {c: np.asarray(v) for c, v in data.items()}
    vs = arr["voltage_V"]
    if np.ptp(vs) > 1e-9 * max(abs(float(vs[0])), 1.0):
        j = int(np.argmax(np.abs(vs - vs[0]) > 1e-9 * max(abs(float(vs[0])), 1.0)))
        raise BenchFormatError(f"{path}:{j + 2}: column 'voltage_V': {vs[j]:g} V, but the sheet "
                               f"starts at {vs[0]:g} V: one supply voltage per sheet")
    if not vs[0] > 0:
        raise BenchFormatError(f"{path}:2: column 'voltage_V': must be > 0, got {vs[0]:g}")
    for c, what in (("rpm", "the propeller turns"), ("force_kgf", "there is thrust"),
                    ("current_A", "the motor draws current")):
        if not np.any(arr[c] != 0):
            raise BenchFormatError(f"{path}: column {c!r}: 0 on every row: no point where "
                                   f"{what}, nothing to fit")
    return arr


def concat(points: Sequence[BenchPoints]) -> BenchPoints:
    """All points of several sheets as one set (name: the sheets' names joined by +)."""
    return BenchPoints("+".join(p.name for p in points),
                       *[np.concatenate([getattr(p, f) for p in points])
                         for f in ("pwm", "supply", "inflow", "omega", "current", "thrust")])


# ---------------------------------------------------------------------------------------------
# Models


class Param(NamedTuple):
    """A fitted value: name (a thruster key), start, transform (``log`` or ``bounded``)."""

    name: str
    initial: float
    transform: str = "log"
    lower: float = 0.0
    upper: float = 1.0

    @property
    def paths(self) -> tuple:
        return (self.name,)


def _value(p: Param, theta):
    """p(theta) by :mod:`auvjax.transforms`, with theta = 0 the start for every transform (a
    bounded value's theta is shifted by its start's logit)."""
    if p.transform == "bounded":
        shift = theta_start("bounded", p.initial, p.lower, p.upper)
        return transform_value("bounded", theta + shift, p.initial, p.lower, p.upper)
    return transform_value(p.transform, theta, p.initial, 0.0)


def _dvalue(p: Param, theta) -> float:
    return float(jax.grad(lambda t: _value(p, t))(float(theta)))


def t200_template() -> Thruster:
    """Starting values for a T200-class thruster (76 mm propeller, duct as long as it is wide;
    motor and blade numbers are rough starts that the fit replaces)."""
    R = 0.038
    Kb, Ra, J = 0.013, 0.45, 2.0e-5
    K2 = Kb / (Ra * J)
    return Thruster(
        name="t200", position=jnp.zeros(3), direction=jnp.asarray([1.0, 0.0, 0.0]),
        K1=jnp.asarray(Kb * K2), K2=jnp.asarray(K2), Kh=jnp.asarray(1.0 / J),
        radius=jnp.asarray(R), pitch=jnp.asarray(math.pi / 4),
        duct_area=jnp.asarray(math.pi * R * R),
        duct_length=jnp.asarray(0.076), gamma=jnp.asarray(1.0), dbeta=jnp.asarray(1.0),
        cl_max=jnp.asarray(0.3), cd_max=jnp.asarray(0.1),
        cl_max_reverse=jnp.asarray(0.3), cd_max_reverse=jnp.asarray(0.1),
        esc_neutral=jnp.asarray(1500.0), esc_span=jnp.asarray(400.0),
        esc_deadband=jnp.asarray(30.0), esc_min_duty=jnp.asarray(0.05),
        esc_idle_current=jnp.asarray(0.05),
    )


# The dead band's edge has no gradient (a point is in it or not): it is read off the data
# (:func:`deadband_from_data`) and held; the duty just outside it sets the slope of the duty.
_ESC_PARAMS = (Param("esc_min_duty", 0.05, "bounded", 0.0, 0.5),
               Param("esc_idle_current", 0.05))


@dataclass(frozen=True)
class SteadyModel:
    """A steady-state thruster model: its parameters and how they predict a point."""

    name: str
    description: str
    params: tuple
    start: bool = False  # the dead band narrows with the supply (esc_start_voltage)
    held: tuple = ()  # (key, value) pairs set on the template and held

    def thruster(self, values: dict, template: Thruster) -> Thruster:
        """The template with the fitted values: Kb and Ra set K1 = Kb K2 and K2 = Kb Kh / Ra
        (model.md: Kb = K1 / K2, Ra = Kb / (K2 J), J = 1 / Kh kept); ``healey`` has no reverse
        keys (model.md's symmetric map). Yoerger's model has no Healey table."""
        if self.name == "yoerger":
            raise UserError("Yoerger's model is not a Healey thruster: no [[thrusters]] table")
        v = {k: jnp.asarray(x) for k, x in values.items()}
        Kb, Ra = v.pop("Kb"), v.pop("Ra")
        K2 = Kb * template.Kh / Ra
        v.update(K1=Kb * K2, K2=K2)
        if self.name == "healey":
            v.update(cl_max_reverse=None, cd_max_reverse=None)
        return dataclasses.replace(template, **v)

    def predict(self, values: dict, template: Thruster, rho, pwm, supply, inflow):
        """(omega, supply current, thrust) at each point."""
        if self.name == "yoerger":
            return _yoerger(values, template, pwm, supply)
        return _healey_point(self.thruster(values, template), rho, pwm, supply, inflow)


def _healey_point(th: Thruster, rho, pwm, supply, inflow):
    """(omega, supply current, thrust) of a Healey thruster with an ESC at steady state."""
    V = esc.motor_voltage(pwm, supply, th)
    Ua, Om = thr.steady_state(th, rho, V, inflow)
    T, _ = thr.propeller_forces(Ua, Om, thr.coefficients(th, rho))
    return Om, esc.supply_current(pwm, thr.motor_current(V, Om, th), th, supply), T


def _yoerger(v, template, pwm, supply):
    """Steady state of Yoerger's model: Km (V - Kb W) / Ra = Cq W|W| (Km = Kb), T = Ct W|W|."""
    esc_th = dataclasses.replace(template, **{k: v[k] for k in
                                              ("esc_min_duty", "esc_idle_current")})
    V = esc.motor_voltage(pwm, supply, esc_th)
    Kb, Ra, Cq, Ct = v["Kb"], v["Ra"], v["Cq"], v["Ct"]
    b = Kb * Kb / Ra
    W = jnp.sign(V) * (jnp.sqrt(b * b + 4.0 * Cq * Kb * jnp.abs(V) / Ra) - b) / (2.0 * Cq)
    I_m = (V - Kb * W) / Ra
    return W, esc.supply_current(pwm, I_m, esc_th, supply), Ct * W * jnp.abs(W)


_MOTOR = (Param("Kb", 0.013), Param("Ra", 0.45))
_ASYM = (Param("cl_max", 0.3), Param("cd_max", 0.1), Param("cl_max_reverse", 0.3),
         Param("cd_max_reverse", 0.1))
# At a bollard the blade map and the duct give two numbers per direction, thrust and torque
# per Omega^2; with dbeta held, the torque has a floor (cd_max = 0: the duct's ideal power
# T^1.5 / sqrt(rho A dbeta)) that the T200 lies below, which pushed Kb and Ra to where they
# extrapolate badly in the supply voltage. Freeing dbeta and holding cd_max at 0 lifts the
# floor; the five values (cl, cd, cl_rev, cd_rev, dbeta) have only four numbers to meet, so one
# must be held (benchmarks/t200_deadband.py).
_DUCT = (Param("cl_max", 0.3), Param("cl_max_reverse", 0.3), Param("cd_max_reverse", 0.1),
         Param("dbeta", 1.0))
MODELS = {
    "healey": SteadyModel(
        "healey", "Healey (model.md: armature motor, symmetric blade map, duct) + ESC",
        _MOTOR + (Param("cl_max", 0.3), Param("cd_max", 0.1)) + _ESC_PARAMS),
    "healey-asym": SteadyModel(
        "healey-asym", "Healey + ESC + reverse blade coefficients", _MOTOR + _ASYM + _ESC_PARAMS),
    "healey-duct": SteadyModel(
        "healey-duct", "Healey + ESC + reverse blade coefficients, dbeta fitted (cd_max 0)",
        _MOTOR + _DUCT + _ESC_PARAMS, held=(("cd_max", 0.0),)),
    "healey-start": SteadyModel(
        "healey-start", "Healey + ESC with a start voltage + reverse blade coefficients, dbeta "
        "fitted (cd_max 0)", _MOTOR + _DUCT + _ESC_PARAMS, start=True, held=(("cd_max", 0.0),)),
    "yoerger": SteadyModel(
        "yoerger", "Yoerger one-state (seed eqs. 16-17) + armature motor + ESC",
        _MOTOR + (Param("Cq", 2.0e-6), Param("Ct", 3.0e-4)) + _ESC_PARAMS),
}


# ---------------------------------------------------------------------------------------------
# Fit


def _scatter(pts: BenchPoints, y: np.ndarray) -> float | None:
    """Noise std of a channel from third differences along the command (per sheet)."""
    d3 = []
    for s in np.unique(pts.supply):
        m = (pts.supply == s) & np.isfinite(y)
        order = np.argsort(pts.pwm[m])
        ys = y[m][order]
        if ys.size >= 4:
            d3.append(ys[3:] - 3 * ys[2:-1] + 3 * ys[1:-2] - ys[:-3])
    if not d3:
        return None
    return float(1.4826 * np.median(np.abs(np.concatenate(d3))) / math.sqrt(20.0))


def channel_sigmas(pts: BenchPoints, floor: float = 0.01) -> dict:
    """{channel: weight std} (module docstring)."""
    out = {}
    for c in CHANNELS:
        y = getattr(pts, c)
        big = float(np.nanmax(np.abs(y))) if np.isfinite(y).any() else 1.0
        s = _scatter(pts, y) or 0.0
        out[c] = max(s, floor * big, 1e-12)
    return out


@dataclass
class SteadyFit:
    """A fitted steady-state model and its statistics."""

    model: SteadyModel
    values: dict
    estimates: list  # identification.fit.ParameterEstimate
    correlation: np.ndarray
    sigma: dict
    cost: float
    n_points: int
    n_residuals: int
    aic: float
    bic: float
    rms: dict  # channel -> rms error over the fitted points
    converged: bool
    message: str
    iterations: int
    warnings: list
    thruster: Thruster | None  # the fitted Healey thruster (None for Yoerger's model)
    template: Thruster  # the template the fit used (its dead band read off the data)
    notes: list = dataclasses.field(default_factory=list)  # statistics.CorrelationNote


def _residual_fn(model, template, rho, pts, sigma):
    data = {c: jnp.asarray(np.nan_to_num(getattr(pts, c))) for c in CHANNELS}
    mask = {c: jnp.asarray(np.isfinite(getattr(pts, c))) for c in CHANNELS}
    pwm, sup, inf = (jnp.asarray(pts.pwm), jnp.asarray(pts.supply), jnp.asarray(pts.inflow))

    def residual(theta):
        values = {p.name: _value(p, theta[i]) for i, p in enumerate(model.params)}
        pred = model.predict(values, template, rho, pwm, sup, inf)
        parts = [jnp.where(mask[c], (y - data[c]) / sigma[c], 0.0)
                 for c, y in zip(CHANNELS, pred, strict=True)]
        return jnp.concatenate(parts)

    return residual


def band_edges(points: Sequence[BenchPoints], neutral: float = 1500.0) -> list:
    """[(supply, edge)]: per sheet and side, midway between the largest |pwm - neutral| at
    which nothing turns (|rpm| below 3% of the sheet's largest: the ESC starts the motor with
    a jump to about 10%) and the smallest at which it does."""
    edges = []
    for p in points:
        x = p.pwm - neutral
        still = np.abs(p.omega) < 0.03 * np.nanmax(np.abs(p.omega))
        for side in (1.0, -1.0):
            a = side * x
            off = a[(a > 0) & still]
            on = a[(a > 0) & ~still]
            if on.size:
                lo = float(off.max()) if off.size else 0.0
                hi = float(on[on > lo].min()) if np.any(on > lo) else lo
                edges.append((float(p.supply[0]), 0.5 * (lo + hi)))
    if not edges:
        raise UserError("no point of the sheets lies in the ESC's dead band or outside it")
    return edges


def deadband_from_data(points: Sequence[BenchPoints], neutral: float = 1500.0) -> float:
    """The ESC's dead band [us] seen in the data: the median of :func:`band_edges`."""
    return float(np.median([e for _, e in band_edges(points, neutral)]))


def start_band_from_data(points: Sequence[BenchPoints], neutral: float = 1500.0) -> tuple:
    """(db, b): the dead band's edges against the supply, edge = db + b / supply, fitted by
    least squares to :func:`band_edges` (a motor that starts at a fixed voltage gives this
    form: ``auvjax.esc``). With one supply voltage b = 0 and db is the edge."""
    S, e = np.asarray(band_edges(points, neutral)).T
    if np.ptp(S) == 0:
        return float(np.median(e)), 0.0
    b, db = np.polyfit(1.0 / S, e, 1)
    return float(db), float(b)


def _fit_template(m: SteadyModel, template: Thruster, points) -> Thruster:
    """The template with the model's held values and the dead band read off the data: a fixed
    ``esc_deadband`` (the median edge), or for a model with a start voltage the edges' fit
    a + b / supply (:func:`start_band_from_data`) as ``esc_start_deadband`` = a and
    ``esc_start_voltage`` = b / (span - a), with the narrowest edge as ``esc_deadband``."""
    template = dataclasses.replace(template, **{k: jnp.asarray(v) for k, v in m.held})
    if not m.start:
        return dataclasses.replace(template, esc_start_voltage=None, esc_start_deadband=None,
                                   esc_deadband=jnp.asarray(deadband_from_data(points)))
    neutral, span = float(template.esc_neutral), float(template.esc_span)
    a, b = start_band_from_data(points, neutral)
    a = min(max(a, 0.0), span / 2)
    return dataclasses.replace(
        template, esc_deadband=jnp.asarray(min(e for _, e in band_edges(points, neutral))),
        esc_start_deadband=jnp.asarray(a), esc_start_voltage=jnp.asarray(max(b, 0.0) / (span - a)))


def _least_squares(m: SteadyModel, template, rho, pts, sigma, theta0, max_iterations, progress):
    """(result, theta, r, J^T J) of Levenberg-Marquardt on the weighted residuals from
    theta0."""
    from auvjax.optimize import levenberg_marquardt

    fn = _residual_fn(m, template, rho, pts, sigma)
    residual, jac = jax.jit(fn), jax.jit(jax.jacfwd(fn))

    def res(z):
        r = residual(jnp.asarray(z))
        return r, bool(jnp.all(jnp.isfinite(r)))

    def lin(z):
        r, ok = res(z)
        J = jac(jnp.asarray(z))
        ok = ok and bool(jnp.all(jnp.isfinite(J)))
        return r, ok, J.T @ J, J.T @ r

    out = levenberg_marquardt(res, lin, np.asarray(theta0, np.float64),
                              max_iterations=max_iterations, progress=progress)
    theta = np.asarray(out.x)
    r, _, A, _ = lin(theta)
    return out, theta, np.asarray(r), np.asarray(A)


def fit_steady(points: Sequence[BenchPoints], model: str = "healey-asym",
               template: Thruster | None = None, rho: float = 1000.0,
               sigma: dict | None = None, floor: float = 0.01, max_iterations: int = 300,
               rse_threshold: float = 0.02, corr_threshold: float = 0.95,
               progress=None) -> SteadyFit:
    """Fit a steady-state model (:data:`MODELS`) to bench points by Levenberg-Marquardt.

    Args:
        points: one or more sheets; template: the thruster whose other keys are kept
            (default :func:`t200_template`); rho: water density.
        sigma: {channel: weight std} (default :func:`channel_sigmas` of the points).
        floor: the weights' floor, a fraction of each channel's largest magnitude.

    Returns:
        :class:`SteadyFit` (standard errors widened by the residual variance when it exceeds
        1; correlations; identifiability as for log fits).
    """
    from identification.statistics import correlation, covariance, verdicts

    if model not in MODELS:
        raise UserError(f"model {model!r}: expected one of {', '.join(MODELS)}")
    m = MODELS[model]
    template = _fit_template(m, template or t200_template(), points)
    pts = concat(points)
    sigma = sigma or channel_sigmas(pts, floor)
    out, theta, r, A = _least_squares(m, template, rho, pts, sigma, np.zeros(len(m.params)),
                                      max_iterations, progress)
    n_res = int(sum(np.isfinite(getattr(pts, c)).sum() for c in CHANNELS))
    k = len(m.params)
    cost = 0.5 * float(r @ r)
    s2 = 2.0 * cost / max(n_res - k, 1)
    cov = covariance(A) * max(1.0, s2)
    values = {p.name: float(_value(p, theta[i])) for i, p in enumerate(m.params)}
    se = np.sqrt(np.diag(cov)) * np.abs([_dvalue(p, theta[i]) for i, p in enumerate(m.params)])
    corr = correlation(cov)
    names = [p.name for p in m.params]
    estimates, notes = verdicts(m.params, [values[n] for n in names], se, corr, rse_threshold,
                                corr_threshold,
                                () if out.converged else ("not judged: the fit did not converge",))
    notes = notes if out.converged else []
    warnings = [f"not identifiable: {e.name}: " + "; ".join(e.reasons)
                for e in estimates if e.reasons and out.converged]
    rss = float(r @ r)
    aic = n_res * math.log(rss / n_res) + 2 * k
    bic = n_res * math.log(rss / n_res) + k * math.log(n_res)
    pred = predict_values(m, values, template, rho, pts)
    rms = {c: float(np.sqrt(np.nanmean((pred[c] - getattr(pts, c)) ** 2))) for c in CHANNELS}
    return SteadyFit(m, values, estimates, corr, sigma, cost, len(pts), n_res, aic, bic, rms,
                     bool(out.converged), out.message, out.iterations, warnings,
                     None if m.name == "yoerger" else m.thruster(values, template), template,
                     notes)


def predict_values(model: SteadyModel, values: dict, template: Thruster, rho,
                   pts: BenchPoints) -> dict:
    """{channel: (N,) prediction} of a model with given values at the points' commands."""
    vals = {k: jnp.asarray(v) for k, v in values.items()}
    om, cur, th = model.predict(vals, template, rho, jnp.asarray(pts.pwm),
                                jnp.asarray(pts.supply), jnp.asarray(pts.inflow))
    return {"omega": np.asarray(om), "current": np.asarray(cur), "thrust": np.asarray(th)}


def predict(th: Thruster, rho, pwm, supply, inflow=0.0) -> dict:
    """Steady (omega [rad/s], supply current [A], thrust [N]) of a thruster with an ESC at
    commands ``pwm`` [us] and supply voltages ``supply`` [V] (arrays, broadcast)."""
    if not th.has_esc:
        raise UserError(f"thruster {th.name!r} has no ESC keys (esc_deadband, ...): it takes "
                        "voltages, not commands")
    om, cur, T = _healey_point(th, rho, jnp.asarray(pwm, jnp.float64),
                               jnp.asarray(supply, jnp.float64), inflow)
    return {"omega": np.asarray(om), "current": np.asarray(cur), "thrust": np.asarray(T)}


def heldout(points: Sequence[BenchPoints], model: str = "healey-asym", **kw) -> list:
    """Fit on all sheets but one, predict that one, for each: a list of dicts with the sheet,
    its supply voltage and the rms errors of rpm, current and thrust, each as a fraction of
    the sheet's largest magnitude of that channel."""
    out = []
    for i, p in enumerate(points):
        rest = [q for j, q in enumerate(points) if j != i]
        f = fit_steady(rest, model, **kw)
        pred = predict_values(f.model, f.values, f.template, kw.get("rho", 1000.0), p)
        row = dict(sheet=p.name, supply=float(p.supply[0]), converged=f.converged)
        for c in CHANNELS:
            y = getattr(p, c)
            row[c] = float(np.sqrt(np.nanmean((pred[c] - y) ** 2)) / np.nanmax(np.abs(y)))
        out.append(row)
    return out

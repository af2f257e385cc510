"""Calibration of AUViking's estimated coefficients to the seed report's figures.

``model.md`` lists the numbers of the reference vehicle (``auviking``) that are estimates, not
measurements: net buoyancy, the height of the centre of buoyancy (CB), the thrusters'
lateral position, the blade map's CLmax and CDmax, the duct length, gamma and dbeta, and the
rotational drag K. The seed reports what its own simulation of three manoeuvres gave
(model.md, "What the seed reports"). This module fits the estimates, within physically
plausible bounds (:data:`UNKNOWNS`, each with its justification), to those figures
(:data:`TARGETS`, each quoted with its source), using feature targets
(:mod:`identification.features`): Levenberg-Marquardt with forward-mode Jacobians through the
four runs (dive; surge with the fore-plane CP 1 in and 2 in above the CG; turn).

What is fitted and what is not is decided by the data, and said:

- :func:`calibrate` first computes the sensitivity of every target to every unknown and the
  standard errors all unknowns would have if fitted together (:func:`identification.
  features.sensitivity`): the targets cannot separate all of them (duct length and gamma
  enter only as K3 = rho A L gamma, which only sets the brief thrust lag the seed gives no
  number for; dbeta, CLmax and CDmax are three ways to set two numbers, the thrust and current
  at 12 V; nothing quantitative constrains roll or pitch damping). So a modest set is fitted
  (:data:`FITTED`), the rest keep their estimates, each with the reason.
- Three of the seed's figures cannot be fitted with the others (:data:`TARGETS`,
  ``fitted=False``, each with the reason): 77 W (no operating point of the seed's motor gives
  77 W of shaft power at 12 V, and its electrical power at 14 A is 168 W), 14 N per thruster
  in surge (with the seed's drag, which is not an estimate here, 2 x 14 N balances drag at
  0.9 m/s, not 0.7), and the turn's 0.1 m/s top speed (it pulls the thrust at 3 V below what
  the dive and surge imply). :func:`calibrate` refits with each of these added in turn
  (``checks``) and reports how far the others then move: the evidence.

The shipped result is ``auvjax/data/auviking-calibrated.toml`` (builtin name
``auviking-calibrated``), written by ``auvjax calibrate``; ``auvjax reproduce`` compares both
vehicles with the seed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from auvjax.fields import expand_paths, get_value
from auvjax.scenarios import BUILTIN as SCENARIOS
from auvjax.thruster import motor_constants
from auvjax.vehicle import Vehicle
from identification.feature_fit import FeatureFitResult, Sensitivity, fit_features, sensitivity
from identification.features import Run, Target

__all__ = [
    "CP_1IN",
    "CP_2IN",
    "SOURCE",
    "SeedTarget",
    "Unknown",
    "TARGETS",
    "UNKNOWNS",
    "FITTED",
    "LINKS",
    "runs",
    "targets",
    "calibrate",
    "CalibrationResult",
    "vehicle_comments",
    "HEADER",
]

CP_1IN = -0.0254  # fore-plane CP 1 in above the CG [m] (z down): the shipped value
CP_2IN = -0.0508  # 2 in above: the seed's second surge case
CALIBRATED_NAME = "AUViking-calibrated"
SOURCE = "model.md 'What the seed reports' (seed report, Test Cases 1-3)"


@dataclass(frozen=True)
class SeedTarget:
    """One of the seed's reported figures as a feature target.

    Attributes:
        target: the :class:`identification.features.Target` (tolerance 10% of the value).
        label: how the table names it.
        quote: the seed's words (model.md's table and the report's Test Cases).
        fitted: whether the calibration fits it by default.
        reason: why not, when it is not.
    """

    target: Target
    label: str
    quote: str
    fitted: bool = True
    reason: str = ""


def _t(name, run, feature, value, label, quote, fitted=True, reason="") -> SeedTarget:
    return SeedTarget(Target(name, run, feature, value, 0.1 * abs(value), SOURCE), label, quote,
                      fitted, reason)


TARGETS: tuple[SeedTarget, ...] = (
    _t("dive_depth", "dive", "depth_change", 6.0, "depth after 30 s [m]",
       "In 30 seconds it dives 6 m"),
    _t("dive_descent", "dive", "final:zdot", 0.25, "steady descent rate [m/s]",
       "attains a constant velocity of about 0.25 m/s"),
    _t("dive_current", "dive", "final:current3", 14.0, "motor current [A]",
       "the motors are drawing about 14 amps"),
    _t("dive_power", "dive", "final:power_shaft3", 77.0, "motor power [W] (shaft)",
       "At full speed, the motors consume 77 Watts", False,
       "no operating point of the seed's motor (K1, K2, Kh of its Table 1, not estimates) "
       "gives it: shaft power I (V - Ra I) peaks at V^2 / (4 Ra) at 12 V, below 77 W, and "
       "at 14 A the electrical power V I is 168 W; the shaft power follows from the current "
       "alone, so it adds nothing the current target does not"),
    _t("surge_thrust", "surge", "final:thrust1", 14.0, "steady thrust per thruster [N]",
       "The steady state thrust is about 14N for each thruster", False,
       "inconsistent with the seed's own speed: with its drag (Cd 1.07, A_x = W H, not "
       "estimates here) 2 x 14 N balances drag at about 0.9 m/s, while 0.7 m/s takes "
       "2 x 8.5 N; the dive's 0.25 m/s says the same (about 9 N at 12 V)"),
    _t("surge_top_speed", "surge", "top_speed", 0.7, "top speed [m/s]",
       "It reaches a top speed of about .7m/s"),
    _t("surge_distance", "surge", "distance", 18.0, "distance in 30 s [m]",
       "travels 18m in 30 seconds"),
    _t("surge_rise", "surge", "rise", 0.6, "rise, fore CP 1 in above the CG [m]",
       "rises ... about 0.6m in the first case"),
    _t("surge_2in_rise", "surge_2in", "rise", 1.2, "rise, fore CP 2 in above the CG [m]",
       "the vehicle rises 1.2 m in the second case"),
    _t("turn_top_speed", "turn", "top_speed", 0.1, "top speed [m/s]",
       "the vehicle reaches a top speed of .1 m/s", False,
       "conflicts with the dive and surge figures: the turn's speed is set by the thrust at "
       "3 V, which the map fitted to the 12-V figures fixes (motor constants are not "
       "estimates); fitting it as well lowers all thrust and misses the dive and surge"),
    _t("turn_yaw", "turn", "yaw_change", 2.0 * math.pi, "yaw change in 15 s [rad]",
       "the vehicle orientation about the z-axis changes by 2 pi (nearly a full turn)"),
)


@dataclass(frozen=True)
class Unknown:
    """An estimated coefficient of ``model.md`` and how the calibration treats it.

    Attributes:
        name: the parameter (a scalar path, or a glob tied to one value).
        label: what it is.
        bounds: physically plausible (lower, upper) for the fit, in the path's units.
        justification: why those bounds.
        fitted: whether :data:`FITTED` includes it.
        reason: why not, when it is not.
    """

    name: str
    label: str
    bounds: tuple[float, float]
    justification: str
    fitted: bool
    reason: str = ""
    step: float | None = None  # change the sensitivity table uses (default 10% of the value)


_W = 32.0 * 9.81  # the reference weight m g [N]; buoyancy bounds are relative to it

UNKNOWNS: tuple[Unknown, ...] = (
    Unknown(
        "body.buoyancy", "buoyancy B [N] (net B - W)", (_W - 5.0, _W + 10.0),
        "B - W from -5 N to +10 N (-1.6% to +3.2% of the weight, about -0.5 to +1 kg of "
        "trim): a vehicle trimmed for pool tests is within a kilogram of neutral, usually "
        "slightly positive so that it surfaces when it stops", True, step=1.0),
    Unknown(
        "body.center_of_buoyancy[2]", "CB height, z of r_B [m] (negative: above the CG)",
        (-0.06, -0.005),
        "CB 5 mm to 60 mm above the CG: the CB is the centroid of the displaced volume "
        "(near mid-height of the 0.146 m hull), the CG lies below it because the batteries "
        "and electronics sit under the shell (seed); more than 0.06 m (0.4 H) would put the "
        "CG on the bottom plate, less than 5 mm would leave pitch and roll barely stable",
        True),
    Unknown(
        "thrusters.port.position[1]", "horizontal thrusters' lateral position y [m] "
        "(starboard mirrored)", (-0.30, -0.15),
        "axis 0.15 m to 0.30 m from the centre line: the thrusters sit on the sides of the "
        "0.445 m wide hull (seed Fig. 4), a ducted 3 in propeller (outer radius about "
        "0.045 m) inside the hull's side at 0.18 m or outboard at 0.27 m, with a margin",
        False,
        "only the turn constrains it, through the yaw moment y T that rotational drag K_r "
        "balances: with the turn's yaw change alone y and K_r are one number, and only the "
        "turn's top speed (not fitted) separates them; K_r, the cruder estimate, is fitted"),
    Unknown(
        "thrusters.*.cl_max", "blade map CLmax (all thrusters)", (0.1, 1.5),
        "the map's lift is referred to the duct area pi R^2, so CLmax is a blade section's "
        "peak lift coefficient (about 1 to 1.5) times the blade area ratio (0.3 to 1 for "
        "small 3- and 4-bladed propellers)", True),
    Unknown(
        "thrusters.*.cd_max", "blade map CDmax (all thrusters)", (0.1, 1.5),
        "a blade section's drag coefficient broadside (1.2 to 2, flat plate) times the same "
        "blade area ratio", True),
    Unknown(
        "thrusters.*.duct_length", "duct length L [m]", (0.05, 0.20),
        "a 3 in propeller's duct is 0.5 to 2 diameters long", False,
        "enters only as K3 = rho A L gamma (with gamma), which sets only how fast the duct "
        "flow follows the propeller: the brief thrust lag, for which the seed gives no "
        "number (sensitivity of every figure: below 0.05 tolerances per unit change)"),
    Unknown(
        "thrusters.*.gamma", "duct inertia factor gamma", (0.2, 5.0),
        "an O(1) correction to the duct's fluid inertia (Healey et al.)", False,
        "as the duct length: only K3 = rho A L gamma, only the thrust lag"),
    Unknown(
        "thrusters.*.dbeta", "duct momentum factor dbeta", (0.2, 5.0),
        "an O(1) momentum-flux coefficient (Healey et al.)", False,
        "with CLmax and CDmax three coefficients set two numbers, the thrust and the current "
        "at 12 V; fitted together they are correlated above 0.98, so dbeta keeps its "
        "placeholder 1.0 and CLmax, CDmax absorb the difference"),
    Unknown(
        "drag.rotational[0]", "roll drag K_p [N m s^2]", (0.972 / 3, 3 * 0.972),
        "a factor 3 either way of eq. (15)'s estimate (see K_r)", False,
        "no quantitative target: the seed's turn reports only 'slight' roll"),
    Unknown(
        "drag.rotational[1]", "pitch drag K_q [N m s^2]", (1.811 / 3, 3 * 1.811),
        "a factor 3 either way of eq. (15)'s estimate (see K_r)", False,
        "only the surge's pitch oscillation damping depends on it, which the seed describes "
        "without a number; the rises hardly do (sensitivity below 0.2 tolerances)"),
    Unknown(
        "drag.rotational[2]", "yaw drag K_r [N m s^2]", (0.4499 / 3, 3 * 0.4499),
        "a factor 3 either way of eq. (15)'s estimate: it uses 2D rectangular-cylinder "
        "coefficients (0.9 to 2.7 over the aspect ratios), counts only the 4 leading half "
        "faces, and ignores 3D end effects and the appendages (thrusters, ducts)", True),
)

FITTED = tuple(u.name for u in UNKNOWNS if u.fitted)
TIES = tuple(u.name for u in UNKNOWNS if "*" in u.name)
# The starboard thruster mirrors the port one whenever the port's lateral position moves.
LINKS = {"thrusters.starboard.position[1]": ("thrusters.port.position[1]", -1.0)}

HEADER = """\
AUViking calibrated to the seed report's figures (model.md "What the seed reports").
Written by: auvjax calibrate --out auvjax/data/auviking-calibrated.toml
  (auvjax/studies/calibration.py: targets, bounds and their justification; the fit's report is
  docs/reproduction/calibration.md, the comparison docs/reproduction/README.md).
Start: the reference vehicle auviking (model.md's numbers). Fitted, within stated bounds, by
Levenberg-Marquardt through the dive, surge (CP 1 in and 2 in) and turn runs: each fitted
value's comment gives value +- standard error (each seed figure taken as known to 10%) and
the bounds. Every other value is the reference one.
SI units, body frame at the CG: x forward, y starboard, z down."""


def runs() -> list[Run]:
    """The seed's four runs: dive, surge with the fore CP 1 in and 2 in above the CG, turn."""
    return [
        Run("dive", SCENARIOS["dive"]),
        Run("surge", SCENARIOS["surge"], {"drag.cp_pos[0][2]": CP_1IN}),
        Run("surge_2in", SCENARIOS["surge"], {"drag.cp_pos[0][2]": CP_2IN}),
        Run("turn", SCENARIOS["turn"]),
    ]


def targets() -> list[Target]:
    """Every seed target (fitted or not), in :data:`TARGETS` order."""
    return [s.target for s in TARGETS]


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes:
        fit: the calibration (:class:`identification.features.FeatureFitResult`).
        sensitivity: of every target to every unknown at the calibrated vehicle, with the
            joint standard errors over the fitted targets.
        checks: {target name: the fit with that (not fitted) target added}.
        fitted_targets: names of the targets in the cost.
    """

    fit: FeatureFitResult
    sensitivity: Sensitivity | None
    checks: dict = field(default_factory=dict)
    fitted_targets: tuple = ()

    @property
    def vehicle(self) -> Vehicle:
        return self.fit.vehicle


def calibrate(
    vehicle: Vehicle,
    *,
    include: Sequence[str] = (),
    exclude: Sequence[str] = (),
    checks: bool = True,
    max_iterations: int = 50,
    progress: Callable | None = print,
) -> CalibrationResult:
    """Fit :data:`FITTED` to the seed's figures, within :data:`UNKNOWNS`' bounds.

    Args:
        vehicle: the starting vehicle (``auviking``).
        include: names of not-fitted targets to fit as well; exclude: fitted targets to drop.
        checks: refit once with each not-fitted target added (the evidence for leaving it
            out), reusing the compiled problem.
        max_iterations: Levenberg-Marquardt iterations per fit.
        progress: receives lines of progress text (None: silent).

    Raises:
        identification.features.FeatureError: unknown target names (before any compute).
    """
    from identification.features import FeatureError

    say = progress or (lambda s: None)
    names = [s.target.name for s in TARGETS]
    for n in (*include, *exclude):
        if n not in names:
            raise FeatureError(f"target {n!r}: not a seed target ({', '.join(names)})")
    fitted = [s.target.name for s in TARGETS
              if (s.fitted or s.target.name in include) and s.target.name not in exclude]
    if not fitted:
        raise FeatureError("every target is excluded: nothing to fit")
    bounds = {u.name: u.bounds for u in UNKNOWNS}
    free = list(FITTED)
    kw = dict(tie=[p for p in TIES if p in free], bounds={p: bounds[p] for p in free},
              links=LINKS, max_iterations=max_iterations)
    say(f"calibrate: fitting {', '.join(free)} to {len(fitted)} seed figures")
    fit = fit_features(vehicle, runs(), targets(), free, fitted=fitted, progress=say, **kw)
    fit.vehicle = dataclasses.replace(fit.vehicle, name=CALIBRATED_NAME)
    out = CalibrationResult(fit, None, fitted_targets=tuple(fitted))
    if checks:
        for s in TARGETS:
            n = s.target.name
            if n in fitted:
                continue
            say(f"check: refit with {n} added")
            out.checks[n] = fit_features(vehicle, runs(), targets(), free, fitted=fitted + [n],
                                         reuse=fit.problem, progress=None, **kw)
            say(f"  {out.checks[n].iterations} iterations, cost {out.checks[n].cost:.4g}")
    say("sensitivity of every target to every unknown at the calibrated vehicle")
    out.sensitivity = sensitivity(fit.vehicle, runs(), targets(), [u.name for u in UNKNOWNS],
                                  links=LINKS, fitted=fitted)
    return out


def motor_figures(vehicle: Vehicle, k: int, volts: float, current: float) -> dict[str, float]:
    """Shaft and electrical power of thruster k's motor at a current (model.md's motor).

    Returns: Ra [ohm], shaft power I (V - Ra I) [W], electrical V I [W], and the largest
    shaft power at this voltage V^2 / (4 Ra) [W], at I = V / (2 Ra) [A].
    """
    _, _, Ra = motor_constants(vehicle.thrusters[k])
    Ra = float(Ra)
    return dict(Ra=Ra, shaft=current * (volts - Ra * current), electrical=volts * current,
                shaft_max=volts**2 / (4.0 * Ra), current_at_max=volts / (2.0 * Ra))


_REFERENCE_NOTES = {
    "name": "the seed's AUViking, calibrated (auvjax calibrate)",
    "rho": "water density [kg/m^3] (the seed uses 1000)",
    "g": "[m/s^2]",
    "body.mass": "seed",
    "body.inertia": "uniform box about the CG (estimate; no target constrains it)",
    "body.added_mass": "X_udot (seed, F = 2.0), the rest by strip theory",
    "body.buoyancy": "neutral: B = m g [N] (estimate)",
    "body.center_of_buoyancy": "CB 2 cm above the CG (estimate)",
    "body.dimensions": "L W H: 23.5 x 17.5 x 5.75 in (seed)",
    "drag.cd": "cube (White), seed",
    "drag.area": "W H, L H, L W",
    "drag.cp_pos": "fore-plane CP 1 in above the CG (seed)",
    "drag.cp_neg": "face centres",
    "drag.rotational": "K_p K_q K_r [N m s^2], seed eq. (15)",
    "position": "estimate",
    "direction": "",
    "K1": "seed Table 1, 12 V Globe motor",
    "radius": "3 in propeller",
    "pitch": "45 deg",
    "duct_area": "pi R^2",
    "duct_length": "estimate",
    "gamma": "placeholder",
    "dbeta": "placeholder",
    "cl_max": "bollard point at 12 V: T = 14 N, I = 14 A",
    "cd_max": "",
}
_COMPONENT = {"body.center_of_buoyancy": ("x", "y", "z"), "drag.rotational": ("K_p", "K_q", "K_r"),
              "position": ("x", "y", "z")}


def vehicle_comments(result: CalibrationResult) -> dict[str, str]:
    """End-of-line comments for the calibrated vehicle file: how each value was obtained.

    A fitted value says ``fitted v +- se (bounds lo to hi; reference v0)``; a linked one
    (the starboard thruster's y) says whose mirror it is; every other value keeps the
    reference file's note, and an unknown that was not fitted says why.
    """
    fit = result.fit
    by_name = {u.name: u for u in UNKNOWNS}
    notes: dict[str, list[str]] = {}

    def leaf(path: str) -> tuple[str, int | None]:
        m = re.fullmatch(r"(.*?)(?:\[(\d+)\])?", path)
        return m.group(1), (int(m.group(2)) if m.group(2) is not None else None)

    def label(base: str, i: int | None) -> str:
        key = base.rsplit(".", 1)[-1] if base.startswith("thrusters.") else base
        return f"{_COMPONENT[key][i]} " if i is not None and key in _COMPONENT else ""

    W = float(fit.vehicle.body.mass * fit.vehicle.g)
    for e in fit.estimates:
        lo, hi = by_name[e.name].bounds
        text = (f"fitted {e.value:.5g} +- {e.std_error:.2g} (bounds {lo:.4g} to {hi:.4g}; "
                f"reference {e.initial:.5g})")
        if e.name == "body.buoyancy":
            text += f": net B - W = {e.value - W:+.2g} N"
        for p in e.paths:
            base, i = leaf(p)
            notes.setdefault(base, []).append(label(base, i) + text)
    for dep, (src, factor) in LINKS.items():
        if any(src in e.paths for e in fit.estimates):
            base, i = leaf(dep)
            notes.setdefault(base, []).append(f"{label(base, i)}= {factor:g} x {src} (mirror)")
    not_fitted = {}
    for u in UNKNOWNS:
        if not u.fitted:
            for p in expand_paths(fit.vehicle, u.name):
                base, i = leaf(p)
                not_fitted.setdefault(base, []).append(
                    f"{label(base, i)}not calibrated: {u.reason.split(':')[0].split(';')[0]}")
    out = {}
    leaves = set(_REFERENCE_NOTES) | set(notes) | set(not_fitted)
    for t in fit.vehicle.thrusters:
        leaves |= {f"thrusters.{t.name}.{k}" for k in _REFERENCE_NOTES if "." not in k
                   and k not in ("name", "rho", "g")}
    for key in sorted(leaves):
        short = key.rsplit(".", 1)[-1] if key.startswith("thrusters.") else key
        ref = _REFERENCE_NOTES.get(short, _REFERENCE_NOTES.get(key, ""))
        if key.startswith("thrusters.vertical.position"):
            ref = "through the centre (seed)"
        parts = notes.get(key, []) + not_fitted.get(key, [])
        if parts and key in notes and _COMPONENT.get(short) and ref:
            parts.append(f"the rest as the reference: {ref}")
        elif not parts or key not in notes:
            parts = ([ref] if ref else []) + parts
        if parts:
            out[key] = "; ".join(parts)
    return out


def unknown_paths(vehicle: Vehicle) -> dict[str, list[str]]:
    """{unknown name: its scalar paths} for a vehicle."""
    return {u.name: expand_paths(vehicle, u.name) for u in UNKNOWNS}


def unknown_value(vehicle: Vehicle, name: str) -> float:
    """An unknown's value (a tied glob: the mean of its matches)."""
    return float(np.mean([float(get_value(vehicle, p)) for p in expand_paths(vehicle, name)]))


def _if_also_fitted(sens: Sensitivity, fitted_targets: Sequence[str]) -> dict[str, dict]:
    """For each unknown not fitted: its relative standard error, and its most correlated
    partner, if it were fitted together with :data:`FITTED` (from the sensitivity matrix)."""
    from identification.statistics import covariance

    rows = np.array([t in fitted_targets for t in sens.targets])
    base = [sens.parameters.index(n) for n in FITTED if n in sens.parameters]
    out = {}
    for j, name in enumerate(sens.parameters):
        if name in FITTED:
            continue
        cols = base + [j]
        S = sens.matrix[np.ix_(rows, cols)]
        cov = covariance(S.T @ S)
        sd = np.sqrt(np.diag(cov))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov[-1] / (sd[-1] * sd)
        partner, c_max = None, 0.0
        for k, c in enumerate(corr[:-1]):
            if np.isfinite(c) and abs(c) > abs(c_max):
                partner, c_max = sens.parameters[cols[k]], float(c)
        out[name] = dict(relative_std_error=float(sd[-1]), partner=partner,
                         correlation=c_max)
    return out


def report(result: CalibrationResult) -> dict:
    """The calibration as a JSON-ready dict: targets, parameters, sensitivities, checks."""
    fit = result.fit
    seeds = {s.target.name: s for s in TARGETS}
    unknowns = {u.name: u for u in UNKNOWNS}

    def targets_of(f: FeatureFitResult) -> list[dict]:
        return [dict(name=t.name, run=t.run, feature=t.feature, seed=t.target,
                     tolerance=t.tolerance, reference=t.start, value=t.value,
                     residual=t.residual, relative_error=t.relative_error, fitted=t.fitted)
                for t in f.targets]

    def estimates_of(f: FeatureFitResult) -> list[dict]:
        return [dict(name=e.name, value=e.value, reference=e.initial, std_error=e.std_error,
                     relative_std_error=e.relative_std_error, identifiable=e.identifiable,
                     reasons=list(e.reasons), bounds=list(unknowns[e.name].bounds))
                for e in f.estimates]

    out = dict(
        command="auvjax calibrate --out auvjax/data/auviking-calibrated.toml "
                "--report docs/reproduction/calibration.md",
        source=SOURCE,
        fitted_targets=list(result.fitted_targets),
        targets=[dict(t, label=seeds[t["name"]].label, quote=seeds[t["name"]].quote,
                      reason=seeds[t["name"]].reason) for t in targets_of(fit)],
        parameters=estimates_of(fit),
        correlation=dict(names=[e.name for e in fit.estimates],
                         matrix=np.asarray(fit.correlation).tolist()),
        unknowns=[dict(name=u.name, label=u.label, bounds=list(u.bounds),
                       justification=u.justification, fitted=u.fitted, reason=u.reason)
                  for u in UNKNOWNS],
        optimizer=dict(iterations=fit.iterations, converged=fit.converged, message=fit.message,
                       cost=fit.cost, wall_time_s=fit.wall_time_s,
                       compile_time_s=fit.compile_time_s),
        warnings=list(fit.warnings),
        checks={n: dict(targets=targets_of(c), parameters=estimates_of(c),
                        iterations=c.iterations, converged=c.converged, cost=c.cost)
                for n, c in result.checks.items()},
    )
    sens = result.sensitivity
    if sens is not None:
        steps = []
        for name, value in zip(sens.parameters, sens.values, strict=True):
            u = unknowns[name]
            steps.append(u.step if u.step is not None else 0.1 * abs(value))
        scaled = sens.matrix * (np.asarray(steps) / np.abs(sens.values))[None, :]
        out["sensitivity"] = dict(
            parameters=list(sens.parameters), targets=list(sens.targets),
            values=sens.values.tolist(), steps=steps,
            per_step=scaled.tolist(),
            if_also_fitted=_if_also_fitted(sens, result.fitted_targets),
        )
    return out


def _g(x: float, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "inf" if x is not None and x > 0 else "n/a"
    return f"{x:.{digits}g}"


def report_markdown(rep: dict) -> str:
    """:func:`report` as a markdown page (``docs/reproduction/calibration.md``)."""
    L = _md_intro(rep) + _md_targets(rep["targets"]) + _md_parameters(rep)
    L += _md_unknowns(rep["unknowns"])
    if "sensitivity" in rep:
        L += _md_sensitivity(rep["sensitivity"])
    if rep["checks"]:
        L += _md_checks(rep["checks"], rep["optimizer"]["cost"])
    if rep["warnings"]:
        L += ["", "## Warnings of the fit", ""] + [f"- {w}" for w in rep["warnings"]]
    return "\n".join(L).rstrip() + "\n"


def _md_intro(rep: dict) -> list[str]:
    """The page's title, the method and the optimiser's outcome."""
    L = ["# Calibration of AUViking to the seed report's figures", ""]
    L += [f"Written by `{rep['command']}` (auvjax/studies/calibration.py: the targets, the "
          "bounds and their justification). Targets: the seed's reported figures, "
          f"{rep['source']}; each taken as known to 10% (its tolerance, the weight of its "
          "residual and one standard deviation in the standard errors). Fit: "
          "Levenberg-Marquardt (`identification.feature_fit.fit_features`) with forward-mode "
          "Jacobians through the four runs, bounded parameters by scaled sigmoids "
          "(`identification.parameters`).", ""]
    o = rep["optimizer"]
    L += [f"Optimiser: {o['message']}; {o['iterations']} iterations, cost {o['cost']:.4g} "
          f"(1/2 sum of squared residuals in tolerances), {o['wall_time_s']:.0f} s "
          f"({o['compile_time_s']:.0f} s of it compiling).", ""]
    return L


def _md_targets(targets: list[dict]) -> list[str]:
    L = ["## Targets", "",
         "| target | seed | reference | calibrated | residual [tol] | fitted | why not |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for t in targets:
        L.append(f"| {t['label']} | {_g(t['seed'])} | {_g(t['reference'], 4)} | "
                 f"{_g(t['value'], 4)} | {t['residual']:+.2f} | "
                 f"{'yes' if t['fitted'] else 'no'} | {t['reason']} |")
    return L


def _md_parameters(rep: dict) -> list[str]:
    """The fitted values with their standard errors, then their correlations."""
    L = ["", "## Parameters", "",
         "Each fitted value with its standard error (delta method from (J^T J)^-1), and "
         "whether the targets pin it down (relative standard error at most 10%, which "
         "carries the correlations; pairs correlated above 0.95 are noted in the warnings "
         "below).", "",
         "| parameter | bounds | reference | calibrated | std error | rel. | identifiable |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for e in rep["parameters"]:
        lo, hi = e["bounds"]
        L.append(f"| `{e['name']}` | {_g(lo, 4)} to {_g(hi, 4)} | {_g(e['reference'], 5)} | "
                 f"{_g(e['value'], 5)} | {_g(e['std_error'], 2)} | "
                 f"{100 * e['relative_std_error']:.0f}% | "
                 f"{'yes' if e['identifiable'] else 'no: ' + '; '.join(e['reasons'])} |")
    c = rep["correlation"]
    L += ["", "Correlations of the fitted values:", "",
          "| | " + " | ".join(f"`{n}`" for n in c["names"]) + " |",
          "| --- " * (len(c["names"]) + 1) + "|"]
    for n, row in zip(c["names"], c["matrix"], strict=True):
        L.append(f"| `{n}` | " + " | ".join(f"{x:+.2f}" for x in row) + " |")
    return L


def _md_unknowns(unknowns: list[dict]) -> list[str]:
    L = ["", "## Every unknown: bounds, justification, and whether it is fitted", "",
         "| unknown | bounds | why these bounds | fitted | why not |",
         "| --- | --- | --- | --- | --- |"]
    for u in unknowns:
        lo, hi = u["bounds"]
        L.append(f"| `{u['name']}`: {u['label']} | {_g(lo, 4)} to {_g(hi, 4)} | "
                 f"{u['justification']} | {'yes' if u['fitted'] else 'no'} | {u['reason']} |")
    return L


def _md_sensitivity(s: dict) -> list[str]:
    """Which target constrains which parameter, and the unknowns left out if fitted too."""
    L = ["", "## Which target constrains which parameter", "",
         "Change of each target, in tolerances (10% of the seed's figure), for a step of "
         "each unknown at the calibrated vehicle (step: 10% of its value; 1 N for the "
         "buoyancy). A column of near-zeros is a parameter no figure constrains.", "",
         "| target | " + " | ".join(f"`{p}` ({_g(st, 2)})" for p, st in
                                   zip(s["parameters"], s["steps"], strict=True)) + " |",
         "| --- " * (len(s["parameters"]) + 1) + "|"]
    for tname, row in zip(s["targets"], s["per_step"], strict=True):
        L.append(f"| {tname} | " + " | ".join(f"{x:+.2f}" for x in row) + " |")
    L += ["", "Each unknown that is not fitted, if it were fitted together with the fitted "
          "ones (relative standard error; its most correlated partner):", "",
          "| unknown | rel. std error | most correlated with |", "| --- | --- | --- |"]
    for name, d in s["if_also_fitted"].items():
        rse = d["relative_std_error"]
        rse_s = f"{100 * rse:.3g}%" if math.isfinite(rse) else "inf (not separable)"
        part = f"`{d['partner']}` ({d['correlation']:+.3f})" if d["partner"] else "n/a"
        L.append(f"| `{name}` | {rse_s} | {part} |")
    return L


def _md_checks(checks: dict, cost: float) -> list[str]:
    """Each left-out figure fitted as well: where the fit goes (``cost``: the calibration's)."""
    L = ["", "## Checks: the figures left out, fitted as well", "",
         "Each figure the calibration leaves out, added to the fit (the others kept): "
         "where the fit then goes. If a figure were consistent with the others, adding "
         "it would cost nothing; these show what it costs.", ""]
    for name, ch in checks.items():
        L += [f"### with `{name}`", "",
              f"{ch['iterations']} iterations, cost {ch['cost']:.4g} (the calibration's: "
              f"{cost:.4g}).", "",
              "| target | seed | this fit | residual [tol] | fitted |",
              "| --- | --- | --- | --- | --- |"]
        for t in ch["targets"]:
            L.append(f"| {t['name']} | {_g(t['seed'])} | {_g(t['value'], 4)} | "
                     f"{t['residual']:+.2f} | {'yes' if t['fitted'] else 'no'} |")
        L += ["", "| parameter | value | std error |", "| --- | --- | --- |"]
        for e in ch["parameters"]:
            L.append(f"| `{e['name']}` | {_g(e['value'], 5)} | {_g(e['std_error'], 2)} |")
        L.append("")
    return L

"""Calibration of AUViking's estimated coefficients to the seed report's figures.

The estimates and the figures, with their bounds, sources and reasons, are in
:mod:`auvjax.studies.calibration_targets`. This module fits the estimates, within those bounds,
to those figures, using feature targets (:mod:`identification.features`): Levenberg-Marquardt
with forward-mode Jacobians through the four runs (dive; surge with the fore-plane CP 1 in and
2 in above the CG; turn).

What is fitted and what is not is decided by the data, and said:

- :func:`calibrate` first computes the sensitivity of every target to every unknown and the
  standard errors all unknowns would have if fitted together (:func:`identification.
  features.sensitivity`): the targets cannot separate all of them, so a modest set is fitted
  (:data:`~auvjax.studies.calibration_targets.FITTED`), the rest keep their estimates, each
  with the reason.
- Three of the seed's figures cannot be fitted with the others (``fitted=False`` in
  :data:`~auvjax.studies.calibration_targets.TARGETS`, each with the reason);
  :func:`calibrate` refits with each of these added in turn (``checks``) and reports how far
  the others then move: the evidence.

The shipped result is ``auvjax/data/auviking-calibrated.toml`` (builtin name
``auviking-calibrated``), written by ``auvjax calibrate`` with :data:`HEADER` and
:func:`vehicle_comments`; its report is :mod:`auvjax.studies.calibration_report`;
``auvjax reproduce`` compares both vehicles with the seed.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from auvjax.fields import expand_paths
from auvjax.studies.calibration_targets import FITTED, LINKS, TARGETS, TIES, UNKNOWNS, runs, targets
from auvjax.vehicle import Vehicle
from identification.feature_fit import FeatureFitResult, Sensitivity, fit_features, sensitivity

__all__ = [
    "calibrate",
    "CalibrationResult",
    "vehicle_comments",
    "HEADER",
]

CALIBRATED_NAME = "AUViking-calibrated"

HEADER = """\
AUViking calibrated to the seed report's figures (model.md "What the seed reports").
Written by: auvjax calibrate --out auvjax/data/auviking-calibrated.toml
  (auvjax/studies/calibration_targets.py: targets, bounds and their justification; the fit's
  report is docs/reproduction/calibration.md, the comparison docs/reproduction/README.md).
Start: the reference vehicle auviking (model.md's numbers). Fitted, within stated bounds, by
Levenberg-Marquardt through the dive, surge (CP 1 in and 2 in) and turn runs: each fitted
value's comment gives value +- standard error (each seed figure taken as known to 10%) and
the bounds. Every other value is the reference one.
SI units, body frame at the CG: x forward, y starboard, z down."""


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

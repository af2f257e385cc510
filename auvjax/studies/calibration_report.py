"""The calibration's report: a JSON-ready dict and its markdown page.

:func:`report` turns a :class:`auvjax.studies.calibration.CalibrationResult` into the dict
``auvjax calibrate --report`` writes as the ``.json`` twin; :func:`report_markdown` renders it
as ``docs/reproduction/calibration.md`` (targets, parameters and correlations, every unknown
with its bounds and justification, the sensitivities, and the checks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from auvjax.studies.calibration import CalibrationResult
from auvjax.studies.calibration_targets import FITTED, SOURCE, TARGETS, UNKNOWNS
from identification.feature_fit import FeatureFitResult, Sensitivity

__all__ = ["report", "report_markdown"]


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
    L += [f"Written by `{rep['command']}` (auvjax/studies/calibration_targets.py: the targets, the "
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

"""What a fit reports: ``fit.json``, a text summary, and the fitted vehicle file.

``fit.json`` (written atomically) holds at least::

    {"parameters": {"drag.cd[0]": {"value", "initial", "std_error", "identifiable", ...}, ...},
     "channels": {"z": {"nrmse", "fit_percent", ...}, ...},
     "iterations", "converged", "cost", "wall_time_s", ...}

with every scalar named by its full path (a tied group lists each of its paths, with the shared
value and a ``tied`` list). Infinite or undefined numbers (a standard error the data cannot
bound) are written as ``null``.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping

import numpy as np

from auvjax.io import atomic_write_text
from auvjax.vehicle import Vehicle
from auvjax.vehicle_file import save_vehicle
from identification.fit import FitResult, truth_comparison
from identification.fit_statistics import correlated_residuals_note

__all__ = ["report_dict", "write_report", "format_summary", "save_fitted_vehicle", "leaf_of",
           "prediction_dict", "write_prediction"]


def _num(x):
    """A JSON-safe number: None for NaN / inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def leaf_of(path: str) -> str:
    """The vehicle-file key of a scalar path: ``drag.cd[2]`` -> ``drag.cd``."""
    return re.sub(r"(\[\d+\])+$", "", path)


def _parameters(result: FitResult, cmp: dict) -> dict:
    """{scalar path: its estimate} (a tied group's entry under each of its paths)."""
    params = {}
    for e in result.estimates:
        entry = {
            "value": _num(e.value),
            "initial": _num(e.initial),
            "std_error": _num(e.std_error),
            "identifiable": bool(e.identifiable),
            "relative_std_error": _num(e.relative_std_error),
            "transform": e.transform,
            "reasons": list(e.reasons),
        }
        if len(e.paths) > 1:
            entry["tied"] = list(e.paths)
        if e.name in cmp:
            entry.update({k: _num(v) for k, v in cmp[e.name].items()})
        for p in e.paths:
            params[p] = dict(entry)
    return params


def _channels(result: FitResult) -> dict:
    """{channel: fit quality and noise} over every log."""
    return {
        c: {
            "nrmse": _num(f.nrmse),
            "fit_percent": _num(f.fit_percent),
            "rmse": _num(f.rmse),
            "samples": f.n,
            "noise_std": _num(f.noise_std),
            "noise_estimated": bool(result.noise_estimated.get(c, False)),
            "noise_from_data": _num(result.noise_from_data.get(c)),
            "noise_from_residuals": _num(result.noise_from_residuals.get(c)),
        }
        for c, f in result.channels.items()
    }


def _logs(result: FitResult) -> dict:
    """{log name: its path, mode, duration and per-channel fit quality}."""
    logs = {}
    for log in result.problem.logs:
        logs[log.name] = {
            "path": log.path,
            "mode": log.mode,
            "duration_s": log.duration,
            "channels": {
                c: {"nrmse": _num(f.nrmse), "fit_percent": _num(f.fit_percent),
                    "rmse": _num(f.rmse), "samples": f.n}
                for c, f in result.per_log.get(log.name, {}).items()
            },
        }
    return logs


def _search(result: FitResult) -> dict:
    """How the fit went: iterations, cost, times, the sizes of the problem, its rounds."""
    return {
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "cost": _num(result.cost),
        "wall_time_s": _num(result.wall_time_s),
        "optimizer": result.optimizer,
        "message": result.message,
        "compile_time_s": _num(result.compile_time_s),
        "residual_variance": _num(result.residual_variance),
        "residual_correlation_factor": _num(result.residual_correlation),
        "samples": int(result.problem.n_measurements),
        "free_values": int(result.space.n),
        "free_state_entries": int(result.problem.size - result.space.n),
        "rounds": [
            {"iterations": r.iterations, "cost": _num(r.cost), "converged": bool(r.converged),
             "message": r.message, "evaluations": r.evaluations, "jacobians": r.jacobians,
             "wall_time_s": _num(r.wall_time_s)}
            for r in result.rounds
        ],
    }


def report_dict(result: FitResult, truth: Vehicle | None = None) -> dict:
    """The content of ``fit.json`` (see module docstring); ``truth`` adds the comparison."""
    cmp = truth_comparison(result, truth) if truth is not None else {}
    corr = [[_num(v) for v in row] for row in np.asarray(result.correlation)]
    s = result.settings
    return {
        "parameters": _parameters(result, cmp),
        "channels": _channels(result),
        **_search(result),
        "initial_states": {
            st.name: {"value": _num(st.value), "initial": _num(st.initial),
                      "std_error": _num(st.std_error)}
            for st in result.states
        },
        "correlation": {"names": list(result.corr_names), "matrix": corr},
        "identifiability": {"rse_threshold": result.rse_threshold,
                            "corr_threshold": result.corr_threshold},
        "correlation_notes": [n.as_dict() for n in result.correlation_notes],
        "warnings": list(result.warnings),
        "misfit": bool(result.misfit),
        "checks": [
            {"log": c.log, "channel": c.channel, "n": c.n, "rms_over_noise": _num(c.rms_ratio),
             "limit": _num(c.limit), "ok": bool(c.ok)}
            for c in result.checks
        ],
        "notes": list(result.notes) + correlated_residuals_note(result.residual_correlation),
        "logs": _logs(result),
        "settings": {
            "dt": s.dt, "interpolation": s.interpolation, "piece_s": s.piece,
            "segment_s": s.segment, "free_initial": list(s.free_initial),
            "initial_window_s": s.initial_window, "continuity": s.continuity,
        },
    }


def write_report(result: FitResult, path: str | os.PathLike, truth: Vehicle | None = None) -> None:
    """Write ``fit.json`` atomically."""
    atomic_write_text(path, json.dumps(report_dict(result, truth), indent=2) + "\n")


def prediction_dict(pred) -> dict:
    """What ``auvjax predict --report`` writes: per channel the Fit % over t >= window (the
    System Identification Toolbox's compare measure), its samples and RMSE; the initial state
    and biases estimated from the window; whether the run simulated to the end."""
    return {
        "log": pred.log.path,
        "window_s": pred.window,
        "fit_measure": "100 (1 - ||y - yhat|| / ||y - mean(y)||) over t >= window",
        "channels": {c: {"fit_percent": _num(f.fit_percent), "nrmse": _num(f.nrmse),
                         "rmse": _num(f.rmse), "n": f.n} for c, f in pred.scores.items()},
        "start": {s.name: _num(s.value) for s in pred.start},
        "ok": pred.ok,
        "message": pred.message,
        "iterations": pred.iterations,
    }


def write_prediction(pred, path: str | os.PathLike) -> None:
    """Write :func:`prediction_dict` as JSON, atomically."""
    atomic_write_text(path, json.dumps(prediction_dict(pred), indent=2) + "\n")


def _fmt(x: float, digits: int = 6) -> str:
    if x is None or not math.isfinite(x):
        return "inf" if x is not None and math.isinf(x) else "-"
    return f"{x:.{digits}g}"


def format_summary(result: FitResult, truth: Vehicle | None = None) -> str:
    """Readable tables: parameters (with truth if given), channels, warnings."""
    cmp = truth_comparison(result, truth) if truth is not None else {}
    lines = []
    head = (f"  {'parameter':<28} {'initial':>10} {'fitted':>12} {'std error':>11} "
            f"{'rel':>8}  ident.")
    if cmp:
        head += f"  {'truth':>10} {'error':>8} {'err/se':>7}"
    lines.append(head)
    for e in result.estimates:
        rse = e.relative_std_error
        rel = (f"{100 * rse:.3g}%" if math.isfinite(rse) and rse < 1e4
               else ("inf" if not math.isfinite(rse) else ">1e6%"))
        row = (f"  {e.name:<28} {_fmt(e.initial):>10} {_fmt(e.value, 7):>12} "
               f"{_fmt(e.std_error, 3):>11} {rel:>8}  {'yes' if e.identifiable else 'NO':>5}")
        if e.name in cmp:
            c = cmp[e.name]
            row += (f"  {_fmt(c['truth']):>10} {100 * c['relative_error']:>7.2f}% "
                    f"{c['error_in_std_errors']:>7.2f}")
        lines.append(row)
    for stt in result.states:
        if stt.name.startswith("initial"):
            lines.append(f"  {stt.name:<28} {_fmt(stt.initial):>10} {_fmt(stt.value, 7):>12} "
                         f"{_fmt(stt.std_error, 3):>11}")
    lines.append("")
    lines.append(f"  {'channel':<10} {'samples':>8} {'noise std':>10} {'rmse':>10} "
                 f"{'NRMSE':>8} {'fit %':>8}")
    for c, f in result.channels.items():
        est = "*" if result.noise_estimated.get(c) else " "
        lines.append(f"  {c:<10} {f.n:>8} {_fmt(f.noise_std, 3):>9}{est} {_fmt(f.rmse, 3):>10} "
                     f"{f.nrmse:>8.4f} {f.fit_percent:>8.2f}")
    lines.append("  (* noise std estimated: from the data's third differences, replaced by the"
                 " residuals' when those differ by more than 25%)")
    return "\n".join(lines)


def save_fitted_vehicle(result: FitResult, path: str | os.PathLike,
                        sources: Mapping[str, str] | None = None) -> None:
    """Write the fitted vehicle TOML (``auvjax simulate`` loads it), each fitted key
    commented with value +- standard error and the starting value."""
    notes: dict[str, list[str]] = {}
    for e in result.estimates:
        for p in e.paths:
            idx = p[len(leaf_of(p)):]
            txt = (f"{idx + ' ' if idx else ''}fitted {e.value:.6g} +- {_fmt(e.std_error, 2)} "
                   f"(start {e.initial:.6g}{'' if e.identifiable else ', NOT identifiable'})")
            notes.setdefault(leaf_of(p), []).append(txt)
    comments = {k: "; ".join(v) for k, v in notes.items()}
    logs = ", ".join(log.path for log in result.problem.logs)
    header = (f"{result.vehicle.name}, fitted by auvjax fit ({result.optimizer}, "
              f"{result.iterations} iterations, "
              f"{'converged' if result.converged else 'NOT converged: ' + result.message})"
              + ("\nMISFIT: some channels' residuals exceed their noise (see the fit report)"
                 if result.misfit else "")
              + "".join(f"\ncorrelated: {n.text}" for n in result.correlation_notes)
              + "".join(f"\nnote: {n}" for n in correlated_residuals_note(
                  result.residual_correlation))
              + f"\nfrom logs: {logs}")
    if sources:
        header += "\n" + "\n".join(f"{k}: {v}" for k, v in sources.items())
    save_vehicle(result.vehicle, path, comments=comments, header=header)

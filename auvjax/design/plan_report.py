"""The report of a planned tank test: plan vs standard manoeuvres, as a dict and as markdown.

Pure functions of the plan (:class:`auvjax.design.experiment.PlanResult`) and the two
predictions (:func:`auvjax.design.planning.predict`, the fit's own information: the plan's
runs and the standard dive, surge, turn and zigzag with the same sensors and total duration);
the command writes them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["plan_report", "report_markdown", "not_reached"]


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _criteria(pr) -> dict:
    return {"log_det_information": _num(pr.log_det), "trace_covariance": _num(pr.trace_cov),
            "largest_relative_std_error": _num(pr.worst_rse)}


def _parameters(pr) -> dict:
    alone = pr.alone or (None,) * len(pr.estimates)
    return {e.name: {"value": e.value, "predicted_std_error": _num(e.std_error),
                     "predicted_relative_std_error": _num(e.relative_std_error),
                     "predicted_relative_std_error_alone": None if a is None else _num(a),
                     "identifiable": e.identifiable, "reasons": list(e.reasons)}
            for e, a in zip(pr.estimates, alone, strict=True)}


_AXES = ("roll", "pitch", "yaw")


def _authority(vehicle, axis: int) -> float:
    """The thrusters' largest moment arm about a body axis, |(r_k x d_k)[axis]| [m]."""
    import numpy as np

    arms = [abs(float(np.cross(np.asarray(t.position), np.asarray(t.direction))[axis]))
            for t in vehicle.thrusters]
    return max(arms, default=0.0)


def _why(i: int, plan_pred, vehicle=None, result=None, limit_deg=None,
         rest: float = 0.0) -> list[str]:
    """Why coefficient i stays poorly determined, from the plan itself: the coefficient it is
    most correlated with and, for rotational drag, how much the runs excite that axis."""
    import numpy as np

    est = plan_pred.estimates[i]
    out = []
    corr = np.asarray(plan_pred.correlation, float)
    if corr.shape[0] > 1:
        row = np.where(np.arange(corr.shape[0]) == i, 0.0, np.abs(corr[i]))
        j = int(np.argmax(row))
        out.append(f"most correlated with {plan_pred.estimates[j].name} ({corr[i, j]:+.2f})")
        if plan_pred.alone:
            a = plan_pred.alone[i]
            if math.isfinite(a) and a > 0:
                out.append(f"with every other coefficient known the runs would give it "
                           f"{_pct(a)} (the correlations with the others multiply its error "
                           f"by {est.relative_std_error / a:.3g}, the rest is how little the "
                           "runs excite it)")
    if vehicle is not None and est.name.startswith("drag.rotational[") and result is not None:
        axis = int(est.name[len("drag.rotational["):-1])
        arm = _authority(vehicle, axis)
        if axis < 2:
            reach = float(np.max(np.asarray(result.attitude)[:, axis]))
            lim = f" of the {limit_deg:g} deg limit" if limit_deg else ""
            out.append(f"the runs reach at most {reach:.3g} deg of {_AXES[axis]}{lim}")
        if arm < 1e-3:
            out.append(f"no thruster has a moment arm about the body's {_AXES[axis]} axis "
                       f"(largest {arm:.2g} m): the inputs reach {_AXES[axis]} only through "
                       "its coupling with the other motions")
            if rest > 0 and axis < 2:
                out.append(f"every run must end at rest (--rest {rest:g}), and {_AXES[axis]} "
                           "that the inputs cannot stop dies out slowly by itself (quadratic "
                           "damping), so the runs can rock little; without --rest they may")
        else:
            out.append(f"the thrusters' largest moment arm about that axis is {arm:.3g} m")
    if est.name.endswith(".gamma") and result is not None and len(result.times) > 1:
        knot = float(result.times[1] - result.times[0])
        out.append(f"gamma (the duct water's inertia) shows only in how Ua follows a change of "
                   f"voltage, and on {knot:.3g} s knots the inputs change slowly: finer knots "
                   "(--knot-dt) excite it more")
    return out


def not_reached(plan_pred, vehicle=None, result=None, limit_deg=None,
                rest: float = 0.0) -> list[dict]:
    """The coefficients the plan leaves unidentifiable: the best relative standard error it
    reaches and why (the fit's verdict: too large an error; then what the plan shows of the
    cause: the most correlated coefficient and, for rotational drag, the
    attitude the runs reach and the thrusters' moment arm about that axis)."""
    return [{"name": e.name, "best_relative_std_error": _num(e.relative_std_error),
             "reason": "; ".join([*e.reasons,
                                  *_why(i, plan_pred, vehicle, result, limit_deg, rest)])}
            for i, e in enumerate(plan_pred.estimates) if not e.identifiable]


def _with_range(params: dict, plan_pred, corners) -> dict:
    """The parameters with the range of their predicted (relative) standard errors over the
    planning values and the corner predictions (every free value x (1 -+ spread))."""
    for i, e in enumerate(plan_pred.estimates):
        se = [e.std_error] + [c.estimates[i].std_error for c in corners]
        rse = [e.relative_std_error] + [c.estimates[i].relative_std_error for c in corners]
        params[e.name]["predicted_std_error_range"] = [_num(min(se)), _num(max(se))]
        params[e.name]["predicted_relative_std_error_range"] = [_num(min(rse)),
                                                                _num(max(rse))]
    return params


def plan_report(result, plan_pred, std_pred, *, vehicle, free, sensors, tank, settings,
                grid, run_files: Sequence[str], standard_runs: Sequence[str],
                corners: Sequence = ()) -> dict:
    """Everything ``plan/report.json`` holds (see the module). ``corners``: the plan's
    predictions with every free value x (1 - spread) and x (1 + spread)."""
    s = tank.start_point()
    return {
        "vehicle": vehicle.name, "free": free, "sensors": sensors,
        "tank": {"length_m": tank.length, "width_m": tank.width, "depth_m": tank.depth,
                 "start_m": list(s), "margin_m": tank.margin,
                 **({"depth_range_m": list(tank.depth_range)}
                    if tank.depth_range is not None else {})},
        "runs": settings.runs, "run_duration_s": grid.duration, "knot_dt_s": grid.knot_dt,
        "vmax_V": grid.vmax, "rest_s": grid.rest, "rest_tolerance": settings.rest_tolerance,
        "criterion": settings.criterion,
        "seed": settings.seed,
        "robust_draws": settings.robust, "spread": settings.spread,
        "attitude_limit_deg": settings.attitude_limit_deg,
        "plan": {
            "files": list(run_files),
            "criteria": _criteria(plan_pred),
            "parameters": _with_range(_parameters(plan_pred), plan_pred, corners),
            "correlation_notes": [n.as_dict() for n in plan_pred.notes],
            "tank_margin_m": [_num(m) for m in result.margins],
            "tank_margin_over_draws_m": [_num(m) for m in result.margins_draws],
            "max_abs_roll_deg": [_num(a[0]) for a in result.attitude],
            "max_abs_pitch_deg": [_num(a[1]) for a in result.attitude],
            **({"depth_span_m": _depth_span(result.paths, s)}
               if tank.depth_range is not None else {}),
            **({"end_speed_m_s": [_num(e[0]) for e in result.end_rates],
                "end_rate_rad_s": [_num(e[1]) for e in result.end_rates],
                "end_speed_over_draws_m_s": [_num(e[0]) for e in result.end_rates_draws],
                "end_rate_over_draws_rad_s": [_num(e[1]) for e in result.end_rates_draws]}
               if grid.rest > 0 else {}),
            "optimizer_relative_std_errors": {
                n: _num(r) for n, r in zip(result.names, result.rse, strict=True)},
        },
        "standard": {"runs": list(standard_runs), "criteria": _criteria(std_pred),
                     "parameters": _parameters(std_pred),
                     "correlation_notes": [n.as_dict() for n in std_pred.notes]},
        "not_reached": not_reached(plan_pred, vehicle, result, settings.attitude_limit_deg,
                                   grid.rest),
        "optimizer": {"seconds": result.seconds, "iterations": len(result.history),
                      "history": [{"criterion": _num(c), "largest_violation": _num(v),
                                   "penalty_weight": _num(m)} for c, v, m in result.history]},
    }


def _pct(x) -> str:
    return "inf" if x is None else f"{100 * x:.3g}%"


def _depth_span(paths, start) -> list[list[float]]:
    """Per run, the shallowest and deepest depth of the CG over the path [m] (planning
    values)."""
    import numpy as np

    from auvjax import state as st

    z = np.asarray(paths)[..., st.POS][..., 2] + start[2]
    return [[_num(float(r.min())), _num(float(r.max()))] for r in z]


def depth_lines(rep: dict, plan: dict) -> list[str]:
    """With ``--depth``: the report's line on each run's depths against the range."""
    rng = rep["tank"].get("depth_range_m")
    if rng is None or "depth_span_m" not in plan:
        return []
    out = [f"{f} {a:.2f}-{b:.2f} m" for f, (a, b) in zip(plan["files"], plan["depth_span_m"],
                                                          strict=True)]
    bad = [f for f, (a, b) in zip(plan["files"], plan["depth_span_m"], strict=True)
           if a < rng[0] or b > rng[1]]
    return ["", f"Depth range {rng[0]:g}-{rng[1]:g} m (`--depth`); the runs' depths at the "
            f"planning values: {', '.join(out)}"
            + (f"; **outside it: {', '.join(bad)}**." if bad else ".")]


def rest_lines(rep: dict, plan: dict) -> list[str]:
    """With a final rest (``rest_s`` > 0): the report's paragraph on how each run ends, the
    runs not at rest within the tolerance named; none without."""
    if not rep.get("rest_s") or "end_speed_m_s" not in plan:
        return []
    from auvjax.design.experiment import not_at_rest

    tol = rep["rest_tolerance"]
    late = [plan["files"][r] for r in not_at_rest(
        list(zip(plan["end_speed_m_s"], plan["end_rate_rad_s"], strict=True)), tol)]
    out = ["", f"The end of every run (the last {rep['rest_s']:g} s at 0 V; at rest: "
            f"|velocity| and |Euler rates| within {tol:g} m/s and rad/s): largest |velocity| "
            + ", ".join(f"{v:.2g}" for v in plan["end_speed_m_s"])
            + " m/s, largest |Euler rate| "
            + ", ".join(f"{v:.2g}" for v in plan["end_rate_rad_s"]) + " rad/s; "
            + (f"**not at rest at the end of {', '.join(late)}**: the thrusters cannot stop "
               "it there from the plan's last free knots (a longer --rest, or more "
               "--iterations, may)." if late else "every run ends at rest.")]
    if "end_speed_over_draws_m_s" in plan:
        out[-1] += (" Over the coefficient draws (the inputs are open loop, planned to stop "
                    "the vehicle at the planning values): largest |velocity| "
                    + ", ".join(f"{v:.2g}" for v in plan["end_speed_over_draws_m_s"])
                    + " m/s, largest |Euler rate| "
                    + ", ".join(f"{v:.2g}" for v in plan["end_rate_over_draws_rad_s"])
                    + " rad/s.")
    return out


def report_markdown(rep: dict, figures: Sequence[str], command: str) -> str:
    """``plan/report.md``: the comparison table, the criteria, the margins, the figures."""
    L = _intro_lines(rep, command) + _coefficient_rows(rep) + _criteria_lines(rep)
    L += _reach_lines(rep)
    p = rep["plan"]
    L += _margin_lines(p)
    L += depth_lines(rep, p)
    L += rest_lines(rep, p)
    L += ["", f"The coefficient draws: every free value x (1 +- {rep['spread']:g}) and "
          "log-uniform draws within that range. Optimiser: "
          f"{rep['optimizer']['iterations']} iterations, {rep['optimizer']['seconds']:.0f} s.",
          ""]
    L += [f"![{f}]({f})" for f in figures]
    return "\n".join(L) + "\n"


def _intro_lines(rep: dict, command: str) -> list[str]:
    """The title, the tank and the runs, and the head of the coefficient table."""
    t = rep["tank"]
    robust = (f" averaged over {rep['robust_draws']} coefficient draws"
              if rep["robust_draws"] else "")
    L = [f"# Tank-test plan: {rep['vehicle']}", "",
         f"Written by `{command}`.", "",
         f"{rep['runs']} runs of {rep['run_duration_s']:g} s in a {t['length_m']:g} m x "
         f"{t['width_m']:g} m x {t['depth_m']:g} m tank, each from rest at "
         f"({', '.join(f'{v:g}' for v in t['start_m'])}) m; voltages piecewise linear on "
         f"{rep['knot_dt_s']:g} s knots within +-{rep['vmax_V']:g} V"
         + (f", the last {rep['rest_s']:g} s at 0 V and at rest at the end"
            if rep.get("rest_s") else "") + "; sensors "
         f"`{rep['sensors']}`; criterion {rep['criterion']}{robust}; "
         f"seed {rep['seed']}. Runs: {', '.join(f'`{f}`' for f in rep['plan']['files'])}.",
         "", "Predicted relative standard errors (the fit's information, initial pose and "
         "velocities free), against the standard manoeuvres "
         f"({', '.join(rep['standard']['runs'])}) with the same sensors and total duration:",
         "", f"| coefficient | value | plan | plan, values x (1 -+ {rep['spread']:g}) | "
         "plan, other coefficients known | standard | plan identifiable | "
         "standard identifiable |",
         "| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    return L


def _coefficient_rows(rep: dict) -> list[str]:
    """One row per free coefficient: its predicted relative standard errors, plan vs standard."""
    L = []
    sp = rep["standard"]["parameters"]
    for name, p in rep["plan"]["parameters"].items():
        q = sp[name]
        lo, hi = p.get("predicted_relative_std_error_range", [None, None])
        band = "n/a" if lo is None else f"{_pct(lo)}-{_pct(hi)}"
        L.append(f"| {name} | {p['value']:.4g} | {_pct(p['predicted_relative_std_error'])} | "
                 f"{band} | {_pct(p.get('predicted_relative_std_error_alone'))} | "
                 f"{_pct(q['predicted_relative_std_error'])} | "
                 f"{'yes' if p['identifiable'] else 'no'} | "
                 f"{'yes' if q['identifiable'] else 'no'} |")
    return L


def _criteria_lines(rep: dict) -> list[str]:
    """The design criteria (D, A, the largest relative standard error), plan vs standard."""
    pc, sc = rep["plan"]["criteria"], rep["standard"]["criteria"]

    def fmt(x, f):
        return "n/a" if x is None else format(x, f)

    return ["", "| criterion | plan | standard |", "| --- | ---: | ---: |",
            f"| D: log det information | {fmt(pc['log_det_information'], '.5g')} | "
            f"{fmt(sc['log_det_information'], '.5g')} |",
            f"| A: trace covariance | {fmt(pc['trace_covariance'], '.3g')} | "
            f"{fmt(sc['trace_covariance'], '.3g')} |",
            f"| largest relative std error | {_pct(pc['largest_relative_std_error'])} | "
            f"{_pct(sc['largest_relative_std_error'])} |", ""]


def _reach_lines(rep: dict) -> list[str]:
    """What the plan does not bring to the identifiability threshold, and its strong
    correlations."""
    L = []
    nr = rep["not_reached"]
    if nr:
        L.append("Not brought to the identifiability threshold by the plan (the best it "
                 "reaches, and why):")
        L += [f"- {d['name']}: {_pct(d['best_relative_std_error'])}; {d['reason']}" for d in nr]
    else:
        L.append("Every free coefficient is predicted identifiable with the plan.")
    notes = rep["plan"].get("correlation_notes", [])
    if notes:
        L += ["", "Strong correlations in the plan (each value's own standard error above "
              "already carries them; the fit reports the same notes):"]
        L += [f"- {n['text']}" for n in notes]
    return L


def _margin_lines(p: dict) -> list[str]:
    """The tank margins and the largest roll and pitch of each of the plan's runs."""
    L = ["", "Tank margins (least distance to a wall, the floor or the surface over the path) "
         "and attitude, per run:", "",
         "| run | margin at the planning values [m] | margin over the coefficient draws [m] "
         "| max roll [deg] | max pitch [deg] |", "| --- | ---: | ---: | ---: | ---: |"]
    for i, f in enumerate(p["files"]):
        L.append(f"| {f} | {p['tank_margin_m'][i]:.3g} | {p['tank_margin_over_draws_m'][i]:.3g} "
                 f"| {p['max_abs_roll_deg'][i]:.3g} | {p['max_abs_pitch_deg'][i]:.3g} |")
    return L

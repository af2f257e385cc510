"""Reproduction of the seed report's manoeuvres: the table of its figures beside the model's.

The seed reports three simulated manoeuvres (model.md, "What the seed reports"): a dive, a
surge with the fore-plane centre of pressure (CP) 1 in and 2 in above the CG, and a turn.
:func:`reproduce` runs all four on the reference vehicle (``auviking``, model.md's numbers)
and on the calibrated one (``auviking-calibrated``, :mod:`auvjax.studies.calibration`), and
:func:`figures` lists every figure the seed gives beside both models' values, whether each is
within 10% and, where not, why, with the evidence computed from the vehicles (drag, motor
and thruster formulas of model.md). The seed's column is quoted from model.md (with the
seed's words); every model value is computed here.

The command is ``auvjax reproduce --out docs/reproduction/``: the table (``README.md``), one
16-panel figure per run (:func:`auvjax.plotting.plot_run`) and focused figures in the spirit
of the seed's Figs. 19-27 (:mod:`auvjax.studies.reproduction_plots`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from auvjax import thruster as thr
from auvjax.fields import set_values
from auvjax.integrate import simulate
from auvjax.postprocess import outputs, summary
from auvjax.scenarios import BUILTIN as SCENARIOS
from auvjax.studies.calibration_targets import CP_1IN, CP_2IN, SOURCE, TARGETS, motor_figures
from auvjax.vehicle import Vehicle
from auvjax.vehicle_file import load_vehicle

__all__ = [
    "CASES",
    "Case",
    "Figure",
    "Row",
    "run_cases",
    "reproduce",
    "figures",
    "table_markdown",
    "WITHIN",
]

WITHIN = 0.10  # a model value within 10% of the seed's counts as reproduced


@dataclass(frozen=True)
class Case:
    """A run of the reproduction: a builtin scenario with fixed vehicle overrides."""

    name: str
    scenario: str
    overrides: Mapping[str, float]
    title: str


CASES: tuple[Case, ...] = (
    Case("dive", "dive", {}, "dive: V3 ramps 0 to 12 V over 5 s, 30 s"),
    Case("surge", "surge", {"drag.cp_pos[0][2]": CP_1IN},
         "surge, fore CP 1 in above the CG: V1, V2 ramp 0 to 12 V over 5 s, 30 s"),
    Case("surge_2in", "surge", {"drag.cp_pos[0][2]": CP_2IN},
         "surge, fore CP 2 in above the CG"),
    Case("turn", "turn", {}, "turn: V1 (port) at 3 V, 15 s"),
)


def run_cases(vehicle: Vehicle, progress: Callable | None = None) -> dict[str, dict]:
    """Simulate every case (dt 1 ms, outputs at 10 ms, from rest).

    Returns:
        {case name: :func:`auvjax.postprocess.outputs` of the run}.

    Raises:
        SimulationError: a run that diverges or reaches the Euler singularity.
    """
    out = {}
    for case in CASES:
        sc = SCENARIOS[case.scenario]
        veh = set_values(vehicle, dict(case.overrides)) if case.overrides else vehicle
        t0 = time.perf_counter()
        traj = simulate(veh, sc.profile(veh), sc.duration, sc.dt, sc.output_dt)
        out[case.name] = outputs(veh, traj)
        if progress:
            progress(f"  {vehicle.name}: {case.name} ({sc.duration:g} s, "
                     f"{round(sc.duration / sc.dt)} RK4 steps) in {time.perf_counter() - t0:.2f} s")
    return out


# --------------------------------------------------------------------------------------------
# Measures of a run: each returns (value, text) where value is a float for the 10% test, or
# None for a qualitative figure, and text is what the table shows.

def _num(x: float, unit: str, digits: int = 3) -> str:
    return f"{x:.{digits}g} {unit}".strip()


def _deg(x: float) -> float:
    return math.degrees(float(x))


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y reaches level, linear between the samples that bracket it."""
    i = int(np.argmax(y >= level))
    if i == 0:
        return float(t[0])
    return float(np.interp(level, [y[i - 1], y[i]], [t[i - 1], t[i]]))


def _thrust_lag(out: dict, vehicle: Vehicle, k: int = 0) -> tuple[float, float]:
    """(lag [s], quasi-steady time [s]): how much later the thrust reaches 10% of its final
    value than the steady (bollard) thrust at the same instantaneous voltage would."""
    t, T = np.asarray(out["t"]), np.asarray(out[f"thrust{k + 1}"])
    V = np.asarray(out[f"V{k + 1}"])
    first = t <= 6.0
    _, _, T_qs, _, _ = thr.bollard(vehicle.thrusters[k], vehicle.rho, jnp.asarray(V[first]))
    level = 0.1 * T[-1]
    t_qs = _crossing(t[first], np.asarray(T_qs), level)
    return _crossing(t, T, level) - t_qs, t_qs


def _pitch_oscillation(out: dict, after: float = 5.0) -> dict[str, float]:
    """The surge's pitch oscillation after the voltage ramp: the number of extremes, the
    largest and the last peak-to-peak swing, the period and the mean pitch it oscillates
    about."""
    t = np.asarray(out["t"])
    m = t > after
    th = np.asarray(out["theta"])[m]
    turn = np.flatnonzero(np.diff(np.sign(np.diff(th))) != 0) + 1  # local extremes
    ext = th[turn]
    swings = np.abs(np.diff(ext))
    period = float(2.0 * np.mean(np.diff(t[m][turn]))) if turn.size > 1 else math.nan
    return dict(
        n=int(turn.size), largest=float(swings.max()) if swings.size else 0.0,
        last=float(swings[-1]) if swings.size else 0.0, period=period,
        mean=float(np.mean(ext[-2:])) if ext.size >= 2 else float(th[-1]),
        peak=float(np.max(np.abs(th))),
    )


def _lag(out: dict, vehicle: Vehicle) -> dict[str, float]:
    """The surge's thrust at the start: its lag behind the steady thrust at the same
    voltage, when it reaches 1 N, and how far it overshoots its final value."""
    lag, _ = _thrust_lag(out, vehicle)
    t, T = np.asarray(out["t"]), np.asarray(out["thrust1"])
    return dict(lag=lag, t_1N=float(t[np.argmax(T >= 1.0)]) if (T >= 1.0).any() else math.nan,
                overshoot=float(T.max() / T[-1] - 1.0), final=float(T[-1]))


@dataclass(frozen=True)
class Figure:
    """One of the seed's figures and how a run is measured against it.

    Attributes:
        case: the :class:`Case` it reads.
        label: what the table calls it.
        seed: the seed's value (None for a qualitative statement).
        seed_text: the seed's figure as the table shows it.
        quote: the seed's words.
        measure: ``(outputs by case, vehicle) -> (value or None, text)``.
        target: the calibration target it corresponds to (None: not a target).
        qualitative_ok: for a qualitative figure, ``(outputs, vehicle) -> bool``.
    """

    case: str
    label: str
    seed: float | None
    seed_text: str
    quote: str
    measure: Callable
    target: str | None = None
    qualitative_ok: Callable | None = None


def _f_other_motion(o, v):
    d = o["dive"]
    horiz = max(float(np.abs(d["x"]).max()), float(np.abs(d["y"]).max()))
    ang = max(_deg(np.abs(d[a]).max()) for a in ("phi", "theta", "psi"))
    return None, f"max horizontal {horiz:.2g} m, max angle {ang:.2g} deg"


def _ok_other_motion(o, v):
    d = o["dive"]
    return (max(float(np.abs(d["x"]).max()), float(np.abs(d["y"]).max())) < 1e-3
            and max(_deg(np.abs(d[a]).max()) for a in ("phi", "theta", "psi")) < 0.01)


def _f_power(o, v):
    d = o["dive"]
    return float(d["power_shaft3"][-1]), (f"{d['power_shaft3'][-1]:.1f} W shaft "
                                          f"({d['power_elec3'][-1]:.0f} W electrical)")


def _f_lag(o, v):
    g = _lag(o["surge"], v)
    return None, (f"{1000 * g['lag']:.0f} ms behind the steady thrust at the same voltage "
                  f"(motor and duct dynamics); 1 N at {g['t_1N']:.2f} s as the voltage ramps; "
                  f"then a smooth rise to {g['final']:.1f} N (overshoot "
                  f"{100 * g['overshoot']:.1f}%)")


def _ok_lag(o, v):
    g = _lag(o["surge"], v)
    return g["lag"] > 0.0 and g["overshoot"] < 0.05


def _f_pitch(o, v):
    p = _pitch_oscillation(o["surge"])
    return None, (f"oscillates about {_deg(p['mean']):.1f} deg (period {p['period']:.1f} s, "
                  f"buoyancy's restoring moment); largest peak-to-peak {_deg(p['largest']):.2f} "
                  f"deg, {_deg(p['last']):.2f} deg at 30 s (damped by pitch drag K_q only)")


def _ok_pitch(o, v):
    p = _pitch_oscillation(o["surge"])
    return p["n"] >= 3 and p["last"] < p["largest"]


def _f_slight(o, v):
    tr = o["turn"]
    return None, (f"max pitch {_deg(np.abs(tr['theta']).max()):.2g} deg, max roll "
                  f"{_deg(np.abs(tr['phi']).max()):.2g} deg")


def _ok_slight(o, v):
    tr = o["turn"]
    m = [_deg(np.abs(tr[a]).max()) for a in ("theta", "phi")]
    return all(0.0 < x < 5.0 for x in m)


def _value(case: str, fn: Callable, unit: str, digits: int = 3):
    def measure(o, v):
        x = float(fn(o[case], v))
        return x, _num(x, unit, digits)

    return measure


_S = {s.target.name: s for s in TARGETS}


def _fig(name, measure, unit="", digits=3) -> Figure:
    s = _S[name]
    case = s.target.run
    text = f"{s.target.value:.3g} {unit}".strip() if name != "turn_yaw" else "2 pi (6.28 rad)"
    return Figure(case, s.label, float(s.target.value), text, s.quote,
                  _value(case, measure, unit, digits), name)


FIGURES: tuple[Figure, ...] = (
    _fig("dive_depth", lambda d, v: d["z"][-1] - d["z"][0], "m"),
    _fig("dive_descent", lambda d, v: d["zdot"][-1], "m/s"),
    Figure("dive", "motion in other directions", None, "none",
           "No motion is seen in the other directions", _f_other_motion,
           qualitative_ok=_ok_other_motion),
    _fig("dive_current", lambda d, v: d["current3"][-1], "A"),
    Figure("dive", _S["dive_power"].label, 77.0, "77 W", _S["dive_power"].quote, _f_power,
           "dive_power"),
    Figure("surge", "brief thrust lag, then a smooth rise", None, "brief lag",
           "The thrust shows a brief time lag at the beginning of the test, but then smoothly "
           "ascends to a steady state", _f_lag, qualitative_ok=_ok_lag),
    _fig("surge_thrust", lambda d, v: d["thrust1"][-1], "N"),
    _fig("surge_top_speed",
         lambda d, v: np.sqrt(d["u"] ** 2 + d["v"] ** 2 + d["w"] ** 2).max(), "m/s"),
    _fig("surge_distance",
         lambda d, v: np.linalg.norm(np.diff(np.stack([d["x"], d["y"], d["z"]], 1), axis=0),
                                     axis=1).sum(), "m"),
    _fig("surge_rise", lambda d, v: max(0.0, -(d["z"] - d["z"][0]).min()), "m"),
    _fig("surge_2in_rise", lambda d, v: max(0.0, -(d["z"] - d["z"][0]).min()), "m"),
    Figure("surge", "pitch oscillation damped by buoyancy", None, "damped oscillation",
           "Oscillations about the y-axis ... The oscillating nature of the motion is due to "
           "the buoyancy force", _f_pitch, qualitative_ok=_ok_pitch),
    _fig("turn_top_speed",
         lambda d, v: np.sqrt(d["u"] ** 2 + d["v"] ** 2 + d["w"] ** 2).max(), "m/s"),
    _fig("turn_yaw", lambda d, v: d["psi"][-1] - d["psi"][0], "rad"),
    Figure("turn", "pitch and roll", None, "slight", "the vehicle again begins to pitch and "
           "roll slightly", _f_slight, qualitative_ok=_ok_slight),
)


@dataclass(frozen=True)
class Cell:
    """One model's value for one figure."""

    value: float | None
    text: str
    ok: bool
    error: float | None  # (value - seed) / |seed|


@dataclass(frozen=True)
class Row:
    """A row of the table: the seed's figure, both models' values, and why any misses."""

    figure: Figure
    reference: Cell
    calibrated: Cell
    fitted: bool | None  # whether the calibration fitted it (None: not a target)
    why: str


def _cell(fig: Figure, o: dict, vehicle: Vehicle) -> Cell:
    value, text = fig.measure(o, vehicle)
    if fig.seed is None:
        return Cell(None, text, bool(fig.qualitative_ok(o, vehicle)), None)
    err = (value - fig.seed) / abs(fig.seed)
    return Cell(value, text, abs(err) <= WITHIN, err)


def _drag(vehicle: Vehicle, i: int, speed: float) -> float:
    """Translational drag 1/2 rho Cd_i A_i u^2 [N] (seed eq. 14)."""
    return float(0.5 * vehicle.rho * vehicle.drag.cd[i] * vehicle.drag.area[i]) * speed**2


def _why(fig: Figure, ref: Cell, cal: Cell, o_ref: dict, o_cal: dict, v_ref: Vehicle,
         v_cal: Vehicle) -> str:
    """Why a figure is missed, with evidence computed from the vehicles and runs."""
    name = fig.target
    if name == "dive_power":
        m = motor_figures(v_cal, 2, 12.0, float(o_cal["dive"]["current3"][-1]))
        return (f"77 W can only be a shaft (mechanical) power: the electrical power V I at "
                f"{o_cal['dive']['current3'][-1]:.1f} A and 12 V is {m['electrical']:.0f} W. The "
                f"shaft power I (V - Ra I) is {m['shaft']:.1f} W, and at most V^2/(4 Ra) = "
                f"{m['shaft_max']:.1f} W at 12 V (at {m['current_at_max']:.1f} A; Ra = "
                f"{m['Ra']:.3f} ohm from K1, K2, Kh of seed Table 1), so 77 W is out of reach "
                "of this motor at 12 V; it is the motors' rating ('77 Watt, 12V "
                "Globe-Motors', seed). Not fitted: the current fixes it.")
    if name == "surge_thrust":
        D07 = _drag(v_cal, 0, 0.7)
        k = float(0.5 * v_cal.rho * v_cal.drag.cd[0] * v_cal.drag.area[0])
        u14 = math.sqrt(2 * 14.0 / k)
        Dz = _drag(v_cal, 2, 0.25)
        return (f"Inconsistent with the seed's own speed: drag at 0.7 m/s is 1/2 rho Cd A_x u^2 = "
                f"{D07:.1f} N = 2 x {D07 / 2:.1f} N (Cd {float(v_cal.drag.cd[0]):.2f}, A_x = "
                f"{float(v_cal.drag.area[0]):.4f} m^2, not among the unknowns), and 2 x 14 N "
                f"balances drag at {u14:.2f} m/s; the dive's steady 0.25 m/s balances "
                f"{Dz:.1f} N of thrust (neutral buoyancy, which the 2:1 rise ratio requires). "
                f"The reference map gives {ref.value:.1f} N and {o_ref['surge']['u'].max():.2f} "
                "m/s; the calibration fits the speed, not the 14 N.")
    if name == "turn_top_speed":
        T3c = float(o_cal["turn"]["thrust1"][-1])
        T3r = float(o_ref["turn"]["thrust1"][-1])
        return (f"The turn's speed is set by the thrust at 3 V: {T3c:.2f} N calibrated "
                f"({T3r:.2f} N reference), fixed by the map fitted to the 12-V figures and the "
                "motor constants (not estimates). It accelerates the vehicle past 0.1 m/s "
                "before the turn turns the velocity into sway; fitting 0.1 m/s as well lowers "
                "every thrust and misses the dive and surge (calibration.md, checks).")
    if ref.ok and cal.ok:
        return ""
    if not cal.ok:
        return (f"calibrated: {cal.text} against the seed's {fig.seed_text}"
                + ("" if ref.ok else f"; reference: {ref.text}"))
    # The reference misses, the calibrated one does not: say what the calibration changed.
    if fig.case == "dive" and name in ("dive_depth", "dive_descent"):
        return (f"reference: its thrust at 12 V, {o_ref['dive']['thrust3'][-1]:.1f} N (map tuned "
                f"to 14 N at the bollard), balances drag at {o_ref['dive']['zdot'][-1]:.3f} m/s; "
                f"calibrated: {o_cal['dive']['thrust3'][-1]:.1f} N")
    if name in ("surge_top_speed", "surge_distance"):
        return (f"reference: {o_ref['surge']['thrust1'][-1]:.1f} N per thruster drives it to "
                f"{o_ref['surge']['u'].max():.2f} m/s; calibrated: "
                f"{o_cal['surge']['thrust1'][-1]:.1f} N")
    if name in ("surge_rise", "surge_2in_rise"):
        case = fig.case
        zr = float(v_ref.body.center_of_buoyancy[2])
        zc = float(v_cal.body.center_of_buoyancy[2])
        return (f"reference: CB {100 * -zr:.1f} cm above the CG and {o_ref[case]['u'].max():.2f} "
                f"m/s: steady pitch {_deg(o_ref[case]['theta'][-1]):.1f} deg; calibrated: CB "
                f"{100 * -zc:.1f} cm, {o_cal[case]['u'].max():.2f} m/s, "
                f"{_deg(o_cal[case]['theta'][-1]):.1f} deg")
    if name == "turn_yaw":
        return (f"reference: yaw drag K_r = {float(v_ref.drag.rotational[2]):.3g} N m s^2 (eq. 15 "
                f"estimate) lets it spin {ref.value / (2 * math.pi):.1f} turns; calibrated K_r = "
                f"{float(v_cal.drag.rotational[2]):.3g}")
    return f"reference: {ref.text}"


def figures(o_ref: dict, o_cal: dict, v_ref: Vehicle, v_cal: Vehicle) -> list[Row]:
    """Every seed figure with both models' values (outputs from :func:`run_cases`)."""
    rows = []
    for fig in FIGURES:
        ref = _cell(fig, o_ref, v_ref)
        cal = _cell(fig, o_cal, v_cal)
        fitted = _S[fig.target].fitted if fig.target else None
        rows.append(Row(fig, ref, cal, fitted, _why(fig, ref, cal, o_ref, o_cal, v_ref, v_cal)))
    return rows


def mark(c: Cell) -> str:
    """A table cell: "yes"/"no" for reproduced or not, with the relative error if it has one."""
    if c.error is None:
        return "yes" if c.ok else "no"
    return f"{'yes' if c.ok else 'no'} ({100 * c.error:+.0f}%)"


def table_markdown(rows: list[Row]) -> str:
    """The rows as one markdown table."""
    case_title = {"dive": "dive", "surge": "surge (CP 1 in)", "surge_2in": "surge (CP 2 in)",
                  "turn": "turn"}
    L = ["| case | figure | seed | reference | calibrated | within 10%: ref / cal | fitted | "
         "why not |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        f = r.figure
        fitted = "-" if r.fitted is None else ("yes" if r.fitted else "no")
        L.append(f"| {case_title[f.case]} | {f.label} | {f.seed_text} | {r.reference.text} | "
                 f"{r.calibrated.text} | {mark(r.reference)} / {mark(r.calibrated)} | "
                 f"{fitted} | {r.why} |")
    return "\n".join(L) + "\n"


def summaries(o: dict, n: int) -> dict[str, dict]:
    """:func:`auvjax.postprocess.summary` of every case."""
    return {k: summary(v, n) for k, v in o.items()}


def reproduce(reference: str | Vehicle = "auviking",
              calibrated: str | Vehicle = "auviking-calibrated",
              progress: Callable | None = print):
    """Run every case on both vehicles and build the table.

    Returns:
        (rows, outputs {"reference": {case: outputs}, "calibrated": ...}, vehicles).
    """
    v_ref = load_vehicle(reference) if isinstance(reference, str) else reference
    v_cal = load_vehicle(calibrated) if isinstance(calibrated, str) else calibrated
    o_ref = run_cases(v_ref, progress)
    o_cal = run_cases(v_cal, progress)
    rows = figures(o_ref, o_cal, v_ref, v_cal)
    return rows, {"reference": o_ref, "calibrated": o_cal}, {"reference": v_ref,
                                                              "calibrated": v_cal}


def readme_markdown(rows: list[Row], vehicles: dict, figures_written: list[tuple[str, str]],
                    command: str) -> str:
    """``docs/reproduction/README.md``: how it was made, the table, the figures."""
    n_ref = sum(r.reference.ok for r in rows)
    n_cal = sum(r.calibrated.ok for r in rows)
    L = ["# The seed report's manoeuvres, reproduced", "",
         f"Written by `{command}` (`auvjax/studies/reproduction.py`). Each of the seed's reported "
         f"figures ({SOURCE}) beside the model's value for the reference vehicle "
         f"(`auviking`: model.md's numbers) and for the calibrated one (`auviking-calibrated`: "
         "the estimates fitted to these figures, [calibration.md](calibration.md)). All runs "
         "start from rest, RK4 at 1 ms, float64. 'Within 10%' is |model - seed| <= 10% of the "
         "seed's figure; qualitative figures are tested as stated in the table's text. "
         "'Fitted' says whether the calibration used the figure.", "",
         f"Within 10% or as described: reference {n_ref} of {len(rows)}, calibrated {n_cal} of "
         f"{len(rows)}.", ""]
    L.append(table_markdown(rows))
    L += ["What the calibration changed (values and standard errors: the calibrated file's "
          "comments and [calibration.md](calibration.md)):", ""]
    from auvjax.studies.calibration_targets import UNKNOWNS, unknown_value

    L += ["| unknown | reference | calibrated |", "| --- | --- | --- |"]
    for u in UNKNOWNS:
        a = unknown_value(vehicles["reference"], u.name)
        b = unknown_value(vehicles["calibrated"], u.name)
        if u.name == "body.buoyancy":
            W = float(vehicles["reference"].body.mass * vehicles["reference"].g)
            L.append(f"| net buoyancy B - W [N] | {a - W:+.3g} | {b - W:+.3g} |")
            continue
        L.append(f"| {u.label} | {a:.4g} | {b:.4g}{'' if u.fitted else ' (not fitted)'} |")
    L += ["", "## Figures", "",
          "In the spirit of the seed's Figs. 19-27: the reference model dashed, the calibrated "
          "one solid.", ""]
    for path, caption in figures_written:
        L += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    return "\n".join(L).rstrip() + "\n"

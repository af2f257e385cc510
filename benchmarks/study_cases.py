"""Independent test cases for identification: vehicles, truths, sensor suites and manoeuvres,
with logs made by the plain-numpy model (``numpy_model.py``) under ``solve_ivp``, never by auvjax.

A case is a function of its seed alone (:func:`draw_case`): it draws

- a vehicle layout (:data:`LAYOUTS`): AUViking as shipped, a 60 kg 0.9 m box with two vectored
  aft thrusters and two verticals, or a 45 kg box with two vectored aft thrusters, a lateral
  tunnel thruster and two verticals; the non-AUViking files come from
  :func:`auvjax.hull.estimate_vehicle` (what ``auvjax estimate`` writes), and the fit starts
  from the file's values;
- a truth from plausible ranges: each cd in 0.6-1.8, each rotational K 0.3x-3x the file's
  (log-uniform), each thruster's gamma in 0.5-2 and dbeta in 0.5-1.5;
- a sensor suite (:data:`SUITES`): with and without gyros, DVL, tachometers and motor
  currents; position at 1-10 Hz with 2-10 cm noise;
- a manoeuvre set (:data:`MANOEUVRES`): ramps (the seed's dive, surge, turn and a zigzag),
  steps and reversals through zero thrust (each thruster crosses quadrants), sines with
  differential thrust.

Each log starts 1 s at rest (a tank run starts held still) at a random heading and position;
voltages are logged at 50 Hz with every breakpoint on that grid (so the log's linear
interpolation is exactly the command), and the truth is ``solve_ivp`` (DOP853, rtol 1e-9,
atol 1e-10) of the numpy model under those logged voltages, read at the sample times. Every
channel is sampled at its sensor's rate with white noise of its std and one or two dropouts.

:func:`write_case` writes the logs, ``truth.toml`` and ``vehicle.toml`` (the start) into a
folder once; a folder already holding a case's files is reused as it is.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy_model as nm  # noqa: E402

from identification.sensors import load_sensors  # noqa: E402

BASE_RATE = 50.0  # Hz: voltages logged at it; every sensor rate divides it
FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"


# Sensor suites (channel or per-thruster prefix -> Sensor): the shipped suite files
# (auvjax/data/sensors/*.toml, identification.sensors).
SUITES = {name: load_sensors(name, base_rate=BASE_RATE) for name in
          ("ahrs-dvl-tach", "gyro-current", "full", "camera-tach-current", "usbl-gyro")}


# --- vehicles ------------------------------------------------------------------------------


def _thruster(base, name, position, direction):
    import dataclasses

    import jax.numpy as jnp

    return dataclasses.replace(base, name=name, position=jnp.asarray(position, jnp.float64),
                               direction=jnp.asarray(direction, jnp.float64)
                               / float(np.linalg.norm(direction)))


def _layout(name: str):
    """(vehicle, roles) for a layout: roles maps 'surge', 'yaw', 'heave', 'sway' to lists of
    (thruster index, sign) that produce that motion."""
    from auvjax.hull import estimate_vehicle
    from auvjax.vehicle_file import load_vehicle

    base = load_vehicle("auviking")
    if name == "auviking":
        return base, dict(surge=[(0, 1), (1, 1)], yaw=[(0, 1), (1, -1)], heave=[(2, 1)],
                          sway=[])
    t0 = base.thrusters[0]
    a = math.radians(25.0)
    if name == "box60-vectored4":
        L, W, H = 0.9, 0.5, 0.25
        ths = [
            _thruster(t0, "aft_port", (-0.40, -0.20, 0.0), (math.cos(a), math.sin(a), 0.0)),
            _thruster(t0, "aft_stbd", (-0.40, 0.20, 0.0), (math.cos(a), -math.sin(a), 0.0)),
            _thruster(t0, "vert_fore", (0.30, 0.0, 0.0), (0.0, 0.0, 1.0)),
            _thruster(t0, "vert_aft", (-0.30, 0.0, 0.0), (0.0, 0.0, 1.0)),
        ]
        est = estimate_vehicle((L, W, H), 60.0, name="box60-vectored4", thrusters=ths)
        roles = dict(surge=[(0, 1), (1, 1)], yaw=[(0, 1), (1, -1)], heave=[(2, 1), (3, 1)],
                     sway=[])
        return est.vehicle, roles
    if name == "box45-vectored5":
        L, W, H = 0.7, 0.5, 0.3
        b = math.radians(35.0)
        ths = [
            _thruster(t0, "aft_port", (-0.30, -0.18, 0.0), (math.cos(b), math.sin(b), 0.0)),
            _thruster(t0, "aft_stbd", (-0.30, 0.18, 0.0), (math.cos(b), -math.sin(b), 0.0)),
            _thruster(t0, "lateral", (0.05, 0.0, 0.0), (0.0, 1.0, 0.0)),
            _thruster(t0, "vert_port", (0.0, -0.20, 0.0), (0.0, 0.0, 1.0)),
            _thruster(t0, "vert_stbd", (0.0, 0.20, 0.0), (0.0, 0.0, 1.0)),
        ]
        est = estimate_vehicle((L, W, H), 45.0, name="box45-vectored5", thrusters=ths)
        roles = dict(surge=[(0, 1), (1, 1)], yaw=[(0, 1), (1, -1)], heave=[(3, 1), (4, 1)],
                     sway=[(2, 1)])
        return est.vehicle, roles
    raise KeyError(name)


LAYOUTS = ("auviking", "box60-vectored4", "box45-vectored5")


# --- manoeuvres ----------------------------------------------------------------------------
# A run: (name, duration, {thruster index: [(t, V), ...]}); breakpoints on the 50 Hz grid.


def _on_grid(pts):
    out = []
    for t, v in pts:
        t = round(t * BASE_RATE) / BASE_RATE
        if out and t <= out[-1][0]:
            continue
        out.append((t, float(v)))
    return out


def _combine(n, roles_v):
    """{k: pts} from [(list of (k, sign), pts)]; a thruster in several roles sums them."""
    grid = None
    prof = {}
    for members, pts in roles_v:
        for k, s in members:
            prof.setdefault(k, []).append((s, pts))
    out = {}
    for k, parts in prof.items():
        ts = sorted({t for _, pts in parts for t, _ in pts})
        grid = np.asarray(ts)
        v = sum(s * np.interp(grid, *np.asarray(pts).T) for s, pts in parts)
        out[k] = _on_grid(list(zip(grid, np.clip(v, -12.0, 12.0), strict=True)))
    return out


def _ramps(roles, rng, n):
    """The seed's manoeuvres: dive, surge, a turn, a differential zigzag."""
    vz = rng.uniform(8, 12)
    vs = rng.uniform(8, 12)
    runs = [
        ("dive", 20.0, _combine(n, [(roles["heave"], [(0, 0), (1, 0), (6, vz)])])),
        ("surge", 25.0, _combine(n, [(roles["surge"], [(0, 0), (1, 0), (6, vs)])])),
        ("turn", 15.0, _combine(n, [(roles["yaw"][:1], [(0, 0), (1, 0), (1.1, 3.0)])])),
    ]
    zz = [(0, 0), (1, 0)]
    t, s = 1.0, 1
    while t < 29:
        zz += [(t + 0.5, 3.0 * s), (t + 5.0, 3.0 * s)]
        t += 5.0
        s = -s
    runs.append(("zigzag", 30.0, _combine(n, [(roles["surge"], [(0, 0), (1, 0), (1.5, 7.0)]),
                                              (roles["yaw"], zz)])))
    return runs


def _steps(roles, rng, n):
    """Steps and reversals through zero thrust: every thruster crosses quadrants."""
    def seq(levels, dwell, ramp=0.1, t0=1.0):
        pts = [(0, 0), (t0, 0)]
        t = t0
        for v in levels:
            pts += [(t + ramp, v), (t + dwell, v)]
            t += dwell
        return pts

    a = rng.uniform(8, 12)
    runs = [
        ("surge-reverse", 25.0, _combine(n, [(roles["surge"], seq([a, -a, 0.5 * a, -a, 0], 5.0))])),
        ("heave-reverse", 20.0, _combine(n, [(roles["heave"], seq([a, -a, 0.5 * a, 0], 4.5))])),
        ("yaw-steps", 20.0, _combine(n, [(roles["surge"], seq([4.0], 19.0)),
                                          (roles["yaw"], seq([4, -4, 6, -6, 0], 3.5))])),
    ]
    if roles["sway"]:
        runs.append(("sway-steps", 15.0, _combine(n, [(roles["sway"], seq([a, -a, 0], 4.5))])))
    return runs


def _sines(roles, rng, n):
    """Sines and differential thrust."""
    def sine(amp, period, duration, offset=0.0, phase=0.0, t0=1.0):
        t = np.arange(0, duration + 1e-9, 1.0 / BASE_RATE)
        v = np.where(t < t0, 0.0, offset + amp * np.sin(2 * math.pi * (t - t0) / period + phase)
                     * np.minimum(1.0, (t - t0) / 1.0))
        return list(zip(t, v, strict=True))

    p1, p2 = rng.uniform(4, 8), rng.uniform(3, 6)
    runs = [
        ("surge-sine", 25.0, _combine(n, [(roles["surge"], sine(10.0, p1, 25.0))])),
        ("heave-yaw-sine", 25.0, _combine(n, [(roles["heave"], sine(9.0, p2, 25.0)),
                                               (roles["surge"], sine(3.0, 25.0, 25.0, 5.0)),
                                               (roles["yaw"], sine(4.0, 1.7 * p2, 25.0))])),
        ("differential", 20.0, _combine(n, [(roles["surge"], [(0, 0), (1, 0), (2, 8.0)]),
                                            (roles["yaw"], sine(4.0, 6.0, 20.0, phase=0.5))])),
    ]
    return runs


MANOEUVRES = {"ramps": _ramps, "steps": _steps, "sines": _sines}


# --- cases ---------------------------------------------------------------------------------


@dataclass
class Case:
    seed: int
    layout: str
    suite: str
    manoeuvres: str
    truth_values: dict  # path -> value
    runs: list  # (name, duration, {k: pts})
    start_pose: list  # per run: (x, y, psi)


def draw_truth(vehicle, rng) -> dict:
    from auvjax.fields import expand_paths, get_value

    out = {}
    for p in expand_paths(vehicle, "drag.cd"):
        out[p] = float(rng.uniform(0.6, 1.8))
    for p in expand_paths(vehicle, "drag.rotational"):
        out[p] = float(get_value(vehicle, p)) * float(math.exp(rng.uniform(math.log(0.3),
                                                                           math.log(3.0))))
    for p in expand_paths(vehicle, "thrusters.*.gamma"):
        out[p] = float(rng.uniform(0.5, 2.0))
    for p in expand_paths(vehicle, "thrusters.*.dbeta"):
        out[p] = float(rng.uniform(0.5, 1.5))
    return out


def draw_case(seed: int, layout=None, suite=None, manoeuvres=None) -> Case:
    """The case of a seed (layout, suite and manoeuvre set drawn unless given)."""
    rng = np.random.default_rng([11, seed])
    layout = layout or LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    suite = suite or sorted(SUITES)[int(rng.integers(len(SUITES)))]
    manoeuvres = manoeuvres or sorted(MANOEUVRES)[int(rng.integers(len(MANOEUVRES)))]
    vehicle, roles = _layout(layout)
    truth = draw_truth(vehicle, rng)
    runs = MANOEUVRES[manoeuvres](roles, rng, vehicle.n_thrusters)
    poses = [(float(rng.uniform(-2, 2)), float(rng.uniform(-1, 1)), float(rng.uniform(-3, 3)))
             for _ in runs]
    return Case(seed, layout, suite, manoeuvres, truth, runs, poses)


def _expand(suite, n):
    out = {}
    for name, s in suite.items():
        if name in ("Omega", "Ua", "thrust", "current"):
            for k in range(n):
                out[f"{name}{k + 1}"] = s
        else:
            out[name] = s
    return out


def make_log(q, run, pose, suite, rng, gaps=1, return_clean=False):
    """(columns, order, max |theta|, evaluations) of one free-swimming log of the prepared
    numpy parameters q; with ``return_clean`` also the noise-free channels at every row."""
    name, duration, prof = run
    n = q["n"]
    t = np.arange(round(duration * BASE_RATE) + 1) / BASE_RATE
    V = np.zeros((t.size, n))
    for k, pts in prof.items():
        tp, vp = np.asarray(pts).T
        V[:, k] = np.interp(t, tp, vp)
    x0 = np.zeros(12 + 2 * n)
    x0[6], x0[7], x0[11] = pose
    sol = nm.solve_ivp_run(q, t, V, float(t[-1]), t_eval=t, x0=x0, method="DOP853",
                           rtol=1e-9, atol=1e-10)
    if sol.status != 0 or sol.y.shape[1] != t.size:
        raise RuntimeError(f"{name}: solve_ivp failed ({sol.message})")
    clean = nm.channels(sol.y.T, V, q)
    sens = _expand(suite, n)
    cols = {"t": t, **{f"V{k + 1}": V[:, k] for k in range(n)}}
    order = ["t", *[f"V{k + 1}" for k in range(n)]]
    for c, s in sens.items():
        every = round(BASE_RATE / s.rate)
        y = np.full(t.shape, np.nan)
        keep = np.arange(0, t.size, every)
        y[keep] = clean[c][keep] + s.noise * rng.standard_normal(keep.size)
        for _ in range(gaps):
            length = rng.uniform(0.3, 1.0)
            start = rng.uniform(2.0, max(2.0, t[-1] - length))
            y[(t >= start) & (t < start + length)] = np.nan
        cols[c] = y
        order.append(c)
    out = (cols, order, float(np.max(np.abs(sol.y[10]))), int(sol.nfev))
    return (*out, clean) if return_clean else out


def write_case(case: Case, folder: Path) -> dict:
    """Write the case's logs, truth.toml, vehicle.toml and case.json into folder (once)."""
    from auvjax.fields import set_values
    from auvjax.io import atomic_write_text
    from auvjax.logwriter import write_log
    from auvjax.vehicle_file import save_vehicle

    folder = Path(folder)
    meta_path = folder / "case.json"
    if meta_path.exists():
        return json.loads(meta_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    vehicle, _ = _layout(case.layout)
    truth = set_values(vehicle, case.truth_values)
    q = nm.prepare(nm.params_from_vehicle(truth))
    rng = np.random.default_rng([12, case.seed])
    suite = SUITES[case.suite]
    logs = []
    for run, pose in zip(case.runs, case.start_pose, strict=True):
        cols, order, max_pitch, nfev = make_log(q, run, pose, suite, rng)
        path = folder / f"{run[0]}.csv"
        meta = {"vehicle": vehicle.name, "mode": "free", "scenario": run[0],
                "generator": "benchmarks/study_cases.py (numpy model, solve_ivp DOP853 rtol 1e-9)",
                "seed": str(case.seed)}
        write_log(path, cols, meta, order)
        logs.append(dict(path=path.name, max_abs_pitch=max_pitch, nfev=nfev))
    save_vehicle(vehicle, folder / "vehicle.toml")
    save_vehicle(truth, folder / "truth.toml")
    info = dict(seed=case.seed, layout=case.layout, suite=case.suite,
                manoeuvres=case.manoeuvres, truth=case.truth_values, logs=logs,
                noise={c: s.noise for c, s in suite.items()})
    atomic_write_text(meta_path, json.dumps(info, indent=1))
    return info


if __name__ == "__main__":
    import argparse

    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description="write study cases' logs")
    ap.add_argument("seeds", type=int, nargs="+")
    ap.add_argument("--out", default="benchmarks/study")
    ap.add_argument("--layout")
    ap.add_argument("--suite")
    ap.add_argument("--manoeuvres")
    a = ap.parse_args()
    for s in a.seeds:
        c = draw_case(s, a.layout, a.suite, a.manoeuvres)
        info = write_case(c, Path(a.out) / f"case{s:03d}")
        print(s, c.layout, c.suite, c.manoeuvres,
              [(lg["path"], round(lg["max_abs_pitch"], 3)) for lg in info["logs"]])

"""Synthetic logs for testing identification: simulate a known vehicle, then degrade the record.

What a tank or bench record looks like, made from the simulator: each channel is sampled at
its own sensor's rate (multi-rate columns with empty cells), with white Gaussian noise of the
sensor's standard deviation and a few dropouts (gaps) per channel; the voltages (and, on the
bench, the towing inflow) are logged at the base rate, and the truth run integrates exactly
those logged inputs (linear between samples), so the fit has the same inputs the truth had.

Manoeuvres: the seed's dive, surge and turn (model.md), each after 1 s at rest (a tank run
starts held still), and a zigzag: alternating differential thrust on the two horizontal
thrusters. The bench test drives one thruster at alternating +-voltage steps while a towing
carriage moves the water past it forwards and backwards, so that it runs in all four quadrants
(V > 0 / V < 0 with U > 0 / U < 0).

Command line: ``auvjax make-logs`` (:mod:`auvjax.commands.make_logs`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from auvjax import postprocess
from auvjax.fields import expand_paths, get_value, set_values
from auvjax.inputs import VoltageProfile
from auvjax.integrate import simulate
from auvjax.logchannels import bench_log_columns, log_columns
from auvjax.scenarios import Scenario
from auvjax.stand import BenchInputs, bench_outputs, simulate_bench
from auvjax.vehicle import Vehicle
from identification.sensors import Sensor, expand_sensors, load_sensors

__all__ = [
    "Sensor",
    "FREE_SENSORS",
    "BENCH_SENSORS",
    "SCENARIOS",
    "PERTURBATION",
    "DRAG_PERTURBATION",
    "THRUSTER_PERTURBATION",
    "perturbation",
    "perturbed_vehicle",
    "make_free_log",
    "make_bench_log",
    "bench_profile",
    "quadrant_fractions",
    "degrade",
]


# Typical small-AUV instrumentation and a bench (rates divide the 100 Hz base rate): the
# shipped suites auvjax/data/sensors/typical.toml and bench.toml.
FREE_SENSORS = load_sensors("typical")
BENCH_SENSORS = load_sensors("bench", mode="bench")

# Manoeuvres, 1 s at rest first; every breakpoint on the 100 Hz log grid.
_ZIGZAG_LEVELS = [(10.0, 4.0), (4.0, 10.0)]


def _zigzag(duration=30.0, period=5.0, ramp=0.5):
    v1, v2 = [(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.0), (1.0, 0.0)]
    t, i = 1.0, 0
    while t + ramp < duration:
        a, b = _ZIGZAG_LEVELS[i % 2]
        v1 += [(round(t + ramp, 2), a), (round(min(t + period, duration), 2), a)]
        v2 += [(round(t + ramp, 2), b), (round(min(t + period, duration), 2), b)]
        t += period
        i += 1
    dedup = lambda pts: [p for j, p in enumerate(pts) if j == 0 or p[0] > pts[j - 1][0]]
    return {1: tuple(dedup(v1)), 2: tuple(dedup(v2))}


SCENARIOS = {
    "dive": Scenario("dive", 20.0, {3: ((0.0, 0.0), (1.0, 0.0), (6.0, 12.0))},
                     description="V3 ramps 0 -> 12 V over 5 s after 1 s at rest"),
    "surge": Scenario("surge", 25.0, {1: ((0.0, 0.0), (1.0, 0.0), (6.0, 12.0)),
                                       2: ((0.0, 0.0), (1.0, 0.0), (6.0, 12.0))},
                      description="V1 and V2 ramp 0 -> 12 V over 5 s after 1 s at rest"),
    "turn": Scenario("turn", 15.0, {1: ((0.0, 0.0), (1.0, 0.0), (1.1, 3.0))},
                     description="V1 (port) steps to 3 V after 1 s at rest"),
    "zigzag": Scenario("zigzag", 30.0, _zigzag(),
                       description="differential thrust alternating (10 V, 4 V) <-> (4 V, 10 V) "
                       "every 5 s on port/starboard after 1 s at rest"),
}

# The default "truth" of the synthetic study: drag, rotational drag, gamma and dbeta all moved
# off the shipped AUViking values. The thruster values go by thruster index (state order), the
# k-th thruster taking entry k % 3, so that a vehicle with any number and names of thrusters
# gets every one of them perturbed; AUViking's port, starboard and vertical get entries 0-2.
DRAG_PERTURBATION = {
    "drag.cd[0]": 0.95, "drag.cd[1]": 1.25, "drag.cd[2]": 1.18,
    "drag.rotational[0]": 1.12, "drag.rotational[1]": 1.55, "drag.rotational[2]": 0.52,
}
THRUSTER_PERTURBATION = {"gamma": (1.30, 0.80, 1.15), "dbeta": (0.85, 1.20, 0.92)}


def perturbation(vehicle: Vehicle) -> dict[str, float]:
    """The default perturbation of a vehicle: {scalar path: value} (drag by axis, the
    thrusters' gamma and dbeta by index, see :data:`THRUSTER_PERTURBATION`)."""
    out = dict(DRAG_PERTURBATION)
    for key, values in THRUSTER_PERTURBATION.items():
        for k, name in enumerate(vehicle.thruster_names):
            out[f"thrusters.{name}.{key}"] = values[k % len(values)]
    return out


def _auviking_perturbation() -> dict[str, float]:
    out = dict(DRAG_PERTURBATION)
    for key, values in THRUSTER_PERTURBATION.items():
        for k, name in enumerate(("port", "starboard", "vertical")):
            out[f"thrusters.{name}.{key}"] = values[k]
    return out


# The default perturbation of AUViking by path (as before thrusters went by index).
PERTURBATION = _auviking_perturbation()


def perturbed_vehicle(vehicle: Vehicle, values: Mapping[str, float] | None = None) -> Vehicle:
    """The vehicle with ``values`` (default :func:`perturbation` of the vehicle) set; globs
    allowed."""
    values = perturbation(vehicle) if values is None else values
    flat = {}
    for pattern, v in values.items():
        for p in expand_paths(vehicle, pattern):
            flat[p] = v
    return set_values(vehicle, flat)


def degrade(
    t: np.ndarray,
    clean: Mapping[str, np.ndarray],
    sensors: Mapping[str, Sensor],
    rng: np.random.Generator,
    gaps: int = 2,
    gap_length: tuple = (0.3, 1.0),
    noise_scale: float = 1.0,
    quiet_start: float = 1.0,
) -> dict:
    """Thin each channel to its sensor's rate, add its noise and punch ``gaps`` dropouts.

    Args:
        t: base-rate times (K,), starting at 0.
        clean: {channel: (K,) noise-free values}; sensors: {channel: Sensor}.
        rng: random generator; gaps: dropouts per channel, each of a uniformly random
            length in ``gap_length`` [s], placed after ``quiet_start``.
        noise_scale: multiplies every noise std (0: noise-free).

    Returns:
        {channel: (K,) with NaN where no sample}.
    """
    base_dt = float(t[1] - t[0])
    out = {}
    for name, s in sensors.items():
        if name not in clean:
            continue
        every = round(1.0 / (s.rate * base_dt))
        if every < 1 or abs(every * s.rate * base_dt - 1.0) > 1e-9:
            raise ValueError(f"{name}: rate {s.rate} Hz does not divide the base rate")
        y = np.full(t.shape, np.nan)
        keep = np.arange(0, t.size, every)
        y[keep] = clean[name][keep] + noise_scale * s.noise * rng.standard_normal(keep.size)
        for _ in range(gaps):
            length = rng.uniform(*gap_length)
            start = rng.uniform(quiet_start, max(quiet_start, t[-1] - length))
            y[(t >= start) & (t < start + length)] = np.nan
        out[name] = y
    return out


def _grid(duration: float, rate: float) -> np.ndarray:
    n = round(duration * rate)
    return np.arange(n + 1) / rate


def make_free_log(
    truth: Vehicle,
    scenario: Scenario | str,
    seed: int = 0,
    sensors: Mapping[str, Sensor] | None = None,
    rate: float = 100.0,
    dt: float = 1e-3,
    gaps: int = 2,
    noise_scale: float = 1.0,
) -> tuple[dict, dict, list]:
    """A free-swimming log of the truth vehicle.

    Args:
        truth: the vehicle that "really" swims.
        scenario: a :class:`~auvjax.scenarios.Scenario` or a name in :data:`SCENARIOS`.
        seed: noise / gap seed; sensors: {channel or per-thruster prefix: Sensor}
            (default :data:`FREE_SENSORS`); rate: base log rate [Hz] (inputs are logged at
            it); dt: RK4 step of the truth run [s].

    Returns:
        (columns, metadata, column order) for :func:`auvjax.logwriter.write_log`.
    """
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    n = truth.n_thrusters
    t = _grid(sc.duration, rate)
    logged_v = np.asarray(sc.profile(truth).at(jnp.asarray(t)))
    profile = VoltageProfile.sampled(t, logged_v)
    out_dt = 1.0 / rate
    traj = simulate(truth, profile, sc.duration, dt, out_dt, sc.initial_state(truth))
    out = postprocess.outputs(truth, traj)
    sens = expand_sensors(FREE_SENSORS if sensors is None else sensors, range(n))
    rng = np.random.default_rng(seed)
    meas = degrade(t, out, sens, rng, gaps=gaps, noise_scale=noise_scale)
    columns = {"t": t, **{f"V{k + 1}": logged_v[:, k] for k in range(n)}, **meas}
    order = ["t", *[f"V{k + 1}" for k in range(n)]]
    order += [c for c in log_columns(n) if c in meas]
    meta = _metadata(truth, "free", sc.name, sens, seed, dt, noise_scale, gaps)
    return columns, meta, order


def bench_profile(duration: float = 20.0, rate: float = 100.0, volts: float = 12.0,
                  step: float = 2.5, ramp: float = 0.05, tow_speed: float = 0.9,
                  tow_period: float = 4.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four-quadrant bench inputs: (t (K,), V (K,), U (K,)).

    The voltage alternates between +volts and -volts (and half of it) every ``step`` seconds
    with ``ramp``-second ramps (sharp enough to show the duct-flow and motor transients
    gamma and the motor constants shape); the carriage moves the water past the thruster at
    U = tow_speed sin(2 pi t / tow_period), forwards and backwards, so every voltage level
    meets both signs of inflow.
    """
    t = _grid(duration, rate)
    levels = [volts, -volts, 0.5 * volts, -0.5 * volts]
    pts = [(0.0, 0.0), (0.5, 0.0)]
    tk, i = 0.5, 0
    while tk < duration:
        v = levels[i % len(levels)]
        pts += [(tk + ramp, v), (min(tk + step, duration), v)]
        tk += step
        i += 1
    pts = [p for j, p in enumerate(pts) if j == 0 or p[0] > pts[j - 1][0]]
    tp, vp = np.array(pts).T
    V = np.interp(t, tp, vp)
    U = tow_speed * np.sin(2.0 * math.pi * t / tow_period)
    return t, V, U


def quadrant_fractions(V: np.ndarray, U: np.ndarray) -> dict[str, float]:
    """Fraction of samples in each (sign V, sign U) quadrant (zeros excluded)."""
    out = {}
    for sv, nv in ((1, "V+"), (-1, "V-")):
        for su, nu in ((1, "U+"), (-1, "U-")):
            out[f"{nv}{nu}"] = float(np.mean((np.sign(V) == sv) & (np.sign(U) == su)))
    return out


def make_bench_log(
    truth: Vehicle,
    thruster: int = 0,
    seed: int = 0,
    duration: float = 20.0,
    rate: float = 100.0,
    dt: float = 1e-3,
    sensors: Mapping[str, Sensor] | None = None,
    gaps: int = 2,
    noise_scale: float = 1.0,
    **profile_kw,
) -> tuple[dict, dict, list]:
    """A bench / towing-tank log of one thruster through all four quadrants.

    Args:
        truth: the vehicle whose thruster is tested; thruster: its index (0-based).
        duration, rate, dt: log length [s], base rate [Hz], RK4 step of the truth run [s].
        profile_kw: passed to :func:`bench_profile`.

    Returns:
        (columns, metadata, column order) for :func:`auvjax.logwriter.write_log`.
    """
    t, V, U = bench_profile(duration, rate, **profile_kw)
    inputs = BenchInputs.sampled(t, V[:, None], U[:, None])
    traj = simulate_bench(truth, (thruster,), inputs, duration, dt, 1.0 / rate)
    out = bench_outputs(truth, traj)
    sens = expand_sensors(BENCH_SENSORS if sensors is None else sensors, (thruster,))
    rng = np.random.default_rng(seed)
    meas = degrade(t, out, sens, rng, gaps=gaps, noise_scale=noise_scale, quiet_start=0.5)
    j = thruster + 1
    columns = {"t": t, f"V{j}": V, f"U{j}": U, **meas}
    order = [c for c in bench_log_columns((thruster,)) if c in columns]
    meta = _metadata(truth, "bench", f"bench-{truth.thrusters[thruster].name}", sens, seed, dt,
                     noise_scale, gaps)
    q = quadrant_fractions(V, U)
    meta["quadrants"] = " ".join(f"{k}={v:.2f}" for k, v in q.items())
    return columns, meta, order


def _metadata(truth, mode, name, sens, seed, dt, noise_scale, gaps) -> dict:
    noise = " ".join(f"{c}={noise_scale * s.noise:g}" for c, s in sens.items())
    rates = " ".join(f"{c}={s.rate:g}" for c, s in sens.items())
    return {
        "vehicle": truth.name,
        "mode": mode,
        "scenario": name,
        "generator": "identification.synthetic",
        "truth_dt": f"{dt:g}",
        "seed": str(seed),
        "noise_std": noise,
        "rates_hz": rates,
        "gaps_per_channel": str(gaps),
    }


def truth_table(truth: Vehicle, paths: Sequence[str]) -> dict[str, float]:
    """{path: value} of the truth vehicle for the given scalar paths."""
    return {p: float(get_value(truth, p)) for p in paths}

"""``auvjax fit --dt auto``: the fit's step, chosen on the logs' own inputs.

The logs' voltages (each from its first row, the vehicle file's values, the first samples of
the pose where logged, at rest otherwise) are run by :func:`auvjax.stepsize.choose_step`; the
candidates divide the logs' common sample interval (then every sample reads a step exactly),
or 20 ms when that interval is shorter than 5 ms. RK4 first (its step kept clear of the
thrusters' stability limit): through the fit's forward-mode Jacobian an IMEX step costs several
RK4 steps (the Newton solve's own derivatives; ``benchmarks/README.md``), so IMEX (no
stability limit from the thrusters) is taken only where its step is at least ``IMEX_GAIN``
times RK4's. Bench-mode logs (the held-thruster model, RK4 only) keep the fixed 2 ms step.
"""

from __future__ import annotations

import math

import numpy as np

from auvjax import attitude, esc, runs, stepsize
from auvjax import state as st
from auvjax.inputs import VoltageProfile
from identification.logs import Log

__all__ = ["BENCH_DT", "IMEX_GAIN", "choose_fit_step", "first_candidate", "sample_interval",
           "log_voltages"]

BENCH_DT = 2e-3  # [s] fixed step when any log is a bench log
IMEX_GAIN = 4.0  # IMEX's step over RK4's that pays for its cost per step in a fit
_POSE = ("x", "y", "z", "phi", "theta", "psi")


def sample_interval(logs: list[Log], resolution: float = 1e-6) -> float:
    """The largest interval every sample time of every log (from its first row) is a whole
    multiple of, to ``resolution`` [s]."""
    g = 0
    for log in logs:
        q = np.round((log.t - log.t0) / resolution).astype(np.int64)
        g = math.gcd(g, int(np.gcd.reduce(q[q > 0]))) if np.any(q > 0) else g
    return g * resolution if g else 0.02


def probe_interval(logs: list[Log]) -> float:
    """The interval the candidates divide: the logs' common sample interval, or 20 ms when
    it is below 5 ms or above the largest step."""
    g = sample_interval(logs)
    return g if 5e-3 <= g <= stepsize.DT_MAX else 0.02


def first_candidate(logs: list[Log]) -> float | None:
    """The first (largest) step :func:`choose_fit_step` tries, the one it takes whenever RK4
    is accurate and stable there; None for bench logs (a fixed step, no choice)."""
    if any(log.mode != "free" for log in logs):
        return None
    return stepsize.ladder(probe_interval(logs))[0]


def log_voltages(log: Log, vehicle) -> VoltageProfile:
    """A free-mode log's inputs as voltages at the vehicle's values: its pulse-width commands
    through each thruster's ESC at the log's supply (else the vehicle's)."""
    prof, held = log.input_profile(vehicle.n_thrusters)
    if not any(held):
        return prof
    supply = log.supply if log.supply is not None else float(vehicle.supply)
    volts = np.array(prof.volts, np.float64)
    for k, h in enumerate(held):
        if h:
            volts[:, k] = np.asarray(esc.motor_voltage(volts[:, k], supply, vehicle.thrusters[k]))
    return VoltageProfile.sampled(np.asarray(prof.times), volts)


def _stage_profile(profile: VoltageProfile, h: float, duration: float) -> VoltageProfile:
    """The inputs as a fit at step h reads held commands: the window means of
    :func:`auvjax.runs.host_stage_means`, sampled at every half step (the probe reads
    them exactly there)."""
    n = max(1, math.ceil(duration / h - 1e-9))
    v_full, v_half = runs.host_stage_means(profile, h, n, np.float64)
    t = np.arange(2 * n + 1) * (0.5 * h)
    v = np.empty((2 * n + 1, v_full.shape[1]))
    v[0::2], v[1::2] = np.asarray(v_full), np.asarray(v_half)
    return VoltageProfile.sampled(t, v)


def choose_fit_step(vehicle, logs: list[Log], tol=stepsize.DEFAULT_TOL, say=None):
    """(dt, method, StepChoice or None) for a fit of ``logs`` from ``vehicle``'s values."""
    if any(log.mode != "free" for log in logs):
        if say:
            say(f"dt auto: bench-mode logs present, fixed step {BENCH_DT:g} s (RK4)")
        return BENCH_DT, "rk4", None
    interval = probe_interval(logs)
    n = vehicle.n_thrusters
    names = st.names(n)
    profiles, x0s = [], []
    for log in logs:
        prof = log_voltages(log, vehicle)
        profiles.append(VoltageProfile(prof.times - log.t0, prof.volts))
        x0 = np.zeros(st.size(n))
        for name in _POSE:
            if name in log.channels:
                ts, ys = log.samples(name)
                if ys.size:
                    x0[names.index(name)] = ys[0]
        x0s.append(attitude.state_from_euler(x0, vehicle.attitude))
    duration = max(log.duration for log in logs)
    n_out = max(1, math.ceil(duration / interval - 1e-9))
    grid = np.arange(n_out + 1) * interval
    masks = np.stack([grid <= log.duration + 1e-9 for log in logs], axis=1)
    if say:
        say(f"choosing the step on the {len(logs)} logs' inputs, candidates dividing "
            f"{interval:g} s:")
    held = any(log.commands for log in logs)
    stage = (lambda h: [_stage_profile(p, h, duration) for p in profiles]) if held else None
    probe = lambda method: stepsize.choose_step(
        vehicle, profiles, duration, np.stack(x0s, 1), interval, tol=tol, method=method,
        masks=masks, say=say, stage_profiles=stage)
    try:
        choice = probe("rk4")
    except stepsize.StepError:  # no stable, accurate RK4 step: stiff thrusters (a T200's)
        if say:
            say("  no RK4 step meets the target: trying IMEX")
        choice = probe("imex")
    if choice.method == "rk4" and choice.dt * IMEX_GAIN <= interval * (1 + 1e-9):
        other = probe("imex")
        if other.dt >= IMEX_GAIN * choice.dt * (1 - 1e-9):
            choice = other
    if say:
        say(f"  {choice.describe()}")
    return choice.dt, choice.method, choice


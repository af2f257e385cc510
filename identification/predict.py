"""Open-loop prediction of a log a model was not fitted to, scored as the System Identification
Toolbox's ``compare`` scores it.

:func:`predict` simulates a log from its own logged inputs (voltages, or pulse-width commands
through the ESC) with the vehicle's values. Only the first ``window`` seconds of the
measurements may be used, for what a model cannot know of a run in advance: its initial
state (pose and velocities, fitted to the window's samples exactly as a fit's free initial
state is) and its sensors' constant biases (``bias``: a gyro's, an accelerometer's). From there
the run is simulated to its end without looking at the data again, and every measured channel
is predicted at that channel's own sample times. The score per channel, over the samples
after the window (t >= t0 + window):

    Fit = 100 (1 - ||y - yhat|| / ||y - mean(y)||)   [%]

(100 is a perfect prediction, 0 no better than the channel's mean; it can be negative).
The fit report (:mod:`identification.report`) gives the same measure for the fitted logs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from auvjax import state as st
from auvjax.optimize import levenberg_marquardt
from auvjax.vehicle import Vehicle
from identification.fit import StateEstimate
from identification.fit_statistics import ChannelFit, fit_quality, sample_predictions
from identification.logs import Log
from identification.noise import noise_from_data
from identification.objective import FitProblem
from identification.parameters import ParameterSpace
from identification.settings import FitSetupError, Settings

__all__ = ["Prediction", "predict", "default_bias", "AUTO_BIAS", "BIAS_PRIOR"]

# The biases a prediction estimates by default: each gyro and accelerometer channel the log
# measures (constant offsets every real IMU has; a depth sensor's zero is left alone).
AUTO_BIAS = ("p", "q", "r", "ax", "ay", "az")
# The spread of a sensor's bias that the window's estimate assumes (a Gaussian prior, zero
# mean): a few seconds cannot tell a bias from the model's own error in them, and a MEMS
# gyro's bias is a few hundredths of a rad/s (the BlueROV's q reads -0.065 at rest), an
# accelerometer's a few tenths of a m/s^2, a pressure sensor's zero a few cm.
BIAS_PRIOR = {"p": 0.05, "q": 0.05, "r": 0.05, "ax": 0.3, "ay": 0.3, "az": 0.3, "depth": 0.05}


@dataclass
class Prediction:
    """An open-loop prediction of one log (:func:`predict`).

    Attributes:
        log: the log; window: seconds of it the estimate of the start used.
        channels: {channel: dict(t, y, yhat)} at the channel's sample times (all of them).
        scores: {channel: ChannelFit} over the samples after the window.
        start: the initial state and biases estimated from the window (StateEstimate, with
            a standard error of 0: not computed).
        ok: whether the simulation ran to the end; message: why not, when it did not.
        iterations: of the window's estimate.
    """

    log: Log
    window: float
    channels: dict
    scores: dict
    start: list
    ok: bool
    message: str = ""
    iterations: int = 0
    notes: list = field(default_factory=list)


def predict(vehicle: Vehicle, log: Log, window: float, *, settings: Settings | None = None,
            bias: Sequence[str] | None = None, noise: Mapping[str, float] | None = None,
            progress: Callable[[str], None] | None = None) -> Prediction:
    """Predict a free-swimming log open loop from its inputs and its first ``window`` seconds.

    Args:
        vehicle: the model (a fitted vehicle, say).
        log: a free-mode log (:func:`identification.logs.read_log`).
        window: seconds of the log's start whose samples estimate the initial state and the
            biases (> 0, shorter than the log).
        settings: the simulation (step, method; ``free_initial`` is what the window
            estimates: by default (``auto``) the depth, the attitude and the body rates, the
            run starting with no translational velocity, a few seconds being too short to
            tell one apart from the model's own error); its ``bias`` is replaced by ``bias``.
        bias: channels whose constant offset the window estimates (default
            :data:`AUTO_BIAS`, the gyro and accelerometer channels the log has, less those
            whose offset the vehicle file gives).
        noise: {channel: std} weighting the window's residuals; default from the window's
            data (third differences).
        progress: receives lines of progress text (None: silent).

    Raises:
        FitSetupError: a bench log, a window that does not fit the log, a channel whose noise
            cannot be estimated from the window.
    """
    say = progress or (lambda s: None)
    if log.mode != "free":
        raise FitSetupError(f"{log.path}: predict takes free-swimming logs (mode: {log.mode})")
    if not (math.isfinite(window) and 0 < window < log.duration):
        raise FitSetupError(f"{log.path}: window {window:g} s: must be > 0 and shorter than the "
                            f"log's {log.duration:g} s")
    head = log.until(log.t0 + window)
    chosen = default_bias(vehicle) if bias is None else tuple(bias)
    settings = settings or Settings()
    free = settings.free_initial
    if tuple(free) == ("auto",):  # the attitude, the rates and the depth; velocities 0
        names = st.names(vehicle.n_thrusters, vehicle.attitude)
        free = ("z", *names[st.ANGLES], *names[st.RATES])
    settings = Settings(**{**settings.__dict__, "free_initial": tuple(free),
                           "bias": tuple(c for c in chosen if c in head.channels)})
    space = ParameterSpace(vehicle, "", allow_none=True)
    short = FitProblem(vehicle, [head], space, settings)
    sigma = _window_noise(short, head, noise)
    z, iterations = _fit_start(short, sigma, say)
    full = FitProblem(vehicle, [log], space, settings)
    z_full = _transfer(short, z, full)
    r, ok, aux = full.residual(z_full, full.weights({c: sigma.get(c, 1.0)
                                                    for c in full.channel_names}))
    preds = sample_predictions(full, aux)[log.name]
    scores = _scores(preds, log.t0 + window)
    start = [StateEstimate(full.state_entry_name(i), float(v), 0.0, 0.0)
             for i, v in enumerate(full.state_values(z_full))]
    message = "" if ok else ("the simulation failed before the log's end (non-finite state "
                             "or Euler singularity): the prediction stops there")
    return Prediction(log, float(window), preds, scores, start, bool(ok), message, iterations)


def default_bias(vehicle: Vehicle) -> tuple:
    """:data:`AUTO_BIAS` less the channels whose offset the vehicle file gives (a fitted
    ``instruments.gyro_bias``, say: the sensor's own, known better than 2 s can tell)."""
    ins = vehicle.instruments
    known = set()
    if ins is not None and ins.gyro_bias is not None:
        known |= {"p", "q", "r"}
    if ins is not None and ins.accel_bias is not None:
        known |= {"ax", "ay", "az"}
    return tuple(c for c in AUTO_BIAS if c not in known)


def _window_noise(problem: FitProblem, head: Log, noise) -> dict:
    """Each channel's weight in the window's fit: its noise std, given or from the window's
    own third differences."""
    out = {}
    for c in problem.channel_names:
        given = None if noise is None else noise.get(c)
        s = given if given is not None else noise_from_data([head], c)
        if s is None or not s > 0:
            raise FitSetupError(f"{head.path}: column {c!r}: the first {head.duration:g} s show "
                                "no noise to weigh it by; give a longer window or its noise")
        out[c] = float(s)
    return out


def _fit_start(problem: FitProblem, sigma: dict, say) -> tuple[np.ndarray, int]:
    """Levenberg-Marquardt over the window: the initial state and the biases, each bias with
    its :data:`BIAS_PRIOR` (pseudo-residuals b / sd)."""
    w = problem.weights(sigma)
    first = problem.n_params + problem.n_states
    cols = np.arange(first, problem.size)
    # b = BIAS_SCALES z, so the prior's residual is (scale / sd) z
    k = problem.entry_scales()[cols - problem.n_params] / np.asarray(
        [BIAS_PRIOR[c] for _, c in problem.bias_entries])

    def prior(z):
        return k * np.asarray(z)[cols]

    def residual(z):
        r, ok, _ = problem.residual(z, w)
        return np.concatenate([np.asarray(r), prior(z)]), ok

    def linearize(z):
        r, ok, A, g, _ = problem.linearize(z, w)
        A, g = np.array(A), np.array(g)
        A[cols, cols] += k * k
        g[cols] += k * prior(z)
        return np.concatenate([np.asarray(r), prior(z)]), ok, A, g

    res = levenberg_marquardt(residual, linearize, problem.z0(), max_iterations=100,
                              stall=1e-3, progress=None)
    say(f"  the window's initial state and biases: {res.iterations} iterations, cost "
        f"{res.cost:.6g} ({res.message})")
    return np.asarray(res.x, np.float64), int(res.iterations)


def _transfer(short: FitProblem, z: np.ndarray, full: FitProblem) -> np.ndarray:
    """The window's estimates as the whole log's parameter vector (entries matched by name:
    the same initial state; a bias the window could not see stays 0)."""
    values = dict(zip((short.state_entry_name(i) for i in range(short.size)), z, strict=True))
    return np.asarray([values.get(full.state_entry_name(i), 0.0) for i in range(full.size)],
                      np.float64)


def _scores(preds: dict, t_from: float) -> dict:
    """:func:`~identification.fit_statistics.fit_quality` per channel over the samples at or after
    ``t_from``."""
    out: dict[str, ChannelFit] = {}
    for c, p in preds.items():
        after = p["t"] >= t_from - 1e-9
        if after.sum() >= 2:
            out[c] = fit_quality(p["y"][after], p["yhat"][after])
    return out


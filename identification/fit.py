"""Fit vehicle and thruster coefficients to logs: the strategy, and what a fit returns.

:func:`fit` does the whole job: build the least-squares problem (:mod:`.objective`), weight each
channel by its noise standard deviation (:mod:`.noise`: given, or estimated: first from the
data's own third differences, then, for a channel whose data show none, from the fit's
residuals, refitting until the weights settle), run the optimiser (:mod:`.optimize`), and
derive the statistics, verdicts and fit quality at the optimum (:mod:`.fit_statistics`).

The strategy, each stage only when the one before has not reached the data's noise:

1. continuation (Levenberg-Marquardt): the first 4, 8, 16, ... s of every log, then the
   whole logs, each fit starting where the last ended; the final fit stops on
   convergence (or ``max_iterations`` / ``time_limit``, both generous);
2. a global stage: ``global_starts`` random starts scored at once on a short horizon,
   the best three fitted as in 1; the lowest cost wins.

The result (:class:`FitResult`) carries the fitted vehicle, the estimates with their standard
errors and identifiability, the fitted initial states (:class:`StateEstimate`), the channel
checks and fit quality, and the predictions at every sample.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from auvjax.fields import get_value
from auvjax.optimize import OptimizeResult, bfgs, levenberg_marquardt
from auvjax.vehicle import Vehicle
from identification.fit_statistics import (
    FitStatistics,
    Verdicts,
    channel_fits,
    fit_statistics,
    fit_verdicts,
    sample_predictions,
)
from identification.logs import Log
from identification.noise import channel_checks, initial_noise, noise_free_warnings, refine_noise
from identification.objective import FitProblem
from identification.parameters import ParameterSpace
from identification.settings import FitSetupError, Settings
from identification.statistics import ParameterEstimate

__all__ = [
    "fit",
    "compile_ahead",
    "FitResult",
    "StateEstimate",
    "OPTIMIZERS",
    "truth_comparison",
]


OPTIMIZERS = ("lm", "bfgs")


@dataclass(frozen=True)
class StateEstimate:
    """A fitted initial (or shooting-segment) state element."""

    name: str
    value: float
    initial: float
    std_error: float


@dataclass
class FitResult:
    """Everything a fit produced (see :func:`fit`)."""

    vehicle: Vehicle
    start_vehicle: Vehicle
    space: ParameterSpace
    problem: FitProblem
    z: np.ndarray
    estimates: list
    states: list
    correlation: np.ndarray  # over estimates + free initial states (names in corr_names)
    corr_names: list
    covariance_theta: np.ndarray  # (P_total, P_total) in the optimiser's variables
    channels: dict  # name -> ChannelFit over all logs
    per_log: dict  # log name -> {channel: ChannelFit}
    noise: dict  # channel -> std used in the final weights
    noise_estimated: dict  # channel -> bool
    noise_from_data: dict  # channel -> std from third differences of the data (diagnostic)
    noise_from_residuals: dict  # channel -> std of the final residuals (diagnostic)
    residual_variance: float  # s^2 = 2 cost / (M - P)
    rounds: list  # OptimizeResult per noise round
    optimizer: str
    cost: float
    iterations: int
    converged: bool
    message: str
    wall_time_s: float
    compile_time_s: float
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    # log -> channel -> dict(t, y, yhat, t_sim, sim)
    predictions: dict = field(default_factory=dict)
    settings: Settings | None = None
    rse_threshold: float = 0.02
    corr_threshold: float = 0.95
    checks: list = field(default_factory=list)  # ChannelCheck per log and channel
    correlation_notes: list = field(default_factory=list)  # statistics.CorrelationNote
    # N / N_eff of the final residuals (FitProblem.correlation_factor): about 1 for white
    # residuals; the standard errors assume it is, so above CORRELATED_FACTOR (fit_statistics)
    # a note says by how much they understate the uncertainty if the residuals are model error
    residual_correlation: float = 1.0

    @property
    def misfit(self) -> bool:
        """Some channel of some log is not fitted to its noise (see
        :func:`~.noise.channel_checks`)."""
        return any(not c.ok for c in self.checks)

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of a parameter by name (or by one of a tied group's paths)."""
        for e in self.estimates:
            if e.name == name or name in e.paths:
                return e
        raise KeyError(name)


# Convergence in the statistical sense: the residuals are noise-weighted, so the cost is half a
# chi-square, and a fall of less than 1e-3 over 5 iterations leaves nothing the data can tell.
STALL = 1e-3


def _stall(problem: FitProblem, ev: _Evaluator | None = None, scale: float = 1.0):
    """The stall limit as a function of the cost and the point: ``scale`` STALL for a fit at
    the noise, and for one whose residuals exceed it (a model that cannot reach the noise of
    real data: its misfit, not the noise, is then what a fall of the cost is measured
    against) a tenth of the excess residual variance s^2 - 1 (s^2 = 2 cost / (M - P)) times
    the residuals' correlation factor N / N_eff (:meth:`FitProblem.correlation_factor`, at
    the point, from ``ev``'s cached evaluation): a fall that small over ``stall_window``
    iterations moves the parameters by under half their standard errors widened by s and by
    sqrt(N / N_eff) (a model's error is correlated in time, so the samples are far fewer
    independent ones than they count). White residuals have a factor of about 1."""
    dof = max(problem.n_measurements - problem.size, 1)

    def limit(cost, z=None):
        excess = 2.0 * cost / dof - 1.0
        if excess <= 10.0 * STALL or ev is None or z is None:
            return scale * max(STALL, 0.1 * excess)
        return scale * max(STALL, 0.1 * excess * problem.correlation_factor(ev.evaluate(z)[0]))

    return limit


SD_FINAL = 3.0  # the whole-log fit's prior width in the fitted variables (see _local_fit)


class _Evaluator:
    """One weighting of a problem, with every evaluation a cached linearisation, and an
    optional Gaussian prior on the parameters (theta - centre) / sd, used only while a
    continuation's short horizons leave some parameters unconstrained."""

    def __init__(self, problem: FitProblem, weights, prior=None):
        self.problem, self.weights, self.prior = problem, weights, prior
        self.key, self.out = None, None

    def evaluate(self, z):
        z = np.asarray(z, dtype=np.float64)
        if self.key != z.tobytes():
            self.key, self.out = z.tobytes(), self.problem.linearize(z, self.weights)
        return self.out

    def linearize(self, z):
        r, ok, A, g = self.evaluate(z)[:4]
        if self.prior is None:
            return r, ok, A, g
        centre, sd = self.prior
        P = centre.size
        rp = (np.asarray(z)[:P] - centre) / sd
        A = np.asarray(A).copy()
        g = np.asarray(g).copy()
        A[np.arange(P), np.arange(P)] += 1.0 / sd**2
        g[:P] += rp / sd
        return jnp.concatenate([jnp.asarray(r), jnp.asarray(rp)]), ok, A, g

    def residual(self, z):
        r, ok, _, _ = self.linearize(z)
        return r, bool(ok)

    def cost(self, z) -> float:
        """The data part of the cost (no prior), inf where the simulation fails."""
        r, ok, _ = self.problem.residual(z, self.weights)
        return 0.5 * float(jnp.sum(r * r)) if ok else math.inf


def _horizons(logs, first: float = 4.0) -> list[float]:
    """A continuation's horizons: 4, 8, 16, ... s while shorter than the longest
    free-swimming log (bench logs are short and well conditioned from the start)."""
    longest = max((log.duration for log in logs if log.mode == "free"), default=0.0)
    out, h = [], first
    while h < 0.75 * longest:
        out.append(h)
        h *= 2.0
    return out


def _continuation(problem, sigma, z, horizons, say, time_limit):
    """Fit the first h seconds of every log, h growing, each fit starting where the last
    ended; a weak prior (1 in the fitted variables: a factor e for log-transformed values)
    keeps parameters that a short horizon does not see from wandering off."""
    P = problem.n_params
    prior = (np.asarray(z[:P], np.float64).copy(), 1.0)
    t0 = time.perf_counter()
    for h in horizons:
        ev = _Evaluator(problem, problem.weights(sigma, horizon=h), prior)
        left = time_limit - (time.perf_counter() - t0)
        res = levenberg_marquardt(ev.residual, ev.linearize, z, max_iterations=60, gtol=1e-4,
                                  ftol=1e-8, time_limit=left, stall=_stall(problem, ev, 10.0),
                                  progress=None)
        if res.status == 3:
            say(f"  continuation: the first {h:g} s fail to simulate at this start; skipped")
            continue
        z = np.asarray(res.x, np.float64)
        prior = (z[:P].copy(), 1.0)
        say(f"  continuation: first {h:g} s of each log: cost {res.cost:.6g} after "
            f"{res.iterations} iterations")
    return z


def _local_fit(problem, sigma, z, say, *, optimizer, max_iterations, time_limit, gradient,
               horizons, centre=None):
    """Continuation over the horizon (when the logs are long enough), then the whole logs.

    The whole-log fit keeps a very weak prior around ``centre`` (the file's values, whatever
    the start, so the answer does not depend on it): SD_FINAL in the
    fitted variables, a factor 20 for log-transformed values. A coefficient the logs see
    (relative standard error 2%: information 2,500 per unit) moves by 1e-5 of its standard
    error for it; one they barely see (the duct of a thruster that never runs) stays
    plausible instead of running off to where the simulation turns stiff and the statistics
    degenerate. Standard errors are the data's alone (no prior).
    """
    t0 = time.perf_counter()
    if horizons and optimizer == "lm":
        z = _continuation(problem, sigma, z, horizons, say, time_limit)
    prior = None if centre is None else (np.asarray(centre, np.float64), SD_FINAL)
    ev = _Evaluator(problem, problem.weights(sigma), prior)
    left = max(time_limit - (time.perf_counter() - t0), 1.0)
    if optimizer == "lm":
        res = levenberg_marquardt(ev.residual, ev.linearize, z, max_iterations=max_iterations,
                                  time_limit=left, stall=_stall(problem, ev), progress=say)
    else:
        res = _bfgs(problem, ev, z, max_iterations, gradient, say)
    say(f"  {optimizer.upper()}: {res.message}; {res.iterations} iterations, cost "
        f"{res.cost:.8g}, {res.wall_time_s:.1f} s")
    return res


def _bfgs(problem, ev, z, max_iterations, gradient, say):
    def value_and_grad(zz):
        if gradient == "reverse":
            c, ok, g = problem.value_and_grad_reverse(zz, ev.weights)
            return float(c), np.asarray(g), bool(ok), {}
        r, ok, A, g = ev.linearize(zz)
        cost = 0.5 * float(jnp.sum(r * r)) if bool(ok) else math.inf
        return cost, np.asarray(g), bool(ok), {"A": np.asarray(A)}

    # Precondition by the Gauss-Newton curvature at the start (unit curvature along every
    # axis), and minimise the plain cost 1/2 |r|^2 in those variables.
    A0 = np.asarray(ev.evaluate(z)[2])
    dg = np.sqrt(np.maximum(np.diag(A0), 0.0))
    dg = np.maximum(dg, 1e-8 * max(float(dg.max()), 1e-300))
    return bfgs(value_and_grad, jnp.asarray(z), max_iterations=max_iterations,
                precondition=dg, gtol=1e-6, progress=say)


def _multistart(problem, sigma, best, say, *, n_starts, seed, horizon, spread, fit_one):
    """Global stage: ``n_starts`` parameter vectors drawn uniformly within +-``spread`` (in
    the fitted variables: a factor 3 either way for log-transformed values) of the start,
    with the initial states the local fit found, scored on the first ``horizon`` seconds of
    every log; the best three are fitted in full (``fit_one``). Returns the best result."""
    P = problem.n_params
    rng = np.random.default_rng(seed)
    z0 = problem.z0()
    ev = _Evaluator(problem, problem.weights(sigma, horizon=horizon))
    starts = []
    for _ in range(n_starts):
        z = np.asarray(best.x, np.float64).copy()
        z[:P] = z0[:P] + rng.uniform(-spread, spread, P)
        starts.append((ev.cost(z), z))
    starts.sort(key=lambda c: c[0])
    finite = [s for s in starts if math.isfinite(s[0])]
    say(f"  global stage: {n_starts} random starts scored on the first {horizon:g} s "
        f"({len(finite)} simulate); fitting the best {min(3, len(finite))}")
    for i, (c, z) in enumerate(finite[:3]):
        say(f"  global start {i + 1} (short-horizon cost {c:.6g}):")
        res = fit_one(z)
        if res.status != 3 and (res.cost < best.cost or not best.converged and res.converged):
            best = res
    return best


def fit(vehicle: Vehicle, logs: Sequence[Log], free, *, tie=None,
        bounds: Mapping[str, tuple] | None = None, transforms: Mapping[str, str] | None = None,
        noise: Mapping[str, float] | None = None, optimizer: str = "lm",
        settings: Settings | None = None, max_iterations: int = 500, time_limit: float = 1800.0,
        noise_rounds: int = 3, rse_threshold: float = 0.02, corr_threshold: float = 0.95,
        gradient: str = "forward", start: Mapping[str, float] | None = None,
        continuation: bool = True, global_starts: int = 24, seed: int = 0,
        reuse: FitProblem | None = None, progress: Callable | None = print) -> FitResult:
    """Fit free vehicle parameters to logs, by the strategy of the module docstring.

    The noise std of each channel is the one given, else the one the data show (third
    differences, :func:`~.noise.noise_from_data`); residuals never replace it. A channel whose
    data show none gets its noise from the residuals, refitting up to ``noise_rounds`` times.
    Every channel of every log is checked against its noise (:func:`~.noise.channel_checks`);
    a misfit is reported, and identifiability verdicts are only issued for a converged fit.

    Args:
        vehicle: the starting vehicle; everything not freed keeps its value.
        logs: parsed logs (:func:`identification.logs.read_log`), free and/or bench mode.
        free: paths / globs to fit (``"drag.cd,thrusters.*.gamma"``).
        tie: globs whose matches share one value.
        bounds: {glob: (lower, upper)}; transforms: {glob: transform name}.
        noise: {channel or prefix: std}; channels not given are estimated from the data.
        optimizer: ``lm`` (Levenberg-Marquardt) or ``bfgs`` (no continuation, no global
            stage).
        settings: simulation and comparison options (:class:`~.settings.Settings`).
        max_iterations, time_limit: of the final fit of each stage [iterations, s].
        noise_rounds: most fits while estimating the noise of channels whose data show none.
        rse_threshold: relative standard error above which a value is not identifiable.
        corr_threshold: |correlation| above which both values are not identifiable.
        gradient: BFGS gradient by ``forward`` mode (J^T r, the default) or ``reverse`` mode.
        start: {parameter name: starting value} overriding the vehicle's.
        continuation: use the horizon continuation (stage 1) before the whole logs.
        global_starts: random starts of the global stage (0: no global stage).
        seed: of the global stage's draws.
        reuse: a problem (``result.problem`` of an earlier fit) whose compilations to share:
            logs of the same layout with other measured values, same everything else
            (checked, else :class:`~.settings.FitSetupError`).
        progress: receives lines of progress text (None: silent).

    Returns:
        :class:`FitResult`.
    """
    t_start = time.perf_counter()
    say = progress or (lambda s: None)
    _check_choices(optimizer, gradient)
    settings = settings or Settings()
    space = ParameterSpace(vehicle, free, tie=tie, bounds=bounds, transforms=transforms)
    problem = FitProblem(vehicle, list(logs), space, settings, compile_from=reuse)
    noise_est, z, compile_time = _prepare(problem, settings, noise, optimizer, start, say)
    stages = _Stages(problem, say, optimizer=optimizer, max_iterations=max_iterations,
                     deadline=t_start + time_limit, gradient=gradient,
                     horizons=_horizons(logs) if continuation else [],
                     global_starts=global_starts, seed=seed, noise_n=noise_est.n)
    rounds, z = refine_noise(stages.fit, problem, z, noise_est, noise_rounds, say)
    return _finish(vehicle, problem, z, rounds, noise_est, t_start, say,
                   optimizer=optimizer, compile_time_s=compile_time,
                   rse_threshold=rse_threshold, corr_threshold=corr_threshold)


def _prepare(problem: FitProblem, settings: Settings, noise, optimizer: str, start, say):
    """(noise estimate, starting vector, compile time) of a new problem: its shooting segments
    initialised, the noise from the data or as given, the set-up announced, and the start
    compiled and linearised (a start that does not simulate is a :class:`FitSetupError`)."""
    t_compile = time.perf_counter()
    problem.initialise_segments()  # (compiles the linearisation, when it has work to do)
    noise_est = initial_noise(problem, problem.logs, noise)
    _announce(problem, problem.logs, settings, optimizer, say)
    z = _starting_point(problem, start)
    compile_time = _first_linearisation(problem, noise_est.sigma, z, t_compile, say)
    return noise_est, z, compile_time


def _finish(vehicle, problem: FitProblem, z, rounds, noise_est, t_start, say, *,
            rse_threshold: float, corr_threshold: float, **fields) -> FitResult:
    """The statistics and verdicts at the fit's optimum z, its warnings said, as a
    :class:`FitResult` (``fields``: the fit's other options and timings, by name)."""
    stats = fit_statistics(problem, z, noise_est)
    verdicts = fit_verdicts(problem, stats, rounds[-1], rse_threshold, corr_threshold)
    verdicts.warnings.extend(noise_free_warnings(noise_est, problem.settings.dt))
    for w in verdicts.warnings:
        say("  warning: " + w)
    notes = list(problem.space.notes) + [f"{log.name}: {n}" for log in problem.logs
                                         for n in log.notes]
    return _fit_result(vehicle, problem, z, stats, verdicts, rounds, noise_est, t_start,
                       notes=notes, rse_threshold=rse_threshold,
                       corr_threshold=corr_threshold, **fields)


def compile_ahead(vehicle: Vehicle, logs: Sequence[Log], free, *, tie=None,
                  bounds: Mapping[str, tuple] | None = None,
                  transforms: Mapping[str, str] | None = None,
                  noise: Mapping[str, float] | None = None,
                  settings: Settings | None = None):
    """Start compiling, in a thread, the linearisation that :func:`fit` with these arguments
    will run (its one compiled program: every evaluation is a linearisation); returns the
    started thread (not a daemon: a process that ends while it compiles, e.g. on an error
    of the step choice, waits for it instead of aborting inside XLA).

    It is a module-level jit keyed by the problem's layout, so a later fit of the same
    layout finds it compiled (join the thread first, or the two compile side by side).
    ``auvjax fit --dt auto`` runs it for the step it will most likely choose while it
    probes the logs. A problem that cannot be built or simulated here is left to the fit,
    which reports it.
    """
    import threading

    def work():
        try:
            space = ParameterSpace(vehicle, free, tie=tie, bounds=bounds, transforms=transforms)
            problem = FitProblem(vehicle, list(logs), space, settings or Settings())
            weights = problem.weights(initial_noise(problem, logs, noise).sigma)
            z = problem.z0()
            problem.linearize(z, weights)[0].block_until_ready()
        except Exception:  # noqa: BLE001  the fit itself raises it, with its context
            pass

    thread = threading.Thread(target=work, daemon=False)
    thread.start()
    return thread


def _check_choices(optimizer: str, gradient: str) -> None:
    if optimizer not in OPTIMIZERS:
        raise FitSetupError(f"optimizer {optimizer!r}: expected one of {', '.join(OPTIMIZERS)}")
    if gradient not in ("forward", "reverse"):
        raise FitSetupError(f"gradient {gradient!r}: expected 'forward' or 'reverse'")


def _starting_point(problem: FitProblem, start: Mapping[str, float] | None) -> np.ndarray:
    """The problem's starting vector, its parameters overridden by ``start`` (by name)."""
    space = problem.space
    z = problem.z0()
    if start:
        unknown = [k for k in start if k not in space.names]
        if unknown:
            raise FitSetupError(
                f"start {unknown[0]!r}: not a free parameter ({', '.join(space.names)})"
            )
        z[: space.n] = space.theta_of(start)
    return z


def _first_linearisation(problem, sigma, z, t_compile, say) -> float:
    """Compile and linearise at the start; the seconds since ``t_compile``. A start that does
    not simulate is a :class:`FitSetupError`."""
    first = _Evaluator(problem, problem.weights(sigma)).evaluate(z)
    first[0].block_until_ready()
    compile_time = time.perf_counter() - t_compile
    say(f"  compiled and linearised in {compile_time:.1f} s")
    if not bool(first[1]):
        raise FitSetupError(
            "the simulation of the logs fails at the starting parameters (non-finite state or "
            "Euler singularity); start closer or bound the parameters"
        )
    return compile_time


class _Stages:
    """The fit's stages at given options: the local fit (continuation, then the whole logs),
    the check of a result against the noise, the global stage."""

    def __init__(self, problem, say, *, optimizer, max_iterations, deadline, gradient, horizons,
                 global_starts, seed, noise_n):
        self.problem, self.say, self.optimizer = problem, say, optimizer
        self.max_iterations, self.deadline, self.gradient = max_iterations, deadline, gradient
        self.horizons, self.global_starts, self.seed = horizons, global_starts, seed
        self.noise_n = noise_n
        self.centre = problem.space.theta0()  # the vehicle file's values, whatever the start

    def local(self, z_start, sigma) -> OptimizeResult:
        return _local_fit(self.problem, sigma, z_start, self.say, optimizer=self.optimizer,
                          max_iterations=self.max_iterations,
                          time_limit=max(self.deadline - time.perf_counter(), 1.0),
                          gradient=self.gradient, horizons=self.horizons,
                          centre=self.centre if self.optimizer == "lm" else None)

    def at_noise(self, res, sigma) -> bool:
        """Every channel of every log fitted to its noise at ``res.x``."""
        aux = self.problem.linearize(res.x, self.problem.weights(sigma))[4]
        return all(c.ok for c in channel_checks(self.problem, aux, sigma, self.noise_n))

    def fit(self, z, sigma) -> OptimizeResult:
        """The local fit from z, then the global stage where it has not reached the noise."""
        res = self.local(z, sigma)
        if self.optimizer == "lm" and self.global_starts and res.status != 3 and not (
            res.converged and self.at_noise(res, sigma)
        ):
            self.say("  the fit has not reached the noise of the data: trying other starts")
            logs = self.problem.logs
            res = _multistart(self.problem, sigma, res, self.say, n_starts=self.global_starts,
                              seed=self.seed,
                              horizon=(self.horizons or [max(lg.duration for lg in logs)])[0],
                              spread=math.log(3.0), fit_one=lambda zz: self.local(zz, sigma))
        return res



def _fit_result(vehicle, problem, z, stats: FitStatistics, verdicts: Verdicts, rounds,
                noise_est, t_start, **fields) -> FitResult:
    """The :class:`FitResult` of the stages' outputs (``fields``: the rest, by name), its wall
    time counted from ``t_start``."""
    preds = sample_predictions(problem, stats.aux)
    per_log, pooled = channel_fits(preds, noise_est.sigma)
    fitted = problem.space.apply(vehicle, jnp.asarray(z[: problem.n_params]))
    return FitResult(
        vehicle=_concrete(fitted), start_vehicle=vehicle, space=problem.space, problem=problem,
        z=z, estimates=verdicts.estimates, states=_state_estimates(problem, stats),
        correlation=stats.correlation, corr_names=stats.corr_names,
        covariance_theta=stats.covariance, channels=pooled, per_log=per_log,
        noise=noise_est.sigma, noise_estimated=noise_est.estimated,
        noise_from_data={c: v for c, v in noise_est.from_data.items() if v is not None},
        noise_from_residuals=stats.from_residuals, residual_variance=stats.residual_variance,
        rounds=rounds, cost=stats.cost, iterations=sum(r.iterations for r in rounds),
        converged=verdicts.converged, message=verdicts.message, warnings=verdicts.warnings,
        predictions=preds, settings=problem.settings, checks=stats.checks,
        correlation_notes=verdicts.notes, wall_time_s=time.perf_counter() - t_start,
        residual_correlation=stats.correlation_factor, **fields,
    )


def _announce(problem, logs, settings, optimizer, say):
    g0 = problem.groups
    P, E = problem.n_params, problem.size - problem.n_params
    say(f"fit: {len(logs)} log(s) ({', '.join(log.name for log in logs)}), "
        f"{problem.n_measurements} samples of {len(problem.channel_names)} channels; {P} free "
        f"parameter(s)" + (f" + {E} free state entries" if E else "")
        + f"; {optimizer.upper()}; dt = {settings.dt:g} s ({settings.method})"
        + ("" if settings.segment is None else f", shooting segments of {settings.segment:g} s"))
    fi = problem.settings.free_initial
    if fi and any(g.model.kind == "free" for g in g0):
        say(f"  initial state of each free-swimming log fitted: {', '.join(fi)}"
            + (" (the default; --free-initial none takes it from the first samples)"
               if tuple(settings.free_initial) == ("auto",) else ""))
    for g in g0:
        say(f"  {g.model.label()}: {g.n_pieces} pieces of {g.L * settings.dt:g} s, states kept "
            f"every {g.k} step(s)" + ("" if g.k > 1 or _aligned(g) else
                                       f", {settings.interpolation} interpolation between steps"))


def _aligned(g) -> bool:
    return bool(np.all(np.sum(g.row_w != 0, axis=2)[g.row_valid] == 1))


def _state_estimates(problem: FitProblem, stats: FitStatistics) -> list[StateEstimate]:
    """The fitted initial (and segment) states and biases, with their standard errors."""
    return [StateEstimate(problem.state_entry_name(i), float(stats.state_values[i]),
                          float(_state_initial(problem, i)), float(stats.state_std_errors[i]))
            for i in range(problem.size - problem.space.n)]


def _state_initial(problem: FitProblem, i: int) -> float:
    if i >= problem.n_states:  # a bias: 0 at the start
        return 0.0
    gi, s, f = problem.state_entries[i]
    g = problem.groups[gi]
    return float(g.x0_base[s, g.free_el[f]])


def _concrete(vehicle: Vehicle) -> Vehicle:
    import jax

    return jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)), vehicle)


def truth_comparison(result: FitResult, truth: Vehicle) -> dict:
    """{parameter name: dict(truth, error, relative_error, error_in_std_errors)} against a
    known vehicle (synthetic studies)."""
    out = {}
    for e in result.estimates:
        tv = float(np.mean([float(get_value(truth, p)) for p in e.paths]))
        err = e.value - tv
        out[e.name] = dict(
            truth=tv,
            error=err,
            relative_error=err / tv if tv else math.inf,
            error_in_std_errors=err / e.std_error if e.std_error > 0 else math.inf,
        )
    return out

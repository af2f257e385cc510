"""Optimal tank-test inputs: thruster voltages chosen for the most information per run.

The design problem (issue 13): R runs of fixed length, each from rest at a start point in a
tank (:mod:`auvjax.design.tank`); each thruster's voltage is piecewise linear on a knot grid,
and a run's information about the free coefficients is the fit's own
(:mod:`auvjax.design.plan_model`); the plan minimises a criterion of the runs' information
(:mod:`auvjax.design.criteria`) within the tank's constraints
(:mod:`auvjax.design.plan_objective`). This module is the driver, :func:`optimize_inputs`:
a batched multistart over screened designs, white noise on the knots and designs that rock the
vehicle at its roll and pitch frequencies (the restoring moment's), which roll and pitch
damping need and white noise rarely gives; then block-coordinate descent by Adam
(:class:`auvjax.optimize.Adam`) with accept or refuse.

Criteria: ``D`` (log det of the information, maximised), ``A`` (trace of the relative
covariance, minimised), ``worst`` (the largest relative standard error, as a smooth maximum).
Constraints, on the predicted path at the planning values and, with ``robust``, at coefficient
values drawn around them: the vehicle inside the tank's box less a margin (and within a
depth range if given), |roll| and |pitch| below a limit; enforced by a quadratic penalty
that grows until they hold. With a final rest (``InputGrid.rest``), the last seconds of
every run at 0 V and the run at rest at its end (:meth:`DesignObjective.settle`).

The planner's public names are importable from here (the pieces live in the modules above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from auvjax import state as st
from auvjax.design.criteria import (
    CRITERIA,
    criterion_value,
    relative_std_errors,
    verdict_excess,
)
from auvjax.design.plan_model import NUISANCE, ExperimentModel, InputGrid, coefficient_draws
from auvjax.design.plan_objective import DesignObjective, PlanSettings
from auvjax.design.tank import (
    TANK_MAX_M,
    Tank,
    constraint_penalty,
    end_rest_penalty,
    parse_tank,
    path_margins,
    violation,
)
from auvjax.optimize import Adam
from auvjax.vehicle import Vehicle
from identification.statistics import correlation, covariance

__all__ = ["Tank", "InputGrid", "ExperimentModel", "PlanSettings", "PlanResult", "parse_tank",
           "optimize_inputs", "criterion_value", "relative_std_errors", "path_margins",
           "coefficient_draws", "DesignObjective", "modal_frequencies", "verdict_excess",
           "violation", "constraint_penalty", "end_rest_penalty", "not_at_rest", "CRITERIA",
           "NUISANCE", "TANK_MAX_M"]


@dataclass(frozen=True)
class PlanResult:
    """The optimised inputs and what they are predicted to give.

    Attributes:
        volts: knot voltages (R, K, n); times: the knots (K,) [s].
        information: the coefficients' information (P, P) at the planning values.
        rse: predicted relative standard errors (P,); names: the free values.
        criterion: the criterion's value (see :func:`criterion_value`).
        history: per iteration (criterion, penalty, largest violation [m or rad]).
        paths: states (R, T, S) at the planning values; t: their times.
        margins: per run, the least distance to the tank's walls, floor and surface over the
            path [m] at the planning values, and the same over every constraint draw.
        attitude: per run, the largest |roll| and |pitch| [deg] (planning values).
        end_rates: per run, the largest |velocity| [m/s] and |Euler rate| [rad/s] at the
            run's end (planning values); end_rates_draws: the same, largest over the
            constraint draws and the planning values (the rest is planned at the latter:
            open-loop inputs stop a vehicle whose coefficients differ only roughly).
    """

    volts: np.ndarray
    times: np.ndarray
    information: np.ndarray
    rse: np.ndarray
    names: list
    criterion: float
    history: list
    paths: np.ndarray
    t: np.ndarray
    margins: np.ndarray
    margins_draws: np.ndarray
    attitude: np.ndarray
    seconds: float
    end_rates: np.ndarray
    end_rates_draws: np.ndarray


def _random_design(rng, shape):
    """Knot values of a random start: voltages of random sign and size at every knot."""
    return jnp.asarray(rng.normal(0.0, 0.8, shape))


def modal_frequencies(vehicle: Vehicle) -> np.ndarray:
    """The roll and pitch natural frequencies [rad/s] of the restoring moment, small angles:
    sqrt(B h / (I + added inertia)) with h the height of the centre of buoyancy above the CG
    (model.md's restoring and mass matrix); empty when the CB is not above the CG."""
    b = vehicle.body
    h = -float(np.asarray(b.center_of_buoyancy)[2])
    if not h > 0:
        return np.zeros(0)
    inertia = np.diag(np.asarray(b.inertia, np.float64))[:2]
    added = np.asarray(b.added_mass, np.float64)[3:5]
    return np.sqrt(float(b.buoyancy) * h / (inertia + added))


def _modal_design(rng, grid: InputGrid, freqs, directions):
    """Knot values of a start that rocks the vehicle at one of its natural frequencies: each
    thruster a steady part and a sine at that frequency (x 0.8 to 1.05), random amplitudes and
    phases. Roll and pitch damping act only while the vehicle rocks, and the restoring moment
    makes rocking at resonance the cheapest way to large angles; white-noise starts reach it
    rarely. A thruster that pushes vertically gets a small steady part: a neutral vehicle under
    a steady vertical thrust reaches the floor or the surface within a run.

    With a final rest (``grid.rest``) the run must end still, and the rocking decays slowly by
    itself (quadratic damping; AUViking's thrusters have no arm about roll or pitch to stop
    it): the sine's phase flips at 50-75% of the time before the rest, so that the same input
    that built the rocking up takes it out again, and the steady part reverses for the last
    10-20% of it, to brake."""
    t = grid.times[1:, None]
    n = grid.n_thrusters
    w = float(rng.choice(freqs)) * rng.uniform(0.8, 1.05)
    vertical = np.abs(np.asarray(directions, np.float64)[:, 2])
    steady = rng.uniform(-1.0, 1.0, n) * (2.0 / 3.0 * (1.0 - vertical) + 0.125 * vertical)
    amp = rng.uniform(0.0, 5.0 / 6.0, n)
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    flip = np.ones_like(t)
    brake = np.ones_like(t)
    if grid.rest > 0:
        free = grid.duration - grid.rest
        flip = np.where(t < rng.uniform(0.5, 0.75) * free, 1.0, -1.0)
        brake = np.where(t < rng.uniform(0.8, 0.9) * free, 1.0, -1.0)
    v = np.clip(steady * brake + amp * flip * np.sin(w * t + phase), -0.96, 0.96)
    return jnp.asarray(np.arctanh(v))


def optimize_inputs(em: ExperimentModel, tank: Tank, ps: PlanSettings,
                    progress=print, objective: DesignObjective | None = None) -> PlanResult:
    """The runs' knot voltages that optimise the criterion within the tank (see module).

    Runs are chosen one after another from ``starts`` screened designs each (white noise and
    modal; the one that adds most to the runs before it, penalty included), then improved by
    block-coordinate descent:
    ``iterations`` sweeps, each an Adam step on every run's knots with the others' information
    held, taken only where it lowers the objective (criterion + penalty; else the run's step
    halves). The information carries a weak prior (relative standard error 100% on every free
    value) so that the first run's criterion is finite. ``objective``: the compiled pieces
    of an earlier call with the same model, tank and settings (reused, not compiled again).
    """
    import time

    t0 = time.perf_counter()
    ps.check()
    tank.check()
    obj = objective if objective is not None else DesignObjective(em, tank, ps)
    grid = em.grid
    P = em.space.n
    prior = jnp.eye(P)
    rng = np.random.default_rng(ps.seed)
    shape = (grid.n_knots - 1, em.vehicle.n_thrusters)
    mu = ps.penalty
    if ps.iterations and objective is None:
        obj.compile_in_background(_random_design(np.random.default_rng(0), shape),
                                  jnp.zeros((P, P)), mu)
    A, S = _screen_starts(obj, ps, shape, prior, mu, rng, progress)
    A, history, mu = _descend(obj, ps, A, S, prior, mu, progress)
    outs = [obj.screen(a, jnp.zeros((P, P)), mu) for a in A]
    F = np.asarray(sum(o[3] for o in outs))
    xs_all = np.stack([np.asarray(obj.states(a)) for a in A], axis=1)  # (draws, R, T, S)
    return PlanResult(
        volts=np.stack([np.asarray(grid.volts(a)) for a in A]), times=grid.times,
        information=F, rse=relative_std_errors(F), names=list(em.space.names),
        criterion=float(criterion_value(jnp.asarray(F), ps.criterion)), history=history,
        paths=xs_all[0], t=em.times, margins=path_margins(xs_all[0], tank),
        margins_draws=path_margins(xs_all, tank).min(axis=0),
        attitude=np.degrees(np.abs(xs_all[0][..., st.ANGLES][..., :2]).max(axis=1)),
        seconds=time.perf_counter() - t0,
        end_rates=_end_rates(xs_all[0]), end_rates_draws=_end_rates(xs_all).max(axis=0))


def _end_rates(xs) -> np.ndarray:
    """(..., R, 2): each run's largest |velocity| and |Euler rate| at its end."""
    end = np.abs(np.asarray(xs)[..., -1, :6])
    return np.stack([end[..., :3].max(axis=-1), end[..., 3:].max(axis=-1)], axis=-1)


def not_at_rest(end_rates, tol: float) -> list[int]:
    """The runs (indices) whose end speed or Euler rate, (R, 2) as ``PlanResult.end_rates``,
    is above ``tol``."""
    return [r for r, (v, w) in enumerate(np.asarray(end_rates)) if max(v, w) > tol]


def _screen_starts(obj, ps, shape, prior, mu, rng, progress):
    """Each run in turn: the best of ``starts`` designs (white noise, and modal every other
    one) given the runs before it."""
    P = prior.shape[0]
    em = obj.em
    freqs = modal_frequencies(em.vehicle)
    directions = np.stack([np.asarray(t.direction) for t in em.vehicle.thrusters])
    A, S = [], []
    for r in range(ps.runs):
        F_rest = prior + sum(S, jnp.zeros((P, P)))
        best = None
        for j in range(ps.starts):
            if j % 2 and len(freqs):
                a = _modal_design(rng, em.grid, freqs, directions)
            else:
                a = _random_design(rng, shape)
            a = obj.settle(a)
            val, c, vmax, Sj = obj.screen(a, F_rest, mu)
            if best is None or float(val) < best[0]:
                best = (float(val), a, Sj, float(c), float(vmax))
        A.append(best[1])
        S.append(best[2])
        if progress:
            progress(f"run {r + 1}/{ps.runs}: best of {ps.starts} starts: criterion "
                     f"{best[3]:.5g}, largest constraint violation {best[4]:.3g}")
    return A, S


def _descend(obj, ps, A, S, prior, mu, progress):
    """Block-coordinate descent from the screened runs: (the best knots that keep every
    constraint, or the last ones if none did; the history; the final penalty weight)."""
    P = prior.shape[0]
    opt = [Adam(a, ps.learning_rate, ps.max_learning_rate) for a in A]
    history = []
    best = (math.inf, list(A))
    for it in range(1, ps.iterations + 1):
        worst_v = 0.0
        for r in range(ps.runs):
            F_rest = prior + sum((S[q] for q in range(ps.runs) if q != r), jnp.zeros((P, P)))
            (val, (c, p, vmax, Sr)), g = obj.gradient(opt[r].a, F_rest, mu, aim=True)
            if np.all(np.isfinite(np.asarray(g))):
                a_new, state = opt[r].trial(g)
                a_new = obj.settle(a_new)
                val1, _, vmax1, S1 = obj.screen(a_new, F_rest, mu, aim=True)
                if float(val1) < float(val):
                    opt[r].accept(a_new, state)
                    Sr, vmax = S1, vmax1
                else:
                    opt[r].refuse()
            S[r] = Sr
            worst_v = max(worst_v, float(vmax))
        F = prior + sum(S)
        c = float(criterion_value(F, ps.criterion))
        aim = c + ps.verdict_weight * float(verdict_excess(F, ps.rse_aim, ps.corr_aim))
        history.append((c, worst_v, mu))
        if worst_v <= 0 and aim < best[0]:
            best = (aim, [o.a for o in opt])
        if progress:
            cov = covariance(np.asarray(F))
            rse = np.sqrt(np.diag(cov))
            corr = np.abs(correlation(cov)) - np.eye(P)
            progress(f"iteration {it}/{ps.iterations}: criterion {c:.5g}, largest predicted "
                     f"rel. std error {100 * float(np.max(rse)):.3g}%, largest |correlation| "
                     f"{float(np.nanmax(corr)):.3f}, largest constraint violation "
                     f"{worst_v:.3g}, penalty weight {mu:g}")
        if it % ps.check_every == 0 and worst_v > 0:
            mu *= 4.0
    return (best[1] if math.isfinite(best[0]) else [o.a for o in opt]), history, mu

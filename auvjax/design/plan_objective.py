"""The planner's objective: its settings, and the compiled criterion, penalty and gradient.

:class:`PlanSettings` says how :func:`auvjax.design.experiment.optimize_inputs` searches and
what it aims at. :class:`DesignObjective` compiles, per run (one program whatever the number of
runs), the criterion (:mod:`auvjax.design.criteria`) of the run's information with the other
runs' held, plus the constraint penalty (:mod:`auvjax.design.tank`) on its path at the planning
values and at coefficient draws around them: its value for screening and its gradient in the
run's knots for the descent. With a final rest (``InputGrid.rest``) each trial design's last
free knots are corrected by Levenberg-Marquardt on the end state
(:meth:`DesignObjective.settle`, a projection, not differentiated), so that the criterion
compares designs that can be stopped, and a light penalty holds what the correction leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.design.criteria import CRITERIA, criterion_value, verdict_excess
from auvjax.design.plan_errors import PlanInputError
from auvjax.design.plan_model import ExperimentModel, coefficient_draws
from auvjax.design.tank import Tank, constraint_penalty, end_rest_penalty
from auvjax.errors import UserError
from auvjax.optimize import levenberg_marquardt

__all__ = ["PlanSettings", "DesignObjective"]


@dataclass(frozen=True)
class PlanSettings:
    """How :func:`optimize_inputs` searches.

    Attributes:
        runs: number of runs (each its own knot profile).
        criterion: ``D`` (default), ``A`` or ``worst`` (see :func:`criterion_value`).
        iterations: sweeps of block-coordinate descent (an Adam step on each run's knots);
            0 keeps the best screened starts.
        starts: designs screened per run (their criterion and penalty, no gradient): white
            noise on the knots and, every other one, rocking at a natural frequency
            (:func:`modal_frequencies`; white noise only when the vehicle has none).
        learning_rate: Adam's first step in the knots' free values (V = vmax tanh a).
        max_learning_rate: the largest it grows to (x 1.2 after each step that lowers the
            objective; halved after one that does not).
        attitude_limit_deg: the largest |roll| and |pitch| allowed on the path.
        robust: coefficient draws the criterion is averaged over (0: the planning values).
        spread: the draws' relative spread: log-uniform within x/(1 + spread), and the
            constraints also hold at ``constraint_draws`` such draws plus the two corners
            (every coefficient x (1 - spread) and x (1 + spread)).
        penalty: the constraint penalty's initial weight; it grows x 4 while the path breaks
            a constraint at a check (every ``check_every`` iterations).
        verdict_weight: the weight of :func:`verdict_excess` added to the criterion during the
            descent (0: the criterion alone), which steers the plan towards the fit's verdict
            (relative standard error at most 2%, no correlation beyond 0.95), aimed at with a
            margin: every relative standard error below ``rse_aim`` and every correlation
            within ``corr_aim``. Log det alone trades a pair's correlation for the volume of
            information.
        rest_tolerance: with a final rest (``InputGrid.rest``), the largest |velocity| [m/s] and
            |Euler rate| [rad/s] allowed at the run's end (at the planning values); each trial
            design's last free knots are corrected towards it (``DesignObjective.settle``)
            and a penalty acts from 80% of it.
        rest_weight: that penalty's weight relative to the tank's [s^2]: small, because the
            correction does most of the work and a heavy penalty makes the screening prefer
            starts that barely move over informative ones that can be stopped.
        slack, slack_deg: the penalty acts from this far inside the tank's box [m] and the
            attitude limit [deg], so that the optimiser, which settles where the penalty and
            the criterion balance, settles inside the limits themselves.
        seed: the screened starts and the draws.
    """

    runs: int = 4
    criterion: str = "D"
    iterations: int = 60
    starts: int = 32
    learning_rate: float = 0.05
    max_learning_rate: float = 0.4
    attitude_limit_deg: float = 30.0
    robust: int = 0
    spread: float = 0.3
    constraint_draws: int = 6
    penalty: float = 10.0
    check_every: int = 10
    verdict_weight: float = 10.0
    rse_aim: float = 0.018
    corr_aim: float = 0.9
    slack: float = 0.05
    slack_deg: float = 0.5
    rest_tolerance: float = 0.05
    rest_weight: float = 2.0
    seed: int = 0

    def check(self) -> None:
        if self.criterion not in CRITERIA:
            raise PlanInputError(f"{{criterion}} {self.criterion!r}: expected one of "
                                 f"{', '.join(CRITERIA)}")
        for name in ("runs", "starts"):
            if getattr(self, name) < 1:
                raise PlanInputError(f"{{{name}}}: must be at least 1, got {getattr(self, name)}")
        if self.iterations < 0:
            raise PlanInputError(f"{{iterations}}: must be >= 0 (0: the best random start), got "
                                 f"{self.iterations}")
        if not 0 < self.learning_rate <= self.max_learning_rate:
            raise UserError(f"learning rates: need 0 < learning_rate <= max_learning_rate, got "
                            f"{self.learning_rate!r} and {self.max_learning_rate!r}")
        if not (self.verdict_weight >= 0 and self.rse_aim > 0 and 0 < self.corr_aim < 1):
            raise UserError(f"verdict settings: need verdict_weight >= 0, rse_aim > 0 and "
                            f"0 < corr_aim < 1, got {self.verdict_weight!r}, "
                            f"{self.rse_aim!r}, {self.corr_aim!r}")
        if not self.rest_tolerance > 0:
            raise PlanInputError(f"{{rest_tolerance}} must be > 0 (m/s and rad/s), got "
                                 f"{self.rest_tolerance!r}")
        if not 0 < self.attitude_limit_deg < 89:
            raise PlanInputError(f"{{attitude_limit_deg}} must be in (0, 89) deg, got "
                                 f"{self.attitude_limit_deg!r}")
        if not self.attitude_limit_deg > self.slack_deg:
            raise PlanInputError(f"{{attitude_limit_deg}} {self.attitude_limit_deg:g} deg: must be "
                                 f"above the attitude penalty's slack, {self.slack_deg:g} deg")
        if not (0 <= self.slack and 0 <= self.slack_deg):
            raise UserError(f"penalty slack must be >= 0, got "
                            f"{self.slack!r} m and {self.slack_deg!r} deg")
        if self.robust < 0 or self.constraint_draws < 0:
            raise PlanInputError("{robust} and the constraint draws must be >= 0")
        if not 0 <= self.spread < 1:
            raise PlanInputError(f"{{spread}} must be in [0, 1), got {self.spread!r}")


class DesignObjective:
    """The compiled pieces of one design problem, per run (one program whatever the number of
    runs): a run's information and constraint penalty (screening), and the value and gradient
    of the criterion in that run's knots with the other runs' information held."""

    def __init__(self, em: ExperimentModel, tank: Tank, ps: PlanSettings):
        self.em, self.tank, self.ps = em, tank, ps
        self.box = jnp.asarray(tank.box())
        self.lim = math.radians(ps.attitude_limit_deg)
        self.thetas = jnp.asarray(coefficient_draws(em.space, ps.robust, ps.spread, ps.seed + 1,
                                                    corners=False)) if ps.robust else \
            em.theta0[None]
        self.draws = jnp.asarray(coefficient_draws(em.space, ps.constraint_draws, ps.spread,
                                                   ps.seed + 2, corners=ps.spread > 0))
        # never more than half the way from the start point to the box's nearest side
        self.slack = (min(ps.slack, 0.5 * float(np.min(np.abs(tank.box())))),
                      math.radians(ps.slack_deg))
        # Two gradient programs (the criterion with the path at the planning values, and the
        # paths at the draws), compiled side by side: XLA compiles each on one core.
        self.value_and_grad = jax.jit(jax.value_and_grad(self._run, has_aux=True))
        self.draws_value_and_grad = jax.jit(jax.value_and_grad(self._at_draws, has_aux=True))
        self._compiled = {}
        self._threads = []
        self._screen = jax.jit(self._screen_run)
        self.states = jax.jit(self._states)
        self._rows, self._end = self._end_program() if em.grid.rest > 0 else (None, None)

    # ---- the traced pieces (compiled in __init__) ---------------------------------------------

    def _penalty(self, xs):
        return constraint_penalty(xs, self.box, self.lim, self.em.dt, *self.slack)

    def _draws_penalty(self, v):
        """The penalty on the paths at the constraint draws of the knot voltages v."""
        if not self.draws.shape[0]:
            return jnp.zeros(()), jnp.zeros(())
        em = self.em
        return self._penalty(jax.vmap(lambda th: em.paths(em.vehicle, th, v))(self.draws))

    def _own_penalty(self, xs0):
        """The penalty on the path at the planning values (and its end at rest)."""
        p, vmax = self._penalty(xs0)
        if self.em.grid.rest > 0:  # the run must end at rest (at the planning values)
            pr, vr = end_rest_penalty(xs0, self.ps.rest_tolerance, self.ps.rest_weight)
            p, vmax = p + pr, jnp.maximum(vmax, vr)
        return p, vmax

    def _aimed(self, F, wv):
        """wv x the distance from the verdict (at the planning values)."""
        return wv * verdict_excess(F, self.ps.rse_aim, self.ps.corr_aim)

    def _run(self, a, F_rest, mu, wv):
        em, ps = self.em, self.ps
        v = em.grid.volts(a)
        Ss, xss = jax.vmap(lambda th: em.run_information(em.vehicle, th, v))(self.thetas)
        c = jnp.mean(jax.vmap(lambda S: criterion_value(F_rest + S, ps.criterion))(Ss))
        c = c + self._aimed(F_rest + Ss[0], wv)
        p, vmax = self._own_penalty(xss[0])
        return c + mu * p, (c, p, vmax, Ss[0])

    def _at_draws(self, a, mu):
        p, vmax = self._draws_penalty(self.em.grid.volts(a))
        return mu * p, (p, vmax)

    def _screen_run(self, a, F_rest, mu, wv):
        em = self.em
        v = em.grid.volts(a)
        S, xs0 = em.run_information(em.vehicle, em.theta0, v)
        p0, v0 = self._own_penalty(xs0)
        p1, v1 = self._draws_penalty(v)
        c = criterion_value(F_rest + S, self.ps.criterion) + self._aimed(F_rest + S, wv)
        return c + mu * (p0 + p1), c, jnp.maximum(v0, v1), S

    def _states(self, a):
        em = self.em
        return jax.vmap(lambda th: em.paths(em.vehicle, th, em.grid.volts(a)))(
            jnp.concatenate([em.theta0[None], self.draws]))

    # ---- host side --------------------------------------------------------------------------

    def _end_program(self):
        """With a final rest: (the rows of a that brake: the last free knots, up to three;
        the program giving the end state's velocities and Euler rates and their Jacobian in
        those rows, by forward mode), for the braking correction (``settle``)."""
        em, grid = self.em, self.em.grid
        free = np.flatnonzero(grid.free_knots[1:])
        rows = jnp.asarray(free[-min(3, len(free)):])

        def end_state(b, a):
            v = grid.volts(a.at[rows].set(b))
            r = em.paths(em.vehicle, em.theta0, v)[-1, :6]
            return r, r

        def end_and_jacobian(a):
            J, r = jax.jacfwd(end_state, has_aux=True)(a[rows], a)
            return r, J.reshape(r.shape[0], -1)

        return rows, jax.jit(end_and_jacobian)

    def settle(self, a, iterations: int = 8):
        """The knots a with their last free ones (up to three per thruster) corrected so that
        the run ends at rest, as far as the thrusters can bring it there: Levenberg-Marquardt
        on the end state's velocities and Euler rates (at the planning values) in those
        knots; a unchanged without a final rest. Not differentiated: a projection that the
        descent applies to each trial and the screening to each start, so that the criterion
        compares designs that end at rest (with a penalty alone the descent braked by small
        steps: on AUViking's four 30 s runs, --rest 2.5, from 0.38 to 0.13 m/s in 40
        iterations, and the screening, ranking starts by that penalty, chose ones that barely
        rocked: roll damping 42%)."""
        if self._end is None:
            return a
        rows = self._rows
        shape = a[rows].shape
        last = []  # (x, r, J) of the latest evaluation: a trial LM accepts is linearised there

        def end(x):
            r, J = (np.asarray(v) for v in self._end(a.at[rows].set(
                jnp.asarray(x.reshape(shape), a.dtype))))
            last[:] = [x, r, J]
            return r, J

        def residual(x):
            r, _ = end(x)
            return r, bool(np.all(np.isfinite(r)))

        def linearize(x):
            r, J = last[1:] if last and last[0] is x else end(x)
            return r, bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J))), J.T @ J, J.T @ r

        # the fixed damping rule, every trial counted, the knots' free values kept within
        # +-3 (|V| <= vmax tanh 3), no test but the residuals' own
        res = levenberg_marquardt(residual, linearize, np.asarray(a[rows]).reshape(-1),
                                  max_iterations=iterations, gtol=0.0, xtol=0.0, ftol=0.0,
                                  damping="fixed", project=lambda x: np.clip(x, -3.0, 3.0),
                                  rtol=0.5 * self.ps.rest_tolerance, max_evaluations=iterations,
                                  progress=None)
        return a.at[rows].set(jnp.asarray(np.asarray(res.x).reshape(shape), a.dtype))

    def compile_in_background(self, a, F_rest, mu) -> None:
        """Start compiling the gradient programs in threads (XLA releases the GIL), so that
        they compile side by side while the starts are screened."""
        import threading

        mu = jnp.asarray(mu)
        wv = jnp.asarray(0.0)
        jobs = {"run": lambda: self._compile(self.value_and_grad, a, F_rest, mu, wv),
                "draws": lambda: self._compile(self.draws_value_and_grad, a, mu)}

        def work(key, job):
            self._compiled[key] = job()

        # not daemons: a process ending while they compile waits (a daemon killed inside
        # XLA's compile aborts the process)
        self._threads = [threading.Thread(target=work, args=kv, daemon=False)
                         for kv in jobs.items()]
        for t in self._threads:
            t.start()

    @staticmethod
    def _compile(f, *args):
        """f compiled for args without LLVM's expensive passes: the reverse-over-forward
        program is the largest auvjax compiles, and on the test objective they took 30-50 s
        of its 174-191 s of compile for no gain in its run time (``benchmarks/plan_compile.py``)."""
        return f.lower(*args).compile(compiler_options={"xla_llvm_disable_expensive_passes":
                                                         True})

    def screen(self, a, F_rest, mu, aim: bool = False):
        """(value, criterion, largest violation, S) of one run without gradients: the
        criterion with the other runs' information F_rest held (plus the verdict term when
        ``aim``), value = that + mu x the constraint penalty."""
        wv = self.ps.verdict_weight if aim else 0.0
        return self._screen(a, F_rest, jnp.asarray(mu), jnp.asarray(wv))

    def gradient(self, a, F_rest, mu, aim: bool = False):
        """(value, (criterion, penalty, largest violation, S)), gradient in a: the criterion
        with the other runs' information F_rest held (plus the verdict term when ``aim``),
        plus mu x the constraint penalty."""
        wv = jnp.asarray(self.ps.verdict_weight if aim else 0.0)
        for t in self._threads:
            t.join()
        self._threads = []
        mu = jnp.asarray(mu)
        if "run" not in self._compiled:
            self._compiled["run"] = self._compile(self.value_and_grad, a, F_rest, mu, wv)
            self._compiled["draws"] = self._compile(self.draws_value_and_grad, a, mu)
        f_run, f_draws = self._compiled["run"], self._compiled["draws"]
        (val, (c, p, vmax, S)), g = f_run(a, F_rest, mu, wv)
        (val1, (p1, vmax1)), g1 = f_draws(a, mu)
        return (val + val1, (c, p + p1, jnp.maximum(vmax, vmax1), S)), g + g1

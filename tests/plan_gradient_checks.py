"""The planner's compiled gradient, checked in a process of its own (run by
``test_experiment.py::test_the_compiled_planner_gradient_without_loop_folding``, with
``AUVJAX_FOLD_LOOPS=0``: folding changes how XLA:CPU compiles loops, not what they compute).

    python tests/plan_gradient_checks.py TMP_DIR

Builds the objective of tests/test_experiment.py (its model, small tank and settings), then
checks d(criterion + penalty)/d(knots) against central differences and runs the optimiser on
it; prints ``gradient ok`` and ``optimizer ok``, or fails with the assertion that did not hold.
"""

from __future__ import annotations

import sys
from pathlib import Path

import auvjax

auvjax.configure_xla()  # honours AUVJAX_FOLD_LOOPS=0, as the CLI does

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_experiment import SETTINGS, SMALL_TANK, SUITE, design, ex, model_for  # noqa: E402


def gradient_matches_finite_differences(model, objective):
    """d(criterion + penalty)/d(knots) of one run, with another run's information held, by
    reverse mode over the simulator's forward-mode sensitivities, against central
    differences of the screening value (a separate, forward-only program); with and without
    the verdict term (active here: a 6 s run leaves most errors far above 1.8%)."""
    P = model.space.n
    F_rest = jnp.eye(P) + objective.screen(design(model, 7), jnp.zeros((P, P)), 10.0)[3]
    a = design(model, 5) * 2.0  # large voltages: the path leaves the small tank (penalty on)
    mu = 10.0
    # the gradient with every term on (criterion, verdict, penalty: the one program serves
    # both aims, the verdict's weight an argument), checked against central differences
    (val, (c, p, vmax, S)), g = objective.gradient(a, F_rest, mu, aim=True)
    assert float(p) > 0 and float(vmax) > 0
    g = np.asarray(g)
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-3
    h = 1e-5
    for idx in [(0, 0), (1, 2), (2, 1)]:
        e = np.zeros(a.shape)
        e[idx] = h
        fd = (float(objective.screen(a + e, F_rest, mu, aim=True)[0])
              - float(objective.screen(a - e, F_rest, mu, aim=True)[0])) / (2 * h)
        assert fd == pytest.approx(g[idx], rel=1e-4, abs=1e-6)
    assert float(val) == pytest.approx(float(objective.screen(a, F_rest, mu, aim=True)[0]),
                                       rel=1e-12)
    # without the verdict term: the value falls by exactly its weight x the excess
    (val0, _), _g0 = objective.gradient(a, F_rest, mu, aim=False)
    assert float(val0) == pytest.approx(float(objective.screen(a, F_rest, mu)[0]), rel=1e-12)
    excess = float(ex.verdict_excess(F_rest + S, 0.018, 0.9))
    assert excess > 0.5
    assert float(val) - float(val0) == pytest.approx(10.0 * excess, rel=1e-9)


def optimizer_improves_the_criterion_and_stays_in_a_small_tank(model, objective):
    """A 2 m x 1.2 m x 1.2 m tank: random designs leave it; the plan improves on its best
    random starts and keeps every run inside, at the planning values and at the draws 30%
    away; every accepted step lowers the objective."""
    tank = objective.tank
    ps = objective.ps
    lines = []
    res = ex.optimize_inputs(model, tank, ps, progress=lines.append, objective=objective)
    crit = [c for c, _, _ in res.history]
    assert min(crit) < crit[0] - 0.5  # descent improves on the best random starts
    assert np.all(res.margins > 0.0) and np.all(res.margins_draws > 0.0)  # inside the tank
    assert np.all(np.abs(res.volts) <= 12.0) and np.all(res.volts[:, 0] == 0)
    assert len(lines) == 2 + 12


def main(tmp: str) -> int:
    suite_file = Path(tmp) / "tank.toml"
    suite_file.write_text("[channels]\n" + "".join(f"{c} = {{ rate = {r}, noise = {n} }}\n"
                                                  for c, (r, n) in SUITE.items()))
    model = model_for(suite_file)
    tank = ex.parse_tank(SMALL_TANK["text"], margin=SMALL_TANK["margin"])
    objective = ex.DesignObjective(model, tank, ex.PlanSettings(**SETTINGS))
    gradient_matches_finite_differences(model, objective)
    print("gradient ok", flush=True)
    optimizer_improves_the_criterion_and_stays_in_a_small_tank(model, objective)
    print("optimizer ok", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

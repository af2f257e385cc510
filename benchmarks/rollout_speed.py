"""A compiled 30 s rollout of AUViking's surge per method (RK4 at 1 ms, IMEX at 5 ms, both
looped), the least CPU time of 25 calls: to compare two trees of the code on one machine,
run it alternately with each on PYTHONPATH.

    PYTHONPATH=. python benchmarks/rollout_speed.py
"""

import json
import time

import auvjax

auvjax.configure_xla()

import jax  # noqa: E402

from auvjax import state as st  # noqa: E402

jax.config.update("jax_enable_x64", True)


def main() -> None:
    v = auvjax.load_vehicle("auviking")
    prof = auvjax.get_scenario("surge", v).profile(v)
    out = {}
    for method, dt in (("rk4", 1e-3), ("imex", 5e-3)):
        n = int(round(30 / dt))
        vf, vh = auvjax.stage_voltages(prof, dt, n)
        f = jax.jit(lambda vf, vh, dt=dt, method=method: auvjax.rollout(
            v, st.zeros(3), vf, vh, dt, 100, method=method)[0])
        jax.block_until_ready(f(vf, vh))
        best = float("inf")
        for _ in range(25):
            t0 = time.process_time()
            jax.block_until_ready(f(vf, vh))
            best = min(best, time.process_time() - t0)
        out[method] = round(best * 1e3, 2)
    print(json.dumps({"ms_per_30_s_run": out}))


if __name__ == "__main__":
    main()

"""The profile sections: flops (cost analysis, the jaxpr as written, loop-body fusions) and peak.

``peak`` measures the machine's arithmetic limit (a matmul, compute-bound elementwise kernels,
sin in a loop) and sets the model's flops of ``flops`` against it.
"""

from __future__ import annotations

import bench_harness  # noqa: F401  (first: sets JAX up for timing)
import jax
import jax.numpy as jnp
import numpy as np
from bench_harness import Bench, aot, timeit
from bench_hlo import count_jaxpr, loop_body_stats
from bench_sections import DT, batched_fn, cd_values, surge

from auvjax import dynamics
from auvjax.fields import batch_vehicle
from auvjax.solvers import rk_step


def sec_flops(b: Bench):
    """FLOPs per RK4 step: XLA's cost analysis vs the jaxpr's written ops; loop-body fusions."""
    veh, prof = surge()
    B = 4096
    for dtype in (jnp.float64, jnp.float32):
        dname = jnp.dtype(dtype).name
        v = veh.astype(dtype)
        bveh = batch_vehicle(v, {"drag.cd[0]": jnp.asarray(cd_values(B), dtype)})
        c = dynamics.coefficients(bveh)
        x = jnp.zeros((18, B), dtype) + jnp.asarray(0.01, dtype)
        u = jnp.full((3, B), 6.0, dtype)
        dt = jnp.asarray(DT, dtype)

        def step(c, x, u0, uh, u1, dt):
            return rk_step(lambda y, uu, cc: dynamics.derivative(y, cc, uu), x, dt, u0, uh, u1, c)

        compiled, _, _ = aot(step, c, x, u, u, u, dt)
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        flops = ca.get("flops", float("nan")) / B
        tr = ca.get("transcendentals", float("nan")) / B
        b.add(f"XLA cost analysis, one batched RK4 step, {dname}: flops / variant", flops, "",
              f"transcendentals {tr:.0f}; bytes accessed {ca.get('bytes accessed', 0) / B:.0f}",
              key=f"flops_compiled_{dname}", transcendentals=tr)
        if dtype == jnp.float64:
            jx = jax.make_jaxpr(step)(c, x, u, u, u, dt)
            counts = dict(flops=0, transcendentals=0, other={})
            count_jaxpr(jx.jaxpr, counts)
            b.add("jaxpr as written, one RK4 step: flops / variant", counts["flops"] / B, "",
                  f"transcendentals {counts['transcendentals'] / B:.0f} (elementwise ops, "
                  "comparisons and selects counted as 1)", key="flops_written",
                  transcendentals=counts["transcendentals"] / B)
            b.add("  of which sin/cos (as written)", counts.get("trig", 0) / B, "",
                  key="trig_written")
            b.add("  compiled / written flops", flops / (counts["flops"] / B), "x",
                  "duplication by fusion")
        # The loop body XLA runs: fusions per RK4 step in the batched rollout.
        if f"batch_compiled_{dname}" in b.store:
            Bc, comp2 = b.store[f"batch_compiled_{dname}"]
        else:
            Bc = B
            fn, args = batched_fn(veh, prof, B, 1000, dtype)
            comp2, _, _ = aot(fn, *args)
        stats = loop_body_stats(comp2.as_text())
        if stats:
            b.add(f"batched rollout loop body (one RK4 step), {dname}: fusions", stats["fusions"],
                  "", f"{stats['instructions']} instructions incl. fusion calls; "
                  f"{stats['conditionals']} conditionals (trig materialised)",
                  key=f"loop_fusions_{dname}", **stats)
        ca2 = comp2.cost_analysis()
        ca2 = ca2[0] if isinstance(ca2, list) else ca2
        b.add(f"  cost analysis of a whole batched rollout (B = {Bc}) / B, {dname}",
              ca2.get("flops", float("nan")) / Bc, "",
              "XLA counts a while body once: ~ one step's flops if so")
        if dtype == jnp.float64:
            b.store["hlo_batched_f64"] = comp2.as_text()


_CHAINS, _DEG = 16, 8
ELEM_FLOPS = _CHAINS * (2 * _DEG + 1)  # per element


def elementwise_kernel(x):
    acc = 0.0
    for c in range(_CHAINS):
        y = x * 0.0 + (0.5 + 0.01 * c)
        for i in range(_DEG):
            y = y * x + 1.0 / (i + 2 + c)
        acc = acc + y
    return acc


def sec_peak(b: Bench):
    """The machine's measured peak: a large matmul and compute-bound elementwise kernels."""
    n = b.cfg["peak_n"]
    for dtype in (jnp.float64, jnp.float32):
        dname = jnp.dtype(dtype).name
        a = jnp.asarray(np.random.default_rng(0).normal(size=(n, n)), dtype)
        f = jax.jit(lambda a: a @ a)
        med, _, _ = timeit(lambda: f(a), 5)
        b.add(f"matmul {n}x{n} {dname}", 2 * n**3 / med / 1e9, "GFLOP/s",
              key=f"peak_matmul_{dname}")
        # Elementwise: 16 independent Horner chains of degree 8 per element, summed (one
        # fused kernel; independent chains give the FMA units instruction-level parallelism,
        # one long chain is latency-bound at ~1/3 of this). Cache-resident input.
        x = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, 1 << 18), dtype)
        g = jax.jit(elementwise_kernel)
        med, _, _ = timeit(lambda: g(x), 7)
        gf = ELEM_FLOPS * x.size / med / 1e9
        b.add(f"elementwise kernel (16 Horner chains x deg 8, 2^18) {dname}", gf, "GFLOP/s",
              key=f"peak_elem_{dname}")
        # sin/cos as the model's loop body meets them: (6, 4096) arrays inside a loop.
        xs = jnp.asarray(np.random.default_rng(2).uniform(-1, 1, (6, 4096)), dtype)
        n_it = 200
        loops = {
            "sin": jax.jit(lambda x: jax.lax.fori_loop(0, n_it, lambda i, y: jnp.sin(y) * 0.5
                                                       + 0.1, x)),
            "fma": jax.jit(lambda x: jax.lax.fori_loop(0, n_it, lambda i, y: y * 0.5 + 0.1, x)),
        }
        t_loop = {}
        for name, f in loops.items():
            med, _, _ = timeit(lambda f=f: f(xs), 5)
            t_loop[name] = med / (n_it * xs.size) * 1e9
        t_sin = t_loop["sin"] - t_loop["fma"]
        b.add(f"sin inside a loop, (6, 4096) {dname}", t_sin, "ns/element",
              f"an FMA step of the same loop: {t_loop['fma']:.2f} ns/element",
              key=f"peak_trig_ns_{dname}")
    # The arithmetic limit for this model on one device, from the flops section's counts.
    for dname in ("float64", "float32"):
        fl, pk = b.m.get(f"flops_compiled_{dname}"), b.m.get(f"peak_elem_{dname}")
        fw, t_trig = b.m.get("flops_written"), b.m.get(f"peak_trig_ns_{dname}")
        n_trig = b.m.get("trig_written")
        if fl and pk:
            b.add(f"limit, compiled flops / elementwise peak, {dname}", fl / pk, "ns/variant-step",
                  key=f"limit_compiled_{dname}")
        if fw and pk and n_trig is not None and t_trig is not None:
            b.add(f"limit, written flops / peak + {n_trig:.0f} sin/cos x their cost, {dname}",
                  fw / pk + n_trig * t_trig, "ns/variant-step",
                  f"of which sin/cos {n_trig * t_trig:.0f} ns", key=f"limit_written_{dname}")
        meas = b.m.get(f"batch_ns_4096_{dname}")
        if meas and fl and pk:
            b.add(f"B = 4096 on one device: fraction of the compiled-flops limit, {dname}",
                  (fl / pk) / meas, "", "1.0 = at the limit")
        if meas and n_trig is not None and t_trig is not None:
            b.add(f"  sin/cos share of the measured B = 4096 step, {dname}",
                  n_trig * t_trig / meas, "", "at the in-loop sin cost above")

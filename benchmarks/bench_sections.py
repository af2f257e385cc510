"""The benchmark sections of one device: single, numpy, batch, vmap (and fit, fit_bench.py).

Each section is a function of a :class:`~bench_harness.Bench`; it adds its rows and reads
the measurements of the sections before it (``b.m``) for its ratios. The shared inputs: the
30 s surge of the shipped AUViking, and a batch-last rollout of B variants of it.
"""

from __future__ import annotations

import statistics
import time

import bench_harness  # noqa: F401  (first: sets JAX up for timing)
import jax
import jax.numpy as jnp
import numpy as np
import numpy_model as nm
from bench_harness import Bench, aot, block, timeit

import auvjax
from auvjax.fields import batch_vehicle, set_values
from auvjax.inputs import VoltageProfile
from auvjax.integrate import rollout, simulate
from auvjax.runs import stage_voltages
from auvjax.vehicle_file import load_vehicle

DT = 1e-3
BATCH_K = 100  # batched rows keep every 100th state (0.1 s): a 4096 x 30 s trajectory fits


# --------------------------------------------------------------------------------------------
# Shared inputs


def surge():
    veh = load_vehicle("auviking")
    sc = auvjax.BUILTIN_SCENARIOS["surge"]
    return veh, sc.profile(veh)


def profile_as(prof: VoltageProfile, dtype) -> VoltageProfile:
    return VoltageProfile(jnp.asarray(prof.times, dtype), jnp.asarray(prof.volts, dtype))


def cd_values(B):
    return np.linspace(0.9, 1.25, B)


def batched_fn(veh, prof, B, n_steps, dtype, k=BATCH_K):
    """(fn, args) for a batch-last rollout of B variants (drag.cd[0] varied), state (18, B)."""
    veh = veh.astype(dtype)
    p = profile_as(prof, dtype)
    dt = jnp.asarray(DT, dtype)
    v_full, v_half = stage_voltages(p, dt, n_steps)
    bveh = batch_vehicle(veh, {"drag.cd[0]": jnp.asarray(cd_values(B), dtype)})
    x0 = jnp.zeros((18, B), dtype)

    def fn(bveh, x0, v_full, v_half, dt):
        return rollout(bveh, x0, v_full, v_half, dt, k)

    return fn, (bveh, x0, v_full, v_half, dt)


# --------------------------------------------------------------------------------------------
# Sections


def sec_single(b: Bench):
    """One 30 s surge at dt 1 ms, full trajectory: compile and run, float32 and float64."""
    veh64, prof = surge()
    D = b.cfg["duration"]
    n = round(D / DT)
    block(jnp.ones(3) + 1)  # backend up before anything is timed
    for name, dtype in (("float32", jnp.float32), ("float64", jnp.float64)):
        veh = veh64.astype(dtype)
        t0 = time.perf_counter()
        traj = simulate(veh, prof, D, DT)
        block(traj.x)
        first = time.perf_counter() - t0
        med, mn, _ = timeit(lambda veh=veh: simulate(veh, prof, D, DT).x, b.cfg["reps"], warmup=1)
        b.add(f"simulate {D:g} s, dt 1 ms, {name}: run", med, "s",
              f"min {mn:.4f} s; {med / n * 1e6:.2f} us/step", key=f"single_run_{name}")
        b.add(f"simulate {name}: compile (first call - warm call)", first - med, "s",
              key=f"single_compile_{name}")
        b.store[f"traj_{name}"] = np.asarray(traj.x, dtype=np.float64)
        if b.mode == "quick":
            continue
        # The split of that compile: trace + lower vs XLA, on cleared caches.
        jax.clear_caches()
        from auvjax.integrate import _simulate_jit
        from auvjax.runs import host_stage_voltages

        x0 = jnp.zeros(18, dtype)
        v_full, v_half = host_stage_voltages(prof, DT, n, dtype)
        t1 = time.perf_counter()
        lowered = _simulate_jit.lower(veh, x0, v_full, v_half, jnp.asarray(DT, dtype), 1, 89.0)
        t2 = time.perf_counter()
        lowered.compile()
        t3 = time.perf_counter()
        b.add(f"simulate {name}: AOT trace+lower / XLA compile", f"{t2 - t1:.2f} / {t3 - t2:.2f} s",
              note="jax.jit(...).lower(); .compile()", lower_s=t2 - t1, xla_s=t3 - t2)


def sec_numpy(b: Bench):
    """The numpy model by solve_ivp RK45 and by an RK4 loop at 1 ms; agreement and ratios."""
    veh, prof = surge()
    D = b.cfg["duration"]
    q = nm.prepare(nm.params_from_vehicle(veh))
    times, volts = np.asarray(prof.times), np.asarray(prof.volts)
    t_eval = np.arange(round(D / DT) + 1) * DT
    res = {}

    def ivp():
        res["r"] = nm.solve_ivp_run(q, times, volts, D, t_eval=t_eval)

    ts = []
    for _ in range(b.cfg["ivp_reps"]):
        t0 = time.perf_counter()
        ivp()
        ts.append(time.perf_counter() - t0)
    med = statistics.median(ts)
    r = res["r"]
    b.add(f"solve_ivp RK45 rtol 1e-6 atol 1e-9, {D:g} s (t_eval 1 ms)", med, "s",
          f"{r.nfev} RHS evaluations, {med / r.nfev * 1e6:.0f} us each; {r.message}",
          key="ivp_run", nfev=r.nfev)
    for name in ("float64", "float32"):
        traj = b.store.get(f"traj_{name}")
        if traj is None:
            continue
        diff = np.abs(r.y.T[:, 6:9] - traj[:, 6:9]).max()
        b.add(f"max |position| difference, solve_ivp vs auvjax {name}", diff, "m",
              "target <= 1e-4 m", key=f"ivp_diff_{name}")
        ours = b.m.get(f"single_run_{name}")
        if ours:
            b.add(f"speed-up over solve_ivp, auvjax {name}", med / ours, "x", "target >= 15x",
                  key=f"ivp_ratio_{name}")
            comp = b.m.get(f"single_compile_{name}", 0.0)
            b.add("  same, counting auvjax's compile (one-off run)", med / (ours + comp), "x")
    # RK4 in numpy, 1 ms.
    S = b.cfg["rk4_seconds"]
    ns = round(S / DT)
    t0 = time.perf_counter()
    xs = nm.rk4_run(q, times, volts, DT, ns)
    t_rk4 = time.perf_counter() - t0
    per_step = t_rk4 / ns
    est = per_step * round(D / DT)
    note = f"{per_step * 1e6:.0f} us/step" + (f", measured over {S:g} s" if S < D else "")
    b.add(f"numpy RK4 loop, dt 1 ms, {D:g} s", est, "s", note, key="np_rk4_run",
          extrapolated=S < D)
    traj = b.store.get("traj_float64")
    if traj is not None:
        diff = np.abs(xs - traj[: ns + 1]).max()
        b.add(f"max |state| difference, numpy RK4 vs auvjax float64 ({S:g} s)", diff, "",
              "same method, same step: rounding only")
    for name in ("float64", "float32"):
        ours = b.m.get(f"single_run_{name}")
        if ours:
            b.add(f"speed-up over numpy RK4, auvjax {name}", est / ours, "x",
                  key=f"rk4_ratio_{name}")


def sec_batch(b: Bench):
    """Batch-last throughput for B variants (drag.cd[0] varied), one device."""
    veh, prof = surge()
    S = b.cfg["batch_seconds"]
    n = round(S / DT)
    sizes = list(b.cfg["batch_sizes"])
    runs = [(B, jnp.float64) for B in sizes] + [(sizes[-1], jnp.float32)]
    for B, dtype in runs:
        fn, args = batched_fn(veh, prof, B, n, dtype)
        compiled, tl, tc = aot(fn, *args)
        reps = b.cfg["big_reps"] if B >= 4096 else b.cfg["batch_reps"]
        med, mn, _ = timeit(lambda: compiled(*args)[0], reps)
        ns = med / (B * n) * 1e9
        dname = jnp.dtype(dtype).name
        b.add(f"B = {B:5d} x {S:g} s, {dname}: ns per variant-step", ns, "ns",
              f"{B * n / med:.3g} variant-steps/s; run {med:.3g} s; compile {tl + tc:.1f} s; "
              f"{timeit.cores:.2f} cores busy", key=f"batch_ns_{B}_{dname}", run_s=med,
              compile_s=tl + tc, cores=timeit.cores)
        if B == sizes[-1]:
            b.store[f"batch_compiled_{dname}"] = (B, compiled)
    one, single = b.m.get("batch_ns_1_float64"), b.m.get("single_run_float64")
    if one and single:
        per_step = single / round(b.cfg["duration"] / DT) * 1e9
        b.add("  B = 1 batch-last / the single-run path (simulate), float64", one / per_step, "x",
              f"simulate: {per_step:.0f} ns/step (every state saved)")
    # The numpy RK4 loop vectorised over the same batch (leading axis), a few steps.
    B = sizes[-1]
    q = nm.prepare({**nm.params_from_vehicle(veh),
                    "cd": np.stack([cd_values(B), np.full(B, 1.07), np.full(B, 1.07)], -1)})
    steps = b.cfg["np_batch_steps"]
    times, volts = np.asarray(prof.times), np.asarray(prof.volts)
    nm.rk4_run(q, times, volts, DT, 2, batch=B)  # warm-up
    t0 = time.perf_counter()
    nm.rk4_run(q, times, volts, DT, steps, steps_per_output=steps, batch=B)
    t = time.perf_counter() - t0
    b.add(f"numpy RK4 vectorised over B = {B}: ns per variant-step", t / (B * steps) * 1e9, "ns",
          f"{steps} steps", key="np_batch_ns")
    ivp = b.m.get("ivp_run")
    if ivp:
        b.add("sequential solve_ivp: ns per variant-step (per 1 ms step)",
              ivp / round(b.cfg["duration"] / DT) * 1e9, "ns", "one solve_ivp run per variant",
              key="ivp_seq_ns")


def sec_vmap(b: Bench):
    """Plain jax.vmap of the single-run path (unbatched vehicle, set_values inside)."""
    veh, prof = surge()
    B = b.cfg["vmap_batch"]
    S = b.cfg["vmap_seconds"]
    n = round(S / DT)
    p = profile_as(prof, jnp.float64)
    dt = jnp.asarray(DT)
    v_full, v_half = stage_voltages(p, dt, n)

    def one(cd0, x0, v_full, v_half, dt):
        return rollout(set_values(veh, {"drag.cd[0]": cd0}), x0, v_full, v_half, dt, BATCH_K)[0]

    def fn(cds, x0s, v_full, v_half, dt):
        return jax.vmap(one, in_axes=(0, 0, None, None, None))(cds, x0s, v_full, v_half, dt)

    args = (jnp.asarray(cd_values(B)), jnp.zeros((B, 18)), v_full, v_half, dt)
    compiled, tl, tc = aot(fn, *args)
    med, _, _ = timeit(lambda: compiled(*args), min(2, b.cfg["batch_reps"]))
    ns = med / (B * n) * 1e9
    b.add(f"plain jax.vmap of the single-run path, B = {B}: ns per variant-step", ns, "ns",
          f"compile {tl + tc:.1f} s", key="vmap_ns")
    ns2 = b.m.get(f"batch_ns_{B}_float64")  # measured in the batch section, same B
    note = "from the batch section"
    if ns2 is None:
        fn2, args2 = batched_fn(veh, prof, B, n, jnp.float64)
        compiled2, _, _ = aot(fn2, *args2)
        med2, _, _ = timeit(lambda: compiled2(*args2)[0], b.cfg["batch_reps"])
        ns2, note = med2 / (B * n) * 1e9, ""
    b.add("batch-last rollout, same B: ns per variant-step", ns2, "ns", note,
          key="vmap_batchlast_ns")
    b.add("vmap / batch-last", ns / ns2, "x", "performance.md: ~10x")


def sec_fit(b: Bench):
    """Identification end-to-end (issue 4), and least_squares + finite differences over numpy."""
    try:
        import identification.fit  # noqa: F401
        from identification import synthetic  # noqa: F401
    except ImportError as exc:
        b.add("identification end-to-end", "not available",
              note=f"identification.fit not importable ({exc}); issue 4 is in progress")
        return
    from fit_bench import run_fit_rows  # benchmarks/fit_bench.py

    run_fit_rows(b)

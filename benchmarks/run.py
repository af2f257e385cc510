"""auvjax benchmarks: speed, scaling and gradient cost, against what users would otherwise run.

    python benchmarks/run.py [--quick] [--json out.json] [--only SECTION,...]

Prints one row per measurement as it is made, then the targets of issue 6 (met / missed), and
writes everything (rows, machine, settings) as JSON. Every time is a median of repeated runs
after a warm-up (compile times excepted); every ratio is between numbers of the same run.
A row that fails prints its error and the rest go on.

Sections (``--only``): single, numpy, batch, vmap, flops, peak, sharded (a subprocess with two
CPU devices; holds the sweep row too), grad, fit. ``--quick`` runs every row at smaller sizes
(shorter runs, fewer batch sizes, fewer repeats) in a few minutes; numbers from it are
extrapolated per step and marked so.

The common alternative is the plain-numpy model beside this file (``numpy_model.py``, written
from model.md alone): ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9, what the seed
did with ode45) and a fixed-step RK4 loop at 1 ms, sequentially or vectorised over a batch.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

os.environ["AUVJAX_CACHE_DIR"] = ""  # no persistent XLA cache: compile times are real
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import numpy_model as nm  # noqa: E402

import auvjax  # noqa: E402

auvjax.configure_xla()  # before any JAX work (import auvjax changes nothing)
from auvjax import dynamics  # noqa: E402
from auvjax.inputs import VoltageProfile  # noqa: E402
from auvjax.integrate import rk4_step, rollout, simulate, stage_voltages  # noqa: E402
from auvjax.vehicle import batch_vehicle, load_vehicle, set_values  # noqa: E402

SECTIONS = ("single", "numpy", "batch", "vmap", "flops", "peak", "sharded", "grad", "fit")

# Sizes: (full, quick).
CONFIG = {
    "full": dict(
        duration=30.0, reps=5, ivp_reps=3, rk4_seconds=30.0,
        batch_sizes=(1, 8, 64, 512, 4096), batch_seconds=30.0, batch_reps=3, big_reps=2,
        vmap_batch=512, vmap_seconds=10.0, np_batch_steps=200,
        sharded_batches=(512, 4096), sweep_variants=1024,
        grad_seconds=30.0, grad_mem_seconds=(10.0, 30.0), grad_reps=3, grad_plain_reverse=True,
        grad_output_unrolled=True,
        peak_n=2048, fit_log_seconds=None, fit_max_iterations=50, fit_ls_budget_s=1800.0,
        fit_free_initial="body", fit_dt=0.005,
    ),
    "quick": dict(
        duration=30.0, reps=3, ivp_reps=1, rk4_seconds=2.0,
        batch_sizes=(1, 64, 4096), batch_seconds=1.0, batch_reps=1, big_reps=1,
        vmap_batch=64, vmap_seconds=1.0, np_batch_steps=20,
        sharded_batches=(4096,), sweep_variants=256,
        grad_seconds=2.0, grad_mem_seconds=(1.0, 2.0), grad_reps=1, grad_plain_reverse=False,
        grad_output_unrolled=False,
        peak_n=1024, fit_log_seconds=3.0, fit_max_iterations=3, fit_ls_budget_s=15.0,
        fit_free_initial="body", fit_dt=0.005,
    ),
}
DT = 1e-3
BATCH_K = 100  # batched rows keep every 100th state (0.1 s): a 4096 x 30 s trajectory fits
GRAD_PATHS = (
    "drag.cd[0]", "drag.cd[1]", "drag.cd[2]",
    "drag.rotational[0]", "drag.rotational[1]", "drag.rotational[2]",
    "thrusters.port.gamma", "thrusters.starboard.gamma",
    "thrusters.port.dbeta", "thrusters.starboard.dbeta",
)


# --------------------------------------------------------------------------------------------
# Rows and timing


class Bench:
    """Collects rows, prints them as they come, keeps named measurements for the ratios."""

    def __init__(self, mode: str, stream=sys.stdout):
        self.mode = mode
        self.cfg = CONFIG[mode]
        self.rows: list[dict] = []
        self.m: dict[str, float] = {}
        self.store: dict = {}  # arrays shared between sections
        self.stream = stream
        self.section = ""
        self.t_start = time.perf_counter()

    def add(self, name, value, unit="", note="", key=None, **extra):
        row = dict(section=self.section, name=name, value=value, unit=unit, note=note, **extra)
        if key is not None:
            row["key"] = key
            if isinstance(value, int | float) and value is not None:
                self.m[key] = float(value)
        self.rows.append(row)
        self.stream.write(format_row(row) + "\n")
        self.stream.flush()
        return value

    def run_section(self, name, fn):
        self.section = name
        t0 = time.perf_counter()
        self.stream.write(f"\n== {name} ==\n")
        try:
            fn(self)
        except Exception as exc:  # a failed row is reported, the rest go on
            tb = traceback.format_exc(limit=4)
            self.add("ERROR", None, note=f"{type(exc).__name__}: {exc}", traceback=tb)
            self.stream.write(tb)
        self.add("section wall time", time.perf_counter() - t0, "s")


def format_value(v, unit):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return str(v)
    a = abs(v)
    if a != 0 and (a >= 1e6 or a < 1e-3):
        s = f"{v:.3g}"
    elif a >= 100:
        s = f"{v:,.0f}"
    elif a >= 10:
        s = f"{v:.1f}"
    else:
        s = f"{v:.3g}"
    return f"{s} {unit}".strip()


def format_row(row):
    return f"  {row['name']:<58} {format_value(row['value'], row['unit']):>16}  {row['note']}"


def block(x):
    return jax.block_until_ready(x)


def timeit(fn, reps, warmup=1):
    """Median, min and all of ``reps`` timed calls after ``warmup`` untimed ones [s].

    ``timeit.cores`` is left at the process's CPU time / wall time over the timed calls (how
    many cores the work kept busy; below 1 on a loaded machine).
    """
    for _ in range(warmup):
        block(fn())
    ts = []
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    for _ in range(reps):
        t0 = time.perf_counter()
        block(fn())
        ts.append(time.perf_counter() - t0)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    timeit.cores = cpu / sum(ts) if sum(ts) > 0 else float("nan")
    return statistics.median(ts), min(ts), ts


def aot(fn, *args, **kwargs):
    """(compiled, lower seconds, compile seconds) of jax.jit(fn) at these arguments."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn, **kwargs).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    return compiled, t1 - t0, time.perf_counter() - t1


def load_avg():
    try:
        return os.getloadavg()
    except OSError:
        return None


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
        from auvjax.integrate import _host_stage_voltages, _simulate_jit

        x0 = jnp.zeros(18, dtype)
        v_full, v_half = _host_stage_voltages(prof, DT, n, dtype)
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


def _count_jaxpr(jaxpr, counts, mult=1):
    """Elementwise arithmetic and transcendental ops of a jaxpr, by output elements."""
    arith = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "square",
             "integer_pow", "pow", "rem", "add_any", "select_n", "gt", "lt", "ge", "le", "eq",
             "ne", "and", "or", "not"}
    transc = {"sin", "cos", "tan", "atan2", "sqrt", "rsqrt", "exp", "log", "tanh", "logistic",
              "log1p", "expm1", "asin", "acos", "atan", "cbrt"}
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        sub = []
        for key in ("jaxpr", "call_jaxpr", "fun_jaxpr"):
            if key in eqn.params:
                sub.append(eqn.params[key])
        if "branches" in eqn.params:
            sub.append(eqn.params["branches"][0])
        if sub:
            for s in sub:
                _count_jaxpr(getattr(s, "jaxpr", s), counts, mult)
            continue
        size = max((math.prod(v.aval.shape) for v in eqn.outvars if hasattr(v.aval, "shape")),
                   default=1)
        if name in transc:
            counts["transcendentals"] += size * mult
            if name in ("sin", "cos"):
                counts["trig"] = counts.get("trig", 0) + size * mult
        elif name in arith:
            w = 1 if name not in ("integer_pow",) else max(1, abs(eqn.params.get("y", 2)) - 1)
            counts["flops"] += size * w * mult
        else:
            counts["other"][name] = counts["other"].get(name, 0) + 1


def _hlo_loop_body_stats(text: str):
    """Fusion and instruction counts of the innermost while body of an optimised HLO module."""
    comps, cur, lines = {}, None, []
    for line in text.splitlines():
        s = line.strip()
        if (s.endswith("{") and ("(" in s) and not s.startswith("ROOT")
                and "=" not in s.split("(")[0]):
            cur = s.split()[0].lstrip("%")
            if cur == "ENTRY":
                cur = s.split()[1].lstrip("%")
            lines = []
            comps[cur] = lines
        elif s == "}":
            cur = None
        elif cur is not None:
            lines.append(s)
    bodies = []
    for _name, ls in comps.items():
        for s in ls:
            if " while(" in s and "body=" in s:
                bodies.append(s.split("body=")[1].split(",")[0].split()[0].lstrip("%"))
    inner = [bd for bd in bodies if bd in comps and not any(" while(" in s for s in comps[bd])]
    if not inner:
        return None
    body = comps[inner[0]]

    def called(ls, seen):
        out = list(ls)
        for s in ls:
            for key in ("branch_computations={", "true_computation=", "false_computation="):
                if key in s:
                    part = s.split(key)[1].split("}")[0]
                    for c in part.replace("%", "").split(","):
                        c = c.strip().split()[0] if c.strip() else ""
                        if c in comps and c not in seen:
                            seen.add(c)
                            out += called(comps[c], seen)
        return out

    allb = called(body, set())
    fusions = sum(1 for s in allb if " fusion(" in s)
    conds = sum(1 for s in body if " conditional(" in s)
    instr = sum(1 for s in allb if "=" in s and not s.startswith("ROOT tuple"))
    return dict(fusions=fusions, conditionals=conds, instructions=instr, n_bodies=len(bodies))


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
            return rk4_step(lambda y, uu, cc: dynamics.derivative(y, cc, uu), x, dt, u0, uh, u1, c)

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
            _count_jaxpr(jx.jaxpr, counts)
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
        stats = _hlo_loop_body_stats(comp2.as_text())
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


def _tape_bytes(f, *args):
    """Bytes of the residuals JAX saves for reverse mode (its AD tape), without compiling."""
    from jax._src.ad_checkpoint import saved_residuals

    return sum(math.prod(a.shape) * a.dtype.itemsize for a, _ in saved_residuals(f, *args))


def sec_grad(b: Bench):
    """Reverse-mode and jacfwd cost of a 10-parameter log loss; memory with/without checkpoint."""
    veh, _ = surge()
    prof = VoltageProfile.piecewise_linear(
        {0: [(0, 0), (5, 12)], 1: [(0, 0), (5, 8), (15, 8), (20, 12)],
         2: [(0, 0), (10, 0), (12, 6)]}, 3)
    base = jnp.asarray([float(auvjax.get_value(veh, p)) for p in GRAD_PATHS])
    k = 10  # log samples every 10 ms
    cols = jnp.asarray([6, 7, 8, 9, 10, 11, 13, 15, 17])  # pose and the three Omegas
    scale = jnp.asarray([1, 1, 1, 0.1, 0.1, 0.1, 100, 100, 100.0])

    def setup(S):
        n = round(S / DT)
        v_full, v_half = stage_voltages(prof, jnp.asarray(DT), n)
        x0 = jnp.zeros(18)

        def outputs(theta, ckpt=False, stage_loop=None):
            vals = {p: base[i] * theta[i] for i, p in enumerate(GRAD_PATHS)}
            xs, _ = rollout(set_values(veh, vals), x0, v_full, v_half, DT, k, checkpoint=ckpt,
                            stage_loop=stage_loop)
            return xs[:, cols]

        ref = jax.jit(outputs)(jnp.full(10, 1.1))

        def residual(theta, ckpt=False, stage_loop=None):
            return ((outputs(theta, ckpt, stage_loop) - ref) / scale).ravel()

        def loss(theta, ckpt=False, stage_loop=None):
            r = residual(theta, ckpt, stage_loop)
            return r @ r

        return loss, residual

    S = b.cfg["grad_seconds"]
    loss, residual = setup(S)
    theta = jnp.ones(10)
    fns = {
        "forward loss": (lambda t: loss(t), "grad_fwd"),
        "reverse-mode gradient (jax.grad)": (jax.grad(lambda t: loss(t)), "grad_rev"),
        "reverse-mode gradient, checkpoint=True": (jax.grad(lambda t: loss(t, True)),
                                                   "grad_rev_ckpt"),
        "reverse-mode gradient, checkpoint='output'": (jax.grad(lambda t: loss(t, "output")),
                                                       "grad_rev_ckpt_out"),
        # The single-run default loops over RK4's four stages (one copy of the model to
        # compile); in reverse mode the unrolled stages run twice as fast.
        "reverse-mode gradient, checkpoint=True, stage_loop=False": (
            jax.grad(lambda t: loss(t, True, False)), "grad_rev_ckpt_unrolled"),
        "reverse-mode gradient, checkpoint='output', stage_loop=False": (
            jax.grad(lambda t: loss(t, "output", False)), "grad_rev_ckpt_out_unrolled"),
        "jax.jacfwd of the residuals (full sensitivity)": (jax.jacfwd(lambda t: residual(t)),
                                                           "grad_jacfwd"),
    }
    times, temps = {}, {}
    for name, (f, key) in fns.items():
        if key == "grad_rev" and not b.cfg["grad_plain_reverse"]:
            b.add(f"{name}, 10 parameters, {S:g} s log", None, "s",
                  "skipped at --quick sizes: its XLA compile alone took 40-340 s on the loaded "
                  "2-core machine (optimised HLO ~148k lines); --set grad_plain_reverse=true",
                  key=key)
            continue
        if key == "grad_rev_ckpt_out_unrolled" and not b.cfg["grad_output_unrolled"]:
            b.add(f"{name}, 10 parameters, {S:g} s log", None, "s",
                  "skipped at --quick sizes (about 30 s of compile); "
                  "--set grad_output_unrolled=true", key=key)
            continue
        compiled, tl, tc = aot(f, theta)
        med, _, _ = timeit(lambda compiled=compiled: compiled(theta), b.cfg["grad_reps"])
        mem = compiled.memory_analysis()
        temp = getattr(mem, "temp_size_in_bytes", None) if mem is not None else None
        times[key], temps[key] = med, temp
        hlo_lines = compiled.as_text().count("\n")
        b.add(f"{name}, 10 parameters, {S:g} s log", med, "s",
              f"{med / round(S / DT) * 1e6:.1f} us/step; compile {tl + tc:.1f} s "
              f"(trace+lower {tl:.1f}); temp {temp / 1e6 if temp else float('nan'):.1f} MB; "
              f"optimised HLO {hlo_lines} lines",
              key=key, compile_s=tl + tc, lower_s=tl, temp_bytes=temp, hlo_lines=hlo_lines)
    for key, label in (("grad_rev", "reverse / forward"),
                       ("grad_rev_ckpt", "reverse (checkpoint) / forward"),
                       ("grad_rev_ckpt_out", "reverse (checkpoint='output') / forward"),
                       ("grad_rev_ckpt_unrolled",
                        "reverse (checkpoint, stage_loop=False) / forward"),
                       ("grad_rev_ckpt_out_unrolled",
                        "reverse (checkpoint='output', stage_loop=False) / forward"),
                       ("grad_jacfwd", "jacfwd (10 tangents) / forward")):
        if key not in times:
            b.add(f"  {label}", None, "x", "not measured")
            continue
        b.add(f"  {label}", times[key] / times["grad_fwd"], "x",
              "target <= 5x" if key.startswith("grad_rev") else "", key=f"{key}_ratio")
    # Memory against log length: JAX's saved residuals (the AD tape) and, in the full run,
    # XLA's temp buffers of the compiled gradient.
    lengths = b.cfg["grad_mem_seconds"]
    tape = {}
    for S2 in lengths:
        loss2, _ = setup(S2)
        for ck in (False, True, "output"):
            tape[(S2, ck)] = _tape_bytes(lambda t, ck=ck: loss2(t, ck), theta)
            note = f"saved outputs {(round(S2 / DT) // k + 1) * len(cols) * 8 / 1e6:.2f} MB"
            temp = None
            if S2 == S:
                temp = temps.get({True: "grad_rev_ckpt", "output": "grad_rev_ckpt_out"}
                                 .get(ck, "grad_rev"))
            elif b.mode == "full" and (ck or b.cfg["grad_plain_reverse"]):
                temp = (jax.jit(jax.grad(lambda t, ck=ck: loss2(t, ck))).lower(theta).compile()
                        .memory_analysis().temp_size_in_bytes)
            if temp is not None:
                note += f"; XLA temp {temp / 1e6:.1f} MB"
            b.add(f"reverse-mode tape (saved residuals), {S2:g} s log, checkpoint={ck}",
                  tape[(S2, ck)] / 1e6, "MB", note, key=f"grad_tape_{S2:g}_{ck}")
    s1, s2 = lengths[0], lengths[-1]
    for ck in (False, True, "output"):
        grow = (tape[(s2, ck)] - tape[(s1, ck)]) / round((s2 - s1) / DT)
        b.add(f"  tape growth per RK4 step of log, checkpoint={ck}", grow, "B/step",
              f"one saved 18-state is 144 B/step; the saved outputs {len(cols) * 8 / k:.1f} B/step",
              key=f"grad_mem_growth_{ck}")


def sec_sharded(b: Bench):
    """Run the 2-device rows in a subprocess (XLA_FLAGS must be set before jax starts)."""
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = (flags + " --xla_force_host_platform_device_count=2").strip()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sharded.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(out)]
        if b.mode == "quick":
            cmd.append("--quick")
        for key, value in b.cfg.items():  # the parent's settings, --set included
            cmd += ["--set", f"{key}={json.dumps(value)}"]
        proc = subprocess.run(cmd, env=env, timeout=3600)
        if not out.exists():
            raise RuntimeError(f"sharded worker exited with {proc.returncode} and no result")
        data = json.loads(out.read_text())
    for row in data["rows"]:
        b.rows.append(row)
        if "key" in row and isinstance(row["value"], int | float):
            b.m[row["key"]] = float(row["value"])
    # Ratios against the single-device and numpy rows of this run.
    ours = b.m.get("sharded_ns_4096")
    if ours:
        for key, label, target in (
            ("batch_ns_4096_float64", "speed-up of 2 devices over 1 (B = 4096)", ""),
            ("np_batch_ns", "speed-up over numpy RK4 vectorised over the batch", ">= 40x"),
            ("ivp_seq_ns", "speed-up over sequential solve_ivp", ">= 500x"),
        ):
            other = b.m.get(key)
            if other:
                b.add(label, other / ours, "x", f"target {target}" if target else "",
                      key=f"sharded_ratio_{key}")
        pk = b.m.get("sharded_peak_elem_float64")
        fl = b.m.get("flops_compiled_float64")
        if pk and fl:
            b.add("fraction of the 2-device compiled-flops limit (float64)", (fl / pk) / ours, "",
                  f"limit {fl / pk:.1f} ns/variant-step")


def worker(path: str, mode: str):
    """The 2-device rows: sharded batch throughput, sharded elementwise peak, the sweep."""
    b = Bench(mode)
    devs = jax.devices()
    b.section = "sharded"
    b.add("devices", f"{len(devs)} x {devs[0].platform}", note=str(devs[0].device_kind))

    def rows(b):
        from jax.sharding import PartitionSpec as P

        veh, prof = surge()
        nd = len(devs)
        mesh = jax.make_mesh((nd,), ("b",), axis_types=(jax.sharding.AxisType.Auto,))
        S = b.cfg["batch_seconds"]
        n = round(S / DT)
        dtypes = (jnp.float64,) if b.mode == "quick" else (jnp.float64, jnp.float32)
        for B in b.cfg["sharded_batches"]:
            for dtype in dtypes:
                dname = jnp.dtype(dtype).name
                v = veh.astype(dtype)
                p = profile_as(prof, dtype)
                dt = jnp.asarray(DT, dtype)
                v_full, v_half = stage_voltages(p, dt, n)

                def local(cds, x0, v_full, v_half, dt, v=v):
                    bveh = batch_vehicle(v, {"drag.cd[0]": cds})
                    return rollout(bveh, x0, v_full, v_half, dt, BATCH_K)[0]

                fn = jax.shard_map(local, mesh=mesh,
                                   in_specs=(P("b"), P(None, "b"), P(), P(), P()),
                                   out_specs=P(None, None, "b"), check_vma=False)
                split = jax.sharding.NamedSharding(mesh, P("b"))
                split2 = jax.sharding.NamedSharding(mesh, P(None, "b"))
                args = (jax.device_put(jnp.asarray(cd_values(B), dtype), split),
                        jax.device_put(jnp.zeros((18, B), dtype), split2), v_full, v_half, dt)
                compiled, tl, tc = aot(fn, *args)
                reps = b.cfg["big_reps"] if B >= 4096 else b.cfg["batch_reps"]
                med, _, _ = timeit(lambda compiled=compiled, args=args: compiled(*args), reps)
                ns = med / (B * n) * 1e9
                key = f"sharded_ns_{B}" + ("" if dtype == jnp.float64 else "_float32")
                b.add(f"B = {B} x {S:g} s on {nd} devices (shard_map), {dname}", ns,
                      "ns/variant-step",
                      f"{B * n / med:.3g} variant-steps/s; run {med:.3g} s; compile "
                      f"{tl + tc:.1f} s; {timeit.cores:.2f} cores busy", key=key, run_s=med,
                      cores=timeit.cores)
        # Elementwise peak over both devices.
        for dtype in (jnp.float64, jnp.float32):
            dname = jnp.dtype(dtype).name
            x = jax.device_put(jnp.asarray(np.random.default_rng(1).uniform(-1, 1, 1 << 19), dtype),
                               jax.sharding.NamedSharding(mesh, P("b")))
            g = jax.jit(jax.shard_map(elementwise_kernel, mesh=mesh, in_specs=P("b"),
                                      out_specs=P("b")))
            med, _, _ = timeit(lambda g=g, x=x: g(x), 7)
            b.add(f"elementwise kernel on {nd} devices, {dname}", ELEM_FLOPS * x.size / med / 1e9,
                  "GFLOP/s", key=f"sharded_peak_elem_{dname}")

    b.run_section("sharded (worker)", rows)

    def sweep_row(b):
        from auvjax.design import sweep as sw

        veh = load_vehicle("auviking")
        sc = auvjax.BUILTIN_SCENARIOS["surge"]
        V = b.cfg["sweep_variants"]
        variants = sw.grid(veh, {"drag.cd[0]": (0.8, 1.3, V)})
        res = sw.sweep(veh, sc, variants)
        steps = res.steps
        comp = res.wall_s - res.compile_s
        b.add(f"auvjax.design.sweep: {V} variants of the 30 s surge, wall incl. compile", res.wall_s,
              "s", f"compile {res.compile_s:.1f} s; {len(jax.devices())} devices",
              key="sweep_wall")
        b.add("  sweep variant-steps per second (excluding compile)", V * steps / comp, "/s",
              f"{comp / (V * steps) * 1e9:.0f} ns per variant-step", key="sweep_vsps",
              ns_per_variant_step=comp / (V * steps) * 1e9)

    b.run_section("sweep", sweep_row)
    Path(path).write_text(json.dumps(dict(rows=b.rows), default=str))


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


SECTION_FNS = dict(single=sec_single, numpy=sec_numpy, batch=sec_batch, vmap=sec_vmap,
                   flops=sec_flops, peak=sec_peak, sharded=sec_sharded, grad=sec_grad,
                   fit=sec_fit)


# --------------------------------------------------------------------------------------------
# Targets


def targets(b: Bench) -> list[dict]:
    m = b.m
    out = []

    def t(name, value, ok, target, note=""):
        out.append(dict(target=name, value=value, target_value=target,
                        met=None if value is None else bool(ok), note=note))

    v = m.get("ivp_ratio_float64")
    t("one 30 s run vs solve_ivp RK45 (float64)", v, v is not None and v >= 15, ">= 15x")
    v = m.get("ivp_diff_float64")
    t("trajectories agree (max position difference)", v, v is not None and v <= 1e-4,
      "<= 1e-4 m")
    v = m.get("single_compile_float64")
    t("compile of one run (float64)", v, v is not None and v < 2.0, "< 2 s")
    v = m.get("sharded_ns_4096")
    t("4096 variants x 30 s, 2 devices: ns per variant-step", v, v is not None and v <= 100,
      "<= 100 ns (moonshot 60)")
    v = m.get("sharded_ns_4096_float32")
    t("  the same in float32", v, v is not None and v <= 100, "<= 100 ns (moonshot 60)",
      "the model in float32: drifts 2 mm from float64 over a 30 s surge (numpy section)")
    v = m.get("sharded_ratio_np_batch_ns")
    t("  vs numpy RK4 vectorised over the batch", v, v is not None and v >= 40, ">= 40x")
    v = m.get("sharded_ratio_ivp_seq_ns")
    t("  vs sequential solve_ivp", v, v is not None and v >= 500, ">= 500x")
    keys = ("grad_rev_ratio", "grad_rev_ckpt_ratio", "grad_rev_ckpt_out_ratio",
            "grad_rev_ckpt_unrolled_ratio", "grad_rev_ckpt_out_unrolled_ratio")
    v = min((m[k] for k in keys if k in m), default=None)
    t("reverse-mode gradient / forward (best of the variants)", v,
      v is not None and v <= 5, "<= 5x")
    # checkpoint='output' keeps, per RK4 step of log: the three per-step views of the input
    # voltages the reverse pass replays (3 x 3 thrusters x 8 B), the state at each output
    # (18 x 8 B / 10 steps) and the outputs themselves (9 channels x 8 B / 10 steps).
    g = m.get("grad_mem_growth_output")
    floor = 3 * 3 * 8 + 18 * 8 / 10 + 9 * 8 / 10
    t("gradient memory growth with log length (checkpoint='output')", g,
      g is not None and g <= 1.05 * floor, f"{floor:.1f} B/step (+5%)",
      "tape bytes per RK4 step of log: the replayed input voltages (72 B/step), the state "
      "at each output (14.4) and the outputs (7.2); nothing per step of the integration")
    v = m.get("fit_wall")
    row = next((r for r in b.rows if r.get("key") == "fit_wall"), {})
    conv = bool(row.get("converged"))
    t("standard fit converged, wall incl. compile", v, v is not None and conv and v < 30,
      "< 30 s", "" if conv else "the fit did not report convergence")
    v = m.get("fit_ratio")
    row = next((r for r in b.rows if r.get("key") == "fit_ratio"), {})
    lower = bool(row.get("lower_bound"))
    ok = v is not None and v >= 30
    t("  vs least_squares + finite differences over numpy", v, ok, ">= 30x",
      "lower bound: least_squares stopped before reaching the cost" if lower else "")
    if lower and not ok:
        out[-1]["met"] = None
    return out


def machine_info():
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import scipy

    devs = jax.devices()
    return dict(
        cpu=cpu, cores=os.cpu_count(),
        auvjax_fold_loops=os.environ.get("AUVJAX_FOLD_LOOPS", "1"), platform=platform.platform(),
        python=platform.python_version(), jax=jax.__version__, numpy=np.__version__,
        scipy=scipy.__version__, devices=f"{len(devs)} x {devs[0].platform} "
        f"({devs[0].device_kind})", load_avg_start=load_avg(),
        compilation_cache_dir=jax.config.jax_compilation_cache_dir,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
    )


def _bench_of(mode: str, rows: list[dict]) -> Bench:
    """A Bench holding ``rows`` and their named measurements (for the targets)."""
    b = Bench(mode, stream=open(os.devnull, "w"))
    b.rows = rows
    b.m = {r["key"]: float(r["value"]) for r in rows
           if "key" in r and isinstance(r["value"], int | float)
           and not isinstance(r["value"], bool)}
    return b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke test)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--only", help=f"comma list of sections ({', '.join(SECTIONS)})")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a size setting (see CONFIG), e.g. fit_ls_budget_s=600")
    ap.add_argument("--markdown", help="write the results as a markdown table here")
    ap.add_argument("--from-json", help="only format an earlier --json file (with --markdown)")
    ap.add_argument("--merge", metavar="JSON",
                    help="start from an earlier --json file of the same mode and replace only "
                         "the sections run now (--only): e.g. re-run one section, or finish "
                         "an interrupted run (the file is written after every section)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    if args.from_json:
        data = json.loads(Path(args.from_json).read_text())
        data["targets"] = targets(_bench_of(data["mode"], data["rows"]))
        text = markdown(data)
        if args.markdown:
            Path(args.markdown).write_text(text)
        else:
            print(text)
        return 0
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in CONFIG[mode]:
            ap.error(f"--set {item}: unknown setting; known: {', '.join(CONFIG[mode])}")
        try:
            CONFIG[mode][key] = json.loads(value)
        except json.JSONDecodeError:
            CONFIG[mode][key] = value
        if isinstance(CONFIG[mode][key], list):
            CONFIG[mode][key] = tuple(CONFIG[mode][key])
    if args.worker:
        worker(args.worker, mode)
        return 0
    only = SECTIONS if not args.only else tuple(s.strip() for s in args.only.split(","))
    bad = [s for s in only if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {bad}; known: {', '.join(SECTIONS)}")
    b = Bench(mode)
    info = machine_info()
    kept: list[dict] = []
    if args.merge:
        old = json.loads(Path(args.merge).read_text())
        if old.get("mode") != mode:
            ap.error(f"--merge {args.merge}: a {old.get('mode')} run, not {mode}")
        kept = [r for r in old["rows"] if r.get("section") not in only]
        done = list(dict.fromkeys(r["section"] for r in kept))  # in their order
        info["merged"] = dict(file=str(args.merge), sections=done, machine=old.get("machine"))
        print(f"keeping the {', '.join(done) or 'no'} rows of {args.merge}")
    print(f"auvjax benchmarks ({mode}) on {info['cpu']}, {info['cores']} cores, "
          f"{info['devices']}, jax {info['jax']}; load average {info['load_avg_start']}")

    def collected() -> list[dict]:  # the kept rows, then this run's
        return kept + b.rows

    def save(complete: bool):
        if not args.json:
            return
        data = dict(mode=mode, machine=info, config=b.cfg, rows=collected(),
                    targets=targets(_bench_of(mode, collected())), complete=complete)
        tmp = Path(f"{args.json}.tmp")
        tmp.write_text(json.dumps(data, indent=1, default=str))
        os.replace(tmp, args.json)  # whole or not at all

    for s in SECTIONS:
        if s in only:
            b.run_section(s, SECTION_FNS[s])
            save(complete=False)
    info["load_avg_end"] = load_avg()
    info["wall_s"] = time.perf_counter() - b.t_start
    every = _bench_of(mode, collected())
    tg = targets(every)
    print("\n== targets (issue 6)" + (": at --quick sizes, indicative only" if mode == "quick"
                                       else "") + " ==")
    for r in tg:
        state = "n/a" if r["met"] is None else ("MET" if r["met"] else "missed")
        val = "-" if r["value"] is None else f"{r['value']:.4g}"
        print(f"  {r['target']:<62} {val:>12}  {r['target_value']:<22} {state}"
              + (f"  ({r['note']})" if r["note"] else ""))
    print(f"\ntotal wall {info['wall_s']:.0f} s; load average at the end {info['load_avg_end']}")
    data = dict(mode=mode, machine=info, config=b.cfg, rows=every.rows, targets=tg)
    if args.json:
        save(complete=True)
        print(f"wrote {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(markdown(json.loads(json.dumps(data, default=str))))
        print(f"wrote {args.markdown}")
    return 0


def markdown(data: dict) -> str:
    """The results as markdown: machine, one table per section, then the targets."""
    mi = data["machine"]
    out = [f"Machine: {mi['cpu']}, {mi['cores']} cores, {mi['devices']}; {mi['platform']}; "
           f"Python {mi['python']}, jax {mi['jax']}, numpy {mi['numpy']}, scipy {mi['scipy']}. "
           f"Mode `{data['mode']}`; load average {_load(mi.get('load_avg_start'))} at the start, "
           f"{_load(mi.get('load_avg_end'))} at the end; total {mi.get('wall_s', 0):.0f} s.", ""]
    if mi.get("parts"):  # assembled from runs of single sections
        out[0] += " Assembled from runs of the same machine, one after another: " + "; ".join(
            f"{p['sections']} ({p['wall_s']:.0f} s, load average {_load(p['load_avg_start'])} "
            f"at its start)" for p in mi["parts"]) + "."
    if mi.get("merged"):
        mg = mi["merged"]
        om = mg.get("machine") or {}
        out[0] = out[0] + (
            f" That is the run of the last section(s); the {', '.join(mg['sections'])} rows are "
            f"from an earlier run (`--merge`; its "
            f"machine: {om.get('cpu')}, {om.get('cores')} cores, load average "
            f"{_load(om.get('load_avg_start'))} at its start).")
        out.append("")
    if not data.get("complete", True):
        out.insert(0, "**Incomplete run** (interrupted; the sections below are the ones done).\n")
    section = None
    for r in data["rows"]:
        if r["name"] == "section wall time":
            continue
        if r["section"] != section:
            section = r["section"]
            out += ["", f"**{section}**", "", "| measurement | value | note |",
                    "| --- | --- | --- |"]
        note = str(r.get("note", "")).replace("|", "/")
        name = r["name"].strip().replace("|", "\\|")
        out.append(f"| {name} | {format_value(r['value'], r['unit'])} | {note} |")
    quick = " (at --quick sizes: indicative only)" if data["mode"] == "quick" else ""
    out += ["", f"**targets (issue 6){quick}**", "", "| target | value | wanted | met | note |",
            "| --- | --- | --- | --- | --- |"]
    for t in data["targets"]:
        val = "-" if t["value"] is None else f"{t['value']:.4g}"
        met = "n/a" if t["met"] is None else ("yes" if t["met"] else "no")
        out.append(f"| {t['target'].strip()} | {val} | {t['target_value']} | {met} | "
                   f"{t.get('note', '')} |")
    return "\n".join(out) + "\n"


def _load(la):
    return "?" if not la else "/".join(f"{x:.1f}" for x in la)


if __name__ == "__main__":
    sys.exit(main())

"""The sharded section: the rows of two CPU devices, measured in a subprocess (the worker).

XLA_FLAGS (``--xla_force_host_platform_device_count=2``) must be set before JAX starts, so
:func:`sec_sharded` runs ``run.py --worker OUT.json`` with them and the run's settings; the
worker (:func:`worker`) measures the batch sharded over both devices by ``jax.shard_map``, the
elementwise peak on both, and ``auvjax.design.sweep`` of the 30 s surge, and writes its rows
as JSON. The parent adds them and their ratios to this run's single-device and numpy rows.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import bench_harness  # noqa: F401  (first: sets JAX up for timing)
import jax
import jax.numpy as jnp
import numpy as np
from bench_harness import HERE, Bench, aot, timeit
from bench_profile import ELEM_FLOPS, elementwise_kernel
from bench_sections import BATCH_K, DT, cd_values, profile_as, surge

import auvjax
from auvjax.fields import batch_vehicle
from auvjax.integrate import rollout
from auvjax.runs import stage_voltages
from auvjax.vehicle_file import load_vehicle

RUN = HERE / "run.py"  # the worker is `run.py --worker OUT.json`


def sec_sharded(b: Bench):
    """Run the 2-device rows in a subprocess (XLA_FLAGS must be set before jax starts)."""
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = (flags + " --xla_force_host_platform_device_count=2").strip()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sharded.json"
        cmd = [sys.executable, str(RUN), "--worker", str(out)]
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
    add_ratios(b)


def add_ratios(b: Bench) -> None:
    """Ratios of the worker's B = 4096 row against the single-device and numpy rows."""
    ours = b.m.get("sharded_ns_4096")
    if not ours:
        return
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


# --------------------------------------------------------------------------------------------
# The worker (in the subprocess, with two devices)


def worker(path: str, mode: str):
    """The 2-device rows: sharded batch throughput, sharded elementwise peak, the sweep."""
    b = Bench(mode)
    devs = jax.devices()
    b.section = "sharded"
    b.add("devices", f"{len(devs)} x {devs[0].platform}", note=str(devs[0].device_kind))

    def rows(b):
        mesh = jax.make_mesh((len(devs),), ("b",), axis_types=(jax.sharding.AxisType.Auto,))
        sharded_batches(b, mesh)
        sharded_peak(b, mesh)

    b.run_section("sharded (worker)", rows)
    b.run_section("sweep", sweep_row)
    Path(path).write_text(json.dumps(dict(rows=b.rows), default=str))


def sharded_batches(b: Bench, mesh) -> None:
    """Batch-last rollouts of B variants split over the mesh's devices by ``jax.shard_map``."""
    from jax.sharding import PartitionSpec as P

    veh, prof = surge()
    nd = mesh.devices.size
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


def sharded_peak(b: Bench, mesh) -> None:
    """The elementwise peak kernel over all the mesh's devices."""
    from jax.sharding import PartitionSpec as P

    nd = mesh.devices.size
    for dtype in (jnp.float64, jnp.float32):
        dname = jnp.dtype(dtype).name
        x = jax.device_put(jnp.asarray(np.random.default_rng(1).uniform(-1, 1, 1 << 19), dtype),
                           jax.sharding.NamedSharding(mesh, P("b")))
        g = jax.jit(jax.shard_map(elementwise_kernel, mesh=mesh, in_specs=P("b"),
                                  out_specs=P("b")))
        med, _, _ = timeit(lambda g=g, x=x: g(x), 7)
        b.add(f"elementwise kernel on {nd} devices, {dname}", ELEM_FLOPS * x.size / med / 1e9,
              "GFLOP/s", key=f"sharded_peak_elem_{dname}")


def sweep_row(b: Bench) -> None:
    """``auvjax.design.sweep`` of the 30 s surge over all devices: wall time, throughput."""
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

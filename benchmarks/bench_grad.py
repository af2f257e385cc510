"""The grad section: reverse-mode and jacfwd cost of a 10-parameter log loss, and its memory.

The loss: a 30 s log of pose and the three propeller rates every 10 ms, made by the shipped
AUViking with ten coefficients at 1.1 x their values, fitted from 1 x (``GRAD_PATHS``).
Memory: JAX's saved residuals (the AD tape, without compiling) and XLA's temp buffers of the
compiled gradient, at two log lengths, with and without ``rollout(checkpoint=...)``.
"""

from __future__ import annotations

import math

import bench_harness  # noqa: F401  (first: sets JAX up for timing)
import jax
import jax.numpy as jnp
from bench_harness import Bench, aot, timeit
from bench_sections import DT, surge

import auvjax
from auvjax.fields import set_values
from auvjax.inputs import VoltageProfile
from auvjax.integrate import rollout
from auvjax.runs import stage_voltages

GRAD_PATHS = (
    "drag.cd[0]", "drag.cd[1]", "drag.cd[2]",
    "drag.rotational[0]", "drag.rotational[1]", "drag.rotational[2]",
    "thrusters.port.gamma", "thrusters.starboard.gamma",
    "thrusters.port.dbeta", "thrusters.starboard.dbeta",
)
LOG_EVERY = 10  # log samples every 10 ms
COLS = (6, 7, 8, 9, 10, 11, 13, 15, 17)  # pose and the three Omegas
SCALE = (1, 1, 1, 0.1, 0.1, 0.1, 100, 100, 100.0)
RATIOS = (("grad_rev", "reverse / forward"),
          ("grad_rev_ckpt", "reverse (checkpoint) / forward"),
          ("grad_rev_ckpt_out", "reverse (checkpoint='output') / forward"),
          ("grad_rev_ckpt_unrolled",
           "reverse (checkpoint, stage_loop=False) / forward"),
          ("grad_rev_ckpt_out_unrolled",
           "reverse (checkpoint='output', stage_loop=False) / forward"),
          ("grad_jacfwd", "jacfwd (10 tangents) / forward"))


def tape_bytes(f, *args):
    """Bytes of the residuals JAX saves for reverse mode (its AD tape), without compiling."""
    from jax._src.ad_checkpoint import saved_residuals

    return sum(math.prod(a.shape) * a.dtype.itemsize for a, _ in saved_residuals(f, *args))


def problem():
    """``setup(S) -> (loss, residual)`` of the S-second log; functions of theta (10,)."""
    veh, _ = surge()
    prof = VoltageProfile.piecewise_linear(
        {0: [(0, 0), (5, 12)], 1: [(0, 0), (5, 8), (15, 8), (20, 12)],
         2: [(0, 0), (10, 0), (12, 6)]}, 3)
    base = jnp.asarray([float(auvjax.get_value(veh, p)) for p in GRAD_PATHS])
    k = LOG_EVERY
    cols = jnp.asarray(COLS)
    scale = jnp.asarray(SCALE)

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

    return setup


def variants(loss, residual) -> dict:
    """``{row name: (function of theta, key)}``: the forward pass and the gradients timed."""
    return {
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


def time_variants(b: Bench, fns: dict, theta, S: float):
    """Compile and time each variant (the slow ones skipped as the settings say).

    Returns:
        ``({key: median s}, {key: XLA temp bytes})`` of the variants measured.
    """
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
    return times, temps


def add_ratios(b: Bench, times: dict) -> None:
    """Each gradient's time over the forward pass's."""
    for key, label in RATIOS:
        if key not in times:
            b.add(f"  {label}", None, "x", "not measured")
            continue
        b.add(f"  {label}", times[key] / times["grad_fwd"], "x",
              "target <= 5x" if key.startswith("grad_rev") else "", key=f"{key}_ratio")


def add_memory(b: Bench, setup, theta, S: float, temps: dict) -> None:
    """Memory against log length: JAX's saved residuals (the AD tape) and, in the full run,
    XLA's temp buffers of the compiled gradient."""
    k, n_cols = LOG_EVERY, len(COLS)
    lengths = b.cfg["grad_mem_seconds"]
    tape = {}
    for S2 in lengths:
        loss2, _ = setup(S2)
        for ck in (False, True, "output"):
            tape[(S2, ck)] = tape_bytes(lambda t, ck=ck: loss2(t, ck), theta)
            note = f"saved outputs {(round(S2 / DT) // k + 1) * n_cols * 8 / 1e6:.2f} MB"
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
              f"one saved 18-state is 144 B/step; the saved outputs {n_cols * 8 / k:.1f} B/step",
              key=f"grad_mem_growth_{ck}")


def sec_grad(b: Bench):
    """Reverse-mode and jacfwd cost of a 10-parameter log loss; memory with/without checkpoint."""
    setup = problem()
    S = b.cfg["grad_seconds"]
    loss, residual = setup(S)
    theta = jnp.ones(10)
    times, temps = time_variants(b, variants(loss, residual), theta, S)
    add_ratios(b, times)
    add_memory(b, setup, theta, S, temps)

"""XLA:CPU settings this model needs to run at speed, applied when auvjax is imported.

XLA:CPU executes a while loop's body as a sequence of separate kernels ("thunks"); above
512 bytes of buffers per body they are dispatched through a thread pool, at a few microseconds
each, and the RK4 step of this model is ~100 kernels. XLA's
``xla_cpu_small_while_loop_byte_threshold`` instead compiles a loop whose buffers stay below
the threshold into one kernel, loop and all. With it set high enough for every loop a single
run, a batch and above all a reverse-mode gradient run several times faster
(``benchmarks/README.md``, "Numbers behind the code's choices").

The price is compile time for very large loop bodies: a reverse-mode gradient *without*
``jax.checkpoint`` on the step took minutes to compile, so :func:`auvjax.integrate.rollout`
checkpoints its step by default.

On several CPU devices (a sharded sweep) folded loops run one device after the other (one
core busy instead of two), so :func:`unfold_loops` takes the option out again for them.

The option is process-wide and takes effect only before the JAX backend starts (the first
array or computation). ``import auvjax`` changes nothing: the CLI's entry point applies it,
and a library user calls :func:`configure` (``auvjax.configure_xla()``) before any JAX
work. ``AUVJAX_FOLD_LOOPS=0`` leaves ``XLA_FLAGS`` as it is; an explicit
``xla_cpu_small_while_loop_byte_threshold`` in ``XLA_FLAGS`` is respected.
"""

from __future__ import annotations

import os

OPTION = "xla_cpu_small_while_loop_byte_threshold"
THRESHOLD = 1_000_000_000
_KEY = "--xla_backend_extra_options="


def fold_loops_flags(flags: str) -> str:
    """``flags`` (an XLA_FLAGS value) with the small-while-loop option added, if absent."""
    if OPTION in flags:
        return flags
    if _KEY in flags:
        return flags.replace(_KEY, f"{_KEY}{OPTION}={THRESHOLD},", 1)
    return f"{flags} {_KEY}{OPTION}={THRESHOLD}".strip()


def configure() -> bool:
    """Add the option to ``XLA_FLAGS`` unless opted out (``AUVJAX_FOLD_LOOPS=0``) or too late
    (the JAX backend already started); True if it is in effect.

    Call it before the first JAX array or computation of the process (importing JAX is fine):
    a single run, a batch and above all a gradient are 2-10x faster with it on this model."""
    if os.environ.get("AUVJAX_FOLD_LOOPS", "1") == "0":
        return OPTION in os.environ.get("XLA_FLAGS", "")
    try:
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):  # a JAX without the probe: assume not started
        started = False
    if not started:
        os.environ["XLA_FLAGS"] = fold_loops_flags(os.environ.get("XLA_FLAGS", ""))
    return OPTION in os.environ.get("XLA_FLAGS", "")


def unfold_loops() -> bool:
    """Take the option out of ``XLA_FLAGS`` again, if auvjax put it there and JAX has not
    started; True if loops will not be folded."""
    flags = os.environ.get("XLA_FLAGS", "")
    ours = f"{OPTION}={THRESHOLD}"
    if ours not in flags:
        return OPTION not in flags
    try:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return False
    except (ImportError, AttributeError):
        pass
    flags = flags.replace(f"{ours},", "").replace(f",{ours}", "").replace(f"{_KEY}{ours}", "")
    os.environ["XLA_FLAGS"] = " ".join(flags.split())
    return True

"""XLA:CPU settings this model needs to run at speed, applied when asked (the CLI, or
:func:`auvjax.configure_xla`), and the persistent compilation cache the commands use.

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

The commands also keep compiled programs on disk (:func:`enable_compilation_cache`), through
JAX's ``jax_compilation_cache_dir`` and ``jax_persistent_cache_min_compile_time_secs``
options.

Two things here still reach into ``jax._src``, since JAX has no public API for them: whether
the backend has started (``xla_bridge.backends_are_initialized``; ``jax.extend.backend`` only
offers calls that start it), and deleting a cache entry JAX cannot read back (its warning names
the function, not the entry, and it never overwrites an entry). Both do nothing if the
internals move.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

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


def backend_started() -> bool:
    """Whether the JAX backend has started (False for a JAX without the probe)."""
    try:
        from jax._src import xla_bridge

        return xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):  # a JAX without the probe: assume not started
        return False


def configure() -> bool:
    """Add the option to ``XLA_FLAGS`` unless opted out (``AUVJAX_FOLD_LOOPS=0``) or too late
    (the JAX backend already started); True if it is in effect.

    Call it before the first JAX array or computation of the process (importing JAX is fine):
    a single run, a batch and above all a gradient are 2-10x faster with it on this model."""
    if os.environ.get("AUVJAX_FOLD_LOOPS", "1") == "0":
        return OPTION in os.environ.get("XLA_FLAGS", "")
    if not backend_started():
        os.environ["XLA_FLAGS"] = fold_loops_flags(os.environ.get("XLA_FLAGS", ""))
    return OPTION in os.environ.get("XLA_FLAGS", "")


def unfold_loops() -> bool:
    """Take the option out of ``XLA_FLAGS`` again, if auvjax put it there and JAX has not
    started; True if loops will not be folded."""
    flags = os.environ.get("XLA_FLAGS", "")
    ours = f"{OPTION}={THRESHOLD}"
    if ours not in flags:
        return OPTION not in flags
    if backend_started():
        return False
    flags = flags.replace(f"{ours},", "").replace(f",{ours}", "").replace(f"{_KEY}{ours}", "")
    os.environ["XLA_FLAGS"] = " ".join(flags.split())
    return True


def enable_compilation_cache() -> None:
    """Keep compiled XLA programs on disk so a repeated command skips compilation.

    ``AUVJAX_CACHE_DIR`` sets the folder (default ``~/.cache/auvjax/xla``); set it empty to
    switch the cache off.

    A corrupt entry (one that JAX cannot read back: a truncated write, a disk error) is
    deleted when the read fails, so the program compiled instead is written in its place;
    JAX alone warns and recompiles on every later run, since it never overwrites an entry.
    """
    import jax

    folder = os.environ.get("AUVJAX_CACHE_DIR", str(Path.home() / ".cache" / "auvjax" / "xla"))
    if not folder:
        return
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    _replace_corrupt_cache_entries()


def _replace_corrupt_cache_entries() -> None:
    """Wrap JAX's persistent-cache read so that an entry it cannot read is deleted.

    JAX reads an entry in ``compilation_cache.get_executable_and_time`` (decompress, then
    deserialise); an exception there is turned into a warning ("Error reading persistent
    compilation cache entry") and a compile, but ``LRUCache.put`` keeps an existing file, so
    the bad entry stays. Deleting ``<dir>/<key>-cache`` (and its ``-atime``) before JAX goes on
    lets the fresh compile be written. Does nothing if JAX's internals differ.
    """
    try:
        from jax._src import compilation_cache as cc
    except ImportError:  # pragma: no cover - another JAX layout
        return
    original = getattr(cc, "get_executable_and_time", None)
    if original is None or getattr(original, "_auvjax_drops_corrupt", False):
        return

    def get_executable_and_time(cache_key, *args, **kwargs):
        try:
            return original(cache_key, *args, **kwargs)
        except Exception:
            import jax

            folder = jax.config.jax_compilation_cache_dir
            if folder and isinstance(cache_key, str) and cache_key:
                for suffix in ("-cache", "-atime"):
                    with contextlib.suppress(OSError):
                        (Path(folder) / f"{cache_key}{suffix}").unlink()
            raise

    get_executable_and_time._auvjax_drops_corrupt = True
    cc.get_executable_and_time = get_executable_and_time

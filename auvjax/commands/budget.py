"""The size of a command's run, estimated up front and refused when too big.

:func:`check_cost` refuses what would need more than :data:`TIME_LIMIT_S` or
:data:`MEMORY_FRACTION` of the machine's memory unless ``--yes`` (:func:`add_yes_argument`),
and beyond its memory in any case; :func:`run_cost` and :func:`sweep_cost` are the estimates.
"""

from __future__ import annotations

import argparse
import os

from auvjax import state as st
from auvjax.errors import UserError

__all__ = [
    "add_yes_argument",
    "check_cost",
    "run_cost",
    "sweep_cost",
    "physical_memory",
    "TIME_LIMIT_S",
    "MEMORY_FRACTION",
]

# Sizes: a command refuses, unless --yes, what it estimates would take longer than this or more
# than this fraction of the machine's memory; beyond the memory itself it refuses in any case.
TIME_LIMIT_S = 3600.0
MEMORY_FRACTION = 0.5
# Rough costs on one CPU core, float64 (benchmarks/README.md: a 30 s surge in 90 ms, a sweep
# at 176 ns per variant-step on both cores of the 2-core machine): an estimate, not a promise.
STEP_S = 3e-6  # one RK4 step of one run
VARIANT_STEP_S = 3.5e-7  # one variant-step of a batched sweep, per CPU device
ACCELERATOR_VARIANT_STEP_S = 2e-9  # the same on a GPU or TPU device (generous)


def add_yes_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--yes",
        action="store_true",
        help=f"run even when the estimated time exceeds {TIME_LIMIT_S / 3600:g} h or the "
        f"memory {MEMORY_FRACTION * 100:.0f}%% of this machine's (never beyond its memory)",
    )


def physical_memory() -> int:
    """This machine's memory [bytes] (16 GiB when the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return 16 * 2**30


def _bytes(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def _duration(s: float) -> str:
    if s >= 2 * 86400:
        return f"{s / 86400:.3g} days"
    if s >= 2 * 3600:
        return f"{s / 3600:.3g} h"
    if s >= 120:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def run_cost(steps: int, n_out: int, n_thrusters: int, tangents: int = 0) -> tuple[float, float]:
    """(seconds, bytes) estimated for one run of ``steps`` RK4 steps with ``n_out`` outputs.

    Memory: the inputs at every step and half step (host and device copies), the states at the
    output interval and the derived channels, the log text; ``tangents`` forward-mode
    directions multiply the states kept.
    """
    n_state = st.size(n_thrusters)
    per_step = 8 * (6 + 6 * n_thrusters)
    per_out = 8 * (3 * n_state + 12 * n_thrusters + 30) * (1 + tangents) + 2500
    return steps * STEP_S * (1 + tangents), float(steps * per_step + (n_out + 1) * per_out)


def sweep_cost(
    steps: int, n_out: int, n_thrusters: int, n_variants: int, n_columns: int, n_paths: int,
    block: int | None, n_devices: int, platform: str = "cpu",
) -> tuple[float, float]:
    """(seconds, bytes) estimated for a sweep: the variants table and one row per variant on
    the host, the inputs, and one chunk of states per device (as ``auvjax.design.sweep`` sizes
    it)."""
    n_state = st.size(n_thrusters)
    per_variant = 8 * (4 * n_columns + 2 * n_paths) + 3000
    per_block_variant = (n_out + 1) * n_state * 8 * 4
    if block is None:
        block = min(1024, max(8, int(1e9 // per_block_variant)))
    chunk = n_devices * min(block, max(n_variants, 1)) * per_block_variant
    nbytes = n_variants * per_variant + chunk + steps * 8 * (6 + 6 * n_thrusters)
    per = VARIANT_STEP_S if platform == "cpu" else ACCELERATOR_VARIANT_STEP_S
    return n_variants * steps * per / max(n_devices, 1), float(nbytes)


def check_cost(what: str, seconds: float, nbytes: float, yes: bool = False) -> None:
    """Refuse a run estimated to need more memory than the machine has, or (unless ``yes``)
    more than :data:`MEMORY_FRACTION` of it or longer than :data:`TIME_LIMIT_S`.

    Raises:
        UserError: ``what`` (which file, key or option makes it big) and the estimates.
    """
    total = physical_memory()
    if nbytes > total:
        raise UserError(
            f"{what}: would need about {_bytes(nbytes)} of memory, more than this machine's "
            f"{_bytes(total)}"
        )
    over = []
    if seconds > TIME_LIMIT_S:
        over.append(f"about {_duration(seconds)}")
    if nbytes > MEMORY_FRACTION * total:
        over.append(f"about {_bytes(nbytes)} of this machine's {_bytes(total)} of memory")
    if over and not yes:
        raise UserError(f"{what}: would take {' and '.join(over)} (estimated); add --yes to run "
                        "it anyway")



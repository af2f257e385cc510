"""Design sweeps: many vehicle variants of one manoeuvre in one batched, sharded run.

A sweep takes a base vehicle, a scenario and a table of :class:`Variants` (each column sets one
or more vehicle fields by path, each row is one variant) and returns, per variant, the figures
of merit of :mod:`auvjax.metrics` and any user metrics. How it runs:

- **Batch-last.** The variants of a block form one batch-last vehicle
  (:func:`auvjax.fields.batch_vehicle`: the touched leaves get a trailing axis) and one state
  of shape (12 + 2n, b); :func:`auvjax.integrate.rollout` integrates the block at once, and the
  metrics are computed inside the same jit-compiled program from the states at the output
  interval, folded in as the run goes (:func:`auvjax.metrics.folded`; user metrics need the
  trajectory at the output interval, which is then kept), so no trajectory leaves the device.
- **Blocks, chunks, devices.** Variants are cut, in order, into blocks of ``block`` variants
  (the last one padded with copies of its last variant). One *chunk* runs one block on each
  local JAX device at once (``jax.shard_map`` over a 1-D mesh): memory is bounded by the
  block, and on a CPU host with one device per core (``--xla_force_host_platform_device_count``
  or ``jax_num_cpu_devices``) every core works. Every variant is always computed in the same
  block by the same per-device program, whatever the number of devices or processes, so
  results do not depend on either.
- **Processes.** Under ``jax.distributed`` process p of P runs the blocks j with j % P == p and
  appends its rows to ``<out>.part<p>``; at the end the rows are gathered
  (``multihost_utils.process_allgather``) and process 0 writes the one merged file.
- **Files.** Rows are appended whole as chunks finish to ``<out>.unfinished`` (or
  ``<out>.part<p>``) and ``out`` is written whole at the end; ``resume=True`` keeps the
  complete blocks already written and runs the rest, and the finished file is the same, byte
  for byte, as an uninterrupted run's. A failed variant (non-finite state, the Euler-angle
  singularity, or a NaN metric) has empty metric cells and a reason; the rest of the batch
  completes. The format: :mod:`auvjax.design.sweep_file`.

The module is the sweep's engine (the plan, the compiled block, the chunks over devices and
processes); the variants are :mod:`auvjax.design.variants` (the checked table, the varied
values), the file :mod:`auvjax.design.sweep_file`. Their public names are imported here too.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from auvjax import metrics as mt
from auvjax import state as st
from auvjax import xla
from auvjax.design.sweep_file import (
    FIXED_COLUMNS,
    NAN_METRIC,
    SweepPlan,
    SweepResult,
    append_rows,
    file_head,
    prepare_files,
    read_sweep,
    sweep_result,
    unfinished_path,
    write_finished,
)
from auvjax.design.variants import (
    SweepError,
    Variants,
    block_vehicle,
    count_vary,
    field_targets,
    grid,
    normalise_directions,
    parse_range,
    parse_vary,
    read_table,
    table,
    variant_vehicle,
)
from auvjax.integrate import Trajectory, rollout
from auvjax.rollouts import OK, THETA_LIMIT_DEG
from auvjax.runs import prepare_scenario
from auvjax.scenarios import Scenario
from auvjax.vehicle import Vehicle

__all__ = [
    "SweepError",
    "field_targets",
    "block_vehicle",
    "Variants",
    "SweepResult",
    "parse_range",
    "grid",
    "parse_vary",
    "table",
    "read_table",
    "sweep",
    "compile_sweep",
    "CompiledSweep",
    "read_sweep",
    "count_vary",
    "unfinished_path",
    "variant_vehicle",
    "normalise_directions",
    "use_host_devices",
    "FIXED_COLUMNS",
    "NAN_METRIC",
]


def _vmap_axes(batched: Vehicle, base: Vehicle):
    """vmap in_axes of a batch-last vehicle: -1 on the leaves that carry the batch axis."""
    return jax.tree_util.tree_map(
        lambda b, a: -1 if jnp.ndim(b) > jnp.ndim(a) else None, batched, base
    )


# --------------------------------------------------------------------------------------------
# The compiled block


def _block_metrics(
    vehicle, x0, v_full, v_half, t_out, dt, values, *, targets, k, theta_limit, user
):
    """Metrics of one block on one device: values (n_columns, b) -> (M, b), code, step.

    Without user metrics they are folded in as the run goes (:func:`auvjax.metrics.folded`:
    no trajectory kept); a user metric needs the trajectory at the output interval."""
    batched = block_vehicle(vehicle, targets, values)
    b = values.shape[1]
    xb = jnp.broadcast_to(x0[:, None], (x0.shape[0], b))
    volts = v_full[::k]
    if user:
        xs, status = rollout(batched, xb, v_full, v_half, dt, k, theta_limit)
        m = mt.compute(t_out, xs, volts, batched)
        axes = (Trajectory(None, -1, None), _vmap_axes(batched, vehicle))
        traj = Trajectory(t_out, xs, volts)
        cols = [m[name] for name in mt.METRICS]
        cols += [jax.vmap(fn, in_axes=axes)(traj, batched) for _, fn in user]
    else:
        observe, finish = mt.folded(t_out, xb, volts, batched)
        (acc, speeds), status = rollout(batched, xb, v_full, v_half, dt, k, theta_limit,
                                        observe=observe)
        m = finish(acc, speeds)
        cols = [m[name] for name in mt.METRICS]
    out = jnp.stack([jnp.broadcast_to(jnp.asarray(c, x0.dtype), (b,)) for c in cols])
    return out, status.code, status.step


@partial(jax.jit, static_argnames=("targets", "k", "theta_limit", "user", "mesh"))
def _chunk(vehicle, x0, v_full, v_half, t_out, dt, values, *, targets, k, theta_limit, user, mesh):
    """One chunk: values (n_columns, n_devices * b), each device running its block."""
    local = partial(_block_metrics, targets=targets, k=k, theta_limit=theta_limit, user=user)
    rep = P()
    return jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(rep, rep, rep, rep, rep, rep, P(None, "b")),
        out_specs=(P(None, "b"), P("b"), P("b")),
        check_vma=False,  # rollout's carry starts unsharded (zeros); every block is independent
    )(vehicle, x0, v_full, v_half, t_out, dt, values)


# --------------------------------------------------------------------------------------------
# Progress


class _Progress:
    """A one-line progress bar on stderr, updated after every chunk."""

    def __init__(self, total: int, label: str, stream=None, width: int = 28):
        self.total, self.label, self.width = total, label, width
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, done: int, chunk: int, n_chunks: int, note: str = "") -> None:
        el = time.perf_counter() - self.t0
        frac = done / self.total if self.total else 1.0
        bar = "#" * round(frac * self.width)
        eta = f", ~{el / frac * (1 - frac):.0f} s left" if 0 < frac < 1 else ""
        text = (
            f"{self.label} [{bar:<{self.width}}] {done}/{self.total} variants, chunk "
            f"{chunk}/{n_chunks}, {el:.1f} s{eta}{note}"
        )
        end = "\n" if (not self.tty or done >= self.total) else ""
        self.stream.write(("\r" if self.tty else "") + text + end)
        self.stream.flush()


# --------------------------------------------------------------------------------------------
# The sweep


def use_host_devices(n: int | None = None) -> int | None:
    """Ask JAX for ``n`` CPU devices (default: one per core) so that a sweep uses every core.

    Must run before JAX starts its backends (before any array is made). Leaves things as they
    are when ``XLA_FLAGS`` already holds ``--xla_force_host_platform_device_count`` or a
    backend is already running.

    Returns:
        The number of CPU devices asked for, or None when nothing was changed.
    """
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return None
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        jax.config.update("jax_num_cpu_devices", int(n or 1))
    except RuntimeError:  # backends already initialised: use the devices they have
        return None
    if int(n or 1) > 1:  # folded loops run the devices one after the other (auvjax.xla)
        xla.unfold_loops()
    return int(n or 1)



def _default_block(platform: str, n_out: int, n_state: int, itemsize: int, n_variants: int,
                   keeps_states: bool = True) -> int:
    """Variants per device per chunk: at most 1024 (larger blocks run faster per
    variant-step, ``benchmarks/README.md``), within ~1 GB per device
    (with user metrics, ``keeps_states``, the states at the output interval and their
    reductions; else the speeds the folded metrics keep); the variants then shared out evenly
    over an even number of blocks (two devices, or one, finish together) so that the last
    block carries little padding. It depends on the sweep alone, never on the devices."""
    cap = 1024
    per_variant = (n_out + 1) * (n_state if keeps_states else 1) * itemsize * 4
    cap = max(8, min(cap, int(1e9 // per_variant)) // 8 * 8)
    n_blocks = -(-n_variants // cap)
    if n_blocks > 1:
        n_blocks += n_blocks % 2
    per_block = math.ceil(n_variants / max(n_blocks, 1))
    return max(8, math.ceil(per_block / 8) * 8)


def _check_user_metrics(user, columns, plan_args) -> tuple:
    items = tuple(user.items()) if isinstance(user, Mapping) else tuple(user)
    taken = set(mt.METRICS) | set(FIXED_COLUMNS) | set(columns)
    seen = set()
    for name, fn in items:
        if not isinstance(name, str) or not name or any(c in name for c in ',"\n\r#'):
            raise SweepError(f'metric {name!r}: name must be non-empty text without , " or #')
        if name in taken or name in seen:
            raise SweepError(f"metric {name!r}: the name is already a column of the sweep")
        if not callable(fn):
            raise SweepError(f"metric {name!r}: not a function")
        seen.add(name)
    vehicle, t_out, xs_shape, volts = plan_args
    traj = Trajectory(t_out, jax.ShapeDtypeStruct(xs_shape, t_out.dtype), volts)
    for name, fn in items:
        try:
            shape = jax.eval_shape(fn, traj, vehicle)
        except Exception as exc:  # a user function that cannot trace: say which, in one line
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SweepError(f"metric {name!r}: fails on a trajectory: {msg}") from None
        if not hasattr(shape, "shape") or shape.shape != ():
            raise SweepError(
                f"metric {name!r}: must return a scalar, got {getattr(shape, 'shape', shape)}"
            )
    return items



def _plan(vehicle, scenario, variants, user, block, theta_limit) -> SweepPlan:
    if not isinstance(scenario, Scenario):
        raise SweepError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    run = prepare_scenario(vehicle, scenario, theta_limit)
    dtype = run.t_out.dtype
    n = vehicle.n_thrusters
    # Paths must exist on this vehicle (variants may come from another one).
    for col, paths in zip(variants.columns, variants.targets, strict=True):
        for p in paths:
            field_targets(vehicle, p, f"column {col!r}")
    n_out = run.n_out
    volts = jax.ShapeDtypeStruct((n_out + 1, n), dtype)
    user = _check_user_metrics(
        user or {}, variants.columns, (vehicle, run.t_out, (n_out + 1, st.size(n)), volts)
    )
    names = (*mt.METRICS, *(name for name, _ in user))
    if block is None:
        platform = jax.local_devices()[0].platform
        block = _default_block(platform, n_out, st.size(n), dtype.itemsize, len(variants),
                               keeps_states=bool(user))
    if not (isinstance(block, int) and block >= 1):
        raise SweepError(f"block (variants per device per chunk) must be >= 1, got {block!r}")
    meta, header = file_head(vehicle, scenario, variants, dtype, block, names)
    return SweepPlan(
        vehicle,
        scenario,
        variants,
        names,
        user,
        run,
        block,
        dtype,
        float(theta_limit),
        meta,
        header,
    )



def sweep(
    vehicle: Vehicle,
    scenario: Scenario,
    variants: Variants,
    *,
    metrics: Mapping[str, Callable] | Sequence[tuple[str, Callable]] | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    block: int | None = None,
    devices: int | None = None,
    progress: bool | Callable | None = None,
    theta_limit_deg: float = THETA_LIMIT_DEG,
    compiled: CompiledSweep | None = None,
) -> SweepResult:
    """Run every variant of ``variants`` through ``scenario`` and compute their metrics.

    Args:
        vehicle: the base vehicle (unbatched); its dtype (float64 or float32) sets the run's.
        scenario: the manoeuvre; its ``output_dt`` is the metrics' sampling interval.
        variants: from :func:`grid`, :func:`parse_vary`, :func:`table` or :func:`read_table`.
        metrics: user metrics {name: fn(traj, vehicle) -> scalar}, written for one variant:
            ``traj`` is a :class:`~auvjax.integrate.Trajectory` (t (T,), x (T, 12 + 2n),
            volts (T, n)) at the output interval and ``vehicle`` that variant's vehicle.
            Traced with jax (jnp functions only); checked on a dummy trajectory first.
        out: sweep CSV to write, or None to keep in memory. Rows are appended to
            :func:`unfinished_path` (one process) or ``<out>.part<p>`` as chunks finish, and
            ``out`` is written whole at the end: an existing ``out`` stays until then.
        resume: keep the rows already in ``out``, its unfinished file and its part files
            (those of complete blocks) and run the rest.
        block: variants per device per chunk (default 128 on CPU, 1024 on accelerators,
            smaller to keep a chunk within ~1 GB per device).
        devices: use the first ``devices`` local JAX devices (default all).
        progress: True for a progress bar on stderr, or ``fn(done, total, chunk, n_chunks)``
            called after every chunk.
        theta_limit_deg: |theta| that counts as the Euler-angle singularity.
        compiled: the chunk program from :func:`compile_sweep` (perhaps still compiling in
            the background); used if it was made for the same program (steps, outputs,
            blocks, devices, columns, metrics), else the sweep compiles its own.

    Returns:
        A :class:`SweepResult` for all variants (on every process).

    Raises:
        SweepError, VehicleError, InputError, ScenarioError: before any compute.
    """
    t_start = time.perf_counter()
    plan = _plan(vehicle, scenario, variants, metrics, block, theta_limit_deg)
    nproc, proc = jax.process_count(), jax.process_index()
    local = _local_devices(devices)
    nd = len(local)
    out = Path(out) if out is not None else None
    recs, target, mine, chunks = _pending_work(plan, out, resume, nproc, proc, nd)

    engine = _Engine(plan, vehicle, local, compiled)
    bar, report, total = _progress_reporters(progress, plan, mine, nproc, proc)
    compile_s, run_s, computed = engine.run(chunks, recs, target, bar, report, total)

    recs = _finish(plan, recs, out, nproc, proc)
    return sweep_result(plan, recs, time.perf_counter() - t_start, compile_s, run_s, computed,
                   len(chunks) * nd * plan.block)


def _pending_work(plan: SweepPlan, out: Path | None, resume: bool, nproc: int, proc: int,
                  nd: int) -> tuple[dict[int, np.ndarray], Path | None, list[int], list[list[int]]]:
    """(recs, target, mine, chunks): what is done already (the records of ``out``'s complete
    blocks when resuming), where this process appends its rows (None: in memory), the blocks
    this process still has to run (``j % nproc == proc``, not done) in order, and those blocks
    cut into chunks of ``nd`` (one block per device)."""
    recs: dict[int, np.ndarray] = {}
    target = None
    if out is not None:
        recs = prepare_files(plan, out, resume, nproc, proc)
        target = unfinished_path(out) if nproc == 1 else Path(f"{out}.part{proc}")
    done_blocks = {j for j in range(plan.n_blocks) if all(i in recs for i in plan.block_range(j))}
    mine = [j for j in range(plan.n_blocks) if j % nproc == proc and j not in done_blocks]
    chunks = [mine[c : c + nd] for c in range(0, len(mine), nd)]
    return recs, target, mine, chunks


def _progress_reporters(progress: bool | Callable | None, plan: SweepPlan, mine: Sequence[int],
                        nproc: int, proc: int) -> tuple[_Progress | None, Callable | None, int]:
    """(bar, report, total): the stderr progress bar if ``progress`` is True (labelled by
    process if several), the user's callback if it is one, and this process's variant count."""
    report = progress if callable(progress) else None
    bar = None
    if progress is True:
        label = "sweep" if nproc == 1 else f"sweep [process {proc + 1}/{nproc}]"
        bar = _Progress(sum(len(plan.block_range(j)) for j in mine), label)
    total = sum(len(plan.block_range(j)) for j in mine)
    return bar, report, total


def _finish(plan: SweepPlan, recs: dict[int, np.ndarray], out: Path | None, nproc: int,
            proc: int) -> dict[int, np.ndarray]:
    """Every process's records (gathered if several), checked complete; ``out`` written whole."""
    if nproc > 1:
        recs = _gather(plan, recs)
    missing = [i for i in range(len(plan.variants)) if i not in recs]
    if missing:
        raise SweepError(f"sweep ended with {len(missing)} variants missing (first {missing[0]})")
    if out is not None:
        write_finished(plan, out, recs, nproc, proc)
    return recs



def _local_devices(devices: int | None) -> list:
    """The first ``devices`` local JAX devices (all by default), after checking the number."""
    local = jax.local_devices()
    if devices is not None:
        if not (isinstance(devices, int) and 1 <= devices):
            raise SweepError(f"devices must be a whole number >= 1, got {devices!r}")
        local = local[: min(devices, len(local))]
    return local



class CompiledSweep:
    """A sweep's chunk program compiled ahead (:func:`compile_sweep`), in a thread or not."""

    def __init__(self, key: tuple, job: Callable, background: bool):
        self.key, self._job, self._out = key, job, None
        # not a daemon: a process ending while it compiles (an error of the step choice) waits
        # for it; a daemon thread killed inside XLA's compile aborts the process
        self._thread = threading.Thread(target=self._work, daemon=False) if background else None
        if self._thread is None:
            self._work()
        else:
            self._thread.start()

    def _work(self) -> None:
        t0 = time.perf_counter()
        try:
            self._out = (self._job(), time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001  re-raised where the program is asked for
            self._out = exc

    def result(self) -> tuple[Any, float]:
        """(the compiled program, seconds its compile took), waiting for the thread."""
        if self._thread is not None:
            self._thread.join()
        if isinstance(self._out, Exception):
            raise self._out
        return self._out


def compile_sweep(vehicle: Vehicle, scenario: Scenario, variants: Variants, *,
                  metrics=None, block: int | None = None, devices: int | None = None,
                  theta_limit_deg: float = THETA_LIMIT_DEG,
                  background: bool = False) -> CompiledSweep:
    """The chunk program that :func:`sweep` with these arguments runs, compiled now or (with
    ``background``) in a thread, to be passed as ``sweep(..., compiled=)``.

    The program depends on the scenario's step count, output count and dtype, the variants'
    columns and count, the metrics and the devices, not on any value: ``auvjax sweep --dt
    auto`` compiles it for the step it will most likely choose while it chooses.
    """
    plan = _plan(vehicle, scenario, variants, metrics, block, theta_limit_deg)
    engine = _Engine(plan, vehicle, _local_devices(devices))
    return CompiledSweep(engine.key, engine.lower_and_compile, background)


class _Engine:
    """The compute of a sweep: the chunk program, compiled once for the plan's inputs (the
    :class:`~auvjax.runs.PreparedRun`, replicated on every device), and its chunks run one
    after the other, each dispatched before the previous one's rows are collected."""

    def __init__(self, plan: SweepPlan, vehicle: Vehicle, local: Sequence,
                 compiled: CompiledSweep | None = None):
        self.plan, self.nd = plan, len(local)
        run = plan.run
        dt = jnp.asarray(run.dt, plan.dtype)
        mesh = jax.make_mesh(
            (self.nd,), ("b",), axis_types=(jax.sharding.AxisType.Auto,), devices=local
        )
        self.statics = dict(
            targets=plan.variants.targets,
            k=plan.k,
            theta_limit=plan.theta_limit,
            user=plan.user,
            mesh=mesh,
        )
        replicated = jax.sharding.NamedSharding(mesh, P())
        self.split = jax.sharding.NamedSharding(mesh, P(None, "b"))
        self.args = jax.device_put(
            (vehicle, run.x0, run.v_full, run.v_half, run.t_out, dt), replicated
        )
        self.values = jax.ShapeDtypeStruct(
            (len(plan.variants.columns), self.nd * plan.block), plan.dtype, sharding=self.split
        )
        leaves, tree = jax.tree_util.tree_flatten((self.args, self.values))
        self.key = (tree, tuple((a.shape, str(a.dtype)) for a in leaves),
                    tuple(sorted(self.statics.items(), key=lambda kv: kv[0])))
        self.ahead = compiled if compiled is not None and compiled.key == self.key else None

    def lower_and_compile(self):
        return _chunk.lower(*self.args, self.values, **self.statics).compile()

    def compile(self) -> tuple[Any, float, str]:
        """(program, seconds, how): compiled ahead if that was for this program, else now."""
        if self.ahead is not None:
            t0 = time.perf_counter()
            program, seconds = self.ahead.result()
            return program, time.perf_counter() - t0, f" (compiled ahead in {seconds:.1f} s)"
        t0 = time.perf_counter()
        program = self.lower_and_compile()
        seconds = time.perf_counter() - t0
        return program, seconds, f" (compiled in {seconds:.1f} s)"

    def run(self, chunks, recs, target, bar, report, total) -> tuple[float, float, int]:
        """Run the chunks, adding their records to ``recs`` and appending their rows to
        ``target`` as each finishes; (compile_s, run_s, variants computed)."""
        plan, nd = self.plan, self.nd
        compile_s = run_s = 0.0
        computed = 0
        if not chunks:
            return compile_s, run_s, computed
        compiled, compile_s, how = self.compile()
        if bar:
            bar(0, 0, len(chunks), how)
        pending = None
        t_run = time.perf_counter()
        for c, blocks in enumerate([*chunks, None]):
            launched = None
            if blocks is not None:  # dispatch this chunk before collecting the previous one
                idx = _chunk_indices(plan, blocks, nd)
                vals = jax.device_put(np.asarray(plan.variants.values[idx].T, plan.dtype),
                                      self.split)
                launched = (blocks, compiled(*self.args, vals))
            if pending is not None:
                new = _collect(plan, *pending, plan.scenario.dt)
                recs.update(new)
                computed += len(new)
                if target is not None:
                    append_rows(target, plan.format_rows(new))
                if bar:
                    bar(computed, c, len(chunks))
                if report:
                    report(computed, total, c, len(chunks))
            pending = launched
        run_s = time.perf_counter() - t_run
        return compile_s, run_s, computed



def _chunk_indices(plan: SweepPlan, blocks: Sequence[int], nd: int) -> np.ndarray:
    """Variant indices of a chunk: each block padded to ``block``, the chunk to nd blocks."""
    idx = []
    for j in [*blocks, *[blocks[-1]] * (nd - len(blocks))]:
        r = list(plan.block_range(j))
        idx += r + [r[-1]] * (plan.block - len(r))
    return np.asarray(idx)



def _collect(plan: SweepPlan, blocks, result, dt: float) -> dict[int, np.ndarray]:
    """Records [code, fail_time, metrics...] of the real variants of a finished chunk."""
    values, code, step = (np.asarray(a) for a in result)
    new = {}
    for pos, j in enumerate(blocks):
        for q, i in enumerate(plan.block_range(j)):
            col = pos * plan.block + q
            c = int(code[col])
            m = values[:, col].astype(np.float64) if c == OK else np.full(values.shape[0], np.nan)
            fail_time = int(step[col]) * dt if c != OK else math.nan
            if c == OK and np.isnan(m).any():  # never an empty cell in an ok row
                c = NAN_METRIC + int(np.flatnonzero(np.isnan(m))[0])
                m = np.full(values.shape[0], np.nan)
            new[i] = np.concatenate([[c, fail_time], m])
    return new



def _gather(plan: SweepPlan, recs: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    """Union of every process's records, on every process (process_allgather)."""
    from jax.experimental import multihost_utils

    width = 3 + len(plan.names)
    mine = np.asarray([[i, *r] for i, r in sorted(recs.items())], np.float64).reshape(-1, width)
    counts = multihost_utils.process_allgather(np.asarray([mine.shape[0]], np.int64))
    n_max = int(np.max(counts))
    padded = np.full((n_max, width), np.nan)
    padded[: mine.shape[0]] = mine
    allrecs = multihost_utils.process_allgather(padded)
    merged: dict[int, np.ndarray] = {}
    for p in range(allrecs.shape[0]):
        for row in allrecs[p][: int(np.ravel(counts)[p])]:
            merged.setdefault(int(row[0]), row[1:])
    return merged

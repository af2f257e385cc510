"""Design sweeps: many vehicle variants of one manoeuvre in one batched, sharded run.

A sweep takes a base vehicle, a scenario and a table of :class:`Variants` (each column sets one
or more vehicle fields by path, each row is one variant) and returns, per variant, the figures
of merit of :mod:`auvjax.metrics` and any user metrics. How it runs:

- **Batch-last.** The variants of a block form one batch-last vehicle
  (:func:`auvjax.vehicle.batch_vehicle`: the touched leaves get a trailing axis) and one state
  of shape (12 + 2n, b); :func:`auvjax.integrate.rollout` integrates the block at once, and the
  metrics are computed inside the same jit-compiled program from the states at the output
  interval, so no full trajectory leaves the device.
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
- **Files.** The file is written whole or not at all: rows are appended whole (one write per
  chunk) as chunks finish to ``<out>.unfinished`` beside it (``<out>.part<p>`` per process),
  and ``out`` is written whole (atomically) from them at the end, so an earlier ``out`` stays
  as it was until the new one replaces it. ``resume=True`` reads the unfinished file, the
  part files and ``out``, checks that they were written by the same sweep (any ``block``: rows
  do not depend on it), keeps the blocks that are complete and runs the rest; the finished
  file is the same, byte for byte, as an uninterrupted run's. The sweep CSV has
  ``# key: value`` metadata lines (as the log format), one header line and one row per
  variant, sorted by ``variant``::

      variant, <varied columns>, status, <metrics>, <user metrics>, fail_time, reason

  ``status`` is ``ok`` or ``failed``; a failed variant (non-finite state, or the pitch reached
  the Euler-angle singularity) has empty metric cells, the time of the failure [s] and the
  reason, and the rest of the batch completes. A variant whose run completes but whose metric
  (a user metric, typically) is NaN is failed too, with the reason ``metric 'NAME' is NaN``
  and no fail time.

Varied values: any scalar path of the vehicle (``body.mass``, ``drag.cp_pos[0][2]``,
``thrusters.port.position[2]``), a glob or a comma list that sets every match to the same
value (``thrusters.*.radius``, ``thrusters.port.position[2],thrusters.starboard.position[2]``),
or a whole leaf (``drag.cd`` sets all three). Values are checked against the vehicle-file
rules before anything runs; a varied thruster direction is renormalised to unit length, as
the vehicle reader does.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import hashlib
import io
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from auvjax import metrics as mt
from auvjax import state as st
from auvjax import xla
from auvjax.errors import UserError
from auvjax.integrate import (
    NON_FINITE,
    OK,
    SINGULAR,
    THETA_LIMIT_DEG,
    PreparedRun,
    Trajectory,
    prepare_scenario,
    rollout,
    status_message,
)
from auvjax.io import atomic_write_text, read_header
from auvjax.scenarios import Scenario
from auvjax.vehicle import (
    Vehicle,
    VehicleError,
    batch_vehicle,
    check_values,
    dump_vehicle,
    expand_paths,
    set_values,
)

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
    "read_sweep",
    "count_vary",
    "unfinished_path",
    "variant_vehicle",
    "normalise_directions",
    "use_host_devices",
    "FIXED_COLUMNS",
]


class SweepError(UserError):
    """A sweep that cannot run as asked; the message names the option, file, line or column."""


# --------------------------------------------------------------------------------------------
# Variants


@dataclass(frozen=True)
class Variants:
    """A table of vehicle variants.

    Attributes:
        columns: column names as given (a path, a glob or a comma list of paths).
        targets: per column, the scalar paths it sets (all to the column's value).
        values: (V, len(columns)) float64, one row per variant.
        source: how the table was made (``grid ...`` or ``table FILE``), for the file.
    """

    columns: tuple[str, ...]
    targets: tuple[tuple[str, ...], ...]
    values: np.ndarray
    source: str

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def assignments(self, i: int) -> dict[str, float]:
        """{scalar path: value} of variant i."""
        return {
            p: float(v)
            for paths, v in zip(self.targets, self.values[i], strict=True)
            for p in paths
        }


FIXED_COLUMNS = ("variant", "status", "fail_time", "reason")
_RANGE_HELP = "START:STOP:COUNT (both ends included, COUNT >= 1)"


def field_targets(vehicle: Vehicle, spec: str, where: str) -> tuple[str, ...]:
    """The scalar paths a column spec sets (a path, a glob or a comma list); errors name
    ``where``."""
    spec = spec.strip()
    if not spec:
        raise SweepError(f"{where}: empty field path")
    try:
        paths = expand_paths(vehicle, spec)
    except VehicleError as exc:
        raise SweepError(f"{where}: {exc}") from None
    if not paths:
        raise SweepError(f"{where}: {spec!r} names no vehicle field")
    return tuple(paths)


def parse_range(text: str, where: str = "range") -> np.ndarray:
    """``"START:STOP:COUNT"`` -> COUNT evenly spaced values, both ends included.

    Raises:
        SweepError: not three fields, a non-number, COUNT not a whole number >= 1 (an empty
            range), or COUNT 1 with START != STOP.
    """
    start, stop, count = _range_spec(text, where)
    return np.linspace(start, stop, count)


def _range_spec(text: str, where: str) -> tuple[float, float, int]:
    """``"START:STOP:COUNT"`` -> (START, STOP, COUNT), checked (see :func:`parse_range`)."""
    parts = text.strip().split(":")
    if len(parts) != 3:
        raise SweepError(f"{where}: expected {_RANGE_HELP}, got {text!r}")
    ends = []
    for name, p in zip(("START", "STOP"), parts[:2], strict=True):
        try:
            x = float(p)
        except ValueError:
            raise SweepError(f"{where}: {name} {p.strip()!r} is not a number") from None
        if not math.isfinite(x):
            raise SweepError(f"{where}: {name} must be finite, got {p.strip()!r}")
        ends.append(x)
    try:
        count = int(parts[2])
    except ValueError:
        raise SweepError(f"{where}: COUNT {parts[2].strip()!r} is not a whole number") from None
    if count < 1:
        raise SweepError(f"{where}: empty range (COUNT = {count}); expected {_RANGE_HELP}")
    if count == 1 and ends[0] != ends[1]:
        raise SweepError(f"{where}: COUNT 1 needs START == STOP, got {text!r}")
    return ends[0], ends[1], count


def _finish(vehicle, columns, targets, values, source, where) -> Variants:
    """Check the table (no field set twice, values within the vehicle-file rules)."""
    owner: dict[str, str] = {}
    for col, paths in zip(columns, targets, strict=True):
        for p in paths:
            if p in owner:
                raise SweepError(f"{where}: {p} is set by both {owner[p]!r} and {col!r}")
            owner[p] = col
    values = np.asarray(values, dtype=np.float64).reshape(-1, len(columns))
    if values.shape[0] == 0:
        raise SweepError(f"{where}: no variants")
    assign = {p: values[:, j] for j, paths in enumerate(targets) for p in paths}
    try:
        check_values(vehicle, assign, where)
    except VehicleError as exc:
        raise SweepError(str(exc)) from None
    return Variants(tuple(columns), tuple(targets), values, source)


def grid(vehicle: Vehicle, ranges: Mapping[str, str | Sequence[float] | np.ndarray]) -> Variants:
    """The cartesian product of ranges, the first varying slowest.

    Args:
        vehicle: the base vehicle (paths are resolved against it).
        ranges: {field spec: ``"START:STOP:COUNT"``, a (start, stop, count) tuple, or an
            explicit 1-D array of values}.

    Raises:
        SweepError: before any compute, naming the field and what is wrong.
    """
    if not ranges:
        raise SweepError("grid: nothing to vary")
    columns, targets, axes, parts = [], [], [], []
    for spec, rng in ranges.items():
        where = f"--vary {spec}"
        targets.append(field_targets(vehicle, spec, where))
        columns.append(spec.strip())
        if isinstance(rng, str):
            vals = parse_range(rng, where)
            parts.append(f"{spec.strip()}={rng.strip()}")
        elif isinstance(rng, tuple) and len(rng) == 3:
            vals = parse_range(":".join(str(r) for r in rng), where)
            parts.append(f"{spec.strip()}={rng[0]:g}:{rng[1]:g}:{rng[2]}")
        else:
            vals = np.asarray(rng, dtype=np.float64).ravel()
            if vals.size == 0:
                raise SweepError(f"{where}: empty list of values")
            parts.append(f"{spec.strip()}=[{vals.size} values]")
        axes.append(vals)
    mesh = np.meshgrid(*axes, indexing="ij")
    values = np.stack([m.ravel() for m in mesh], axis=1)
    return _finish(vehicle, columns, targets, values, "grid " + " x ".join(parts), "--vary")


def parse_vary(vehicle: Vehicle, items: Sequence[str]) -> Variants:
    """Grid from ``--vary SPEC=START:STOP:COUNT`` options (repeatable), the first slowest."""
    return grid(vehicle, _vary_ranges(items))


def count_vary(items: Sequence[str]) -> int:
    """The number of variants ``--vary`` options make, before any array is built (so that a
    command can refuse a grid too big for memory or time up front).

    Raises:
        SweepError: the same syntax errors as :func:`parse_vary`.
    """
    n = 1
    for spec, rng in _vary_ranges(items).items():
        n *= _range_spec(rng, f"--vary {spec}")[2]
    return n


def _vary_ranges(items: Sequence[str]) -> dict[str, str]:
    ranges: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise SweepError(f"--vary {item!r}: expected FIELD={_RANGE_HELP}")
        spec, rng = item.split("=", 1)
        if not spec.strip():
            raise SweepError(f"--vary {item!r}: no field before '='")
        if spec.strip() in ranges:
            raise SweepError(f"--vary {item!r}: {spec.strip()} is varied twice")
        ranges[spec.strip()] = rng
    return ranges


def table(vehicle: Vehicle, columns: Mapping[str, Sequence[float]], source="table") -> Variants:
    """An explicit table: {field spec: one value per variant} (all the same length)."""
    if not columns:
        raise SweepError(f"{source}: no columns")
    lengths = {len(np.atleast_1d(v)) for v in columns.values()}
    if len(lengths) != 1:
        raise SweepError(f"{source}: columns differ in length: {sorted(lengths)}")
    specs = list(columns)
    targets = [field_targets(vehicle, s, f"{source}: column {s!r}") for s in specs]
    values = np.stack([np.atleast_1d(np.asarray(columns[s], np.float64)) for s in specs], axis=1)
    return _finish(vehicle, [s.strip() for s in specs], targets, values, source, source)


def read_table(vehicle: Vehicle, path: str | os.PathLike) -> Variants:
    """Variants from a CSV file: a header of field specs, then one variant per row.

    Lines starting with ``#`` and blank lines are skipped. Every cell must be a finite number.

    Raises:
        SweepError: naming the file, the line and the column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read variants table: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise SweepError(f"{path}: not a UTF-8 text file") from None
    lines = [
        (n, ln)
        for n, ln in enumerate(text.splitlines(), 1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise SweepError(f"{path}: empty variants table (expected a header of field paths)")
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    hline = lines[0][0]
    for j, h in enumerate(header):
        if not h:
            raise SweepError(f"{path}: line {hline}: column {j + 1} has no name")
        if header.index(h) != j:
            raise SweepError(f"{path}: line {hline}: column {h!r} appears twice")
    targets = [field_targets(vehicle, h, f"{path}: column {h!r}") for h in header]
    values = np.empty((len(rows) - 1, len(header)))
    for r, ((n, _), cells) in enumerate(zip(lines[1:], rows[1:], strict=True)):
        if len(cells) != len(header):
            raise SweepError(
                f"{path}: line {n}: {len(cells)} cells, expected {len(header)} "
                f"({', '.join(header)})"
            )
        for j, (h, c) in enumerate(zip(header, cells, strict=True)):
            try:
                x = float(c)
            except ValueError:
                raise SweepError(
                    f"{path}: line {n}, column {h}: {c.strip()!r} is not a number"
                ) from None
            if not math.isfinite(x):
                raise SweepError(f"{path}: line {n}, column {h}: value must be finite, got {c!r}")
            values[r, j] = x
    if values.shape[0] == 0:
        raise SweepError(f"{path}: no variants (the table has a header but no rows)")
    return _finish(vehicle, header, targets, values, f"table {path.name}", str(path))


# --------------------------------------------------------------------------------------------
# One variant, and a block of them, as vehicles


def normalise_directions(vehicle: Vehicle, touched: Sequence[str]) -> Vehicle:
    """Renormalise the direction of every thruster whose direction is among ``touched`` paths.

    Works on unbatched and batch-last vehicles (components on the leading axis).
    """
    names = {p.split(".")[1] for p in touched if p.startswith("thrusters.") and ".direction" in p}
    if not names:
        return vehicle
    ths = []
    for th in vehicle.thrusters:
        if th.name in names:
            d = th.direction
            th = dataclasses.replace(th, direction=d / jnp.sqrt(jnp.sum(d * d, axis=0)))
        ths.append(th)
    return dataclasses.replace(vehicle, thrusters=tuple(ths))


def variant_vehicle(vehicle: Vehicle, variants: Variants, i: int) -> Vehicle:
    """The unbatched vehicle of variant i, exactly as the sweep builds it."""
    assign = variants.assignments(i)
    return normalise_directions(set_values(vehicle, assign), list(assign))


def block_vehicle(vehicle: Vehicle, targets, values) -> Vehicle:
    """The batch-last vehicle of a block: ``values`` (n_columns, b), column j setting every
    path of ``targets[j]``; thruster directions renormalised where a column sets them."""
    assign = {p: values[j] for j, paths in enumerate(targets) for p in paths}
    return normalise_directions(batch_vehicle(vehicle, assign), list(assign))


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
    """Metrics of one block on one device: values (n_columns, b) -> (M, b), code, step."""
    batched = block_vehicle(vehicle, targets, values)
    b = values.shape[1]
    xs, status = rollout(
        batched,
        jnp.broadcast_to(x0[:, None], (x0.shape[0], b)),
        v_full,
        v_half,
        dt,
        k,
        theta_limit,
    )
    volts = v_full[::k]
    m = mt.compute(t_out, xs, volts, batched)
    cols = [m[name] for name in mt.METRICS]
    if user:
        axes = (Trajectory(None, -1, None), _vmap_axes(batched, vehicle))
        traj = Trajectory(t_out, xs, volts)
        for _, fn in user:
            cols.append(jax.vmap(fn, in_axes=axes)(traj, batched))
    out = jnp.stack([jnp.broadcast_to(jnp.asarray(c, xs.dtype), (b,)) for c in cols])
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
# Result and file format

# A run that completed with a NaN metric: code NAN_METRIC + the metric's index in the names.
NAN_METRIC = 16


def _reason(code: int, limit: float, names: Sequence[str]) -> str:
    if code == OK:
        return ""
    if code >= NAN_METRIC:
        return f"metric {names[code - NAN_METRIC]!r} is NaN"
    return status_message(code, limit)


class SweepResult(NamedTuple):
    """What a sweep computed, as its file holds it (values rounded as written).

    Attributes:
        variants: the variants, in order.
        names: metric columns (:data:`auvjax.metrics.METRICS`, then user metrics).
        values: (V, len(names)) metric values; NaN for failed variants.
        code: (V,) 0 ok, 1 non-finite, 2 Euler singularity.
        fail_time: (V,) time of the failure [s]; NaN when ok.
        steps: RK4 steps per variant.
        wall_s: wall time of the call [s]; compile_s: of that, compiling the chunk program;
            run_s: running the chunks (dispatch to the last rows written).
        computed: number of variants computed in this call (not read back from a file).
        padded: variants computed in all, padding of the last block and chunk included.
        theta_limit_deg: the |theta| that counted as the Euler-angle singularity.
    """

    variants: Variants
    names: tuple[str, ...]
    values: np.ndarray
    code: np.ndarray
    fail_time: np.ndarray
    steps: int
    wall_s: float
    compile_s: float
    run_s: float
    computed: int
    padded: int
    theta_limit_deg: float = THETA_LIMIT_DEG

    def column(self, name: str) -> np.ndarray:
        """A metric or varied column by name, shape (V,)."""
        if name in self.names:
            return self.values[:, self.names.index(name)]
        if name in self.variants.columns:
            return self.variants.values[:, self.variants.columns.index(name)]
        raise KeyError(name)

    @property
    def ok(self) -> np.ndarray:
        return self.code == OK

    def reason(self, i: int) -> str:
        """Why variant i failed ("" when it did not)."""
        return _reason(int(self.code[i]), self.theta_limit_deg, self.names)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _num(x: float) -> str:
    """A metric cell: 12 significant digits (as log files), NaN as an empty cell."""
    return "" if math.isnan(x) else f"{x:.12g}"


def _parse_num(text: str) -> float:
    return math.nan if text == "" else float(text)


@dataclass
class _Plan:
    vehicle: Vehicle
    scenario: Scenario
    variants: Variants
    names: tuple[str, ...]
    user: tuple
    run: PreparedRun
    block: int
    dtype: object
    theta_limit: float
    meta: dict[str, str]
    header: list[str]

    @property
    def k(self) -> int:
        return self.run.k

    @property
    def n_out(self) -> int:
        return self.run.n_out

    @property
    def n_steps(self) -> int:
        return self.run.n_steps

    @property
    def n_blocks(self) -> int:
        return -(-len(self.variants) // self.block)

    def block_range(self, j: int) -> range:
        return range(j * self.block, min((j + 1) * self.block, len(self.variants)))

    def reason(self, code: int) -> str:
        return _reason(code, self.theta_limit, self.names)

    def row_cells(self, i: int, rec: np.ndarray) -> list[str]:
        """rec = [code, fail_time, metric values...] -> the CSV cells of variant i."""
        code = int(rec[0])
        cells = [str(i), *(repr(float(v)) for v in self.variants.values[i])]
        cells.append("ok" if code == OK else "failed")
        cells += [_num(float(v)) for v in rec[2:]]
        cells += [_num(float(rec[1])), self.reason(code)]
        return cells

    def format_rows(self, recs: Mapping[int, np.ndarray]) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        for i in sorted(recs):
            w.writerow(self.row_cells(i, recs[i]))
        return buf.getvalue()

    def head_text(self) -> str:
        buf = io.StringIO()
        for key, value in self.meta.items():
            buf.write(f"# {key}: {value}\n")
        csv.writer(buf, lineterminator="\n").writerow(self.header)
        return buf.getvalue()

    def parse_row(self, cells: list[str], where: str) -> tuple[int, np.ndarray]:
        """Inverse of :meth:`row_cells`, checking the variant's values match this sweep."""
        if len(cells) != len(self.header):
            raise SweepError(f"{where}: {len(cells)} cells, expected {len(self.header)}")
        try:
            i = int(cells[0])
        except ValueError:
            raise SweepError(f"{where}: variant {cells[0]!r} is not a whole number") from None
        if not 0 <= i < len(self.variants):
            raise SweepError(
                f"{where}: variant {i} is not in this sweep (0..{len(self.variants) - 1})"
            )
        nc = len(self.variants.columns)
        want = [repr(float(v)) for v in self.variants.values[i]]
        if cells[1 : 1 + nc] != want:
            raise SweepError(
                f"{where}: variant {i} has values {cells[1 : 1 + nc]}, this sweep has {want}"
            )
        status = cells[1 + nc]
        reason = cells[-1]
        failures = (NON_FINITE, SINGULAR, *(NAN_METRIC + j for j in range(len(self.names))))
        codes = {self.reason(c): c for c in failures}
        if status == "ok" and reason == "":
            code = OK
        elif status == "failed" and reason in codes:
            code = codes[reason]
        else:
            raise SweepError(f"{where}: bad status {status!r} / reason {reason!r}")
        try:
            nums = [_parse_num(c) for c in cells[2 + nc : -2]]
            fail_time = _parse_num(cells[-2])
        except ValueError:
            raise SweepError(f"{where}: a metric cell is not a number") from None
        return i, np.asarray([code, fail_time, *nums], dtype=np.float64)


def _read_file(plan: _Plan, path: Path) -> dict[int, np.ndarray]:
    """Rows of an existing sweep file, after checking its metadata matches the plan.

    A last line without its newline (an append cut short by a kill) is dropped.

    Returns:
        {variant: record [code, fail_time, metrics...]}.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read sweep file for --resume: {exc.strerror}") from None
    lines = text.split("\n")[:-1]  # the last piece is "" or an append cut short
    meta, n = read_header(lines)
    for key, want in plan.meta.items():
        if key in ("sweep", "block"):  # rows do not depend on the block (complete ones are kept)
            continue
        if meta.get(key) != want:
            raise SweepError(
                f"{path}: --resume: the file was written by a different sweep ({key} is "
                f"{meta.get(key)!r} there, {want!r} now); remove the file or drop --resume"
            )
    if n >= len(lines):
        return {}
    header = next(csv.reader([lines[n]]))
    if header != plan.header:
        raise SweepError(f"{path}: line {n + 1}: --resume: columns differ from this sweep's")
    recs: dict[int, np.ndarray] = {}
    for ln, cells in enumerate(csv.reader(lines[n + 1 :]), start=n + 2):
        i, rec = plan.parse_row(cells, f"{path}: line {ln}")
        recs[i] = rec
    return recs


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


def _default_block(platform: str, n_out: int, n_state: int, itemsize: int, n_variants: int) -> int:
    """Variants per device per chunk: 1024 (2 CPU devices, 30 s surge, per device 128, 512,
    1024, 2048 variants: 266, 250, 214, 198 ns per variant-step), within ~1 GB per device
    (the states at the output interval and their reductions)."""
    b = 1024
    per_variant = (n_out + 1) * n_state * itemsize * 4  # trajectory and its reductions
    b = min(b, max(8, int(1e9 // per_variant)))
    b = min(b, -(-n_variants // 8) * 8)  # a small sweep: one block, no big padding
    return max(8, b // 8 * 8)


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


def _plan(vehicle, scenario, variants, user, block, theta_limit) -> _Plan:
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
        block = _default_block(platform, n_out, st.size(n), dtype.itemsize, len(variants))
    if not (isinstance(block, int) and block >= 1):
        raise SweepError(f"block (variants per device per chunk) must be >= 1, got {block!r}")
    units = "; ".join(f"{k_}={u}" for k_, (u, _) in mt.METRICS.items())
    vtext = "\n".join(
        [repr(variants.columns), repr(variants.targets), variants.values.tobytes().hex()]
    )
    sc_text = repr((sorted(scenario.voltages.items()), sorted(scenario.initial.items()))
                   + ((sorted(scenario.commands.items()), scenario.supply)
                      if scenario.commands else ()))
    meta = {
        "sweep": f"auvjax {_version()}",
        "vehicle": vehicle.name,
        "vehicle_sha256": _sha(dump_vehicle(vehicle)),
        "scenario": scenario.name,
        "scenario_sha256": _sha(sc_text),
        "duration": f"{scenario.duration:g}",
        "dt": f"{scenario.dt:g}",
        "output_dt": f"{scenario.output_dt:g}",
        "dtype": str(dtype),
        "variants": str(len(variants)),
        "variants_source": variants.source,
        "variants_sha256": _sha(vtext),
        "block": str(block),
        "units": units + "; fail_time=s",
    }
    header = ["variant", *variants.columns, "status", *names, "fail_time", "reason"]
    return _Plan(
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


def _version() -> str:
    from auvjax import __version__

    return __version__


def _append(path: Path, text: str) -> None:
    """Append whole rows with one write, flushed to disk before the next chunk starts."""
    if not text:
        return
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        data = text.encode("utf-8")
        while data:
            n = os.write(fd, data)
            data = data[n:]
        os.fsync(fd)
    finally:
        os.close(fd)


def _complete(plan: _Plan, recs: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    """Only the rows of complete blocks (a resumed sweep recomputes a partial block whole)."""
    keep = {}
    for j in range(plan.n_blocks):
        r = plan.block_range(j)
        if all(i in recs for i in r):
            keep.update({i: recs[i] for i in r})
    return keep


def _parts(out: Path) -> list[Path]:
    return sorted(Path(p) for p in glob.glob(glob.escape(str(out)) + ".part*"))


def unfinished_path(out: str | os.PathLike) -> Path:
    """``<out>.unfinished``: where a one-process sweep appends its rows as chunks finish
    (``--resume`` reads it); removed once ``out`` is written whole."""
    out = Path(out)
    return out.with_name(out.name + ".unfinished")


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

    # Files: what is done already, and where this process appends.
    recs: dict[int, np.ndarray] = {}
    target = None
    if out is not None:
        recs = _prepare_files(plan, out, resume, nproc, proc)
        target = unfinished_path(out) if nproc == 1 else Path(f"{out}.part{proc}")
    done_blocks = {j for j in range(plan.n_blocks) if all(i in recs for i in plan.block_range(j))}
    mine = [j for j in range(plan.n_blocks) if j % nproc == proc and j not in done_blocks]
    chunks = [mine[c : c + nd] for c in range(0, len(mine), nd)]

    engine = _Engine(plan, vehicle, local)
    report = progress if callable(progress) else None
    bar = None
    if progress is True:
        label = "sweep" if nproc == 1 else f"sweep [process {proc + 1}/{nproc}]"
        bar = _Progress(sum(len(plan.block_range(j)) for j in mine), label)
    total = sum(len(plan.block_range(j)) for j in mine)
    compile_s, run_s, computed = engine.run(chunks, recs, target, bar, report, total)

    if nproc > 1:
        recs = _gather(plan, recs)
    missing = [i for i in range(len(plan.variants)) if i not in recs]
    if missing:
        raise SweepError(f"sweep ended with {len(missing)} variants missing (first {missing[0]})")
    if out is not None:
        _write_finished(plan, out, recs, nproc, proc)
    return _result(plan, recs, time.perf_counter() - t_start, compile_s, run_s, computed,
                   len(chunks) * nd * plan.block)


def _local_devices(devices: int | None) -> list:
    """The first ``devices`` local JAX devices (all by default), after checking the number."""
    local = jax.local_devices()
    if devices is not None:
        if not (isinstance(devices, int) and 1 <= devices):
            raise SweepError(f"devices must be a whole number >= 1, got {devices!r}")
        local = local[: min(devices, len(local))]
    return local


class _Engine:
    """The compute of a sweep: the chunk program, compiled once for the plan's inputs (the
    :class:`~auvjax.integrate.PreparedRun`, replicated on every device), and its chunks run one
    after the other, each dispatched before the previous one's rows are collected."""

    def __init__(self, plan: _Plan, vehicle: Vehicle, local: Sequence):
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

    def compile(self):
        plan = self.plan
        shape = jax.ShapeDtypeStruct(
            (len(plan.variants.columns), self.nd * plan.block), plan.dtype, sharding=self.split
        )
        return _chunk.lower(*self.args, shape, **self.statics).compile()

    def run(self, chunks, recs, target, bar, report, total) -> tuple[float, float, int]:
        """Run the chunks, adding their records to ``recs`` and appending their rows to
        ``target`` as each finishes; (compile_s, run_s, variants computed)."""
        plan, nd = self.plan, self.nd
        compile_s = run_s = 0.0
        computed = 0
        if not chunks:
            return compile_s, run_s, computed
        t0 = time.perf_counter()
        compiled = self.compile()
        compile_s = time.perf_counter() - t0
        if bar:
            bar(0, 0, len(chunks), f" (compiled in {compile_s:.1f} s)")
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
                    _append(target, plan.format_rows(new))
                if bar:
                    bar(computed, c, len(chunks))
                if report:
                    report(computed, total, c, len(chunks))
            pending = launched
        run_s = time.perf_counter() - t_run
        return compile_s, run_s, computed


def _write_finished(plan: _Plan, out: Path, recs, nproc: int, proc: int) -> None:
    """``out`` written whole from every record (process 0), then the part and unfinished
    files removed."""
    if proc == 0:
        atomic_write_text(out, plan.head_text() + plan.format_rows(recs))
    if nproc > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("auvjax-sweep-written")
    for p in _parts(out):
        if proc == 0 or p == Path(f"{out}.part{proc}"):
            p.unlink(missing_ok=True)
    if proc == 0:
        unfinished_path(out).unlink(missing_ok=True)


def _result(plan: _Plan, recs, wall_s, compile_s, run_s, computed, padded) -> SweepResult:
    """The :class:`SweepResult` of every record, its values as the file holds them (12
    significant digits)."""
    order = sorted(recs)
    table_ = np.stack([recs[i] for i in order])
    rounded = np.vectorize(lambda x: _parse_num(_num(x)))(table_[:, 1:]) if len(order) else table_
    return SweepResult(
        plan.variants,
        plan.names,
        rounded[:, 1:],
        table_[:, 0].astype(np.int64),
        rounded[:, 0],
        plan.n_steps,
        wall_s,
        compile_s,
        run_s,
        computed,
        padded,
        plan.theta_limit,
    )


def _chunk_indices(plan: _Plan, blocks: Sequence[int], nd: int) -> np.ndarray:
    """Variant indices of a chunk: each block padded to ``block``, the chunk to nd blocks."""
    idx = []
    for j in [*blocks, *[blocks[-1]] * (nd - len(blocks))]:
        r = list(plan.block_range(j))
        idx += r + [r[-1]] * (plan.block - len(r))
    return np.asarray(idx)


def _collect(plan: _Plan, blocks, result, dt: float) -> dict[int, np.ndarray]:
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


def _prepare_files(plan: _Plan, out: Path, resume: bool, nproc: int, proc: int):
    """Read what a resumed sweep has done and start the file(s) this process appends to
    (``<out>.unfinished`` or ``<out>.part<p>``); ``out`` itself is not touched until the end.

    Returns:
        The records of complete blocks already done (empty unless ``resume``).
    """
    from jax.experimental import multihost_utils

    recs: dict[int, np.ndarray] = {}
    part = Path(f"{out}.part{proc}")
    unfinished = unfinished_path(out)
    if resume:
        partial = ([unfinished] if unfinished.exists() else []) + _parts(out)
        for src in partial:
            for i, r in _read_file(plan, src).items():
                recs.setdefault(i, r)
        if out.exists():
            try:
                for i, r in _read_file(plan, out).items():
                    recs.setdefault(i, r)
            except SweepError:
                # With this sweep's unfinished rows beside it, ``out`` is the earlier file a
                # new sweep is to replace; alone, it must be this sweep's.
                if not partial:
                    raise
        recs = _complete(plan, recs)
    if nproc > 1:
        multihost_utils.sync_global_devices("auvjax-sweep-read")
    # Rewrite what this process appends to: header plus the complete rows it holds.
    if nproc == 1:
        atomic_write_text(unfinished, plan.head_text() + plan.format_rows(recs))
        for p in _parts(out):  # merged into the file above
            p.unlink(missing_ok=True)
    else:
        if proc == 0 and not resume:
            for p in _parts(out):
                p.unlink(missing_ok=True)
        multihost_utils.sync_global_devices("auvjax-sweep-cleaned")
        own = {i: r for i, r in recs.items() if (i // plan.block) % nproc == proc}
        atomic_write_text(part, plan.head_text() + plan.format_rows(own))
        multihost_utils.sync_global_devices("auvjax-sweep-prepared")
    return recs


def _gather(plan: _Plan, recs: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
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


def read_sweep(path: str | os.PathLike) -> tuple[dict[str, str], list[str], list[list[str]]]:
    """A sweep CSV as (metadata, header, rows of cells), for plotting or inspection."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read sweep file: {exc.strerror}") from None
    lines = text.splitlines()
    meta, n = read_header(lines)
    if n >= len(lines):
        raise SweepError(f"{path}: no header line")
    rows = list(csv.reader(lines[n:]))
    return meta, rows[0], rows[1:]

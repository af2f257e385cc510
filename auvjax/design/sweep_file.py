"""The file of a design sweep: the sweep CSV, its rows and the partial files of a run.

The file is written whole or not at all: rows are appended whole (one write per chunk) as
chunks finish to ``<out>.unfinished`` beside it (``<out>.part<p>`` per process), and ``out``
is written whole (atomically) from them at the end, so an earlier ``out`` stays as it was until
the new one replaces it. A resumed sweep reads the unfinished file, the part files and ``out``,
checks that they were written by the same sweep (any ``block``: rows do not depend on it) and
keeps the blocks that are complete. The sweep CSV has ``# key: value`` metadata lines (as the
log format), one header line and one row per variant, sorted by ``variant``::

    variant, <varied columns>, status, <metrics>, <user metrics>, fail_time, reason

``status`` is ``ok`` or ``failed``; a failed variant has empty metric cells, the time of the
failure [s] and the reason (:func:`auvjax.rollouts.status_message`, or ``metric 'NAME' is
NaN`` with no fail time). :mod:`auvjax.design.sweep` is the engine that computes the rows.
"""

from __future__ import annotations

import contextlib
import csv
import glob
import hashlib
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from auvjax import metrics as mt
from auvjax.design.variants import SweepError, Variants
from auvjax.io import OutputError, atomic_write_text, one_line, read_header, read_input
from auvjax.rollouts import NON_FINITE, OK, SINGULAR, THETA_LIMIT_DEG, status_message
from auvjax.runs import PreparedRun
from auvjax.scenarios import Scenario
from auvjax.vehicle import Vehicle
from auvjax.vehicle_file import dump_vehicle

__all__ = [
    "FIXED_COLUMNS",
    "NAN_METRIC",
    "SweepResult",
    "SweepPlan",
    "file_head",
    "read_rows",
    "append_rows",
    "unfinished_path",
    "prepare_files",
    "write_finished",
    "sweep_result",
    "read_sweep",
]

FIXED_COLUMNS = ("variant", "status", "fail_time", "reason")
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
    """A metric cell: 12 significant digits (as log files), NaN as an empty cell, no "-0"."""
    return "" if math.isnan(x) else f"{x + 0.0:.12g}"


def _parse_num(text: str) -> float:
    return math.nan if text == "" else float(text)


def _version() -> str:
    from auvjax import __version__

    return __version__


def file_head(vehicle, scenario, variants, dtype, block: int, names) -> tuple[dict, list]:
    """The ``# key: value`` metadata of a sweep file (what ``--resume`` checks) and its header
    line's columns."""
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
    return meta, header


@dataclass
class SweepPlan:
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
            buf.write(f"# {key}: {one_line(value)}\n")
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


def read_rows(plan: SweepPlan, path: Path) -> dict[int, np.ndarray]:
    """Rows of an existing sweep file, after checking its metadata matches the plan.

    A last line without its newline (an append cut short by a kill) is dropped.

    Returns:
        {variant: record [code, fail_time, metrics...]}.
    """
    try:
        text = read_input(path).decode("utf-8-sig")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read sweep file for --resume: {exc.strerror}") from None
    lines = text.split("\n")[:-1]  # the last piece is "" or an append cut short
    meta, n = read_header(lines)
    if "sweep" not in meta:
        raise SweepError(f"{path}: --resume: not a sweep file (no '# sweep:' line at its top); "
                         "resume the file a sweep wrote, or leave out --resume")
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


def append_rows(path: Path, text: str) -> None:
    """Append whole rows with one write, flushed to disk before the next chunk starts.

    Raises:
        OutputError: naming the file (a full disk, a file-size limit), with the rows of this
            write taken out again, so that the file holds whole rows for ``--resume``.
    """
    if not text:
        return
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    start = os.fstat(fd).st_size
    try:
        data = text.encode("utf-8")
        while data:
            n = os.write(fd, data)
            data = data[n:]
        os.fsync(fd)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, start)
        raise OutputError(f"{path}: cannot append the chunk's rows: {exc.strerror or exc} (the "
                          "rows written before are kept for --resume)") from None
    finally:
        os.close(fd)


def _complete(plan: SweepPlan, recs: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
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


def prepare_files(plan: SweepPlan, out: Path, resume: bool, nproc: int, proc: int):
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
            for i, r in read_rows(plan, src).items():
                recs.setdefault(i, r)
        if out.exists():
            try:
                for i, r in read_rows(plan, out).items():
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


def write_finished(plan: SweepPlan, out: Path, recs, nproc: int, proc: int) -> None:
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


def sweep_result(plan: SweepPlan, recs, wall_s, compile_s, run_s, computed, padded) -> SweepResult:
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


def read_sweep(path: str | os.PathLike) -> tuple[dict[str, str], list[str], list[list[str]]]:
    """A sweep CSV as (metadata, header, rows of cells), for plotting or inspection."""
    path = Path(path)
    try:
        text = read_input(path).decode("utf-8-sig")
    except OSError as exc:
        raise SweepError(f"{path}: cannot read sweep file: {exc.strerror}") from None
    lines = text.splitlines()
    meta, n = read_header(lines)
    if n >= len(lines):
        raise SweepError(f"{path}: no header line")
    rows = list(csv.reader(lines[n:]))
    return meta, rows[0], rows[1:]

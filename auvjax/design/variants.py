"""The variants of a design sweep: a checked table of vehicle variants, and their vehicles.

A :class:`Variants` table sets, per column, one or more vehicle fields by path; each row is one
variant. Varied values: any scalar path of the vehicle (``body.mass``, ``drag.cp_pos[0][2]``,
``thrusters.port.position[2]``), a glob or a comma list that sets every match to the same
value (``thrusters.*.radius``, ``thrusters.port.position[2],thrusters.starboard.position[2]``),
or a whole leaf (``drag.cd`` sets all three). Values are checked against the vehicle-file
rules before anything runs; a varied thruster direction is renormalised to unit length, as
the vehicle reader does. :mod:`auvjax.design.sweep` runs them, :mod:`auvjax.design.sweep_file`
writes and reads their file.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from auvjax.errors import UserError
from auvjax.fields import batch_vehicle, check_values, expand_paths, set_values
from auvjax.io import read_input
from auvjax.textparse import NotANumber, NotFinite, assignment, finite_number
from auvjax.vehicle import Vehicle, VehicleError

__all__ = [
    "SweepError",
    "Variants",
    "field_targets",
    "parse_range",
    "grid",
    "parse_vary",
    "count_vary",
    "table",
    "read_table",
    "normalise_directions",
    "variant_vehicle",
    "block_vehicle",
]


class SweepError(UserError):
    """A sweep that cannot run as asked; the message names the option, file, line or column."""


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
            ends.append(finite_number(p.strip()))
        except NotANumber as exc:
            raise SweepError(f"{where}: {name} {exc}") from None
        except NotFinite:
            raise SweepError(f"{where}: {name} must be finite, got {p.strip()!r}") from None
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
        spec, rng = assignment(item, "--vary", f"FIELD={_RANGE_HELP}", SweepError)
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
        text = read_input(path).decode("utf-8-sig")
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

"""The log CSV's reader (``shared/reference/formats.md``): a file checked into a :class:`Log`.

:func:`read_log` checks everything before any computation, in stages: the file's lines sorted
into metadata, header and rows; the mode and the supply; the header's columns by what they
hold (:mod:`auvjax.logchannels`' vocabulary) and what the mode needs of them; every cell a
finite number or empty; the times strictly increasing; some measured channel with samples. A
bad log raises :class:`auvjax.logfile.LogError` naming the file, the line and the column;
what the fit will ignore or assume becomes the log's notes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvjax.io import HUGE, header_entry, read_input
from auvjax.logchannels import BODY_CHANNELS, INDEXED_COLUMN, MODES, measured_channels
from auvjax.logfile import Log, LogError
from auvjax.vehicle import Vehicle

__all__ = ["read_log"]


def _parse_cell(text: str, path, line: int, column: str) -> float:
    s = text.strip()
    if not s:
        return math.nan
    try:
        value = float(s)
    except ValueError:
        raise LogError(path, line, column, f"cannot parse {s!r} as a number") from None
    if not math.isfinite(value):  # nan included: a missing sample is an empty cell
        raise LogError(
            path, line, column, f"non-finite value {s!r} (leave the cell empty for no sample)"
        )
    if abs(value) > HUGE:
        raise LogError(path, line, column, f"{s!r} is beyond {HUGE:g} in magnitude (its square "
                       "overflows): is the column in the format's unit?")
    return value


@dataclass
class _Lines:
    """A log file's lines sorted into metadata, the header and the data rows."""

    metadata: dict = field(default_factory=dict)  # key -> value
    meta_line: dict = field(default_factory=dict)  # key -> line number
    header: list | None = None
    header_line: int = 0
    rows: list = field(default_factory=list)  # (line number, cells)


@dataclass
class _Columns:
    """The header's columns by what they hold (thruster indices 0-based)."""

    volts: dict  # thruster -> V<k> column
    inflow: dict  # thruster -> U<k> column
    commands: dict = field(default_factory=dict)  # thruster -> C<k> column
    measured: dict = field(default_factory=dict)  # channel -> column
    other: list = field(default_factory=list)  # columns the fit ignores
    thrusters: tuple = ()  # the thrusters the log drives


def _read_text(path: Path) -> str:
    try:
        return read_input(path).decode("utf-8-sig")
    except OSError as exc:
        raise LogError(path, None, None, f"cannot read log: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise LogError(path, None, None, f"not UTF-8 text: {exc.reason}") from None


def _split_lines(path: Path, text: str) -> _Lines:
    """Metadata (``# key: value`` before the header), the header, the rows; blank lines and
    other comments skipped. A second, different ``mode`` is refused."""
    out = _Lines()
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            entry = header_entry(line)
            if entry is not None and out.header is None:
                key, value = entry
                if key in out.metadata and key == "mode" and out.metadata[key] != value:
                    raise LogError(
                        path, lineno, None, f"mode given twice ({out.metadata[key]!r}, {value!r})"
                    )
                out.metadata[key] = value
                out.meta_line[key] = lineno
            continue
        if out.header is None:
            out.header = [c.strip() for c in raw.split(",")]
            out.header_line = lineno
        else:
            out.rows.append((lineno, raw.split(",")))
    if out.header is None:
        raise LogError(path, None, None, "no header line (expected t,V1,...)")
    return out


def _check_mode(path: Path, lines: _Lines, notes: list[str]) -> str:
    mode = lines.metadata.get("mode", "free").strip().lower()
    if "mode" not in lines.metadata:
        notes.append("no '# mode:' line: assumed free")
    if mode not in MODES:
        raise LogError(
            path, lines.meta_line.get("mode"), None,
            f"unknown mode {lines.metadata['mode']!r} (expected one of: {', '.join(MODES)})",
        )
    return mode


def _check_supply(path: Path, lines: _Lines) -> None:
    """A ``# supply:`` line, where given, is a positive number of volts."""
    if "supply" not in lines.metadata:
        return
    text = lines.metadata["supply"].strip()
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value < 1e4):
        raise LogError(path, lines.meta_line["supply"], None,
                       f"supply: expected the battery voltage in volts (> 0), got {text!r}")


def _check_header(path: Path, header: list[str], header_line: int) -> None:
    """Every column named, once; a ``t`` column."""
    for j, name in enumerate(header):
        if not name:
            raise LogError(path, header_line, f"#{j + 1}", "empty column name in the header")
        if header.index(name) != j:
            raise LogError(path, header_line, name, "column given twice")
    if "t" not in header:
        raise LogError(path, header_line, "t", "no time column 't'")


def _classify_columns(path: Path, header: list[str], header_line: int, n: int,
                      vname: str) -> _Columns:
    """Voltages, inflows, measured channels and the rest; a thruster number the vehicle does
    not have is refused."""
    cols = _Columns({}, {})
    for name in header:
        if name == "t":
            continue
        m = INDEXED_COLUMN.fullmatch(name)
        if m:
            kind, k = m.group(1), int(m.group(2)) - 1
            if not 0 <= k < n:
                raise LogError(path, header_line, name, f"no thruster {k + 1}: {vname} has {n}")
            if kind == "V":
                cols.volts[k] = name
            elif kind == "C":
                cols.commands[k] = name
            elif kind == "U":
                cols.inflow[k] = name
            else:
                cols.measured[name] = name
        elif name in BODY_CHANNELS:
            cols.measured[name] = name
        else:
            cols.other.append(name)
    return cols


def _check_free_columns(path: Path, cols: _Columns, header_line: int, n: int, vname: str,
                        notes: list[str]) -> None:
    """A voltage or a command for every thruster (not both); inflow columns are ignored
    (noted)."""
    for k in range(n):
        if k in cols.volts and k in cols.commands:
            raise LogError(path, header_line, f"C{k + 1}", f"thruster {k + 1} has both a "
                           f"voltage (V{k + 1}) and a pulse-width command (C{k + 1}) column")
        if k not in cols.volts and k not in cols.commands:
            raise LogError(
                path, header_line, f"V{k + 1}",
                f"missing: a free-mode log needs a voltage (V{k + 1}) or pulse-width command "
                f"(C{k + 1}) column for each of the {n} thrusters of the {vname}",
            )
    cols.thrusters = tuple(range(n))
    for _k, name in cols.inflow.items():
        cols.other.append(name)
        notes.append(f"{name}: inflow columns are bench inputs; ignored in free mode")
    cols.inflow = {}


def _check_bench_columns(path: Path, cols: _Columns, header_line: int,
                         notes: list[str]) -> None:
    """The V<k> columns say which thrusters are on the bench; inflows and thruster channels
    only of those; body channels are ignored (noted)."""
    if cols.commands:
        k = min(cols.commands)
        raise LogError(path, header_line, f"C{k + 1}", "pulse-width commands in a bench log: "
                       "give the voltages (V<k>), or fit bench sheets with auvjax thruster fit")
    if not cols.volts:
        raise LogError(
            path, header_line, None,
            "bench log drives no thruster: no V<k> column says which are on the bench",
        )
    cols.thrusters = tuple(sorted(cols.volts))
    for k, name in cols.inflow.items():
        if k not in cols.volts:
            raise LogError(path, header_line, name, f"inflow for thruster {k + 1}, which "
                           f"is not on the bench (no V{k + 1} column)")
    for name in list(cols.measured):
        if name in BODY_CHANNELS:
            del cols.measured[name]
            cols.other.append(name)
            notes.append(f"{name}: the vehicle is held in bench mode; column ignored")
        else:
            k = int(INDEXED_COLUMN.fullmatch(name).group(2)) - 1
            if k not in cols.volts:
                raise LogError(path, header_line, name, f"thruster {k + 1} is not on the "
                               f"bench (no V{k + 1} column)")


def _parse_rows(path: Path, lines: _Lines, cols: _Columns):
    """(numeric columns {name: (K,)}, other columns {name: [text]}, line numbers (K,)): every
    row as long as the header, every numeric cell a finite number or empty."""
    header = lines.header
    if not lines.rows:
        raise LogError(path, lines.header_line, None, "no data rows after the header")
    ncol = len(header)
    index = {name: j for j, name in enumerate(header)}
    numeric = ["t", *cols.volts.values(), *cols.commands.values(), *cols.inflow.values(),
               *cols.measured]
    data = {name: np.empty(len(lines.rows)) for name in numeric}
    other = {name: [] for name in cols.other}
    line_numbers = np.empty(len(lines.rows), dtype=np.int64)
    for r, (lineno, cells) in enumerate(lines.rows):
        if len(cells) != ncol:
            raise LogError(
                path, lineno, None, f"ragged row: {len(cells)} cells, the header has {ncol}"
            )
        line_numbers[r] = lineno
        for name in numeric:
            data[name][r] = _parse_cell(cells[index[name]], path, lineno, name)
        for name in cols.other:
            other[name].append(cells[index[name]].strip())
    return data, other, line_numbers


def _check_times(path: Path, t: np.ndarray, line_numbers: np.ndarray) -> None:
    """A time on every row, strictly increasing."""
    missing = np.isnan(t)
    if missing.any():
        r = int(np.argmax(missing))
        raise LogError(path, int(line_numbers[r]), "t", "missing time (every row needs t)")
    bad = np.diff(t) <= 0
    if bad.any():
        r = int(np.argmax(bad)) + 1
        raise LogError(
            path, int(line_numbers[r]), "t",
            f"time {t[r]:g} s is not after the previous row's {t[r - 1]:g} s "
            f"(line {int(line_numbers[r - 1])}): t must be strictly increasing",
        )


def _time_resolution(t: np.ndarray) -> list[str]:
    """Notes on the time column: rows further apart than 1 s or closer than 0.5 ms (a column in
    milliseconds, microseconds or hours), and times so large that float64 resolves them
    coarsely against their interval (from 1e12 s, to 1.2e-4 s); the fit reads them as they
    are."""
    if t.size < 2:
        return []
    ulp = float(np.spacing(np.max(np.abs(t[[0, -1]]))))
    step = float(np.median(np.diff(t)))
    notes = []
    if not 5e-4 <= step <= 1.0:  # a vehicle's log has rows every 0.5 ms to 1 s
        notes.append(f"t: the rows are {step:.3g} s apart (median), {t.size:,} rows over "
                     f"{t[-1] - t[0]:.4g} s: is the time column in seconds?")
    if ulp > 1e-4 * step:
        notes.append(f"t: times from {t[0]:.6g} s are resolved only to {ulp:.2g} s in float64, "
                     f"{100 * ulp / step:.2g}% of the sample interval {step:.2g} s; subtract the "
                     "first time in the file")
    return notes


def _measured_samples(path: Path, data: dict, cols: _Columns, mode: str, header_line: int,
                      notes: list[str]) -> dict:
    """The measured channels with samples; every input column must have some, and at least
    one channel."""
    for name in [*cols.volts.values(), *cols.commands.values(), *cols.inflow.values()]:
        if np.all(np.isnan(data[name])):
            raise LogError(path, header_line, name, "input column has no samples")
    channels = {}
    for name in cols.measured:
        if np.all(np.isnan(data[name])):
            notes.append(f"{name}: no samples; not used")
        else:
            channels[name] = data[name]
    if not channels:
        expected = ", ".join(measured_channels(mode, cols.thrusters))
        raise LogError(
            path, header_line, None,
            f"no measured channel with samples: a {mode}-mode log needs at least one of {expected}",
        )
    return channels



def read_log(path: str | os.PathLike, vehicle: Vehicle | int) -> Log:
    """Read and check a log CSV against a vehicle (or its number of thrusters).

    Args:
        path: the CSV file.
        vehicle: the vehicle the log is for, or its thruster count n.

    Returns:
        The :class:`Log`.

    Raises:
        LogError: unreadable file; unknown mode; bad, duplicate or missing columns (``t``;
            in free mode every ``V1..Vn``; in bench mode at least one ``V<k>``); a ragged row;
            an unparsable or non-finite cell; a missing or non-increasing time; an input
            column without samples; no measured channel at all. The message names the file,
            line and column.
    """
    n = vehicle if isinstance(vehicle, int) else vehicle.n_thrusters
    vname = "vehicle" if isinstance(vehicle, int) else f"vehicle {vehicle.name!r}"
    path = Path(path)
    lines = _split_lines(path, _read_text(path))
    notes: list[str] = []
    mode = _check_mode(path, lines, notes)
    _check_supply(path, lines)
    _check_header(path, lines.header, lines.header_line)
    cols = _classify_columns(path, lines.header, lines.header_line, n, vname)
    if mode == "free":
        _check_free_columns(path, cols, lines.header_line, n, vname, notes)
    else:
        _check_bench_columns(path, cols, lines.header_line, notes)
    explained = {note.split(":", 1)[0] for note in notes}
    for name in cols.other:
        if name not in explained:
            notes.append(f"{name}: not a channel the fit uses; ignored")

    data, other, line_numbers = _parse_rows(path, lines, cols)
    _check_times(path, data["t"], line_numbers)
    notes += _time_resolution(data["t"])
    channels = _measured_samples(path, data, cols, mode, lines.header_line, notes)
    return Log(
        path=str(path),
        mode=mode,
        metadata=lines.metadata,
        t=data["t"],
        thrusters=cols.thrusters,
        volts={k: data[name] for k, name in cols.volts.items()},
        commands={k: data[name] for k, name in cols.commands.items()},
        inflow={k: data[name] for k, name in cols.inflow.items()},
        channels=channels,
        other=other,
        notes=tuple(notes),
        lines=line_numbers,
    )

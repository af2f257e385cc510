"""The log CSV (``shared/reference/formats.md``), read and write: tank, bench and simulated runs.

A log is ``# key: value`` metadata lines, one header line, then one row per sample. ``t`` is
required and strictly increasing; ``V1 .. Vn`` are the thruster voltages (inputs, linear between
their samples) or, for a thruster driven through an ESC, ``C<k>`` its pulse-width command [us],
held from each sample until the next (zero-order hold: an autopilot's or ROS node's command
messages); the measured channels are any subset of

    x y z phi theta psi u v w p q r        (free mode: NED position, Bryant angles, body
                                            velocity and rates: a gyro measures p q r)
    ax ay az depth                        (free mode: an accelerometer's specific force
                                            [m/s^2] at its mounting point, a pressure sensor's
                                            depth [m] at its own; see ``[instruments]``)
    Omega<k> Ua<k> thrust<k> current<k>   (per thruster, k 1-based)

Metadata the fit reads: ``mode``, ``supply`` (the battery voltage [V] behind the ``C<k>``
commands, else the vehicle file's ``supply``); ``t0`` (the source's absolute time of t = 0,
unix seconds: written by ``auvjax import``) is kept, not used.

An empty cell is a missing sample (sensors run at different rates), stored as NaN; only an empty
cell is (a ``nan`` or ``inf`` text is refused, as any other non-number). ``# mode:``
is ``free`` (the default when absent) or ``bench``. In bench mode the ``V<k>`` columns present
say which thrusters are on the bench and ``U<k>`` gives thruster k's inflow (0 where the column
is absent); the vehicle is held, so body channels are kept but ignored. Any other column is kept
(as text) and ignored by the fit.

This module owns the format: the channel vocabulary and units (:data:`BODY_CHANNELS`,
:data:`THRUSTER_CHANNELS`, :func:`channel_unit`), the columns a simulated log is written with
(:func:`log_columns`), the writer (:func:`format_log`, :func:`write_log`: atomic, through
:mod:`auvjax.io`) and the reader (:func:`read_log`). The reader checks everything before any
computation; a bad log raises :class:`LogError` naming the file, the line and the column.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvjax.errors import UserError
from auvjax.inputs import VoltageProfile
from auvjax.io import HUGE, atomic_write_text, header_entry, one_line, read_input
from auvjax.stand import BenchInputs
from auvjax.vehicle import Vehicle

__all__ = [
    "Log",
    "LogError",
    "read_log",
    "format_log",
    "write_log",
    "log_columns",
    "bench_log_columns",
    "LOG_COLUMNS",
    "MODES",
    "BODY_CHANNELS",
    "THRUSTER_CHANNELS",
    "channel_unit",
    "measured_channels",
    "noise_differences",
    "third_differences",
    "log_warnings",
]

MODES = ("free", "bench")
POSE_CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
INSTRUMENT_CHANNELS = ("ax", "ay", "az", "depth")
BODY_CHANNELS = POSE_CHANNELS + INSTRUMENT_CHANNELS
THRUSTER_CHANNELS = ("Omega", "Ua", "thrust", "current")
_UNITS = {
    "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
    "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2", "depth": "m",
    "Omega": "rad/s", "Ua": "m/s", "thrust": "N", "current": "A", "V": "V", "U": "m/s",
    "C": "us",
}
_INDEXED = re.compile(r"(V|U|C|Omega|Ua|thrust|current)(\d+)")
# A held command switches within this many seconds of its sample time in the linear profile
# that carries it (:meth:`Log.input_profile`): far below any step, so a stage reads either
# the old or the new command, as a zero-order hold.
HOLD_EDGE_S = 1e-9


def channel_unit(name: str) -> str:
    """The SI unit of a log column (``z`` -> ``m``, ``current2`` -> ``A``)."""
    m = _INDEXED.fullmatch(name)
    return _UNITS.get(m.group(1) if m else name, "")


def measured_channels(mode: str, thrusters) -> list[str]:
    """The channels a log of this mode may measure, for the given thruster indices (0-based)."""
    out = list(BODY_CHANNELS) if mode == "free" else []
    for k in thrusters:
        out += [f"{c}{k + 1}" for c in THRUSTER_CHANNELS]
    return out


def log_columns(n: int) -> list[str]:
    """The columns of a free-mode log for n thrusters, in the order written: formats.md's
    (``auvjax simulate`` writes these; the instrument channels only where asked for)."""
    cols = ["t", *[f"V{k}" for k in range(1, n + 1)], *POSE_CHANNELS]
    for name in THRUSTER_CHANNELS:
        cols += [f"{name}{k}" for k in range(1, n + 1)]
    return cols


LOG_COLUMNS = log_columns(3)


def bench_log_columns(thrusters: Sequence[int]) -> list[str]:
    """The columns of a bench-mode log of these thrusters (0-based), in the order written:
    ``t``, the voltages, the inflows, then each measured channel thruster by thruster."""
    ks = [k + 1 for k in thrusters]
    cols = ["t", *[f"V{k}" for k in ks], *[f"U{k}" for k in ks]]
    for name in THRUSTER_CHANNELS:
        cols += [f"{name}{k}" for k in ks]
    return cols


# ---------------------------------------------------------------------------------------------
# Writing.


def _cell(x: float) -> str:
    if isinstance(x, float) and math.isnan(x):
        return ""
    if math.isinf(x):
        raise ValueError(f"an infinite value ({x}) in a log column: a log never holds one")
    return "0" if x == 0 else f"{x:.12g}"  # (no "-0")


def format_log(
    columns: Mapping[str, Sequence[float]],
    metadata: Mapping[str, str] | None = None,
    order: Sequence[str] | None = None,
) -> str:
    """A log CSV as text: ``# key: value`` lines, a header, one row per sample.

    Args:
        columns: name -> values, all the same length; NaN is written as an empty cell
            (a missing sample).
        metadata: written first, in order (``vehicle``, ``mode``, ...).
        order: the columns to write, in order (default: the mapping's order).
    """
    names = list(order) if order is not None else list(columns)
    arrays = [np.asarray(columns[c], dtype=np.float64) for c in names]
    lengths = {a.shape for a in arrays}
    if len(lengths) != 1 or len(next(iter(lengths))) != 1:
        raise ValueError(f"log columns differ in shape: {sorted(lengths)}")
    buf = io.StringIO()
    for k, v in (metadata or {}).items():
        buf.write(f"# {k}: {one_line(v)}\n")
    buf.write(",".join(names) + "\n")
    table = np.stack(arrays, axis=1)
    for row in table:
        buf.write(",".join(_cell(float(x)) for x in row) + "\n")
    return buf.getvalue()


def write_log(path, columns, metadata=None, order=None) -> None:
    """Write a log CSV atomically (see :func:`format_log`)."""
    atomic_write_text(path, format_log(columns, metadata, order))


# ---------------------------------------------------------------------------------------------
# Reading.


def third_differences(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Third differences of consecutive samples, each scaled to the std of the noise: d / |w|
    with d = sum_j w_j y_j over four consecutive samples and w the third divided difference's
    weights (1 / prod_(k != j) (t_j - t_k): d annihilates any quadratic), so that white noise
    of std s gives values of std s whatever the spacing (even spacing: w ~ [-1, 3, -3, 1],
    |w| = sqrt(20)). Only quadruples whose intervals differ by less than 1.5x count (a
    dropout's gap would let the signal's own curvature in)."""
    if t.size < 4:
        return np.zeros(0)
    h = np.diff(t)
    hh = np.stack([h[:-2], h[1:-1], h[2:]])
    ok = hh.max(axis=0) <= 1.5 * hh.min(axis=0)
    T = np.stack([t[i:t.size - 3 + i] for i in range(4)])  # (4, m)
    Y = np.stack([y[i:y.size - 3 + i] for i in range(4)])
    w = np.ones_like(T)
    for j in range(4):
        for k in range(4):
            if j != k:
                w[j] /= T[j] - T[k]
    d = np.sum(w * Y, axis=0) / np.sqrt(np.sum(w * w, axis=0))
    return d[ok]


def noise_differences(log: Log, channel: str) -> int:
    """How many third differences of consecutive, near-evenly spaced samples a channel has
    (:func:`third_differences`): what estimating its noise from the data rests on
    (identification.noise.noise_from_data)."""
    if channel not in log.channels:
        return 0
    t, y = log.samples(channel)
    return int(third_differences(t, y).size)


class LogError(UserError):
    """A log that cannot be used. The message reads ``FILE:LINE: column 'C': what is wrong``.

    Attributes:
        path: the file; line: 1-based line number (None for the whole file);
        column: the column name (None when no single column is at fault).
    """

    def __init__(self, path, line: int | None, column: str | None, message: str):
        where = f"{path}:{line}" if line is not None else f"{path}"
        col = f" column {column!r}:" if column is not None else ""
        super().__init__(f"{where}:{col} {message}")
        self.path = str(path)
        self.line = line
        self.column = column
@dataclass(frozen=True)
class Log:
    """One parsed log.

    Attributes:
        path: file name (for messages and reports).
        mode: ``free`` or ``bench``.
        metadata: the ``# key: value`` lines.
        t: sample times [s], shape (K,), strictly increasing.
        thrusters: the thrusters the log drives, 0-based (all of the vehicle's in free mode,
            the bench set in bench mode), in increasing order.
        volts: {thruster index: V samples (K,)} with NaN where missing.
        commands: {thruster index: C samples (K,)} (pulse widths [us], held until the next
            sample; NaN where no new command): the ESC-driven thrusters. In free mode every
            thruster is in exactly one of ``volts`` and ``commands``.
        inflow: {thruster index: U samples (K,)} (bench mode; NaN missing; absent column
            means 0 inflow and has no entry).
        channels: {measured channel: samples (K,)} with NaN where missing; only channels with
            at least one sample.
        other: {column: raw text cells} of columns the fit ignores.
        notes: remarks for the user (ignored columns, assumed mode, empty channels).
        lines: the file line number of each row, shape (K,).
    """

    path: str
    mode: str
    metadata: dict
    t: np.ndarray
    thrusters: tuple
    volts: dict
    inflow: dict
    channels: dict
    other: dict = field(default_factory=dict)
    commands: dict = field(default_factory=dict)
    notes: tuple = ()
    lines: np.ndarray | None = None

    @property
    def name(self) -> str:
        """Short label: the file stem."""
        return Path(self.path).stem

    @property
    def t0(self) -> float:
        return float(self.t[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def samples(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of the non-missing samples of a measured channel."""
        y = self.channels[channel]
        ok = ~np.isnan(y)
        return self.t[ok], y[ok]

    def _input_grid(self, columns: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Columns sampled at different rows, each made linear between its own samples,
        on the union of their sample times: (times (K',), values (K', len(columns)))."""
        have = np.zeros(self.t.shape, bool)
        for c in columns:
            have |= ~np.isnan(c)
        times = self.t[have]
        vals = []
        for c in columns:
            ok = ~np.isnan(c)
            vals.append(np.interp(times, self.t[ok], c[ok]))
        return times, np.stack(vals, axis=1)

    def voltage_profile(self, n_thrusters: int) -> VoltageProfile:
        """The logged voltages of a free-mode log as a :class:`VoltageProfile` (n columns).

        Raises:
            LogError: the log drives a thruster by pulse-width commands (see
                :meth:`input_profile`)."""
        if self.commands:
            k = min(self.commands)
            raise LogError(self.path, None, f"C{k + 1}", "pulse-width commands: the voltages "
                           "need the ESC and supply (Log.input_profile)")
        cols = [self.volts[k] for k in range(n_thrusters)]
        times, v = self._input_grid(cols)
        return VoltageProfile.sampled(times, v)

    def until(self, t_end: float) -> Log:
        """The log's rows up to ``t_end`` [s] (inclusive): what a prediction from its first
        seconds may use. Input columns keep their samples; a command held from before
        ``t_end`` stays in force in the shorter log (it holds past its last sample)."""
        keep = self.t <= t_end + 1e-12
        if not keep.any():
            raise LogError(self.path, None, "t", f"no rows up to t = {t_end:g} s")

        def cut(d):
            return {k: v[keep] for k, v in d.items()}

        channels = {c: y for c, y in cut(self.channels).items() if not np.all(np.isnan(y))}
        other = {c: [x for x, k in zip(v, keep, strict=True) if k] for c, v in self.other.items()}
        return Log(path=self.path, mode=self.mode, metadata=dict(self.metadata), t=self.t[keep],
                   thrusters=self.thrusters, volts=cut(self.volts), inflow=cut(self.inflow),
                   channels=channels, other=other, commands=cut(self.commands), notes=self.notes,
                   lines=None if self.lines is None else self.lines[keep])

    def without(self, channels) -> Log:
        """The log with these measured channels left out (kept among the ignored columns'
        names in ``notes``); a name it does not measure is a LogError naming it."""
        missing = [c for c in channels if c not in self.channels]
        if missing:
            raise LogError(self.path, None, missing[0], "not a measured channel of this log")
        keep = {c: y for c, y in self.channels.items() if c not in channels}
        if not keep:
            raise LogError(self.path, None, None, "no measured channel would be left")
        notes = self.notes + tuple(f"{c}: left out of the fit (asked)" for c in channels)
        return dataclasses.replace(self, channels=keep, notes=notes)

    @property
    def supply(self) -> float | None:
        """The ``# supply:`` metadata [V], or None."""
        text = self.metadata.get("supply")
        return None if text is None else float(text)

    def input_profile(self, n_thrusters: int) -> tuple[VoltageProfile, tuple]:
        """The inputs of a free-mode log, thruster by thruster: (profile of n columns, which
        columns are pulse-width commands).

        A voltage column is linear between its samples; a command column is held from each
        sample to the next, carried in the linear profile by a switch within
        :data:`HOLD_EDGE_S` of the new sample (before its first sample the first value
        holds). The pulse widths become voltages through each thruster's ESC
        (:mod:`auvjax.esc`) where the model is run, so that the supply and the ESC's keys stay
        differentiable."""
        held = tuple(k in self.commands for k in range(n_thrusters))
        cols = [self.commands[k] if held[k] else self.volts[k] for k in range(n_thrusters)]
        have = np.zeros(self.t.shape, bool)
        for c in cols:
            have |= ~np.isnan(c)
        times = self.t[have]
        edges = np.zeros(times.shape, bool)
        for c, h in zip(cols, held, strict=True):
            if h:
                edges |= ~np.isnan(c[have])
        before = times[edges][1:] - HOLD_EDGE_S  # a point just before each later switch
        grid = np.union1d(times, before[before > times[0]])
        vals = []
        for c, h in zip(cols, held, strict=True):
            ok = ~np.isnan(c)
            if h:
                idx = np.searchsorted(self.t[ok], grid, side="right") - 1
                vals.append(c[ok][np.maximum(idx, 0)])
            else:
                vals.append(np.interp(grid, self.t[ok], c[ok]))
        return VoltageProfile.sampled(grid, np.stack(vals, axis=1)), held

    def bench_inputs(self) -> BenchInputs:
        """The bench thrusters' voltages and inflows (0 where no U column) as BenchInputs."""
        cols = [self.volts[k] for k in self.thrusters]
        cols += [self.inflow.get(k, np.zeros_like(self.t)) for k in self.thrusters]
        times, u = self._input_grid(cols)
        m = len(self.thrusters)
        return BenchInputs.sampled(times, u[:, :m], u[:, m:])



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
        m = _INDEXED.fullmatch(name)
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
            k = int(_INDEXED.fullmatch(name).group(2)) - 1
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


def log_warnings(log: Log, vehicle_name: str | None = None) -> list[str]:
    """What a command should tell the user about a log it reads: its notes, one line per kind
    (``x, y, z: the vehicle is held in bench mode; column ignored``), and a ``# vehicle:`` line
    that names another vehicle than the one it is read for."""
    groups: dict[str, list[str]] = {}
    for note in log.notes:
        name, _, text = note.partition(": ")
        if text and " " not in name:
            groups.setdefault(text, []).append(name)
        else:
            groups.setdefault(note, [])
    out = [f"{', '.join(names)}: {text}" if names else text for text, names in groups.items()]
    logged = str(log.metadata.get("vehicle", "")).strip()
    if vehicle_name and logged and logged.lower() != vehicle_name.strip().lower():
        out.append(f"logged with vehicle {logged!r}, read for {vehicle_name!r}")
    return out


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

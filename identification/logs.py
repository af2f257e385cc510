"""Log CSV reader (``shared/reference/formats.md``): tank, bench and simulated runs alike.

A log is ``# key: value`` metadata lines, one header line, then one row per sample. ``t`` is
required and strictly increasing; ``V1 .. Vn`` are the thruster voltages (inputs, linear between
their samples); the measured channels are any subset of

    x y z phi theta psi u v w p q r        (free mode: NED position, Bryant angles, body
                                            velocity and rates)
    Omega<k> Ua<k> thrust<k> current<k>   (per thruster, k 1-based)

An empty cell is a missing sample (sensors run at different rates), stored as NaN; only an empty
cell is (a ``nan`` or ``inf`` text is refused, as any other non-number). ``# mode:``
is ``free`` (the default when absent) or ``bench``. In bench mode the ``V<k>`` columns present
say which thrusters are on the bench and ``U<k>`` gives thruster k's inflow (0 where the column
is absent); the vehicle is held, so body channels are kept but ignored. Any other column is kept
(as text) and ignored by the fit.

Everything is checked here, before any computation; a bad log raises :class:`LogError` naming
the file, the line and the column.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvjax.stand import BenchInputs
from auvjax.errors import UserError
from auvjax.inputs import VoltageProfile
from auvjax.io import header_entry
from auvjax.vehicle import Vehicle

__all__ = [
    "Log",
    "LogError",
    "read_log",
    "MODES",
    "BODY_CHANNELS",
    "THRUSTER_CHANNELS",
    "channel_unit",
    "measured_channels",
    "noise_differences",
]

MODES = ("free", "bench")
BODY_CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
THRUSTER_CHANNELS = ("Omega", "Ua", "thrust", "current")
_UNITS = {
    "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
    "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "Omega": "rad/s", "Ua": "m/s", "thrust": "N", "current": "A", "V": "V", "U": "m/s",
}
_INDEXED = re.compile(r"(V|U|Omega|Ua|thrust|current)(\d+)")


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


def noise_differences(log: Log, channel: str) -> int:
    """How many third differences of consecutive, evenly spaced samples a channel has: what
    estimating its noise from the data rests on (identification.fit.noise_from_data)."""
    if channel not in log.channels:
        return 0
    t, _ = log.samples(channel)
    if t.size < 4:
        return 0
    h = np.diff(t)
    even = (np.abs(h[:-2] - h[1:-1]) <= 1e-6 * h[1:-1]) & (
        np.abs(h[2:] - h[1:-1]) <= 1e-6 * h[1:-1]
    )
    return int(np.count_nonzero(even))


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
        """The logged voltages of a free-mode log as a :class:`VoltageProfile` (n columns)."""
        cols = [self.volts[k] for k in range(n_thrusters)]
        times, v = self._input_grid(cols)
        return VoltageProfile.sampled(times, v)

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
    return value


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
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LogError(path, None, None, f"cannot read log: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise LogError(path, None, None, f"not UTF-8 text: {exc.reason}") from None

    metadata: dict[str, str] = {}
    meta_line: dict[str, int] = {}
    header: list[str] | None = None
    header_line = 0
    rows: list[tuple[int, list[str]]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            entry = header_entry(line)
            if entry is not None and header is None:
                key, value = entry
                if key in metadata and key == "mode" and metadata[key] != value:
                    raise LogError(
                        path, lineno, None, f"mode given twice ({metadata[key]!r}, {value!r})"
                    )
                metadata[key] = value
                meta_line[key] = lineno
            continue
        if header is None:
            header = [c.strip() for c in raw.split(",")]
            header_line = lineno
        else:
            rows.append((lineno, raw.split(",")))
    if header is None:
        raise LogError(path, None, None, "no header line (expected t,V1,...)")

    mode = metadata.get("mode", "free").strip().lower()
    notes: list[str] = []
    if "mode" not in metadata:
        notes.append("no '# mode:' line: assumed free")
    if mode not in MODES:
        raise LogError(
            path, meta_line.get("mode"), None,
            f"unknown mode {metadata['mode']!r} (expected one of: {', '.join(MODES)})",
        )

    # Columns: names, duplicates, classification.
    for j, name in enumerate(header):
        if not name:
            raise LogError(path, header_line, f"#{j + 1}", "empty column name in the header")
        if header.index(name) != j:
            raise LogError(path, header_line, name, "column given twice")
    if "t" not in header:
        raise LogError(path, header_line, "t", "no time column 't'")
    volt_cols: dict[int, str] = {}
    inflow_cols: dict[int, str] = {}
    meas_cols: dict[str, str] = {}
    other_cols: list[str] = []
    for name in header:
        if name == "t":
            continue
        m = _INDEXED.fullmatch(name)
        if m:
            kind, k = m.group(1), int(m.group(2)) - 1
            if not 0 <= k < n:
                raise LogError(path, header_line, name, f"no thruster {k + 1}: {vname} has {n}")
            if kind == "V":
                volt_cols[k] = name
            elif kind == "U":
                inflow_cols[k] = name
            else:
                meas_cols[name] = name
        elif name in BODY_CHANNELS:
            meas_cols[name] = name
        else:
            other_cols.append(name)

    if mode == "free":
        for k in range(n):
            if k not in volt_cols:
                raise LogError(
                    path, header_line, f"V{k + 1}",
                    f"missing: a free-mode log needs a voltage column for each of the "
                    f"{n} thrusters of the {vname}",
                )
        thrusters = tuple(range(n))
        for _k, name in inflow_cols.items():
            other_cols.append(name)
            notes.append(f"{name}: inflow columns are bench inputs; ignored in free mode")
        inflow_cols = {}
    else:
        if not volt_cols:
            raise LogError(
                path, header_line, None,
                "bench log drives no thruster: no V<k> column says which are on the bench",
            )
        thrusters = tuple(sorted(volt_cols))
        for k, name in inflow_cols.items():
            if k not in volt_cols:
                raise LogError(path, header_line, name, f"inflow for thruster {k + 1}, which "
                               f"is not on the bench (no V{k + 1} column)")
        for name in list(meas_cols):
            if name in BODY_CHANNELS:
                del meas_cols[name]
                other_cols.append(name)
                notes.append(f"{name}: the vehicle is held in bench mode; column ignored")
            else:
                k = int(_INDEXED.fullmatch(name).group(2)) - 1
                if k not in volt_cols:
                    raise LogError(path, header_line, name, f"thruster {k + 1} is not on the "
                                   f"bench (no V{k + 1} column)")
    explained = {note.split(":", 1)[0] for note in notes}
    for name in other_cols:
        if name not in explained:
            notes.append(f"{name}: not a channel the fit uses; ignored")

    # Rows.
    if not rows:
        raise LogError(path, header_line, None, "no data rows after the header")
    ncol = len(header)
    index = {name: j for j, name in enumerate(header)}
    numeric = ["t", *volt_cols.values(), *inflow_cols.values(), *meas_cols]
    data = {name: np.empty(len(rows)) for name in numeric}
    other = {name: [] for name in other_cols}
    lines = np.empty(len(rows), dtype=np.int64)
    for r, (lineno, cells) in enumerate(rows):
        if len(cells) != ncol:
            raise LogError(
                path, lineno, None, f"ragged row: {len(cells)} cells, the header has {ncol}"
            )
        lines[r] = lineno
        for name in numeric:
            data[name][r] = _parse_cell(cells[index[name]], path, lineno, name)
        for name in other_cols:
            other[name].append(cells[index[name]].strip())
    t = data["t"]
    missing = np.isnan(t)
    if missing.any():
        r = int(np.argmax(missing))
        raise LogError(path, int(lines[r]), "t", "missing time (every row needs t)")
    bad = np.diff(t) <= 0
    if bad.any():
        r = int(np.argmax(bad)) + 1
        raise LogError(
            path, int(lines[r]), "t",
            f"time {t[r]:g} s is not after the previous row's {t[r - 1]:g} s "
            f"(line {int(lines[r - 1])}): t must be strictly increasing",
        )
    for name in [*volt_cols.values(), *inflow_cols.values()]:
        if np.all(np.isnan(data[name])):
            raise LogError(path, header_line, name, "input column has no samples")

    channels = {}
    for name in meas_cols:
        if np.all(np.isnan(data[name])):
            notes.append(f"{name}: no samples; not used")
        else:
            channels[name] = data[name]
    if not channels:
        expected = ", ".join(measured_channels(mode, thrusters))
        raise LogError(
            path, header_line, None,
            f"no measured channel with samples: a {mode}-mode log needs at least one of {expected}",
        )
    return Log(
        path=str(path),
        mode=mode,
        metadata=metadata,
        t=t,
        thrusters=thrusters,
        volts={k: data[name] for k, name in volt_cols.items()},
        inflow={k: data[name] for k, name in inflow_cols.items()},
        channels=channels,
        other=other,
        notes=tuple(notes),
        lines=lines,
    )

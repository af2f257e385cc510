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

This module owns one parsed log: :class:`Log` (its inputs as profiles, cut by time or by
channel), :class:`LogError` (a bad log, naming the file, the line and the column), the noise
differences its channels give (:func:`third_differences`, :func:`noise_differences`) and what
a command tells the user about it (:func:`log_warnings`). The format's pieces live beside it:
the channel vocabulary and columns in :mod:`auvjax.logchannels`, the writer in
:mod:`auvjax.logwriter`, the reader (:func:`auvjax.logreader.read_log`, which checks everything
before any computation) in :mod:`auvjax.logreader`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvjax.errors import UserError
from auvjax.inputs import VoltageProfile
from auvjax.stand import BenchInputs

__all__ = [
    "Log",
    "LogError",
    "HOLD_EDGE_S",
    "noise_differences",
    "third_differences",
    "log_warnings",
]

# A held command switches within this many seconds of its sample time in the linear profile
# that carries it (:meth:`Log.input_profile`): far below any step, so a stage reads either
# the old or the new command, as a zero-order hold.
HOLD_EDGE_S = 1e-9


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


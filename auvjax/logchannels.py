"""The log CSV's channel vocabulary and columns (``shared/reference/formats.md``).

The names a log's columns may have and their SI units (:data:`BODY_CHANNELS`,
:data:`THRUSTER_CHANNELS`, :func:`channel_unit`; ``<name><k>`` for thruster k, 1-based, as
:data:`INDEXED_COLUMN` parses it), the channels a mode may measure (:func:`measured_channels`)
and the columns a simulated log is written with (:func:`log_columns`,
:func:`bench_log_columns`). The format itself (metadata, missing samples, the modes) is
described in :mod:`auvjax.logfile`; :mod:`auvjax.logwriter` writes it and
:mod:`auvjax.logreader` reads it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

__all__ = [
    "MODES",
    "POSE_CHANNELS",
    "INSTRUMENT_CHANNELS",
    "BODY_CHANNELS",
    "THRUSTER_CHANNELS",
    "INDEXED_COLUMN",
    "channel_unit",
    "measured_channels",
    "log_columns",
    "bench_log_columns",
    "LOG_COLUMNS",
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
# A thruster's column: its kind and its 1-based number (``current2`` -> current, 2).
INDEXED_COLUMN = re.compile(r"(V|U|C|Omega|Ua|thrust|current)(\d+)")


def channel_unit(name: str) -> str:
    """The SI unit of a log column (``z`` -> ``m``, ``current2`` -> ``A``)."""
    m = INDEXED_COLUMN.fullmatch(name)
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


"""The log reader and the channel vocabulary, as the identification layer names them.

The log format, read and write, is owned by :mod:`auvjax.logfile` (the core): this module
re-exports its reader (:func:`read_log`, :class:`Log`, :class:`LogError`) and vocabulary so
that ``identification.logs`` and ``identification.read_log`` keep working.
"""

from auvjax.logfile import (
    BODY_CHANNELS,
    MODES,
    THRUSTER_CHANNELS,
    Log,
    LogError,
    channel_unit,
    measured_channels,
    noise_differences,
    read_log,
)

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

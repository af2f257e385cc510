"""The log reader and the channel vocabulary, as the identification layer names them.

The log format, read and write, is owned by the core (:mod:`auvjax.logchannels`,
:mod:`auvjax.logfile`, :mod:`auvjax.logreader`, :mod:`auvjax.logwriter`): this module
re-exports its reader (:func:`read_log`, :class:`Log`, :class:`LogError`) and vocabulary so
that ``identification.logs`` and ``identification.read_log`` keep working.
"""

from auvjax.logchannels import (
    BODY_CHANNELS,
    MODES,
    THRUSTER_CHANNELS,
    channel_unit,
    measured_channels,
)
from auvjax.logfile import Log, LogError, noise_differences
from auvjax.logreader import read_log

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

"""The log CSV's writer (``shared/reference/formats.md``): simulated and imported runs.

:func:`format_log` gives a log as text (``# key: value`` metadata, a header, one row per
sample; NaN written as an empty cell, a missing sample); :func:`write_log` writes it
atomically through :mod:`auvjax.io`. The columns a simulated log has are
:mod:`auvjax.logchannels`'; :mod:`auvjax.logreader` reads what this writes.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

import numpy as np

from auvjax.io import atomic_write_text, one_line

__all__ = ["format_log", "write_log"]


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

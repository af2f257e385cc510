"""File output at the edge: atomic writes and the log CSV of ``formats.md``.

Every file is written whole or not at all: to a temporary file in the target's folder, then
renamed over the target (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["atomic_write_text", "atomic_write_bytes", "atomic_path", "write_log", "format_log"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """A temporary path beside ``path``; renamed onto it when the block exits cleanly.

    For writers that want a file name (``matplotlib.savefig``). On an exception the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _cell(x: float) -> str:
    if isinstance(x, float) and math.isnan(x):
        return ""
    return f"{x:.12g}"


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
        buf.write(f"# {k}: {v}\n")
    buf.write(",".join(names) + "\n")
    table = np.stack(arrays, axis=1)
    for row in table:
        buf.write(",".join(_cell(float(x)) for x in row) + "\n")
    return buf.getvalue()


def write_log(path, columns, metadata=None, order=None) -> None:
    """Write a log CSV atomically (see :func:`format_log`)."""
    atomic_write_text(path, format_log(columns, metadata, order))

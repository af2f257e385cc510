"""File output at the edge: atomic writes, and the ``# key: value`` header of the CSV files.

Every file is written whole or not at all: to a temporary file in the target's folder, then
renamed over the target (``os.replace`` is atomic on POSIX and Windows). The file gets the
permissions a plain ``open`` would give it (0666 less the umask), or keeps those of the file it
replaces. A failure to write raises :class:`OutputError` naming the file.

Outputs are locked for the command's life (:func:`lock_output`): an advisory ``flock`` on
``OUT.lock`` beside the output (a folder's beside the folder), which also covers the output's
companions (a sweep's ``OUT.unfinished``). A second command writing the same output is refused
by name (exit status 2) instead of both writing and both saying so. The kernel drops the lock
of a process that dies, so a lock file left by a killed command never blocks the next one; a
command removes its lock files when it ends (:func:`release_output_locks`).

The log CSV itself is :mod:`auvjax.logchannels` (its columns), :mod:`auvjax.logwriter`,
:mod:`auvjax.logreader` and :mod:`auvjax.logfile` (one parsed log).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path

from auvjax.errors import UserError

__all__ = [
    "OutputError",
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_path",
    "output_mode",
    "header_entry",
    "read_header",
    "toml_string",
    "one_line",
    "HUGE",
    "read_input",
    "lock_output",
    "release_output_locks",
]

# The largest magnitude a number read from a data file (a log cell, a bench sheet, a sensor's
# noise) may have: its square, and sums of many squares, stay finite (1e154 squared overflows).
HUGE = 1e150

_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
                 "\r": "\\r"}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes and backslashes escaped, and every control
    character (which TOML does not allow raw in a string) written as its escape."""
    out = []
    for ch in str(text):
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def one_line(text: str) -> str:
    """``text`` safe on one line of a comment (TOML ``#``, a CSV's ``# key: value``): line
    breaks and other control characters (tab kept) written as escapes (``\\n``, ``\\x01``),
    so that a name or command echoed there cannot break the file."""
    return "".join(ch if ch == "\t" or not (ord(ch) < 0x20 or 0x7F <= ord(ch) < 0xA0
                                            or ch in "\u2028\u2029")
                   else repr(ch)[1:-1] for ch in str(text))


# A metadata line of a log or sweep CSV (formats.md): "# key: value".
_HEADER_LINE = re.compile(r"#\s*([A-Za-z_][\w.\-]*)\s*:\s*(.*)")


def header_entry(line: str) -> tuple[str, str] | None:
    """(key, value) of a ``# key: value`` line (surrounding blanks dropped), else None: a
    comment line that is not metadata, or not a comment at all."""
    m = _HEADER_LINE.fullmatch(line.strip())
    return (m.group(1), m.group(2).strip()) if m else None


def read_header(lines: Sequence[str]) -> tuple[dict[str, str], int]:
    """The metadata of the leading ``#`` lines of a CSV, and how many lines they take.

    The one parser of the header that :func:`auvjax.logwriter.format_log` and the sweep writer
    put before the column names; a ``#`` line that is not ``key: value`` is a comment and is
    skipped."""
    meta: dict[str, str] = {}
    n = 0
    while n < len(lines) and lines[n].lstrip().startswith("#"):
        entry = header_entry(lines[n])
        if entry is not None:
            meta[entry[0]] = entry[1]
        n += 1
    return meta, n


def read_input(path: str | os.PathLike) -> bytes:
    """The bytes of an input file. Only a regular file is read: a FIFO (whose read would
    block until someone writes to it), a device or a folder raises an ``OSError`` naming it,
    which each reader reports as it reports an unreadable file."""
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise OSError(errno.EINVAL, "not a regular file (a FIFO, device or folder)", str(path))
    with open(path, "rb") as f:
        return f.read()


class OutputError(UserError):
    """An output file that could not be written (after the compute: exit status 1)."""

    exit_code = 1


def output_mode(path: str | os.PathLike) -> int:
    """The permission bits a new output file gets: those of the file it replaces, else
    0666 less the process's umask (what ``open(path, "w")`` would give)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """A temporary path beside ``path``; renamed onto it when the block exits cleanly.

    For writers that want a file name (``matplotlib.savefig``). On an exception the temporary
    file is removed and ``path`` is left as it was.

    Raises:
        OutputError: the folder cannot be made or written, or the rename fails (naming the
            file and the reason), instead of an ``OSError``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent
        )
        os.close(fd)
        mode = output_mode(path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)  # mkstemp made it 0600; set after writing (the mode may be 0444)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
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


# --------------------------------------------------------------------------------------------
# Output locks

_LOCKS: dict[str, tuple[int, list[str]]] = {}  # lock path -> (fd, folders it made)


def lock_output(path: str | os.PathLike, option: str = "output") -> None:
    """Hold the lock of output ``path`` until :func:`release_output_locks` (or the process
    ends): ``PATH.lock`` beside it, made (with its folder) if need be.

    Raises:
        UserError: another process holds it (exit status 2), naming ``option``, the output,
            the process id the lock file records and the lock file; or the lock cannot be made.
    """
    target = os.path.abspath(os.fspath(path)).rstrip(os.sep) or os.sep
    lock = target + ".lock"
    if lock in _LOCKS:
        return
    made = _make_folders(os.path.dirname(lock), option, path)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, output_mode(lock))
        except OSError as exc:
            raise UserError(f"{option} {path}: cannot make its lock file {lock}: "
                            f"{exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            raise UserError(f"{option} {path}: another auvjax command"
                            f"{f' (process {holder})' if holder else ''} is writing it (lock "
                            f"{lock}); wait for it to finish, or write elsewhere") from None
        try:  # the file locked must still be the one at the path (a releaser unlinks it)
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _LOCKS[lock] = (fd, made)


def _make_folders(folder: str, option: str, path) -> list[str]:
    """Make ``folder`` and its missing parents; the ones made, deepest first."""
    made = []
    p = folder
    while p and not os.path.isdir(p):
        made.append(p)
        p = os.path.dirname(p)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot make the folder {folder}: "
                        f"{exc.strerror or exc}") from None
    return made


def release_output_locks() -> None:
    """Drop every output lock this process holds and remove their lock files (and the folders
    :func:`lock_output` made for them, when still empty)."""
    # an interrupt's watcher thread and the main thread's exit may both get here: each lock
    # is taken out of the table first, so only one of them closes its descriptor
    for lock in list(_LOCKS):
        entry = _LOCKS.pop(lock, None)
        if entry is None:
            continue
        fd, made = entry
        with contextlib.suppress(OSError):
            os.unlink(lock)
        with contextlib.suppress(OSError):
            os.close(fd)
        for folder in made:
            with contextlib.suppress(OSError):
                os.rmdir(folder)

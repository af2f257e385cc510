"""Output files of the CLI commands, checked before anything is computed, and printed summaries.

:func:`check_outputs` and :func:`check_output_folder` refuse, naming the option, an output
that is a folder, sits in a folder that cannot be written, is also an input, is named twice,
or is a figure with a suffix matplotlib does not write; then they lock it
(:func:`auvjax.io.lock_output`). :func:`format_summary` prints a run's summary.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from auvjax.errors import UserError
from auvjax.io import lock_output
from auvjax.vehicle_file import builtin_vehicles

__all__ = [
    "vehicle_input",
    "scenario_input",
    "same_file",
    "plot_formats",
    "check_outputs",
    "check_output_folder",
    "check_run_outputs",
    "print_written",
    "format_summary",
]

def vehicle_input(name: str | None) -> str | None:
    """The file a VEHICLE argument reads (a builtin name's shipped file), for output checks."""
    if not name:
        return None
    return str(builtin_vehicles().get(str(name).lower(), name))


def scenario_input(name: str | None) -> str | None:
    from auvjax.scenarios import BUILTIN

    return None if not name or name in BUILTIN else name


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _existing_folder(path: Path) -> Path:
    """The nearest existing ancestor of ``path`` (the folder a write would create things in)."""
    anc = path
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    return anc


def _check_folder_writable(option: str, path, anc: Path) -> None:
    if not anc.is_dir():
        raise UserError(f"{option} {path}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: folder {anc} is not writable")
    try:  # root passes os.access everywhere; a probe file tells the truth
        fd, probe = tempfile.mkstemp(prefix=".auvjax-probe-", dir=anc)
    except OSError as exc:
        raise UserError(
            f"{option} {path}: folder {anc} is not writable ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def plot_formats() -> tuple[str, ...]:
    """File suffixes matplotlib writes here (without LaTeX), e.g. png, pdf, svg."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(k for k in FigureCanvasBase.get_supported_filetypes() if k != "pgf")


def _check_output_file(option: str, path: str, plot: bool) -> None:
    p = Path(path)
    if not str(path).strip():
        raise UserError(f"{option}: empty file name")
    if str(path).endswith(("/", os.sep)) or p.is_dir():
        raise UserError(f"{option} {path}: is a folder; expected a file name")
    if p.exists() and not p.is_file():
        raise UserError(f"{option} {path}: exists and is not a regular file")
    if plot and p.suffix:
        formats = plot_formats()
        if p.suffix[1:].lower() not in formats:
            raise UserError(
                f"{option} {path}: cannot write a {p.suffix!r} figure "
                f"(suffixes: {', '.join('.' + f for f in formats)})"
            )
    _check_folder_writable(option, path, _existing_folder(p.parent if str(p.parent) else Path(".")))


def check_outputs(
    outputs: Iterable[tuple], inputs: Iterable[tuple[str, str | None]] = (), lock: bool = True
) -> None:
    """Check a command's output files before anything is computed, then lock them.

    Args:
        outputs: ``(option, path)`` or ``(option, path, "plot")`` per file the command will
            write (``path`` None: not asked for); a figure's suffix must be one matplotlib
            writes.
        inputs: ``(what, path)`` per file the command reads (None entries are skipped).
        lock: hold each output's lock for the command's life (:func:`auvjax.io.lock_output`;
            False for files inside a locked output folder, or a process that does not write).

    Raises:
        UserError: naming the option and the file: a folder, a folder that cannot be written,
            a file that is also an input (a typo must never overwrite the user's data), two
            outputs naming the same file, or an output another command is writing.
    """
    inputs = [(what, src) for what, src in inputs if src and os.path.isfile(src)]
    seen: list[tuple[str, str]] = []
    for item in outputs:
        option, path = item[0], item[1]
        if path is None:
            continue
        path = str(path)
        _check_output_file(option, path, len(item) > 2 and item[2] == "plot")
        for what, src in inputs:
            if same_file(path, src):
                raise UserError(
                    f"{option} {path}: is also an input ({what}); refusing to overwrite it"
                )
        for other, prev in seen:
            if same_file(path, prev):
                raise UserError(f"{option} {path}: {other} writes the same file")
        seen.append((option, path))
    for option, path in seen if lock else ():
        lock_output(path, option)


def check_output_folder(option: str, path: str, lock: bool = True) -> None:
    """An output folder: a folder or not there yet (then made), inside a writable folder;
    then locked (``FOLDER.lock`` beside it, :func:`auvjax.io.lock_output`) unless ``lock`` is
    False."""
    p = Path(path)
    if not str(path).strip():
        raise UserError(f"{option}: empty folder name")
    if p.exists() and not p.is_dir():
        raise UserError(f"{option} {path}: exists and is not a folder")
    _check_folder_writable(option, path, _existing_folder(p))
    if lock:
        lock_output(path, option)


def check_run_outputs(args, *inputs: tuple[str, str | None], lock: bool = True) -> None:
    """:func:`check_outputs` of the ``--out`` and ``--plot`` of a command that runs a scenario
    on a vehicle: neither may be the vehicle file, the scenario file or one of ``inputs``."""
    check_outputs(
        [("--out", args.out), ("--plot", args.plot, "plot")],
        inputs=[
            ("the vehicle file", vehicle_input(args.vehicle)),
            ("the scenario file", scenario_input(args.scenario)),
            *inputs,
        ],
        lock=lock,
    )


def print_written(args, *options: str) -> None:
    """``wrote FILE`` for each of ``options`` (``args`` attributes) that names a file."""
    for what in options:
        if getattr(args, what):
            print(f"wrote {getattr(args, what)}")


def _num(x: float, spec: str) -> str:
    """``format(x, spec)``, but a value that rounds to zero prints as 0, never -0.00."""
    text = format(x, spec)
    try:
        if float(text) == 0.0:
            return format(0.0, spec)
    except ValueError:  # nan, inf
        pass
    return text


def format_summary(s: dict[str, float], thruster_names: Sequence[str]) -> str:
    """A few readable lines of :func:`auvjax.postprocess.summary`."""
    f = _num
    deg = math.degrees
    lines = [
        f"  travelled {f(s['distance'], '.3f')} m: dx {f(s['dx'], '+.3f')}  "
        f"dy {f(s['dy'], '+.3f')}  dz {f(s['dz'], '+.3f')} m (z down); "
        f"rise {f(s['rise'], '.3f')} m",
        f"  top speed {f(s['top_speed'], '.3f')} m/s, final {f(s['final_speed'], '.3f')} m/s, "
        f"final descent rate {f(s['descent_speed'], '+.3f')} m/s",
        f"  yaw change {f(s['yaw_change'], '+.3f')} rad ({f(deg(s['yaw_change']), '+.1f')} deg), "
        f"max |roll| {f(deg(s['max_abs_roll']), '.2f')} deg, "
        f"max |pitch| {f(deg(s['max_abs_pitch']), '.2f')} deg",
    ]
    for k, name in enumerate(thruster_names, start=1):
        lines.append(
            f"  {name:>10}: thrust {f(s[f'thrust{k}'], '7.3f')} N, "
            f"current {f(s[f'current{k}'], '7.3f')} A (peak {f(s[f'peak_current{k}'], '.3f')}), "
            f"power {f(s[f'power_elec{k}'], '7.2f')} W electrical "
            f"/ {f(s[f'power_shaft{k}'], '6.2f')} W shaft, {f(s[f'rpm{k}'], '7.1f')} rpm"
        )
    return "\n".join(lines)

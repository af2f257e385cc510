"""Arguments and checks shared by the CLI commands.

Everything a command can check before computing is checked here, once for every command:
``--set`` values against the vehicle-file rules (:func:`load_vehicle_with_overrides`), the
scenario's times and voltages (:func:`scenario_with_overrides`), output paths
(:func:`check_outputs`, :func:`check_output_folder`: writable folder, not a folder, not an
input, not twice, a figure suffix matplotlib writes) and the size of the run
(:func:`check_cost`: memory and time estimated up front, refused beyond :data:`TIME_LIMIT_S`
or half the machine's memory unless ``--yes``, and beyond its memory in any case).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from auvjax import state as st
from auvjax.errors import UserError
from auvjax.io import lock_output
from auvjax.vehicle import (
    Vehicle,
    VehicleError,
    builtin_vehicles,
    check_values,
    expand_paths,
    load_vehicle,
    set_values,
)

__all__ = [
    "add_vehicle_argument",
    "one_line_error",
    "command_parser",
    "add_time_arguments",
    "add_set_argument",
    "add_yes_argument",
    "parse_assignments",
    "assignments",
    "finite_number",
    "bias_channels",
    "load_vehicle_with_overrides",
    "scenario_with_overrides",
    "vehicle_input",
    "scenario_input",
    "check_outputs",
    "check_output_folder",
    "check_cost",
    "run_cost",
    "sweep_cost",
    "physical_memory",
    "warn",
    "enable_compilation_cache",
    "format_summary",
    "TIME_LIMIT_S",
    "MEMORY_FRACTION",
    "VOLTAGE_WARNING_V",
    "CURRENT_WARNING_A",
]

# Sizes: a command refuses, unless --yes, what it estimates would take longer than this or more
# than this fraction of the machine's memory; beyond the memory itself it refuses in any case.
TIME_LIMIT_S = 3600.0
MEMORY_FRACTION = 0.5
# Rough costs on one CPU core, float64 (benchmarks/README.md: a 30 s surge in 90 ms, a sweep
# at 176 ns per variant-step on both cores of the 2-core machine): an estimate, not a promise.
STEP_S = 3e-6  # one RK4 step of one run
VARIANT_STEP_S = 3.5e-7  # one variant-step of a batched sweep, per CPU device
ACCELERATOR_VARIANT_STEP_S = 2e-9  # the same on a GPU or TPU device (generous)
# Plausibility: warned about on stderr, not refused (AUViking's thrusters run at 12 V, ~14 A).
VOLTAGE_WARNING_V = 60.0
CURRENT_WARNING_A = 100.0


def one_line_error(prog: str):
    """An ``ArgumentParser.error`` that fails with one line (and exit status 2), like every
    other bad input."""
    def error(message: str):
        print(f"{prog}: error: {message} (see {prog} --help)", file=sys.stderr)
        sys.exit(2)

    return error


def command_parser(sub, name: str, help_text: str, epilog: str) -> argparse.ArgumentParser:
    """A subcommand's parser: description, a verbatim epilog and one-line errors."""
    p = sub.add_parser(name, help=help_text, description=help_text + ".", epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.error = one_line_error(p.prog)
    return p


def add_vehicle_argument(p: argparse.ArgumentParser, optional: bool = False) -> None:
    kw = dict(nargs="?", default="auviking") if optional else {}
    p.add_argument(
        "vehicle",
        metavar="VEHICLE",
        help="vehicle TOML file, or a builtin name: auviking, auviking-calibrated, t200-box, "
        "bluerov2-heavy"
        + (" (default: auviking)" if optional else ""),
        **kw,
    )


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def seed_argument(text: str) -> int:
    """A random seed: a whole number >= 0 (numpy's generators refuse negative ones)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def step_argument(text: str):
    """``--dt``: ``auto`` or a positive step [s]."""
    if text.strip().lower() == "auto":
        return "auto"
    return _positive(text)


def add_tol_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tol", metavar="POS[,ANG]",
        help="accuracy target of --dt auto: largest error of the CG's position [m] and of the "
        "angles [rad] over the run (default 1e-3,1e-4)")


def add_time_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=_positive, help="override the scenario's duration [s]")
    p.add_argument(
        "--dt", type=step_argument,
        help="the step [s], or auto: the largest that meets --tol on this run, printed and "
        "written to the output (default: the scenario file's dt if it has one, else auto)")
    add_tol_argument(p)
    p.add_argument(
        "--output-dt", type=_positive, help="override the output interval [s] (default 0.01)"
    )


def add_yes_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--yes",
        action="store_true",
        help=f"run even when the estimated time exceeds {TIME_LIMIT_S / 3600:g} h or the "
        f"memory {MEMORY_FRACTION * 100:.0f}%% of this machine's (never beyond its memory)",
    )


def add_set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a vehicle field, e.g. --set 'drag.cp_pos[0][2]=-0.0508' "
        "(repeatable; a glob like thrusters.*.gamma sets every match)",
    )


def parse_assignments(vehicle: Vehicle, items: Sequence[str]) -> dict[str, float]:
    """``["drag.cd[0]=1.2", "thrusters.*.gamma=0.8"]`` -> {scalar path: value}."""
    out: dict[str, float] = {}
    for item in items:
        if "=" not in item:
            raise VehicleError(f"--set {item!r}: expected PATH=VALUE")
        path, text = item.split("=", 1)
        try:
            value = float(text)
        except ValueError:
            raise VehicleError(f"--set {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise VehicleError(f"--set {item!r}: value must be finite")
        if not path.strip():
            raise VehicleError(f"--set {item!r}: no field before '='")
        try:
            paths = expand_paths(vehicle, path)
        except VehicleError as exc:
            raise VehicleError(f"--set {item!r}: {exc}") from None
        for p in paths:
            out[p] = value
    return out


def assignments(items, what: str, parse):
    """["a=1", "b=2,c=3"] -> {"a": parse("1"), ...} (``--bound`` values are not split at
    commas); a part without '=' or one ``parse`` refuses is a UserError naming ``--what``."""
    out = {}
    for item in items:
        for part in item.split(",") if what != "bound" else [item]:
            part = part.strip()
            if not part:
                continue
            if "=" not in part:
                raise UserError(f"--{what} {part!r}: expected NAME=VALUE")
            key, text = part.split("=", 1)
            try:
                out[key.strip()] = parse(text.strip())
            except ValueError as exc:
                raise UserError(f"--{what} {part!r}: {exc}") from None
    return out


def finite_number(text: str) -> float:
    """A finite float from text (ValueError saying what is wrong otherwise)."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError("must be finite")
    return v


def bias_channels(text: str) -> tuple:
    """--bias as channel names (checked: unknown names are a UserError naming the option)."""
    from identification.settings import FitSetupError, expand_bias

    try:
        return expand_bias(text.split(","))
    except FitSetupError as exc:
        raise UserError(f"--bias: {exc}") from None


def load_vehicle_with_overrides(name: str, overrides: Sequence[str] = ()) -> Vehicle:
    """The vehicle file (or builtin) with ``--set`` applied, checked by the same rules as the
    file (:func:`auvjax.vehicle.check_values`: signs, finite values, a positive definite
    inertia, non-zero thruster directions)."""
    vehicle = load_vehicle(name)
    if overrides:
        vehicle = apply_overrides(vehicle, parse_assignments(vehicle, overrides))
    return vehicle


def apply_overrides(vehicle: Vehicle, values, where: str = "--set") -> Vehicle:
    """``set_values`` after checking the values against the vehicle-file rules."""
    check_values(vehicle, values, where)
    return set_values(vehicle, values)


def warn(message: str) -> None:
    """A one-line warning on stderr (``auvjax: warning: ...``)."""
    print(f"auvjax: warning: {message}", file=sys.stderr, flush=True)


def scenario_with_overrides(args: argparse.Namespace, vehicle: Vehicle):
    """The ``--scenario`` with ``--duration``, ``--dt`` and ``--output-dt`` applied, its times
    checked (naming the file and the options) and implausible voltages warned about."""
    import dataclasses

    from auvjax.scenarios import get_scenario

    fixed = args.dt if isinstance(args.dt, float) else None
    scenario = get_scenario(args.scenario, vehicle).with_times(
        args.duration, fixed, args.output_dt
    )
    if args.dt == "auto":
        scenario = dataclasses.replace(scenario, dt_given=False)
    if not scenario.dt_given:  # the largest step auto may take, for the checks; chosen later
        from auvjax.stepsize import ladder

        # the output grid first (an output_dt of 1e308 s is no interval to divide)
        dataclasses.replace(scenario, dt=scenario.output_dt).check_times(scenario_source(args))
        scenario = dataclasses.replace(scenario, dt=ladder(scenario.output_dt)[0])
    scenario.check_times(scenario_source(args))
    for message in scenario.warnings(scenario_source(args, times=False), VOLTAGE_WARNING_V):
        warn(message)
    return scenario


def scenario_source(args: argparse.Namespace, times: bool = True) -> str:
    """How error messages name the scenario: the file or builtin, and the options applied."""
    from auvjax.scenarios import BUILTIN

    name = args.scenario
    where = f"scenario {name!r}" if name in BUILTIN else str(name)
    opts = [
        f"--{flag} {getattr(args, attr):g}"
        for flag, attr in (("duration", "duration"), ("dt", "dt"), ("output-dt", "output_dt"))
        if times and isinstance(getattr(args, attr, None), float)
    ]
    return where + (f" (with {' '.join(opts)})" if opts else "")


# --------------------------------------------------------------------------------------------
# Inputs and outputs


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


# --------------------------------------------------------------------------------------------
# Sizes


def physical_memory() -> int:
    """This machine's memory [bytes] (16 GiB when the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return 16 * 2**30


def _bytes(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def _duration(s: float) -> str:
    if s >= 2 * 86400:
        return f"{s / 86400:.3g} days"
    if s >= 2 * 3600:
        return f"{s / 3600:.3g} h"
    if s >= 120:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def run_cost(steps: int, n_out: int, n_thrusters: int, tangents: int = 0) -> tuple[float, float]:
    """(seconds, bytes) estimated for one run of ``steps`` RK4 steps with ``n_out`` outputs.

    Memory: the inputs at every step and half step (host and device copies), the states at the
    output interval and the derived channels, the log text; ``tangents`` forward-mode
    directions multiply the states kept.
    """
    n_state = st.size(n_thrusters)
    per_step = 8 * (6 + 6 * n_thrusters)
    per_out = 8 * (3 * n_state + 12 * n_thrusters + 30) * (1 + tangents) + 2500
    return steps * STEP_S * (1 + tangents), float(steps * per_step + (n_out + 1) * per_out)


def sweep_cost(
    steps: int, n_out: int, n_thrusters: int, n_variants: int, n_columns: int, n_paths: int,
    block: int | None, n_devices: int, platform: str = "cpu",
) -> tuple[float, float]:
    """(seconds, bytes) estimated for a sweep: the variants table and one row per variant on
    the host, the inputs, and one chunk of states per device (as ``auvjax.design.sweep`` sizes
    it)."""
    n_state = st.size(n_thrusters)
    per_variant = 8 * (4 * n_columns + 2 * n_paths) + 3000
    per_block_variant = (n_out + 1) * n_state * 8 * 4
    if block is None:
        block = min(1024, max(8, int(1e9 // per_block_variant)))
    chunk = n_devices * min(block, max(n_variants, 1)) * per_block_variant
    nbytes = n_variants * per_variant + chunk + steps * 8 * (6 + 6 * n_thrusters)
    per = VARIANT_STEP_S if platform == "cpu" else ACCELERATOR_VARIANT_STEP_S
    return n_variants * steps * per / max(n_devices, 1), float(nbytes)


def choose_step(args: argparse.Namespace, scenario, vehicle: Vehicle, method: str,
                variants=None, quiet: bool = False):
    """The scenario with its step set: as given, or (``--dt auto`` or none given) the largest
    step meeting ``--tol`` on the run (or on ``variants`` = (batch-last vehicle, B): a few
    representative variants), printed. Returns (scenario, StepChoice or None)."""
    import dataclasses

    import numpy as np

    from auvjax import stepsize

    if scenario.dt_given:
        return scenario, None
    tol = stepsize.parse_tol(getattr(args, "tol", None))
    runs, n_runs = (vehicle, 1) if variants is None else variants
    profile = scenario.profile(vehicle)
    x0 = np.asarray(scenario.initial_state(vehicle, np.float64), np.float64)
    say = None if quiet else (lambda line: print(line, flush=True))
    if say:
        say(f"choosing the step for {scenario_source(args, times=False)} ({method}, "
            f"{n_runs} run{'s' if n_runs > 1 else ''} probed):")
    try:
        choice = stepsize.choose_step(
            runs, [profile] * n_runs, scenario.duration, np.repeat(x0[:, None], n_runs, 1),
            scenario.output_dt, tol=tol, method=method, say=say)
    except stepsize.StepError as exc:  # (a run that diverges at every step: exit status 1)
        raise type(exc)(f"{scenario_source(args)}: {exc}") from None
    if say:
        say(f"  {choice.describe()}")
    return dataclasses.replace(scenario, dt=choice.dt, method=method, dt_given=True), choice


def check_run(
    args: argparse.Namespace, scenario, vehicle: Vehicle, tangents: int = 0, repeats: int = 1
) -> int:
    """:func:`check_cost` of one run of the scenario (``repeats`` times, with ``tangents``
    forward-mode directions: an optimiser's gradients); returns the number of RK4 steps."""
    k, n_out = scenario.check_times(scenario_source(args))
    steps = k * n_out
    seconds, nbytes = run_cost(steps, n_out, vehicle.n_thrusters, tangents)
    check_cost(
        f"{scenario_source(args)}: {steps:,} RK4 steps ({scenario.duration:g} s at "
        f"dt = {scenario.dt:g} s)" + (f", {repeats} times" if repeats > 1 else ""),
        seconds * repeats,
        nbytes,
        getattr(args, "yes", False),
    )
    return steps


def check_cost(what: str, seconds: float, nbytes: float, yes: bool = False) -> None:
    """Refuse a run estimated to need more memory than the machine has, or (unless ``yes``)
    more than :data:`MEMORY_FRACTION` of it or longer than :data:`TIME_LIMIT_S`.

    Raises:
        UserError: ``what`` (which file, key or option makes it big) and the estimates.
    """
    total = physical_memory()
    if nbytes > total:
        raise UserError(
            f"{what}: would need about {_bytes(nbytes)} of memory, more than this machine's "
            f"{_bytes(total)}"
        )
    over = []
    if seconds > TIME_LIMIT_S:
        over.append(f"about {_duration(seconds)}")
    if nbytes > MEMORY_FRACTION * total:
        over.append(f"about {_bytes(nbytes)} of this machine's {_bytes(total)} of memory")
    if over and not yes:
        raise UserError(f"{what}: would take {' and '.join(over)} (estimated); add --yes to run "
                        "it anyway")


def enable_compilation_cache() -> None:
    """Keep compiled XLA programs on disk so a repeated command skips compilation.

    ``AUVJAX_CACHE_DIR`` sets the folder (default ``~/.cache/auvjax/xla``); set it empty to
    switch the cache off.

    A corrupt entry (one that JAX cannot read back: a truncated write, a disk error) is
    deleted when the read fails, so the program compiled instead is written in its place;
    JAX alone warns and recompiles on every later run, since it never overwrites an entry.
    """
    import jax

    folder = os.environ.get("AUVJAX_CACHE_DIR", str(Path.home() / ".cache" / "auvjax" / "xla"))
    if not folder:
        return
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    _replace_corrupt_cache_entries()


def _replace_corrupt_cache_entries() -> None:
    """Wrap JAX's persistent-cache read so that an entry it cannot read is deleted.

    JAX reads an entry in ``compilation_cache.get_executable_and_time`` (decompress, then
    deserialise); an exception there is turned into a warning ("Error reading persistent
    compilation cache entry") and a compile, but ``LRUCache.put`` keeps an existing file, so
    the bad entry stays. Deleting ``<dir>/<key>-cache`` (and its ``-atime``) before JAX goes on
    lets the fresh compile be written. Does nothing if JAX's internals differ.
    """
    try:
        from jax._src import compilation_cache as cc
    except ImportError:  # pragma: no cover - another JAX layout
        return
    original = getattr(cc, "get_executable_and_time", None)
    if original is None or getattr(original, "_auvjax_drops_corrupt", False):
        return

    def get_executable_and_time(cache_key, *args, **kwargs):
        try:
            return original(cache_key, *args, **kwargs)
        except Exception:
            import jax

            folder = jax.config.jax_compilation_cache_dir
            if folder and isinstance(cache_key, str) and cache_key:
                for suffix in ("-cache", "-atime"):
                    with contextlib.suppress(OSError):
                        (Path(folder) / f"{cache_key}{suffix}").unlink()
            raise

    get_executable_and_time._auvjax_drops_corrupt = True
    cc.get_executable_and_time = get_executable_and_time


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

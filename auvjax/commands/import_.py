"""``auvjax import FILE... --map MAP --out-dir DIR`` : logs of ROS bags and autopilots as log
CSVs (``docs/formats.md``), one per input file, ``DIR/<file stem>.csv``.

Every input is opened and the map bound to it (each topic and field it names checked) before
anything is read; every file is converted in memory before any is written; each is written
atomically. ``--list`` prints what files hold (topics, types, counts, fields), to write a map.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from auvjax.commands import outputs
from auvjax.errors import UserError

HELP = "import ROS bags, ArduPilot/PX4 logs and CSV files as log CSVs, through a map file"


def register(sub) -> None:
    from auvjax.importing import FORMATS

    p = sub.add_parser("import", help=HELP, description=HELP + f" (formats: {', '.join(FORMATS)}"
                       "; the readers need: pip install \"auvjax[logs]\").")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="log files: .bag, ROS 2 bag folders (.db3/.mcap), .tlog, .bin, .ulg, .csv")
    p.add_argument("--map", metavar="MAP",
                   help="map file (TOML) or a builtin map: ardusub, px4, ros, bluerov-liu")
    p.add_argument("--out-dir", metavar="DIR", help="folder for the log CSVs")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="t = 0 at S seconds after the zero event (default: the first command "
                   "message); rows before it are dropped (default 0)")
    p.add_argument("--end", type=float, default=None, metavar="E",
                   help="drop rows after E seconds from the zero event (E > S)")
    p.add_argument("--thrusters", type=int, default=None, metavar="N",
                   help="keep the first N commands of the map's (a builtin map names 8 or more)")
    p.add_argument("--list", action="store_true",
                   help="print the topics, message types, counts and fields each file holds, "
                   "and write nothing")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def check_options(args: argparse.Namespace) -> None:
    """--map and --out-dir given (unless --list); --start, --end and --thrusters sensible."""
    if not args.list:
        for option in ("map", "out_dir"):
            if not getattr(args, option):
                raise UserError(f"--{option.replace('_', '-')} is required (or --list)")
    if not math.isfinite(args.start):
        raise UserError(f"--start: must be a finite number, got {args.start!r}")
    if args.end is not None and not (math.isfinite(args.end) and args.end > args.start):
        raise UserError(f"--end: must be a finite number after --start ({args.start:g} s), "
                        f"got {args.end!r}")
    if args.thrusters is not None and args.thrusters < 1:
        raise UserError(f"--thrusters: must be at least 1, got {args.thrusters}")


def list_files(args: argparse.Namespace) -> int:
    """Print each file's topics: name, type, count and fields (``--list``)."""
    from auvjax.importing import compact_fields, load_map, open_source

    options = load_map(args.map).csv if args.map else None
    for f in args.files:
        source = open_source(Path(f), options)
        topics = source.topics()
        print(f"{f}: {source.kind}, {len(topics)} topics; times: {source.clock}")
        for info in sorted(topics.values(), key=lambda i: i.name):
            fields = (", ".join(compact_fields(info.fields))
                      or f"({info.note or 'no numeric fields'})")
            print(f"  {info.name}  [{info.msgtype}, {info.count} messages]: {fields}")
    return 0


def check_files(args: argparse.Namespace, imap) -> list[Path]:
    """The output folder and files: not an input (a log or the map), not twice."""
    from auvjax.importing import builtin_maps, output_name

    outputs.check_output_folder("--out-dir", args.out_dir)
    outs = [Path(args.out_dir) / output_name(f) for f in args.files]
    inputs = [(f"the log {f}", f) for f in args.files]
    if str(args.map).lower() not in builtin_maps():
        inputs.append(("the map", args.map))
    outputs.check_outputs([("--out-dir", o) for o in outs], inputs=inputs)
    return outs


def log_text(log) -> str:
    """The CSV text of an imported log: its metadata, ``# note:`` lines, header and rows."""
    from auvjax.io import one_line
    from auvjax.logwriter import format_log

    text = format_log(log.columns, log.metadata, log.order)
    parts = text.split("\n", len(log.metadata))
    notes = [f"# note: {one_line(n)}" for n in log.notes]
    return "\n".join(parts[:-1] + notes + parts[-1:])


def run(args: argparse.Namespace) -> int:
    from auvjax.importing import Window, import_log, load_map, prepare
    from auvjax.io import atomic_write_text

    check_options(args)
    if args.list:
        return list_files(args)
    imap = load_map(args.map)
    outs = check_files(args, imap)
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    # Every file bound (its topics and fields checked), then every file converted, then written:
    # a file the map does not fit, or one that fails, leaves nothing written.
    bounds = [prepare(f, imap) for f in args.files]
    window = Window(args.start, args.end)
    logs = []
    for f, bound, out in zip(args.files, bounds, outs, strict=True):
        log = import_log(bound, imap, window, args.thrusters)
        say(f"{f} -> {out}: {log.summary()}")
        logs.append(log)
    for log, out in zip(logs, outs, strict=True):
        atomic_write_text(out, log_text(log))
    say(f"wrote {len(logs)} log{'s' if len(logs) != 1 else ''} to {args.out_dir} "
        f"(map {imap.name})")
    return 0

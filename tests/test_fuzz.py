"""Fuzz: generated bad inputs through the CLI entry point, in-process.

Twelve generators (mutated vehicle files, thruster files, scenario files, logs and variants
tables; ``--set``, ``--vary``, fit and design expressions, user metrics, option values; output
paths equal to inputs, folders, bad suffixes, unwritable places, two outputs on one file) make
inputs from a fixed seed, each with exactly one fault. For every input:

- the exit status is 2 (bad input, refused before any compute: the compute functions are
  replaced by ones that fail the test);
- stderr holds one line (warnings aside) naming what is wrong, and no traceback;
- no input file changed (SHA-256 before and after), nothing written: no output, no stray
  temporary file (hence no output with a NaN either).

The default lane tries FAST_COUNT = 168 inputs (14 per generator) in a few seconds, and says so;
the ``slow`` lane SLOW_COUNT = 1200 from another seed.

Issue 28's families (the end of the file, a few cases each from a fixed seed): huge and tiny
magnitudes in every numeric field, duplicated columns in every CSV kind, a log's time column
in other units, an output another writer holds, SIGINT at a random point in every long command.
"""

from __future__ import annotations

import hashlib
import math
import random
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import auvjax.vehicle as vmod
import auvjax.vehicle_file as vfile
from auvjax.cli import main
from auvjax.vehicle_file import dump_vehicle, load_vehicle

SEED = 16
FAST_COUNT = 168
SLOW_COUNT = 1200
AUV = load_vehicle("auviking")
VEHICLE_DATA = tomllib.loads(dump_vehicle(AUV))
SCENARIO_DATA = {
    "name": "fuzz",
    "duration": 0.05,
    "dt": 0.001,
    "output_dt": 0.01,
    "voltages": {"V1": [[0.0, 0.0], [0.02, 12.0]], "starboard": [[0.0, 6.0]]},
    "initial": {"psi": 0.1},
}
TABLE_TEXT = "body.mass,drag.cd[0]\n31,1.0\n32,1.1\n"
UNWRITABLE = "/proc/auvjax-fuzz"  # nobody, root included, creates files under /proc


# --------------------------------------------------------------------------------------------
# Writing the inputs


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_doc(data: dict) -> str:
    """A TOML document of scalars, tables and arrays of tables (the vehicle-file layout)."""
    def is_tables(v):
        return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)

    lines = [f"{k} = {toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not is_tables(v)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]", *(f"{a} = {toml_value(b)}" for a, b in v.items())]
    for k, v in data.items():
        if is_tables(v):
            for t in v:
                lines += ["", f"[[{k}]]", *(f"{a} = {toml_value(b)}" for a, b in t.items())]
    return "\n".join(lines) + "\n"


def deep(data):
    return tomllib.loads(toml_doc(data))


def good_log_text(rows: int = 200) -> str:
    rng = np.random.default_rng(0)
    t = np.arange(rows) * 0.01
    cols = {"t": t, "V1": 0 * t, "V2": 0 * t, "V3": np.minimum(t, 1.0) * 12,
            "z": 0.01 * t + 0.001 * rng.standard_normal(rows),
            "theta": 0.002 * t + 0.001 * rng.standard_normal(rows)}
    lines = ["# vehicle: AUViking", "# mode: free", ",".join(cols)]
    lines += [",".join(f"{cols[c][i]:.9g}" for c in cols) for i in range(rows)]
    return "\n".join(lines) + "\n"


LOG_TEXT = good_log_text()


@dataclass
class Case:
    """One input: the files it needs, the argv (``{D}`` is its folder) and what the error
    line must name (any one of ``names``)."""

    kind: str
    what: str
    argv: list[str]
    names: list[str]
    files: dict[str, str | bytes] = field(default_factory=dict)


def command(name: str, veh: str = "{D}/veh.toml", sc: str = "{D}/sc.toml",
            log: str = "{D}/log.csv") -> list[str]:
    """A command line of ``name`` that is good with the good files."""
    return {
        "simulate": ["simulate", veh, "--scenario", sc, "--out", "{D}/out.csv"],
        "sweep": ["sweep", veh, "--scenario", sc, "--vary", "drag.cd[0]=1:2:2", "--out",
                  "{D}/sweep.csv"],
        "sweep-table": ["sweep", veh, "--scenario", sc, "--variants", "{D}/tab.csv", "--out",
                        "{D}/sweep.csv"],
        "fit": ["fit", veh, log, "--free", "drag.cd", "--out", "{D}/fitted.toml"],
        "make-logs": ["make-logs", veh, "--out-dir", "{D}/logs", "--scenarios", "dive"],
        "optimize": ["optimize", veh, "--scenario", sc, "--design", "drag.cd[0]=0.5:2",
                     "--objective", "pitch"],
        "estimate": ["estimate", "--box", "0.5969", "0.4445", "0.14605", "--mass", "32",
                     "--out", "{D}/est.toml"],
    }[name]


def good_files() -> dict[str, str]:
    return {"veh.toml": toml_doc(VEHICLE_DATA), "sc.toml": toml_doc(SCENARIO_DATA),
            "log.csv": LOG_TEXT, "tab.csv": TABLE_TEXT}


# --------------------------------------------------------------------------------------------
# Generators: each returns a Case with exactly one fault


def _schema():
    return {
        None: vfile.table_schema(vmod.Vehicle),
        "body": vfile.table_schema(vmod.Body),
        "drag": vfile.table_schema(vmod.Drag),
        "thrusters": vfile.table_schema(vmod.Thruster),
    }


def _mutate_table(rng: random.Random, table: dict, schema: dict, what: str) -> str:
    """Make one required entry of a vehicle table invalid; returns a description."""
    key = rng.choice([k for k in schema if k in table])
    spec = schema[key]
    kinds = ["delete", "type", "unknown"]
    if spec != "str":
        shape, rule = spec
        kinds += ["nonfinite", "shape"]
        if rule in ("positive", "non-negative"):
            kinds += ["sign"]
        if rule == "inertia":
            kinds += ["asymmetric", "indefinite"]
        if rule == "direction":
            kinds += ["zero"]
    else:
        shape, rule = None, "str"
        kinds += ["badname"] if what.startswith("thruster") else []
    kind = rng.choice(kinds)
    value = table.get(key)
    if kind == "delete":
        del table[key]
    elif kind == "type":
        table[key] = rng.choice(["text", True, {"a": 1}] if rule != "str" else [3, 1.5, [1]])
        if rule != "str" and shape == () and rng.random() < 0.5:
            table[key] = [1.0, 2.0]
    elif kind == "unknown":
        table[rng.choice(["bogus", "Mass", "cd2", "weight"])] = 1.0
    elif kind == "badname":
        table[key] = rng.choice(["", "two words", "a/b", "é"])
    elif kind == "nonfinite":
        bad = rng.choice([math.nan, math.inf, -math.inf])
        if shape == ():
            table[key] = bad
        else:
            flat = np.asarray(value, float).copy()
            flat.flat[rng.randrange(flat.size)] = bad
            table[key] = flat.tolist()
    elif kind == "sign":
        neg = rng.choice([-1.0, -1e-9, -abs(float(np.ravel(value)[0])) - 0.5])
        if rule == "positive" and rng.random() < 0.3:
            neg = 0.0
        if shape == ():
            table[key] = neg
        else:
            flat = np.asarray(value, float).copy()
            flat.flat[rng.randrange(flat.size)] = neg
            table[key] = flat.tolist()
    elif kind == "shape":
        if shape == ():
            table[key] = [float(value)]
        elif len(shape) == 1:
            table[key] = list(value) + [1.0] if rng.random() < 0.5 else list(value)[:-1]
        else:
            table[key] = [list(r) for r in value][:-1] if rng.random() < 0.5 else \
                [list(r) + [0.0] for r in value]
    elif kind == "asymmetric":
        m = np.asarray(value, float).copy()
        m[0, 1], m[1, 0] = 0.1, 0.2
        table[key] = m.tolist()
    elif kind == "indefinite":
        m = np.asarray(value, float).copy()
        m[0, 1] = m[1, 0] = 5.0
        table[key] = m.tolist()
    elif kind == "zero":
        table[key] = [0.0, 0.0, 0.0]
    return f"{what}.{key}: {kind}"


def gen_vehicle(rng: random.Random) -> Case:
    data = deep(VEHICLE_DATA)
    schema = _schema()
    group = rng.choice([None, "body", "drag", "thrusters", "thrusters", "text"])
    files = good_files()
    if group == "text":
        text = toml_doc(data)
        how = rng.choice(["truncate", "garbage", "empty", "syntax", "dup-name", "no-table",
                          "no-drag"])
        if how == "truncate":
            files["veh.toml"] = text[: rng.randrange(1, int(0.8 * len(text)))]
        elif how == "garbage":
            files["veh.toml"] = bytes(rng.randrange(128, 256) for _ in range(64))
        elif how == "empty":
            files["veh.toml"] = ""
        elif how == "syntax":
            files["veh.toml"] = text.replace("[drag]", "[drag", 1)
        elif how == "dup-name":
            data["thrusters"][1]["name"] = data["thrusters"][0]["name"]
            files["veh.toml"] = toml_doc(data)
        elif how == "no-table":
            data["body"] = 3.0
            files["veh.toml"] = toml_doc(data)
        else:
            del data["drag"]
            files["veh.toml"] = toml_doc(data)
        what = f"vehicle text: {how}"
    else:
        if group is None:
            what = _mutate_table(rng, data, schema[None], "top")
        elif group == "thrusters":
            k = rng.randrange(len(data["thrusters"]))
            what = _mutate_table(rng, data["thrusters"][k], schema["thrusters"], f"thruster {k}")
        else:
            what = _mutate_table(rng, data[group], schema[group], group)
        files["veh.toml"] = toml_doc(data)
    cmd = rng.choice(["simulate", "sweep", "fit", "make-logs", "optimize"])
    return Case("vehicle", f"{cmd}: {what}", command(cmd), ["{D}/veh.toml"], files)


def gen_thrusters_file(rng: random.Random) -> Case:
    data = {"thrusters": deep(VEHICLE_DATA)["thrusters"]}
    how = rng.random()
    if how < 0.15:
        data["speed"] = 3.0
        what = "unknown top key"
    elif how < 0.25:
        data = {"description": "none"}
        what = "no thrusters"
    else:
        k = rng.randrange(len(data["thrusters"]))
        what = _mutate_table(rng, data["thrusters"][k], _schema()["thrusters"], f"thruster {k}")
    files = good_files()
    files["thr.toml"] = toml_doc(data)
    return Case("thrusters", f"estimate --thrusters: {what}",
                [*command("estimate"), "--thrusters", "{D}/thr.toml"], ["{D}/thr.toml"], files)


SCENARIO_FAULTS: list[tuple[str, Callable[[dict], None]]] = [
    ("no duration", lambda d: d.pop("duration")),
    ("no voltages", lambda d: d.pop("voltages")),
    ("duration 0", lambda d: d.update(duration=0.0)),
    ("duration -1", lambda d: d.update(duration=-1.0)),
    ("duration nan", lambda d: d.update(duration=math.nan)),
    ("duration inf", lambda d: d.update(duration=math.inf)),
    ("duration text", lambda d: d.update(duration="long")),
    ("duration bool", lambda d: d.update(duration=True)),
    ("duration 1e9", lambda d: d.update(duration=1e9)),
    ("duration not a multiple", lambda d: d.update(duration=0.055)),
    ("dt 0", lambda d: d.update(dt=0.0)),
    ("dt nan", lambda d: d.update(dt=math.nan)),
    ("dt > duration", lambda d: d.update(dt=2.0)),
    ("output_dt not a multiple", lambda d: d.update(output_dt=0.0015)),
    ("output_dt > duration", lambda d: d.update(output_dt=1.0)),
    ("output_dt -inf", lambda d: d.update(output_dt=-math.inf)),
    ("V9", lambda d: d["voltages"].update(V9=[[0.0, 1.0]])),
    ("bow", lambda d: d["voltages"].update(bow=[[0.0, 1.0]])),
    ("V1 nan", lambda d: d["voltages"].update(V1=[[0.0, math.nan]])),
    ("V1 inf time", lambda d: d["voltages"].update(V1=[[math.inf, 1.0]])),
    ("V1 not increasing", lambda d: d["voltages"].update(V1=[[1.0, 0.0], [0.0, 1.0]])),
    ("V1 empty", lambda d: d["voltages"].update(V1=[])),
    ("V1 triple", lambda d: d["voltages"].update(V1=[[0.0, 1.0, 2.0]])),
    ("V1 bool", lambda d: d["voltages"].update(V1=[[True, 1.0]])),
    ("V1 text", lambda d: d["voltages"].update(V1="ramp")),
    ("V1 twice", lambda d: d["voltages"].update(port=[[0.0, 1.0]])),
    ("voltages scalar", lambda d: d.update(voltages=3.0)),
    ("initial unknown", lambda d: d["initial"].update(w=1.0)),
    ("initial nan", lambda d: d["initial"].update(psi=math.nan)),
    ("initial singular", lambda d: d["initial"].update(theta=1.56)),
    ("initial scalar", lambda d: d.update(initial=2.0)),
    ("unknown key", lambda d: d.update(speed=2.0)),
]


def gen_scenario(rng: random.Random) -> Case:
    data = deep(SCENARIO_DATA)
    files = good_files()
    if rng.random() < 0.1:
        files["sc.toml"] = toml_doc(data).replace("[voltages]", "[voltages", 1)
        what = "syntax"
    else:
        what, fault = rng.choice(SCENARIO_FAULTS)
        fault(data)
        files["sc.toml"] = toml_doc(data)
    cmd = rng.choice(["simulate", "sweep", "optimize"])
    return Case("scenario", f"{cmd}: {what}", command(cmd), ["{D}/sc.toml"], files)


def gen_log(rng: random.Random) -> Case:
    lines = LOG_TEXT.splitlines()
    header = lines[2].split(",")
    rows = [ln.split(",") for ln in lines[3:]]
    numeric = list(range(len(header)))
    how = rng.choice(["cell", "cell", "cell", "t-empty", "t-swap", "t-dup", "ragged", "dup-col",
                      "V9", "no-V2", "empty-name", "no-t", "mode", "empty", "header-only",
                      "garbage", "short", "no-samples", "V-empty", "bench-body"])
    meta = lines[:2]
    r = rng.randrange(1, len(rows) - 1)
    if how == "cell":
        j = rng.choice(numeric)
        rows[r][j] = rng.choice(["abc", "nan", "NaN", "inf", "-inf", "1e999", "0x10", "--1",
                                 "1.2.3", "nan(1)"])
    elif how == "t-empty":
        rows[r][0] = ""
    elif how == "t-swap":
        rows[r][0], rows[r + 1][0] = rows[r + 1][0], rows[r][0]
    elif how == "t-dup":
        rows[r][0] = rows[r - 1][0]
    elif how == "ragged":
        rows[r] = rows[r][:-1] if rng.random() < 0.5 else rows[r] + ["0"]
    elif how == "dup-col":
        header[-1] = "z"
    elif how == "V9":
        header[-1] = "V9"
    elif how == "no-V2":
        header.pop(2)
        rows = [row[:2] + row[3:] for row in rows]
    elif how == "empty-name":
        header[-1] = ""
    elif how == "no-t":
        header[0] = "time"
    elif how == "mode":
        meta = ["# vehicle: AUViking", "# mode: " + rng.choice(["tank", "swim", ""])]
    elif how == "short":
        rows = rows[:3]
    elif how == "no-samples":
        for row in rows:
            row[4] = row[5] = ""
    elif how == "V-empty":
        for row in rows:
            row[2] = ""
    elif how == "bench-body":
        meta = ["# mode: bench"]
    text = "\n".join([*meta, ",".join(header), *(",".join(row) for row in rows)]) + "\n"
    if how == "empty":
        text = ""
    elif how == "header-only":
        text = "\n".join([*meta, ",".join(header)]) + "\n"
    files = good_files()
    files["log.csv"] = text.encode() if how != "garbage" else b"t,V1\n\xff\xfe\x00\n"
    return Case("log", f"fit: {how}", command("fit", veh="auviking"), ["{D}/log.csv"], files)


TABLE_FAULTS = [
    ("empty", ""),
    ("header only", "body.mass\n"),
    ("unknown column", "body.mass,drag.bogus\n31,1\n"),
    ("column twice", "body.mass,body.mass\n31,32\n"),
    ("ragged", "body.mass,drag.cd[0]\n31,1\n32\n"),
    ("text cell", "body.mass\nheavy\n"),
    ("nan cell", "body.mass\nnan\n"),
    ("inf cell", "body.mass\ninf\n"),
    ("negative mass", "body.mass\n31\n-1\n"),
    ("zero area", "drag.area[0]\n0\n"),
    ("no name", "body.mass,,\n1,2,3\n"),
    ("negative dbeta glob", "thrusters.*.dbeta\n-0.5\n"),
    ("zero direction", "thrusters.port.direction[0]\n0\n"),
    ("indefinite inertia", "body.inertia[0][1]\n5\n"),
]


def gen_table(rng: random.Random) -> Case:
    what, text = rng.choice(TABLE_FAULTS)
    files = good_files()
    files["tab.csv"] = text if rng.random() < 0.9 else b"body.mass\n\xff\xfe\n"
    return Case("table", f"sweep --variants: {what}", command("sweep-table"), ["{D}/tab.csv"],
                files)


POSITIVE = ["body.mass", "drag.area[1]", "thrusters.*.K1", "thrusters.port.radius", "rho", "g",
            "body.dimensions[0]", "thrusters.starboard.gamma", "thrusters.vertical.duct_area"]
NON_NEGATIVE = ["drag.cd[2]", "thrusters.vertical.dbeta", "body.buoyancy", "drag.rotational[0]",
                "body.added_mass[3]", "thrusters.*.cl_max"]
ANY = [*POSITIVE, *NON_NEGATIVE, "drag.cp_pos[0][2]", "thrusters.port.position[1]",
       "body.center_of_buoyancy[2]", "thrusters.*.pitch"]
SET_SYNTAX = ["body.mass", "=3", "drag.cd[3]=1", "drag.cd[0][0]=1", "drag.cx=1",
              "thrusters.bow.gamma=1", "body.inertia[0][1]=5", "body.inertia[2][2]=-1",
              "thrusters.port.direction[0]=0", "thrusters.*.direction[0]=0", "bogus=1",
              "body.inertia[3][0]=1", "thrusters..gamma=1"]


def bad_assignment(rng: random.Random) -> str:
    r = rng.random()
    if r < 0.3:
        return f"{rng.choice(POSITIVE)}={rng.choice(['-1', '0', '-1e-9', '-32'])}"
    if r < 0.45:
        return f"{rng.choice(NON_NEGATIVE)}={rng.choice(['-1', '-0.001'])}"
    if r < 0.7:
        return f"{rng.choice(ANY)}={rng.choice(['nan', 'inf', '-inf', 'x', '', '1e999', '1,2'])}"
    return rng.choice(SET_SYNTAX)


def gen_set(rng: random.Random) -> Case:
    cmd = rng.choice(["simulate", "sweep", "fit", "make-logs", "optimize", "estimate"])
    item = bad_assignment(rng)
    return Case("set", f"{cmd} --set {item}", [*command(cmd), "--set", item], ["--set"],
                good_files())


VARY_RANGES = ["1:2", "1:2:0", "1:2:-3", "a:2:3", "1:inf:3", "nan:1:2", "1:2:2.5", "1:2:1",
               "1:2:x", "", "1::3"]


def gen_vary(rng: random.Random) -> Case:
    r = rng.random()
    if r < 0.4:
        item = f"{rng.choice(ANY)}={rng.choice(VARY_RANGES)}"
    elif r < 0.6:
        item = f"{rng.choice(POSITIVE)}={rng.choice(['-1:1:3', '0:1:2', '-5:-1:2'])}"
    elif r < 0.7:
        item = f"body.mass=30:34:{rng.choice(['100000000000', '10000000000000'])}"
    else:
        item = rng.choice(["drag.cd[0]", "=1:2:3", "drag.nonsense=1:2:3", "drag.cd[5]=1:2:3",
                           "thrusters.bow.gamma=1:2:3", "thrusters.port.direction[0]=0:0:1",
                           "body.inertia[0][1]=4:5:2"])
    items = [item]
    if rng.random() < 0.2:  # the same field twice, or two columns setting one path
        items = ["drag.cd[0]=1:2:2", rng.choice(["drag.cd[0]=1:2:2", "drag.cd=1:2:2"])]
    argv = ["sweep", "{D}/veh.toml", "--scenario", "{D}/sc.toml", "--out", "{D}/sweep.csv"]
    for it in items:
        argv += ["--vary", it]
    return Case("vary", f"--vary {' --vary '.join(items)}", argv, ["--vary"], good_files())


FIT_FAULTS = [
    (["--free", "drag.cdx"], ["drag.cdx"]),
    (["--free", ""], ["--free"]),
    (["--free", "drag.cd[9]"], ["drag.cd[9]"]),
    (["--free", "thrusters.bow.gamma"], ["thrusters.bow.gamma"]),
    (["--free", "drag.cd,body.bogus"], ["body.bogus"]),
    (["--start", "drag.cd[0]=-1"], ["--start"]),
    (["--start", "drag.cd[0]=0"], ["--start"]),
    (["--start", "drag.cd[0]=x"], ["--start"]),
    (["--start", "drag.cd[0]=nan"], ["--start"]),
    (["--start", "drag.cd[0]"], ["--start"]),
    (["--start", "drag.rotational[0]=1"], ["--start"]),
    (["--start", "bogus=1"], ["--start"]),
    (["--bound", "drag.cd=2:1"], ["bound"]),
    (["--bound", "drag.cd=a:b"], ["--bound"]),
    (["--bound", "drag.cd=1"], ["--bound"]),
    (["--bound", "drag.bogus=1:2"], ["drag.bogus"]),
    (["--bound", "drag.rotational=1:2"], ["bound"]),
    (["--bound", "drag.cd=2:3"], ["bound", "starting value"]),
    (["--noise", "z=-1"], ["--noise"]),
    (["--noise", "z=0"], ["--noise"]),
    (["--noise", "zz=1"], ["--noise"]),
    (["--noise", "z=x"], ["--noise"]),
    (["--noise", "z"], ["--noise"]),
    (["--tie", "drag.rotational"], ["tie"]),
    (["--tie", "bogus"], ["bogus"]),
    (["--transform", "drag.cd=cubic"], ["transform"]),
    (["--transform", "drag.rotational=log"], ["transform"]),
    (["--transform", "drag.cd=upper"], ["upper"]),
    (["--free-initial", "bogus"], ["free initial state"]),
    (["--dt", "-1"], ["--dt"]),
    (["--dt", "1e-12"], ["--dt"]),
    (["--piece", "0"], ["--piece"]),
    (["--segment", "-1"], ["--segment"]),
    (["--time-limit", "0"], ["--time-limit"]),
    (["--global-starts", "-1"], ["--global-starts"]),
    (["--max-iterations", "0"], ["--max-iterations"]),
    (["--noise-rounds", "0"], ["--noise-rounds"]),
    (["--rse-threshold", "0"], ["--rse-threshold"]),
    (["--corr-threshold", "1.5"], ["--corr-threshold"]),
    (["--initial-window", "0"], ["--initial-window"]),
    (["--workers", "0"], ["--workers"]),
    (["--workers", "two"], ["--workers"]),
    (["--truth", "{D}/missing.toml"], ["missing.toml"]),
]


def gen_fit_expr(rng: random.Random) -> Case:
    extra, names = rng.choice(FIT_FAULTS)
    argv = command("fit")
    if extra[0] == "--free":
        argv[argv.index("--free") + 1] = extra[1]
    else:
        argv = argv + extra
    return Case("fit", f"fit {' '.join(extra)}", argv, names, good_files())


DESIGN_FAULTS = [
    (["--design", "drag.cd[0]=2:1"], ["--design"]),
    (["--design", "drag.cd[0]=a:b"], ["--design"]),
    (["--design", "drag.cd[0]"], ["--design"]),
    (["--design", "bogus=0:1"], ["bogus"]),
    (["--design", "drag.cd[0]=0.5:2:3"], ["--design"]),
    (["--design", "drag.cd[0]=0:inf"], ["--design"]),
    (["--objective", "bogus"], ["objective"]),
    (["--objective", "pitch=-1"], ["objective"]),
    (["--objective", "pitch=x"], ["objective"]),
    (["--objective", "pitch=0"], ["objective"]),
    (["--maxiter", "0"], ["--maxiter"]),
    (["--gtol", "0"], ["--gtol"]),
    (["--grid", "1"], ["--grid"]),
    (["--grid", "a"], ["--grid"]),
    (["--grid", "2,3"], ["--grid"]),
    (["--grid", "100000000000"], ["--grid"]),
    (["--objective-fn", "no_such_module_xyz:f"], ["--objective-fn"]),
    (["--devices", "0"], ["--devices"]),
]


def gen_design(rng: random.Random) -> Case:
    extra, names = rng.choice(DESIGN_FAULTS)
    argv = ["optimize", "{D}/veh.toml", "--scenario", "{D}/sc.toml"]
    argv += extra if extra[0] == "--design" else ["--design", "drag.cd[0]=0.5:2", *extra]
    if extra[0] != "--objective":
        argv += ["--objective", "pitch"]
    return Case("design", f"optimize {' '.join(extra)}", argv, names, good_files())


METRIC_FAULTS = [
    ("m", ["--metric"]),
    ("m=no_such_module_xyz:f", ["metric"]),
    ("m=math:no_such_fn", ["metric"]),
    ("=math:sin", ["--metric"]),
    ("m={D}/missing.py:f", ["missing.py"]),
    ("m={D}/bad.py:f", ["metric"]),
    ("m={D}/vec.py:f", ["metric"]),
    ("distance={D}/vec.py:g", ["metric"]),
    ("m=math", ["metric"]),
]


def gen_metric(rng: random.Random) -> Case:
    item, names = rng.choice(METRIC_FAULTS)
    files = good_files()
    files["bad.py"] = "raise RuntimeError('broken module')\n"
    files["vec.py"] = "def f(traj, vehicle):\n    return traj.x[:, 0]\n\n" \
                      "def g(traj, vehicle):\n    return traj.x[-1, 0]\n"
    argv = [*command("sweep"), "--metric", item]
    if rng.random() < 0.3:
        argv += ["--metric", item]
    return Case("metric", f"sweep --metric {item}", argv, names, files)


OPTION_FAULTS = [
    ("sweep", ["--chunk", "0"], ["--chunk"]),
    ("sweep", ["--devices", "0"], ["--devices"]),
    ("sweep", ["--num-processes", "2"], ["--coordinator"]),
    ("sweep", ["--process-id", "1"], ["--coordinator"]),
    ("sweep", ["--variants", "{D}/tab.csv"], ["not both"]),
    ("sweep", ["--plot", "{D}/p.png", "--vary", "rho=999:1000:2", "--vary",
               "g=9:10:2"], ["--plot"]),
    ("simulate", ["--scenario", "loop"], ["not a builtin"]),
    ("simulate", ["--dt", "0.003"], ["whole multiple"]),
    ("simulate", ["--output-dt", "0.0015"], ["whole multiple"]),
    ("simulate", ["--dt", "1", "--duration", "0.5"], ["longer than"]),
    ("make-logs", ["--gaps", "-1"], ["--gaps"]),
    ("make-logs", ["--noise-scale", "-1"], ["--noise-scale"]),
    ("make-logs", ["--noise-scale", "nan"], ["--noise-scale"]),
    ("make-logs", ["--dt", "0"], ["--dt"]),
    ("make-logs", ["--dt", "0.003"], ["--dt 0.003"]),
    ("make-logs", ["--dt", "1e-9"], ["--dt"]),
    ("make-logs", ["--bench-duration", "-1"], ["--bench-duration"]),
    ("make-logs", ["--bench", "bow"], ["--bench"]),
    ("make-logs", ["--bench", "9"], ["--bench"]),
    ("make-logs", ["--bench", "port", "--bench", "port"], ["--out-dir"]),
    ("make-logs", ["--scenarios", "loop"], ["--scenarios"]),
    ("estimate", ["--cd", "1", "2"], ["--cd"]),
    ("estimate", ["--inertia", "1", "2"], ["--inertia"]),
    ("estimate", ["--cb", "0", "0", "5"], ["--cb"]),
    ("estimate", ["--cg", "0", "0", "1"], ["--cg"]),
    ("estimate", ["--rho", "0"], ["--rho"]),
    ("estimate", ["--buoyancy", "-1"], ["--buoyancy"]),
    ("estimate", ["--thrusters", "{D}/missing.toml"], ["missing.toml"]),
    ("calibrate", ["--max-iterations", "0"], ["--max-iterations"]),
    ("calibrate", ["--report", "{D}/c.txt"], ["--report"]),
    ("reproduce", ["--dpi", "10"], ["--dpi"]),
]


def gen_option(rng: random.Random) -> Case:
    cmd, extra, names = rng.choice(OPTION_FAULTS)
    if cmd in ("calibrate", "reproduce"):
        argv = [cmd, *extra, "--out", "{D}/cal.toml" if cmd == "calibrate" else "{D}/rep"]
    else:
        argv = [*command(cmd), *extra]
    return Case("option", f"{cmd} {' '.join(extra)}", argv, names, good_files())


def gen_output(rng: random.Random) -> Case:
    files = good_files()
    files["file"] = "not a folder"
    kind = rng.choice(["input", "input", "folder", "suffix", "unwritable", "file-parent",
                       "same", "out-dir-file"])
    cmd = rng.choice(["simulate", "sweep", "fit", "optimize", "estimate", "make-logs"])
    base = command(cmd)
    option = {"simulate": "--out", "sweep": "--out", "fit": "--out", "optimize": "--out",
              "estimate": "--out", "make-logs": "--out-dir"}[cmd]

    def with_option(opt, value):
        argv = list(base)
        if opt in argv:
            argv[argv.index(opt) + 1] = value
        else:
            argv += [opt, value]
        return argv

    if kind == "out-dir-file" or (cmd == "make-logs" and kind in ("file-parent", "suffix")):
        argv = command("make-logs")
        argv[argv.index("--out-dir") + 1] = "{D}/file"
        return Case("output", "make-logs --out-dir FILE", argv, ["--out-dir"], files)
    if cmd == "make-logs":
        if kind == "input":  # the vehicle file where the truth would be written
            files["logs/truth.toml"] = files.pop("veh.toml")
            argv = base[:1] + ["{D}/logs/truth.toml"] + base[2:]
            return Case("output", "make-logs over its vehicle", argv, ["--out-dir"], files)
        value = {"folder": "{D}/veh.toml", "unwritable": UNWRITABLE + "/logs",
                 "same": "{D}/file"}[kind]
        return Case("output", f"make-logs --out-dir {kind}", with_option("--out-dir", value),
                    ["--out-dir"], files)
    if kind == "input":
        inputs = {"simulate": ["{D}/veh.toml", "{D}/sc.toml"],
                  "sweep": ["{D}/veh.toml", "{D}/sc.toml"],
                  "fit": ["{D}/veh.toml", "{D}/log.csv"],
                  "optimize": ["{D}/veh.toml", "{D}/sc.toml"],
                  "estimate": ["{D}/thr.toml"]}[cmd]
        if cmd == "estimate":
            files["thr.toml"] = toml_doc({"thrusters": VEHICLE_DATA["thrusters"]})
            base = base + ["--thrusters", "{D}/thr.toml"]
        opt = rng.choice({"fit": ["--out", "--report", "--truth-out"]}.get(cmd, ["--out"]))
        if opt == "--truth-out":  # --truth is an input too
            files["truth.toml"] = files["veh.toml"]
            base = base + ["--truth", "{D}/truth.toml"]
            return Case("output", "fit --report = --truth", with_option("--report",
                        "{D}/truth.toml"), ["--report"], files)
        if cmd == "sweep" and rng.random() < 0.5:
            base = command("sweep-table")
            return Case("output", "sweep --out = --variants", with_option("--out", "{D}/tab.csv"),
                        ["--out"], files)
        return Case("output", f"{cmd} {opt} = input", with_option(opt, rng.choice(inputs)),
                    [opt], files)
    if kind == "folder":
        return Case("output", f"{cmd} {option} folder", with_option(
            option, rng.choice(["{D}", "{D}/", "{D}/logs/"])), [option], files)
    if kind == "suffix" and cmd in ("simulate", "sweep", "fit", "optimize"):
        suffix = rng.choice([".xyz", ".csv", ".toml", ".png2", ".json"])
        return Case("output", f"{cmd} --plot x{suffix}", with_option("--plot", "{D}/x" + suffix),
                    ["--plot"], files)
    if kind == "unwritable" or kind == "suffix":
        return Case("output", f"{cmd} {option} unwritable", with_option(
            option, UNWRITABLE + "/x.out"), [option], files)
    if kind == "file-parent":
        return Case("output", f"{cmd} {option} under a file", with_option(
            option, "{D}/file/x.out"), [option], files)
    # two outputs naming one file
    if cmd == "fit":
        argv = base + ["--report", "{D}/fitted.toml"]
        return Case("output", "fit --report = --out", argv, ["--report"], files)
    if cmd in ("simulate", "optimize"):
        argv = with_option("--out", "{D}/same.png") + ["--plot", "{D}/same.png"]
        return Case("output", f"{cmd} --plot = --out", argv, ["--plot"], files)
    if cmd == "sweep":
        argv = with_option("--out", "{D}/same.png") + ["--plot", "{D}/same.png"]
        return Case("output", "sweep --plot = --out", argv, ["--plot"], files)
    return Case("output", "estimate --out folder", with_option("--out", "{D}"), ["--out"], files)


GENERATORS = [gen_vehicle, gen_thrusters_file, gen_scenario, gen_log, gen_table, gen_set,
              gen_vary, gen_fit_expr, gen_design, gen_metric, gen_option, gen_output]


def cases(n: int, seed: int) -> list[Case]:
    rng = random.Random(seed)
    return [GENERATORS[i % len(GENERATORS)](rng) for i in range(n)]


# --------------------------------------------------------------------------------------------
# Running them


@pytest.fixture
def no_compute(monkeypatch):
    """Every command's compute replaced by a failure: every input here must be refused first."""
    import auvjax.design.gradient
    import auvjax.design.sweep
    import auvjax.integrate
    import auvjax.studies.calibration
    import auvjax.studies.reproduction
    import identification
    import identification.synthetic

    def fail(*a, **k):
        raise AssertionError("compute started")

    plan = auvjax.design.sweep._plan

    def sweep_checks_only(vehicle, scenario, variants, *, metrics=None, block=None,
                          theta_limit_deg=89.0, **kwargs):
        plan(vehicle, scenario, variants, metrics, block, theta_limit_deg)  # its own checks
        raise AssertionError("compute started")

    monkeypatch.setattr(auvjax.design.sweep, "sweep", sweep_checks_only)
    for module, name in [(auvjax.integrate, "simulate"),
                         (identification, "fit"), (auvjax.design.gradient, "optimize"),
                         (identification.synthetic, "make_free_log"),
                         (identification.synthetic, "make_bench_log"),
                         (auvjax.studies.calibration, "calibrate"),
                         (auvjax.studies.reproduction, "reproduce")]:
        monkeypatch.setattr(module, name, fail)
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run_case(case: Case, folder: Path, capsys) -> str | None:
    """Run one input; the reason it broke a promise, or None."""
    folder.mkdir()
    for name, content in case.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    before = snapshot(folder)
    argv = [a.replace("{D}", str(folder)) for a in case.argv]
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse: not what these inputs test
        return f"SystemExit {exc.code}"
    except AssertionError as exc:
        return f"{exc} (the input was not refused)"
    except Exception as exc:  # noqa: BLE001 - any escape is a broken promise
        return f"traceback: {type(exc).__name__}: {exc}"
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if "warning:" not in ln]
    names = [n.replace("{D}", str(folder)) for n in case.names]
    if status != 2:
        return f"exit status {status}: {err.strip()}"
    if "Traceback" in err or len(lines) != 1:
        return f"not one line on stderr: {err!r}"
    if not lines[0].startswith("auvjax ") or "error:" not in lines[0]:
        return f"not an auvjax error line: {lines[0]!r}"
    if not any(n in lines[0] for n in names):
        return f"the error names none of {names}: {lines[0]!r}"
    after = snapshot(folder)
    if after != before:
        changed = sorted(set(after.items()) ^ set(before.items()))
        return f"files changed or appeared: {changed[:3]}"
    for path in folder.rglob("*"):  # (no output at all, so no NaN either)
        if path.is_file() and str(path.relative_to(folder)) not in before:
            return f"output left behind: {path}"
    return None


def run_all(all_cases: list[Case], tmp_path: Path, capsys) -> int:
    failures = []
    for i, case in enumerate(all_cases):
        why = run_case(case, tmp_path / f"case{i:04d}", capsys)
        if why:
            failures.append(f"#{i} [{case.kind}] {case.what}: {why}")
    assert not failures, f"{len(failures)} of {len(all_cases)} inputs:\n" + "\n".join(
        failures[:20])
    return len(all_cases)


@pytest.mark.slow
def test_generated_bad_inputs_are_refused_in_one_line(tmp_path, capsys, no_compute):
    """168 generated bad inputs (seed 16), none compiled: all refused before compute."""
    batch = cases(FAST_COUNT, SEED)
    assert len({c.kind for c in batch}) == len(GENERATORS)
    tried = run_all(batch, tmp_path, capsys)
    assert tried == FAST_COUNT == 168
    with capsys.disabled():
        print(f"\nfuzz: {tried} generated bad inputs refused in one line, inputs unchanged")


@pytest.mark.slow
def test_many_more_generated_bad_inputs(tmp_path, capsys, no_compute):
    """1200 generated bad inputs from another seed."""
    tried = run_all(cases(SLOW_COUNT, SEED + 1), tmp_path, capsys)
    assert tried == SLOW_COUNT
    with capsys.disabled():
        print(f"\nfuzz (slow): {tried} generated bad inputs refused in one line")


def test_the_generators_make_valid_inputs_when_unmutated(tmp_path):
    """The base files the faults are made from are good (so each case has one fault)."""
    from auvjax.scenarios import load_scenario
    from identification.logs import read_log

    for name, text in good_files().items():
        (tmp_path / name).write_text(text)
    v = load_vehicle(tmp_path / "veh.toml")
    load_scenario(tmp_path / "sc.toml", v)
    assert len(read_log(tmp_path / "log.csv", v).t) == 200


# --------------------------------------------------------------------------------------------
# Issue 28: more families, a few cases each from a fixed seed
#
# - magnitudes: 1e300, 1e-300 and their kin in every numeric field of every input (vehicle,
#   scenario, sensor suite, log, bench sheet, variants table, options). The promise: refused in
#   one line before any compute, or, where the value is usable, a run that ends cleanly (0, or
#   1 and one line), every file it writes whole and without a NaN or an infinity;
# - duplicated columns in every CSV kind (log, bench sheet, variants table, sweep file read by
#   --resume): refused by name;
# - time units: a log's time column in ms, us, ns, minutes or hours: refused, or warned about
#   ("is the time column in seconds?") before any compute;
# - concurrent writers: every output (and a sweep's OUT.unfinished, under the same lock) held
#   by another writer: refused by name, nothing written;
# - SIGINT at a random point in every long command: exit 130 (or 0 if it had finished), every
#   output absent or whole, and a sweep's --resume finishing the same file.

ISSUE28_SEED = 28
MAGNITUDES = [1e300, -1e300, 1e-300, -1e-300, 1e154, 3e-154, 1e200]
SHEET = (Path(__file__).resolve().parents[2] / "shared" / "data" / "t200"
         / "t200_12V.csv").read_text()
T200_FILE = Path(__file__).resolve().parents[1] / "auvjax" / "data" / "thrusters" / "t200.toml"


@pytest.fixture
def no_compute_at_all(no_compute, monkeypatch):
    """no_compute, and the bench-sheet fit, the planner and the fit's step probe too."""
    from auvjax.design import experiment, planning
    from identification import steady, steps

    def fail(*a, **k):
        raise AssertionError("compute started")

    for module, name in [(steady, "fit_steady"), (experiment, "optimize_inputs"),
                         (planning, "predict"), (steps, "choose_fit_step")]:
        monkeypatch.setattr(module, name, fail)


def _numeric_leaves(data, prefix=""):
    """(path, setter) of every number in a nested TOML-like dict (lists element by element)."""
    out = []
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for k, v in items:
        where = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, bool) or isinstance(v, str):
            continue
        if isinstance(v, int | float):
            out.append((where, data, k))
        elif isinstance(v, dict | list):
            out += _numeric_leaves(v, where)
    return out


def gen_magnitude(rng: random.Random) -> Case:
    """One number, somewhere, replaced by a huge or tiny one."""
    value = rng.choice(MAGNITUDES)
    kind = rng.choice(["vehicle", "scenario", "sensors", "log", "sheet", "table", "option"])
    files = good_files()
    if kind in ("vehicle", "scenario"):
        data = deep(VEHICLE_DATA if kind == "vehicle" else SCENARIO_DATA)
        where, holder, key = rng.choice(_numeric_leaves(data))
        holder[key] = value
        files["veh.toml" if kind == "vehicle" else "sc.toml"] = toml_doc(data)
        argv = ["simulate", "{D}/veh.toml", "--scenario", "{D}/sc.toml", "--out", "{D}/out.csv"]
        return Case("magnitude", f"{kind} {where} = {value:g}", argv,
                    [f"{{D}}/{'veh' if kind == 'vehicle' else 'sc'}.toml"], files)
    if kind == "sensors":
        key = rng.choice(["rate", "noise"])
        files["s.toml"] = "[channels]\nz = { rate = 100, noise = 0.01 }\n".replace(
            {"rate": "100", "noise": "0.01"}[key], repr(value), 1)
        argv = ["make-logs", "{D}/veh.toml", "--scenarios", "dive", "--sensors", "{D}/s.toml",
                "--out-dir", "{D}/logs"]
        return Case("magnitude", f"sensors z.{key} = {value:g}", argv, ["{D}/s.toml"], files)
    if kind == "log":
        lines = LOG_TEXT.splitlines()
        row, col = rng.randrange(3, len(lines)), rng.randrange(len(lines[2].split(",")))
        cells = lines[row].split(",")
        cells[col] = repr(value)
        lines[row] = ",".join(cells)
        files["log.csv"] = "\n".join(lines) + "\n"
        return Case("magnitude", f"log line {row + 1} column {col} = {value:g}",
                    command("fit", veh="auviking"), ["{D}/log.csv"], files)
    if kind == "sheet":
        lines = SHEET.splitlines()
        row, col = rng.randrange(1, len(lines)), rng.randrange(6)
        cells = lines[row].split(",")
        cells[col] = repr(value)
        lines[row] = ",".join(cells)
        files["sheet.csv"] = "\n".join(lines) + "\n"
        return Case("magnitude", f"sheet line {row + 1} column {col} = {value:g}",
                    ["thruster", "fit", "{D}/sheet.csv", "--format", "bluerobotics",
                     "--no-compare", "--out", "{D}/t.toml"], ["{D}/sheet.csv"], files)
    if kind == "table":
        files["tab.csv"] = f"body.mass,drag.cd[0]\n31,{value!r}\n"
        return Case("magnitude", f"variants drag.cd[0] = {value:g}", command("sweep-table"),
                    ["{D}/tab.csv"], files)
    option = rng.choice(["--duration", "--dt", "--output-dt"])
    return Case("magnitude", f"simulate {option} {value:g}",
                [*command("simulate"), f"{option}={value!r}"], [option], files)


def magnitude_outcome(case: Case, folder: Path, capsys) -> str | None:
    """Refused in one line, or the checks passed and compute began (with the compute
    functions replaced): the reason either failed, or None. A value past what a data file may
    hold (auvjax.io.HUGE) in a log, sheet or sensor noise must be refused."""
    from auvjax.io import HUGE

    why = run_case(case, folder, capsys)
    if why == "SystemExit 2":  # argparse's own refusal of an option value: one usage error
        return None
    if why is None or why.endswith("(the input was not refused)"):
        value = float(case.what.rsplit("= ", 1)[-1]) if "= " in case.what else 0.0
        must = case.what.startswith(("log", "sheet", "sensors z.noise")) and abs(value) > HUGE
        if why is not None and must:
            return f"{why}: {value:g} is beyond {HUGE:g} and must be refused"
        return None
    return why


def test_huge_and_tiny_magnitudes_in_every_numeric_field(tmp_path, capsys, no_compute_at_all):
    rng = random.Random(ISSUE28_SEED)
    batch = [gen_magnitude(rng) for _ in range(42)]
    failures = [f"[{c.what}] {why}" for i, c in enumerate(batch)
                if (why := magnitude_outcome(c, tmp_path / f"m{i:03d}", capsys))]
    assert not failures, "\n".join(failures[:20])
    assert {c.what.split()[0] for c in batch} >= {"vehicle", "scenario", "log", "sheet"}


def whole_and_finite(folder: Path, before: dict) -> str | None:
    """Every file a command wrote parses (CSV rows all as long as the header, TOML, JSON) and
    holds no NaN or infinity; no temporary or lock file is left."""
    import csv
    import io
    import json

    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if not p.is_file() or before.get(rel) == hashlib.sha256(p.read_bytes()).hexdigest():
            continue
        if p.name.startswith(".") or p.suffix == ".lock":
            return f"left behind: {rel}"
        text = p.read_text(errors="replace") if p.suffix in (".csv", ".toml", ".json") else ""
        if p.suffix == ".csv":
            rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].startswith("#")]
            if len({len(r) for r in rows}) > 1:
                return f"{rel}: ragged rows (not whole)"
            if any(c.strip().lower() in ("nan", "inf", "-inf", "+inf") for r in rows for c in r):
                return f"{rel}: a NaN or infinite cell"
        elif p.suffix == ".toml":
            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as exc:
                return f"{rel}: not whole TOML ({exc})"
            if any(isinstance(h[k], float) and not math.isfinite(h[k])
                   for _, h, k in _numeric_leaves(data)):
                return f"{rel}: a NaN or infinite value"
        elif p.suffix == ".json":
            try:
                json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
            except ValueError as exc:
                return f"{rel}: not whole JSON, or NaN/inf ({exc})"
    return None


@pytest.mark.slow
def test_usable_magnitudes_run_cleanly_and_write_finite_files(tmp_path, capsys):
    """Vehicle and scenario values the checks let through (a mass of 1e-300 kg, a drag area of
    1e300 m^2), run for real (0.05 s, fixed step): they end 0, or 1 in one line, and every file
    written is whole and finite."""
    rng = random.Random(ISSUE28_SEED + 1)
    done, tried = 0, 0
    while done < 6 and tried < 60:
        tried += 1
        case = gen_magnitude(rng)
        if not case.what.startswith(("vehicle", "scenario")):
            continue
        folder = tmp_path / f"r{tried:03d}"
        folder.mkdir()
        for name, content in case.files.items():
            (folder / name).write_text(content if isinstance(content, str) else content.decode())
        before = snapshot(folder)
        capsys.readouterr()
        status = main([a.replace("{D}", str(folder)) for a in case.argv])
        err = [ln for ln in capsys.readouterr().err.strip().splitlines()
               if ln and "warning:" not in ln]
        assert status in (0, 1, 2), (case.what, status)
        if status:
            assert len(err) == 1 and "Traceback" not in err[0], (case.what, err)
        if status != 2:
            done += 1
        assert (why := whole_and_finite(folder, before)) is None, (case.what, why)
    assert done >= 3, "too few usable cases drawn"


@pytest.mark.parametrize("kind", ["log", "sheet", "table"])
def test_duplicated_columns_in_every_csv_kind_are_refused(kind, tmp_path, capsys,
                                                          no_compute_at_all):
    rng = random.Random(f"{ISSUE28_SEED}-{kind}")
    files = good_files()
    if kind == "log":
        lines = LOG_TEXT.splitlines()
        header = lines[2].split(",")
        header[rng.randrange(1, len(header))] = rng.choice(header)
        lines[2] = ",".join(header)
        files["log.csv"] = "\n".join(lines) + "\n"
        case = Case("dup", kind, command("fit", veh="auviking"), ["{D}/log.csv"], files)
    elif kind == "sheet":
        lines = SHEET.splitlines()
        header = lines[0].split(",")
        j = rng.randrange(1, len(header))
        header[j] = header[rng.randrange(j)]
        lines[0] = ",".join(header)
        files["sheet.csv"] = "\n".join(lines) + "\n"
        case = Case("dup", kind, ["thruster", "fit", "{D}/sheet.csv", "--format", "bluerobotics",
                                  "--no-compare"], ["{D}/sheet.csv", "appears twice"], files)
    else:
        files["tab.csv"] = "drag.cd[0],body.mass,drag.cd[0]\n1,31,1.1\n"
        case = Case("dup", kind, command("sweep-table"), ["{D}/tab.csv"], files)
    assert (why := run_case(case, tmp_path / "c", capsys)) is None, why


@pytest.mark.slow
def test_a_sweep_file_with_a_duplicated_column_is_refused_on_resume(tmp_path, capsys):
    out = tmp_path / "s.csv"
    argv = ["sweep", "--vary", "drag.cd[0]=1:2:2", "--duration", "0.05", "--dt", "0.01",
            "--out", str(out), "--quiet"]
    assert main(argv) == 0
    lines = out.read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    cells = lines[h].split(",")
    cells[-1] = cells[-2]
    lines[h] = ",".join(cells)
    out.write_text("\n".join(lines) + "\n")
    before = out.read_bytes()
    assert main([*argv, "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "Traceback" not in err[0], err
    assert out.read_bytes() == before


@pytest.mark.parametrize("unit, scale", [("ms", 1e3), ("us", 1e6), ("ns", 1e9),
                                         ("minutes", 1 / 60), ("hours", 1 / 3600)])
def test_a_log_time_column_in_other_units_is_refused_or_warned_of(unit, scale, tmp_path,
                                                                   capsys, no_compute_at_all):
    lines = good_log_text(300).splitlines()
    for i in range(3, len(lines)):
        cells = lines[i].split(",")
        cells[0] = repr(float(cells[0]) * scale)
        lines[i] = ",".join(cells)
    files = good_files()
    files["log.csv"] = "\n".join(lines) + "\n"
    case = Case("time", unit, command("fit", veh="auviking"), ["{D}/log.csv"], files)
    why = run_case(case, tmp_path / "c", capsys)
    if why and why.endswith("(the input was not refused)"):  # then it must have said so
        why = None if "is the time column in seconds?" in capsys.readouterr().err else why
    assert why is None, why


SHORT_RUN = ["{D}/veh.toml", "--scenario", "{D}/sc.toml"]
WRITERS = [
    ("simulate --out", ["simulate", *SHORT_RUN, "--out", "{D}/o.csv"], "{D}/o.csv"),
    ("simulate --plot", ["simulate", *SHORT_RUN, "--plot", "{D}/o.png"], "{D}/o.png"),
    ("sweep --out", [*command("sweep")], "{D}/sweep.csv"),
    ("fit --out", command("fit"), "{D}/fitted.toml"),
    ("fit --report", [*command("fit"), "--report", "{D}/fit.json"], "{D}/fit.json"),
    ("make-logs --out-dir", command("make-logs"), "{D}/logs"),
    ("optimize --out", [*command("optimize"), "--out", "{D}/best.toml"], "{D}/best.toml"),
    ("estimate --out", command("estimate"), "{D}/est.toml"),
    ("thruster fit --out", ["thruster", "fit", "{D}/sheet.csv", "--format", "bluerobotics",
                            "--no-compare", "--out", "{D}/t.toml"], "{D}/t.toml"),
    ("thruster predict --out", ["thruster", "predict", str(T200_FILE), "{D}/sheet.csv",
                                "--format", "bluerobotics", "--out", "{D}/p.csv"], "{D}/p.csv"),
    ("plan --out", ["plan", "auviking", "--free", "drag.cd", "--sensors", "typical", "--tank",
                    "20x8x4", "--runs", "1", "--duration", "5", "--out", "{D}/plan"],
     "{D}/plan"),
    ("plan --report", ["plan", "auviking", "--free", "drag.cd", "--sensors", "typical",
                       "--evaluate", "dive", "--report", "{D}/plan.json"], "{D}/plan.json"),
    ("calibrate --out", ["calibrate", "--out", "{D}/cal.toml"], "{D}/cal.toml"),
    ("reproduce --out", ["reproduce", "--out", "{D}/rep"], "{D}/rep"),
]


@pytest.mark.parametrize("what, argv, out", WRITERS, ids=[w for w, _, _ in WRITERS])
def test_an_output_another_writer_holds_is_refused_by_name(what, argv, out, tmp_path, capsys,
                                                           no_compute_at_all):
    """The other writer: another open file description's flock on OUT.lock (what a second
    process holds; the kernel sees two holders in one process the same way)."""
    import fcntl
    import os

    folder = tmp_path / "c"
    folder.mkdir()
    files = good_files()
    files["sheet.csv"] = SHEET
    for name, content in files.items():
        (folder / name).write_text(content)
    target = out.replace("{D}", str(folder))
    fd = os.open(target + ".lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, b"4242\n")
    try:
        before = snapshot(folder)
        capsys.readouterr()
        status = main([a.replace("{D}", str(folder)) for a in argv])
        err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "warning:" not in ln]
    finally:
        os.close(fd)
    assert status == 2, (what, err)
    assert len(err) == 1 and target in err[0] and "another auvjax command (process 4242)" \
        in err[0], (what, err)
    assert snapshot(folder) == before, what


LONG_COMMANDS = {  # name: (argv, the output whose lock says the command is past its checks)
    "simulate": (["simulate", "--duration", "20", "--out", "{D}/o.csv", "--plot", "{D}/o.png"],
                 "{D}/o.csv"),
    "sweep": (["sweep", "--vary", "drag.cd[0]=1:2:48", "--duration", "3", "--dt", "0.01",
               "--chunk", "4", "--devices", "1", "--out", "{D}/s.csv", "--quiet"], "{D}/s.csv"),
    "fit": (["fit", "auviking", "{L}/dive.csv", "--free", "drag.cd,thrusters.*.gamma", "--out",
             "{D}/f.toml", "--report", "{D}/f.json"], "{D}/f.toml"),
    "make-logs": (["make-logs", "--out-dir", "{D}/logs", "--scenarios", "dive,surge"],
                  "{D}/logs"),
    "optimize": (["optimize", "--duration", "3", "--dt", "0.01", "--design",
                  "drag.cd[0]=0.5:2", "--objective", "pitch", "--out", "{D}/b.toml"],
                 "{D}/b.toml"),
    "plan": (["plan", "auviking", "--free", "drag.cd", "--sensors", "typical", "--tank",
              "20x8x4", "--runs", "1", "--duration", "5", "--iterations", "2", "--starts", "2",
              "--out", "{D}/plan"], "{D}/plan"),
    "thruster fit": (["thruster", "fit", str(Path(__file__).resolve().parents[2] / "shared"
                                             / "data" / "t200" / "t200_12V.csv"),
                      "--format", "bluerobotics", "--out", "{D}/t.toml", "--report",
                      "{D}/t.json"], "{D}/t.toml"),
    "calibrate": (["calibrate", "--out", "{D}/c.toml", "--report", "{D}/c.md"], "{D}/c.toml"),
    "reproduce": (["reproduce", "--out", "{D}/rep", "--no-figures"], "{D}/rep"),
}


@pytest.mark.slow
def test_sigint_at_random_points_in_every_long_command(tmp_path, interruptible):
    """Every long command interrupted once, at a point drawn from a fixed seed (all at once, in
    parallel): exit 130 with 'interrupted' (or 0 if it had finished), no traceback or abort,
    every output absent or whole, no lock or temporary file left; the sweep's --resume then
    finishes the file an uninterrupted sweep writes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    env = dict(os.environ, AUVJAX_CACHE_DIR="")
    logs = tmp_path / "L"
    assert main(["make-logs", "--out-dir", str(logs), "--scenarios", "dive", "--quiet"]) == 0
    rng = random.Random(ISSUE28_SEED)
    runs = {}
    for name, (argv, out) in LONG_COMMANDS.items():
        folder = tmp_path / name.replace(" ", "-")
        folder.mkdir()
        cmd = [a.replace("{D}", str(folder)).replace("{L}", str(logs)) for a in argv]
        proc = interruptible([sys.executable, "-m", "auvjax.cli", *cmd], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lock = Path(out.replace("{D}", str(folder)) + ".lock")
        runs[name] = (proc, folder, [lock, rng.uniform(0.0, 4.0), None], cmd)
    # each is interrupted a random time after it holds its output's lock (past its start-up:
    # an interrupt while Python imports JAX is Python's, before any command code runs)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        pending = 0
        for proc, _, state, _ in runs.values():
            if proc.poll() is not None or state[2] == "sent":
                continue
            pending += 1
            if state[2] is None and state[0].exists():
                state[2] = time.monotonic() + state[1]
            if isinstance(state[2], float) and time.monotonic() >= state[2]:
                proc.send_signal(signal.SIGINT)
                state[2] = "sent"
        if not pending:
            break
        time.sleep(0.05)
    failures = [f"{name}: never held its output's lock" for name, (proc, _, state, _)
                in runs.items() if state[2] is None and proc.poll() is None]
    for proc, *_ in runs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for name, (proc, folder, _, cmd) in runs.items():
        err = proc.communicate(timeout=300)[1]
        if proc.returncode not in (0, 130) or "Traceback" in err or "terminate called" in err:
            failures.append(f"{name}: exit {proc.returncode}: {err.strip()[-300:]}")
        elif proc.returncode == 130 and "interrupted" not in err:
            failures.append(f"{name}: exit 130 without saying so: {err[-200:]!r}")
        elif (why := whole_and_finite(folder, {})) and not why.endswith(".unfinished"):
            failures.append(f"{name}: {why}")
        if name == "sweep" and not failures:
            resumed = subprocess.run([sys.executable, "-m", "auvjax.cli", *cmd, "--resume"],
                                     env=env, capture_output=True, text=True, timeout=300)
            ref = tmp_path / "ref.csv"
            whole = [a if a != str(folder / "s.csv") else str(ref) for a in cmd]
            assert main(whole) == 0
            if resumed.returncode != 0 or (folder / "s.csv").read_text() != _same_out(
                    ref.read_text(), ref, folder / "s.csv"):
                failures.append(f"sweep --resume: exit {resumed.returncode}, or another file: "
                                f"{resumed.stderr[-300:]}")
    assert not failures, "\n".join(failures)


def _same_out(text: str, ref: Path, out: Path) -> str:
    """The reference sweep's file as it would read written to ``out`` (its own name in the
    metadata replaced)."""
    return text.replace(str(ref), str(out)).replace(ref.name, out.name)

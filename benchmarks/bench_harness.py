"""The benchmarks' harness: JAX set up for timing, the sizes, the rows, timing, the formats.

Import this module before anything else that imports JAX (``run.py`` does, and so does every
``bench_*`` module): it turns the persistent XLA compilation cache off (compile times are
real), turns x64 on and applies auvjax's XLA settings before any JAX work.

    Bench        collects the rows of a run, prints each as it comes, keeps the named
                 measurements (``Bench.m``) the ratios and targets read
    timeit, aot  a median of repeated calls after a warm-up; an ahead-of-time compile, timed
    save_json, markdown, print_targets
                 the output formats: the JSON file, the markdown tables, the targets printed
"""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import sys
import time
import traceback
from pathlib import Path

os.environ["AUVJAX_CACHE_DIR"] = ""  # no persistent XLA cache: compile times are real
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import auvjax  # noqa: E402

auvjax.configure_xla()  # before any JAX work (import auvjax changes nothing)

# Sizes: (full, quick).
CONFIG = {
    "full": dict(
        duration=30.0, reps=5, ivp_reps=3, rk4_seconds=30.0,
        batch_sizes=(1, 8, 64, 512, 4096), batch_seconds=30.0, batch_reps=3, big_reps=2,
        vmap_batch=512, vmap_seconds=10.0, np_batch_steps=200,
        sharded_batches=(512, 4096), sweep_variants=1024,
        grad_seconds=30.0, grad_mem_seconds=(10.0, 30.0), grad_reps=3, grad_plain_reverse=True,
        grad_output_unrolled=True,
        peak_n=2048, fit_log_seconds=None, fit_max_iterations=50, fit_ls_budget_s=1800.0,
        fit_free_initial="body", fit_dt=0.005,
    ),
    "quick": dict(
        duration=30.0, reps=3, ivp_reps=1, rk4_seconds=2.0,
        batch_sizes=(1, 64, 4096), batch_seconds=1.0, batch_reps=1, big_reps=1,
        vmap_batch=64, vmap_seconds=1.0, np_batch_steps=20,
        sharded_batches=(4096,), sweep_variants=256,
        grad_seconds=2.0, grad_mem_seconds=(1.0, 2.0), grad_reps=1, grad_plain_reverse=False,
        grad_output_unrolled=False,
        peak_n=1024, fit_log_seconds=3.0, fit_max_iterations=3, fit_ls_budget_s=15.0,
        fit_free_initial="body", fit_dt=0.005,
    ),
}


def apply_settings(mode: str, items: list[str]) -> str | None:
    """Apply ``--set KEY=VALUE`` items to ``CONFIG[mode]`` (JSON values; lists become tuples).

    Returns:
        The error message of the first unknown setting, or None.
    """
    for item in items:
        key, _, value = item.partition("=")
        if key not in CONFIG[mode]:
            return f"--set {item}: unknown setting; known: {', '.join(CONFIG[mode])}"
        try:
            CONFIG[mode][key] = json.loads(value)
        except json.JSONDecodeError:
            CONFIG[mode][key] = value
        if isinstance(CONFIG[mode][key], list):
            CONFIG[mode][key] = tuple(CONFIG[mode][key])
    return None


# --------------------------------------------------------------------------------------------
# Rows and timing


class Bench:
    """Collects rows, prints them as they come, keeps named measurements for the ratios."""

    def __init__(self, mode: str, stream=sys.stdout):
        self.mode = mode
        self.cfg = CONFIG[mode]
        self.rows: list[dict] = []
        self.m: dict[str, float] = {}
        self.store: dict = {}  # arrays shared between sections
        self.stream = stream
        self.section = ""
        self.t_start = time.perf_counter()

    def add(self, name, value, unit="", note="", key=None, **extra):
        row = dict(section=self.section, name=name, value=value, unit=unit, note=note, **extra)
        if key is not None:
            row["key"] = key
            if isinstance(value, int | float) and value is not None:
                self.m[key] = float(value)
        self.rows.append(row)
        self.stream.write(format_row(row) + "\n")
        self.stream.flush()
        return value

    def run_section(self, name, fn):
        self.section = name
        t0 = time.perf_counter()
        self.stream.write(f"\n== {name} ==\n")
        try:
            fn(self)
        except Exception as exc:  # a failed row is reported, the rest go on
            tb = traceback.format_exc(limit=4)
            self.add("ERROR", None, note=f"{type(exc).__name__}: {exc}", traceback=tb)
            self.stream.write(tb)
        self.add("section wall time", time.perf_counter() - t0, "s")


def format_value(v, unit):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return str(v)
    a = abs(v)
    if a != 0 and (a >= 1e6 or a < 1e-3):
        s = f"{v:.3g}"
    elif a >= 100:
        s = f"{v:,.0f}"
    elif a >= 10:
        s = f"{v:.1f}"
    else:
        s = f"{v:.3g}"
    return f"{s} {unit}".strip()


def format_row(row):
    return f"  {row['name']:<58} {format_value(row['value'], row['unit']):>16}  {row['note']}"


def block(x):
    return jax.block_until_ready(x)


def timeit(fn, reps, warmup=1):
    """Median, min and all of ``reps`` timed calls after ``warmup`` untimed ones [s].

    ``timeit.cores`` is left at the process's CPU time / wall time over the timed calls (how
    many cores the work kept busy; below 1 on a loaded machine).
    """
    for _ in range(warmup):
        block(fn())
    ts = []
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    for _ in range(reps):
        t0 = time.perf_counter()
        block(fn())
        ts.append(time.perf_counter() - t0)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    timeit.cores = cpu / sum(ts) if sum(ts) > 0 else float("nan")
    return statistics.median(ts), min(ts), ts


def aot(fn, *args, **kwargs):
    """(compiled, lower seconds, compile seconds) of jax.jit(fn) at these arguments."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn, **kwargs).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    return compiled, t1 - t0, time.perf_counter() - t1


def load_avg():
    try:
        return os.getloadavg()
    except OSError:
        return None


def machine_info():
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import scipy

    devs = jax.devices()
    return dict(
        cpu=cpu, cores=os.cpu_count(),
        auvjax_fold_loops=os.environ.get("AUVJAX_FOLD_LOOPS", "1"), platform=platform.platform(),
        python=platform.python_version(), jax=jax.__version__, numpy=np.__version__,
        scipy=scipy.__version__, devices=f"{len(devs)} x {devs[0].platform} "
        f"({devs[0].device_kind})", load_avg_start=load_avg(),
        compilation_cache_dir=jax.config.jax_compilation_cache_dir,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
    )


def bench_of(mode: str, rows: list[dict]) -> Bench:
    """A Bench holding ``rows`` and their named measurements (for the targets)."""
    b = Bench(mode, stream=open(os.devnull, "w"))
    b.rows = rows
    b.m = {r["key"]: float(r["value"]) for r in rows
           if "key" in r and isinstance(r["value"], int | float)
           and not isinstance(r["value"], bool)}
    return b


def save_json(path: str, data: dict) -> None:
    """Write ``data`` to ``path`` whole or not at all (a temporary file, then a rename)."""
    tmp = Path(f"{path}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


def print_targets(tg: list[dict], mode: str) -> None:
    """The targets as the run prints them at its end (met / missed / n/a)."""
    print("\n== targets (issue 6)" + (": at --quick sizes, indicative only" if mode == "quick"
                                       else "") + " ==")
    for r in tg:
        state = "n/a" if r["met"] is None else ("MET" if r["met"] else "missed")
        val = "-" if r["value"] is None else f"{r['value']:.4g}"
        print(f"  {r['target']:<62} {val:>12}  {r['target_value']:<22} {state}"
              + (f"  ({r['note']})" if r["note"] else ""))


def markdown(data: dict) -> str:
    """The results as markdown: machine, one table per section, then the targets."""
    mi = data["machine"]
    out = [f"Machine: {mi['cpu']}, {mi['cores']} cores, {mi['devices']}; {mi['platform']}; "
           f"Python {mi['python']}, jax {mi['jax']}, numpy {mi['numpy']}, scipy {mi['scipy']}. "
           f"Mode `{data['mode']}`; load average {_load(mi.get('load_avg_start'))} at the start, "
           f"{_load(mi.get('load_avg_end'))} at the end; total {mi.get('wall_s', 0):.0f} s.", ""]
    if mi.get("parts"):  # assembled from runs of single sections
        out[0] += " Assembled from runs of the same machine, one after another: " + "; ".join(
            f"{p['sections']} ({p['wall_s']:.0f} s, load average {_load(p['load_avg_start'])} "
            f"at its start)" for p in mi["parts"]) + "."
    if mi.get("merged"):
        mg = mi["merged"]
        om = mg.get("machine") or {}
        out[0] = out[0] + (
            f" That is the run of the last section(s); the {', '.join(mg['sections'])} rows are "
            f"from an earlier run (`--merge`; its "
            f"machine: {om.get('cpu')}, {om.get('cores')} cores, load average "
            f"{_load(om.get('load_avg_start'))} at its start).")
        out.append("")
    if not data.get("complete", True):
        out.insert(0, "**Incomplete run** (interrupted; the sections below are the ones done).\n")
    section = None
    for r in data["rows"]:
        if r["name"] == "section wall time":
            continue
        if r["section"] != section:
            section = r["section"]
            out += ["", f"**{section}**", "", "| measurement | value | note |",
                    "| --- | --- | --- |"]
        note = str(r.get("note", "")).replace("|", "/")
        name = r["name"].strip().replace("|", "\\|")
        out.append(f"| {name} | {format_value(r['value'], r['unit'])} | {note} |")
    quick = " (at --quick sizes: indicative only)" if data["mode"] == "quick" else ""
    out += ["", f"**targets (issue 6){quick}**", "", "| target | value | wanted | met | note |",
            "| --- | --- | --- | --- | --- |"]
    for t in data["targets"]:
        val = "-" if t["value"] is None else f"{t['value']:.4g}"
        met = "n/a" if t["met"] is None else ("yes" if t["met"] else "no")
        out.append(f"| {t['target'].strip()} | {val} | {t['target_value']} | {met} | "
                   f"{t.get('note', '')} |")
    return "\n".join(out) + "\n"


def _load(la):
    return "?" if not la else "/".join(f"{x:.1f}" for x in la)

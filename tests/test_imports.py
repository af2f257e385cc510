"""What importing auvjax does to the process (nothing), and who turns XLA's loop folding on.

``import auvjax`` (and ``identification``) leaves ``os.environ`` as it was; the CLI's entry point
and ``auvjax.configure_xla()`` add the loop-folding option to ``XLA_FLAGS``; the opt-out
``AUVJAX_FOLD_LOOPS=0`` holds for both, the fit command included. Each case runs in a fresh
interpreter (the option only acts before JAX's backend starts). Also the layers' import graph
(``docs/architecture.md``), no private name across modules, no function over 60 lines (80 in
benchmarks/) and no module over 600.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from auvjax.xla import OPTION


def _run(code: str, **env) -> dict:
    full = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "AUVJAX_FOLD_LOOPS")}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_leaves_the_environment_unchanged():
    res = _run("import json, os; before = dict(os.environ)\n"
               "import auvjax, identification, auvjax.cli, auvjax.commands.fit\n"
               "print(json.dumps({'same': dict(os.environ) == before}))")
    assert res["same"] is True


@pytest.mark.slow
def test_cli_and_configure_fold_loops_and_the_opt_out_holds_everywhere():
    cli = ("import json, os\nfrom auvjax.cli import main\n"
           "try:\n    main(['fit', '--help'])\nexcept SystemExit:\n    pass\n"
           "print(json.dumps({'flags': os.environ.get('XLA_FLAGS', '')}))")
    lib = ("import json, os, auvjax\nok = auvjax.configure_xla()\n"
           "print(json.dumps({'flags': os.environ.get('XLA_FLAGS', ''), 'ok': ok}))")
    assert OPTION in _run(cli)["flags"]
    res = _run(lib)
    assert OPTION in res["flags"] and res["ok"] is True
    assert OPTION not in _run(cli, AUVJAX_FOLD_LOOPS="0")["flags"]
    res = _run(lib, AUVJAX_FOLD_LOOPS="0")
    assert OPTION not in res["flags"] and res["ok"] is False
    # a user's own setting of the option is kept as it is
    mine = f"--xla_backend_extra_options={OPTION}=4096"
    assert _run(lib, XLA_FLAGS=mine)["flags"] == mine


# The layers of docs/architecture.md: a module imports only from its own layer or lower ones,
# and no private name (a leading underscore) of another module.
LAYERS = {
    0: ("auvjax", "auvjax.errors", "auvjax.xla", "auvjax.state", "auvjax.vehicle",
        "auvjax.fields", "auvjax.vehicle_file", "auvjax.textparse",
        "auvjax.kinematics", "auvjax.attitude", "auvjax.thruster", "auvjax.esc", "auvjax.dynamics",
        "auvjax.inputs", "auvjax.timegrid",
        "auvjax.solvers", "auvjax.rollouts", "auvjax.runs",
        "auvjax.integrate", "auvjax.stepsize", "auvjax.postprocess", "auvjax.io",
        "auvjax.logchannels", "auvjax.logfile", "auvjax.logwriter", "auvjax.logreader",
        "auvjax.scenarios", "auvjax.stand", "auvjax.hull", "auvjax.metrics", "auvjax.plotting",
        "auvjax.importing", "auvjax.transforms", "auvjax.bfgs", "auvjax.optimize"),
    1: ("identification",),
    2: ("auvjax.design", "auvjax.export"),
    3: ("auvjax.studies",),
    4: ("auvjax.commands", "auvjax.cli"),
}


def _layer(module: str):
    best = None
    for level, names in LAYERS.items():
        for n in names:
            if module == n or (n != "auvjax" and module.startswith(n + ".")):
                if best is None or len(n) > best[1]:
                    best = (level, len(n))
    return None if best is None else best[0]


def _modules():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = {}
    for package in ("auvjax", "identification"):
        for p in (root / package).rglob("*.py"):
            parts = p.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = p
    return out


def _imports(tree, mods):
    """(node, alias, target module) for each import of an auvjax or identification name in
    ``tree``: a module imported from a package counts as that module, any other name as the
    module it comes from."""
    import ast

    packages = ("auvjax", "identification")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith(packages):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    yield node, a, full if full in mods else node.module
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith(packages):
                    yield node, a, a.name


def test_the_layer_order_is_the_real_one():
    """Identification sits below design (the planner fits and predicts with it, never the
    other way), design and export below the studies, the commands on top: an import from
    identification into design is a layer violation."""
    assert _layer("auvjax.dynamics") < _layer("identification.fit") < _layer(
        "auvjax.design.planning") < _layer("auvjax.studies.calibration") < _layer(
        "auvjax.commands.fit")
    assert _layer("auvjax.export.fossen") == _layer("auvjax.design.sweep")
    assert _layer("identification.objective") < _layer("auvjax.design.experiment")


def test_layers_are_acyclic_and_no_private_name_crosses_a_module():
    import ast

    mods = _modules()
    assert all(_layer(m) is not None for m in mods), [m for m in mods if _layer(m) is None]
    bad = []
    for name, path in sorted(mods.items()):
        tree = ast.parse(path.read_text())
        level = _layer(name)
        aliases = {}
        for node, a, target in _imports(tree, mods):
            if isinstance(node, ast.ImportFrom):
                if target == f"{node.module}.{a.name}":
                    aliases[a.asname or a.name] = target
                if a.name.startswith("_") and not a.name.startswith("__") and target != name:
                    bad.append(f"{name}: imports the private {node.module}.{a.name}")
            else:
                aliases[a.asname or a.name.split(".")[0]] = a.name
            if _layer(target) > level:
                bad.append(f"{name} (layer {level}) imports {target} ({_layer(target)})")
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__") and aliases[node.value.id] != name):
                bad.append(f"{name}: uses the private {aliases[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(sorted(set(bad)))


MAX_FUNCTION_LINES = {"auvjax": 60, "identification": 60, "benchmarks": 80}
MAX_MODULE_LINES = 600  # auvjax/ and identification/ (tests and benchmarks aside)


def test_no_function_is_longer_than_its_limit():
    """Every function and method in auvjax/ and identification/ is at most 60 lines, in
    benchmarks/ at most 80, its def line to its last line (decorators aside, docstring
    included)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    long = []
    for package, limit in MAX_FUNCTION_LINES.items():
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > limit:
                        long.append(f"{path.relative_to(root)}:{node.lineno} {node.name} "
                                    f"({n} lines, limit {limit})")
    assert not long, "functions over their limit:\n" + "\n".join(long)


def test_no_module_is_longer_than_600_lines():
    """Modules of one job: none in auvjax/ or identification/ over 600 lines."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    big = [f"{p.relative_to(root)} ({n} lines)" for package in ("auvjax", "identification")
           for p in sorted((root / package).rglob("*.py"))
           if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not big, f"modules over {MAX_MODULE_LINES} lines:\n" + "\n".join(big)


def test_no_two_modules_import_each_other():
    """The module graph has no cycle (each import counted, lazy and type-checking ones too; the
    packages' ``__init__`` files, which re-export, aside): integrate and scenarios had one."""
    import ast

    mods = _modules()
    hubs = {m for m, p in mods.items() if p.name == "__init__.py"}
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        graph[name] = {t for _, _, t in _imports(ast.parse(path.read_text()), mods)
                       if t in mods and t not in hubs and t != name}
    cycles = []
    state = {}

    def visit(m, path):
        state[m] = "open"
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                cycles.append(" -> ".join(path[path.index(t):] + [t]))
            elif t not in state:
                visit(t, path + [t])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)

"""What importing auvjax does to the process (nothing), and who turns XLA's loop folding on.

``import auvjax`` (and ``identification``) leaves ``os.environ`` as it was; the CLI's entry point
and ``auvjax.configure_xla()`` add the loop-folding option to ``XLA_FLAGS``; the opt-out
``AUVJAX_FOLD_LOOPS=0`` holds for both, the fit command included. Each case runs in a fresh
interpreter (the option only acts before JAX's backend starts).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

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

"""Issue 15: how large a uniform step the standard fit's own logs allow, whatever its stability.

    python benchmarks/step_on_logs.py      # about a minute on 2 cores

The four ``auvjax make-logs`` logs (dive, surge, turn, zigzag), each simulated from rest on its
own logged voltages by RK4 at 10 ms and IMEX at 20 and 40 ms, against RK4 at 1 ms: the largest
error over the log of the CG's position, the Euler angles and rates and the thrusters' Omega,
sampled every 40 ms. The voltages are logged every 10 ms and a step reads its input at its
start, middle and end, so a kink of the input inside a 40 ms step costs the method its order.
Results: ``benchmarks/step_on_logs.json`` (written whole, temp then rename).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CASES = (("rk4", 0.01), ("imex", 0.02), ("imex", 0.04))


def main() -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import auvjax

    auvjax.configure_xla()
    from auvjax import simulate
    from auvjax.inputs import VoltageProfile
    from auvjax.vehicle_file import load_vehicle
    from identification import read_log

    veh = load_vehicle("auviking")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "auvjax.cli", "make-logs", "--out-dir", "logs",
                        "--quiet"], cwd=tmp, check=True)
        for name in ("zigzag", "turn", "surge", "dive"):
            log = read_log(Path(tmp) / "logs" / f"{name}.csv", veh)
            p = log.voltage_profile(veh.n_thrusters)
            prof = VoltageProfile(p.times - log.t0, p.volts)
            duration = round(log.duration, 2)
            ref = np.asarray(simulate(veh, prof, duration, 1e-3, 0.04).x)
            for method, dt in CASES:
                e = np.abs(np.asarray(simulate(veh, prof, duration, dt, 0.04, method=method).x)
                           - ref)
                rows.append(dict(log=name, method=method, dt=dt,
                                 position_m=float(e[:, 6:9].max()),
                                 angles_rad=float(e[:, 9:12].max()),
                                 euler_rates_rad_s=float(e[:, 3:6].max()),
                                 omega_rad_s=float(e[:, 13::2].max())))
                print(json.dumps(rows[-1]), flush=True)
    target = HERE / "step_on_logs.json"
    tmp_path = target.with_suffix(".json.tmp")
    tmp_path.write_text(json.dumps(rows, indent=1) + "\n")
    tmp_path.replace(target)
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

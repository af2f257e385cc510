"""The BlueROV's T200s on their own ESCs: the numbers of examples/bluerov-liu/bluerov.toml's
thrusters fitted to the campaign's bench table (``../shared/data/bluerov-liu/measuredthrust.txt``:
thrust against u = (pwm - 1500) / 400, through the same AfroESCs with Blue Robotics' linearising
firmware).

    python benchmarks/bluerov_thrusters.py

The example's T200 (its motor and duct: ``auvjax/data/thrusters/t200.toml`` as fitted to Blue
Robotics' BLHeli sheets before issue 28, written out in ``bluerov.toml``) at a 16 V supply, with
four keys refitted by least squares on the table's 81 bollard points: the ESC's dead band and
minimum duty, the forward and reverse lift coefficients (the motor's constants kept). The
shipped ``t200.toml`` (refitted in issue 28: a start voltage, dbeta fitted) is scored on the
table as it stands. The dead band and the minimum duty trade along a line inside the table's
20-30 us step (24.70 us / 0.0234 and 25.60 us / 0.0257 both give rms 0.414 N, the start
deciding which the solver stops at); the example's 24.85 us / 0.0238 lies on it. Also tried,
and left out: a duty curve bent by an exponent (d0 + (1 - d0) f^e, what "linearising firmware"
suggests) fits no better (rms below), so the model keeps the linear duty.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

jax.config.update("jax_enable_x64", True)

from auvjax import esc  # noqa: E402
from auvjax import thruster as thr  # noqa: E402
from auvjax.vehicle_file import load_thrusters, load_vehicle  # noqa: E402

HERE = Path(__file__).resolve().parent
TABLE = HERE.parents[1] / "shared" / "data" / "bluerov-liu" / "measuredthrust.txt"
SUPPLY = 16.0


def _duty(pwm, db, d0, e=1.0, span=400.0):
    x = np.asarray(pwm) - 1500.0
    f = np.clip((np.abs(x) - db) / (span - db), 0.0, 1.0)
    return np.where(np.abs(x) > db, np.sign(x) * (d0 + (1.0 - d0) * f**e), 0.0)


def main() -> int:
    th0 = load_vehicle(HERE.parent / "examples/bluerov-liu/bluerov.toml").thrusters[0]
    shipped_t200 = load_thrusters(HERE.parent / "auvjax/data/thrusters/t200.toml")[0]
    d = np.loadtxt(TABLE, skiprows=1)
    T_meas, pwm = d[:, 0], 1500.0 + 400.0 * d[:, 1]

    def thrust(db, d0, cl, clr, e=1.0):
        th = dataclasses.replace(th0, cl_max=jnp.asarray(cl), cl_max_reverse=jnp.asarray(clr))
        return np.asarray(thr.bollard(th, 1000.0, jnp.asarray(_duty(pwm, db, d0, e) * SUPPLY))[2])

    volts = esc.duty(jnp.asarray(pwm), shipped_t200, SUPPLY) * SUPPLY
    shipped_res = np.asarray(thr.bollard(shipped_t200, 1000.0, volts)[2]) - T_meas
    # the dead band lies between the table's last zero (|u| = 0.05: 20 us) and its first
    # thrust (|u| = 0.075: 30 us); least squares alone cannot place it inside that step
    zero = np.abs(T_meas) == 0
    lo, hi = 400 * np.abs(d[zero, 1]).max(), 400 * np.abs(d[~zero, 1]).min()
    start = [0.5 * (lo + hi), 0.03, float(th0.cl_max), float(th0.cl_max_reverse)]
    lin = least_squares(lambda z: thrust(*z) - T_meas, start,
                        bounds=([lo, 0, 0.05, 0.05], [hi, 0.3, 1, 1]))
    bent = least_squares(lambda z: thrust(*z[:4], z[4]) - T_meas, [*lin.x, 1.0],
                         bounds=([lo, 0, 0.05, 0.05, 0.3], [hi, 0.3, 1, 1, 2]))
    rms = lambda r: float(np.sqrt(np.mean(r**2)))  # noqa: E731
    out = {
        "supply_V": SUPPLY,
        "shipped_t200": {"rms_N": rms(shipped_res), "max_N": float(np.abs(shipped_res).max())},
        "deadband_bounds_us": [float(lo), float(hi)],
        "fitted": dict(zip(("esc_deadband", "esc_min_duty", "cl_max", "cl_max_reverse"),
                           lin.x.round(4).tolist(), strict=True))
        | {"rms_N": rms(lin.fun), "max_N": float(np.abs(lin.fun).max())},
        "with_exponent": {"esc_exponent": float(bent.x[4]), "rms_N": rms(bent.fun)},
    }
    print(json.dumps(out, indent=1))
    (HERE / "bluerov_thrusters.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

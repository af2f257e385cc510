"""Write the notebooks (nbformat v4) from the cells below, and optionally execute them.

    python notebooks/build.py            # write notebooks/*.ipynb (no outputs)
    python notebooks/build.py --execute  # write, then run each top to bottom and save outputs

The notebooks are generated so that they are reviewable as code here; they import the
library and define no physics. Each reads ``AUVJAX_NOTEBOOK_QUICK=1`` (set by
``tests/test_notebooks.py``) to run shorter manoeuvres and smaller grids. Tooling: the
optional extra ``pip install -e ".[notebooks]"`` (nbformat, nbclient, ipykernel).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

SETUP = '''\
import os

QUICK = os.environ.get("AUVJAX_NOTEBOOK_QUICK") == "1"  # shorter runs, smaller grids (CI)

import auvjax
import jax

auvjax.configure_xla()  # XLA's loop folding, before any JAX work

jax.config.update("jax_enable_x64", True)
import dataclasses
import math

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
'''

MPL = '''
%matplotlib inline
plt.rcParams.update({"figure.dpi": 72, "figure.figsize": (9, 3.2), "axes.grid": True,
                     "grid.alpha": 0.3, "legend.fontsize": 8})
'''


def md(text: str):
    import nbformat

    return nbformat.v4.new_markdown_cell(text.strip("\n"))


def code(text: str):
    import nbformat

    return nbformat.v4.new_code_cell(text.strip("\n"))


# ---------------------------------------------------------------------------------------------
# 01: the model piece by piece


def notebook_01():
    return [
        md("""
# 01 · The AUViking model, piece by piece

The simulator implements the seed report's numerical model of AUViking
(`shared/reference/model.md`): a 6-DOF rigid body in Bryant angles, strip-theory added mass,
translational drag at the faces' centres of pressure, rotational drag, restoring forces and
three Healey four-quadrant thrusters. This notebook uses the **calibrated** vehicle
(`auviking-calibrated`: the reference estimates fitted to the seed's reported figures, see
`docs/reproduction/calibration.md`) and shows each piece: the state, the rotations, the
thruster map, the bollard curves, the seed's three manoeuvres, and the seed's first design
insight (the motors draw far more than their rated current)."""),
        code(SETUP + """
from auvjax import kinematics as kin
from auvjax.studies import reproduction
from auvjax import state as st
from auvjax import thruster as thr
from auvjax.scenarios import Scenario
""" + MPL + """
vehicle = auvjax.load_vehicle("auviking-calibrated")
reference = auvjax.load_vehicle("auviking")
print(vehicle.name, "thrusters:", vehicle.thruster_names, "| quick mode:", QUICK)"""),
        md("""
## The vehicle file

Every coefficient is an array leaf of a frozen pytree, addressed by a field path. The
calibration changed five of the model's estimates (net buoyancy, the centre of buoyancy's
height, the blade map's CLmax and CDmax, and the yaw drag K_r); everything else is the
reference vehicle's."""),
        code("""
from auvjax.fields import get_value, scalar_paths

changed = [p for p in scalar_paths(vehicle)
           if float(get_value(vehicle, p)) != float(get_value(reference, p))]
print(f"{'field':32s} {'reference':>12s} {'calibrated':>12s}")
for p in changed:
    print(f"{p:32s} {float(get_value(reference, p)):12.5g} {float(get_value(vehicle, p)):12.5g}")
W = float(vehicle.body.mass * vehicle.g)
print(f"\\nweight W = {W:.2f} N, buoyancy B = {float(vehicle.body.buoyancy):.3f} N: "
      f"net B - W = {float(vehicle.body.buoyancy) - W:+.3f} N")"""),
        md("""
## The state vector (seed eq. 35)

One module, `auvjax.state`, owns the layout: inertial velocity and Euler-angle rates, NED
position and Bryant angles, then per thruster the duct flow Ua and the propeller rate Omega
(12 + 2n = 18 elements). Body velocities are derived, v_B = R^T v_I and omega_B = T^-1 betadot."""),
        code("""
names = st.names(vehicle.n_thrusters)
print(len(names), "elements:")
print(", ".join(f"{i}:{n}" for i, n in enumerate(names)))
x = jnp.arange(st.size(3), dtype=float)
parts = st.split(x)
print("split ->", {k: np.asarray(v).tolist() for k, v in parts._asdict().items()})
assert np.array_equal(st.join(parts), x)"""),
        md("""
## Rotations: R (eq. 4, corrected) and the Euler-rate map T (eq. 6)

R maps body to inertial axes (Z-Y-X Bryant angles); the seed prints one sign of R wrong
(model.md), which would make R non-orthogonal. T maps body rates to Euler rates and is
singular at theta = +-90 deg, which is why runs stop at 89 deg."""),
        code("""
def as_matrix(m):
    return np.array([[float(e) for e in row] for row in m])

angles = np.radians([10.0, 20.0, 30.0])
tr = kin.trig(*[jnp.asarray(a) for a in angles])
R = as_matrix(kin.rotation(tr))
T = as_matrix(kin.euler_rate_map(tr))
print("R =\\n", R.round(4))
print("R^T R - I: max", np.abs(R.T @ R - np.eye(3)).max())
print("T T^-1 - I: max", np.abs(T @ as_matrix(kin.euler_rate_map_inv(tr)) - np.eye(3)).max())
thetas = np.radians(np.linspace(0, 89.5, 180))
cond = [np.linalg.cond(as_matrix(kin.euler_rate_map(kin.trig(jnp.asarray(0.1), jnp.asarray(t),
                                                               jnp.asarray(0.2)))))
        for t in thetas]
fig, ax = plt.subplots(figsize=(5, 3))
ax.semilogy(np.degrees(thetas), cond)
ax.set_xlabel("pitch theta [deg]")
ax.set_ylabel("condition number of T")
ax.set_title("T is singular at 90 deg");"""),
        md("""
## The thruster: Healey's four-quadrant map

The blade sees the duct flow Ua and the blade speed Up = 0.7 R Omega; lift and drag at the
effective angle of attack give the thrust T and the blade force F_p (whose torque 0.7 R F_p
loads the motor). Here the map over the (Ua, Omega) plane: all four quadrants, odd in
(Ua, Omega), and zero at rest. The dots are the steady bollard points at +-3, 6, 12 V."""),
        code("""
th = vehicle.thrusters[0]
c = thr.coefficients(th, vehicle.rho)
Ua, Om = np.meshgrid(np.linspace(-3, 3, 121), np.linspace(-250, 250, 121))
T, Fp = thr.propeller_forces(jnp.asarray(Ua), jnp.asarray(Om), c)
volts = jnp.asarray([-12.0, -6.0, -3.0, 3.0, 6.0, 12.0])
Ua_b, Om_b, T_b, tau_b, I_b = thr.bollard(th, vehicle.rho, volts)
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, Z, label in zip(axes, (T, Fp), ("thrust T [N]", "blade force F_p [N]")):
    lim = float(np.abs(Z).max())
    m = ax.pcolormesh(Ua, Om, np.asarray(Z), cmap="RdBu_r", vmin=-lim, vmax=lim, shading="auto")
    ax.contour(Ua, Om, np.asarray(Z), levels=[0.0], colors="k", linewidths=0.8)
    ax.plot(np.asarray(Ua_b), np.asarray(Om_b), "ko", ms=4, label="bollard points")
    fig.colorbar(m, ax=ax, label=label)
    ax.set_xlabel("duct flow Ua [m/s]")
    ax.set_ylabel("propeller rate Omega [rad/s]")
    ax.legend(loc="upper left")
axes[0].set_title("thrust over the four quadrants")
axes[1].set_title("blade force (motor load)");"""),
        md("""
Over the flow angle theta_f = atan2(Ua, Up) at a fixed total speed: the lift and drag
curves of the blade (sin 2 alpha_e and 1 - cos 2 alpha_e), resolved into thrust and blade
force. The calibration lowered CLmax and raised CDmax: less thrust per unit of motor load."""),
        code("""
ang = np.linspace(-np.pi, np.pi, 361)
V = 1.0  # m/s of total flow past the blade
fig, ax = plt.subplots(figsize=(7, 3.2))
for veh, ls in ((reference, "--"), (vehicle, "-")):
    cc = thr.coefficients(veh.thrusters[0], veh.rho)
    Tq, Fq = thr.propeller_forces(jnp.asarray(V * np.sin(ang)),
                                  jnp.asarray(V * np.cos(ang) / float(cc.up_per_omega)), cc)
    ax.plot(np.degrees(ang), np.asarray(Tq), ls, label=f"{veh.name}: T")
    ax.plot(np.degrees(ang), np.asarray(Fq), ls, label=f"{veh.name}: F_p")
ax.set_xlabel("flow angle theta_f [deg]")
ax.set_ylabel("force at 1 m/s [N]")
ax.legend(ncol=2);"""),
        md("""
## Bollard curves: thrust and current against voltage

The vehicle held still (bollard), and with the water passing at the surge speed: steady
thrust and motor current from the model's equations (Newton's method on Uadot = Omegadot = 0).
At U = 0 every velocity in the map scales with Omega, so T/I is constant: 1 N/A for the
reference (CLmax, CDmax were chosen for 14 N at 14 A), lower for the calibrated thruster,
which the seed's own speeds require."""),
        code("""
Vs = jnp.linspace(-12.0, 12.0, 49)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
for veh, ls in ((reference, "--"), (vehicle, "-")):
    for U in (0.0, 0.7):
        _, _, Tv, _, Iv = thr.bollard(veh.thrusters[0], veh.rho, Vs, U)
        lab = f"{veh.name}, U = {U:g} m/s"
        axes[0].plot(Vs, Tv, ls, label=lab)
        axes[1].plot(Vs, Iv, ls, label=lab)
axes[0].set_ylabel("thrust [N]")
axes[1].set_ylabel("current [A]")
for ax in axes:
    ax.set_xlabel("voltage [V]")
axes[0].legend()
_, _, T12, _, I12 = thr.bollard(vehicle.thrusters[0], vehicle.rho, jnp.asarray([12.0]))
print(f"calibrated bollard point at 12 V: T = {float(T12[0]):.2f} N, I = {float(I12[0]):.2f} A")"""),
        md("""
## The seed's three manoeuvres

Dive (the vertical thruster ramps to 12 V), surge (both horizontal thrusters ramp to 12 V;
with the fore-plane centre of pressure 1 in and 2 in above the CG) and turn (port thruster at
3 V). `auvjax reproduce` compares all of them with the seed's figures
(`docs/reproduction/README.md`); here the runs themselves."""),
        code("""
runs = reproduction.run_cases(vehicle, progress=print)
for name, out in runs.items():
    s = auvjax.summary(out, vehicle.n_thrusters)
    print(f"{name:10s} distance {s['distance']:6.2f} m, depth change {s['dz']:+6.2f} m, "
          f"rise {s['rise']:.2f} m, top speed {s['top_speed']:.3f} m/s, "
          f"yaw {s['yaw_change']:+.2f} rad")"""),
        code("""
d, su, s2, tu = runs["dive"], runs["surge"], runs["surge_2in"], runs["turn"]
fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
axes[0].plot(d["t"], d["z"]); axes[0].set_ylabel("depth z [m]"); axes[0].set_title("dive")
axes[1].plot(d["t"], d["current3"], label="current [A]")
axes[1].plot(d["t"], d["thrust3"], label="thrust [N]"); axes[1].legend()
axes[1].set_title("dive: vertical thruster")
axes[2].plot(d["t"], d["power_elec3"], label="electrical V I")
axes[2].plot(d["t"], d["power_shaft3"], label="shaft"); axes[2].set_ylabel("[W]")
axes[2].set_title("dive: power"); axes[2].legend()
for ax in axes:
    ax.set_xlabel("t [s]")
fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
for o, lab in ((su, "CP 1 in"), (s2, "CP 2 in")):
    axes[0].plot(o["t"], o["u"], label=lab)
    axes[1].plot(o["x"], -(o["z"] - o["z"][0]), label=lab)
    axes[2].plot(o["t"], np.degrees(o["theta"]), label=lab)
axes[0].set_ylabel("surge speed u [m/s]"); axes[0].set_xlabel("t [s]")
axes[1].set_xlabel("x [m]"); axes[1].set_ylabel("rise [m]"); axes[1].set_title("surge: path")
axes[2].set_ylabel("pitch [deg]"); axes[2].set_xlabel("t [s]")
axes[2].set_title("surge: pitch oscillation")
axes[0].legend()
fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
axes[0].plot(tu["y"], tu["x"]); axes[0].set_aspect("equal", adjustable="datalim")
axes[0].set_xlabel("y east [m]"); axes[0].set_ylabel("x north [m]"); axes[0].set_title("turn: path")
axes[1].plot(tu["t"], tu["psi"], label="yaw psi [rad]")
axes[1].plot(tu["t"], np.hypot(tu["u"], tu["v"]) * 10, label="speed x 10 [m/s]")
axes[1].set_xlabel("t [s]"); axes[1].legend(); axes[1].set_title("turn: yaw and speed");"""),
        md("""
## The motor-current insight (seed insight 1)

The seed: the motors draw about 14 A at 12 V, their maximum rated load is 5 A and they stall
at about 20 A, so they "need to be geared down, or powered at a lower voltage". The model's
motor (K1, K2, Kh of the seed's Table 1) has Ra = Kb/(K2 J); its stall current at 12 V is
V/Ra. Below: the steady surge (both horizontal thrusters) at lower voltages, and at 12 V with
an ideal reduction gear of ratio N (`auvjax.thruster.geared`: Kb and Km times N, rotor inertia
times N^2, at the propeller shaft), and what each costs in thrust and speed."""),
        code("""
Kb, J, Ra = (float(q) for q in thr.motor_constants(vehicle.thrusters[0]))
print(f"Kb = {Kb:.5f} V s/rad, J = {J:.3e} kg m^2, Ra = {Ra:.4f} ohm; stall current at 12 V "
      f"= {12.0 / Ra:.1f} A (seed: about 20 A), rated load 5 A")
duration = 15.0 if QUICK else 25.0
def steady_surge(veh, volts):
    sc = Scenario("surge_at", duration, {1: ((0.0, 0.0), (5.0, volts)), 2: ((0.0, 0.0), (5.0, volts))})
    o = auvjax.outputs(veh, auvjax.simulate(veh, sc.profile(veh), sc.duration, sc.dt, sc.output_dt))
    return o["current1"][-1], o["thrust1"][-1], o["u"][-1]

volt_levels = [4.0, 6.0, 8.0, 12.0] if QUICK else [3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0]
by_volt = np.array([steady_surge(vehicle, V) for V in volt_levels])
ratios = [1.0, 2.0, 3.0] if QUICK else [1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0]
def with_gear(veh, N):
    return dataclasses.replace(veh, thrusters=tuple(
        thr.geared(t, N) if t.name in ("port", "starboard") else t for t in veh.thrusters))
by_gear = np.array([steady_surge(with_gear(vehicle, N), 12.0) for N in ratios])
for name, xs, rows in (("V", volt_levels, by_volt), ("N", ratios, by_gear)):
    for x, (I, T, u) in zip(xs, rows):
        print(f"  {name} = {x:5.2f}: current {I:5.2f} A, thrust {T:5.2f} N, speed {u:.3f} m/s")"""),
        code("""
def at_current(xs, rows, I_target=5.0):
    I = rows[:, 0]
    order = np.argsort(I)
    x = float(np.interp(I_target, I[order], np.asarray(xs)[order]))
    return x, float(np.interp(I_target, I[order], rows[order, 2]))

V5, u_V5 = at_current(volt_levels, by_volt)
N5, u_N5 = at_current(ratios, by_gear)
u12 = float(by_volt[-1, 2])
print(f"at the rated 5 A: {V5:.1f} V gives {u_V5:.3f} m/s ({100 * u_V5 / u12:.0f}% of the "
      f"12 V speed); a {N5:.2f}:1 gear at 12 V gives {u_N5:.3f} m/s ({100 * u_N5 / u12:.0f}%)")
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
for ax, xs, rows, xlabel in ((axes[0], volt_levels, by_volt, "voltage [V] (no gear)"),
                             (axes[1], ratios, by_gear, "gear ratio N (12 V)")):
    ax.plot(xs, rows[:, 0], "o-", label="current [A]")
    ax.plot(xs, rows[:, 1], "s-", label="thrust [N]")
    ax.axhline(5.0, color="tab:green", ls="-.", lw=0.8, label="rated 5 A")
    ax2 = ax.twinx()
    ax2.plot(xs, rows[:, 2], "^-", color="tab:red", label="speed [m/s]")
    ax2.set_ylabel("steady speed [m/s]", color="tab:red")
    ax.set_xlabel(xlabel)
    ax.legend(loc="upper left")
axes[0].set_title("lower voltage")
axes[1].set_title("reduction gear");"""),
        md("""
Both remedies bring the current down to the rated load; the gear keeps much more of the
speed, because it lets the motor run nearer its efficient speed instead of starving it of
voltage (the printed numbers above are this run's). The vehicle held at the bollard and the
swimming vehicle tell the same story; the dive's vertical thruster is the same motor."""),
    ]


# ---------------------------------------------------------------------------------------------
# 02: identification from tank and bench logs


def notebook_02():
    return [
        md("""
# 02 · Identify coefficients from tank and bench logs

The team's job after the seed report: measure. Here the measurements are synthetic
(`identification.synthetic`): a "true" vehicle whose drag, rotational drag and duct
coefficients differ from the file's, swum through tank manoeuvres and a bench test, logged
at each sensor's rate with noise and dropouts, written as the log CSVs a tank would produce.
Then `identification.fit` recovers the coefficients with their uncertainty, the report says
what the logs cannot pin down, and a held-out log validates the fitted model."""),
        code(SETUP + """
import tempfile
from pathlib import Path

from auvjax.logwriter import write_log
from identification import (Settings, fit, fit_quality, noise_from_data, read_log, synthetic,
                            truth_comparison)
""" + MPL + """
start = auvjax.load_vehicle("auviking")           # what the team believes
truth = synthetic.perturbed_vehicle(start)        # what the vehicle really is (unknown to them)
folder = Path(tempfile.mkdtemp(prefix="auvjax-logs-"))
print("quick mode:", QUICK, "| logs in", folder)"""),
        md("""
## Make the logs

Free-swimming runs (each after 1 s at rest): the seed's dive, surge and turn, and a zigzag
of alternating differential thrust; plus a bench test of the port thruster through all four
quadrants (voltage steps while a towing carriage moves the water both ways)."""),
        code("""
names = ["dive", "surge", "zigzag", "turn"]
for name in names:
    sc = synthetic.SCENARIOS[name]
    if QUICK:
        sc = sc.with_times(duration=min(sc.duration, 10.0))
    cols, meta, order = synthetic.make_free_log(truth, sc, seed=names.index(name))
    write_log(folder / f"{name}.csv", cols, meta, order)
cols, meta, order = synthetic.make_bench_log(truth, thruster=0, duration=8.0 if QUICK else 20.0)
write_log(folder / "bench-port.csv", cols, meta, order)
print(sorted(p.name for p in folder.glob("*.csv")))
print((folder / "surge.csv").read_text().splitlines()[0:3])"""),
        code("""
logs = {p.stem: read_log(p, start) for p in sorted(folder.glob("*.csv"))}
for name, log in logs.items():
    counts = {c: int(np.isfinite(v).sum()) for c, v in log.channels.items()}
    print(f"{name:11s} {log.mode:5s} {log.duration:5.1f} s, channels:",
          ", ".join(f"{c}({n})" for c, n in counts.items()))
fig, axes = plt.subplots(1, 3, figsize=(13, 3.2))
for ax, ch in zip(axes, ("z", "psi", "current1")):
    t, y = logs["zigzag"].samples(ch) if ch != "z" else logs["dive"].samples(ch)
    ax.plot(t, y, ".", ms=2)
    ax.set_title(f"{'dive' if ch == 'z' else 'zigzag'}: {ch} (noisy, multi-rate, gaps)")
    ax.set_xlabel("t [s]");"""),
        md("""
## Fit the free-swimming logs

Drag coefficients, rotational drag and each thruster's duct coefficients gamma and dbeta are
free; the turn is held out for validation. `fit`'s defaults: Levenberg-Marquardt with
forward-mode Jacobians through the simulator, first on the first 4, 8, 16 s of every log and
then on the whole logs (continuation), with the initial pose and velocities of each log fitted
too (sensor noise in the first samples would otherwise bias the fit), and every channel
weighted by the noise its own data show."""),
        code("""
fit_logs = [logs[n] for n in ("dive", "surge", "zigzag")]
free = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"
result = fit(start, fit_logs, free, settings=Settings(dt=0.005), progress=None)
print(result.message, f"| {result.iterations} iterations, {result.wall_time_s:.1f} s "
      f"({result.compile_time_s:.1f} s compiling)")
truth_cmp = truth_comparison(result, truth)
print(f"{'parameter':28s} {'start':>8s} {'fitted':>9s} {'+- std':>8s} {'truth':>8s} "
      f"{'err/std':>8s}  identifiable")
for e in result.estimates:
    tc = truth_cmp[e.name]
    print(f"{e.name:28s} {e.initial:8.4g} {e.value:9.5g} {e.std_error:8.2g} {tc['truth']:8.4g} "
          f"{tc['error_in_std_errors']:+8.2f}  {'yes' if e.identifiable else 'NO'}")"""),
        md("""
## Uncertainty and identifiability

Standard errors come from the Gauss-Newton Hessian at the optimum (with the noise the data
show, widened if the residuals exceed it); a parameter is flagged when its relative standard
error exceeds 2% (that marginal error already carries every correlation). The warnings name
what these logs cannot pin down (and so what a further test should excite); a pair correlated
beyond 0.95 is a note that says which of their sum and difference the logs pin. Every channel
of every log is also checked against its noise: a misfit would be named here too."""),
        code("""
for w in result.warnings:
    print("warning:", w)
print("misfit:", result.misfit, "| worst channel:",
      max(result.checks, key=lambda c: c.rms_ratio))
n = len(result.estimates)
corr = np.asarray(result.correlation)[:n, :n]
fig, ax = plt.subplots(figsize=(6.5, 5.5))
m = ax.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1)
ax.set_xticks(range(n), [e.name.replace("thrusters.", "") for e in result.estimates],
              rotation=90, fontsize=7)
ax.set_yticks(range(n), [e.name.replace("thrusters.", "") for e in result.estimates], fontsize=7)
fig.colorbar(m, ax=ax, label="correlation")
ax.set_title("correlation of the estimates")
print({c: round(f.fit_percent, 2) for c, f in result.channels.items()})"""),
        md("""
## The bench log: a thruster on its own

The bench pins down what the free-swimming logs blur: one thruster's duct coefficients,
from thrust, current and rate measured while the carriage runs the water both ways."""),
        code("""
bench = fit(start, [logs["bench-port"]], "thrusters.port.gamma,thrusters.port.dbeta",
            settings=Settings(dt=0.001), progress=None)
for e in bench.estimates:
    tv = truth_comparison(bench, truth)[e.name]["truth"]
    print(f"{e.name:24s} {e.value:.5g} +- {e.std_error:.2g} (truth {tv:.5g}, "
          f"{'identifiable' if e.identifiable else 'NOT identifiable'})")
print("bench fit %:", {c: round(f.fit_percent, 2) for c, f in bench.channels.items()})"""),
        md("""
## Validate on the held-out turn

Simulate the turn log's own voltages with the fitted vehicle (and, for contrast, with the
starting one) and compare with what was measured: fit % = 100 (1 - |y - yhat| / |y - mean y|)
per channel, as MATLAB's `nlgreyest` reports it. The turn was not used in the fit."""),
        code("""
held = logs["turn"]
def simulate_log(veh, log):
    traj = auvjax.simulate(veh, log.voltage_profile(veh.n_thrusters), log.duration, 1e-3, 1e-2)
    return auvjax.outputs(veh, traj)

sims = {"start": simulate_log(start, held), "fitted": simulate_log(result.vehicle, held)}
print(f"{'channel':10s} {'start fit %':>12s} {'fitted fit %':>13s}")
quiet = []
for ch in held.channels:
    t, y = held.samples(ch)
    if np.std(y) < 5.0 * noise_from_data([held], ch):  # nothing but sensor noise in the turn
        quiet.append(ch)
        continue
    row = [fit_quality(y, np.interp(t, s["t"], s[ch])).fit_percent for s in sims.values()]
    print(f"{ch:10s} {row[0]:12.1f} {row[1]:13.1f}")
print("left out (only sensor noise in this run, fit % 0 for any model):", ", ".join(quiet))
fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
for ax, ch in zip(axes, ("psi", "r", "u")):
    t, y = held.samples(ch)
    ax.plot(t, y, ".", ms=2, color="0.5", label="measured")
    for name, s in sims.items():
        ax.plot(s["t"], s[ch], "--" if name == "start" else "-", label=name)
    ax.set_title(f"held-out turn: {ch}")
    ax.set_xlabel("t [s]")
axes[0].legend();"""),
    ]


# ---------------------------------------------------------------------------------------------
# 03: thruster placement


def notebook_03():
    return [
        md("""
# 03 · Thruster placement: sweeps, gradient-based design, and the seed's insight 2

The seed's second insight: "the shape of the hull makes the vehicle sensitive to thruster
placement". In surge the drag on the blunt fore plane acts at its centre of pressure (CP),
the thrust at the thrusters' height; any vertical offset between them pitches the vehicle,
the buoyancy's restoring moment balances it, and the pitched vehicle climbs. Here: a sweep
over thruster height and CP height (heat maps), the gradient-based design of the thruster
height, and a small sweep over the propeller size (insights 3 and 4). The calibrated
vehicle throughout."""),
        code(SETUP + """
from auvjax.design import gradient as design
from auvjax import state as st
from auvjax.design import sweep
from auvjax.scenarios import BUILTIN as SCENARIOS
from auvjax.design.plots import plot_grid_map

sweep.use_host_devices()  # one JAX CPU device per core: the sweep shards over them
""" + MPL + """
vehicle = auvjax.load_vehicle("auviking-calibrated")
surge = SCENARIOS["surge"].with_times(duration=15.0 if QUICK else 30.0)
print("devices:", jax.devices(), "| quick mode:", QUICK, "| surge", surge.duration, "s")"""),
        md("""
## Sweep: thruster height x fore-plane CP height

Both horizontal thrusters move together (`thrusters.port.position[2]` and `starboard`,
z down: negative is above the CG); the fore-plane CP from 2 in above the CG to the CG. Every
variant runs the surge; metrics are computed inside the compiled sweep. A user metric gives
the mean pitch over the last 5 s (the steady trim)."""),
        code("""
def trim_pitch_deg(traj, veh):
    theta = traj.x[:, st.ANGLES][:, 1]
    return jnp.degrees(jnp.mean(theta[-500:]))

n_thr, n_cp = (9, 5) if QUICK else (21, 11)
thr_z = "thrusters.port.position[2],thrusters.starboard.position[2]"
variants = sweep.grid(vehicle, {thr_z: f"-0.05:0.05:{n_thr}", "drag.cp_pos[0][2]": f"-0.0508:0:{n_cp}"})
res = sweep.sweep(vehicle, surge, variants, metrics={"trim_pitch": trim_pitch_deg})
print(f"{len(variants)} variants, {res.steps} RK4 steps each: {res.wall_s:.1f} s "
      f"({res.compile_s:.1f} s compiling), all ok: {bool(res.ok.all())}")"""),
        code("""
zt = res.column(thr_z) * 100
zc = res.column("drag.cp_pos[0][2]") * 100
maps = (("trim pitch [deg] (+: nose up)", res.column("trim_pitch"), "coolwarm"),
        ("height gained [m] (-: sank)", -res.column("depth_change"), "coolwarm"),
        ("largest |pitch| [deg]", np.degrees(res.column("max_abs_pitch")), "viridis"))
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for ax, (label, z, cmap) in zip(axes, maps):
    plot_grid_map(ax, fig, zt, zc, z, label, "thruster height z [cm] (negative: above the CG)",
                  "fore-plane CP z [cm]", cmap=cmap)
    if cmap == "coolwarm":  # centre the diverging colours on 0
        lim = float(np.nanmax(np.abs(z)))
        ax.collections[0].set_clim(-lim, lim)
    ax.plot([-5.08, 0], [-5.08, 0], "k--", lw=0.8, label="z_thr = z_cp")
    ax.plot([0.0], [-2.54], "w*", mec="k", ms=12, label="shipped")
axes[0].legend(loc="lower right")
axes[0].set_title("trim pitch: zero near z_thr = z_cp")
axes[1].set_title("height gained over the run")
axes[2].set_title("largest pitch");"""),
        md("""
The contours run parallel to the diagonal: what sets the pitch is the offset between the
thrust line and the drag's centre of pressure, not either height alone. The star is the
shipped design (thrusters at the CG's height, CP 1 in above it). How sensitive is it? The
slopes at the shipped CP, from the sweep:"""),
        code("""
cp_ship = -0.0254
at_cp = np.isclose(res.column("drag.cp_pos[0][2]"), cp_ship)
z_line = res.column(thr_z)[at_cp]
slope_pitch = np.polyfit(z_line * 100, res.column("trim_pitch")[at_cp], 1)[0]
slope_rise = np.polyfit(z_line * 100, res.column("rise")[at_cp], 1)[0]
at_thr = np.isclose(res.column(thr_z), 0.0)
slope_cp = np.polyfit(res.column("drag.cp_pos[0][2]")[at_thr] * 100,
                      res.column("trim_pitch")[at_thr], 1)[0]
print(f"1 cm of thruster height: {slope_pitch:+.2f} deg of trim pitch, {slope_rise:+.3f} m more "
      f"rise over the {surge.duration:g} s run")
print(f"1 cm of CP height:       {slope_cp:+.2f} deg of trim pitch")
print(f"the seed's CP uncertainty (1 in vs 2 in = 2.54 cm): {abs(slope_cp) * 2.54:.1f} deg of trim")"""),
        md("""
## Design by gradient: where should the thrusters go?

`auvjax.design.gradient.optimize` minimises the mean squared pitch plus the squared final rise
(deg^2 + cm^2) over the thruster height, by BFGS with the exact gradient (forward mode)
through the whole run; a batched grid of the same objective is the baseline."""),
        code("""
variables = design.parse_design(vehicle, [f"{thr_z}=-0.05:0.05"])
J = design.objective({"pitch": 1.0, "rise": 1.0})
best = design.optimize(vehicle, surge, variables, J, maxiter=20 if QUICK else 40)
grid = design.grid_search(vehicle, surge, variables, J, 11 if QUICK else 21)
print(f"BFGS: thruster z = {100 * best.values[0]:+.2f} cm, J = {best.objective:.4g} "
      f"(start {best.initial_objective:.4g}), {best.evaluations} evaluations, {best.wall_s:.1f} s")
print(f"grid ({grid.simulations} runs): best z = {100 * grid.best[0]:+.2f} cm, "
      f"J = {grid.best_objective:.4g}")
print(f"fore-plane CP height: {100 * float(vehicle.drag.cp_pos[0][2]):+.2f} cm")"""),
        code("""
fig, ax = plt.subplots(figsize=(6.5, 3.4))
ax.semilogy(grid.values[:, 0] * 100, grid.objective, "o-", ms=3, label="grid")
ax.semilogy(best.history[:, 0] * 100, best.history[:, -1], "x", label="BFGS evaluations")
ax.axvline(100 * float(vehicle.drag.cp_pos[0][2]), color="k", ls=":", label="CP height")
ax.set_xlabel("thruster height z [cm]")
ax.set_ylabel("objective [deg^2 + cm^2]")
ax.legend();"""),
        md("""
The optimum puts the thrust line within a few millimetres of the fore plane's centre of
pressure (the heights printed above), as the force balance of steady surge says it must
(thrust equals drag, so equal moment arms give no pitching moment); the small difference
comes from the acceleration, when the thrust exceeds the drag. That is what insight 2 means in numbers: with the blunt box hull the drag is
large at every speed and its CP on the curved upper shell is uncertain (the seed: "does not
have a clear center of pressure"), and each centimetre between thrust line and CP costs the
trim and rise printed above. A design that needs the thrusters within a centimetre of a
point the hull shape leaves uncertain is sensitive to placement. The check below moves the
CP to 2 in above the CG with the thrusters left at the optimum for 1 in:"""),
        code("""
moved = auvjax.set_values(best.vehicle, {"drag.cp_pos[0][2]": -0.0508})
for label, veh in (("optimised, CP 1 in", best.vehicle), ("optimised, CP 2 in", moved),
                   ("shipped, CP 1 in", vehicle)):
    o = auvjax.outputs(veh, auvjax.simulate(veh, surge.profile(veh), surge.duration, surge.dt,
                                            surge.output_dt))
    s = auvjax.summary(o, veh.n_thrusters)
    print(f"{label:20s} rise {s['rise']:.3f} m, max pitch {np.degrees(s['max_abs_pitch']):.2f} deg")"""),
        md("""
## Insights 3 and 4: propeller size and speed

A small sweep over the propeller radius (with the duct area pi R^2): more blade area gives
more thrust and speed, but also more load on a motor that is already beyond its rated
current."""),
        code("""
radii = np.array([1.25, 1.5, 1.75]) * 0.0254 if QUICK else np.array([1.0, 1.25, 1.5, 1.75, 2.0]) * 0.0254
props = sweep.table(vehicle, {"thrusters.*.radius": radii, "thrusters.*.duct_area": np.pi * radii**2},
                    source="propeller radius")
pr = sweep.sweep(vehicle, surge, props)
for R, u, I in zip(radii, pr.column("top_speed"), pr.column("peak_current")):
    print(f"R = {R / 0.0254:.2f} in: top speed {u:.3f} m/s ({u / 0.5144:.2f} knots), "
          f"peak current {I:.1f} A")"""),
        md("""
The shipped 3 in propeller (R = 1.5 in) already loads the motor past its rating; a bigger
one would need the gear reduction of notebook 01 all the more, while the speed gained is
modest. So the propeller size is sufficient, and the speed of about 0.7 m/s (1.4 knots) is
what these motors can give: the limit is the motor, as insight 1 says."""),
    ]

# ---------------------------------------------------------------------------------------------
# 04: plan a tank test


def notebook_04():
    return [
        md("""
# 04 · Plan a tank test

Tank time is the expensive part of identification. Before the vehicle gets wet, the
simulator can say what a set of runs will identify: the sensitivities of every logged channel
to every free coefficient are exact (forward mode through the simulator), so the Fisher
information of the logs, and from it the standard errors a fit will report, can be predicted.
And because that prediction is differentiable in the thruster inputs, the inputs can be
optimised for it, inside the tank's walls. This notebook goes from a sensor suite and a tank to
a plan (`auvjax plan --tank`), compares it with the usual manoeuvres, and then swims the plan on
a vehicle whose coefficients are 30% off the planning values to see the realised errors."""),
        code(SETUP + """
import tempfile
from pathlib import Path

from auvjax.design import experiment as ex
from auvjax.design import plan_plots
from auvjax.design.planning import predict
from auvjax.logwriter import write_log
from auvjax.scenarios import Scenario
from identification import fit, read_log, synthetic
from identification.sensors import load_sensors
""" + MPL + """
vehicle = auvjax.load_vehicle("auviking")
free = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"
suite = load_sensors("ahrs-dvl-tach", vehicle.n_thrusters, "free", base_rate=100.0)
tank = ex.parse_tank("20x8x4")                  # 20 m x 8 m x 4 m, start at its centre
runs, duration = (2, 10.0) if QUICK else (4, 30.0)
print("quick mode:", QUICK, "|", runs, "runs of", duration, "s | sensors:",
      {c: (s.rate, s.noise) for c, s in suite.items()})"""),
        md("""
## What the usual manoeuvres would identify

The standard identification runs (dive, surge, turn, zigzag), each a quarter of the tank time,
logged by the same sensors. The prediction is the fit's own linearisation of noise-free logs
of these runs, with each run's initial pose and velocities free as the fit has them."""),
        code("""
each = runs * duration / len(synthetic.SCENARIOS)
standard = [synthetic.SCENARIOS[n].with_times(duration=each) for n in synthetic.SCENARIOS]
std = predict(vehicle, standard, free, suite)
for e in std.estimates:
    print(f"{e.name:28s} rel. std error {100 * e.relative_std_error:8.3g}%  "
          f"{'identifiable' if e.identifiable else 'NOT: ' + '; '.join(e.reasons)}")"""),
        md("""
## The plan

Each run's thruster voltages are piecewise linear on 1.25 s knots within +-12 V, from rest at
the tank's centre. The criterion is D-optimal (log det of the information in log-coefficients)
and the constraints (0.5 m from every wall, the floor and the surface; roll and pitch under
30 deg) hold on the predicted path at the planning values and at coefficients 30% away.
Starts are screened first: half white noise on the knots, half rocking the vehicle at its roll
or pitch natural frequency (the restoring moment over the inertia with added inertia), since
roll and pitch damping show only while it rocks. Then every run's knots descend the
criterion's gradient, with a term that steers the plan towards the fit's verdict (every
relative standard error under 1.8%, every correlation within 0.9)."""),
        code("""
print("roll and pitch natural frequencies [rad/s]:", ex.modal_frequencies(vehicle).round(3))
grid = ex.InputGrid(duration, 1.25, 12.0, vehicle.n_thrusters)
model = ex.ExperimentModel(vehicle, free, suite, grid)
# quick mode (CI): the best screened starts only; the gradient descent is tested in tests/
settings = ex.PlanSettings(runs=runs, iterations=0 if QUICK else 40, starts=2 if QUICK else 32)
log_lines = []
plan = ex.optimize_inputs(model, tank, settings, progress=log_lines.append)
print("\\n".join(log_lines[: runs] + log_lines[-3:]))
print(f"optimised in {plan.seconds:.0f} s; least margin to the tank: "
      f"{plan.margins.min():.2f} m (planning values), {plan.margins_draws.min():.2f} m (draws)")
plan_plots.plot_inputs(None, plan, vehicle.thruster_names);"""),
        code("""
plan_plots.plot_paths(None, plan, tank);"""),
        md("""
The runs as scenarios (what `auvjax plan` writes as `run1.toml`, ...), predicted with the same
machinery as the standard manoeuvres:"""),
        code("""
s = tank.start_point()
scenarios = [Scenario(f"run{r + 1}", duration, grid.breakpoints(plan.volts[r]),
                      initial={"x": s[0], "y": s[1], "z": s[2]}) for r in range(runs)]
pred = predict(vehicle, scenarios, free, suite)
names = [e.name for e in pred.estimates]
plan_plots.plot_errors(None, names, [e.relative_std_error for e in pred.estimates],
                       [e.relative_std_error for e in std.estimates], 0.02);
print(f"D criterion: plan {pred.log_det:.5g}, standard {std.log_det:.5g}; largest relative "
      f"std error: plan {100 * pred.worst_rse:.3g}%, standard {100 * std.worst_rse:.3g}%")"""),
        md("""
## Swim it: realised against predicted

The plan's runs on a vehicle whose free coefficients are all 30% above the planning values,
logged with the suite's noise, then fitted from the planning values. A plan is only useful if
its prediction holds there: the errors within a few standard errors, the standard errors near
the predicted ones. (`benchmarks/plan_validation.py` does this on logs of the independent
plain-numpy model over several truths.)"""),
        code("""
values = {p.paths[0]: float(v) * 1.3 for p, v in
          zip(model.space.params, model.space.values(model.space.theta0()))}
truth = auvjax.set_values(vehicle, {q: values[p.paths[0]] for p in model.space.params
                                    for q in p.paths})
folder = Path(tempfile.mkdtemp(prefix="auvjax-plan-"))
logs = []
for i, sc in enumerate(scenarios):
    cols, meta, order = synthetic.make_free_log(truth, sc, seed=i, sensors=suite, rate=100.0)
    write_log(folder / f"{sc.name}.csv", cols, meta, order)
    logs.append(read_log(folder / f"{sc.name}.csv", vehicle))
res = fit(vehicle, logs, free, progress=None)
print("fit converged:", res.converged)
print(f"{'coefficient':28s} {'true':>8s} {'fitted':>8s} {'err/se':>7s} {'se/pred':>8s}")
for e, p in zip(res.estimates, pred.estimates):
    true = values[model.space.params[names.index(e.name)].paths[0]]
    print(f"{e.name:28s} {true:8.4g} {e.value:8.4g} {(e.value - true) / e.std_error:7.2f} "
          f"{e.std_error / p.std_error:8.2f}")"""),
        md("""
From the command line the same plan, with its run files, report and figures:

```
auvjax plan auviking --free "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta" \\
    --sensors ahrs-dvl-tach --tank 20x8x4 --runs 4 --duration 30 --out plan/
```
"""),
    ]



def notebook_05():
    return [
        md("""
# 05 · A real vehicle: from a bag to a fitted, validated model

The original BlueROV (Blue Robotics, 2015: six T200 thrusters on ESCs) in the tank of
Linkoping University, 2016: ROS 1 bags with the ESC pulse widths, a gyro and accelerometer at
~120 Hz on the autopilot's own clock, and a pressure sensor 0.15 m behind the CG
(`../shared/data/bluerov-liu/README.md`; the bags stay there, outside this repository). This
notebook imports the bags, fits the model on some runs as `examples/bluerov-liu/fit.sh` does,
and predicts runs the fit did not see, beside the model the campaign's authors published.
(Quick mode fits one short run for a few iterations: the numbers are then not the study's.)"""),
        code(SETUP + """
import sys
import tempfile
from pathlib import Path

from auvjax.importing import Window, import_log, load_map, prepare
from auvjax.logwriter import write_log
from identification import Settings, fit, read_log
from identification.plots import plot_log
from identification.predict import predict
""" + MPL + """
ROOT = Path.cwd().parent if Path.cwd().name == "notebooks" else Path.cwd()
BAGS = ROOT.parent / "shared" / "data" / "bluerov-liu" / "bags"
EXAMPLE = ROOT / "examples" / "bluerov-liu"
sys.path.insert(0, str(ROOT / "benchmarks"))
import liu_model  # the published model (numpy), benchmarks/liu_model.py

train = ["yaw_2"] if QUICK else ["all_2", "pitch_roll_1", "yaw_1", "sinAllA1F05", "stepDepth",
                                 "thruster6"]
test = ["all_3"] if QUICK else ["all_3", "pitch_roll_2", "yaw_2"]
print("bags:", BAGS, "| present:", BAGS.is_dir(), "| quick mode:", QUICK)"""),
        md("""
## Import

`auvjax import` with the example's map: the six pulse widths as held commands `C1..C6`, the gyro
`p q r` and the accelerometer `ax ay az` in body axes, the pressure as the sensor's depth. The
IMU's messages reach the bag 0-140 ms late and the autopilot's clock drifts from the bag's, so
each sample's time is its own `millis()` stamp mapped onto the bag clock through the lower
envelope of the receive delay. The closed-loop May runs (their topics have the controller's
`reference`) start 4 s after their first command, when the thrusters are enabled; the April
runs end at their last command, when the telegraph stops."""),
        code("""
imap = load_map(EXAMPLE / "map.toml")
folder = Path(tempfile.mkdtemp(prefix="bluerov_"))
logs = {}
for name in train + test:
    bag = next(BAGS.glob(name + "_2016*.bag"))
    src = prepare(bag, imap)
    start = 4.0 if any("reference" in t for t in src.source.topics()) else 0.0
    imported = import_log(src, imap, Window(start=start))
    path = folder / (bag.stem + ".csv")
    write_log(path, imported.columns, imported.metadata, imported.order)
    logs[name] = path
    print(f"{name:12s} {imported.summary()[:110]}")
vehicle = auvjax.load_vehicle(EXAMPLE / "bluerov.toml")
first = read_log(logs[train[0]], vehicle)
fig, ax = plt.subplots(2, 1, figsize=(9, 4.5), sharex=True)
for k in range(6):
    t, c = first.t[~np.isnan(first.commands[k])], first.commands[k][~np.isnan(first.commands[k])]
    ax[0].step(t, c, where="post", lw=0.8, label=f"C{k + 1}")
for c in "pqr":
    ax[1].plot(*first.samples(c), lw=0.6, label=c)
ax[0].set_ylabel("pulse width [us]"); ax[1].set_ylabel("gyro [rad/s]"); ax[1].set_xlabel("t [s]")
ax[0].legend(ncol=6); ax[1].legend(ncol=3); ax[0].set_title(train[0] + ": commands and gyro")
plt.show()"""),
        md("""
## Fit

`bluerov.toml` starts from the thesis's published values where it gives them (the damping, the
inertias, the centre of buoyancy) and from `auvjax estimate` and the T200 bench fit elsewhere.
Free: the rotational damping, quadratic and linear; the added inertias; the centre of
buoyancy's height; the lateral and side thrusters' heights; the gyro's bias (one IMU); per
log its initial depth, attitude and rates. The gyro and the depth are fitted, in the MRP
attitude chart (the vehicle tumbles), IMEX at 20 ms."""),
        code("""
free = ("drag.rotational,drag.rotational_linear,body.added_mass[3],body.added_mass[4],"
        "body.added_mass[5],body.center_of_buoyancy[2],thrusters.t6_lateral.position[2],"
        "thrusters.t3_port.position[2],thrusters.t4_stbd.position[2],instruments.gyro_bias")
train_logs = [read_log(logs[n], vehicle).without(["ax", "ay", "az"]) for n in train]
settings = Settings(dt=0.02, method="imex", free_initial=("z", "mrp1", "mrp2", "p", "q", "r"))
result = fit(vehicle, train_logs, free, tie=["thrusters.t[34]_*.position[2]"], settings=settings,
             continuation=False, global_starts=0, max_iterations=5 if QUICK else 500,
             progress=None)
print("converged:", result.converged, "|", result.iterations, "iterations,",
      f"{result.wall_time_s:.0f} s")
for e in result.estimates:
    print(f"{e.name:34s} {e.initial:9.4g} -> {e.value:9.4g} +- {e.std_error:.2g}")
for c, f in result.channels.items():
    print(f"fit on the training runs, {c}: {f.fit_percent:5.1f}%")"""),
        code("""
path = folder / "fit.png"
plot_log(result, train_logs[0].name, path)
from IPython.display import Image, display
display(Image(str(path)))"""),
        md("""
## Predict the runs it did not see

`auvjax predict`'s procedure: the first 2 s of each held-out run give its initial state, then
the model runs open loop from the logged commands to the end; per gyro channel the Fit over
t >= 2 s. The published model (the thesis's: 3-DOF angular, linear plus quadratic damping, the
bench table's thrust at once) is scored on the same logs, with a constant gyro bias from the
first 2 s."""),
        code("""
table = liu_model.thrust_table()
fig, axes = plt.subplots(len(test), 3, figsize=(12, 2.6 * len(test)), squeeze=False)
for i, name in enumerate(test):
    log = read_log(logs[name], result.vehicle)
    pred = predict(result.vehicle, log, 2.0, settings=Settings(dt=0.02, method="imex"))
    theirs = liu_model.predict(liu_model.read(logs[name]), 2.0, table)
    for j, c in enumerate("pqr"):
        p, ax = pred.channels[c], axes[i, j]
        ax.plot(p["t"], p["y"], color="0.5", lw=0.6, label="measured")
        ax.plot(p["t"], p["yhat"], lw=0.9, label=f"auvjax {pred.scores[c].fit_percent:.0f}%")
        ax.plot(theirs["t"], theirs["yhat"][:, j], lw=0.7, alpha=0.8,
                label=f"published {theirs['scores'][c]['fit_percent']:.0f}%")
        ax.axvspan(0, 2.0, color="tab:orange", alpha=0.12, lw=0)
        ax.set_title(f"{name}: {c}", fontsize=9); ax.legend(fontsize=7)
plt.tight_layout(); plt.show()"""),
        md("""
The whole study, three folds over the nine bags with every run and channel beside the
published model, is `python benchmarks/bluerov_cv.py`; its table and what decided each model
term are in `benchmarks/README.md` ("The BlueROV of the LiU campaign"). From the shell:

```bash
bash examples/bluerov-liu/fit.sh ../shared/data/bluerov-liu/bags out
auvjax predict out/fitted.toml out/logs/all_3_2016-04-18-15-04-50.csv --window 2 --plot all_3.png
```"""),
    ]


NOTEBOOKS = {
    "01_auviking_model.ipynb": notebook_01,
    "02_identify_from_tank_logs.ipynb": notebook_02,
    "03_thruster_placement.ipynb": notebook_03,
    "04_plan_a_tank_test.ipynb": notebook_04,
    "05_fit_a_real_vehicle.ipynb": notebook_05,
}


def build(names=None) -> list[Path]:
    """Write the notebooks (without outputs); returns their paths."""
    import nbformat

    paths = []
    for name, make in NOTEBOOKS.items():
        if names and name not in names:
            continue
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python",
                                     "name": "python3"}
        nb.metadata["language_info"] = {"name": "python"}
        nb.cells = make()
        path = HERE / name
        nbformat.validate(nb)
        nbformat.write(nb, str(path))
        paths.append(path)
    return paths


KERNEL = "auvjax-current-python"


def current_interpreter_kernel(folder: Path) -> str:
    """A kernelspec that runs ipykernel in this very interpreter (not whatever ``python`` is
    on the PATH), found through ``JUPYTER_PATH``; returns its name."""
    import json
    import os

    spec = Path(folder) / "kernels" / KERNEL
    spec.mkdir(parents=True, exist_ok=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (auvjax)", "language": "python",
    }))
    paths = [str(folder)] + [p for p in os.environ.get("JUPYTER_PATH", "").split(os.pathsep) if p]
    os.environ["JUPYTER_PATH"] = os.pathsep.join(paths)
    return KERNEL


def execute(path: Path, timeout: int = 1800, quick: bool = False, save: bool | None = None,
            ) -> tuple[float, object]:
    """Run a notebook top to bottom in a kernel of this interpreter.

    Args:
        path: the notebook; timeout: per cell [s]; quick: set ``AUVJAX_NOTEBOOK_QUICK=1``.
        save: write it back with its outputs (default: unless quick).

    Returns:
        (wall time [s], the executed notebook).

    Raises:
        nbclient.exceptions.CellExecutionError: a cell that raised (with its traceback).
    """
    import os
    import tempfile

    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(str(path), as_version=4)
    env = {k: os.environ.get(k) for k in ("AUVJAX_NOTEBOOK_QUICK", "JUPYTER_PATH")}
    os.environ["AUVJAX_NOTEBOOK_QUICK"] = "1" if quick else "0"
    try:
        with tempfile.TemporaryDirectory(prefix="auvjax-kernel-") as tmp:
            kernel = current_interpreter_kernel(Path(tmp))
            t0 = time.perf_counter()
            NotebookClient(nb, timeout=timeout, kernel_name=kernel,
                           resources={"metadata": {"path": str(path.parent)}}).execute()
            wall = time.perf_counter() - t0
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if save is None:
        save = not quick
    if save:
        nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python",
                                     "name": "python3"}
        for cell in nb.cells:
            cell.get("metadata", {}).pop("execution", None)
        nbformat.write(nb, str(path))
    return wall, nb


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--execute", action="store_true", help="run each and save it with outputs")
    p.add_argument("--quick", action="store_true", help="with --execute: quick mode, not saved")
    p.add_argument("names", nargs="*", help="notebook file names (default: all)")
    args = p.parse_args(argv)
    for path in build(args.names):
        print(f"wrote {path.relative_to(HERE.parent)}")
        if args.execute:
            wall, _ = execute(path, quick=args.quick)
            print(f"  executed in {wall:.0f} s" + (" (quick, not saved)" if args.quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())

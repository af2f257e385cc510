"""Focused figures of the reproduction, in the spirit of the seed's Figs. 19-27.

Each overlays the reference vehicle (dashed) and the calibrated one (solid), from the
outputs :func:`auvjax.studies.reproduction.run_cases` returns ({case: outputs}); each function
writes one PNG atomically and returns its caption.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from auvjax.plotting import plt, save_figure

__all__ = ["FIGURES", "dive_power", "dive_motor", "surge_thrust", "surge_motion",
           "surge_orientation", "turn_path", "turn_orientation"]

_DEG = 180.0 / np.pi
_STYLE = {"reference": dict(ls="--", lw=1.3), "calibrated": dict(ls="-", lw=1.6)}
_RATED_A, _STALL_A = 5.0, 20.0  # the seed's motors: max rated load ~5 A, stall ~20 A


def _finish(fig, axes, path, title, dpi):
    for a in np.ravel(axes):
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    fig.suptitle(title)
    save_figure(fig, path, dpi=dpi)


def _runs(o: Mapping[str, Mapping[str, dict]]):
    return [(name, o[name]) for name in ("reference", "calibrated") if name in o]


def _case(o, case: str):
    """(vehicle name, the case's outputs, its line style) for each vehicle in ``o``."""
    return [(name, r[case], _STYLE[name]) for name, r in _runs(o)]


def _surge_cases(o):
    """(outputs, legend label, line style) of both surge cases (fore CP 1 in and 2 in above
    the CG) of each vehicle, each case in its own colour."""
    colors = {"surge": "tab:blue", "surge_2in": "tab:orange"}
    return [(r[case], f"{name}, {label}", dict(_STYLE[name], color=colors[case]))
            for name, r in _runs(o)
            for case, label in (("surge", "CP 1 in"), ("surge_2in", "CP 2 in"))]


def _label(ax, panels, xlabel: str | None = "t [s]") -> None:
    """Each axis's (y label, title), and the x label of them all (None: leave it)."""
    for a, (ylabel, title) in zip(ax, panels, strict=True):
        a.set_ylabel(ylabel)
        a.set_title(title)
        if xlabel is not None:
            a.set_xlabel(xlabel)


def dive_power(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 19: motor power against torque, and electrical and shaft power in time."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for name, d, st in _case(o, "dive"):
        ax[0].plot(d["torque3"], d["power_elec3"], label=f"{name}: electrical V I", **st)
        ax[0].plot(d["torque3"], d["power_shaft3"], label=f"{name}: shaft", **st)
        ax[1].plot(d["t"], d["power_elec3"], label=f"{name}: electrical", **st)
        ax[1].plot(d["t"], d["power_shaft3"], label=f"{name}: shaft", **st)
    for a in ax:
        a.axhline(77.0, color="k", lw=0.8, ls=":", label="seed: 77 W")
    _label(ax, (("power [W]", "motor power vs torque"), ("power [W]", "power in time")))
    ax[0].set_xlabel("shaft torque [N m]")
    caption = "Dive: vertical thruster power (seed Fig. 19)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def dive_motor(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 20: motor current (against the motor's rated and stall currents), torque, rpm."""
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for name, d, st in _case(o, "dive"):
        ax[0].plot(d["t"], d["current3"], label=name, **st)
        ax[1].plot(d["t"], d["torque3"], label=name, **st)
        ax[2].plot(d["t"], d["rpm3"], label=name, **st)
    ax[0].axhline(14.0, color="k", lw=0.8, ls=":", label="seed: about 14 A")
    ax[0].axhline(_RATED_A, color="tab:green", lw=0.8, ls="-.", label="rated load 5 A")
    ax[0].axhline(_STALL_A, color="tab:red", lw=0.8, ls="-.", label="stall about 20 A")
    _label(ax, (("current [A]", "motor current"), ("shaft torque [N m]", "torque"),
                ("propeller [rpm]", "rate")))
    caption = "Dive: motor current, torque and rpm (seed Fig. 20)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def surge_thrust(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 22: thrust per horizontal thruster and the control voltage."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for name, d, st in _case(o, "surge"):
        ax[0].plot(d["t"], d["V1"], label=name, **st)
        ax[1].plot(d["t"], d["thrust1"], label=name, **st)
    ax[1].axhline(14.0, color="k", lw=0.8, ls=":", label="seed: about 14 N")
    _label(ax, (("V1 = V2 [V]", "control signal"), ("thrust per thruster [N]", "thrust")))
    inset = ax[1].inset_axes([0.55, 0.12, 0.4, 0.4])
    for name, r in _runs(o):
        d = r["surge"]
        m = d["t"] <= 1.5
        inset.plot(d["t"][m], d["thrust1"][m], **_STYLE[name])
    inset.set_title("first 1.5 s: the lag", fontsize=7)
    inset.tick_params(labelsize=6)
    caption = "Surge: thrust and control signal (seed Fig. 22)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def surge_motion(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Figs. 23-24: distance, rise and speed for the fore CP 1 in and 2 in above the CG."""
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.8), constrained_layout=True)
    for d, lab, st in _surge_cases(o):
        ax[0].plot(d["t"], d["x"], label=lab, **st)
        ax[1].plot(d["t"], -(d["z"] - d["z"][0]), label=lab, **st)
        ax[2].plot(d["t"], np.sqrt(d["u"] ** 2 + d["v"] ** 2 + d["w"] ** 2), label=lab, **st)
        ax[3].plot(d["x"], -(d["z"] - d["z"][0]), label=lab, **st)
    ax[1].axhline(0.6, color="tab:blue", lw=0.8, ls=":", label="seed: 0.6 m (1 in)")
    ax[1].axhline(1.2, color="tab:orange", lw=0.8, ls=":", label="seed: 1.2 m (2 in)")
    ax[2].axhline(0.7, color="k", lw=0.8, ls=":", label="seed: about 0.7 m/s")
    ax[0].axhline(18.0, color="k", lw=0.8, ls=":", label="seed: 18 m")
    _label(ax[:3], (("x north [m]", "distance"), ("rise above the start [m]", "rise"),
                    ("speed [m/s]", "speed")))
    _label(ax[3:], (("rise [m]", "path, side view"),), xlabel="x north [m]")
    caption = "Surge: vehicle motion, fore CP 1 in and 2 in above the CG (seed Figs. 23-24)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def surge_orientation(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 25: pitch and pitch rate in surge (the damped oscillation)."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for d, lab, st in _surge_cases(o):
        ax[0].plot(d["t"], d["theta"] * _DEG, label=lab, **st)
        ax[1].plot(d["t"], d["q"] * _DEG, label=lab, **st)
    _label(ax, (("pitch theta [deg]", "pitch"), ("pitch rate q [deg/s]", "pitch rate")))
    caption = "Surge: vehicle orientation (seed Fig. 25)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def turn_path(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 26: the turn's path seen from above, and its speed."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for name, d, st in _case(o, "turn"):
        ax[0].plot(d["y"], d["x"], label=name, **st)
        ax[1].plot(d["t"], np.sqrt(d["u"] ** 2 + d["v"] ** 2 + d["w"] ** 2), label=name, **st)
    ax[0].plot([0], [0], "go", label="start")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[1].axhline(0.1, color="k", lw=0.8, ls=":", label="seed: top speed about 0.1 m/s")
    _label(ax[:1], (("x north [m]", "path, top view"),), xlabel="y east [m]")
    _label(ax[1:], (("speed [m/s]", "speed"),))
    caption = "Turn: vehicle path and velocity (seed Fig. 26)"
    _finish(fig, ax, path, caption, dpi)
    return caption


def turn_orientation(o, path: str | os.PathLike, dpi: int = 100) -> str:
    """Fig. 27: roll, pitch and yaw in the turn, and the body rates."""
    fig, ax = plt.subplots(1, 3, figsize=(14, 3.8), constrained_layout=True)
    for name, d, st in _case(o, "turn"):
        ax[0].plot(d["t"], d["psi"], label=f"{name}", **st)
        ax[1].plot(d["t"], d["phi"] * _DEG, label=f"{name}: roll", **st)
        ax[1].plot(d["t"], d["theta"] * _DEG, label=f"{name}: pitch", **st)
        ax[2].plot(d["t"], d["r"] * _DEG, label=f"{name}: r", **st)
    ax[0].axhline(2 * np.pi, color="k", lw=0.8, ls=":", label="seed: 2 pi")
    _label(ax, (("yaw psi [rad]", "yaw"), ("[deg]", "roll and pitch (slight)"),
                ("yaw rate r [deg/s]", "yaw rate")))
    caption = "Turn: vehicle orientation (seed Fig. 27)"
    _finish(fig, ax, path, caption, dpi)
    return caption


FIGURES = (
    ("fig19_dive_power.png", dive_power),
    ("fig20_dive_motor.png", dive_motor),
    ("fig22_surge_thrust.png", surge_thrust),
    ("fig23_24_surge_motion.png", surge_motion),
    ("fig25_surge_orientation.png", surge_orientation),
    ("fig26_turn_path.png", turn_path),
    ("fig27_turn_orientation.png", turn_orientation),
)

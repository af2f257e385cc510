"""Figures (matplotlib, at the edge): a run in the spirit of the seed's Figs. 19-27."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auvjax.io import atomic_path  # noqa: E402

__all__ = ["plot_run", "save_figure"]


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> None:
    """Save a figure atomically and close it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=os.path.splitext(str(path))[1][1:] or "png")
    plt.close(fig)


def _per_thruster(ax, out, key, names, scale=1.0, ylabel="", title=None):
    t = out["t"]
    for k, name in enumerate(names, start=1):
        ax.plot(t, np.asarray(out[f"{key}{k}"]) * scale, label=name)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, loc="best")
    if title is not None:
        ax.set_title(title)


def _per_thruster_panels(ax, out, names, panels) -> None:
    """One panel per (key, ylabel, title), each a line per thruster."""
    for a, (key, ylabel, title) in zip(ax[:len(panels)], panels, strict=True):
        _per_thruster(a, out, key, names, ylabel=ylabel, title=title)


def _three(ax, out, keys, labels, scale=1.0, ylabel=""):
    for key, label in zip(keys, labels, strict=True):
        ax.plot(out["t"], np.asarray(out[key]) * scale, label=label)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, loc="best")


def _inputs_row(ax, out, names) -> None:
    """Voltages, thrust, duct flow and power against torque (Figs. 19, 22)."""
    _per_thruster_panels(ax, out, names, (("V", "voltage [V]", "control signal"),
                                          ("thrust", "thrust [N]", "thrust"),
                                          ("Ua", "duct flow Ua [m/s]", "duct flow speed")))
    for k, name in enumerate(names, start=1):
        ax[3].plot(out[f"torque{k}"], out[f"power_elec{k}"], label=name)
    ax[3].set_xlabel("shaft torque [N m]")
    ax[3].set_ylabel("electrical power [W]")
    ax[3].set_title("motor power vs torque")
    ax[3].legend(fontsize=7)


def _motor_row(ax, out, names, t) -> None:
    """Motor current, torque, propeller rate and power (Figs. 19-20)."""
    _per_thruster_panels(ax, out, names, (("current", "current [A]", "motor current"),
                                          ("torque", "torque [N m]", "shaft torque"),
                                          ("rpm", "propeller [rpm]", "propeller rate")))
    for k, name in enumerate(names, start=1):
        (line,) = ax[3].plot(t, out[f"power_elec{k}"], label=f"{name} electrical")
        ax[3].plot(t, out[f"power_shaft{k}"], "--", color=line.get_color(), label=f"{name} shaft")
    ax[3].set_ylabel("power [W]")
    ax[3].set_title("power (solid: V I, dashed: torque x rate)")
    ax[3].legend(fontsize=6, ncol=2)


def _position_row(ax, out) -> None:
    """Position, body velocity and the path from above and the side (Figs. 23, 24, 26)."""
    _three(ax[0], out, ("x", "y", "z"), ("x north", "y east", "z down"), ylabel="position [m]")
    ax[0].set_title("position (NED)")
    _three(ax[1], out, ("u", "v", "w"), ("u", "v", "w"), ylabel="body velocity [m/s]")
    ax[1].set_title("velocity (body)")
    ax[2].plot(out["y"], out["x"])
    ax[2].plot(out["y"][:1], out["x"][:1], "go", label="start")
    ax[2].plot(out["y"][-1:], out["x"][-1:], "rs", label="end")
    ax[2].set_xlabel("y east [m]")
    ax[2].set_ylabel("x north [m]")
    ax[2].set_aspect("equal", adjustable="datalim")
    ax[2].set_title("path, top view")
    ax[2].legend(fontsize=7)
    ax[3].plot(out["x"], out["z"])
    ax[3].invert_yaxis()
    ax[3].set_xlabel("x north [m]")
    ax[3].set_ylabel("depth z [m]")
    ax[3].set_title("path, side view")


def _orientation_row(ax, out, t) -> None:
    """Bryant angles, body rates, speed and acceleration (Figs. 25, 27)."""
    deg = 180.0 / np.pi
    _three(ax[0], out, ("phi", "theta", "psi"), ("phi", "theta", "psi"), deg, "angle [deg]")
    ax[0].set_title("orientation (Bryant angles)")
    _three(ax[1], out, ("p", "q", "r"), ("p", "q", "r"), deg, "body rate [deg/s]")
    ax[1].set_title("body rates")
    speed = np.sqrt(
        np.asarray(out["u"]) ** 2 + np.asarray(out["v"]) ** 2 + np.asarray(out["w"]) ** 2
    )
    ax[2].plot(t, speed)
    ax[2].set_ylabel("speed [m/s]")
    ax[2].set_title("speed through the water")
    _three(ax[3], out, ("udot", "vdot", "wdot"), ("udot", "vdot", "wdot"), ylabel="[m/s^2]")
    ax[3].set_title("body acceleration")


def plot_run(
    out: Mapping[str, np.ndarray],
    path: str | os.PathLike,
    thruster_names: Sequence[str],
    title: str = "",
    dpi: int = 110,
) -> None:
    """A 4 x 4 panel summary of one run, written atomically to ``path``.

    Rows: inputs and thrust (seed Figs. 19, 22); motor current, torque, rpm and power
    (Figs. 19-20); position, velocity and the path (Figs. 23, 24, 26); orientation and its
    rates (Figs. 25, 27).

    Args:
        out: :func:`auvjax.postprocess.outputs` of the run.
        thruster_names: labels in state order.
        dpi: resolution of a raster image.
    """
    names = list(thruster_names)
    fig, axes = plt.subplots(4, 4, figsize=(17, 13), constrained_layout=True)
    t = out["t"]
    _inputs_row(axes[0], out, names)
    _motor_row(axes[1], out, names, t)
    _position_row(axes[2], out)
    _orientation_row(axes[3], out, t)
    for a in axes[:, :].ravel():
        a.grid(True, alpha=0.3)
        if not a.get_xlabel():
            a.set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    save_figure(fig, path, dpi=dpi)

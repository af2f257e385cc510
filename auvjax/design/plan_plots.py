"""Figures of a tank-test plan: the planned inputs, the predicted paths in the tank, and the
predicted relative standard errors of the plan beside the standard manoeuvres."""

from __future__ import annotations

import numpy as np

from auvjax import state as st

__all__ = ["plot_inputs", "plot_paths", "plot_errors"]


def _finish(fig, path):
    """Save to ``path`` and close (the command), or return the open figure (path None: a
    notebook shows it)."""
    if path is None:
        return fig
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def plot_inputs(path, result, thruster_names):
    """One panel per run: each thruster's voltage over the run (knots marked); saved to
    ``path`` or, with None, returned open."""
    import matplotlib.pyplot as plt

    R = result.volts.shape[0]
    fig, axes = plt.subplots(R, 1, figsize=(8, 1.9 * R + 0.6), sharex=True, squeeze=False)
    for r, ax in enumerate(axes[:, 0]):
        for k, name in enumerate(thruster_names):
            ax.plot(result.times, result.volts[r, :, k], marker=".", label=name)
        ax.set_ylabel(f"run {r + 1}\nV [V]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=len(thruster_names))
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("planned thruster voltages (linear between knots)")
    fig.tight_layout()
    return _finish(fig, path)


def plot_paths(path, result, tank):
    """Top (x, y) and side (x, depth) views of every run's predicted path in the tank, at the
    planning values (solid) and at the coefficient draws (thin)."""
    import matplotlib.pyplot as plt

    s = np.asarray(tank.start_point())
    fig, (top, side) = plt.subplots(2, 1, figsize=(8, 7))
    for ax, (i, j), (w, h) in ((top, (0, 1), (tank.length, tank.width)),
                               (side, (0, 2), (tank.length, tank.depth))):
        ax.add_patch(plt.Rectangle((0, 0), w, h, fill=False, lw=1.5, color="k"))
        m = tank.margin
        ax.add_patch(plt.Rectangle((m, m), w - 2 * m, h - 2 * m, fill=False, ls=":",
                                   color="0.5"))
        for r in range(result.paths.shape[0]):
            p = result.paths[r][:, st.POS] + s
            line, = ax.plot(p[:, i], p[:, j], label=f"run {r + 1}")
        ax.plot(s[i], s[j], "k*", ms=10)
        if j == 2 and tank.depth_range is not None:
            for d in tank.depth_range:
                ax.axhline(d, color="tab:red", ls="--", lw=1)
        ax.set_xlim(-0.5, w + 0.5)
        ax.set_ylim(-0.5, h + 0.5)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    side.set_xlabel("x [m]")
    side.set_ylabel("depth z [m]")
    side.invert_yaxis()
    top.legend(loc="upper right", fontsize=8)
    top.set_title("predicted paths (planning values); dotted: the margin"
                  + ("; dashed: the depth range" if tank.depth_range is not None else ""))
    fig.tight_layout()
    return _finish(fig, path)


def plot_errors(path, names, plan_rse, std_rse, threshold):
    """Predicted relative standard errors per coefficient, plan vs standard manoeuvres."""
    import matplotlib.pyplot as plt

    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(names) + 2), 4.5))
    big = 10.0  # an unconstrained coefficient drawn at 1000%

    def clip(v):
        v = np.asarray(v, dtype=float)
        return np.where(np.isfinite(v), v, big) * 100

    ax.bar(x - 0.2, clip(std_rse), 0.4, label="standard manoeuvres")
    ax.bar(x + 0.2, clip(plan_rse), 0.4, label="plan")
    ax.axhline(100 * threshold, color="k", ls="--", lw=1, label="identifiable below")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("predicted relative std error [%]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return _finish(fig, path)

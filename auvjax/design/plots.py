"""Figures of a sweep (matplotlib, at the edge): each metric over one varied field or two.

A field that takes one value only does not count as varied. One varied field: one panel
per metric, the metric against the field (a line through the
variants that ran, failed variants marked on the axis). Two: one heat map per metric over the
grid (failed variants blank), or a coloured scatter when the variants do not form a grid.
Angles are drawn in degrees; the sweep file keeps radians.
"""

from __future__ import annotations

import math
import os

import numpy as np

from auvjax.design.sweep import SweepError, SweepResult, Variants
from auvjax.metrics import METRICS

__all__ = ["check_plottable", "varied_columns", "plot_sweep", "plot_grid_map", "plot_design"]

_DEG = 180.0 / math.pi


def varied_columns(variants: Variants) -> list[int]:
    """Indices of the columns that take more than one value (the axes of a figure)."""
    return [j for j in range(len(variants.columns)) if np.unique(variants.values[:, j]).size > 1]


def check_plottable(variants: Variants, where: str = "plot") -> None:
    """Raise :class:`SweepError` (before any compute) unless 1 or 2 fields take several values."""
    cols = varied_columns(variants)
    if len(cols) not in (1, 2):
        names = ", ".join(variants.columns[j] for j in cols) or "none"
        raise SweepError(
            f"{where}: a sweep figure shows metrics over one varied field (lines) or two "
            f"(heat maps); this sweep varies {len(cols)} ({names})"
        )


def _label(name: str) -> tuple[str, float]:
    """Axis label and scale of a metric (radians shown in degrees)."""
    unit = METRICS.get(name, ("", ""))[0]
    if unit == "rad":
        return f"{name} [deg]", _DEG
    return (f"{name} [{unit}]" if unit else name), 1.0


def _short(col: str) -> str:
    """An axis label for a column: a comma list of tied paths shows its first and a count."""
    parts = col.split(",")
    if len(parts) > 1:
        return f"{parts[0]} (+{len(parts) - 1} tied)"
    return col if len(col) <= 44 else col[:20] + "..." + col[-20:]


def _as_grid(x: np.ndarray, y: np.ndarray):
    """(xs, ys, index (ny, nx)) when the points form a full grid, else None."""
    xs, ys = np.unique(x), np.unique(y)
    if xs.size * ys.size != x.size:
        return None
    index = np.full((ys.size, xs.size), -1)
    for i, (a, b) in enumerate(zip(x, y, strict=True)):
        index[np.searchsorted(ys, b), np.searchsorted(xs, a)] = i
    return (xs, ys, index) if np.all(index >= 0) else None


def _edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_grid_map(ax, fig, x, y, z, label, xlabel, ylabel, cmap="viridis"):
    """A heat map (full grid) or coloured scatter of z over (x, y) on ``ax``; NaN/inf blank."""
    z = np.where(np.isfinite(z), z, np.nan)
    g = _as_grid(x, y)
    if g is not None:
        xs, ys, index = g
        mesh = ax.pcolormesh(
            _edges(xs), _edges(ys), np.ma.masked_invalid(z[index]), cmap=cmap, shading="flat"
        )
    else:
        mesh = ax.scatter(x, y, c=z, cmap=cmap, s=18)
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def plot_sweep(result: SweepResult, path: str | os.PathLike, title: str = "") -> None:
    """One panel per metric over the sweep's one or two varied fields, saved atomically.

    Raises:
        SweepError: when the sweep varies more than two fields.
    """
    from auvjax.plotting import plt, save_figure

    variants = result.variants
    check_plottable(variants)
    cols = varied_columns(variants)
    names = list(result.names)
    ncols = 4
    nrows = -(-len(names) // ncols)
    two = len(cols) == 2
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(4.6 * ncols, 3.5 * nrows), constrained_layout=True, squeeze=False
    )
    x = variants.values[:, cols[0]]
    xlabel = _short(variants.columns[cols[0]])
    ok = result.ok
    for ax, name in zip(axes.ravel(), names, strict=False):
        label, scale = _label(name)
        z = result.column(name) * scale
        if two:
            plot_grid_map(
                ax, fig, x, variants.values[:, 1], z, label, xlabel, _short(variants.columns[1])
            )
            bad = ~ok
            if bad.any():
                ax.plot(x[bad], variants.values[bad, 1], "rx", ms=5, label="failed")
                ax.legend(fontsize=7, loc="best")
        else:
            order = np.argsort(x, kind="stable")
            good = order[ok[order] & np.isfinite(z[order])]
            ax.plot(x[good], z[good], ".-")
            bad = order[~ok[order]]
            if bad.size:
                ax.plot(
                    x[bad],
                    np.full(bad.size, np.nanmin(z) if np.isfinite(z).any() else 0.0),
                    "rx",
                    label="failed",
                )
                ax.legend(fontsize=7, loc="best")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        ax.set_title(name, fontsize=9)
    for ax in axes.ravel()[len(names) :]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def plot_design(result, grid, path: str | os.PathLike, title: str = "") -> None:
    """The optimiser's search: objective per evaluation, and the path over the design space.

    With one variable and a grid: the grid's objective against the variable with every
    evaluation and the optimum marked. With two and a grid: the objective as a heat map
    (log scale) with the search path on it. Without a grid: each variable per evaluation.

    Args:
        result: :class:`auvjax.design.gradient.DesignResult`; grid: its
            :class:`auvjax.design.gradient.GridResult` or None.
    """
    from auvjax.plotting import plt, save_figure

    names = [_short(v.name) for v in result.variables]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    _objective_panel(axes[0], result, grid)
    _search_panel(fig, axes[1], result, grid, names)
    axes[1].set_title("search")
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def _objective_panel(ax, result, grid) -> None:
    """The objective per evaluation, with the grid's best."""
    hist = result.history
    ax.semilogy(
        np.arange(1, hist.shape[0] + 1),
        np.maximum(hist[:, -1], 1e-300),
        ".-",
        label="optimiser evaluations",
    )
    if grid is not None:
        ax.axhline(
            grid.best_objective,
            color="C3",
            ls="--",
            label=f"grid best ({grid.simulations} simulations)",
        )
    ax.set_xlabel("evaluation")
    ax.set_ylabel("objective J")
    ax.set_title(f"J: start {result.initial_objective:.4g}, optimum {result.objective:.4g}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)


def _search_panel(fig, ax, result, grid, names) -> None:
    """The search over the design space: on the grid's objective (one or two variables), or
    each variable per evaluation."""
    from matplotlib.colors import LogNorm

    hist = result.history
    d = len(names)
    if grid is not None and d == 1:
        ax.semilogy(
            grid.values[:, 0],
            np.where(grid.objective > 0, grid.objective, np.nan),
            "o-",
            ms=3,
            label="grid",
        )
        ax.semilogy(hist[:, 0], np.maximum(hist[:, 1], 1e-300), "k.", label="optimiser")
        ax.semilogy(result.values, [max(result.objective, 1e-300)], "r*", ms=14, label="optimum")
        ax.set_xlabel(names[0])
        ax.set_ylabel("objective J")
        ax.legend(fontsize=8)
    elif grid is not None and d == 2:
        J = np.where(grid.objective > 0, grid.objective, np.nan)
        g = _as_grid(grid.values[:, 0], grid.values[:, 1])
        if g is not None and np.isfinite(J).any():
            xs, ys, index = g
            mesh = ax.pcolormesh(
                _edges(xs),
                _edges(ys),
                np.ma.masked_invalid(J[index]),
                norm=LogNorm(vmin=np.nanmin(J), vmax=np.nanmax(J)),
                cmap="viridis",
                shading="flat",
            )
            fig.colorbar(mesh, ax=ax, label="objective J (grid)")
        ax.plot(hist[:, 0], hist[:, 1], "w.-", lw=0.8, ms=4, label="optimiser path")
        ax.plot(grid.best[0], grid.best[1], "s", mfc="none", mec="C3", ms=10, label="grid best")
        ax.plot(result.values[0], result.values[1], "r*", ms=14, label="optimum")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.legend(fontsize=8, loc="best")
    else:
        for j in range(d):
            ax.plot(np.arange(1, hist.shape[0] + 1), hist[:, j], ".-", label=names[j])
        ax.set_xlabel("evaluation")
        ax.set_ylabel("design value")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)

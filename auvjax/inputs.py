"""Thruster voltage inputs: per-thruster profiles, linear between samples, held beyond the ends."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.errors import UserError

__all__ = ["VoltageProfile", "InputError"]


class InputError(UserError):
    """Voltage inputs that cannot be used; the message says which thruster and why."""


class VoltageProfile(NamedTuple):
    """Voltages of n thrusters as samples on a common time grid, linear in between.

    Attributes:
        times: sample times [s], shape (K,), strictly increasing (K >= 1).
        volts: voltages [V], shape (K, n). Before the first and after the last sample the
            end values are held.
    """

    times: jax.Array
    volts: jax.Array

    @property
    def n_thrusters(self) -> int:
        return int(self.volts.shape[1])

    @staticmethod
    def sampled(times, volts) -> VoltageProfile:
        """From sampled arrays: times (K,), volts (K, n) (a logged input)."""
        t = np.asarray(times, dtype=np.float64)
        v = np.asarray(volts, dtype=np.float64)
        if v.ndim == 1:
            v = v[:, None]
        if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.shape[0] or t.shape[0] < 1:
            raise InputError(f"sampled voltages: times {t.shape} and volts {v.shape} do not match")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise InputError("sampled voltages: non-finite time or voltage")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            raise InputError(f"sampled voltages: times not strictly increasing at sample {i}")
        return VoltageProfile(jnp.asarray(t), jnp.asarray(v))

    @staticmethod
    def piecewise_linear(
        points: Sequence[Sequence[tuple[float, float]]] | Mapping[int, Sequence], n: int
    ) -> VoltageProfile:
        """From (t, V) breakpoints per thruster.

        Args:
            points: a sequence of n point lists, or ``{thruster index (0-based): points}``;
                a thruster without points gets 0 V. One point means a constant voltage.
            n: number of thrusters.
        """
        if isinstance(points, Mapping):
            bad = [k for k in points if not (isinstance(k, int) and 0 <= k < n)]
            if bad:
                raise InputError(f"voltage for thruster {bad[0]}: no such thruster (n = {n})")
            points = [points.get(k, []) for k in range(n)]
        if len(points) != n:
            raise InputError(f"voltage profiles for {len(points)} thrusters, vehicle has {n}")
        cleaned = []
        for k, pts in enumerate(points):
            arr = np.asarray(pts, dtype=np.float64).reshape(-1, 2) if len(pts) else np.zeros((0, 2))
            if not np.all(np.isfinite(arr)):
                raise InputError(f"V{k + 1}: non-finite time or voltage in {pts!r}")
            if np.any(np.diff(arr[:, 0]) <= 0):
                raise InputError(f"V{k + 1}: breakpoint times must be strictly increasing: {pts!r}")
            cleaned.append(arr)
        grid = np.unique(np.concatenate([a[:, 0] for a in cleaned] + [np.zeros(1)]))
        cols = []
        for a in cleaned:
            if len(a) == 0:
                cols.append(np.zeros_like(grid))
            else:
                cols.append(np.interp(grid, a[:, 0], a[:, 1]))
        volts = np.stack(cols, axis=1) if cols else np.zeros((grid.size, 0))
        return VoltageProfile(jnp.asarray(grid), jnp.asarray(volts))

    def table(self):
        """The samples that :meth:`at` interpolates, (K, n): the voltages."""
        return self.volts

    def at(self, t) -> jax.Array:
        """Voltages at times t (any shape): shape (*t.shape, n). Differentiable in the samples."""
        t = jnp.asarray(t)
        cols = [jnp.interp(t, self.times, self.volts[:, k]) for k in range(self.n_thrusters)]
        if not cols:
            return jnp.zeros((*t.shape, 0), dtype=self.volts.dtype)
        return jnp.stack(cols, axis=-1)

"""The least-squares problem: simulate every log with its own inputs, compare at its samples.

For free parameters theta (and optional free initial / segment states s), the weighted
residuals are

    r = [ (yhat_c(t_i; theta, s) - y_c(t_i)) / sigma_c   for every logged sample of every channel,
          (x_end(segment a) - x_0(segment a + 1)) / sigma_cont   (multiple shooting only) ]

and the cost is 1/2 |r|^2. yhat is the simulator's output for the log's channel
(:mod:`.models`); the logs are cut into pieces that share compiled programs (:mod:`.pieces`);
the residuals and their forward-mode Jacobian are traced in :mod:`.residuals`, compiled here.
``Settings.bias`` (:mod:`.settings`) names the channels that carry a constant per-log offset
(a gyro's bias, a depth sensor's zero), fitted with the rest: yhat + b_(log, channel), each b
an entry of the parameter vector after the free states.

:class:`FitProblem` holds the groups of logs, the parameter vector's layout (parameters, free
state entries, biases) and the compiled functions; the residuals' correlation in time
(:meth:`FitProblem.correlation_factor`) is measured here too.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.vehicle import Vehicle
from identification import residuals
from identification.logs import Log
from identification.models import BenchModel, FreeModel
from identification.parameters import ParameterSpace
from identification.pieces import Group, balanced_chunks, bias_columns, build_group, state_columns
from identification.residuals import GroupLayout, Layout
from identification.settings import (
    BIAS_SCALES,
    FitSetupError,
    Settings,
    expand_bias,
    expand_state_names,
)
from identification.static import Static

__all__ = ["FitProblem"]


class FitProblem:
    """Weighted least squares over several logs, its functions compiled once per layout.

    Args:
        vehicle: the starting vehicle (float64).
        logs: parsed logs (free and/or bench).
        space: the free parameters.
        settings: :class:`Settings`.

    The parameter vector is z = [theta (space.n), free state entries] (see
    :attr:`state_entries`). Weights (1/sigma per row) are an argument, so re-estimating the
    noise does not recompile.

    The compiled functions are module-level: they take the problem's layout (the vehicle, the
    free parameters, the groups' static parts and the settings they read, all static data
    compared by value) and its arrays, so JAX's cache compiles them once for every problem
    of the same layout and array shapes.

    ``compile_from``: another problem this one is to share those compilations with; the logs
    may differ only in their measured values and initial states (same channels, sample times
    and gaps, same vehicle, free parameters and settings), else :class:`FitSetupError`.
    """

    def __init__(self, vehicle: Vehicle, logs: list[Log], space: ParameterSpace, settings: Settings,
                 compile_from: FitProblem | None = None):
        if settings.interpolation not in ("cubic", "linear"):
            raise FitSetupError(
                f"interpolation {settings.interpolation!r}: expected 'cubic' or 'linear'"
            )
        if not (settings.dt > 0 and math.isfinite(settings.dt)):
            raise FitSetupError(f"dt must be a positive number of seconds, got {settings.dt!r}")
        if settings.segment is not None and not settings.segment > 0:
            raise FitSetupError(f"segment must be a positive length [s], got {settings.segment!r}")
        if not logs:
            raise FitSetupError("no logs to fit")
        if not (isinstance(settings.workers, int) and settings.workers >= 1):
            raise FitSetupError(f"workers must be a whole number >= 1, got {settings.workers!r}")
        self.vehicle = vehicle.astype(jnp.float64)
        self.logs = list(logs)
        self.space = space
        for log in self.logs:
            if log.duration < settings.dt:
                raise FitSetupError(f"{log.path}: log spans {log.duration:g} s, less than dt")
        offset = settings.time_offset
        if offset is None:
            offset = 0.0 if vehicle.instruments is None else vehicle.instruments.time_offset
        settings = dataclasses.replace(
            settings, free_initial=expand_state_names(settings.free_initial, vehicle.n_thrusters,
                                                      vehicle.attitude),
            bias=expand_bias(settings.bias), time_offset=float(offset))
        self.settings = settings
        _check_commands(vehicle, self.logs)
        by_key: dict = {}
        for i, log in enumerate(self.logs):
            model = (FreeModel(vehicle, log.input_profile(vehicle.n_thrusters)[1])
                     if log.mode == "free" else BenchModel(vehicle, log.thrusters))
            by_key.setdefault(model.key(), (model, []))[1].append((i, log))
        groups = [build_group(model, chunk, settings) for model, members in by_key.values()
                  for chunk in balanced_chunks(members, settings.workers)]
        # state_entries: (group, source, free-element slot) per free state entry of z;
        # bias_entries: (global log index, channel) per fitted bias, after them.
        self.groups, self.state_entries, n = state_columns(groups, space.n)
        self.groups, self.bias_entries, self.size = bias_columns(self.groups, n)
        self.n_params = space.n
        self.channel_names = sorted({c for g in self.groups for c in g.channels},
                                    key=lambda c: _channel_order(c))
        self._data = [g.data() for g in self.groups]
        self._layout = Layout(
            vehicle=Static(self.vehicle), params=space.params,
            groups=tuple(GroupLayout(g.model, tuple(g.channels), g.k, g.free_el,
                                      bool(g.pair_a.size), g.bias_ch) for g in self.groups),
            n_params=space.n, size=self.size, dt=float(settings.dt),
            checkpoint=bool(settings.checkpoint), stage_loop=bool(settings.stage_loop),
            method=settings.method)
        if compile_from is not None and _shapes(compile_from) != _shapes(self):
            raise FitSetupError(
                "compile_from: the logs, vehicle, free parameters or settings differ in "
                "layout from the compiled problem's"
            )

    # ---- layout helpers ----------------------------------------------------------------

    def z0(self) -> np.ndarray:
        """The starting parameter vector."""
        return np.concatenate([self.space.theta0(), np.zeros(self.size - self.n_params)])

    @property
    def n_measurements(self) -> int:
        return int(sum(g.row_valid.sum() for g in self.groups))

    def weights(self, sigma: dict, continuity: float | None = None,
                horizon: float | None = None) -> list:
        """Per group: row weights 1/sigma_channel (padding 0), the continuity tolerance
        (default ``settings.continuity``) and which pieces count: the compiled functions'
        weighting argument (so changing any of them does not recompile).

        ``horizon`` [s]: only the first ``horizon`` seconds of every log count (rows after it
        get weight 0; pieces that start after it are ignored, also when their simulation
        fails): the short fits of a continuation over the horizon.
        """
        c = self.settings.continuity if continuity is None else float(continuity)
        out = []
        for g in self.groups:
            s = np.array([sigma[ch] for ch in g.channels], dtype=np.float64)
            w = np.where(g.row_valid, 1.0 / s[g.row_ch], 0.0)
            active = np.ones(g.n_pieces, bool)
            if horizon is not None:
                t0 = np.asarray([self.logs[int(i)].t0 for i in g.piece_log])
                active = g.piece_t0 - t0 < horizon - 1e-9
                late = ~(np.nan_to_num(g.row_t - t0[:, None], nan=np.inf) <= horizon + 1e-9)
                w = np.where(late, 0.0, w)
            out.append({"rows": jnp.asarray(w), "continuity": jnp.asarray(c, jnp.float64),
                        "active": jnp.asarray(active)})
        return out

    @property
    def n_states(self) -> int:
        """Free state entries in z (after the parameters, before the biases)."""
        return len(self.state_entries)

    def entry_scales(self) -> np.ndarray:
        """The unit of each entry of z after the parameters: free states, then biases."""
        st_sc = [self.groups[gi].model.scales[self.groups[gi].free_el[f]]
                 for gi, _, f in self.state_entries]
        return np.asarray(st_sc + [BIAS_SCALES[c] for _, c in self.bias_entries], np.float64)

    def state_entry_name(self, i: int) -> str:
        if i >= self.n_states:
            li, c = self.bias_entries[i - self.n_states]
            return f"bias[{self.logs[li].name}].{c}"
        gi, s, f = self.state_entries[i]
        g = self.groups[gi]
        log = self.logs[int(g.src_log[s])]
        el = g.model.element_names[g.free_el[f]]
        if g.src_first[s]:
            return f"initial[{log.name}].{el}"
        return f"segment[{log.name}@{g.src_t[s]:g}s].{el}"

    def state_values(self, z) -> np.ndarray:
        """Physical values of the free state entries at z, then the biases."""
        z = np.asarray(z)
        out = []
        for i, (gi, s, f) in enumerate(self.state_entries):
            g = self.groups[gi]
            e = g.free_el[f]
            out.append(g.x0_base[s, e] + g.model.scales[e] * z[self.n_params + i])
        first = self.n_params + self.n_states
        for j, (_, c) in enumerate(self.bias_entries):
            out.append(BIAS_SCALES[c] * z[first + j])
        return np.asarray(out)

    def initial_states(self, z) -> list[np.ndarray]:
        """Per group, every source's initial state (n_src, S) at z."""
        z = np.asarray(z)
        out = []
        for g in self.groups:
            x0 = g.x0_base.copy()
            for s in range(x0.shape[0]):
                for f, e in enumerate(g.free_el):
                    if g.col[s, f] >= 0:
                        x0[s, e] += g.model.scales[e] * z[g.col[s, f]]
            out.append(x0)
        return out

    # ---- public, numpy in / out --------------------------------------------------------

    def residual(self, z, weights):
        """(r (M,), ok, aux): aux per group is (yhat (n_p, R), kept channel values
        (n_p, C, T), end state of every piece (n_p, S))."""
        outs = self._per_group(_residual_group_jit, z, weights)
        r = jnp.concatenate([o[0] for o in outs])
        return r, all(bool(o[1]) for o in outs), [o[2] for o in outs]

    def linearize(self, z, weights):
        """(r, ok, A = J^T J, g = J^T r, aux) at z, all from one forward-mode pass; aux as in
        :meth:`residual`. A fit needs nothing else, so it compiles this function only (once
        per group: each group is its own program, run in its own thread with
        ``settings.workers`` > 1)."""
        outs = self._per_group(_linearize_group_jit, z, weights)
        if len(outs) == 1:
            r, ok, A, g, aux = outs[0]
            return r, ok, A, g, [aux]
        return (jnp.concatenate([o[0] for o in outs]), jnp.all(jnp.stack([o[1] for o in outs])),
                sum(o[2] for o in outs[1:]) + outs[0][2],
                sum(o[3] for o in outs[1:]) + outs[0][3], [o[4] for o in outs])

    def _per_group(self, function, z, weights) -> list:
        """``function(layout, group index, z, the group's arrays, its weights)`` of every
        group, finished; in threads when there are several groups and ``settings.workers`` >
        1 (a compiled call releases the GIL, so the groups' programs, and their first
        compiles, run on as many cores)."""
        z = jnp.asarray(z, jnp.float64)

        def one(i):
            return jax.block_until_ready(function(self._layout, i, z, self._data[i], weights[i]))

        n = len(self.groups)
        if n == 1 or self.settings.workers == 1:
            return [one(i) for i in range(n)]
        with ThreadPoolExecutor(min(self.settings.workers, n)) as pool:
            return list(pool.map(one, range(n)))

    def jacobian(self, z, weights):
        """(r (M,), J (M, size), ok): the dense Jacobian (for tests and small problems)."""
        return _jacobian_dense_jit(self._layout, jnp.asarray(z, jnp.float64), self._data,
                                   weights)

    def value_and_grad_reverse(self, z, weights):
        """(cost, ok), gradient by reverse mode (checkpointed steps): the alternative to J^T r."""
        (c, ok), g = _value_and_grad_jit(self._layout, jnp.asarray(z, jnp.float64), self._data,
                                         weights)
        return c, ok, g

    def correlation_factor(self, r) -> float:
        """N / N_eff of the measurement residuals ``r`` (as :meth:`residual` returns them).

        Each log's channel is one series in time; its effective sample count is n / tau, with
        tau = 1 + 2 sum_k rho_k the integrated autocorrelation time, rho_k the autocorrelation
        about zero (a constant offset is one piece of information, not n), summed up to the
        first lag where it is no longer positive (Geyer's initial positive sequence, 1992, in
        its simplest form). About 1 for white residuals; large where a model's error,
        correlated over seconds, dominates them: the factor by which counting samples
        overstates what the data tell.
        """
        r = np.asarray(r, dtype=np.float64)
        n_all, n_eff, at = 0, 0.0, 0
        for g in self.groups:
            n_p, R = g.row_ch.shape
            block = r[at:at + n_p * R].reshape(n_p, R)
            at += n_p * R + (g.pair_end_piece.size * len(g.model.scales) if g.pair_a.size else 0)
            for li in np.unique(g.piece_log):
                for c in range(len(g.channels)):
                    sel = g.row_valid & (g.row_ch == c) & (g.piece_log == li)[:, None]
                    x = block[sel][np.argsort(g.row_t[sel], kind="stable")]
                    if x.size:
                        n_all += x.size
                        n_eff += x.size / _autocorrelation_time(x)
        return n_all / n_eff if n_eff > 0 else 1.0

    def initialise_segments(self) -> None:
        """Start every shooting segment where the simulation at the starting parameters
        arrives (chained from its log's start), overridden by measurements near its start.

        One evaluation per segment of the longest log (through :meth:`linearize`, the function
        the fit compiles anyway); nothing to do without multiple shooting.
        """
        if not any(g.pair_a.size for g in self.groups):
            return
        z = self.z0()
        ones = self.weights({c: 1.0 for c in self.channel_names})
        depth = max(int(np.max(np.bincount(g.src_log))) for g in self.groups)
        for _ in range(depth - 1):
            aux = self.linearize(z, ones)[4]
            self.groups = [self._segment_starts(g, np.asarray(x_end))
                           for g, (_, _, x_end) in zip(self.groups, aux, strict=True)]
            self._data = [g.data() for g in self.groups]

    def _segment_starts(self, g: Group, x_end) -> Group:
        """g with every segment's start where its predecessor ended (x_end (n_p, S)),
        overridden by measurements near its start."""
        x0_base = g.x0_base.copy()
        for e, _a, b in zip(g.pair_end_piece, g.pair_a, g.pair_b, strict=True):
            log = self.logs[int(g.src_log[b])]
            fb = x_end[e] if np.all(np.isfinite(x_end[e])) else None
            x0_base[b], _ = g.model.initial_state(
                log, float(g.src_t[b]), self.settings.initial_window, fb
            )
        return dataclasses.replace(g, x0_base=x0_base)


def _shapes(problem: FitProblem) -> tuple:
    """What decides whether two problems share compilations: the layout and the shapes and
    dtypes of the group arrays."""
    leaves, treedef = jax.tree_util.tree_flatten(problem._data)
    return problem._layout, treedef, tuple((a.shape, a.dtype) for a in leaves)


# The compiled functions: module-level, keyed by JAX's cache on the static layout and the
# arrays' shapes (every problem of the same layout shares them).
_residual_group_jit = jax.jit(residuals.residual_group, static_argnums=(0, 1))
_linearize_group_jit = jax.jit(residuals.linearize_group, static_argnums=(0, 1))
_jacobian_dense_jit = jax.jit(residuals.jacobian_dense, static_argnums=0)
_value_and_grad_jit = jax.jit(jax.value_and_grad(residuals.cost, argnums=1, has_aux=True),
                              static_argnums=0)


def _check_commands(vehicle: Vehicle, logs) -> None:
    """A log's pulse-width commands need an ESC on their thruster and a supply voltage."""
    for log in logs:
        for k in sorted(log.commands):
            th = vehicle.thrusters[k]
            if not th.has_esc:
                raise FitSetupError(f"{log.path}: column C{k + 1}: thruster {th.name!r} has no "
                                    "ESC keys (esc_deadband, ...) to turn pulse widths into "
                                    "voltages")
        if log.commands and log.supply is None and vehicle.supply is None:
            raise FitSetupError(f"{log.path}: pulse-width commands need the battery voltage: a "
                                f"'# supply: V' line in the log or 'supply = V' in the vehicle "
                                f"file {vehicle.name!r}")


def _autocorrelation_time(x: np.ndarray) -> float:
    """tau = 1 + 2 sum_{k >= 1} rho_k of a series, rho about zero, summed while positive (FFT
    autocorrelation); in [1, n]."""
    n = x.size
    power = float(np.dot(x, x))
    if n < 3 or power == 0.0:
        return 1.0
    f = np.fft.rfft(x, 2 * n)
    rho = np.fft.irfft(f * np.conj(f), 2 * n)[1:n] / power
    stop = np.flatnonzero(rho <= 0.0)
    k = int(stop[0]) if stop.size else n - 1
    return float(min(max(1.0 + 2.0 * np.sum(rho[:k]), 1.0), n))


def _channel_order(c: str):
    from identification.logs import BODY_CHANNELS, THRUSTER_CHANNELS

    if c in BODY_CHANNELS:
        return (0, BODY_CHANNELS.index(c), 0)
    for i, p in enumerate(THRUSTER_CHANNELS):
        if c.startswith(p) and c[len(p):].isdigit():
            return (1, i, int(c[len(p):]))
    return (2, 0, 0)

"""The host-side layout of a group of logs: time grid, pieces, sources, continuity pairs, rows.

Time grid. Each log is simulated from its first row's time t0 on steps of ``dt``. When every
sample time of a group of logs lies on that grid (within 1e-6 dt), the simulator keeps every
k-th state, k the largest common stride, and each sample reads its state exactly. Otherwise
every state is kept and a sample between steps is interpolated by the 4-point (cubic)
Lagrange polynomial through its neighbouring steps (error O(dt^4), the order of RK4 itself),
or linearly if asked. ``Settings.time_offset`` [s] says how late the measurements are
time-stamped against the commands (a sample at t reads the simulation at t - offset).

Pieces. A log is cut into pieces of equal length (``piece`` seconds, a few seconds); all pieces
of all logs of one kind run through one compiled loop, one after another, each continuing from
the state its predecessor ended in (single shooting) or starting from its own state
(multiple shooting: then each piece is a segment with a free initial state, tied to its
predecessor's end by continuity residuals). So logs of different lengths share one
compiled program and waste at most one piece's padding each.

:func:`build_group` makes a :class:`Group` of logs of one model (:mod:`.models`);
:func:`state_columns` and :func:`bias_columns` give its free state entries and biases their
columns in the parameter vector (:class:`~identification.objective.FitProblem`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import runs
from identification.settings import Settings

__all__ = ["Group", "GroupArrays", "build_group", "balanced_chunks", "state_columns",
           "bias_columns"]


def _lagrange_rows(x: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Lagrange interpolation weights, row by row: x (m,), nodes (m, p) -> weights (m, p)."""
    w = np.ones(nodes.shape)
    for i in range(nodes.shape[1]):
        for j in range(nodes.shape[1]):
            if i != j:
                w[:, i] *= (x - nodes[:, j]) / (nodes[:, i] - nodes[:, j])
    return w


# Field names of a Group: its static layout (sizes, flags, the model) and its arrays.
_GROUP_STATIC = ("model", "logs", "channels", "k", "L", "n_kept", "free_el", "src_measured",
                 "bias_ch")
_GROUP_ARRAYS = (
    "reset", "src", "valid", "piece_log", "piece_t0", "u_full", "u_half", "supply",
    "row_ch", "row_idx", "row_w", "row_y", "row_valid", "row_t",
    "x0_base", "src_free", "src_log", "src_first", "src_t",
    "pair_end_piece", "pair_a", "pair_b", "col", "bias_col",
)


@functools.partial(jax.tree_util.register_dataclass, data_fields=list(_GROUP_ARRAYS),
                   meta_fields=list(_GROUP_STATIC))
@dataclass(frozen=True)
class Group:
    """Logs of one model kind, cut into pieces (see module docstring): a pytree whose leaves
    are the host-side (numpy) arrays, with the layout (sizes, flags, the model) static.

    Shapes: n_p pieces of L steps, R rows (samples) per piece, n_src sources (initial
    states: a log's start, or a shooting segment's), n_q continuity pairs, S state elements,
    F free elements, n_u inputs.
    """

    model: object
    logs: tuple  # (global log index, Log)
    channels: tuple  # channel names, the row `ch` indexes these
    k: int  # steps per kept state
    L: int  # steps per piece
    n_kept: int  # kept states per piece, L / k + 1
    free_el: tuple  # state element indices free in some source
    src_measured: tuple  # per source: measured element names
    bias_ch: tuple  # indices into ``channels`` of the channels with a fitted per-log bias
    # pieces
    reset: np.ndarray  # (n_p,) bool
    src: np.ndarray  # (n_p,) int: the source whose state the piece descends from
    valid: np.ndarray  # (n_p,) int: steps of the piece inside its log
    piece_log: np.ndarray  # (n_p,) int (global log index)
    piece_t0: np.ndarray  # (n_p,) float: start time
    u_full: np.ndarray  # (n_p, L + 1, n_u)
    u_half: np.ndarray  # (n_p, L, n_u)
    supply: np.ndarray  # (n_p,) the log's supply voltage [V], NaN: the vehicle's
    # rows
    row_ch: np.ndarray  # (n_p, R) int
    row_idx: np.ndarray  # (n_p, R, 4) int
    row_w: np.ndarray  # (n_p, R, 4)
    row_y: np.ndarray  # (n_p, R)
    row_valid: np.ndarray  # (n_p, R) bool
    row_t: np.ndarray  # (n_p, R)
    # sources (initial states)
    x0_base: np.ndarray  # (n_src, S)
    src_free: np.ndarray  # (n_src, F) bool
    src_log: np.ndarray  # (n_src,) int
    src_first: np.ndarray  # (n_src,) bool: a log's start (not a shooting segment)
    src_t: np.ndarray  # (n_src,) start time
    # continuity pairs
    pair_end_piece: np.ndarray  # (n_q,) int
    pair_a: np.ndarray  # (n_q,) source
    pair_b: np.ndarray  # (n_q,) source
    # parameter vector columns of free state entries and biases (set by the problem)
    col: np.ndarray | None = None  # (n_src, F) int, -1 where not free
    bias_col: np.ndarray | None = None  # (n_p, len(bias_ch)) int: the piece's log's biases

    @property
    def n_pieces(self) -> int:
        return int(self.reset.size)

    @property
    def n_rows(self) -> int:
        return int(self.row_ch.shape[1])

    def data(self) -> GroupArrays:
        """The arrays the compiled functions take (everything that is not static)."""
        return GroupArrays(
            reset=jnp.asarray(self.reset),
            src=jnp.asarray(self.src, jnp.int32),
            valid=jnp.asarray(self.valid, jnp.int32),
            u_full=jnp.asarray(self.u_full),
            u_half=jnp.asarray(self.u_half),
            supply=jnp.asarray(self.supply),
            row_ch=jnp.asarray(self.row_ch, jnp.int32),
            row_idx=jnp.asarray(self.row_idx, jnp.int32),
            row_w=jnp.asarray(self.row_w),
            row_y=jnp.asarray(self.row_y),
            x0_base=jnp.asarray(self.x0_base),
            src_free=jnp.asarray(self.src_free, jnp.float64),
            pair_end_piece=jnp.asarray(self.pair_end_piece, jnp.int32),
            pair_a=jnp.asarray(self.pair_a, jnp.int32),
            pair_b=jnp.asarray(self.pair_b, jnp.int32),
            col=jnp.asarray(self.col, jnp.int32),
            bias_col=jnp.asarray(self.bias_col, jnp.int32),
        )


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GroupArrays:
    """A group's arrays as the compiled functions take them (device arrays, the shapes of
    :class:`Group`'s fields of the same names; indices int32)."""

    reset: jax.Array
    src: jax.Array
    valid: jax.Array
    u_full: jax.Array
    u_half: jax.Array
    supply: jax.Array
    row_ch: jax.Array
    row_idx: jax.Array
    row_w: jax.Array
    row_y: jax.Array
    x0_base: jax.Array
    src_free: jax.Array
    pair_end_piece: jax.Array
    pair_a: jax.Array
    pair_b: jax.Array
    col: jax.Array
    bias_col: jax.Array


def _gcd_all(values) -> int:
    g = 0
    for v in values:
        g = math.gcd(g, int(v))
    return g


def _element_indices(model, names) -> tuple:
    return tuple(sorted({model.element_names.index(n) for n in names if n in model.element_names}))


class _Grid(NamedTuple):
    """A group's time grid: states kept every k steps, pieces of L steps (n_kept states)."""

    k: int
    L: int
    n_kept: int
    steps: list  # per log: its steps on the grid


def _time_grid(logs, settings: Settings, tol: float = 1e-6) -> _Grid:
    """Stride k: the largest common divisor of every sample's step position (within
    ``max_stride_time``) when all lie on the grid (within ``tol`` dt), else 1; piece length L:
    a multiple of k near ``piece`` (``segment`` when shooting, at most the longest log)."""
    dt = settings.dt
    q_all = [np.concatenate([(log.samples(c)[0] - log.t0) / dt for c in log.channels])
             for _, log in logs]
    steps = [int(math.ceil(log.duration / dt - tol)) for _, log in logs]
    if all(np.all(np.abs(q - np.round(q)) <= tol) for q in q_all):
        g = _gcd_all(np.concatenate([np.round(q) for q in q_all]).astype(np.int64))
        g = max(g, 1)
        kmax = max(1, int(math.floor(settings.max_stride_time / dt + tol)))
        k = max(d for d in range(1, min(g, kmax) + 1) if g % d == 0)
    else:
        k = 1
    seg = settings.segment if settings.segment is not None else settings.piece
    L = k * max(1, int(round(seg / dt / k)))
    longest = max(log.duration for _, log in logs)
    if settings.segment is not None and L * dt > longest + dt:
        L = k * int(math.ceil(longest / dt / k))
    return _Grid(k, L, L // k + 1, steps)


class _Piece(NamedTuple):
    reset: bool  # starts from its source's state (not its predecessor's end)
    src: int
    valid: int
    log: int
    t0: float
    u_full: np.ndarray
    u_half: np.ndarray
    supply: float


class _Source(NamedTuple):
    x0: np.ndarray
    free: np.ndarray  # (F,) bool
    log: int
    first: bool
    t: float
    measured: list


def _cut_log(model, gi, log, n_steps, grid: _Grid, settings: Settings, free_el, free_first,
             first_piece: int, first_src: int, tol: float = 1e-6):
    """(pieces, sources, pairs (end piece, source a, source b)) of one log, numbered from
    ``first_piece`` / ``first_src``: every piece's stage inputs, a source at the log's start
    (and at every piece when shooting, tied to its predecessor by a continuity pair)."""
    dt, L = settings.dt, grid.L
    shooting = settings.segment is not None
    profile = model.input_profile(log)
    pieces, sources, pairs = [], [], []
    prev_src = None
    for j in range(max(1, int(math.ceil(n_steps / L - tol)))):
        t0 = log.t0 + j * L * dt
        stages = runs.host_stage_means if model.held else runs.host_stage_voltages
        u_full, u_half = (np.asarray(u) for u in stages(profile, dt, L, np.float64, t0))
        starts = j == 0 or shooting
        if starts:
            s_id = first_src + len(sources)
            x0, meas = model.initial_state(log, t0, settings.initial_window)
            free = np.asarray([(e in free_first) if j == 0 else True for e in free_el], bool)
            sources.append(_Source(x0, free, gi, j == 0, t0, meas))
            if prev_src is not None:
                pairs.append((first_piece + len(pieces) - 1, prev_src, s_id))
            prev_src = s_id
        supply = log.supply if log.supply is not None else math.nan
        pieces.append(_Piece(starts, prev_src, min(L, n_steps - j * L), gi, t0, u_full, u_half,
                             supply))
    return pieces, sources, pairs


def _sample_rows(log, c, ch, first_piece, n_p, grid: _Grid, settings: Settings,
                 tol: float = 1e-6):
    """(piece, channel, idx (m, 4), w (m, 4), y, t) of channel c's m samples.

    Each sample goes to the piece that contains it (a sample on a boundary to the later piece,
    where it meets that piece's start), and reads the kept states there: exactly when it lies
    on one, else through interpolation weights over 2 or 4 of them."""
    k, L, n_kept = grid.k, grid.L, grid.n_kept
    ts, ys = log.samples(c)
    if settings.time_offset:  # a sample at t reads the simulation at t - offset, inside it
        inside = (ts - settings.time_offset >= log.t0 - 1e-9) & (
            ts - settings.time_offset <= log.t0 + log.duration + 1e-9)
        ts, ys = ts[inside] - settings.time_offset, ys[inside]
    q = (ts - log.t0) / settings.dt
    j = np.minimum(np.floor(q / L + tol).astype(np.int64), n_p - 1)
    xloc = (q - j * L) / k  # position in kept-state units
    near = np.round(xloc)
    exact = np.abs(xloc - near) <= tol / k
    idx = np.zeros((q.size, 4), np.int64)
    w = np.zeros((q.size, 4))
    if settings.interpolation == "linear":
        i0 = np.minimum(np.floor(xloc).astype(np.int64), n_kept - 2)
        idx[:, :2] = np.stack([i0, i0 + 1], axis=1)
        w[:, :2] = np.stack([i0 + 1 - xloc, xloc - i0], axis=1)
    else:
        i0 = np.clip(np.floor(xloc).astype(np.int64) - 1, 0, n_kept - 4)
        idx[:] = i0[:, None] + np.arange(4)[None, :]
        w[:] = _lagrange_rows(xloc, idx.astype(np.float64))
    idx[exact] = 0
    w[exact] = 0.0
    idx[exact, 0] = np.clip(near[exact], 0, n_kept - 1).astype(np.int64)
    w[exact, 0] = 1.0
    return first_piece + j, np.full(q.size, ch), idx, w, ys, ts + settings.time_offset


def _pack_rows(row_chunks, n_pieces: int) -> dict:
    """The samples (:func:`_sample_rows`) as the row arrays of a Group, (n_p, R), each piece's
    in order, padded (row_valid False) to the most any piece has."""
    piece_of = np.concatenate([r[0] for r in row_chunks])
    order = np.argsort(piece_of, kind="stable")
    piece_of = piece_of[order]
    counts = np.bincount(piece_of, minlength=n_pieces)
    R = max(1, int(counts.max()))
    slot = np.arange(piece_of.size) - np.repeat(np.cumsum(counts) - counts, counts)
    out = dict(row_ch=np.zeros((n_pieces, R), np.int64),
               row_idx=np.zeros((n_pieces, R, 4), np.int64), row_w=np.zeros((n_pieces, R, 4)),
               row_y=np.zeros((n_pieces, R)), row_t=np.full((n_pieces, R), np.nan))
    for i, name in enumerate(("row_ch", "row_idx", "row_w", "row_y", "row_t"), start=1):
        out[name][piece_of, slot] = np.concatenate([r[i] for r in row_chunks])[order]
    out["row_valid"] = np.zeros((n_pieces, R), bool)
    out["row_valid"][piece_of, slot] = True
    return out


def balanced_chunks(members: list, n: int) -> list:
    """``members`` ((global index, Log), ...) in at most ``n`` chunks of about equal total
    duration (longest first, each to the lightest chunk), each in its original order."""
    n = min(n, len(members))
    if n <= 1:
        return [members]
    load, chunks = [0.0] * n, [[] for _ in range(n)]
    for m in sorted(members, key=lambda m: -m[1].duration):
        j = load.index(min(load))
        load[j] += m[1].duration
        chunks[j].append(m)
    return [sorted(c, key=lambda m: m[0]) for c in chunks]


def build_group(model, logs, settings: Settings) -> Group:
    """The group of ``logs`` (global index, Log) of one model: time grid, pieces, sources,
    continuity pairs and rows (host-side layout), then their arrays."""
    grid = _time_grid(logs, settings)
    free_first = _element_indices(model, tuple(settings.free_initial))
    free_el = tuple(range(model.size)) if settings.segment is not None else free_first
    channels = tuple(c for c in model.channels_available()
                     if any(c in lg.channels for _, lg in logs))
    bias_ch = tuple(channels.index(c) for c in settings.bias if c in channels)
    pieces, sources, pairs, row_chunks = [], [], [], []
    for (gi, log), n_steps in zip(logs, grid.steps, strict=True):
        p, s, q = _cut_log(model, gi, log, n_steps, grid, settings, free_el, free_first,
                           len(pieces), len(sources))
        row_chunks += [_sample_rows(log, c, channels.index(c), len(pieces), len(p), grid,
                                    settings) for c in log.channels]
        pieces, sources, pairs = pieces + p, sources + s, pairs + q
    end, a, b = (np.asarray([pr[i] for pr in pairs], np.int64) for i in range(3))
    return Group(
        model=model, logs=tuple(logs), channels=channels, k=grid.k, L=grid.L,
        n_kept=grid.n_kept, free_el=free_el,
        src_measured=tuple(tuple(s.measured) for s in sources), bias_ch=bias_ch,
        reset=np.asarray([p.reset for p in pieces], bool),
        src=np.asarray([p.src for p in pieces], np.int64),
        valid=np.asarray([p.valid for p in pieces], np.int64),
        piece_log=np.asarray([p.log for p in pieces], np.int64),
        piece_t0=np.asarray([p.t0 for p in pieces], np.float64),
        u_full=np.stack([p.u_full for p in pieces]), u_half=np.stack([p.u_half for p in pieces]),
        supply=np.asarray([p.supply for p in pieces], np.float64),
        **_pack_rows(row_chunks, len(pieces)),
        x0_base=np.stack([s.x0 for s in sources]),
        src_free=np.asarray([s.free for s in sources], bool).reshape(len(sources),
                                                                      len(free_el)),
        src_log=np.asarray([s.log for s in sources], np.int64),
        src_first=np.asarray([s.first for s in sources], bool),
        src_t=np.asarray([s.t for s in sources], np.float64),
        pair_end_piece=end, pair_a=a, pair_b=b,
    )


def state_columns(groups: list, P: int):
    """(groups with their columns ``col`` set, state entries (group, source, free-element
    slot), the parameter vector's size): free state entries get the columns after the P
    parameters, group by group, source by source."""
    out, entries, col = [], [], P
    for gi, g in enumerate(groups):
        cols = np.full(g.src_free.shape, -1, np.int64)
        for s in range(g.src_free.shape[0]):
            for f in range(g.src_free.shape[1]):
                if g.src_free[s, f]:
                    cols[s, f] = col
                    entries.append((gi, s, f))
                    col += 1
        out.append(dataclasses.replace(g, col=cols))
    return out, entries, col


def bias_columns(groups: list, first: int):
    """(groups with ``bias_col`` set, bias entries (global log index, channel), z's size):
    one column per log and biased channel that the log measures, from ``first`` on."""
    out, entries, col = [], [], first
    for g in groups:
        cols = np.full((g.n_pieces, len(g.bias_ch)), -1, np.int64)
        for gi, log in g.logs:
            for j, ci in enumerate(g.bias_ch):
                if g.channels[ci] in log.channels:
                    cols[g.piece_log == gi, j] = col
                    entries.append((gi, g.channels[ci]))
                    col += 1
        out.append(dataclasses.replace(g, bias_col=cols))
    return out, entries, col

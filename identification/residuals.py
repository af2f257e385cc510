"""The fit problem's traced functions: residuals, forward-mode Jacobian blocks, normal equations.

For free parameters theta (and optional free initial / segment states s), the weighted
residuals of a group of logs (:class:`~identification.pieces.Group`) are

    r = [ (yhat_c(t_i; theta, s) + b_(log, c) - y_c(t_i)) / sigma_c   for every logged sample
          of every channel,
          (x_end(segment a) - x_0(segment a + 1)) / sigma_cont   (multiple shooting only) ]

with b the fitted per-log biases (``Settings.bias``: linear in the residuals, their Jacobian
column the rows' weights, no tangent through the simulation).

Jacobian. Forward mode (``jax.jacfwd``) through the whole simulation, with respect to theta
and a *compressed* set of state directions: a residual depends on exactly one source of
initial state (its log's start, or its segment's start), so one tangent per state element,
seeded in every source at once, gives every source's column (the same idea as graph-coloured
sparse Jacobians). The normal matrix J^T J and gradient J^T r are accumulated block by block
from these pieces (:func:`linearize_group`); the full Jacobian is only formed on request
(:func:`jacobian_dense`: tests, small problems).

Module-level and pure: everything they read is an argument (the static :class:`Layout`, z, the
groups' arrays, the weights), so JAX's cache keys their compilations (done by
:class:`~identification.objective.FitProblem`) on the layout and the arrays' shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from identification.parameters import apply_parameters
from identification.settings import BIAS_SCALES
from identification.static import Static

__all__ = ["Layout", "GroupLayout", "residual_group", "residual", "cost", "linearize_group",
           "jacobian_dense"]


@dataclass(frozen=True)
class GroupLayout:
    """A group's static part as the compiled functions read it (hashable)."""

    model: object  # FreeModel or BenchModel (equal when of the same kind and thrusters)
    channels: tuple
    k: int
    free_el: tuple
    pairs: bool  # has continuity pairs (multiple shooting)
    bias_ch: tuple = ()  # channel indices with a fitted per-log bias


@dataclass(frozen=True)
class Layout:
    """A problem as its compiled functions take it (their static argument), besides z, the
    arrays and the weights: the starting vehicle (:class:`~identification.static.Static`:
    compared by value, its values constants of the program), the free parameters
    (:class:`~identification.parameters.FreeParameter`, starting values included), the
    groups' layouts and the settings the simulation reads."""

    vehicle: Static
    params: tuple
    groups: tuple  # GroupLayout per group
    n_params: int
    size: int
    dt: float
    checkpoint: bool
    stage_loop: bool
    method: str


def _split_z(lay: Layout, z, data):
    """(theta, per group its sources' free state entries (n_src, F), per group each piece's
    biases (n_p, B) in their channels' units) from z."""
    xfs, biases = [], []
    for gl, d in zip(lay.groups, data, strict=True):
        theta, xf, b = _split_group(lay, gl, z, d)
        xfs.append(xf)
        biases.append(b)
    return z[: lay.n_params], xfs, biases


def _split_group(lay: Layout, gl: GroupLayout, z, d):
    """(theta, the group's sources' free state entries (n_src, F), its pieces' biases
    (n_p, B)) from z (:func:`_split_z` for one group)."""
    zpad = jnp.concatenate([z, jnp.zeros(1, z.dtype)])
    xf = jnp.where(d.col >= 0, zpad[jnp.where(d.col >= 0, d.col, lay.size)], 0.0)
    scale = jnp.asarray([BIAS_SCALES[gl.channels[c]] for c in gl.bias_ch], z.dtype)
    b = jnp.where(d.bias_col >= 0, zpad[jnp.where(d.bias_col >= 0, d.bias_col, lay.size)], 0.0)
    return (z[: lay.n_params], xf.reshape(d.src_free.shape[0], len(gl.free_el)),
            b.reshape(d.bias_col.shape) * scale[None, :])


def _chain(lay: Layout, gl: GroupLayout, theta, xf, d, active, checkpoint: bool = False,
           bias=None):
    """Simulate every piece of a group: (yhat (n_p, R), x_end (n_p, S), ok (n_p,), Y, X0).

    ``active`` (n_p,) bool: pieces whose failure counts (see :meth:`FitProblem.weights`);
    ``bias`` (n_p, B): each piece's biases of the channels ``gl.bias_ch``, added to yhat."""
    model, k = gl.model, gl.k
    vehicle = apply_parameters(lay.params, lay.vehicle.tree, theta)
    scales = jnp.asarray(model.scales)
    free_el = jnp.asarray(np.asarray(gl.free_el, np.int64), jnp.int32)
    X0 = d.x0_base
    if len(gl.free_el):
        X0 = X0.at[:, free_el].add(d.src_free * scales[free_el][None, :] * xf)

    bias_ch = jnp.asarray(np.asarray(gl.bias_ch, np.int64), jnp.int32)

    def body(x_carry, p):
        x_start = jnp.where(p["reset"], X0[p["src"]], x_carry)
        u_full = model.voltages(vehicle, p["u_full"], p["supply"])
        u_half = model.voltages(vehicle, p["u_half"], p["supply"])
        xs, status = model.rollout(vehicle, x_start, u_full, u_half, lay.dt, k,
                                   checkpoint, lay.stage_loop, lay.method)
        Y = model.channels(vehicle, xs, u_full[::k], gl.channels)  # (C, n_kept)
        vals = Y[p["row_ch"][:, None], p["row_idx"]]  # (R, 4)
        yhat = jnp.sum(vals * p["row_w"], axis=1)
        if gl.bias_ch:
            yhat = yhat + jnp.sum(jnp.where(p["row_ch"][:, None] == bias_ch[None, :],
                                            p["bias"][None, :], 0.0), axis=1)
        ok = (status.code == 0) | (status.step > p["valid"]) | ~p["active"]
        return xs[-1], (yhat, xs[-1], ok, Y)

    per_piece = {key: getattr(d, key) for key in ("reset", "src", "valid", "u_full",
                                                  "u_half", "supply", "row_ch", "row_idx",
                                                  "row_w")}
    per_piece["active"] = active
    per_piece["bias"] = (bias if bias is not None
                         else jnp.zeros((d.reset.shape[0], len(gl.bias_ch)), X0.dtype))
    _, (yhat, x_end, ok, Y) = jax.lax.scan(body, jnp.zeros(model.size, X0.dtype), per_piece)
    return yhat, x_end, ok, Y, X0


def _group_residual(lay: Layout, gl: GroupLayout, theta, xf, d, w, checkpoint=False,
                    bias=None):
    yhat, x_end, ok, Y, X0 = _chain(lay, gl, theta, xf, d, w["active"], checkpoint, bias)
    r_meas = _weighted(yhat - d.row_y, w["rows"])
    parts = [r_meas.reshape(-1)]
    if gl.pairs:
        sig = w["continuity"] * jnp.asarray(gl.model.scales)
        r_c = (x_end[d.pair_end_piece] - X0[d.pair_b]) / sig[None, :]
        r_c = jnp.where(w["active"][d.pair_end_piece][:, None], r_c, 0.0)
        parts.append(r_c.reshape(-1))
    return jnp.concatenate(parts), jnp.all(ok), (yhat, Y, x_end)


def residual_group(lay: Layout, i: int, z, d, w):
    """(r, ok, aux) of group ``i`` alone (:meth:`FitProblem.residual`)."""
    gl = lay.groups[i]
    theta, xf, b = _split_group(lay, gl, z, d)
    return _group_residual(lay, gl, theta, xf, d, w, False, b)


def residual(lay: Layout, z, data, weights, checkpoint=False):
    """(r, ok, aux) (:meth:`FitProblem.residual`)."""
    theta, xfs, biases = _split_z(lay, z, data)
    rs, oks, aux = [], [], []
    for gl, xf, b, d, w in zip(lay.groups, xfs, biases, data, weights, strict=True):
        r, ok, a = _group_residual(lay, gl, theta, xf, d, w, checkpoint, b)
        rs.append(r)
        oks.append(ok)
        aux.append(a)
    return jnp.concatenate(rs), jnp.all(jnp.stack(oks)), aux


def cost(lay: Layout, z, data, weights):
    """(1/2 |r|^2, ok), RK4 steps checkpointed as the settings say (reverse mode)."""
    r, ok, _ = residual(lay, z, data, weights, checkpoint=lay.checkpoint)
    return 0.5 * jnp.sum(r * r), ok


def _group_jacobians(lay: Layout, gl: GroupLayout, theta, xf, d, w, bias=None):
    """Forward-mode derivatives of a group's outputs: ((dyhat/dtheta, dyhat/dc), (dx_end/dtheta,
    dx_end/dc)), (yhat, x_end, ok, X0, Y), c the compressed state directions (F,)."""
    F = len(gl.free_el)

    def outputs(th, c):
        xf_c = xf + c[None, :] * d.src_free if F else xf
        yhat, x_end, ok, Y, X0 = _chain(lay, gl, th, xf_c, d, w["active"], bias=bias)
        return (yhat, x_end), (yhat, x_end, ok, X0, Y)

    if F:
        return jax.jacfwd(outputs, argnums=(0, 1), has_aux=True)(theta, jnp.zeros(F, theta.dtype))
    (dy_t, dx_t), out = jax.jacfwd(lambda th: outputs(th, jnp.zeros(0, theta.dtype)),
                                   has_aux=True)(theta)
    return ((dy_t, None), (dx_t, None)), out


def _group_blocks(lay: Layout, gl: GroupLayout, theta, xf, d, w, bias=None):
    """Local Jacobian blocks of a group: list of (rows r (n, m), J (n, m, c), cols (n, c))."""
    F, P = len(gl.free_el), lay.n_params
    ((dy_t, dy_c), (dx_t, dx_c)), (yhat, x_end, ok, X0, Y) = _group_jacobians(
        lay, gl, theta, xf, d, w, bias)
    dummy = lay.size  # an extra column, dropped at the end
    blocks = []
    # Measurement rows: columns theta + this piece's source's free entries.
    r_meas = _weighted(yhat - d.row_y, w["rows"])
    n_p = r_meas.shape[0]
    Jm = _weighted(dy_t, w["rows"][..., None])  # (n_p, R, P)
    cols = jnp.broadcast_to(jnp.arange(P), (n_p, P))
    if F:
        Jm = jnp.concatenate([Jm, _weighted(dy_c, w["rows"][..., None])], axis=2)
        c_src = d.col[d.src]
        cols = jnp.concatenate([cols, jnp.where(c_src >= 0, c_src, dummy)], axis=1)
    if gl.bias_ch:  # d yhat / d b_j = scale_j on the rows of channel j (linear)
        scale = jnp.asarray([BIAS_SCALES[gl.channels[c]] for c in gl.bias_ch], Jm.dtype)
        onehot = d.row_ch[:, :, None] == jnp.asarray(np.asarray(gl.bias_ch), jnp.int32)[
            None, None, :]
        Jb = jnp.where(onehot, scale[None, None, :] * w["rows"][..., None], 0.0)
        Jm = jnp.concatenate([Jm, Jb], axis=2)
        cols = jnp.concatenate([cols, jnp.where(d.bias_col >= 0, d.bias_col, dummy)], axis=1)
    blocks.append((r_meas, Jm, cols))
    # Continuity rows.
    if gl.pairs:
        S = gl.model.size
        sig = w["continuity"] * jnp.asarray(gl.model.scales)
        e = d.pair_end_piece
        act = w["active"][e][:, None]
        r_c = jnp.where(act, (x_end[e] - X0[d.pair_b]) / sig[None, :], 0.0)
        n_q = r_c.shape[0]
        Jq = [dx_t[e] / sig[None, :, None], dx_c[e] / sig[None, :, None]]
        ca, cb = d.col[d.pair_a], d.col[d.pair_b]
        cols_q = [jnp.broadcast_to(jnp.arange(P), (n_q, P)), jnp.where(ca >= 0, ca, dummy)]
        # d x0_e / d s_f = scale_e, so d r_c,e / d s_f = -scale_e / sig_e = -1 / continuity.
        B = np.zeros((S, F))
        B[np.asarray(gl.free_el), np.arange(F)] = -1.0
        Jq.append(jnp.broadcast_to(jnp.asarray(B) / w["continuity"], (n_q, S, F)))
        cols_q.append(jnp.where(cb >= 0, cb, dummy))
        Jq = jnp.where(act[..., None], jnp.concatenate(Jq, axis=2), 0.0)
        blocks.append((r_c, Jq, jnp.concatenate(cols_q, axis=1)))
    return blocks, jnp.all(ok), (yhat, Y, x_end)


def linearize_group(lay: Layout, i: int, z, d, w):
    """(r, ok, A, g, aux) of group ``i`` alone; :meth:`FitProblem.linearize` sums A and g
    over the groups."""
    gl = lay.groups[i]
    theta, xf, b = _split_group(lay, gl, z, d)
    n = lay.size + 1
    A = jnp.zeros((n, n), z.dtype)
    grad = jnp.zeros(n, z.dtype)
    blocks, ok, aux = _group_blocks(lay, gl, theta, xf, d, w, b)
    rs = []
    for r, J, cols in blocks:
        Ab = jnp.einsum("nri,nrj->nij", J, J)
        gb = jnp.einsum("nri,nr->ni", J, r)
        A = A.at[cols[:, :, None], cols[:, None, :]].add(Ab)
        grad = grad.at[cols].add(gb)
        rs.append(r.reshape(-1))
    return jnp.concatenate(rs), ok, A[:-1, :-1], grad[:-1], aux


def jacobian_dense(lay: Layout, z, data, weights):
    """(r, J, ok) (:meth:`FitProblem.jacobian`)."""
    theta, xfs, biases = _split_z(lay, z, data)
    rows, oks = [], []
    m0 = 0
    M = sum(d.row_ch.size + (d.pair_a.shape[0] * gl.model.size if gl.pairs else 0)
            for gl, d in zip(lay.groups, data, strict=True))
    J = jnp.zeros((M, lay.size + 1), z.dtype)
    for gl, xf, b, d, w in zip(lay.groups, xfs, biases, data, weights, strict=True):
        blocks, ok, _ = _group_blocks(lay, gl, theta, xf, d, w, b)
        oks.append(ok)
        for r, Jb, cols in blocks:
            nb, mb, cb = Jb.shape
            row_ids = m0 + jnp.arange(nb * mb).reshape(nb, mb)
            J = J.at[row_ids[:, :, None], cols[:, None, :]].add(Jb)
            rows.append(r.reshape(-1))
            m0 += nb * mb
    return jnp.concatenate(rows), J[:, :-1], jnp.all(jnp.stack(oks))


def _weighted(x, w):
    """x * w with 0 wherever w is 0, even where x is not finite (the padding rows, and rows
    beyond a continuation's horizon whose simulation may have failed)."""
    return jnp.where(w != 0, x * w, 0.0)

"""Field paths: names of one vehicle coefficient or a group of them, and values set through them.

Field paths name one scalar or a group of them, as identification and sweeps use them:
``rho``, ``body.mass``, ``drag.cd`` (all three), ``drag.cd[2]``, ``drag.cp_pos[0][2]``,
``thrusters.port.gamma``, ``thrusters.*.dbeta`` (a glob over thruster names). The leaves and
their schema shapes come from the coefficient fields of :mod:`auvjax.vehicle`; new values are
checked by the same rules as the vehicle file (:func:`check_values`).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.vehicle import (
    DIRECTION,
    FRACTION,
    INERTIA,
    NON_NEGATIVE,
    POSITIVE,
    Vehicle,
    VehicleError,
    coefficient_fields,
    spec,
)

__all__ = [
    "expand_paths",
    "get_value",
    "set_values",
    "batch_vehicle",
    "batched_field",
    "scalar_paths",
    "check_values",
]
_SEGMENT = re.compile(r"\[(\d+)\]")


@dataclass(frozen=True)
class Leaf:
    """A resolved leaf: attribute chain from the vehicle, schema shape and sign rule (the
    field's metadata), and a display prefix."""

    chain: tuple  # ("drag", "cd") or ("thrusters", 0, "gamma")
    shape: tuple[int, ...]
    rule: str
    prefix: str  # "drag.cd" or "thrusters.port.gamma"


def _group_leaves(obj, chain: tuple, prefix: str) -> list[Leaf]:
    """The coefficient leaves of one part (an optional one only where it is set)."""
    return [Leaf((*chain, f.name), *spec(f), f"{prefix}{f.name}")
            for f in coefficient_fields(obj)
            if not f.metadata["optional"] or getattr(obj, f.name) is not None]


def leaves(vehicle: Vehicle) -> list[Leaf]:
    """Every coefficient leaf of the vehicle, in file order."""
    out = _group_leaves(vehicle, (), "")
    for group in ("body", "drag", "instruments"):
        if getattr(vehicle, group) is not None:
            out += _group_leaves(getattr(vehicle, group), (group,), f"{group}.")
    for i, t in enumerate(vehicle.thrusters):
        out += _group_leaves(t, ("thrusters", i), f"thrusters.{t.name}.")
    return out


def leaf_value(vehicle: Vehicle, leaf: Leaf):
    """The (unconverted) value of ``leaf`` in ``vehicle``."""
    return _get_chain(vehicle, leaf.chain)


def _all_indices(shape):
    return [()] if not shape else list(np.ndindex(*shape))


def _path_str(leaf: Leaf, index: tuple[int, ...]) -> str:
    return leaf.prefix + "".join(f"[{i}]" for i in index)


def scalar_paths(vehicle: Vehicle) -> list[str]:
    """Every scalar field path of the vehicle, in file order."""
    return [_path_str(lf, ix) for lf in leaves(vehicle) for ix in _all_indices(lf.shape)]


def _resolve(vehicle: Vehicle, pattern: str) -> list[tuple[Leaf, tuple[int, ...]]]:
    pattern = pattern.strip()
    m = re.fullmatch(r"([A-Za-z_][\w.*?\-\[\]]*?)((?:\[\d+\])*)", pattern)
    if not m:
        raise VehicleError(f"field path {pattern!r}: not of the form group.key[i][j]")
    stem, idx_text = m.group(1), m.group(2)
    index = tuple(int(i) for i in _SEGMENT.findall(idx_text))
    matches = [lf for lf in leaves(vehicle) if fnmatch.fnmatchcase(lf.prefix, stem)]
    if not matches:
        raise VehicleError(
            f"field path {pattern!r}: unknown field (known: rho, g, body.*, drag.*, "
            f"thrusters.<{'|'.join(vehicle.thruster_names) or 'name'}>.*"
            + (", supply" if vehicle.supply is not None else "")
            + (", instruments.*" if vehicle.instruments is not None else "") + ")"
        )
    out = []
    for lf in matches:
        if len(index) > len(lf.shape):
            raise VehicleError(
                f"field path {pattern!r}: {lf.prefix} has shape {list(lf.shape)}, too many indices"
            )
        for ax, (i, n) in enumerate(zip(index, lf.shape, strict=False)):
            if i >= n:
                raise VehicleError(
                    f"field path {pattern!r}: index {i} out of range for axis {ax} of "
                    f"{lf.prefix} (size {n})"
                )
        rest = lf.shape[len(index):]
        out += [(lf, index + ix) for ix in _all_indices(rest)]
    return out


def expand_paths(vehicle: Vehicle, patterns: str | Iterable[str]) -> list[str]:
    """Expand paths and globs (``drag.cd``, ``thrusters.*.gamma``) into scalar paths.

    Args:
        patterns: one pattern or several; a string may hold a comma-separated list.

    Returns:
        Unique scalar paths (``drag.cd[0]``, ``thrusters.port.gamma``) in the order given.

    Raises:
        VehicleError: for an unknown field, bad syntax or an index out of range.
    """
    if isinstance(patterns, str):
        patterns = [p for p in patterns.split(",") if p.strip()]
    out: list[str] = []
    for p in patterns:
        for lf, ix in _resolve(vehicle, p):
            s = _path_str(lf, ix)
            if s not in out:
                out.append(s)
    return out


def _one(vehicle: Vehicle, path: str) -> tuple[Leaf, tuple[int, ...]]:
    res = _resolve(vehicle, path)
    if len(res) != 1 or "*" in path or "?" in path:
        raise VehicleError(f"field path {path!r}: names {len(res)} values, expected one scalar")
    return res[0]


def _get_chain(obj, chain):
    for c in chain:
        obj = obj[c] if isinstance(c, int) else getattr(obj, c)
    return obj


def _replace_chain(obj, chain, value):
    head, rest = chain[0], chain[1:]
    if isinstance(head, int):
        items = list(obj)
        items[head] = value if not rest else _replace_chain(items[head], rest, value)
        return tuple(items)
    new = value if not rest else _replace_chain(getattr(obj, head), rest, value)
    return dataclasses.replace(obj, **{head: new})


def get_value(vehicle: Vehicle, path: str) -> jax.Array:
    """The value at one scalar path (with any trailing batch axes of the leaf)."""
    lf, ix = _one(vehicle, path)
    return jnp.asarray(_get_chain(vehicle, lf.chain))[ix]


def set_values(vehicle: Vehicle, values: Mapping[str, Any]) -> Vehicle:
    """A new vehicle with the given scalar paths set; traceable (works under jit/grad).

    Setting an off-diagonal inertia term also sets its mirror, so the tensor stays symmetric.
    Setting a thruster direction component does not renormalise the direction. Values known
    outside a trace go through the vehicle-file rules first (:func:`check_values`: a negative
    mass or a NaN drag coefficient raises :class:`VehicleError`).
    """
    known = {p: v for p, v in values.items() if not isinstance(v, jax.core.Tracer)}
    if known and batched_field(vehicle) is None:
        check_values(vehicle, known, "set_values")
    for path, value in values.items():
        lf, ix = _one(vehicle, path)
        leaf = jnp.asarray(_get_chain(vehicle, lf.chain))
        value = jnp.asarray(value, dtype=leaf.dtype)
        leaf = leaf.at[ix].set(value)
        if lf.prefix == "body.inertia" and ix[0] != ix[1]:
            leaf = leaf.at[ix[::-1]].set(value)
        vehicle = _replace_chain(vehicle, lf.chain, leaf)
    return vehicle


def batched_field(vehicle: Vehicle) -> str | None:
    """The first field that carries batch axes (more dimensions than the schema gives it),
    None for an unbatched vehicle."""
    for leaf in leaves(vehicle):
        if np.ndim(_get_chain(vehicle, leaf.chain)) > len(leaf.shape):
            return leaf.prefix
    return None


def batch_vehicle(vehicle: Vehicle, values: Mapping[str, Any]) -> Vehicle:
    """A batch-last vehicle: each path in ``values`` gets a (B,) array of values.

    Leaves that any path touches get a trailing axis of size B (their other entries repeated);
    every other leaf stays as it is and broadcasts. The dynamics accept this layout directly
    together with a state of shape (12 + 2n, B).
    """
    flat = [k for k, v in values.items() if np.ndim(v) != 1]
    if flat:
        raise VehicleError(f"batch_vehicle: {flat[0]}: expected a 1-D array of values, one per "
                           f"variant, got shape {np.shape(values[flat[0]])}")
    sizes = {int(np.shape(v)[0]) for v in values.values()}
    if len(sizes) != 1:
        raise VehicleError(f"batch_vehicle: value arrays differ in length: {sorted(sizes)}")
    (B,) = sizes
    resolved = [(_one(vehicle, p), jnp.asarray(v)) for p, v in values.items()]
    touched = {lf.chain for (lf, _), _ in resolved}
    for chain in touched:
        leaf = jnp.asarray(_get_chain(vehicle, chain))
        vehicle = _replace_chain(
            vehicle, chain, jnp.broadcast_to(leaf[..., None], (*leaf.shape, B))
        )
    for (lf, ix), v in resolved:
        leaf = _get_chain(vehicle, lf.chain)
        leaf = leaf.at[ix].set(v.astype(leaf.dtype))
        if lf.prefix == "body.inertia" and ix[0] != ix[1]:
            leaf = leaf.at[ix[::-1]].set(v.astype(leaf.dtype))
        vehicle = _replace_chain(vehicle, lf.chain, leaf)
    return vehicle




def check_values(vehicle: Vehicle, values: Mapping[str, Any], where: str = "") -> None:
    """Check new values for scalar paths against the vehicle-file rules, before any compute.

    The rules are the fields' (``formats.md``): finite numbers; positive or non-negative
    fields stay so; an inertia tensor stays positive definite (off-diagonal terms are
    mirrored, as in :func:`set_values`); a thruster direction keeps a non-zero length.

    Args:
        vehicle: the base vehicle (unbatched).
        values: {scalar path: value, or (V,) values, one per variant}.
        where: prefix for the error message (a file name or option).

    Raises:
        VehicleError: naming the path, the offending value and, for arrays, its index.
    """
    pre = f"{where}: " if where else ""
    resolved = {
        p: (_one(vehicle, p), np.atleast_1d(np.asarray(v, np.float64))) for p, v in values.items()
    }
    batched = any(np.ndim(v) > 0 for v in values.values())

    def variant(i) -> str:  # which variant, when the values are one per variant
        return f" (variant {i})" if batched else ""

    for path, (_, arr) in resolved.items():
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise VehicleError(
                f"{pre}{path}: non-finite value {float(arr[bad[0]])!r}{variant(bad[0])}"
            )
    by_leaf: dict[tuple, list] = {}
    for path, ((lf, ix), arr) in resolved.items():
        by_leaf.setdefault(lf.chain, []).append((path, lf, ix, arr))
    for entries in by_leaf.values():
        rule = entries[0][1].rule
        if rule in (POSITIVE, NON_NEGATIVE, FRACTION):
            for path, _, _, arr in entries:
                bad = np.flatnonzero(arr <= 0 if rule == POSITIVE else
                                     (arr < 0) | (arr >= 1) if rule == FRACTION else arr < 0)
                if bad.size:
                    sign = {POSITIVE: "> 0", NON_NEGATIVE: ">= 0"}.get(rule, "in [0, 1)")
                    raise VehicleError(
                        f"{pre}{path}: must be {sign}, got {float(arr[bad[0]])!r}"
                        f"{variant(bad[0])}"
                    )
        elif rule in (INERTIA, DIRECTION):
            bad, full = _check_whole_leaf(vehicle, entries)
            if bad is not None:
                paths = ", ".join(p for p, *_ in entries)
                what = ("inertia tensor is not positive definite" if rule == INERTIA
                        else "zero-length thruster direction")
                raise VehicleError(f"{pre}{paths}: {what} {full[bad].tolist()}{variant(bad)}")


def _check_whole_leaf(vehicle: Vehicle, entries: list) -> tuple[int | None, np.ndarray]:
    """An inertia tensor or a direction with the new values in (one per variant): the first
    variant that breaks its rule (None if none) and the (V, ...) leaves."""
    lf = entries[0][1]
    n = max(arr.size for *_, arr in entries)
    base = np.asarray(_get_chain(vehicle, lf.chain), np.float64)
    full = np.broadcast_to(base, (n, *base.shape)).copy()
    for _, _, ix, arr in entries:
        full[(slice(None), *ix)] = arr
        if lf.rule == INERTIA and ix[0] != ix[1]:
            full[(slice(None), *ix[::-1])] = arr
    if lf.rule == INERTIA:
        ok = np.all(np.linalg.eigvalsh(full) > 0, axis=1)
    else:
        ok = np.linalg.norm(full, axis=1) > 1e-9
    bad = np.flatnonzero(~ok)
    return (int(bad[0]) if bad.size else None), full

"""Free parameters: vehicle field paths, ties, and the reparameterisations that keep them valid.

The optimiser works on an unconstrained vector theta (one entry per free value); the vehicle sees
the physical values p(theta). Constraints are built into the map, never enforced by clipping
(``jnp.clip`` has zero gradient at its bounds and stalls a gradient-based fit there); the maps
are :mod:`auvjax.transforms`' (``log``, ``softplus``, ``upper``, ``bounded``, ``linear``).

p0 is the starting value (the vehicle file's), so theta = 0 is the start for every transform
but ``bounded``, and theta is dimensionless and O(1) for all of them, which suits both BFGS
and Levenberg-Marquardt. Defaults: ``log`` for every coefficient the vehicle schema keeps
positive or non-negative, ``linear`` for signed ones (positions, directions, centres of
pressure and buoyancy, pitch, off-diagonal inertia).

A *tie* makes the matches of a glob share one value (``thrusters.*.gamma`` tied: one gamma for
all thrusters); untied, a glob frees each match on its own.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.fields import expand_paths, get_value, set_values
from auvjax.transforms import (
    TRANSFORMS,
    linear_scale,
    theta_start,
    transform_inverse,
    transform_value,
)
from auvjax.vehicle import Vehicle, VehicleError

__all__ = ["FreeParameter", "ParameterSpace", "TRANSFORMS", "apply_parameters",
           "default_transform"]


# Leaves whose values may take either sign (the vehicle schema's "any" rule).
_SIGNED = re.compile(
    r"(body\.center_of_buoyancy|drag\.cp_pos|drag\.cp_neg|instruments\.[a-z_]+"
    r"|thrusters\.[^.]+\.(position|direction|pitch))"
    r"(\[\d+\])*"
)


def default_transform(path: str) -> str:
    """``linear`` for signed quantities, ``log`` for the positive / non-negative ones."""
    if _SIGNED.fullmatch(path):
        return "linear"
    m = re.fullmatch(r"body\.inertia\[(\d)\]\[(\d)\]", path)
    if m and m.group(1) != m.group(2):
        return "linear"
    return "log"


@dataclass(frozen=True)
class FreeParameter:
    """One entry of theta: a scalar path, or a tied group of paths sharing one value.

    Attributes:
        name: the path, or the tie pattern for a tied group.
        paths: the scalar paths it sets.
        initial: p0, the starting physical value.
        transform: one of :data:`TRANSFORMS`.
        lower, upper: bounds (None where open).
        scale: s of the ``linear`` transform.
    """

    name: str
    paths: tuple
    initial: float
    transform: str
    lower: float | None = None
    upper: float | None = None
    scale: float = 1.0

    def theta0(self) -> float:
        """theta at the starting value."""
        return theta_start(self.transform, self.initial, self.lower, self.upper)

    def value(self, theta):
        """p(theta) (traceable)."""
        return transform_value(self.transform, theta, self.initial, self.lower, self.upper,
                               self.scale)

    def theta_of(self, value: float) -> float:
        """The inverse map: theta for a physical value (must satisfy the constraint)."""
        return transform_inverse(self.transform, value, self.initial, self.lower, self.upper,
                                 self.scale)


def _as_list(patterns) -> list[str]:
    if patterns is None:
        return []
    if isinstance(patterns, str):
        return [p.strip() for p in patterns.split(",") if p.strip()]
    out = []
    for p in patterns:
        out += _as_list(p)
    return out


class ParameterSpace:
    """The map theta -> vehicle for a set of free paths.

    Args:
        vehicle: the starting vehicle (its values are p0 and everything not freed stays).
        free: patterns (``"drag.cd,thrusters.*.gamma"`` or a list), expanded by
            :func:`auvjax.fields.expand_paths`.
        tie: patterns whose matches share one value (each must match free paths only).
        bounds: {pattern: (lo, hi)}, either side may be None.
        transforms: {pattern: transform name} overriding the default.
        allow_none: accept no free paths (a problem of initial states and biases alone,
            :func:`identification.predict.predict`).

    Raises:
        VehicleError: unknown paths, a tie or bound on a path that is not free, a starting
            value outside its bounds or at a log transform's floor, an unknown transform.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        free,
        tie: Iterable[str] | str | None = None,
        bounds: Mapping[str, tuple] | None = None,
        transforms: Mapping[str, str] | None = None,
        allow_none: bool = False,
    ):
        paths = expand_paths(vehicle, _as_list(free))
        if not paths and not allow_none:
            raise VehicleError("no free parameters given (e.g. --free drag.cd)")
        initial = {p: float(get_value(vehicle, p)) for p in paths}
        rule_lo, rule_hi, rule_tf = _rules(vehicle, initial, bounds, transforms)
        order = _groups(vehicle, initial, paths, tie)

        params = []
        self.notes: list[str] = []
        for name, members in order:
            values = [initial[p] for p in members]
            p0 = float(np.mean(values))
            if len(set(values)) > 1:
                self.notes.append(
                    f"tie {name!r}: starting values differ "
                    f"({', '.join(f'{v:g}' for v in values)}); "
                    f"starting from their mean {p0:g}"
                )
            lo = rule_lo.get(members[0])
            hi = rule_hi.get(members[0])
            tf = rule_tf.get(members[0])
            params.append(self._make(name, tuple(members), p0, tf, lo, hi))
        self.params: tuple[FreeParameter, ...] = tuple(params)
        self.vehicle = vehicle

    @staticmethod
    def _make(name, members, p0, tf, lo, hi) -> FreeParameter:
        if tf is None:
            if lo is not None and hi is not None:
                tf = "bounded"
            elif hi is not None:
                tf = "upper"
            elif lo is not None:
                tf = "log"
            else:
                tf = default_transform(members[0])
        if tf in ("log", "softplus"):
            lo = 0.0 if lo is None else lo
            if hi is not None:
                raise VehicleError(f"{name}: transform {tf!r} takes no upper bound (use bounded)")
            if not p0 > lo:
                raise VehicleError(
                    f"{name}: starting value {p0:g} must be above {lo:g} for the {tf} transform "
                    f"(give a bound or --transform {name}=linear)"
                )
        elif tf == "upper":
            if hi is None:
                raise VehicleError(f"{name}: transform 'upper' needs an upper bound")
            if not p0 < hi:
                raise VehicleError(f"{name}: starting value {p0:g} must be below {hi:g}")
        elif tf == "bounded":
            if lo is None or hi is None:
                raise VehicleError(f"{name}: transform 'bounded' needs both bounds")
            if not lo < p0 < hi:
                raise VehicleError(
                    f"{name}: starting value {p0:g} is not strictly inside the bounds "
                    f"({lo:g}, {hi:g})"
                )
        elif tf == "linear" and (lo is not None or hi is not None):
            raise VehicleError(f"{name}: transform 'linear' takes no bounds")
        return FreeParameter(name, members, p0, tf, lo, hi, linear_scale(p0))

    # ---- the map ---------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of free values (entries of theta)."""
        return len(self.params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    @property
    def paths(self) -> list[str]:
        """Every scalar path set, in order (a tied group contributes all its members)."""
        return [q for p in self.params for q in p.paths]

    def theta0(self) -> np.ndarray:
        """theta at the starting values, shape (n,)."""
        return np.array([p.theta0() for p in self.params], dtype=np.float64)

    def values(self, theta) -> jax.Array:
        """Physical values p(theta), shape (n,) (traceable)."""
        return _values(self.params, theta)

    def derivatives(self, theta) -> np.ndarray:
        """dp/dtheta per entry, shape (n,) (for the delta method)."""
        theta = jnp.asarray(theta, dtype=jnp.float64)
        return np.asarray(
            [jax.grad(p.value)(theta[i]) for i, p in enumerate(self.params)], dtype=np.float64
        )

    def theta_of(self, values: Mapping[str, float]) -> np.ndarray:
        """theta for physical values given by name (missing names keep theta0)."""
        out = self.theta0()
        for i, p in enumerate(self.params):
            if p.name in values:
                out[i] = p.theta_of(float(values[p.name]))
        return out

    def apply(self, vehicle: Vehicle, theta) -> Vehicle:
        """``vehicle`` with every free path set from theta (traceable; works under jit/grad)."""
        return apply_parameters(self.params, vehicle, theta)


def _matches(vehicle, initial, pattern: str, what: str) -> list[str]:
    """The free paths ``pattern`` matches (every match must be free)."""
    got = expand_paths(vehicle, pattern)
    stray = [p for p in got if p not in initial]
    if stray:
        raise VehicleError(f"{what} {pattern!r}: {stray[0]} is not a free parameter")
    return got


def _rules(vehicle, initial, bounds, transforms) -> tuple[dict, dict, dict]:
    """(lower, upper, transform) given per free path by the bound and transform patterns."""
    rule_lo: dict[str, float | None] = {}
    rule_hi: dict[str, float | None] = {}
    for pattern, lohi in (bounds or {}).items():
        try:
            lo, hi = lohi
        except (TypeError, ValueError):
            raise VehicleError(f"bound {pattern!r}: expected (lower, upper)") from None
        lo = None if lo is None else float(lo)
        hi = None if hi is None else float(hi)
        if lo is not None and hi is not None and not lo < hi:
            raise VehicleError(f"bound {pattern!r}: lower {lo:g} is not below upper {hi:g}")
        for p in _matches(vehicle, initial, pattern, "bound"):
            rule_lo[p], rule_hi[p] = lo, hi
    rule_tf: dict[str, str] = {}
    for pattern, name in (transforms or {}).items():
        if name not in TRANSFORMS:
            raise VehicleError(
                f"transform {pattern!r}: unknown {name!r} (one of {', '.join(TRANSFORMS)})"
            )
        for p in _matches(vehicle, initial, pattern, "transform"):
            rule_tf[p] = name
    return rule_lo, rule_hi, rule_tf


def _groups(vehicle, initial, paths, tie) -> list[tuple[str, list[str]]]:
    """(name, member paths) per entry of theta, in the order of ``paths``: a tied group where
    its first member comes, every untied path on its own."""
    groups: list[tuple[str, list[str]]] = []
    tied: dict[str, str] = {}
    for pattern in _as_list(tie):
        members = _matches(vehicle, initial, pattern, "tie")
        for p in members:
            if p in tied:
                raise VehicleError(f"tie {pattern!r}: {p} is already tied by {tied[p]!r}")
            tied[p] = pattern
        groups.append((pattern, members))
    order: list[tuple[str, list[str]]] = []
    seen_groups = set()
    for p in paths:
        if p in tied:
            if tied[p] not in seen_groups:
                seen_groups.add(tied[p])
                order.append(next(g for g in groups if g[0] == tied[p]))
        else:
            order.append((p, [p]))
    return order


def _values(params, theta) -> jax.Array:
    if not params:
        return jnp.zeros(0, jnp.result_type(theta))
    return jnp.stack([p.value(theta[i]) for i, p in enumerate(params)])


def apply_parameters(params: tuple, vehicle: Vehicle, theta) -> Vehicle:
    """``vehicle`` with every path of ``params`` (:attr:`ParameterSpace.params`, hashable)
    set from theta: :meth:`ParameterSpace.apply` for code that holds only the parameters
    (a compiled function's static layout). Traceable."""
    vals = _values(params, theta)
    return set_values(vehicle, {q: vals[i] for i, p in enumerate(params) for q in p.paths})

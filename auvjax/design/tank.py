"""The tank of a tank-test plan, and the constraints a planned run keeps in it.

A :class:`Tank` is a box with a start point (every run starts there at rest, heading along +x)
and a margin the path keeps from the walls, floor and surface, optionally a depth range too.
The constraints act on the predicted path: :func:`violation` (per state: how far outside the
box, how far |roll| and |pitch| beyond the limit), :func:`constraint_penalty` (its quadratic
penalty, acting from a slack inside the limits) and :func:`end_rest_penalty` (a run that must
end at rest); :func:`path_margins` reports how close each path came to the tank's sides.
Positions are displacements from the start point, in the vehicle's inertial frame (model.md:
x forward along the tank's length, y to starboard across it, z down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from auvjax import state as st
from auvjax.design.plan_errors import PlanInputError

__all__ = ["Tank", "TANK_MAX_M", "parse_tank", "path_margins", "violation", "constraint_penalty",
           "end_rest_penalty"]


@dataclass(frozen=True)
class Tank:
    """A tank as a box, and where each run starts in it.

    Coordinates (the vehicle's inertial frame, model.md: x forward along the tank's length,
    y to starboard across it, z down): the tank spans 0..length, 0..width, 0..depth (z = 0 the
    surface); every run starts at ``start`` at rest, heading along +x.

    Attributes:
        length, width, depth: [m].
        start: (x, y, z) of the start point [m]; default the tank's centre.
        margin: the distance the predicted path keeps from every wall, the floor and the
            surface [m].
        depth_range: (shallowest, deepest) depth [m] the CG keeps to besides (``--depth``:
            a camera's field, a tether, a sensor that must stay submerged); None: the floor and
            the surface less the margin only.
    """

    length: float
    width: float
    depth: float
    start: tuple | None = None
    margin: float = 0.5
    depth_range: tuple | None = None

    def start_point(self) -> tuple[float, float, float]:
        if self.start is not None:
            return tuple(float(s) for s in self.start)
        return (0.5 * self.length, 0.5 * self.width, 0.5 * self.depth)

    def box(self) -> np.ndarray:
        """(3, 2): the allowed displacement from the start point, (lo, hi) per axis [m]."""
        s = self.start_point()
        size = (self.length, self.width, self.depth)
        box = np.array([[self.margin - s[i], size[i] - self.margin - s[i]] for i in range(3)])
        if self.depth_range is not None:
            box[2] = (max(box[2, 0], self.depth_range[0] - s[2]),
                      min(box[2, 1], self.depth_range[1] - s[2]))
        return box

    def check(self) -> None:
        for name in ("length", "width", "depth"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= TANK_MAX_M):
                raise PlanInputError(f"{{tank}}: {name} must be a positive number of metres, at "
                                     f"most {TANK_MAX_M:g} (a tank, a lake's test area), got "
                                     f"{v!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise PlanInputError(f"{{margin}} must be >= 0, got {self.margin!r}")
        if self.depth_range is not None:
            d0, d1 = self.depth_range
            if not (math.isfinite(d0) and math.isfinite(d1) and 0 <= d0 < d1 <= self.depth):
                raise PlanInputError(f"{{depth_range}} {d0:g},{d1:g}: need 0 <= shallowest < "
                                     f"deepest <= the tank's depth {self.depth:g} m")
            z = self.start_point()[2]
            if not d0 < z < d1:
                raise PlanInputError(f"{{depth_range}} {d0:g},{d1:g}: the start depth {z:g} m is "
                                     "outside it ({start} X,Y,Z)")
        lo, hi = self.box().T
        if np.any(lo >= 0) or np.any(hi <= 0):
            s = self.start_point()
            raise PlanInputError(f"{{start}} {s[0]:g},{s[1]:g},{s[2]:g}: closer than the margin "
                                 f"{self.margin:g} m to a wall, the floor or the surface of the "
                                 f"{self.length:g} x {self.width:g} x {self.depth:g} m tank")


TANK_MAX_M = 1e5  # the largest tank side [m]: 100 km, any test area (1e308 is a typo)


def _numbers(text: str, sep: str, n: int) -> tuple | None:
    """``n`` numbers separated by ``sep``, or None if the text is not that."""
    try:
        out = tuple(float(p) for p in text.split(sep))
    except ValueError:
        return None
    return out if len(out) == n else None


def parse_tank(text: str, start: str | None = None, margin: float = 0.5,
               depth: str | None = None) -> Tank:
    """``LxWxD`` (metres), an optional ``X,Y,Z`` start point and an optional ``MIN,MAX`` depth
    range -> :class:`Tank` (checked)."""
    dims = _numbers(text.lower().replace(" ", ""), "x", 3)
    if dims is None:
        raise PlanInputError(f"{{tank}} {text!r}: expected LENGTHxWIDTHxDEPTH in metres, e.g. "
                             "20x8x4")
    st_pt = None if start is None else _numbers(start, ",", 3)
    if start is not None and (st_pt is None or not all(math.isfinite(v) for v in st_pt)):
        raise PlanInputError(f"{{start}} {start!r}: expected X,Y,Z in metres")
    rng = None if depth is None else _numbers(depth, ",", 2)
    if depth is not None and rng is None:
        raise PlanInputError(f"{{depth_range}} {depth!r}: expected SHALLOWEST,DEEPEST in metres, "
                             "e.g. 1,3")
    tank = Tank(*dims, start=st_pt, margin=float(margin), depth_range=rng)
    tank.check()
    return tank


def path_margins(xs, tank: Tank) -> np.ndarray:
    """The least distance of each run's path to the walls, floor and surface [m] (..., R):
    negative where the path leaves the tank. xs (..., R, T, S), displacements from the start."""
    s = np.asarray(tank.start_point())
    size = np.array([tank.length, tank.width, tank.depth])
    p = np.asarray(xs)[..., st.POS] + s
    return np.minimum(p, size - p).min(axis=(-1, -2))


def violation(xs, box, lim, slack_m=0.0, slack_rad=0.0):
    """Per state (..., 5): how far the position is outside the box (3,) less ``slack_m`` [m]
    per axis, and |roll|, |pitch| above ``lim`` less ``slack_rad``, in units of ``lim`` (1: the
    limit exceeded by 100%). xs (..., S), displacements from the start; box (3, 2)."""
    pos = xs[..., st.POS]
    ang = xs[..., st.ANGLES][..., :2]
    lead = (1,) * (pos.ndim - 1)
    lo = (box[:, 0] + slack_m).reshape(lead + (3,))
    hi = (box[:, 1] - slack_m).reshape(lead + (3,))
    over = jnp.maximum(pos - hi, 0.0) + jnp.maximum(lo - pos, 0.0)
    tilt = jnp.maximum(jnp.abs(ang) - (lim - slack_rad), 0.0) / lim
    return jnp.concatenate([over, tilt], axis=-1)


def end_rest_penalty(xs, tol, weight=100.0):
    """(the penalty on the final state's |velocities| and |Euler rates| (the state's first six)
    above 0.8 tol, squared, x ``weight`` [s^2] (100: a speed 0.1 m/s too high at the end weighs
    as much as a path 1 m outside the tank for 1 s); the largest excess over tol itself [m/s
    or rad/s]). xs (..., T, S)."""
    rates = jnp.abs(xs[..., -1, :6])
    over = jnp.maximum(rates - 0.8 * tol, 0.0)
    return weight * jnp.sum(over * over), jnp.max(jnp.maximum(rates - tol, 0.0))


def constraint_penalty(xs, box, lim, dt, slack_m=0.0, slack_rad=0.0):
    """(the quadratic penalty dt x sum of squared violations, acting from ``slack`` inside the
    limits; the largest violation of the limits themselves)."""
    viol = violation(xs, box, lim, slack_m, slack_rad)
    return jnp.sum(viol * viol) * dt, jnp.max(violation(xs, box, lim))

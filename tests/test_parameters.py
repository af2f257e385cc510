"""identification.parameters: the free values' paths, transforms and bounds."""

import math

import jax
import jax.numpy as jnp
import pytest

from auvjax.fields import get_value
from auvjax.vehicle import VehicleError
from identification.parameters import ParameterSpace


def test_paths_globs_and_ties(auviking):
    sp = ParameterSpace(auviking, "drag.cd,thrusters.*.gamma", tie="thrusters.*.gamma")
    assert sp.names == ["drag.cd[0]", "drag.cd[1]", "drag.cd[2]", "thrusters.*.gamma"]
    assert sp.params[3].paths == ("thrusters.port.gamma", "thrusters.starboard.gamma",
                                  "thrusters.vertical.gamma")
    theta = jnp.asarray([0.1, 0.0, -0.2, 0.3])
    v = sp.apply(auviking, theta)
    for name in ("port", "starboard", "vertical"):
        assert float(get_value(v, f"thrusters.{name}.gamma")) == pytest.approx(math.exp(0.3))
    assert float(get_value(v, "drag.cd[0]")) == pytest.approx(1.07 * math.exp(0.1))
    # Everything not freed keeps the file's value.
    assert float(get_value(v, "drag.cd[1]")) == pytest.approx(1.07)
    assert float(get_value(v, "thrusters.port.dbeta")) == 1.0


@pytest.mark.parametrize("tf, bounds", [("log", None), ("softplus", None), ("bounded", (0.2, 3.0)),
                                        ("upper", (None, 5.0)), ("linear", None)])
def test_transforms_invert_and_keep_bounds_without_clipping(auviking, tf, bounds):
    sp = ParameterSpace(auviking, "drag.cd[0]", transforms={"drag.cd[0]": tf},
                        bounds={"drag.cd[0]": bounds} if bounds else None)
    prm = sp.params[0]
    assert prm.transform == tf
    assert float(prm.value(prm.theta0())) == pytest.approx(1.07)
    lo, hi = bounds or (0.0, None)
    a = math.log(math.e - 1.0)  # softplus(a) = 1: the softplus map starts at p0
    formula = {  # p(theta) as the module docstring writes it, in plain math (p0 = 1.07)
        "log": lambda th: lo + (1.07 - lo) * math.exp(th),
        "softplus": lambda th: lo + (1.07 - lo) * math.log1p(math.exp(th + a)),
        "upper": lambda th: hi - (hi - 1.07) * math.exp(-th),
        "bounded": lambda th: lo + (hi - lo) / (1.0 + math.exp(-th)),
        "linear": lambda th: 1.07 + 1.07 * th,
    }[tf]
    for th in (-30.0, -3.0, -0.5, 0.0, 0.7, 4.0, 30.0):
        p = float(prm.value(jnp.asarray(th)))
        if abs(th) <= 4:
            assert prm.theta_of(p) == pytest.approx(th, abs=1e-9)
        # The value is the formula's, far out too (where the map nears its bound).
        assert p == pytest.approx(formula(th), rel=1e-12, abs=1e-300), th
        # The map never goes flat the way a clip would (only asymptotically at a bound).
        if abs(th) <= 4:
            assert float(jax.grad(prm.value)(jnp.asarray(th))) > 0.0


def test_default_transforms_by_sign(auviking):
    sp = ParameterSpace(
        auviking, "drag.cd[0],drag.cp_pos[0][2],body.inertia[0][1],thrusters.port.position[1]"
    )
    assert [p.transform for p in sp.params] == ["log", "linear", "linear", "linear"]


@pytest.mark.parametrize("kw, match", [
    (dict(free="drag.nope"), "unknown field"),
    (dict(free="drag.cd", tie="thrusters.*.gamma"), "not a free parameter"),
    (dict(free="drag.cd[0]", bounds={"drag.cd[0]": (2.0, 3.0)}), "not strictly inside"),
    (dict(free="drag.cd[0]", bounds={"drag.cd[0]": (3.0, 2.0)}), "not below"),
    (dict(free="drag.cd[0]", transforms={"drag.cd[0]": "cube"}), "unknown"),
    (dict(free="drag.cp_pos[0][1]", transforms={"drag.cp_pos[0][1]": "log"}), "above 0"),
    (dict(free=""), "no free parameters"),
])
def test_bad_parameter_specs(auviking, kw, match):
    with pytest.raises(VehicleError, match=match):
        ParameterSpace(auviking, **kw)

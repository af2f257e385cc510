"""auvjax.design.variants: a --vary grid is the Cartesian product with both ends, a glob sets
every match, a direction is renormalised."""

import math

import numpy as np
import pytest

from auvjax.design import sweep as sw

H = "thrusters.port.position[2],thrusters.starboard.position[2]"  # tied thruster height
CP = "drag.cp_pos[0][2]"  # fore-plane centre of pressure height (z down: < 0 is above)


@pytest.fixture(scope="module")
def grid4(auviking):
    """tests/test_sweep.py's grid (2 x 2)."""
    return sw.parse_vary(auviking, [f"{H}=-0.04:0.03:2", f"{CP}=-0.0508:0:2"])


def test_grid_is_the_cartesian_product_both_ends_included(auviking, grid4):
    assert grid4.columns == (H, CP)
    assert grid4.targets == (
        ("thrusters.port.position[2]", "thrusters.starboard.position[2]"),
        (CP,),
    )
    np.testing.assert_array_equal(
        grid4.values, [[-0.04, -0.0508], [-0.04, 0.0], [0.03, -0.0508], [0.03, 0.0]]
    )
    v = sw.parse_vary(auviking, ["body.mass=30:34:5"]).values[:, 0]
    np.testing.assert_allclose(v, [30, 31, 32, 33, 34])
    one = sw.parse_vary(auviking, ["body.mass=32:32:1"])
    assert len(one) == 1 and one.values[0, 0] == 32.0


def test_glob_sets_every_match_and_a_direction_is_renormalised(auviking):
    var = sw.parse_vary(
        auviking, ["thrusters.*.radius=0.03:0.04:2", "thrusters.port.direction[2]=0.5:0.5:1"]
    )
    assert var.targets[0] == tuple(f"thrusters.{n}.radius" for n in auviking.thruster_names)
    veh = sw.variant_vehicle(auviking, var, 1)
    assert all(float(t.radius) == 0.04 for t in veh.thrusters)
    d = np.asarray(veh.thrusters[0].direction)
    np.testing.assert_allclose(d, np.array([1.0, 0.0, 0.5]) / math.sqrt(1.25), rtol=1e-15)
    np.testing.assert_array_equal(np.asarray(veh.thrusters[1].direction), [1.0, 0.0, 0.0])

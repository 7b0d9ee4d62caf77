"""snakeopt.pose: angles and relative poses against hand geometry, and numpy against CasADi."""

import math

import casadi as ca
import numpy as np
import pytest

from snakeopt.pose import frame_to_world, relative_pose, wrap_angle


@pytest.mark.parametrize("a, want", [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
                                     (2 * math.pi, 0.0), (-0.5, -0.5), (7.0, 7.0 - 2 * math.pi)])
def test_wrap_angle_is_in_minus_pi_excluded_to_pi(a, want):
    assert wrap_angle(a) == pytest.approx(want, abs=1e-15)


def test_relative_pose_by_hand():
    # heading pi/2 (clockwise from x2): the tangent is +x1, the right-hand normal -x2
    (lat, ax), dth = relative_pose((1.0, 2.0), math.pi / 2, (1.5, 1.0), math.pi / 2 + 0.3)
    assert (lat, ax) == pytest.approx((1.0, 0.5), abs=1e-15) and dth == pytest.approx(0.3, abs=1e-15)
    (lat, ax), dth = relative_pose((0.0, 0.0), 0.0, (0.2, 0.7), -3.5)  # heading 0: tangent x2, normal x1
    assert (lat, ax) == pytest.approx((0.2, 0.7), abs=1e-15) and dth == pytest.approx(-3.5 + 2 * math.pi, abs=1e-15)


def test_frame_to_world_inverts_relative_pose_in_numpy_and_casadi():
    rng = np.random.default_rng(7)
    for _ in range(20):
        p0, th0, p1 = rng.normal(size=2), rng.uniform(-4, 4), rng.normal(size=2)
        local, _ = relative_pose(p0, th0, p1, 0.0)
        assert np.allclose(frame_to_world(p0, th0, local), p1, rtol=0, atol=1e-14)
        th = ca.SX.sym("th")
        f = ca.Function("f", [th], [ca.vertcat(*frame_to_world(p0, th, local, ca))])
        assert np.allclose(np.asarray(f(th0)).ravel(), p1, rtol=0, atol=1e-14)

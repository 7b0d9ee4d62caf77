"""Tunnel geometry against closed forms; obstacles against hand geometry."""

import math

import numpy as np
import pytest
import shapely

from snakeopt.errors import GeometryError
from snakeopt.tunnel import Tunnel, circle_obstacle, polygon_obstacle

L, H = 0.2, 0.4
K = math.pi / L


def paper_tunnel():
    # eq 25: three semicircles of radius L/pi, counter-clockwise, clockwise, counter-clockwise
    return Tunnel([0.0, H], 0.0, 0.05, [(L, -K), (L, K), (L, -K)])


def test_paper_tunnel_exit_by_hand_geometry():
    p, th = paper_tunnel().exit()
    assert np.allclose(p, [-6 * L / math.pi, H], rtol=0, atol=1e-14)
    assert th == pytest.approx(-math.pi, abs=1e-14)
    assert paper_tunnel().length == pytest.approx(3 * L, abs=1e-15)


def test_semicircle_midpoints_by_hand():
    t = paper_tunnel()
    r = L / math.pi
    # the top of the first dome, the bottom of the second, the top of the third
    pts = t.point(np.array([L / 2, 1.5 * L, 2.5 * L]))
    assert np.allclose(pts, [[-r, H + r], [-3 * r, H - r], [-5 * r, H + r]], rtol=0, atol=1e-14)


def test_junctions_are_g1():
    t = Tunnel([0.1, -0.2], 0.7, 0.04, [(0.1, 0.0), (0.3, 5.0), (0.05, 0.0), (0.2, -7.5)])
    eps = 1e-9
    for b in t.breaks[1:-1]:
        left = (t.point(np.array([b])) - t.point(np.array([b - eps]))) / eps
        right = (t.point(np.array([b + eps])) - t.point(np.array([b]))) / eps
        th = t.heading_at(np.array([b]))[0]
        # one heading at the junction, and the position is continuous
        assert abs(t.heading_at(np.array([b - 1e-15]))[0] - th) < 1e-14
        assert np.allclose(left[0], [math.sin(th), math.cos(th)], rtol=0, atol=1e-6)
        assert np.allclose(right[0], [math.sin(th), math.cos(th)], rtol=0, atol=1e-6)


def test_curvature_profile_is_piecewise_constant():
    t = paper_tunnel()
    u = np.array([0.05, 0.19, 0.21, 0.39, 0.41, 0.59])
    assert np.allclose(t.curvature(u), [-K, -K, K, K, -K, -K])


def test_walls_at_exactly_half_width():
    t = Tunnel([0.0, 0.0], 0.3, 0.06, [(0.2, 0.0), (0.3, 8.0), (0.1, -4.0)])
    u = np.linspace(0, t.length, 301)
    c = t.point(u)
    for wall in t.walls(301):
        assert np.allclose(np.hypot(*(wall - c).T), 0.03, rtol=0, atol=1e-14)
        # the offset is normal to the tangent
        th = t.heading_at(u)
        tangent = np.stack([np.sin(th), np.cos(th)], 1)
        assert np.max(np.abs(np.sum((wall - c) * tangent, 1))) < 1e-14


def test_arc_wall_radius():
    t = Tunnel([0.0, 0.0], 0.0, 0.05, [(0.5, 4.0)])
    centre = np.array([0.25, 0.0])  # positive curvature bends clockwise: centre on the right
    right, left = t.walls(101)
    assert np.allclose(np.hypot(*(right - centre).T), 0.25 - 0.025, rtol=0, atol=1e-14)
    assert np.allclose(np.hypot(*(left - centre).T), 0.25 + 0.025, rtol=0, atol=1e-14)


@pytest.mark.parametrize("width,pieces,match", [
    (0.05, [(0.1, 50.0)], "degenerate"),
    (0.05, [(0.1, -40.0)], "degenerate"),
    (-0.1, [(0.1, 0.0)], "width"),
    (0.05, [(0.0, 0.0)], "length"),
    (0.05, [], "at least one"),
])
def test_bad_tunnels(width, pieces, match):
    with pytest.raises(GeometryError, match=match):
        Tunnel([0, 0], 0.0, width, pieces)


def test_polygon_signed_distance_convex_and_not():
    sq = polygon_obstacle([[0, 0], [1, 0], [1, 1], [0, 1]])
    d = sq.signed_distance([[0.5, 0.5], [2.0, 0.5], [0.5, -0.25], [2, 2]])
    assert np.allclose(d, [-0.5, 1.0, 0.25, math.sqrt(2)], rtol=0, atol=1e-15)
    ell = polygon_obstacle([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])  # an L shape
    d = ell.signed_distance([[1.5, 1.5], [0.5, 1.5], [1.2, 1.1]])
    assert ell.signed_distance([[2.5, 1.5]])[0] == pytest.approx(math.hypot(0.5, 0.5), abs=1e-15)
    assert np.allclose(d, [0.5, -0.5, 0.1], rtol=0, atol=1e-14)  # (1.5, 1.5) is 0.5 above the edge y = 1


def test_circle_signed_distance_and_intersection():
    c = circle_obstacle([1.0, 1.0], 0.5)
    assert np.allclose(c.signed_distance([[1, 1], [1, 2], [2, 1]]), [-0.5, 0.5, 0.5])
    assert c.intersects_line(np.array([[0.0, 1.0], [2.0, 1.0]]))
    assert not c.intersects_line(np.array([[0.0, 1.6], [2.0, 1.6]]))
    assert c.distance_to_line(np.array([[0.0, 1.6], [2.0, 1.6]])) == pytest.approx(0.1, abs=1e-15)


def test_polyline_intersection_is_exact():
    sq = polygon_obstacle([[0, 0], [1, 0], [1, 1], [0, 1]])
    assert sq.intersects_line(np.array([[-1.0, 1.0], [0.0, 1.0]]))  # touches the corner edge
    assert not sq.intersects_line(np.array([[-1.0, 1.0 + 1e-12], [2.0, 1.0 + 1e-12]]))
    assert sq.distance_to_line(np.array([[-1, 2], [2, 2]])) == pytest.approx(1.0)


def test_bad_obstacles():
    with pytest.raises(GeometryError, match="at least 3"):
        polygon_obstacle([[0, 0], [1, 1]])
    with pytest.raises(GeometryError, match="not simple"):
        polygon_obstacle([[0, 0], [1, 1], [1, 0], [0, 1]])
    with pytest.raises(GeometryError, match="positive radius"):
        circle_obstacle([0, 0], 0.0)


def test_tunnel_region_contains_centreline_and_walls_bound_it():
    t = paper_tunnel()
    reg = t.region()
    assert reg.contains(shapely.Point(t.point(np.array([0.3]))[0]))
    assert reg.area == pytest.approx(t.length * t.width, rel=1e-3)

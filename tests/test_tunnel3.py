"""Spatial tunnels: the roll-offset theorem, G1 chains, the planar tunnel, distances."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from snakeopt.curve3 import HelixPiece, SpatialCurve
from snakeopt.errors import GeometryError
from snakeopt.tunnel import Tunnel
from snakeopt.tunnel3 import SpatialTunnel, arc, distance_bounds, helix, line, nearest_on_curve

TUNNEL = SpatialTunnel([0.1, 0.0, 0.2], [0.0, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                       (line(0.1), arc(0.2, 5.0, 0.7), helix(0.3, 4.0, 6.0, -1.0), line(0.1)))


def _interior(tunnel, ua, length, roll):
    """An interior of the given length from tunnel arc length ua, built from its body curvature
    (the tunnel's rotated by -roll: each piece's bending direction less roll) from the rolled frame."""
    R0, x0 = tunnel.interior_frame(np.array(ua), roll)
    b, pieces = tunnel.breaks, []
    for j, p in enumerate(tunnel.pieces):
        lo, hi = max(ua, b[j]), min(ua + length, b[j + 1])
        if hi > lo:
            pieces.append(HelixPiece(hi - lo, p.curvature, p.torsion, p.direction + p.torsion * (lo - b[j]) - roll))
    return SpatialCurve(tuple(pieces), x0, R0)


@pytest.mark.parametrize("roll", [0.0, 0.4, -2.0, math.pi])
def test_an_untwisted_interior_follows_the_tunnel_at_any_roll(roll):
    ua, length = 0.05, 0.55
    c = _interior(TUNNEL, ua, length, roll)
    s = np.linspace(0.0, length, 97)
    assert np.allclose(c.position(s), TUNNEL.point(ua + s), atol=1e-13, rtol=0)
    # its frames are the tunnel's turned by the roll, its curvature the tunnel's rotated by -roll
    R, _ = c.pose(s)
    Rt, _ = TUNNEL.interior_frame(ua + s, roll)
    assert np.allclose(R, Rt, atol=1e-13, rtol=0)
    inner = s[1:-1] + 1e-9
    assert np.allclose(c.kappa(inner), TUNNEL.body_kappa(ua + inner, roll), atol=1e-12, rtol=0)


def test_a_wrong_roll_leaves_the_centreline():
    # the body curvature at roll 0.4 started from the frame at roll 0 is off the tunnel
    ua, length = 0.05, 0.55
    R0, x0 = TUNNEL.interior_frame(np.array(ua), 0.0)
    c = _interior(TUNNEL, ua, length, 0.4)
    off = SpatialCurve(c.pieces, x0, R0)
    assert np.max(np.linalg.norm(off.position(np.array([length])) - TUNNEL.point(np.array([ua + length])), axis=1)) > 1e-2


def test_the_chain_is_g1_and_the_frame_is_the_entrance_frame():
    R, x = TUNNEL.pose(TUNNEL.breaks)
    for u in TUNNEL.breaks[1:-1]:
        Rl, xl = TUNNEL.pose(np.array([u - 1e-9]))
        assert np.allclose(Rl[0], R[list(TUNNEL.breaks).index(u)], atol=1e-7, rtol=0)
    assert np.allclose(R[0][:, 2], np.array([0.0, 0.3, 1.0]) / math.hypot(0.3, 1.0), atol=1e-15, rtol=0)
    assert np.allclose(R[0][:, 0], [1.0, 0.0, 0.0], atol=1e-15, rtol=0)


def test_a_planar_tunnel_is_the_spatial_one_in_its_plane():
    th = 0.3
    planar = Tunnel([0.0, 0.4], th, 0.05, ((0.1, 0.0), (0.2, -15.7), (0.2, 15.7)))
    # planar kappa > 0 bends toward -n2: the bending direction -pi/2 (kappa1 = kappa)
    spatial = SpatialTunnel([0.0, 0.4, 0.0], [math.sin(th), math.cos(th), 0.0], [0.0, 0.0, -1.0], 0.05,
                            (line(0.1), arc(0.2, 15.7, math.pi / 2), arc(0.2, 15.7, -math.pi / 2)))
    u = np.linspace(0, planar.length, 201)
    assert np.allclose(spatial.point(u)[:, :2], planar.point(u), atol=1e-13, rtol=0)
    assert np.allclose(spatial.point(u)[:, 2], 0, atol=1e-15, rtol=0)


def test_distance_to_the_centreline_against_a_refined_search():
    rng = np.random.default_rng(0)
    P = TUNNEL.point(rng.uniform(0, TUNNEL.length, 60)) + rng.normal(size=(60, 3)) * 0.03
    d, s = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)
    grid = np.linspace(0, TUNNEL.length, 20001)
    X = TUNNEL.point(grid)
    for k, p in enumerate(P):
        D = np.linalg.norm(X - p, axis=1)
        ref = math.inf
        for i in np.argsort(D)[:5]:  # refine around the five nearest grid points
            lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            r = minimize_scalar(lambda u: float(np.linalg.norm(TUNNEL.point(np.array([u]))[0] - p)),
                                bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
            ref = min(ref, r.fun, D[i])
        assert d[k] <= ref + 1e-12 and d[k] >= ref - 1e-12, (d[k], ref)
    assert np.allclose(np.linalg.norm(TUNNEL.point(s) - P, axis=1), d, atol=1e-15, rtol=0)
    assert np.allclose(TUNNEL.wall_clearance(P), 0.025 - d, atol=1e-12, rtol=0)


def test_distance_bounds_bracket_the_distance_and_stop_where_a_level_is_cleared():
    # against a 200 001-sample brute force (an upper bound of the distance within 2e-8 here): the
    # lower bound is below it; the points that may lie within (r - f, r + f) are exact to 1e-12; the
    # others stop early, some with brackets far wider than the tolerance
    rng = np.random.default_rng(5)
    P = TUNNEL.point(rng.uniform(0, TUNNEL.length, 300)) + rng.normal(size=(300, 3)) * 0.03
    r, f = 0.025, 0.004
    d, s, lo = distance_bounds(TUNNEL.centreline, P, 1e-12, TUNNEL.max_curvature, away=(r, f))
    X = TUNNEL.point(np.linspace(0, TUNNEL.length, 200001))
    brute = np.array([np.min(np.linalg.norm(X - p, axis=1)) for p in P])
    exact = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)[0]
    assert np.all(lo <= brute + 1e-15) and np.all(lo <= d) and np.all(d >= exact - 1e-12)
    assert np.allclose(np.linalg.norm(TUNNEL.point(s) - P, axis=1), d, atol=1e-15, rtol=0)
    near = (exact > r - f - 1e-9) & (exact < r + f + 1e-9)
    assert np.any(near) and np.all(d[near] - lo[near] <= 1e-12)
    assert np.allclose(d[near], exact[near], atol=1e-12, rtol=0)
    cleared = (d <= r - f) | (lo >= r + f)
    assert np.all(cleared | (d - lo <= 1e-12))
    assert np.sum(d - lo > 1e-6) >= 20  # the early stop acts


@pytest.mark.parametrize("kwargs, match", [
    (dict(width=0.0), "width must be positive"),
    (dict(width=math.nan), "width must be positive"),
    (dict(pieces=()), "at least one piece"),
    (dict(pieces=(line(0.0),)), "length must be positive"),
    (dict(pieces=(arc(0.1, -3.0),)), "curvature must be >= 0"),
    (dict(pieces=(arc(0.1, 40.0),)), "not larger than half the width"),
    (dict(pieces=(helix(0.1, 3.0, math.inf),)), "must be finite"),
    (dict(normal=[0.0, 0.0, 2.0]), "parallel to the direction"),
    (dict(direction=[0.0, 0.0, 0.0]), "zero vector"),
    (dict(pieces=((0.1, 0.0),)), "expected a line, arc or helix"),
])
def test_bad_tunnels(kwargs, match):
    args = dict(entrance=[0, 0, 0], direction=[0, 0, 1], normal=[1, 0, 0], width=0.05, pieces=(line(0.1),))
    args.update(kwargs)
    with pytest.raises(GeometryError, match=match):
        SpatialTunnel(**args)


def test_nearest_points_in_blocks_are_the_same_as_at_once(monkeypatch):
    # the (point x grid) distances are held NEAREST_PAIRS at a time: blocks of 3 points here
    import snakeopt.tunnel3 as tunnel3

    P = np.random.default_rng(3).normal(0.0, 0.3, (40, 3)) + TUNNEL.entrance
    whole = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)
    grid = 1 + 64 * len(TUNNEL.pieces)
    monkeypatch.setattr(tunnel3, "NEAREST_PAIRS", 3 * grid)
    blocks = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)
    assert np.array_equal(whole[0], blocks[0]) and np.array_equal(whole[1], blocks[1])


def test_the_grid_positions_are_kept_for_the_last_curves_and_never_stale():
    # the centreline's grid positions are kept between calls (a tunnel is met every frame), for the
    # KEPT_POSITIONS (curve, samples) met last, read-only; the results equal the uncached ones
    import snakeopt.curve3 as curve3

    P = np.random.default_rng(4).normal(0.0, 0.3, (20, 3)) + TUNNEL.entrance
    first = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)
    again = nearest_on_curve(TUNNEL.centreline, P, tol=1e-12, kappa_max=TUNNEL.max_curvature)
    assert np.array_equal(first[0], again[0])
    for k in range(curve3.KEPT_POSITIONS + 8):
        c = SpatialCurve((HelixPiece(0.2 + 0.01 * k, 2.0),), np.zeros(3), np.eye(3))
        d, _ = nearest_on_curve(c, P, tol=1e-12, kappa_max=2.0)
        brute = np.min(np.linalg.norm(P[:, None, :] - c.position(np.linspace(0, c.length, 20001))[None], axis=-1),
                       axis=1)
        assert np.all(d <= brute + 1e-12) and np.all(d >= brute - 1e-6)  # within tol; 20001 samples: 1e-6
        assert len(curve3._KEPT) <= curve3.KEPT_POSITIONS
    assert not any(hit[0] is TUNNEL.centreline for hit in curve3._KEPT.values())  # the oldest left
    X = next(iter(curve3._KEPT.values()))[2]
    with pytest.raises(ValueError):
        X[0, 0] = 1.0
    # the same curve at other samples is computed afresh, not read from the entry of its id
    c = SpatialCurve((HelixPiece(0.3, 2.0),), np.zeros(3), np.eye(3))
    s = np.linspace(0.0, 0.3, 17)
    assert np.array_equal(curve3.kept_positions(c, s), c.position(s))
    assert np.array_equal(curve3.kept_positions(c, s + 1e-3 * (s > 0.1)), c.position(s + 1e-3 * (s > 0.1)))

"""Collision geometry: exact primitives against shapely, certified bounds against dense sampling."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from snakeopt.clearance import Geometry, sagitta
from snakeopt.curve import ArcPiece, Curve, ModalPiece, kappa_peaks
from snakeopt.modes import mode_family
from snakeopt.problem import load_problem
from snakeopt.tunnel import circle_obstacle, polygon_obstacle

from conftest import ROOT

LIB = ["paper_fig5", "s_bend", "multi_tunnel", "goal_reach", "long_bend"]


def _reference(pb):
    """Independent geometry: shapely polygons, exact circles, walls as dense polylines (chord error <= 1e-9)."""
    obs = [ob for ob in pb.obstacles]
    walls = [shapely.LineString(w) for t in pb.tunnels for w in t.walls()]

    def point(p):
        out = []
        for ob in obs:
            if ob.kind == "circle":
                out.append(math.hypot(*(p - ob.center)) - ob.radius)
            else:
                d = shapely.distance(ob.geometry.exterior, shapely.Point(p))
                out.append(-d if ob.geometry.contains(shapely.Point(p)) else d)
        return out + [shapely.distance(w, shapely.Point(p)) for w in walls]

    def chord(p, q):
        line = shapely.LineString([p, q])
        out = [max(shapely.distance(shapely.Point(ob.center), line) - ob.radius, 0.0) if ob.kind == "circle"
               else shapely.distance(ob.geometry, line) for ob in obs]
        return out + [shapely.distance(w, line) for w in walls]

    return point, chord


@pytest.mark.parametrize("name", LIB)
def test_point_and_chord_distances_match_shapely(name):
    pb = load_problem(ROOT / "problems" / f"{name}.toml")
    G = Geometry(pb)
    point, chord = _reference(pb)
    rng = np.random.default_rng(7)
    lo = np.array([min(t.entrance[0] for t in pb.tunnels), min(t.entrance[1] for t in pb.tunnels)]) - 0.3
    P = rng.uniform(lo, lo + 0.9, (120, 2))
    Q = P + rng.normal(0.0, 0.05, P.shape)
    D, C = G.point_distances(P), G.chord_distances(P, Q)
    ref_p = np.array([point(p) for p in P])
    ref_c = np.array([chord(p, q) for p, q in zip(P, Q)])
    # walls are dense polylines in the reference: their chord error is <= 1e-9 (tunnel.CHORD_TOL)
    assert np.allclose(D, ref_p, rtol=0, atol=5e-9)
    hit = ref_c <= 0
    assert np.allclose(C[~hit], ref_c[~hit], rtol=0, atol=5e-9)
    assert np.all(C[hit] <= 5e-9)


def test_wall_primitives_are_the_offsets_of_the_centreline():
    pb = load_problem(ROOT / "problems" / "s_bend.toml")
    G = Geometry(pb)
    for t_i, t in enumerate(pb.tunnels):
        for side, w in zip((0, 1), t.walls(4001)):
            f = G.n_obstacles + 2 * t_i + side
            d = G.point_distances(w)[:, f]
            assert np.max(np.abs(d)) <= 1e-12


def test_rows_are_exact_at_their_point_and_outward_from_inside():
    ob_c = circle_obstacle([0.3, 0.3], 0.1)
    ob_p = polygon_obstacle([[-0.4, 0.2], [-0.2, 0.2], [-0.2, 0.4], [-0.4, 0.4]])
    G = Geometry(SimpleNamespace(obstacles=(ob_c, ob_p), tunnels=()))
    P = np.array([[0.3, 0.45], [0.32, 0.31], [-0.1, 0.3], [-0.25, 0.3], [-0.1, 0.5]])
    rows, feats = G.rows(P, 1, radius=10.0, margin=0.01)
    for p, r, f in zip(P, rows[:, 0], feats[:, 0]):
        wc, sig, c1, c2, rho, n1, n2, c0 = r
        g = wc * sig * (math.hypot(p[0] - c1, p[1] - c2) - rho) + n1 * p[0] + n2 * p[1] - c0
        assert g == pytest.approx(G.point_distances(p[None])[0, f] - 0.01, abs=1e-12)
    # inside the square: the plane of the nearest edge, normal pointing out (x1 > -0.2 is free)
    wc, sig, c1, c2, rho, n1, n2, c0 = rows[3, 0]
    assert wc == 0 and np.allclose([n1, n2], [1.0, 0.0], rtol=0, atol=1e-12) and c0 == pytest.approx(-0.19)
    # nearest to a corner from outside: a circle of radius 0 (the margin) at the vertex
    assert rows[4, 0, 0] == 1.0 and np.allclose(rows[4, 0, 2:5], [-0.2, 0.4, 0.01], rtol=0, atol=1e-12)


def test_curve_clearance_is_a_certified_bound_that_binds():
    ob = circle_obstacle([0.5, 0.2], 0.1)
    G = Geometry(SimpleNamespace(obstacles=(ob,), tunnels=()))
    c = Curve((ArcPiece(1.0, 0.0),), origin=np.array([0.0, 0.0]), heading=0.0)  # the x2 axis
    exact = 0.4  # |x1| of the centre minus the radius
    rep = G.curve_clearance(c.position, 0.0, 1.0, kbound=0.0, floor=exact, tol=1e-9)
    assert exact - 1e-9 <= rep.lower <= exact + 1e-12
    assert abs(rep.worst_s - 0.2) <= 1.0 / 16 and rep.worst >= exact - 1e-12  # a sample near the closest point
    # a floor above the true clearance trips: a sampled point is found below it
    rep = G.curve_clearance(c.position, 0.0, 1.0, kbound=0.0, floor=exact + 1e-6, tol=1e-9)
    assert rep.worst < exact + 1e-6 - 1e-9
    assert rep.minima and rep.minima[0][1] == 0


def test_seeds_save_work_and_never_change_the_bound():
    """An arc of curvature k = 2 (centre (1/k, 0)) passes a circle inside it; the exact clearance is
    R - rho - r = 0.1 at s* = 0.4. With the floor at the exact value the bound must be refined to
    1e-9 there: seeds at the contact save most of the work, seeds anywhere else change nothing."""
    k, r, s_star = 2.0, 0.05, 0.4
    R = 1.0 / k
    rho = R - 0.15
    C = np.array([R, 0.0]) + rho * np.array([-math.cos(k * s_star), math.sin(k * s_star)])
    G = Geometry(SimpleNamespace(obstacles=(circle_obstacle(C, r),), tunnels=()))
    c = Curve((ArcPiece(1.0, k),))
    exact = R - rho - r
    calls = []

    def position(s):
        calls.append(np.size(s))
        return c.position(s)

    work = {}
    for label, seeds in (("none", ()), ("contact", (s_star,)), ("near", (s_star + 1e-3,)), ("far", (0.9, 0.05))):
        calls.clear()
        rep = G.curve_clearance(position, 0.0, 1.0, kbound=k, floor=exact, tol=1e-9, seeds=seeds)
        assert exact - 1e-9 <= rep.lower <= exact + 1e-12, label
        assert abs(rep.worst_s - s_star) <= 1e-3 + 1.0 / 16, label
        work[label] = len(calls)
    assert work["contact"] <= work["none"] / 2, work  # the bisection levels the seeds save
    # seeds are distinct and at most 64 (each adds 31 samples): 100 copies of one seed are one seed,
    # and of 200 distinct seeds the 64 lowest are used
    samples = {}
    for label, seeds in (("one", (s_star,)), ("copies", (s_star,) * 100),
                         ("200", tuple(np.linspace(0.001, 0.999, 200))), ("64", tuple(np.linspace(0.001, 0.999, 200)[:64]))):
        calls.clear()
        rep = G.curve_clearance(position, 0.0, 1.0, kbound=k, floor=exact, tol=1e-9, seeds=seeds)
        assert exact - 1e-9 <= rep.lower <= exact + 1e-12, label
        samples[label] = sum(calls)
    assert samples["copies"] == samples["one"] and samples["200"] == samples["64"], samples


def test_sagitta_bound_holds_on_an_arc():
    k, h = 7.0, 0.05
    arc = Curve((ArcPiece(h, k),))
    mid = arc.position(np.array([h / 2]))[0]
    chord_mid = 0.5 * (arc.position(np.array([0.0]))[0] + arc.position(np.array([h]))[0])
    assert math.hypot(*(mid - chord_mid)) <= sagitta(k, h) + 1e-15
    assert math.hypot(*(mid - chord_mid)) >= 0.99 * sagitta(k, h)


@pytest.mark.parametrize("name,count", [("fourier", 8), ("legendre", 6), ("paper", 1), ("paper-pair", 2)])
def test_kappa2_bound_and_kappa_peaks(name, count):
    rng = np.random.default_rng(3)
    fam = mode_family(name, count)
    a = rng.normal(size=count)
    piece = ModalPiece(fam, tuple(a), 0.7)
    u = np.linspace(0.0, 0.7, 20001)  # h = 3.5e-5: roundoff ~ eps |kappa| / h^2 ~ 1e-6 of the bound
    k = piece.kappa(u)
    h = u[1] - u[0]
    d2 = (k[2:] - 2 * k[1:-1] + k[:-2]) / h**2
    assert np.max(np.abs(d2)) <= fam.kappa2_bound(a, 0.7) * (1 + 1e-6)
    rep = kappa_peaks(piece, tol=1e-9)
    dense = float(np.max(np.abs(piece.kappa(np.linspace(0.0, 0.7, 400001)))))
    assert dense <= rep.upper * (1 + 1e-12)
    assert rep.upper <= dense * (1 + 2e-9)

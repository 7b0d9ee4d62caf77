"""Spatial backbone kinematics against solve_ivp, helix geometry and the planar curves."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from snakeopt import lie
from snakeopt.curve import ArcPiece, Curve, ModalPiece
from snakeopt.curve3 import HelixPiece, ModalPiece3, SpatialCurve, embed_planar, planar_frame, self_distance
from snakeopt.modes import mode_family

from conftest import library

R0 = lie.rotation_matrix(lie.exp_twist((0.3, -0.2, 1.0, 0.0, 0.0, 0.0)))


def _ivp(curve, s):
    """R(s), x(s) by solve_ivp (DOP853, rtol 1e-13) of R' = R [k1, k2, 0]^, x' = t, piece by piece."""
    y = np.concatenate([curve.frame.ravel(), curve.origin])
    b, sols = curve.breaks, []
    for j, piece in enumerate(curve.pieces):
        def rhs(u, yy, piece=piece, start=b[j]):
            R = yy[:9].reshape(3, 3)
            k = piece.kappa(np.array([u - start]))[0]
            W = np.array([[0, 0, k[1]], [0, 0, -k[0]], [-k[1], k[0], 0]])
            return np.concatenate([(R @ W).ravel(), R[:, 2]])

        sol = solve_ivp(rhs, (b[j], b[j + 1]), y, method="DOP853", rtol=1e-13, atol=1e-15, dense_output=True)
        sols.append(sol.sol)
        y = sol.y[:, -1]
    idx = np.clip(np.searchsorted(b, s, side="right") - 1, 0, len(sols) - 1)
    Y = np.array([sols[j](v) for j, v in zip(idx, s)])
    return Y[:, :9].reshape(-1, 3, 3), Y[:, 9:]


@pytest.mark.parametrize("pieces", [
    (ModalPiece3(mode_family("fourier", 5), (1, 2, -3, 4, 1), (0.5, -1, 2, 3, -2), 0.6),),
    (ModalPiece3(mode_family("legendre", 4), (8, -3, 5, 2), (-4, 6, 1, -2), 0.5),
     HelixPiece(0.2, 6.0, 9.0, 0.4), HelixPiece(0.1, 0.0), HelixPiece(0.25, 5.0, 0.0, -2.0)),
])
def test_spatial_curve_against_solve_ivp(pieces):
    c = SpatialCurve(pieces, origin=[0.1, 0.2, 0.3], frame=R0)
    s = np.array([0.0, 0.05, 0.3, c.breaks[1], 0.93 * c.length, c.length])
    R, x = c.pose(s)
    Rr, xr = _ivp(c, s[1:])
    assert np.allclose(R[1:], Rr, atol=1e-10, rtol=0)
    assert np.allclose(x[1:], xr, atol=1e-10, rtol=0)
    assert np.allclose(x[0], c.origin, atol=0, rtol=0) and np.allclose(R[0], R0, atol=1e-15, rtol=0)
    # orthonormal frames, unit tangent = dx/ds (central differences)
    assert np.max(np.abs(np.einsum("mji,mjk->mik", R, R) - np.eye(3))) < 1e-13
    h = 1e-5
    mid = np.array([0.13, 0.42])
    fd = (c.position(mid + h) - c.position(mid - h)) / (2 * h)
    assert np.allclose(fd, c.tangent(mid), atol=1e-7, rtol=0)  # h^2 |x'''| / 6 <= 3e-8


def test_helix_has_its_radius_pitch_and_axis():
    k, tau = 6.0, 9.0
    c = SpatialCurve((HelixPiece(2.0, k, tau, 0.7),), origin=[0.0, 0.0, 0.0], frame=R0)
    s = np.linspace(0.0, 2.0, 41)
    R, x = c.pose(s)
    # the axis is along the Darboux vector tau t + kappa b (constant in the world for a helix)
    t, kap = R[:, :, 2], c.kappa(s)
    n_dir = (kap[:, 1, None] * R[:, :, 0] - kap[:, 0, None] * R[:, :, 1]) / k  # t' / kappa
    b = np.cross(t, n_dir)
    axis = tau * t + k * b
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    assert np.allclose(axis, axis[0], atol=1e-12, rtol=0)
    radius, climb = k / (k * k + tau * tau), tau / math.hypot(k, tau)
    centre = x + n_dir * radius  # on the axis
    along = (centre - centre[0]) @ axis[0]
    assert np.allclose(np.linalg.norm(centre - centre[0] - np.outer(along, axis[0]), axis=1), 0, atol=1e-12, rtol=0)
    assert np.allclose(along, climb * s, atol=1e-12, rtol=0)
    assert np.allclose(np.linalg.norm(kap, axis=1), k, atol=1e-12, rtol=0)


def test_a_helix_of_no_torsion_is_the_arc():
    a = SpatialCurve((HelixPiece(0.4, 5.0, 0.0, 1.1),), frame=R0)
    h = SpatialCurve((HelixPiece(0.4, 5.0, 1e-300, 1.1),), frame=R0)
    s = np.linspace(0, 0.4, 9)
    assert np.allclose(a.position(s), h.position(s), atol=1e-14, rtol=0)


def test_frame_must_be_a_rotation():
    with pytest.raises(ValueError, match="frame must be a rotation"):
        SpatialCurve((HelixPiece(1.0),), frame=np.diag([1.0, 1.0, -1.0]))


def test_planar_curves_embed_exactly():
    fam = mode_family("fourier", 6)
    c = Curve((ModalPiece(fam, (3.0, -8.0, 15.0, 16.0, -2.0, 0.3), 0.6), ArcPiece(0.2, -15.7), ArcPiece(0.1, 0.0),
               ArcPiece(0.2, 15.7)), origin=(0.1, -0.2), heading=0.4)
    e = embed_planar(c)
    s = np.linspace(0.0, c.length, 301)
    R, x = e.pose(s)
    assert np.allclose(x[:, :2], c.position(s), atol=1e-12, rtol=0)
    assert np.allclose(x[:, 2], 0.0, atol=1e-15, rtol=0)
    assert np.allclose(R, planar_frame(c.theta(s)), atol=1e-12, rtol=0)
    k = e.kappa(s)
    assert np.allclose(k[:, 0], c.kappa(s), atol=1e-12, rtol=0) and np.allclose(k[:, 1], 0, atol=1e-14, rtol=0)


@pytest.mark.parametrize("name", library())
def test_every_library_frame_embeds_to_1e10(solved, name):
    worst = 0.0
    for f in solved[name][2].frames:
        s = np.linspace(0.0, f.curve.length, 101)
        x = embed_planar(f.curve).position(s)
        worst = max(worst, float(np.max(np.abs(x[:, :2] - f.curve.position(s)))), float(np.max(np.abs(x[:, 2]))))
    assert worst < 1e-10, worst


def _helix_chord(k, tau, D):
    """|x(s + D) - x(s)| on a helix of curvature k and torsion tau (the same for every s): radius
    k / w^2 and rise tau / w per unit arc length, w = sqrt(k^2 + tau^2)."""
    w = math.hypot(k, tau)
    return np.sqrt(2 * (k / w ** 2) ** 2 * (1 - np.cos(w * D)) + (tau / w * D) ** 2)


def test_self_distance_of_a_helix_against_its_closed_form():
    # adjacent turns run parallel (a whole valley of nearest pairs): the bound is within 1e-8 of
    # the closed-form minimum over separations pi / K to L, and never above it
    k, tau, K = 20.0, 1.5, 30.0
    L = 2.5 * 2 * math.pi / math.hypot(k, tau)
    curve = SpatialCurve((HelixPiece(L, k, tau, 0.3),))
    D = np.linspace(math.pi / K, L, 2_000_001)
    true = float(np.min(_helix_chord(k, tau, D)))
    assert 0.0233 < true < 0.0234  # just under the pitch, 0.02343
    tight, best, (s0, s1) = self_distance(curve, K, floor=true + 1e-3, tol=1e-9)
    assert true - 1e-8 <= tight <= true + 1e-12
    assert best == pytest.approx(float(_helix_chord(k, tau, s1 - s0)), abs=1e-12) and s1 - s0 >= math.pi / K
    # with the floor below the minimum the bound stops at the floor, still a bound
    floor = true - 1e-3
    bound, _, _ = self_distance(curve, K, floor=floor, tol=1e-9)
    assert floor <= bound <= true
    # the work cap leaves a coarser bound, still below the minimum
    capped, _, _ = self_distance(curve, K, floor=true + 1e-3, tol=1e-9, max_cells=1000)
    assert capped <= true and capped < tight - 1e-6


def test_self_distance_of_an_arc_is_its_end_chord():
    # a circular arc of 0.9 turns: the nearest pair pi / K or more apart is its two ends, the chord
    # (2 / k) sin(k L / 2); nearer pairs (the arc's own bending) are not counted
    k, K = 30.0, 30.0
    L = 0.9 * 2 * math.pi / k
    curve = SpatialCurve((HelixPiece(L, k, 0.0, 1.0),))
    chord = 2 / k * math.sin(k * L / 2)
    bound, best, pair = self_distance(curve, K, floor=chord + 1e-3, tol=1e-10)
    assert chord - 1e-9 <= bound <= chord + 1e-12 and best >= chord - 1e-12
    # a line shorter than pi / K has no pair that far apart; on a longer one the nearest pairs are
    # the whole edge of the band, s' - s = pi / K, where cells straddling it count their nearer
    # pairs too: the bound is below, within the work cap's reach
    assert self_distance(SpatialCurve((HelixPiece(0.1),)), K, floor=1.0)[0] == math.inf
    bound, best, _ = self_distance(SpatialCurve((HelixPiece(0.5),)), K, floor=1.0, tol=1e-10)
    assert math.pi / K - 1e-4 <= bound <= math.pi / K <= best


def test_the_lipschitz_bound_stops_at_its_cell_cap_with_a_lower_bound():
    # a straight backbone lying in a plane: its distance from the plane is 0 all along, so no
    # interval's bound (0 + 0 - h) / 2 comes within tol of the smallest value before h < 2 tol;
    # the cap stops the halving with the live intervals' bound: below the minimum, by at most
    # half the widest live interval
    from snakeopt.curve3 import lipschitz_minimum

    line = SpatialCurve((HelixPiece(1.0),), np.zeros(3), np.eye(3))  # along x3, in the plane x1 = 0
    calls = []

    def plane(X):
        calls.append(len(X))
        return np.abs(X[:, 0])

    bound, best, _, _ = lipschitz_minimum(line, plane, 0.0, 1.0, 0.01, tol=1e-9, n0=64, max_cells=5000)
    assert best == 0.0 and -1.0 / 4096 <= bound <= 0.0
    assert sum(calls) <= 65 + 2 * 5000 + 64 and max(calls) <= 8192
    # below the cap the bound is within tol of the minimum: a line crossing the plane at 0.3 rad
    a = 0.3
    tilt = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    across = SpatialCurve((HelixPiece(1.0),), np.array([-0.1, 0.0, 0.0]), tilt)
    bound, best, _, _ = lipschitz_minimum(across, plane, 0.0, 1.0, 0.01, tol=1e-9, n0=64, max_cells=5000)
    assert -1e-9 <= bound <= 0.0 and best <= 1e-9


def test_the_lipschitz_bound_in_chunks_is_the_same(monkeypatch):
    import snakeopt.curve3 as curve3

    line = SpatialCurve((HelixPiece(1.0),), np.zeros(3), np.eye(3))
    plane = lambda X: np.abs(X[:, 0])  # noqa: E731
    whole = curve3.lipschitz_minimum(line, plane, 0.0, 1.0, 0.01, n0=64, max_cells=5000)
    monkeypatch.setattr(curve3, "LIPSCHITZ_CHUNK", 7)
    chunked = curve3.lipschitz_minimum(line, plane, 0.0, 1.0, 0.01, n0=64, max_cells=5000)
    assert whole[:2] == chunked[:2]


def _passing(kind, delta, radius=0.05, k=4.0):
    """A backbone of length 1 from the origin along x3 and a sphere it passes at the clearance
    ``delta`` (closed form): a line (kind "line"), an arc of curvature k bending toward x1 with the
    sphere outside its circle ("outside") or inside it ("inside"), the nearest point at s = 0.4."""
    from snakeopt.obstacle3 import Sphere

    if kind == "line":
        return SpatialCurve((HelixPiece(1.0),), np.zeros(3), np.eye(3)), Sphere([radius + delta, 0.0, 0.4], radius)
    # kappa = (0, k): t' = k n1, so the arc bends toward x1 about the centre (1 / k, 0, 0)
    c, a = np.array([1 / k, 0.0, 0.0]), 0.4 * k
    u = np.array([-math.cos(a), 0.0, math.sin(a)])  # from the centre to the arc's point at s = 0.4
    d = 1 / k + radius + delta if kind == "outside" else 1 / k - radius - delta
    return SpatialCurve((HelixPiece(1.0, k),), np.zeros(3), np.eye(3)), Sphere(c + d * u, radius)


@pytest.mark.parametrize("kind", ["line", "outside", "inside"])
def test_the_second_order_bound_is_within_tol_of_a_contacts_closed_form_in_few_points(kind):
    # a tangential near-contact at 0.01 (a clearance margin): the 1-Lipschitz bound alone halves
    # about 1 / sqrt(tol) intervals around it, the second-order one about log(1 / tol)
    from snakeopt.curve3 import lipschitz_minimum

    curve, ball = _passing(kind, 0.01)
    counts = {}
    for kappa in (None, curve.kappa_bound()):
        points = []

        def fn(X):
            points.append(len(X))
            return ball.signed_distance(X)

        bound, best, _, _ = lipschitz_minimum(curve, fn, 0.0, 1.0, 0.01 + 1e-6, tol=1e-10, kappa=kappa)
        assert 0.01 - 1e-10 <= bound <= 0.01 + 1e-15 and best >= 0.01 - 1e-15, (kind, kappa, bound)
        counts[kappa] = sum(points)
    few, many = counts[curve.kappa_bound()], counts[None]
    # measured: 1046, 1046, 1051 points (1025 of them the first samples) against 82206, 73931, 94150
    assert few < 2000 and many > 10 * few, counts


def test_the_second_order_bound_finds_a_dip_between_its_samples():
    # a line that cuts 0.002 into a sphere of radius 0.004 between two of its first samples (0.25
    # apart): both samples are 0.1 clear, the bound must come out at the dip
    from snakeopt.curve3 import lipschitz_minimum

    curve, ball = _passing("line", -0.002, radius=0.004)
    bound, best, _, _ = lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.01, tol=1e-10, n0=4, kappa=0.0)
    assert -0.002 - 1e-10 <= bound <= -0.002 + 1e-15 and best < 0.0


@pytest.mark.gate
def test_the_second_order_bound_holds_on_every_interval_and_needs_its_distance_term():
    # intervals of arcs near spheres, boxes, capsules and a nonconvex prism: the bound against the
    # minimum of 20001 samples; the
    # same bound without the 1 / r term (the curve's curvature alone) exceeds that minimum on some
    from snakeopt.curve3 import _second_order
    from snakeopt.obstacle3 import Box, Capsule, Prism, Sphere

    rng = np.random.default_rng(5)
    tight, naive_over = 0, 0
    ell = np.array([[0.0, 0.0], [0.04, 0.0], [0.04, 0.015], [0.015, 0.015], [0.015, 0.04], [0.0, 0.04]])  # not convex
    for trial in range(400):
        k = rng.uniform(0.0, 8.0)
        curve = SpatialCurve((HelixPiece(1.0, k, rng.uniform(-3, 3), rng.uniform(0, 2 * math.pi)),), np.zeros(3),
                             np.eye(3))
        X = curve.position(np.array([rng.uniform(0.2, 0.8)]))[0]
        c = X + rng.normal(size=3) * 0.05
        ob = (Sphere(c, 0.02), Box(c, np.full(3, 0.02), np.eye(3)), Capsule(c, c + [0.0, 0.03, 0.02], 0.01),
              Prism(ell + c[:2], c[2] - 0.02, c[2] + 0.02))[trial % 4]
        s0 = rng.uniform(0.0, 0.9)
        w = rng.uniform(1e-3, 0.1)
        s = np.linspace(s0, s0 + w, 20001)
        f = ob.signed_distance(curve.position(s))
        fa, fb = f[:1], f[-1:]
        lb = 0.5 * (fa + fb - w)
        if not lb[0] > 0:
            continue
        bound = _second_order(lb, fa, fb, np.array([w]), curve.kappa_bound())[0]
        assert bound <= np.min(f) + 1e-12, (trial, bound, np.min(f))
        tight += bound > lb[0]
        q = 0.5 * curve.kappa_bound() * w**2
        t = np.clip(0.5 - (fb[0] - fa[0]) / (2 * q), 0, 1) if q > 0 else float(fb[0] < fa[0])
        naive_over += fa[0] + (fb[0] - fa[0]) * t - q * t * (1 - t) > np.min(f) + 1e-12
    assert tight > 50 and naive_over >= 5, (tight, naive_over)  # measured: 379 and 13 of the 400


@pytest.mark.parametrize("family", ["fourier", "legendre", "paper-pair"])
def test_the_curvature_bound_of_a_piece_holds_and_is_tight_for_one_mode(family):
    rng = np.random.default_rng(7)
    fam = mode_family(family, 2 if family == "paper-pair" else 5)
    u = np.linspace(0.0, 0.7, 20001)
    for _ in range(20):
        piece = ModalPiece3(fam, rng.normal(size=fam.count) * 3, rng.normal(size=fam.count) * 3, 0.7)
        assert np.max(np.hypot(*piece.kappa(u).T)) <= piece.kappa_bound() * (1 + 1e-12)
    one = np.zeros(fam.count)
    one[0] = 2.5  # its first mode alone, in one direction: |phi_0| reaches its bound
    piece = ModalPiece3(fam, one, np.zeros(fam.count), 0.7)
    assert math.isclose(np.max(np.hypot(*piece.kappa(u).T)), piece.kappa_bound(), rel_tol=1e-9)
    helix = HelixPiece(0.5, 3.0, 2.0, 0.4)
    curve = SpatialCurve((piece, helix), np.zeros(3), np.eye(3))
    assert curve.kappa_bound() == max(piece.kappa_bound(), 3.0)


def test_the_second_order_bound_refuses_a_curvature_that_is_not_a_bound():
    from snakeopt.curve3 import lipschitz_minimum

    curve, ball = _passing("line", 0.01)
    for bad in (math.nan, math.inf, -1.0):
        with pytest.raises(ValueError, match="kappa must be a finite curvature bound"):
            lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.01, kappa=bad)
    with pytest.raises(ValueError, match="first must hold the 1025 first samples"):
        lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.01, first=np.zeros((1024, 3)))


def test_the_lipschitz_bound_from_the_callers_first_samples_is_the_same():
    # the certificate passes the motion check's 1025 even positions as the first samples
    from snakeopt.curve3 import lipschitz_minimum

    curve, ball = _passing("outside", 0.01)
    s = np.linspace(0.0, 1.0, 1025)
    own = lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.0101, tol=1e-10, kappa=4.0)
    given = lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.0101, tol=1e-10, kappa=4.0,
                              first=curve.position(s))
    assert own[:2] == given[:2] and np.array_equal(own[3], given[3])
    moved = lipschitz_minimum(curve, ball.signed_distance, 0.0, 1.0, 0.0101, tol=1e-10, kappa=4.0,
                              first=curve.position(s) + [0.001, 0.0, 0.0])
    assert not np.array_equal(moved[3], own[3])  # the samples given are the ones used

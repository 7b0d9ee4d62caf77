"""The spatial arm's fits (eqs 28-33 in space): against finite differences, the planar fits, each other."""

import math

import numpy as np
import pytest

from snakeopt import fitting as planar
from snakeopt.curve import Curve, ModalPiece
from snakeopt.curve3 import HelixPiece, ModalPiece3, SpatialCurve, planar_frame
from snakeopt.errors import PlanningError
from snakeopt.fitting3 import (FIT_METHODS3, NonlinearFit3, angles_from_joints, fit_curve, joint_frames,
                               joints_from_angles, linearized_step, seed_angles)
from snakeopt.modes import mode_family

FAM = mode_family("fourier", 6)


def _curve(seed=1):
    rng = np.random.default_rng(seed)
    return SpatialCurve((ModalPiece3(FAM, rng.normal(0, 2, 6), rng.normal(0, 2, 6), 0.6),
                         HelixPiece(0.4, 4.0, 3.0, 0.2)), np.array([0.1, 0.2, 0.3]), planar_frame(0.3))


def test_the_joints_have_link_length_h_and_give_back_their_angles():
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.2, 1.2, (9, 2))
    base, F0 = np.array([0.3, -0.1, 0.2]), planar_frame(1.1)
    P = joints_from_angles(q, base, F0, 1.8)
    assert np.allclose(np.linalg.norm(np.diff(P, axis=0), axis=1), 0.2, atol=1e-14, rtol=0)
    assert np.allclose(angles_from_joints(P, F0), q, atol=1e-12, rtol=0)
    F = joint_frames(q, F0)
    assert np.allclose(np.einsum("kji,kjl->kil", F, F), np.eye(3), atol=1e-13, rtol=0)
    # each joint turns about the previous link's n1, then about the turned n2: never about the link
    for k in range(9):
        M = F[k].T @ F[k + 1]  # Rx(alpha) Ry(beta): its (0, 1) entry is 0 (no roll component)
        a, b = q[k]
        want = np.array([[math.cos(b), 0, math.sin(b)],
                         [math.sin(a) * math.sin(b), math.cos(a), -math.sin(a) * math.cos(b)],
                         [-math.cos(a) * math.sin(b), math.sin(a), math.cos(a) * math.cos(b)]])
        assert np.allclose(M, want, atol=1e-14, rtol=0)


def test_the_seed_puts_every_link_along_the_midpoint_tangent():
    c = _curve()
    n = 12
    P = joints_from_angles(seed_angles(c, n), c.origin, c.frame, c.length)
    R, _ = c.pose((np.arange(n) + 0.5) * c.length / n)
    u = np.diff(P, axis=0) / (c.length / n)
    assert np.allclose(u, R[:, :, 2], atol=1e-13, rtol=0)


@pytest.mark.parametrize("n", [1, 2, 7])
def test_the_linearized_fit_is_one_gauss_newton_step(n):
    """eps = (J^T J)^-1 J^T r with J the central-difference Jacobian of the joints in the 2n angles
    (step 1e-6: its error about 1e-12 of the entries), at the seed."""
    c = _curve()
    L = c.length
    q = seed_angles(c, n)
    tgt = c.position(np.arange(1, n + 1) * L / n)

    def joints(v):
        return joints_from_angles(v.reshape(n, 2), c.origin, c.frame, L)[1:].reshape(-1)

    J = np.empty((3 * n, 2 * n))
    for j in range(2 * n):
        e = np.zeros(2 * n)
        e[j] = 1e-6
        J[:, j] = (joints(q.reshape(-1) + e) - joints(q.reshape(-1) - e)) / 2e-6
    r = tgt.reshape(-1) - joints(q.reshape(-1))
    want = np.linalg.solve(J.T @ J, J.T @ r)
    eps = linearized_step(q, tgt, c.origin, c.frame, L)
    assert np.max(np.abs(want)) > 1e-3  # a step worth checking
    assert np.allclose(eps.reshape(-1), want, atol=1e-8, rtol=0)


def test_a_planar_backbone_gives_the_planar_fits():
    """A planar backbone in the plane x3 = 0 (planar_frame: n1 the plane's normal): alpha is the
    planar fit's q, beta is 0, for every method (the nonlinear fits are two IPOPT runs, 1e-9)."""
    coeffs = (3.0, -2.0, 1.5, 0.7, -0.4, 0.2)
    base, heading, L, n = np.array([0.2, -0.1]), 0.4, 1.3, 15
    flat = Curve((ModalPiece(FAM, coeffs, L),), origin=base, heading=heading)
    space = SpatialCurve((ModalPiece3(FAM, coeffs, (0.0,) * 6, L),), np.r_[base, 0.0], planar_frame(heading))
    s = np.linspace(0.0, L, 7)
    assert np.allclose(space.position(s)[:, :2], flat.position(s), atol=1e-12, rtol=0)
    q0 = planar.seed_angles(flat, n)
    tgt = flat.position(np.arange(1, n + 1) * L / n)
    q1 = q0 + planar.linearized_step(q0, tgt, base, heading, L)
    fitter = planar.Fitter(n)
    want = {"seed": q0, "linear": q1, "iterated": fitter.fit(flat, "iterated", base, heading).q,
            "nonlinear": fitter.fit(flat, "nonlinear", base, heading).q}
    for method in FIT_METHODS3:
        got = fit_curve(space, n, method)
        tol = 1e-9 if method == "nonlinear" else 1e-12
        assert np.allclose(got.q[:, 0], want[method], atol=tol, rtol=0), method
        assert np.allclose(got.q[:, 1], 0.0, atol=1e-12, rtol=0), method
        assert np.allclose(got.joints[:, 2], 0.0, atol=1e-12, rtol=0), method


@pytest.mark.parametrize("n", [5, 40])
def test_the_nonlinear_and_the_iterated_fit_reach_the_same_optimum(n):
    """Two methods for eq 32: Gauss-Newton in the angles and IPOPT in the joints under the link
    lengths; each lowers the seed's and the linearized fit's error."""
    c = _curve()
    fits = {m: fit_curve(c, n, m) for m in FIT_METHODS3}
    assert fits["seed"].error > fits["linear"].error > fits["iterated"].error
    assert fits["iterated"].iterations < 100  # converged, not stopped
    assert math.isclose(fits["nonlinear"].error, fits["iterated"].error, rel_tol=1e-10)
    assert np.allclose(fits["nonlinear"].joints, fits["iterated"].joints, atol=1e-8, rtol=0)
    assert np.allclose(fits["nonlinear"].q, fits["iterated"].q, atol=1e-7, rtol=0)


def test_bad_arguments_and_a_failed_solve_are_refused():
    c = _curve()
    with pytest.raises(ValueError, match="method: expected one of"):
        fit_curve(c, 5, "constrained")
    for n in (0, 2.0, True):
        with pytest.raises(ValueError, match="n: expected an integer >= 1"):
            fit_curve(c, n, "seed")
    nlp = NonlinearFit3(4)
    with pytest.raises(ValueError, match="built for 4 links, asked for 5"):
        fit_curve(c, 5, "nonlinear", nlp)
    with pytest.raises(ValueError, match=r"expected shape \(n, 2\)"):
        joints_from_angles(np.zeros(5))
    targets = np.full((4, 3), np.nan)
    with pytest.raises(PlanningError, match="nonlinear fit of 4 links: IPOPT"):
        nlp.solve(targets, np.zeros(3), 1.0, np.zeros((4, 3)))


def _segment_distance(p, a, b):
    """The distance from the point p to the segment [a, b] (closed form)."""
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def test_the_arms_clearance_is_the_exact_distance_of_its_links():
    """Against the closed-form point-segment distance from a sphere's centre (less its radius), for
    random arms near it, the nearest point inside a link or at a joint; and a straight tube: an arm
    down its axis clears the wall by width / 2, one that leaves through it by 0."""
    from snakeopt.fitting3 import arm_clearance
    from snakeopt.obstacle3 import Sphere
    from snakeopt.tunnel3 import SpatialTunnel, line

    rng = np.random.default_rng(7)
    ball = Sphere([0.3, 0.5, 0.1], 0.08)
    for _ in range(20):
        q = rng.uniform(-0.6, 0.6, (6, 2))
        P = joints_from_angles(q, np.array([0.0, 0.0, 0.0]), planar_frame(0.5), 1.0)
        want = min(_segment_distance(ball.center, P[k], P[k + 1]) for k in range(6)) - 0.08
        assert math.isclose(arm_clearance(P, (ball,)), want, rel_tol=0, abs_tol=1e-9)
    tube = SpatialTunnel([0.0, 0.0, 0.2], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.1, (line(0.5),))
    axis = np.array([[0.0, 0.0, 0.25 + 0.1 * k] for k in range(4)])
    assert math.isclose(arm_clearance(axis, (), (tube,)), 0.05, rel_tol=0, abs_tol=1e-9)
    out = axis + np.outer(np.arange(4), [0.04, 0.0, 0.0])  # its second link crosses the wall at x = 0.05
    assert arm_clearance(out, (), (tube,)) <= 1e-9
    assert arm_clearance(axis) == math.inf


def _bent_past_a_sphere():
    """An arc (curvature 3, length 1) and a sphere inside its bend 0.02 from it at the middle of a
    link of 6: the nonlinear fit's chord there passes 0.0123 from it."""
    from snakeopt.obstacle3 import Sphere

    c = SpatialCurve((HelixPiece(1.0, 3.0, 0.0, 0.0),), np.zeros(3), np.eye(3))
    s = 0.5 + 1 / 12
    R, x = c.pose(np.array([s]))
    # toward the centre of curvature: the side of the tangent line the arc turns to
    inward = R[0][:, 0] if np.dot(c.position(np.array([s + 0.01]))[0] - x[0] - 0.01 * R[0][:, 2], R[0][:, 0]) > 0 \
        else -R[0][:, 0]
    return c, Sphere(x[0] + 0.07 * inward, 0.05)


def test_the_constrained_fit_holds_its_links_off_a_sphere_where_the_nonlinear_fit_does_not():
    """Against a second method: scipy's SLSQP over the joints under the link lengths and each link's
    closed-form distance from the sphere (radius 0.015 + margin 1e-6), from the nonlinear fit. The
    clearance binds (1e-9), the error G rises above the nonlinear fit's, and both methods agree."""
    from scipy.optimize import minimize

    from snakeopt.fitting3 import arm_clearance, constrained_fit

    c, ball = _bent_past_a_sphere()
    n, clear = 6, 0.015 + 1e-6
    nl = fit_curve(c, n, "nonlinear")
    assert 0.012 < arm_clearance(nl.joints, (ball,)) < 0.013
    fit, collides = constrained_fit(c, n, (ball,), radius=0.015, start=nl)
    assert not collides and fit.method == "constrained"
    assert math.isclose(arm_clearance(fit.joints, (ball,)), clear, rel_tol=0, abs_tol=1e-9)
    assert fit.error > nl.error
    tgt = c.position(np.arange(1, n + 1) / n)
    h = 1.0 / n

    def joints(x):
        return np.vstack([np.zeros(3), x.reshape(n, 3)])

    cons = [{"type": "eq", "fun": lambda x: np.linalg.norm(np.diff(joints(x), axis=0), axis=1) - h},
            {"type": "ineq", "fun": lambda x: np.array([_segment_distance(ball.center, joints(x)[k], joints(x)[k + 1])
                                                        for k in range(n)]) - ball.radius - clear}]
    ref = minimize(lambda x: 0.5 * np.sum((x.reshape(n, 3) - tgt) ** 2), nl.joints[1:].reshape(-1),
                   method="SLSQP", constraints=cons, options={"ftol": 1e-15, "maxiter": 500})
    assert ref.success
    assert math.isclose(fit.error, ref.fun, rel_tol=1e-6)
    assert np.allclose(fit.joints[1:], ref.x.reshape(n, 3), atol=1e-5, rtol=0)
    # an arm that is clear already is the nonlinear fit itself
    same, collides = constrained_fit(c, n, (ball,), radius=0.01, start=nl)
    assert not collides and np.allclose(same.joints, nl.joints, atol=1e-14, rtol=0)


def test_the_constrained_fit_keeps_a_coarse_arm_inside_a_bent_tube():
    """Five links along a tube of curvature 3 and width 0.03: the nonlinear fit's chords touch the
    inner wall (sagitta 0.015); the constrained fit keeps every link 0.002 off both walls (its
    certified clearance), its midpoints inside; in a tube narrower than the arm none is found."""
    from snakeopt.fitting3 import arm_clearance, constrained_fit
    from snakeopt.tunnel3 import SpatialTunnel, arc

    tube = SpatialTunnel([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.03, (arc(1.0, 3.0, 0.4),))
    c = tube.centreline
    nl = fit_curve(c, 5, "nonlinear")
    assert arm_clearance(nl.joints, (), (tube,)) < 0.002
    fit, collides = constrained_fit(c, 5, (), (tube,), radius=0.002, start=nl)
    assert not collides and arm_clearance(fit.joints, (), (tube,)) >= 0.002 - 1e-9
    mid = 0.5 * (fit.joints[1:] + fit.joints[:-1])
    d, _ = nearest_on_curve_of(tube, mid)
    assert np.all(d < 0.015)
    assert math.isclose(arm_clearance(fit.joints, (), (tube,)), 0.002 + 1e-6, rel_tol=0, abs_tol=1e-9)  # binds
    narrow, collides = constrained_fit(c, 5, (), (tube,), radius=0.016, start=nl)
    assert collides and narrow.iterations == 0  # refused before any solve: no link fits in that tube


def test_the_constrained_fit_holds_an_arm_that_enters_a_tube_off_its_rim():
    """An arm entering a straight tube from below its entrance, bent by a sphere beside its way in:
    the rows past the tube's end hold the links off the entrance's rim (not off a sphere around the
    entrance point), and the fit is clear by radius + margin."""
    from snakeopt.fitting3 import arm_clearance, constrained_fit
    from snakeopt.obstacle3 import Sphere
    from snakeopt.tunnel3 import SpatialTunnel, line

    tube = SpatialTunnel([0.0, 0.0, 0.2], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.1, (line(0.6),))
    c = SpatialCurve((HelixPiece(0.8),), np.zeros(3), np.eye(3))  # along the axis from z = 0
    ball = Sphere([0.04, 0.0, 0.1], 0.025)
    nl = fit_curve(c, 8, "nonlinear")
    assert arm_clearance(nl.joints, (ball,), (tube,)) < 0.02
    for radius in (0.01, 0.02):
        fit, collides = constrained_fit(c, 8, (ball,), (tube,), radius=radius, start=nl)
        assert not collides and arm_clearance(fit.joints, (ball,), (tube,)) >= radius - 1e-9


def nearest_on_curve_of(tube, X):
    from snakeopt.tunnel3 import nearest_on_curve

    return nearest_on_curve(tube.centreline, X, 1e-12, tube.max_curvature)


def test_a_reused_nonlinear_fit_starts_warm_and_ends_where_a_cold_one_does():
    """The NLP keeps the last fit's correction to its seed and multipliers: the next frame's fit
    starts from them and reaches the cold fit's optimum (joints 1e-9) in no more iterations."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 2, 6), rng.normal(0, 2, 6)

    def frame(d):
        return SpatialCurve((ModalPiece3(FAM, a, b, 0.6 - d), HelixPiece(0.4 + d, 4.0, 3.0, 0.2)),
                            np.array([0.1, 0.2, 0.3]), planar_frame(0.3))

    nlp = NonlinearFit3(40)
    assert nlp.warm is None
    fit_curve(frame(0.0), 40, "nonlinear", nlp)
    assert nlp.warm is not None and nlp.warm[0].shape == (40, 2)
    warm = fit_curve(frame(0.01), 40, "nonlinear", nlp)
    cold = fit_curve(frame(0.01), 40, "nonlinear")
    assert np.allclose(warm.joints, cold.joints, atol=1e-9, rtol=0)
    assert warm.iterations <= cold.iterations


def test_a_planar_library_problem_in_space_gives_the_planar_fits():
    """s_bend embedded in space (x3 = 0), planned by the spatial planner: every frame's fits have
    alpha = the planar fits' q of the planar planner's frame (1e-8: the two planners' backbones agree
    to 1e-10) and beta = 0 (1e-12); the constrained fit keeps the arm's links the margin off the
    obstacles and walls (certified) or says it collides."""
    from snakeopt.fitting3 import arm_clearance, fit_frames
    from snakeopt.planner import Planner
    from snakeopt.planner3 import embed_problem, plan3, spatial_nlp
    from snakeopt.problem import load_problem

    pb = load_problem("s_bend").with_options(steps=3, depth=(0.1, 0.3))
    sp = embed_problem(pb)
    frames = plan3(sp, spatial_nlp(sp.family))
    planar_frames = Planner(pb).plan().frames
    n = 12
    fits = fit_frames(sp, frames, n)
    fitter = planar.Fitter(n)
    for f3, f2, fr in zip(fits, planar_frames, frames):
        for m in ("seed", "iterated", "nonlinear"):
            if m == "seed":
                want = planar.seed_angles(f2.curve, n)
            else:
                want = fitter.fit(f2.curve, m, pb.base_position, pb.base_heading).q
            assert np.allclose(f3[m].q[:, 0], want, atol=1e-8, rtol=0), m
            assert np.allclose(f3[m].q[:, 1], 0.0, atol=1e-12, rtol=0), m
        clear = arm_clearance(f3["constrained"].joints, sp.obstacles, sp.tunnels)
        assert f3["collides"] or clear >= sp.margin - 1e-9
    # six links: in the last frame the nonlinear fit's links come 0.009 from the tube's wall, under
    # the margin 0.01; the constrained fit holds them at the margin (its rows bind)
    six = fit_frames(sp, frames, 6, methods=("nonlinear", "constrained"))[-1]
    assert arm_clearance(six["nonlinear"].joints, sp.obstacles, sp.tunnels) < sp.margin
    assert not six["collides"]
    assert math.isclose(arm_clearance(six["constrained"].joints, sp.obstacles, sp.tunnels), sp.margin + 1e-6,
                        rel_tol=0, abs_tol=1e-9)
    # named in either order (this one cold: the same optimum to the rows' settling, 1e-10 of a move)
    either = fit_frames(sp, frames[-1:], 6, methods=("constrained", "nonlinear"))[0]
    assert np.allclose(either["constrained"].joints, six["constrained"].joints, atol=1e-7, rtol=0)
    with pytest.raises(ValueError, match="starts from the nonlinear fit"):
        fit_frames(sp, frames, n, methods=("constrained",))
    with pytest.raises(ValueError, match="found 'best'"):
        fit_frames(sp, frames, n, methods=("best",))


def test_the_fits_limits_bind(monkeypatch):
    """The iterated fit stops at ITERATED_MAX steps, the constrained fit after CONSTRAINED_ROUNDS
    rounds (its collides flag still by its certificate), and an arm of unequal links is refused."""
    import snakeopt.fitting3 as F3

    c, ball = _bent_past_a_sphere()
    monkeypatch.setattr(F3, "ITERATED_MAX", 2)
    assert fit_curve(c, 6, "iterated").iterations == 2
    nl = fit_curve(c, 6, "nonlinear")
    full, _ = F3.constrained_fit(c, 6, (ball,), radius=0.015, start=nl)
    monkeypatch.setattr(F3, "CONSTRAINED_ROUNDS", 1)
    one, collides = F3.constrained_fit(c, 6, (ball,), radius=0.015, start=nl)
    assert one.iterations < full.iterations
    assert collides == (F3.arm_clearance(one.joints, (ball,)) < 0.015 - 1e-9)
    P = nl.joints.copy()
    P[-1] += [0.0, 0.0, 1e-6]
    with pytest.raises(ValueError, match="links of one length"):
        F3.arm_clearance(P, (ball,))


def test_the_links_nearest_points_are_the_closed_form_fractions():
    """The searched fractions against the closed-form nearest point of a segment to a sphere's
    centre (a sphere's nearest point on a segment is its centre's): within 1e-9 (measured 7.8e-11;
    the golden search alone gives 1.1e-7, 3 golden steps and the parabola 1.4e-5)."""
    from snakeopt.fitting3 import _nearest_fractions
    from snakeopt.obstacle3 import Sphere

    rng = np.random.default_rng(1)
    c = np.array([0.3, 0.2, 0.1])
    u = rng.normal(size=(40, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    mid = c + 0.3 * np.cross(u, rng.normal(size=(40, 3))) / 2  # a link's middle about 0.3 from c
    A, B = mid - 0.05 * u - 0.04 * rng.uniform(-1, 1, (40, 1)) * u, mid + 0.05 * u
    P = np.stack([A, B], axis=1).reshape(-1, 3)  # links 0, 2, 4, ...: A_i to B_i
    t_true = np.clip(np.einsum("ij,ij->i", c - A, B - A) / np.einsum("ij,ij->i", B - A, B - A), 0, 1)
    lo = np.clip(t_true - 0.2 + rng.uniform(0, 0.15, t_true.size), 0, 1)
    hi = np.clip(lo + 0.25, 0, 1)
    t = _nearest_fractions(P, 2 * np.arange(t_true.size), "obstacle", Sphere(c, 0.05), lo, hi)
    inner = (t_true > lo) & (t_true < hi)
    assert inner.sum() >= 10
    assert np.allclose(t[inner], t_true[inner], atol=1e-9, rtol=0)
    # brackets past the nearest point: the search ends at the bracket's nearer end
    lo2 = np.minimum(t_true + 0.05, 0.75)
    t2 = _nearest_fractions(P, 2 * np.arange(t_true.size), "obstacle", Sphere(c, 0.05), lo2, lo2 + 0.25)
    outer = t_true < lo2
    assert outer.sum() >= 10
    assert np.allclose(t2[outer], lo2[outer], atol=1e-8, rtol=0)


@pytest.mark.gate
def test_a_planar_plan_in_space_gives_the_planar_fit_solution():
    """fit_solution3 on s_bend embedded in space against the planar fit_solution of the planar plan:
    alpha = q and alpha's rate = qdot (1e-8 and 1e-6: the planners' backbones agree to 1e-10, the
    rates divide by steps of 0.1), beta and its rate 0 (1e-12), the same G (1e-12) and max_eps
    (1e-8); each clearance within a sampling's bound of 400 samples a link; the table has the planar
    table's keys. At 6 links the nonlinear fit of the last frame
    comes within the margin of the tube's wall: it collides, the constrained fit does not; every
    ``collides`` is its certified clearance below the margin."""
    from snakeopt.certify import tube_wall_distance
    from snakeopt.fitting import fit_solution
    from snakeopt.fitting3 import fit_solution3
    from snakeopt.obstacle3 import nearest_distance
    from snakeopt.planner import Planner
    from snakeopt.planner3 import embed_problem, solve_spatial
    from snakeopt.problem import load_problem

    pb = load_problem("s_bend").with_options(steps=3, depth=(0.1, 0.3))
    sp = embed_problem(pb)
    sol3 = solve_spatial(sp)
    methods = ("linear", "iterated", "nonlinear")
    fitted3, table3 = fit_solution3(sp, sol3, 12, methods)
    fitted2, table2 = fit_solution(pb, Planner(pb).plan(), links=12, methods=methods)
    for f3, f2 in zip(fitted3.frames, fitted2.frames):
        for m in methods:
            a, b = f3.fits[m], f2.fits[m]
            assert np.allclose(a.q[:, 0], b.q, atol=1e-8, rtol=0), m
            assert np.allclose(a.q[:, 1], 0.0, atol=1e-12, rtol=0), m
            assert np.allclose(a.qdot[:, 0], b.qdot, atol=1e-6, rtol=0), m
            assert np.allclose(a.qdot[:, 1], 0.0, atol=1e-12, rtol=0), m
            assert math.isclose(a.G, b.G, rel_tol=0, abs_tol=1e-12) and math.isclose(a.max_eps, b.max_eps, abs_tol=1e-8)
            # the certified clearance against 400 samples a link (obstacles' signed distances, the walls'
            # branch and bound): no sample nearer, none farther than half a spacing (1-Lipschitz)
            w = np.linspace(0.0, 1.0, 400)
            X = (a.joints[:-1, None] + w[None, :, None] * np.diff(a.joints, axis=0)[:, None]).reshape(-1, 3)
            sampled = min(float(np.min(tube_wall_distance(t, X))) for t in sp.tunnels)
            if sp.obstacles:
                sampled = min(sampled, float(np.min(nearest_distance(sp.obstacles, X))))
            half = float(np.max(np.linalg.norm(np.diff(a.joints, axis=0), axis=1))) / 399 / 2
            assert sampled - half - 1e-12 <= a.clearance <= sampled + 1e-12
    assert table3.keys() == table2.keys() and table3["methods"]["nonlinear"].keys() == table2["methods"]["nonlinear"].keys()
    six, table = fit_solution3(sp, sol3, 6, ("nonlinear", "constrained"))
    last = six.frames[-1].fits
    assert last["nonlinear"].clearance < sp.margin and last["nonlinear"].collides
    assert not last["constrained"].collides and last["constrained"].clearance >= sp.margin
    # the flag is the certified clearance's (the second frame's six links find no clear arm)
    for f in six.frames:
        for m in ("nonlinear", "constrained"):
            assert f.fits[m].collides == (f.fits[m].clearance < sp.margin - 1e-9)
    assert table["methods"]["constrained"]["collisions"] < table["methods"]["nonlinear"]["collisions"]


def test_the_fits_of_a_plan_are_capped_by_the_size_of_solution_json():
    """links x frames <= MAX_LINK_FRAMES3 (50 000): 10 000 links (the links' own limit) on 6 frames
    are refused before any fit, in one line; on 5 frames they would pass the cap."""
    from types import SimpleNamespace

    from snakeopt.errors import ProblemError
    from snakeopt.fitting3 import MAX_LINK_FRAMES3, fit_solution3

    assert MAX_LINK_FRAMES3 == 50_000
    with pytest.raises(ProblemError, match=r"^links: expected at most 8333 links for 6 frames \(links x frames <= "
                                           r"50000: the size of solution.json\), found 10000$"):
        fit_solution3(SimpleNamespace(margin=0.01), SimpleNamespace(frames=[None] * 6), 10000)

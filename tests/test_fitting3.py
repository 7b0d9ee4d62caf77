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

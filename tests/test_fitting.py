"""Discrete fitting (section 3, eqs 28-33): the linearization, Gauss-Newton, IPOPT and scipy agree."""


import casadi as ca
import numpy as np
import pytest
from scipy.optimize import least_squares

from snakeopt.clearance import Field
from snakeopt.fitting import (Fitter, _targets, angles_from_joints, fit_error, fit_solution, joints_from_angles,
                              linearized_step, seed_angles)
from snakeopt.planner import Planner
from snakeopt.problem import load_problem


@pytest.fixture(scope="module")
def paper():
    pb = load_problem().with_options(steps=25)
    return pb, Planner(pb).plan()


def _residual(q, tgt, base, heading, L):
    return (tgt - joints_from_angles(q, base, heading, L)[1:]).reshape(-1)


def test_forward_kinematics_eqs_28_30():
    q = np.array([0.3, -0.2, 0.5, 0.1])
    P = joints_from_angles(q)
    psi = np.cumsum(q)
    assert np.allclose(P[-1], [np.sum(np.sin(psi)) / 4, np.sum(np.cos(psi)) / 4], rtol=0, atol=1e-15)  # eqs 28-29
    assert np.allclose(angles_from_joints(P), q, rtol=0, atol=1e-14)
    assert np.allclose(np.hypot(*np.diff(P, axis=0).T), 0.25, rtol=0, atol=1e-15)


def test_seed_is_eq31(paper):
    pb, sol = paper
    c = sol.frames[10].curve
    n = 10
    q = seed_angles(c, n)
    th = lambda a: float(c.theta(np.array([a]))[0]) if a >= 0 else 0.0  # theta(alpha) = 0 for alpha < 0
    for j in range(n):  # theta_{j+1} = theta((2j+1)/2n) - theta((2j-1)/2n)
        assert q[j] == pytest.approx(th((2 * j + 1) / (2 * n)) - th((2 * j - 1) / (2 * n)), abs=1e-14)


@pytest.mark.parametrize("n", [4, 10, 25])
def test_linearized_fit_is_one_gauss_newton_step(paper, n):
    pb, sol = paper
    c = sol.frames[15].curve
    base, L = np.zeros(2), 1.0
    tgt = _targets(c, n)
    q0 = seed_angles(c, n)
    eps = linearized_step(q0, tgt, base, 0.0, L)
    # Gauss-Newton with a central finite-difference Jacobian of the residual of eq 32
    h = 1e-6
    r0 = _residual(q0, tgt, base, 0.0, L)
    J = np.array([(_residual(q0 + h * e, tgt, base, 0.0, L) - _residual(q0 - h * e, tgt, base, 0.0, L)) / (2 * h)
                  for e in np.eye(n)]).T
    gn = -np.linalg.solve(J.T @ J, J.T @ r0)
    assert np.max(np.abs(eps - gn)) <= 1e-7 * max(1.0, np.max(np.abs(gn)))


def _eq33(q0, tgt, n, shift):
    """Eq 33 as a dense n x n system; ``shift`` = 0 uses link midpoints theta((2i-1)/2n) (derived),
    ``shift`` = 1 the printed theta((2i+1)/2n)."""
    psi = np.cumsum(q0)
    psi = np.concatenate([psi, [psi[-1]]])[shift: shift + n]
    S = lambda r, k: np.sum(np.sin(psi[r - 1:k])) / n
    C = lambda r, k: np.sum(np.cos(psi[r - 1:k])) / n
    x, y = tgt[:, 0], tgt[:, 1]
    A = np.zeros((n, n))
    b = np.zeros(n)
    for m in range(1, n + 1):
        for p in range(m, n + 1):
            b[m - 1] += (x[p - 1] - S(1, p)) * C(m, p) - (y[p - 1] - C(1, p)) * S(m, p)
            for i in range(1, p + 1):
                A[m - 1, i - 1] += C(i, p) * C(m, p) + S(i, p) * S(m, p)
    return np.linalg.solve(A, b)


def test_eq33_with_corrected_indices_equals_the_sparse_solve_and_printed_one_does_not(paper):
    pb, sol = paper
    c = sol.frames[20].curve
    n = 10
    tgt = _targets(c, n)
    q0 = seed_angles(c, n)
    eps = linearized_step(q0, tgt, np.zeros(2), 0.0, 1.0)
    assert np.allclose(_eq33(q0, tgt, n, 0), eps, rtol=0, atol=1e-11)
    printed = _eq33(q0, tgt, n, 1)
    assert np.max(np.abs(printed - eps)) > 1e-3
    g = lambda e: fit_error(joints_from_angles(q0 + e), tgt)
    assert g(eps) < g(printed)


def test_nonlinear_fit_is_the_smallest_and_matches_scipy(paper):
    pb, sol = paper
    out, table = fit_solution(pb, sol, links=10, methods=("linear", "iterated", "nonlinear"))
    for f in out.frames:
        c = f.curve
        tgt = _targets(c, 10)
        q0 = seed_angles(c, 10)
        G = {m: f.fits[m].G for m in f.fits}
        g_seed = fit_error(joints_from_angles(q0), tgt)
        assert G["nonlinear"] <= min(g_seed, G["linear"], G["iterated"]) + 1e-12
        ls = least_squares(_residual, q0, args=(tgt, np.zeros(2), 0.0, 1.0), method="lm", xtol=1e-15,
                           ftol=1e-15, gtol=1e-15)
        assert abs(0.5 * float(ls.fun @ ls.fun) - G["nonlinear"]) <= 1e-10
        assert f.fits["nonlinear"].reconstruction <= 1e-12  # eqs 28-30 on q give IPOPT's joints


def test_position_formulation_equals_angle_formulation(paper):
    pb, sol = paper
    c = sol.frames[18].curve
    n = 12
    tgt = _targets(c, n)
    q = ca.SX.sym("q", n)
    psi = ca.cumsum(q)
    P = ca.horzcat(ca.cumsum(ca.sin(psi)) / n, ca.cumsum(ca.cos(psi)) / n)
    G = 0.5 * ca.sumsqr(P - ca.DM(tgt))
    S = ca.nlpsol("angles", "ipopt", {"x": q, "f": G}, {"print_time": False, "ipopt.print_level": 0,
                                                        "ipopt.sb": "yes", "ipopt.tol": 1e-14})
    q0 = seed_angles(c, n)
    qa = np.array(S(x0=q0)["x"]).ravel()
    r = Fitter(n).fit(c, "nonlinear", np.zeros(2), 0.0)
    assert abs(fit_error(joints_from_angles(qa), tgt) - r.G) <= 1e-13
    assert np.allclose(qa, r.q, rtol=0, atol=1e-7)


def test_few_links_break_the_linearization(paper):
    pb, sol = paper
    out, table = fit_solution(pb, sol, links=4, methods=("linear", "iterated", "nonlinear"))
    lin = table["methods"]["linear"]
    assert lin["max_eps"] > 0.5  # eps is not small: the assumption behind eq 33 fails
    assert lin["max_ratio_to_nonlinear"] > 1.2  # and one linear step stays well above the optimum
    ten = fit_solution(pb, sol, links=10, methods=("linear", "nonlinear"))[1]["methods"]["linear"]
    assert ten["max_ratio_to_nonlinear"] < 1.1  # with 10 links it works well (Figure 6)


def test_constrained_fit_clears_where_the_optimum_collides(paper):
    pb, sol = paper
    out, table = fit_solution(pb, sol, links=8)
    fixed = table["nonlinear_collides_constrained_clear"]
    assert fixed
    field = Field(pb)
    for k in fixed:
        f = out.frames[k]
        assert f.fits["nonlinear"].clearance <= 0
        P = f.fits["constrained"].joints
        assert min(field.obstacle_distance(P), field.wall_distance(P)) > 0
        assert f.fits["constrained"].G >= f.fits["nonlinear"].G - 1e-12


def test_joint_velocities_are_central_differences(paper):
    pb, sol = paper
    out, _ = fit_solution(pb, sol, links=6, methods=("nonlinear",))
    d = np.array([f.depth for f in out.frames])
    q = np.array([f.fits["nonlinear"].q for f in out.frames])
    k = 5
    assert np.allclose(out.frames[k].fits["nonlinear"].qdot, (q[k + 1] - q[k - 1]) / (d[k + 1] - d[k - 1]), rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def paper_frames():
    pb = load_problem("paper_fig5").with_options(steps=6)
    sol = Planner(pb).plan()
    assert sol.success
    return pb, sol


def test_the_constrained_fit_holds_a_joint_limit_where_it_binds(paper_frames):
    """The joint limit J below the eq 32 optimum's largest joint: the constrained fit ends on it
    (max |q| = J) and equals an independent solve of eq 32 over the joint angles with the bounds
    |q_i| <= J (scipy's SLSQP), to 1e-6 in the angles and 1e-9 relative in G."""
    from scipy.optimize import minimize

    pb, sol = paper_frames
    n, L = 10, pb.length
    base, heading = pb.base_position, pb.base_heading
    field = Field(pb)
    curve = sol.frames[0].curve  # depth 0: the links far from every feature, no clearance plane binds
    free = Fitter(n, field).fit(curve, "nonlinear", base, heading)
    J = 0.8 * free.max_joint
    got = Fitter(n, field, joint_limit=J).fit(curve, "constrained", base, heading, start=free.q)
    assert not got.collides and got.clearance > 0
    assert abs(got.max_joint - J) <= 1e-9 * J  # binds
    assert got.G > free.G * (1 + 1e-6)  # and costs something
    tgt = _targets(curve, n)
    res = minimize(lambda q: fit_error(joints_from_angles(q, base, heading, L), tgt), np.clip(free.q, -J, J),
                   method="SLSQP", bounds=[(-J, J)] * n, options={"ftol": 1e-16, "maxiter": 500})
    assert np.allclose(got.q, res.x, rtol=0, atol=1e-6)
    assert abs(got.G - res.fun) <= 1e-8 * res.fun
    # the free optimum is its own answer when the limit is above it (no constraint row binds)
    loose = Fitter(n, field, joint_limit=1.01 * free.max_joint).fit(curve, "constrained", base, heading, start=free.q)
    assert np.array_equal(loose.q, free.q)


def test_a_link_within_the_radius_collides_and_the_constrained_fit_keeps_it(paper_frames):
    """[manipulator] radius R: a fit whose links come within R of a feature collides; the
    constrained fit keeps them R clear (the capsules of the arm touch nothing)."""
    pb, sol = paper_frames
    n = 20
    field = Field(pb)
    base, heading = pb.base_position, pb.base_heading
    curve = sol.frames[0].curve
    free = Fitter(n, field).fit(curve, "nonlinear", base, heading)
    assert not free.collides and free.clearance > 0
    R = free.clearance + 2e-3
    fitter = Fitter(n, field, radius=R)
    thick = fitter.fit(curve, "nonlinear", base, heading)
    assert thick.collides and np.array_equal(thick.q, free.q)  # the same arm, now too thick
    kept = fitter.fit(curve, "constrained", base, heading, start=free.q)
    assert not kept.collides and kept.clearance > R
    assert field.polyline_clearance(kept.joints) == kept.clearance


def test_beyond_the_joint_limit_is_past_its_tolerance():
    from snakeopt.fitting import JOINT_RTOL, beyond_limit

    J = 0.7
    assert not beyond_limit(J * (1 + 0.5 * JOINT_RTOL), J) and beyond_limit(J * (1 + 2 * JOINT_RTOL), J)
    assert not beyond_limit(1e6, None)  # no limit

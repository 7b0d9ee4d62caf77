"""The spatial exterior solve: the planar reduction, a second method (SLSQP), binding obstacles."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from snakeopt.curve import Curve, ModalPiece
from snakeopt.curve3 import planar_frame
from snakeopt.errors import PlanningError
from snakeopt.exterior import ExteriorNLP, initial_guess
from snakeopt.exterior3 import SpatialExteriorNLP, end_normals, segment_curve, solve_exterior3
from snakeopt.modes import mode_family
from snakeopt.obstacle3 import Capsule, Box, Sphere

FAM = mode_family("fourier", 6)
L = 0.6
START_R = planar_frame(0.0)
#: A genuinely spatial end frame for a segment of length L from the origin.
XT, TT = np.array([0.2, 0.35, 0.25]), np.array([0.3, 0.2, 0.9])

#: the module fixtures whose tests run in one pytest-xdist worker (conftest: each planned once)
XDIST_GROUPS = ("spatial",)


@pytest.fixture(scope="module")
def nlp():
    return SpatialExteriorNLP(FAM)


@pytest.fixture(scope="module")
def planar():
    """The planar optimum of a base segment (planar NLP on a finer rule than its default) and its end."""
    target = (0.8, 0.15, 0.5)
    pl = ExteriorNLP(FAM, panels=32, nodes=8)
    r = pl.solve(pl.pack(L, target), initial_guess(FAM, L, target))
    assert r.success
    c = Curve((ModalPiece(FAM, tuple(r.coeffs), L),))
    xe, the = c.end_frame()
    return r.coeffs, c, np.array([xe[0], xe[1], 0.0]), planar_frame(the)[:, 2], initial_guess(FAM, L, target)


def _energy(z):
    M = FAM.energy_matrix(L)
    return float(z[:6] @ M @ z[:6] + z[6:] @ M @ z[6:])


def test_a_planar_segment_is_the_planar_optimum(nlp, planar):
    coeffs, c, xT, tT, guess = planar
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), xT, tT, np.r_[guess, np.zeros(6)], planar=True)
    assert res.residual <= 1e-12
    assert np.all(res.coeffs2 == 0)
    assert np.allclose(res.coeffs1, coeffs, atol=1e-6 * np.max(np.abs(coeffs)), rtol=0)
    s = np.linspace(0.0, L, 201)
    x = segment_curve(FAM, res.coeffs1, res.coeffs2, L, np.zeros(3), START_R).position(s)
    assert np.allclose(x[:, :2], c.position(s), atol=1e-10, rtol=0)
    assert np.allclose(x[:, 2], 0.0, atol=1e-15, rtol=0)


def test_a_planar_optimum_can_be_a_saddle_in_space(nlp, planar):
    coeffs, c, xT, tT, _ = planar
    E = end_normals(tT)
    z_star = np.r_[coeffs, np.zeros(6)]

    def cons(z):
        R, x = segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).end_pose()
        return np.concatenate([x - xT, E @ R[:, 2]])

    # the Lagrangian's reduced Hessian in the out-of-plane coefficients, by central differences of the
    # numeric curve: the multipliers from grad f + J^T lam = 0, the null space of the out-of-plane rows
    h = 1e-6
    J = np.array([(cons(z_star + h * e) - cons(z_star - h * e)) / (2 * h) for e in np.eye(12)]).T
    M = FAM.energy_matrix(L)
    grad = 2 * np.r_[M @ coeffs, np.zeros(6)]
    lam = np.linalg.lstsq(J.T, -grad, rcond=None)[0]
    assert np.max(np.abs(grad + J.T @ lam)) < 1e-5 * np.max(np.abs(grad))  # a KKT point

    def lag(z):
        return _energy(z) + lam @ cons(z)

    hb, I = 1e-4, np.eye(12)
    Hbb = np.array([[(lag(z_star + hb * (I[i] + I[j])) - lag(z_star + hb * (I[i] - I[j]))
                      - lag(z_star - hb * (I[i] - I[j])) + lag(z_star - hb * (I[i] + I[j]))) / (4 * hb * hb)
                     for j in range(6, 12)] for i in range(6, 12)])
    out_of_plane = [k for k in range(5) if np.max(np.abs(J[k, 6:])) > 1e-8]
    assert out_of_plane == [2, 3]
    Z = np.linalg.svd(J[out_of_plane, 6:])[2][2:].T
    assert np.min(np.linalg.eigvalsh(Z.T @ (0.5 * (Hbb + Hbb.T)) @ Z)) < -0.1
    # and so, nudged out of its plane, the segment finds a lower energy through space
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), xT, tT, np.r_[coeffs, 1e-3 * np.ones(6)])
    assert res.residual <= 1e-12
    assert _energy(np.r_[res.coeffs1, res.coeffs2]) < 0.9 * _energy(z_star)


def _slsqp(xT, tT, z0, obstacles=(), margin=0.0):
    """The same NLP by scipy's SLSQP over the numeric curve (finite-difference derivatives)."""
    M = FAM.energy_matrix(L)
    E = end_normals(tT)

    def end(z):
        R, x = segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).end_pose()
        return np.concatenate([x - xT, E @ R[:, 2]])

    cons = [{"type": "eq", "fun": end}]
    if obstacles:
        s = np.linspace(0, L, 601)

        def clear(z):
            x = segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).position(s)
            return np.min([o.signed_distance(x) for o in obstacles], axis=0) - margin

        cons.append({"type": "ineq", "fun": clear})
    r = minimize(lambda z: z[:6] @ M @ z[:6] + z[6:] @ M @ z[6:], z0, jac=lambda z: 2 * np.r_[M @ z[:6], M @ z[6:]],
                 constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
    assert r.success, r.message
    return r.x


def test_a_spatial_segment_against_slsqp(nlp):
    xT, tT = XT, TT
    z0 = np.r_[np.ones(6), -np.ones(6)]
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), xT, tT, z0)
    z = np.r_[res.coeffs1, res.coeffs2]
    assert res.residual <= 1e-12
    R_end, x_end = segment_curve(FAM, res.coeffs1, res.coeffs2, L, np.zeros(3), START_R).end_pose()
    assert np.allclose(x_end, xT, atol=1e-12, rtol=0) and R_end[:, 2] @ tT / np.linalg.norm(tT) > 1 - 1e-12
    ref = _slsqp(xT, tT, z)
    assert math.isclose(_energy(z), _energy(ref), rel_tol=1e-7)
    assert np.allclose(z, ref, atol=1e-4 * np.max(np.abs(z)), rtol=0)


@pytest.fixture(scope="module")
def spatial(nlp):
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), XT, TT, np.r_[np.ones(6), -np.ones(6)])
    return np.r_[res.coeffs1, res.coeffs2]


@pytest.mark.parametrize("kind", ["sphere", "box", "capsule", "sphere in the plane"])
def test_an_obstacle_binds_at_the_margin(nlp, planar, spatial, kind):
    margin, in_plane = 0.005, kind == "sphere in the plane"
    if in_plane:
        coeffs, _, xT, tT, _ = planar
        z0 = np.r_[coeffs, np.zeros(6)]
    else:
        xT, tT, z0 = XT, TT, spatial
    free = segment_curve(FAM, z0[:6], z0[6:], L, np.zeros(3), START_R)
    R, xm = free.pose(np.array([0.45 * L]))
    side = R[0][:, 0] if not in_plane else R[0][:, 1]  # a normal of the backbone there (n2 lies in the plane)
    if kind == "box":
        obstacle = Box(xm[0] + 0.052 * side, [0.05, 0.05, 0.05], R[0])
    elif kind == "capsule":  # across the backbone: its line row holds the contact
        c = xm[0] + 0.03 * side
        obstacle = Capsule(c - 0.1 * R[0][:, 1], c + 0.1 * R[0][:, 1], 0.05)
    else:
        obstacle = Sphere(xm[0] + (0.052 if in_plane else 0.03) * side, 0.05)
    assert obstacle.signed_distance(free.position(np.linspace(0, L, 401))).min() < margin
    res = solve_exterior3(nlp, (obstacle,), L, START_R, np.zeros(3), xT, tT, z0, margin=margin, planar=in_plane)
    z = np.r_[res.coeffs1, res.coeffs2]
    assert res.residual <= 1e-12
    assert res.active >= 1
    assert margin - 1e-9 <= res.clearance <= margin + 1e-6
    # the exact clearance of dense samples sits on the margin
    s = np.linspace(0, L, 4001)
    x = segment_curve(FAM, res.coeffs1, res.coeffs2, L, np.zeros(3), START_R).position(s)
    assert abs(obstacle.signed_distance(x).min() - margin) < 1e-7
    if not in_plane:
        ref = _slsqp(xT, tT, z, (obstacle,), margin)
        assert math.isclose(_energy(z), _energy(ref), rel_tol=1e-5)


def test_a_warm_start_at_its_contacts_takes_one_round(nlp, spatial):
    """From its own solution, multipliers, correction and exchange points (the planner's warm step)
    a segment held off a sphere is certified and settled in one round, the sphere's row being exact;
    without the exchange points the contact between the panel ends needs them found again."""
    free = segment_curve(FAM, spatial[:6], spatial[6:], L, np.zeros(3), START_R)
    R, xm = free.pose(np.array([0.45 * L]))
    ball = Sphere(xm[0] + 0.03 * R[0][:, 0], 0.05)

    def solve(z0, **kw):
        return solve_exterior3(nlp, (ball,), L, START_R, np.zeros(3), XT, TT, z0, margin=0.005, **kw)

    cold = solve(spatial)
    z = np.r_[cold.coeffs1, cold.coeffs2]
    assert cold.rounds >= 2 and cold.active >= 1 and np.any(cold.exchange > 0)
    warm = dict(lam0=cold.multipliers, offset=cold.offset, screen=False)
    again = solve(z, tau0=cold.exchange, **warm)
    assert (again.rounds, again.settled) == (1, True) and again.clearance >= 0.005 - 1e-9
    assert np.allclose(np.r_[again.coeffs1, again.coeffs2], z, atol=1e-9, rtol=0)
    assert solve(z, **warm).rounds >= 2


def test_the_deferred_corrections_newton_step_is_the_ipopt_re_solve(nlp, spatial):
    """The correction's Newton step on the end equations' KKT conditions lands where IPOPT's re-solve
    of the moved targets does; it is refused (None) for a move too large for one linear step, and
    where a sphere's row binds (IPOPT re-solves a contact)."""
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), XT, TT, spatial)
    z, lam = np.r_[res.coeffs1, res.coeffs2], res.multipliers
    p = nlp.pack(L, START_R, np.zeros(3), XT, TT)
    p[nlp.layout["xT"]] += res.offset[:3]
    p[nlp.layout["eshift"]] = res.offset[3:]
    q = p.copy()
    q[nlp.layout["xT"]] += np.array([3e-10, -2e-10, 1e-10])  # the size of a panel error
    stepped = nlp.newton(z, q, lam)
    ref, status, ok, _, _ = nlp.solve(q, z, lam)
    # both KKT points: 1e-12 apart (measured 9.6e-13) for a move of 4e-9
    assert ok and np.allclose(stepped[0], ref, atol=1e-11, rtol=0) and np.max(np.abs(stepped[0] - z)) > 1e-9
    x_end, _ = nlp.end(stepped[0], q)
    assert np.allclose(x_end, q[nlp.layout["xT"]], atol=1e-14, rtol=0)
    far = p.copy()
    far[nlp.layout["xT"]] += np.array([0.05, 0.0, 0.0])
    assert nlp.newton(z, far, lam) is None  # the linear step misses the moved end by more than 1e-12
    free = segment_curve(FAM, spatial[:6], spatial[6:], L, np.zeros(3), START_R)
    R, xm = free.pose(np.array([0.45 * L]))
    ball = Sphere(xm[0] + 0.03 * R[0][:, 0], 0.05)
    held = solve_exterior3(nlp, (ball,), L, START_R, np.zeros(3), XT, TT, spatial, margin=0.005)
    from snakeopt.exterior3 import _rows
    zb = np.r_[held.coeffs1, held.coeffs2]
    pb = nlp.with_rows(nlp.pack(L, START_R, np.zeros(3), XT, TT), _rows(nlp, (ball,), zb, p, held.exchange, 0.005),
                       held.exchange)
    assert held.active >= 1 and nlp.newton(zb, pb, held.multipliers) is None


def test_the_newton_step_holds_a_planar_segment_in_its_plane(nlp):
    """With kappa2 held at zero (``planar``) the end's out-of-plane rows do not depend on the free
    coefficients (their Jacobian columns are zero): the Newton step drops them, lands where IPOPT's
    planar re-solve of the moved in-plane target does, and keeps b at zero."""
    xt = np.array([0.12, 0.5, 0.0])  # in the plane x3 = 0 of planar_frame(0), the tangent too
    tt = np.array([math.sin(0.6), math.cos(0.6), 0.0])
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), xt, tt, np.zeros(12), planar=True)
    z, lam = np.r_[res.coeffs1, res.coeffs2], res.multipliers
    assert np.all(z[6:] == 0.0) and res.residual <= 1e-12
    p = nlp.pack(L, START_R, np.zeros(3), xt, tt)
    p[nlp.layout["xT"]] += res.offset[:3]
    p[nlp.layout["eshift"]] = res.offset[3:]
    q = p.copy()
    q[nlp.layout["xT"]] += np.array([3e-10, -2e-10, 0.0])
    stepped = nlp.newton(z, q, lam, planar=True)
    assert stepped is not None
    ref, status, ok, _, _ = nlp.solve(q, z, lam, planar=True)
    assert ok and np.allclose(stepped[0], ref, atol=1e-11, rtol=0) and np.max(np.abs(stepped[0] - z)) > 1e-10
    assert np.all(stepped[0][6:] == 0.0)
    x_end, _ = nlp.end(stepped[0], q)
    assert np.allclose(x_end, q[nlp.layout["xT"]], atol=1e-14, rtol=0)


def test_the_screen_starts_from_the_warm_multipliers(nlp, spatial):
    """The equality-only screen starts IPOPT from the given multipliers: from an optimum and its
    multipliers it stops at once (0 iterations), from the optimum without them it iterates."""
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), XT, TT, spatial)
    z = np.r_[res.coeffs1, res.coeffs2]
    p = nlp.pack(L, START_R, np.zeros(3), XT, TT)
    p[nlp.layout["xT"]] += res.offset[:3]
    p[nlp.layout["eshift"]] = res.offset[3:]
    warm = nlp.solve(p, z, res.multipliers)
    cold = nlp.solve(p, z)
    assert warm[2] and cold[2] and warm[3] == 0 and cold[3] >= 1
    assert np.allclose(warm[0], cold[0], atol=1e-10, rtol=0)


def test_the_rounds_limit_binds(nlp, spatial):
    """A binding box needs 8 rounds: with 4 the clearance is not yet certified (one line saying by how
    much); with 7 it is certified but its face's plane, linearized again, still moves the contact
    (settled is False); with 8 it settles. A binding capsule's line row is exact: it settles in the
    round its clearance is certified (3), where re-linearizing it once more gives the same row."""
    free = segment_curve(FAM, spatial[:6], spatial[6:], L, np.zeros(3), START_R)
    R, xm = free.pose(np.array([0.45 * L]))
    box = Box(xm[0] + 0.052 * R[0][:, 0], [0.05, 0.05, 0.05], R[0])
    c = xm[0] + 0.03 * R[0][:, 0]
    cap = Capsule(c - 0.1 * R[0][:, 1], c + 0.1 * R[0][:, 1], 0.05)

    def solve(obstacle, rounds):
        return solve_exterior3(nlp, (obstacle,), L, START_R, np.zeros(3), XT, TT, spatial, margin=0.005,
                               max_rounds=rounds)

    with pytest.raises(PlanningError, match=r"^exterior segment: clearance 4\.99\d+e-03 below the margin "
                                            r"5\.000000e-03 by \d\.\d+e-0\d after 4 rounds") as e:
        solve(box, 4)
    assert "\n" not in str(e.value)
    seven, eight = solve(box, 7), solve(box, 8)
    assert (seven.rounds, seven.settled, eight.rounds, eight.settled) == (7, False, 8, True)
    assert seven.clearance >= 0.005 - 1e-9 and eight.clearance >= 0.005 - 1e-9
    assert np.allclose(np.r_[seven.coeffs1, seven.coeffs2], np.r_[eight.coeffs1, eight.coeffs2], atol=1e-6, rtol=0)
    three = solve(cap, 3)
    assert (three.rounds, three.settled, three.active >= 1) == (3, True, True)
    with pytest.raises(PlanningError, match=r"after 2 rounds"):
        solve(cap, 2)


def test_an_unreachable_end_fails_in_one_line(nlp):
    with pytest.raises(PlanningError, match=r"exterior segment: IPOPT \w+ in round 1") as e:
        solve_exterior3(nlp, (), L, START_R, np.zeros(3), np.array([0.0, 0.9, 0.0]), np.array([0.0, 1.0, 0.0]),
                        np.r_[np.ones(6), np.zeros(6)])
    assert "\n" not in str(e.value)


def test_the_curvature_bound_binds(nlp, spatial):
    free = segment_curve(FAM, spatial[:6], spatial[6:], L, np.zeros(3), START_R)
    s = np.linspace(0.0, L, 4001)
    k_free = float(np.max(np.linalg.norm(free.kappa(s), axis=1)))
    kmax = 0.95 * k_free
    res = solve_exterior3(nlp, (), L, START_R, np.zeros(3), XT, TT, spatial, kmax=kmax)
    z = np.r_[res.coeffs1, res.coeffs2]
    assert res.residual <= 1e-12
    lam = res.multipliers
    kappa_rows = slice(nlp.n_eq + nlp.n_sense, nlp.n_eq + nlp.n_sense + nlp.n_kappa)
    assert np.max(np.abs(lam[kappa_rows])) > 1e-6  # the bound is active
    k = float(np.max(np.linalg.norm(segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).kappa(s), axis=1)))
    # held at KAPPA_PER_PANEL points a panel: between them it may pass the bound by the sag of kappa
    assert kmax * (1 - 1e-6) <= k <= kmax * (1 + 1e-4), (k, kmax)
    assert _energy(z) > _energy(spatial)


@pytest.mark.gate
def test_a_stalled_ipopt_is_run_again_with_the_adaptive_barrier(monkeypatch, spatial):
    """IPOPT stopped short (here by a cap of 3 iterations on the warm options; in the maze it is the
    monotone barrier's line search taking 4e-6 steps) is run again from the same start with the
    adaptive barrier (FALLBACK_OPTIONS3): the same optimum as the normal options; with the fallback
    capped too the solve fails in one line naming IPOPT's status."""
    import snakeopt.exterior3 as e3

    monkeypatch.setattr(e3, "SOLVER_OPTIONS3", {**e3.SOLVER_OPTIONS3, "ipopt.max_iter": 3})
    start = np.r_[np.ones(6), -np.ones(6)]
    res = solve_exterior3(SpatialExteriorNLP(FAM), (), L, START_R, np.zeros(3), XT, TT, start)
    assert res.residual <= 1e-12
    assert res.iterations > 3
    assert np.allclose(np.r_[res.coeffs1, res.coeffs2], spatial, atol=1e-8, rtol=0)
    monkeypatch.setattr(e3, "FALLBACK_OPTIONS3", {**e3.FALLBACK_OPTIONS3, "ipopt.max_iter": 3})
    with pytest.raises(PlanningError, match=r"^exterior segment: IPOPT Maximum_Iterations_Exceeded in round 1"):
        solve_exterior3(SpatialExteriorNLP(FAM), (), L, START_R, np.zeros(3), XT, TT, start)


def test_the_exchange_keeps_the_earlier_points_nearest_the_obstacles():
    """Two exchange slots, one new minimum (a sphere 0.005 from the straight segment at s = 0.24,
    margin 0.01): the free slot keeps the earlier point at s = 0.42 that a sphere is 0.03 from, not
    the one at s = 0.06 that the nearest obstacle is 0.26 from (keeping the earliest in s, the
    rule before, made a contact cycle between two places in the maze until the rounds ran out)."""
    from snakeopt.exterior3 import _next_exchange

    c = segment_curve(FAM, np.zeros(6), np.zeros(6), L, np.zeros(3), START_R)  # along x2
    obstacles = (Sphere((0.3, 0.06, 0.0), 0.04), Sphere((0.045, 0.24, 0.0), 0.04), Sphere((0.07, 0.42, 0.0), 0.04))
    s = np.linspace(0.0, L, 601)
    d = np.min([o.signed_distance(c.position(s)) for o in obstacles], axis=0)
    tau = _next_exchange(c, obstacles, np.array([0.06, 0.42]) / L, s, d, 0.01)
    assert np.allclose(tau * L, [0.24, 0.42], atol=1e-9, rtol=0)


def test_a_row_binds_only_with_a_multiplier_and_at_its_bound():
    """IPOPT leaves multipliers of order mu / slack on rows far from their bound: a row counts as
    binding (the active counts of the result and the planner's settling loop) only with both."""
    from types import SimpleNamespace

    from snakeopt.exterior3 import ACTIVE_SLACK3, ACTIVE_TOL3, _binding

    g = np.array([0.0, 0.0, 0.5, 0.9 * ACTIVE_SLACK3, 0.0, 1.1 * ACTIVE_SLACK3])  # 2 equations, then 4 rows
    lam = np.array([3.0, 1.0, 1e-3, 1e-3, 0.9 * ACTIVE_TOL3, 1e-3])
    fake = SimpleNamespace(n_eq=2, n_sense=0, n_kappa=0, n_rows=4, constraints=lambda z, p: g)
    assert _binding(fake, None, None, lam).tolist() == [False, True, False, False]
    assert _binding(fake, None, None, None).tolist() == [False] * 4


# -- the free tip ------------------------------------------------------------------------------

GOAL, GOAL_W = np.array([0.25, -0.2, 0.45]), 50.0


@pytest.fixture(scope="module")
def tip_nlp():
    return SpatialExteriorNLP(FAM, free_end=True)


def _tip_objective(z, goal=GOAL, w=GOAL_W):
    """The free tip's objective by the numeric curve: bending energy plus w |x(L) - goal|^2."""
    x = segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).end_pose()[1]
    return _energy(z) + w * float(np.sum((x - goal) ** 2))


def test_a_free_tip_is_the_minimum_of_its_objective(tip_nlp):
    # the second method: scipy's least squares (the objective is a sum of squares: the Cholesky
    # factor of the Gram matrix and sqrt(w) (x(L) - goal)) over the numeric curve, from a cold start
    from scipy.optimize import least_squares

    res = solve_exterior3(tip_nlp, (), L, START_R, np.zeros(3), GOAL, [0.0, 0.0, 1.0], goal_weight=GOAL_W)
    z = np.r_[res.coeffs1, res.coeffs2]
    assert res.residual == 0.0 and res.active == 0
    C = np.linalg.cholesky(FAM.energy_matrix(L)).T

    def r(y):
        x = segment_curve(FAM, y[:6], y[6:], L, np.zeros(3), START_R).end_pose()[1]
        return np.r_[C @ y[:6], C @ y[6:], math.sqrt(GOAL_W) * (x - GOAL)]

    ref = least_squares(r, np.zeros(12), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    f, f_ref = _tip_objective(z), _tip_objective(ref)
    assert f <= f_ref * (1 + 1e-12)
    assert math.isclose(f, f_ref, rel_tol=1e-9)
    # stationary: central differences of the numeric objective (the Gram matrix has an eigenvalue
    # of 1e-3 at this length, so the coefficients themselves agree only to about 1e-5)
    h = 1e-5
    grad = [(_tip_objective(z + h * e) - _tip_objective(z - h * e)) / (2 * h) for e in np.eye(12)]
    assert np.max(np.abs(grad)) <= 1e-7
    # without a goal the free tip is straight
    straight = solve_exterior3(tip_nlp, (), L, START_R, np.zeros(3), GOAL, [0.0, 0.0, 1.0], z0=z)
    assert np.max(np.abs(np.r_[straight.coeffs1, straight.coeffs2])) <= 1e-9


def test_an_obstacle_binds_on_the_free_tip(tip_nlp):
    margin = 0.005
    free = solve_exterior3(tip_nlp, (), L, START_R, np.zeros(3), GOAL, [0.0, 0.0, 1.0], goal_weight=GOAL_W)
    zf = np.r_[free.coeffs1, free.coeffs2]
    c = segment_curve(FAM, zf[:6], zf[6:], L, np.zeros(3), START_R)
    R, xm = c.pose(np.array([0.6 * L]))
    sphere = Sphere(xm[0] + 0.04 * R[0][:, 0], 0.04)
    assert sphere.signed_distance(c.position(np.linspace(0, L, 401))).min() < margin
    res = solve_exterior3(tip_nlp, (sphere,), L, START_R, np.zeros(3), GOAL, [0.0, 0.0, 1.0], zf, margin=margin,
                          goal_weight=GOAL_W)
    z = np.r_[res.coeffs1, res.coeffs2]
    assert res.active >= 1 and margin - 1e-9 <= res.clearance <= margin + 1e-6
    x = segment_curve(FAM, z[:6], z[6:], L, np.zeros(3), START_R).position(np.linspace(0, L, 4001))
    assert abs(sphere.signed_distance(x).min() - margin) < 1e-7
    # SLSQP on the numeric curve with the clearance at 601 samples (a relaxation between them)
    s = np.linspace(0, L, 601)
    clear = {"type": "ineq", "fun": lambda y: sphere.signed_distance(
        segment_curve(FAM, y[:6], y[6:], L, np.zeros(3), START_R).position(s)) - margin}
    ref = minimize(_tip_objective, z, constraints=[clear], method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
    assert ref.success, ref.message
    f = _tip_objective(z)
    assert f > _tip_objective(zf) and -1e-9 <= f - ref.fun <= 1e-6 * f


def test_ipopts_hessian_is_the_exact_one_to_the_coarse_chains_error(nlp, tip_nlp):
    """IPOPT's Hessian of the Lagrangian (the chain on HESSIAN_PANELS panels, every row's point on
    its Hermite interpolant) against central differences of the exact Lagrangian's gradient (the
    64-panel chain's: what IPOPT's stopping test uses), with a sphere's and a capsule's rows at the
    panel ends and at three exchange points, and random multipliers, at a strongly bent shape
    (|kappa| up to 28 on 0.6); and the free tip's (its goal penalty on the coarse chain)."""
    from snakeopt.exterior3 import HESSIAN_PANELS, _rows

    rng = np.random.default_rng(3)
    z = rng.normal(size=12) * 4
    tau = np.r_[0.137, 0.5501, 0.91, np.zeros(5)]
    errors = {}
    for label, problem in (("two-ended", nlp), ("tip", tip_nlp)):
        p = problem.pack(L, START_R, np.zeros(3), XT, TT, goal_weight=GOAL_W)
        p = problem.with_rows(p, np.zeros(((64 + 8) * 2, 12)), tau)
        pts = problem.points(z, p)
        obstacles = (Sphere(pts[20] + [0.05, 0.0, 0.0], 0.03),
                     Capsule(pts[40] + [0.0, 0.05, 0.0], pts[40] + [0.0, 0.05, 0.2], 0.02))
        p = problem.with_rows(p, _rows(problem, obstacles, z, p, tau, 0.01), tau)
        assert HESSIAN_PANELS < problem.panels
        for name in ("_eq_solver", "_solver"):
            solver = getattr(problem, name)
            jac, grad, hess = (solver.get_function(f) for f in ("nlp_jac_g", "nlp_grad_f", "nlp_hess_l"))
            lam = rng.normal(size=jac.size1_out(1))

            def lagrangian_gradient(x):
                J = np.array(jac(x, p)[1])
                return np.array(grad(x, p)[1]).ravel() + J.T @ lam

            e = 1e-5
            H = np.array([(lagrangian_gradient(z + e * v) - lagrangian_gradient(z - e * v)) / (2 * e)
                          for v in np.eye(12)])
            Hu = np.array(ca.densify(hess(z, p, 1.0, lam)))
            errors[label, name] = np.max(np.abs(Hu + Hu.T - np.diag(np.diag(Hu)) - H)) / np.max(np.abs(H))
    # measured: 1.7e-07 (the end equations), 5.5e-05 (with the rows); the tip's NLPs 5.8e-07, 9.9e-05. The
    # differences' own error is about 1e-10, so each is the coarse chain's (the exact Hessian's would be
    # at that level): the Hessian IPOPT is given is the one measured
    for (label, name), err in errors.items():
        assert 1e-9 < err <= (1e-5 if name == "_eq_solver" and label == "two-ended" else 1e-3), errors

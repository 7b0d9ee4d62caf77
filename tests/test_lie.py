"""se(3) exponential and the Magnus step against scipy's expm and solve_ivp."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from snakeopt import lie


def _hat6(xi):
    w, v = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    M[:3, 3] = v
    return M


@pytest.mark.parametrize("scale", [0.0, 1e-6, 0.09, 0.1001, 0.5, 2.0, 3.1])
def test_exp_twist_matches_expm(scale):
    # 0.09 and 0.1001 sit either side of the series switch (|omega|^2 = 1e-2)
    rng = np.random.default_rng(7)
    w = rng.normal(size=3)
    xi = np.concatenate([w / np.linalg.norm(w) * scale, rng.normal(size=3)])
    R, p = lie.exp_twist(tuple(xi))
    E = expm(_hat6(xi))
    assert np.allclose(lie.rotation_matrix((R, p)), E[:3, :3], atol=2e-15, rtol=0)
    assert np.allclose(np.array(p), E[:3, 3], atol=2e-15, rtol=0)


def test_casadi_evaluates_the_same_formula_and_differentiates_at_zero():
    x = ca.SX.sym("x", 6)
    R, p = lie.exp_twist(tuple(x[i] for i in range(6)), ca)
    out = ca.vertcat(*[R[i][j] for i in range(3) for j in range(3)], *p)
    f = ca.Function("f", [x], [out, ca.jacobian(out, x)])
    for xi in (np.array([0.3, -0.2, 1.1, 0.5, 0.1, 2.0]), np.zeros(6)):
        val, jac = (np.array(v) for v in f(xi))
        Rn, pn = lie.exp_twist(tuple(xi))
        ref = np.concatenate([lie.rotation_matrix((Rn, pn)).ravel(), np.array(pn)])
        assert np.allclose(val.ravel(), ref, atol=1e-15, rtol=0)
        assert np.all(np.isfinite(jac))
    # the Jacobian at 0 by central differences of the numpy formula
    J = np.array(f(np.zeros(6))[1])
    eps = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        plus, minus = (lie.exp_twist(tuple(v)) for v in (d, -d))
        fd = (np.concatenate([lie.rotation_matrix(plus).ravel(), plus[1]])
              - np.concatenate([lie.rotation_matrix(minus).ravel(), minus[1]])) / (2 * eps)
        assert np.allclose(J[:, k], fd, atol=1e-9, rtol=0)


def test_bracket_is_the_matrix_commutator():
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=6), rng.normal(size=6)
    C = _hat6(p) @ _hat6(q) - _hat6(q) @ _hat6(p)
    assert np.allclose(_hat6(np.array(lie.bracket(tuple(p), tuple(q)))), C, atol=1e-14, rtol=0)


def _kappa(s):
    return np.array([3 * np.cos(5 * s) + 1, 2 * np.sin(3 * s) - 0.5 * s])


def _reference(length=1.0):
    def rhs(s, y):
        R = y[:9].reshape(3, 3)
        k = _kappa(s)
        W = np.array([[0, 0, k[1]], [0, 0, -k[0]], [-k[1], k[0], 0]])
        return np.concatenate([(R @ W).ravel(), R[:, 2]])

    sol = solve_ivp(rhs, (0, length), np.concatenate([np.eye(3).ravel(), np.zeros(3)]), method="DOP853",
                    rtol=1e-13, atol=1e-15)
    return sol.y[:9, -1].reshape(3, 3), sol.y[9:, -1]


def _integrate(panels, order):
    nodes = lie.GAUSS3 if order == 6 else lie.GAUSS2
    h = 1.0 / panels
    g = lie.identity_pose()
    for i in range(panels):
        tw = [tuple(np.r_[_kappa(i * h + c * h), 0.0, 0.0, 0.0, 1.0]) for c in nodes]
        g = lie.compose(g, lie.exp_twist(lie.magnus_step(tw, h, order)))
    return lie.rotation_matrix(g), np.array(g[1])


@pytest.mark.parametrize("order", [4, 6])
def test_magnus_step_converges_at_its_order(order):
    Rr, xr = _reference()
    errs = []
    for P in (16, 32, 64):
        R, x = _integrate(P, order)
        errs.append(max(np.max(np.abs(R - Rr)), np.max(np.abs(x - xr))))
        assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-13
    rates = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(order - 0.5 < r < order + 0.5 for r in rates), rates
    if order == 6:
        assert errs[-1] < 1e-11


def test_magnus_rejects_other_orders():
    with pytest.raises(ValueError, match="order must be 4 or 6"):
        lie.magnus_step([], 0.1, order=5)

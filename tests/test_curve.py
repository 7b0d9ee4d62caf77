"""Backbone kinematics (eqs 3, 4, 9) against adaptive quadrature."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from snakeopt.curve import ArcPiece, Curve, FunctionPiece, ModalPiece, arc_displacement
from snakeopt.modes import mode_family


def _quad_position(theta, s):
    opts = dict(epsabs=1e-15, epsrel=1e-15, limit=400)
    return np.array([[quad(lambda v: math.sin(theta(v)), 0, si, **opts)[0],
                      quad(lambda v: math.cos(theta(v)), 0, si, **opts)[0]] for si in s])


def test_smooth_curve_against_adaptive_quadrature():
    kappa = lambda u: 3 * np.sin(5 * u) + 2 * u - 1.5
    c = Curve((FunctionPiece(kappa, 1.0),))
    theta = lambda v: -math.cos(5 * v) * 3 / 5 + 3 / 5 + v * v - 1.5 * v  # int kappa
    s = np.array([0.0, 0.013, 0.25, 0.5, 0.77, 1.0])
    assert np.allclose(c.theta(s), [theta(v) for v in s], atol=1e-13, rtol=0)
    assert np.max(np.abs(c.position(s) - _quad_position(theta, s))) < 1e-12


def test_piecewise_curve_with_jumps_against_quadrature():
    fam = mode_family("fourier", 5)
    pcs = (ModalPiece(fam, (1.0, -4.0, 2.0, 3.0, -1.0), 0.35), ArcPiece(0.2, -15.0), ArcPiece(0.15, 0.0),
           FunctionPiece(lambda u: 10 * np.cos(20 * u), 0.3))
    c = Curve(pcs, origin=(0.1, -0.2), heading=0.3)
    assert np.allclose(c.breaks, [0, 0.35, 0.55, 0.7, 1.0])

    def theta(v):
        return float(c.theta(np.array([v]))[0])

    s = np.array([0.1, 0.35, 0.4, 0.55, 0.62, 0.7, 0.85, 1.0])
    ref = _quad_position(theta, s) + np.array([0.1, -0.2])
    assert np.max(np.abs(c.position(s) - ref)) < 1e-12
    # theta is continuous at the breaks while kappa jumps (eq 10)
    for b in c.breaks[1:-1]:
        assert theta(b - 1e-12) == pytest.approx(theta(b), abs=1e-9)


def test_arc_closed_form():
    d = arc_displacement(np.array([math.pi / 2]), 0.0, 1.0)[0]  # quarter circle of radius 1, clockwise
    assert np.allclose(d, [1.0, 1.0], rtol=0, atol=1e-15)
    d = arc_displacement(np.array([0.3]), 0.2, 1e-300)[0]  # a line
    assert np.allclose(d, [0.3 * math.sin(0.2), 0.3 * math.cos(0.2)], rtol=0, atol=1e-16)


def test_positive_curvature_bends_clockwise():
    c = Curve((ArcPiece(0.5, 2.0),))
    x = c.position(np.array([0.5]))[0]
    assert x[0] > 0  # from heading +x2, a clockwise bend goes toward +x1
    assert c.theta(np.array([0.5]))[0] == pytest.approx(1.0)


def test_vectorized_and_unsorted_queries():
    fam = mode_family("legendre", 6)
    c = Curve((ModalPiece(fam, (1, 2, -3, 0.5, 1.5, -0.5), 1.0),))
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1, 10000)
    p = c.position(s)
    order = np.argsort(s)
    assert np.allclose(p[order], c.position(s[order]), rtol=0, atol=1e-14)
    one = np.array([c.position(np.array([v]))[0] for v in s[:20]])
    assert np.allclose(one, p[:20], rtol=0, atol=1e-13)


def test_modal_window_is_a_shifted_copy():
    fam = mode_family("fourier", 6)
    whole = ModalPiece(fam, (1, -2, 3, 0.5, 0.2, -1), 0.6)
    part = ModalPiece(fam, whole.coeffs, 0.6, start=0.2, length=0.3)
    u = np.linspace(0, 0.3, 7)
    assert np.allclose(part.kappa(u), whole.kappa(u + 0.2), rtol=0, atol=1e-15)
    assert np.allclose(part.theta(u), whole.theta(u + 0.2) - whole.theta(np.array(0.2)), rtol=0, atol=1e-15)


def test_clip_chain_by_hand():
    from snakeopt.curve import clip_chain

    chain = ((0.2, 0.0), (0.3, 5.0), (0.1, -2.0))
    assert clip_chain(chain, 0.0, 0.6) == chain  # whole pieces keep their lengths exactly
    assert clip_chain(chain, 0.0, 0.6 + 1e-9) == chain
    got = clip_chain(chain, 0.1, 0.55)
    assert [k for _, k in got] == [0.0, 5.0, -2.0]
    assert np.allclose([l for l, _ in got], [0.1, 0.3, 0.05], rtol=0, atol=1e-15)
    assert clip_chain(chain, 0.0, 0.2 + 1e-13, tol=1e-12) == ((0.2, 0.0),)  # a sliver left out
    assert len(clip_chain(chain, 0.0, 0.2 + 1e-13)) == 2  # kept with no tolerance
    assert clip_chain(chain, 0.7, 0.9) == ()

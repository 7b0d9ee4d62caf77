"""Mode families (eq 5) and the two-mode closed form (eqs 6-8)."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad
from scipy.special import j0

from snakeopt.curve import Curve, ModalPiece
from snakeopt.errors import UnreachableError
from snakeopt.modes import (J0_FIRST_MIN, J0_FIRST_ZERO, fk_two_mode, ik_two_mode, inverse_j0, mode_family)

FAMILIES = [("paper", 1), ("paper-pair", 2), ("fourier", 1), ("fourier", 6), ("fourier", 9),
            ("legendre", 1), ("legendre", 5), ("legendre", 8)]


def test_paper_figure2_first_example():
    # Section 1.3, Figure 2(a). The paper printed its target rounded to 4 digits, so a1, a2 can
    # only be expected to agree to about 1e-3 (their sensitivity to the target is O(1)).
    a1, a2 = ik_two_mode(0.3433, 0.2733)
    assert a1 == pytest.approx(1.3588, abs=1e-3)
    assert a2 == pytest.approx(0.8984, abs=1e-3)


def test_paper_figure2_second_example():
    # Section 1.3, Figure 2(b), on the negative branch of eq 8.b; same 1e-3 tolerance as above.
    a1, a2 = ik_two_mode(-0.2933, 0.6133, branch=-1)
    assert a1 == pytest.approx(-1.0957, abs=1e-3)
    assert a2 == pytest.approx(-0.4461, abs=1e-3)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(r=st.floats(0.0, 0.999), ang=st.floats(-math.pi, math.pi), branch=st.sampled_from([1, -1]))
def test_fk_of_ik_is_identity(r, ang, branch):
    x, y = r * math.sin(ang), r * math.cos(ang)
    if inverse_j0(r) < abs(math.atan2(x, y)):
        with pytest.raises(UnreachableError):
            ik_two_mode(x, y, branch)
        return
    a1, a2 = ik_two_mode(x, y, branch)
    assert np.allclose(fk_two_mode(a1, a2), [x, y], atol=1e-12, rtol=0)


@pytest.mark.parametrize("a1,a2", [(1.3588, 0.8984), (-1.0957, -0.4461), (0.3, -2.0), (2.2, 0.1)])
def test_closed_form_eq7_against_quadrature_of_eq3(a1, a2):
    th = lambda s: a1 * math.sin(2 * math.pi * s) + a2 * (1 - math.cos(2 * math.pi * s))  # eqs 4, 6
    x = quad(lambda s: math.sin(th(s)), 0, 1, epsabs=1e-15, epsrel=1e-15, limit=200)[0]
    y = quad(lambda s: math.cos(th(s)), 0, 1, epsabs=1e-15, epsrel=1e-15, limit=200)[0]
    assert np.allclose(fk_two_mode(a1, a2), [x, y], atol=1e-12, rtol=0)


@pytest.mark.parametrize("x,y,why", [
    (0.9, 0.9, "radius"),
    (0.0, -0.5, "imaginary"),
    (0.6, -0.2, "imaginary"),
    (float("nan"), 0.2, "not finite"),
])
def test_unreachable_targets_raise(x, y, why):
    with pytest.raises(UnreachableError, match=why):
        ik_two_mode(x, y)


def test_unreachable_is_a_value_error():
    with pytest.raises(ValueError):
        ik_two_mode(2.0, 0.0)


@pytest.mark.parametrize("upper", [J0_FIRST_MIN, J0_FIRST_ZERO])
def test_inverse_j0_round_trip(upper):
    for x in np.linspace(0.0, upper, 37):
        assert inverse_j0(j0(x), upper) == pytest.approx(x, abs=1e-10)
        assert j0(inverse_j0(j0(x), upper)) == pytest.approx(j0(x), abs=1e-15)


def test_inverse_j0_rejects_out_of_range():
    with pytest.raises(UnreachableError, match="undefined"):
        inverse_j0(-0.1, J0_FIRST_ZERO)
    with pytest.raises(UnreachableError):
        inverse_j0(1.01)


@pytest.mark.parametrize("name,count", FAMILIES)
@pytest.mark.parametrize("length", [1.0, 0.37])
def test_analytic_theta_equals_integral_of_kappa(name, count, length):
    fam = mode_family(name, count)
    rng = np.random.default_rng(7)
    a = rng.normal(size=count) * 3
    for u in np.linspace(0, length, 9):
        num = quad(lambda v: float(fam.kappa(np.array(v), length, a)), 0, u, epsabs=1e-15, epsrel=1e-15, limit=200)[0]
        assert float(fam.theta(np.array(u), length, a)) == pytest.approx(num, abs=1e-12)


@pytest.mark.parametrize("name,count", FAMILIES)
def test_numpy_and_casadi_evaluations_agree(name, count):
    fam = mode_family(name, count)
    u, l = ca.SX.sym("u"), ca.SX.sym("l")
    a = ca.SX.sym("a", count)
    F = ca.Function("F", [u, l, a], [fam.kappa(u, l, a, ca), fam.theta(u, l, a, ca)])
    rng = np.random.default_rng(3)
    coeffs = rng.normal(size=count)
    for length in (1.0, 0.61):
        for uu in np.linspace(0, length, 11):
            k_ca, t_ca = (float(v) for v in F(uu, length, coeffs))
            assert abs(k_ca - float(fam.kappa(np.array(uu), length, coeffs))) <= 1e-14 * max(1, abs(k_ca))
            assert abs(t_ca - float(fam.theta(np.array(uu), length, coeffs))) <= 1e-14 * max(1, abs(t_ca))


def test_energy_matrix_is_int_kappa_squared():
    fam = mode_family("legendre", 5)
    a = np.array([0.5, -1.0, 2.0, 0.3, -0.7])
    e = quad(lambda v: float(fam.kappa(np.array(v), 0.8, a)) ** 2, 0, 0.8, epsabs=1e-15, limit=200)[0]
    assert a @ fam.energy_matrix(0.8) @ a == pytest.approx(e, rel=1e-13)


def test_paper_pair_is_eq6_on_unit_length():
    fam = mode_family("paper-pair")
    s = np.linspace(0, 1, 5)
    phi = fam.basis(s, 1.0)
    assert np.allclose(phi[0], 2 * np.pi * np.cos(2 * np.pi * s), rtol=0, atol=1e-15)
    assert np.allclose(phi[1], 2 * np.pi * np.sin(2 * np.pi * s), rtol=0, atol=1e-15)
    end = Curve((ModalPiece(fam, (1.3588, 0.8984), 1.0),)).end_frame()[0]
    assert np.allclose(end, fk_two_mode(1.3588, 0.8984), rtol=0, atol=1e-12)


def test_bad_family_arguments():
    with pytest.raises(ValueError, match="unknown mode family"):
        mode_family("chebyshev", 3)
    with pytest.raises(ValueError, match="exactly 1"):
        mode_family("paper", 3)


def test_kappas_of_several_coefficient_sets_are_each_kappa():
    fam = mode_family("fourier", 5)
    u = np.linspace(0.0, 0.7, 33)
    a, b = np.arange(1.0, 6.0), np.array([0.3, -1.0, 2.0, 0.0, 4.5])
    ka, kb = fam.kappas(u, 0.7, a, b)
    assert np.array_equal(ka, fam.kappa(u, 0.7, a)) and np.array_equal(kb, fam.kappa(u, 0.7, b))

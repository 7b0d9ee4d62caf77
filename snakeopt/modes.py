"""Mode families for modal curvature (eq 5) and the two-mode closed form (eqs 6-8).

A mode family gives, on a segment of length ``length`` with local arc length ``u`` in
``[0, length]``, the mode functions phi_i(u) and their integrals Phi_i(u) = int_0^u phi_i in closed
form, so that the relative orientation of a modal segment is

    theta(u) = sum_i a_i Phi_i(u)                       (eqs 4 and 5)

Each formula is written once against a tiny math namespace (``numpy`` or ``casadi``) and is evaluated
numerically or symbolically from the same source; the planner puts the CasADi form inside IPOPT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.special import j0

from .errors import UnreachableError

__all__ = [
    "FAMILIES",
    "ModeFamily",
    "mode_family",
    "J0_FIRST_MIN",
    "J0_FIRST_ZERO",
    "inverse_j0",
    "fk_two_mode",
    "ik_two_mode",
    "TwoModeIK",
]

#: First local minimum of J0 (first zero of J1), the upper end of the restricted inverse (eq 8).
J0_FIRST_MIN = 3.8317059702075125
#: First zero of J0, the upper end of the inverse needed by eq 23 (condition eq 22).
J0_FIRST_ZERO = 2.404825557695773


def _combine(coeffs, terms):
    """sum_i coeffs[i] * terms[i]; works for numpy arrays and CasADi expressions alike."""
    total = coeffs[0] * terms[0]
    for i in range(1, len(terms)):
        total = total + coeffs[i] * terms[i]
    return total


def _legendre(x, degree: int):
    """P_0(x) .. P_degree(x) by Bonnet's recurrence (symbolic-safe)."""
    p = [x * 0 + 1, x]
    for k in range(1, degree):
        p.append(((2 * k + 1) * x * p[k] - k * p[k - 1]) / (k + 1))
    return p[: degree + 1]


@dataclass(frozen=True)
class ModeFamily:
    """A family of ``count`` mode functions on a segment of any length (eq 5).

    Parameters
    ----------
    name : {"paper", "paper-pair", "fourier", "legendre"}
        ``"paper"`` is the single mode cos(2 pi u / l) of eq 24; ``"paper-pair"`` is eq 6 scaled to a
        segment of length l: phi_1 = (2 pi / l) cos(2 pi u / l), phi_2 = (2 pi / l) sin(2 pi u / l);
        ``"fourier"`` is 1, cos(pi u / l), sin(pi u / l), cos(2 pi u / l), ...; ``"legendre"`` is
        P_k(2 u / l - 1), k = 0 .. count - 1.
    count : int
        Number of modes N.
    """

    name: str
    count: int

    def __post_init__(self):
        if self.name not in FAMILIES:
            raise ValueError(f"unknown mode family {self.name!r}; expected one of {sorted(FAMILIES)}")
        fixed = {"paper": 1, "paper-pair": 2}
        if self.name in fixed and self.count != fixed[self.name]:
            raise ValueError(f"mode family {self.name!r} has exactly {fixed[self.name]} mode(s), got count={self.count}")
        if self.count < 1:
            raise ValueError(f"mode count must be >= 1, got {self.count}")

    # -- the basis, written once ---------------------------------------------------------------
    def basis(self, u, length, xp=np):
        """Mode functions phi_i(u), a list of ``count`` expressions (eq 5).

        ``u`` is an array (numpy) or expression (CasADi) of local arc length; ``xp`` is the math
        namespace (``numpy`` or ``casadi``).
        """
        t = u / length
        if self.name == "paper":
            return [xp.cos(2 * math.pi * t)]
        if self.name == "paper-pair":
            w = 2 * math.pi / length
            return [w * xp.cos(2 * math.pi * t), w * xp.sin(2 * math.pi * t)]
        if self.name == "fourier":
            out = [t * 0 + 1]
            k = 1
            while len(out) < self.count:
                out.append(xp.cos(k * math.pi * t))
                if len(out) < self.count:
                    out.append(xp.sin(k * math.pi * t))
                k += 1
            return out
        return _legendre(2 * t - 1, self.count - 1)

    def basis_integral(self, u, length, xp=np):
        """Closed-form integrals Phi_i(u) = int_0^u phi_i(v) dv, a list of ``count`` expressions."""
        t = u / length
        if self.name == "paper":
            return [length / (2 * math.pi) * xp.sin(2 * math.pi * t)]
        if self.name == "paper-pair":
            return [xp.sin(2 * math.pi * t), 1 - xp.cos(2 * math.pi * t)]
        if self.name == "fourier":
            out = [u]
            k = 1
            while len(out) < self.count:
                c = length / (k * math.pi)
                out.append(c * xp.sin(k * math.pi * t))
                if len(out) < self.count:
                    out.append(c * (1 - xp.cos(k * math.pi * t)))
                k += 1
            return out
        # int P_k dx = (P_{k+1} - P_{k-1}) / (2k + 1), x = 2u/l - 1, du = l/2 dx; vanishes at x = -1
        x = 2 * t - 1
        p = _legendre(x, self.count)
        out = [u]
        for k in range(1, self.count):
            out.append(length / 2 * (p[k + 1] - p[k - 1]) / (2 * k + 1))
        return out

    # -- combinations --------------------------------------------------------------------------
    def kappa(self, u, length, coeffs, xp=np):
        """Curvature sum_i a_i phi_i(u) (eq 5)."""
        return _combine(coeffs, self.basis(u, length, xp))

    def kappas(self, u, length, *coeff_sets, xp=np):
        """:meth:`kappa` of each coefficient set from one evaluation of the basis (a list)."""
        phi = self.basis(u, length, xp)
        return [_combine(c, phi) for c in coeff_sets]

    def theta(self, u, length, coeffs, xp=np):
        """Relative orientation sum_i a_i Phi_i(u) (eqs 4-5), zero at u = 0."""
        return _combine(coeffs, self.basis_integral(u, length, xp))

    def kappa_bound(self, coeffs, length) -> float:
        """Upper bound of |kappa(u)| on [0, length]: sum_i |a_i| max |phi_i| (every mode is at most
        1 in size but paper-pair's, 2 pi / l)."""
        a = float(np.sum(np.abs(np.asarray(coeffs, dtype=float))))
        return a * 2 * math.pi / length if self.name == "paper-pair" else a

    def kappa2_bound(self, coeffs, length) -> float:
        """Upper bound of |kappa''(u)| on [0, length]: sum_i |a_i| max |phi_i''|.

        Fourier and paper modes: |d^2/du^2 cos(k pi u / l)| <= (k pi / l)^2; Legendre:
        |P_k''(x)| <= P_k''(1) = (k - 1) k (k + 1) (k + 2) / 8 on [-1, 1], times (2 / l)^2.
        Used to certify the curvature bound between samples (kappa <= interpolant + K2 h^2 / 8).
        """
        a = np.abs(np.asarray(coeffs, dtype=float))
        if self.name == "paper":
            return float(a[0] * (2 * math.pi / length) ** 2)
        if self.name == "paper-pair":
            return float(np.sum(a) * (2 * math.pi / length) ** 3)
        if self.name == "fourier":
            k = np.array([(i + 1) // 2 for i in range(self.count)], dtype=float)
            return float(np.sum(a * (k * math.pi / length) ** 2))
        k = np.arange(self.count, dtype=float)
        return float(np.sum(a * (k - 1) * k * (k + 1) * (k + 2) / 8 * (2 / length) ** 2))

    def energy_matrix(self, length) -> np.ndarray:
        """Gram matrix M with int_0^l kappa^2 du = a^T M a, array shape (count, count).

        Computed by Gauss-Legendre quadrature exact for these trigonometric/polynomial products.
        """
        xi, w = np.polynomial.legendre.leggauss(max(2 * self.count + 8, 24))
        u = (xi + 1) * length / 2
        B = np.array([np.broadcast_to(b, u.shape) for b in self.basis(u, length)])
        return (B * (w * length / 2)) @ B.T


FAMILIES = ("paper", "paper-pair", "fourier", "legendre")


def mode_family(name: str, count: int | None = None) -> ModeFamily:
    """Build a :class:`ModeFamily`; ``count`` defaults to the family's natural size (1, 2 or 6)."""
    if count is None:
        count = {"paper": 1, "paper-pair": 2}.get(name, 6)
    return ModeFamily(name, int(count))


# -- the restricted inverse of J0 and the two-mode closed form (eqs 7, 8, 23) --------------------

def inverse_j0(r: float, upper: float = J0_FIRST_MIN) -> float:
    """Restricted inverse of the Bessel function J0 on (0, upper) (eq 8; eq 23 uses upper = 2.4048).

    Parameters
    ----------
    r : float
        Value of J0, in [J0(upper), 1].
    upper : float
        End of the monotone branch: :data:`J0_FIRST_MIN` (default, eq 8) or :data:`J0_FIRST_ZERO`
        (eq 23).

    Returns
    -------
    float
        The unique x in [0, upper] with J0(x) = r, to about 1e-15.

    Raises
    ------
    UnreachableError
        If r is outside the range of J0 on that branch.
    """
    r = float(r)
    lo_val = float(j0(upper))
    if not (lo_val <= r <= 1.0) or math.isnan(r):
        raise UnreachableError(
            f"J0^-1({r:.6g}) is undefined on (0, {upper:.4f}): the argument must lie in [{lo_val:.4f}, 1]"
        )
    if r == 1.0:
        return 0.0
    if r == lo_val:
        return upper
    x = brentq(lambda v: j0(v) - r, 0.0, upper, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    # one Newton polish step: d/dx J0 = -J1
    from scipy.special import j1

    d = -j1(x)
    if d != 0:
        x = x - (j0(x) - r) / d
    return float(min(max(x, 0.0), upper))


def fk_two_mode(a1: float, a2: float) -> np.ndarray:
    """End-effector position of the two-mode manipulator of eq 6 (closed form, eq 7).

    Parameters
    ----------
    a1, a2 : float
        Modal participation factors of phi_1 = 2 pi cos 2 pi s and phi_2 = 2 pi sin 2 pi s.

    Returns
    -------
    ndarray, shape (2,)
        (x_ee, y_ee) = J0(sqrt(a1^2 + a2^2)) (sin a2, cos a2).
    """
    r = float(j0(math.hypot(a1, a2)))
    return np.array([math.sin(a2) * r, math.cos(a2) * r])


@dataclass(frozen=True)
class TwoModeIK:
    """Result of :func:`ik_two_mode`: the two participation factors."""

    a1: float
    a2: float

    def __iter__(self):
        return iter((self.a1, self.a2))


def ik_two_mode(x: float, y: float, branch: int = +1) -> TwoModeIK:
    """Inverse kinematics of the two-mode manipulator (eq 8).

    Parameters
    ----------
    x, y : float
        Target end-effector position (x_ee, y_ee) in units of the manipulator length.
    branch : {+1, -1}
        Sign of a1 in eq 8.b.

    Returns
    -------
    TwoModeIK
        ``a2 = atan2(x, y)`` (eq 8.a), ``a1 = branch * sqrt(J0^-1(r)^2 - a2^2)`` (eq 8.b).

    Raises
    ------
    UnreachableError
        If the radius exceeds 1, or J0^-1(r) < |atan2(x, y)| so that a1 would be imaginary.
    """
    if branch not in (1, -1):
        raise ValueError(f"branch must be +1 or -1, got {branch!r}")
    x, y = float(x), float(y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UnreachableError(f"target ({x}, {y}) is not finite")
    r = math.hypot(x, y)
    if r > 1.0:
        raise UnreachableError(
            f"target ({x:.6g}, {y:.6g}) is at radius {r:.6g} > 1: beyond the manipulator's length"
        )
    a2 = math.atan2(x, y)  # eq 8.a
    big = inverse_j0(r)
    if big < abs(a2):
        raise UnreachableError(
            f"target ({x:.6g}, {y:.6g}) is unreachable by the two-mode form: "
            f"J0^-1(r={r:.6g}) = {big:.6g} < |atan2(x, y)| = {abs(a2):.6g}, so a1 would be imaginary"
        )
    a1 = branch * math.sqrt(big * big - a2 * a2)  # eq 8.b
    return TwoModeIK(a1, a2)

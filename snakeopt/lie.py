"""Rigid motions of a spatial backbone: se(3) twists, the SE(3) exponential and a Magnus step.

A spatial backbone carries a frame g(s) = (R(s), x(s)), R = [n1 n2 t], that moves along the arc
length as g' = g xi^ with the body twist xi = (omega, v): omega = (kappa1, kappa2, 0) is the
curvature of an untwisted (parallel-transport) backbone and v = (0, 0, 1) says x' = t. Every
formula here is written once over *components* (scalars, numpy arrays of any shape, or CasADi
expressions), so the planner's NLP and the numeric curve integrate with the same source, the way
:func:`snakeopt.pose.frame_to_world` serves the planar case.

Representation: a vector is a tuple of 3 components, a twist a tuple of 6 (omega then v), a
rotation a tuple of 3 rows of 3 components, a pose a pair (rotation, position).

The Magnus step (:func:`magnus_step`) integrates g' = g xi^(s) over one panel of length h. For the
left-invariant form Y' = A(s) Y the sixth-order method of Blanes, Casas and Ros (2000) with the
three Gauss-Legendre nodes c = 1/2 - sqrt(15)/10, 1/2, 1/2 + sqrt(15)/10 reads

    a1 = h A2,  a2 = sqrt(15) h / 3 (A3 - A1),  a3 = 10 h / 3 (A3 - 2 A2 + A1),
    C1 = [a1, a2],  C2 = -[a1, 2 a3 + C1] / 60,
    Omega = a1 + a3 / 12 + [-20 a1 - a3 + C1, a2 + C2] / 240,   Y(h) = exp(Omega) Y(0).

The backbone's form is right-invariant: with Y = g^-1, Y' = -xi^ Y, so A = -xi^ and
g(h) = g(0) exp(-Omega(-xi)). Terms of Omega with an even number of twists (one bracket) change
sign under xi -> -xi, the others do not, and the step is Omega's terms with those signs.
The fourth-order method (two nodes, :func:`magnus_step` with ``order=4``) is its first bracket:
Omega = h (A1 + A2) / 2 - sqrt(3) h^2 [A1, A2] / 12.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cross", "dot", "bracket", "exp_twist", "compose", "act", "magnus_step", "GAUSS3", "GAUSS2",
           "rotation_matrix", "identity_pose"]

#: Gauss-Legendre nodes on [0, 1]: the sixth-order step's three, the fourth-order step's two.
GAUSS3 = (0.5 - math.sqrt(15) / 10, 0.5, 0.5 + math.sqrt(15) / 10)
GAUSS2 = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)

#: Below this |omega|^2 h^2 the exponential's coefficients are their Taylor series (no 0/0).
_SERIES_BELOW = 1e-2


def _where(cond, a, b, xp):
    return np.where(cond, a, b) if xp is np else xp.if_else(cond, a, b)


def cross(a, b):
    """a x b of two 3-vectors (tuples of components)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    """a . b of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _lin(*terms):
    """sum of c * twist over (c, twist) pairs, a twist."""
    return tuple(sum(c * t[i] for c, t in terms) for i in range(6))


def bracket(p, q):
    """The Lie bracket [p^, q^] of se(3) as a twist: (w_p x w_q, w_p x v_q - w_q x v_p)."""
    wp, vp, wq, vq = p[:3], p[3:], q[:3], q[3:]
    w = cross(wp, wq)
    a, b = cross(wp, vq), cross(wq, vp)
    return w + (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _coefficients(t, xp):
    """A = sin th / th, B = (1 - cos th) / th^2, C = (th - sin th) / th^3 of t = th^2.

    Taylor series to t^4 below :data:`_SERIES_BELOW` (truncation below 1e-19 there); the exact
    forms elsewhere, evaluated at a safe argument so neither branch divides by zero (a CasADi
    ``if_else`` evaluates both).
    """
    small = t < _SERIES_BELOW
    ts = _where(small, 1.0, t, xp)
    th = xp.sqrt(ts)
    s, c = xp.sin(th), xp.cos(th)
    A = _where(small, 1 - t / 6 + t**2 / 120 - t**3 / 5040 + t**4 / 362880, s / th, xp)
    B = _where(small, 0.5 - t / 24 + t**2 / 720 - t**3 / 40320 + t**4 / 3628800, (1 - c) / ts, xp)
    C = _where(small, 1 / 6 - t / 120 + t**2 / 5040 - t**3 / 362880 + t**4 / 39916800, (th - s) / (ts * th), xp)
    return A, B, C


def exp_twist(xi, xp=np):
    """The SE(3) exponential of a twist: (R, p) with R = I + A w^ + B w^2, p = (I + B w^ + C w^2) v.

    Parameters
    ----------
    xi : tuple of 6 components
        (omega, v); each component a scalar, an array (all of one shape) or a CasADi expression.
    xp : module
        numpy or casadi.

    Returns
    -------
    pose : (rotation, position)
        Rotation as 3 rows of 3 components, position 3 components (the shape of the inputs).
    """
    w, v = xi[:3], xi[3:]
    A, B, C = _coefficients(dot(w, w), xp)
    wv, ww = cross(w, v), cross(w, cross(w, v))
    p = tuple(v[i] + B * wv[i] + C * ww[i] for i in range(3))
    # w^ rows and w^2 = w w^T - |w|^2 I
    t = dot(w, w)
    hat = ((0 * w[0], -w[2], w[1]), (w[2], 0 * w[0], -w[0]), (-w[1], w[0], 0 * w[0]))
    R = tuple(tuple((1.0 if i == j else 0.0) + A * hat[i][j] + B * (w[i] * w[j] - (t if i == j else 0 * t))
                    for j in range(3)) for i in range(3))
    return R, p


def compose(g1, g2):
    """g1 g2 of two poses: (R1 R2, x1 + R1 x2)."""
    R1, x1 = g1
    R2, x2 = g2
    R = tuple(tuple(R1[i][0] * R2[0][j] + R1[i][1] * R2[1][j] + R1[i][2] * R2[2][j] for j in range(3))
              for i in range(3))
    return R, act(g1, x2)


def act(g, y):
    """g applied to a point y: x + R y."""
    R, x = g
    return tuple(x[i] + R[i][0] * y[0] + R[i][1] * y[1] + R[i][2] * y[2] for i in range(3))


def magnus_step(twists, h, order=6):
    """The twist Omega of one panel: g(s + h) = g(s) exp(Omega^) for g' = g xi^ (see the module notes).

    Parameters
    ----------
    twists : sequence of twists
        xi at the panel's Gauss nodes: three (:data:`GAUSS3`) for ``order=6``, two for ``order=4``.
    h : component
        The panel's length.

    Returns
    -------
    tuple of 6 components
    """
    if order == 4:
        A1, A2 = (tuple(-c for c in x) for x in twists)
        omega = _lin((h / 2, A1), (h / 2, A2), (-math.sqrt(3) * h * h / 12, bracket(A1, A2)))
        return tuple(-c for c in omega)
    if order != 6:
        raise ValueError(f"order must be 4 or 6, got {order}")
    A1, A2, A3 = (tuple(-c for c in x) for x in twists)
    r15 = math.sqrt(15)
    a1 = _lin((h, A2))
    a2 = _lin((r15 * h / 3, A3), (-r15 * h / 3, A1))
    a3 = _lin((10 * h / 3, A3), (-20 * h / 3, A2), (10 * h / 3, A1))
    C1 = bracket(a1, a2)
    C2 = _lin((-1 / 60, bracket(a1, _lin((2, a3), (1, C1)))))
    omega = _lin((1, a1), (1 / 12, a3), (1 / 240, bracket(_lin((-20, a1), (-1, a3), (1, C1)), _lin((1, a2), (1, C2)))))
    return tuple(-c for c in omega)


def identity_pose(like=0.0):
    """The identity pose, components broadcast like ``like``."""
    z = 0 * like
    return tuple(tuple(z + (1.0 if i == j else 0.0) for j in range(3)) for i in range(3)), (z, z, z)


def rotation_matrix(g):
    """The rotation of a numeric pose as an array, shape (..., 3, 3)."""
    R = g[0]
    return np.stack([np.stack([np.asarray(R[i][j], dtype=float) for j in range(3)], axis=-1) for i in range(3)],
                    axis=-2)

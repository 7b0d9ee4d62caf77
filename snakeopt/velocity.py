"""Velocity kinematics of the moving manipulator (section 2.2, eqs 13-18).

Velocities are per unit of insertion depth d (the schedule fixes time); on the way back out (phase
``return``, :mod:`snakeopt.approach`) per unit of the maneuver's progress, which grows while the depth
falls, so they are the way in's negated. Every curvature discontinuity s_i -- segment boundaries and
the arc/line junctions inside tunnels, which travel with the wave -- moves with the material,
s_i = L - d + const, so ds_i/dd = -1, except s_0 = 0 (the base) and the tip s_n = L.

Truncated eq 18. Writing theta(s) = sum_i int_{s_{i-1}}^{min(s, s_i)} kappa_i and differentiating
with Leibniz's rule, the boundary terms of consecutive segments pair up into jumps, and the segment
that contains s contributes its integral only up to s:

    d theta/dd (s) = sum_{i: s_{i-1} < s} int_{s_{i-1}}^{min(s, s_i)} d kappa_i/dd dsigma
                   + sum_{i >= 1: s_i < s} (ds_i/dd) j(s_i),    j(s_i) = kappa_i(s_i^-) - kappa_{i+1}(s_i^+)

(the printed eq 18 integrates every segment over its whole length). For a modal segment
kappa_i(sigma, d) = K(sigma - s_{i-1}(d); a(d), l(d)), so with u = s - s_{i-1}

    int_{s_{i-1}}^{s} d kappa_i/dd = -(ds_{i-1}/dd) (K(u) - K(0)) + Phi(u) . da/dd + (dl/dd) dTheta/dl(u)

and a constant-curvature piece contributes nothing. Then eq 17 in real form:
v(s) = int_0^s (d theta/dd) (cos theta, -sin theta) dsigma.

For the bending objective da/dd is the sensitivity of the IPOPT optimum (KKT conditions
differentiated, :meth:`ExteriorNLP.sensitivity`); it satisfies eqs 15-16. For the smooth objective the
shape also depends on the previous step, so da/dd is the rate of the planner's own coefficient
sequence (central differences), projected to the nearest rate that satisfies eqs 15-16.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from .curve import ArcPiece, _cumulative_quadrature
from .solution import require_curves

__all__ = ["add_velocities", "frame_velocity", "theta_rate", "exterior_rates"]

_FUNCS = {}


def _family_functions(family):
    """CasADi functions of one family, from its own definitions: K, Theta, dTheta/dl and Phi."""
    if family not in _FUNCS:
        u, l = ca.SX.sym("u"), ca.SX.sym("l")
        a = ca.SX.sym("a", family.count)
        th = family.theta(u, l, a, ca)
        phi = ca.vertcat(*family.basis_integral(u, l, ca))
        _FUNCS[family] = ca.Function("modal", [u, l, a], [family.kappa(u, l, a, ca), th, ca.jacobian(th, l), phi])
    return _FUNCS[family]


def exterior_rates(frame, neighbours=None):
    """da/dd for every exterior segment of a frame: dict piece index -> (rate, dl/dd, ds_start/dd).

    The planner stores each solved segment's rates in ``frame.rates`` (:class:`SegmentRate`, problem
    units): the KKT sensitivity where the optimum is a function of depth alone. Where it is not
    (the smooth objective's base and tip: ``coeffs`` None), the rate is that of the frames' own
    coefficients, central differences over ``neighbours`` = (previous frame, next frame), projected
    to the nearest rate that keeps eqs 15-16 (the end frame fixed).
    """
    out = {}
    for r in frame.rates:
        rate = r.coeffs if r.coeffs is not None else _smooth_rate(frame, r, neighbours)
        out[r.piece] = (rate, r.length, r.start)
    return out


def _smooth_rate(frame, r, neighbours):
    """The rate of the planner's coefficients of piece ``r.piece`` (central differences over the
    neighbouring frames that have the same segment), projected onto eqs 15-16 with ``r``'s Jacobians."""
    a = np.array(frame.curve.pieces[r.piece].coeffs)
    prev, nxt = neighbours if neighbours is not None else (None, None)

    def coeffs(f):
        for q in f.rates:
            if q.piece == r.piece and q.role == r.role and len(f.curve.pieces[q.piece].coeffs) == a.size:
                return np.array(f.curve.pieces[q.piece].coeffs), f.depth
        return None

    pts = [c for c in (coeffs(prev) if prev else None, (a, frame.depth), coeffs(nxt) if nxt else None) if c]
    if len(pts) < 2:
        rate = np.zeros_like(a)
    else:
        (a0, d0), (a1, d1) = pts[0], pts[-1]
        rate = (a1 - a0) / (d1 - d0)
    if r.end_jacobian is not None:  # the nearest rate keeping eqs 15-16
        resid = r.end_jacobian @ rate + r.end_offset
        rate = rate - np.linalg.lstsq(r.end_jacobian, resid, rcond=None)[0]
    return rate


def theta_rate(frame, rates):
    """d theta/dd as a function of arc length (truncated eq 18); returns (callable, breaks).

    The callable takes an array of s in [0, L] (physical units).
    """
    curve = frame.curve
    br = curve.breaks
    n = len(curve.pieces)
    # per piece: cumulative contribution at its start (integrals of earlier pieces + jumps)
    at_start = np.zeros(n)
    total = 0.0
    for j, piece in enumerate(curve.pieces):
        if j > 0:
            prev = curve.pieces[j - 1]
            jump = float(prev.kappa(np.array([prev.length]))[0]) - float(piece.kappa(np.array([0.0]))[0])
            total += -1.0 * jump  # ds_j/dd = -1 at every internal break
        at_start[j] = total
        total += float(_piece_rate(piece, j, np.array([piece.length]), rates)[0])

    def f(s):
        s = np.asarray(s, dtype=float)
        idx = np.clip(np.searchsorted(br, s, side="right") - 1, 0, n - 1)
        out = np.empty(s.shape)
        for j in np.unique(idx):
            m = idx == j
            out[m] = at_start[j] + _piece_rate(curve.pieces[j], j, s[m] - br[j], rates)
        return out

    return f, br


def _piece_rate(piece, j, u, rates):
    """int over the piece from its start to u of d kappa/dd (see the module docstring)."""
    if isinstance(piece, ArcPiece):
        return np.zeros(np.shape(u))
    k0 = float(piece.kappa(np.array([0.0]))[0])
    if j in rates:  # a solved exterior segment: a(d), l(d), s_start(d)
        rate, dl, ds0 = rates[j]
        F = _family_functions(piece.family)
        K, _, dth_dl, phi = (np.array(v) for v in F(np.atleast_1d(u)[None, :], piece.span, np.array(piece.coeffs)))
        return (-ds0 * (K.ravel() - k0) + (rate @ phi.reshape(len(rate), -1)) + dl * dth_dl.ravel())
    # a travelling wave of fixed modal shape (a connector the tip follows): ds_start/dd = -1
    return piece.kappa(u) - k0


def frame_velocity(frame, rates, s=None):
    """Velocities (vx1, vx2) at arc lengths ``s`` (physical, default the frame's samples), eq 17."""
    curve = frame.curve
    L = curve.length
    if s is None:
        s = frame.s * L
    w, br = theta_rate(frame, rates)
    s = np.asarray(s, dtype=float)
    out = np.zeros((s.size, 2))
    start = np.zeros(2)
    for j in range(len(curve.pieces)):
        a, b = br[j], br[j + 1]
        m = (s > a) & (s <= b) if j > 0 else (s >= a) & (s <= b)

        def integrand(v, a=a):
            sig = a + v
            th = curve.theta(sig)
            return w(sig) * np.stack([np.cos(th), -np.sin(th)])

        uq = np.append(s[m] - a, b - a)
        vals = _cumulative_quadrature(integrand, uq, b - a).T
        out[m] = start + vals[:-1]
        start = start + vals[-1]
    return out[:, 0], out[:, 1]


def add_velocities(problem, solution, solver=None, progress=None):
    """Solution with ``vx1``, ``vx2`` and ``boundary_rates`` in every frame (eqs 13-18).

    Velocities are per unit insertion depth at the frame's sampled s; ``boundary_rates`` are
    ds_i/dd of the normalized boundaries s_0 .. s_n. ``progress(k, n)`` is called after every frame.
    """
    from .errors import expect_arguments

    expect_arguments("add_velocities", problem, solution)
    frames = list(solution.frames)
    require_curves("add_velocities", frames)
    out = []
    L = problem.length
    # the way back out (phase "return") is the way in reversed: its velocities are the way in's,
    # negated (per unit of the maneuver's progress; snakeopt.approach)
    way_in = [f for f in frames if f.phase != "return"]
    for k, f in enumerate(way_in):
        nb = (way_in[k - 1] if k > 0 else None, way_in[k + 1] if k + 1 < len(way_in) else None)
        rates = exterior_rates(f, nb)
        vx1, vx2 = frame_velocity(f, rates)
        br = np.array([0.0] + [-1.0 / L] * (len(f.segments) - 1) + [0.0])  # normalized ds_i/dd
        out.append(replace(f, vx1=vx1, vx2=vx2, boundary_rates=br))
        if progress is not None:
            progress(k + 1, len(frames))
    for j, f in enumerate(frames[len(way_in):]):
        src = out[len(way_in) - 2 - j]
        out.append(replace(f, vx1=-src.vx1, vx2=-src.vx2, boundary_rates=-src.boundary_rates))
        if progress is not None:
            progress(len(out), len(frames))
    return solution.with_frames(out)


"""Backbone-curve kinematics: theta(s) and x(s) from a curvature function (eqs 3, 4, 9).

A :class:`Curve` is a chain of pieces on consecutive arc-length intervals. Each piece knows its
curvature and its relative orientation theta(u) - theta(0) (analytically for arcs and modal pieces,
by Gauss-Legendre quadrature for an arbitrary smooth callable). Orientation is continuous across
pieces (the backbone is C1, section 2.1); curvature may jump at the breakpoints (eq 10).

Positions follow eq 3 with the paper's convention, theta clockwise from the x2 axis:
x1(s) = int sin theta, x2(s) = int cos theta. Arcs and lines use their closed form; other pieces are
integrated by composite Gauss-Legendre quadrature that never straddles a breakpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .modes import ModeFamily

__all__ = ["ArcPiece", "ModalPiece", "FunctionPiece", "Curve", "arc_displacement", "kappa_peaks", "KappaReport",
           "clip_chain"]

_XI, _W = np.polynomial.legendre.leggauss(12)
#: Panels shorter than 1/256 of a piece need far fewer nodes for the same 1e-14 accuracy.
_XI_SHORT, _W_SHORT = np.polynomial.legendre.leggauss(5)
#: Largest quadrature panel, as a fraction of a piece; with 12 nodes per panel this keeps the
#: quadrature error below 1e-14 for the curvatures (|kappa| l <= ~100) a manipulator can hold.
_MAX_PANEL = 1.0 / 64


def arc_displacement(u, theta0, kappa):
    """Displacement along a circular arc or line (closed form of eq 3 for constant curvature).

    Parameters
    ----------
    u : array_like, shape (m,)
        Arc length travelled from the start.
    theta0 : float
        Heading at the start (clockwise from +x2).
    kappa : float
        Signed curvature (positive bends clockwise).

    Returns
    -------
    ndarray, shape (m, 2)
        (x1, x2) displacement; uses u * sinc form, exact for kappa -> 0.
    """
    u = np.asarray(u, dtype=float)
    half = 0.5 * kappa * u
    mid = theta0 + half
    chord = u * np.sinc(half / math.pi)
    return np.stack([chord * np.sin(mid), chord * np.cos(mid)], axis=-1)


def clip_chain(pieces, a, b, tol=0.0):
    """The part between arc lengths a < b of a chain of (length, curvature) pieces (a tunnel's
    lines and arcs), as (length, curvature) pairs; parts of at most ``tol`` are left out."""
    out, pos = [], 0.0
    for length, k in pieces:
        lo, hi = max(a, pos), min(b, pos + length)
        part = length if lo <= pos and hi >= pos + length else hi - lo  # a whole piece keeps its own length
        if part > tol:
            out.append((part, k))
        pos += length
    return tuple(out)


@dataclass(frozen=True)
class ArcPiece:
    """Constant curvature ``curvature`` over ``length`` (a line when curvature is 0)."""

    length: float
    curvature: float = 0.0

    def kappa(self, u):
        return np.full(np.shape(u), float(self.curvature))

    def theta(self, u):
        return self.curvature * np.asarray(u, dtype=float)

    def displacement(self, u, theta0):
        return arc_displacement(u, theta0, self.curvature)


@dataclass(frozen=True)
class ModalPiece:
    """Modal curvature (eq 5) on a segment of length ``span``, used on the window [start, start+length].

    A whole exterior segment has ``start = 0`` and ``length = span``; a travelling-wave copy of part
    of a modal connector carries the window of the connector that the manipulator occupies.
    """

    family: ModeFamily
    coeffs: tuple
    span: float
    start: float = 0.0
    length: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))
        if self.length is None:
            object.__setattr__(self, "length", float(self.span - self.start))

    def kappa(self, u):
        return self.family.kappa(self.start + np.asarray(u, dtype=float), self.span, self.coeffs)

    def theta(self, u):
        f = self.family
        th = f.theta(self.start + np.asarray(u, dtype=float), self.span, self.coeffs)
        return th - f.theta(np.float64(self.start), self.span, self.coeffs)

    displacement = None


@dataclass(frozen=True)
class FunctionPiece:
    """Curvature given by a smooth callable ``kappa_fn(u)`` on [0, length]; theta by quadrature."""

    kappa_fn: object
    length: float

    def kappa(self, u):
        return np.asarray(self.kappa_fn(np.asarray(u, dtype=float)), dtype=float) * np.ones(np.shape(u))

    def theta(self, u):
        u = np.asarray(u, dtype=float)
        flat = u.reshape(-1)
        out = np.zeros_like(flat)
        nz = flat > 0
        if np.any(nz):
            out[nz] = _cumulative_quadrature(self.kappa, flat[nz], self.length)
        return out.reshape(u.shape)

    displacement = None


def _cumulative_quadrature(f, u, length):
    """int_0^{u_k} f for every u_k in [0, length] by composite Gauss-Legendre.

    ``f`` maps a flat array of nodes to an array of shape (..., nodes); the integrals are returned
    with shape (..., len(u)). Panels end at every u_k and are at most ``length * _MAX_PANEL`` long.
    """
    order = np.argsort(u, kind="stable")
    us = u[order]
    top = us[-1]
    regular = np.linspace(0.0, length, int(1 / _MAX_PANEL) + 1)
    grid = np.unique(np.concatenate(([0.0], us, regular[regular < top])))
    if grid.size < 2:  # every query at u = 0
        probe = np.asarray(f(np.zeros(1)))
        return np.zeros(probe.shape[:-1] + (u.size,))
    a, b = grid[:-1], grid[1:]
    half = 0.5 * (b - a)
    mid = 0.5 * (a + b)
    short = half <= length / 512
    panel = None
    for sel, xi, w in ((short, _XI_SHORT, _W_SHORT), (~short, _XI, _W)):
        if not np.any(sel):
            continue
        nodes = mid[sel, None] + half[sel, None] * xi[None, :]
        vals = np.asarray(f(nodes.reshape(-1)))
        vals = vals.reshape(vals.shape[:-1] + nodes.shape)
        part = (vals @ w) * half[sel]
        if panel is None:
            panel = np.zeros(part.shape[:-1] + (half.size,))
        panel[..., sel] = part
    cum = np.concatenate((np.zeros(panel.shape[:-1] + (1,)), np.cumsum(panel, axis=-1)), axis=-1)
    res = cum[..., np.searchsorted(grid, us)]
    out = np.empty_like(res)
    out[..., order] = res
    return out


@dataclass(frozen=True)
class Curve:
    """A planar backbone curve: pieces on consecutive arc-length intervals from ``origin``.

    Parameters
    ----------
    pieces : tuple of ArcPiece, ModalPiece or FunctionPiece
        In order along the curve; their lengths define the breakpoints.
    origin : array_like, shape (2,)
        Position of s = 0.
    heading : float
        theta(0), clockwise from the +x2 axis.

    Attributes
    ----------
    breaks : ndarray, shape (n_pieces + 1,)
        Arc length at the start of each piece and at the end.
    """

    pieces: tuple
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = 0.0
    breaks: np.ndarray = field(init=False, repr=False)
    _theta_start: np.ndarray = field(init=False, repr=False)
    _pos_start: np.ndarray = field(init=False, repr=False)
    _grids: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        pieces = tuple(self.pieces)
        object.__setattr__(self, "pieces", pieces)
        object.__setattr__(self, "origin", np.asarray(self.origin, dtype=float).reshape(2))
        lengths = np.array([p.length for p in pieces], dtype=float)
        object.__setattr__(self, "breaks", np.concatenate(([0.0], np.cumsum(lengths))))
        th = [float(self.heading)]
        for p in pieces:
            th.append(th[-1] + float(p.theta(np.array([p.length]))[0]))
        object.__setattr__(self, "_theta_start", np.array(th))
        object.__setattr__(self, "_pos_start", None)  # filled by the first position query
        object.__setattr__(self, "_grids", {})  # per modal piece: its displacement at the regular grid

    def _starts(self):
        if self._pos_start is None:
            self.position(np.zeros(0))
        return self._pos_start

    # -- queries -------------------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Total arc length."""
        return float(self.breaks[-1])

    def _locate(self, s):
        s = np.asarray(s, dtype=float)
        idx = np.searchsorted(self.breaks, s, side="right") - 1
        return s, np.clip(idx, 0, len(self.pieces) - 1)

    def theta(self, s) -> np.ndarray:
        """Orientation theta(s) (eq 4), array of the shape of ``s``."""
        s, idx = self._locate(s)
        out = np.empty(s.shape)
        for j in np.unique(idx):
            m = idx == j
            out[m] = self._theta_start[j] + self.pieces[j].theta(s[m] - self.breaks[j])
        return out

    def kappa(self, s) -> np.ndarray:
        """Curvature kappa(s) (eq 10); at a breakpoint, the value of the piece that starts there."""
        s, idx = self._locate(s)
        out = np.empty(s.shape)
        for j in np.unique(idx):
            m = idx == j
            out[m] = self.pieces[j].kappa(s[m] - self.breaks[j])
        return out

    def position(self, s) -> np.ndarray:
        """Position x(s) = origin + int_0^s (sin theta, cos theta) (eq 3), array shape (*s.shape, 2)."""
        s, idx = self._locate(s)
        flat, fidx = s.reshape(-1), idx.reshape(-1)
        out = np.empty((flat.size, 2))
        starts = self._pos_start
        build = starts is None
        if build:
            starts = [self.origin.copy()]
        for j, piece in enumerate(self.pieces):
            m = fidx == j
            if not build and not np.any(m):
                continue
            u = flat[m] - self.breaks[j]
            if build:  # the piece's end is integrated in the same pass as the queries
                disp = self._displacement(j, np.append(u, piece.length))
                out[m] = starts[j] + disp[:-1]
                starts.append(starts[j] + disp[-1])
            else:
                out[m] = starts[j] + self._displacement(j, u)
        if build:
            object.__setattr__(self, "_pos_start", np.array(starts))
        return out.reshape(s.shape + (2,))

    def frame(self, s: float):
        """Pose at one arc length: (position shape (2,), theta)."""
        return self.position(np.array([s]))[0], float(self.theta(np.array([s]))[0])

    def end_frame(self):
        """Pose at the end of the curve: (position shape (2,), theta)."""
        return self._starts()[-1].copy(), float(self._theta_start[-1])

    # -- quadrature ----------------------------------------------------------------------------
    def _displacement(self, j, u):
        """int_0^u (sin theta, cos theta) over piece ``j``, shape (len(u), 2).

        A modal piece's integral is kept at its regular grid (panels of ``length * _MAX_PANEL``, the
        panels of :func:`_cumulative_quadrature`) the first time it is asked for; a query then adds
        one 12-node Gauss-Legendre panel from the grid point below it, so the many small queries of
        the clearance bisection cost their own size, not the whole piece.
        """
        piece, theta0 = self.pieces[j], self._theta_start[j]
        u = np.asarray(u, dtype=float)
        if piece.displacement is not None or u.size == 0:
            return self._piece_displacement(piece, u, theta0)
        grid = self._grids.get(j)
        if grid is None:
            g = np.linspace(0.0, piece.length, int(round(1 / _MAX_PANEL)) + 1)
            grid = (g, self._piece_displacement(piece, g, theta0))
            self._grids[j] = grid
        g, cum = grid
        k = np.clip(np.searchsorted(g, u, side="right") - 1, 0, g.size - 2)
        half = 0.5 * (u - g[k])
        nodes = (g[k] + half)[:, None] + half[:, None] * _XI[None, :]
        th = theta0 + piece.theta(nodes.reshape(-1)).reshape(nodes.shape)
        return cum[k] + np.stack([(np.sin(th) @ _W) * half, (np.cos(th) @ _W) * half], axis=1)

    @staticmethod
    def _piece_displacement(piece, u, theta0):
        u = np.asarray(u, dtype=float)
        if piece.displacement is not None:
            return piece.displacement(u, theta0)
        if u.size == 0:
            return np.zeros((0, 2))
        def integrand(v):
            th = theta0 + piece.theta(v)
            return np.stack([np.sin(th), np.cos(th)])

        return _cumulative_quadrature(integrand, u, piece.length).T


@dataclass(frozen=True)
class KappaReport:
    """Certified largest |kappa| of a piece: ``upper`` bound, the sampled maximum ``worst`` at
    ``worst_u`` and the local maxima ``peaks`` (u, |kappa|) above the threshold asked for."""

    upper: float
    worst_u: float
    worst: float
    peaks: tuple


def kappa_peaks(piece, threshold=math.inf, tol=1e-9, n0=64, max_depth=60) -> KappaReport:
    """Certified max |kappa| of one piece on [0, piece.length] (branch and bound).

    With |kappa''| <= K2 (:meth:`ModeFamily.kappa2_bound`), |kappa| on a stretch of length h is at
    most the larger end value plus K2 h^2 / 8. Stretches whose bound exceeds
    ``max(best, threshold) * (1 + tol)`` are bisected, so on return ``upper`` is within a relative
    ``tol`` of the true maximum, or some sample already exceeds ``threshold * (1 + tol)``. Local
    maxima of the samples above ``threshold * (1 - 1e-3)`` are returned in ``peaks``.
    """
    L = float(piece.length)
    if isinstance(piece, ArcPiece) or L <= 0:
        k = abs(float(piece.curvature)) if isinstance(piece, ArcPiece) else 0.0
        return KappaReport(k, 0.0, k, ())
    if isinstance(piece, ModalPiece):
        K2 = piece.family.kappa2_bound(piece.coeffs, piece.span)
    else:
        raise TypeError(f"kappa_peaks needs an ArcPiece or ModalPiece, got {type(piece).__name__}")
    u = np.linspace(0.0, L, n0 + 1)
    k = np.abs(piece.kappa(u))
    seen_u, seen_k = [u], [k]
    a, b, ka, kb = u[:-1], u[1:], k[:-1], k[1:]
    best = float(np.max(k))
    upper = best
    for _ in range(max_depth):
        ub = np.maximum(ka, kb) + 0.125 * K2 * (b - a) ** 2
        need = ub > (max(best, threshold) if math.isfinite(threshold) else best) * (1 + tol)
        if np.any(~need):
            upper = max(upper, float(np.max(ub[~need])))
        if not np.any(need) or best > threshold * (1 + tol):
            upper = max(upper, float(np.max(ub[need]))) if np.any(need) else upper
            break
        a, b, ka, kb = a[need], b[need], ka[need], kb[need]
        m = 0.5 * (a + b)
        km = np.abs(piece.kappa(m))
        seen_u.append(m)
        seen_k.append(km)
        best = max(best, float(np.max(km)))
        a, b = np.concatenate([a, m]), np.concatenate([m, b])
        ka, kb = np.concatenate([ka, km]), np.concatenate([km, kb])
    else:
        upper = max(upper, float(np.max(np.maximum(ka, kb) + 0.125 * K2 * (b - a) ** 2)))
    U, Kv = np.concatenate(seen_u), np.concatenate(seen_k)
    o = np.argsort(U, kind="stable")
    U, Kv = U[o], Kv[o]
    i = int(np.argmax(Kv))
    peaks = ()
    if math.isfinite(threshold):
        hi = np.r_[True, Kv[1:] >= Kv[:-1]] & np.r_[Kv[:-1] > Kv[1:], True]
        peaks = tuple((float(U[j]), float(Kv[j])) for j in np.flatnonzero(hi & (Kv > threshold * (1 - 1e-3))))
    return KappaReport(max(upper, best), float(U[i]), float(Kv[i]), peaks)

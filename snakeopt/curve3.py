"""Spatial backbone kinematics: the frame R(s) = [n1 n2 t] and x(s) of an untwisted backbone.

The backbone is parallel-transported: R' = R [kappa1, kappa2, 0]^ (no rotation about the tangent)
and x' = t, i.e. the frame g = (R, x) moves as g' = g xi^ with the body twist
xi = (kappa1, kappa2, 0, 0, 0, 1) (:mod:`snakeopt.lie`). The tangent turns as
t' = kappa2 n1 - kappa1 n2, so the curve bends toward the direction

    d = cos(phi) n1 + sin(phi) n2   with   kappa1 = -kappa sin(phi),  kappa2 = kappa cos(phi),

phi the *bending direction*, an angle about the tangent measured from n1 toward n2.

Pieces
------
:class:`HelixPiece` has constant curvature kappa and torsion tau: its bending direction turns at
the rate tau, phi(u) = phi0 + tau u (tau = 0: a circular arc, kappa = 0: a line). Its frame has a
closed form. A frame h = g Rz(beta(u)), turned about the tangent, has the body twist
(Rz(beta)^T omega + beta' e3, e3). With beta = phi(u) and omega = kappa (-sin phi, cos phi, 0),
Rz(phi)^T omega = (0, kappa, 0), so h has the constant twist (0, kappa, tau, 0, 0, 1) and

    g(u) = g(0) Rz(phi0) exp(u (0, kappa, tau, 0, 0, 1)^) Rz(-phi(u)).

:class:`ModalPiece3` carries modal curvatures kappa1 = sum a_i phi_i, kappa2 = sum b_i phi_i
(eq 5 in each direction, the families of :mod:`snakeopt.modes`), integrated by the sixth-order
Magnus step of :func:`snakeopt.lie.magnus_step`, one step per panel; panels are short enough that
|kappa| h <= :data:`PANEL_TURN` and at least :data:`MIN_PANELS` per piece.

The planar backbone (:mod:`snakeopt.curve`) is the case kappa2 = 0 in the plane x3 = 0: heading
theta, tangent (sin theta, cos theta, 0), n2 = (-cos theta, sin theta, 0), n1 = (0, 0, -1), so
t' = -kappa1 n2 = kappa1 (cos theta, -sin theta, 0), the planar eq 4 with kappa1 = kappa
(:func:`planar_frame`, :func:`embed_planar`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from . import lie
from .curve import ArcPiece, Curve, ModalPiece
from .modes import ModeFamily

__all__ = ["HelixPiece", "ModalPiece3", "SpatialCurve", "planar_frame", "embed_planar", "rotation_about_tangent",
           "lipschitz_minimum", "self_distance", "kept_positions", "PANEL_TURN", "MIN_PANELS"]

#: Largest turn |kappa| h of one Magnus panel of a modal piece (error per panel below ~1e-14).
PANEL_TURN = 0.05
#: Fewest Magnus panels on a modal piece (more for oscillating modes: 4 per mode).
MIN_PANELS = 16
#: Most Magnus panels on one modal piece.
MAX_PANELS = 20_000


def rotation_about_tangent(phi):
    """Rz(phi) as a numeric array, shape (..., 3, 3): the rotation by phi about the third axis."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    z, o = np.zeros_like(phi), np.ones_like(phi)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def planar_frame(theta):
    """The spatial frame [n1 n2 t] of a planar heading theta (see the module notes), shape (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    s, c = np.sin(theta), np.cos(theta)
    z = np.zeros_like(theta)
    n1 = np.stack([z, z, -np.ones_like(theta)], -1)
    n2 = np.stack([-c, s, z], -1)
    t = np.stack([s, c, z], -1)
    return np.stack([n1, n2, t], -1)


@dataclass(frozen=True)
class HelixPiece:
    """Constant curvature ``curvature`` and torsion ``torsion`` over ``length``, bending first
    toward the direction ``direction`` (radians about the tangent from n1 toward n2).

    A circular arc has torsion 0, a line curvature 0 (its direction is then immaterial).
    """

    length: float
    curvature: float = 0.0
    torsion: float = 0.0
    direction: float = 0.0

    def kappa(self, u):
        """(kappa1, kappa2) at local arc lengths u, shape (*u.shape, 2)."""
        phi = self.direction + self.torsion * np.asarray(u, dtype=float)
        return np.stack([-self.curvature * np.sin(phi), self.curvature * np.cos(phi)], axis=-1)

    def kappa_bound(self) -> float:
        """|kappa| everywhere on the piece (an upper bound of it, as :meth:`ModalPiece3.kappa_bound`)."""
        return abs(float(self.curvature))

    def pose(self, u):
        """The frame at local arc lengths u relative to the piece's start: (R shape (m, 3, 3), x (m, 3))."""
        u = np.asarray(u, dtype=float).reshape(-1)
        k, tau, phi0 = self.curvature, self.torsion, self.direction
        if tau == 0.0:
            # an arc: the constant twist kappa (-sin phi0, cos phi0, 0, 0, 0, 1), exactly
            g = lie.exp_twist((-k * math.sin(phi0) * u, k * math.cos(phi0) * u, 0 * u, 0 * u, 0 * u, u))
            return lie.rotation_matrix(g), np.stack(g[1], axis=-1)
        g = lie.exp_twist((0 * u, k * u, tau * u, 0 * u, 0 * u, u))
        R, x = lie.rotation_matrix(g), np.stack(g[1], axis=-1)
        A = rotation_about_tangent(phi0)
        return A @ R @ rotation_about_tangent(-(phi0 + tau * u)), x @ A.T


@dataclass(frozen=True)
class ModalPiece3:
    """Modal curvatures (eq 5 in each bending direction) on a segment of length ``span``, used on
    the window [start, start + length] (as :class:`snakeopt.curve.ModalPiece`).

    Parameters
    ----------
    family : ModeFamily
    coeffs1, coeffs2 : tuple of float, each of length family.count
        kappa1 = sum_i coeffs1[i] phi_i, kappa2 = sum_i coeffs2[i] phi_i.
    """

    family: ModeFamily
    coeffs1: tuple
    coeffs2: tuple
    span: float
    start: float = 0.0
    length: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "coeffs1", tuple(float(c) for c in self.coeffs1))
        object.__setattr__(self, "coeffs2", tuple(float(c) for c in self.coeffs2))
        if self.length is None:
            object.__setattr__(self, "length", float(self.span - self.start))

    def kappa(self, u):
        """(kappa1, kappa2) at local arc lengths u, shape (*u.shape, 2)."""
        s = self.start + np.asarray(u, dtype=float)
        return np.stack(self.family.kappas(s, self.span, self.coeffs1, self.coeffs2), axis=-1)

    def kappa_bound(self) -> float:
        """An upper bound of |kappa| on the whole span: the hypotenuse of each direction's
        (:meth:`snakeopt.modes.ModeFamily.kappa_bound`)."""
        f = self.family
        return math.hypot(f.kappa_bound(self.coeffs1, self.span), f.kappa_bound(self.coeffs2, self.span))

    def panels(self) -> int:
        """Magnus panels over the piece: |kappa| h <= PANEL_TURN, at least MIN_PANELS and 4 a mode."""
        probe = np.linspace(0.0, self.length, 257)
        kmax = float(np.max(np.hypot(*self.kappa(probe).T)))
        need = max(MIN_PANELS, 4 * self.family.count * max(1.0, self.length / self.span),
                   math.ceil(kmax * self.length / PANEL_TURN))
        return int(min(MAX_PANELS, need))

    def twists(self, a, h):
        """Body twists at the three Gauss nodes of panels [a, a + h] (arrays shape (m,)): 3 twists."""
        out = []
        for c in lie.GAUSS3:
            k = self.kappa(a + c * h)
            z = np.zeros_like(a)
            out.append((k[..., 0], k[..., 1], z, z, z, z + 1.0))
        return out

    def pose(self, u):
        """The frame at local arc lengths u relative to the piece's start (Magnus panels)."""
        u = np.asarray(u, dtype=float).reshape(-1)
        grid = self._grid()
        gu, gR, gx = grid
        k = np.clip(np.searchsorted(gu, u, side="right") - 1, 0, gu.size - 1)
        h = u - gu[k]
        step = lie.exp_twist(lie.magnus_step(self.twists(gu[k], h), h))
        R, x = lie.rotation_matrix(step), np.stack(step[1], axis=-1)
        return gR[k] @ R, gx[k] + np.einsum("mij,mj->mi", gR[k], x)

    def _grid(self):
        cached = _GRIDS.get(self)
        if cached is not None:
            return cached
        P = self.panels()
        a = np.linspace(0.0, self.length, P + 1)
        h = np.diff(a)
        step = lie.exp_twist(lie.magnus_step(self.twists(a[:-1], h), h))
        Rs, xs = lie.rotation_matrix(step), np.stack(step[1], axis=-1)
        R, x = np.empty((P + 1, 3, 3)), np.empty((P + 1, 3))
        R[0], x[0] = np.eye(3), 0.0
        for i in range(P):
            R[i + 1] = R[i] @ Rs[i]
            x[i + 1] = x[i] + R[i] @ xs[i]
        grid = (a, R, x)
        if len(_GRIDS) > 256:
            _GRIDS.clear()
        _GRIDS[self] = grid
        return grid


_GRIDS: dict = {}


@dataclass(frozen=True)
class SpatialCurve:
    """A spatial backbone: pieces on consecutive arc-length intervals from the frame (origin, frame).

    Parameters
    ----------
    pieces : tuple of HelixPiece or ModalPiece3
    origin : array_like, shape (3,)
        x(0).
    frame : array_like, shape (3, 3)
        R(0) = [n1 n2 t] (columns), orthonormal and right-handed.

    Attributes
    ----------
    breaks : ndarray, shape (n_pieces + 1,)
        Arc length at the start of each piece and at the end.
    """

    pieces: tuple
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    breaks: np.ndarray = field(init=False, repr=False)
    _starts: tuple = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "pieces", tuple(self.pieces))
        object.__setattr__(self, "origin", np.asarray(self.origin, dtype=float).reshape(3))
        R0 = np.asarray(self.frame, dtype=float).reshape(3, 3)
        if not np.allclose(R0.T @ R0, np.eye(3), rtol=0, atol=1e-12) or np.linalg.det(R0) < 0:
            raise ValueError("frame must be a rotation (orthonormal columns n1, n2, t; right-handed)")
        object.__setattr__(self, "frame", R0)
        lengths = np.array([p.length for p in self.pieces], dtype=float)
        object.__setattr__(self, "breaks", np.concatenate(([0.0], np.cumsum(lengths))))
        R, x = [R0], [self.origin]
        for p in self.pieces:
            dR, dx = p.pose(np.array([p.length]))
            x.append(x[-1] + R[-1] @ dx[0])
            R.append(R[-1] @ dR[0])
        object.__setattr__(self, "_starts", (np.array(R), np.array(x)))

    @property
    def length(self) -> float:
        """Total arc length."""
        return float(self.breaks[-1])

    def pose(self, s):
        """R(s) shape (*s.shape, 3, 3) and x(s) shape (*s.shape, 3)."""
        s = np.asarray(s, dtype=float)
        flat = s.reshape(-1)
        idx = np.clip(np.searchsorted(self.breaks, flat, side="right") - 1, 0, len(self.pieces) - 1)
        R, x = np.empty((flat.size, 3, 3)), np.empty((flat.size, 3))
        R0s, x0s = self._starts
        for j in np.unique(idx):
            m = idx == j
            dR, dx = self.pieces[j].pose(flat[m] - self.breaks[j])
            R[m] = R0s[j] @ dR
            x[m] = x0s[j] + dx @ R0s[j].T
        return R.reshape(s.shape + (3, 3)), x.reshape(s.shape + (3,))

    def position(self, s):
        """x(s), shape (*s.shape, 3)."""
        return self.pose(s)[1]

    def rotation(self, s):
        """R(s) = [n1 n2 t], shape (*s.shape, 3, 3)."""
        return self.pose(s)[0]

    def tangent(self, s):
        """t(s), shape (*s.shape, 3)."""
        return self.pose(s)[0][..., :, 2]

    def kappa(self, s):
        """(kappa1, kappa2)(s), shape (*s.shape, 2); at a breakpoint, the piece that starts there."""
        s = np.asarray(s, dtype=float)
        flat = s.reshape(-1)
        idx = np.clip(np.searchsorted(self.breaks, flat, side="right") - 1, 0, len(self.pieces) - 1)
        out = np.empty((flat.size, 2))
        for j in np.unique(idx):
            m = idx == j
            out[m] = self.pieces[j].kappa(flat[m] - self.breaks[j])
        return out.reshape(s.shape + (2,))

    def kappa_bound(self) -> float:
        """An upper bound of |kappa| along the whole backbone (each piece's)."""
        return max(p.kappa_bound() for p in self.pieces)

    def end_pose(self):
        """(R shape (3, 3), x shape (3,)) at s = length."""
        return self._starts[0][-1].copy(), self._starts[1][-1].copy()


def embed_planar(curve: Curve) -> SpatialCurve:
    """The planar curve as a spatial one in the plane x3 = 0 (kappa1 = kappa, kappa2 = 0)."""
    pieces = []
    for p in curve.pieces:
        if isinstance(p, ArcPiece):
            # kappa1 = kappa, kappa2 = 0: the bending direction phi = -pi/2 (toward -n2)
            pieces.append(HelixPiece(p.length, abs(p.curvature), 0.0, -math.copysign(math.pi / 2, p.curvature)))
        elif isinstance(p, ModalPiece):
            zero = (0.0,) * p.family.count
            pieces.append(ModalPiece3(p.family, p.coeffs, zero, p.span, p.start, p.length))
        else:
            raise TypeError(f"embed_planar needs ArcPiece or ModalPiece pieces, got {type(p).__name__}")
    origin = np.array([curve.origin[0], curve.origin[1], 0.0])
    return SpatialCurve(tuple(pieces), origin, planar_frame(curve.heading))


#: Positions kept by :func:`kept_positions`, {(id, samples, first, last): (curve, s, positions)}, the
#: KEPT_POSITIONS met last (an entry holds its curve, so the id is not reused while it is kept).
_KEPT: dict = {}
_KEPT_LOCK = threading.Lock()  # a study's threads may certify at once
KEPT_POSITIONS = 40


def kept_positions(curve, s):
    """``curve.position(s)`` for arc lengths s (shape (m,)), read-only, kept for the KEPT_POSITIONS
    (curve, s) met last: a tunnel's centreline grid is met by every frame's wall check, a frame's
    motion samples by the next frame's motion check."""
    s = np.asarray(s, dtype=float)
    key = (id(curve), s.size, float(s[0]) if s.size else 0.0, float(s[-1]) if s.size else 0.0)
    with _KEPT_LOCK:
        hit = _KEPT.pop(key, None)
        if hit is not None and hit[0] is curve and np.array_equal(hit[1], s):
            _KEPT[key] = hit  # the most recent again
            return hit[2]
    X = curve.position(s)
    X.setflags(write=False)
    with _KEPT_LOCK:
        while len(_KEPT) >= KEPT_POSITIONS:
            _KEPT.pop(next(iter(_KEPT)))
        _KEPT[key] = (curve, s.copy(), X)
    return X


#: Points :func:`lipschitz_minimum` passes to its function at once (a distance to a centreline
#: holds an array of points x 193 samples).
LIPSCHITZ_CHUNK = 8192


def lipschitz_minimum(curve, fn, a, b, floor, tol=1e-9, n0=1024, max_depth=60, max_cells=400_000, kappa=None,
                      first=None):
    """A certified lower bound of min fn(x(s)) over s in [a, b] for a 1-Lipschitz fn of the point.

    A distance to a set is 1-Lipschitz in space and |x'| = 1, so on [s0, s1] it is at least
    (f(s0) + f(s1) - (s1 - s0)) / 2. Intervals are halved while that bound is below ``floor`` and
    more than ``tol`` under the smallest value sampled.

    With ``kappa`` (an upper bound of the curve's curvature on [a, b]) ``fn`` must also be the
    distance to a closed set (the obstacles together; signed, negative inside). Where the first bound
    r is positive, f(s) = min over y in the set of |x(s) - y| with every |x(s) - y| >= f(s) >= r on
    the interval, and each has (|x - y|)'' = (1 - (e . t)^2) / |x - y| + e . x'' <= 1 / r + kappa
    (e the unit vector from y, |x''| <= kappa): each less C s^2 / 2 with C = 1 / r + kappa is
    concave, so is their minimum, and f is at least the chord of its ends minus
    C (s - s0) (s1 - s) / 2, whose minimum over the interval is the second bound. Near a
    tangential contact it shrinks as the width squared, not as the width: the intervals to halve
    fall from about 1 / sqrt(tol) to about log(1 / tol). The bound is within ``tol`` of the true
    minimum wherever the minimum is below ``floor``, unless more than ``max_cells`` intervals are
    left to halve (a curve that runs along the set's surface, where the value is flat near its
    minimum): the bound is then the smallest of theirs, still a lower bound (conservative: a check
    against it fails rather than passes). ``fn`` is evaluated :data:`LIPSCHITZ_CHUNK` points at a
    time.

    Parameters
    ----------
    curve : SpatialCurve
    fn : callable
        Points shape (m, 3) -> values shape (m,), 1-Lipschitz.
    first : ndarray, shape (n0 + 1, 3), optional
        ``curve.position`` at the first, even samples, where the caller has them already.

    Returns
    -------
    bound : float
    best : float
        The smallest value sampled.
    s : ndarray, shape (n0 + 1,), values : ndarray, shape (n0 + 1,)
        The first, even samples and their values (where the local minima are).
    """
    if kappa is not None and not (math.isfinite(kappa) and kappa >= 0):
        raise ValueError(f"kappa must be a finite curvature bound >= 0, got {kappa}")
    s = np.linspace(a, b, n0 + 1)
    if first is not None and np.shape(first) != (n0 + 1, 3):
        raise ValueError(f"first must hold the {n0 + 1} first samples' positions, shape {(n0 + 1, 3)}, got {np.shape(first)}")
    f = fn(curve.position(s) if first is None else first)
    s0, f0 = s, f
    best = float(np.min(f))
    lo, hi, fa, fb = s[:-1], s[1:], f[:-1], f[1:]
    bound = math.inf
    def interval_bounds():
        lb = 0.5 * (fa + fb - (hi - lo))
        return lb if kappa is None else _second_order(lb, fa, fb, hi - lo, kappa)

    for _ in range(max_depth):
        lb = interval_bounds()
        done = (lb >= floor) | (lb >= best - tol)
        if np.any(done):
            bound = min(bound, float(np.min(lb[done])))
        if np.all(done):
            break
        lo, hi, fa, fb = lo[~done], hi[~done], fa[~done], fb[~done]
        if lo.size > max_cells:
            bound = min(bound, float(np.min(lb[~done])))
            break
        mid = 0.5 * (lo + hi)
        fm = np.concatenate([fn(curve.position(mid[i:i + LIPSCHITZ_CHUNK]))
                             for i in range(0, mid.size, LIPSCHITZ_CHUNK)])
        best = min(best, float(np.min(fm)))
        lo, hi = np.concatenate([lo, mid]), np.concatenate([mid, hi])
        fa, fb = np.concatenate([fa, fm]), np.concatenate([fm, fb])
    else:
        bound = min(bound, float(np.min(interval_bounds())))
    return min(bound, best), best, s0, f0


def _second_order(lb, fa, fb, w, kappa):
    """The larger of the Lipschitz bounds ``lb`` and, where lb > 0, the minimum over t in [0, 1] of
    fa + (fb - fa) t - C w^2 t (1 - t) / 2 with C = 1 / lb + kappa (:func:`lipschitz_minimum`)."""
    pos = lb > 0
    C = 1.0 / np.where(pos, lb, 1.0) + kappa
    q = 0.5 * C * w**2  # the quadratic's t^2 coefficient
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(0.5 - (fb - fa) / (2 * q), 0.0, 1.0)
    t = np.where(q > 0, t, np.where(fb < fa, 1.0, 0.0))
    second = fa + (fb - fa) * t - q * t * (1 - t)
    return np.where(pos, np.maximum(lb, second), lb)


def self_distance(curve, kappa, floor, tol=1e-9, n0=256, max_depth=40, max_cells=400_000):
    """A certified lower bound of min |x(s) - x(s')| over the pairs at least pi / ``kappa`` apart in
    arc length, for a backbone whose |kappa| is at most ``kappa`` everywhere.

    The tube of radius r about the backbone (with kappa r < 1) can meet itself only at two backbone
    points whose chord is normal to the tangent at one of them, and such a pair is at least
    D = pi / kappa apart: t(u) turns at most kappa |u - s| from t(s), so for 0 < kappa D < pi
    (x(s + D) - x(s)) . t(s) = int_0^D t(s + u) . t(s) du >= int_0^D cos(kappa u) du = sin(kappa D) / kappa > 0
    (and the same at s + D). So where the bound is at least 2 r the tube is free of itself; nearer
    pairs are the tube's own bending, which kappa r < 1 keeps apart.

    The square cells of (s, s') pairs are quartered (branch and bound) while their bound is below
    ``floor`` and more than ``tol`` under the smallest distance sampled. About the centre (a, b) with
    D = x(b) - x(a), e = D / |D| and half-width w, x(a + u) = x(a) + u t(a) + r with
    |r| <= kappa u^2 / 2 (|x'| = 1, |t'| <= kappa), so the cell holds nothing nearer than
    max(|D| - 2 w, |D| - w (|e . t(a)| + |e . t(b)|) - kappa w^2): the second is what makes parallel
    strands (a chord normal to both tangents) converge. Cells that straddle the band's edge
    s' - s = pi / kappa count their nearer pairs too (conservative there; such pairs are at least
    (2 / kappa) sin(pi / 2) = 2 / kappa apart, far above 2 r). ``max_cells`` caps the work (the bound
    is then the coarser one, still a bound).

    Parameters
    ----------
    curve : SpatialCurve
    kappa : float
        An upper bound of |kappa| on the curve (> 0).
    floor : float
        Cells whose bound is at least this are not refined.

    Returns
    -------
    bound : float
        inf when no two points are pi / kappa apart.
    best : float
        The smallest distance sampled at a pair pi / kappa or more apart (inf if none).
    pair : tuple of float
        (s, s') of ``best`` (nan, nan if none).
    """
    L = curve.length
    separation = math.pi / kappa
    if not separation < L:
        return math.inf, math.inf, (math.nan, math.nan)
    w = 0.5 * L / n0
    c = np.linspace(w, L - w, n0)
    i, j = np.triu_indices(n0, 1)
    keep = c[j] - c[i] + 2 * w >= separation
    i, j = i[keep], j[keep]
    a, b = c[i], c[j]
    R, x = curve.pose(c)
    ta, xa, tb, xb = R[i, :, 2], x[i], R[j, :, 2], x[j]  # the first cells' centres are on one grid
    best, pair, bound = math.inf, (math.nan, math.nan), math.inf
    for depth in range(max_depth + 1):
        if depth:
            (Ra, xa), (Rb, xb) = curve.pose(a), curve.pose(b)
            ta, tb = Ra[:, :, 2], Rb[:, :, 2]
        d = xb - xa
        g = np.linalg.norm(d, axis=1)
        e = d / np.maximum(g, 1e-300)[:, None]
        lean = np.abs(np.einsum("ij,ij->i", e, ta)) + np.abs(np.einsum("ij,ij->i", e, tb))
        lb = np.maximum(g - 2 * w, g - w * lean - kappa * w * w)
        feasible = b - a >= separation
        if np.any(feasible):
            k = int(np.argmin(np.where(feasible, g, math.inf)))
            if g[k] < best:
                best, pair = float(g[k]), (float(a[k]), float(b[k]))
        done = (lb >= floor) | (lb >= best - tol)
        if np.all(done) or depth == max_depth or 4 * np.count_nonzero(~done) > max_cells:
            bound = min(bound, float(np.min(lb)) if lb.size else math.inf)
            break
        if np.any(done):
            bound = min(bound, float(np.min(lb[done])))
        a, b, w = a[~done], b[~done], 0.5 * w
        a = np.concatenate([a - w, a - w, a + w, a + w])
        b = np.concatenate([b - w, b + w, b - w, b + w])
        keep = b - a + 2 * w >= separation
        a, b = a[keep], b[keep]
    return min(bound, best), best, pair

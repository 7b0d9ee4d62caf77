"""Spatial tunnels: G1 chains of lines, circular arcs and helices with a round cross-section.

A tunnel's centreline leaves the entrance point along ``direction`` with the transported frame
[n1 n2 t] whose n1 is ``normal`` (made orthogonal to the direction); each piece is a
:class:`snakeopt.curve3.HelixPiece` (length, curvature, torsion, bending direction about the
tangent in the transported frame at the piece's start), so consecutive pieces share their frame
(G1). The free region is every point within ``width / 2`` of the centreline.

Interiors and the roll offset
-----------------------------
An interior segment of the manipulator follows the centreline as a travelling wave: the material
point at s sits at the centreline's u(s) = s - s_a + u_a. Its frame is the tunnel's transported
frame turned about the tangent by a constant roll offset psi: g(s) = g_T(u(s)) Rz(psi). Then
g' = g_T xi_T^ Rz(psi) = g Rz(psi)^T xi_T^ Rz(psi) = g (Rz(psi)^T xi_T)^, since Rz(psi) is constant;
Rz(psi)^T maps (omega_T, e3) to (Rz(-psi) omega_T, e3). The twist keeps omega3 = 0 (untwisted) and
v = e3, and its curvature is the tunnel's rotated by -psi:

    (kappa1, kappa2)_body = Rz(-psi) (kappa1, kappa2)_tunnel          (:meth:`SpatialTunnel.body_kappa`)

so an untwisted backbone follows the tunnel for every constant psi, and the end constraints of an
exterior segment that enters a tunnel fix its end position and tangent (5 equations) but not the
roll about the tangent: psi is whatever the exterior arrives with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .curve3 import HelixPiece, SpatialCurve, kept_positions, rotation_about_tangent
from .errors import GeometryError

__all__ = ["SpatialTunnel", "line", "arc", "helix", "frame_from", "nearest_on_curve", "distance_bounds"]


def line(length):
    """A straight piece."""
    return HelixPiece(float(length))


def arc(length, curvature, direction=0.0):
    """A circular arc bending toward ``direction`` (radians about the tangent, from n1 toward n2)."""
    return HelixPiece(float(length), float(curvature), 0.0, float(direction))


def helix(length, curvature, torsion, direction=0.0):
    """A helix of constant curvature and torsion, first bending toward ``direction``."""
    return HelixPiece(float(length), float(curvature), float(torsion), float(direction))


def frame_from(direction, normal):
    """The frame [n1 n2 t] with t along ``direction`` and n1 the part of ``normal`` orthogonal to it.

    Raises
    ------
    GeometryError
        A zero direction, or a normal (nearly) parallel to it.
    """
    t = np.asarray(direction, dtype=float).reshape(3)
    n = np.asarray(normal, dtype=float).reshape(3)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(n))):
        raise GeometryError("direction and normal must be finite 3-vectors")
    tl = float(np.linalg.norm(t))
    if tl == 0:
        raise GeometryError("the direction is the zero vector")
    t = t / tl
    n1 = n - np.dot(n, t) * t
    nl = float(np.linalg.norm(n1))
    if nl <= 1e-6 * max(float(np.linalg.norm(n)), 1e-300):
        raise GeometryError(f"the normal {n.tolist()} is parallel to the direction {t.tolist()}")
    n1 = n1 / nl
    return np.stack([n1, np.cross(t, n1), t], axis=-1)


@dataclass(frozen=True)
class SpatialTunnel:
    """A round tunnel of ``width`` around a G1 chain of pieces from a frame.

    Parameters
    ----------
    entrance : array_like, shape (3,)
    direction : array_like, shape (3,)
        The centreline's tangent at the entrance.
    normal : array_like, shape (3,)
        The reference normal n1 at the entrance (its part orthogonal to the direction is used).
    width : float
        The cross-section's diameter.
    pieces : tuple of HelixPiece
        :func:`line`, :func:`arc`, :func:`helix`.

    Raises
    ------
    GeometryError
        A non-positive length or width, a negative curvature, or a piece whose radius of curvature
        1 / kappa is not larger than half the width (the inner wall folds over itself).
    """

    entrance: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    width: float
    pieces: tuple
    centreline: SpatialCurve = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "entrance", np.asarray(self.entrance, dtype=float).reshape(3))
        frame = frame_from(self.direction, self.normal)
        object.__setattr__(self, "direction", frame[:, 2].copy())
        object.__setattr__(self, "normal", frame[:, 0].copy())
        object.__setattr__(self, "pieces", tuple(self.pieces))
        if not (math.isfinite(self.width) and self.width > 0):
            raise GeometryError(f"tunnel width must be positive and finite, got {self.width}")
        if not self.pieces:
            raise GeometryError("a tunnel needs at least one piece")
        for j, p in enumerate(self.pieces):
            if not isinstance(p, HelixPiece):
                raise GeometryError(f"piece {j}: expected a line, arc or helix, got {type(p).__name__}")
            if not (math.isfinite(p.length) and p.length > 0):
                raise GeometryError(f"piece {j}: length must be positive and finite, got {p.length}")
            vals = (p.curvature, p.torsion, p.direction)
            if not all(math.isfinite(v) for v in vals):
                raise GeometryError(f"piece {j}: curvature, torsion and direction must be finite, got {vals}")
            if p.curvature < 0:
                raise GeometryError(f"piece {j}: curvature must be >= 0 (the direction says where it bends), "
                                    f"got {p.curvature}")
            if p.curvature * self.width / 2 >= 1:
                raise GeometryError(f"piece {j}: radius of curvature {1 / p.curvature:.6g} is not larger than "
                                    f"half the width {self.width / 2:.6g}, so the inner wall is degenerate")
        object.__setattr__(self, "centreline", SpatialCurve(self.pieces, self.entrance, frame))

    @property
    def length(self) -> float:
        """Centreline length."""
        return self.centreline.length

    @property
    def breaks(self) -> np.ndarray:
        """Arc lengths of the piece junctions, 0 and the length included; shape (n_pieces + 1,)."""
        return self.centreline.breaks

    @property
    def max_curvature(self) -> float:
        """Largest curvature of the pieces."""
        return max(p.curvature for p in self.pieces)

    def pose(self, u):
        """The transported frame R shape (*u.shape, 3, 3) and centreline point (*u.shape, 3)."""
        return self.centreline.pose(u)

    def point(self, u):
        """Centreline points, shape (*u.shape, 3)."""
        return self.centreline.position(u)

    def curvature(self, u):
        """(kappa1, kappa2) of the centreline in its transported frame, shape (*u.shape, 2)."""
        return self.centreline.kappa(u)

    def body_kappa(self, u, roll):
        """Curvature of an interior at roll offset ``roll`` (see the module notes), shape (*u.shape, 2)."""
        k = self.curvature(u)
        c, s = math.cos(roll), math.sin(roll)
        return np.stack([c * k[..., 0] + s * k[..., 1], -s * k[..., 0] + c * k[..., 1]], axis=-1)

    def interior_frame(self, u, roll):
        """The frame of an interior's material point at tunnel arc length u: R_T Rz(roll), and the point."""
        R, x = self.pose(u)
        return R @ rotation_about_tangent(roll), x

    def exit(self):
        """(R shape (3, 3), x shape (3,)) at the far end."""
        return self.centreline.end_pose()

    def distance_to_centreline(self, points, tol=1e-12):
        """Distance of points (shape (m, 3)) from the centreline, within ``tol``; shape (m,)."""
        return nearest_on_curve(self.centreline, points, tol, self.max_curvature)[0]

    def wall_clearance(self, points, tol=1e-12):
        """width / 2 minus the distance from the centreline: the clearance of points inside the tube
        from its wall (negative outside); shape (m,)."""
        return self.width / 2 - self.distance_to_centreline(points, tol)


#: Grid intervals a piece in :func:`distance_bounds`' first, coarse pass.
COARSE_SAMPLES = 8

#: An open interval of the nearest-point search is cut into this many parts a level (halving took
#: about 40 levels, each a curve evaluation of a few points, for the 1e-12 bracket).
SPLIT = 8

#: Most (point, grid sample) pairs :func:`nearest_on_curve` holds at once (a 256-piece tube has a
#: grid of 16 385 samples).
NEAREST_PAIRS = 1 << 21


def nearest_on_curve(curve, points, tol=1e-12, kappa_max=None, n0=64, max_depth=80):
    """Distance from points to a spatial curve, within ``tol``, and the arc length where it is reached.

    Branch and bound over arc-length intervals on f(u) = |x - c(u)|^2: with |c'| = 1 and
    |c''| <= kappa_max, f'' = 2 (1 - (x - c) . c'') <= M = 2 (1 + D kappa_max) where D bounds
    |x - c| on the interval (the larger end distance plus half the interval), so on [a, b]

        f(u) >= f(a) + (f(b) - f(a)) (u - a) / (b - a) - M (b - a)^2 / 8   (the chord less the sag).

    With the 1-Lipschitz bound d(u) >= (d(a) + d(b) - (b - a)) / 2 as well, intervals whose lower
    bound on d is within ``tol`` of the best distance found are closed, the others cut into SPLIT
    parts; the result is the smallest sampled distance, within ``tol`` of the true one.

    Parameters
    ----------
    curve : SpatialCurve
    points : array_like, shape (m, 3)
    kappa_max : float, optional
        A bound on the curve's curvature; by default the largest of its HelixPiece pieces.

    Returns
    -------
    distance : ndarray, shape (m,)
    s : ndarray, shape (m,)
    """
    best, best_s, _ = distance_bounds(curve, points, tol, kappa_max, n0=n0, max_depth=max_depth)
    return best, best_s


def distance_bounds(curve, points, tol=1e-12, kappa_max=None, away=None, n0=64, max_depth=80):
    """:func:`nearest_on_curve` with a certified lower bound, and points left coarse where that is enough.

    With ``away = (r, f)`` a point's refinement stops as soon as its distance is known to lie
    outside (r - f, r + f): its smallest sampled distance is at most r - f, or the lower bound of
    every interval still open is at least r + f. Such a point's bracket [lower, distance] holds
    its true distance but may be wider than ``tol``; every other point's is ``tol`` wide, as in
    :func:`nearest_on_curve`. ``kappa_max`` as there.

    Returns
    -------
    distance : ndarray, shape (m,)
        The smallest sampled distance (an upper bound).
    s : ndarray, shape (m,)
        Where it is reached.
    lower : ndarray, shape (m,)
        A lower bound of the distance.
    """
    if kappa_max is None:
        if not all(isinstance(p, HelixPiece) for p in curve.pieces):
            raise ValueError("nearest_on_curve needs kappa_max for a curve with modal pieces")
        kappa_max = max(p.curvature for p in curve.pieces)
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    m = P.shape[0]
    b = curve.breaks
    grid = _grid(b, n0)
    step = max(1, NEAREST_PAIRS // grid.size)
    if m > step:  # points in blocks: (points x grid) distances at most NEAREST_PAIRS at a time
        parts = [distance_bounds(curve, P[i:i + step], tol, kappa_max, away, n0, max_depth) for i in range(0, m, step)]
        return tuple(np.concatenate([q[j] for q in parts]) for j in range(3))
    if away is None or n0 <= COARSE_SAMPLES:
        return _bounds(curve, P, grid, tol, kappa_max, away, max_depth)
    # first the bounds of a coarse grid, unrefined: the points they settle are done; the others go
    # to the full grid
    coarse = _grid(b, COARSE_SAMPLES)
    best, best_s, lower = _bounds(curve, P, coarse, tol, kappa_max, away, 0)
    rest = ~((best <= away[0] - away[1]) | (lower >= away[0] + away[1]))
    if np.any(rest):
        best[rest], best_s[rest], lower[rest] = _bounds(curve, P[rest], grid, tol, kappa_max, away, max_depth)
    return best, best_s, lower


def _grid(breaks, n):
    """Arc lengths of ``n`` even intervals on each piece between ``breaks``, shared ends once."""
    return np.unique(np.concatenate([np.linspace(breaks[j], breaks[j + 1], n + 1) for j in range(len(breaks) - 1)]))


def _bounds(curve, P, grid, tol, kappa_max, away, max_depth):
    """:func:`distance_bounds` from the samples ``grid`` (shape (n,)) of points P (shape (m, 3)); with
    ``max_depth`` 0 and ``away`` the grid's bounds alone, unrefined."""
    m = P.shape[0]
    X = kept_positions(curve, grid)
    D = np.linalg.norm(P[:, None, :] - X[None, :, :], axis=-1)  # (m, n)
    k = np.argmin(D, axis=1)
    best, best_s = D[np.arange(m), k], grid[k]
    lower = np.full(m, np.inf)  # the smallest lower bound of a closed interval, per point
    pi = np.repeat(np.arange(m), grid.size - 1)
    a, bb = np.tile(grid[:-1], m), np.tile(grid[1:], m)
    da, db = D[:, :-1].reshape(-1), D[:, 1:].reshape(-1)
    for depth in range(max_depth + 1):
        h = bb - a
        M = 2.0 * (1.0 + (np.maximum(da, db) + h / 2) * kappa_max)
        fa, fb = da * da, db * db
        # the chord's minimum over [a, b] is at an end; less the sag
        lb_quad = np.sqrt(np.maximum(np.minimum(fa, fb) - M * h * h / 8, 0.0))
        lb = np.maximum(lb_quad, 0.5 * (da + db - h))
        keep = lb < best[pi] - tol
        if away is not None:
            # a point known to lie inside r - f (its best) or outside r + f (every open interval) is left
            r, f = away
            low = np.full(m, np.inf)
            np.minimum.at(low, pi, lb)
            enough = (best <= r - f) | (np.minimum(low, lower) >= r + f)
            keep &= ~enough[pi]
        np.minimum.at(lower, pi[~keep], lb[~keep])
        if not np.any(keep):
            break
        if depth == max_depth:
            if away is None or max_depth:
                raise RuntimeError("nearest_on_curve did not converge (max_depth)")
            np.minimum.at(lower, pi[keep], lb[keep])  # the grid alone (the coarse pass): bounds, not refined
            break
        pi, a, bb, da, db = pi[keep], a[keep], bb[keep], da[keep], db[keep]
        # each open interval into SPLIT equal parts: a few points' intervals take a call a level,
        # so fewer, finer levels
        k = SPLIT
        cuts = a[:, None] + (bb - a)[:, None] * (np.arange(1, k) / k)  # (open, k - 1)
        dm = np.linalg.norm(P[pi][:, None, :] - curve.position(cuts.reshape(-1)).reshape(cuts.shape + (3,)), axis=-1)
        pm, sm, dmf = np.repeat(pi, k - 1), cuts.reshape(-1), dm.reshape(-1)
        better = dmf < best[pm]
        if np.any(better):
            # several samples of one point may improve at once: keep the smallest
            order = np.lexsort((dmf[better], pm[better]))
            ip, im, ds = pm[better][order], sm[better][order], dmf[better][order]
            first = np.r_[True, ip[1:] != ip[:-1]]
            best[ip[first]], best_s[ip[first]] = ds[first], im[first]
        edges = np.concatenate([a[:, None], cuts, bb[:, None]], axis=1)
        values = np.concatenate([da[:, None], dm, db[:, None]], axis=1)
        pi = np.repeat(pi, k)
        a, bb = edges[:, :-1].reshape(-1), edges[:, 1:].reshape(-1)
        da, db = values[:, :-1].reshape(-1), values[:, 1:].reshape(-1)
    return best, best_s, np.minimum(lower, best)

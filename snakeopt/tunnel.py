"""Tunnels (G1 chains of lines and arcs) and obstacles (polygons, circles).

A tunnel is the region within ``width / 2`` of a centreline made of straight lines and circular arcs
that meet with a common tangent (G1). Interior segments of the manipulator carry the centreline's
piecewise-constant curvature profile kappa_T(u) as a travelling wave (section 2.1, eq 25).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from .curve import ArcPiece, Curve
from .errors import GeometryError

__all__ = ["Tunnel", "Obstacle", "circle_obstacle", "polygon_obstacle", "rotation_heading"]

#: Chord error of the default samples as a fraction of the tunnel's width: every sampled curve
#: (:meth:`Tunnel.sample`, :meth:`Tunnel.walls`) is within ``CHORD_RTOL * width`` of the true one
#: (1e-9 for the library's 0.05-wide tunnels), so sampling, and the time it takes, does not depend
#: on the units of the problem. Every clearance computed from samples subtracts that bound
#: (:attr:`Tunnel.chord_error`).
CHORD_RTOL = 2e-8
#: Former absolute bound (problem units), kept for importers; the sampling no longer uses it.
CHORD_TOL = 1e-9
#: Most samples a default-sampled curve gets (beyond it the chord error grows, and is reported).
MAX_SAMPLES = 200_000


def _samples_for(length, kappa_max, tol):
    if kappa_max <= 0:
        return 2
    h = math.sqrt(8 * tol / kappa_max)
    return min(MAX_SAMPLES, max(2, int(math.ceil(length / h)) + 1))


def _arc_counts(pieces, tol, limit=MAX_SAMPLES):
    """Samples per piece for a chord error ``tol`` (2 for a line), at most ``limit`` in all: (counts, error)."""
    need = [1.0 if k == 0 else max(1.0, l * math.sqrt(abs(k) / (8 * tol))) for l, k in pieces]
    scale = min(1.0, max(limit - len(pieces) - 1, 1) / sum(need))
    counts = [max(1, int(math.ceil(n * scale))) for n in need]
    err = max((abs(k) * (l / c) ** 2 / 8 for (l, k), c in zip(pieces, counts) if k != 0), default=0.0)
    return counts, err


def rotation_heading(theta):
    """Unit tangent (sin theta, cos theta) of heading theta (clockwise from +x2); shape (..., 2)."""
    theta = np.asarray(theta, dtype=float)
    return np.stack([np.sin(theta), np.cos(theta)], axis=-1)


@dataclass(frozen=True)
class Tunnel:
    """A tunnel: entrance pose, width and a chain of line/arc pieces.

    Parameters
    ----------
    entrance : array_like, shape (2,)
        Centreline start point.
    heading : float
        Centreline heading at the entrance, clockwise from +x2.
    width : float
        Wall-to-wall width (> 0).
    pieces : tuple of (length, curvature)
        Each a line (curvature 0) or an arc of signed curvature (positive bends clockwise).

    Raises
    ------
    GeometryError
        A non-positive length or width, or an arc tighter than half the width (degenerate inner wall).
    """

    entrance: np.ndarray
    heading: float
    width: float
    pieces: tuple
    centreline: Curve = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "entrance", np.asarray(self.entrance, dtype=float).reshape(2))
        pcs = tuple((float(l), float(k)) for l, k in self.pieces)
        object.__setattr__(self, "pieces", pcs)
        if not (self.width > 0 and math.isfinite(self.width)):
            raise GeometryError(f"tunnel width must be positive and finite, got {self.width}")
        if not pcs:
            raise GeometryError("a tunnel needs at least one piece")
        for j, (l, k) in enumerate(pcs):
            if not (l > 0 and math.isfinite(l)):
                raise GeometryError(f"piece {j}: length must be positive and finite, got {l}")
            if not math.isfinite(k):
                raise GeometryError(f"piece {j}: curvature must be finite, got {k}")
            if k != 0 and 1 / abs(k) <= self.width / 2:
                raise GeometryError(
                    f"piece {j}: arc radius {1 / abs(k):.6g} is not larger than half the width "
                    f"{self.width / 2:.6g}, so the inner wall is degenerate"
                )
        curve = Curve(tuple(ArcPiece(l, k) for l, k in pcs), origin=self.entrance, heading=float(self.heading))
        object.__setattr__(self, "centreline", curve)

    # -- centreline ----------------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Total centreline length."""
        return self.centreline.length

    @property
    def max_curvature(self) -> float:
        """Largest |kappa| of the pieces."""
        return max(abs(k) for _, k in self.pieces)

    def point(self, u):
        """Centreline point(s) at arclength u, shape (*u.shape, 2)."""
        return self.centreline.position(np.asarray(u, dtype=float))

    def heading_at(self, u):
        """Centreline heading at arclength u."""
        return self.centreline.theta(np.asarray(u, dtype=float))

    def curvature(self, u):
        """Piecewise-constant curvature profile kappa_T(u) (eq 25 for the paper's tunnel)."""
        return self.centreline.kappa(np.asarray(u, dtype=float))

    @property
    def breaks(self) -> np.ndarray:
        """Arclengths of the piece junctions, including 0 and the length; shape (n_pieces + 1,)."""
        return self.centreline.breaks

    def exit(self):
        """Exit pose: (point shape (2,), heading)."""
        return self.centreline.end_frame()

    def normal(self, u):
        """Right-hand unit normal (cos theta, -sin theta): the side an arc of positive kappa bends to."""
        th = self.heading_at(u)
        return np.stack([np.cos(th), -np.sin(th)], axis=-1)

    def _piece_u(self, tol, limit=MAX_SAMPLES):
        """Sample arclengths: each line's ends, each arc dense enough for chords within ``tol`` of it
        (at most ``limit`` in all); returns (u, the chord error reached)."""
        counts, err = _arc_counts(self.pieces, tol, limit)
        b = self.breaks
        u = np.concatenate([np.linspace(b[j], b[j + 1], c + 1)[:-1] for j, c in enumerate(counts)] + [[b[-1]]])
        return u, err

    def _default_u(self):
        return self._piece_u(CHORD_RTOL * self.width)

    @property
    def chord_error(self) -> float:
        """Largest distance between the default samples' polyline and the centreline (problem units)."""
        return self._default_u()[1]

    def sample(self, n=None):
        """Centreline samples, shape (n, 2): ``n`` equally spaced; by default the ends of every line
        and arcs dense enough for a chord error of ``CHORD_RTOL * width`` (:attr:`chord_error`)."""
        if n is None:
            return self.point(self._default_u()[0])
        return self.point(np.linspace(0.0, self.length, n))

    def walls(self, n=None):
        """The two walls (right, left) as offset curves at +-width/2, each shape (n, 2).

        By default ``n`` gives a chord error of ``CHORD_RTOL * width`` on both walls."""
        if n is None:
            h = self.width / 2
            tight = max((abs(k) / (1 - abs(k) * h) for _, k in self.pieces if k != 0), default=0.0)
            n = _samples_for(self.length * (1 + h * self.max_curvature), tight, CHORD_RTOL * self.width)
        u = np.linspace(0.0, self.length, n)
        c, nr = self.point(u), self.normal(u)
        h = self.width / 2
        return c + h * nr, c - h * nr

    def wall_lines(self):
        """The walls as shapely LineStrings (dense: chord error <= CHORD_RTOL * width)."""
        return tuple(shapely.LineString(w) for w in self.walls())

    def region(self):
        """The tunnel's free region as a shapely polygon (centreline buffered by width/2, flat ends).

        The centreline is sampled at each line's ends and along each arc for a chord error of
        1e-4 of the width: a few hundred points whatever the units (buffering is quadratic in them).
        A centreline that turns more than a full circle (it winds over itself, where one buffer
        takes minutes) is buffered in stretches of at most a quarter turn, overlapping by one
        chord, and their union taken."""
        u, _ = self._piece_u(1e-4 * self.width, limit=20_000)
        xy = self.point(u)
        h = self.width / 2
        if sum(abs(k) * l for l, k in self.pieces) <= 2 * math.pi:
            return shapely.LineString(xy).buffer(h, cap_style="flat")
        turn = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(self.heading_at(u))))))
        cuts = np.unique(np.concatenate(([0], np.searchsorted(turn, np.arange(1, turn[-1] / (np.pi / 2) + 1) * (np.pi / 2)),
                                         [len(u) - 1])))
        cuts = cuts[cuts <= len(u) - 1]
        parts = [shapely.LineString(xy[a:min(b + 2, len(u))]) for a, b in zip(cuts[:-1], cuts[1:])]
        return shapely.union_all(shapely.buffer(parts, h, cap_style="flat"))

    def distance_to_centreline(self, points):
        """Distance of points from the sampled centreline (shapely), shape (m,)."""
        line = shapely.LineString(self.sample())
        return shapely.distance(line, shapely.points(np.asarray(points, dtype=float)))


@dataclass(frozen=True)
class Obstacle:
    """A polygonal (convex or not) or circular obstacle.

    Use :func:`polygon_obstacle` or :func:`circle_obstacle` to build one.
    """

    kind: str
    vertices: np.ndarray | None = None
    center: np.ndarray | None = None
    radius: float | None = None
    geometry: object = field(default=None, repr=False)

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance of points (shape (m, 2)) to the obstacle: negative inside, shape (m,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.kind == "circle":
            return np.hypot(p[:, 0] - self.center[0], p[:, 1] - self.center[1]) - self.radius
        pts = shapely.points(p)
        d = shapely.distance(self.geometry.exterior, pts)
        inside = shapely.contains_xy(self.geometry, p[:, 0], p[:, 1])
        return np.where(inside, -d, d)

    def distance_to_line(self, xy) -> float:
        """Exact distance from a polyline (shape (m, 2)) to the obstacle; 0 if they intersect."""
        line = shapely.LineString(np.asarray(xy, dtype=float))
        if self.kind == "circle":
            c = shapely.Point(self.center)
            return max(float(shapely.distance(c, line)) - self.radius, 0.0)
        return float(shapely.distance(self.geometry, line))

    def intersects_line(self, xy) -> bool:
        """Whether a polyline (shape (m, 2)) touches or crosses the obstacle (exact)."""
        return self.distance_to_line(xy) <= 0.0

    def nearest_points(self, points):
        """Nearest point of the obstacle's boundary to each point; shape (m, 2)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.kind == "circle":
            d = p - self.center
            r = np.hypot(d[:, 0], d[:, 1])
            r = np.where(r > 0, r, 1.0)
            return self.center + d / r[:, None] * self.radius
        lines = shapely.shortest_line(self.geometry.exterior, shapely.points(p))
        return shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0, :]


def polygon_obstacle(vertices) -> Obstacle:
    """A polygon obstacle from its vertices (shape (m, 2), m >= 3, not self-intersecting)."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise GeometryError(f"a polygon needs at least 3 points [x1, x2], got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise GeometryError("polygon vertices must be finite numbers")
    g = shapely.Polygon(v)
    if not g.is_valid or g.area <= 0:
        raise GeometryError(f"polygon is not simple or has zero area ({shapely.is_valid_reason(g)})")
    return Obstacle("polygon", vertices=v, geometry=g)


def circle_obstacle(center, radius) -> Obstacle:
    """A circular obstacle of centre (2,) and radius > 0."""
    c = np.asarray(center, dtype=float).reshape(2)
    if not (np.all(np.isfinite(c)) and math.isfinite(radius) and radius > 0):
        raise GeometryError(f"a circle needs a finite centre and a positive radius, got {c.tolist()}, {radius}")
    return Obstacle("circle", center=c, radius=float(radius), geometry=shapely.Point(c).buffer(radius, quad_segs=64))

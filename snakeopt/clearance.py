"""Collision geometry: exact distances from backbones and links to obstacles and tunnel walls.

Every feature -- an obstacle, or one wall of a tunnel -- is a union of exact primitives: polygon
edges and straight wall pieces are segments, circular obstacles are discs, the walls of arc pieces
are circular arcs (the offsets of the centreline arc by +-width/2). :class:`Geometry` measures
signed point distances, exact chord distances and, for the exterior NLP, the locally exact
constraint of the nearest primitive (a plane for an edge, a circle for a disc, an arc or a vertex).

A backbone is checked by branch and bound on its chords: the distance between a curve of curvature
at most K and its chord of length h is at most K h^2 / 8 (the sagitta), so the exact distance of a
chord minus its sagitta is a certified lower bound of the clearance over that stretch; stretches
whose bound is not yet decisive are bisected (:meth:`Geometry.curve_clearance`).

The older polyline helpers of :class:`Field` (walls sampled at a fixed spacing, shapely distances)
serve the discrete arm's link checks and baselines.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["Field", "Geometry", "ClearanceReport", "sagitta", "ROW_WIDTH", "UNUSED_ROW"]


def sagitta(kappa_max, h):
    """Largest distance between an arc of curvature <= kappa_max and its chord of length h."""
    return 0.125 * abs(kappa_max) * h * h


@dataclass
class Field:
    """The collision geometry of a problem: obstacles and the walls of every tunnel.

    Parameters
    ----------
    problem : Problem
    wall_spacing : float
        Sampling of the wall polylines as a fraction of the manipulator length (their sagitta is
        added to every clearance bound).
    """

    def __init__(self, problem, wall_spacing=1e-3):
        self.problem = problem
        self.obstacles = list(problem.obstacles)
        self.walls = []  # (tunnel index, LineString, sagitta bound)
        for i, t in enumerate(problem.tunnels):
            h = t.width / 2
            tight = max((abs(k) / (1 - abs(k) * h) for _, k in t.pieces if k != 0), default=0.0)
            n = max(2, int(math.ceil(t.length * (1 + h * t.max_curvature) / (wall_spacing * problem.length))) + 1)
            for w in t.walls(n):
                seg = float(np.max(np.hypot(*np.diff(w, axis=0).T)))
                self.walls.append((i, shapely.LineString(w), sagitta(tight, seg)))
        for ob in self.obstacles:
            shapely.prepare(ob.geometry)
        # every feature as (geometry, kind, tunnel index or -1); circles are handled analytically
        self.features = [(ob, "obstacle", -1) for ob in self.obstacles] + [(w, "wall", i) for i, w, _ in self.walls]
        #: every feature's shapely geometry, in the order of :attr:`features`
        self.geometries = [f.geometry if k == "obstacle" else f for f, k, _ in self.features]

    def polyline_clearance(self, xy) -> float:
        """Certified clearance of a polyline (shape (m, 2): an arm's joints, its links the segments)
        from obstacles and walls: exact to obstacles, the sampled walls minus their sagitta."""
        return min(self.obstacle_distance(xy), self.wall_distance(xy))

    def nearest_planes(self, pieces, k, margin, mids=None):
        """Half-planes (n, k, 3) keeping each of n pieces on the free side of its ``k`` nearest features.

        ``pieces`` is one polyline per piece (a backbone stretch, or an arm's link) used to pick the
        nearest features; ``mids`` (shape (n, 2)), if given, are reference points on them, else each
        polyline's own nearest point to the feature is. Each plane (n1, n2, c: n . x >= c) passes
        through the feature's point nearest to the reference, normal toward it, offset by ``margin``;
        a piece whose whole polyline is on that side is clear of the feature, since the feature lies on
        the other side of the line through its nearest point (for a convex feature). Unused slots are
        (0, 0, -1), which every point meets. Features farther than twice the longest piece's chord
        (+ 0.05) are not used.
        """
        n = len(pieces)
        out = np.zeros((n, k, 3))
        out[:, :, 2] = -1.0
        feats = self.geometries
        if not feats or not n:
            return out
        lines = shapely.linestrings([np.asarray(p) for p in pieces])
        pts = lines if mids is None else shapely.points(np.asarray(mids))
        D = np.array([shapely.distance(g, lines) for g in feats])  # (features, n)
        order = np.argsort(D, axis=0)[:k]
        radius = 2 * max(np.hypot(*(np.asarray(p)[-1] - np.asarray(p)[0])) for p in pieces) + 0.05
        for r in range(order.shape[0]):
            for j in range(n):
                fi = order[r, j]
                if D[fi, j] > radius:
                    continue
                (qx, qy), (px, py) = shapely.get_coordinates(shapely.shortest_line(feats[fi], pts[j]))
                v = np.array([px - qx, py - qy])
                nv = np.hypot(*v)
                if nv <= 1e-12:
                    continue
                nrm = v / nv
                out[j, r] = (nrm[0], nrm[1], nrm @ np.array([qx, qy]) + margin)
        return out

    # -- clearance of polylines ---------------------------------------------------------------
    def obstacle_distance(self, xy) -> float:
        """Exact distance from a polyline (shape (m, 2)) to the nearest obstacle (inf if none)."""
        if not self.obstacles:
            return math.inf
        line = shapely.LineString(xy)
        return min(ob.distance_to_line(xy) if ob.kind == "circle" else float(shapely.distance(ob.geometry, line))
                   for ob in self.obstacles)

    def wall_distance(self, xy, skip=()) -> float:
        """Distance from a polyline to the tunnel walls (minus their sagitta), tunnels in ``skip`` left out."""
        if len(xy) < 2:
            return math.inf
        line = shapely.LineString(xy)
        out = math.inf
        for i, w, sag in self.walls:
            if i in skip:
                continue
            out = min(out, float(shapely.distance(w, line)) - sag)
        return out


# -- exact primitives ---------------------------------------------------------------------------

def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _point_segment(P, A, B):
    """Distances of points P (m, 2) to segments A-B (n, 2): (d (m, n), t (m, n), nearest (m, n, 2))."""
    AB = B - A
    L2 = np.maximum(np.sum(AB * AB, axis=1), 1e-300)
    AP = P[:, None, :] - A[None, :, :]
    t = np.clip(np.sum(AP * AB[None], axis=2) / L2, 0.0, 1.0)
    Q = A[None] + t[..., None] * AB[None]
    return np.hypot(*(P[:, None, :] - Q).transpose(2, 0, 1)), t, Q


def _segment_segment(P0, P1, A, B):
    """Exact distances between chords P0-P1 (m, 2) and segments A-B (n, 2), shape (m, n)."""
    d = np.minimum(_point_segment(P0, A, B)[0], _point_segment(P1, A, B)[0])
    d = np.minimum(d, _point_segment(A, P0, P1)[0].T)
    d = np.minimum(d, _point_segment(B, P0, P1)[0].T)
    r = (P1 - P0)[:, None, :]
    s = (B - A)[None, :, :]
    o1 = _cross(r, A[None] - P0[:, None])
    o2 = _cross(r, B[None] - P0[:, None])
    o3 = _cross(s, P0[:, None] - A[None])
    o4 = _cross(s, P1[:, None] - A[None])
    return np.where((o1 * o2 < 0) & (o3 * o4 < 0), 0.0, d)


def _on_arc(phi, a0, sweep):
    """Whether the polar angles ``phi`` (m, n) lie on arcs starting at ``a0`` sweeping ``sweep`` (n,)."""
    rel = np.mod((phi - a0) * np.sign(sweep), 2 * math.pi)
    return rel <= np.abs(sweep) + 1e-15


def _arc_ends(C, R, a0, sweep):
    e0 = C + R[:, None] * np.stack([np.cos(a0), np.sin(a0)], axis=1)
    e1 = C + R[:, None] * np.stack([np.cos(a0 + sweep), np.sin(a0 + sweep)], axis=1)
    return e0, e1


def _point_arc(P, C, R, a0, sweep):
    """Distances of points (m, 2) to arcs (n): (d (m, n), interior (m, n) bool)."""
    v = P[:, None, :] - C[None]
    r = np.hypot(v[..., 0], v[..., 1])
    inside = _on_arc(np.arctan2(v[..., 1], v[..., 0]), a0, sweep)
    e0, e1 = _arc_ends(C, R, a0, sweep)
    d_end = np.minimum(np.hypot(*(P[:, None] - e0[None]).transpose(2, 0, 1)),
                       np.hypot(*(P[:, None] - e1[None]).transpose(2, 0, 1)))
    return np.where(inside, np.abs(r - R), d_end), inside


def _segment_arc(P0, P1, C, R, a0, sweep):
    """Exact distances between chords P0-P1 (m, 2) and circular arcs (n), shape (m, n).

    The minimum is at an end of one of them, or on the radial line perpendicular to the chord, or
    zero where the chord crosses the arc; every candidate is a distance between a point of each.
    """
    d = np.minimum(_point_arc(P0, C, R, a0, sweep)[0], _point_arc(P1, C, R, a0, sweep)[0])
    e0, e1 = _arc_ends(C, R, a0, sweep)
    d = np.minimum(d, _point_segment(e0, P0, P1)[0].T)
    d = np.minimum(d, _point_segment(e1, P0, P1)[0].T)
    u = P1 - P0
    L = np.maximum(np.hypot(*u.T), 1e-300)
    u = u / L[:, None]
    w = C[None] - P0[:, None]  # (m, n, 2)
    tl = np.sum(w * u[:, None], axis=2)  # foot of the centre on the chord's line (arc length from P0)
    foot = P0[:, None] + np.clip(tl, 0, L[:, None])[..., None] * u[:, None]
    fv = foot - C[None]
    dF = np.hypot(fv[..., 0], fv[..., 1])
    ang = np.arctan2(fv[..., 1], fv[..., 0])
    for sgn, a in ((1.0, ang), (-1.0, ang + math.pi)):
        ok = _on_arc(a, a0, sweep)
        d = np.where(ok, np.minimum(d, np.abs(dF - sgn * R[None]) if sgn > 0 else dF + R[None]), d)
    # crossings of the chord's line with the circle, within the chord and on the arc
    perp = np.hypot(*(P0[:, None] + tl[..., None] * u[:, None] - C[None]).transpose(2, 0, 1))
    half = np.sqrt(np.maximum(R[None] ** 2 - perp**2, 0.0))
    for sgn in (-1.0, 1.0):
        tc = tl + sgn * half
        X = P0[:, None] + tc[..., None] * u[:, None] - C[None]
        hit = (perp <= R[None]) & (tc >= 0) & (tc <= L[:, None]) & _on_arc(np.arctan2(X[..., 1], X[..., 0]), a0, sweep)
        d = np.where(hit, 0.0, d)
    return d


#: Columns of a constraint row: g(x) = wc * sigma * (|x - c| - rho) + n . x - c0 >= 0 (see Geometry.rows).
ROW_WIDTH = 8
UNUSED_ROW = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])


@dataclass(frozen=True)
class ClearanceReport:
    """Result of :meth:`Geometry.curve_clearance` for one stretch of backbone.

    Attributes
    ----------
    lower : float
        Certified lower bound of the distance to every feature (negative: inside a solid obstacle).
    worst_s : float
        Arc length of the smallest distance evaluated (an upper bound of the true minimum there).
    worst : float
        That distance.
    feature : int
        The feature nearest there (-1 if none).
    minima : tuple of (s, feature, distance)
        The local minima, per feature, of the evaluated distances below ``floor + band``.
    """

    lower: float
    worst_s: float
    worst: float
    feature: int
    minima: tuple


class Geometry:
    """Exact collision geometry of a problem: obstacles and tunnel walls as primitives.

    Features are numbered obstacles first (``0 .. n_obstacles - 1``, in file order), then the walls,
    two per tunnel (right then left). ``labels[f]`` names feature f for messages.
    """

    def __init__(self, problem):
        obs = list(problem.obstacles)
        self.n_obstacles = len(obs)
        labels, tunnel_of = [], []
        segA, segB, segO = [], [], []
        cC, cR, cO = [], [], []
        aC, aR, a0, aS, aO = [], [], [], [], []
        self.solids = []  # (feature, prepared polygon)
        for i, ob in enumerate(obs):
            labels.append(f"obstacle {i}")
            tunnel_of.append(-1)
            if ob.kind == "circle":
                cC.append(ob.center)
                cR.append(ob.radius)
                cO.append(i)
            else:
                v = np.asarray(ob.vertices, dtype=float)
                segA.append(v)
                segB.append(np.roll(v, -1, axis=0))
                segO += [i] * len(v)
                g = shapely.Polygon(v)
                shapely.prepare(g)
                self.solids.append((i, g))
        for t_i, t in enumerate(problem.tunnels):
            h = t.width / 2
            breaks = t.breaks
            for side, sgn in (("right", 1.0), ("left", -1.0)):
                f = len(labels)
                labels.append(f"{side} wall of tunnel {t_i}")
                tunnel_of.append(t_i)
                for (l, k), u0 in zip(t.pieces, breaks[:-1]):
                    p0 = t.point(np.array([u0]))[0]
                    th = float(t.heading_at(np.array([u0]))[0])
                    nrm = np.array([math.cos(th), -math.sin(th)])  # right-hand normal
                    if k == 0:
                        p1 = t.point(np.array([u0 + l]))[0]
                        segA.append((p0 + sgn * h * nrm)[None])
                        segB.append((p1 + sgn * h * nrm)[None])
                        segO.append(f)
                    else:
                        c = p0 + nrm / k  # centre of curvature (positive kappa bends to the right)
                        w = p0 + sgn * h * nrm - c
                        aC.append(c)
                        aR.append(abs(sgn * h - 1 / k))
                        a0.append(math.atan2(w[1], w[0]))
                        aS.append(-k * l)  # clockwise turn of the tangent = clockwise polar sweep
                        aO.append(f)
        self.labels = tuple(labels)
        self.tunnel_of = np.array(tunnel_of, dtype=int)
        self.n_features = len(labels)
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros((0, 2))
        self.seg_a, self.seg_b, self.seg_own = cat(segA), cat(segB), np.array(segO, dtype=int)
        self.circ_c = np.array(cC, dtype=float).reshape(-1, 2)
        self.circ_r, self.circ_own = np.array(cR, dtype=float), np.array(cO, dtype=int)
        self.arc_c = np.array(aC, dtype=float).reshape(-1, 2)
        self.arc_r, self.arc_a0 = np.array(aR, dtype=float), np.array(a0, dtype=float)
        self.arc_sweep, self.arc_own = np.array(aS, dtype=float), np.array(aO, dtype=int)

    # -- distances -----------------------------------------------------------------------------
    def _reduce(self, m, parts):
        D = np.full((self.n_features, m), np.inf)
        for own, vals in parts:
            if own.size:
                np.minimum.at(D, own, vals.T)
        return D.T

    def _inside(self, P):
        """(m, n_features) bool: points strictly inside a solid polygon."""
        out = np.zeros((P.shape[0], self.n_features), dtype=bool)
        for f, g in self.solids:
            out[:, f] = shapely.contains_xy(g, P[:, 0], P[:, 1])
        return out

    def point_distances(self, points) -> np.ndarray:
        """Signed distances of points (shape (m, 2)) to every feature, shape (m, n_features); < 0 inside."""
        P = np.asarray(points, dtype=float).reshape(-1, 2)
        parts = [(self.seg_own, _point_segment(P, self.seg_a, self.seg_b)[0])]
        if self.circ_own.size:
            parts.append((self.circ_own, np.hypot(*(P[:, None] - self.circ_c[None]).transpose(2, 0, 1)) - self.circ_r))
        if self.arc_own.size:
            parts.append((self.arc_own, _point_arc(P, self.arc_c, self.arc_r, self.arc_a0, self.arc_sweep)[0]))
        D = self._reduce(P.shape[0], parts)
        return np.where(self._inside(P), -D, D)

    def chord_distances(self, P0, P1) -> np.ndarray:
        """Lower bounds of the distances of chords P0-P1 (each shape (m, 2)) to every feature, shape (m, F).

        Exact for every feature the chord does not enter; negative when an end is inside a solid.
        """
        P0, P1 = np.asarray(P0, dtype=float), np.asarray(P1, dtype=float)
        parts = [(self.seg_own, _segment_segment(P0, P1, self.seg_a, self.seg_b))]
        if self.circ_own.size:
            parts.append((self.circ_own, _point_segment(self.circ_c, P0, P1)[0].T - self.circ_r))
        if self.arc_own.size:
            parts.append((self.arc_own, _segment_arc(P0, P1, self.arc_c, self.arc_r, self.arc_a0, self.arc_sweep)))
        D = self._reduce(P0.shape[0], parts)
        if self.solids:
            ends = np.minimum(self.point_distances(P0), self.point_distances(P1))
            D = np.where(ends < 0, np.minimum(D, ends), D)
        return D

    # -- constraints for the exterior NLP -------------------------------------------------------
    def rows(self, points, per_point, radius, margin, skip=()):
        """Locally exact constraints keeping ``points`` (shape (m, 2)) ``margin`` clear of their nearest features.

        For each point, the ``per_point`` nearest features within ``radius`` each give one row for
        the nearest primitive: a circle obstacle its exact distance (|x - c| - r - margin), a wall
        arc its exact distance from the side the point is on, a polygon edge or straight wall its
        line (n . x - n . q - margin, n the outward normal even from inside), a vertex or wall end
        its exact distance from outside (a circle of radius 0) and, from inside a solid, the plane
        through it facing out. Unused slots hold :data:`UNUSED_ROW` (g = 1).

        Returns
        -------
        rows : ndarray, shape (m, per_point, 8)
            (wc, sigma, c1, c2, rho, n1, n2, c0) with g(x) = wc sigma (|x - c| - rho) + n . x - c0.
        features : ndarray of int, shape (m, per_point)
            The feature of each row, -1 for unused slots.
        """
        P = np.asarray(points, dtype=float).reshape(-1, 2)
        m = P.shape[0]
        rows = np.tile(UNUSED_ROW, (m, per_point, 1))
        feats = np.full((m, per_point), -1, dtype=int)
        D = self.point_distances(P)
        for f in skip:
            D[:, f] = np.inf
        inside = D < 0
        order = np.argsort(D, axis=1)[:, :per_point]
        k_slots = order.shape[1]
        J = np.repeat(np.arange(m)[:, None], k_slots, axis=1)
        Ds = D[J, order]
        valid = np.isfinite(Ds) & (Ds <= radius)
        feats[:, :k_slots] = np.where(valid, order, -1)
        circ_of, seg_groups, arc_groups = self._primitives
        # the nearest straight and arc primitive of every (point, feature): index and distance
        dseg, tseg, qseg = _point_segment(P, self.seg_a, self.seg_b)
        seg_k, seg_d = np.full((m, self.n_features), -1), np.full((m, self.n_features), np.inf)
        for f, idx in seg_groups:
            k = idx[np.argmin(dseg[:, idx], axis=1)]
            seg_k[:, f], seg_d[:, f] = k, dseg[np.arange(m), k]
        arc_k, arc_d = np.full((m, self.n_features), -1), np.full((m, self.n_features), np.inf)
        if self.arc_own.size:
            darc, iarc = _point_arc(P, self.arc_c, self.arc_r, self.arc_a0, self.arc_sweep)
            for f, idx in arc_groups:
                k = idx[np.argmin(darc[:, idx], axis=1)]
                arc_k[:, f], arc_d[:, f] = k, darc[np.arange(m), k]
        ci = circ_of[order]
        circle = valid & (ci >= 0)
        if np.any(circle):
            k = ci[circle]
            rows[:, :k_slots][circle] = np.column_stack([np.ones((k.size, 2)), self.circ_c[k], self.circ_r[k] + margin,
                                                         np.zeros((k.size, 3))])
        sk, ak = seg_k[J, order], arc_k[J, order]
        use_arc = valid & ~circle & (arc_d[J, order] < seg_d[J, order])
        use_seg = valid & ~circle & ~use_arc
        # an arc's interior: its exact distance from the side the point is on
        on_arc = use_arc & (iarc[J, np.maximum(ak, 0)] if self.arc_own.size else False)
        if np.any(on_arc):
            k = ak[on_arc]
            cc, R, p = self.arc_c[k], self.arc_r[k], P[J[on_arc]]
            sig = np.where(np.hypot(*(p - cc).T) >= R, 1.0, -1.0)
            rows[:, :k_slots][on_arc] = np.column_stack([np.ones(k.size), sig, cc, R + sig * margin, np.zeros((k.size, 3))])
        # the nearest point q otherwise: an end of the arc, or the nearest point of the segment
        q = np.zeros((m, k_slots, 2))
        vertex = np.zeros((m, k_slots), dtype=bool)
        q[use_seg] = qseg[J[use_seg], sk[use_seg]]
        t = tseg[J[use_seg], sk[use_seg]]
        vertex[use_seg] = (t <= 0.0) | (t >= 1.0)
        at_end = use_arc & ~on_arc
        if np.any(at_end):
            k = ak[at_end]
            e0, e1 = _arc_ends(self.arc_c[k], self.arc_r[k], self.arc_a0[k], self.arc_sweep[k])
            p = P[J[at_end]]
            q[at_end] = np.where((np.hypot(*(p - e0).T) <= np.hypot(*(p - e1).T))[:, None], e0, e1)
            vertex[at_end] = True
        ins = inside[J, order]
        point = (use_seg | at_end) & vertex & ~ins
        if np.any(point):
            n_pt = int(point.sum())
            rows[:, :k_slots][point] = np.column_stack([np.ones((n_pt, 2)), q[point], np.full(n_pt, margin),
                                                        np.zeros((n_pt, 3))])
        # a polygon edge or straight wall, or an end seen from inside a solid: the plane through q
        # normal to the separating direction (the outward normal from inside)
        jj, rr = np.nonzero((use_seg | at_end) & ~point)
        Q = q[jj, rr]
        V = P[jj] - Q
        NV = np.array([math.hypot(*v) for v in V])
        for i in np.flatnonzero(NV < 1e-14):  # on the boundary: the edge's own normal, facing out of a solid
            j, r = jj[i], rr[i]
            e = self.seg_b[sk[j, r]] - self.seg_a[sk[j, r]] if use_seg[j, r] else np.array([1.0, 0.0])
            v = np.array([e[1], -e[0]])
            probe = Q[i] + 1e-9 * v / max(math.hypot(*v), 1e-300)
            V[i] = -v if self.point_distances(probe[None])[0, order[j, r]] < 0 else v
            NV[i] = math.hypot(*V[i])
        N = np.where(ins[jj, rr][:, None], -V, V) / NV[:, None] if jj.size else np.zeros((0, 2))
        rows[jj, rr] = np.column_stack([np.zeros((jj.size, 5)), N, N[:, 0] * Q[:, 0] + N[:, 1] * Q[:, 1] + margin])
        return rows, feats

    @functools.cached_property
    def _primitives(self):
        """Per feature: its circle's index (-1 if none), and the indices of its segments and arcs."""
        circ_of = np.full(self.n_features, -1, dtype=int)
        circ_of[self.circ_own] = np.arange(self.circ_own.size)
        seg = [(f, np.flatnonzero(self.seg_own == f)) for f in np.unique(self.seg_own)]
        arc = [(f, np.flatnonzero(self.arc_own == f)) for f in np.unique(self.arc_own)]
        return circ_of, seg, arc

    # -- certified clearance of a curve --------------------------------------------------------
    def curve_clearance(self, position, s0, s1, kbound, floor=0.0, skip=(), tol=1e-9, n0=None,
                        band=None, max_depth=48, seeds=()) -> ClearanceReport:
        """Certified clearance of the curve stretch s in [s0, s1] from every feature not in ``skip``.

        Branch and bound on chords: a stretch of length h between samples is within
        ``kbound * h**2 / 8`` of its chord (the sagitta), so the chord's exact distance minus that is
        a lower bound there. Stretches whose bound is below ``min(floor, best) - tol`` (``best`` the
        smallest sampled distance) are bisected, so on return either the lower bound is within
        ``tol`` of the true minimum, or it keeps ``floor - tol`` (then it is a lower bound, not
        refined further), or some sampled point is closer than ``floor - tol``.

        Parameters
        ----------
        position : callable
            s (shape (k,)) -> points (shape (k, 2)).
        kbound : float
            Upper bound of |kappa| on the stretch.
        floor : float
            The clearance that must be kept (the margin); local minima below ``floor + band`` are
            reported per feature.
        skip : iterable of int
            Features left out (an interior segment's own tunnel walls).
        seeds : iterable of float
            Arc lengths where the minimum is expected (known contacts): a grid refined geometrically
            towards each is added to the first samples, so the bisection does not have to get there
            level by level. The result is certified all the same; seeds only save work.
        """
        keep = np.ones(self.n_features, dtype=bool)
        keep[list(skip)] = False
        if not np.any(keep) or s1 <= s0:
            return ClearanceReport(math.inf, s0, math.inf, -1, ())
        if n0 is None:
            n0 = 16
        band = (s1 - s0) * 1e-3 if band is None else band

        def dist(P):
            D = self.point_distances(P)
            D[:, ~keep] = np.inf
            return D

        s = np.linspace(s0, s1, n0 + 1)
        # distinct, and few: each adds 31 samples; the bound does not depend on them
        seeds = sorted({float(u) for u in seeds if s0 < u < s1})[:64]
        if seeds:
            h = (s1 - s0) / n0
            ladder = h * 2.0 ** -np.arange(1, 16)  # h/2 ... h/32768 on each side of a seed
            extra = np.concatenate([u + np.concatenate([-ladder, [0.0], ladder]) for u in seeds])
            s = np.unique(np.concatenate([s, extra[(extra > s0) & (extra < s1)]]))
        P = position(s)
        Dp = dist(P)
        seen_s, seen_D = [s], [Dp]
        a, b, Pa, Pb, Da, Db = s[:-1], s[1:], P[:-1], P[1:], Dp[:-1], Dp[1:]
        lower = math.inf
        best = float(np.min(Dp))
        for _ in range(max_depth):
            h = b - a
            C = self.chord_distances(Pa, Pb)
            C[:, ~keep] = np.inf
            lb = np.min(C, axis=1) - sagitta(kbound, h)
            need = lb < min(floor, best) - tol
            if not np.any(need):
                lower = min(lower, float(np.min(lb)))
                break
            lower = min(lower, float(np.min(lb[~need]))) if np.any(~need) else lower
            a, b, Pa, Pb, Da, Db = a[need], b[need], Pa[need], Pb[need], Da[need], Db[need]
            if float(np.max(b - a)) <= 1e-13 * max(1.0, abs(s1)):
                lower = min(lower, float(np.min(lb[need])))
                break
            m = 0.5 * (a + b)
            Pm = position(m)
            Dm = dist(Pm)
            seen_s.append(m)
            seen_D.append(Dm)
            best = min(best, float(np.min(Dm)))
            a, b = np.concatenate([a, m]), np.concatenate([m, b])
            Pa, Pb = np.concatenate([Pa, Pm]), np.concatenate([Pm, Pb])
            Da, Db = np.concatenate([Da, Dm]), np.concatenate([Dm, Db])
        else:
            lower = min(lower, best - sagitta(kbound, float(np.max(b - a))))
        S = np.concatenate(seen_s)
        D = np.concatenate(seen_D)
        o = np.argsort(S, kind="stable")
        S, D = S[o], D[o]
        k = np.unravel_index(int(np.argmin(D)), D.shape)
        minima = []
        for f in np.flatnonzero(keep):
            d = D[:, f]
            if not np.any(d < floor + band):
                continue
            lo = np.r_[True, d[1:] <= d[:-1]] & np.r_[d[:-1] < d[1:], True]
            for i in np.flatnonzero(lo & (d < floor + band)):
                minima.append((float(S[i]), int(f), float(d[i])))
        return ClearanceReport(min(lower, best), float(S[k[0]]), float(D[k]), int(k[1]), tuple(minima))

"""Certification geometry: exact distances from backbones and links to obstacles and tunnel walls.

Polygons and circles are exact (shapely / closed form). Curves -- the backbone and the tunnel walls
-- are polylines sampled at spacing h; the distance between a curve of curvature at most K and its
chord polyline is at most K h^2 / 8 (the sagitta), and every clearance reported here subtracts that
bound, so it is a certified lower bound of the true clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["Field", "sagitta"]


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
        Sampling of the wall polylines (their sagitta is added to every clearance bound).
    """

    def __init__(self, problem, wall_spacing=1e-3):
        self.problem = problem
        self.obstacles = list(problem.obstacles)
        self.walls = []  # (tunnel index, LineString, sagitta bound)
        for i, t in enumerate(problem.tunnels):
            h = t.width / 2
            tight = max((abs(k) / (1 - abs(k) * h) for _, k in t.pieces if k != 0), default=0.0)
            n = max(2, int(math.ceil(t.length * (1 + h * t.max_curvature) / wall_spacing)) + 1)
            for w in t.walls(n):
                seg = float(np.max(np.hypot(*np.diff(w, axis=0).T)))
                self.walls.append((i, shapely.LineString(w), sagitta(tight, seg)))
        for ob in self.obstacles:
            shapely.prepare(ob.geometry)
        # every feature as (geometry, kind, tunnel index or -1); circles are handled analytically
        self.features = [(ob, "obstacle", -1) for ob in self.obstacles] + [(w, "wall", i) for i, w, _ in self.walls]
        self._bounds = [f.geometry.bounds if k == "obstacle" else f.bounds for f, k, _ in self.features]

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

    # -- linearized constraints for the NLP ----------------------------------------------------
    def half_planes(self, points, per_point, radius, margin, skip_walls_near=None):
        """Half-planes n . x >= c keeping ``points`` (shape (m, 2)) ``margin`` clear of their nearest features.

        For each point, the ``per_point`` nearest features (obstacles and walls) within ``radius``
        give the plane through the feature's nearest point q with unit normal n = (p - q) / |p - q|,
        offset by the margin: n . x >= n . q + margin. Unused slots never bind (0 . x >= -1).

        Returns
        -------
        ndarray, shape (m * per_point, 3)
            Rows (n1, n2, c).
        """
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        m = p.shape[0]
        out = np.zeros((m, per_point, 3))
        out[:, :, 2] = -1.0
        # only features whose bounding box comes within ``radius`` of the points' box
        lo, hi = p.min(axis=0) - radius, p.max(axis=0) + radius
        near = [f for f, b in zip(self.features, self._bounds)
                if b[0] <= hi[0] and b[2] >= lo[0] and b[1] <= hi[1] and b[3] >= lo[1]]
        if not near:
            return out.reshape(-1, 3)
        pts = shapely.points(p)
        D = np.empty((len(near), m))
        Q = np.empty((len(near), m, 2))
        for i, (feat, kind, _) in enumerate(near):
            if kind == "obstacle" and feat.kind == "circle":
                Q[i] = feat.nearest_points(p)
                D[i] = np.hypot(*(p - feat.center).T) - feat.radius
                continue
            geom = feat.geometry.exterior if kind == "obstacle" else feat
            Q[i] = shapely.get_coordinates(shapely.shortest_line(geom, pts)).reshape(-1, 2, 2)[:, 0, :]
            d = np.hypot(*(p - Q[i]).T)
            if kind == "obstacle":
                d = np.where(shapely.contains_xy(feat.geometry, p[:, 0], p[:, 1]), -d, d)
            D[i] = d
        order = np.argsort(D, axis=0)[:per_point]  # (r, m)
        cols = np.arange(m)
        for r in range(order.shape[0]):
            f = order[r]
            d = D[f, cols]
            q = Q[f, cols]
            v = p - q
            nv = np.hypot(*v.T)
            ok = (d <= radius) & (nv >= 1e-12)
            n = np.where((d >= 0)[:, None], 1.0, -1.0) * v / np.where(nv > 0, nv, 1.0)[:, None]
            c = np.sum(n * q, axis=1) + margin
            out[ok, r, 0], out[ok, r, 1], out[ok, r, 2] = n[ok, 0], n[ok, 1], c[ok]
        return out.reshape(-1, 3)
        dists, nears = [], []
        pts = shapely.points(p)
        for feat, kind, _ in self.features:
            if kind == "obstacle" and feat.kind == "circle":
                q = feat.nearest_points(p)
                d = np.hypot(*(p - feat.center).T) - feat.radius
            else:
                geom = feat.geometry.exterior if kind == "obstacle" else feat
                lines = shapely.shortest_line(geom, pts)
                q = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0, :]
                d = shapely.distance(geom, pts)
                if kind == "obstacle":
                    inside = shapely.contains_xy(feat.geometry, p[:, 0], p[:, 1])
                    d = np.where(inside, -d, d)
            dists.append(d)
            nears.append(q)
        D = np.array(dists)  # (features, m)
        Q = np.array(nears)  # (features, m, 2)
        order = np.argsort(D, axis=0)
        for j in range(m):
            for r in range(min(per_point, D.shape[0])):
                f = order[r, j]
                if D[f, j] > radius:
                    break
                v = p[j] - Q[f, j]
                nv = np.hypot(*v)
                if nv < 1e-12:
                    continue
                n = v / nv if D[f, j] >= 0 else -v / nv
                out[j, r] = (n[0], n[1], float(n @ Q[f, j]) + margin)
        return out.reshape(-1, 3)

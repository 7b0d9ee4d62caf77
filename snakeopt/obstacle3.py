"""Spatial obstacles: spheres, boxes, capsules, cylinders, prisms, convex polyhedra, triangle meshes.

Every obstacle gives the exact signed distance of points (negative inside) and the nearest point
of its surface; spheres, boxes, capsules and cylinders by closed forms, polyhedra and meshes by
trimesh's exact point-triangle distances (its ``closest_point``) with the sign from the hull's
half-spaces (a polyhedron) or trimesh's ray-parity test (a closed mesh). Distances of a whole
backbone use these at samples, less the chord sagitta bound, as the planar certificate does.

For the exterior NLP an obstacle gives a *row* at a linearization point x0 (:meth:`row`): the
constraint g(x) = wc (|P_u (x - c)| - rho) + n . x - c0 >= 0 of :func:`row_value`, P_u the projection
off the unit axis u (the identity when u = 0). A sphere's row is exact (wc = 1, c its centre, u = 0,
rho its radius plus the margin). A capsule's or cylinder's row, where x0's nearest point is on the
round side, is the *line row*: the distance from the axis line (c = a, u the axis) less radius plus
margin; both solids lie inside the infinite cylinder about that line, so the row is conservative
everywhere and exact wherever the nearest point stays on the side, which is where a contact sits.
Every other row is the plane through the obstacle's nearest point to x0, normal to the separating
direction, offset by the margin. For a convex obstacle that plane supports it, so the row is
conservative: g(x) >= 0 implies the true clearance is at least the margin, at every x; and at x0
it is the true clearance less the margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import GeometryError

__all__ = ["nearest_distance", "Sphere", "Box", "Capsule", "Cylinder", "Prism", "Polyhedron", "Mesh", "ROW3_WIDTH",
           "UNUSED_ROW3", "row_value", "load_mesh"]

#: Columns of a spatial obstacle row: wc, c (3), rho, n (3), c0, u (3).
ROW3_WIDTH = 12
#: A row that never binds: g = 1 everywhere.
UNUSED_ROW3 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0])


def nearest_distance(obstacles, points):
    """The signed distance of each point (shape (m, 3)) from the nearest of ``obstacles``; shape (m,)."""
    return np.min([o.signed_distance(points) for o in obstacles], axis=0)


def row_value(rows, x, xp=np):
    """g of rows (shape (m, ROW3_WIDTH) numeric, or (ROW3_WIDTH, m) columns symbolic) at points x.

    Numeric: ``x`` shape (m, 3), returns shape (m,). Symbolic (``xp=casadi``): ``rows`` columns
    and ``x`` a tuple of 3 components each shape (m, 1).
    """
    if xp is np:
        rows, x = np.asarray(rows, dtype=float), np.asarray(x, dtype=float)
        w = x - rows[:, 1:4]
        u = rows[:, 9:12]
        perp = w - np.sum(w * u, axis=1)[:, None] * u
        dist = np.sqrt(np.sum(perp ** 2, axis=1) + 1e-24)
        return rows[:, 0] * (dist - rows[:, 4]) + np.sum(rows[:, 5:8] * x, axis=1) - rows[:, 8]
    wc, c1, c2, c3, rho, n1, n2, n3, c0, u1, u2, u3 = (rows[i, :].T for i in range(ROW3_WIDTH))
    w1, w2, w3 = x[0] - c1, x[1] - c2, x[2] - c3
    along = w1 * u1 + w2 * u2 + w3 * u3
    p1, p2, p3 = w1 - along * u1, w2 - along * u2, w3 - along * u3
    dist = xp.sqrt(p1 ** 2 + p2 ** 2 + p3 ** 2 + 1e-24)
    return wc * (dist - rho) + n1 * x[0] + n2 * x[1] + n3 * x[2] - c0


def _line_rows(obstacle, points, margin, side):
    """Rows of a capsule or cylinder at points: the line row where ``side`` (the nearest point on
    the round side), the supporting plane elsewhere; shape (m, ROW3_WIDTH)."""
    out = _Obstacle.rows(obstacle, points, margin)
    if np.any(side):
        ab = obstacle.b - obstacle.a
        out[side] = np.concatenate([[1.0], obstacle.a, [obstacle.radius + margin], [0.0] * 4, ab / np.linalg.norm(ab)])
    return out


def _points(points):
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p.reshape(1, 3)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (m, 3), got {p.shape}")
    return p


def _rotation(R):
    R = np.eye(3) if R is None else np.asarray(R, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-9) or np.linalg.det(R) <= 0:
        raise GeometryError("rotation must be a proper rotation matrix (orthonormal, det +1)")
    return R


class _Obstacle:
    """Shared queries: the plane rows from the nearest surface points and signed distances."""

    def rows(self, points, margin=0.0):
        """The NLP rows at points x0 (shape (m, 3); see the module notes), shape (m, ROW3_WIDTH)."""
        P = _points(points)
        q = self.nearest_points(P)
        d = self.signed_distance(P)
        sep = P - q
        nl = np.linalg.norm(sep, axis=1)
        out = np.zeros((P.shape[0], ROW3_WIDTH))
        on = nl == 0.0
        n = sep / np.where(on, 1.0, nl)[:, None] * np.where(d >= 0, 1.0, -1.0)[:, None]
        out[:, 5:8] = n
        out[:, 8] = np.sum(n * q, axis=1) + margin
        out[on, 8] = 1.0  # on the surface: no direction to separate along, g = -1 until moved
        return out

    def row(self, x0, margin=0.0):
        """The NLP row at one point x0, shape (ROW3_WIDTH,)."""
        return self.rows(np.asarray(x0, dtype=float).reshape(1, 3), margin)[0]


@dataclass(frozen=True)
class Sphere(_Obstacle):
    """A ball of ``radius`` about ``center`` (shape (3,))."""

    center: np.ndarray
    radius: float

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float).reshape(3)
        if not (np.all(np.isfinite(c)) and math.isfinite(self.radius) and self.radius > 0):
            raise GeometryError(f"a sphere needs a finite centre and a positive radius, got {c.tolist()}, {self.radius}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", float(self.radius))

    def signed_distance(self, points):
        """Signed distance of points (m, 3) to the ball: negative inside; shape (m,)."""
        return np.linalg.norm(_points(points) - self.center, axis=1) - self.radius

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        d = _points(points) - self.center
        r = np.linalg.norm(d, axis=1)
        r = np.where(r > 0, r, 1.0)
        return self.center + d / r[:, None] * self.radius

    def rows(self, points, margin=0.0):
        """The exact row, whatever the point: |x - c| - (radius + margin) >= 0; shape (m, ROW3_WIDTH)."""
        row = np.concatenate([[1.0], self.center, [self.radius + margin], [0.0, 0.0, 0.0], [0.0], [0.0, 0.0, 0.0]])
        return np.tile(row, (_points(points).shape[0], 1))


@dataclass(frozen=True)
class Box(_Obstacle):
    """A box of half-extents ``half`` (shape (3,)) about ``center``, its axes the columns of ``rotation``."""

    center: np.ndarray
    half: np.ndarray
    rotation: np.ndarray | None = None

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float).reshape(3)
        h = np.asarray(self.half, dtype=float).reshape(3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(h)) and np.all(h > 0)):
            raise GeometryError(f"a box needs a finite centre and positive half-extents, got {c.tolist()}, {h.tolist()}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "half", h)
        object.__setattr__(self, "rotation", _rotation(self.rotation))

    def _local(self, points):
        return (_points(points) - self.center) @ self.rotation

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        q = np.abs(self._local(points)) - self.half
        out = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return out + np.minimum(np.max(q, axis=1), 0.0)

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        p = self._local(points)
        q = np.clip(p, -self.half, self.half)
        inside = np.all(np.abs(p) < self.half, axis=1)
        if np.any(inside):
            pi = p[inside]
            gap = self.half - np.abs(pi)
            k = np.argmin(gap, axis=1)
            qi = pi.copy()
            rows = np.arange(pi.shape[0])
            qi[rows, k] = np.copysign(self.half[k], pi[rows, k])
            q[inside] = qi
        return self.center + q @ self.rotation.T


def _segment_solid(obj, what):
    """Check and set the ends ``a``, ``b`` (shape (3,)) and the ``radius`` of a capsule or cylinder."""
    a, b = (np.asarray(v, dtype=float).reshape(3) for v in (obj.a, obj.b))
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and math.isfinite(obj.radius) and obj.radius > 0):
        raise GeometryError(f"{what} needs finite ends and a positive radius")
    object.__setattr__(obj, "a", a)
    object.__setattr__(obj, "b", b)
    object.__setattr__(obj, "radius", float(obj.radius))


def _perpendicular(axis):
    """A unit vector normal to ``axis`` (any, for a zero axis): where a point on the axis looks out."""
    axis = np.asarray(axis, dtype=float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) <= 0.9 * max(float(np.linalg.norm(axis)), 1e-300) else \
        np.array([0.0, 1.0, 0.0])
    perp = np.cross(axis if np.linalg.norm(axis) > 0 else np.array([0.0, 0.0, 1.0]), ref)
    return perp / np.linalg.norm(perp)


@dataclass(frozen=True)
class Capsule(_Obstacle):
    """All points within ``radius`` of the segment from ``a`` to ``b`` (shape (3,) each)."""

    a: np.ndarray
    b: np.ndarray
    radius: float

    def __post_init__(self):
        _segment_solid(self, "a capsule")

    def _axis_points(self, points):
        p = _points(points)
        ab = self.b - self.a
        L2 = float(ab @ ab)
        t = np.zeros(p.shape[0]) if L2 == 0 else np.clip((p - self.a) @ ab / L2, 0.0, 1.0)
        return p, self.a + t[:, None] * ab

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        p, c = self._axis_points(points)
        return np.linalg.norm(p - c, axis=1) - self.radius

    def rows(self, points, margin=0.0):
        """The line row where the nearest axis point is inside the segment, else the supporting
        plane (see the module notes); shape (m, ROW3_WIDTH)."""
        p = _points(points)
        ab = self.b - self.a
        L2 = float(ab @ ab)
        if L2 == 0:  # a ball: its exact row
            return Sphere(self.a, self.radius).rows(p, margin)
        t = (p - self.a) @ ab / L2
        return _line_rows(self, p, margin, (t > 0.0) & (t < 1.0))

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3) (on the axis, any direction: a point of the surface)."""
        p, c = self._axis_points(points)
        d = p - c
        r = np.linalg.norm(d, axis=1)
        # a point within rounding of the axis: p - c is noise of any direction; look out sideways
        on_axis = r <= 1e-12 * (np.linalg.norm(p - self.a, axis=1) + self.radius)
        d = np.where(on_axis[:, None], _perpendicular(self.b - self.a), d)
        return c + d / np.linalg.norm(d, axis=1)[:, None] * self.radius


@dataclass(frozen=True)
class Cylinder(_Obstacle):
    """A solid cylinder of ``radius`` with flat ends at ``a`` and ``b`` (shape (3,) each)."""

    a: np.ndarray
    b: np.ndarray
    radius: float

    def __post_init__(self):
        _segment_solid(self, "a cylinder")
        if not np.linalg.norm(self.b - self.a) > 0:
            raise GeometryError("a cylinder's ends must differ")

    def _parts(self, points):
        p = _points(points)
        ab = self.b - self.a
        L = float(np.linalg.norm(ab))
        e = ab / L
        mid = 0.5 * (self.a + self.b)
        z = (p - mid) @ e
        radial = (p - mid) - z[:, None] * e
        r = np.linalg.norm(radial, axis=1)
        return p, mid, e, L / 2, z, radial, r

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        _, _, _, H, z, _, r = self._parts(points)
        dr, dz = r - self.radius, np.abs(z) - H
        return np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0.0)

    def rows(self, points, margin=0.0):
        """The line row where the nearest point is on the round side (outside, between the ends),
        else the supporting plane (see the module notes); shape (m, ROW3_WIDTH)."""
        p, _, _, H, z, _, r = self._parts(points)
        return _line_rows(self, p, margin, (np.abs(z) < H) & (r >= self.radius))

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        p, mid, e, H, z, radial, r = self._parts(points)
        # within rounding of the axis the radial part is noise of any direction: look out sideways
        on_axis = r <= 1e-12 * (np.linalg.norm(p - mid, axis=1) + self.radius)
        u = np.where(on_axis[:, None], _perpendicular(e), radial / np.where(on_axis, 1.0, r)[:, None])
        dr, dz = r - self.radius, np.abs(z) - H
        inside = (dr < 0) & (dz < 0)
        rc = np.where(inside & (dr >= dz), self.radius, np.minimum(r, self.radius))
        zc = np.where(inside & (dz > dr), np.copysign(H, z), np.clip(z, -H, H))
        return mid + zc[:, None] * e + rc[:, None] * u


@dataclass(frozen=True)
class Prism(_Obstacle):
    """A polygon (shape (k, 2) in the x1-x2 plane, convex or not) extruded over x3 in [z0, z1]:
    a planar obstacle in space. Distances are exact: shapely's in the plane, combined with the
    extent in x3 as for a cylinder."""

    vertices: np.ndarray
    z0: float
    z1: float
    polygon: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        import shapely

        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise GeometryError(f"a prism needs at least 3 finite points [x1, x2], got shape {v.shape}")
        g = shapely.Polygon(v)
        if not g.is_valid or g.area <= 0:
            raise GeometryError(f"the prism's polygon is not simple or has no area ({shapely.is_valid_reason(g)})")
        if not (math.isfinite(self.z0) and math.isfinite(self.z1) and self.z1 > self.z0):
            raise GeometryError(f"a prism needs z0 < z1, got {self.z0}, {self.z1}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "polygon", g)

    def _plane(self, P, nearest=True):
        """The signed distance in the plane (negative inside the outline) and, with ``nearest``,
        the outline's nearest points (else None)."""
        import shapely

        pts = shapely.points(P[:, :2])
        d = shapely.distance(self.polygon.exterior, pts)
        inside = shapely.contains_xy(self.polygon, P[:, 0], P[:, 1])
        q = None
        if nearest:
            q = shapely.get_coordinates(shapely.shortest_line(self.polygon.exterior, pts)).reshape(-1, 2, 2)[:, 0, :]
        return np.where(inside, -d, d), q

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        P = _points(points)
        dr, _ = self._plane(P, nearest=False)
        mid, H = 0.5 * (self.z0 + self.z1), 0.5 * (self.z1 - self.z0)
        dz = np.abs(P[:, 2] - mid) - H
        return np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0.0)

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        P = _points(points)
        dr, q = self._plane(P)
        mid, H = 0.5 * (self.z0 + self.z1), 0.5 * (self.z1 - self.z0)
        dz = np.abs(P[:, 2] - mid) - H
        inside = (dr < 0) & (dz < 0)
        # outside or on the side: the plane's nearest point (or the point itself inside the outline)
        xy = np.where(((dr >= 0) | (inside & (dr >= dz)))[:, None], q, P[:, :2])
        z = np.where(inside & (dz > dr), mid + np.copysign(H, P[:, 2] - mid), np.clip(P[:, 2], self.z0, self.z1))
        return np.column_stack([xy, z])


def load_mesh(source, file_type=None, name=None):
    """A trimesh mesh from a file path, or from the bytes of a file with its ``file_type`` (stl, obj,
    ply, off): bytes are parsed without a resolver, so nothing beside the file (an OBJ's materials) is
    opened. GeometryError, in one line, if it cannot be read or has no triangles."""
    import io

    import trimesh

    label = name or str(source) if not isinstance(source, (bytes, bytearray)) else (name or "<bytes>")
    try:
        if isinstance(source, (bytes, bytearray)):
            mesh = trimesh.load(io.BytesIO(bytes(source)), file_type=file_type, force="mesh", process=True,
                                resolver=None)
        else:
            mesh = trimesh.load(str(source), force="mesh")
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise GeometryError(f"{label}: not a triangle mesh trimesh can read ({type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:200]})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise GeometryError(f"{label}: no triangles in the file")
    return mesh


#: Points per call of trimesh's closest_point: a point equidistant from many triangles (inside a
#: hollow shell) makes it compare against all of them, so memory grows with points x triangles.
CLOSEST_CHUNK = 16


def _closest_chunked(mesh, p):
    """trimesh's exact closest points and distances, CLOSEST_CHUNK points at a time."""
    import trimesh

    q, d = np.empty((p.shape[0], 3)), np.empty(p.shape[0])
    for a in range(0, p.shape[0], CLOSEST_CHUNK):
        qq, dd, _ = trimesh.proximity.closest_point(mesh, p[a:a + CLOSEST_CHUNK])
        q[a:a + CLOSEST_CHUNK], d[a:a + CLOSEST_CHUNK] = qq, dd
    return q, d


@dataclass(frozen=True)
class Mesh(_Obstacle):
    """A closed triangle mesh (trimesh): exact distances to its triangles, inside by ray parity.

    Parameters
    ----------
    vertices : array_like, shape (v, 3)
    faces : array_like of int, shape (f, 3)
    """

    vertices: np.ndarray
    faces: np.ndarray
    mesh: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        import trimesh

        v = np.asarray(self.vertices, dtype=float)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise GeometryError(f"mesh vertices must be finite, shape (v, 3), got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.size == 0 or f.dtype.kind not in "iu" or f.min() < 0 or f.max() >= len(v):
            raise GeometryError("mesh faces must be (f, 3) vertex indices within the vertices")
        mesh = trimesh.Trimesh(v, f, process=False)
        if not mesh.is_watertight:
            raise GeometryError("a mesh obstacle must be closed (watertight), so that inside is defined")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "mesh", mesh)

    def _closest(self, points):
        p = _points(points)
        q, d = _closest_chunked(self.mesh, p)
        return p, q, d

    def _inside(self, p):
        return np.asarray(self.mesh.contains(p), dtype=bool)

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        p, _, d = self._closest(points)
        return np.where(self._inside(p), -d, d)

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        return self._closest(points)[1]


@dataclass(frozen=True)
class Polyhedron(_Obstacle):
    """The convex hull of a point set (shape (m, 3), not all in one plane)."""

    points: np.ndarray
    mesh: object = field(init=False, repr=False, compare=False)
    equations: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        from scipy.spatial import ConvexHull, QhullError
        import trimesh

        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4 or not np.all(np.isfinite(p)):
            raise GeometryError(f"a polyhedron needs at least 4 finite points [x1, x2, x3], got shape {p.shape}")
        try:
            hull = ConvexHull(p)
        except QhullError:
            raise GeometryError("the polyhedron's points lie in one plane (no volume)") from None
        if hull.volume <= 0:
            raise GeometryError("the polyhedron has no volume")
        mesh = trimesh.Trimesh(p, hull.simplices, process=True)
        mesh.fix_normals()
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "mesh", mesh)
        object.__setattr__(self, "equations", hull.equations)

    def signed_distance(self, points):
        """Signed distance (negative inside), shape (m,)."""
        p = _points(points)
        _, d = _closest_chunked(self.mesh, p)
        plane = p @ self.equations[:, :3].T + self.equations[:, 3]
        inside = np.all(plane < 0, axis=1)
        # inside a convex hull the distance to the surface is the nearest facet plane's
        return np.where(inside, np.max(plane, axis=1), np.asarray(d))

    def nearest_points(self, points):
        """Nearest surface points, shape (m, 3)."""
        return _closest_chunked(self.mesh, _points(points))[0]

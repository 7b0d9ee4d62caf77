"""Spatial obstacles against coal (a second library's exact distances) and their NLP rows."""

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from snakeopt import lie
from snakeopt.errors import GeometryError
from snakeopt.obstacle3 import Box, Capsule, Cylinder, Mesh, Polyhedron, Sphere, load_mesh, row_value

coal = pytest.importorskip("coal")  # in the test extra; importorskip only names it

R = lie.rotation_matrix(lie.exp_twist((0.3, -0.5, 0.9, 0.0, 0.0, 0.0)))
C = np.array([0.1, 0.2, 0.3])
HULL_POINTS = np.random.default_rng(5).normal(size=(30, 3))


def _bvh(vertices, faces):
    m = coal.BVHModelOBBRSS()
    vs, ts = coal.StdVec_Vec3s(), coal.StdVec_Triangle()
    for v in np.asarray(vertices, dtype=float):
        vs.append(v)
    for f in faces:
        ts.append(coal.Triangle(*map(int, f)))
    m.beginModel(len(faces), len(vertices))
    m.addSubModel(vs, ts)
    m.endModel()
    return m


def _coal_distance(geom, Rg, tg, points):
    out = []
    for x in points:
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.gjk_tolerance = 1e-15
        out.append(coal.distance(geom, coal.Transform3s(Rg, tg), coal.Sphere(0.0), coal.Transform3s(np.eye(3), x),
                                 req, res))
    return np.array(out)


def _cases():
    poly = Polyhedron(HULL_POINTS)
    box_mesh = trimesh.creation.box(extents=(0.6, 1.0, 1.4))
    return [
        ("sphere", Sphere(C, 0.5), lambda: (coal.Sphere(0.5), np.eye(3), C)),
        ("box", Box(C, [0.3, 0.5, 0.7], R), lambda: (coal.Box(0.6, 1.0, 1.4), R, C)),
        ("capsule", Capsule(C - 0.4 * R[:, 2], C + 0.4 * R[:, 2], 0.3), lambda: (coal.Capsule(0.3, 0.8), R, C)),
        ("cylinder", Cylinder(C - 0.4 * R[:, 2], C + 0.4 * R[:, 2], 0.3), lambda: (coal.Cylinder(0.3, 0.8), R, C)),
        ("polyhedron", poly, lambda: (_bvh(poly.mesh.vertices, poly.mesh.faces), np.eye(3), np.zeros(3))),
        ("mesh", Mesh(box_mesh.vertices @ R.T + C, box_mesh.faces),
         lambda: (_bvh(box_mesh.vertices, box_mesh.faces), R, C)),
    ]


CASES = _cases()
POINTS = np.random.default_rng(0).normal(size=(300, 3)) * 1.5


@pytest.mark.parametrize("name, obstacle, ref", CASES, ids=[c[0] for c in CASES])
def test_distances_outside_match_coal(name, obstacle, ref):
    d = obstacle.signed_distance(POINTS)
    out = d > 1e-9
    assert out.sum() > 100
    assert np.allclose(d[out], _coal_distance(*ref(), POINTS[out]), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name, obstacle, ref", CASES, ids=[c[0] for c in CASES])
def test_nearest_points_are_on_the_surface_at_the_distance(name, obstacle, ref):
    q = obstacle.nearest_points(POINTS)
    d = obstacle.signed_distance(POINTS)
    assert np.allclose(obstacle.signed_distance(q), 0.0, atol=1e-12, rtol=0)
    assert np.allclose(np.linalg.norm(POINTS - q, axis=1), np.abs(d), atol=1e-12, rtol=0)


def test_inside_is_negative_by_an_independent_test():
    rng = np.random.default_rng(4)
    P = np.concatenate([POINTS, C + rng.normal(size=(200, 3)) * 0.3, rng.normal(size=(100, 3)) * 0.5])
    inside = {
        "sphere": np.linalg.norm(P - C, axis=1) < 0.5,
        "box": np.all(np.abs((P - C) @ R) < [0.3, 0.5, 0.7], axis=1),
        "polyhedron": Delaunay(HULL_POINTS).find_simplex(P) >= 0,
        "mesh": np.all(np.abs((P - C) @ R) < [0.3, 0.5, 0.7], axis=1),
    }
    local = (P - C) @ R
    inside["cylinder"] = (np.hypot(local[:, 0], local[:, 1]) < 0.3) & (np.abs(local[:, 2]) < 0.4)
    z = np.clip(local[:, 2], -0.4, 0.4)
    inside["capsule"] = np.linalg.norm(local - np.c_[np.zeros((len(z), 2)), z], axis=1) < 0.3
    for name, obstacle, _ in CASES:
        assert 10 < inside[name].sum() < len(P) - 10
        assert np.array_equal(obstacle.signed_distance(P) < 0, inside[name]), name
    # inside a box the depth is the nearest face's
    box = CASES[1][1]
    p = C + R @ np.array([0.1, -0.3, 0.5])
    assert math.isclose(box.signed_distance(p[None])[0], -0.2, abs_tol=1e-15)


@pytest.mark.parametrize("name, obstacle, ref", CASES[1:5], ids=[c[0] for c in CASES[1:5]])
def test_a_convex_obstacles_row_is_exact_at_its_point_and_conservative_elsewhere(name, obstacle, ref):
    margin = 0.01
    rng = np.random.default_rng(2)
    for x0 in POINTS[obstacle.signed_distance(POINTS) > 0.05][:10]:
        row = obstacle.row(x0, margin)
        at = row_value(row[None], x0[None])[0]
        assert math.isclose(at, obstacle.signed_distance(x0[None])[0] - margin, abs_tol=1e-12)
        xs = x0 + rng.normal(size=(200, 3)) * 0.5
        assert np.all(row_value(np.tile(row, (200, 1)), xs) <= obstacle.signed_distance(xs) - margin + 1e-12)


def test_a_spheres_row_is_its_exact_clearance():
    s = CASES[0][1]
    rows = np.tile(s.row(np.zeros(3), 0.02), (len(POINTS), 1))
    assert np.allclose(row_value(rows, POINTS), s.signed_distance(POINTS) - 0.02, atol=1e-12, rtol=0)


def test_a_mesh_from_an_stl_file(tmp_path):
    box = trimesh.creation.box(extents=(0.6, 1.0, 1.4))
    path = tmp_path / "box.stl"
    box.export(path)
    m = load_mesh(path)
    mesh = Mesh(m.vertices, m.faces)
    ref = Box(np.zeros(3), [0.3, 0.5, 0.7])
    # STL stores float32 vertices: 0.3 becomes 0.30000001192...
    assert np.allclose(mesh.signed_distance(POINTS), ref.signed_distance(POINTS), atol=3e-8, rtol=0)
    bad = tmp_path / "bad.stl"
    bad.write_text("solid nothing\nendsolid\n")
    with pytest.raises(GeometryError, match="bad.stl"):
        load_mesh(bad)


@pytest.mark.parametrize("build, match", [
    (lambda: Sphere([0, 0, 0], 0.0), "positive radius"),
    (lambda: Sphere([0, math.nan, 0], 1.0), "finite centre"),
    (lambda: Box([0, 0, 0], [1, 0, 1]), "positive half-extents"),
    (lambda: Box([0, 0, 0], [1, 1, 1], np.diag([1, 1, -1])), "proper rotation"),
    (lambda: Capsule([0, 0, 0], [0, 0, 1], -1.0), "positive radius"),
    (lambda: Cylinder([0, 0, 0], [0, 0, 0], 1.0), "ends must differ"),
    (lambda: Polyhedron(np.eye(3)), "at least 4"),
    (lambda: Polyhedron(np.c_[np.random.default_rng(0).normal(size=(9, 2)), np.zeros(9)]), "one plane"),
    (lambda: Mesh(np.eye(3), [[0, 1, 2]]), "closed"),
    (lambda: Mesh(np.eye(3), [[0, 1, 3]]), "within the vertices"),
])
def test_bad_obstacles(build, match):
    with pytest.raises(GeometryError, match=match):
        build()


def test_a_prism_against_coal_on_its_extruded_mesh():
    from snakeopt.obstacle3 import Prism

    import shapely

    poly = np.array([[0.0, 0.0], [0.4, 0.0], [0.4, 0.3], [0.2, 0.1], [0.0, 0.3]])  # not convex
    prism = Prism(poly, -0.2, 0.5)
    m = trimesh.creation.extrude_polygon(shapely.Polygon(poly), 0.7)
    ref = _bvh(m.vertices, m.faces)
    P = np.random.default_rng(1).normal(size=(400, 3)) * 0.4 + [0.2, 0.15, 0.15]
    d = prism.signed_distance(P)
    out = d > 1e-9
    assert 50 < out.sum() < 390
    assert np.allclose(d[out], _coal_distance(ref, np.eye(3), np.array([0.0, 0.0, -0.2]), P[out]), atol=1e-12, rtol=0)
    inside = shapely.contains_xy(shapely.Polygon(poly), P[:, 0], P[:, 1]) & (P[:, 2] > -0.2) & (P[:, 2] < 0.5)
    assert np.array_equal(d < 0, inside)
    q = prism.nearest_points(P)
    assert np.allclose(prism.signed_distance(q), 0.0, atol=1e-12, rtol=0)
    assert np.allclose(np.linalg.norm(P - q, axis=1), np.abs(d), atol=1e-12, rtol=0)
    with pytest.raises(GeometryError, match="z0 < z1"):
        Prism(poly, 0.5, 0.5)
    with pytest.raises(GeometryError, match="not simple"):
        Prism([[0, 0], [1, 1], [1, 0], [0, 1]], 0.0, 1.0)


@pytest.mark.parametrize("obstacle", [CASES[2][1], CASES[3][1]], ids=["capsule", "cylinder"])
def test_a_point_on_the_axis_has_a_nearest_point_on_the_surface(obstacle):
    p = (0.6 * obstacle.a + 0.4 * obstacle.b)[None]
    q = obstacle.nearest_points(p)
    assert np.allclose(obstacle.signed_distance(q), 0.0, atol=1e-12, rtol=0)
    assert math.isclose(float(np.linalg.norm(q - p)), abs(float(obstacle.signed_distance(p)[0])), abs_tol=1e-12)


@pytest.mark.parametrize("obstacle", [Capsule([0.1, -0.2, 0.0], [0.3, 0.5, 0.4], 0.15),
                                      Cylinder([0.1, -0.2, 0.0], [0.3, 0.5, 0.4], 0.15)], ids=["capsule", "cylinder"])
def test_a_round_sides_row_is_the_exact_clearance_around_its_point(obstacle):
    """Where the nearest point is on the round side, the row is the distance from the axis line:
    exact at every point near x0 whose nearest point stays on the side (not only at x0, as a
    plane's), conservative at the others (coal's distances are the reference above)."""
    a, b = obstacle.a, obstacle.b
    e = (b - a) / np.linalg.norm(b - a)
    side = np.cross(e, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    x0 = 0.5 * (a + b) + 0.3 * side
    row = obstacle.row(x0, 0.01)
    assert np.allclose(row[9:12], e, atol=1e-15, rtol=0)  # a line row
    rng = np.random.default_rng(5)
    xs = x0 + rng.normal(size=(400, 3)) * 0.1
    d = obstacle.signed_distance(xs)
    g = row_value(np.tile(row, (400, 1)), xs)
    t = (xs - a) @ e / np.linalg.norm(b - a)
    on_side = (t > 0) & (t < 1) & (d > 0)
    assert on_side.sum() > 300
    assert np.allclose(g[on_side], d[on_side] - 0.01, atol=1e-12, rtol=0)
    assert np.all(g <= d - 0.01 + 1e-12)
    # past an end the row is the supporting plane of the end (a plane row: u = 0)
    beyond = b + 0.2 * e
    assert np.all(obstacle.row(beyond, 0.01)[9:12] == 0.0)

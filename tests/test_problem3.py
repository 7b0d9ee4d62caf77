"""Spatial problem files: the library, the bad-file table, mesh files, the planar loader's refusal."""

import dataclasses
import numpy as np
import pytest
import trimesh

from snakeopt import problem3
from snakeopt.errors import ProblemError
from snakeopt.obstacle3 import Box, Mesh, Prism, Sphere
from snakeopt.planner3 import plan3
from snakeopt.problem import load_problem
from snakeopt.problem3 import load_spatial_problem, parse_spatial_problem

from conftest import ROOT, gated

SPATIAL = sorted((ROOT / "problems" / "spatial").glob("*.toml"))

VALID = """
name = "tiny-3d"
[manipulator]
length = 1.0
max_curvature = 30.0
[base]
position = [0.0, 0.0, 0.0]
direction = [0.0, 0.0, 1.0]
normal = [1.0, 0.0, 0.0]
[[tunnels]]
entrance = [0.05, 0.05, 0.4]
direction = [0.0, 0.0, 1.0]
normal = [1.0, 0.0, 0.0]
width = 0.05
pieces = [ { line = 0.05 }, { arc = 0.15, curvature = 10.0, direction = 0.0 },
           { helix = 0.1, curvature = 5.0, torsion = 3.0, direction = 1.0 } ]
[[obstacles]]
sphere = { center = [0.3, 0.0, 0.2], radius = 0.04 }
[[obstacles]]
box = { center = [-0.3, 0.0, 0.2], half = [0.02, 0.03, 0.04] }
[[obstacles]]
prism = { polygon = [[0.4, 0.4], [0.5, 0.4], [0.5, 0.5]], z = [0.0, 0.3] }
[exterior]
modes = "fourier"
count = 6
[schedule]
steps = 10
depth = [0.0, 0.25]
"""


def test_a_valid_file_loads_as_written():
    pb = parse_spatial_problem(VALID, "tiny.toml")
    assert pb.name == "tiny-3d" and pb.steps == 10 and pb.depth == (0.0, 0.25) and not pb.planar
    assert np.allclose(pb.base_frame, np.eye(3), atol=0, rtol=0)
    assert [type(o) for o in pb.obstacles] == [Sphere, Box, Prism]
    assert pb.margin == pytest.approx(0.01, abs=1e-15) and pb.family.count == 6
    assert [p.torsion for p in pb.tunnel.pieces] == [0.0, 0.0, 3.0]


def test_a_schedule_to_the_end_loads_and_is_checked_against_the_tunnels():
    # "end": the last exit, resolved by the planner; one tunnel's is its length (0.05 + 0.15 + 0.1)
    text = VALID.replace("depth = [0.0, 0.25]", 'depth = [0.1, "end"]')
    pb = parse_spatial_problem(text, "end.toml")
    assert pb.depth == (0.1, None)
    assert np.array_equal(pb.depths(0.3), np.linspace(0.1, 0.3, 10)) and pb.resolved(0.3).depth == (0.1, 0.3)
    with pytest.raises(ValueError, match='runs to "end"'):
        pb.depths()
    # the base segment check with the tunnels' length: 0.6 - 0.3 is not longer than the chord 0.406
    with pytest.raises(ProblemError, match=r'^end\.toml: schedule\.depth\[1\]: depth "end" \(0\.3\) leaves a base segment '
                                           r"of 0\.3, not longer than the distance 0\.406202 from the base to the entrance$"):
        parse_spatial_problem(text.replace("length = 1.0\nmax", "length = 0.6\nmax"), "end.toml")


@pytest.mark.parametrize("old, new, key, match", [
    ("position = [0.0, 0.0, 0.0]\ndirection", "position = [0.0, 0.0, 0.0, 1.0]\ndirection", "base.position",
     "expected an array of 3 numbers"),
    ('direction = [0.0, 0.0, 1.0]\nnormal = [1.0, 0.0, 0.0]\n[[tunnels]]', 'direction = [0.0, 0.0, 0.0]\n[[tunnels]]',
     "base.direction", "a direction of length above 1e-12"),
    ("normal = [1.0, 0.0, 0.0]\n[[tunnels]]", "normal = [0.0, 0.0, 2.0]\n[[tunnels]]", "base.normal", "not parallel"),
    ("width = 0.05", "width = -0.05", "tunnels[0].width", "positive"),
    ("{ line = 0.05 }, ", "{ line = 0.05, curvature = 1.0 }, ", "tunnels[0].pieces[0].curvature", "a line has no curvature"),
    ("curvature = 10.0, direction = 0.0", "curvature = 50.0, direction = 0.0", "tunnels[0].pieces[1].curvature",
     "exceeds manipulator.max_curvature"),
    ("curvature = 10.0, direction = 0.0", "curvature = 10.0, direction = 90.0", "tunnels[0].pieces[1].direction",
     "looks like degrees"),
    ("torsion = 3.0, ", "", "tunnels[0].pieces[2].torsion", "needs its torsion"),
    ("{ arc = 0.15,", "{ arc = 0.15, torsion = 1.0,", "tunnels[0].pieces[1].torsion", "an arc has no torsion"),
    ("{ arc = 0.15, curvature = 10.0, direction = 0.0 },", "{ arc = 0.15, line = 0.1, curvature = 10.0 },",
     "tunnels[0].pieces[1]", "exactly one of"),
    ("radius = 0.04 }", "radius = 0.0 }", "obstacles[0].sphere.radius", "positive"),
    ("half = [0.02, 0.03, 0.04] }", "half = [0.02, 0.03, 0.04], rotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]] }",
     "obstacles[1].box", "proper rotation"),
    ("[[0.4, 0.4], [0.5, 0.4], [0.5, 0.5]], z = [0.0, 0.3]", "[[0.4, 0.4], [0.5, 0.4], [0.5, 0.5]], z = [0.3, 0.0]",
     "obstacles[2].prism", "z0 < z1"),
    ("sphere = { center = [0.3, 0.0, 0.2], radius = 0.04 }", "sphere = { center = [0.05, 0.05, 0.45], radius = 0.01 }",
     "obstacles[0]", "centreline comes within"),
    ("sphere = { center", "cone = { center", "obstacles[0].cone", "unknown key"),
    ("[schedule]", "[goal]\nposition = [0, 0, 1]\n[schedule]", "goal",
     r"past the last exit: expected schedule\.depth\[1\] above the tunnels' length 0\.3, found 0\.25"),
    ("depth = [0.0, 0.25]", "depth = [0.0, 0.35]\n[goal]\nposition = [0, 0, 1]\nweight = 0.0", "goal.weight",
     "positive"),
    ("depth = [0.0, 0.25]", "depth = [0.0, 0.35]\n[goal]\nposition = [0, 1]", "goal.position", "3 numbers"),
    ("depth = [0.0, 0.25]", "depth = [0.0, 0.35]\n[goal]\nposition = [0, 0, 1]\nheading = 0.5", "goal.heading",
     "unknown key"),
    ("depth = [0.0, 0.25]", "depth = [0.0, 0.35]\n[goal]\nweight = 5.0", "goal.position", "required"),
    ("length = 1.0\nmax", "length = 0.6\nmax", "schedule.depth[1]", "leaves a base segment"),
    ("depth = [0.0, 0.25]", 'depth = [0.0, "end"]\n[goal]\nposition = [0, 0, 1]', "goal",
     r'above the tunnels\' length 0\.3, found "end" \(the last exit\)$'),
    ("depth = [0.0, 0.25]", 'depth = [0.0, "middle"]', "schedule.depth[1]", r'expected a number or "end", found str \'middle\''),
    ("steps = 10\ndepth = [0.0, 0.25]", 'steps = 1\ndepth = [0.0, "end"]', "schedule.steps",
     'expected at least 2 steps for a depth range to "end"'),
    ("depth = [0.0, 0.25]", 'depth = [0.35, "end"]', "schedule.depth", r'found \[0\.35, "end" \(0\.3\)\]'),
    ("steps = 10", "steps = 100000", "schedule.steps", "at most 5000"),
    ("count = 6", "count = 6\nplanar = true", "exterior.planar", "off it"),
    ("length = 1.0\nmax", "length = 1" + "0" * 400 + "\nmax", "manipulator.length", "magnitude at most 2\\*\\*53"),
    ('modes = "fourier"', 'modes = "paper"', "exterior.modes", "expected one of 'fourier', 'legendre'"),
    ("count = 6", "count = 2", "exterior.count", "expected an integer >= 3"),
    ("sphere = { center = [0.3, 0.0, 0.2], radius = 0.04 }", "sphere = { center = [0.0, 0.0, 0.0], radius = 0.04 }",
     "obstacles[0]", "the base is"),
    ('[[obstacles]]\nsphere', '[[tunnels]]\nentrance = [0.05, 0.08, 0.42]\ndirection = [0, 1, 0]\nwidth = 0.05\n'
     'pieces = [ { line = 0.1 } ]\n[[obstacles]]\nsphere', "tunnels[1]",
     r"its centreline comes within 0\.0\d+ of tunnels\[0\]'s, expected at least the two half widths plus twice "
     r"the clearance \(0\.07\)"),
    ('[[obstacles]]\nsphere', '[[tunnels]]\nentrance = [1.0, 1.0, 0.0]\ndirection = [0, 0, 1]\nwidth = 0.05\n'
     'pieces = [ { line = 0.7 } ]\n[[obstacles]]\nsphere', "tunnels",
     r"expected tunnels shorter than the manipulator \(1\) together, found 1"),
    ('[[obstacles]]\nsphere', '[[tunnels]]\nentrance = [0.3, 0.0, 0.1]\ndirection = [0, 0, 1]\nwidth = 0.05\n'
     'pieces = [ { line = 0.2 } ]\n[[obstacles]]\nsphere', "obstacles[0]",
     r"tunnels\[1\]'s centreline comes within 0 of it"),
    ('[[obstacles]]\nsphere', '[[tunnels]]\nentrance = [0.6, 0.6, 0.4]\ndirection = [0, 0, 1]\nwidth = 0.05\n'
     'pieces = [ { line = 0.1 } ]\n[goal]\nposition = [0.6, 0.6, 0.6]\n[[obstacles]]\nsphere', "goal",
     r"expected schedule\.depth\[1\] above the tunnels' length 0\.4 \(and the connectors'\), found 0\.25"),
])
def test_bad_files(old, new, key, match):
    assert old in VALID
    with pytest.raises(ProblemError, match=match) as e:
        parse_spatial_problem(VALID.replace(old, new, 1), "bad.toml")
    msg = str(e.value)
    assert msg.startswith(f"bad.toml: {key}") and "\n" not in msg, msg


def test_several_tunnels_load_in_order_and_the_narrowest_sets_the_clearance():
    second = ('[[tunnels]]\nentrance = [0.6, 0.6, 0.4]\ndirection = [0, 0, 1]\nwidth = 0.03\n'
              'pieces = [ { line = 0.1 } ]\n[[obstacles]]\nsphere')
    pb = parse_spatial_problem(VALID.replace("[[obstacles]]\nsphere", second, 1), "two.toml")
    assert len(pb.tunnels) == 2 and pb.tunnels[0] is pb.tunnel
    assert np.array_equal(pb.tunnels[1].entrance, [0.6, 0.6, 0.4])
    assert pb.margin == pytest.approx(0.2 * 0.03, abs=1e-15)  # the default: 0.2 x the narrowest width
    text = VALID.replace("[[obstacles]]\nsphere", second, 1).replace("count = 6", "count = 6\nclearance = 0.015")
    with pytest.raises(ProblemError, match=r"^two\.toml: exterior\.clearance: expected less than half the narrowest "
                                           r"tunnel's width \(0\.015\), found 0\.015$"):
        parse_spatial_problem(text, "two.toml")
    parse_spatial_problem(text.replace("clearance = 0.015", "clearance = 0.0149"), "two.toml")
    many = VALID.replace("[[obstacles]]\nsphere", "".join(
        f"[[tunnels]]\nentrance = [{i}.0, 5.0, 0.0]\ndirection = [0, 0, 1]\nwidth = 0.05\npieces = [ {{ line = 0.001 }} ]\n"
        for i in range(1, 65)) + "[[obstacles]]\nsphere", 1)
    with pytest.raises(ProblemError, match=r"^many\.toml: tunnels: expected 1 to 64 \[\[tunnels\]\], found 65$"):
        parse_spatial_problem(many, "many.toml")
    # the pieces of all the tunnels together: at most the problem files' 256 (the walls' distances
    # cost pieces x pieces at loading)
    long = VALID.replace("[[obstacles]]\nsphere", '[[tunnels]]\nentrance = [0.6, 0.6, 0.4]\ndirection = [0, 0, 1]\n'
                         'width = 0.05\npieces = [' + ", ".join(["{ line = 0.001 }"] * 254) + ']\n[[obstacles]]\nsphere', 1)
    with pytest.raises(ProblemError, match=r"^long\.toml: tunnels: expected at most 256 pieces in all the tunnels "
                                           r"together, found 257$"):
        parse_spatial_problem(long, "long.toml")
    assert len(parse_spatial_problem(long.replace("{ line = 0.001 }, ", "", 1), "ok.toml").tunnels[1].pieces) == 253


def test_a_tunnel_through_an_obstacle_between_samples_is_refused():
    # a long straight tunnel: 401 even samples would step over the sphere; the Lipschitz bound does not
    text = VALID.replace("length = 1.0\nmax", "length = 200.0\nmax").replace(
        "pieces = [ { line = 0.05 }, { arc = 0.15, curvature = 10.0, direction = 0.0 },\n           "
        "{ helix = 0.1, curvature = 5.0, torsion = 3.0, direction = 1.0 } ]", "pieces = [ { line = 100.0 } ]").replace(
        "sphere = { center = [0.3, 0.0, 0.2], radius = 0.04 }", "sphere = { center = [0.05, 0.05, 0.525], radius = 0.03 }")
    with pytest.raises(ProblemError, match=r"obstacles\[0\]: the tunnel's centreline comes within 0 of it"):
        parse_spatial_problem(text, "long.toml")


def test_planar_is_checked_piece_by_piece():
    text = VALID.replace("entrance = [0.05, 0.05, 0.4]", "entrance = [0.0, 0.05, 0.4]")
    planar_pieces = ("pieces = [ { line = 5.04 }, { arc = 0.01, curvature = 10.0, direction = 1.5707963267948966 } ]")
    base_text = text.replace("length = 1.0\nmax", "length = 20.0\nmax").replace("count = 6", "count = 6\nplanar = true")
    old = ("pieces = [ { line = 0.05 }, { arc = 0.15, curvature = 10.0, direction = 0.0 },\n           "
           "{ helix = 0.1, curvature = 5.0, torsion = 3.0, direction = 1.0 } ]")
    pb = parse_spatial_problem(base_text.replace(old, planar_pieces), "in.toml")
    assert pb.planar
    # a bend of 1e-3 out of the plane hidden between samples
    sneaky = planar_pieces.replace("direction = 1.5707963267948966 } ]", "direction = 1.5707963267948966 }, "
                                   "{ arc = 0.01, curvature = 10.0, direction = 0.0 } ]")
    with pytest.raises(ProblemError, match=r"tunnels\[0\]\.pieces\[2\]: exterior\.planar: expected a bend within"):
        parse_spatial_problem(base_text.replace(old, sneaky), "out.toml")


def _mesh_file(folder, name="part.stl"):
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    box.apply_translation([-0.3, 0.3, 0.2])
    box.export(folder / name)


def _with_mesh(path_text):
    return VALID.replace("[exterior]", f'[[obstacles]]\nmesh = {{ file = "{path_text}" }}\n[exterior]')


def test_a_mesh_beside_the_file_loads(tmp_path):
    _mesh_file(tmp_path)
    (tmp_path / "p.toml").write_text(_with_mesh("part.stl"))
    pb = load_spatial_problem(tmp_path / "p.toml")
    assert isinstance(pb.obstacles[-1], Mesh)
    ref = Box([-0.3, 0.3, 0.2], [0.02, 0.02, 0.02])
    P = np.random.default_rng(0).normal(size=(50, 3)) * 0.2
    assert np.allclose(pb.obstacles[-1].signed_distance(P), ref.signed_distance(P), atol=3e-8, rtol=0)  # float32 STL


@pytest.mark.parametrize("where, match", [
    ("../part.stl", "inside the problem's folder"),
    ("/etc/passwd", "inside the problem's folder"),
    ("missing.stl", "found nothing"),
    ("sub.stl", "no regular file"),
])
def test_mesh_paths_stay_in_the_folder(tmp_path, where, match):
    folder = tmp_path / "problem"
    folder.mkdir()
    (folder / "sub.stl").mkdir()
    _mesh_file(tmp_path)  # one outside the folder
    (folder / "p.toml").write_text(_with_mesh(where))
    with pytest.raises(ProblemError, match=match) as e:
        load_spatial_problem(folder / "p.toml")
    assert "obstacles[3].mesh.file" in str(e.value)


@pytest.mark.parametrize("name, match", [
    ("part\\u0000.stl", "without NUL"),
    ("a" * 2000 + ".stl", "at most 1024 characters"),
    ("b" * 300 + ".stl", "cannot resolve"),
    ("bomb.zip", "ending in .stl, .obj, .ply, .off"),
    ("loop1.stl", "cannot resolve"),
])
def test_hostile_mesh_names_give_one_line(tmp_path, name, match):
    (tmp_path / "loop1.stl").symlink_to(tmp_path / "loop2.stl")
    (tmp_path / "loop2.stl").symlink_to(tmp_path / "loop1.stl")
    (tmp_path / "p.toml").write_text(_with_mesh(name))
    with pytest.raises(ProblemError, match=match) as e:
        load_spatial_problem(tmp_path / "p.toml")
    assert "\n" not in str(e.value) and "obstacles[3].mesh.file" in str(e.value)


def test_an_obj_does_not_open_what_lies_beside_it(tmp_path):
    import os

    os.mkfifo(tmp_path / "mat.mtl")  # opening it would block for good
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    box.apply_translation([-0.3, 0.3, 0.2])
    (tmp_path / "part.obj").write_text("mtllib mat.mtl\n" + box.export(file_type="obj"))
    (tmp_path / "p.toml").write_text(_with_mesh("part.obj"))
    pb = load_spatial_problem(tmp_path / "p.toml")
    assert isinstance(pb.obstacles[-1], Mesh) and len(pb.obstacles[-1].faces) == 12


def test_the_triangle_cap_counts_every_mesh(tmp_path, monkeypatch):
    _mesh_file(tmp_path)
    text = _with_mesh("part.stl").replace("[exterior]", '[[obstacles]]\nmesh = { file = "part.stl" }\n[exterior]')
    (tmp_path / "p.toml").write_text(text)
    monkeypatch.setattr(problem3, "MAX_MESH_FACES", 24)
    load_spatial_problem(tmp_path / "p.toml")
    monkeypatch.setattr(problem3, "MAX_MESH_FACES", 23)
    with pytest.raises(ProblemError, match=r"obstacles\[4\]\.mesh\.file: expected at most 23 triangles in all mesh "
                                           r"obstacles, found 24"):
        load_spatial_problem(tmp_path / "p.toml")


@pytest.mark.parametrize("arg", [None, 3, {}, b"p.toml"])
def test_load_spatial_problem_takes_a_path(arg):
    with pytest.raises(ProblemError, match="load_spatial_problem expected a path"):
        load_spatial_problem(arg)


def test_the_spatial_loader_points_a_planar_file_to_the_planar_one():
    with pytest.raises(ProblemError, match=r"base\.position: a planar problem .*load_problem"):
        load_spatial_problem(ROOT / "problems" / "paper_fig5.toml")


def test_a_symlink_out_of_the_folder_is_refused(tmp_path):
    folder = tmp_path / "problem"
    folder.mkdir()
    _mesh_file(tmp_path)
    (folder / "link.stl").symlink_to(tmp_path / "part.stl")
    (folder / "p.toml").write_text(_with_mesh("link.stl"))
    with pytest.raises(ProblemError, match="leading outside it"):
        load_spatial_problem(folder / "p.toml")


def test_mesh_size_caps_bind(tmp_path, monkeypatch):
    _mesh_file(tmp_path)
    (tmp_path / "p.toml").write_text(_with_mesh("part.stl"))
    size = (tmp_path / "part.stl").stat().st_size
    monkeypatch.setattr(problem3, "MAX_MESH_BYTES", size)
    load_spatial_problem(tmp_path / "p.toml")  # at the cap: loads
    monkeypatch.setattr(problem3, "MAX_MESH_BYTES", size - 1)
    with pytest.raises(ProblemError, match=f"at most {size - 1} bytes, found {size}"):
        load_spatial_problem(tmp_path / "p.toml")
    monkeypatch.setattr(problem3, "MAX_MESH_BYTES", 16 * 1024 * 1024)
    monkeypatch.setattr(problem3, "MAX_MESH_FACES", 12)
    load_spatial_problem(tmp_path / "p.toml")  # a box has 12 triangles
    monkeypatch.setattr(problem3, "MAX_MESH_FACES", 11)
    with pytest.raises(ProblemError, match="at most 11 triangles in all mesh obstacles, found 12"):
        load_spatial_problem(tmp_path / "p.toml")


def test_the_planar_loader_refuses_a_spatial_file_in_one_line(tmp_path):
    (tmp_path / "s.toml").write_text(VALID)
    with pytest.raises(ProblemError, match=r"s\.toml: base\.position: a spatial problem .*load_spatial_problem"):
        load_problem(tmp_path / "s.toml")


@pytest.mark.parametrize("path", gated(SPATIAL, {"pipe_elbows", "helical_tunnel"}))
def test_library_problems_plan_certified_with_the_obstacle_active(path):
    # the others (maze_out_of_plane 90 s, wing_box 58 s, tube_exit_goal, planned in
    # tests/test_planner3.py too, two_tubes about 100 s) are gate tests, and .ci/run solves every one at its own schedule
    pb = load_spatial_problem(path)
    frames = plan3(dataclasses.replace(pb, steps=16))
    assert all(f.certificate.ok for f in frames)
    assert sum(1 for f in frames if f.active) >= 1
    assert min(f.certificate.clearance for f in frames) == pytest.approx(pb.margin, abs=1e-6)


def test_the_library_has_the_spatial_problems():
    assert {p.stem for p in SPATIAL} >= {"pipe_elbows", "helical_tunnel", "wing_box", "maze_out_of_plane",
                                         "tube_exit_goal", "two_tubes"}


# -- mutation properties (as tests/test_problem.py's for planar files) -------------------------

def _mutation_library():
    import tomllib

    return [tomllib.loads(p.read_text()) for p in SPATIAL] + [tomllib.loads(VALID)]


def test_mutated_spatial_files_are_valid_or_rejected_in_one_line():
    import copy

    from hypothesis import HealthCheck, given, settings, strategies as st

    from snakeopt.problem3 import spatial_problem_from_dict
    from test_problem import mutate

    library = _mutation_library()

    @settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
    @given(which=st.integers(0, len(library) - 1), data=st.data())
    def check(which, data):
        d = copy.deepcopy(library[which])
        mutate(d, data)
        try:
            spatial_problem_from_dict(d, "mutated.toml", folder=ROOT / "problems" / "spatial")
        except ProblemError as exc:
            assert str(exc).startswith("mutated.toml: ") and "\n" not in str(exc)

    check()

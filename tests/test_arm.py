"""URDF, MJCF and the trajectory: checked by other libraries (yourdfpy, MuJoCo, shapely)."""

import json
import math

import numpy as np
import pytest
import shapely

from snakeopt.arm import WALL_TOL, convex_parts, mjcf, scene_geoms, trajectory, urdf, wall_chords
from snakeopt.fitting import fit_solution
from snakeopt.planner import Planner
from snakeopt.problem import load_problem


@pytest.fixture(scope="module")
def fitted():
    from dataclasses import replace

    pb = replace(load_problem("paper_fig5").with_options(steps=8, returns=True), radius=0.004)  # in and back out
    sol = Planner(pb).plan()
    assert sol.success
    sol, _ = fit_solution(pb, sol, links=pb.links, methods=("nonlinear",))
    return pb, sol


def test_the_urdf_loads_in_yourdfpy_and_its_kinematics_are_the_fits(fitted, tmp_path):
    """yourdfpy's forward kinematics at every frame's joint angles puts joint i at P_(i-1) and the
    tip at P_n of the fit, to 1e-12; the limits and the collision geometry are the arm's."""
    import yourdfpy

    pb, sol = fitted
    path = tmp_path / "arm.urdf"
    path.write_text(urdf(pb, solution=sol, speed=0.1))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    n = sol.frames[0].fits["nonlinear"].q.size
    names = [f"joint_{i}" for i in range(1, n + 1)]
    assert robot.actuated_joint_names == names
    lim = math.pi if pb.joint_limit is None else pb.joint_limit
    for j in names:
        assert robot.joint_map[j].limit.lower == -lim and robot.joint_map[j].limit.upper == lim
        assert np.array_equal(robot.joint_map[j].axis, [0, 0, -1])
    # collision: a cylinder of the radius and the link's length, and a sphere, per link
    shapes = robot.link_map["link_3"].collisions
    assert shapes[0].geometry.cylinder.radius == pb.radius
    assert shapes[0].geometry.cylinder.length == pytest.approx(pb.length / n, rel=0, abs=1e-15)
    assert shapes[1].geometry.sphere.radius == pb.radius
    # velocity limits: the largest rate of each joint over the plan at 0.1 length units per second
    rates = np.max(np.abs([f.fits["nonlinear"].qdot for f in sol.frames]), axis=0) * 0.1
    assert [robot.joint_map[j].limit.velocity for j in names] == pytest.approx(rates, rel=1e-15, abs=0)
    worst = 0.0
    for f in sol.frames:
        r = f.fits["nonlinear"]
        robot.update_cfg(dict(zip(names, r.q)))
        got = [robot.get_transform(f"link_{i}", "world")[:3, 3] for i in range(1, n + 1)]
        got.append(robot.get_transform("tip", "world")[:3, 3])
        got = np.array(got)
        assert np.all(got[:, 2] == 0)
        worst = max(worst, float(np.max(np.abs(got[:, :2] - r.joints))))
    assert worst <= 1e-12


def test_a_line_arm_has_no_collision_geometry(fitted, tmp_path):
    import yourdfpy
    from dataclasses import replace

    pb, _ = fitted
    path = tmp_path / "line.urdf"
    path.write_text(urdf(replace(pb, radius=0.0), links=5))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert all(not robot.link_map[f"link_{i}"].collisions for i in range(1, 6))
    assert len(robot.actuated_joint_names) == 5


def test_the_mjcf_compiles_in_mujoco_with_the_plan_as_keyframes(fitted):
    import mujoco

    pb, sol = fitted
    m = mujoco.MjModel.from_xml_string(mjcf(pb, solution=sol, speed=0.5))
    n = sol.frames[0].fits["nonlinear"].q.size
    assert m.njnt == n and m.nkey == len(sol.frames)
    from snakeopt.approach import progress

    t = progress(sol.frames)
    assert np.allclose(m.key_time, (t - t[0]) / 0.5, rtol=0, atol=1e-12)
    assert np.array_equal(m.key_qpos, [f.fits["nonlinear"].q for f in sol.frames])
    assert np.allclose(m.jnt_range, [[-math.pi, math.pi]] * n, rtol=0, atol=0)
    # the arm's capsules have the radius; the scene holds every obstacle and both walls of each tunnel
    assert m.geom("link_1").size[0] == pb.radius
    feats = {g.feature for g in scene_geoms(pb)}
    assert feats == set(range(len(pb.obstacles) + 2 * len(pb.tunnels)))


def test_convex_parts_cover_a_non_convex_polygon_exactly():
    """The maze's U-shaped fingers: convex pieces (each its own hull) whose union is the polygon."""
    pb = load_problem("paper_fig5")
    for ob in pb.obstacles:
        poly = shapely.Polygon(ob.vertices)
        parts = [shapely.Polygon(p) for p in convex_parts(ob.vertices)]
        assert all(abs(p.convex_hull.area - p.area) <= 1e-12 * p.area for p in parts)
        assert abs(sum(p.area for p in parts) - poly.area) <= 1e-12 * poly.area  # no overlap
        assert shapely.union_all(parts).symmetric_difference(poly).area <= 1e-12 * poly.area
        if abs(poly.convex_hull.area - poly.area) > 1e-9:
            assert 1 < len(parts) < len(ob.vertices)  # merged beyond the triangles
    # an L: two pieces at least
    ell = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]
    parts = convex_parts(ell)
    assert len(parts) == 2 and sum(shapely.Polygon(p).area for p in parts) == pytest.approx(3.0, rel=0, abs=1e-12)


def test_the_wall_chords_stay_within_their_tolerance():
    """Every chord's sagitta against the exact wall: distances from dense wall points (Tunnel.walls)
    to the chord polyline are at most the tolerance, and the tolerance binds (a chord reaches 90 %)."""
    pb = load_problem("paper_fig5")
    t = pb.tunnels[0]
    tol = WALL_TOL * pb.length
    chords = wall_chords(t, tol)
    right = np.vstack([p for side, p in chords if side == "right"])
    dense_r, _ = t.walls(20001)
    d = shapely.distance(shapely.points(dense_r), shapely.LineString(right))
    assert d.max() <= tol * (1 + 1e-9) and d.max() >= 0.9 * tol


def test_the_trajectory_times_positions_and_velocities(fitted, tmp_path):
    from dataclasses import replace

    pb, sol = fitted
    tr = trajectory(sol, "nonlinear", speed=0.02)
    json.dumps(tr)  # plain JSON
    from snakeopt.approach import progress

    t = progress(sol.frames)
    assert [p["time_from_start"] for p in tr["points"]] == pytest.approx((t - t[0]) / 0.02, rel=1e-15, abs=0)
    for p, f in zip(tr["points"], sol.frames):
        r = f.fits["nonlinear"]
        assert p["positions"] == r.q.tolist() and p["phase"] == f.phase and p["depth"] == f.depth
        assert p["velocities"] == pytest.approx(r.qdot * 0.02, rel=1e-15, abs=0)
    # time runs on through the way back out while the depth falls
    times = [p["time_from_start"] for p in tr["points"]]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert [p["phase"] for p in tr["points"]] == ["insert"] * 8 + ["return"] * 7
    # the speed range binds at its ends: times and rates stay finite
    assert trajectory(sol, "nonlinear", speed=1e-6)["speed"] == 1e-6
    assert trajectory(sol, "nonlinear", speed=1e6)["speed"] == 1e6
    for bad in (0.0, 1e-7, 1e7, math.inf, math.nan, True):
        with pytest.raises(ValueError, match=r"speed: expected a number in \[1e-06, 1e\+06\]"):
            trajectory(sol, "nonlinear", speed=bad)
    # a fit without joint rates has no trajectory (no NaN in the file)
    frames = [replace(f, fits={"nonlinear": replace(f.fits["nonlinear"], qdot=None)}) for f in sol.frames]
    with pytest.raises(ValueError, match=r"frames\[0\]\.fits\.nonlinear\.qdot: expected the fit's joint rates"):
        trajectory(sol.with_frames(frames), "nonlinear")


def test_the_mjcf_link_limit_is_where_mujoco_stops_reading():
    """MJCF_MAX_LINKS links compile in MuJoCo; one more is refused by us in one line, before MuJoCo's
    own XML error would be met (which the limit stands for: the unchecked text fails to load)."""
    import mujoco

    from snakeopt.arm import MJCF_MAX_LINKS
    from snakeopt.errors import ProblemError

    pb = load_problem("paper_fig5")
    m = mujoco.MjModel.from_xml_string(mjcf(pb, links=MJCF_MAX_LINKS))
    assert m.njnt == MJCF_MAX_LINKS
    with pytest.raises(ProblemError, match=rf"links: expected at most {MJCF_MAX_LINKS} links for an MJCF scene"):
        mjcf(pb, links=MJCF_MAX_LINKS + 1)
    text = mjcf(pb, links=MJCF_MAX_LINKS)  # the text of one more link, written past the check
    deeper = text.replace('<site name="tip"', '<body name="extra"><geom type="sphere" size="0.001"/></body><site name="tip"')
    with pytest.raises(ValueError, match="nesting is too deep"):
        mujoco.MjModel.from_xml_string(deeper)


def test_a_hostile_name_leaves_both_files_well_formed(tmp_path):
    import xml.etree.ElementTree as ET
    from dataclasses import replace

    import mujoco

    pb = replace(load_problem("paper_fig5"), name='--> "<robot> ]]> &amp; \u00e9')
    tree = ET.fromstring(urdf(pb, links=4))
    assert tree.tag == "robot" and all(c.isalnum() or c in "._-" for c in tree.get("name"))
    text = mjcf(pb, links=4)
    assert ET.fromstring(text).get("model") == f"snakeopt: {pb.name}"
    assert mujoco.MjModel.from_xml_string(text).njnt == 4

"""Spatial baselines: the arm checker against arm_clearance, the
segment distance against dense sampling, the Jacobian against finite differences, OMPL (if installed)
and follow-the-leader on a straight tube."""

from dataclasses import replace

import numpy as np
import pytest

from snakeopt.baselines import ompl_available
from snakeopt.baselines3 import (ArmChecker3, joint_jacobian, ompl_plan3, path_points, pseudo_inverse_plan3,
                                 recheck_path, segment_distances)
from snakeopt.bench import format_baselines
from snakeopt.curve3 import SpatialCurve
from snakeopt.fitting3 import angles_from_tangents, arm_clearance, fit_curve, joints_from_angles
from snakeopt.modes import mode_family
from snakeopt.obstacle3 import Sphere
from snakeopt.problem3 import SpatialProblem, load_spatial_problem
from snakeopt.tunnel3 import SpatialTunnel, arc, line

from conftest import ROOT

needs_ompl = pytest.mark.skipif(not ompl_available(), reason="OMPL is an optional extra: pip install 'snakeopt[bench]'")


@pytest.fixture(scope="module")
def library():
    return {name: load_spatial_problem(ROOT / "problems" / "spatial" / f"{name}.toml") for name in ("pipe_elbows", "wing_box")}


def _toy(obstacles=()):
    """An arm of length 1 from the origin up e3 whose first 0.6 is a quarter-ish arc (curvature 4,
    2.4 rad), then a straight tube of width 0.06 along the arc's end tangent; depths 0.4 to 0.5."""
    R, x = SpatialCurve((arc(0.6, 4.0),), np.zeros(3), np.eye(3)).end_pose()
    tube = SpatialTunnel(x, R[:, 2], R[:, 0], 0.06, (line(0.7),))
    return SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tube, tuple(obstacles), mode_family("fourier", 6), 0.01,
                          21, (0.4, 0.5))


def _toy_start(n):
    """The nonlinear fit of the toy's backbone at depth 0.4 (its arc, then 0.4 along the tube)."""
    return fit_curve(SpatialCurve((arc(0.6, 4.0), line(0.4)), np.zeros(3), np.eye(3)), n, "nonlinear").q


def _reference(checker, q):
    """Independent verdict: arm_clearance on certify's branch-and-bound wall distance (not the closed
    form the checker uses; the second-order bound) below the radius, or two non-adjacent links nearer
    than 2 r by sampling (101 points a link: the sampled distance is above the true one by at most a
    spacing, h / 100)."""
    import snakeopt.fitting3 as fitting3
    from snakeopt.certify import tube_wall_distance

    P = checker.joints(q)
    closed_form = fitting3.wall_distance
    fitting3.wall_distance = tube_wall_distance
    try:
        c = arm_clearance(P, checker.problem.obstacles, checker.problem.tunnels)
    finally:
        fitting3.wall_distance = closed_form
    w = np.linspace(0.0, 1.0, 101)
    pts = P[:-1, None, :] + w[None, :, None] * np.diff(P, axis=0)[:, None, :]
    self_d = min(float(np.min(np.linalg.norm(pts[i][:, None] - pts[j][None], axis=2)))
                 for i in range(checker.n) for j in range(i + 2, checker.n))
    return c, self_d


@pytest.mark.parametrize("name,n", [("pipe_elbows", 10), pytest.param("wing_box", 20, marks=pytest.mark.gate)])
def test_checker_agrees_with_arm_clearance_on_random_arms(library, name, n):
    pb = library[name]
    ch = ArmChecker3(pb, n)
    rng = np.random.default_rng(11)
    aim = angles_from_tangents(np.tile(pb.tunnel.entrance - pb.base_point, (n, 1)), pb.base_frame)
    hits = clear = folded = 0
    for k in range(45):
        # a third straight at the entrance (into the pipe's elbow, the wing box's first rib), a third
        # about the straight arm up the base's tangent, a third curled (some onto themselves)
        q = aim + rng.normal(scale=0.05, size=(n, 2)) if k % 3 == 0 else rng.normal(scale=(0.1, 1.0)[k % 3 - 1],
                                                                                   size=(n, 2))
        c, self_d = _reference(ch, q)
        if abs(c - ch.radius) < 1e-6 or abs(self_d - 2 * ch.radius) < ch.h / 100:
            continue  # at the boundary (of the sampled self-distance: a spacing)
        want = c < ch.radius or self_d < 2 * ch.radius
        assert ch.collides(q) == want, (c, self_d)
        hits, clear, folded = hits + want, clear + (not want), folded + (self_d < 2 * ch.radius)
    assert hits >= 5 and clear >= 5 and folded >= (3 if name == "wing_box" else 0)


def test_checker_on_arms_inside_a_bent_tube(library):
    """An arm based at the pipe's entrance along its centreline: 10 links follow the two elbows
    inside the wall less the radius (clear); 3 links cut the elbows' corners through the wall."""
    t = library["pipe_elbows"].tunnel
    R, x = t.pose(np.array([0.0]))
    pb = replace(library["pipe_elbows"], base_point=x[0], base_frame=R[0], length=t.length, obstacles=())
    for n, collides in ((10, False), (3, True)):
        q = fit_curve(t.centreline, n, "nonlinear").q
        ch = ArmChecker3(pb, n)
        c = arm_clearance(ch.joints(q), (), (t,))
        assert (c < ch.radius) == collides and ch.collides(q) == collides
        assert abs(c - ch.radius) > 1e-3


def test_checker_counts_a_link_just_within_the_radius(library):
    """Just below and just above a clear arm's certified clearance (1e-7 either side)."""
    pb = library["wing_box"]
    q = np.zeros((10, 2))
    q[0] = (0.4, -0.3)
    c = ArmChecker3(pb, 10).clearance(q)
    assert 0.001 < c < 0.5
    assert not ArmChecker3(pb, 10, radius=c - 1e-7).collides(q)
    assert ArmChecker3(pb, 10, radius=c + 1e-7).collides(q)


def test_segment_distances_against_dense_sampling():
    rng = np.random.default_rng(2)
    A, B, C, D = (rng.normal(size=(30, 3)) for _ in range(4))
    off = np.cross(B[0] - A[0], [0.0, 0.0, 1.0])
    off *= 0.3 / np.linalg.norm(off)
    C[0], D[0] = A[0] + off, B[0] + off  # parallel, 0.3 apart
    C[1], D[1] = B[1] + 0.5 * (B[1] - A[1]), B[1] + 2.0 * (B[1] - A[1])  # collinear, apart by half a length
    exact = segment_distances(A, B, C, D)
    w = np.linspace(0.0, 1.0, 801)
    for i in range(30):
        p = A[i] + w[:, None] * (B[i] - A[i])
        r = C[i] + w[:, None] * (D[i] - C[i])
        sampled = float(np.min(np.linalg.norm(p[:, None] - r[None], axis=2)))
        # the sampled minimum is above the exact one, by at most half the samples' spacing on both
        step = (np.linalg.norm(B[i] - A[i]) + np.linalg.norm(D[i] - C[i])) / 800
        assert exact[i] - 1e-12 <= sampled <= exact[i] + step
    assert abs(exact[0] - 0.3) < 1e-12 and abs(exact[1] - 0.5 * np.linalg.norm(B[1] - A[1])) < 1e-12


def test_joint_jacobian_matches_central_differences():
    """J against central differences of joints_from_angles, step 1e-6: truncation about 1e-12,
    rounding about 1e-10, so 1e-8 absolute (rtol 0)."""
    rng = np.random.default_rng(4)
    n, L = 7, 1.3
    q = rng.normal(scale=0.6, size=(n, 2))
    F0 = SpatialTunnel(np.zeros(3), [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.1, (line(1.0),)).pose(np.array([0.0]))[0][0]
    J = joint_jacobian(q, F0, L)
    eps = 1e-6
    for j in range(2 * n):
        e = np.zeros(2 * n)
        e[j] = eps
        fd = (joints_from_angles((q.reshape(-1) + e).reshape(n, 2), np.zeros(3), F0, L)
              - joints_from_angles((q.reshape(-1) - e).reshape(n, 2), np.zeros(3), F0, L))[1:] / (2 * eps)
        assert np.allclose(J[:, :, j], fd, rtol=0, atol=1e-8)


def test_path_points_on_a_straight_tube():
    pb = _toy()
    from snakeopt.planner3 import spatial_path

    u = np.array([0.0, 0.35, 0.7, 0.9])
    want = pb.tunnel.entrance + u[:, None] * pb.tunnel.direction  # straight on past the exit too
    assert np.allclose(path_points(pb, spatial_path(pb), u), want, rtol=0, atol=1e-12)


@needs_ompl
def test_ompl_solves_an_easy_query(library):
    pb = library["pipe_elbows"]
    ch = ArmChecker3(pb, 5)
    start = np.zeros((5, 2))
    start[0, 0] = 1.2  # the arm leans away from the pipe and the sphere
    goal = start + np.array([[0.0, 0.05], [0.05, 0.0], [0.0, -0.05], [0.05, 0.05], [0.0, 0.0]])
    assert ch.clearance(start) > 0.05 and ch.clearance(goal) > 0.05
    r = ompl_plan3(ch, start, goal, "RRTConnect", cap=2.0, seed=1)
    assert r.success and r.seconds < 2.0
    assert np.allclose(r.trajectory[0], start, rtol=0, atol=1e-12) and np.allclose(r.trajectory[-1], goal, rtol=0, atol=1e-12)
    assert recheck_path(ch, r.trajectory)[0] == 0


def test_recheck_finds_a_motion_through_an_obstacle(library):
    """Two clear arms either side of the pipe's ball, the straight motion between them through it."""
    pb = library["pipe_elbows"]
    ch = ArmChecker3(pb, 5)
    aim = angles_from_tangents(np.tile(pb.obstacles[0].center, (5, 1)), pb.base_frame)
    a, b = aim.copy(), aim.copy()
    a[0, 0] += 0.4
    b[0, 0] -= 0.4
    assert not ch.collides(a) and not ch.collides(b) and ch.collides(aim)
    bad, total = recheck_path(ch, (a, b))
    assert abs(total - 400) <= 1 and 0 < bad < total  # 0.8 rad in steps of 0.002


@needs_ompl
def test_ompl_fails_on_a_goal_in_collision(library):
    pb = library["pipe_elbows"]
    ch = ArmChecker3(pb, 5)
    start = np.zeros((5, 2))
    start[0, 0] = 1.2
    ball = pb.obstacles[0]
    goal = angles_from_tangents(np.tile(ball.center, (5, 1)), pb.base_frame)  # straight through the ball's centre
    assert arm_clearance(ch.joints(goal), pb.obstacles, pb.tunnels) < ch.radius and ch.collides(goal)
    for planner in ("RRTConnect", "KPIECE1"):
        r = ompl_plan3(ch, start, goal, planner, cap=1.0, seed=0)
        assert not r.success and r.note != "Exact solution"
    with pytest.raises(ValueError, match="beyond the bound"):
        ompl_plan3(ch, start + 1.0, goal, "RRTConnect", cap=1.0)


def test_follow_the_leader_on_a_straight_tube():
    pb, n = _toy(), 10
    ch = ArmChecker3(pb, n)
    q0 = _toy_start(n)
    assert ch.clearance(q0) > ch.radius + 0.01
    depths = np.linspace(0.4, 0.5, 21)
    r = pseudo_inverse_plan3(pb, ch, q0, depths)
    assert r.success and r.collisions == 0 and len(r.trajectory) == 21 and r.rate_limited == 0
    assert not any(ch.collides(q) for q in r.trajectory)
    # the tip ends where the path puts it: 0.5 along the tube
    tip = ch.joints(r.trajectory[-1])[-1]
    assert np.linalg.norm(tip - (pb.tunnel.entrance + 0.5 * pb.tunnel.direction)) < 1e-3


def test_follow_the_leader_rate_limit_binds():
    """At 0.002 rad per iteration the limit shortens every step and the joints lag the path."""
    pb, n = _toy(), 10
    ch = ArmChecker3(pb, n)
    depths = np.linspace(0.4, 0.5, 21)
    free = pseudo_inverse_plan3(pb, ch, _toy_start(n), depths)
    slow = pseudo_inverse_plan3(pb, ch, _toy_start(n), depths, max_rate=0.002)
    assert slow.rate_limited == 3 * 20 and slow.max_error > 100 * free.max_error and slow.max_error > 0.01
    assert all(np.max(np.abs(b - a)) <= 3 * 0.002 + 1e-12 for a, b in zip(slow.trajectory, slow.trajectory[1:]))


def test_follow_the_leader_counts_collisions():
    """A ball on the tube's centreline at 0.5 along it: the tip runs into it past depth 0.47."""
    ball = Sphere(_toy().tunnel.point(np.array([0.5]))[0], 0.02)
    pb, n = _toy([ball]), 10
    ch = ArmChecker3(pb, n)
    q0 = _toy_start(n)
    assert not ch.collides(q0)
    r = pseudo_inverse_plan3(pb, ch, q0, np.linspace(0.4, 0.5, 21))
    assert not r.success and r.collisions == sum(ch.collides(q) for q in r.trajectory[1:])
    assert 3 <= r.collisions <= 7  # depths 0.475 .. 0.5 (the tip within r of the ball from 0.47)


@needs_ompl
def test_run_baselines3_rows_on_the_toy():
    from snakeopt.baselines3 import run_baselines3

    pb = replace(_toy(), steps=5)
    rows = run_baselines3((pb,), (10,), cap=0.5, seeds=1)
    assert [r["method"] for r in rows] == ["snakeopt (plan + constrained fit)", "pseudo-inverse follow-the-leader",
                                           "OMPL RRTConnect", "OMPL KPIECE1"]
    assert rows[0]["success"] == "yes" and rows[1]["success"] == "yes"
    assert "pseudo-inverse" in format_baselines(rows, "test machine")


@pytest.mark.parametrize("problems,planar,spatial", [
    (None, ("paper_fig5", "multi_tunnel"), ("pipe_elbows", "wing_box")),  # the defaults: both tables
    ("paper_fig5", ("paper_fig5",), None),  # planar names: the planar rows alone, as before
    ("wing_box,s_bend", ("s_bend",), ("wing_box",)),
])
def test_bench_baselines_routes_spatial_names(monkeypatch, capsys, problems, planar, spatial):
    import argparse
    import json

    import snakeopt.baselines3
    from snakeopt import bench

    calls = {}
    row = {"problem": "p", "links": 10, "method": "m", "success": "yes", "collisions": 0, "seconds": 1.0,
           "per_frame": None, "ratio": 1.0, "note": ""}

    def fake(kind):
        def run(names, ns, cap, seeds, progress=None):
            calls[kind] = (tuple(names), tuple(ns), cap, seeds)
            return [dict(row, method=kind)]
        return run

    monkeypatch.setattr(bench, "run_baselines", fake("planar"))
    monkeypatch.setattr(snakeopt.baselines3, "run_baselines3", fake("spatial"))
    for as_json in (False, True):
        calls.clear()
        args = argparse.Namespace(sweep=False, baselines=True, problems=problems, links=None, cap=2.0, seeds=1,
                                  json=as_json)
        assert bench.bench_command(args) == 0
        out = capsys.readouterr().out
        assert calls.get("planar", (None,))[0] == planar and calls.get("spatial", (None,))[0] == spatial
        if spatial:
            assert calls["spatial"][1] == (10, 20) and calls["spatial"][2:] == (2.0, 1)
        if as_json:
            d = json.loads(out)
            assert len(d["rows"]) == (1 if planar else 0) and len(d["spatial_rows"]) == (1 if spatial else 0)
        else:
            assert out.count("machine:") == 1 and ("spatial arms" in out) == bool(spatial)
            if spatial:
                assert out.index(" planar ") < out.index("spatial arms") < out.index(" spatial ")

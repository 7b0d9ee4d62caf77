"""Baselines: the arm collision checker, the pseudo-inverse planner's Jacobian, OMPL (if installed)."""

import math

import numpy as np
import pytest

from snakeopt.baselines import ArmChecker, _jacobian, ompl_available, ompl_plan, pseudo_inverse_plan
from snakeopt.fitting import joints_from_angles
from snakeopt.planner import Planner
from snakeopt.problem import load_problem, parse_problem

from conftest import VALID


@pytest.fixture(scope="module")
def tiny():
    return parse_problem(VALID, "tiny.toml")


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _dense_collides(checker, q, k=400):
    """Independent check: points on every link against the obstacles' signed distances, and a
    hand-written orientation test of every link against every wall segment."""
    P = checker.joints(q)
    pts = np.concatenate([P[i] + np.linspace(0, 1, k)[:, None] * (P[i + 1] - P[i]) for i in range(len(P) - 1)])
    for ob in checker.problem.obstacles:
        if np.any(ob.signed_distance(pts) <= 0):
            return True
    A, B = P[:-1, None, :], P[1:, None, :]
    for t in checker.problem.tunnels:
        h = t.width / 2
        n = max(2, int(math.ceil(t.length * (1 + h * t.max_curvature) / 1e-3)) + 1)
        for wall in t.walls(n):  # the same sampling as the checker's walls
            C, D = wall[None, :-1, :], wall[None, 1:, :]
            hit = ((_cross(A, B, C) * _cross(A, B, D) <= 0) & (_cross(C, D, A) * _cross(C, D, B) <= 0))
            if np.any(hit):
                return True
    return False


def test_checker_agrees_with_dense_sampling(tiny):
    ch = ArmChecker(tiny, 8)
    rng = np.random.default_rng(5)
    agree = 0
    for _ in range(60):
        q = rng.normal(scale=0.35, size=8)
        P = ch.joints(q)
        if not __import__("shapely").LineString(P).is_simple:
            assert ch.collides(q)
            continue
        assert ch.collides(q) == _dense_collides(ch, q)
        agree += 1
    assert agree > 30


def test_checker_hand_cases(tiny):
    ch = ArmChecker(tiny, 4)
    assert ch.collides(np.zeros(4))  # straight up: crosses the tunnel's walls above (0, 0.4)
    assert not ch.collides(np.array([1.2, 0.0, 0.0, 0.0]))  # pointing right, below everything
    loop = np.array([0.0, 2.2, 2.2, 2.2])  # folds back over itself
    assert not __import__("shapely").LineString(ch.joints(loop)).is_simple and ch.collides(loop)


def test_jacobian_matches_finite_differences():
    q = np.array([0.3, -0.5, 0.8, 0.1, -0.2])
    J = _jacobian(q, 0.2, 1.3)
    h = 1e-7
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        fd = (joints_from_angles(q + e, (0, 0), 0.2, 1.3) - joints_from_angles(q - e, (0, 0), 0.2, 1.3))[1:] / (2 * h)
        assert np.allclose(J[:, :, j], fd, rtol=0, atol=1e-7)


def test_pseudo_inverse_follows_the_leader_with_many_links():
    pb = load_problem().with_options(steps=40)
    pl = Planner(pb, certify=False)
    sol = pl.plan()
    from snakeopt.fitting import fit_solution

    sol, _ = fit_solution(pb, sol, links=50, methods=("nonlinear",))
    ch = ArmChecker(pb, 50)
    r = pseudo_inverse_plan(pl, ch, sol.frames[0].fits["nonlinear"].q, pb.schedule.depths())
    assert len(r.trajectory) == 40
    assert r.collisions == sum(ch.collides(q) for q in r.trajectory[1:])
    # the tip ends near the tip of the planned backbone
    tip = ch.joints(r.trajectory[-1])[-1]
    assert np.hypot(*(tip - [sol.frames[-1].x1[-1], sol.frames[-1].x2[-1]])) < 0.02


@pytest.mark.skipif(not ompl_available(), reason="OMPL is an optional extra: pip install 'snakeopt[bench]'")
def test_ompl_solves_an_easy_query(tiny):
    ch = ArmChecker(tiny, 4)
    start = np.array([1.2, 0.0, 0.0, 0.0])
    goal = np.array([1.0, 0.3, -0.2, 0.1])
    assert not ch.collides(start) and not ch.collides(goal)
    r = ompl_plan(ch, start, goal, "RRTConnect", cap=5.0, seed=1)
    assert r.success and r.seconds < 5.0


def test_the_checker_counts_a_link_within_the_radius_as_a_collision():
    """With [manipulator] radius r, an arm collides where a link comes within r of a feature: just
    below and just above the clearance of a clear arm (the field's exact distance)."""
    from dataclasses import replace

    pb = load_problem("paper_fig5")
    q = np.array([1.2, 0.0, 0.0, 0.0])
    c = ArmChecker(pb, 4).clearance(q)
    assert c > 0.01 and not ArmChecker(pb, 4).collides(q)
    assert not ArmChecker(replace(pb, radius=c - 1e-6), 4).collides(q)
    assert ArmChecker(replace(pb, radius=c + 1e-6), 4).collides(q)

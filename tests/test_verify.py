"""snakeopt verify: MuJoCo replays every library plan and agrees; each of its checks trips on a real violation."""

from dataclasses import replace

import numpy as np
import pytest

from snakeopt.fitting import fit_solution, joints_from_angles
from snakeopt.planner import Planner
from snakeopt.problem import load_problem
from snakeopt.verify import verify

from conftest import library


@pytest.mark.parametrize("name", library())
def test_mujoco_agrees_with_every_library_plan(solved, name):
    """Joint positions to 1e-12, link-obstacle distances to 1e-6 (exact geoms), link-wall distances to
    the walls' chord tolerance, and no contact MuJoCo finds that snakeopt does not report."""
    pb, _, sol = solved[name]
    sol, _ = fit_solution(pb, sol, links=pb.links, methods=("nonlinear",))
    v = verify(pb, sol)
    assert v.ok, "\n".join(v.lines())
    assert v.kinematics_error <= 1e-12 * pb.length
    if pb.obstacles:
        assert v.obstacle_error <= 1e-6 * pb.length
    assert v.wall_error <= v.wall_tol
    assert set(v.contacts) <= set(v.collides)


@pytest.fixture(scope="module")
def small():
    pb = load_problem("paper_fig5").with_options(steps=4)
    sol = Planner(pb).plan()
    sol, _ = fit_solution(pb, sol, links=pb.links, methods=("nonlinear",))
    return pb, sol


def _with_fit(sol, k, **changes):
    frames = list(sol.frames)
    f = frames[k]
    frames[k] = replace(f, fits={"nonlinear": replace(f.fits["nonlinear"], **changes)})
    return sol.with_frames(frames)


def test_a_contact_snakeopt_does_not_report_is_a_failure(small):
    """An arm pointing straight up runs through the tunnel's walls at the entrance: MuJoCo finds the
    contact; with the fit's collides flag cleared, verify reports the frame as missed."""
    pb, sol = small
    q = np.zeros(pb.links)
    P = joints_from_angles(q, pb.base_position, pb.base_heading, pb.length)
    bad = _with_fit(sol, 2, q=q, joints=P, collides=False)
    v = verify(pb, bad)
    assert 2 in v.contacts and v.missed == (2,) and not v.ok
    honest = _with_fit(sol, 2, q=q, joints=P, collides=True)
    assert verify(pb, honest).missed == ()


def test_joints_that_are_not_the_angles_fail_the_kinematics(small):
    pb, sol = small
    r = sol.frames[1].fits["nonlinear"]
    moved = r.joints.copy()
    moved[-1, 0] += 1e-9  # the tip, a nanometre of a metre arm off
    v = verify(pb, _with_fit(sol, 1, joints=moved))
    assert 1e-9 * 0.99 <= v.kinematics_error <= 1e-9 * 1.01 and not v.ok
    assert verify(pb, sol).ok


def test_a_distance_off_by_more_than_the_tolerance_fails(small, monkeypatch):
    """snakeopt's exact link distances made larger: by 2e-6 the obstacle comparison trips (the walls,
    whose tolerance is their chords' 1e-5, hold); by 2e-5 the wall comparison trips too."""
    from snakeopt.clearance import Geometry

    pb, sol = small
    real = Geometry.chord_distances
    base = verify(pb, sol)
    for off in (2e-6, 2e-5):
        monkeypatch.setattr(Geometry, "chord_distances", lambda self, a, b, off=off: real(self, a, b) + off)
        v = verify(pb, sol)
        assert abs(v.obstacle_error - off) <= base.obstacle_error + 1e-12 and not v.ok
        assert (v.wall_error > v.wall_tol) == (off > v.wall_tol)

"""Scale invariance: a library problem scaled by c = 1e-3 or 1e3 (every length times c, every curvature
over c, see tests/scaling.py) checks and solves exactly like the original, scaled.

Each plan covers the last two steps of the problem's schedule (a cold start, then a warm start with
the sensitivity predictor), certified. The planner poses every exterior segment in units of the
manipulator length, so the frames agree to rounding, with the same IPOPT iterations (measured
<= 6e-14 of the length here, 3e-10 over six steps of bind_kappa; asserted 1e-6). The connector
search of ``bind_between`` and the cluttered fields are slow (about 17 s and 2-7 s a plan), so the
suite checks and plans one field (field_gap) and leaves bind_between and the other fields to
``SNAKEOPT_SLOW_TESTS=1 python -m pytest tests/test_scaling.py`` (65 cases, all passed, 230 s:
they are not collected otherwise, rather than skipped).
"""

import os
import time
import tomllib

import numpy as np
import pytest

from snakeopt.commands import check_summary
from snakeopt.planner import Planner
from snakeopt.problem import problem_from_dict

from conftest import PROBLEMS
from scaling import scale_problem_dict, to_toml

SCALES = (1e-3, 1e3)
STEPS = 2
SLOW = {"bind_between"} | {p.stem for p in PROBLEMS if p.stem.startswith("field_") and p.stem != "field_gap"}
RUN_SLOW = bool(os.environ.get("SNAKEOPT_SLOW_TESTS"))
CHECKED = [p for p in PROBLEMS if RUN_SLOW or not p.stem.startswith("field_") or p.stem == "field_gap"]
PLANNED = [p for p in PROBLEMS if RUN_SLOW or p.stem not in SLOW]

_PLANS = {}


def _table(path):
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def _plan(path, c):
    """The last STEPS steps of the problem at ``path`` scaled by ``c``, planned and certified (cached)."""
    key = (path.stem, c)
    if key not in _PLANS:
        pb = problem_from_dict(scale_problem_dict(_table(path), c), source=f"{path.stem} x{c:g}")
        d0, d1 = Planner(pb).depths()[[0, -1]]  # a field runs to the path's end, found with the connectors
        step = (d1 - d0) / (pb.schedule.steps - 1)
        pb = pb.with_options(steps=STEPS, depth=(d1 - (STEPS - 1) * step, d1))
        pl = Planner(pb)
        _PLANS[key] = (pb, pl, pl.plan())
    return _PLANS[key]


def test_scaling_helper_scales_every_length():
    path = next(p for p in PROBLEMS if p.stem == "goal_reach")
    c = 1e3
    ref = problem_from_dict(_table(path))
    pb = problem_from_dict(tomllib.loads(to_toml(scale_problem_dict(_table(path), c))))
    assert pb.length == c * ref.length and pb.max_curvature == ref.max_curvature / c
    assert pb.clearance_margin == pytest.approx(c * ref.clearance_margin, rel=1e-15)
    assert np.allclose(pb.goal.position, c * ref.goal.position, rtol=1e-15)
    assert pb.goal.weight == ref.goal.weight
    for t, r in zip(pb.tunnels, ref.tunnels):
        assert t.heading == r.heading and t.width == pytest.approx(c * r.width, rel=1e-15)
        assert np.allclose(t.exit()[0], c * r.exit()[0], rtol=1e-14)
        assert t.exit()[1] == pytest.approx(r.exit()[1], abs=1e-14)
    for o, r in zip(pb.obstacles, ref.obstacles):
        assert o.geometry.area == pytest.approx(c * c * r.geometry.area, rel=1e-12)
    assert pb.schedule.depth == tuple(c * d for d in ref.schedule.depth)


@pytest.mark.parametrize("c", SCALES)
@pytest.mark.parametrize("path", CHECKED, ids=lambda p: p.stem)
def test_check_is_scale_free(tmp_path, path, c):
    """``snakeopt check`` of the scaled file: the same summary, scaled, in about the same time."""
    f = tmp_path / f"{path.stem}.toml"
    f.write_text(to_toml(scale_problem_dict(_table(path), c)))
    t0 = time.perf_counter()
    ref, _ = check_summary(str(path))
    t1 = time.perf_counter()
    got, _ = check_summary(str(f))
    t2 = time.perf_counter()
    assert t2 - t1 <= 3 * (t1 - t0) + 2.0  # geometry sampling relative to width and length
    assert got["length"] == pytest.approx(c * ref["length"], rel=1e-12)
    assert got["max_depth"] == pytest.approx(c * ref["max_depth"], rel=1e-9)
    assert got["walls"] == ref["walls"] and got["steps"] == ref["steps"]
    for a, b in zip(got["tunnels"], ref["tunnels"]):
        assert a["length"] == pytest.approx(c * b["length"], rel=1e-12)
        assert np.allclose(a["exit"], c * np.asarray(b["exit"]), rtol=1e-9, atol=1e-12 * c)
        if b["centreline_clearance"] is not None:
            assert a["centreline_clearance"] == pytest.approx(c * b["centreline_clearance"], rel=1e-9)


#: The cases the suite plans: both scales, one tunnel and a field, an active goal, the curvature
#: bound active in the base and in the tip; every other (problem, scale) is a ``gate`` test that
#: .ci/run runs after it (two tunnels' connectors among them).
SUITE_CASES = {("paper_fig5", 1e-3), ("field_gap", 1e-3), ("long_bend", 1e-3), ("bind_goal", 1e-3),
               ("bind_kappa", 1e3), ("bind_tip_kappa", 1e3)}


@pytest.mark.parametrize("path,c", [
    pytest.param(p, c, id=f"{p.stem}-{c:g}", marks=() if (p.stem, c) in SUITE_CASES else pytest.mark.gate)
    for p in PLANNED for c in SCALES])
def test_scaled_problem_solves_like_the_original(path, c):
    pb0, pl0, ref = _plan(path, 1.0)
    pb, pl, sol = _plan(path, c)
    assert ref.success, ref.message
    assert sol.success == ref.success, sol.message
    assert len(sol.frames) == len(ref.frames)  # an approach and a way back add frames: the same ones
    assert sum(f.phase == "insert" for f in sol.frames) == STEPS
    L = pb0.length
    assert [(l[0], l[1]) for l in sol.legs] == [(l[0], l[1]) for l in ref.legs]
    assert np.allclose([l[2:] for l in sol.legs], c * np.array([l[2:] for l in ref.legs]), rtol=0, atol=1e-9 * c * L)
    for f, r in zip(sol.frames, ref.frames):
        assert f.depth == pytest.approx(c * r.depth, rel=1e-12, abs=1e-12 * c * L)
        assert [g.role for g in f.segments] == [g.role for g in r.segments]
        assert np.allclose([(g.s0, g.s1) for g in f.segments], c * np.array([(g.s0, g.s1) for g in r.segments]),
                           rtol=0, atol=1e-9 * c * L)
        err = max(np.max(np.abs(f.x1 / c - r.x1)), np.max(np.abs(f.x2 / c - r.x2))) / L
        assert err <= 1e-6, f"frame {r.index}: positions differ by {err:.3g} of the length"
        assert np.allclose(f.theta, r.theta, rtol=0, atol=1e-6)
        assert np.allclose(f.kappa * c, r.kappa, rtol=0, atol=1e-6 * np.max(np.abs(r.kappa)))
        cf, cr = f.certificate, r.certificate
        assert cf["clearance"] == pytest.approx(c * cr["clearance"], rel=1e-6)
        assert cf["margin"] == pytest.approx(c * cr["margin"], rel=1e-12)
        assert cf["residual"] <= 1e-9 and cf["interior_deviation"] <= 1e-9

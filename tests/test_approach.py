"""The approach phase from a start shape and the way back out (snakeopt.approach), against independent
values: the plan without a start (a cold solve of the first frame), the closed form of a straight line,
exact clearance, central differences of re-solved neighbouring depths and of the frames themselves."""

import copy
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from snakeopt.approach import ShapeChecker, progress, shape_path, start_coefficients
from snakeopt.errors import PlanningError, ProblemError
from snakeopt.export import joints_csv
from snakeopt.fitting import fit_solution, joints_from_angles
from snakeopt.planner import Planner
from snakeopt.problem import Start, load_problem, validate_problem
from snakeopt.solution import Solution
from snakeopt.velocity import add_velocities, exterior_rates, frame_velocity

#: the module fixtures whose tests run in one pytest-xdist worker (conftest: each planned once)
XDIST_GROUPS = ("straight",)


def _short(pb, steps=30):
    return validate_problem(replace(pb, schedule=replace(pb.schedule, steps=steps)))


@pytest.fixture(scope="module")
def straight():
    """paper_straight (30 steps) planned with its straight start and way back, and without either."""
    pb = _short(load_problem("paper_straight"))
    pl = Planner(pb)
    sol = pl.plan()
    cold = Planner(replace(pb, start=None, schedule=replace(pb.schedule, returns=False))).plan()
    assert sol.success, sol.message
    assert cold.success, cold.message
    return pb, pl, sol, cold


def _phase(sol, name):
    return [f for f in sol.frames if f.phase == name]


def test_a_straight_start_reaches_the_first_frame(straight):
    pb, pl, sol, cold = straight
    app = _phase(sol, "approach")
    L, h = pb.length, pb.base_heading
    # frame 0 is the straight arm itself: x = base + s (sin h, cos h), kappa = 0 (closed form)
    s = app[0].s * L
    assert np.allclose(app[0].x1, pb.base_position[0] + s * math.sin(h), rtol=0, atol=1e-12)
    assert np.allclose(app[0].x2, pb.base_position[1] + s * math.cos(h), rtol=0, atol=1e-12)
    assert np.max(np.abs(app[0].kappa)) == 0.0
    # the approach's NLP at the end of its path gives the first frame to 1e-9 ...
    assert pl.approach_gap <= 1e-9, pl.approach_gap
    # ... and that first frame is the one the plan without a start finds from a cold start
    first = _phase(sol, "insert")[0]
    assert first.depth == 0.0
    assert np.allclose(first.segments[0].coeffs, cold.frames[0].segments[0].coeffs, rtol=0, atol=1e-9)
    assert np.allclose(first.x1, cold.frames[0].x1, rtol=0, atol=1e-9)
    # and so is the rest of the insertion, step by step
    ins = _phase(sol, "insert")
    assert len(ins) == len(cold.frames)
    assert max(np.max(np.hypot(a.x1 - b.x1, a.x2 - b.x2)) for a, b in zip(ins, cold.frames)) <= 1e-9


def test_every_approach_frame_is_certified(straight):
    pb, pl, sol, _ = straight
    app = _phase(sol, "approach")
    assert len(app) >= 2
    depths = np.array([f.depth for f in app])
    assert np.all(np.diff(depths) > 0) and depths[-1] < 0 and depths[0] == pytest.approx(-pl.route.length, abs=1e-12)
    for f in app:
        c = f.certificate
        assert c.ok, c.violations
        assert c["residual"] <= 1e-9
        assert c["clearance"] >= pb.clearance_margin - 1e-9
        assert c["motion"] <= 10.0
        # the tip is where the path's reference puts it (exactly the certificate's residual, recomputed)
        tip, heading, _ = pl.route.pose(f.depth)
        p, th = f.curve.frame(pb.length)
        assert np.hypot(*(p - tip)) <= 1e-9 and abs(math.remainder(th - heading, 2 * math.pi)) <= 1e-9
    # the approach moves smoothly: every material point moves at most 1.5 x the depth (measured 1.47)
    assert max(f.certificate["motion"] for f in app[1:]) <= 1.5


def test_the_way_back_is_the_way_in_reversed(straight):
    pb, pl, sol, _ = straight
    way_in = [f for f in sol.frames if f.phase != "return"]
    back = _phase(sol, "return")
    assert len(back) == len(way_in) - 1
    for j, f in enumerate(back):
        src = way_in[-2 - j]
        assert f.depth == src.depth and np.array_equal(f.x1, src.x1) and np.array_equal(f.x2, src.x2)
        assert f.certificate.ok and f.index == len(way_in) + j
    # it ends in the start shape: straight
    assert np.max(np.abs(back[-1].kappa)) == 0.0
    t = progress(sol.frames)
    assert np.all(np.diff(t) > 0)


def test_reversed_velocities_are_the_negated_ones(straight):
    pb, pl, sol, _ = straight
    vel = add_velocities(pb, sol)
    frames = vel.frames
    way_in = [f for f in frames if f.phase != "return"]
    n = len(way_in)
    for j, f in enumerate(frames[n:]):
        src = way_in[-2 - j]
        assert np.array_equal(f.vx1, -src.vx1) and np.array_equal(f.vx2, -src.vx2)
    # independent of the rule above: on the way back the depth falls as the progress grows, so a
    # return frame's velocity is the central difference (x(d - delta) - x(d + delta)) / (2 delta) of
    # frames re-solved at neighbouring depths (fourth order), here at an insertion depth
    k = n + (len(frames) - n) // 3
    f = frames[k]
    assert f.phase == "return" and f.depth > 0
    plain = Planner(replace(pb, start=None, schedule=replace(pb.schedule, returns=False)), certify=False)
    plain.build_legs()
    st = {}
    for j, dd in enumerate(np.linspace(pb.schedule.depth[0], f.depth, 8)):
        plain.frame(j, float(dd), st)

    def at(dd):
        g = plain.frame(0, f.depth + dd, copy.deepcopy(st))
        return np.stack([g.x1, g.x2], 1)

    delta = 1e-5
    fd = -(8 * (at(delta) - at(-delta)) - (at(2 * delta) - at(-2 * delta))) / (12 * delta)
    v = np.stack([f.vx1, f.vx2], 1)
    err = np.max(np.abs(fd - v)) / np.max(np.abs(v))
    assert err <= 1e-6, err
    # joint rates of the fits: negated too
    fitted, _ = fit_solution(pb, vel, methods=("linear",))
    fr = fitted.frames
    for j, f in enumerate(fr[n:]):
        assert np.array_equal(f.fits["linear"].qdot, -fr[n - 2 - j].fits["linear"].qdot)
        assert np.array_equal(f.fits["linear"].q, fr[n - 2 - j].fits["linear"].q)


def test_approach_velocities_match_central_differences(straight):
    """The approach's da/dd is the KKT sensitivity to the moving end pose and reference: against a
    fourth-order central difference of frames re-solved at neighbouring depths."""
    pb, _, _, _ = straight
    pl = Planner(pb, certify=False)
    depths = pl.depths()
    st = {}
    jobs, _ = pl._prepare_approach([(float(d), "insert") for d in depths], st, {})
    app = [d for d, ph in jobs if d < 0]
    k = len(app) // 2
    for j, d in enumerate(app[: k + 1]):
        f = pl.approach_frame(j, d, st)
    st_k = copy.deepcopy(st)
    v = np.stack(frame_velocity(f, exterior_rates(f)), 1)
    delta = 1e-4

    def at(dd):
        s = copy.deepcopy(st_k)
        g = pl.approach_frame(k + 1, f.depth + dd, s)
        return np.stack([g.x1, g.x2], 1)

    fd = (8 * (at(delta) - at(-delta)) - (at(2 * delta) - at(-2 * delta))) / (12 * delta)
    err = np.max(np.abs(fd - v)) / np.max(np.abs(v))
    assert err <= 1e-6, err
    # the planned solution's return frame at this depth moves the other way
    _, _, sol, _ = straight
    vel = add_velocities(pb, sol)
    back = next(g for g in vel.frames if g.phase == "return" and g.depth == f.depth)
    err = np.max(np.abs(-fd - np.stack([back.vx1, back.vx2], 1))) / np.max(np.abs(v))
    assert err <= 1e-6, err


@pytest.mark.gate
def test_a_field_from_given_joints():
    pb = load_problem("field_two_joints").with_options(steps=20)  # the schedule shortened: the approach is the point
    pl = Planner(pb)
    sol = pl.plan()
    assert sol.success, sol.message
    app = _phase(sol, "approach")
    # the start curve fits the arm's joints within the clearance margin
    P = joints_from_angles(np.array(pb.start.values), pb.base_position, pb.base_heading, pb.length)
    s = np.linspace(0.0, pb.length, pb.links + 1)
    err = np.max(np.hypot(*(app[0].curve.position(s) - P).T))
    assert err == pytest.approx(pl.start_fit_error, rel=1e-9) and err <= pb.clearance_margin
    # the path of shapes needed an RRT (the straight morph of the coefficients crosses the walls)
    assert len(pl.route.samples) > 2
    assert pl.approach_gap <= 1e-9
    # the approach runs on past depth 0 into the first tunnel, to the schedule's start
    d0 = pl.depths()[0]
    assert any(0 <= f.depth < d0 for f in app) and _phase(sol, "insert")[0].depth == d0
    assert all(f.certificate.ok for f in sol.frames)
    assert len(_phase(sol, "return")) == len(sol.frames) - len(_phase(sol, "return")) - 1


def test_solution_json_round_trip_and_rules(straight, tmp_path):
    pb, pl, sol, _ = straight
    path = tmp_path / "solution.json"
    sol.to_json(path)
    back = Solution.from_json(path)
    assert [f.phase for f in back.frames] == [f.phase for f in sol.frames]
    assert back.definition.start == pb.start and back.definition.schedule.returns
    d = json.loads(path.read_text())

    def refused(edit, match):
        e = copy.deepcopy(d)
        edit(e)
        with pytest.raises(ValueError, match=match):
            Solution.from_dict(e)

    n_app = len(_phase(sol, "approach"))
    assert n_app >= 3
    refused(lambda e: e["frames"][1].__setitem__("phase", "insert"), r"frames\[2\]\.phase: expected a phase no earlier than 'insert'")
    refused(lambda e: e["frames"][0].__setitem__("phase", "return"), r"frames\[1\]\.phase: expected a phase no earlier than 'return'")
    refused(lambda e: e["frames"][-1].__setitem__("depth", e["frames"][-1]["depth"] - 1e-3),
            r"frames\[\d+\]\.depth: expected (a depth < |the depth of frames\[0\])")
    refused(lambda e: e["definition"].pop("start"), r"frames: expected no approach frames \(the definition has no \[start\]\)")
    refused(lambda e: e["definition"]["schedule"].pop("return"), r"frames: expected no return frames")
    refused(lambda e: e["frames"][0].__setitem__("phase", "sideways"), r"frames\[0\]\.phase")
    # a successful plan is complete, and its way back is its way in reversed, sample for sample
    n = len(d["frames"])
    way_in = sum(1 for f in sol.frames if f.phase != "return")
    refused(lambda e: e["frames"].pop(), rf"frames: expected {way_in - 1} return frames, the way in reversed \(success is true\)")
    refused(lambda e: e["frames"][n - 3].__setitem__("x1", e["frames"][1]["x1"]),
            rf"frames\[{n - 3}\]\.x1: expected the samples of frames\[{2 * way_in - 2 - (n - 3)}\]")
    i = n_app + 3  # an insert frame, and its mirror on the way back
    def shift(e):
        for j in (i, 2 * way_in - 2 - i):
            e["frames"][j]["depth"] += 1e-6
    refused(shift, rf"frames\[{i}\]\.depth: expected the schedule's depth")
    def below(e):
        for j in (n_app, 2 * way_in - 2 - n_app):
            e["frames"][j]["depth"] = -1e-3
    refused(below, rf"frames\[{n_app}\]\.depth: expected a depth >= 0 \(only approach frames come before the entrance\)")
    def no_start_frame(e):  # the approach without its first frame (the start shape), and the way back to match
        del e["frames"][-1], e["frames"][0]
    refused(no_start_frame, r"frames\[0\]\.curve\.pieces\[0\]\.coeffs: expected the definition's start shape")
    refused(lambda e: e["definition"].__setitem__("start", {"curvature": [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]}),
            r"frames\[0\]\.curve\.pieces\[0\]\.coeffs: expected the definition's start shape, found coefficients 0\.01")
    # velocities on the way back are the way in's, negated
    vel = add_velocities(pb, sol).to_dict()
    Solution.from_dict(copy.deepcopy(vel))
    e = copy.deepcopy(vel)
    e["frames"][n - 2]["vx1"] = [-v for v in e["frames"][n - 2]["vx1"]]
    with pytest.raises(ValueError, match=rf"frames\[{n - 2}\]\.vx1: expected the velocities of frames\[1\] negated"):
        Solution.from_dict(e)


def test_joints_csv_has_the_phases(straight):
    pb, pl, sol, _ = straight
    fitted, _ = fit_solution(pb, add_velocities(pb, sol), methods=("linear",))
    lines = joints_csv(fitted, "linear").splitlines()
    head = lines[0].split(",")
    assert head[-2:] == ["progress", "phase"] and head[0] == "depth"
    rows = [r.split(",") for r in lines[1:]]
    assert [r[-1] for r in rows] == [f.phase for f in sol.frames]
    assert np.allclose([float(r[-2]) for r in rows], progress(sol.frames), rtol=0, atol=0)


# -- the start shape's rules (checked when planning starts) -----------------------------------

def _with_start(name, start, **kw):
    pb = load_problem(name)
    return replace(pb, start=start, **kw)


@pytest.mark.parametrize("name,start,match", [
    # the straight arm of the paper's example (base heading 0) runs through the maze
    ("paper_straight", Start("straight"), None),
    ("paper_straight", Start("curvature", (100.0, 0, 0, 0, 0, 0)), r"start: the start curve bends to \|kappa\| 100, beyond max_curvature 60"),
    # a loop of total turn 7 rad > 2 pi below the base: clear of the maze, within the bound, crossing itself
    ("paper_straight", Start("curvature", (7.0, 0, 0, 0, 0, 0)), r"start: the start curve crosses itself"),
    ("field_two_joints", Start("joints", (0.0,) * 14), r"start: the start joints put a link into an obstacle or a tunnel wall"),
    ("field_two_joints", Start("joints", (0.9, 0.3, 0.2, 0.1, 0.05) + (0.0,) * 9),
     r"start: no curve of the family \(fourier, 6 modes\) passes within the clearance margin 0\.01 of the start joints \(the nearest is 0\.0187 away\)"),
])
def test_start_shapes_that_break_a_rule(name, start, match):
    pb = _with_start(name, start)
    if match is None:  # paper_straight with the paper's base heading: the straight arm hits the maze
        pb = replace(pb, base_heading=0.0)
        match = r"start: the straight start runs into an obstacle or a tunnel wall \(clearance -?[\d.e-]+\)"
    with pytest.raises(ProblemError, match=match) as info:
        Planner(pb).plan()
    assert "\n" not in str(info.value)


def test_cli_exit_2_for_a_start_in_an_obstacle(tmp_path):
    import subprocess
    import sys

    from snakeopt.export import problem_toml

    src = tmp_path / "p.toml"
    src.write_text(problem_toml(replace(load_problem("paper_straight"), base_heading=0.0)))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", str(src), "--out", str(out), "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "start: the straight start runs into an obstacle" in r.stderr
    assert not out.exists()


def test_the_start_checker_is_a_lower_bound_of_the_exact_clearance():
    """ShapeChecker.room (sampled chords minus the sagitta) never exceeds the exact clearance
    (Geometry.curve_clearance refined to 1e-9) minus the margin, over random shapes around the field's
    start that keep clear of every solid."""
    pb = load_problem("field_two_joints")
    pl = Planner(pb)
    chk = ShapeChecker(pl)
    rng = np.random.default_rng(3)
    a0, _ = start_coefficients(pb, pl.family)
    from snakeopt.curve import Curve, ModalPiece

    n = 0
    for _ in range(60):
        a = a0 + rng.normal(0, 2.0, a0.size)
        c_room, k_room = chk.room(a)
        if k_room <= 0 or not math.isfinite(c_room) or c_room + chk.margin <= 0:
            continue  # beyond the bound, crossing itself, or into a solid (the screen only says "no")
        curve = Curve((ModalPiece(pl.family, tuple(a), 1.0),), origin=pb.base_position, heading=pb.base_heading)
        kb = float(np.max(np.abs(curve.kappa(np.linspace(0, 1, 4001))))) * 1.01
        # floor above any clearance: refined until the bound is within tol of the true minimum
        exact = pl.unit_geometry.curve_clearance(curve.position, 0.0, 1.0, kbound=kb, floor=10.0, tol=1e-9).lower
        assert c_room + chk.margin <= exact + 1e-9
        n += 1
    assert n >= 20


@pytest.mark.gate
def test_a_blocked_straight_morph_takes_the_rrt_and_a_blocked_one_fails():
    pb = load_problem("field_two_joints")
    pl = Planner(pb)
    chk = ShapeChecker(pl)
    a0, _ = start_coefficients(pb, pl.family)
    goal = np.array(pl.frame(0, 0.0, {}).segments[0].coeffs)
    assert not chk.segment(a0, goal)  # the straight morph swings the arm through the walls
    path = shape_path(chk, a0, goal)
    assert len(path) > 2 and np.array_equal(path[0], a0) and np.array_equal(path[-1], goal)
    assert all(chk.segment(a, b) for a, b in zip(path[:-1], path[1:]))
    # every shape on the path, sampled densely (an independent look), keeps the margin
    for a, b in zip(path[:-1], path[1:]):
        for t in np.linspace(0, 1, 41):
            assert chk.room(a + t * (b - a))[0] > 0
    with pytest.raises(PlanningError, match=r"approach: no path of clear shapes from the start shape to the first frame in 3 draws"):
        shape_path(chk, a0, goal, samples=3)


def test_reaching_another_shape_is_refused(straight):
    """The check that the approach ends in the first frame, fed an approach that does not."""
    pb, _, _, _ = straight
    pl = Planner(pb, certify=False)
    st = {}
    jobs, _ = pl._prepare_approach([(float(d), "insert") for d in pl.depths()], st, {})
    app = [d for d, _ in jobs if d < 0]
    for j, d in enumerate(app):
        pl.approach_frame(j, d, st)
    pl._check_reached(len(app) - 1, copy.deepcopy(st))  # passes as planned
    assert pl.approach_gap <= 1e-9
    bad = copy.deepcopy(st)
    bad["approach"]["goal"] = bad["approach"]["goal"] + 1e-3  # a first frame the approach did not aim at
    with pytest.raises(PlanningError, match=r"the approach reaches the first entrance in another shape than the first frame"):
        pl._check_reached(len(app) - 1, bad)


def test_out_and_back_from_the_command_line(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", "paper_fig5", "--steps", "12", "--out-and-back",
                        "--out", str(out), "--no-gif", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["phases"] == {"approach": 0, "insert": 12, "return": 11}
    sol = Solution.from_json(out / "solution.json")
    assert [f.phase for f in sol.frames] == ["insert"] * 12 + ["return"] * 11
    assert sol.frames[-1].depth == sol.frames[0].depth


def test_the_frames_limit_counts_the_approach_and_the_way_back():
    """links x frames <= LIMITS["links*steps"]: an approach adds at most [start] steps + the schedule's
    steps to the way in, the way back doubles it (the fits keep ~6.5 kB per link and frame)."""
    from snakeopt.problem import LIMITS, problem_from_dict
    import tomllib

    from conftest import VALID

    d = tomllib.loads(VALID)
    d["manipulator"]["links"] = 1000
    d["schedule"]["steps"] = 50  # 50 000 link-frames: loads
    cap = LIMITS["links*steps"]
    d["start"] = {"shape": "straight", "steps": cap // 1000 - 100}  # way in: 50 + 50 + 100 = 200 frames
    problem_from_dict(d)
    d["start"]["steps"] += 1
    with pytest.raises(ProblemError, match=r"start: expected manipulator.links × planned frames at most 200000, found 1000 × 201 = 201000 \(the way in: 50 steps \+ up to 101 on the approach.s path \+ up to 50 from depth 0 to the schedule.s start\)"):
        problem_from_dict(d)
    d["start"]["steps"] = 50  # 150 frames in, counted twice with the way back
    d["schedule"]["return"] = True
    with pytest.raises(ProblemError, match=r"start: expected .* at most 200000, found 1000 × 300 = 300000 .*; the way back as many\)"):
        problem_from_dict(d)


def test_links_override_against_start_joints(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", "field_two_joints", "--links", "10", "--out",
                        str(tmp_path / "o"), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().endswith("--links: expected 14 links, one per angle of the [start] joints of "
                                     "field_two_joints.toml (built in), found 10")


def test_start_joints_within_the_arm_radius_are_refused():
    """[manipulator] radius: the start joints' links must keep the radius from every feature; the
    rule trips just above the links' clearance and holds just below it."""
    from snakeopt.approach import check_start
    from snakeopt.clearance import Field
    from snakeopt.fitting import joints_from_angles

    pb = load_problem("field_two_joints")
    P = joints_from_angles(np.asarray(pb.start.values), pb.base_position, pb.base_heading, pb.length)
    c = Field(pb).polyline_clearance(P)
    assert c > 0.005
    with pytest.raises(ProblemError, match=r"start: the start joints put a link into an obstacle or a tunnel wall "
                                           r"\(clearance [\d.]+, within the arm's radius"):
        check_start(Planner(replace(pb, radius=c + 1e-6)))
    try:
        check_start(Planner(replace(pb, radius=c - 1e-6)))
    except ProblemError as exc:  # a later rule (the backbone's margin) may refuse it; this one may not
        assert "put a link into" not in str(exc)

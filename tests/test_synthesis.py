"""Tunnel synthesis: routes through every field of problems/, certified, solved; blocked and too-long fields."""

import math
import subprocess
import sys

import numpy as np
import pytest
import shapely

from snakeopt.errors import ProblemError
from snakeopt.planner import Planner
from snakeopt.problem import load_problem, parse_problem
from snakeopt.synthesis import fillet_route

from conftest import ROOT, gated

FIELDS = sorted((ROOT / "problems").glob("field_*.toml"))


def test_the_field_library():
    names = {p.stem for p in FIELDS}
    assert {"field_maze", "field_gap", "field_two"} <= names
    counts = [len(load_problem(p).obstacles) for p in FIELDS if "random" in p.stem]
    assert len(counts) >= 3 and min(counts) >= 10 and max(counts) <= 50 and 50 in counts


#: the fields the suite plans (field_two_joints' approach, 30 s, and two smaller random fields are
#: ``gate`` tests that .ci/run runs after it)
SYNTHESIS_SUITE = {"field_gap", "field_maze", "field_two", "field_random_50"}


@pytest.mark.parametrize("path", gated(FIELDS, SYNTHESIS_SUITE))
def test_field_route_is_certified_and_solved(path):
    pb = load_problem(path)
    assert pb.synthesis is not None and pb.goal is not None
    w = pb.tunnels[0].width
    margin = pb.raw["synthesis"].get("margin", 0.1 * w)
    kmax = pb.raw["synthesis"].get("max_curvature", pb.max_curvature)
    for t in pb.tunnels:
        # exact clearance of the centreline (dense samples, chord error ~1e-9) and the curvature bound
        cl = t.sample()
        for ob in pb.obstacles:
            assert ob.distance_to_line(cl) >= w / 2 + margin - 1e-8
        assert t.max_curvature <= kmax + 1e-9
    # G1: each tunnel's pieces meet with one heading (by construction of Curve), and the last tunnel ends at the goal
    end, _ = pb.tunnels[-1].exit()
    assert np.hypot(*(end - pb.goal.position)) < 1e-9
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    assert sol.max_residual <= 1e-9 and sol.min_clearance > 0
    last = [f for f in sol.frames if f.phase == "insert"][-1]  # (before a way back out)
    tip = np.array([last.x1[-1], last.x2[-1]])
    assert np.hypot(*(tip - pb.goal.position)) < 1e-8  # the tip ends at the goal


def test_two_tunnel_field_uses_a_connector():
    pb = load_problem(ROOT / "problems" / "field_two.toml")
    assert len(pb.tunnels) == 2
    sol = Planner(pb).plan()
    roles = {tuple(g.role for g in f.segments) for f in sol.frames}
    assert ("base", "tunnel", "connector") in roles and ("base", "tunnel", "between", "tunnel") in roles


def test_fillet_is_g1_and_within_the_allowance():
    corners = np.array([[0.0, 0.0], [0.0, 0.5], [0.4, 0.6], [0.1, 1.0]])
    # only a radius 0.0124 fits the corner at (0.4, 0.6) within 0.01: a Dubins path replaces it, unless
    # that path is not clear
    with pytest.raises(ValueError, match=r"no route within the curvature bound: the corner at \[0\.4, 0\.6\]"):
        fillet_route(corners, r_min=0.02, allowance=0.01, clear=lambda xy: False)
    from snakeopt.curve import ArcPiece as _A, Curve as _C

    s0, h0, pcs = fillet_route(corners, r_min=0.02, allowance=0.01)
    cd = _C(tuple(_A(l, k) for l, k in pcs), origin=s0, heading=h0)
    assert np.allclose(cd.end_frame()[0], corners[-1], rtol=0, atol=1e-9)
    assert max(abs(k) for _, k in pcs) <= 1 / 0.02 + 1e-9
    start, heading, pieces = fillet_route(corners, r_min=0.02, allowance=0.03)
    from snakeopt.curve import ArcPiece, Curve

    c = Curve(tuple(ArcPiece(l, k) for l, k in pieces), origin=start, heading=heading)
    assert np.allclose(c.end_frame()[0], corners[-1], rtol=0, atol=1e-12)
    xy = c.position(np.linspace(0, c.length, 4000))
    poly = shapely.LineString(corners)
    # the arc is sampled every ~3e-4, so the distance from a corner to it is overestimated by up to ~1e-6
    assert float(shapely.hausdorff_distance(poly, shapely.LineString(xy))) <= 0.03 + 1e-6
    assert max(abs(k) for _, k in pieces) <= 1 / 0.02


FIELD = """
name = "f"
[manipulator]
links = 8
max_curvature = 40.0
[base]
position = [0.0, 0.0]
[synthesis]
width = 0.05
[goal]
position = [0.0, 0.7]
[schedule]
steps = 10
"""


def test_dubins_paths_end_at_the_target_pose_and_are_short():
    from snakeopt.curve import ArcPiece, Curve
    from snakeopt.synthesis import dubins

    rng = np.random.default_rng(4)
    for _ in range(200):
        p0, p1 = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        t0, t1, r = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi), rng.uniform(0.05, 0.5)
        path = dubins(p0, t0, p1, t1, r)
        c = Curve(tuple(ArcPiece(l, k) for l, k in path), origin=p0, heading=t0)
        end, th = c.end_frame()
        assert np.hypot(*(end - p1)) < 1e-9 and abs(math.remainder(th - t1, 2 * math.pi)) < 1e-9
        assert all(abs(k) in (0.0, pytest.approx(1 / r)) for _, k in path)
        # a CSC word is at most two arcs below a full turn each plus the line between the circles
        assert c.length <= np.hypot(*(p1 - p0)) + 2 * r + 4 * math.pi * r + 1e-9
    # straight ahead: the path is the segment itself
    assert dubins([0, 0], 0.0, [0, 1], 0.0, 0.1) == ((1.0, 0.0),)


def test_blocked_field_is_reported():
    # a closed ring of four walls around the goal
    text = FIELD + "".join(f"[[obstacles]]\npolygon = {p}\n" for p in (
        [[-0.2, 0.55], [0.2, 0.55], [0.2, 0.58], [-0.2, 0.58]], [[-0.2, 0.82], [0.2, 0.82], [0.2, 0.85], [-0.2, 0.85]],
        [[-0.2, 0.55], [-0.17, 0.55], [-0.17, 0.85], [-0.2, 0.85]], [[0.17, 0.55], [0.2, 0.55], [0.2, 0.85], [0.17, 0.85]]))
    with pytest.raises(ProblemError, match=r"synthesis: no route: the way from \[0\.0, 0\.0\] to \[0\.0, 0\.7\] is blocked"):
        parse_problem(text, "blocked.toml")


def test_goal_inside_an_obstacle_is_reported():
    text = FIELD + "[[obstacles]]\ncircle = [0.0, 0.7, 0.05]\n"
    with pytest.raises(ProblemError, match=r"no route: the goal \[0\.0, 0\.7\] is within"):
        parse_problem(text, "goal.toml")


def test_too_long_field_is_reported():
    text = FIELD.replace("position = [0.0, 0.7]", "position = [0.0, 1.2]") + \
        "[[obstacles]]\npolygon = [[-2, 0.4], [-0.1, 0.4], [-0.1, 0.45], [-2, 0.45]]\n" \
        "[[obstacles]]\npolygon = [[0.0, 0.4], [2, 0.4], [2, 0.45], [0.0, 0.45]]\n"
    with pytest.raises(ProblemError, match=r"too long: it needs length .* the manipulator has 1"):
        parse_problem(text, "long.toml")


def test_field_file_rules():
    with pytest.raises(ProblemError, match=r"tunnels: give either \[\[tunnels\]\] or \[synthesis\], not both"):
        parse_problem(FIELD + "[[tunnels]]\nentrance = [0, 0.3]\nwidth = 0.05\npieces = [ { line = 0.1 } ]\n")
    with pytest.raises(ProblemError, match=r"goal: missing required key"):
        parse_problem(FIELD.replace("[goal]\nposition = [0.0, 0.7]\n", ""))
    with pytest.raises(ProblemError, match=r"synthesis\.width: expected a positive number"):
        parse_problem(FIELD.replace("width = 0.05", "width = -1"))


def test_synthesize_command_writes_an_ordinary_problem(tmp_path):
    out = tmp_path / "two.toml"
    r = subprocess.run([sys.executable, "-m", "snakeopt", "synthesize", str(ROOT / "problems" / "field_two.toml"),
                        "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    written = load_problem(out)
    original = load_problem(ROOT / "problems" / "field_two.toml")
    assert written.synthesis is None and len(written.tunnels) == len(original.tunnels)
    for a, b in zip(written.tunnels, original.tunnels):
        assert np.allclose(a.entrance, b.entrance, rtol=0, atol=1e-15) and a.pieces == b.pieces
    assert written.schedule == original.schedule


def test_a_width_that_would_need_too_many_samples_is_refused(tmp_path):
    """``[synthesis] width = 1e-9`` once took 6 GB in ``check``; the cap is SPLIT_SAMPLES."""
    import resource
    import time

    from snakeopt.synthesis import SPLIT_SAMPLES

    text = (ROOT / "problems" / "field_gap.toml").read_text()
    assert "width = 0.05" in text
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(ProblemError, match=rf"synthesis: a width of 1e-09 would need .* more than the {SPLIT_SAMPLES}"):
        parse_problem(text.replace("width = 0.05", "width = 1e-9"), "tiny.toml")
    assert time.perf_counter() - t0 <= 10.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 <= 500_000  # KiB: well under 1 GB


def test_ctrl_c_inside_the_visibility_graph_is_acted_on_within_a_block():
    """A field of 600 squares (thousands of corners): the visibility test runs in blocks of pairs
    and honours a pending Ctrl-C after each, so a SIGINT stops it within a block, not at its end
    (22 s later before), and memory stays at a block's size."""
    import os
    import signal
    import threading
    import time
    import traceback

    from snakeopt import interrupt
    from snakeopt.synthesis import shortest_polyline
    from snakeopt.tunnel import polygon_obstacle

    obs = [polygon_obstacle([[x, y], [x + 0.02, y], [x + 0.02, y + 0.02], [x, y + 0.02]])
           for x in np.arange(25) * 0.04 for y in np.arange(24) * 0.04]
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    with interrupt.deferred():
        timer.start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt) as info:
            shortest_polyline(obs, (-0.1, -0.1), (1.1, 1.1), 0.005)
        elapsed = time.monotonic() - t0
    assert traceback.extract_tb(info.tb)[-1].name == "check"
    assert elapsed <= 2.5, elapsed


def test_loading_a_field_solves_no_nlp_and_the_planner_finds_its_end(monkeypatch):
    """A field loads without building or solving an NLP (its frames run to the end of the path,
    ``depth = [start, "end"]``); the planner solves the connector once and resolves that end: the
    path's curve (first tunnel, connector, second tunnel) from the first entrance, integrated to
    that depth, ends at the last tunnel's exit."""
    import snakeopt.exterior as X
    from snakeopt.curve import Curve

    def refuse(*a, **k):
        raise AssertionError("an NLP was built while loading")

    monkeypatch.setattr(X.ExteriorNLP, "__init__", refuse)
    pb = load_problem(ROOT / "problems" / "field_two.toml")
    assert len(pb.tunnels) == 2 and pb.schedule.depth[1] is None
    with pytest.raises(ValueError, match="end of the tip's path"):
        pb.schedule.depths()
    monkeypatch.undo()
    pl = Planner(pb)
    d = pl.depths()
    assert len(d) == pb.schedule.steps and d[0] == pb.schedule.depth[0]
    path = Curve(tuple(p for leg in pl.legs for p in leg.pieces), origin=pb.tunnels[0].entrance,
                 heading=pb.tunnels[0].heading)
    end, heading = path.end_frame()
    assert path.length == pytest.approx(d[-1], rel=1e-12)
    assert np.allclose(end, pb.tunnels[1].exit()[0], rtol=0, atol=1e-9)


def test_a_field_whose_base_would_coil_is_refused_when_planned():
    """The rule needs the path's end, so the planner applies it. In an empty field the one tunnel is
    the last 0.05 before the goal: a goal 0.4 straight ahead puts the entrance 0.35 from the base,
    the start at 1 - 2.5 x 0.35 = 0.125 and the path's end at 0.05 (the start at least 0.9 of it:
    refused, one line); a goal at 0.45 (start 0) passes."""
    pb = parse_problem(FIELD.replace("position = [0.0, 0.7]", "position = [0.0, 0.4]"), "coil.toml")
    assert pb.schedule.depth == (pytest.approx(0.125, abs=1e-9), None)
    with pytest.raises(ProblemError, match=r"^coil.toml: synthesis: the first entrance is 0.35 from the base: the "
                                           r"manipulator \(1\) would coil before reaching it") as exc:
        Planner(pb).plan()
    assert "\n" not in str(exc.value)
    ok = Planner(parse_problem(FIELD.replace("position = [0.0, 0.7]", "position = [0.0, 0.45]"), "ok.toml"))
    assert ok.depths()[-1] == pytest.approx(0.05, abs=1e-9) and ok.problem.schedule.depth[0] == 0.0

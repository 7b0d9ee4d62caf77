"""Problem files: the library in problems/, a table of bad files, and mutation properties."""

import copy
import math
import os
import re
import subprocess
import sys
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from snakeopt.errors import ProblemError
from snakeopt.problem import (LIMITS, MAX_FILE_BYTES, Goal, check_limit, load_problem, parse_problem,
                              _problem_table, _Validator, problem_from_dict, validate_problem)
from snakeopt.tunnel import circle_obstacle

from conftest import PROBLEMS, ROOT, VALID


def test_library_has_the_required_files():
    names = {p.stem for p in PROBLEMS}
    assert {"paper_fig5", "multi_tunnel", "long_bend", "s_bend", "goal_reach"} <= names


@pytest.mark.parametrize("path", PROBLEMS, ids=lambda p: p.stem)
def test_every_library_file_loads(path):
    pb = load_problem(path)
    assert pb.description.strip()
    assert pb.tunnels and pb.schedule.steps >= 2


def test_paper_problem_matches_section_2_3():
    pb = load_problem()  # the built-in copy
    t = pb.tunnels[0]
    assert np.allclose(t.entrance, [0.0, 0.4])
    assert [k for _, k in t.pieces] == pytest.approx([-math.pi / 0.2, math.pi / 0.2, -math.pi / 0.2])
    assert pb.schedule.depth == (0.0, 0.56)


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD = [
    # (id, edit, expected message)
    ("malformed-toml", lambda t: _edit(t, "[base]", "[base"), r"malformed TOML.*at line 8"),
    ("missing-name", lambda t: _edit(t, 'name = "tiny"', ""), r"name: missing required key"),
    ("missing-schedule", lambda t: t[: t.index("[schedule]")], r"schedule: missing required key"),
    ("unknown-top-key", lambda t: "colour = 'red'\n" + t, r"colour: unknown key"),
    ("unknown-key-suggests", lambda t: _edit(t, "width = 0.05", "widht = 0.05"), r"tunnels\[0\]\.widht: unknown key \(did you mean 'width'\?\)"),
    ("links-type", lambda t: _edit(t, "links = 8", 'links = "eight"'), r"manipulator\.links: expected an integer, found a string"),
    ("width-type", lambda t: _edit(t, "width = 0.05", 'width = "wide"'), r"tunnels\[0\]\.width: expected a number"),
    ("length-bool", lambda t: _edit(t, "length = 1.0", "length = true"), r"manipulator\.length: expected a number, found a boolean"),
    ("width-nan", lambda t: _edit(t, "width = 0.05", "width = nan"), r"tunnels\[0\]\.width: expected a finite number"),
    ("entrance-inf", lambda t: _edit(t, "entrance = [0.0, 0.4]", "entrance = [inf, 0.4]"), r"tunnels\[0\]\.entrance\[0\]: expected a finite"),
    ("length-zero", lambda t: _edit(t, "length = 1.0", "length = 0"), r"manipulator\.length: expected a positive number"),
    ("width-negative", lambda t: _edit(t, "width = 0.05", "width = -0.05"), r"tunnels\[0\]\.width: expected a positive number"),
    ("line-negative", lambda t: _edit(t, "{ line = 0.1 }", "{ line = -0.1 }"), r"tunnels\[0\]\.pieces\[0\]\.line: expected a positive"),
    ("piece-both", lambda t: _edit(t, "{ line = 0.1 }", "{ line = 0.1, arc = 0.2 }"), r"tunnels\[0\]\.pieces\[0\]: expected exactly one"),
    ("arc-no-curvature", lambda t: _edit(t, "{ arc = 0.2, curvature = -10.0 }", "{ arc = 0.2 }"), r"pieces\[1\]\.curvature: missing required key"),
    ("arc-zero-curvature", lambda t: _edit(t, "curvature = -10.0", "curvature = 0.0"), r"pieces\[1\]\.curvature: expected a non-zero"),
    ("curvature-above-max", lambda t: _edit(t, "curvature = -10.0", "curvature = -45.0"), r"pieces\[1\]\.curvature: \|curvature\| 45 exceeds manipulator\.max_curvature 40"),
    ("degenerate-wall", lambda t: _edit(_edit(t, "max_curvature = 40.0\n", ""), "curvature = -10.0", "curvature = -50.0"), r"pieces\[1\]\.curvature: arc radius 0\.02 must exceed half the width"),
    ("tunnel-too-long", lambda t: _edit(t, "{ line = 0.1 }", "{ line = 1.2 }"), r"tunnels\[0\]\.pieces: tunnel length 1\.4 is not shorter than the manipulator"),
    ("obstacle-near-centreline", lambda t: _edit(t, "circle = [0.3, 0.6, 0.05]", "circle = [0.03, 0.45, 0.01]"), r"tunnels\[0\]: centreline comes within 0\.02 of obstacles\[0\], less than half the width"),
    ("overlapping-tunnels", lambda t: t + "[[tunnels]]\nentrance = [0.0, 0.45]\nheading = 0.0\nwidth = 0.05\npieces = [ { line = 0.05 } ]\n", r"tunnels\[1\]: overlaps tunnels\[0\]"),
    ("entrance-out-of-reach", lambda t: _edit(t, "entrance = [0.0, 0.4]", "entrance = [0.0, 1.2]"), r"tunnels\[0\]\.entrance: the entrance is 1\.2 from the base; the manipulator \(1\) cannot reach it"),
    ("depth-too-far", lambda t: _edit(t, "depth = [0.0, 0.3]", "depth = [0.0, 0.65]"), r"schedule\.depth\[1\]: depth 0\.65 leaves a base segment of 0\.35.*expected depth < 0\.6"),
    ("depth-reversed", lambda t: _edit(t, "depth = [0.0, 0.3]", "depth = [0.3, 0.1]"), r"schedule\.depth: expected start <= end"),
    ("depth-shape", lambda t: _edit(t, "depth = [0.0, 0.3]", "depth = [0.3]"), r"schedule\.depth: expected an array \[start, end\]"),
    ("depth-negative", lambda t: _edit(t, "depth = [0.0, 0.3]", "depth = [-0.1, 0.3]"), r"schedule\.depth\[0\]: expected a number >= 0"),
    ("modes-unknown", lambda t: _edit(t, 'modes = "fourier"', 'modes = "chebyshev"'), r"exterior\.modes: expected one of 'paper', 'fourier', 'legendre'.*found 'chebyshev'"),
    ("objective-unknown", lambda t: _edit(t, 'objective = "bending"', 'objective = "fast"'), r"exterior\.objective: expected one of 'bending', 'smooth'"),
    ("steps-zero", lambda t: _edit(t, "steps = 10", "steps = 0"), r"schedule\.steps: expected an integer >= 1, found 0"),
    ("polygon-two-points", lambda t: _edit(t, "polygon = [[-0.4, 0.8], [-0.3, 0.8], [-0.3, 0.9]]", "polygon = [[-0.4, 0.8], [-0.3, 0.8]]"), r"obstacles\[1\]\.polygon: expected at least 3 points"),
    ("polygon-self-intersecting", lambda t: _edit(t, "polygon = [[-0.4, 0.8], [-0.3, 0.8], [-0.3, 0.9]]", "polygon = [[-0.4, 0.8], [-0.3, 0.9], [-0.3, 0.8], [-0.4, 0.9]]"), r"obstacles\[1\]\.polygon: polygon is not simple"),
    ("circle-radius", lambda t: _edit(t, "circle = [0.3, 0.6, 0.05]", "circle = [0.3, 0.6, -0.05]"), r"obstacles\[0\]\.circle\[2\]: expected a positive radius"),
    ("circle-shape", lambda t: _edit(t, "circle = [0.3, 0.6, 0.05]", "circle = [0.3, 0.6]"), r"obstacles\[0\]\.circle: expected \[centre x1, centre x2, radius\]"),
    ("base-inside-obstacle", lambda t: _edit(t, "circle = [0.3, 0.6, 0.05]", "circle = [0.0, -0.01, 0.05]"), r"obstacles\[0\]: the base \[0\.0, 0\.0\] lies inside this obstacle"),
    ("paper-modes-off-axis", lambda t: _edit(_edit(t, 'modes = "fourier"', 'modes = "paper"'), "count = 6\n", "").replace("entrance = [0.0, 0.4]", "entrance = [0.1, 0.4]"), r"exterior\.modes: modes = 'paper' \(eq 24\) needs the first entrance straight ahead"),
    ("no-tunnels", lambda t: "tunnels = []\n" + t.replace(t[t.index("[[tunnels]]"): t.index("[[obstacles]]")], ""), r"tunnels: expected a non-empty array"),
    ("position-shape", lambda t: _edit(t, "position = [0.0, 0.0]", "position = [0.0, 0.0, 1.0, 2.0]"), r"base\.position: expected an array of 2 numbers"),
    ("position-spatial", lambda t: _edit(t, "position = [0.0, 0.0]", "position = [0.0, 0.0, 1.0]"), r"base\.position: a spatial problem .*load_spatial_problem"),
    ("clearance-too-big", lambda t: _edit(t, 'objective = "bending"', 'objective = "bending"\nclearance = 0.03'), r"exterior\.clearance: expected less than half the narrowest tunnel width"),
    ("huge-number", lambda t: _edit(t, "length = 1.0", "length = 1e300"), r"manipulator\.length: expected a number of magnitude at most 1e6"),
    # [start] and [schedule] return (snakeopt.approach)
    ("start-two-shapes", lambda t: t + '[start]\nshape = "straight"\ncurvature = [0, 0, 0, 0, 0, 0]\n', r"start: expected exactly one of .*found 2 \(shape, curvature\)"),
    ("start-no-shape", lambda t: t + "[start]\nsteps = 10\n", r"start: expected exactly one of .*found 0$"),
    ("start-shape-unknown", lambda t: t + '[start]\nshape = "curled"\n', r"start\.shape: expected one of 'straight', found 'curled'"),
    ("start-joints-count", lambda t: t + "[start]\njoints = [0.1, 0.2]\n", r"start\.joints: expected an array of 8 joint angles \(manipulator\.links\), found \[0\.1, 0\.2\]"),
    ("start-joints-degrees", lambda t: t + "[start]\njoints = [0, 0, 0, 30, 0, 0, 0, 0]\n", r"start\.joints\[3\]: expected a relative joint angle in radians, \|q\| <= π, found 30: looks like degrees"),
    ("start-joints-nan", lambda t: t + "[start]\njoints = [0, 0, 0, nan, 0, 0, 0, 0]\n", r"start\.joints\[3\]: expected a finite number"),
    ("start-curvature-count", lambda t: t + "[start]\ncurvature = [1.0]\n", r"start\.curvature: expected an array of 6 coefficients \(exterior\.count\)"),
    ("start-steps", lambda t: t + '[start]\nshape = "straight"\nsteps = 1\n', r"start\.steps: expected an integer >= 2, found 1"),
    ("start-paper-modes", lambda t: _edit(_edit(t, 'modes = "fourier"', 'modes = "paper"'), "count = 6\n", "") + '[start]\nshape = "straight"\n', r"start: an approach phase needs a general family of modes .*found modes = 'paper'"),
    ("start-unknown-key", lambda t: t + '[start]\nshape = "straight"\nspeed = 2\n', r"start\.speed: unknown key"),
    ("return-not-bool", lambda t: _edit(t, "steps = 10", "steps = 10\nreturn = 1"), r"schedule\.return: expected true or false, found an integer 1"),
    # [manipulator] radius and joint_limit (issue 17)
    ("radius-negative", lambda t: _edit(t, "links = 8", "links = 8\nradius = -0.01"), r"manipulator\.radius: expected a number >= 0, found -0\.01"),
    ("radius-bool", lambda t: _edit(t, "links = 8", "links = 8\nradius = true"), r"manipulator\.radius: expected a number, found a boolean"),
    ("radius-half-length", lambda t: _edit(t, "links = 8", "links = 8\nradius = 0.5"), r"manipulator\.radius: expected less than half the length \(0\.5\), found 0\.5"),
    ("radius-fills-tunnel", lambda t: _edit(t, "links = 8", "links = 8\nradius = 0.025"), r"tunnels\[0\]\.width: expected wider than the arm, 2 x manipulator\.radius \(0\.05\), found 0\.05"),
    ("radius-and-clearance", lambda t: _edit(_edit(t, "links = 8", "links = 8\nradius = 0.02"), 'objective = "bending"', 'objective = "bending"\nclearance = 0.006'),
     r"exterior\.clearance: expected less than half the narrowest tunnel width minus manipulator\.radius \(0\.005\), found 0\.006"),
    ("joint-limit-degrees", lambda t: _edit(t, "links = 8", "links = 8\njoint_limit = 45"), r"manipulator\.joint_limit: expected radians in \(0, pi\], found 45\.0 \(it looks like degrees\)"),
    ("joint-limit-above-pi", lambda t: _edit(t, "links = 8", "links = 8\njoint_limit = 6.0"), r"manipulator\.joint_limit: expected radians in \(0, pi\], found 6\.0$"),
    ("name-noncharacter", lambda t: _edit(t, 'name = "tiny"', 'name = "ti\\uFFFFny"'), r"name: expected a name without NUL, control characters, surrogates or noncharacters, found '\\uffff' at position 2"),
    ("joint-limit-zero", lambda t: _edit(t, "links = 8", "links = 8\njoint_limit = 0"), r"manipulator\.joint_limit: expected a positive number"),
    ("joint-limit-no-bound", lambda t: _edit(_edit(t, "max_curvature = 40.0\n", ""), "curvature = -10.0", "curvature = -5.0").replace("links = 8", "links = 8\njoint_limit = 1.0"),
     r"manipulator\.joint_limit: expected manipulator\.max_curvature as well, at most joint_limit x links / length = 8"),
    ("joint-limit-below-bound", lambda t: _edit(t, "links = 8", "links = 8\njoint_limit = 1.0"),
     r"manipulator\.joint_limit: an arc at max_curvature 40 needs joints of 5 rad with 8 links of 0\.125; expected a joint_limit at least that \(or max_curvature at most 8\), found 1"),
]


def test_valid_text_is_valid(valid_text):
    pb = parse_problem(valid_text, "tiny.toml")
    assert pb.name == "tiny"




def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ProblemError, match="no such file"):
        load_problem(tmp_path / "nope.toml")
    with pytest.raises(ProblemError, match="is a directory"):
        load_problem(tmp_path)


def test_cli_reports_one_line_and_exit_code(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(VALID.replace("width = 0.05", "width = -0.05"))
    r = subprocess.run([sys.executable, "-m", "snakeopt", "check", str(path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "tunnels[0].width: expected a positive number" in lines[0]
    assert "Traceback" not in r.stderr


# -- mutation properties --------------------------------------------------------------------

def _paths(d, prefix=()):
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _get_parent(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


WEIRD = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                  st.lists(st.floats(-2, 2), max_size=4), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                  st.sampled_from([0, -1, 0.0, -0.5, 1e-12, 1e5, float("nan"), float("inf"), [], {}, [[0, 0]]]))

LIBRARY = [tomllib.loads(p.read_text()) for p in PROBLEMS]


def mutate(d, data):
    """One to three mutations of the parsed file ``d`` in place (delete a key or item, replace it
    with a WEIRD value, scale a number), drawn from hypothesis's ``data``."""
    for _ in range(data.draw(st.integers(1, 3))):
        paths = _paths(d)
        if not paths:
            break
        path = data.draw(st.sampled_from(paths))
        parent = _get_parent(d, path)
        action = data.draw(st.sampled_from(["delete", "replace", "scale"]))
        key = path[-1]
        if action == "delete":
            del parent[key]
        elif action == "replace":
            parent[key] = data.draw(WEIRD)
        elif isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * data.draw(st.sampled_from([-1, 0, 0.5, 2, 10, 1e9]))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(which=st.integers(0, len(LIBRARY) - 1), data=st.data())
def test_mutated_files_are_valid_or_rejected(which, data):
    d = copy.deepcopy(LIBRARY[which])
    mutate(d, data)
    try:
        problem_from_dict(d, "mutated.toml")
    except ProblemError as exc:
        assert str(exc).startswith("mutated.toml: ") and "\n" not in str(exc)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(which=st.integers(0, len(PROBLEMS) - 1), frac=st.floats(0, 1))
def test_truncated_files_are_valid_or_rejected(which, frac):
    text = PROBLEMS[which].read_text()
    cut = text[: int(len(text) * frac)]
    try:
        parse_problem(cut, "cut.toml")
    except ProblemError as exc:
        assert str(exc).startswith("cut.toml: ")


# -- hostile input: sizes, structure, paths, angles -------------------------------------------

def _deep(n):
    return "[" * n + "0.0" + "]" * n


HOSTILE = [
    # (id, edit, expected message)
    ("name-nul", lambda t: _edit(t, 'name = "tiny"', 'name = "ti\\u0000ny"'), r"name: expected a name without NUL, control characters, surrogates or noncharacters, found '\\x00' at position 2"),
    ("name-newline", lambda t: _edit(t, 'name = "tiny"', 'name = "ti\\nny"'), r"name: expected a name without NUL, control characters, surrogates or noncharacters, found '\\n'"),
    ("name-escape", lambda t: _edit(t, 'name = "tiny"', 'name = "\\u001b[2Jtiny"'), r"name: expected a name without NUL, control characters, surrogates or noncharacters, found '\\x1b'"),
    ("base-heading-degrees", lambda t: _edit(t, "position = [0.0, 0.0]\nheading = 0.0", "position = [0.0, 0.0]\nheading = 90"), r"base\.heading: expected an angle in radians, \|angle\| <= 2π, found 90: looks like degrees; angles are in radians \(90° = 1\.5708\)"),
    ("tunnel-heading-degrees", lambda t: _edit(t, "entrance = [0.0, 0.4]\nheading = 0.0", "entrance = [0.0, 0.4]\nheading = 180.0"), r"tunnels\[0\]\.heading: .*looks like degrees; angles are in radians \(180° = 3\.1416\)"),
    ("goal-heading-degrees", lambda t: t + "[goal]\nposition = [0.0, 0.9]\nheading = -90\n", r"goal\.heading: .*found -90: looks like degrees; angles are in radians \(-90° = -1\.5708\)"),
    ("heading-just-above-2pi", lambda t: _edit(t, "position = [0.0, 0.0]\nheading = 0.0", "position = [0.0, 0.0]\nheading = 6.2832"), r"base\.heading: expected an angle in radians"),
    ("integer-400-digits", lambda t: _edit(t, "links = 8", "links = " + "9" * 400), r"manipulator\.links: expected an integer of magnitude at most 2\*\*53, found an integer of 400 digits"),
    ("integer-5000-digits", lambda t: _edit(t, "links = 8", "links = " + "9" * 5000), r"manipulator\.links: expected an integer of magnitude at most 2\*\*53, found an integer of 5000 digits \(line 6\)"),
    ("integer-hex-huge", lambda t: _edit(t, "steps = 10", "steps = 0x" + "f" * 6000), r"schedule\.steps: expected an integer of magnitude at most 2\*\*53, found an integer of about"),
    ("integer-2**53+1", lambda t: _edit(t, "{ line = 0.1 }", "{ line = 9007199254740993 }"), r"tunnels\[0\]\.pieces\[0\]\.line: expected an integer of magnitude at most 2\*\*53, found 9007199254740993"),
    ("nesting-17", lambda t: _edit(t, "position = [0.0, 0.0]", "position = " + _deep(17)), r"base\.position(\[0\]){15}: arrays or tables nested deeper than 16 levels"),
    ("nesting-5000", lambda t: _edit(t, "position = [0.0, 0.0]", "position = " + _deep(5000)), r"base\.position: arrays or tables nested too deeply for the TOML parser, expected at most 16 levels \(line 9\)"),
    ("nesting-inline-tables", lambda t: _edit(t, "[exterior]", "[exterior]\nx = " + "{a = " * 3000 + "1" + "}" * 3000), r"exterior\.x: arrays or tables nested too deeply"),
    ("key-with-newline", lambda t: '"a\\nb" = 1\n' + t, r'"a\\nb": unknown key'),
    ("flat-depth-range", lambda t: _edit(t, "steps = 10\ndepth = [0.0, 0.3]", "steps = 5\ndepth = [0.2, 0.2]"), r"schedule\.depth: expected start < end for 5 steps, found a flat range \[0\.2, 0\.2\] \(for a single frame at one depth use steps = 1\)"),
    ("tunnel-winds-over-itself", lambda t: _edit(t, "{ arc = 0.2, curvature = -10.0 }", "{ arc = 0.7, curvature = -10.0 }"), r"tunnels\[0\]\.pieces: the tunnel crosses or winds over itself \(its band covers 0\.\d+ of length x width, expected 1\)"),
    ("tunnel-crosses-itself", lambda t: _edit(t, "{ arc = 0.2, curvature = -10.0 }", "{ arc = 0.5, curvature = -10.0 }, { line = 0.15 }"), r"tunnels\[0\]\.pieces: the tunnel crosses or winds over itself"),
    ("width-subnormal", lambda t: _edit(t, "width = 0.05", "width = 5e-324"), r"tunnels\[0\]: needs more than 1e12 points to sample its centreline"),
    ("huge-string-is-shortened", lambda t: _edit(t, 'modes = "fourier"', 'modes = "' + "x" * 100000 + '"'), r"exterior\.modes: expected one of .*found 'xxx.{40,60}\.\.\.$"),
]


@pytest.mark.parametrize("edit,match", [b[1:] for b in BAD + HOSTILE], ids=[b[0] for b in BAD + HOSTILE])
def test_bad_and_hostile_files_are_rejected_with_one_line(edit, match, tmp_path):
    """Both tables (BAD: careless files; HOSTILE: adversarial ones): one short line naming the file."""
    path = tmp_path / "bad.toml"
    path.write_text(edit(VALID))
    with pytest.raises(ProblemError, match=match) as info:
        load_problem(path)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": ")
    assert "\n" not in msg and len(msg.splitlines()) == 1 and len(msg) < 400


def test_a_single_frame_at_one_depth_loads():
    flat = _edit(VALID, "steps = 10\ndepth = [0.0, 0.3]", "steps = 1\ndepth = [0.2, 0.2]")
    assert parse_problem(flat).schedule.depths().tolist() == [0.2]


def test_angles_up_to_2pi_are_directions():
    pb = parse_problem(_edit(VALID, "position = [0.0, 0.0]\nheading = 0.0", "position = [0.0, 0.0]\nheading = -6.283185307179586"))
    assert pb.base_heading == -2 * math.pi
    # modes = "paper" needs the entrance heading equal to the base heading as a direction: 2 pi is 0
    paper = _edit(_edit(VALID, 'modes = "fourier"\ncount = 6', 'modes = "paper"'), "entrance = [0.0, 0.4]\nheading = 0.0",
                  "entrance = [0.0, 0.4]\nheading = 6.283185307179586")
    assert parse_problem(paper).tunnels[0].heading == pytest.approx(2 * math.pi)
    with pytest.raises(ProblemError, match="needs the first entrance straight ahead"):
        parse_problem(paper.replace("heading = 6.283185307179586", "heading = 3.14159"))


# -- limits: the cap itself loads, one more is rejected ----------------------------------------

def _tunnels(n):
    """VALID with n straight tunnels in a column (and a manipulator long enough for all of them)."""
    head, tail = VALID[: VALID.index("[[tunnels]]")], VALID[VALID.index("[[obstacles]]"):]
    col = "".join(f"[[tunnels]]\nentrance = [0.0, {0.4 + 0.1 * i:.1f}]\nwidth = 0.05\npieces = [ {{ line = 0.05 }} ]\n"
                  for i in range(n))
    return _edit(head, "length = 1.0", "length = 10.0") + col + tail


def _polygon(n):
    pts = ", ".join(f"[{-0.35 + 0.05 * math.cos(2 * math.pi * k / n):.9f}, {0.85 + 0.05 * math.sin(2 * math.pi * k / n):.9f}]"
                    for k in range(n))
    return _edit(VALID, "polygon = [[-0.4, 0.8], [-0.3, 0.8], [-0.3, 0.9]]", f"polygon = [{pts}]")


def _obstacles(n):
    head = VALID[: VALID.index("[[obstacles]]")]
    tail = VALID[VALID.index("[exterior]"):]
    obs = "".join(f"[[obstacles]]\ncircle = [{2 + 0.01 * (k % 32):.2f}, {0.01 * (k // 32):.2f}, 0.004]\n" for k in range(n))
    return head + obs + tail


def _waypoints(n):
    wps = ", ".join(f"[0.0, {0.05 + 0.5 * i / n:.6f}]" for i in range(n))
    return (f'name = "wp"\n[manipulator]\nlength = 1.0\nlinks = 8\nmax_curvature = 40.0\n[base]\nposition = [0.0, 0.0]\n'
            f'[synthesis]\nwidth = 0.05\nwaypoints = [{wps}]\n[goal]\nposition = [0.0, 0.62]\n[schedule]\nsteps = 10\n')


LIMIT_FILES = {
    "links": (lambda n: _edit(VALID, "links = 8", f"links = {n}"), r"manipulator\.links: expected at most {cap} links, found {n}"),
    "steps": (lambda n: _edit(VALID, "steps = 10", f"steps = {n}"), r"schedule\.steps: expected at most {cap} steps, found {n}"),
    "samples": (lambda n: _edit(VALID, 'count = 6\nobjective = "bending"', f'count = 5\nobjective = "bending"\nsamples = {n}'), r"exterior\.samples: expected at most {cap} samples, found {n}"),
    "count": (lambda n: _edit(VALID, "count = 6", f"count = {n}"), r"exterior\.count: expected at most {cap} modes, found {n}"),
    "tunnels": (_tunnels, r"tunnels: expected at most {cap} tunnels, found {n}"),
    "pieces": (lambda n: _edit(VALID, "pieces = [ { line = 0.1 }, { arc = 0.2, curvature = -10.0 } ]",
                               "pieces = [ " + ", ".join(["{ line = 0.001 }"] * n) + " ]"), r"tunnels\[0\]\.pieces: expected at most {cap} pieces, found {n}"),
    "vertices": (_polygon, r"obstacles\[1\]\.polygon: expected at most {cap} vertices, found {n}"),
    "obstacles": (_obstacles, r"obstacles: expected at most {cap} obstacles, found {n}"),
    "waypoints": (_waypoints, r"synthesis\.waypoints: expected at most {cap} waypoints, found {n}"),
}


PRODUCTS = {  # name: (file for a, b; a, b at the cap; a, b one above it; message)
    "links*steps": (lambda a, b: _edit(_edit(VALID, "links = 8", f"links = {a}"), "steps = 10", f"steps = {b}"),
                    (40, 5000), (489, 409), r"schedule\.steps: expected links × steps at most 200000, found 489 × 409 = 200001"),
    "samples*count": (lambda a, b: _edit(VALID, 'count = 6', f'count = {b}\nsamples = {a}'),
                      (32, 40), (61, 21), r"exterior\.samples: expected samples × modes at most 1280, found 61 × 21 = 1281"),
}


def test_every_limit_has_a_boundary_test():
    assert set(LIMIT_FILES) | set(PRODUCTS) | {"corners", "centreline"} == set(LIMITS)


@pytest.mark.parametrize("name", sorted(PRODUCTS))
def test_product_limit_boundaries(name):
    make, at, above, match = PRODUCTS[name]
    assert at[0] * at[1] == LIMITS[name] == above[0] * above[1] - 1
    parse_problem(make(*at))
    with pytest.raises(ProblemError, match=match):
        parse_problem(make(*above))


def test_centreline_limit(monkeypatch):
    """Tunnels sampled to a chord error relative to their width: a tunnel very long for its width asks
    for millions of points (the same in any unit)."""
    from snakeopt.problem import _tunnel_samples

    t = parse_problem(VALID).tunnels[0]
    n = _tunnel_samples(t)
    tol = 2e-8 * t.width  # CHORD_RTOL x width; the sagitta of a chord h on the outer wall is k h^2 / 8
    k = t.max_curvature * (1 + t.width / 2 * t.max_curvature)
    assert n == int(t.length * (1 + t.width / 2 * t.max_curvature) / math.sqrt(8 * tol / k)) + 2
    monkeypatch.setitem(LIMITS, "centreline", n)
    parse_problem(VALID)
    monkeypatch.setitem(LIMITS, "centreline", n - 1)
    with pytest.raises(ProblemError, match=rf"^x: tunnels\[0\]: needs {n} points to sample its centreline and walls "
                                           rf"\(to a chord error of 2e-08 x its width\), expected at most {n - 1} in all "
                                           r"tunnels$"):
        parse_problem(VALID, "x")
    monkeypatch.undo()
    huge = _edit(_edit(VALID, "length = 1.0", "length = 100000.0"), "{ line = 0.1 }", "{ line = 50000.0 }")
    with pytest.raises(ProblemError, match=r"tunnels\[0\]: needs \d+ points .* expected at most 1000000"):
        parse_problem(huge)


@pytest.mark.parametrize("name", sorted(LIMIT_FILES))
def test_limit_boundaries(name, tmp_path):
    make, match = LIMIT_FILES[name]
    cap = LIMITS[name]
    path = tmp_path / "at.toml"
    path.write_text(make(cap))
    load_problem(path)  # the cap itself is accepted
    path.write_text(make(cap + 1))
    with pytest.raises(ProblemError, match=match.format(cap=cap, n=cap + 1)) as info:
        load_problem(path)
    assert str(info.value).startswith(str(path) + ": ") and "\n" not in str(info.value)


def test_corners_limit_of_a_field(monkeypatch):
    """The route search's graph: its size is checked before any route is searched."""
    text = (ROOT / "problems" / "field_two.toml").read_text()
    corners = 68  # the four walls of field_two, inflated
    monkeypatch.setitem(LIMITS, "corners", corners)
    parse_problem(text, "field_two.toml")
    monkeypatch.setitem(LIMITS, "corners", corners - 1)
    with pytest.raises(ProblemError, match=rf"^field_two\.toml: obstacles: expected at most {corners - 1} corners of the "
                                           rf"inflated obstacles \(the route search's graph\), found {corners}$"):
        parse_problem(text, "field_two.toml")


def test_huge_links_fail_fast():
    for n in (10 ** 12, 2 ** 53):
        with pytest.raises(ProblemError, match=rf"manipulator\.links: expected at most {LIMITS['links']} links, found {n}"):
            parse_problem(_edit(VALID, "links = 8", f"links = {n}"))


def test_check_limit_for_command_line_overrides():
    assert check_limit("links", LIMITS["links"], "--links") == LIMITS["links"]
    with pytest.raises(ProblemError, match=rf"^--links: expected at most {LIMITS['links']} links, found 1000000000000$"):
        check_limit("links", 10 ** 12, "--links")
    with pytest.raises(ProblemError, match=r"^--steps: expected an integer, found a string 'ten'$"):
        check_limit("steps", "ten", "--steps")
    with pytest.raises(ProblemError, match=r"^x\.toml: schedule\.steps: expected at most"):
        check_limit("steps", LIMITS["steps"] + 1, "schedule.steps", source="x.toml")


# -- what load_problem reads ----------------------------------------------------------------

class _BytesPath:
    def __fspath__(self):
        return b"/tmp/x.toml"


@pytest.mark.parametrize("arg,match", [
    (VALID.encode(), r"found bytes \(parse_problem parses TOML text\)"),
    (bytearray(b"x"), r"found bytearray"),
    ({"name": "tiny"}, r"found a table \(problem_from_dict validates a parsed table\)"),
    (3, r"found an integer"),  # not a file descriptor
    (2.5, r"found a float"),
    (["problems/paper_fig5.toml"], r"found an array"),
    (_BytesPath(), r"expected a path that is a str"),
    (VALID, r"found what looks like TOML text \(parse_problem parses text\)"),
    ("x" * 5000, r"found what looks like TOML text"),
    ("ti\0ny.toml", r"expected a path, found a str with a NUL character"),
], ids=["bytes", "bytearray", "dict", "int", "float", "list", "pathlike-bytes", "toml-text", "long-str", "nul"])
def test_load_problem_takes_only_a_path(arg, match):
    with pytest.raises(ProblemError, match=match) as info:
        load_problem(arg)
    assert len(str(info.value).splitlines()) == 1 and len(str(info.value)) < 300


def test_non_regular_files_are_not_opened(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # opening it for reading would block until a writer comes
    with pytest.raises(ProblemError, match=rf"^{re.escape(str(fifo))}: is a FIFO, expected a regular TOML problem file$"):
        load_problem(fifo)
    with pytest.raises(ProblemError, match=r"^/dev/zero: is a character device, expected a regular TOML problem file$"):
        load_problem("/dev/zero")
    with pytest.raises(ProblemError, match=r"is a directory"):
        load_problem(tmp_path)


def test_file_size_cap(tmp_path):
    path = tmp_path / "big.toml"
    pad = "# " + "x" * 99 + "\n"
    body = VALID + pad * ((MAX_FILE_BYTES - len(VALID)) // len(pad))
    body += "#" * (MAX_FILE_BYTES - len(body) - 1) + "\n"
    path.write_text(body)
    assert path.stat().st_size == MAX_FILE_BYTES
    assert load_problem(path).name == "tiny"  # exactly the cap is read
    path.write_text(body + "\n")
    with pytest.raises(ProblemError, match=rf"^{re.escape(str(path))}: is {MAX_FILE_BYTES + 1} bytes, expected a problem "
                                           rf"file of at most {MAX_FILE_BYTES} bytes \(4 MB\)$"):
        load_problem(path)


def test_problem_from_dict_structure():
    """A dict built in Python: deep or cyclic nesting, huge integers, non-string keys."""
    d = tomllib.loads(VALID)
    deep = 0.0
    for _ in range(5000):
        deep = [deep]
    bad = copy.deepcopy(d)
    bad["base"]["position"] = deep
    with pytest.raises(ProblemError, match=r"base\.position(\[0\]){15}: arrays or tables nested deeper than 16 levels"):
        problem_from_dict(bad)
    cyc = []
    cyc.append(cyc)
    bad = copy.deepcopy(d)
    bad["obstacles"] = cyc
    with pytest.raises(ProblemError, match=r"nested deeper than 16 levels"):
        problem_from_dict(bad)
    bad = copy.deepcopy(d)
    bad["schedule"]["steps"] = 10 ** 5000
    with pytest.raises(ProblemError, match=r"schedule\.steps: expected an integer of magnitude at most 2\*\*53, found an integer of about 5001 digits"):
        problem_from_dict(bad)
    bad = copy.deepcopy(d)
    bad["exterior"][3] = "x"
    with pytest.raises(ProblemError, match=r"exterior: expected string keys, found an integer 3"):
        problem_from_dict(bad)


def test_field_goal_at_the_base():
    text = (ROOT / "problems" / "field_two.toml").read_text()
    text = _edit(text, "position = [0.25, 0.72]\nheading = 0.0", "position = [0.0, 0.0]")
    with pytest.raises(ProblemError, match=r"^f\.toml: goal\.position: the goal is 0 from the base, expected at least "
                                           r"half the width \(0\.025\) away$"):
        parse_problem(text, "f.toml")


# -- validate_problem -------------------------------------------------------------------------

def test_validate_problem_accepts_what_loads():
    for path in PROBLEMS:
        pb = load_problem(path)
        assert validate_problem(pb) is pb
    pb = load_problem()
    assert validate_problem(pb.with_options(steps=np.int64(12), links=20, count=1)) is not None


@pytest.mark.parametrize("change,match", [
    (lambda pb: replace(pb, max_curvature=float("nan")), r"manipulator\.max_curvature: expected a finite number, found nan"),
    (lambda pb: replace(pb, length=float("nan")), r"manipulator\.length: expected a finite number, found nan"),
    (lambda pb: pb.with_options(steps=0), r"schedule\.steps: expected an integer >= 1, found 0"),
    (lambda pb: pb.with_options(steps=10 ** 9), r"schedule\.steps: expected at most \d+ steps, found 1000000000"),
    (lambda pb: pb.with_options(links=10 ** 12), r"manipulator\.links: expected at most \d+ links"),
    (lambda pb: pb.with_options(links=2.5), r"manipulator\.links: expected an integer, found a float 2\.5"),
    (lambda pb: pb.with_options(samples=3), r"exterior\.samples: expected an integer >= 4"),
    (lambda pb: pb.with_options(depth=(0.2, 0.2)), r"schedule\.depth: expected start < end for 100 steps"),
    (lambda pb: replace(pb, base_heading=90.0), r"base\.heading: .*looks like degrees"),
    (lambda pb: replace(pb, base_position=np.array([0.0, float("nan")])), r"base\.position\[1\]: expected a finite number"),
    (lambda pb: replace(pb, name="a\0b"), r"name: expected a name without NUL"),
    (lambda pb: replace(pb, tunnels=()), r"tunnels: expected a non-empty array"),
    (lambda pb: replace(pb, tunnels=("tunnel",)), r"tunnels\[0\]: expected a Tunnel, found a string"),
    (lambda pb: replace(pb, obstacles=pb.obstacles + (circle_obstacle((0.0, 0.0), 0.05),)), r"obstacles\[7\]: the base \[0\.0, 0\.0\] lies inside"),
    (lambda pb: replace(pb, goal=Goal(np.array([0.1, 0.9]), weight=-1.0)), r"goal\.weight: expected a positive number"),
    (lambda pb: replace(pb, exterior="fourier"), r"exterior: expected ExteriorOptions, found a string"),
], ids=["kmax-nan", "length-nan", "steps-0", "steps-huge", "links-huge", "links-float", "samples-3", "flat-depth",
        "heading-degrees", "base-nan", "name-nul", "no-tunnels", "tunnel-type", "base-in-obstacle", "goal-weight", "exterior-type"])
def test_validate_problem_rejects_replaced_fields(change, match):
    pb = load_problem()
    with pytest.raises(ProblemError, match=r"^paper_fig5\.toml \(built in\): " + match) as info:
        validate_problem(change(pb))
    assert "\n" not in str(info.value)


def test_validate_problem_of_a_synthesized_problem():
    pb = load_problem(ROOT / "problems" / "field_two.toml")
    assert validate_problem(pb) is pb
    with pytest.raises(ProblemError, match=r"schedule\.steps: expected an integer >= 1, found 0"):
        validate_problem(pb.with_options(steps=0))


# -- the command line: exit 2 and one line for each ------------------------------------------

def test_cli_check_hostile_files_one_line(tmp_path):
    cases = {
        "degrees.toml": (_edit(VALID, "position = [0.0, 0.0]\nheading = 0.0", "position = [0.0, 0.0]\nheading = 90"), "looks like degrees"),
        "digits.toml": (_edit(VALID, "links = 8", "links = " + "9" * 5000), "manipulator.links: expected an integer of magnitude"),
        "deep.toml": (_edit(VALID, "position = [0.0, 0.0]", "position = " + _deep(5000)), "nested too deeply"),
        "links.toml": (_edit(VALID, "links = 8", "links = 1000000000000"), "manipulator.links: expected at most"),
        "name.toml": (_edit(VALID, 'name = "tiny"', 'name = "ti\\u0000\\nny"'), "name: expected a name without NUL"),
    }
    for name, (text, expected) in cases.items():
        (tmp_path / name).write_text(text)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    cases["fifo.toml"] = (None, "is a FIFO")
    for name, (_, expected) in cases.items():
        r = subprocess.run([sys.executable, "-m", "snakeopt", "check", str(tmp_path / name)], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, (name, r.stderr)
        assert r.stdout == ""
        lines = r.stderr.splitlines()
        assert len(lines) == 1 and expected in lines[0], (name, r.stderr)
        assert "Traceback" not in r.stderr


def test_names_are_bounded_and_carry_no_format_characters():
    from snakeopt.problem import MAX_NAME

    parse_problem(VALID.replace('name = "tiny"', f'name = "{"n" * MAX_NAME}"'))  # the cap itself
    with pytest.raises(ProblemError, match=f"name: expected at most {MAX_NAME} characters, found {MAX_NAME + 1}"):
        parse_problem(VALID.replace('name = "tiny"', f'name = "{"n" * (MAX_NAME + 1)}"'))
    with pytest.raises(ProblemError, match="name: expected a name without NUL, control characters, surrogates or noncharacters"):
        parse_problem(VALID.replace('name = "tiny"', 'name = "abc\\u202edef"'))  # right-to-left override


def test_the_joint_limit_and_the_radius_load_at_their_bounds_and_trip_beyond():
    """joint_limit >= max_curvature x length / links (the joints of an arc at the bound), and a
    tunnel wider than 2 radius: both pass at the bound itself and fail just beyond it."""
    at = _edit(VALID, "links = 8", "links = 16\njoint_limit = 2.5")  # 40 x 1 / 16 = 2.5 exactly
    pb = parse_problem(at)
    assert pb.joint_limit == 2.5 and pb.radius == 0.0
    with pytest.raises(ProblemError, match=r"needs joints of 2\.5 rad"):
        parse_problem(_edit(VALID, "links = 8", "links = 16\njoint_limit = 2.49"))
    # a finer arm needs smaller joints: 32 links of 1/32 at curvature 40 need 1.25 rad
    assert parse_problem(_edit(VALID, "links = 8", "links = 32\njoint_limit = 1.25")).joint_limit == 1.25
    pb = parse_problem(_edit(VALID, "links = 8", "links = 8\nradius = 0.0249"))
    assert pb.radius == 0.0249
    # the default margin is 0.2 of the free width, and the backbone keeps radius + margin
    assert pb.clearance_margin == pytest.approx(0.2 * (0.05 - 2 * 0.0249), rel=0, abs=1e-15)
    assert pb.backbone_clearance == pytest.approx(0.0249 + 0.2 * 0.0002, rel=0, abs=1e-15)
    with pytest.raises(ProblemError, match=r"tunnels\[0\]\.width: expected wider than the arm"):
        parse_problem(_edit(VALID, "links = 8", "links = 8\nradius = 0.025"))


def test_radius_and_joint_limit_round_trip_and_meet_links_overrides():
    pb = parse_problem(_edit(VALID, "links = 8", "links = 16\nradius = 0.01\njoint_limit = 2.5"))
    back = problem_from_dict(_problem_table(pb, _Validator("<t>")))
    assert (back.radius, back.joint_limit) == (0.01, 2.5)
    assert validate_problem(pb.with_options(links=32)).links == 32  # finer: smaller joints suffice
    with pytest.raises(ProblemError, match=r"manipulator\.joint_limit: an arc at max_curvature 40 needs joints of 5 rad"):
        validate_problem(pb.with_options(links=8))  # coarser: 40 x 1/8 = 5 rad per joint


def test_a_field_arm_must_fit_its_synthesized_width():
    text = (ROOT / "problems" / "field_two.toml").read_text()
    with pytest.raises(ProblemError, match=r"synthesis\.width: expected wider than the arm, 2 x manipulator\.radius \(0\.06\), found 0\.05"):
        parse_problem(text.replace("links = 14", "links = 14\nradius = 0.03", 1))


def test_a_surrogate_in_a_name_from_the_api_is_refused_and_pi_rounded_up_is_pi():
    pb = load_problem("paper_fig5")
    with pytest.raises(ProblemError, match=r"name: .*surrogates or noncharacters, found '\\ud800' at position 1"):
        validate_problem(replace(pb, name="a\ud800b"))
    text = _edit(VALID, "links = 8", "links = 16\njoint_limit = 3.1415926535897936")
    assert parse_problem(_edit(text, "max_curvature = 40.0", "max_curvature = 20.0")).joint_limit == math.pi

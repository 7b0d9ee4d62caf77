"""Problem files: the library in problems/, a table of bad files, and mutation properties."""

import copy
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from snakeopt.errors import ProblemError
from snakeopt.problem import load_problem, parse_problem, problem_from_dict

from conftest import PROBLEMS, VALID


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
    ("position-shape", lambda t: _edit(t, "position = [0.0, 0.0]", "position = [0.0, 0.0, 1.0]"), r"base\.position: expected an array of 2 numbers"),
    ("clearance-too-big", lambda t: _edit(t, 'objective = "bending"', 'objective = "bending"\nclearance = 0.03'), r"exterior\.clearance: expected less than half the narrowest tunnel width"),
    ("huge-number", lambda t: _edit(t, "length = 1.0", "length = 1e300"), r"manipulator\.length: expected a number of magnitude at most 1e6"),
]


def test_valid_text_is_valid(valid_text):
    pb = parse_problem(valid_text, "tiny.toml")
    assert pb.name == "tiny"


@pytest.mark.parametrize("edit,match", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_files_are_rejected_with_a_message(edit, match, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(edit(VALID))
    with pytest.raises(ProblemError, match=match) as info:
        load_problem(path)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": ")
    assert "\n" not in msg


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


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(which=st.integers(0, len(LIBRARY) - 1), data=st.data())
def test_mutated_files_are_valid_or_rejected(which, data):
    d = copy.deepcopy(LIBRARY[which])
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

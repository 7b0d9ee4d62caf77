"""The README keeps its promises: two set-up commands, a tutorial problem that solves, its claims."""

import re

import pytest

from snakeopt.errors import ProblemError
from snakeopt.planner import Planner
from snakeopt.problem import parse_problem

from conftest import ROOT

README = (ROOT / "README.md").read_text()


def _block_after(marker):
    rest = README.split(marker, 1)[1]
    return re.search(r"```[a-z]*\n(.*?)```", rest, re.S).group(1)


def test_exactly_two_setup_commands_and_ci_runs_the_test_one():
    assert README.count("<!-- main-command -->") == 1 and README.count("<!-- test-command -->") == 1
    main = _block_after("<!-- main-command -->").strip()
    test = _block_after("<!-- test-command -->").strip()
    assert main.endswith("snakeopt solve") and "pip install" in main
    assert test.endswith("-m pytest -n 2") and "'.[test,bench]'" in test  # the OMPL test runs in CI too
    assert "test-command" in (ROOT / ".ci" / "run").read_text()


def test_tutorial_problem_solves():
    text = _block_after("<!-- tutorial-problem -->")
    pb = parse_problem(text, "my_first.toml").with_options(steps=12)
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    assert {g.role for g in sol.frames[-1].segments} == {"base", "tunnel", "tip"}
    assert sol.max_residual <= 1e-9


def test_tutorial_claims():
    text = _block_after("<!-- tutorial-problem -->")
    with pytest.raises(ProblemError, match=r"centreline comes within 0\.025 of obstacles\[0\]"):
        parse_problem(text.replace("circle = [0.15, 0.45, 0.04]", "circle = [0.15, 0.45, 0.075]"))
    with pytest.raises(ProblemError, match=r"schedule\.depth\[1\]: depth 0\.7 leaves a base segment"):
        parse_problem(text.replace("depth = [0.05, 0.55]", "depth = [0.05, 0.7]"))


def test_tutorial_start_shape_plans_and_its_claims():
    text = _block_after("<!-- tutorial-problem -->")
    start = _block_after("<!-- tutorial-start -->")
    full = text.replace("[schedule]\nsteps = 60", start + "\n[schedule]\nsteps = 60\nreturn = true")
    pb = parse_problem(full, "my_first.toml")
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    count = {p: sum(f.phase == p for f in sol.frames) for p in ("approach", "insert", "return")}
    assert f"{len(sol.frames)} steps solved and certified ({count['approach']} approach, {count['insert']} insert, " \
           f"{count['return']} return)" in README
    straight = full.replace(start, '[start]\nshape = "straight"\n')
    with pytest.raises(ProblemError, match=r"start: the straight start runs into an obstacle or a tunnel wall"):
        Planner(parse_problem(straight, "my_first.toml")).plan()


def test_the_spatial_example_plans_certified_and_the_sphere_binds():
    import dataclasses

    code = _block_after("<!-- spatial-example -->")
    code = code.replace("frames = plan3(problem)", "frames = plan3(dataclasses.replace(problem, steps=8))")
    scope = {"dataclasses": dataclasses}
    exec(code, scope)
    frames = scope["frames"]
    assert len(frames) == 8 and all(f.certificate.ok for f in frames)
    assert any(f.active for f in frames)

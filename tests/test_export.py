"""snakeopt.export: problem files written from a Problem's own fields, and joints.csv."""

import json
from dataclasses import replace

import pytest

from snakeopt.export import problem_toml, write_problem
from snakeopt.problem import _problem_table, _Validator, load_problem, parse_problem

from conftest import PROBLEMS


def _table(pb):
    return json.dumps(_problem_table(pb, _Validator("x")), sort_keys=True)


@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_a_written_problem_loads_back_with_the_same_fields(path):
    pb = load_problem(path)
    back = parse_problem(problem_toml(pb, note="(written by a test)"))
    assert back.description == (pb.description.rstrip() + "\n" if pb.description else "") + "(written by a test)"
    assert _table(replace(back, description=pb.description)) == _table(pb)


def test_a_problem_changed_with_options_is_written_as_changed(tmp_path):
    """write_problem(pb.with_options(links=7)) once wrote the file's old [manipulator] table."""
    pb = load_problem("paper_fig5").with_options(links=7, steps=9, modes="fourier", count=5, solver="sqpmethod")
    write_problem(tmp_path / "p.toml", pb)
    back = load_problem(tmp_path / "p.toml")
    assert (back.links, back.schedule.steps, back.exterior.modes, back.exterior.count, back.exterior.solver) == \
        (7, 9, "fourier", 5, "sqpmethod")
    assert _table(back) == _table(pb)

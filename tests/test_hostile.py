"""Hostile input at random: bytes and TOML values that are never a traceback, always one line and exit 2."""

import copy
import io
import tomllib
from contextlib import redirect_stderr, redirect_stdout

from hypothesis import HealthCheck, given, settings, strategies as st

from snakeopt.cli import main
from snakeopt.export import _toml_value

from conftest import ROOT

BASE = tomllib.loads((ROOT / "problems" / "paper_fig5.toml").read_text())
MULTI = tomllib.loads((ROOT / "problems" / "multi_tunnel.toml").read_text())


def _paths(d, prefix=()):
    """Every key path of a parsed problem (tables, arrays of tables, and leaves)."""
    out = []
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        p = prefix + (k,)
        out.append(p)
        if isinstance(v, (dict, list)) and not (isinstance(v, list) and v and not isinstance(v[0], (dict, list))):
            out += _paths(v, p)
    return out


PATHS = sorted({("b",) + p for p in _paths(BASE)} | {("m",) + p for p in _paths(MULTI)}, key=str)

leaves = (st.booleans() | st.integers(min_value=-(10 ** 500), max_value=10 ** 500)
          | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20))
values = st.none() | st.recursive(
    leaves, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


def _run(argv):
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main(argv)
    return code, err.getvalue()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=400))
def test_random_bytes_are_one_line_and_exit_2(tmp_path, data):
    f = tmp_path / "p.toml"
    f.write_bytes(data)
    code, err = _run(["check", str(f)])
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("snakeopt: error: ") and str(f) in err


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(PATHS), values)
def test_a_random_toml_value_anywhere_is_exit_0_or_one_line_and_exit_2(tmp_path, path, value):
    """The CLI end of tests/test_problem.py's mutations: a file written as TOML text, then ``check``."""
    d = copy.deepcopy(BASE if path[0] == "b" else MULTI)
    node = d
    for k in path[1:-1]:
        node = node[k]
    if value is None:  # TOML has no null: a missing key instead
        if isinstance(node, dict):
            node.pop(path[-1], None)
        else:
            node[path[-1]] = {}
    else:
        node[path[-1]] = value
    f = tmp_path / "p.toml"
    f.write_text("\n".join(f"{k} = {_toml_value(v)}" for k, v in d.items()) + "\n")
    code, err = _run(["check", str(f)])
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith(f"snakeopt: error: {f}"), err


def test_the_api_names_a_wrong_argument_in_one_line():
    """fit, add_velocities and the plotting helpers check their arguments as solve does (they once
    raised AttributeError deep inside)."""
    import pytest

    import snakeopt
    from snakeopt.errors import ProblemError

    pb = snakeopt.load_problem("s_bend").with_options(steps=2)
    sol = snakeopt.solve(pb)
    cases = [(lambda: snakeopt.fit(pb, "solution.json"), "fit: solution: expected a Solution"),
             (lambda: snakeopt.fit("s_bend", sol), "fit: problem: expected a Problem (from load_problem), found str"),
             (lambda: snakeopt.add_velocities(pb, None), "add_velocities: solution: expected a Solution"),
             (lambda: snakeopt.plot_field(None), "plot_field: problem: expected a Problem"),
             (lambda: snakeopt.plot_maneuver(sol, pb), "plot_maneuver: problem: expected a Problem (from load_problem), found Solution"),
             (lambda: snakeopt.plot_arm(pb, {}), "plot_arm: solution: expected a Solution")]
    for call, message in cases:
        with pytest.raises(ProblemError) as info:
            call()
        assert str(info.value).startswith(message) and "\n" not in str(info.value)

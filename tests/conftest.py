from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = sorted((ROOT / "problems").glob("*.toml"))


def gated(paths, keep):
    """``paths`` as pytest parameters (ids their stems), those whose stem is not in ``keep``
    marked ``gate``: the suite (the README's test command) plans the kept ones; ``.ci/run`` runs
    the rest after it (``pytest -m gate``), so CI still checks every one."""
    return [pytest.param(p, id=p.stem, marks=() if p.stem in keep else pytest.mark.gate) for p in paths]


@pytest.fixture(scope="session")
def problem_files():
    return PROBLEMS


def pytest_collection_modifyitems(config, items):
    """The tests that use the session's ``solved`` library plans (about three minutes to compute)
    run in one pytest-xdist worker (``--dist loadgroup``, pyproject's addopts), so the plans are
    computed once rather than once in each worker."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs.get("solved") if info is not None else None
        if defs and not defs[-1].baseid.endswith(".py"):  # this file's fixture, not a module's own
            item.add_marker(pytest.mark.xdist_group("library-plans"))


@pytest.fixture(scope="session")
def solved():
    """Every library problem planned once for the whole session: name -> (problem, planner, solution)."""
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem

    out = {}
    for path in PROBLEMS:
        pb = load_problem(path)
        pl = Planner(pb)
        out[path.stem] = (pb, pl, pl.plan())
    return out


VALID = """
name = "tiny"
description = "a valid problem the bad-file table mutates"
[manipulator]
length = 1.0
links = 8
max_curvature = 40.0
[base]
position = [0.0, 0.0]
heading = 0.0
[[tunnels]]
entrance = [0.0, 0.4]
heading = 0.0
width = 0.05
pieces = [ { line = 0.1 }, { arc = 0.2, curvature = -10.0 } ]
[[obstacles]]
circle = [0.3, 0.6, 0.05]
[[obstacles]]
polygon = [[-0.4, 0.8], [-0.3, 0.8], [-0.3, 0.9]]
[exterior]
modes = "fourier"
count = 6
objective = "bending"
[schedule]
steps = 10
depth = [0.0, 0.3]
"""


@pytest.fixture
def valid_text():
    return VALID

import contextlib
import io
import os
import subprocess
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = sorted((ROOT / "problems").glob("*.toml"))


def gated(paths, keep, value=lambda p: p):
    """``paths`` as pytest parameters (``value`` of each, ids their stems), those whose stem is not
    in ``keep`` marked ``gate``: the suite (the README's test command) plans the kept ones;
    ``.ci/run`` runs the rest after it (``pytest -m gate``), so CI still checks every one."""
    return [pytest.param(value(p), id=p.stem, marks=() if p.stem in keep else pytest.mark.gate) for p in paths]


def call(args, cwd=None):
    """``snakeopt ARGS`` in this process (:func:`snakeopt.cli.main`, its output captured), reported
    as ``subprocess.run`` of ``python -m snakeopt ARGS`` reports it: what a command prints and
    returns, without a new interpreter's 2-3 s of imports. The tests that need a process of their
    own (the entry point, signals, a closed pipe, a full disk, the sweep's workers, the README's
    command) start one."""
    from snakeopt.cli import main

    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse: --help, a bad argument
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def problem_files():
    return PROBLEMS


def pytest_collection_modifyitems(config, items):
    """The tests that use the session's ``solved`` library plans (a minute to compute in the suite,
    three to four in the gate) run in one pytest-xdist worker (``--dist loadgroup``, pyproject's
    addopts), so the plans are computed once rather than once in each worker."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs.get("solved") if info is not None else None
        if defs and not defs[-1].baseid.endswith(".py"):  # this file's fixture, not a module's own
            item.add_marker(pytest.mark.xdist_group("library-plans"))
            continue
        # a module's slow module-scoped fixtures (its XDIST_GROUPS: plans of 10-20 s) are set up in
        # every worker that runs one of their tests: their tests go to one worker, each fixture's
        # together
        for name in getattr(item.module, "XDIST_GROUPS", ()) if hasattr(item, "module") else ():
            if name in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}.{name}"))
                break


#: the library problems the suite (the README's test command) plans for the tests that take every
#: library plan; ``.ci/run`` plans the rest in its ``gate`` stage (``pytest -m gate``), so CI still
#: checks every one. One or two tunnels, a connector, a field, and each kind of binding constraint
#: (an obstacle, the curvature bound, a goal, the tip's curvature): 59 s of planning, against 200 s
#: for all 18 (measured one at a time on the AMD EPYC VM).
SUITE_PLANS = {"paper_fig5", "multi_tunnel", "field_two", "bind_pinch", "bind_kappa", "bind_goal", "bind_tip_kappa"}


def plans(names, keep=SUITE_PLANS):
    """Library problem names as pytest parameters, those not in ``keep`` marked ``gate``."""
    return [pytest.param(n, id=n, marks=() if n in keep else pytest.mark.gate) for n in names]


def library(keep=SUITE_PLANS):
    """Every library problem's name (its file's stem) as :func:`plans` parameters."""
    return plans([p.stem for p in PROBLEMS], keep)


class _Plans(dict):
    """name -> (problem, planner, solution), each library problem planned when a test first asks for
    it: the suite plans only the problems its tests name."""

    def __missing__(self, name):
        from snakeopt.planner import Planner
        from snakeopt.problem import load_problem

        pb = load_problem(ROOT / "problems" / f"{name}.toml")
        pl = Planner(pb)
        self[name] = (pb, pl, pl.plan())
        return self[name]


@pytest.fixture(scope="session")
def solved():
    """The library plans of the session, each computed once: ``solved[name]`` is (problem,
    planner, solution)."""
    return _Plans()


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

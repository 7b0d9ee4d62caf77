"""snakeopt.sweep: sweep files, cases and their keys, the row of a case, the follow-the-leader
figures (against closed forms) and the min-links study (against fits at the counts either side)."""

import math
import tomllib
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from snakeopt import study, sweep
from snakeopt.errors import ProblemError
from snakeopt.problem import load_problem, problem_from_dict
from snakeopt.study import run_case
from snakeopt.sweep import Case, parse_sweep

from conftest import ROOT


def _text(name):
    return (resources.files("snakeopt") / "data" / f"{name}.toml").read_text()


def test_cases_are_the_product_of_problems_fields_and_grid_with_stable_distinct_keys():
    sw = parse_sweep('problems = ["paper_fig5", "bind_pinch"]\n[random]\ncount = 2\nobstacles = [5, 10]\nseed = 3\n'
                     '[grid]\nlinks = [5, 8, 10]\nsteps = 6\n', folder=str(ROOT))
    cases = list(sw.cases())
    assert len(cases) == len(sw) == (2 + 2 * 2) * 3
    keys = [c.key for c in cases]
    assert len(set(keys)) == len(keys)
    assert keys == [c.key for c in sw.cases()]  # the same sweep gives the same keys
    assert {c.problem for c in cases} == {"paper_fig5", "bind_pinch", "random-5-3", "random-5-4", "random-10-3",
                                          "random-10-4"}
    assert {dict(c.overrides)["links"] for c in cases} == {5, 8, 10}
    assert all(dict(c.overrides)["steps"] == 6 for c in cases)


def test_a_case_key_changes_with_the_text_the_overrides_and_the_version(monkeypatch):
    c = Case("p", _text("paper_fig5"), (("links", 5),))
    assert Case("q", c.text, c.overrides).key == c.key  # the label is not part of it
    assert Case("p", c.text + "\n", c.overrides).key != c.key
    assert Case("p", c.text, (("links", 6),)).key != c.key
    monkeypatch.setattr(sweep, "version", lambda: "99.0")
    assert Case("p", c.text, c.overrides).key != c.key


def test_globs_and_paths_are_taken_from_the_sweep_files_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    for n in ("a", "b"):
        (tmp_path / "sub" / f"{n}.toml").write_text(_text("paper_fig5"))
    f = tmp_path / "s.toml"
    f.write_text('problems = ["sub/*.toml", "sub/a.toml"]\n')
    sw = sweep.load_sweep(f)
    assert [lab for lab, _ in sw.problems] == ["a", "b", "a"]  # file names, where they are unique
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "a.toml").write_text(_text("s_bend"))
    f2 = tmp_path / "s2.toml"
    f2.write_text('problems = ["sub/a.toml", "other/a.toml", "sub/b.toml"]\n')
    assert [lab for lab, _ in sweep.load_sweep(f2).problems] == ["sub/a.toml", "other/a.toml", "b"]
    # the same case twice is run once (the driver drops repeated keys); the sweep counts entries
    assert len(sw) == 3 and len({c.key for c in sw.cases()}) == 1


@pytest.mark.parametrize("text, key, words", [
    ('problems = ["paper_fig5"]\ncolour = 1\n', "colour", "unknown key"),
    ('problems = ["no_such_problem"]\n', "problems[0]", "no such file"),
    ('problems = ["nothing/*.toml"]\n', "problems[0]", "matching"),
    ('problems = []\n', "problems", "at least one"),
    ('problems = [3]\n', "problems", "strings"),
    ('problems = ["paper_fig5"]\n[grid]\nlinks = [0]\n', "grid.links[0]", "[1,"),
    ('problems = ["paper_fig5"]\n[grid]\nlinks = [5, 5]\n', "grid.links", "distinct"),
    ('problems = ["paper_fig5"]\n[grid]\nsolver = ["snopt"]\n', "grid.solver[0]", "ipopt"),
    ('problems = ["paper_fig5"]\n[grid]\nwidth_scale = [-1.0]\n', "grid.width_scale[0]", "positive"),
    ('problems = ["paper_fig5"]\n[grid]\nspeed = [1]\n', "grid.speed", "unknown key"),
    ('problems = ["paper_fig5"]\n[grid]\nsteps = [100000]\n', "grid.steps[0]", "integer in"),
    ('[random]\ncount = 2\n', "random.obstacles", "missing"),
    ('[random]\ncount = 2\nobstacles = 51\n', "random.obstacles[0]", "[0, 50]"),
    ('[random]\ncount = 2\nobstacles = 5\nwidth = 0\n', "random.width", "positive"),
    ('[random]\ncount = 2\nobstacles = [5, 5]\n', "random.obstacles", "distinct integers"),
    ('problems = "paper_fig5"\nname = ""\n', "name", "non-empty"),
    ('problems = [\n', "", "malformed TOML"),
])
def test_a_bad_sweep_file_is_one_line_naming_the_key(text, key, words):
    with pytest.raises(ProblemError) as e:
        parse_sweep(text, source="s.toml", folder=str(ROOT))
    msg = str(e.value)
    assert msg.startswith("s.toml: ") and "\n" not in msg and words in msg
    if key:
        assert f": {key}: " in msg


def test_the_case_count_cap_trips(monkeypatch):
    text = 'problems = ["paper_fig5"]\n[grid]\nlinks = [5, 6, 7, 8]\n'
    assert len(parse_sweep(text)) == 4
    monkeypatch.setattr(sweep, "MAX_CASES", 4)
    assert len(parse_sweep(text)) == 4  # at the cap
    monkeypatch.setattr(sweep, "MAX_CASES", 3)
    with pytest.raises(ProblemError, match=r"grid: expected at most 3 cases .* found 4"):
        parse_sweep(text)


def test_the_entry_cap_trips(monkeypatch):
    monkeypatch.setattr(sweep, "MAX_ENTRIES", 2)
    parse_sweep('problems = ["paper_fig5", "s_bend"]\n')
    with pytest.raises(ProblemError, match="problems: expected at most 2 entries, found 3"):
        parse_sweep('problems = ["paper_fig5", "s_bend", "bind_pinch"]\n')
    with pytest.raises(ProblemError, match=r"grid.links: expected a value or a non-empty array of at most 2"):
        parse_sweep('problems = ["paper_fig5"]\n[grid]\nlinks = [5, 6, 7]\n')


def test_the_problem_text_cap_trips(monkeypatch):
    n = len(_text("paper_fig5")) + len(_text("s_bend"))
    monkeypatch.setattr(sweep, "MAX_TEXT_BYTES", n)
    parse_sweep('problems = ["paper_fig5", "s_bend"]\n')
    monkeypatch.setattr(sweep, "MAX_TEXT_BYTES", n - 1)
    with pytest.raises(ProblemError, match=rf"problems\[1\]: expected at most {n - 1} bytes of problem files"):
        parse_sweep('problems = ["paper_fig5", "s_bend"]\n')


def test_a_glob_is_not_recursive_and_its_hits_are_capped(tmp_path, monkeypatch):
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "b" / "deep.toml").write_text(_text("paper_fig5"))
    (tmp_path / "a" / "top.toml").write_text(_text("paper_fig5"))
    (tmp_path / "a" / "two.toml").write_text(_text("s_bend"))
    sw = parse_sweep('problems = ["a/**/*.toml"]\n', folder=str(tmp_path))
    # "**" is "*": one folder level (a recursive glob would also find a/top.toml and a/two.toml)
    assert [lab for lab, _ in sw.problems] == ["deep"]
    monkeypatch.setattr(sweep, "MAX_ENTRIES", 1)
    with pytest.raises(ProblemError, match=r"problems\[0\]: expected a glob matching at most 1 files"):
        parse_sweep('problems = ["a/*.toml"]\n', folder=str(tmp_path))


def test_overrides_change_exactly_their_keys():
    data = tomllib.loads(_text("multi_tunnel"))
    base = problem_from_dict(data)
    pb = problem_from_dict(sweep.apply_overrides(data, (("count", 8), ("links", 7), ("modes", "legendre"),
                                                        ("solver", "sqpmethod"), ("steps", 9), ("width_scale", 0.8))))
    assert (pb.links, pb.schedule.steps, pb.exterior.modes, pb.exterior.count, pb.exterior.solver) == \
        (7, 9, "legendre", 8, "sqpmethod")
    assert [t.width for t in pb.tunnels] == pytest.approx([0.8 * t.width for t in base.tunnels], rel=1e-15)
    assert pb.length == base.length and pb.schedule.depth == base.schedule.depth
    assert tomllib.loads(_text("multi_tunnel")) == data  # the parsed table is not changed
    field = tomllib.loads(_text("field_gap"))
    assert sweep.apply_overrides(field, (("width_scale", 0.5),))["synthesis"]["width"] == 0.5 * field["synthesis"]["width"]


def test_a_random_field_is_a_valid_field_file_and_the_same_for_the_same_seed():
    a, b, c = (sweep.random_field_text(6, s) for s in (11, 11, 12))
    assert a == b and a != c
    d = tomllib.loads(a)
    assert len(d["obstacles"]) == 6 and d["synthesis"]["width"] == 0.04 and d["goal"]["position"] == [0.0, 0.8]
    for ob in d["obstacles"]:  # none within the keep-clear distances of the base and the goal
        if "circle" in ob:
            x, y, r = ob["circle"]
            assert math.hypot(x, y) >= 0.15 + r and math.hypot(x, y - 0.8) >= 0.08 + r


@pytest.fixture(scope="module")
def fig5_row():
    case = Case("paper_fig5", _text("paper_fig5"), (("links", 6), ("steps", 5)))
    return case, run_case(case)


def test_a_case_row_matches_the_plan_and_the_fits_made_directly(fig5_row):
    from snakeopt.fitting import fit_solution
    from snakeopt.planner import Planner

    case, row = fig5_row
    assert row["success"] and row["stage"] == "done" and row["message"] == "" and row["key"] == case.key
    pb = load_problem("paper_fig5").with_options(links=6, steps=5)
    sol = Planner(pb).plan()
    sol, _ = fit_solution(pb, sol, links=6)
    assert (row["links"], row["steps"], row["frames"]) == (6, 5, 5)
    assert row["max_residual"] == pytest.approx(sol.max_residual, rel=1e-6, abs=1e-15)
    assert row["min_clearance"] == pytest.approx(sol.min_clearance, rel=0, abs=1e-9)
    for m in ("linear", "iterated", "nonlinear", "constrained"):
        assert row[f"max_G_{m}"] == pytest.approx(max(f.fits[m].G for f in sol.frames), rel=1e-6)
        bad = [f.index for f in sol.frames if f.fits[m].collides]
        assert row[f"collisions_{m}"] == len(bad)
        assert row[f"collision_frames_{m}"] == " ".join(map(str, bad))
    assert set(row) == set(study.COLUMNS)
    assert 50 < row["peak_rss_mb"] < 4000 and row["seconds"] >= row["plan_seconds"] > 0


def test_one_fit_method_makes_only_its_columns():
    row = run_case(Case("paper_fig5", _text("paper_fig5"), (("fit", "linear"), ("links", 6), ("steps", 3))))
    assert row["success"] and row["max_G_linear"] > 0
    assert row["max_G_nonlinear"] is None and row["collisions_constrained"] is None
    assert row["tip_error"] is not None  # the figures of the fit made


def test_failing_cases_are_rows_with_their_stage_and_message(monkeypatch):
    bad = run_case(Case("broken", _text("paper_fig5").replace("[manipulator]", "[manipulator]\ncolour = 3")))
    assert not bad["success"] and bad["stage"] == "load" and "manipulator.colour" in bad["message"]
    assert bad["seconds"] is not None and bad["peak_rss_mb"] is not None
    # a tunnel 100 times as wide: its inner wall is degenerate, the loader's geometry check says so
    wide = run_case(Case("p", _text("paper_fig5"), (("width_scale", 100.0),)))
    assert not wide["success"] and wide["stage"] == "load" and "must exceed half the width 2.5" in wide["message"]
    from snakeopt import planner

    monkeypatch.setattr(study, "_PLANS", type(study._PLANS)())  # no plan kept from an earlier test
    def boom(self, progress=None):
        raise RuntimeError("a bug")

    monkeypatch.setattr(planner.Planner, "plan", boom)
    row = run_case(Case("p", _text("paper_fig5"), (("steps", 3),)))
    assert not row["success"] and row["stage"] == "plan" and row["message"] == "internal error RuntimeError: a bug"


def test_a_blocked_plan_is_a_plan_row():
    """The planner's own blocked problem (tests/test_planner.py): an obstacle on the base's way."""
    from conftest import VALID

    text = VALID.replace('modes = "fourier"\ncount = 6', 'modes = "paper"').replace(
        "circle = [0.3, 0.6, 0.05]", "circle = [0.22, 0.2, 0.05]")
    row = run_case(Case("blocked", text))
    assert not row["success"] and row["stage"] == "plan" and row["message"].startswith("step ")
    assert row["frames"] is not None and "\n" not in row["message"]


def test_follow_the_leader_figures_against_closed_forms(fig5_row):
    """An arm whose joints lie on the backbone: no tip error; inserted joints on the tunnel's
    centreline: no deviation; the same joints moved by delta along the path's normal: delta."""
    from snakeopt.planner import Planner
    from snakeopt.solution import FitResult

    pb = load_problem("paper_fig5").with_options(steps=5)
    pl = Planner(pb)
    sol = pl.plan()
    n, delta, L = 40, 1e-3, pb.length
    on, off = [], []
    for f in sol.frames:
        u = np.linspace(0.0, L, n + 1)
        P = f.curve.position(u)
        th = f.curve.theta(u)
        normal = np.stack([np.cos(th), -np.sin(th)], axis=1)  # theta clockwise from x2: tangent (sin, cos)
        inserted = u >= L - f.depth
        Q = np.where(inserted[:, None], P + delta * normal, P)
        fit = lambda J: FitResult(q=np.zeros(n), joints=J, G=0.0, max_error=0.0, clearance=1.0, seconds=0.0)
        on.append(replace(f, fits={"nonlinear": fit(P)}))
        off.append(replace(f, fits={"nonlinear": fit(Q)}))
    tip, dev = study.follow_the_leader(pb, pl, sol.with_frames(on))
    assert tip == pytest.approx(0.0, abs=1e-12) and dev == pytest.approx(0.0, abs=1e-8 * 100)
    # every inserted joint is on a tunnel (paper_fig5 has one tunnel, the tip stays in it)
    _, dev = study.follow_the_leader(pb, pl, sol.with_frames(off))
    assert dev == pytest.approx(100.0 * delta / L, rel=1e-3)


def test_min_links_is_the_fewest_clear_count_with_the_one_below_colliding():
    from snakeopt.fitting import fit_solution
    from snakeopt.planner import Planner

    case = Case("paper_fig5", _text("paper_fig5"), (("steps", 6),))
    row = study.min_links(case)
    assert row["success"], row["message"]
    n = row["min_links"]
    pb = load_problem("paper_fig5").with_options(steps=6)
    sol = Planner(pb).plan()

    def collides(k):
        s, _ = fit_solution(pb, sol, links=k, methods=("nonlinear",))
        return any(f.fits["nonlinear"].collides for f in s.frames)

    assert not collides(n) and collides(n - 1)
    tried = dict((int(t[:-1]), t[-1] == "+") for t in row["checked"].split())
    assert tried[n] and not tried[n - 1] and all(tried[k] == (k >= n) for k in tried)


def test_min_links_reports_a_cap_it_cannot_meet():
    row = study.min_links(Case("paper_fig5", _text("paper_fig5"), (("steps", 4),)), cap=2)
    assert not row["success"] and row["min_links"] is None and row["message"] == "every fit up to 2 links collides"
    assert row["checked"] == "1- 2-"


def test_cases_differing_in_links_or_fit_share_one_plan_and_give_the_rows_of_fresh_plans(monkeypatch):
    import collections

    from snakeopt.compare import compare_tables

    monkeypatch.setattr(study, "_PLANS", collections.OrderedDict())
    text = _text("paper_fig5")
    cases = [Case("p", text, (("links", 6), ("steps", 4))), Case("p", text, (("links", 9), ("steps", 4))),
             Case("p", text, (("fit", "linear"), ("links", 9), ("steps", 4))), Case("p", text, (("links", 6), ("steps", 5)))]
    rows = [run_case(c) for c in cases]
    assert [r["plan_reused"] for r in rows] == [False, True, True, False]  # another steps: another plan
    fresh = []
    for c in cases:
        study._PLANS.clear()
        fresh.append(run_case(c))
    assert not any(r["plan_reused"] for r in fresh)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "plan_reused"} for r in rs]
    assert not compare_tables(strip(rows), strip(fresh), rtol=0, atol=0)  # the same numbers, exactly
    monkeypatch.setattr(study, "PLAN_CACHE_SIZE", 1)
    study._PLANS.clear()
    assert [run_case(c)["plan_reused"] for c in (cases[0], cases[3], cases[1])] == [False, False, False]


def test_a_glob_that_looks_at_too_many_paths_is_refused(tmp_path, monkeypatch):
    for i in range(5):
        (tmp_path / f"d{i}").mkdir()
        (tmp_path / f"d{i}" / "p.toml").write_text(_text("paper_fig5"))
    assert len(parse_sweep('problems = ["*/p.toml"]\n', folder=str(tmp_path)).problems) == 5
    monkeypatch.setattr(sweep, "MAX_GLOB_VISITS", 9)  # 5 folders, then 5 files: 10 paths looked at
    with pytest.raises(ProblemError, match=r"problems\[0\]: expected a glob that looks at most 9 paths"):
        parse_sweep('problems = ["*/p.toml"]\n', folder=str(tmp_path))


def test_a_problem_text_too_deep_for_the_toml_parser_is_a_load_row():
    row = run_case(Case("deep", "a = " + "[" * 5000 + "]" * 5000 + "\n"))
    assert not row["success"] and row["stage"] == "load" and "nested too deeply" in row["message"]


def test_a_message_is_one_line_of_at_most_500_characters():
    long = study._one_line("x " * 2000 + "\nand more")
    assert len(long) == 500 and long.endswith("...") and "\n" not in long
    assert study._one_line("a\n  b") == "a b"


def test_cases_sharing_a_plan_come_one_after_another():
    sw = parse_sweep('problems = ["paper_fig5"]\n[grid]\nlinks = [5, 8]\ncount = [4, 6]\nsolver = ["ipopt", "sqpmethod"]\n'
                     'fit = ["linear", "nonlinear"]\n')
    plan = [tuple((k, v) for k, v in c.overrides if k not in ("links", "fit")) for c in sw.cases()]
    assert len(plan) == 16 and all(plan[i] == plan[i - i % 4] for i in range(16))  # in runs of 4 (links x fit)

"""snakeopt.report and the sweep pictures: the summary's counts against counts made here."""

import matplotlib.pyplot as plt
import pytest

from snakeopt.plotting import plot_sweep_fits, plot_sweep_success, plot_sweep_times
from snakeopt.report import clear, min_links_markdown, summary_markdown, table_label
from snakeopt.study import COLUMNS


def _row(i, problem, links, success, collisions, obstacles=None):
    r = dict.fromkeys(COLUMNS)
    r.update(key=f"k{i}", problem=problem, links=links, success=success, seconds=1.0 + i, peak_rss_mb=200.0 + i,
             obstacles=obstacles, stage="done" if success else "plan", message="" if success else "step 3: blocked")
    if success:
        r.update(max_residual=1e-13 * (i + 1), min_clearance=0.01 + 0.001 * i, steps_active=i,
                 max_G_linear=2e-3, max_G_nonlinear=1e-3, collisions_linear=collisions + 1,
                 collisions_nonlinear=collisions, collisions_constrained=0, tip_error=1e-3, ftl_deviation_pct=0.5)
    return r


ROWS = [_row(0, "a", 5, True, 2), _row(1, "a", 10, True, 0), _row(2, "b", 5, False, 0), _row(3, "b", 10, True, 0),
        _row(4, "random-25-1", 5, True, 0, obstacles=25), _row(5, "random-25-2", 5, False, 0, obstacles=25)]


def test_clear_and_group():
    assert [clear(r) for r in ROWS] == [False, True, False, True, True, False]
    assert table_label(ROWS[4]) == table_label(ROWS[5]) == "random (25 obstacles)" and table_label(ROWS[0]) == "a"
    only_linear = dict(ROWS[1], collisions_nonlinear=None, collisions_iterated=None, collisions_constrained=None)
    assert clear(only_linear) is False  # its one fit (linear) collides in one frame
    assert clear(dict(only_linear, collisions_linear=0)) is True


def test_the_summary_counts_what_the_rows_say():
    md = summary_markdown("s", ROWS, total=8, info={"workers": 2, "seconds": 3.0, "ran": 6, "source": "s.toml"})
    assert "- 6 of 8 cases (**incomplete**: 2 cases not run yet" in md
    assert "4 solved and certified (67 %), 3 with a fit clear in every frame (50 %)" in md
    assert "median 3.50 s" in md and "largest 6.00 s" in md and "sum 21.0 s" in md
    assert "| a | 2 | 100 % | 50 % | 1.50 | 2.0e-13 | 0.0100 | 1 |" in md
    assert "| random (25 obstacles) | 2 | 50 % | 50 % |" in md
    assert "| a | 0 % | 100 % |" in md and "| b | 0 % | 100 % |" in md  # fit clear at links 5, 10
    assert "median 0.500 of the linearized fit's" in md
    assert "## Failures (2)" in md and "| b | 5 | plan | step 3: blocked |" in md
    assert "(complete)" in summary_markdown("s", ROWS, total=6)


def test_the_min_links_summary():
    rows = [{"problem": "p", "fit": "nonlinear", "min_links": 7, "checked": "1- 2- 4- 8+ 6- 7+", "seconds": 2.0},
            {"problem": "q", "fit": "nonlinear", "min_links": None, "message": "every fit up to 200 links collides",
             "checked": "", "seconds": 1.0}]
    md = min_links_markdown(rows, 3)
    assert "2 of 3 problems done." in md and "| p | nonlinear | 7 | 1- 2- 4- 8+ 6- 7+ | 2.0 |" in md
    assert "none (every fit up to 200 links collides)" in md


def test_the_pictures_draw_what_the_rows_hold():
    fig, ax = plt.subplots()
    lines = plot_sweep_success(ROWS, ax=ax)
    got = {ln.get_label(): list(ln.get_ydata()) for ln in lines}
    assert got == {"a": [0.0, 100.0], "b": [0.0, 100.0], "random (25 obstacles)": [50.0]}
    fig, ax = plt.subplots()
    pts = plot_sweep_times(ROWS, ax=ax)
    assert len(pts[0].get_offsets()) == 4 and len(pts[1].get_offsets()) == 2
    fig, ax = plt.subplots()
    art = plot_sweep_fits(ROWS, ax=ax)
    assert art[0].get_offsets().tolist() == [[2e-3, 1e-3]] * 4
    plt.close("all")


def test_rows_of_cases_no_longer_in_the_sweep_are_mentioned():
    md = summary_markdown("s", ROWS, total=6, info={"other_rows": 3})
    assert "results.csv also holds 3 cases that are not in this sweep" in md
    assert "not in this sweep" not in summary_markdown("s", ROWS, total=6, info={"other_rows": 0})


def test_rows_of_dead_workers_and_zero_fits_still_make_a_report():
    dead = dict.fromkeys(ROWS[0])
    dead.update(key="kd", problem="a", links=5, success=False, stage="worker", message="worker failed: killed")
    md = summary_markdown("s", ROWS + [dead], total=7)
    assert "| a | 3 | 67 % | 33 % |" in md and "| a | 5 | worker | worker failed: killed |" in md
    flat = [dict(r, max_G_linear=0.0) for r in ROWS]  # no ratio to take: the paragraph is left out
    assert "Linear against nonlinear" not in summary_markdown("s", flat, total=6)
    ml = min_links_markdown([{"problem": "p", "fit": "nonlinear", "min_links": None, "message": "worker failed",
                              "checked": None, "seconds": None}], 1)
    assert "| p | nonlinear | none (worker failed) |  | - |" in ml


def test_the_fit_comparison_table_prints_every_method_of_the_fits():
    """``snakeopt fit --compare``'s text: one row per method with its largest G (eq 32) as the fits
    computed it, the nonlinear optimum's ratio to itself 1.00, and the column legend."""
    from snakeopt.fitting import fit_solution
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem
    from snakeopt.report import compare_table

    pb = load_problem().with_options(steps=4)
    sol, table = fit_solution(pb, Planner(pb).plan(), links=6)
    text = compare_table(table, pb).splitlines()
    assert text[0] == f"{pb.name}: 6 links, 4 frames"
    methods = [m for m in table["methods"] if m != "seed"]  # the seed is not kept in the frames
    assert methods
    for m in methods:
        row = next(l for l in text if l.split()[:1] == [m])
        assert float(row.split()[1]) == pytest.approx(max(f.fits[m].G for f in sol.frames), rel=1e-3)  # printed .3e
    assert next(l for l in text if l.startswith("nonlinear")).split()[3] == "1.00"
    assert any(l.startswith("G/G_nl = largest ratio") for l in text)

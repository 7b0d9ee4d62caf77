"""The command line as a user meets it: outputs, help, and errors (one line, exit code, no traceback)."""

import csv
import json
import os
import subprocess
import sys

import pytest
from PIL import Image

from snakeopt.solution import Solution, check_solution_dict

from conftest import PROBLEMS, ROOT, VALID, call


def run(args, cwd=None):
    return subprocess.run([sys.executable, "-m", "snakeopt"] + args, capture_output=True, text=True, cwd=cwd,
                          timeout=900)


def _check_outputs(out, steps, links):
    for name in ("solution.json", "joints.csv", "obstacles.png", "maneuver.png", "discrete.png", "fitting.png",
                 "maneuver.gif", "maneuver.mp4", "viewer.html"):
        assert (out / name).is_file(), name
    page = (out / "viewer.html").read_text(encoding="utf-8")
    assert page.count("Plotly.addFrames") == 1 and "<title>" in page
    for name in ("obstacles.png", "maneuver.png", "discrete.png", "fitting.png"):
        with Image.open(out / name) as im:
            assert im.format == "PNG" and 300 <= im.width <= 3000 and 200 <= im.height <= 3000
    with Image.open(out / "maneuver.gif") as im:
        assert im.n_frames > 1 and im.width >= 200
    d = json.loads((out / "solution.json").read_text())
    check_solution_dict(d)
    assert d["success"] and len(d["frames"]) == steps
    assert Solution.from_json(out / "solution.json").to_dict() == d  # round trip
    for fr in d["frames"]:
        assert {"vx1", "vx2", "boundary_rates", "fits"} <= set(fr)
        assert set(fr["fits"]) == {"linear", "iterated", "nonlinear", "constrained"}
        assert len(fr["fits"]["nonlinear"]["q"]) == links
    rows = list(csv.reader((out / "joints.csv").open()))
    # the columns of earlier versions keep their places; progress and phase are appended
    assert rows[0] == (["depth"] + [f"q{i}" for i in range(1, links + 1)] + [f"qdot{i}" for i in range(1, links + 1)]
                       + ["progress", "phase"])
    assert len(rows) == steps + 1
    assert all(r[-1] == "insert" and float(r[-2]) == float(r[0]) for r in rows[1:])
    # the manifest is the one hidden file; no staging or lock leftovers beside the folder
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".snakeopt-manifest"]
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.snakeopt-")]


def test_solve_with_no_argument_makes_every_file(tmp_path):
    r = run(["solve"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "largest residual" in r.stdout and "files in" in r.stdout
    _check_outputs(tmp_path / "snakeopt-out" / "paper-fig5", 100, 10)


def test_solve_multi_tunnel_with_20_links(tmp_path):
    # 30 of its 120 steps: every file, in a process of its own as a user runs it
    r = run(["solve", str(ROOT / "problems" / "multi_tunnel.toml"), "--links", "20", "--steps", "30", "--out",
             str(tmp_path / "o"), "--json"])
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["success"] and summary["steps"] == 30
    assert summary["max_residual"] <= 1e-9
    _check_outputs(tmp_path / "o", 30, 20)


def _one_line_error(r, code, text):
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert text in lines[0]
    assert "Traceback" not in r.stderr


def test_missing_file(tmp_path):
    _one_line_error(run(["solve", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]), 2, "no such file")
    assert not (tmp_path / "o" / "solution.json").exists()


def test_bad_problem_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(VALID.replace("steps = 10", "steps = -3"))
    _one_line_error(call(["solve", str(bad), "--out", str(tmp_path / "o")]), 2, "schedule.steps: expected an integer >= 1")


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    _one_line_error(call(["solve", "--out", str(blocker / "out"), "--steps", "3"]), 2, "output folder")


def test_infeasible_problem_leaves_no_output(tmp_path):
    bad = tmp_path / "blocked.toml"
    bad.write_text(VALID.replace('modes = "fourier"\ncount = 6', 'modes = "paper"').replace(
        "circle = [0.3, 0.6, 0.05]", "circle = [0.22, 0.2, 0.05]"))
    out = tmp_path / "o"
    r = run(["solve", str(bad), "--out", str(out), "--no-gif"])
    _one_line_error(r, 3, "step ")
    assert "base" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocked.toml"]  # not even an empty folder


def test_solver_fit_quiet_and_a_bare_library_name(tmp_path):
    out = tmp_path / "o"
    r = call(["solve", "paper_fig5", "--solver", "sqpmethod", "--fit", "linear", "--quiet", "--steps", "4",
              "--no-gif", "--out", str(out)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""  # --quiet: nothing but errors
    d = json.loads((out / "solution.json").read_text())
    assert d["solver"] == "sqpmethod" and len(d["frames"]) == 4 and not (out / "maneuver.gif").exists()
    assert not (out / "maneuver.mp4").exists() and (out / "viewer.html").is_file()  # --no-gif: no animation
    rows = list(csv.reader((out / "joints.csv").open()))[1:]
    for row, fr in zip(rows, d["frames"]):  # joints.csv holds the fit chosen by --fit
        q = fr["fits"]["linear"]["q"]
        assert [float(v) for v in row[1:1 + len(q)]] == pytest.approx(q, rel=0, abs=1e-12)
        assert q != pytest.approx(fr["fits"]["nonlinear"]["q"], rel=0, abs=1e-12)


def test_view_writes_the_viewer_of_a_solution_and_refuses_bad_input(tmp_path):
    out = tmp_path / "o"
    r = call(["solve", "paper_fig5", "--quiet", "--steps", "3", "--no-gif", "--out", str(out)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (out / "viewer.html").unlink()
    r = call(["view", str(out / "solution.json"), "--fit", "linear"])
    assert r.returncode == 0 and r.stdout.strip() == f"wrote {out / 'viewer.html'}", r.stderr
    page = (out / "viewer.html").read_text(encoding="utf-8")
    # the traces as plotly.js receives them: the linear fit's is the one visible; three frames
    rest = page.split("Plotly.newPlot(", 1)[1].split(",", 1)[1].lstrip()
    traces, _ = json.JSONDecoder().raw_decode(rest)
    assert {t["name"]: t["visible"] for t in traces if t["name"].endswith(" fit")} == {
        "linear fit": True, "iterated fit": False, "nonlinear fit": False, "constrained fit": False}
    frames, _ = json.JSONDecoder().raw_decode(page.split("Plotly.addFrames(", 1)[1].split(",", 1)[1].lstrip())
    assert [f["name"] for f in frames] == ["0", "1", "2"]
    r = call(["view", str(out / "solution.json"), "-o", str(tmp_path / "v.txt")])
    _one_line_error(r, 2, "expected an output file ending in .html, found '.txt'")
    d = json.loads((out / "solution.json").read_text())
    del d["definition"]
    (tmp_path / "bare.json").write_text(json.dumps(d))
    r = call(["view", str(tmp_path / "bare.json")])
    _one_line_error(r, 2, "definition: expected the problem's definition")
    r = call(["view", str(tmp_path / "none.json")])
    _one_line_error(r, 2, "no such file")
    (tmp_path / "broken.json").write_text("{")
    r = call(["view", str(tmp_path / "broken.json")])
    _one_line_error(r, 2, "invalid JSON")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.json", "broken.json", "o"]


def test_export_and_verify_a_solved_folder_and_refuse_bad_input(tmp_path):
    out = tmp_path / "o"
    r = call(["solve", "paper_fig5", "--quiet", "--steps", "3", "--no-gif", "--out", str(out)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    files = [tmp_path / "arm.urdf", tmp_path / "scene.xml", tmp_path / "plan.json"]
    r = call(["export", str(out), "--urdf", str(files[0]), "--mjcf", str(files[1]), "--trajectory", str(files[2]),
              "--speed", "0.1"])
    assert r.returncode == 0 and r.stdout.splitlines() == [f"wrote {f}" for f in files], r.stderr
    plan = json.loads(files[2].read_text())
    assert plan["speed"] == 0.1 and len(plan["points"]) == 3 and plan["joint_names"][0] == "joint_1"
    r = call(["verify", str(out / "solution.json"), "--json"])
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["frames"] == 3 and rep["missed"] == [] and rep["kinematics_error"] <= 1e-12
    # a frame whose joints are not its angles: verify disagrees, exit 1
    d = json.loads((out / "solution.json").read_text())
    d["frames"][1]["fits"]["nonlinear"]["joints"][-1][0] += 1e-6
    (tmp_path / "moved.json").write_text(json.dumps(d))
    r = call(["verify", str(tmp_path / "moved.json")])
    assert r.returncode == 1 and "DISAGREES" in r.stdout and "joint and tip positions" in r.stdout, r.stderr
    # bad input: one line, exit 2, nothing written
    before = sorted(p.name for p in tmp_path.iterdir())
    _one_line_error(call(["export", str(out)]), 2, "expected at least one of --urdf FILE")
    _one_line_error(call(["export", str(out), "--urdf", str(tmp_path / "a.txt")]), 2, "expected a file ending in .urdf")
    _one_line_error(call(["export", str(out), "--urdf", str(tmp_path / "a.urdf"), "--speed", "0"]), 2,
                    "--speed: expected a number in [1e-06, 1e+06] (length units per second), found 0")
    _one_line_error(call(["export", str(out), "--urdf", str(tmp_path / "a.urdf"), "--speed", "1e308"]), 2,
                    "--speed: expected a number in [1e-06, 1e+06]")
    _one_line_error(call(["export", str(out), "--trajectory", str(out / "solution.json")]), 2,
                    "expected a file other than the solution it reads")
    _one_line_error(call(["view", str(out / "solution.json"), "-o", ""]), 2, "expected a file name for the output")
    _one_line_error(call(["export", str(tmp_path / "nowhere"), "--urdf", str(tmp_path / "a.urdf")]), 2, "no such file")
    for fr in d["frames"]:
        del fr["fits"]
    (tmp_path / "bare.json").write_text(json.dumps(d))
    _one_line_error(call(["verify", str(tmp_path / "bare.json")]), 2, "bare.json: frames: expected frames with the 'nonlinear' fit")
    _one_line_error(call(["export", str(tmp_path / "bare.json"), "--mjcf", str(tmp_path / "s.xml")]), 2,
                    "bare.json: frames: expected frames with the 'nonlinear' fit")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before + ["bare.json"])


@pytest.mark.parametrize("cmd", ["ik", "figure2", "check", "show", "solve", "fit", "bench", "view", "export", "verify"])
def test_every_command_has_help_with_examples(cmd):
    r = call([cmd, "--help"])
    assert r.returncode == 0
    assert "examples:" in r.stdout and f"snakeopt {cmd}" in r.stdout


def test_top_level_help_and_no_command():
    assert "solve" in run(["--help"]).stdout
    assert run([]).returncode == 0


def test_ik_prints_the_paper_values():
    r = call(["ik", "0.3433", "0.2733"])
    assert r.returncode == 0 and "a1 = 1.358" in r.stdout and "a2 = 0.898" in r.stdout
    d = json.loads(call(["ik", "-0.2933", "0.6133", "--branch", "-1", "--json"]).stdout)
    assert d["a1"] == pytest.approx(-1.0957, abs=1e-3)
    _one_line_error(call(["ik", "0.9", "0.9"]), 2, "beyond the manipulator")


def test_figure2(tmp_path):
    r = call(["figure2", "-o", str(tmp_path / "f2.png")])
    assert r.returncode == 0
    with Image.open(tmp_path / "f2.png") as im:
        assert im.width > 300


def test_check_and_show_a_problem(tmp_path):
    path = ROOT / "problems" / "multi_tunnel.toml"
    r = run(["check", str(path), "--json"])
    assert r.returncode == 0
    assert json.loads(r.stdout)["valid"]
    r = run(["show", str(path), "-o", str(tmp_path / "f.png")])
    assert r.returncode == 0, r.stderr
    with Image.open(tmp_path / "f.png") as im:
        assert im.width > 300


@pytest.mark.parametrize("path", PROBLEMS, ids=lambda p: p.stem)
def test_check_and_show_every_problem(path, tmp_path, capsys):
    # the commands in this process (cli.main; the test above runs them as a user does, in a new
    # one: 3 s of imports each)
    from snakeopt.cli import main

    assert main(["check", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["valid"]
    assert main(["show", str(path), "-o", str(tmp_path / "f.png")]) == 0, capsys.readouterr().err
    with Image.open(tmp_path / "f.png") as im:
        assert im.width > 300


def test_bad_arguments_are_one_line():
    _one_line_error(call(["solve", "--links", "zero"]), 2, "invalid int value")
    _one_line_error(call(["frobnicate"]), 2, "invalid choice")


def test_a_closed_pipe_is_not_an_error():
    # `snakeopt check FILE | head -1` once ended in a BrokenPipeError traceback
    r = subprocess.run(["bash", "-c", f'"{sys.executable}" -m snakeopt check "{ROOT / "problems" / "paper_fig5.toml"}" '
                        '--json | true; echo "rc=${PIPESTATUS[0]}" >&2'],
                       capture_output=True, text=True, timeout=120)
    # `true` leaves before snakeopt has imported anything, so the write always meets a closed pipe
    assert r.stderr.strip() == "rc=141", r.stderr


def test_show_and_synthesize_onto_an_existing_folder(tmp_path):
    (tmp_path / "d").mkdir()
    _one_line_error(run(["show", str(ROOT / "problems" / "paper_fig5.toml"), "-o", str(tmp_path / "d")]), 2,
                    "expected a file name for the output, found a folder")
    _one_line_error(run(["synthesize", str(ROOT / "problems" / "field_gap.toml"), "-o", str(tmp_path / "d")]), 2,
                    "expected a file name for the output, found a folder")
    assert not any((tmp_path / "d").iterdir())


def test_command_line_overrides_meet_the_file_limits(tmp_path):
    from snakeopt.problem import LIMITS

    out = str(tmp_path / "o")
    # --steps 1000000000 once bypassed the file's cap (7.9 GB in 60 s); --links 10000000 took 8 GB
    _one_line_error(call(["solve", "--steps", str(10 ** 9), "--out", out]), 2, f"--steps: expected at most {LIMITS['steps']}")
    _one_line_error(call(["solve", "--links", str(LIMITS["links"] + 1), "--out", out]), 2, "--links: expected at most")
    _one_line_error(call(["fit", "--links", str(10 ** 7)]), 2, "--links: expected at most")
    # each cap alone is allowed, their product is not
    _one_line_error(call(["solve", "--links", str(LIMITS["links"]), "--steps", str(LIMITS["steps"]), "--out", out]), 2,
                    "links")
    _one_line_error(call(["solve", "--out", ""]), 2, "expected a folder name")  # '' once meant the default
    _one_line_error(call(["solve", "--steps", "1", "--out", out]), 2, "steps")  # the file's rule decides
    assert not (tmp_path / "o").exists()


def test_bench_and_fit_options_are_checked(tmp_path):
    for links in ("abc", "0", "-5", "50000"):
        _one_line_error(call(["bench", "--baselines", "--links", links]), 2, "--links: expected")
    _one_line_error(call(["bench", "--baselines", "--seeds", "0"]), 2, "--seeds: expected an integer >= 1, found 0")
    for cap in ("nan", "inf", "0"):  # 'nan' was once reported under --seeds
        _one_line_error(call(["bench", "--baselines", "--cap", cap]), 2, "--cap: expected a finite time > 0 s")
    _one_line_error(call(["check", "b" * 300]), 2, "File name too long")
    r = subprocess.run([sys.executable, "-m", "snakeopt", "check", "s_bend"], stdout=open("/dev/full", "w"),
                       stderr=subprocess.PIPE, text=True, timeout=120)
    _one_line_error(r, 2, "No space left on device")


def test_the_fit_api_checks_links():
    """``links=-3`` was a ZeroDivisionError, ``links=0`` silently the file's count, 10**6 unbounded."""
    from snakeopt.errors import ProblemError
    from snakeopt.fitting import fit
    from snakeopt.planner import solve
    from snakeopt.problem import load_problem

    pb = load_problem().with_options(steps=3)
    sol = solve(pb)
    for links in (-3, 0, 10 ** 6, 2.5, True):
        with pytest.raises(ProblemError, match="links: expected an integer in"):
            fit(pb, sol, links=links)
    assert len(fit(pb, sol, links=4).frames[0].fits["nonlinear"].q) == 4


def test_synthesize_refuses_an_unwritable_output_before_the_synthesis(tmp_path, monkeypatch, capsys):
    """``synthesize FIELD -o .`` was refused only after the seconds of synthesis (loading a field
    synthesizes it): the output is now checked first."""
    import snakeopt.commands as C
    from snakeopt.cli import main

    def no_load(*a, **k):
        raise AssertionError("the field was loaded (and synthesized) before the output was checked")

    monkeypatch.setattr(C, "load_problem", no_load)
    os.mkfifo(tmp_path / "fifo.toml")
    for out, message in ((str(tmp_path), "found a folder"), (str(tmp_path / "fifo.toml"), "found a device, FIFO, folder or link"),
                         (str(tmp_path / "missing" / "p.toml"), "the output folder does not exist")):
        assert main(["synthesize", "field_two", "-o", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


# -- snakeopt sweep ---------------------------------------------------------------------------------

def _sweep_file(tmp_path, steps=4, links=(5, 9)):
    (tmp_path / "bad.toml").write_text("name = 3\n")
    f = tmp_path / "study.toml"
    f.write_text(f'name = "study"\nproblems = ["paper_fig5", "bad.toml"]\n[grid]\nlinks = {list(links)}\n'
                 f'steps = [{steps}]\n')
    return f


def test_sweep_on_two_local_workers_writes_its_table_and_report_and_resumes(tmp_path):
    f = _sweep_file(tmp_path)
    out = tmp_path / "out"
    r = run(["sweep", str(f), "--out", str(out), "--workers", "2", "--json"])
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert (d["cases"], d["done"], d["ran"], d["solved"], d["complete"], d["workers"]) == (4, 4, 4, 2, True, 2)
    assert sorted(os.listdir(out)) == ["fit_G.png", "results.csv", "success_vs_links.png", "summary.md", "sweep.json",
                                       "time_per_case.png"]
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and {r["problem"] for r in rows} == {"paper_fig5", "bad"}
    assert all(r["success"] == "false" and r["stage"] == "load" for r in rows if r["problem"] == "bad")
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["complete"] is True and meta["done"] == 4 and meta["solved"] == 2
    md = (out / "summary.md").read_text()
    assert "- 4 of 4 cases (complete); 2 solved and certified (50 %)" in md and "## Failures (2)" in md
    r = run(["sweep", str(f), "--out", str(out), "--workers", "2", "--json"])
    d = json.loads(r.stdout)
    assert r.returncode == 0 and (d["ran"], d["skipped"], d["done"]) == (0, 4, 4)
    # a grid grown by one link count runs only the new cases
    f.write_text(f.read_text().replace("links = [5, 9]", "links = [5, 9, 12]"))
    d = json.loads(run(["sweep", str(f), "--out", str(out), "--workers", "0", "--json"]).stdout)
    assert (d["ran"], d["skipped"], d["cases"], d["complete"]) == (2, 4, 6, True)
    # the table compares equal to itself and differs from a changed copy
    assert run(["compare", str(out), str(out / "results.csv")]).returncode == 0
    changed = tmp_path / "changed.csv"
    changed.write_text((out / "results.csv").read_text().replace(",true,done,", ",false,done,", 1))
    r = run(["compare", str(out / "results.csv"), str(changed)])
    assert r.returncode == 1 and "success: True against False" in r.stdout


def test_sweep_workers_are_capped_at_four_per_core(tmp_path):
    f = _sweep_file(tmp_path)
    most = 4 * os.cpu_count()
    r = run(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", str(most + 1)])
    assert r.returncode == 2 and f"--workers: expected an integer in [0, {most}]" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("content, words", [
    ('problems = ["nothing_here"]\n', "problems[0]: expected a library name"),
    ('problems = ["paper_fig5"]\n[grid]\nlinks = [1000000]\n', "grid.links[0]: expected an integer in"),
])
def test_a_bad_sweep_file_exits_2_with_one_line(tmp_path, content, words):
    f = tmp_path / "s.toml"
    f.write_text(content)
    r = run(["sweep", str(f), "--out", str(tmp_path / "out"), "--workers", "0"])
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and words in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_damaged_table_is_refused_before_the_folder_changes(tmp_path):
    f = _sweep_file(tmp_path)
    out = tmp_path / "out"
    assert run(["sweep", str(f), "--out", str(out), "--workers", "0", "--quiet"]).returncode == 0
    before = {n: (out / n).read_bytes() for n in os.listdir(out)}
    with open(out / "results.csv", "a") as fh:
        fh.write("deadbeef,only,three\n")
    r = run(["sweep", str(f), "--out", str(out), "--workers", "0"])
    assert r.returncode == 2 and "expected a row of" in r.stderr and r.stderr.count("\n") == 1
    after = {n: (out / n).read_bytes() for n in os.listdir(out)}
    assert after.keys() == before.keys() and after["sweep.json"] == before["sweep.json"]
    assert after["summary.md"] == before["summary.md"]
    (out / "results.csv").write_bytes(before["results.csv"])
    r = run(["compare", str(out), str(out / "results.csv")])
    assert r.returncode == 0, r.stdout + r.stderr
    # the two kinds of table are not compared with each other; an empty --out is refused
    ml = tmp_path / "ml"
    assert run(["sweep", "--study", "min-links", "paper_fig5", "--out", str(ml), "--workers", "0", "--quiet"]).returncode == 0
    with open(ml / "min_links.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["problem"] == "paper_fig5" and row["success"] == "true" and int(row["min_links"]) >= 2
    assert f"| paper_fig5 | nonlinear | {row['min_links']} |" in (ml / "summary.md").read_text()
    r = run(["compare", str(ml), str(tmp_path / "out" / "results.csv")])
    assert r.returncode == 2 and "expected two sweep tables of one kind" in r.stderr
    assert run(["compare", str(ml), str(ml / "min_links.csv")]).returncode == 0
    r = run(["sweep", str(f), "--out", "", "--workers", "0"])
    assert r.returncode == 2 and "--out: expected a folder name, found ''" in r.stderr


def test_a_sweep_refuses_a_folder_it_did_not_write(tmp_path):
    f = _sweep_file(tmp_path)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    r = run(["sweep", str(f), "--out", str(out), "--workers", "0"])
    assert r.returncode == 2 and "not a sweep's ('notes.txt')" in r.stderr
    assert sorted(os.listdir(out)) == ["notes.txt"]


@pytest.mark.gate
def test_ctrl_c_stops_a_sweep_with_its_rows_kept_and_a_second_run_resumes(tmp_path):
    import signal
    import time

    f = _sweep_file(tmp_path, steps=40, links=(5, 6, 7, 8, 9, 10))
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "snakeopt", "sweep", str(f), "--out", str(out), "--workers", "2",
                          "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    table = out / "results.csv"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:  # the bad file's rows come first, then a solved case
        if table.exists() and "true" in table.read_text():
            break
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGINT)  # as a terminal does: the whole process group, workers too
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    with open(table) as fh:
        rows = list(csv.DictReader(fh))
    assert 1 <= len(rows) < 12 and all(r["key"] and r["stage"] for r in rows)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["complete"] is False and not (out / "summary.md").exists()  # no report of a cut-off run
    d = json.loads(run(["sweep", str(f), "--out", str(out), "--workers", "0", "--json"]).stdout)
    assert d["skipped"] == len(rows) and d["ran"] == 12 - len(rows) and d["complete"] is True


def test_a_sweep_shows_a_progress_bar_on_a_terminal_and_none_in_a_pipe(tmp_path):
    import pty

    (tmp_path / "bad.toml").write_text("name = 3\n")
    f = tmp_path / "s.toml"
    f.write_text('name = "bar"\nproblems = ["bad.toml"]\n[grid]\nlinks = [5, 6, 7]\n')
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal of 100 columns
    p = subprocess.Popen([sys.executable, "-m", "snakeopt", "sweep", str(f), "--out", str(tmp_path / "o"),
                          "--workers", "0"], stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    p.wait(timeout=120)
    os.close(master)
    text = seen.decode("utf-8", "replace")
    assert p.returncode == 0 and "sweep bar:" in text and "/3 [" in text and "case/s" in text
    r = run(["sweep", str(f), "--out", str(tmp_path / "o2"), "--workers", "0"])
    assert "sweep bar" not in r.stderr and r.stderr == ""


def test_sweep_on_an_existing_dask_cluster_given_by_its_address(tmp_path):
    from dask.distributed import Client

    from snakeopt.cluster import local_cluster

    f = _sweep_file(tmp_path)
    with local_cluster(2) as cluster, Client(cluster) as client:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        r = run(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", cluster.scheduler_address, "--json"])
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert (d["ran"], d["solved"], d["workers"], d["complete"]) == (4, 2, 2, True)
        # the cases ran on the cluster's workers: their NLPs are built there
        built = client.run(lambda: len(__import__("snakeopt.planner").planner._NLP_CACHE))
        assert sum(built.values()) >= 1
    # the same rows as in one process
    r = run(["sweep", str(f), "--out", str(tmp_path / "serial"), "--workers", "0", "--quiet"])
    assert run(["compare", str(tmp_path / "o"), str(tmp_path / "serial")]).returncode == 0


def test_a_sweep_without_dask_says_how_to_get_it_and_makes_no_folder(tmp_path, monkeypatch, capsys):
    from snakeopt.cli import main

    f = _sweep_file(tmp_path)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if not installed: its import fails
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert "needs dask.distributed: pip install '.[sweep]'" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_scheduler_that_does_not_answer_makes_no_folder(tmp_path, monkeypatch, capsys):
    from snakeopt import cluster
    from snakeopt.cli import main

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", "1s")
    f = _sweep_file(tmp_path)
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler: cannot connect to the Dask scheduler" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_field_refused_when_planned_is_one_line_and_leaves_no_folder(tmp_path):
    """A field whose base would coil loads (``check`` passes: the rule needs the connectors' path),
    and ``solve`` refuses it with exit 2 in one line naming the file and the key, leaving no output
    folder behind."""
    from test_synthesis import FIELD

    f = tmp_path / "coil.toml"
    f.write_text(FIELD.replace("position = [0.0, 0.7]", "position = [0.0, 0.4]"))
    r = run(["check", str(f)])
    assert r.returncode == 0 and "the end of the path (found when planning)" in r.stdout, r.stderr
    out = tmp_path / "out"
    r = run(["solve", str(f), "--out", str(out), "--quiet"])
    _one_line_error(r, 2, "coil.toml: synthesis: the first entrance is 0.35 from the base")
    assert not out.exists()


def test_view_export_and_verify_refuse_fits_they_cannot_use(tmp_path, capsys):
    """In-process: a fit without joint positions, a fit beyond the joint limit, an arm too long for
    MJCF: one line naming the file and the key, exit 2, and nothing written."""
    from snakeopt.arm import MJCF_MAX_LINKS
    from snakeopt.cli import main

    out = tmp_path / "o"
    assert main(["solve", "paper_fig5", "--quiet", "--steps", "3", "--no-gif", "--out", str(out)]) == 0
    d = json.loads((out / "solution.json").read_text())

    def variant(name, change):
        e = json.loads(json.dumps(d))
        change(e)
        p = tmp_path / f"{name}.json"
        p.write_text(json.dumps(e))
        return str(p)

    def no_joints(e):
        e["frames"][2]["fits"]["nonlinear"]["joints"] = []

    def limited(e):  # an angle beyond pi: no robot joint turns there (no joint_limit: the limit is pi)
        e["frames"][1]["fits"]["nonlinear"]["q"][3] = 3.5

    def long_arm(e):
        for fr in e["frames"]:
            f = fr["fits"]["nonlinear"]
            f["q"] = [0.0] * (MJCF_MAX_LINKS + 1)
            del f["joints"], f["qdot"]
        for fr in e["frames"]:  # the same n in every fit
            for m in ("linear", "iterated", "constrained"):
                del fr["fits"][m]

    cases = [
        (["view", variant("nojoints", no_joints), "-o", str(tmp_path / "v.html")],
         "nojoints.json: frames[2].fits.nonlinear.joints: expected the 11 joint positions of the fit, found none"),
        (["verify", str(tmp_path / "nojoints.json")], "nojoints.json: frames[2].fits.nonlinear.joints: expected"),
        (["export", variant("limited", limited), "--urdf", str(tmp_path / "a.urdf"), "--mjcf", str(tmp_path / "s.xml")],
         "limited.json: frames[1].fits.nonlinear.q: expected joint angles within the joint limit 3.14159, found 3.5"),
        (["export", variant("long", long_arm), "--urdf", str(tmp_path / "a.urdf"), "--mjcf", str(tmp_path / "s.xml")],
         f"long.json: frames[0].fits.nonlinear.q: expected at most {MJCF_MAX_LINKS} links for an MJCF scene"),
    ]
    capsys.readouterr()
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
    assert not (tmp_path / "v.html").exists() and not (tmp_path / "a.urdf").exists()
    assert not (tmp_path / "s.xml").exists()


def test_an_override_that_breaks_the_joint_limit_says_so(tmp_path, capsys):
    from snakeopt.cli import main

    text = VALID.replace("links = 8", "links = 16\njoint_limit = 2.5")  # 40 x 1 / 16 = 2.5
    (tmp_path / "p.toml").write_text(text)
    for cmd in (["solve", str(tmp_path / "p.toml"), "--out", str(tmp_path / "o")], ["fit", str(tmp_path / "p.toml")]):
        capsys.readouterr()
        assert main(cmd + ["--links", "8"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "manipulator.joint_limit: an arc at max_curvature 40 needs joints of 5 rad" in err[0]
        assert err[0].endswith("(with --links 8)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]


def test_the_command_line_knows_the_fitting_methods():
    from snakeopt.cli import FITS
    from snakeopt.solution import FIT_METHODS

    assert FITS == FIT_METHODS


def test_fit_plot_draws_the_arm_and_the_errors(tmp_path, capsys):
    """``snakeopt fit FILE --plot DIR`` (s_bend in 3 steps): discrete.png and fitting.png written as a
    unit, named on stdout after the comparison table."""
    from snakeopt import cli

    text = (ROOT / "problems" / "s_bend.toml").read_text().replace("steps = 80", "steps = 3")
    assert "steps = 3" in text
    (tmp_path / "s.toml").write_text(text)
    pics = tmp_path / "pics"
    assert cli.main(["fit", str(tmp_path / "s.toml"), "--links", "4", "--compare", "--plot", str(pics)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("4 links, 3 frames") and out[-1] == f"wrote {pics}/discrete.png and {pics}/fitting.png"
    assert {p for p in os.listdir(pics) if not p.startswith(".")} == {"discrete.png", "fitting.png"}
    assert all(Image.open(pics / p).size[0] > 300 for p in ("discrete.png", "fitting.png"))

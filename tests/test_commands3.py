"""``snakeopt solve`` on a spatial file: the files written, what they hold, the one-line refusals."""

import json
import os
import re

import numpy as np
import pytest
from PIL import Image

from snakeopt import cli
from snakeopt.errors import PlanningError
from snakeopt.problem3 import is_spatial_file, load_spatial_problem
from snakeopt.solution3 import SpatialSolution

from conftest import ROOT

HELICAL = "problems/spatial/helical_tunnel.toml"
FILES = {"obstacles.png", "maneuver.png", "maneuver.gif", "maneuver.mp4", "solution.json"}

#: the module fixtures whose tests run in one pytest-xdist worker (conftest: each made once);
#: ``fitted_cli`` asks for ``solved`` so that its tests join that group
XDIST_GROUPS = ("solved",)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("spatial") / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["solve", HELICAL, "--steps", "3", "--out", str(out), "--json"])
    return rc, json.loads(buf.getvalue()), out


def test_solve_writes_the_spatial_files(solved):
    rc, summary, out = solved
    assert rc == 0
    assert {f for f in os.listdir(out) if not f.startswith(".")} == FILES
    assert summary["dimension"] == 3 and summary["steps"] == 3 and summary["success"]
    sol = SpatialSolution.from_json(out / "solution.json")
    assert len(sol.frames) == 3
    # the summary is the certificates' own numbers
    assert summary["max_residual"] == max(f.certificate.residual for f in sol.frames) <= 1e-9
    assert summary["min_clearance"] == min(f.certificate.clearance for f in sol.frames) >= 0.01 - 1e-9
    assert summary["steps_with_active_constraints"] == sum(1 for f in sol.frames if f.active)
    # the tip of the last frame is at the tunnel's centreline at the last depth
    pb = load_spatial_problem(HELICAL)
    tip = sol.frames[-1].curve.position(np.array([pb.length]))[0]
    assert np.allclose(tip, pb.tunnel.point(np.array([0.4]))[0], atol=1e-9, rtol=0)
    # every frame has its velocity (snakeopt.velocity3): the base fixed, the interior sliding along
    # the tunnel at one unit per unit depth (the tunnel's tangent at the material point's place in it)
    assert summary["frames_without_velocity"] == []
    d = json.loads((out / "solution.json").read_text())
    for k, f in enumerate(sol.frames):
        v = f.velocity
        assert v.shape == (201, 3) and np.all(v[0] == 0)
        s = np.array(d["frames"][k]["s"]) * pb.length
        inside = s > pb.length - f.depth + 1e-9
        tangent = pb.tunnel.pose(s[inside] - (pb.length - f.depth))[0][:, :, 2]
        assert inside.sum() > 10 or f.depth == 0
        assert np.allclose(v[inside], tangent, atol=1e-9, rtol=0)


def test_the_animation_holds_every_frame_and_moves(solved):
    _, _, out = solved
    gif = Image.open(out / "maneuver.gif")
    assert gif.n_frames == 3
    frames = []
    for k in range(gif.n_frames):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB"), dtype=int))
    # the backbone moves between frames; the background (tube, obstacles) is the same picture
    changed = np.any(frames[0] != frames[-1], axis=2)
    assert 0.001 < changed.mean() < 0.2
    import imageio_ffmpeg

    assert imageio_ffmpeg.count_frames_and_secs(str(out / "maneuver.mp4"))[0] == 3


def test_a_spatial_file_is_recognized_by_its_base_position(tmp_path):
    assert is_spatial_file(HELICAL)
    assert not is_spatial_file("problems/s_bend.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[base\nposition = [0, 0, 0]")
    assert not is_spatial_file(bad) and not is_spatial_file(tmp_path) and not is_spatial_file(tmp_path / "none")


@pytest.mark.parametrize("extra,message", [
    (["--links", "0"], r"--links: expected an integer >= 1, found 0$"),
    (["--links", "10001"], r"--links: expected at most 10000"),
    (["--links", "834"], r"--links: expected at most 833 links for 60 steps \(links x steps <= 50000: the size of "
                         r"solution.json\), found 834$"),
    (["--out-and-back"], r"--out-and-back: expected no --out-and-back for a spatial problem .* found --out-and-back$"),
    (["--solver", "sqpmethod"], r"--solver: expected no --solver .* found --solver sqpmethod$"),
    (["--fit", "linear"], r"--fit: expected --links N with --fit for a spatial problem .* found --fit linear alone$"),
    (["--steps", "1"], r"--steps: expected an integer >= 2 for schedule.depth \[0.0, 0.4\], found 1$"),
])
def test_options_of_the_planar_arm_are_refused_in_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    assert cli.main(["solve", HELICAL, "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and re.search(message, err), err
    assert not out.exists()


def test_a_failed_plan_exits_3_in_one_line_and_makes_no_folder(tmp_path, capsys, monkeypatch):
    import snakeopt.planner3 as planner3

    def fail(problem, nlp=None, certify=True, progress=None, legs=None):
        progress(1, problem.steps)
        raise PlanningError("step 1 (depth 0.2), segment base: exterior segment: IPOPT Infeasible_Problem_Detected")

    monkeypatch.setattr(planner3, "plan3", fail)
    out = tmp_path / "out"
    assert cli.main(["solve", HELICAL, "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip()
    assert err == "snakeopt: failed: step 1 (depth 0.2), segment base: exterior segment: IPOPT Infeasible_Problem_Detected"
    assert not out.exists() and not any(tmp_path.iterdir())


def test_a_goal_before_the_path_end_exits_2_naming_the_file_and_makes_no_folder(tmp_path, capsys):
    # the rule only the path can check (the connectors' lengths are solved, not loaded): two
    # tunnels, a goal, and a last depth past the tunnels' lengths but short of the path's end
    # (two_tubes without its sphere, the second tube straight ahead of the first's exit: a quick
    # connector, 0.2 long)
    text = (ROOT / "problems" / "spatial" / "two_tubes.toml").read_text()
    text = text.replace("[[obstacles]]\nsphere = { center = [0.2468, 0.0129, 0.4390], radius = 0.03 }", "")
    text = text.replace("entrance = [0.30, 0.08, 0.50]\ndirection = [0.0, 1.0, 0.0]",
                        "entrance = [0.33, 0.0, 0.45]\ndirection = [1.0, 0.0, 0.0]")
    text = text.replace("normal = [1.0, 0.0, 0.0]\nwidth = 0.05\npieces = [ { arc = 0.15707963267948966, curvature = "
                        "10.0, direction = -1.5707963267948966 },", "normal = [0.0, 0.0, 1.0]\nwidth = 0.05\npieces = [")
    text = text.replace("depth = [0.2, 0.68]", "depth = [0.2, 0.45]") + "\n[goal]\nposition = [0.5, 0.0, 0.5]\n"
    (tmp_path / "g.toml").write_text(text)
    out = tmp_path / "out"
    assert cli.main(["solve", str(tmp_path / "g.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"snakeopt: error: .*g\.toml: goal: a goal pulls the free tip past the last exit: expected "
                        r"schedule\.depth\[1\] above the path's length 0\.4\d+ \(the tunnels and the connectors "
                        r"between them\), found 0\.45", err), err
    assert not out.exists()


def test_ctrl_c_during_a_spatial_solve_ends_with_130_and_leaves_the_old_folder(tmp_path):
    """As the planar solve: SIGINT while planning is honoured after the frame in hand (exit 130, one
    line), and the output folder keeps what it had."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    out.mkdir()
    (out / "solution.json").write_text("old")
    p = subprocess.Popen([sys.executable, "-m", "snakeopt", "solve", HELICAL, "--out", str(out), "--quiet"],
                         stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    time.sleep(12.0)  # past the imports and the NLP's build, inside the plan (60 steps take about a minute)
    assert p.poll() is None, "the solve ended before the interrupt"
    p.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=120)
    assert time.monotonic() - t0 <= 15.0  # within a frame (the first one's cold starts at worst)
    assert p.returncode == 130 and err.strip().splitlines() == ["snakeopt: interrupted"], err
    assert (out / "solution.json").read_text() == "old" and sorted(os.listdir(out)) == ["solution.json"]
    assert sorted(os.listdir(tmp_path)) == ["o"]


@pytest.fixture(scope="module")
def fitted_cli(tmp_path_factory, solved):
    out = tmp_path_factory.mktemp("spatial-arm") / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["solve", HELICAL, "--steps", "3", "--links", "4", "--fit", "constrained", "--out", str(out),
                       "--json"])
    return rc, json.loads(buf.getvalue()), out


def test_links_fit_the_arm_and_write_its_joints(fitted_cli):
    """``--links 4``: solution.json holds every frame's four fits (two angles a joint), joints.csv the
    ``--fit`` one's angles and rates (read back: the file's numbers to the last digit), the summary
    the fits' own figures; discrete.png and fitting.png are written."""
    import csv

    rc, summary, out = fitted_cli
    assert rc == 0
    assert {f for f in os.listdir(out) if not f.startswith(".")} == FILES | {"discrete.png", "fitting.png",
                                                                                "joints.csv"}
    sol = SpatialSolution.from_json(out / "solution.json")
    rows = list(csv.reader((out / "joints.csv").open()))
    head = rows[0]
    assert head[:5] == ["depth", "alpha1", "beta1", "alpha2", "beta2"]
    assert head[9:11] == ["alphadot1", "betadot1"] and head[-2:] == ["progress", "phase"] and len(head) == 1 + 16 + 2
    assert len(rows) == 1 + len(sol.frames)
    for row, f in zip(rows[1:], sol.frames):
        r = f.fits["constrained"]
        values = np.array([float(v) for v in row[:-1]])
        assert values[0] == f.depth and np.array_equal(values[1:9], r.q.ravel())
        assert np.array_equal(values[9:17], r.qdot.ravel()) and row[-1] == "insert"
    assert summary["links"] == 4 and summary["fit"] == "constrained"
    for m, d in summary["fits"].items():
        assert d["max_G"] == max(f.fits[m].G for f in sol.frames)
        assert d["collisions"] == sum(f.fits[m].collides for f in sol.frames)
    # the joint rates are central differences of the angles along the frames (one-sided at the ends)
    q = np.array([f.fits["nonlinear"].q for f in sol.frames])
    d = np.array([f.depth for f in sol.frames])
    assert np.allclose(sol.frames[1].fits["nonlinear"].qdot, (q[2] - q[0]) / (d[2] - d[0]), atol=1e-12, rtol=0)
    assert np.allclose(sol.frames[0].fits["nonlinear"].qdot, (q[1] - q[0]) / (d[1] - d[0]), atol=1e-12, rtol=0)


def test_the_animation_draws_the_arm(solved, fitted_cli):
    """The fitted run's GIF frames differ from the unfitted run's by the arm: pixels of its colour
    (matplotlib's tab:blue (31, 119, 180), antialiased: blue over red by more than 80; the tube's
    steel blue is 25) appear in the last frame (144 measured), none without the fit."""
    def blue(out):
        gif = Image.open(out / "maneuver.gif")
        gif.seek(gif.n_frames - 1)
        im = np.asarray(gif.convert("RGB"), dtype=int)
        return int(np.sum(im[:, :, 2] - im[:, :, 0] > 80))

    plain, arm = blue(solved[2]), blue(fitted_cli[2])
    assert plain == 0 and arm > 50, (plain, arm)


@pytest.mark.gate
def test_fit_compares_the_spatial_methods(tmp_path, capsys):
    """``snakeopt fit FILE --links N --compare`` on a spatial file prints the comparison table of the
    five fits, the nonlinear G no more than the seed's, and ``--plot DIR`` draws discrete.png and
    fitting.png; too many links or no --links: exit 2."""
    text = (ROOT / HELICAL).read_text().replace("steps = 60", "steps = 3")
    assert "steps = 3" in text
    f = tmp_path / "h.toml"
    f.write_text(text)
    pics = tmp_path / "pics"
    assert cli.main(["fit", str(f), "--links", "4", "--compare", "--plot", str(pics)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == f"wrote {pics}/discrete.png and {pics}/fitting.png"
    for name in ("discrete.png", "fitting.png"):
        assert Image.open(pics / name).size[0] > 300
    assert lines[0].endswith("4 links, 3 frames")
    assert [ln.split()[0] for ln in lines[2:7]] == ["seed", "linear", "iterated", "nonlinear", "constrained"]
    G = {ln.split()[0]: float(ln.split()[1]) for ln in lines[2:7]}
    assert G["nonlinear"] <= G["seed"] and G["nonlinear"] <= G["linear"] * (1 + 1e-9)
    assert cli.main(["fit", HELICAL, "--links", "834"]) == 2  # 60 frames: at most 833 links, before planning
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("--links: expected at most 833 links for 60 steps (links x steps <= "
                                            "50000: the size of solution.json), found 834"), err
    assert cli.main(["fit", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("--links: expected --links N for a spatial problem (the file has no "
                                            "manipulator.links), found none"), err

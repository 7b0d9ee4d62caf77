"""Output folders: safe default names, replaced as a unit, foreign files refused, one writer, Ctrl-C."""

import hashlib
import os
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings, strategies as st

from snakeopt.errors import ProblemError
from snakeopt.outdir import MANIFEST, OutputFolder, default_folder, slug

from conftest import ROOT


def _h(name):
    """8 hex digits of the SHA-256 of ``name`` (computed here, apart from outdir.py)."""
    return hashlib.sha256(name.encode()).hexdigest()[:8]


@pytest.mark.parametrize("name, expected", [
    ("paper-fig5", "paper-fig5"), ("..", "problem"), ("../../x", "x"), ("/tmp/x", "tmp-x"), ("", "problem"),
    (".hidden", "hidden"), ("my problem #2", "my-problem-2"), ("a/../../b", "a-..-..-b"), ("\x00\n", "problem"),
    ("über", "ber"), ("-.-", "problem"), ("x" * 300, "x" * 80)])
def test_slug_table(name, expected):
    assert slug(name) == expected


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=120))
def test_default_folder_never_leaves_snakeopt_out(name):
    d = default_folder(name)
    head, base = os.path.split(d)
    assert head == "snakeopt-out" and base and not base.startswith(".") and base not in ("..", ".")
    assert os.path.normpath(d) == d and set(base) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


@pytest.mark.parametrize("name, folder", [("paper-fig5", "paper-fig5"), ("a_b.c", "a_b.c"), ("a/b", f"a-b-{_h('a/b')}"),
                                          ("a b", f"a-b-{_h('a b')}"), ("x" * 81, "x" * 80 + "-" + _h("x" * 81))])
def test_a_name_that_is_not_its_own_slug_gets_a_hash(name, folder):
    assert default_folder(name) == os.path.join("snakeopt-out", folder)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=100), st.text(max_size=100))
def test_two_names_never_share_a_default_folder(a, b):
    """``a/b`` and ``a-b`` once wrote one folder: a second problem silently replaced the first's result."""
    assert (default_folder(a) == default_folder(b)) == (a == b)


def _write(folder, files):
    for name, text in files.items():
        with open(os.path.join(folder.stage, name), "w") as fh:
            fh.write(text)
    return folder.commit(list(files))


def test_a_second_write_replaces_the_folder_as_a_unit(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(str(out)) as f:
        _write(f, {"solution.json": "old", "maneuver.gif": "gif"})
    with OutputFolder(str(out)) as f:
        _write(f, {"solution.json": "new"})
    # the old GIF is gone with the old folder (a --no-gif re-run leaves no stale animation)
    assert sorted(os.listdir(out)) == [MANIFEST, "solution.json"]
    assert (out / "solution.json").read_text() == "new"
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(out).st_mode & 0o777 == 0o777 & ~umask  # not mkdtemp's 0700
    assert sorted(os.listdir(tmp_path)) == ["o"]  # no staging folder, old folder or lock left


def test_an_error_before_commit_leaves_the_old_folder_as_it_was(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(str(out)) as f:
        _write(f, {"solution.json": "old"})
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(str(out)) as f:
            (open(os.path.join(f.stage, "solution.json"), "w")).close()
            raise KeyboardInterrupt
    assert (out / "solution.json").read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_foreign_files_are_refused_unless_forced(tmp_path):
    out = tmp_path / "project"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "solution.json").write_text("an older snakeopt result")
    with pytest.raises(ProblemError, match="holds files snakeopt did not write .'notes.txt'.; choose another --out"):
        OutputFolder(str(out)).preflight()
    assert (out / "notes.txt").read_text() == "mine"
    with OutputFolder(str(out), force=True) as f:
        _write(f, {"solution.json": "new", "joints.csv": "q"})
    assert (out / "notes.txt").read_text() == "mine" and (out / "solution.json").read_text() == "new"
    assert sorted(os.listdir(out)) == [MANIFEST, "joints.csv", "notes.txt", "solution.json"]
    # a file where the folder should be, and an empty name
    (tmp_path / "file").write_text("x")
    with pytest.raises(ProblemError, match="expected a folder for the output, found a file"):
        OutputFolder(str(tmp_path / "file")).preflight()


def test_a_killed_swap_and_stale_staging_are_cleaned_by_the_next_run(tmp_path):
    # a run killed between its two renames: the old folder aside, the target missing
    old = tmp_path / ".o.snakeopt-old-123-abcd"
    old.mkdir()
    (old / "solution.json").write_text("old")
    stage = tmp_path / ".o.snakeopt-stage-xyz"
    stage.mkdir()
    (stage / "maneuver.png").write_text("half written")
    f = OutputFolder(str(tmp_path / "o"))
    with f:
        assert (tmp_path / "o" / "solution.json").read_text() == "old"  # put back before anything else
        assert not old.exists() and not stage.exists()
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_a_second_writer_is_refused_while_the_first_holds_the_folder(tmp_path):
    out = str(tmp_path / "o")
    with OutputFolder(out):
        with pytest.raises(ProblemError, match="another snakeopt run is writing this output folder"):
            with OutputFolder(out):
                pass
    with OutputFolder(out) as f:  # released: free again
        _write(f, {"solution.json": "x"})


def test_the_lock_dies_with_its_process(tmp_path):
    out = str(tmp_path / "o")
    code = ("import os, sys; from snakeopt.outdir import OutputFolder; f = OutputFolder(sys.argv[1]); f.__enter__(); "
            "print('locked', flush=True); os.kill(os.getpid(), 9)")
    r = subprocess.run([sys.executable, "-c", code, out], capture_output=True, text=True, timeout=60)
    assert r.returncode == -9 and "locked" in r.stdout
    with OutputFolder(out) as f:  # the stale lock file and staging folder are no obstacle
        _write(f, {"solution.json": "x"})
    assert sorted(os.listdir(tmp_path)) == ["o"]


@pytest.mark.parametrize("toml_name, folder", [('".."', f"problem-{_h('..')}"),
                                               (r'"$\\foo$ and $x^2$"', f"foo-and-x-2-{_h(chr(36) + chr(92) + 'foo$ and $x^2$')}")])
def test_a_hostile_name_writes_only_under_snakeopt_out(tmp_path, toml_name, folder):
    """``name = ".."`` once overwrote the project's own files; a name with $...$ broke the titles."""
    proj = tmp_path / "project"
    proj.mkdir()
    (proj / "solution.json").write_text("the user's own")
    (proj / "joints.csv").write_text("the user's own")
    text = (ROOT / "problems" / "paper_fig5.toml").read_text().replace('name = "paper-fig5"', f"name = {toml_name}")
    assert f"name = {toml_name}" in text
    (proj / "p.toml").write_text(text)
    r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", "p.toml", "--steps", "3", "--quiet"],
                       cwd=proj, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (proj / "solution.json").read_text() == "the user's own" == (proj / "joints.csv").read_text()
    assert (proj / "snakeopt-out" / folder / "solution.json").is_file()
    assert (proj / "snakeopt-out" / folder / "maneuver.gif").is_file()
    assert sorted(os.listdir(proj)) == ["joints.csv", "p.toml", "snakeopt-out", "solution.json"]


def test_ctrl_c_ends_with_130_one_line_and_no_new_output(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "solution.json").write_text("old")
    p = subprocess.Popen([sys.executable, "-m", "snakeopt", "solve", str(ROOT / "problems" / "paper_fig5.toml"),
                          "--out", str(out), "--quiet", "--steps", "600"], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    time.sleep(4.0)  # past the imports, inside the plan (IPOPT calls) or the velocities
    assert p.poll() is None, "the solve ended before the interrupt"
    p.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=60)
    assert time.monotonic() - t0 <= 10.0  # within one NLP solve, not at the end of the run
    assert p.returncode == 130 and err.strip().splitlines() == ["snakeopt: interrupted"], err
    assert (out / "solution.json").read_text() == "old" and sorted(os.listdir(out)) == ["solution.json"]
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_sigint_inside_the_solver_is_raised_by_our_check_not_swallowed():
    """SIGINT arrives while IPOPT runs (a thread sends it): the plan stops with a KeyboardInterrupt
    raised by :func:`snakeopt.interrupt.check` right after that solve, not by CasADi's poll."""
    import threading
    import traceback

    from snakeopt import interrupt
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem

    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    pl = Planner(pb)
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    with interrupt.deferred():
        timer.start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt) as info:
            pl.plan()
        elapsed = time.monotonic() - t0
    last = traceback.extract_tb(info.tb)[-1]
    assert last.name == "check" and last.filename.endswith("interrupt.py")
    assert 1.0 <= elapsed <= 3.0  # the plan takes ~12 s; one exterior solve is far below a second
    assert not interrupt.pending()



def test_the_lock_is_held_for_the_whole_run_so_a_second_solve_fails_at_once(tmp_path):
    out = str(tmp_path / "o")
    with OutputFolder(out):  # a first run, planning
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", "--out", out, "--steps", "3", "--no-gif"],
                           capture_output=True, text=True, timeout=300)
        assert time.monotonic() - t0 <= 30.0  # refused before the plan, not after it
    assert r.returncode == 2 and "another snakeopt run is writing this output folder" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_what_is_not_ours_stays_foreign(tmp_path):
    # a user's own joints.csv alone is not a snakeopt result
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "joints.csv").write_text("mine")
    with pytest.raises(ProblemError, match="holds files snakeopt did not write .'joints.csv'."):
        OutputFolder(str(tmp_path / "a")).preflight()
    # a manifest cannot claim '.', '..' or paths
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "notes.txt").write_text("mine")
    (tmp_path / "b" / MANIFEST).write_text(".\n..\n../x\nnotes.txt/\n")
    with pytest.raises(ProblemError, match="did not write"):
        OutputFolder(str(tmp_path / "b")).preflight()
    # a folder named like one of our files: refused even with force
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "solution.json").mkdir()
    with pytest.raises(ProblemError, match="holds 'solution.json', which is not a regular file"):
        OutputFolder(str(tmp_path / "c"), force=True).preflight()
    with pytest.raises(ProblemError, match="at most 200 characters"):
        OutputFolder(str(tmp_path / ("L" * 250))).preflight()
    with pytest.raises(ProblemError, match="expected a folder name"):
        OutputFolder("").preflight()


def test_a_failed_run_removes_the_folders_it_made(tmp_path):
    out = tmp_path / "snakeopt-out" / "deep" / "o"
    with pytest.raises(RuntimeError):
        with OutputFolder(str(out)):
            assert (tmp_path / "snakeopt-out").is_dir()
            raise RuntimeError("the plan failed")
    assert not (tmp_path / "snakeopt-out").exists()


@pytest.mark.parametrize("name, expected", [("", "expected a file name for the output, found ''"),
                                            ("plainname", "expected a picture file ending in .png"),
                                            ("x.banana", "expected a picture file ending in .png"),
                                            ("fifo.png", "expected a regular file for the output"),
                                            ("n" * 197 + ".png", "expected a file name of at most 200 characters")])
def test_picture_outputs_refuse_what_they_would_clobber(tmp_path, name, expected):
    """``show -o /dev/null`` once replaced the device by an empty file (save_figure renames over it)."""
    os.mkfifo(tmp_path / "fifo.png")
    r = subprocess.run([sys.executable, "-m", "snakeopt", "show", "s_bend", "-o", name and str(tmp_path / name)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and expected in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["fifo.png"]  # no temporary picture left
    import stat

    assert stat.S_ISFIFO(os.stat(tmp_path / "fifo.png").st_mode)


@pytest.mark.parametrize("delay", [0.3, 1.0])
def test_ctrl_c_while_starting_up_is_one_line_too(tmp_path, delay):
    """A Ctrl-C while the heavy modules loaded once printed an import traceback (16-57 lines)."""
    p = subprocess.Popen([sys.executable, "-m", "snakeopt", "solve", "--out", str(tmp_path / "o"), "--quiet"],
                         stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and err.strip().splitlines() == ["snakeopt: interrupted"], err
    assert not (tmp_path / "o").exists()


def test_ctrl_c_after_the_swap_says_the_folder_is_complete(tmp_path, monkeypatch, capsys):
    """A SIGINT that arrives once the new folder is swapped in (while the old one is removed or the
    summary printed): exit 130, and the one line says the folder is whole rather than nothing new."""
    from snakeopt import cli

    real = OutputFolder.commit

    def commit_then_interrupt(self, files):
        out = real(self, files)
        os.kill(os.getpid(), signal.SIGINT)  # recorded by the handler, raised when the command ends
        return out

    monkeypatch.setattr(OutputFolder, "commit", commit_then_interrupt)
    out = tmp_path / "o"
    rc = cli.main(["solve", "s_bend", "--steps", "2", "--no-gif", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 130 and err == [f"snakeopt: interrupted after {out} was written completely"], err
    assert (out / "solution.json").is_file() and (out / ".snakeopt-manifest").is_file()
    assert sorted(os.listdir(tmp_path)) == ["o"]  # no stage, old folder or lock left beside it


def test_a_sigint_after_the_last_check_is_raised_when_deferred_ends():
    from snakeopt import interrupt

    with pytest.raises(KeyboardInterrupt):
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            assert interrupt.pending()  # recorded, not raised inside the block
    assert not interrupt.pending()


def test_an_ignored_sigint_stays_ignored(tmp_path):
    """`nohup` and a non-interactive shell's background jobs start with SIGINT ignored: obeyed."""
    code = ("import os, signal, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "from snakeopt import interrupt\n"
            "assert not interrupt.install()\n"
            "with interrupt.deferred():\n"
            "    os.kill(os.getpid(), signal.SIGINT); time.sleep(0.01)\n"
            "    assert not interrupt.pending()\n"
            "print('ran on')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "ran on\n", r.stderr


def test_a_ctrl_c_after_the_last_word_is_reported_not_silent(monkeypatch, capsys):
    """A SIGINT once the command has returned (its summary printed, while Python shuts down) ended
    with exit 130 and nothing said; the entry point now reports it, and ignores later ones."""
    import snakeopt.cli as cli
    from snakeopt import entry, interrupt

    def command(argv):
        interrupt.note_committed("snakeopt-out/x")
        os.kill(os.getpid(), signal.SIGINT)  # after the command's own last check
        time.sleep(0.01)
        return 0

    monkeypatch.setattr(cli, "main", command)
    old = signal.getsignal(signal.SIGINT)
    try:
        rc = entry.main(["solve"])
        ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
        interrupt.note_committed(None)
    assert rc == 130 and ignored and not interrupt.pending()  # delivered: nothing left for a later command
    assert capsys.readouterr().err.splitlines() == ["snakeopt: interrupted after snakeopt-out/x was written completely"]


def test_a_sweep_folder_is_one_with_snakeopts_sweep_json_and_its_lock_is_inside(tmp_path):
    from snakeopt.outdir import SweepFolder

    other = tmp_path / "wandb"
    other.mkdir()
    (other / "sweep.json").write_text('{"method": "bayes"}')  # another tool's file of that name
    with pytest.raises(ProblemError, match="holds files that are not a sweep's"):
        SweepFolder(str(other)).preflight()
    ours = tmp_path / "ours"
    with SweepFolder(str(ours)) as f:
        # the lock is inside the folder: nothing is written beside it
        assert os.listdir(ours) == [".snakeopt-lock"] and sorted(os.listdir(tmp_path)) == ["ours", "wandb"]
        with pytest.raises(ProblemError, match="another snakeopt run is writing"):
            SweepFolder(str(ours)).__enter__()
        (ours / "sweep.json").write_text('{"format": "snakeopt-sweep-1"}')
        assert f.file("sweep.json") == str(ours / "sweep.json")
    assert os.listdir(ours) == ["sweep.json"] and sorted(os.listdir(tmp_path)) == ["ours", "wandb"]
    SweepFolder(str(ours)).preflight()  # a sweep's folder: taken

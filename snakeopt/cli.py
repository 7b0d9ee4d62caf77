"""The ``snakeopt`` command line: ik, figure2, check, show, synthesize, solve, fit, bench, compare.

Every command reports bad input as one line on stderr with a non-zero exit code (2 for bad input,
3 for a numerical failure, 4 for an internal error), never a traceback; set SNAKEOPT_DEBUG=1 to see
the traceback of an internal error.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import textwrap

from . import interrupt
from .errors import PlanningError, ProblemError, SnakeoptError

EXIT_INPUT, EXIT_NUMERIC, EXIT_INTERNAL = 2, 3, 4


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_INPUT, f"snakeopt: error: {message} (see '{self.prog} --help')\n")


#: snakeopt.solution.FIT_METHODS, spelt here so that the command line starts without numpy
#: (tests/test_cli.py checks that the two agree).
FITS = ("linear", "iterated", "nonlinear", "constrained")


def _fmt():
    return lambda prog: argparse.RawDescriptionHelpFormatter(prog, max_help_position=32)


def build_parser():
    p = _Parser(prog="snakeopt", formatter_class=_fmt(), description=textwrap.dedent("""\
        Tunneling motion planning for planar hyper-redundant manipulators
        (Chirikjian & Burdick). The backbone curve is confined to tunnels
        through an obstacle field and slithers through them."""),
        epilog=textwrap.dedent("""\
        examples:
          snakeopt solve                         # the paper's example, built in
          snakeopt solve problems/multi_tunnel.toml --links 20
          snakeopt check problems/s_bend.toml
          snakeopt show problems/paper_fig5.toml -o field.png
          snakeopt synthesize problems/field_two.toml -o two.toml
          snakeopt ik 0.3433 0.2733
          snakeopt bench
          snakeopt compare out/solution.json tests/golden/paper_fig5.json"""))
    p.add_argument("--version", action="version", version=f"snakeopt {_version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("ik", help="two-mode inverse kinematics (eq 8)", formatter_class=_fmt(),
                       description="Participation factors a1, a2 of the two-mode manipulator (eqs 6-8) reaching (X, Y).",
                       epilog="examples:\n  snakeopt ik 0.3433 0.2733\n  snakeopt ik -0.2933 0.6133 --branch -1\n  snakeopt ik 0.3 0.3 --json")
    s.add_argument("x", type=float, metavar="X")
    s.add_argument("y", type=float, metavar="Y")
    s.add_argument("--branch", type=int, choices=(1, -1), default=1, help="sign of a1 in eq 8.b (default +1)")
    s.add_argument("--json", action="store_true", help="print a JSON object")

    s = sub.add_parser("figure2", help="draw the Figure 2 reproduction (two IK examples)", formatter_class=_fmt(),
                       description="Draw both inverse-kinematics examples of section 1.3 (paper Figure 2) as a PNG.",
                       epilog="examples:\n  snakeopt figure2 -o figure2.png")
    s.add_argument("-o", "--output", default="figure2.png", help="PNG file (default figure2.png)")

    s = sub.add_parser("check", help="validate a problem file and summarize it", formatter_class=_fmt(),
                       description="Validate a problem file and print its tunnels, lengths and clearances.",
                       epilog="examples:\n  snakeopt check problems/paper_fig5.toml\n  snakeopt check my.toml --json")
    s.add_argument("file", nargs="?", help="problem file (default: the built-in paper example)")
    s.add_argument("--json", action="store_true", help="print a JSON summary")

    s = sub.add_parser("show", help="draw the obstacle field, tunnels and walls", formatter_class=_fmt(),
                       description="Draw a problem's obstacles, tunnel centrelines and walls and the base (Figure 4 style).",
                       epilog="examples:\n  snakeopt show problems/paper_fig5.toml -o figure4.png")
    s.add_argument("file", nargs="?", help="problem file (default: the built-in paper example)")
    s.add_argument("-o", "--output", default="field.png", help="PNG file (default field.png)")

    s = sub.add_parser("synthesize", help="tunnels for an obstacle field, written as a problem file",
                       formatter_class=_fmt(),
                       description=textwrap.dedent("""\
                       Find a G1 line-arc route from the base to the goal through a field file
                       ([synthesis] and [goal] instead of [[tunnels]]), split it into tunnels and
                       write an ordinary problem file."""),
                       epilog="examples:\n  snakeopt synthesize problems/field_two.toml -o two.toml\n"
                              "  snakeopt synthesize problems/field_random_50.toml -o r50.toml --json")
    s.add_argument("file", help="field file")
    s.add_argument("-o", "--output", required=True, help="problem file to write")
    s.add_argument("--json", action="store_true", help="print a JSON summary")

    s = sub.add_parser("solve", help="plan, certify, fit and export a maneuver", formatter_class=_fmt(),
                       description=textwrap.dedent("""\
                       Plan the whole maneuver, certify every frame, fit the discrete arm and write
                       solution.json, joints.csv, obstacles.png, maneuver.png, discrete.png,
                       fitting.png, maneuver.gif, maneuver.mp4 and viewer.html into DIR
                       (default ./snakeopt-out/<slug of the name>/),
                       replacing an earlier result there as a unit."""),
                       epilog=textwrap.dedent("""\
                       examples:
                         snakeopt solve
                         snakeopt solve problems/multi_tunnel.toml --links 20 --out results/
                         snakeopt solve problems/paper_fig5.toml --solver sqpmethod --no-gif --json"""))
    s.add_argument("file", nargs="?", help="problem file (default: the built-in paper example)")
    s.add_argument("--out", metavar="DIR", help="output folder (default ./snakeopt-out/<slug of the problem name>/)")
    s.add_argument("--links", type=int, help="links of the discrete arm (default: the file's manipulator.links)")
    s.add_argument("--fit", default="nonlinear", choices=FITS,
                   help="fit written to joints.csv and drawn (default nonlinear)")
    s.add_argument("--solver", choices=("ipopt", "sqpmethod"), help="NLP solver (default: the file's, else ipopt)")
    s.add_argument("--steps", type=int, help="override schedule.steps")
    s.add_argument("--no-gif", action="store_true", help="skip the animation (maneuver.gif and maneuver.mp4)")
    s.add_argument("--out-and-back", action="store_true",
                   help="append the way back out: the maneuver reversed in time (as [schedule] return = true)")
    s.add_argument("--force", action="store_true",
                   help="write into a folder that holds files snakeopt did not write (they are kept)")
    s.add_argument("--quiet", action="store_true", help="no progress bar or table")
    s.add_argument("--json", action="store_true", help="print a JSON summary on stdout")

    s = sub.add_parser("fit", help="fit the discrete arm and compare the fitting methods", formatter_class=_fmt(),
                       description="Fit an n-link arm to every frame (eqs 31-33 and the nonlinear eq 32) and compare.",
                       epilog="examples:\n  snakeopt fit problems/paper_fig5.toml --links 10 --compare\n"
                              "  snakeopt fit problems/paper_fig5.toml --links 5 --compare --plot out/")
    s.add_argument("file", nargs="?", help="problem file (default: the built-in paper example)")
    s.add_argument("--links", type=int, help="links (default: the file's manipulator.links)")
    s.add_argument("--compare", action="store_true", help="print the comparison table")
    s.add_argument("--plot", metavar="DIR", help="draw discrete.png and fitting.png into DIR")
    s.add_argument("--force", action="store_true",
                   help="with --plot: write into a folder that holds files snakeopt did not write")
    s.add_argument("--json", action="store_true", help="print the table as JSON")

    s = sub.add_parser("view", help="write the browser viewer (viewer.html) of a solution.json",
                       formatter_class=_fmt(),
                       description="Write one self-contained HTML file (plotly, works offline) showing the "
                                   "obstacles, tunnels, backbone and fitted arms of every frame, with a slider, "
                                   "play/pause, a fit menu, a per-frame readout (depth, residual, clearance, "
                                   "active constraints) and hover giving s, theta and kappa on the backbone. "
                                   "snakeopt solve writes the same file.",
                       epilog="examples:\n  snakeopt view snakeopt-out/paper-fig5/solution.json\n"
                              "  snakeopt view out/solution.json -o paper.html --fit constrained")
    s.add_argument("solution", help="a solution.json written by snakeopt solve (it holds the problem's definition)")
    s.add_argument("-o", "--output", help="HTML file (default: viewer.html beside the solution.json)")
    s.add_argument("--fit", default="nonlinear", choices=FITS,
                   help="fit shown first (default nonlinear; the page's menu switches)")

    s = sub.add_parser("export", help="the arm as URDF, the scene as MJCF, the plan as a trajectory JSON",
                       formatter_class=_fmt(),
                       description="Write the n-link arm as URDF (revolute joints about -z with the joint limit, "
                                   "cylinder-and-sphere collision geometry of the radius), the scene as MJCF (the arm, "
                                   "obstacles as cylinders and convex mesh prisms, walls as thin capsules, a keyframe "
                                   "per frame) and the plan as a trajectory JSON (joint names; per frame the time from "
                                   "start, positions, velocities at the insertion speed).",
                       epilog="examples:\n  snakeopt export snakeopt-out/paper-fig5 --urdf arm.urdf --mjcf scene.xml\n"
                              "  snakeopt export out/solution.json --trajectory plan.json --speed 0.02 --fit constrained")
    s.add_argument("solution", help="a folder written by snakeopt solve, or its solution.json")
    s.add_argument("--urdf", metavar="FILE", help="write the arm as URDF (FILE ends in .urdf)")
    s.add_argument("--mjcf", metavar="FILE", help="write the MuJoCo scene with the plan as keyframes (FILE ends in .xml)")
    s.add_argument("--trajectory", metavar="FILE", help="write the joint trajectory (FILE ends in .json)")
    s.add_argument("--fit", default="nonlinear", choices=FITS,
                   help="the fit whose joint angles are exported (default nonlinear)")
    s.add_argument("--speed", type=float, default=0.05,
                   help="insertion speed, length units per second: time = progress / speed (default 0.05)")

    s = sub.add_parser("verify", help="replay the plan in MuJoCo and compare kinematics, distances and contacts",
                       formatter_class=_fmt(),
                       description="Build the MJCF scene, set every frame's joint angles in MuJoCo and compare its "
                                   "joint positions, its link-obstacle and link-wall distances (mj_geomDistance) and "
                                   "its contacts with snakeopt's. Exit 0 when they agree, 1 with the report when not.",
                       epilog="examples:\n  snakeopt verify snakeopt-out/paper-fig5\n"
                              "  snakeopt verify out/solution.json --fit constrained --json")
    s.add_argument("solution", help="a folder written by snakeopt solve, or its solution.json")
    s.add_argument("--fit", default="nonlinear", choices=FITS,
                   help="the fit replayed (default nonlinear)")
    s.add_argument("--json", action="store_true", help="print the comparison as JSON")

    s = sub.add_parser("compare", help="compare two solution.json files frame by frame, or two sweep tables "
                                       "case by case (regression tests)",
                       formatter_class=_fmt(),
                       description="Exit 0 when two solutions agree within the tolerances, 1 with a short report "
                                   "when they do not: positions, curvature, coefficients, fits and certificates "
                                   "(|a - b| <= atol + rtol |b|; timings are not compared). Two sweep tables "
                                   "(results.csv files or sweep folders) are compared case by case, by case key.",
                       epilog="examples:\n  snakeopt compare out/solution.json tests/golden/paper_fig5.json\n"
                              "  snakeopt compare a.json b.json --rtol 0 --atol 1e-8\n"
                              "  snakeopt compare study/results.csv golden/results.csv --rtol 1e-6")
    s.add_argument("a", help="a solution.json (or a sweep table: results.csv, or its folder)")
    s.add_argument("b", help="the one to compare it against (the reference)")
    s.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance (default 1e-9)")
    s.add_argument("--atol", type=float, default=1e-9, help="absolute tolerance, problem units (default 1e-9)")

    s = sub.add_parser("sweep", help="run a study of many cases on Dask (problems x random fields x a grid)",
                       formatter_class=_fmt(),
                       description="Run every case of a sweep file (problems, seeded random fields, a grid of "
                                   "overrides) on a dask.distributed cluster; rows stream into DIR/results.csv, "
                                   "a second run resumes, DIR/summary.md and plots report. With --study min-links "
                                   "FILES: the fewest links whose fit keeps every frame clear, per problem.",
                       epilog="examples:\n  snakeopt sweep study.toml --out study --workers 2\n"
                              "  snakeopt sweep study.toml --out study --scheduler tcp://10.0.0.5:8786\n"
                              "  snakeopt sweep --study min-links paper_fig5 problems/bind_*.toml --out minlinks")
    s.add_argument("files", nargs="+", metavar="FILE", help="the sweep file (with --study: problem files or library names)")
    s.add_argument("--out", metavar="DIR", help="output folder (default ./snakeopt-out/sweep-<name>/)")
    s.add_argument("--workers", type=int, help="local worker processes (default: the CPU count; 0: in this process, no Dask)")
    s.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask.distributed scheduler, tcp://host:port")
    s.add_argument("--study", choices=("min-links",), help="a built-in study over the FILEs instead of a sweep file")
    s.add_argument("--fit", default="nonlinear", choices=FITS,
                   help="with --study min-links: the fit that must keep every frame clear (default nonlinear)")
    s.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    s.add_argument("--json", action="store_true", help="print a JSON summary on stdout")

    s = sub.add_parser("bench", help="measure solver and fitting speed, print a table", formatter_class=_fmt(),
                       description="Benchmarks measured in one run: exterior solves, whole maneuvers, the closed-form lower limit, fitting.",
                       epilog="examples:\n  snakeopt bench\n  snakeopt bench --quick --json\n"
                              "  snakeopt bench --baselines\n"
                              "  snakeopt bench --baselines --problems paper_fig5 --links 20 --cap 150")
    s.add_argument("--quick", action="store_true", help="fewer repetitions")
    s.add_argument("--baselines", action="store_true",
                   help="snakeopt against OMPL (optional extra 'bench') and a pseudo-inverse planner")
    s.add_argument("--problems", help="with --baselines: comma-separated problem names, planar library names or spatial ones "
                        "(problems/spatial/NAME.toml; default paper_fig5,multi_tunnel and pipe_elbows,wing_box)")
    s.add_argument("--links", help="with --baselines: comma-separated link counts (default 5,10,20,50; spatial 10,20)")
    s.add_argument("--cap", type=float, default=10.0, help="with --baselines: OMPL time cap per run, s (default 10)")
    s.add_argument("--seeds", type=int, default=3, help="with --baselines: OMPL seeds (default 3)")
    s.add_argument("--sweep", action="store_true",
                   help="the sweep speed-up: 40 library cases in a plain loop and on a Dask LocalCluster (minutes)")
    s.add_argument("--workers", type=int, help="with --sweep: Dask worker processes (default 2)")
    s.add_argument("--json", action="store_true", help="print the table as JSON")
    return p


def _version():
    try:
        from importlib.metadata import version

        return version("snakeopt")
    except Exception:  # pragma: no cover - running from a source tree
        return "0+unknown"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    interrupt.note_committed(None)
    try:
        with interrupt.deferred():
            return _COMMANDS[args.command](args)
    except ProblemError as exc:
        print(f"snakeopt: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except PlanningError as exc:
        print(f"snakeopt: failed: {exc.args[0]}", file=sys.stderr)
        return EXIT_NUMERIC
    except SnakeoptError as exc:
        print(f"snakeopt: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        done = interrupt.committed()  # the swap by rename had happened: say that the folder is whole
        print("snakeopt: interrupted" + (f" after {done} was written completely" if done else ""), file=sys.stderr)
        return 130
    except BrokenPipeError:  # `snakeopt check FILE | head -1`: the reader left; say nothing more
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 141  # 128 + SIGPIPE, as a shell reports a command killed by the closed pipe
    except OSError as exc:  # the file system refused (a full disk, /dev/full as stdout): one line, not a traceback
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"snakeopt: error: cannot write or read{where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # never a traceback for a user
        if os.environ.get("SNAKEOPT_DEBUG"):
            raise
        print(f"snakeopt: internal error: {type(exc).__name__}: {exc} (SNAKEOPT_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


# -- commands ---------------------------------------------------------------------------------

def _cmd_ik(args):
    from .modes import ik_two_mode

    a1, a2 = ik_two_mode(args.x, args.y, args.branch)
    if args.json:
        print(json.dumps({"x": args.x, "y": args.y, "branch": args.branch, "a1": a1, "a2": a2}))
    else:
        print(f"a1 = {a1:.10f}\na2 = {a2:.10f}")
    return 0


def _cmd_figure2(args):
    from .commands import figure2

    path = figure2(args.output)
    print(f"wrote {path}")
    return 0


def _cmd_check(args):
    from .commands import check_summary

    summary, text = check_summary(args.file)
    print(json.dumps(summary, indent=1) if args.json else text)
    return 0


def _cmd_show(args):
    from .commands import show

    print(f"wrote {show(args.file, args.output)}")
    return 0


def _cmd_export(args):
    from .commands import export_command

    for path in export_command(args):
        print(f"wrote {path}")
    return 0


def _cmd_verify(args):
    from .commands import verify_command

    code, text = verify_command(args)
    print(text)
    return code


def _cmd_view(args):
    from .commands import view

    print(f"wrote {view(args.solution, args.output, fit=args.fit)}")
    return 0


def _cmd_synthesize(args):
    from .commands import synthesize_command

    return synthesize_command(args)


def _cmd_solve(args):
    from .commands import solve_command

    return solve_command(args)


def _cmd_fit(args):
    from .commands import fit_command

    return fit_command(args)


def _cmd_compare(args):
    from .compare import check_tolerance, compare_solutions, report
    from .solution import Solution

    for name in ("rtol", "atol"):
        try:
            check_tolerance(f"--{name}", getattr(args, name))
        except ValueError as exc:
            raise ProblemError(str(exc)) from None
    tables = [_is_table(p) for p in (args.a, args.b)]
    if any(tables) and not all(tables):
        raise ProblemError(f"expected two solution.json files or two sweep tables, found one of each "
                           f"({args.a}, {args.b})")
    if all(tables):
        from .cluster import ResultsTable
        from .compare import compare_tables
        from .study import COLUMNS, MIN_LINKS_COLUMNS

        def read(path):
            p = pathlib.Path(path)
            if p.is_dir():
                p = p / "results.csv" if (p / "results.csv").is_file() else p / "min_links.csv"
            return ResultsTable.read(p, (COLUMNS, MIN_LINKS_COLUMNS))

        compare, count, what = compare_tables, len, "cases"
    else:
        def read(path):  # a Path, not a str: an argument starting with '{' names a file, it is not JSON text
            return Solution.from_json(pathlib.Path(path))

        compare, count, what = compare_solutions, (lambda sol: len(sol.frames)), "frames"
    both = []
    for path in (args.a, args.b):
        try:
            both.append(read(path))
        except ValueError as exc:
            raise ProblemError(str(exc)) from None
    if all(tables) and both[0] and both[1] and set(both[0][0]) != set(both[1][0]):
        raise ProblemError(f"expected two sweep tables of one kind, found a results table and a min-links table "
                           f"({args.a}, {args.b})")
    diffs = compare(*both, rtol=args.rtol, atol=args.atol)
    if diffs:
        print(f"{args.a} and {args.b} differ: " + report(diffs))
        return 1
    print(f"{args.a} and {args.b} agree ({count(both[0])} {what} within atol {args.atol:g}, rtol {args.rtol:g}"
          + ("; timings and memory not compared)" if all(tables) else ")"))
    return 0


def _is_table(path):
    """Whether ``path`` names a sweep table (a .csv file, or a sweep folder holding results.csv)."""
    p = pathlib.Path(path)
    return p.suffix.lower() == ".csv" or (p.is_dir() and any((p / n).is_file() for n in ("results.csv", "min_links.csv")))


def _cmd_sweep(args):
    from .commands import sweep_command

    return sweep_command(args)


def _cmd_bench(args):
    from .bench import bench_command

    return bench_command(args)


_COMMANDS = {"synthesize": _cmd_synthesize, "ik": _cmd_ik, "figure2": _cmd_figure2, "check": _cmd_check, "show": _cmd_show,
             "solve": _cmd_solve, "fit": _cmd_fit, "bench": _cmd_bench, "compare": _cmd_compare, "sweep": _cmd_sweep,
             "view": _cmd_view, "export": _cmd_export, "verify": _cmd_verify}

"""What the CLI commands do, apart from argument parsing (files and pictures live here)."""

from __future__ import annotations

import json
import math
import os
import pathlib
import sys
import time

import numpy as np

from . import interrupt
from .approach import PHASES
from .errors import PlanningError, ProblemError
from .outdir import OutputFolder, check_regular_target, default_folder, write_atomic
from .problem import check_limit, load_problem, validate_problem

__all__ = ["figure2", "check_summary", "show", "view", "export_command", "verify_command", "solve_command", "fit_command", "sweep_command", "write_outputs",
           "commit_staged"]


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: Picture formats ``figure2 -o`` and ``show -o`` write (by the file's extension).
PICTURE_FORMATS = (".png", ".pdf", ".svg")


def _check_writable(path, picture=False):
    """Refuse, before any work, an output file that cannot or may not be written: an empty name, a
    folder, anything that is not a regular file (a device, a FIFO: it would be replaced), a name too
    long for its folder, and for pictures an extension not in :data:`PICTURE_FORMATS`."""
    if not path:
        raise ProblemError("expected a file name for the output, found ''")
    if os.path.isdir(path):
        raise ProblemError("expected a file name for the output, found a folder", path=path)
    check_regular_target(path)
    if len(os.path.basename(path)) > 200:
        raise ProblemError(f"expected a file name of at most 200 characters, found {len(os.path.basename(path))}")
    if picture and os.path.splitext(path)[1].lower() not in PICTURE_FORMATS:
        raise ProblemError(f"expected a picture file ending in {', '.join(PICTURE_FORMATS)}, found "
                           f"{os.path.splitext(path)[1] or 'no extension'!r}", path=path)
    d = os.path.dirname(os.path.abspath(path)) or "."
    if not os.path.isdir(d):
        raise ProblemError("the output folder does not exist", path=d)
    if not os.access(d, os.W_OK):
        raise ProblemError("the output folder is not writable", path=d)


def figure2(output):
    """Draw the paper's Figure 2 (both two-mode IK examples of section 1.3) to ``output``."""
    from .curve import Curve, ModalPiece
    from .modes import ik_two_mode, mode_family
    from .plotting import plot_two_mode_examples, save_figure

    _check_writable(output, picture=True)
    fam = mode_family("paper-pair")
    examples = []
    for target, branch in (((0.3433, 0.2733), +1), ((-0.2933, 0.6133), -1)):
        a1, a2 = ik_two_mode(*target, branch=branch)
        xy = Curve((ModalPiece(fam, (a1, a2), 1.0),)).position(np.linspace(0, 1, 300))
        examples.append((target, a1, a2, xy))
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_two_mode_examples(examples, ax=ax)
    save_figure(fig, output)
    return output


def check_summary(path):
    """Validate a problem file; returns (summary dict, text)."""
    from .clearance import Field

    pb = load_problem(path)
    field = Field(pb)
    rows = []
    for i, t in enumerate(pb.tunnels):
        cl = t.sample()
        clear = min((ob.distance_to_line(cl) for ob in pb.obstacles), default=math.inf)
        ex, eh = t.exit()
        rows.append({"index": i, "length": t.length, "width": t.width, "pieces": len(t.pieces),
                     "max_curvature": t.max_curvature, "entrance": t.entrance.tolist(), "heading": t.heading,
                     "exit": ex.tolist(), "exit_heading": eh,
                     "centreline_clearance": clear if math.isfinite(clear) else None})
    chord = float(np.hypot(*(pb.tunnels[0].entrance - pb.base_position)))
    summary = {"file": pb.source, "name": pb.name, "valid": True, "length": pb.length, "links": pb.links,
               "max_curvature": pb.max_curvature if math.isfinite(pb.max_curvature) else None,
               "tunnels": rows, "obstacles": len(pb.obstacles), "walls": len(field.walls),
               "base_to_entrance": chord, "max_depth": pb.length - chord,
               "depth": list(pb.schedule.depth), "steps": pb.schedule.steps,
               "exterior": {"modes": pb.exterior.modes, "count": pb.exterior.count,
                            "objective": pb.exterior.objective, "solver": pb.exterior.solver,
                            "clearance": pb.clearance_margin},
               "radius": pb.radius, "joint_limit": pb.joint_limit,
               "goal": None if pb.goal is None else pb.goal.position.tolist(),
               "start": None if pb.start is None else {"shape": pb.start.kind, "values": list(pb.start.values),
                                                       "steps": pb.start.steps},
               "return": pb.schedule.returns}
    lines = [f"{pb.source}: valid problem {pb.name!r}",
             f"  manipulator length {pb.length:g}, {pb.links} links, max |kappa| {pb.max_curvature:g}"
             + (f", radius {pb.radius:g}" if pb.radius else "")
             + (f", joint limit {pb.joint_limit:g} rad" if pb.joint_limit is not None else "")
             + f"; the backbone keeps {pb.backbone_clearance:.4g} clear",
             f"  base at {pb.base_position.tolist()}, heading {pb.base_heading:g}; first entrance {chord:.4f} away",
             f"  {'tunnel':>6} {'length':>8} {'width':>7} {'pieces':>6} {'max|k|':>8} {'clearance':>10}  exit"]
    for r in rows:
        c = "-" if r["centreline_clearance"] is None else f"{r['centreline_clearance']:.4f}"
        lines.append(f"  {r['index']:>6} {r['length']:>8.4f} {r['width']:>7.4f} {r['pieces']:>6} "
                     f"{r['max_curvature']:>8.3f} {c:>10}  ({r['exit'][0]:.4f}, {r['exit'][1]:.4f}) "
                     f"heading {r['exit_heading']:.4f}")
    lines.append(f"  {len(pb.obstacles)} obstacles; depth {pb.schedule.depth[0]:g} -> {_end(pb, 'g')} "
                 f"(max {pb.length - chord:.4f}) in {pb.schedule.steps} steps; exterior {pb.exterior.modes} "
                 f"x{pb.exterior.count}, {pb.exterior.objective}, {pb.exterior.solver}")
    if pb.start is not None or pb.schedule.returns:
        st = "" if pb.start is None else f"an approach from the {pb.start.kind} start shape (checked when planning)"
        back = "the way back out" if pb.schedule.returns else ""
        lines.append(f"  phases: {' and '.join(x for x in (st, back) if x)}")
    return summary, "\n".join(lines)


def _end(pb, fmt):
    """The schedule's last depth as text: a number, or the end of the path (found when planning)."""
    d1 = pb.schedule.depth[1]
    return "the end of the path (found when planning)" if d1 is None else format(d1, fmt)


def show(path, output):
    """Draw the obstacle field, tunnels, walls and base of a problem (Figure 4 style)."""
    from .plotting import plot_field, save_figure

    pb = load_problem(path)
    _check_writable(output, picture=True)
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    plot_field(pb, ax=ax)
    ax.set_title(f"{pb.name}: obstacles and tunnels", parse_math=False)  # names are plain text
    save_figure(fig, output)
    return output


def _fitted_solution(path, fit=None, rates=False, max_links=None):
    """(problem, solution, file) of a ``solution.json`` or of the folder holding one (its definition
    the problem), checked for what the command uses: with ``fit``, that fit in every frame with its
    n + 1 joint positions (and, with ``rates``, its joint rates), at most ``max_links`` links."""
    from .solution import Solution

    p = pathlib.Path(path)
    if p.is_dir():
        p = p / "solution.json"
    where = str(p)
    try:
        sol = Solution.from_json(p)  # a Path: an argument starting with '{' names a file
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    if sol.definition is None:
        raise ProblemError("expected the problem's definition (written by snakeopt solve), found none",
                           path=where, key="definition")
    names = [fit] if fit is not None else (list(sol.frames[0].fits) if sol.frames else [])
    if fit is not None and not (sol.frames and fit in sol.frames[0].fits):
        raise ProblemError(f"expected frames with the {fit!r} fit (snakeopt solve writes them), found none",
                           path=where, key="frames")
    if max_links is not None and fit is not None and sol.frames[0].fits[fit].q.size > max_links:
        from .arm import too_many_links

        raise ProblemError(too_many_links(sol.frames[0].fits[fit].q.size), path=where, key=f"frames[0].fits.{fit}.q")
    for k, f in enumerate(sol.frames):
        for name in names:  # the reader has checked that every frame has the same fits
            r = f.fits[name]
            if np.shape(r.joints) != (r.q.size + 1, 2):
                raise ProblemError(f"expected the {r.q.size + 1} joint positions of the fit, found "
                                   f"{'none' if np.size(r.joints) == 0 else np.shape(r.joints)}",
                                   path=where, key=f"frames[{k}].fits.{name}.joints")
            if rates and r.qdot is None:
                raise ProblemError("expected the fit's joint rates (snakeopt solve writes them), found none",
                                   path=where, key=f"frames[{k}].fits.{name}.qdot")
    return sol.definition, sol, where


def _not_the_input(out, where):
    if os.path.exists(out) and os.path.exists(where) and os.path.samefile(out, where):
        raise ProblemError("expected a file other than the solution it reads, found the same file", path=out)


def export_command(args):
    """``snakeopt export``: the arm as URDF, the scene as MJCF, the plan as a trajectory JSON.

    Everything is checked and every text made before the first file is written."""
    from .arm import MJCF_MAX_LINKS, SPEED_RANGE, joint_range, mjcf, trajectory, urdf
    from .fitting import beyond_limit

    wanted = [(args.urdf, ".urdf"), (args.mjcf, ".xml"), (args.trajectory, ".json")]
    if not any(w for w, _ in wanted):
        raise ProblemError("expected at least one of --urdf FILE, --mjcf FILE, --trajectory FILE")
    lo, hi = SPEED_RANGE
    if not (math.isfinite(args.speed) and lo <= args.speed <= hi):
        raise ProblemError(f"--speed: expected a number in [{lo:g}, {hi:g}] (length units per second), "
                           f"found {args.speed:g}")
    need_fit = bool(args.mjcf or args.trajectory)
    pb, sol, where = _fitted_solution(args.solution, args.fit if need_fit else None, rates=bool(args.trajectory),
                                      max_links=MJCF_MAX_LINKS if args.mjcf else None)
    for out, ext in wanted:
        if out is not None:
            if out and not out.endswith(ext):
                raise ProblemError(f"expected a file ending in {ext}, found {os.path.splitext(out)[1] or 'no extension'!r}",
                                   path=out)
            _check_writable(out)
            _not_the_input(out, where)
    fitted = bool(sol.frames) and args.fit in sol.frames[0].fits
    if fitted and need_fit:
        # a robot's controller refuses angles beyond its joints' range: the fit must hold the limit
        lim = joint_range(pb)
        for k, f in enumerate(sol.frames):
            r = f.fits[args.fit]
            if beyond_limit(r.max_joint, lim):
                hint = " (the constrained fit holds it: --fit constrained)" if pb.joint_limit is not None else ""
                raise ProblemError(f"expected joint angles within the joint limit {lim:.6g}, found {r.max_joint:.6g}"
                                   f"{hint}", path=where, key=f"frames[{k}].fits.{args.fit}.q")
    texts = []
    if args.urdf:
        texts.append((args.urdf, urdf(pb, solution=sol if fitted else None, fit=args.fit, speed=args.speed)))
    if args.mjcf:
        texts.append((args.mjcf, mjcf(pb, solution=sol, fit=args.fit, speed=args.speed)))
    if args.trajectory:
        texts.append((args.trajectory, json.dumps(trajectory(sol, args.fit, args.speed), indent=1, allow_nan=False) + "\n"))
    for out, text in texts:
        write_atomic(out, text)
    return [out for out, _ in texts]


def verify_command(args):
    """``snakeopt verify``: replay the plan in MuJoCo; returns (exit code, lines or JSON text)."""
    from .arm import MJCF_MAX_LINKS
    from .verify import verify

    pb, sol, _ = _fitted_solution(args.solution, args.fit, max_links=MJCF_MAX_LINKS)
    v = verify(pb, sol, fit=args.fit)
    if args.json:
        d = {k: getattr(v, k) for k in ("frames", "links", "fit", "kinematics_error", "obstacle_error", "wall_error",
                                        "kinematics_tol", "obstacle_tol", "wall_tol", "calls", "seconds")}
        d = {k: (None if isinstance(x, float) and math.isnan(x) else x) for k, x in d.items()}
        d |= {"contacts": list(v.contacts), "collides": list(v.collides), "missed": list(v.missed), "ok": v.ok}
        return (0 if v.ok else 1), json.dumps(d, indent=1)
    return (0 if v.ok else 1), "\n".join(v.lines() + ["agrees" if v.ok else "DISAGREES"])


def view(path, output=None, fit="nonlinear"):
    """``snakeopt view``: write the browser viewer of a ``solution.json`` (default: ``viewer.html``
    beside it). Returns the path written."""
    from .viewer import write_viewer

    pb, sol, where = _fitted_solution(path)
    if output is None:
        output = os.path.join(os.path.dirname(os.path.abspath(where)), "viewer.html")
    if output and not output.endswith((".html", ".htm")):
        raise ProblemError(f"expected an output file ending in .html, found {os.path.splitext(output)[1] or 'no extension'!r}",
                           path=output)
    _check_writable(output)
    write_viewer(output, pb, sol, fit=fit)
    return output


def synthesize_command(args):
    """``snakeopt synthesize``: tunnels for an obstacle field, written as an ordinary problem file."""
    from .export import write_problem

    _check_writable(args.output)  # before the synthesis (loading a field synthesizes it)
    pb = load_problem(args.file)
    if pb.synthesis is None:
        raise ProblemError("has [[tunnels]] already; synthesize takes a field file with [synthesis] and [goal]",
                           path=args.file)
    write_problem(args.output, pb, note=f"(tunnels synthesized by snakeopt from {os.path.basename(args.file)})")
    rep = pb.synthesis
    if args.json:
        print(json.dumps({"file": args.output, "tunnels": len(pb.tunnels), "route_length": rep["route_length"],
                          "depth": list(pb.schedule.depth), "seconds": rep["seconds"],
                          "lengths": [t.length for t in pb.tunnels]}, indent=1))
    else:
        print(f"{args.file}: route of length {rep['route_length']:.4f} in {1e3 * rep['seconds']:.1f} ms, "
              f"{len(pb.tunnels)} tunnel(s) of length {', '.join(f'{t.length:.4f}' for t in pb.tunnels)}; "
              f"depth {pb.schedule.depth[0]:.4f} -> {_end(pb, '.4f')}")
        print(f"wrote {args.output}")
    return 0


def _progress(quiet, total, desc):
    """(step(k, n), close()): a progress bar on a terminal; every step also honours a pending Ctrl-C."""
    if quiet:
        return (lambda k, n: interrupt.check()), (lambda: None)
    from tqdm import tqdm

    # disable=None: a bar only on a terminal, so logs and pipes see nothing but results and errors
    bar = tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=False, dynamic_ncols=True, disable=None)

    def step(k, n):
        if bar.total != n:  # phases before and after the schedule's frames
            bar.total = n
            bar.refresh()
        bar.update(1)
        interrupt.check()

    return step, bar.close


def _with_overrides(pb, changes, args):
    """``pb`` with the command line's overrides, validated by the file's rules; a rule the
    overrides break says which options were given."""
    try:
        return validate_problem(pb.with_options(**changes))
    except ProblemError as exc:
        given = [f"--{k} {getattr(args, k)}" for k in ("links", "steps") if k in changes]
        given += ["--out-and-back"] if "returns" in changes else []
        raise ProblemError(f"{exc} (with {' '.join(given)})") from None


def solve_command(args):
    """``snakeopt solve``: plan, certify, add velocities and fits, write every output file (a spatial
    file: :func:`snakeopt.commands3.solve_spatial_command`)."""
    from .commands3 import is_spatial_solve, solve_spatial_command
    from .planner import Planner

    if is_spatial_solve(args):
        return solve_spatial_command(args)

    pb = load_problem(args.file)
    changes = {}
    if args.links is not None:
        if args.links < 1:
            raise ProblemError(f"--links: expected an integer >= 1, found {args.links}")
        changes["links"] = check_limit("links", args.links, "--links")
        if pb.start is not None and pb.start.kind == "joints" and args.links != len(pb.start.values):
            raise ProblemError(f"--links: expected {len(pb.start.values)} links, one per angle of the [start] joints "
                               f"of {pb.source}, found {args.links}")
    if args.steps is not None:
        if args.steps < 1:  # 1 only for a point depth range: the file's rule, checked below
            raise ProblemError(f"--steps: expected an integer >= 1, found {args.steps}")
        changes["steps"] = check_limit("steps", args.steps, "--steps")
    if getattr(args, "out_and_back", False):
        changes["returns"] = True
    if changes:  # the products of the limits (links x steps) and the rules for the new values
        pb = _with_overrides(pb, changes, args)
    folder = OutputFolder(args.out if args.out is not None else default_folder(pb.name),
                          force=getattr(args, "force", False))
    # the folder is checked and locked before the plan: a second run into it fails at once, and
    # a folder that may not be written is refused before minutes of work
    with folder:
        t0 = time.perf_counter()
        step, close = _progress(args.quiet or args.json, None if pb.start or pb.schedule.returns else pb.schedule.steps,
                                f"planning {pb.name}")
        sol = Planner(pb, solver=args.solver).plan(progress=step)
        close()
        if not sol.success:
            raise PlanningError(sol.message)
        sol, extras = _enrich(pb, sol, args)
        if not (args.quiet or args.json) and sys.stderr.isatty():
            print(f"writing pictures{'' if args.no_gif else ' and the animation'} ...", file=sys.stderr)
        files = write_outputs(pb, sol, folder, fit=args.fit, gif=not args.no_gif, extras=extras)
    summary = _summary(pb, sol, files, folder.shown, time.perf_counter() - t0, args.fit)
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print(_summary_text(summary))
    return 0


def _enrich(pb, sol, args):
    """Velocities (eqs 13-18) and fits (eqs 28-33) for every frame, with progress bars."""
    from .fitting import fit_solution
    from .velocity import add_velocities

    quiet = args.quiet or args.json
    step, close = _progress(quiet, len(sol.frames), "velocities")
    sol = add_velocities(pb, sol, solver=args.solver, progress=step)
    close()
    step, close = _progress(quiet, len(sol.frames), f"fitting {pb.links} links")
    sol, table = fit_solution(pb, sol, links=pb.links, progress=step)
    close()
    return sol, {"fit_table": table}


def write_outputs(pb, sol, out, fit="nonlinear", gif=True, extras=None, force=False):
    """Write every output into the folder ``out`` (a path or an :class:`~snakeopt.outdir.OutputFolder`)
    as a unit: staged beside it, swapped in by rename (see :mod:`snakeopt.outdir`). Returns the paths."""
    folder = out if isinstance(out, OutputFolder) else OutputFolder(out, force=force)
    if folder.stage is not None:  # entered (and locked) by the caller
        return _stage_and_commit(pb, sol, folder, fit, gif)
    with folder:
        return _stage_and_commit(pb, sol, folder, fit, gif)


def _stage_and_commit(pb, sol, folder, fit, gif):
    return commit_staged(folder, lambda stage: _write_files(pb, sol, stage, fit, gif))


def commit_staged(folder, write):
    """``write(stage)`` (the names it wrote) into an entered :class:`~snakeopt.outdir.OutputFolder`'s
    stage, then the swap by rename; returns the paths. Ctrl-C while writing leaves the old folder."""
    files = write(folder.stage)
    interrupt.check()  # Ctrl-C while writing: the old folder stays as it was
    paths = folder.commit(files)
    interrupt.note_committed(folder.shown)
    return paths


def _write_files(pb, sol, stage, fit, gif):
    from .plotting import plot_arm, plot_field, plot_fit_errors, plot_maneuver, save_figure

    plt = _mpl()
    files = []
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    plot_field(pb, ax=ax)
    ax.set_title(f"{pb.name}: obstacles and tunnels", parse_math=False)  # names are plain text
    save_figure(fig, os.path.join(stage, "obstacles.png"))
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    plot_maneuver(pb, sol, ax=ax)
    save_figure(fig, os.path.join(stage, "maneuver.png"))
    files += ["obstacles.png", "maneuver.png"]
    if sol.frames and sol.frames[0].fits:
        fig, ax = plt.subplots(figsize=(6.5, 6.5))
        plot_arm(pb, sol, fit=fit, ax=ax)
        save_figure(fig, os.path.join(stage, "discrete.png"))
        table = {name: [f.fits[name].G for f in sol.frames] for name in sol.frames[0].fits}
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_fit_errors(table, ax=ax)
        ax.set_title(f"{pb.name}: fitting error per frame, {pb.links} links", parse_math=False)
        save_figure(fig, os.path.join(stage, "fitting.png"))
        from .export import write_joints_csv

        write_joints_csv(os.path.join(stage, "joints.csv"), sol, fit)
        files += ["discrete.png", "fitting.png", "joints.csv"]
    if gif:
        from .animation import animate

        made = animate(pb, sol, os.path.join(stage, "maneuver.gif"), fit=fit)
        files += [os.path.basename(m) for m in made]
    from .viewer import write_viewer

    write_viewer(os.path.join(stage, "viewer.html"), pb, sol, fit=fit)
    files.append("viewer.html")
    sol.to_json(os.path.join(stage, "solution.json"))
    files.append("solution.json")
    return files


def _summary(pb, sol, files, out, seconds, fit):
    from .fitting import beyond_limit

    frames = sol.frames
    d = {"problem": pb.name, "success": sol.success, "steps": len(frames),
         "max_residual": sol.max_residual, "min_clearance": sol.min_clearance,
         "max_interior_deviation": max(f.certificate["interior_deviation"] for f in frames),
         "steps_with_active_constraints": sum(1 for f in frames if any(a["obstacles"] + a["curvature"] for a in f.active)),
         "seconds_per_step": float(np.mean([f.seconds for f in frames])), "seconds_total": seconds,
         "out": out, "files": files,
         "phases": {p: sum(1 for f in frames if f.phase == p) for p in PHASES}}
    if frames and frames[0].fits:
        d["fits"] = {name: {"max_G": max(f.fits[name].G for f in frames),
                            "max_error": max(f.fits[name].max_error for f in frames),
                            "min_clearance": min(f.fits[name].clearance for f in frames),
                            "collisions": sum(bool(f.fits[name].collides) for f in frames),
                            "max_joint": max(f.fits[name].max_joint for f in frames),
                            "over_joint_limit": sum(beyond_limit(f.fits[name].max_joint, pb.joint_limit)
                                                    for f in frames)}
                     for name in frames[0].fits}
        d["joint_limit"] = pb.joint_limit
        d["fit"] = fit
    return d


def _summary_text(d):
    ph = d.get("phases", {})
    parts = ", ".join(f"{ph[p]} {p}" for p in PHASES if ph.get(p))
    lines = [f"{d['problem']}: {d['steps']} steps solved and certified" + (f" ({parts})" if ph.get("approach") or ph.get("return") else ""),
             f"  largest residual (eqs 11-12)  {d['max_residual']:.2e}",
             f"  smallest clearance            {d['min_clearance']:.4f}",
             f"  steps with active constraints {d['steps_with_active_constraints']} of {d['steps']}",
             f"  interior deviation            {d['max_interior_deviation']:.2e}",
             f"  time per step                 {1e3 * d['seconds_per_step']:.2f} ms  (total {d['seconds_total']:.1f} s)"]
    if "fits" in d:
        lines.append(f"  {'fit':<12} {'max G':>10} {'max error':>10} {'min clear':>10} {'collisions':>10}")
        for name, r in d["fits"].items():
            lines.append(f"  {name:<12} {r['max_G']:>10.3e} {r['max_error']:>10.3e} {r['min_clearance']:>10.4f} "
                         f"{r['collisions']:>10d}")
        if d.get("joint_limit") is not None:
            lines.append(f"  joint limit {d['joint_limit']:.4g} rad: " + ", ".join(
                f"{name} max |q| {r['max_joint']:.4f} ({r['over_joint_limit']} over)" for name, r in d["fits"].items()))
    lines.append(f"  files in {d['out']}/: " + ", ".join(os.path.basename(f) for f in d["files"]))
    return "\n".join(lines)


def fit_command(args):
    """``snakeopt fit``: fit every frame with every method and print the comparison table (a spatial
    file: :func:`snakeopt.commands3.fit_spatial_command`)."""
    from .commands3 import fit_spatial_command, is_spatial_solve
    from .fitting import fit_solution
    from .planner import Planner
    from .report import compare_table

    if is_spatial_solve(args):
        return fit_spatial_command(args)
    pb = load_problem(args.file)
    if args.links is not None:
        if args.links < 1:
            raise ProblemError(f"--links: expected an integer >= 1, found {args.links}")
        pb = _with_overrides(pb, {"links": check_limit("links", args.links, "--links")}, args)
    if args.plot:
        OutputFolder(args.plot, force=getattr(args, "force", False)).preflight()
    sol = Planner(pb).plan()
    if not sol.success:
        raise PlanningError(sol.message)
    sol, table = fit_solution(pb, sol, links=pb.links)
    if args.json:
        print(json.dumps(table, indent=1))
    elif args.compare or not args.plot:
        print(compare_table(table, pb))
    if args.plot:
        from .plotting import plot_arm

        def arm(plt):
            fig, ax = plt.subplots(figsize=(6.5, 6.5))
            plot_arm(pb, sol, fit="nonlinear", ax=ax)
            return fig

        write_fit_pictures(args, sol, table, arm)
    return 0


def write_fit_pictures(args, sol, table, arm):
    """``snakeopt fit --plot DIR`` (in the plane and in space): discrete.png (``arm(plt)``'s figure)
    and fitting.png (G per frame of every fit and the seed) into DIR, as a unit."""
    from .plotting import plot_fit_errors, save_figure

    folder = OutputFolder(args.plot, force=getattr(args, "force", False))
    with folder:
        plt = _mpl()
        save_figure(arm(plt), os.path.join(folder.stage, "discrete.png"))
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_fit_errors({m: [f.fits[m].G for f in sol.frames] for m in sol.frames[0].fits} | {
            "seed": table["per_frame"]["seed_G"]}, ax=ax)
        save_figure(fig, os.path.join(folder.stage, "fitting.png"))
        interrupt.check()
        folder.commit(["discrete.png", "fitting.png"])
    if not args.json:
        print(f"wrote {args.plot}/discrete.png and {args.plot}/fitting.png")


def sweep_command(args):
    """``snakeopt sweep``: run a sweep's cases (or the min-links study) on Dask, then write its report."""
    from . import cluster, study, sweep
    from .outdir import SweepFolder

    most = 4 * (os.cpu_count() or 1)  # each local worker holds its own NLPs (a few hundred MB)
    if args.workers is not None and not 0 <= args.workers <= most:
        raise ProblemError(f"--workers: expected an integer in [0, {most}] (local processes, at most 4 per core; "
                           f"--scheduler for more), found {args.workers}")
    if args.study is None:
        if len(args.files) != 1:
            raise ProblemError(f"expected one sweep file, found {len(args.files)} arguments (--study min-links takes "
                               "problem files)")
        sw = sweep.load_sweep(args.files[0])
        func, blank, columns, table = study.run_case, study.blank_row, study.COLUMNS, "results.csv"
    else:
        sw = sweep.problem_sweep(args.files, name="min-links", grid={"fit": [args.fit]}, folder=os.getcwd(),
                                 source="--study min-links")
        func, blank, columns = study.min_links, study.blank_min_links_row, study.MIN_LINKS_COLUMNS
        table = "min_links.csv"
    if args.out == "":
        raise ProblemError("--out: expected a folder name, found ''")
    if args.scheduler is not None:  # before the output folder is made: a bad address leaves nothing
        cluster.connect(args.scheduler).close()
    elif args.workers != 0:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ProblemError(cluster.NO_DASK) from None
    out = args.out if args.out is not None else default_folder("sweep-" + sw.name)  # "a/b", "a b": two folders
    total = len(sw)
    quiet = args.quiet or args.json
    with SweepFolder(out) as folder:
        meta_path = folder.file("sweep.json")
        meta = {"format": "snakeopt-sweep-1", "name": sw.name, "source": sw.source, "study": args.study or "cases",
                "version": sweep.version(), "cases": total, "complete": False}
        if os.path.isfile(meta_path):
            try:
                with open(meta_path, encoding="utf-8") as fh:
                    old = json.load(fh)
            except (OSError, ValueError):
                old = {}
            if isinstance(old, dict) and old.get("study", "cases") != meta["study"]:
                raise ProblemError(f"the output folder holds a sweep of another kind ({old.get('study')!r}); "
                                   "choose another --out", path=out)
        keys = set()
        with cluster.ResultsTable(folder.file(table), columns) as results:
            done = results.open()  # a damaged or foreign table is refused before anything is changed
            write_atomic(meta_path, json.dumps(meta, indent=1) + "\n")
            for name in ("summary.md", "success_vs_links.png", "time_per_case.png", "fit_G.png"):
                if os.path.isfile(folder.file(name)):  # an earlier run's report must not outlive this run's start
                    os.unlink(folder.file(name))
            bar = None
            if not quiet:
                from tqdm import tqdm

                bar = tqdm(total=total, desc=f"sweep {sw.name}", unit="case", file=sys.stderr, leave=False,
                           dynamic_ncols=True, disable=None)
            failed = [0]

            def cases():
                for c in sw.cases():
                    keys.add(c.key)
                    if c.key in done and bar is not None:
                        bar.update(1)
                    yield c

            def progress(row):
                failed[0] += not row.get("success")
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(failed=failed[0], refresh=False)

            try:
                info = cluster.run_cases(cases(), func, results.append, blank, workers=args.workers,
                                         scheduler=args.scheduler, skip=done, progress=progress)
            finally:
                if bar is not None:
                    bar.close()
        everything = cluster.ResultsTable.read(folder.file(table))
        rows = list({r["key"]: r for r in everything if r["key"] in keys}.values())
        complete = {r["key"] for r in rows} >= keys
        info.update(source=sw.source, version=meta["version"],
                    other_rows=len({r["key"] for r in everything} - keys))
        del everything
        _sweep_report(folder, sw, args.study, rows, len(keys), info)
        meta.update(complete=complete, cases=len(keys), done=len(rows),
                    solved=sum(bool(r.get("success")) for r in rows), last_run=info)
        write_atomic(meta_path, json.dumps(meta, indent=1) + "\n")
    summary = {"sweep": sw.name, "out": out, "cases": len(keys), "done": len(rows), "ran": info["ran"],
               "skipped": info["skipped"], "solved": meta["solved"], "complete": complete,
               "seconds": info["seconds"], "workers": info["workers"], "table": os.path.join(out, table)}
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print(f"{sw.name}: {len(rows)} of {len(keys)} cases done ({info['ran']} now, {info['skipped']} from "
              f"earlier runs), {meta['solved']} solved; {info['ran']} cases in {info['seconds']:.1f} s on "
              f"{info['workers']} workers\n  files in {out}/: {table}, summary.md, sweep.json"
              + ("" if args.study else ", success_vs_links.png, time_per_case.png, fit_G.png"))
    return 0


def _sweep_report(folder, sw, study, rows, total, info):
    from .plotting import plot_sweep_fits, plot_sweep_success, plot_sweep_times, save_figure
    from .report import min_links_markdown, summary_markdown

    if study == "min-links":
        write_atomic(folder.file("summary.md"), min_links_markdown(rows, total))
        return
    write_atomic(folder.file("summary.md"), summary_markdown(sw.name, rows, total, info))
    plt = _mpl()
    for name, draw, size in (("success_vs_links.png", plot_sweep_success, (7, 4.5)),
                             ("time_per_case.png", plot_sweep_times, (7, 4)),
                             ("fit_G.png", plot_sweep_fits, (5.5, 5.5))):
        fig, ax = plt.subplots(figsize=size)
        draw(rows, ax=ax)
        ax.set_title(f"sweep {sw.name}: {len(rows)} cases", parse_math=False)
        save_figure(fig, folder.file(name))

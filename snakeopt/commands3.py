"""``snakeopt solve`` on a spatial problem file: plan, certify, write the spatial outputs.

The files (into the output folder, as a unit, like the planar command's): ``solution.json``
(format ``snakeopt.solution3/1``, :mod:`snakeopt.solution3`), ``obstacles.png`` (the tube and the
obstacles), ``maneuver.png`` (backbones coloured by depth), ``maneuver.gif`` and ``maneuver.mp4``
(the 3D animation in the fixed view, :func:`snakeopt.animation.render_spatial_frames`). Every frame
gets its velocity (:func:`snakeopt.velocity3.add_velocities3`; a frame it does not cover keeps none,
and the summary names it). With
``--links N`` the discrete arm of N universal joints is fitted to every frame by every method
(:func:`snakeopt.fitting3.fit_solution3`; ``fits`` in solution.json) and the folder also holds
``discrete.png`` (the ``--fit`` arm in 3D), ``fitting.png`` (G per frame and method) and
``joints.csv`` (two angles and two rates per joint, :func:`snakeopt.export.joints_csv`); the
animation draws that arm too. The viewer is planar only.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from .errors import ProblemError
from .outdir import OutputFolder, default_folder
from .problem import check_limit
from .solution import _num

__all__ = ["solve_spatial_command", "fit_spatial_command", "write_spatial_outputs", "spatial_summary",
           "spatial_summary_text", "is_spatial_solve"]

#: The options of ``snakeopt solve`` a spatial problem does not take (the planar planner's solvers and
#: return leg), with the value that means "not given".
_REFUSED = {"out_and_back": False, "solver": None}


def solve_spatial_command(args):
    """``snakeopt solve FILE`` where FILE is spatial (:func:`snakeopt.problem3.is_spatial_file`).

    A failed solve raises :class:`~snakeopt.errors.PlanningError` (the CLI's exit 3) naming the step,
    the depth and the segment; no folder is made or changed.
    """
    from dataclasses import replace

    from .commands import _progress
    from .planner3 import solve_spatial
    from .problem3 import load_spatial_problem

    for key, unset in _REFUSED.items():
        value = getattr(args, key, unset)
        if value != unset:
            flag = "--" + key.replace("_", "-")
            raise ProblemError(f"{flag}: expected no {flag} for a spatial problem (the other solvers and the way back "
                               f"out are planar only so far), found {flag}"
                               + ("" if value is True else f" {value}"), path=args.file)
    links = getattr(args, "links", None)
    fit = getattr(args, "fit", "nonlinear")
    if links is not None:
        if links < 1:
            raise ProblemError(f"--links: expected an integer >= 1, found {links}", path=args.file)
        check_limit("links", links, "--links")
    elif fit != "nonlinear":
        raise ProblemError(f"--fit: expected --links N with --fit for a spatial problem (the file has no "
                           f"manipulator.links), found --fit {fit} alone", path=args.file)
    pb = load_spatial_problem(args.file)
    if args.steps is not None:
        one = pb.depth[0] == pb.depth[1]
        if args.steps < 1 or (args.steps == 1) != one:
            shown = list(pb.depth) if pb.depth[1] is not None else f'[{pb.depth[0]!r}, "end"]'
            raise ProblemError(f"--steps: expected {'1 (the file has one depth)' if one else 'an integer >= 2'} for "
                               f"schedule.depth {shown}, found {args.steps}", path=args.file)
        pb = replace(pb, steps=check_limit("steps", args.steps, "--steps"))
    if links is not None:
        _check_link_frames(links, pb, args.file)
    folder = OutputFolder(args.out if args.out is not None else default_folder(pb.name),
                          force=getattr(args, "force", False))
    quiet = args.quiet or args.json
    with folder:
        t0 = time.perf_counter()
        step, close = _progress(quiet, pb.steps, f"planning {pb.name}")
        try:
            tell = not quiet and sys.stderr.isatty()
            try:
                sol = solve_spatial(pb, progress=step, note=(lambda m: print(f"building {m} ...", file=sys.stderr))
                                    if tell else None)
            except ProblemError as exc:  # a rule only the path can check (a goal before its end)
                raise ProblemError(str(exc), path=args.file) from None
        finally:
            close()
        from .velocity3 import add_velocities3

        skipped = []
        step, close = _progress(quiet, len(sol.frames), "velocities")
        try:
            sol = add_velocities3(pb, sol, progress=step, strict=False, skipped=skipped)
        finally:
            close()
        if links is not None:
            from .fitting3 import fit_solution3

            step, close = _progress(quiet, len(sol.frames), f"fitting {links} links")
            try:
                sol = fit_solution3(pb, sol, links, progress=step)[0]
            finally:
                close()
        if not quiet and sys.stderr.isatty():
            print(f"writing pictures{'' if args.no_gif else ' and the animation'} ...", file=sys.stderr)
        files = write_spatial_outputs(pb, sol, folder, gif=not args.no_gif, fit=fit)
    summary = spatial_summary(pb, sol, files, folder.shown, time.perf_counter() - t0, fit, skipped)
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print(spatial_summary_text(summary))
    return 0


def _check_link_frames(links, pb, path):
    """--links x the plan's frames within :data:`snakeopt.fitting3.MAX_LINK_FRAMES3` (before planning)."""
    from .fitting3 import MAX_LINK_FRAMES3

    if links * pb.steps > MAX_LINK_FRAMES3:
        raise ProblemError(f"--links: expected at most {MAX_LINK_FRAMES3 // pb.steps} links for {pb.steps} steps "
                           f"(links x steps <= {MAX_LINK_FRAMES3}: the size of solution.json), found {links}", path=path)


def fit_spatial_command(args):
    """``snakeopt fit FILE --links N`` where FILE is spatial: plan, fit every frame by every method
    (:func:`snakeopt.fitting3.fit_solution3`) and print the comparison table (``--json``: the table
    as JSON); ``--plot DIR`` draws discrete.png (the nonlinear fit in 3D) and fitting.png."""
    from .commands import _progress, write_fit_pictures
    from .fitting3 import fit_solution3
    from .planner3 import solve_spatial
    from .plotting3 import VIEW, plot_spatial_arm
    from .problem3 import load_spatial_problem
    from .report import compare_table

    if args.links is None:
        raise ProblemError("--links: expected --links N for a spatial problem (the file has no manipulator.links), "
                           "found none", path=args.file)
    if args.links < 1:
        raise ProblemError(f"--links: expected an integer >= 1, found {args.links}", path=args.file)
    links = check_limit("links", args.links, "--links")
    pb = load_spatial_problem(args.file)
    _check_link_frames(links, pb, args.file)
    if args.plot:
        OutputFolder(args.plot, force=getattr(args, "force", False)).preflight()
    quiet = args.json
    step, close = _progress(quiet, pb.steps, f"planning {pb.name}")
    try:
        sol = solve_spatial(pb, progress=step)
    except ProblemError as exc:  # a rule only the path can check (a goal before its end)
        raise ProblemError(str(exc), path=args.file) from None
    finally:
        close()
    step, close = _progress(quiet, len(sol.frames), f"fitting {links} links")
    try:
        sol, table = fit_solution3(pb, sol, links, progress=step)
    finally:
        close()
    if args.json:
        print(json.dumps(table, indent=1))
    elif args.compare or not args.plot:
        print(compare_table(table, pb))
    if args.plot:
        def arm(plt):
            fig = plt.figure(figsize=(7, 6.5))
            ax = fig.add_subplot(projection="3d")
            ax.view_init(*VIEW)
            plot_spatial_arm(pb, sol, fit="nonlinear", ax=ax)
            return fig

        write_fit_pictures(args, sol, table, arm)
    return 0


def write_spatial_outputs(pb, sol, out, gif=True, force=False, fit="nonlinear"):
    """Write the spatial outputs into ``out`` (a path or an entered
    :class:`~snakeopt.outdir.OutputFolder`) as a unit. Returns the paths. Where the frames have fits,
    ``fit`` is the one drawn and written to joints.csv."""
    folder = out if isinstance(out, OutputFolder) else OutputFolder(out, force=force)
    if folder.stage is None:
        with folder:
            return write_spatial_outputs(pb, sol, folder, gif, fit=fit)
    from .commands import commit_staged

    return commit_staged(folder, lambda stage: _write_files(pb, sol, stage, gif, fit))


def _write_files(pb, sol, stage, gif, fit="nonlinear"):
    from .commands import _mpl
    from .plotting import save_figure
    from .plotting3 import VIEW, equal_limits, plot_spatial_field, plot_spatial_maneuver, scene_points

    plt = _mpl()
    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.view_init(*VIEW)
    plot_spatial_field(pb, ax=ax)
    equal_limits(ax, [scene_points(pb)])
    ax.scatter(*pb.base_point, color="k", s=18, label="base")
    ax.set_title(f"{pb.name}: obstacles and tunnel{'s' if len(pb.tunnels) > 1 else ''}", parse_math=False)  # names are plain text
    save_figure(fig, os.path.join(stage, "obstacles.png"))
    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.view_init(*VIEW)
    plot_spatial_maneuver(pb, sol.frames, ax=ax)
    save_figure(fig, os.path.join(stage, "maneuver.png"))
    files = ["obstacles.png", "maneuver.png"]
    if sol.frames and sol.frames[0].fits:
        from .export import write_joints_csv
        from .plotting import plot_fit_errors
        from .plotting3 import plot_spatial_arm

        fig = plt.figure(figsize=(7, 6.5))
        ax = fig.add_subplot(projection="3d")
        ax.view_init(*VIEW)
        plot_spatial_arm(pb, sol, fit=fit, ax=ax)
        save_figure(fig, os.path.join(stage, "discrete.png"))
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_fit_errors({name: [f.fits[name].G for f in sol.frames] for name in sol.frames[0].fits}, ax=ax)
        ax.set_title(f"{pb.name}: fitting error per frame, {len(sol.frames[0].fits[fit].q)} links", parse_math=False)
        save_figure(fig, os.path.join(stage, "fitting.png"))
        write_joints_csv(os.path.join(stage, "joints.csv"), sol, fit)
        files += ["discrete.png", "fitting.png", "joints.csv"]
    if gif:
        from .animation import animate

        made = animate(pb, sol, os.path.join(stage, "maneuver.gif"), fit=fit)
        files += [os.path.basename(m) for m in made]
    sol.to_json(os.path.join(stage, "solution.json"))
    files.append("solution.json")
    return files


def spatial_summary(pb, sol, files, out, seconds, fit="nonlinear", skipped=()) -> dict:
    """The JSON summary of a spatial solve (``snakeopt solve --json``); with fits, ``fits`` (per method
    its largest G and error, smallest clearance, collisions, largest joint angle) and ``fit``;
    ``frames_without_velocity``: the frames whose velocity is not covered (``skipped``: (k, reason),
    :func:`snakeopt.velocity3.add_velocities3`), each with its reason."""
    certs = [f.certificate for f in sol.frames]
    d = {"problem": pb.name, "dimension": 3, "success": sol.success, "steps": len(sol.frames),
         "max_residual": sol.max_residual,
         "min_clearance": _num(sol.min_clearance),  # null: no obstacles
         "min_wall_clearance": min(c.wall_clearance for c in certs),
         "max_interior_deviation": max(c.interior_offset for c in certs),
         "max_kappa": max(c.max_kappa for c in certs), "max_curvature": pb.max_curvature, "margin": pb.margin,
         "steps_with_active_constraints": sum(1 for f in sol.frames if f.active),
         # frames whose certified clearance is at the margin (1e-6): rows that hold, or an interior
         # on a connector the planner built against the obstacle
         "steps_at_margin": sum(1 for c in certs if c.clearance <= pb.margin + 1e-6),
         # how near the free tip came to the goal in the last frame (null: no goal)
         "goal_distance": None if pb.goal is None else
         float(np.linalg.norm(sol.frames[-1].curve.end_pose()[1] - pb.goal)),
         "seconds_per_step": sum(f.seconds for f in sol.frames) / max(len(sol.frames), 1),
         "seconds_total": seconds, "out": out, "files": files,
         "frames_without_velocity": [{"frame": k, "reason": why} for k, why in skipped]}
    frames = sol.frames
    if frames and frames[0].fits:
        d["links"] = len(frames[0].fits[fit].q)
        d["fits"] = {name: {"max_G": max(f.fits[name].G for f in frames),
                            "max_error": max(f.fits[name].max_error for f in frames),
                            "min_clearance": _num(min(f.fits[name].clearance for f in frames)),
                            "collisions": sum(bool(f.fits[name].collides) for f in frames),
                            "max_joint": max(f.fits[name].max_joint for f in frames)}
                     for name in frames[0].fits}
        d["fit"] = fit
    return d


def spatial_summary_text(d) -> str:
    clear = "no obstacles" if d["min_clearance"] is None else f"{d['min_clearance']:.4f}"
    return "\n".join([
        f"{d['problem']}: {d['steps']} steps solved and certified (spatial)",
        f"  largest residual (end position, tangent) {d['max_residual']:.2e}",
        f"  smallest clearance from obstacles        {clear}  (margin {d['margin']:.4g})",
        f"  smallest clearance from the tube wall    {d['min_wall_clearance']:.4f}",
        f"  steps with active obstacle constraints   {d['steps_with_active_constraints']} of {d['steps']}"
        f"  ({d['steps_at_margin']} at the margin)",
        f"  interior deviation                       {d['max_interior_deviation']:.2e}",
        f"  largest |kappa|                          {d['max_kappa']:.4g}  (bound {d['max_curvature']:.4g})",
        *([] if d.get("goal_distance") is None else
          [f"  the tip's distance from the goal (last)  {d['goal_distance']:.4f}"]),
        f"  time per step                            {1e3 * d['seconds_per_step']:.1f} ms  "
        f"(total {d['seconds_total']:.1f} s)",
        *([] if not d.get("frames_without_velocity") else
          [f"  velocities in {d['steps'] - len(d['frames_without_velocity'])} of {d['steps']} frames; not covered: "
           f"frame {d['frames_without_velocity'][0]['frame']} ({d['frames_without_velocity'][0]['reason']})"
           + (f" and {len(d['frames_without_velocity']) - 1} more (--json lists them)"
              if len(d["frames_without_velocity"]) > 1 else "")]),
        *_fit_lines(d),
        f"  files in {d['out']}/: " + ", ".join(os.path.basename(f) for f in d["files"])])


def _fit_lines(d):
    if "fits" not in d:
        return []
    lines = [f"  the arm of {d['links']} universal joints (collisions: a link within the margin of a wall or an "
             f"obstacle)", f"  {'fit':<12} {'max G':>10} {'max error':>10} {'min clear':>10} {'collisions':>10}"]
    for name, r in d["fits"].items():
        clear = "inf" if r["min_clearance"] is None else f"{r['min_clearance']:.4f}"
        lines.append(f"  {name:<12} {r['max_G']:>10.3e} {r['max_error']:>10.3e} {clear:>10} {r['collisions']:>10d}")
    return lines


def is_spatial_solve(args) -> bool:
    """Whether ``snakeopt solve`` was given a spatial problem file."""
    from .problem3 import is_spatial_file

    return args.file is not None and is_spatial_file(args.file)


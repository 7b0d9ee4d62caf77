"""``snakeopt solve`` on a spatial problem file: plan, certify, write the spatial outputs.

The files (into the output folder, as a unit, like the planar command's): ``solution.json``
(format ``snakeopt.solution3/1``, :mod:`snakeopt.solution3`), ``obstacles.png`` (the tube and the
obstacles), ``maneuver.png`` (backbones coloured by depth), ``maneuver.gif`` and ``maneuver.mp4``
(the 3D animation in the fixed view, :func:`snakeopt.animation.render_spatial_frames`). The discrete
arm (``--links``, ``--fit``, joints.csv, the viewer) is issue 16's and is refused in one line.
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

__all__ = ["solve_spatial_command", "write_spatial_outputs", "spatial_summary", "spatial_summary_text",
           "is_spatial_solve"]

#: The options of ``snakeopt solve`` a spatial problem does not take yet (the discrete arm and the
#: planar planner's solvers and return leg), with the value that means "not given".
_REFUSED = {"links": None, "out_and_back": False, "solver": None, "fit": "nonlinear"}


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
            raise ProblemError(f"{flag}: expected no {flag} for a spatial problem (the discrete arm, the other solvers "
                               f"and the way back out are planar only so far), found {flag}"
                               + ("" if value is True else f" {value}"), path=args.file)
    pb = load_spatial_problem(args.file)
    if args.steps is not None:
        one = pb.depth[0] == pb.depth[1]
        if args.steps < 1 or (args.steps == 1) != one:
            shown = list(pb.depth) if pb.depth[1] is not None else f'[{pb.depth[0]!r}, "end"]'
            raise ProblemError(f"--steps: expected {'1 (the file has one depth)' if one else 'an integer >= 2'} for "
                               f"schedule.depth {shown}, found {args.steps}", path=args.file)
        pb = replace(pb, steps=check_limit("steps", args.steps, "--steps"))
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
        if not quiet and sys.stderr.isatty():
            print(f"writing pictures{'' if args.no_gif else ' and the animation'} ...", file=sys.stderr)
        files = write_spatial_outputs(pb, sol, folder, gif=not args.no_gif)
    summary = spatial_summary(pb, sol, files, folder.shown, time.perf_counter() - t0)
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        print(spatial_summary_text(summary))
    return 0


def write_spatial_outputs(pb, sol, out, gif=True, force=False):
    """Write the spatial outputs into ``out`` (a path or an entered
    :class:`~snakeopt.outdir.OutputFolder`) as a unit. Returns the paths."""
    folder = out if isinstance(out, OutputFolder) else OutputFolder(out, force=force)
    if folder.stage is None:
        with folder:
            return write_spatial_outputs(pb, sol, folder, gif)
    from .commands import commit_staged

    return commit_staged(folder, lambda stage: _write_files(pb, sol, stage, gif))


def _write_files(pb, sol, stage, gif):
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
    if gif:
        from .animation import animate

        made = animate(pb, sol, os.path.join(stage, "maneuver.gif"))
        files += [os.path.basename(m) for m in made]
    sol.to_json(os.path.join(stage, "solution.json"))
    files.append("solution.json")
    return files


def spatial_summary(pb, sol, files, out, seconds) -> dict:
    """The JSON summary of a spatial solve (``snakeopt solve --json``)."""
    certs = [f.certificate for f in sol.frames]
    return {"problem": pb.name, "dimension": 3, "success": sol.success, "steps": len(sol.frames),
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
            "seconds_total": seconds, "out": out, "files": files}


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
        f"  files in {d['out']}/: " + ", ".join(os.path.basename(f) for f in d["files"])])


def is_spatial_solve(args) -> bool:
    """Whether ``snakeopt solve`` was given a spatial problem file."""
    from .problem3 import is_spatial_file

    return args.file is not None and is_spatial_file(args.file)


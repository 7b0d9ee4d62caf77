"""One case of a study: load, plan, certify and fit it, and its row (the numbers of a sweep).

:func:`run_case` returns the row of a :class:`snakeopt.sweep.Case`, a dict of :data:`COLUMNS`; it
never raises for a failing case (the row says what failed, ``stage`` where). :func:`min_links` is the
built-in study of the fewest links whose fit keeps every frame clear. The sweep file and its cases
are :mod:`snakeopt.sweep`; running many cases is :mod:`snakeopt.cluster`.

The row
-------
``success`` is true when the plan is solved and every frame certified (the fits may still collide:
``collisions_<method>`` counts those frames). Follow-the-leader figures, as the field reports them:
``tip_error`` is the largest distance, over the frames, between the tip of the fitted arm (the
case's fit: ``nonlinear`` unless ``fit`` picks another) and the planned backbone's tip;
``ftl_deviation_pct`` is the mean distance of the inserted arm's joints (those whose arc length lies
on the tip's path, past the first entrance) from that path, over all frames, as a percentage of the
manipulator length (the shape deviation of the 2026 sampling-based follow-the-leader planner).
``peak_rss_mb`` is the case's peak resident memory (the process's high-water mark, reset at the
case's start where Linux allows it).
"""

from __future__ import annotations

import collections
import math
import time
import tomllib

import numpy as np

from .errors import ProblemError
from .sweep import GRID_KEYS, Case, apply_overrides

__all__ = ["run_case", "blank_row", "follow_the_leader", "min_links", "blank_min_links_row", "COLUMNS",
           "MIN_LINKS_COLUMNS", "PLAN_CACHE_SIZE"]

#: The columns of a row, in the order of ``results.csv``.
COLUMNS = ("key", "problem", "seed", "obstacles", "links", "modes", "count", "solver", "fit", "width_scale",
           "steps", "success", "stage", "message", "seconds", "plan_seconds", "plan_reused", "fit_seconds", "frames",
           "max_residual", "min_clearance", "steps_active", "tip_error", "ftl_deviation_pct", "peak_rss_mb") + \
    tuple(f"{k}_{m}" for m in ("linear", "iterated", "nonlinear", "constrained")
          for k in ("max_G", "collisions", "collision_frames"))



def _reset_peak_memory():
    try:  # Linux >= 4.0: "5" resets the peak resident set size (VmHWM) to the current one
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def _peak_memory_mb():
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def blank_row(case):
    """The row of a case before it runs (its key, label and overrides; every figure empty)."""
    row = dict.fromkeys(COLUMNS)
    row.update(key=case.key, problem=case.problem, seed=case.seed, obstacles=case.obstacles, success=False,
               stage="", message="")
    row.update(dict(case.overrides))
    return row


def run_case(case: Case) -> dict:
    """Load, plan, certify and fit one case; its row (a dict of :data:`COLUMNS`). Never raises for
    the case's own failure: ``stage`` is where it stopped: ``load``, ``plan``, ``fit`` or ``done`` and ``message``
    its one-line message (a KeyboardInterrupt still propagates)."""
    from .errors import PlanningError, SnakeoptError

    row = blank_row(case)
    _reset_peak_memory()
    t0 = time.perf_counter()
    row["stage"] = "load"
    try:
        pb = _load_case(case)
        row.update(links=pb.links, modes=pb.exterior.modes, count=pb.exterior.count, solver=pb.exterior.solver,
                   steps=pb.schedule.steps)
        _plan_and_fit(pb, case, row)  # sets the stage to plan, then fit
        row["stage"] = "done"
        row["success"] = True
    except (ProblemError, PlanningError, SnakeoptError) as exc:
        row["message"] = _one_line(exc)
    except MemoryError:
        row["message"] = "out of memory"
    except Exception as exc:  # a case's failure is a row, never a crashed sweep (the type says: a bug)
        row["message"] = _one_line(f"internal error {type(exc).__name__}: {exc}")
    row["seconds"] = time.perf_counter() - t0
    row["peak_rss_mb"] = _peak_memory_mb()
    return row


def _one_line(exc):
    s = " ".join(str(exc).split())
    return s if len(s) <= 500 else s[:497] + "..."


def _load_case(case):
    from .problem import problem_from_dict

    try:
        data = tomllib.loads(case.text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"malformed TOML: {exc}", path=case.problem) from None
    except (RecursionError, ValueError) as exc:  # nesting too deep, an integer of thousands of digits
        from .problem import parse_problem

        parse_problem(case.text, source=case.problem)  # its one-line message of what is wrong
        raise ProblemError(f"malformed TOML ({type(exc).__name__})", path=case.problem) from None
    return problem_from_dict(apply_overrides(data, case.overrides), source=case.problem)


def _plan_and_fit(pb, case, row):
    from .errors import PlanningError
    from .fitting import METHODS, fit_solution

    fit = dict(case.overrides).get("fit", "all")
    methods = METHODS if fit == "all" else (fit,)
    row["stage"] = "plan"
    planner, sol, row["plan_seconds"], row["plan_reused"] = _plan(pb, case)
    row["frames"] = len(sol.frames)
    done = [f for f in sol.frames if f.certificate.ok]
    if done:
        row["max_residual"] = max(f.residual for f in done)
        row["min_clearance"] = min(f.clearance for f in done)
        row["steps_active"] = sum(1 for f in done if any(a["obstacles"] + a["curvature"] for a in f.active))
    if not sol.success:
        raise PlanningError(sol.message)
    row["stage"] = "fit"
    t = time.perf_counter()
    sol, _ = fit_solution(pb, sol, links=pb.links, methods=methods)
    row["fit_seconds"] = time.perf_counter() - t
    for m in methods:
        bad = [f.index for f in sol.frames if f.fits[m].collides]
        row[f"max_G_{m}"] = max(f.fits[m].G for f in sol.frames)
        row[f"collisions_{m}"] = len(bad)
        row[f"collision_frames_{m}"] = " ".join(map(str, bad[:20])) + (" ..." if len(bad) > 20 else "")
    primary = "nonlinear" if "nonlinear" in methods else methods[0]
    row["tip_error"], row["ftl_deviation_pct"] = follow_the_leader(pb, planner, sol, primary)


#: Plans kept per process (the latest): the cases of a grid over ``links`` or ``fit`` share one plan,
#: which does not depend on them, and the sweep's driver sends them to the same worker.
PLAN_CACHE_SIZE = 4
_PLANS = collections.OrderedDict()


def _plan(pb, case):
    """(planner, solution, seconds the plan took, whether it was reused) for a case's problem."""
    from .planner import Planner

    key = case.digest(set(GRID_KEYS) - {"links", "fit"})  # the plan depends on everything but these
    if key in _PLANS:
        _PLANS.move_to_end(key)
        return _PLANS[key] + (True,)
    t = time.perf_counter()
    planner = Planner(pb)
    sol = planner.plan()
    _PLANS[key] = (planner, sol, time.perf_counter() - t)
    while len(_PLANS) > PLAN_CACHE_SIZE:
        _PLANS.popitem(last=False)
    return _PLANS[key] + (False,)


def follow_the_leader(problem, planner, solution, method="nonlinear"):
    """(tip error, mean deviation of the inserted arm from the tip's path in % of the length).

    The tip's path is the chain of tunnels and connectors (the planner's legs) from the first
    entrance; a joint of the fitted arm at arc length u is inserted when L - d <= u <= L - d + P
    (d the frame's depth, P the path's length). Distances are exact point-to-polyline distances to
    the path sampled finely enough that its chords' sagitta is below about 1e-8 L.
    """
    import shapely

    from .curve import Curve

    L = problem.length
    legs = planner.legs
    pieces = tuple(p for leg in legs for p in leg.pieces)
    P = planner.path_end
    curve = Curve(pieces, origin=legs[0].entry[0], heading=legs[0].entry[1])
    # chords of the path no longer than 1e-3 L and short enough that their sagitta kappa h^2 / 8 is
    # at most 1e-8 L, kappa the largest of 2001 samples of the path's curvature times 1.1 (an
    # estimate, not a bound, for the connectors' modal curvature; exact for lines and arcs)
    kmax = float(np.max(np.abs(curve.kappa(np.linspace(0.0, P, 2001))))) * 1.1
    h = min(1e-3 * L, math.sqrt(8e-8 * L / kmax) if kmax > 0 else math.inf)
    path = shapely.LineString(curve.position(np.linspace(0.0, P, max(2, int(math.ceil(P / h)) + 1))))
    tip_error, dev = 0.0, []
    for f in solution.frames:
        r = f.fits[method]
        J = np.asarray(r.joints)
        tip_error = max(tip_error, float(np.hypot(*(J[-1] - np.array([f.x1[-1], f.x2[-1]])))))
        u = np.linspace(0.0, L, len(J))
        sb = L - f.depth
        inside = (u >= sb - 1e-12 * L) & (u <= sb + P + 1e-12 * L)
        if inside.any():
            dev.append(shapely.distance(shapely.points(J[inside]), path))
    if not dev:  # no joint on the path in any frame: no deviation to speak of
        return tip_error, None
    return tip_error, 100.0 * float(np.mean(np.concatenate(dev))) / L


# -- the min-links study ----------------------------------------------------------------------

#: Columns of a min-links row.
MIN_LINKS_COLUMNS = ("key", "problem", "fit", "success", "message", "min_links", "checked", "seconds",
                     "plan_seconds", "frames", "peak_rss_mb")


def blank_min_links_row(case):
    """The min-links row of a case before it runs."""
    fit = dict(case.overrides).get("fit", "nonlinear")
    row = dict.fromkeys(MIN_LINKS_COLUMNS)
    row.update(key=case.key, problem=case.problem, fit="nonlinear" if fit == "all" else fit, success=False,
               message="")
    return row


def min_links(case: Case, cap: int = 200) -> dict:
    """The fewest links whose fit (the case's ``fit``, default nonlinear) keeps every frame clear.

    The plan does not depend on the links, so it is made once; the fit is tried at 1, 2,
    4, 8, ... links until one keeps every frame clear (at most ``cap``), then the count is bisected between
    the last that collided and the first that did not. ``checked`` lists every count tried, with
    ``+`` (clear) or ``-`` (collides), so the result can be read as what it is: the fewest clear
    count under the assumption that more links never collide where fewer do, with the count below
    it seen to collide.
    """
    from .errors import PlanningError, SnakeoptError
    from .fitting import fit_solution
    from .planner import Planner

    row = blank_min_links_row(case)
    fit = row["fit"]
    _reset_peak_memory()
    t0 = time.perf_counter()
    try:
        pb = _load_case(case)
        t = time.perf_counter()
        sol = Planner(pb).plan()
        row["plan_seconds"] = time.perf_counter() - t
        row["frames"] = len(sol.frames)
        if not sol.success:
            raise PlanningError(sol.message)
        seen = {}

        def clear(n):
            if n not in seen:
                s, _ = fit_solution(pb, sol, links=n, methods=(fit,))
                seen[n] = not any(f.fits[fit].collides for f in s.frames)
            return seen[n]

        lo, hi = 0, 1  # lo: seen to collide (0: none yet), hi: the count tried next, then the first clear one
        while not clear(hi):
            lo = hi
            if hi >= cap:
                break
            hi = min(2 * hi, cap)
        if seen[hi]:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if clear(mid):
                    hi = mid
                else:
                    lo = mid
            row["min_links"] = hi
            row["success"] = True
        else:
            row["message"] = f"every fit up to {cap} links collides"
        row["checked"] = " ".join(f"{n}{'+' if ok else '-'}" for n, ok in sorted(seen.items()))
    except (ProblemError, PlanningError, SnakeoptError) as exc:
        row["message"] = _one_line(exc)
    except MemoryError:
        row["message"] = "out of memory"
    except Exception as exc:  # as in run_case: a row, the type saying it is a bug
        row["message"] = _one_line(f"internal error {type(exc).__name__}: {exc}")
    row["seconds"] = time.perf_counter() - t0
    row["peak_rss_mb"] = _peak_memory_mb()
    return row

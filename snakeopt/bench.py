"""``snakeopt bench``: speed measured in one run, printed as a table.

Rows: one warm exterior solve (IPOPT and sqpmethod), the whole paper_fig5 maneuver at 200 steps
(bare plan and with certification), the same 200 frames from the closed form (eqs 23, 24, 27: the
lower limit), the predictor's saving, discrete fitting against the number of links.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time

import numpy as np

from .curve import ArcPiece, Curve, ModalPiece
from .modes import J0_FIRST_ZERO, inverse_j0, mode_family
from .planner import Planner
from .problem import load_problem

__all__ = ["run_bench", "bench_command", "machine"]


def machine() -> str:
    """One line describing this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import casadi

    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
            f"casadi {casadi.__version__}")


def _closed_form_frames(pb, depths, samples):
    """The paper's example from eqs 23, 24 and 27 alone: no solver, the same composition and samples."""
    t = pb.tunnels[0]
    h = float(np.hypot(*(t.entrance - pb.base_position)))
    fam = mode_family("paper")
    s = np.linspace(0.0, pb.length, samples)
    out = []
    for d in depths:
        s1 = pb.length - d
        a = 2 * math.pi / s1 * inverse_j0(h / s1, J0_FIRST_ZERO)  # eq 23
        pieces = [ModalPiece(fam, (a,), s1)]  # eq 24
        left = d
        for l, k in t.pieces:  # eq 25
            if left <= 0:
                break
            pieces.append(ArcPiece(min(l, left), k))
            left -= l
        c = Curve(tuple(pieces), origin=pb.base_position, heading=pb.base_heading)
        out.append((c.position(s), c.theta(s)))  # eq 27 and eq 3
    return out


def _time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return ts


def run_bench(quick=False):
    """Measure everything; returns a list of rows (dicts) and the machine line."""
    rows = []
    rep = 1 if quick else 3
    base = load_problem().with_options(steps=200)
    depths = base.schedule.depths()
    closed = _time(lambda: _closed_form_frames(base, depths, 201), rep)
    t_closed = min(closed)
    rows.append({"what": "paper_fig5, 200 frames from the closed form (eqs 23-27)", "median_ms": 1e3 * t_closed,
                 "max_ms": 1e3 * max(closed), "target": "lower limit", "ratio": 1.0})
    for solver, targets in (("ipopt", (1.0, 0.3, 30)), ("sqpmethod", (0.15, None, 5))):
        for modes, count in (("paper", 1), ("fourier", 6)):
            pb = base.with_options(modes=modes, count=count)
            solves, plans = [], []
            for r in range(rep):
                pl = Planner(pb, solver=solver, certify=False)
                pl.nlp("base")
                nlp = pl.nlp("base")
                calls = []
                orig = nlp.solve

                def timed(*a, _o=orig, _c=calls, **k):
                    res = _o(*a, **k)
                    _c.append(res.seconds)
                    return res

                nlp.solve = timed
                t0 = time.perf_counter()
                sol = pl.plan()
                plans.append(time.perf_counter() - t0)
                solves += calls[1:]  # warm solves only
                nlp.solve = orig
                assert sol.success, sol.message
            med = 1e3 * float(np.median(solves))
            rows.append({"what": f"one warm exterior solve, {solver}, modes={modes}", "median_ms": med,
                         "max_ms": 1e3 * float(np.max(solves)),
                         "target": f"<= {targets[0]} ms" if modes == "paper" else "", "ratio": None})
            t_plan = min(plans)
            rows.append({"what": f"paper_fig5, 200 steps, {solver}, modes={modes} (plan)", "median_ms": 1e3 * t_plan,
                         "max_ms": 1e3 * max(plans),
                         "target": (f"<= {targets[1] * 1e3:g} ms, ratio <= {targets[2]}" if targets[1] else
                                    f"ratio <= {targets[2]}") if modes == "paper" else "",
                         "ratio": t_plan / t_closed})
    pl = Planner(base, certify=True)
    t0 = time.perf_counter()
    sol = pl.plan()
    rows.append({"what": "paper_fig5, 200 steps, ipopt, plan + certification", "median_ms": 1e3 * (time.perf_counter() - t0),
                 "max_ms": None, "target": "", "ratio": (time.perf_counter() - t0) / t_closed})
    rows += _extra_rows(quick)
    return rows, machine()


def _extra_rows(quick):
    """Rows contributed by the velocity and fitting modules."""
    out = []
    try:
        from .velocity import bench_rows as vrows
    except ImportError:  # pragma: no cover
        vrows = None
    if vrows is not None:
        out += vrows(quick)
    try:
        from .fitting import bench_rows as frows
    except ImportError:  # pragma: no cover
        frows = None
    if frows is not None:
        out += frows(quick)
    return out


def format_table(rows, mach):
    w = max(len(r["what"]) for r in rows)
    lines = [f"machine: {mach}", f"{'benchmark':<{w}}  {'median ms':>10}  {'max ms':>9}  {'ratio':>7}  target",
             "-" * (w + 48)]
    for r in rows:
        mx = "" if r.get("max_ms") is None else f"{r['max_ms']:.3f}"
        ratio = "" if r.get("ratio") is None else f"{r['ratio']:.1f}"
        lines.append(f"{r['what']:<{w}}  {r['median_ms']:>10.3f}  {mx:>9}  {ratio:>7}  {r.get('target', '')}")
    return "\n".join(lines)


def bench_command(args):
    rows, mach = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps({"machine": mach, "rows": rows}, indent=1))
    else:
        print(format_table(rows, mach))
    return 0

"""``snakeopt bench``: speed measured in one run, printed as a table.

Rows: one warm exterior solve (IPOPT and sqpmethod), the whole paper_fig5 maneuver at 200 steps
(bare plan and with certification), the same 200 frames from the closed form (eqs 23, 24, 27: the
lower limit), a maneuver whose obstacle constraints bind against the same maneuver with the
obstacles removed (its ratio), the predictor's saving, discrete fitting against the number of
links. Times are medians of the repeats.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time

import numpy as np

from .errors import ProblemError
from .paper import closed_form_frames, closed_form_samples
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


def _time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return ts


def _link_counts(text):
    """``--links 5,10,20``: link counts in [1, LIMITS['links']], or a ProblemError."""
    from .problem import LIMITS

    try:
        ns = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ProblemError(f"--links: expected comma-separated integers, found {text!r}") from None
    bad = [n for n in ns if not 1 <= n <= LIMITS["links"]]
    if bad:
        raise ProblemError(f"--links: expected link counts in [1, {LIMITS['links']}], found {bad[0]}")
    return ns


def run_bench(quick=False):
    """Measure everything; returns a list of rows (dicts) and the machine line."""
    rows = []
    rep = 1 if quick else 3
    base = load_problem().with_options(steps=200)
    depths = base.schedule.depths()
    closed = _time(lambda: [closed_form_samples(base, d, 201) for d in depths], rep)
    t_closed = float(np.median(closed))
    rows.append({"what": "paper_fig5, 200 frames of eq 27 evaluated directly in numpy (eqs 23-27)",
                 "median_ms": 1e3 * t_closed, "max_ms": 1e3 * max(closed), "target": "lower limit", "ratio": 1.0})
    curves = _time(lambda: closed_form_frames(base, depths, 201), rep)
    rows.append({"what": "paper_fig5, the same 200 frames through snakeopt's curve objects",
                 "median_ms": 1e3 * float(np.median(curves)), "max_ms": 1e3 * max(curves), "target": "",
                 "ratio": float(np.median(curves)) / t_closed})
    rows += _floor_rows(rep)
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
            t_plan = float(np.median(plans))
            rows.append({"what": f"paper_fig5, 200 steps, {solver}, modes={modes} (plan)", "median_ms": 1e3 * t_plan,
                         "max_ms": 1e3 * max(plans),
                         "target": (f"<= {targets[1] * 1e3:g} ms, ratio <= {targets[2]}" if targets[1] else
                                    f"ratio <= {targets[2]}") if modes == "paper" else "",
                         "ratio": t_plan / t_closed})
    for solver, target in (("ipopt", 12), ("sqpmethod", 5)):
        certified = _time(lambda: Planner(base, solver=solver, certify=True).plan(), rep)
        rows.append({"what": f"paper_fig5, 200 steps, {solver}, plan + certification",
                     "median_ms": 1e3 * float(np.median(certified)), "max_ms": 1e3 * max(certified),
                     "target": f"ratio <= {target}", "ratio": float(np.median(certified)) / t_closed})
    rows += _certification_rows(base, rep)
    rows += _field_rows(rep)
    rows += _binding_rows(rep)
    rows += _spatial_rows(rep)
    rows += _extra_rows(quick)
    rows += _synthesis_rows(quick)
    return rows, machine()


def _floor_rows(rep):
    """IPOPT's own floor: one call of a trivial one-variable NLP (min (x - p)^2), warm, as the
    planner calls its NLPs (the same options: no output, tolerance 1e-12)."""
    import casadi as ca

    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
    solver = ca.nlpsol("floor", "ipopt", {"x": x, "p": p, "f": (x - p) ** 2}, opts)
    solver(x0=0.0, p=1.0)
    calls = _time(lambda: [solver(x0=0.5, p=1.0 + 1e-3 * k) for k in range(200)], rep)
    t = float(np.median(calls)) / 200
    return [{"what": "IPOPT's floor: one call of a one-variable NLP (x200 = a plan's solves)", "median_ms": 200e3 * t,
             "max_ms": 1e3 * max(calls), "target": "", "ratio": None}]


def _certification_rows(base, rep):
    """Certification alone: certify_frame over the 200 frames of paper_fig5 (planned once, uncertified)."""
    from .certify import certify_frame

    pl = Planner(base, certify=False)
    sol = pl.plan()
    frames = sol.frames

    def certify_all():
        prev = None
        for f in frames:
            certify_frame(pl, f, prev)
            prev = f

    ts = _time(certify_all, rep)
    per = float(np.median(ts)) / len(frames)
    return [{"what": f"certification of one frame, paper_fig5 (median of {len(frames)}-frame runs / {len(frames)})",
             "median_ms": 1e3 * per, "max_ms": 1e3 * max(ts) / len(frames), "target": "<= 0.2 ms", "ratio": None}]


def _field_rows(rep):
    """field_random_50 loaded, planned and certified (in this process, and from a fresh interpreter
    with its imports); a frame of a two-tunnel problem against a paper frame, plan + certification."""
    import subprocess
    import sys

    def field():
        sol = Planner(load_problem("field_random_50")).plan()
        assert sol.success, sol.message

    field()  # the process-wide NLP cache holds this structure from here on
    inproc = _time(field, rep)
    code = "import snakeopt; s = snakeopt.solve(snakeopt.load_problem('field_random_50')); assert s.success"
    fresh = []
    for _ in range(rep):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        fresh.append(time.perf_counter() - t0)
    rows = [{"what": "field_random_50: load, plan and certify, in this process", "median_ms": 1e3 * float(np.median(inproc)),
             "max_ms": 1e3 * max(inproc), "target": "<= 500 ms", "ratio": None},
            {"what": "field_random_50: the same from a fresh python -c (imports, NLP builds)",
             "median_ms": 1e3 * float(np.median(fresh)), "max_ms": 1e3 * max(fresh), "target": "<= 1500 ms", "ratio": None}]
    per = {}
    for name in ("paper_fig5", "multi_tunnel"):
        pb = load_problem(name)
        Planner(pb).plan()
        ts = _time(lambda: Planner(pb).plan(), rep)
        per[name] = float(np.median(ts)) / pb.schedule.steps
    rows.append({"what": "a frame of multi_tunnel (two tunnels), plan + certification, against a paper_fig5 frame",
                 "median_ms": 1e3 * per["multi_tunnel"], "max_ms": None, "target": "ratio <= 2",
                 "ratio": per["multi_tunnel"] / per["paper_fig5"]})
    return rows


def _binding_rows(rep):
    """Active constraints against none: bind_pinch (obstacle constraints active in most frames)
    planned and certified, and the same maneuver with the obstacles removed."""
    from dataclasses import replace

    pb = load_problem("bind_pinch")
    free = replace(pb, obstacles=())
    Planner(free).plan()  # untimed: builds the NLPs both runs share (the first would pay for them)
    rows, times = [], {}
    for label, prob in (("with its obstacles", pb), ("obstacles removed", free)):
        ts, active = [], 0
        for _ in range(rep):
            t0 = time.perf_counter()
            sol = Planner(prob).plan()
            ts.append(time.perf_counter() - t0)
            assert sol.success, sol.message
            active = sum(1 for f in sol.frames if any(a["obstacles"] + a["curvature"] for a in f.active))
        times[label] = float(np.median(ts))
        rows.append({"what": f"bind_pinch, 100 steps, plan + certification, {label} ({active} steps active)",
                     "median_ms": 1e3 * times[label], "max_ms": 1e3 * max(ts),
                     "target": "ratio <= 3" if label == "with its obstacles" else "", "ratio": None})
    rows[0]["ratio"] = times["with its obstacles"] / times["obstacles removed"]
    return rows


def _certified_steps(frames, certify):
    """Each warm frame's solve and certificate in seconds, shape (len(frames) - 1, 2): the frames
    planned without their certificates, each then certified (``certify(frame, previous)``) on the clock."""
    out = []
    for prev, f in zip(frames, frames[1:]):
        t0 = time.perf_counter()
        certify(f, prev)
        out.append((f.seconds, time.perf_counter() - t0))
    return np.array(out)


def _spatial_rows(rep):
    """A spatial step against a planar step of the same structure: s_bend (base + tunnel) planned and
    certified in the plane and, embedded in space, by the spatial stepper (median over the warm
    steps of a solve and its certificate, and of each alone), and a helical tunnel's spatial steps."""
    from .certify import certify_frame
    from .exterior3 import SpatialExteriorNLP
    from .planner3 import SpatialProblem, certify3, embed_problem, plan3
    from .tunnel3 import SpatialTunnel, helix, line

    pb = load_problem("s_bend").with_options(steps=40, depth=(0.1, 0.55))
    sp = embed_problem(pb)
    nlp = SpatialExteriorNLP(sp.family)  # untimed, as the planar planner's NLPs are built before its plan
    Planner(pb).plan()
    planar, spatial = [], []
    for _ in range(rep):
        pl = Planner(pb, certify=False)
        planar.append(_certified_steps(pl.plan().frames, lambda f, prev: certify_frame(pl, f, prev)))
        spatial.append(_certified_steps(plan3(sp, nlp, certify=False), lambda f, prev: certify3(sp, f, prev)))
    tunnel = SpatialTunnel([0.05, 0.1, 0.45], [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                           (line(0.05), helix(0.35, 8.0, 6.0, 0.5), line(0.05)))
    hp = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tunnel, (), sp.family, 0.01, 40, (0.0, 0.4))
    helical = [_certified_steps(plan3(hp, nlp, certify=False), lambda f, prev: certify3(hp, f, prev))
               for _ in range(rep)]
    from .problem3 import load_spatial_problem

    pipe = load_spatial_problem(_spatial_file("pipe_elbows"))
    t0 = time.perf_counter()
    pf = plan3(pipe, nlp)
    t_pipe = time.perf_counter() - t0

    def med(runs, col=None):
        # the median of every run's warm steps together (col 0: the solve, 1: the certificate)
        return 1e3 * float(np.median(np.concatenate([r.sum(axis=1) if col is None else r[:, col] for r in runs])))

    def most(runs):
        return 1e3 * max(float(np.max(r.sum(axis=1))) for r in runs)

    rows = []
    for what, col in (("solve + certificate", None), ("solve", 0), ("certificate", 1)):
        p_ms, s_ms = med(planar, col), med(spatial, col)
        rows.append({"what": f"s_bend, a warm planar step ({what}), median of {39 * rep}", "median_ms": p_ms,
                     "max_ms": most(planar) if col is None else None, "target": "", "ratio": None})
        rows.append({"what": f"s_bend in space (kappa2 held at 0), a warm spatial step ({what}), median of {39 * rep}",
                     "median_ms": s_ms, "max_ms": most(spatial) if col is None else None,
                     "target": "ratio <= 3" if col is None else "", "ratio": s_ms / p_ms})
    rows.append({"what": f"a helical tunnel, a warm spatial step (solve + certificate), median of {39 * rep}",
                 "median_ms": med(helical), "max_ms": most(helical), "target": "", "ratio": None})
    rows.append({"what": f"pipe_elbows, {len(pf)} steps, plan + certification ({sum(1 for f in pf if f.active)} steps active)",
                 "median_ms": 1e3 * t_pipe, "max_ms": None, "target": "<= 1000 ms", "ratio": None})
    return rows


def _spatial_file(name):
    """A spatial library problem: problems/spatial/NAME.toml of the checkout (the package does not ship them yet)."""
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "problems" / "spatial" / f"{name}.toml"
    if not path.is_file():
        raise ProblemError(f"the spatial rows need problems/spatial/{name}.toml of a checkout", path=str(path))
    return path


def _synthesis_rows(quick):
    """Tunnel synthesis (route + fillets + split) for the field files of the library."""
    import tomllib
    from importlib import resources

    from .problem import _Validator
    from .synthesis import synthesize_tunnels

    rows = []
    for name in ("field_random_10", "field_random_25", "field_random_50", "field_maze"):
        d = tomllib.loads((resources.files("snakeopt") / "data" / f"{name}.toml").read_text())
        v = _Validator(name)
        obs = v.obstacles(d["obstacles"])
        sy = d["synthesis"]
        w = float(sy["width"])
        ts = []
        for _ in range(1 if quick else 5):
            t0 = time.perf_counter()
            synthesize_tunnels(obs, d["base"]["position"], d["goal"]["position"], w, sy.get("margin", 0.1 * w),
                               d["manipulator"].get("max_curvature", math.inf), d["manipulator"].get("length", 1.0))
            ts.append(time.perf_counter() - t0)
        rows.append({"what": f"tunnel synthesis, {name} ({len(obs)} obstacles)", "median_ms": 1e3 * float(np.median(ts)),
                     "max_ms": 1e3 * max(ts), "target": "<= 500 ms" if len(obs) == 50 else "", "ratio": None})
    return rows


def _extra_rows(quick):
    """The predictor's saving (velocity.py's sensitivities) and fitting against the number of links,
    in the plane and in space."""
    return _predictor_rows(quick) + _fitting_rows(quick) + _spatial_fitting_rows(quick)


def _spatial_fitting_rows(quick=False):
    """The universal-joint arm's fits (:mod:`snakeopt.fitting3`) against n on 6 consecutive frames of
    a helical tunnel's insertion: the nonlinear fit warm (its NLP reused from frame to frame, cold on
    the first) and the linearized fit."""
    from .fitting3 import NonlinearFit3, fit_curve
    from .modes import mode_family
    from .planner3 import SpatialProblem, plan3
    from .tunnel3 import SpatialTunnel, helix, line

    tunnel = SpatialTunnel([0.05, 0.1, 0.45], [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                           (line(0.05), helix(0.35, 8.0, 6.0, 0.5), line(0.05)))
    hp = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tunnel, (), mode_family("fourier", 6), 0.01, 6,
                        (0.2, 0.25))
    frames = [f.curve for f in plan3(hp, certify=False)]
    rows = []
    for n in (10, 100, 1000) if quick else (10, 100, 1000, 10000):
        nlp = NonlinearFit3(n)
        cold = fit_curve(frames[0], n, "nonlinear", nlp).seconds
        warm = [fit_curve(c, n, "nonlinear", nlp) for c in frames[1:]]
        lin = [fit_curve(c, n, "linear").seconds for c in frames[1:]]
        ms = 1e3 * float(np.median([w.seconds for w in warm]))
        rows.append({"what": f"spatial nonlinear fit, n = {n}, warm, {np.mean([w.iterations for w in warm]):.1f} "
                             f"iterations (cold {1e3 * cold:.1f} ms)", "median_ms": ms,
                     "max_ms": 1e3 * max(w.seconds for w in warm),
                     "target": "<= 500 ms warm" if n == 10000 else "", "ratio": None})
        rows.append({"what": f"spatial linearized fit (eq 33 in space), n = {n}", "median_ms": 1e3 * float(np.median(lin)),
                     "max_ms": 1e3 * max(lin), "target": "", "ratio": None})
    return rows


def _predictor_rows(quick=False):
    """The predictor's saving: IPOPT iterations and time with a + (da/dd) dd versus a plain warm start."""
    rows = []
    pb = load_problem().with_options(modes="fourier", count=6, steps=200)
    res = {}
    for pred in (False, True):
        pl = Planner(pb, certify=False, predictor=pred)
        pl.nlp("base")
        t0 = time.perf_counter()
        sol = pl.plan()
        res[pred] = (time.perf_counter() - t0, sum(f.iterations for f in sol.frames[1:]) / max(len(sol.frames) - 1, 1))
    for pred, label in ((False, "plain warm start"), (True, "warm start + sensitivity predictor")):
        t, it = res[pred]
        rows.append({"what": f"paper_fig5 fourier, 200 steps, {label}: {it:.2f} IPOPT iterations/step",
                     "median_ms": 1e3 * t, "max_ms": None, "target": "", "ratio": None})
    return rows


def _fitting_rows(quick=False):
    """Nonlinear and linearized fit time against n: cold (first frame) and warm (consecutive frames
    of the paper_fig5 maneuver at 200 steps, each warm-started from the previous frame's fit)."""
    from .fitting import Fitter

    pb = load_problem().with_options(steps=200)
    sol = Planner(pb, certify=False).plan()
    frames = [f.curve for f in sol.frames[100:106]]
    rows = []
    ns = (10, 100, 1000) if quick else (10, 100, 1000, 10000)
    base = pb.base_position
    for n in ns:
        ft = Fitter(n)
        t0 = time.perf_counter()
        ft.fit(frames[0], "nonlinear", base, 0.0)
        cold = time.perf_counter() - t0
        warm, lin, its = [], [], []
        for c in frames[1:]:
            t0 = time.perf_counter()
            r = ft.fit(c, "nonlinear", base, 0.0)
            warm.append(time.perf_counter() - t0)
            its.append(r.iterations)
            t0 = time.perf_counter()
            ft.fit(c, "linear", base, 0.0)
            lin.append(time.perf_counter() - t0)
        target = {1000: "<= 20 ms warm", 10000: "<= 300 ms warm, ratio <= 1.5"}.get(n, "")
        rows.append({"what": f"nonlinear fit, n = {n}, warm, {np.mean(its):.1f} iterations (cold {1e3 * cold:.1f} ms)",
                     "median_ms": 1e3 * float(np.median(warm)), "max_ms": 1e3 * max(warm), "target": target,
                     "ratio": float(np.median(warm)) / float(np.median(lin))})  # against the linearized step
        rows.append({"what": f"linearized fit (eq 33), n = {n}", "median_ms": 1e3 * float(np.median(lin)),
                     "max_ms": 1e3 * max(lin), "target": "", "ratio": None})
    return rows


def format_table(rows, mach):
    w = max(len(r["what"]) for r in rows)
    lines = [f"machine: {mach}", f"{'benchmark':<{w}}  {'median ms':>10}  {'max ms':>9}  {'ratio':>7}  target",
             "-" * (w + 48)]
    for r in rows:
        mx = "" if r.get("max_ms") is None else f"{r['max_ms']:.3f}"
        ratio = "" if r.get("ratio") is None else f"{r['ratio']:.2f}" if r["ratio"] < 10 else f"{r['ratio']:.1f}"
        lines.append(f"{r['what']:<{w}}  {r['median_ms']:>10.3f}  {mx:>9}  {ratio:>7}  {r.get('target', '')}")
    return "\n".join(lines)


#: The problems of ``bench --sweep``: ten library problems (every one that is not a synthesized field).
SWEEP_BENCH = ("paper_fig5", "s_bend", "goal_reach", "bind_pinch", "long_bend", "bind_goal", "bind_kappa",
               "multi_tunnel", "field_gap", "bind_tip_kappa")


def run_sweep_bench(workers=2, progress=None):
    """Two sweeps of 40 cases (:data:`SWEEP_BENCH` at their own steps x four tunnel width scales: 40
    independent plans; x four link counts: ten plans, each shared by its four cases) run one after the other in this process
    (a plain loop of :func:`snakeopt.study.run_case`, the simplest way to the same rows, its NLP and
    plan caches emptied first) and on a fresh Dask LocalCluster of ``workers`` processes. Returns
    the bench rows (one run of each: minutes) and whether every pair of tables agrees (every column
    but timings and memory, 1e-9)."""
    from . import cluster, planner, study, sweep
    from .compare import compare_tables

    rows, same = [], True
    for key, values, what in (("width_scale", (1.0, 0.95, 0.9, 0.85), "independent"),
                              ("links", (5, 8, 10, 20), "plans shared")):
        text = ("problems = [" + ", ".join(f'"{p}"' for p in SWEEP_BENCH) + f"]\n[grid]\n{key} = "
                f"{list(values)}\n")
        cases = list(sweep.parse_sweep(text, source="bench").cases())
        rows_dask, rows_loop = [], []
        t0 = time.perf_counter()
        cluster.run_cases(cases, study.run_case, rows_dask.append, study.blank_row, workers=workers)
        t_dask = time.perf_counter() - t0
        planner._NLP_CACHE.clear()
        study._PLANS.clear()
        t0 = time.perf_counter()
        for c in cases:
            rows_loop.append(study.run_case(c))
        t_loop = time.perf_counter() - t0
        if progress:
            progress(f"{len(cases)} cases ({key} grid): {t_dask:.1f} s on {workers} Dask workers, {t_loop:.1f} s in a loop")
        same = same and not compare_tables(rows_dask, rows_loop, rtol=1e-9, atol=1e-9)
        per = np.array([r["seconds"] for r in rows_loop])
        solved = sum(bool(r["success"]) for r in rows_loop)
        rows += [
            {"what": f"sweep: 40 cases ({what}: {key} {', '.join(map(str, values))}), a plain loop ({solved} solved)",
             "median_ms": 1e3 * t_loop, "max_ms": None, "ratio": None, "target": "one run"},
            {"what": f"sweep: the same 40 cases on a {workers}-worker Dask LocalCluster", "median_ms": 1e3 * t_dask,
             "max_ms": None, "ratio": t_loop / t_dask,
             "target": ">= 1.7x faster on 2 cores (ratio = speed-up)" if key != "links" else "(ratio = speed-up)"},
            {"what": "sweep: one case in the loop, median of 40 (largest in max ms)",
             "median_ms": 1e3 * float(np.median(per)), "max_ms": 1e3 * float(per.max()), "ratio": None, "target": ""},
        ]
    return rows, same


def bench_command(args):
    import sys

    if args.sweep:
        say = None if args.json else (lambda m: print(m, file=sys.stderr))
        rows, same = run_sweep_bench(workers=args.workers if args.workers is not None else 2, progress=say)
        mach = machine()
        if args.json:
            print(json.dumps({"machine": mach, "rows": rows, "same_rows": same}, indent=1))
        else:
            print(format_table(rows, mach))
            print("the two tables agree (every column but timings and memory, 1e-9)" if same else
                  "the two tables DIFFER: the Dask rows are not the loop's")
        return 0 if same else 1
    if args.baselines:
        names = tuple(args.problems.split(",")) if args.problems else None
        # a name with a spatial library file (problems/spatial/NAME.toml) is planned in space
        spatial = _spatial_names(SPATIAL_BASELINES if names is None else names)
        problems = ("paper_fig5", "multi_tunnel") if names is None else tuple(p for p in names if p not in spatial)
        ns = _link_counts(args.links) if args.links else (5, 10, 20, 50)
        ns3 = _link_counts(args.links) if args.links else (10, 20)
        if args.seeds < 1:
            raise ProblemError(f"--seeds: expected an integer >= 1, found {args.seeds}")
        if not (args.cap > 0 and math.isfinite(args.cap)):
            raise ProblemError(f"--cap: expected a finite time > 0 s, found {args.cap:g}")
        say = None if args.json else (lambda m: print(m, file=sys.stderr))
        rows = run_baselines(problems, ns, cap=args.cap, seeds=args.seeds, progress=say) if problems else []
        from .baselines3 import run_baselines3

        rows3 = run_baselines3(spatial, ns3, cap=args.cap, seeds=args.seeds, progress=say) if spatial else []
        mach = machine()
        if args.json:
            print(json.dumps({"machine": mach, "rows": rows, "spatial_rows": rows3}, indent=1))
        else:
            if rows:
                print(format_baselines(rows, mach))
            if rows3:
                print(("\n" if rows else "") + format_baselines3(rows3, None if rows else mach))
        return 0
    rows, mach = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps({"machine": mach, "rows": rows}, indent=1))
    else:
        print(format_table(rows, mach))
    return 0


# -- baselines (bench --baselines) ---------------------------------------------------------------

def run_baselines(problems=("paper_fig5", "multi_tunnel"), ns=(5, 10, 20, 50), cap=10.0, seeds=3,
                  planners=("RRTConnect", "KPIECE1"), progress=None):
    """snakeopt against OMPL and the pseudo-inverse planner on the same arms; returns table rows."""
    from .baselines import ArmChecker, ompl_available, ompl_plan, pseudo_inverse_plan
    from .fitting import fit_solution
    from .problem import load_problem

    rows = []
    have_ompl = ompl_available()
    for name in problems:
        pb = load_problem(name)
        for n in ns:
            t0 = time.perf_counter()
            pl = Planner(pb)
            sol = pl.plan()
            depths = pl.depths()
            sol, table = fit_solution(pb, sol, links=n, methods=("nonlinear",))
            t_snake = time.perf_counter() - t0
            coll = table["methods"]["nonlinear"]["collisions"]
            ok = sol.success and coll == 0
            rows.append({"problem": pb.name, "links": n, "method": "snakeopt (plan + nonlinear fit)", "success": "yes" if ok else "no",
                         "collisions": coll, "seconds": t_snake, "per_frame": t_snake / len(depths), "ratio": 1.0,
                         "note": "" if ok else f"{coll} frames where links cross"})
            checker = ArmChecker(pb, n)
            start = sol.frames[0].fits["nonlinear"].q
            goal = sol.frames[-1].fits["nonlinear"].q
            r = pseudo_inverse_plan(pl, checker, start, depths)
            rows.append({"problem": pb.name, "links": n, "method": "pseudo-inverse follow-the-leader",
                         "success": "yes" if r.success else "no", "collisions": r.collisions, "seconds": r.seconds,
                         "per_frame": r.seconds / max(r.steps, 1), "ratio": r.seconds / t_snake, "note": r.note})
            for planner in planners:
                if not have_ompl:
                    rows.append({"problem": pb.name, "links": n, "method": f"OMPL {planner}", "success": "-",
                                 "collisions": None, "seconds": None, "per_frame": None, "ratio": None,
                                 "note": "OMPL not installed (pip install 'snakeopt[bench]')"})
                    continue
                if checker.collides(start) or checker.collides(goal):
                    rows.append({"problem": pb.name, "links": n, "method": f"OMPL {planner}", "success": "-",
                                 "collisions": None, "seconds": None, "per_frame": None, "ratio": None,
                                 "note": "start or goal arm collides (the fit's links cross a wall)"})
                    continue
                times, wins = [], 0
                for seed in range(seeds):
                    res = ompl_plan(checker, start, goal, planner, cap=cap, seed=seed)
                    times.append(res.seconds)
                    wins += res.success
                    if progress:
                        progress(f"{pb.name} n={n} {planner} seed {seed}: {res.note} in {res.seconds:.1f} s")
                med = float(np.median(times))
                rows.append({"problem": pb.name, "links": n, "method": f"OMPL {planner}",
                             "success": f"{wins}/{seeds}", "collisions": 0, "seconds": med, "per_frame": None,
                             "ratio": med / t_snake,
                             "note": f"median of {seeds} seeds; cap {cap:g} s" + ("" if wins == seeds else
                                                                                   " (timeouts count as the cap: ratio is a lower bound)")})
    return rows


#: The spatial problems of ``bench --baselines`` (problems/spatial/NAME.toml of the checkout).
SPATIAL_BASELINES = ("pipe_elbows", "wing_box")


def _spatial_names(names):
    """The names of ``names`` that are spatial library problems (problems/spatial/NAME.toml of the checkout)."""
    from pathlib import Path

    folder = Path(__file__).resolve().parent.parent / "problems" / "spatial"
    return tuple(p for p in names if (folder / f"{p}.toml").is_file())


def format_baselines3(rows, mach=None):
    """The spatial rows (:func:`snakeopt.baselines3.run_baselines3`) as :func:`format_baselines`'s
    table under a title (and the machine line when ``mach`` is given)."""
    table = format_baselines(rows, mach or "").split("\n", 1)[1]
    title = ("spatial arms (universal joints, 2n angles; OMPL with |alpha|, |beta| <= pi/2; capsules of the "
             "problem's margin against obstacles, tube walls and non-adjacent links):")
    return "\n".join(([f"machine: {mach}"] if mach else []) + [title, table])


def format_baselines(rows, mach):
    lines = [f"machine: {mach}",
             f"{'problem':<13} {'n':>3}  {'method':<33} {'success':>7} {'collide':>7} {'total s':>8} {'per frame ms':>12} {'ratio':>8}  note",
             "-" * 130]
    for r in rows:
        sec = "" if r["seconds"] is None else f"{r['seconds']:.2f}"
        pf = "" if r["per_frame"] is None else f"{1e3 * r['per_frame']:.2f}"
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.1f}"
        col = "" if r["collisions"] is None else str(r["collisions"])
        lines.append(f"{r['problem']:<13} {r['links']:>3}  {r['method']:<33} {r['success']:>7} {col:>7} {sec:>8} {pf:>12} "
                     f"{ratio:>8}  {r['note']}")
    return "\n".join(lines)

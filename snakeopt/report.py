"""Reports as text: the fitting comparison (``snakeopt fit --compare``, :func:`compare_table`) and the
report of a sweep, ``summary.md`` (tables in Markdown) from its rows; pictures are drawn by
:func:`snakeopt.plotting.plot_sweep_success`, :func:`~snakeopt.plotting.plot_sweep_times` and
:func:`~snakeopt.plotting.plot_sweep_fits`.

Everything here reads rows (dicts of :data:`snakeopt.study.COLUMNS`, as
:meth:`snakeopt.cluster.ResultsTable.read` gives them) and returns text: no solving, no files.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

__all__ = ["table_label", "summary_markdown", "min_links_markdown", "clear", "compare_table"]


def table_label(row) -> str:
    """The problem a row counts for in the tables: its name, or ``random (N obstacles)`` for a random field."""
    return f"random ({row['obstacles']} obstacles)" if row.get("obstacles") is not None else str(row["problem"])


def clear(row, method="nonlinear") -> bool:
    """Whether a case is solved and its fit (``method``, else the one made) keeps every frame clear."""
    if not row.get("success"):
        return False
    v = row.get(f"collisions_{method}")
    if v is None:  # the case made another fit only
        made = [row[k] for k in row if k.startswith("collisions_") and row[k] is not None]
        return bool(made) and max(made) == 0
    return v == 0


def _pct(a, b):
    return "-" if b == 0 else f"{100.0 * a / b:.0f} %"


def _f(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def summary_markdown(name, rows, total, info=None) -> str:
    """``summary.md`` of a sweep: what ran, success per problem and per link count, cost, failures.

    Parameters
    ----------
    name : str
        The sweep's name.
    rows : list of dict
        The rows of this sweep's cases.
    total : int
        The sweep's number of cases (rows missing from it are cases not run yet).
    info : dict, optional
        ``workers``, ``seconds`` (wall time of the last run), ``source`` and ``version``.
    """
    info = info or {}
    n = len(rows)
    ok = [r for r in rows if r.get("success")]
    lines = [f"# Sweep {name}", ""]
    state = "complete" if n >= total else f"**incomplete**: {total - n} cases not run yet (run the sweep again to resume)"
    lines += [f"- {n} of {total} cases ({state}); {len(ok)} solved and certified ({_pct(len(ok), n)}), "
              f"{sum(clear(r) for r in rows)} with a fit clear in every frame ({_pct(sum(clear(r) for r in rows), n)})"]
    if info.get("source"):
        lines.append(f"- sweep file `{info['source']}`, snakeopt {info.get('version', '?')}")
    if info.get("other_rows"):
        lines.append(f"- results.csv also holds {info['other_rows']} cases that are not in this sweep (an earlier "
                     "version of the sweep file, or another snakeopt version): kept, not counted here")
    secs = np.array([r["seconds"] for r in rows if r.get("seconds") is not None], dtype=float)
    if secs.size:
        lines.append(f"- time per case: median {np.median(secs):.2f} s, 90th percentile {np.percentile(secs, 90):.2f} s, "
                     f"largest {secs.max():.2f} s; sum {secs.sum():.1f} s")
    if info.get("seconds") and info.get("ran"):
        ran = info["ran"]
        lines.append(f"- last run: {ran} cases in {info['seconds']:.1f} s on {info.get('workers', '?')} workers "
                     f"({ran / info['seconds']:.2f} cases per second)")
    mem = np.array([r["peak_rss_mb"] for r in rows if r.get("peak_rss_mb") is not None], dtype=float)
    if mem.size:
        lines.append(f"- peak memory per case (the worker's resident set): median {np.median(mem):.0f} MB, "
                     f"largest {mem.max():.0f} MB")
    lines += ["", "## Per problem", "",
              "| problem | cases | solved | fit clear | median s | largest residual | smallest clearance | active steps |",
              "|---|---:|---:|---:|---:|---:|---:|---:|"]
    by = defaultdict(list)
    for r in rows:
        by[table_label(r)].append(r)
    for g, rs in by.items():
        sol = [r for r in rs if r.get("success")]
        res = max((r["max_residual"] for r in sol if r.get("max_residual") is not None), default=None)
        cl = min((r["min_clearance"] for r in sol if r.get("min_clearance") is not None), default=None)
        act = sum(r.get("steps_active") or 0 for r in sol)
        t = [r["seconds"] for r in rs if r.get("seconds") is not None]  # none for a case whose worker died
        lines.append(f"| {g} | {len(rs)} | {_pct(len(sol), len(rs))} | {_pct(sum(clear(r) for r in rs), len(rs))} | "
                     f"{_f(float(np.median(t)) if t else None, '.2f')} | {_f(res, '.1e')} | {_f(cl, '.4f')} | {act} |")
    links = sorted({r["links"] for r in rows if r.get("links") is not None})
    if len(links) > 1:
        lines += ["", "## Fit clear in every frame, by links", "",
                  "| problem | " + " | ".join(str(k) for k in links) + " |",
                  "|---|" + "---:|" * len(links)]
        for g, rs in by.items():
            cells = []
            for k in links:
                at = [r for r in rs if r.get("links") == k]
                cells.append(_pct(sum(clear(r) for r in at), len(at)) if at else "")
            lines.append(f"| {g} | " + " | ".join(cells) + " |")
    pairs = [(r["max_G_linear"], r["max_G_nonlinear"]) for r in ok
             if r.get("max_G_linear") is not None and r.get("max_G_nonlinear") is not None]
    ratio = np.array([b / a for a, b in pairs if a > 0])
    if ratio.size:
        lines += ["", "## Linear against nonlinear fitting", "",
                  f"Over {ratio.size} solved cases the nonlinear fit's largest G (eq 32) is a median "
                  f"{np.median(ratio):.3f} of the linearized fit's (eq 33) (smaller is better; range "
                  f"{ratio.min():.3f} to {ratio.max():.3f}); frames where links collide: linear "
                  f"{sum(r.get('collisions_linear') or 0 for r in ok)}, nonlinear "
                  f"{sum(r.get('collisions_nonlinear') or 0 for r in ok)}, constrained "
                  f"{sum(r.get('collisions_constrained') or 0 for r in ok)}."]
    ftl = [r for r in ok if r.get("ftl_deviation_pct") is not None]
    if ftl:
        dev = np.array([r["ftl_deviation_pct"] for r in ftl])
        tip = np.array([r["tip_error"] for r in ftl])
        lines += ["", "## Follow-the-leader figures (the case's fit)", "",
                  f"Mean deviation of the inserted arm from the tip's path: median {np.median(dev):.3f} %, largest "
                  f"{dev.max():.3f} % of the length; tip error (fitted tip to planned tip): median {np.median(tip):.2e}, "
                  f"largest {tip.max():.2e}."]
    bad = [r for r in rows if not r.get("success")]
    if bad:
        lines += ["", f"## Failures ({len(bad)})", "", "| problem | links | stage | message |", "|---|---:|---|---|"]
        for r in bad[:30]:
            msg = str(r.get("message") or "").replace("|", "/")
            lines.append(f"| {r['problem']} | {_f(r.get('links'), 'd')} | {r.get('stage')} | {msg[:160]} |")
        if len(bad) > 30:
            lines.append(f"| ... {len(bad) - 30} more in results.csv | | | |")
    return "\n".join(lines) + "\n"


def min_links_markdown(rows, total) -> str:
    """``summary.md`` of the min-links study: the fewest links per problem, and the counts tried."""
    lines = ["# Study: the fewest links whose fit keeps every frame clear", "",
             f"{len(rows)} of {total} problems done.", "",
             "| problem | fit | fewest links | counts tried (+ clear, - collides) | seconds |", "|---|---|---:|---|---:|"]
    for r in sorted(rows, key=lambda r: str(r["problem"])):
        best = r["min_links"] if r.get("min_links") is not None else f"none ({r.get('message')})"
        lines.append(f"| {r['problem']} | {r['fit']} | {best} | {r.get('checked') or ''} | {_f(r.get('seconds'), '.1f')} |")
    return "\n".join(lines) + "\n"


def compare_table(table, problem=None):
    """The fitting comparison of :func:`snakeopt.fitting.fit_solution` (its table) as text
    (``snakeopt fit --compare``)."""
    name = f"{problem.name}: " if problem is not None else ""
    lines = [f"{name}{table['links']} links, {table['frames']} frames",
             f"{'method':<12} {'max G':>10} {'median G':>10} {'G/G_nl':>7} {'max err':>9} {'max |eps|':>9} "
             f"{'min clear':>10} {'collide':>7} {'worse':>6} {'iters':>6} {'time ms':>8}"]
    for m, r in table["methods"].items():
        ratio = r.get("max_ratio_to_nonlinear")
        ratio = "" if ratio is None else f"{ratio:.2f}"
        lines.append(f"{m:<12} {r['max_G']:>10.3e} {r['median_G']:>10.3e} {ratio:>7} {r['max_error']:>9.2e} "
                     f"{r['max_eps']:>9.3f} {r['min_clearance']:>+10.4f} {r['collisions']:>7d} "
                     f"{r['worse_than_seed']:>6d} {r['iterations']:>6.1f} {1e3 * r['seconds']:>8.1f}")
    lines.append("G/G_nl = largest ratio over the frames of the method's G to the nonlinear optimum's;")
    lines.append("max |eps| = largest correction to the seed (eq 31) in radians; min clear < 0: a link crosses;")
    lines.append("worse = frames where the method's G exceeds the seed's (a linearized step that hurts);")
    radius = getattr(problem, "radius", getattr(problem, "margin", 0.0)) if problem is not None else 0.0
    lines.append("collide = frames where a link touches an obstacle or a tunnel wall"
                 + (f" (comes within the arm's radius {radius:g})." if radius else "."))
    if table.get("joint_limit") is not None:
        lines.append(f"joint limit {table['joint_limit']:.4g} rad: " + ", ".join(
            f"{m} max |q| {r['max_joint']:.4f} ({r['over_joint_limit']} frames over)" for m, r in table["methods"].items()))
    fixed = table.get("nonlinear_collides_constrained_clear", [])
    if fixed:
        lines.append(f"frames where the eq 32 optimum collides and the constrained fit does not: {fixed}")
    return "\n".join(lines)

"""Pictures: every function takes ``ax=None``, draws, and returns the artists it made.

matplotlib is imported inside the functions so that the numeric modules never pull it in.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "plot_backbone",
    "plot_two_mode_examples",
    "plot_field",
    "plot_maneuver",
    "plot_arm",
    "plot_fit_errors",
    "plot_sweep_success",
    "plot_sweep_times",
    "plot_sweep_fits",
    "save_figure",
]


def _axes(ax, figsize=(6, 6)):
    if ax is None:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=figsize)
    return ax


def save_figure(fig, path, dpi=110):
    """Save ``fig`` to ``path`` atomically (a temporary file renamed: see
    :func:`snakeopt.outdir.replace_atomically`) and close it."""
    import os
    import warnings

    import matplotlib.pyplot as plt

    from .outdir import replace_atomically

    def write(tmp):
        with warnings.catch_warnings():  # "Glyph ... missing from font": a name in another script
            warnings.filterwarnings("ignore", message=r".*[Gg]lyph.*missing", category=UserWarning)
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight")

    try:
        replace_atomically(os.fspath(path), write, suffix=os.path.splitext(os.fspath(path))[1])
    finally:
        plt.close(fig)


def plot_backbone(xy, ax=None, **kwargs):
    """Draw a backbone polyline; ``xy`` array shape (m, 2). Returns the Line2D."""
    ax = _axes(ax)
    kw = {"color": "k", "lw": 2}
    kw.update(kwargs)
    (line,) = ax.plot(xy[:, 0], xy[:, 1], **kw)
    return line


def plot_two_mode_examples(examples, ax=None):
    """Figure 2 reproduction: two-mode manipulators reaching targets (eqs 6-8).

    Parameters
    ----------
    examples : list of (target, a1, a2, xy)
        Target shape (2,), participation factors and sampled backbone shape (m, 2).
    """
    ax = _axes(ax, figsize=(7, 4))
    artists = []
    colors = ["tab:blue", "tab:red"]
    for k, (target, a1, a2, xy) in enumerate(examples):
        c = colors[k % len(colors)]
        artists.append(plot_backbone(xy, ax=ax, color=c, label=f"({target[0]:.4f}, {target[1]:.4f}): a1={a1:.4f}, a2={a2:.4f}"))
        artists.append(ax.plot(*target, "o", ms=9, mfc="none", mec=c)[0])
    ax.plot(0, 0, "ks", ms=7)
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_title("Two-mode inverse kinematics (paper Figure 2, eqs 6-8)")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    return artists


def plot_field(problem, ax=None, tunnels=True, base=True):
    """Figure 4 style: obstacles, tunnel centrelines and walls, the base. Returns the artists."""
    from matplotlib.patches import Circle, Polygon

    from .errors import expect_arguments

    expect_arguments("plot_field", problem)
    ax = _axes(ax)
    artists = []
    for ob in problem.obstacles:
        if ob.kind == "circle":
            patch = Circle(ob.center, ob.radius, fc="0.75", ec="0.35")
        else:
            patch = Polygon(np.asarray(ob.vertices), closed=True, fc="0.75", ec="0.35")
        ax.add_patch(patch)
        artists.append(patch)
    if tunnels:
        for k, t in enumerate(problem.tunnels):
            m = max(200, int(t.length / 0.002))
            cl = t.sample(m)
            artists.append(ax.plot(cl[:, 0], cl[:, 1], ls="--", color="tab:green", lw=1)[0])
            for wall in t.walls(m):
                artists.append(ax.plot(wall[:, 0], wall[:, 1], color="tab:green", lw=1.5)[0])
            artists.append(ax.annotate(f"T{k + 1}", t.entrance, xytext=(6, -10), textcoords="offset points", color="tab:green"))
    if base:
        p = problem.base_position
        artists.append(ax.plot(*p, "ks", ms=8)[0])
    if problem.goal is not None:
        artists.append(ax.plot(*problem.goal.position, "*", color="tab:orange", ms=14)[0])
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.grid(alpha=0.25)
    return artists


def plot_maneuver(problem, solution, ax=None, frames=8, field=True):
    """Figure 5 style: backbone configurations over the obstacle field, coloured by depth (the
    approach's dashed; the way back out, the way in reversed, is not drawn again)."""
    import matplotlib.cm as cm

    from .errors import expect_arguments

    expect_arguments("plot_maneuver", problem, solution)
    ax = _axes(ax)
    artists = plot_field(problem, ax=ax) if field else []
    # the way back out repeats the way in: only the way in is drawn (approach frames dashed)
    way_in = [f for f in solution.frames if f.phase != "return"]
    n = len(way_in)
    if n == 0:
        return artists
    picks = np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int))
    cmap = cm.viridis
    for k in picks:
        f = way_in[k]
        approach = f.phase == "approach"
        artists.append(ax.plot(f.x1, f.x2, color=cmap(k / max(n - 1, 1)), lw=1.5 if approach else 2,
                               ls="--" if approach else "-",
                               label=f"{f.depth:.3f}" + (" approach" if approach else ""))[0])
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, title="depth",
              title_fontsize=7)
    back = " (and back out)" if len(way_in) < len(solution.frames) else ""
    ax.set_title(f"{problem.name}: tunneling maneuver{back}", parse_math=False)  # names are plain text
    return artists


def plot_arm(problem, solution, fit="nonlinear", ax=None, frames=6):
    """Figure 6 style: the fitted discrete arm (joints and links) over the maneuver frames."""
    import matplotlib.cm as cm

    from .errors import expect_arguments

    expect_arguments("plot_arm", problem, solution)
    ax = _axes(ax)
    artists = plot_field(problem, ax=ax)
    n = len(solution.frames)
    picks = np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int))
    for k in picks:
        f = solution.frames[k]
        if not f.fits or fit not in f.fits:
            continue
        c = cm.plasma(k / max(n - 1, 1))
        ax.plot(f.x1, f.x2, color=c, lw=0.8, alpha=0.5)
        j = f.fits[fit].joints
        artists.append(ax.plot(j[:, 0], j[:, 1], "-o", color=c, lw=1.5, ms=3)[0])
    ax.set_title(f"{problem.name}: {fit} fit of the discrete arm", parse_math=False)  # names are plain text
    return artists


def plot_fit_errors(table, ax=None):
    """G (eq 32) per frame for each fitting method; ``table`` maps method -> array (frames,)."""
    ax = _axes(ax, figsize=(7, 4))
    artists = []
    for name, g in table.items():
        g = np.maximum(np.asarray(g, dtype=float), 1e-18)
        artists.append(ax.semilogy(np.arange(g.size), g, label=name)[0])
    ax.set_xlabel("frame")
    ax.set_ylabel("G (eq 32)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return artists


def plot_sweep_success(rows, ax=None):
    """A sweep: the share of cases solved with a fit clear in every frame, against links, per problem.

    ``rows`` are sweep rows (:data:`snakeopt.study.COLUMNS`); random fields are grouped by obstacle count.
    """
    from collections import defaultdict

    from .report import clear, table_label

    ax = _axes(ax, (7, 4.5))
    by = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r.get("links") is not None:
            by[table_label(r)][r["links"]].append(clear(r))
    import matplotlib

    colours = matplotlib.colormaps["tab20"]
    artists = []
    for i, (g, per) in enumerate(sorted(by.items())):
        ks = sorted(per)
        artists += ax.plot(ks, [100.0 * np.mean(per[k]) for k in ks], "os^vD<>p*h"[i % 10] + "-", label=g,
                           color=colours(i % 20), alpha=0.85, ms=8 - 4 * (i % 2))  # coinciding lines stay visible
    ax.set_xscale("log")
    ks = sorted({k for per in by.values() for k in per})
    if ks:
        ax.set_xticks(ks, [str(k) for k in ks])
        ax.minorticks_off()
    ax.set_xlabel("links")
    ax.set_ylabel("cases solved, fit clear in every frame (%)")
    ax.set_ylim(-5, 105)
    if artists:
        ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return artists


def plot_sweep_times(rows, ax=None):
    """A sweep: the time of every case (sorted), solved ones and failures apart."""
    ax = _axes(ax, (7, 4))
    rs = sorted((r for r in rows if r.get("seconds") is not None), key=lambda r: r["seconds"])
    t = np.array([r["seconds"] for r in rs])
    ok = np.array([bool(r.get("success")) for r in rs], dtype=bool)
    k = np.arange(len(rs))
    artists = [ax.scatter(k[ok], t[ok], s=8, label="solved"), ax.scatter(k[~ok], t[~ok], s=8, c="C3", label="failed")]
    if len(rs):  # a log axis of no data cannot be drawn
        ax.set_yscale("log")
    ax.set_xlabel("case (sorted by time)")
    ax.set_ylabel("seconds per case")
    ax.legend()
    ax.grid(alpha=0.3)
    return artists


def plot_sweep_fits(rows, ax=None):
    """A sweep: the largest G (eq 32) of the nonlinear fit against the linearized fit's (eq 33), per case."""
    ax = _axes(ax, (5.5, 5.5))
    pts = np.array([(r["max_G_linear"], r["max_G_nonlinear"]) for r in rows if r.get("success")
                    and r.get("max_G_linear") is not None and r.get("max_G_nonlinear") is not None], dtype=float)
    if not len(pts):
        ax.text(0.5, 0.5, "no case with both fits", ha="center", transform=ax.transAxes)
        return []
    pts = np.maximum(pts, 1e-300)
    artists = [ax.scatter(pts[:, 0], pts[:, 1], s=10)]
    lo, hi = float(pts.min()), float(pts.max())
    artists += ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="equal")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("largest G, linearized fit (eq 33)")
    ax.set_ylabel("largest G, nonlinear fit (eq 32)")
    ax.legend()
    ax.grid(alpha=0.3)
    return artists

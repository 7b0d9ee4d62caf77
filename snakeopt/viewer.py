"""``viewer.html``: the maneuver in a browser, one self-contained file that works offline.

The page is a plotly figure (plotly.js is written into the file, so it opens without a network):
the obstacles, tunnel walls and centrelines drawn once; the backbone and the fitted arms of every
frame as animation frames; a slider over the frames with play and pause; a menu choosing the fit
shown; a readout per frame (phase, depth, residual of eqs 11-12, certified clearance, active
constraints, the shown fit's G and clearance); hovering on the backbone gives s, theta and kappa.

Size: plotly.js is about 4.7 MB of the file. The frames' numbers are written as float32 (about 1e-7 of
the arm's length, far below a pixel). A plan of at most :data:`VIEWER_FRAMES` frames is shown whole;
a longer one is thinned evenly and the page says so. The backbone is drawn through at most
:data:`VIEWER_POINTS` of its samples per frame; the page gives the largest distance between that
polyline and the full sampled curve, a bound taken over all frames.
"""

from __future__ import annotations

import html

import numpy as np

from .outdir import write_atomic

__all__ = ["viewer_figure", "viewer_html", "write_viewer", "VIEWER_FRAMES", "VIEWER_POINTS", "frame_picks",
           "readout"]

#: A plan of at most this many frames is shown whole; a longer one evenly thinned to this many.
VIEWER_FRAMES = 1000
#: The backbone of a frame is drawn through at most this many of its samples (evenly spaced in s).
VIEWER_POINTS = 300

_COLORS = {"linear": "#9467bd", "iterated": "#ff7f0e", "nonlinear": "#d62728", "constrained": "#2ca02c"}


def _text(s) -> str:
    """Plain text for plotly's labels, which read ``<b>``-style markup and entities: ``<``, ``>`` and
    ``&`` escaped (quotes are shown as they are)."""
    return html.escape(str(s), quote=False)


def frame_picks(count, max_frames=VIEWER_FRAMES) -> np.ndarray:
    """The frames shown: all ``count`` when ``count <= max_frames``, else ``max_frames`` evenly spaced
    (first and last kept). Returns an increasing int array."""
    if count <= max_frames:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, max_frames).round().astype(int))


def _point_picks(m, max_points=VIEWER_POINTS):
    if m <= max_points:
        return np.arange(m)
    return np.unique(np.linspace(0, m - 1, max_points).round().astype(int))


def _polyline_gap(x, y, keep):
    """Largest distance from a dropped sample to the chord of the kept samples around it."""
    gap = 0.0
    for a, b in zip(keep[:-1], keep[1:]):
        if b - a < 2:
            continue
        p = np.stack([x[a:b + 1], y[a:b + 1]], axis=1)
        d = p[-1] - p[0]
        n = np.hypot(*d)
        if n == 0:
            gap = max(gap, float(np.max(np.hypot(*(p - p[0]).T))))
            continue
        t = np.clip((p - p[0]) @ d / n**2, 0.0, 1.0)
        gap = max(gap, float(np.max(np.hypot(*(p - p[0] - t[:, None] * d).T))))
    return gap


def readout(frame) -> str:
    """The per-frame text the page shows above the plot (``<br>`` between its two lines): frame,
    phase, depth, residual, clearance, active constraints; then each fit's G (eq 32), link clearance
    and largest joint angle (radians, for ``[manipulator] joint_limit``)."""
    c = frame.certificate
    obst = sum(int(a["obstacles"]) for a in frame.active)
    curv = sum(int(a["curvature"]) for a in frame.active)
    parts = [f"frame {frame.index + 1}", frame.phase, f"depth {frame.depth:.4f}",
             f"residual {c.get('residual', float('nan')):.2e}", f"clearance {c.get('clearance', float('nan')):.4f}",
             f"active: {obst} obstacle, {curv} curvature"]
    if not c.ok:
        parts.append("NOT CERTIFIED")
    line = "   ".join(parts)
    if frame.fits:
        line += "<br>fits (G, clearance, max |q|): " + "  ".join(
            f"{_text(m)} {r.G:.1e} {r.clearance:.4f} {r.max_joint:.2f}" + (" COLLIDES" if r.collides else "")
            for m, r in frame.fits.items())
    return line


def _field_traces(problem):
    import plotly.graph_objects as go

    xs, ys = [], []
    for ob in problem.obstacles:
        if ob.kind == "circle":
            t = np.linspace(0.0, 2 * np.pi, 97)
            v = np.stack([ob.center[0] + ob.radius * np.sin(t), ob.center[1] + ob.radius * np.cos(t)], axis=1)
        else:
            v = np.asarray(ob.vertices, dtype=float)
            v = np.vstack([v, v[:1]])
        xs += list(v[:, 0]) + [None]
        ys += list(v[:, 1]) + [None]
    traces = [go.Scatter(x=xs, y=ys, fill="toself", mode="lines", line={"color": "#595959", "width": 1},
                         fillcolor="#bfbfbf", name="obstacles", hoverinfo="skip")]
    wx, wy, cx, cy = [], [], [], []
    for t in problem.tunnels:
        m = max(200, int(t.length / 0.002))  # as snakeopt.plotting.plot_field draws them
        for w in t.walls(m):
            wx += list(w[:, 0]) + [None]
            wy += list(w[:, 1]) + [None]
        c = t.sample(m)
        cx += list(c[:, 0]) + [None]
        cy += list(c[:, 1]) + [None]
    if problem.tunnels:
        traces.append(go.Scatter(x=wx, y=wy, mode="lines", line={"color": "#2ca02c", "width": 1.5},
                                 name="tunnel walls", hoverinfo="skip"))
        traces.append(go.Scatter(x=cx, y=cy, mode="lines", line={"color": "#2ca02c", "width": 1, "dash": "dash"},
                                 name="centrelines", hoverinfo="skip"))
    b = problem.base_position
    traces.append(go.Scatter(x=[b[0]], y=[b[1]], mode="markers", marker={"symbol": "square", "size": 10,
                                                                          "color": "black"}, name="base"))
    if problem.goal is not None:
        g = problem.goal.position
        traces.append(go.Scatter(x=[g[0]], y=[g[1]], mode="markers", name="goal",
                                 marker={"symbol": "star", "size": 14, "color": "#ff7f0e"}))
    return traces


def _moving(frame, fits, points):
    import plotly.graph_objects as go

    f32 = np.float32
    data = [go.Scatter(x=frame.x1[points].astype(f32), y=frame.x2[points].astype(f32),
                       customdata=np.stack([frame.s[points], frame.theta[points], frame.kappa[points]],
                                           axis=1).astype(f32))]
    for name in fits:
        j = frame.fits[name].joints if name in frame.fits else np.zeros((0, 2))
        data.append(go.Scatter(x=j[:, 0].astype(f32), y=j[:, 1].astype(f32)))
    return data


def viewer_figure(problem, solution, fit="nonlinear", max_frames=VIEWER_FRAMES, max_points=VIEWER_POINTS):
    """The viewer as a ``plotly.graph_objects.Figure`` (see the module docstring).

    Parameters
    ----------
    problem : Problem
        The definition (obstacles, tunnels, base, goal).
    solution : Solution
        The plan; fits are drawn when present.
    fit : str
        The fit shown first (the menu switches).
    """
    import plotly.graph_objects as go

    from .errors import expect_arguments

    expect_arguments("viewer_figure", problem, solution)
    frames = solution.frames
    if not frames:
        raise ValueError("the solution has no frames to view")
    picks = frame_picks(len(frames), max_frames)
    fits = [m for m in frames[0].fits] if frames[0].fits else []
    shown = fit if fit in fits else (fits[-1] if fits else None)
    points = [_point_picks(f.s.size, max_points) for f in frames]
    gap = max(_polyline_gap(frames[k].x1, frames[k].x2, points[k]) for k in picks)
    field = _field_traces(problem)
    first = frames[picks[0]]
    moving = _moving(first, fits, points[picks[0]])
    moving[0].update(mode="lines", name="backbone", line={"color": "#1f77b4", "width": 3},
                     hovertemplate="s %{customdata[0]:.4f}<br>θ %{customdata[1]:.4f} rad<br>"
                                   "κ %{customdata[2]:.4f}<br>x1 %{x:.4f}  x2 %{y:.4f}<extra>backbone</extra>")
    for name, tr in zip(fits, moving[1:]):
        tr.update(mode="lines+markers", name=f"{_text(name)} fit", visible=name == shown,
                  line={"color": _COLORS.get(name, "#d62728"), "width": 1.5}, marker={"size": 5},
                  hovertemplate="joint (%{x:.4f}, %{y:.4f})<extra>" + _text(name) + " fit</extra>")
    fig = go.Figure(data=field + moving)
    ids = list(range(len(field), len(field) + len(moving)))
    name = _text(problem.name)
    note = (f"{len(picks)} of {len(frames)} frames shown (evenly thinned)" if len(picks) < len(frames)
            else f"all {len(frames)} frames")
    note += f"; backbone within {gap:.1e} of its samples" if gap > 0 else "; backbone through every sample"

    def annotation(text):
        return [{"text": text, "xref": "paper", "yref": "paper", "x": 0.0, "y": 1.0, "xanchor": "left",
                 "yanchor": "bottom", "showarrow": False, "align": "left", "font": {"size": 11,
                                                                                        "family": "monospace"}}]

    fig.frames = [go.Frame(name=str(k), data=_moving(frames[k], fits, points[k]), traces=ids,
                           layout={"annotations": annotation(readout(frames[k]))}) for k in picks]
    steps = [{"method": "animate", "label": str(k + 1),
              "args": [[str(k)], {"mode": "immediate", "frame": {"duration": 0, "redraw": True},
                                  "transition": {"duration": 0}}]} for k in picks]
    menus = [{"type": "buttons", "direction": "left", "x": 0.0, "y": -0.02, "xanchor": "left", "yanchor": "top",
              "pad": {"t": 50}, "showactive": False,
              "buttons": [{"label": "▶ play", "method": "animate",
                           "args": [None, {"frame": {"duration": 40, "redraw": True}, "fromcurrent": True,
                                           "transition": {"duration": 0}}]},
                          {"label": "❚❚ pause", "method": "animate",
                           "args": [[None], {"mode": "immediate", "frame": {"duration": 0, "redraw": False},
                                             "transition": {"duration": 0}}]}]}]
    if fits:
        fit_ids = ids[1:]
        menus.append({"type": "dropdown", "x": 1.02, "y": 1.0, "xanchor": "left", "yanchor": "top",
                      "active": fits.index(shown) if shown else 0,
                      "buttons": [{"label": f"{_text(m)} fit", "method": "restyle",
                                   "args": [{"visible": [m == n for n in fits]}, fit_ids]} for m in fits]
                      + [{"label": "no fit", "method": "restyle", "args": [{"visible": False}, fit_ids]}]})
    fig.update_layout(
        title={"text": f"{name}: tunneling maneuver ({note})", "x": 0.0, "xanchor": "left", "y": 0.985,
               "font": {"size": 14}},
        annotations=annotation(readout(first)), updatemenus=menus,
        sliders=[{"active": 0, "steps": steps, "x": 0.16, "len": 0.84, "y": -0.02, "yanchor": "top",
                  "pad": {"t": 40}, "currentvalue": {"prefix": "frame ", "font": {"size": 12}},
                  "transition": {"duration": 0}}],
        xaxis={"title": {"text": "x1"}, "scaleanchor": "y", "scaleratio": 1, "zeroline": False},
        yaxis={"title": {"text": "x2"}, "zeroline": False},
        margin={"t": 110, "b": 130, "l": 60, "r": 170}, height=820, template="plotly_white", hovermode="closest",
        legend={"orientation": "v", "x": 1.02, "y": 0.0, "xanchor": "left", "yanchor": "bottom"})
    allx = np.concatenate([frames[k].x1 for k in picks] + [t.sample(200)[:, 0] for t in problem.tunnels])
    ally = np.concatenate([frames[k].x2 for k in picks] + [t.sample(200)[:, 1] for t in problem.tunnels])
    pad = 0.05 * problem.length
    fig.update_xaxes(range=[float(allx.min() - pad), float(allx.max() + pad)])
    fig.update_yaxes(range=[float(ally.min() - pad), float(ally.max() + pad)])
    return fig


def viewer_html(problem, solution, fit="nonlinear", **kwargs) -> str:
    """The page's text: a full HTML document with plotly.js inline (works offline)."""
    fig = viewer_figure(problem, solution, fit=fit, **kwargs)
    page = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False, div_id="snakeopt-viewer",
                       default_width="100%", default_height="820px",
                       config={"displaylogo": False, "responsive": True})
    title = f"<title>{html.escape(problem.name)}: snakeopt viewer</title>"
    return page.replace("<head>", "<head>" + title, 1)


def write_viewer(path, problem, solution, fit="nonlinear", **kwargs):
    """Write ``viewer.html`` atomically."""
    write_atomic(path, viewer_html(problem, solution, fit=fit, **kwargs))

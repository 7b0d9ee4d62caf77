"""viewer.html: its content against the solution, its limits, and the page in a real browser (Chromium)."""

import shutil

import numpy as np
import pytest
import shapely

from snakeopt.fitting import fit_solution
from snakeopt.planner import Planner
from snakeopt.problem import load_problem
from snakeopt.viewer import VIEWER_POINTS, _polyline_gap, frame_picks, readout, viewer_figure, viewer_html

#: Chromium as Debian installs it (.ci/install-browser installs it where it is missing).
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", "--disable-quic"]


@pytest.fixture(scope="module")
def fitted():
    pb = load_problem("paper_fig5")
    pb = pb.with_options(steps=24)
    sol = Planner(pb).plan()
    assert sol.success
    sol, _ = fit_solution(pb, sol, links=pb.links)
    return pb, sol


def _moving(fig):
    """(backbone trace index, fit trace indices) of the figure."""
    names = [t.name for t in fig.data]
    b = names.index("backbone")
    return b, list(range(b + 1, len(names)))


def test_every_frame_is_in_the_viewer_as_planned(fitted):
    pb, sol = fitted
    fig = viewer_figure(pb, sol)
    assert len(fig.frames) == len(sol.frames)
    b, fits = _moving(fig)
    assert [fig.data[i].name for i in fits] == [f"{m} fit" for m in sol.frames[0].fits]
    assert [fig.data[i].visible for i in fits] == [m == "nonlinear" for m in sol.frames[0].fits]
    hover = fig.data[b].hovertemplate  # hovering on the backbone: s, theta and kappa of the point
    assert all(f"%{{customdata[{i}]" in hover for i in range(3)) and "θ" in hover and "κ" in hover
    tol = 1e-6 * pb.length  # float32 on the page
    for fr, f in zip(fig.frames, sol.frames):
        assert list(fr.traces) == [b] + fits
        bb = fr.data[0]
        assert np.allclose(bb.x, f.x1, rtol=0, atol=tol) and np.allclose(bb.y, f.x2, rtol=0, atol=tol)
        cd = np.asarray(bb.customdata)
        assert np.allclose(cd[:, 0], f.s, rtol=0, atol=1e-6)
        assert np.allclose(cd[:, 1], f.theta, rtol=1e-6, atol=1e-6)
        assert np.allclose(cd[:, 2], f.kappa, rtol=1e-6, atol=1e-5)
        for tr, m in zip(fr.data[1:], f.fits):
            j = f.fits[m].joints
            assert np.allclose(tr.x, j[:, 0], rtol=0, atol=tol) and np.allclose(tr.y, j[:, 1], rtol=0, atol=tol)
        text = fr.layout.annotations[0].text
        assert text == readout(f)
        assert f"depth {f.depth:.4f}" in text and f"residual {f.certificate['residual']:.2e}" in text
        r = f.fits["nonlinear"]
        assert f"nonlinear {r.G:.1e} {r.clearance:.4f} {r.max_joint:.2f}" in text
    assert "all 24 frames" in fig.layout.title.text and "every sample" in fig.layout.title.text


def test_readout_counts_active_constraints_and_says_not_certified(fitted):
    _, sol = fitted
    from dataclasses import replace

    from snakeopt.solution import Certificate

    f = sol.frames[3]
    active = tuple(dict(a, obstacles=2, curvature=1) for a in f.active)
    bad = replace(f, active=active, certificate=Certificate(f.certificate, violations=("clearance 0.001 < 0.01",)))
    text = readout(bad)
    assert f"active: {2 * len(active)} obstacle, {len(active)} curvature" in text and "NOT CERTIFIED" in text
    assert "NOT CERTIFIED" not in readout(f)


def test_frames_are_thinned_only_beyond_the_limit_and_the_page_says_so(fitted):
    pb, sol = fitted
    n = len(sol.frames)
    assert np.array_equal(frame_picks(n, n), np.arange(n))
    picks = frame_picks(n, 10)
    assert picks.size == 10 and picks[0] == 0 and picks[-1] == n - 1
    fig = viewer_figure(pb, sol, max_frames=10)
    assert [fr.name for fr in fig.frames] == [str(k) for k in picks]
    assert f"10 of {n} frames shown (evenly thinned)" in fig.layout.title.text
    assert len(fig.layout.sliders[0].steps) == 10


def test_the_stated_backbone_error_is_the_polyline_distance(fitted):
    """The thinned backbone's stated gap against shapely's distance of every sample to the polyline."""
    pb, sol = fitted
    m = sol.frames[0].s.size
    assert m > 60
    keep = np.unique(np.linspace(0, m - 1, 60).round().astype(int))
    worst = 0.0
    for f in sol.frames:
        line = shapely.LineString(np.stack([f.x1[keep], f.x2[keep]], axis=1))
        d = shapely.distance(shapely.points(np.stack([f.x1, f.x2], axis=1)), line).max()
        g = _polyline_gap(f.x1, f.x2, keep)
        assert abs(g - d) <= 1e-12
        worst = max(worst, g)
    fig = viewer_figure(pb, sol, max_points=60)
    assert len(fig.frames[0].data[0].x) == keep.size
    assert f"backbone within {worst:.1e} of its samples" in fig.layout.title.text
    assert m <= VIEWER_POINTS  # the library's sampling is drawn whole by default


def test_a_hostile_name_stays_text(fitted):
    pb, sol = fitted
    from dataclasses import replace

    evil = replace(pb, name="</script><script>alert(1)</script><b>x</b>")
    page = viewer_html(evil, sol)
    assert "<script>alert(1)" not in page and "<b>x</b>" not in page
    assert "&lt;/script&gt;" in page


def test_the_page_in_chromium_has_no_errors_and_the_slider_moves_the_arm(fitted, tmp_path):
    """Headless Chromium: no console errors; a click on the slider's rail shows another frame, and the
    pixels that change are where the backbone and the arm were or now are."""
    from PIL import Image
    from playwright.sync_api import sync_playwright
    from scipy.spatial import cKDTree

    pb, sol = fitted
    path = tmp_path / "viewer.html"
    path.write_text(viewer_html(pb, sol), encoding="utf-8")
    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(path.as_uri())
            page.wait_for_function("() => { const g = document.getElementById('snakeopt-viewer');"
                                   " return g && g._fullLayout && g._transitionData"
                                   " && g._transitionData._frames.length > 0; }", timeout=60000)
            page.wait_for_timeout(300)
            before = tmp_path / "before.png"
            page.screenshot(path=str(before))
            rail = page.locator(".slider-rail-rect").first.bounding_box()
            page.mouse.click(rail["x"] + 0.75 * rail["width"], rail["y"] + rail["height"] / 2)
            page.wait_for_timeout(500)
            after = tmp_path / "after.png"
            page.screenshot(path=str(after))
            active = page.evaluate("document.getElementById('snakeopt-viewer')._fullLayout.sliders[0].active")
            # the plot area in page pixels, and a data -> pixel map, from plotly's own layout
            box = page.evaluate("""() => { const g = document.getElementById('snakeopt-viewer');
                const L = g._fullLayout, r = g.getBoundingClientRect();
                return {x0: r.left + L._size.l, y0: r.top + L._size.t, w: L._size.w, h: L._size.h,
                        xr: L.xaxis.range, yr: L.yaxis.range}; }""")
        finally:
            browser.close()
    assert errors == []
    k = int(active)
    assert 0 < k < len(sol.frames) and abs(k - 0.75 * (len(sol.frames) - 1)) <= 2

    def pixels(x, y):
        px = box["x0"] + (np.asarray(x) - box["xr"][0]) / (box["xr"][1] - box["xr"][0]) * box["w"]
        py = box["y0"] + (box["yr"][1] - np.asarray(y)) / (box["yr"][1] - box["yr"][0]) * box["h"]
        return np.stack([px, py], axis=1)

    pts = []
    for f in (sol.frames[0], sol.frames[k]):
        j = f.fits["nonlinear"].joints
        for x, y in ((f.x1, f.x2), (j[:, 0], j[:, 1])):
            t = np.linspace(0, len(x) - 1, 40 * len(x))  # the polylines densely, in pixels
            pts.append(pixels(np.interp(t, np.arange(len(x)), x), np.interp(t, np.arange(len(y)), y)))
    tree = cKDTree(np.concatenate(pts))
    a = np.asarray(Image.open(before).convert("RGB"), dtype=int)
    b = np.asarray(Image.open(after).convert("RGB"), dtype=int)
    x0, y0 = int(box["x0"]), int(box["y0"])
    x1, y1 = int(box["x0"] + box["w"]), int(box["y0"] + box["h"])
    changed = np.argwhere(np.abs(a - b).max(axis=2)[y0:y1, x0:x1] > 40)[:, ::-1] + [x0, y0]
    assert len(changed) > 300  # the arm moved visibly
    dist, _ = tree.query(changed)
    assert np.mean(dist <= 8) >= 0.99, np.percentile(dist, [50, 99, 100])
    # the new backbone is drawn: pixels along it changed
    new = pixels(sol.frames[k].x1, sol.frames[k].x2).round().astype(int)
    far = tree.query(new)[0]  # (all on the polylines)
    hit = np.abs(a - b).max(axis=2)[new[:, 1], new[:, 0]] > 40
    assert far.max() < 1 and hit.mean() > 0.3


def test_a_plan_without_fits_shows_the_backbone_alone():
    pb = load_problem("paper_fig5").with_options(steps=3)
    sol = Planner(pb).plan()
    fig = viewer_figure(pb, sol)
    b, fits = _moving(fig)
    assert fits == [] and len(fig.layout.updatemenus) == 1  # play and pause, no fit menu
    assert all(list(fr.traces) == [b] for fr in fig.frames)
    assert "fits" not in fig.frames[0].layout.annotations[0].text

"""The planner (eqs 10-12, 19-27): every library problem, the paper's example, failure reports."""

import json
from dataclasses import replace

import numpy as np
import pytest

from snakeopt.certify import TOLERANCES, certify_frame
from snakeopt.curve import ArcPiece, Curve, ModalPiece
from snakeopt.errors import ProblemError
from snakeopt.exterior import ExteriorNLP
from snakeopt.modes import J0_FIRST_ZERO, inverse_j0, mode_family
from snakeopt.planner import Planner
from snakeopt.problem import Schedule, load_problem, parse_problem, validate_problem

from conftest import ROOT, VALID, library

H, L = 0.4, 0.2


@pytest.mark.parametrize("name", library())
def test_every_problem_solved_and_certified(solved, name):
    pb, pl, sol = solved[name]
    assert sol.success, sol.message
    assert sum(f.phase == "insert" for f in sol.frames) == pb.schedule.steps
    for f in sol.frames:
        c = f.certificate
        assert c["residual"] <= 1e-9
        assert c["c1_jump"] <= 1e-9
        assert c["interior_deviation"] <= 1e-9
        assert c["clearance"] > 0
        assert not c["self_intersects"]
        assert c["max_kappa"] <= pb.max_curvature * (1 + 1e-9)
        # no material point moves more than 3x the depth increment; where a contact with an
        # obstacle releases the optimum moves faster (bind_pinch: 6.3x), within the certificate's 10x
        assert c["motion"] <= (3.0 if not name.startswith("bind_") else TOLERANCES["motion"])
    # a field runs to the path's end
    assert np.allclose([f.depth for f in sol.frames if f.phase == "insert"], pl.depths())


def test_multi_tunnel_goes_through_every_phase(solved):
    pb, pl, sol = solved["multi_tunnel"]
    roles = {tuple(g.role for g in f.segments) for f in sol.frames}
    assert ("base", "tunnel") in roles
    assert ("base", "tunnel", "connector") in roles
    assert ("base", "tunnel", "between", "tunnel") in roles
    assert ("base", "tunnel", "between", "tunnel", "tip") in roles


def eq27(s, s1):
    """theta(s) of the paper's example, eq 27 (eq 24 for the base segment)."""
    W = lambda a, b: ((s >= a) & (s < b)).astype(float)
    J = inverse_j0(H / s1, J0_FIRST_ZERO)
    return (J * np.sin(2 * np.pi * s / s1) * W(0, s1) - np.pi / L * (s - s1) * W(s1, s1 + L)
            + (np.pi / L * (s - s1 - L) - np.pi) * W(s1 + L, s1 + 2 * L)
            - np.pi / L * (s - s1 - 2 * L) * W(s1 + 2 * L, s1 + 3 * L) - np.pi * W(s1 + 3 * L, 1.0 + 1e-12))


def test_paper_example_reproduces_eq27():
    pb = load_problem().with_options(steps=57)  # depth 0, 0.01, ..., 0.56: every s1 of Figure 5 is a step
    sol = Planner(pb).plan()
    assert sol.success
    by_s1 = {round(1 - f.depth, 10): f for f in sol.frames}
    for s1 in (1.00, 0.94, 0.83, 0.68, 0.54, 0.44):
        f = by_s1[s1]
        assert np.max(np.abs(f.theta - eq27(f.s, s1))) <= 1e-10
        # eq 23: the base coefficient, and the tunnel entrance fixed at (0, h)
        assert f.segments[0].coeffs[0] == pytest.approx(2 * np.pi / s1 * inverse_j0(H / s1, J0_FIRST_ZERO), abs=1e-10)
        assert np.allclose(f.curve.position(np.array([s1])), [[0.0, H]], rtol=0, atol=1e-12)


def test_paper_mode_solve_from_a_rough_guess_finds_eq23():
    nlp = ExteriorNLP(mode_family("paper"), kappa_bound=False)
    for s1 in (0.94, 0.6):
        p = nlp.pack(s1, (0.0, 0.0, H), (0.0, 0.0, 0.0))
        exact = 2 * np.pi / s1 * inverse_j0(H / s1, J0_FIRST_ZERO)
        res = nlp.solve(p, np.array([0.6 * exact]))
        assert res.success
        assert res.coeffs[0] == pytest.approx(exact, abs=1e-10)


def test_fourier_modes_on_the_paper_example(solved):
    pb = load_problem().with_options(modes="fourier", count=6)
    sol = Planner(pb).plan()
    assert sol.success
    for f in sol.frames:
        assert f.certificate["residual"] <= 1e-9
        assert np.allclose(f.curve.position(np.array([1 - f.depth])), [[0.0, H]], rtol=0, atol=1e-9)


def test_sqpmethod_gives_the_same_solutions():
    pb = load_problem().with_options(modes="fourier", count=6, steps=40)
    a = Planner(pb, solver="ipopt").plan()
    b = Planner(pb, solver="sqpmethod").plan()
    assert a.success and b.success
    for fa, fb in zip(a.frames, b.frames):
        assert np.max(np.abs(fa.theta - fb.theta)) <= 1e-9
        assert np.max(np.abs(fa.x1 - fb.x1)) <= 1e-9 and np.max(np.abs(fa.x2 - fb.x2)) <= 1e-9


def test_infeasible_paper_request_is_a_clear_error():
    pb = load_problem()
    pb = replace(pb, schedule=Schedule(3, (0.5, 0.61)))  # s1 = 0.39 < h: no J0^-1 (bypasses validation)
    sol = Planner(pb).plan()
    assert not sol.success
    assert "step 2" in sol.message and "s1 = 0.39 <= h = 0.4" in sol.message
    assert len(sol.frames) == 2


def test_blocked_problem_ends_with_a_message_naming_the_step():
    text = VALID.replace('modes = "fourier"\ncount = 6', 'modes = "paper"').replace(
        "circle = [0.3, 0.6, 0.05]", "circle = [0.22, 0.2, 0.05]")
    pb = parse_problem(text, "blocked.toml")
    sol = Planner(pb).plan()
    assert not sol.success
    assert sol.message.startswith("step ")
    assert "base" in sol.message
    assert ("blocked by" in sol.message) or ("collision" in sol.message)


def _frame(name="paper_fig5", depth=0.3):
    pb = load_problem(ROOT / "problems" / f"{name}.toml")
    pl = Planner(pb)
    pl.build_legs()
    return pb, pl, pl.frame(0, depth, {})


def test_certification_catches_a_lagging_wave():
    pb, pl, f = _frame()
    good = certify_frame(pl, f)
    assert good.certificate.ok and good.certificate.violations == () and good.certificate["violations"] == ()
    pcs = list(f.curve.pieces)
    # the same interior curvature shifted by 1e-3 in s: the wave lags the entry point
    lag = [ArcPiece(1e-3, 0.0)] + [ArcPiece(p.length, p.curvature) for p in pcs[1:]]
    lag[-1] = ArcPiece(lag[-1].length - 1e-3, lag[-1].curvature)
    bad = replace(f, curve=Curve(tuple([pcs[0]] + lag), origin=f.curve.origin, heading=f.curve.heading))
    cert = certify_frame(pl, bad).certificate
    assert cert["interior_deviation"] > 1e-6
    assert any("interior_deviation" in v for v in cert["violations"])
    assert not cert.ok and cert.violations == cert["violations"]
    with pytest.raises(AttributeError):
        cert.ok = True  # read-only
    with pytest.raises(TypeError):
        cert["violations"] = ()


def test_certification_catches_a_dropped_constraint():
    pb, pl, f = _frame("s_bend", 0.3)
    base = f.curve.pieces[0]
    # eq 11 dropped: the heading constraint is not met when the base is re-solved without it
    a = np.array(base.coeffs)
    a[0] += 1e-6
    bad = replace(f, curve=Curve((ModalPiece(base.family, tuple(a), base.span),) + f.curve.pieces[1:],
                                 origin=f.curve.origin, heading=f.curve.heading))
    cert = certify_frame(pl, bad).certificate
    assert cert["residual"] > 1e-9
    assert any("residual" in v for v in cert["violations"])


def test_certification_catches_a_collision():
    pb, pl, f = _frame("multi_tunnel", 0.5)
    moved = replace(f, curve=Curve(f.curve.pieces, origin=f.curve.origin + np.array([0.2, 0.0]),
                                   heading=f.curve.heading))
    cert = certify_frame(pl, moved).certificate
    assert cert["clearance"] <= 0 or cert["residual"] > 1e-9
    assert cert["violations"]


def test_clearance_is_a_lower_bound_of_dense_sampling(solved):
    pb, pl, sol = solved["paper_fig5"]
    f = sol.frames[len(sol.frames) // 2]
    xy = f.curve.position(np.linspace(0, 1, 20001))
    d = min(ob.distance_to_line(xy) for ob in pb.obstacles)
    assert f.certificate["clearance"] <= d + 1e-12


def test_solution_json_schema_and_atomic_write(solved, tmp_path):
    pb, pl, sol = solved["multi_tunnel"]
    path = tmp_path / "solution.json"
    sol.to_json(path)
    d = json.loads(path.read_text())
    assert d["format"] == "snakeopt.solution/1"
    assert {"format", "problem", "success", "message", "frames"} <= set(d)
    keys = {"index", "depth", "bounds", "kinds", "coefficients", "s", "x1", "x2", "theta", "kappa",
            "residual", "clearance", "seconds"}
    for fr, f in zip(d["frames"], sol.frames):
        assert keys <= set(fr)
        assert set(fr["kinds"]) <= {"exterior", "interior"}
        assert len(fr["bounds"]) == len(fr["kinds"]) + 1
        assert fr["bounds"][0] == 0.0 and fr["bounds"][-1] == pytest.approx(1.0)
        assert np.allclose(fr["x1"], f.x1) and np.allclose(fr["theta"], f.theta)
        for kind, c in zip(fr["kinds"], fr["coefficients"]):
            assert (kind == "interior") == (c == [])
    assert [p.name for p in tmp_path.iterdir()] == ["solution.json"]  # no temporary file left


def test_certification_failure_message_is_one_line():
    pb = load_problem(ROOT / "problems" / "paper_fig5.toml")
    pl = Planner(pb)
    # a tolerance no frame can meet: the plan stops at step 0 with a one-line message and that frame
    import snakeopt.certify as C

    old = dict(C.TOLERANCES)
    C.TOLERANCES["motion"] = -1.0
    try:
        sol = pl.plan()
    finally:
        C.TOLERANCES.update(old)
    assert not sol.success
    assert sol.message.startswith("step 0: certification failed: motion 0 > -1")
    # the exterior solves behind the frame (they converged: the certificate is what failed), and a hint
    assert "(solves: base ipopt status Solve_Succeeded, residual " in sol.message
    assert sol.message.endswith("try more steps ([schedule] steps) or more modes")
    assert "\n" not in sol.message and "Frame(" not in sol.message
    assert len(sol.frames) == 1  # the failing frame itself is kept for inspection


@pytest.mark.parametrize("change, key", [({"max_curvature": float("nan")}, "max_curvature"),
                                         ({"length": float("nan")}, "length"), ({"length": -1.0}, "length"),
                                         ({"schedule": None}, "schedule"), ({"links": 0}, "links")])
def test_solve_checks_a_replaced_problem_like_a_file(change, key):
    """``max_curvature = NaN`` once switched the bound off silently (success with |kappa| 12.9)."""
    from snakeopt.errors import ProblemError
    from snakeopt.planner import solve

    pb = load_problem()
    with pytest.raises(ProblemError, match=key):
        solve(replace(pb, **change))


def test_solve_refuses_what_is_not_a_problem():
    from snakeopt.errors import ProblemError
    from snakeopt.planner import solve

    for bad in (None, "problems/paper_fig5.toml", {"name": "x"}):
        with pytest.raises(ProblemError, match="expected a Problem"):
            solve(bad)
    with pytest.raises(ProblemError, match="samples"):
        solve(load_problem(), samples=1)
    pb = load_problem()  # steps = 0 once reported "all frames solved and certified" with no frames
    with pytest.raises(ProblemError, match="steps"):
        solve(replace(pb, schedule=replace(pb.schedule, steps=0)))


def test_the_connector_scan_skips_the_slow_last_resorts_until_it_needs_them(monkeypatch):
    """bind_between: the shortest connector lengths are blocked by the pillar; the scan once ran the
    curvature continuation and the obstacle homotopy on each of them (15 of its 20 s). It now skips
    them (the same connector results), and runs them when no length solves without."""
    import snakeopt.avoidance as A
    import snakeopt.planner as P

    pb = load_problem(ROOT / "problems" / "bind_between.toml")
    calls = []
    grow = A._grow
    monkeypatch.setattr(A, "_grow", lambda *a: calls.append(1) or grow(*a))
    pl = Planner(pb)
    pl.build_legs()
    assert calls == []  # the feasible lengths were found without the last resorts
    _check_least_energy(pb, pl)

    real = P.solve_multistart
    seen = []

    def plain_starts_fail(*a, rescue=True, **k):  # as if no length solved from the plain starts
        seen.append(rescue)
        if not rescue:
            raise A.BlockedError("blocked (test)")
        return real(*a, rescue=rescue, **k)

    mt = load_problem(ROOT / "problems" / "multi_tunnel.toml")  # a connector the plain starts find quickly
    want = Planner(mt).build_legs()[1].length
    monkeypatch.setattr(P, "solve_multistart", plain_starts_fail)
    assert Planner(mt).build_legs()[1].length == pytest.approx(want, rel=1e-9)
    assert False in seen and True in seen  # the scan ran again with the last resorts allowed


def test_the_nlp_cache_keeps_at_most_its_size_evicting_the_oldest(monkeypatch):
    import collections

    import snakeopt.planner as P

    monkeypatch.setattr(P, "_NLP_CACHE", collections.OrderedDict())
    monkeypatch.setattr(P, "NLP_CACHE_SIZE", 2)
    fig5 = Planner(load_problem("paper_fig5").with_options(steps=2))
    assert fig5.plan().success
    (first,) = list(P._NLP_CACHE)  # the paper's two-mode base
    sb = Planner(load_problem("s_bend").with_options(steps=2))  # a base and a free tip: two more structures
    assert sb.plan().success
    assert len(P._NLP_CACHE) == 2 and first not in P._NLP_CACHE
    again = Planner(load_problem("s_bend").with_options(steps=2))
    assert again.plan().success and again.build_times == {}  # both still cached: nothing built


def _check_least_energy(pb, pl):
    """The connector's length minimizes l * int kappa^2 (a scan, then Brent's bounded method from
    scipy): bind_between's connector, bent round the pillar (an active obstacle), has its minimum
    inside the scanned range; the energies of the exterior optima at 0.1 % shorter and longer
    lengths, solved here afresh, are higher. (Between parallel tunnels, multi_tunnel and field_two,
    the energy falls toward the straight chord and the length is the scan's shortest, 1.01 chords.)"""
    leg = next(l for l in pl.legs if l.kind == "connector")
    fam = pl.link_family
    start, end = pl.legs[0].exit, (pb.tunnels[1].entrance, pb.tunnels[1].heading)
    chord = float(np.hypot(*(end[0] - start[0])))
    assert 1.02 * chord < leg.length < 1.79 * chord  # not at an end of the scan
    c = np.array(leg.pieces[0].coeffs)

    def energy(length):
        res, _, _ = pl.solve_segment("between", length, start, end, x0=c)
        x = np.asarray(res.coeffs)
        return length * float(x @ fam.energy_matrix(length) @ x)

    e0 = energy(leg.length)
    assert e0 == pytest.approx(leg.length * float(c @ fam.energy_matrix(leg.length) @ c), rel=1e-9)
    for f in (0.999, 1.001):
        assert energy(f * leg.length) > e0


def test_the_layout_of_eq_10_by_hand():
    """Two tunnels of lengths 0.3 and 0.2 joined by a connector of 0.1, L = 1: the segments at
    depths before, inside and past every leg, against arc lengths worked out by hand."""
    from snakeopt.planner import Leg, layout

    legs = [Leg("tunnel", 0, 0.0, 0.3, (), None, None), Leg("connector", 0, 0.3, 0.1, (), None, None),
            Leg("tunnel", 1, 0.4, 0.2, (), None, None)]
    row = lambda d: [(r, k, round(a, 12), round(b, 12)) for r, k, a, b, _ in layout(1.0, legs, d)]
    assert row(0.0) == [("base", "exterior", 0.0, 1.0)]
    assert row(0.2) == [("base", "exterior", 0.0, 0.8), ("tunnel", "interior", 0.8, 1.0)]
    assert row(0.35) == [("base", "exterior", 0.0, 0.65), ("tunnel", "interior", 0.65, 0.95),
                         ("connector", "interior", 0.95, 1.0)]
    assert row(0.4) == [("base", "exterior", 0.0, 0.6), ("tunnel", "interior", 0.6, 0.9),
                        ("connector", "interior", 0.9, 1.0)]  # at the connector's end: still on it
    assert row(0.5) == [("base", "exterior", 0.0, 0.5), ("tunnel", "interior", 0.5, 0.8),
                        ("between", "exterior", 0.8, 0.9), ("tunnel", "interior", 0.9, 1.0)]
    assert row(0.75) == [("base", "exterior", 0.0, 0.25), ("tunnel", "interior", 0.25, 0.55),
                         ("between", "exterior", 0.55, 0.65), ("tunnel", "interior", 0.65, 0.85),
                         ("tip", "exterior", 0.85, 1.0)]
    assert row(1.0) == [("tunnel", "interior", 0.0, 0.3), ("between", "exterior", 0.3, 0.4),
                        ("tunnel", "interior", 0.4, 0.6), ("tip", "exterior", 0.6, 1.0)]
    # within 1e-12 L of a leg's end the depth is at it: no sliver segment
    assert row(0.3 + 1e-13) == row(0.3) == [("base", "exterior", 0.0, 0.7), ("tunnel", "interior", 0.7, 1.0)]


def _to_end(text, length=None):
    import re

    text = re.sub(r"depth = \[[^\]]*\]", 'depth = [0.0, "end"]', text)
    return text if length is None else text.replace("length = 1.0", f"length = {float(length)!r}", 1)


def test_a_schedule_that_runs_to_the_end_of_the_path():
    """``depth = [0.0, "end"]``: the last frame is where the tip leaves the last tunnel (the path's
    end, found with the connector), solution.json records that depth and reads back."""
    from snakeopt.solution import Solution

    text = (ROOT / "problems" / "multi_tunnel.toml").read_text()
    pb = parse_problem(_to_end(text), "end.toml").with_options(steps=4)
    assert pb.schedule.depth == (0.0, None)
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    end = sol.legs[-1][2] + sol.legs[-1][3]
    assert [f.depth for f in sol.frames] == pytest.approx(np.linspace(0.0, end, 4).tolist(), rel=0, abs=1e-15)
    # the tip of the last frame is at the second tunnel's exit
    f = sol.frames[-1]
    assert np.allclose([f.x1[-1], f.x2[-1]], pb.tunnels[1].exit()[0], rtol=0, atol=1e-9)
    back = Solution.from_dict(json.loads(json.dumps(sol.to_dict())))
    assert back.definition.schedule.depth == (0.0, end)
    with pytest.raises(ProblemError, match=r'^bad.toml: schedule.depth\[1\]: expected a number or "end", found str'):
        parse_problem(_to_end(text).replace('"end"]', '"later"]'), "bad.toml")


def test_a_path_too_long_for_the_arm_is_refused_when_planned():
    """The loader checks a path by its chords (connectors are at least their chord); the planner
    checks it with the connectors solved. A manipulator halfway between the two lengths loads and is
    refused by the planner in one line naming the key."""
    text = (ROOT / "problems" / "multi_tunnel.toml").read_text()
    pb = parse_problem(_to_end(text))
    pl = Planner(pb)
    end = pl.depths()[-1]
    t0, t1 = pb.tunnels
    chord = float(np.hypot(*(t0.entrance - pb.base_position)))
    need = chord + t0.length + float(np.hypot(*(t1.entrance - t0.exit()[0]))) + t1.length
    assert need < end + chord - 1e-3
    length = (need + end + chord) / 2
    short = parse_problem(_to_end(text, length), "short.toml")  # loads: the chords fit
    with pytest.raises(ProblemError, match=r'^short.toml: schedule.depth\[1\]: "end" is depth 0.6\d+ \(the end of '
                                           r"the tip's path\), which leaves a base segment"):
        Planner(short).plan()


def test_the_arm_radius_is_the_obstacles_grown_by_it():
    """[manipulator] radius r: the backbone keeps r + margin. A second formulation of the same
    problem -- radius 0, the circle grown by r and the rectangle offset by r (its edges are what the
    backbone meets) -- gives the same frames to 1e-9; the constraints bind (the clearance is r +
    margin in the frames with active obstacle rows), and the radius-0 plan fails the radius
    problem's certificate."""
    import shapely

    from snakeopt.tunnel import circle_obstacle, polygon_obstacle

    base = load_problem("bind_pinch").with_options(steps=16, clearance=0.01)
    r = 0.006
    A = validate_problem(replace(base, radius=r))
    assert A.backbone_clearance == pytest.approx(0.016, rel=0, abs=1e-15)
    grown = []
    for ob in base.obstacles:
        if ob.kind == "circle":
            grown.append(circle_obstacle(ob.center, ob.radius + r))
        else:
            g = shapely.Polygon(ob.vertices).buffer(r, join_style="mitre")
            grown.append(polygon_obstacle(np.asarray(g.exterior.coords)[:-1]))
    B = validate_problem(replace(base, obstacles=tuple(grown)))
    pa, pb_ = Planner(A), Planner(B)
    sa, sb = pa.plan(), pb_.plan()
    assert sa.success and sb.success
    for fa, fb in zip(sa.frames, sb.frames):
        assert np.allclose(fa.x1, fb.x1, rtol=0, atol=1e-9) and np.allclose(fa.x2, fb.x2, rtol=0, atol=1e-9)
        assert fa.certificate["margin"] == pytest.approx(0.016, rel=0, abs=1e-15)
    active = [f for f in sa.frames if any(a["obstacles"] for a in f.active)]
    assert len(active) >= len(sa.frames) // 2
    for f in active:
        assert f.certificate["clearance"] == pytest.approx(0.016, rel=0, abs=1e-6)
    s0 = Planner(base).plan()
    assert min(f.certificate["clearance"] for f in s0.frames) < 0.016 - 1e-3  # radius 0 comes closer
    worst = min(s0.frames, key=lambda f: f.certificate["clearance"])
    cert = certify_frame(pa, worst).certificate
    assert not cert.ok and any("below the margin 0.016" in v for v in cert.violations)


def test_a_snap_fails_the_planar_plan_with_its_depth(monkeypatch):
    """The planner's jump screen (:func:`snakeopt.continuation.screen_jump`, tested on closed forms
    in test_continuation) wired to the planar frames: every backbone beyond depth 0.2371 is moved
    0.2 along x1, a jump the motion check reads as 0.2 / 0.05 + about 1 = 5 per unit depth at this
    schedule's steps of 0.05, under its 10. The step stands out from the one before (about 1),
    its middles are solved from copies of the warm starts, and the plan fails naming the depths
    that bracket the jump, 2**-2 of the step apart."""
    import re

    real = Planner.frame

    def frame(self, k, depth, state):
        f = real(self, k, depth, state)
        return replace(f, x1=f.x1 + 0.2) if depth > 0.2371 else f

    monkeypatch.setattr(Planner, "frame", frame)
    sol = Planner(load_problem(ROOT / "problems" / "s_bend.toml").with_options(steps=6, depth=(0.1, 0.35))).plan()
    assert not sol.success and len(sol.frames) == 3
    m = re.fullmatch(r"step 3 \(depth 0\.25\): the shape jumps between depths ([\d.]+) and ([\d.]+) \(([\d.]+) per unit "
                     r"depth over 0\.0125, ([\d.]+) over twice that\): a snap, .*", sol.message)
    assert m, sol.message
    lo, hi, fast, slow = map(float, m.groups())
    # the rates: the jump over the half step, plus the backbone's own motion (at most 2 per unit depth)
    assert (lo, hi) == (0.225, 0.2375) and 0.2 / 0.0125 <= fast <= 0.2 / 0.0125 + 2 and 0.2 / 0.025 <= slow <= 0.2 / 0.025 + 2
    assert fast > TOLERANCES["motion"]

"""Obstacle avoidance that binds: planted solutions, multipliers, the certifier's negative cases."""

import functools
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from snakeopt.avoidance import (CLEARANCE_TOL, KAPPA_RTOL, BlockedError, ExteriorSpec, solve_exterior,
                                solve_multistart, starts)
from snakeopt.certify import certify_frame
from snakeopt.clearance import Geometry
from snakeopt.curve import Curve, ModalPiece, kappa_peaks
from snakeopt.exterior import ExteriorNLP
from snakeopt.pose import wrap_angle
from snakeopt.modes import mode_family
from snakeopt.planner import Planner
from snakeopt.problem import load_problem, parse_problem
from snakeopt.tunnel import circle_obstacle, polygon_obstacle

from conftest import ROOT, plans

FAM = mode_family("fourier", 6)
NLP = {}


def _nlp(kbound=True):
    if kbound not in NLP:
        NLP[kbound] = ExteriorNLP(FAM, panels=16, kappa_bound=kbound)
    return NLP[kbound]


def _solve(obstacles, end, kmax, margin=0.01, length=1.0):
    geo = Geometry(SimpleNamespace(obstacles=tuple(obstacles), tunnels=()))
    spec = ExteriorSpec(length=length, start=(np.zeros(2), 0.0), end=end, margin=margin, kmax=kmax, label="planted")
    nlp = _nlp(math.isfinite(kmax))
    # both branches of eq 8, one period: the planner's other starts are left out for the suite's time
    return solve_multistart(nlp, geo, spec, starts(nlp.family, spec, periods=(1,))), geo, spec


def _planted_case(rng):
    """A feasible shape, the free optimum to its end pose, and obstacles that cut the optimum but
    keep the margin (plus half the gap) from the planted shape."""
    for _ in range(50):
        a = np.concatenate([[rng.uniform(-2, 2)], rng.normal(0.0, 4.0, FAM.count - 1)])
        planted = Curve((ModalPiece(FAM, tuple(a), 1.0),))
        s = np.linspace(0, 1, 400)
        P = planted.position(s)
        if not shapely.LineString(P).is_simple or P[-1][1] < 0.3:  # ends ahead of the base
            continue
        end = planted.end_frame()
        kmax = 1.2 * kappa_peaks(planted.pieces[0]).upper
        try:
            (free, _, _), _, _ = _solve((), end, math.inf)
        except BlockedError:  # no free optimum from the cold starts: not a case for this test
            continue
        opt = Curve((ModalPiece(FAM, tuple(free.coeffs), 1.0),)).position(s)
        line = shapely.LineString(P)
        gap = np.array([shapely.distance(line, shapely.Point(q)) for q in opt])
        obstacles = []
        for i in rng.permutation(np.flatnonzero((gap > 0.05) & (s > 0.1) & (s < 0.9))):
            c = opt[i]
            r = min(0.5 * (gap[i] - 0.01), 0.12)
            if np.hypot(*c) <= r + 0.02 or np.hypot(*(c - P[-1])) <= r + 0.02:
                continue
            if any(np.hypot(*(c - o[0])) < o[1] + r + 0.02 for o in obstacles):
                continue
            obstacles.append((c, r))
            if len(obstacles) == 2:
                break
        if not obstacles:
            continue
        obs = [circle_obstacle(obstacles[0][0], obstacles[0][1])]
        if len(obstacles) > 1:  # the second one a square inside the circle of the same size
            c, r = obstacles[1]
            h = r / math.sqrt(2)
            obs.append(polygon_obstacle([c + (-h, -h), c + (h, -h), c + (h, h), c + (-h, h)]))
        return planted, end, kmax, free, obs
    raise RuntimeError("no planted case")


def _planted_run(cases):
    """The first ``cases`` planted cases of the seeded sequence, each solved and, where solved,
    checked independently; (solved count, failures)."""
    rng = np.random.default_rng(20261213)
    ok, failures = 0, []
    for k in range(cases):
        planted, end, kmax, free, obs = _planted_case(rng)
        try:
            (res, state, p), geo, spec = _solve(obs, end, kmax)
        except BlockedError as exc:
            failures.append((k, str(exc)))
            continue
        piece = ModalPiece(FAM, tuple(res.coeffs), 1.0)
        c = Curve((piece,))
        pe, the = c.end_frame()
        # independent checks: the end pose, clearance at a 10x denser start and the curvature bound
        assert np.hypot(*(pe - end[0])) <= 1e-9 and abs(wrap_angle(the - end[1])) <= 1e-9
        rep = geo.curve_clearance(c.position, 0.0, 1.0, kbound=kmax, floor=0.01, tol=CLEARANCE_TOL, n0=160)
        assert rep.worst >= 0.01 - CLEARANCE_TOL and rep.lower >= 0.01 - 2 * CLEARANCE_TOL
        assert kappa_peaks(piece, threshold=kmax).upper <= kmax * (1 + KAPPA_RTOL)
        # the constrained optimum is never below the free one reached from it (the problem is not
        # convex: the free multistart optimum may be a different, higher local minimum)
        geo0 = Geometry(SimpleNamespace(obstacles=(), tunnels=()))
        spec0 = replace(spec, kmax=math.inf)
        free_here = solve_exterior(_nlp(False), geo0, spec0, res.coeffs)[0]
        assert res.objective >= free_here.objective - 1e-9 * free_here.objective
        ok += 1
    return ok, failures


def test_the_first_planted_solutions_are_found_and_certified():
    # the suite's share of the statistic below: its first 12 cases (measured: all 12 solved)
    ok, failures = _planted_run(12)
    assert ok == 12, failures


@pytest.mark.gate
def test_planted_solutions_are_found_and_certified():
    # 200 cases, about 340 s: a gate test (.ci/run runs it after the suite)
    cases = 200
    ok, failures = _planted_run(cases)
    rate = ok / cases
    print(f"planted-solution success rate {rate:.3f} ({ok}/{cases}); failures: {failures}")
    # the binding-constraints issue asks for 98 %; measured 99.5 % (199/200) with these two starts
    # and the two turning the other way round to the end heading, the restarts after a slip, the
    # curvature continuation and the obstacle homotopy with its side starts (95.5 % when eq 11 was
    # imposed on the wrapped heading only: a shape turning by -3.19 rad was asked to turn +3.09)
    assert rate >= 0.98, failures


def test_an_end_heading_past_pi_is_reached_on_the_branch_the_shape_turns():
    """A circular arc turning -3.2 rad (beyond -pi: the wrapped relative heading is +3.083). Its
    turning is the branch of eq 11 to impose: among shapes turning by T, int kappa^2 >= T^2 / l
    (Cauchy-Schwarz) with equality for the constant curvature, so from a nearby start the optimum
    is the arc itself, energy 3.2^2. The cold starts include shapes turning the other way round."""
    T = -3.2
    arc = Curve((ModalPiece(FAM, (T,) + (0.0,) * (FAM.count - 1), 1.0),))
    end = arc.end_frame()
    geo = Geometry(SimpleNamespace(obstacles=(), tunnels=()))
    spec = ExteriorSpec(length=1.0, start=(np.zeros(2), 0.0), end=end, margin=0.01, kmax=1.2 * abs(T), label="arc")
    assert abs(wrap_angle(end[1]) - (T + 2 * math.pi)) <= 1e-12
    nlp = _nlp(True)
    x0 = np.array([T, 0.3, -0.2, 0.1, 0.0, 0.1])
    res, _, _ = solve_exterior(nlp, geo, spec, x0)
    assert abs(res.objective - T ** 2) <= 1e-9 * T ** 2
    assert np.allclose(res.coeffs, [T, 0, 0, 0, 0, 0], rtol=0, atol=1e-6)
    cands = starts(nlp.family, spec, periods=(1,))
    turns = [float(FAM.theta(np.array([1.0]), 1.0, x)[0]) for x in cands]
    assert len(cands) == 4 and min(turns) <= T + 1e-9 and max(turns) >= -1e-9, turns


def test_multipliers_are_the_derivative_of_the_optimal_energy():
    # the pinch of the issue: the base segment between two circles, at depth 0
    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    pl = Planner(pb)
    t = pb.tunnels[0]

    def energy(margin, kmax=pb.max_curvature, x0=None):
        # the neighbouring margins' optima by a local solve from this one (the envelope theorem is
        # about one local optimum; the multistart is run once, at the problem's own margin)
        pl.margin, pl.kmax = margin, kmax
        res, st, p = pl.solve_segment("base", pb.length, (pb.base_position, pb.base_heading),
                                      (t.entrance, t.heading), x0=None if x0 is None else x0.coeffs)
        return res

    m = pb.clearance_margin
    res = energy(m)
    energy = functools.partial(energy, x0=res)
    nlp = pl.nlp("base")
    lam = np.abs(res.multipliers[nlp.n_eq:])
    lam_obs, lam_k = lam[nlp.n_kappa:], lam[: nlp.n_kappa]
    assert res.active["obstacles"] >= 1 and np.sum(lam_obs) > 1.0
    # g = |x - c| - (r + margin) >= 0: dE*/dmargin = sum of the obstacle multipliers (> 0: active)
    d = 1e-5
    fd = (energy(m + d).objective - energy(m - d).objective) / (2 * d)
    assert fd == pytest.approx(float(np.sum(lam_obs)), rel=1e-6)  # measured 1.2e-10 (1.5e-3 by multistarts)
    # the curvature bound is inactive here: zero multipliers, and the energy does not move with it
    assert np.all(lam_k <= 1e-8)
    fd_k = (energy(m, 1.01 * pb.max_curvature).objective - energy(m, 0.99 * pb.max_curvature).objective)
    assert abs(fd_k) <= 1e-8 * res.objective


def test_curvature_multipliers_are_the_derivative_of_the_optimal_energy():
    pb = load_problem(ROOT / "problems" / "bind_kappa.toml")
    pl = Planner(pb)
    t = pb.tunnels[0]
    K = pb.max_curvature

    def solve(kmax, x0=None):
        pl.kmax = kmax  # the neighbouring bounds' optima by a local solve from this one, as above
        return pl.solve_segment("base", pb.length, (pb.base_position, pb.base_heading), (t.entrance, t.heading),
                                x0=None if x0 is None else x0.coeffs)[0]

    res = solve(K)
    solve = functools.partial(solve, x0=res)
    nlp = pl.nlp("base")
    lam_k = np.abs(res.multipliers[nlp.n_eq:nlp.n_eq + nlp.n_kappa])
    assert res.active["curvature"] >= 1
    # g = kappa / kmax in [-1, 1]: dE*/dkmax = -sum |lambda_k| / kmax (negative: the bound binds)
    d = 1e-3 * K
    fd = (solve(K + d).objective - solve(K - d).objective) / (2 * d)
    assert fd < 0
    # measured 5.4e-4 (2.4 % by multistarts at K +- d): the active set moves with K
    assert fd == pytest.approx(-float(np.sum(lam_k)) / K, rel=5e-3)


@pytest.fixture(scope="module")
def paper_frame():
    pb = load_problem(ROOT / "problems" / "paper_fig5.toml").with_options(steps=3)
    pl = Planner(pb)
    sol = pl.plan()
    assert sol.success
    return pb, pl, sol.frames[0]


def test_certifier_rejects_a_frame_that_crosses_an_obstacle(paper_frame):
    pb, pl, f = paper_frame
    assert certify_frame(pl, f).certificate.violations == ()
    # the same frame (eqs 11-12 still met) against a field with a circle on the base segment
    p = f.curve.position(np.array([0.3]))[0]
    pb2 = replace(pb, obstacles=pb.obstacles + (circle_obstacle(p + (0.01, 0.0), 0.02),))
    pl2 = Planner(pb2)
    pl2.build_legs()
    cert = certify_frame(pl2, f).certificate
    assert cert["residual"] <= 1e-9
    assert any(v.startswith("collision") for v in cert["violations"])


def test_certifier_does_not_trust_the_contacts_it_is_given(solved):
    """The planner's contacts only seed the certificate's clearance search: moved anywhere, or
    on a frame that crosses an obstacle, they change neither its figure nor its verdict."""
    pb, pl, sol = solved["bind_pinch"]
    f = sol.frames[len(sol.frames) // 2]
    assert any(a.get("contacts") for a in f.active)
    honest = certify_frame(pl, f).certificate
    moved = tuple(dict(a, contacts=(0.013, 0.5 * pb.length)) for a in f.active)
    lying = certify_frame(pl, replace(f, active=moved)).certificate
    assert honest.ok and lying.ok and honest["violations"] == lying["violations"] == ()
    assert np.allclose(lying["clearance"], honest["clearance"], rtol=0, atol=1e-9 * pb.length)
    s = f.active[0]["contacts"][0]
    p = f.curve.position(np.array([s]))[0]
    pb2 = replace(pb, obstacles=pb.obstacles + (circle_obstacle(p, 0.005),))
    pl2 = Planner(pb2)
    pl2.build_legs()
    cert = certify_frame(pl2, replace(f, active=moved)).certificate
    assert any(v.startswith("collision") for v in cert["violations"])


def test_certifier_rejects_a_frame_closer_than_the_margin(paper_frame):
    pb, pl, f = paper_frame
    s = 0.3
    p = f.curve.position(np.array([s]))[0]
    th = f.curve.theta(np.array([s]))[0]
    n = np.array([math.cos(th), -math.sin(th)])  # the backbone's normal there
    m = pb.clearance_margin
    for gap, bad in ((m / 2, True), (m + 1e-6, False)):
        # a small circle beside the backbone, ``gap`` from it: inside the margin, or just outside
        pb3 = replace(pb, obstacles=pb.obstacles + (circle_obstacle(p + n * (0.005 + gap), 0.005),))
        pl3 = Planner(pb3)
        pl3.build_legs()
        cert = certify_frame(pl3, f).certificate
        assert cert["clearance"] <= gap + 1e-12
        assert any("below the margin" in v for v in cert["violations"]) == bad


def test_certifier_rejects_curvature_overshoot_between_samples():
    pb = load_problem(ROOT / "problems" / "bind_kappa.toml").with_options(steps=2)
    pl = Planner(pb)
    sol = pl.plan()
    assert sol.success
    f = sol.frames[0]
    sampled = float(np.max(np.abs(f.kappa)))  # the frame's own 201 samples
    true = kappa_peaks(f.curve.pieces[0]).upper
    assert true > sampled * (1 + 1e-8)  # the peak lies between the samples
    for bound, bad in ((sampled * (1 + 1e-12), True), (true * (1 + 1e-8), False)):
        pl2 = Planner(replace(pb, max_curvature=bound))
        pl2.build_legs()
        v = certify_frame(pl2, f).certificate["violations"]
        assert any("exceeds max_curvature" in x for x in v) == bad
        if bad:  # the violation names the segment where the peak is (bind_kappa's base segment)
            assert any(x.endswith("(base segment)") for x in v if "kappa" in x)


def test_certifier_rejects_a_backbone_that_crosses_itself(paper_frame):
    pb, pl, f = paper_frame
    g = f.segments[0]
    # a base segment that curls into a loop (a full turn and more), the rest as it was
    loop = ModalPiece(FAM, (2.4 * math.pi / g.s1,) + (0.0,) * (FAM.count - 1), g.s1)
    curve = Curve((loop,) + f.curve.pieces[1:], origin=pb.base_position, heading=pb.base_heading)
    assert not shapely.LineString(curve.position(np.linspace(0, pb.length, 2000))).is_simple
    cert = certify_frame(pl, replace(f, curve=curve)).certificate
    assert "the backbone crosses itself" in cert["violations"]


#: the binding library problems; bind_between (25 s to plan) is a gate test, as in conftest.SUITE_PLANS
BIND = plans(["bind_pinch", "bind_kappa", "bind_between", "bind_goal", "bind_tip_kappa"])


@pytest.mark.parametrize("name", BIND)
def test_library_problems_bind_in_most_frames(solved, name):
    pb, pl, sol = solved[name]
    assert sol.success, sol.message
    active = [f for f in sol.frames if any(a["obstacles"] + a["curvature"] for a in f.active)]
    assert len(active) > len(sol.frames) / 2


@pytest.mark.parametrize("name", BIND)
def test_margin_and_bound_hold_on_a_ten_times_denser_resampling(solved, name):
    pb, pl, sol = solved[name]
    walls = [shapely.LineString(w) for t in pb.tunnels for w in t.walls()]
    for f in sol.frames[:: max(1, len(sol.frames) // 8)]:
        for g in f.segments:
            if g.kind != "exterior":
                continue
            # the certificate starts from 16 chords a segment: here 160 points, exact distances
            s = np.linspace(g.s0, g.s1, 161)
            P = f.curve.position(s)
            for ob in pb.obstacles:
                if ob.kind == "circle":
                    d = np.hypot(*(P - ob.center).T) - ob.radius
                else:
                    d = shapely.distance(ob.geometry, shapely.points(P))
                assert np.min(d) >= pb.clearance_margin - CLEARANCE_TOL
            for w in walls:
                assert np.min(shapely.distance(w, shapely.points(P))) >= pb.clearance_margin - 2e-9
            k = np.abs(f.curve.kappa(np.linspace(g.s0, g.s1, 10 * 64 + 1)))
            if math.isfinite(pb.max_curvature):
                assert np.max(k) <= pb.max_curvature * (1 + KAPPA_RTOL)


@pytest.mark.gate
def test_blocked_step_names_the_constraint_and_what_would_help():
    pb = load_problem(ROOT / "problems" / "bind_kappa.toml").with_options(depth=(0.0, 0.3), steps=12)
    sol = Planner(pb).plan()
    assert not sol.success
    assert "blocked by the curvature bound" in sol.message and "a larger max_curvature" in sol.message
    assert sol.message.startswith("step ") and "base (exterior 1) segment" in sol.message
    assert sol.frames  # the frames solved so far are kept


PINCH = """
name = "issue-pinch"
[manipulator]
length = 1.0
links = 10
max_curvature = 60.0
[base]
position = [0.0, 0.0]
[[tunnels]]
entrance = [0.0, 0.4]
width = 0.05
pieces = [ { arc = 0.2, curvature = -15.707963267948966 }, { arc = 0.2, curvature = 15.707963267948966 },
           { arc = 0.2, curvature = -15.707963267948966 } ]
[[obstacles]]
circle = [0.36, 0.2, 0.08]
[[obstacles]]
circle = [-0.36, 0.2, 0.08]
[exterior]
modes = "fourier"
count = 8
[schedule]
steps = 11
depth = [0.0, 0.4]
"""


def test_the_issues_pinch_between_two_circles_solves_within_the_margin():
    # the first case of the binding-constraints issue: stopped at step 0, infeasible by linearization
    pb = parse_problem(PINCH)
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    assert min(f.clearance for f in sol.frames) >= pb.clearance_margin - CLEARANCE_TOL
    assert sol.frames[0].active[0]["obstacles"] >= 1


def test_the_readme_tutorial_with_a_far_goal_keeps_the_bound():
    # the third case: the tutorial with [goal] position = [5, 5] stopped at step 33 (|kappa| 30.0033)
    import re

    text = (ROOT / "README.md").read_text().split("<!-- tutorial-problem -->")[1].split("```toml")[1].split("```")[0]
    text = re.sub(r"position = \[0.45, 0.40\]", "position = [5.0, 5.0]", text)
    pb = parse_problem(text)
    sol = Planner(pb).plan()
    assert sol.success, sol.message
    assert max(f.certificate["kappa_bound"] for f in sol.frames) <= pb.max_curvature * (1 + KAPPA_RTOL)
    assert any(a["curvature"] for f in sol.frames for a in f.active)


def test_exchange_slots_keep_the_worst_points_when_full():
    from snakeopt.avoidance import _pick

    nlp = _nlp()
    cands = [(0.001 * (k + 0.5), -k) for k in range(nlp.exchange + 5)]  # score: smaller is worse
    fixed = np.arange(1, nlp.panels + 1) / nlp.panels
    out = _pick(cands, fixed, nlp.exchange, 1.0)
    assert len(out) == nlp.exchange
    assert set(out) == {u for u, _ in sorted(cands, key=lambda c: c[1])[: nlp.exchange]}
    # a candidate on a fixed sample is left out (it is constrained already)
    assert _pick([(fixed[3], -1.0)], fixed, nlp.exchange, 1.0) == ()


# planted case 11 of the seeded test above (inputs rounded to 8 digits): neither start nor the
# curvature continuation gets out of the obstacles; the obstacle homotopy does
GROW_CASE = dict(
    circle=((0.28043559, 0.61423377), 0.03877401839982473),
    square=[(0.3060549032943215, 0.39881117829062873), (0.4129685222263114, 0.39881117829062873),
            (0.4129685222263114, 0.5057247972226188), (0.3060549032943215, 0.5057247972226188)],
    end=(np.array([0.07890492, 0.62904977]), -1.836047825297681), kmax=12.285307167712077)


def test_the_obstacle_homotopy_finds_what_the_starts_miss():
    import snakeopt.avoidance as av

    c = GROW_CASE
    obs = [circle_obstacle(np.array(c["circle"][0]), c["circle"][1]), polygon_obstacle(c["square"])]
    # the restarts after a slip and the local reduction now find this case from the first starts
    # (test below), so the homotopy is run on its own, from the same starts: it must find it too
    geo = Geometry(SimpleNamespace(obstacles=tuple(obs), tunnels=()))
    spec = ExteriorSpec(length=1.0, start=(np.zeros(2), 0.0), end=c["end"], margin=0.01, kmax=c["kmax"],
                        label="planted")
    nlp = _nlp(True)
    found = av._grow(nlp, geo, spec, starts(nlp.family, spec, periods=(1,)))
    assert found is not None
    res, state, p = found
    piece = ModalPiece(FAM, tuple(res.coeffs), 1.0)
    curve = Curve((piece,))
    pe, the = curve.end_frame()
    assert np.hypot(*(pe - c["end"][0])) <= 1e-9 and abs(wrap_angle(the - c["end"][1])) <= 1e-9
    rep = geo.curve_clearance(curve.position, 0.0, 1.0, kbound=c["kmax"], floor=0.01, tol=CLEARANCE_TOL, n0=160)
    assert rep.lower >= 0.01 - 2 * CLEARANCE_TOL  # shapely-independent check: dense polyline distances too
    P = curve.position(np.linspace(0, 1, 4001))
    for o in obs:
        assert np.min(o.signed_distance(P)) >= 0.01 - 1e-9
    assert kappa_peaks(piece, threshold=c["kmax"]).upper <= c["kmax"] * (1 + KAPPA_RTOL)
    assert res.active["obstacles"] >= 1  # it binds


# -- the exchange's own steps: prediction, Newton steps, restarts after a slip, other sides -------------

def test_the_prediction_is_exact_for_contacts_quadratic_in_the_length():
    """Three solves of a contact u(l) = q(l), q quadratic, predict the fourth exactly (Lagrange
    through three points); with only two, the linear extrapolation misses by q'' dl^2."""
    import snakeopt.avoidance as A

    q = lambda l: 0.3 + 0.2 * l - 0.15 * l ** 2  # noqa: E731
    ls = [0.60, 0.62, 0.64]
    st = A.ExteriorState(np.zeros(3), np.zeros(0), None, None, (q(ls[2]),), (), True, 1.0, ls[2],
                         trail=((ls[0], (q(ls[0]),)), (ls[1], (q(ls[1]),))))
    (u,) = A._predict(st, 0.66)
    assert abs(u - q(0.66)) <= 1e-14
    st2 = replace(st, trail=st.trail[1:])
    (u2,) = A._predict(st2, 0.66)
    assert abs(u2 - q(0.66)) == pytest.approx(0.15 * 0.02 * 0.04, rel=1e-6)  # q'' / 2 (l - l1)(l - l2)
    # a jump in the length (a new leg): nothing is extrapolated
    assert A._predict(st, 0.9) == st.exchange


def test_the_first_move_of_a_point_is_a_newton_step_with_the_last_slope():
    """F(u) = m(u) - u linear with slope sigma: with the slope of the step before, one step lands on
    the fixed point u*; without it the point only moves to m (linear convergence); with a pair of
    this round's history the secant is exact too."""
    import snakeopt.avoidance as A

    sigma, ustar, h, l = -1.5, 0.4, 1 / 32, 1.0
    m = lambda u: u + sigma * (u - ustar)  # noqa: E731
    u0 = 0.40001
    out, pairs, measured = A._track([(m(u0), 0.01)], (u0,), [], h, l, slopes=((0.40002, sigma),))
    assert abs(out[0][0] - ustar) <= 1e-15 and measured == [(out[0][0], sigma)]
    out, _, measured = A._track([(m(u0), 0.01)], (u0,), [], h, l)
    assert out[0][0] == m(u0) and measured == []
    u1 = m(u0)
    out, _, measured = A._track([(m(u1), 0.01)], (u1,), pairs, h, l)
    assert abs(out[0][0] - ustar) <= 1e-15 and measured[0][1] == pytest.approx(sigma, rel=1e-9)


def test_a_held_point_ends_on_its_contact_and_only_within_its_window(monkeypatch):
    """bind_pinch's base segment at depth 0 touches the circle at one point, which the solve holds.
    Started 0.01 off, the held point ends on the contact, where a dense search of the exact distance
    puts it too, and the multiplier of the equality that holds it vanishes. With its quadrature
    started three panels away (outside the window of one panel before and two after) IPOPT holds it
    at the window's end by bending the shape: that multiplier is large, which solve_exterior refuses
    (HELD_MULTIPLIER_RTOL); a held solve refused or failed is solved again with fixed points: the
    same optimum (or its mirror image: see test_mirror_images_are_decided_by_the_shapes)."""
    import snakeopt.avoidance as A

    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    pl = Planner(pb)
    t = pb.tunnels[0]
    args = ("base", pb.length, (pb.base_position, pb.base_heading), (t.entrance, t.heading))
    res, st, p = pl.solve_segment(*args)
    nlp = pl.nlp("base")
    l, P = pb.length, nlp.panels
    (u_star,) = res.active["contacts"]
    assert p.xw[0, 0] == 1.0  # held
    # the exact distance along the backbone, minimized densely (an independent location of the contact)
    curve = Curve((ModalPiece(nlp.family, tuple(res.coeffs), l),), origin=pb.base_position, heading=pb.base_heading)
    dist = lambda u: float(np.min(pl.geometry.point_distances(curve.position(np.atleast_1d(u)))))  # noqa: E731
    from scipy.optimize import minimize_scalar

    u_scan = minimize_scalar(dist, bounds=(u_star - 0.05, u_star + 0.05), method="bounded",
                             options={"xatol": 1e-10}).x
    assert abs(u_scan - u_star) <= 1e-6
    q = replace(p, xpts=nlp.exchange_params((u_star + 0.01,), l))
    r = nlp.solve(q, st.coeffs, st.multipliers, screen=False)
    assert r.success and abs(r.points[0] * l - u_star) <= 1e-9
    assert np.allclose(r.coeffs, res.coeffs, rtol=0, atol=1e-8)
    lam_max = float(np.max(np.abs(r.multipliers)))
    assert abs(r.point_multipliers[0]) <= A.HELD_MULTIPLIER_RTOL * lam_max
    q = replace(q, xpts=nlp.exchange_params((u_star + 3 * l / P,), l))
    far = nlp.solve(q, st.coeffs, st.multipliers, screen=False)
    assert abs(far.points[0] - (9 + 2) / P) <= 1e-9  # the end of its window, not the contact
    assert abs(far.point_multipliers[0]) > 1e3 * A.HELD_MULTIPLIER_RTOL * float(np.max(np.abs(far.multipliers)))
    assert far.objective > res.objective * (1 + 1e-3)
    # solve_exterior's way out: a held solve that fails is solved again with the points fixed
    solve = type(nlp).solve
    failed = []

    def fail_held(self, p, *a, **k):
        if np.any(p.xw != 0) and not failed:
            failed.append(1)
            return replace(solve(self, p, *a, **k), success=False)
        return solve(self, p, *a, **k)

    monkeypatch.setattr(type(nlp), "solve", fail_held)
    res2, _, _ = pl.solve_segment(*args)
    assert failed and abs(res2.objective - res.objective) <= 1e-9 * res.objective
    # bind_pinch is symmetric under the reflection y -> 0.4 - y with s -> l - s (ends and obstacles
    # level with the middle): the same optimum, or its mirror image with the contact at l - u
    c, c2 = np.asarray(res.active["contacts"]), np.asarray(res2.active["contacts"])
    assert np.allclose(c2, c, rtol=0, atol=1e-9) or np.allclose(c2, (l - c)[::-1], rtol=0, atol=1e-9)


@pytest.mark.gate
def test_active_steps_take_one_solve(monkeypatch):
    """bind_pinch at its 100 steps: with the exchange points held on their contacts (the local
    reduction) an active step takes one solve (measured: 99 of 100 steps); with the points fixed
    and moved between solves (contacts predicted quadratically, Newton and secant steps) three."""
    import snakeopt.avoidance as A

    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    medians = []
    for hold in (True, False):
        monkeypatch.setattr(A, "HOLD_CONTACTS", hold)
        sol = Planner(pb).plan()
        assert sol.success
        rounds = [a["rounds"] for f in sol.frames[3:] for a in f.active if a["obstacles"]]
        assert len(rounds) >= 50
        medians.append(float(np.median(rounds)))
    assert medians[0] == 1 and medians[1] >= 3, medians


# planted case 58 of the planted-solution test (seed 20261213), written out
CASE58 = dict(a=[-0.697992217335786, 0.11904114555568884, -1.887758503599068, -3.0826983401788417,
                 1.8787272686022922, 4.426083424703258],
              end=(np.array([-0.4491239835395414, 0.7920080633627405]), -1.8997766061819903), kmax=10.35520469668664,
              obs=(circle_obstacle([-0.1477135681601042, 0.5713670646985661], 0.026560322850268495),
                   polygon_obstacle([[-0.20622711330009175, 0.6252428860424987], [-0.1694000701532667, 0.6252428860424987],
                                     [-0.1694000701532667, 0.6620699291893236], [-0.20622711330009175, 0.6620699291893236]])))


def test_a_solve_that_slips_through_an_obstacle_restarts_from_the_clear_shape(monkeypatch):
    """From the planted shape (clear by 0.031) the first solve slips through the circle between its
    points; restarted from the clear shape with points at the slip it converges in two rounds.
    Without restarts the exchange cycles and the step is reported blocked. (With the points held on
    their contacts the first solve does not slip: the exchange of fixed points is tested here.)"""
    import snakeopt.avoidance as A

    monkeypatch.setattr(A, "HOLD_CONTACTS", False)

    geo = Geometry(SimpleNamespace(obstacles=CASE58["obs"], tunnels=()))
    spec = ExteriorSpec(length=1.0, start=(np.zeros(2), 0.0), end=CASE58["end"], margin=0.01, kmax=CASE58["kmax"],
                        label="planted")
    nlp = _nlp(True)
    x0 = np.array(CASE58["a"])
    assert A._check(geo, nlp.family, spec, x0)[0].lower >= 0.03
    res, _, _ = solve_exterior(nlp, geo, spec, x0)
    c = Curve((ModalPiece(FAM, tuple(res.coeffs), 1.0),))
    rep = geo.curve_clearance(c.position, 0.0, 1.0, kbound=CASE58["kmax"], floor=0.01, tol=CLEARANCE_TOL, n0=160)
    assert rep.lower >= 0.01 - 2 * CLEARANCE_TOL and res.active["obstacles"] >= 1
    monkeypatch.setattr(A, "MAX_RESTARTS", 0)
    with pytest.raises(BlockedError, match="exchange of worst points"):
        solve_exterior(nlp, geo, spec, x0)


def test_separating_rows_exclude_the_whole_convex_polygon():
    """A vertex row (its distance) lets a curve cross the square elsewhere; the separating line
    through the vertex, facing the point, excludes every point of the square."""
    import snakeopt.avoidance as A

    sq = polygon_obstacle([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    geo = Geometry(SimpleNamespace(obstacles=(sq,), tunnels=()))
    spec = ExteriorSpec(length=1.0, start=(np.zeros(2), 0.0), end=None, margin=0.1, kmax=math.inf, label="t")
    asm = A._Rows(_nlp(False), geo, spec)
    pts = np.array([[1.5, 1.2], [-0.3, -0.8], [2.0, 0.5]])  # two near a vertex, one facing an edge
    rows, feats = geo.rows(pts, 1, math.inf, 0.1)
    vertex = rows[:, 0, 0] == 1.0
    assert vertex.tolist() == [True, True, False]
    sep = rows.copy()
    asm._separate(sep, feats, pts, 0.1)
    g = lambda row, x: row[0] * row[1] * (np.hypot(*(x - row[2:4]).T) - row[4]) + x @ row[5:7] - row[7]  # noqa: E731
    inside = np.random.default_rng(1).uniform(0.0, 1.0, (500, 2))
    for j in range(3):
        assert np.all(g(sep[j, 0], inside) < 0)  # every point of the square is refused
        assert g(sep[j, 0], pts[j:j + 1])[0] == pytest.approx(g(rows[j, 0], pts[j:j + 1])[0], abs=1e-12)
    assert np.any(g(rows[0, 0], inside) > 0)  # while the vertex distance alone admits most of the square


def test_side_starts_pass_an_obstacle_on_its_other_side():
    """A circle of radius 0.05 centred 0.005 off the free optimum's middle (to its right) is cut by
    it on its left half. The side start passes right of the centre, and the solve from it passes
    right of the circle, clear of the margin (certified)."""
    import snakeopt.avoidance as A

    spec = ExteriorSpec(length=1.0, start=(np.zeros(2), 0.0), end=(np.array([0.1, 0.8]), 0.3), margin=0.01,
                        kmax=60.0, label="t")
    nlp = _nlp(True)
    none = Geometry(SimpleNamespace(obstacles=(), tunnels=()))
    free = A.solve_multistart_free(nlp, none, spec, A.starts(nlp.family, spec, periods=(1,))[:2])
    fc = Curve((ModalPiece(FAM, tuple(free), 1.0),))
    p, th = fc.frame(0.5)
    n = np.array([math.cos(th), -math.sin(th)])  # the right-hand normal at the middle
    c = p + 0.005 * n
    geo = Geometry(SimpleNamespace(obstacles=(circle_obstacle(c, 0.05),), tunnels=()))
    side = A._side_starts(nlp, geo, spec, free)
    assert len(side) == 1  # one obstacle cut: one other side
    def side_of(coeffs):
        """(x - c) . n at the point nearest the centre, n the curve's right-hand normal there: < 0
        when the centre is on the curve's right, > 0 on its left; and that distance."""
        curve = Curve((ModalPiece(FAM, tuple(coeffs), 1.0),))
        s = np.linspace(0, 1, 2001)
        x = curve.position(s)
        k = int(np.argmin(np.hypot(*(x - c).T)))
        t = curve.theta(s[k:k + 1])[0]
        return float((x[k] - c) @ np.array([math.cos(t), -math.sin(t)])), float(np.hypot(*(x[k] - c)))

    assert side_of(free)[0] < 0  # the free optimum: the centre on its right
    assert side_of(side[0])[0] > 0  # the side start: the centre on its left
    res, _, _ = solve_exterior(nlp, geo, spec, side[0])
    off, dist = side_of(res.coeffs)
    assert off > 0 and dist >= 0.05 + 0.01 - 1e-6  # passes the circle on that side, clear of the margin
    rep = geo.curve_clearance(Curve((ModalPiece(FAM, tuple(res.coeffs), 1.0),)).position, 0.0, 1.0, kbound=60.0,
                              floor=0.01, tol=CLEARANCE_TOL, n0=160)
    assert rep.lower >= 0.01 - 2 * CLEARANCE_TOL


def _pinch_spec(pb, pl, kmax_scale=1.0):
    from snakeopt.avoidance import ExteriorSpec

    t, L = pb.tunnels[0], pl.unit
    return ExteriorSpec(length=pb.length / L, start=(np.asarray(pb.base_position) / L, pb.base_heading),
                        end=(np.asarray(t.entrance) / L, t.heading), margin=pl.margin / L,
                        kmax=kmax_scale * pb.max_curvature * L, goal=None, prev=None, label="base", step=None)


def test_mirror_images_are_decided_by_the_shapes_not_the_order_of_the_starts():
    """bind_pinch's base segment at depth 0 is symmetric under y -> 0.4 - y with s -> l - s, which
    maps kappa(u) to kappa(l - u): a Fourier coefficient of cos(k pi u / l) gets (-1)^k, one of
    sin(k pi u / l) gets (-1)^(k+1). Started from an optimum and from its mirror image, the solves
    end at contacts u and l - u with equal energy; given both starts, in either order, a cold
    multistart returns the same one (the tie is decided by _precedence, not by the order)."""
    import snakeopt.avoidance as A

    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    pl = Planner(pb)
    spec = _pinch_spec(pb, pl)
    nlp = pl.nlp("base")
    assert pl.unit == 1.0 and nlp.family.name == "fourier"
    a = pl.solve_segment("base", pb.length, (pb.base_position, pb.base_heading),
                         (pb.tunnels[0].entrance, pb.tunnels[0].heading))[0].coeffs
    k = (np.arange(nlp.family.count) + 1) // 2
    sign = np.where(np.arange(nlp.family.count) % 2 == 1, (-1.0) ** k, (-1.0) ** (k + 1))
    sign[0] = 1.0
    m = sign * a
    one = A.solve_exterior(nlp, pl.unit_geometry, spec, a)[0]
    two = A.solve_exterior(nlp, pl.unit_geometry, spec, m)[0]
    assert abs(one.objective - two.objective) <= 1e-9 * one.objective
    (u1,), (u2,) = one.active["contacts"], two.active["contacts"]
    assert abs(u1 + u2 - spec.length) <= 1e-9 and abs(u1 - u2) > 0.1
    picks = [A.solve_multistart(nlp, pl.unit_geometry, spec, starts)[0] for starts in ([a, m], [m, a])]
    assert np.allclose(picks[0].coeffs, picks[1].coeffs, rtol=0, atol=1e-9)
    first = one if A._precedence([one.coeffs, two.coeffs])[0] == 0 else two
    assert np.allclose(picks[0].coeffs, first.coeffs, rtol=0, atol=1e-8)
    # the rule itself: a fixed order of the shapes, whatever order they are listed in
    assert A._precedence([a, m]) == A._precedence([m, a])[::-1]


def test_a_start_is_solved_itself_when_its_screened_shape_leads_astray(monkeypatch):
    """The screen ranks starts by a near relaxation; a full solve from the screened shape that ends
    far above it (SCREEN_SLACK) is followed by one from the start itself. Fed a screen that sends
    every start to another local optimum of bind_pinch's base segment (114.8 against 68.76), the
    multistart still returns the 68.76 optimum; with the fallback off (SCREEN_SLACK = inf) it
    returns the one the screen led to."""
    import snakeopt.avoidance as A

    pb = load_problem(ROOT / "problems" / "bind_pinch.toml")
    pl = Planner(pb)
    spec = _pinch_spec(pb, pl)
    nlp = pl.nlp("base")
    cands = A.starts(nlp.family, spec)
    good = A.solve_multistart(nlp, pl.unit_geometry, spec, cands)[0]
    found = []
    for x in cands:
        try:
            found.append(A.solve_exterior(nlp, pl.unit_geometry, spec, x)[0])
        except A.BlockedError:
            pass
    bad = max(found, key=lambda r: r.objective)
    assert bad.objective > 1.5 * good.objective  # a second local optimum exists (measured 114.8 / 68.76)
    monkeypatch.setattr(A, "_screen", lambda nlp, g, spec, x0: (0.5 * good.objective, np.asarray(bad.coeffs)))
    res = A.solve_multistart(nlp, pl.unit_geometry, spec, cands)[0]
    assert abs(res.objective - good.objective) <= 1e-9 * good.objective
    monkeypatch.setattr(A, "SCREEN_SLACK", math.inf)
    res = A.solve_multistart(nlp, pl.unit_geometry, spec, cands)[0]
    assert abs(res.objective - bad.objective) <= 1e-6 * bad.objective


def test_precedence_ignores_differences_within_its_tolerance():
    """_precedence orders shapes by the first coefficient in which they differ by more than
    PRECEDENCE_RTOL of the larger norm (at least 1): a difference of half that in the first
    coefficient is no difference, so the second decides; twice that, and the first decides."""
    import snakeopt.avoidance as A

    tol = A.PRECEDENCE_RTOL * 10.0  # the norms are about 10
    base = np.array([10.0, 1.0, 0.0])
    near = base + np.array([-0.5 * tol, 0.5, 0.0])  # first coefficient lower by half the tolerance
    assert A._precedence([base, near]) == [0, 1]  # decided by the second coefficient (1.0 < 1.5)
    far = base + np.array([-2.0 * tol, 0.5, 0.0])
    assert A._precedence([base, far]) == [1, 0]  # the first coefficient decides
    assert A._precedence([far, base]) == [0, 1] and A._precedence([base, base.copy()]) == [0, 1]

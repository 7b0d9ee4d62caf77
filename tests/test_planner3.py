"""The spatial insertion stepper: the planar reduction, a helical tunnel, the certificate's checks."""

import dataclasses
import math
import re

import numpy as np
import pytest

from snakeopt.curve3 import HelixPiece, SpatialCurve
from snakeopt.errors import PlanningError
from snakeopt.modes import J0_FIRST_ZERO, inverse_j0, mode_family
from snakeopt.obstacle3 import Sphere
from snakeopt.planner import Planner
from snakeopt.planner3 import SpatialProblem, certify3, embed_problem, plan3, tube_wall_distance
from snakeopt.problem import load_problem
from snakeopt.tunnel3 import SpatialTunnel, helix, line, nearest_on_curve

from conftest import ROOT

#: the module fixtures whose tests run in one pytest-xdist worker (conftest: each planned once)
XDIST_GROUPS = ("helical", "tipped", "multi", "s_bend")

FAM = mode_family("fourier", 6)


@pytest.fixture(scope="module")
def nlp():
    # the process-wide one that plan3 builds for these problems' family anyway (8 s a build)
    from snakeopt.planner3 import spatial_nlp

    return spatial_nlp(FAM)


def _same_as_planar(frames, planar, length, samples=401):
    """Every spatial frame certified, at the planar frame's depth, its backbone the planar one's
    in the plane x3 = 0 (1e-10)."""
    s = np.linspace(0.0, length, samples)
    for f, g in zip(frames, planar):
        assert f.depth == g.depth and f.certificate.ok
        x = f.curve.position(s)
        assert np.allclose(x[:, :2], g.curve.position(s), atol=1e-10, rtol=0)
        assert np.allclose(x[:, 2], 0.0, atol=1e-15, rtol=0)


@pytest.fixture(scope="module")
def s_bend(nlp):
    # problems/s_bend.toml at 8 depths, planned in the plane and, embedded, in space
    pb = load_problem("problems/s_bend.toml").with_options(steps=8, depth=(0.1, 0.55))
    sp = embed_problem(pb)
    return pb, sp, plan3(sp, nlp)


def test_a_planar_problem_in_space_reproduces_the_planar_frames(s_bend):
    pb, _, frames = s_bend
    planar = Planner(pb).plan()
    assert len(frames) == len(planar.frames) == 8
    _same_as_planar(frames, planar.frames, pb.length)


def test_the_predictor_gives_the_same_frames_in_fewer_iterations(s_bend, nlp):
    # the secant predictor only moves the warm start: the optimum (to IPOPT's 1e-12) is the one the
    # plain warm start reaches, the frames agree to 1e-10, and the Newton iterations are fewer
    _, sp, fast = s_bend
    plain = plan3(sp, nlp, predictor=False)
    s = np.linspace(0.0, sp.length, 401)
    for f, g in zip(fast, plain, strict=True):
        assert np.allclose(f.curve.position(s), g.curve.position(s), atol=1e-10, rtol=0)
    warm = slice(2, None)  # the predictor starts after the first warm step
    assert sum(f.iterations for f in fast[warm]) < sum(f.iterations for f in plain[warm])


def test_the_paper_example_in_space_reproduces_eq27():
    # problems/paper_fig5.toml embedded (its maze walls as prisms) and planned by the spatial
    # stepper: eq 24's single mode ends on its start tangent's line by symmetry, so its NLP keeps
    # only the axial equation, as in the plane; every s1 of Figure 5 is a step of 0.01
    from test_planner import H, eq27

    pb = load_problem("problems/paper_fig5.toml")
    frames = plan3(embed_problem(pb, depth=(0.0, 0.56), steps=57))
    by_s1 = {round(1 - f.depth, 10): f for f in frames}
    s = np.linspace(0.0, 1.0, 2001)
    for s1 in (1.00, 0.94, 0.83, 0.68, 0.54, 0.44):
        f = by_s1[s1]
        assert f.certificate.ok
        t = f.curve.tangent(s)
        ref = eq27(s, s1)
        theta = ref + np.angle(np.exp(1j * (np.arctan2(t[:, 0], t[:, 1]) - ref)))  # wrapped onto eq 27's branch
        assert np.max(np.abs(theta - ref)) <= 1e-10
        assert np.max(np.abs(f.curve.position(s)[:, 2])) <= 1e-15
        # eq 23: the base coefficient, to 1e-9: the Magnus panels put the end about 1e-12 off the
        # closed form s1 J0(J) (1e-14 a panel, measured 9.5e-13 at s1 = 0.44), and at s1 = 0.44
        # dx2/da = -s1^2 J1(J) / (2 pi) = -0.009 turns that into 1.1e-10 in a (7e-12 in theta)
        assert f.coeffs1[0] == pytest.approx(2 * np.pi / s1 * inverse_j0(H / s1, J0_FIRST_ZERO), abs=1e-9)
        assert f.coeffs2[0] == 0.0


def _helical(obstacles=(), steps=6):
    tunnel = SpatialTunnel([0.05, 0.1, 0.45], [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                           (line(0.05), helix(0.35, 8.0, 6.0, 0.5), line(0.05)))
    return SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tunnel, tuple(obstacles), FAM, 0.01, steps, (0.0, 0.4),
                          name="helical")


@pytest.fixture(scope="module")
def helical(nlp):
    free = plan3(_helical(), nlp)
    # a sphere just inside the margin of the base segment's middle in the first frame
    f = free[0]
    R, x = f.curve.pose(np.array([0.5 * (1.0 - f.depth)]))
    sphere = Sphere(x[0] + R[0][:, 0] * (0.04 + 0.01 - 0.004), 0.04)
    pb = _helical((sphere,))
    return free, pb, plan3(pb, nlp)


def test_a_helical_tunnel_is_followed_and_certified(helical):
    free, pb, frames = helical
    for f in free + frames:
        c = f.certificate
        assert c.ok and c.residual <= 1e-9 and c.interior_offset <= 1e-9
        assert c.wall_clearance >= 0.01 - 1e-9
    # the interior carries the helix's curvature turned by the base segment's roll
    f = frames[-1]
    s = np.linspace(1.0 - f.depth + 1e-9, 1.0 - 1e-9, 50)
    u = s - (1.0 - f.depth)
    assert np.allclose(f.curve.kappa(s), pb.tunnel.body_kappa(u, f.roll), atol=1e-12, rtol=0)


def test_the_sphere_binds_in_some_frames(helical):
    _, pb, frames = helical
    active = [f for f in frames if f.active]
    assert active, "no frame has an active obstacle row"
    for f in active:
        assert abs(f.certificate.clearance - pb.margin) < 1e-6
    assert all(f.certificate.clearance >= pb.margin - 1e-9 for f in frames)
    # the free plan goes through the margin where the sphere now is
    assert pb.obstacles[0].signed_distance(helical[0][0].curve.position(np.linspace(0, 1, 2001))).min() < pb.margin


def _broken(frame, **changes):
    return dataclasses.replace(frame, **changes)


def test_the_certificate_finds_real_violations(helical):
    free, pb, frames = helical
    f = frames[2]
    base = f.curve.pieces[0]
    # the interior turned by a wrong roll leaves the centreline and meets the wall
    interior = [dataclasses.replace(p, direction=p.direction + 1.0) for p in f.curve.pieces[1:]]
    wrong = _broken(f, curve=SpatialCurve((base, *interior), f.curve.origin, f.curve.frame))
    cert = certify3(pb, wrong)
    fails = "; ".join(cert.failures)
    assert "off the centreline" in fails and "tube wall" in fails
    # the offset (against the centreline point at each sample's own arc length) bounds the exact
    # distance from the centreline (a branch and bound over the whole centreline) from above
    l = 1.0 - f.depth
    si = np.linspace(l, 1.0, 257)
    exact = nearest_on_curve(pb.tunnel.centreline, wrong.curve.position(si), 1e-13, pb.tunnel.max_curvature)[0]
    assert cert.interior_offset >= exact.max() - 1e-12 and exact.max() > 1e-3
    # coefficients moved off the end constraints
    moved = dataclasses.replace(base, coeffs1=tuple(np.array(base.coeffs1) * (1 + 1e-6)))
    assert "end constraints off" in "; ".join(certify3(pb, _broken(f, curve=SpatialCurve(
        (moved, *f.curve.pieces[1:]), f.curve.origin, f.curve.frame))).failures)
    # an obstacle on the backbone, a curvature bound below the frame's
    x = f.curve.position(np.array([0.3]))[0]
    blocked = dataclasses.replace(pb, obstacles=(Sphere(x, 0.02),))
    assert "clearance" in certify3(blocked, f).failures[0]
    tight = dataclasses.replace(pb, max_curvature=0.9 * f.certificate.max_kappa)
    assert any("above the bound" in m for m in certify3(tight, f).failures)
    # the arm's body meeting itself: a coiled backbone whose turns come within 2 x the margin,
    # against the closed-form nearest distance of its turns: just above it fails, 1e-5 below passes;
    # and a curvature bound that lets the tube fold (K margin >= 1)
    k, tau = 25.0, 1.0
    w = math.hypot(k, tau)
    D = np.linspace(math.pi / (pb.max_curvature * (1 + 1e-6)), 1.0, 1_000_001)
    nearest = float(np.min(np.sqrt(2 * (k / w ** 2) ** 2 * (1 - np.cos(w * D)) + (tau / w * D) ** 2)))
    assert 0.0100 < nearest < 0.0101
    coil = _broken(f, curve=SpatialCurve((HelixPiece(1.0, k, tau),), f.curve.origin, f.curve.frame))
    assert any("of itself near s =" in m for m in certify3(pb, coil).failures)
    assert not any("of itself" in m for m in f.certificate.failures) and f.certificate.self_clearance >= 0.01
    near = dataclasses.replace(pb, margin=nearest / 2 + 1e-8)
    assert any("meets itself" in m for m in certify3(near, coil).failures)
    clear = certify3(dataclasses.replace(pb, margin=nearest / 2 - 1e-5), coil)
    assert not any("meets itself" in m for m in clear.failures) and clear.self_clearance <= nearest / 2
    folds = dataclasses.replace(pb, max_curvature=100.0, margin=0.01)
    assert any("may fold on itself" in m for m in certify3(folds, f).failures)
    # consecutive frames move continuously: at least as fast as the tip along the tunnel, within the
    # bound; the same two shapes 1e-3 of depth apart are a jump
    g, h = frames[1], frames[2]
    tip = np.linalg.norm(pb.tunnel.point(np.array([h.depth]))[0] - pb.tunnel.point(np.array([g.depth]))[0])
    assert tip / (h.depth - g.depth) - 1e-9 <= h.certificate.motion <= 10.0
    jump = certify3(pb, h, dataclasses.replace(g, depth=h.depth - 1e-3))
    assert jump.motion > 10.0 and any("per unit depth since the previous frame" in m for m in jump.failures)
    # a margin just above the certified clearance of the bound frame
    bound = next(g for g in frames if g.active)
    over = dataclasses.replace(pb, margin=bound.certificate.clearance + 1e-8)
    assert any("below the margin" in m for m in certify3(over, bound).failures)


def test_the_tube_wall_distance_is_exact():
    tunnel = _helical().tunnel
    R, c = tunnel.pose(np.array([0.2, 0.0]))
    h = tunnel.width / 2
    inside = c[0] + 0.3 * h * R[0][:, 0]
    outside = c[0] + 2.0 * h * R[0][:, 1]
    before = c[1] - 0.01 * R[1][:, 2] + 0.5 * h * R[1][:, 0]  # in front of the mouth: the rim
    d = tube_wall_distance(tunnel, np.array([inside, outside, before]))
    assert np.allclose(d, [0.7 * h, h, math.hypot(0.01, 0.5 * h)], atol=1e-12, rtol=0)


def test_the_wall_distance_above_a_level_is_a_lower_bound_and_exact_below_it():
    # the certificate's walls: points certainly at least ``above`` from the wall are left at a lower
    # bound (at least ``above``); the others, the rim in front of the mouth among them, are exact
    tunnel = _helical().tunnel
    h = tunnel.width / 2
    rng = np.random.default_rng(2)
    R, c = tunnel.pose(rng.uniform(0.0, tunnel.length, 400))
    P = c + (R @ rng.normal(size=(400, 3, 1)))[..., 0] * h
    R0, c0 = tunnel.pose(np.array([0.0]))
    mouth = c0[0] - rng.uniform(0.0, 0.5 * h, (100, 1)) * R0[0][:, 2] + rng.normal(size=(100, 3)) * 0.5 * h
    P = np.vstack([P, mouth])
    exact = tube_wall_distance(tunnel, P)
    above = 0.2 * h
    fast = tube_wall_distance(tunnel, P, above=above)
    assert np.all(fast <= exact + 1e-12)
    below = exact < above
    assert np.sum(below) >= 50 and np.allclose(fast[below], exact[below], atol=1e-12, rtol=0)
    assert np.all(fast[~below] >= above - 1e-12)
    assert np.sum(fast < exact - 1e-6) >= 50  # left at a lower bound


def test_a_cold_start_keeps_the_earliest_of_tied_optima():
    # pipe_elbows' base has two mirror-image optima 1e-13 apart in energy (measured 43.741758109 both,
    # one by the sphere, one away from it): rounding must not choose between them
    from snakeopt.planner3 import ENERGY_TIE, _lowest

    assert _lowest(["a", "b", "c"], [43.7 * (1 + 1e-13), 43.7, 50.0]) == "a"
    assert _lowest(["a", "b", "c"], [43.7 * (1 + 3 * ENERGY_TIE), 43.7, 50.0]) == "b"
    assert _lowest(["a", "b"], [0.0, 0.0]) == "a"


def test_the_motion_samples_each_backbone_once(monkeypatch):
    # the certificate's motion check keeps the even samples of the last backbones: a frame's are the
    # next frame's previous ones; the figures are those of a direct computation
    from snakeopt.certify import motion_rate

    calls = []
    position = SpatialCurve.position
    monkeypatch.setattr(SpatialCurve, "position", lambda self, s: calls.append(self) or position(self, s))
    a, b, c = (SpatialCurve((HelixPiece(0.4, k, 2.0, 0.3), HelixPiece(0.6, 1.0))) for k in (1.0, 1.1, 1.3))
    s = np.linspace(0.0, 1.0, 4097)
    direct = [np.max(np.linalg.norm(position(p, s) - position(q, s), axis=1)) / 0.1 for p, q in ((a, b), (b, c))]
    calls.clear()
    assert motion_rate(b, a, 0.1) == direct[0] and motion_rate(b, a, -0.1) == direct[0]
    assert motion_rate(c, b, 0.1) == direct[1]
    assert calls == [b, a, c]


def test_a_failed_step_names_the_step_and_segment(nlp):
    pb = dataclasses.replace(_helical(steps=2), depth=(0.0, 0.0), length=0.3)  # the entrance is out of reach
    with pytest.raises(PlanningError, match=r"^step 0 \(depth 0\), segment base: exterior segment: IPOPT"):
        plan3(pb, nlp)


def test_a_cold_start_tries_the_second_try_only_where_no_guess_is_solved_without_it(nlp, monkeypatch):
    """The cold first depth solves every first guess without IPOPT's second try; where none is solved
    so, every guess again with it (here: the first pass made to fail), and the optimum is the same."""
    import snakeopt.planner3 as P3

    pb = _helical(steps=2)
    model = P3.SpatialSteps(pb, nlp, P3.spatial_path(pb, nlp))
    calls, solve = [], P3.solve_exterior3

    def logged(*a, fallback=True, **kw):
        calls.append(fallback)
        return solve(*a, fallback=fallback, **kw)

    monkeypatch.setattr(P3, "solve_exterior3", logged)
    first = model.cold(0, 0.0)
    n = len(P3._first_guesses(pb, 1.0))
    assert calls == [False] * n  # every guess solved in the first pass: no second
    calls.clear()

    def first_pass_fails(*a, fallback=True, **kw):
        calls.append(fallback)
        if not fallback:
            raise PlanningError("exterior segment: IPOPT Infeasible_Problem_Detected in round 1")
        return solve(*a, fallback=fallback, **kw)

    monkeypatch.setattr(P3, "solve_exterior3", first_pass_fails)
    again = model.cold(0, 0.0)
    assert calls == [False] * n + [True] * n
    assert np.allclose(P3._coeffs(again[0]), P3._coeffs(first[0]), atol=1e-9, rtol=0)


def test_an_entrance_on_the_base_axis_gets_guesses_out_of_the_plane_too():
    """Every plane through the base tangent holds such an entrance: the guesses bend in (n2, t) and,
    unless the problem is planar, the same in (n1, t) (kappa1 and kappa2 swapped), as the planar
    planner's guesses (initial_guess) for the same target."""
    from snakeopt.exterior import initial_guess
    from snakeopt.planner3 import _first_guesses

    tunnel = SpatialTunnel([0.0, 0.0, 0.4], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.05, (line(0.2),))
    pb = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tunnel, (), FAM, 0.01, 2, (0.0, 0.1), name="axis")
    z = _first_guesses(pb, 0.9)
    n = FAM.count
    assert z.shape == (12, 2 * n)
    in_plane, out = z[:6], z[6:]
    tol = 1e-15 * np.max(np.abs(z))  # cos(pi / 2) = 6e-17
    assert np.all(in_plane[:, n:] == 0.0) and np.allclose(out[:, :n], 0.0, atol=tol, rtol=0)
    assert np.allclose(in_plane[:, :n], out[:, n:], atol=tol, rtol=0)
    want = initial_guess(FAM, 0.9, (0.0, 0.0, 0.4), +1, periods=1)
    assert np.allclose(in_plane[0, :n], want, atol=1e-15, rtol=0)
    assert _first_guesses(dataclasses.replace(pb, planar=True), 0.9).shape == (6, 2 * n)


def _snapping_helical(**changes):
    """The helical library problem as it was until the jump screen: its sphere, beside the base
    segment's middle, let the contact go with a snap (a jump of about 0.05 at depth 0.066 that 60,
    120 and 240 steps all showed)."""
    from snakeopt.problem3 import load_spatial_problem

    pb = load_spatial_problem("problems/spatial/helical_tunnel.toml")
    return dataclasses.replace(pb, obstacles=(Sphere([-0.2355, -0.1807, 0.336], 0.04),), **changes)


def test_a_warm_step_onto_another_branch_is_halved(nlp):
    """The old helical library problem's schedule from frame 5 to 6: the warm step from 0.0339 lands
    on another local optimum (material points 13 per unit depth away, what the certificate's motion
    check refuses; it did, so this problem's 60 steps failed); the planner now refuses that step
    as it refuses a failed one and halves it, and both frames certify, moving about as fast as the
    tip goes in (1 per unit depth)."""
    pb = _snapping_helical(steps=2, depth=(0.4 / 59 * 5, 0.4 / 59 * 6))
    frames = plan3(pb, nlp)
    assert all(f.certificate.ok for f in frames)
    assert 0.9 <= frames[1].certificate.motion <= 1.2


def test_a_snap_fails_the_plan_with_its_depth(nlp):
    """The old helical library problem from its frame 9 to 10 (depths 0.0610, 0.0678): the contact
    with the sphere lets go with a jump of about 0.05 that the motion check read as 9.0 per unit
    depth, under its 10, and let through. The jump screen follows it into the step's second half
    (16.75 per unit depth there) and fails the plan, naming the depths."""
    pb = _snapping_helical(steps=2, depth=(0.4 / 59 * 9, 0.4 / 59 * 10))
    with pytest.raises(PlanningError, match=r"^step 1 \(depth 0\.0677966\), segment base: the shape jumps "
                                            r"between depths 0\.0644068 and 0\.0677966 \(1[0-9.]+ per unit depth"):
        plan3(pb, nlp)


def test_the_spatial_nlp_is_built_once_per_family_and_the_cache_is_bounded(monkeypatch):
    import snakeopt.planner as planner
    import snakeopt.planner3 as planner3

    built = []

    class Light:  # stands for SpatialExteriorNLP, whose build takes seconds
        def __init__(self, family, free_end=False):
            built.append(family if not free_end else (family, "free"))

    monkeypatch.setattr(planner3, "SpatialExteriorNLP", Light)
    monkeypatch.setattr(planner, "NLP_CACHE_SIZE", 2)
    monkeypatch.setattr(planner, "_NLP_CACHE", planner._NLP_CACHE.__class__())
    f4, f5, f6 = (mode_family("fourier", n) for n in (4, 5, 6))
    a = planner3.spatial_nlp(f4)
    assert planner3.spatial_nlp(f4) is a and built == [f4]
    planner3.spatial_nlp(f5)
    planner3.spatial_nlp(f4)  # used again: now the newest
    planner3.spatial_nlp(f6)  # evicts f5, the oldest
    assert list(planner._NLP_CACHE) == [("spatial", f4, False), ("spatial", f6, False)] and built == [f4, f5, f6]
    planner3.spatial_nlp(f5)
    assert built == [f4, f5, f6, f5] and len(planner._NLP_CACHE) == 2
    # the free tip's NLP is another structure of the same family
    planner3.spatial_nlp(f5, free_end=True)
    assert built[-1] == (f5, "free") and planner3.spatial_nlp(f5) is planner._NLP_CACHE[("spatial", f5, False)]


# -- the free tip past the exit -----------------------------------------------------------------

#: problems/spatial/tube_exit_goal.toml: the free tip past the exit, its sphere held off in the last frames
TIP = (ROOT / "problems" / "spatial" / "tube_exit_goal.toml").read_text()


@pytest.fixture(scope="module")
def tipped():
    from snakeopt.problem3 import parse_spatial_problem

    pb = parse_spatial_problem(TIP, "tip.toml")
    return pb, plan3(pb)


def test_the_free_tip_leaves_the_exit_and_is_held_off_an_obstacle(tipped):
    pb, frames = tipped
    T, L = pb.tunnel.length, pb.length
    R_exit, x_exit = pb.tunnel.pose(np.array([T]))
    tips = [f for f in frames if f.depth > T]
    assert len(tips) == 9 and all(f.has_tip for f in tips) and not any(f.has_tip for f in frames if f.depth <= T)
    assert all(f.certificate.ok for f in frames)
    for f in tips:
        # the tip starts where the tunnel ends, in its exit frame turned by the roll the base arrives with
        R, x = f.curve.pose(np.array([L - f.depth + T]))
        c, s = math.cos(f.roll), math.sin(f.roll)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        assert np.allclose(x[0], x_exit[0], atol=1e-12, rtol=0)
        assert np.allclose(R[0], R_exit[0] @ Rz, atol=1e-12, rtol=0)
        assert f.curve.pieces[-1].length == pytest.approx(f.depth - T, abs=1e-15)
    # the sphere holds the tip at the margin in the last frames (4, measured), the contact on the tip
    held = [f for f in tips if f.active]
    assert len(held) >= 3 and held[-1] is frames[-1]
    for f in held:
        s = np.linspace(L - f.depth + T, L, 2001)
        d = pb.obstacles[0].signed_distance(f.curve.position(s))
        assert abs(d.min() - pb.margin) <= 1e-6 and f.certificate.clearance >= pb.margin - 1e-9
    # the goal pulls: the tip's end comes nearer to it at every step past the exit
    gap = [np.linalg.norm(f.curve.end_pose()[1] - pb.goal) for f in tips]
    assert all(b < a for a, b in zip(gap, gap[1:]))


def test_a_depth_a_rounding_past_the_exit_is_at_the_exit():
    # linspace(0.1, 0.5, 3)[1] = 0.30000000000000004 past an exit at 0.3: a tip of 5.6e-17, below the
    # span a solution.json modal piece may have (MIN_SPAN x L); 1e-9 x L past it, a tip
    from snakeopt.planner3 import frame_depths
    from snakeopt.solution3 import MIN_SPAN

    tunnel = SpatialTunnel([0.0, 0.0, 0.4], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0.05, (line(0.3),))
    pb = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), tunnel, (), FAM, 0.01, 3, (0.1, 0.5))
    assert pb.depths()[1] > 0.3
    assert frame_depths(pb).tolist() == [0.1, 0.3, 0.5]
    far = dataclasses.replace(pb, depth=(0.1, 0.5 + 4 * MIN_SPAN))
    assert frame_depths(far)[1] == far.depths()[1] > 0.3 + MIN_SPAN


def test_a_failed_tip_names_its_segment(tipped, monkeypatch):
    import snakeopt.planner3 as planner3

    real = planner3.solve_exterior3

    def failing(nlp, *args, **kw):
        if nlp.free_end:
            raise PlanningError("exterior segment: IPOPT Restoration_Failed in round 1 (stand-in)")
        return real(nlp, *args, **kw)

    monkeypatch.setattr(planner3, "solve_exterior3", failing)
    pb = dataclasses.replace(tipped[0], steps=1, depth=(0.3, 0.3))
    with pytest.raises(PlanningError, match=r"^step 0 \(depth 0\.3\), segment tip \(free end\): exterior segment: "
                                            r"IPOPT Restoration_Failed"):
        plan3(pb)


def test_the_certificate_finds_a_tip_in_the_tube_wall(tipped):
    # a tip bent on a circle of half the tube's radius turns back onto the exit's rim circle
    from snakeopt.planner3 import _assemble, spatial_path

    pb, frames = tipped
    f = frames[-1]
    z = np.r_[f.coeffs1, f.coeffs2]
    curl = np.zeros(12)
    curl[0] = 2 / (pb.tunnel.width / 2)
    curve = _assemble(pb, spatial_path(pb), f.depth, z, lambda role, leg, R, x, first: curl)[0]
    bad = certify3(pb, dataclasses.replace(f, curve=curve, tip_coeffs1=curl[:6], tip_coeffs2=curl[6:],
                                           certificate=None))
    assert bad.wall_clearance < 1e-3
    assert any("tube wall" in m for m in bad.failures)


def test_a_planar_goal_in_space_reproduces_the_planar_tip():
    # problems/goal_reach.toml, its base turned by 0.05 rad: at its heading of 0 the two first
    # shapes, mirror images, have the same energy (1e-13 apart) and the planners break the tie
    # differently; turned, one is lower and both planners keep it
    pb = dataclasses.replace(load_problem("problems/goal_reach.toml"), base_heading=0.05)
    pb = pb.with_options(steps=6, depth=(0.2, 0.5))
    planar = Planner(pb).plan()
    frames = plan3(embed_problem(pb))
    assert sum(f.has_tip for f in frames) == 4
    s = np.linspace(0.0, pb.length, 401)
    for f, g in zip(frames, planar.frames):
        assert f.certificate.ok and [sg.role for sg in g.segments][-1] == ("tip" if f.has_tip else "tunnel")
        x = f.curve.position(s)
        assert np.allclose(x[:, :2], g.curve.position(s), atol=1e-10, rtol=0)
        assert np.allclose(x[:, 2], 0.0, atol=1e-15, rtol=0)


# -- several tunnels: connectors, between segments (the planar multi_tunnel embedded) ------------

@pytest.fixture(scope="module")
def multi(nlp):
    # problems/multi_tunnel.toml (two tunnels, three obstacles) with its base turned by 0.05 rad (at
    # heading 0 the base points at the entrance and the two first shapes are mirror images of equal
    # energy, a tie the planar multistart and the spatial cold start break differently) at five
    # depths: in the first tunnel, on the connector, twice between the tunnels, and past the exit
    from snakeopt.planner3 import spatial_path

    pb = load_problem("problems/multi_tunnel.toml")
    pb = dataclasses.replace(pb, base_heading=0.05, schedule=dataclasses.replace(pb.schedule, steps=5))
    sp = embed_problem(pb)
    legs = spatial_path(sp, nlp)
    return pb, sp, legs, plan3(sp, nlp, legs=legs)


def test_two_tunnels_in_space_reproduce_the_planar_frames(multi):
    from snakeopt.path import layout

    pb, sp, legs, frames = multi
    planar = Planner(pb).plan()
    # the connector: the same length minimizing l E(l) (Brent's method in the same bracket)
    assert [g.kind for g in legs] == [g[0] for g in planar.legs] == ["tunnel", "connector", "tunnel"]
    assert abs(legs[1].length - planar.legs[1][3]) <= 1e-9
    roles = [[r for r, *_ in layout(sp.length, legs, f.depth)] for f in frames]
    assert roles == [["base", "tunnel"], ["base", "tunnel", "connector"], ["base", "tunnel", "between", "tunnel"],
                     ["base", "tunnel", "between", "tunnel"], ["base", "tunnel", "between", "tunnel", "tip"]]
    assert len(frames) == len(planar.frames) == 5
    _same_as_planar(frames, planar.frames, pb.length)
    # the between segment has its own coefficients, the turned connector's where it first appears
    assert [len(f.between_coeffs1) for f in frames] == [0, 0, 1, 1, 1]


def test_a_schedule_to_the_end_runs_to_the_last_exit(multi, nlp):
    # depth = [start, "end"]: the planar planner's path end (its own connector, by its own Brent
    # search) is where the spatial schedule ends; planned, a one-tunnel schedule to "end" gives the
    # frames of the numeric schedule to the tunnel's length (the sum of its pieces, 0.45)
    from snakeopt.errors import ProblemError
    from snakeopt.planner3 import frame_depths

    pb, sp, legs, _ = multi
    pl = Planner(pb)
    pl.build_legs()
    planar_end = pl.path_end
    to_end = dataclasses.replace(sp, depth=(0.1, None))
    with pytest.raises(ValueError, match='runs to "end"'):
        to_end.depths()
    d = frame_depths(to_end, legs)
    assert np.allclose(d, np.linspace(0.1, planar_end, sp.steps), atol=1e-9, rtol=0) and d[-1] > sum(
        t.length for t in sp.tunnels) + 0.1  # the connector counts
    # the planner's own checks of the resolved end: a start past it, a base segment too short
    with pytest.raises(ProblemError, match=rf'^schedule\.depth: expected start < end for 5 steps \(start = end for '
                                           rf'one\), found \[0\.9, "end" \({re.escape(f"{d[-1]:.6g}")}, the tunnels '
                                           rf'and the connectors between them\)\]$'):
        plan3(dataclasses.replace(sp, depth=(0.9, None)), nlp, legs=legs)
    chord = float(np.linalg.norm(sp.tunnel.entrance - sp.base_point))
    with pytest.raises(ProblemError, match=rf'^schedule\.depth\[1\]: depth "end" .* leaves a base segment of '
                                           rf'{re.escape(f"{0.5 * chord:.6g}")}, not longer than the distance '
                                           rf'{re.escape(f"{chord:.6g}")} from the base to the entrance$'):
        plan3(dataclasses.replace(sp, depth=(0.1, None), length=d[-1] + 0.5 * chord), nlp, legs=legs)
    one = dataclasses.replace(_helical(steps=3), depth=(0.2, None))
    assert one.tunnel.length == pytest.approx(0.45, abs=1e-15)
    frames, numeric = plan3(one, nlp), plan3(dataclasses.replace(one, depth=(0.2, one.tunnel.length)), nlp)
    assert [f.depth for f in frames] == [f.depth for f in numeric] and frames[-1].depth == one.tunnel.length
    s = np.linspace(0.0, one.length, 201)
    for f, g in zip(frames, numeric, strict=True):
        assert f.certificate.ok and np.array_equal(f.curve.position(s), g.curve.position(s))


def test_a_planar_connector_stays_in_the_plane_whatever_the_tunnels_normals(multi, nlp):
    # the same two tunnels with each normal in the plane (n1 = the old n2: the frame turned by
    # pi / 2, so each bend's direction is pi / 2 less): the connector is solved from the exit frame
    # turned back to the plane's normal, and is the same curve, in the plane
    from snakeopt.planner3 import spatial_path

    pb, sp, legs, frames = multi
    turned = []
    for t in sp.tunnels:
        R = t.pose(np.array([0.0]))[0][0]
        pieces = tuple(HelixPiece(p.length, p.curvature, p.torsion, p.direction - math.pi / 2) for p in t.pieces)
        turned.append(SpatialTunnel(t.entrance, t.direction, R[:, 1], t.width, pieces))
    assert np.allclose(turned[1].point(np.linspace(0, 0.2, 5)), sp.tunnels[1].point(np.linspace(0, 0.2, 5)),
                       atol=1e-14, rtol=0)
    other = spatial_path(dataclasses.replace(sp, tunnel=turned[0], tunnels=tuple(turned)), nlp)
    u = np.linspace(0.0, legs[1].length, 101)
    a = SpatialCurve(legs[1].pieces, legs[1].entry[1], legs[1].entry[0]).position(u)
    b = SpatialCurve(other[1].pieces, other[1].entry[1], other[1].entry[0]).position(u)
    assert abs(other[1].length - legs[1].length) <= 1e-9
    assert np.allclose(b, a, atol=1e-10, rtol=0) and np.allclose(b[:, 2], 0.0, atol=1e-13, rtol=0)


def test_the_certificate_finds_violations_between_tunnels(multi):
    from snakeopt.curve3 import ModalPiece3
    from snakeopt.path import Leg
    from snakeopt.planner3 import _assemble

    pb, sp, legs, frames = multi
    # a between segment that misses the second entrance: its end constraints fail
    f = frames[3]
    z = np.concatenate([f.between_coeffs1[0], f.between_coeffs2[0]])
    z[0] += 0.5
    curve = _assemble(sp, legs, f.depth, np.concatenate([f.coeffs1, f.coeffs2]), lambda role, leg, R, x, first: z)[0]
    cert = certify3(sp, dataclasses.replace(f, curve=curve), None, legs)
    assert any(m.startswith("end constraints off by") for m in cert.failures)
    assert cert.residual > 1e-4
    # the tip on a connector other than the one it follows: off its centreline
    f = frames[1]
    c = legs[1].pieces[0]
    bent = Leg("connector", 0, legs[1].start, legs[1].length,
               (ModalPiece3(c.family, np.array(c.coeffs1) + 0.3, c.coeffs2, c.span),), legs[1].entry, legs[1].exit)
    curve = _assemble(sp, (legs[0], bent, legs[2]), f.depth, np.concatenate([f.coeffs1, f.coeffs2]), None)[0]
    cert = certify3(sp, dataclasses.replace(f, curve=curve), None, legs)
    assert cert.interior_offset > 1e-4 and any("off the centreline" in m for m in cert.failures)
    # the second tube moved across the base segment: the base is certified against every tube's wall
    R, x = f.curve.pose(np.array([0.3]))
    n1 = R[0][:, 0]
    moved = SpatialTunnel(x[0] - 0.05 * n1, n1, R[0][:, 2], sp.tunnels[1].width, (line(0.1),))
    cert = certify3(dataclasses.replace(sp, tunnels=(sp.tunnel, moved)), f, None, legs)
    assert cert.wall_clearance < sp.margin and any("tube wall" in m for m in cert.failures)
    assert certify3(sp, f, None, legs).ok
    with pytest.raises(ValueError, match="needs the path"):
        certify3(sp, f)


def test_a_goal_before_the_path_end_is_refused_when_the_path_is_known(multi):
    from snakeopt.errors import ProblemError

    pb, sp, legs, frames = multi
    end = legs[-1].start + legs[-1].length
    bad = dataclasses.replace(sp, goal=np.array([0.3, 0.8, 0.0]), depth=(0.2, end - 0.01))
    with pytest.raises(ProblemError, match=r"goal: a goal pulls the free tip past the last exit: expected "
                                           r"schedule\.depth\[1\] above the path's length"):
        plan3(bad, legs=legs)


def test_the_wall_checks_second_order_bound_holds_near_a_tube():
    # the certificate's wall check takes the second-order bound of lipschitz_minimum (the wall and
    # its rims are a closed set): on random intervals of arcs near a helical tube, inside and
    # outside it and past its rims, the bound against 2001 exact wall distances
    from snakeopt.curve3 import _second_order

    tunnel = SpatialTunnel([0.05, 0.1, 0.45], [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                           (line(0.05), helix(0.2, 8.0, 6.0, 0.5), line(0.05)))
    rng = np.random.default_rng(11)
    checked = tight = 0
    for trial in range(60):
        u = rng.uniform(-0.02, tunnel.length + 0.02)
        R, x = tunnel.pose(np.array([min(max(u, 0.0), tunnel.length)]))
        start = x[0] + R[0] @ rng.normal(size=3) * 0.03 + (u - min(max(u, 0.0), tunnel.length)) * R[0][:, 2]
        k = rng.uniform(0.0, 10.0)
        turn = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        curve = SpatialCurve((HelixPiece(0.06, k, rng.uniform(-5, 5)),), start, turn * np.sign(np.linalg.det(turn)))
        w = rng.uniform(2e-3, 0.03)
        s = np.linspace(0.0, w, 2001)
        f = tube_wall_distance(tunnel, curve.position(s))
        lb = 0.5 * (f[:1] + f[-1:] - w)
        if not lb[0] > 0:
            continue
        bound = _second_order(lb, f[:1], f[-1:], np.array([w]), curve.kappa_bound())[0]
        assert bound <= np.min(f) + 1e-12, (trial, bound, np.min(f))
        checked += 1
        tight += bound > lb[0]
    assert checked > 20 and tight > 10, (checked, tight)  # measured: 40 and 34 of the 60

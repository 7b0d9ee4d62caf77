"""Spatial velocity kinematics (snakeopt.velocity3) against central differences of re-solved
neighbouring depths, and its planar reduction against snakeopt.velocity.

The central differences re-solve the plan's own step (:meth:`SpatialSteps.warm`) at d +- h warm from
the frame's state and compare x(s) at the same material s. Their error is the truncation
h^2 / 6 |d^3 x / dd^3| (measured 2.0e-5 to 3.9e-5 at h = 1e-3 on helical_tunnel, pipe_elbows and
two_tubes: a constant of 20-40 h^2; Richardson's extrapolation of h and h / 2 agrees with v to 3e-10
without contacts) plus the re-solves' noise over 2h: IPOPT and the deferred correction at 1e-12, and where a contact
binds the planner's own: it accepts a contact point whose clearance is within tol = 1e-9 of the
margin, i.e. an exchange point up to sqrt(2 tol / g_uu) ~ 2e-5 of the length off the clearance's
minimum, which moves the re-solved shape by ~1e-8 (measured on pipe_elbows frame 18: err / h^2 = 22
at h = 1e-3, 2.5e-4 and 61 at h = 5e-4, where one re-solve settled in one round): 1e-8 / h. The
tolerance is atol = 100 h^2 + 1e-8 / h, with h between (5e-4: 4.5e-5). Samples within 2h of a curvature break are left out:
a break moves with the material (ds_i/dd = -1), and where it passes a sample between d - h and d + h,
x(s, d) has a kink in dv/dd there and the central difference is first order (error ~ h x jump).
Depths are chosen off the sample grid (multiples of L / 200) for the same reason.
"""

import dataclasses

import numpy as np
import pytest

from snakeopt.planner3 import embed_problem, plan3, spatial_nlp
from snakeopt.problem import load_problem
from snakeopt.problem3 import load_spatial_problem
from snakeopt.solution3 import SAMPLES3, SpatialSolution
from snakeopt.velocity3 import add_velocities3, frame_states3, frame_velocity3, velocity_steps

from conftest import ROOT

SPATIAL = ROOT / "problems" / "spatial"


def _solution(pb, legs=None):
    frames = plan3(pb, spatial_nlp(pb.family), certify=False, legs=legs)
    return SpatialSolution(pb.name, frames, pb.length, pb.margin, pb.max_curvature)


def _central(pb, sol, k, steps, h):
    """(x(d + h) - x(d - h)) / 2h at the frame's samples, and the base results' active counts at d +- h."""
    f = sol.frames[k]
    state = frame_states3(pb, f, steps)
    s = sol.samples(k)[0] * pb.length
    xs, active = [], []
    for sign in (+1, -1):
        st = steps.warm(k, f.depth, state, f.depth + sign * h)
        xs.append(steps.shape(st, f.depth + sign * h)[0].position(s))
        active.append(_contacts(steps.nlp, st[0]))
    return (xs[0] - xs[1]) / (2 * h), state, active


def _contacts(nlp, res):
    """The base's contacts: binding obstacle rows whose multiplier is above 1e-3 of the largest (the
    rows near a contact at IPOPT's barrier multipliers, 1e-5 of the contact's, are not counted)."""
    lam = np.abs(res.multipliers[nlp.n_eq + nlp.n_sense + nlp.n_kappa:])
    return int(np.sum(lam > 1e-3 * lam.max())) if res.active else 0


def _off_breaks(sol, k, h):
    s = sol.samples(k)[0] * sol.length
    br = sol.frames[k].curve.breaks
    return np.min(np.abs(s[:, None] - br[None, :]), axis=1) > 2 * h


def _tolerance(h):
    return 100 * h**2 + 1e-8 / h


@pytest.fixture(scope="module")
def helical():
    pb = dataclasses.replace(load_spatial_problem(SPATIAL / "helical_tunnel.toml"), steps=2, depth=(0.2013, 0.2213))
    return pb, _solution(pb)


def test_velocity_without_contacts_matches_central_differences(helical):
    pb, sol = helical
    steps = velocity_steps(pb, None, None)
    k, h = 1, 2.5e-4  # frame 1: stepped warm from frame 0, as the planner steps
    fd, state, active = _central(pb, sol, k, steps, h)
    assert state[0].active == 0 and active == [0, 0]  # no contacts at d - h, d, d + h
    v, info = frame_velocity3(pb, sol, k, steps=steps, info=True)
    assert v.shape == (SAMPLES3, 3)
    keep = _off_breaks(sol, k, h)
    assert np.allclose(v[keep], fd[keep], rtol=0, atol=_tolerance(h))  # measured max 1.6e-6
    assert max(info["closure"]) <= 1e-8  # v(l) = t(l) at the entrance (the spatial eqs 15-16)
    # the base is fixed, the interior slides along the tunnel at one unit per unit depth
    assert np.all(v[0] == 0)
    R = sol.samples(k)[1]
    s = sol.samples(k)[0] * pb.length
    interior = s > pb.length - sol.frames[k].depth + 1e-12
    assert np.allclose(v[interior], R[interior, :, 2], rtol=0, atol=1e-12)
    # the KKT sensitivity matters: without it the base's velocities are wrong by O(1)
    v0 = frame_velocity3(pb, sol, k, steps=steps, zero=True)
    assert np.max(np.abs(v0 - fd)[keep]) > 1e3 * _tolerance(h)


def test_add_velocities3_gives_every_frame(helical, tmp_path):
    pb, sol = helical
    out = add_velocities3(pb, sol)
    assert len(out.frames) == len(sol.frames) and all(f.velocity.shape == (SAMPLES3, 3) for f in out.frames)
    # add_velocities3 starts each base re-solve from the frame before's: the same optimum
    assert np.allclose(out.frames[1].velocity, frame_velocity3(pb, sol, 1), rtol=0, atol=1e-9)
    # solution.json carries them as vx1, vx2, vx3 and reads them back exactly
    path = tmp_path / "solution.json"
    dataclasses.replace(out, success=False).to_json(path)  # planned without certificates
    back = SpatialSolution.from_json(path)
    assert all(np.array_equal(f.velocity, g.velocity) for f, g in zip(out.frames, back.frames))


def test_a_frame_not_covered_raises_or_is_left_without_velocity(helical, monkeypatch):
    """strict: the first frame whose re-solve lands elsewhere raises, naming it (RESOLVE_TOL binds), as
    do rates that miss the end equations (CLOSURE_TOL binds);
    not strict: that frame has no velocity, the others theirs, and the reason is listed."""
    import snakeopt.velocity3 as v3
    from snakeopt.errors import PlanningError

    pb, sol = helical
    real = v3.frame_states3

    def moved(problem, frame, steps, previous=None):
        if frame.depth == sol.frames[1].depth:  # frame 1's re-solve: another optimum
            raise PlanningError("velocity3: the base segment at depth 0.2213, re-solved warm from the frame's "
                                "coefficients, lands 1e-3 away (another optimum)")
        return real(problem, frame, steps, previous)

    with monkeypatch.context() as m:  # RESOLVE_TOL binds: no re-solve lands exactly on the frame
        m.setattr(v3, "RESOLVE_TOL", 0.0)
        with pytest.raises(PlanningError, match=r"depth 0\.2013, re-solved warm from the frame's coefficients, lands "
                                                r"\d\.\d{3}e-\d+ away \(another optimum\)"):
            add_velocities3(pb, sol)
    with monkeypatch.context() as m:  # CLOSURE_TOL binds: the rates keep the end equations to ~1e-10, not to 0
        m.setattr(v3, "CLOSURE_TOL", 0.0)
        with pytest.raises(PlanningError, match=r"frame 0 \(depth 0\.2013\): the rates miss the end equations by "
                                                r"\d\.\d{3}e-\d+ \(v\(end\) - t\(end\)\)"):
            add_velocities3(pb, sol)
    with monkeypatch.context() as m:  # a singular sensitivity: non-finite rates are refused, not written
        real_kkt = v3.kkt_sensitivity3
        m.setattr(v3, "kkt_sensitivity3", lambda *a, **k: (np.full_like(real_kkt(*a, **k)[0], np.nan),
                                                           real_kkt(*a, **k)[1]))
        with pytest.raises(PlanningError, match=r"frame 0 \(depth 0\.2013\): non-finite velocities"):
            add_velocities3(pb, sol)
    monkeypatch.setattr(v3, "frame_states3", moved)
    with pytest.raises(PlanningError, match="depth 0.2213"):
        add_velocities3(pb, sol)
    skipped = []
    out = add_velocities3(pb, sol, strict=False, skipped=skipped)
    assert out.frames[1].velocity is None and out.frames[0].velocity.shape == (SAMPLES3, 3)
    assert [k for k, _ in skipped] == [1] and "another optimum" in skipped[0][1]


@pytest.mark.gate
def test_velocity_with_an_active_obstacle_row_matches_central_differences():
    # pipe_elbows in 20 steps: the sphere beside the base binds from frame 16 (depth 0.3789) on
    pb = dataclasses.replace(load_spatial_problem(SPATIAL / "pipe_elbows.toml"), steps=20)
    sol = _solution(pb)
    steps = velocity_steps(pb, None, None)
    k, h = 16, 5e-4
    fd, state, active = _central(pb, sol, k, steps, h)
    assert _contacts(steps.nlp, state[0]) == 1 and active == [1, 1]  # the same contact at d - h, d, d + h
    v, info = frame_velocity3(pb, sol, k, steps=steps, info=True)
    dz, kkt = info["rates"]["base"]
    assert kkt["exchange"], "the contact at an exchange point is held as the semi-infinite constraint"
    keep = _off_breaks(sol, k, h)
    assert np.allclose(v[keep], fd[keep], rtol=0, atol=_tolerance(h))  # measured max 5.4e-6
    v0 = frame_velocity3(pb, sol, k, steps=steps, zero=True)
    assert np.max(np.abs(v0 - fd)[keep]) > 1e3 * _tolerance(h)


@pytest.mark.parametrize("depths", [(0.3013, 0.3213), (0.6013, 0.6213)], ids=["interior", "free-tip"])
def test_planar_reduction_matches_the_planar_velocities(depths):
    from snakeopt.planner import Planner
    from snakeopt.velocity import exterior_rates, frame_velocity

    planar = load_problem(ROOT / "problems" / "s_bend.toml")
    pb = embed_problem(planar, depth=depths, steps=2)
    sol = _solution(pb)
    pl = Planner(planar, certify=False)
    pl.build_legs()
    st = {}
    frames = [pl.frame(k, d, st) for k, d in enumerate(depths)]
    steps = velocity_steps(pb, None, None)
    for k, f in enumerate(frames):
        # the same optimum (kappa2 held at zero); embed_problem maps (x1, x2) to (x1, x2, 0)
        X = sol.frames[k].curve.position(f.s * planar.length)
        assert np.allclose(X[:, :2], np.stack([f.x1, f.x2], 1), rtol=0, atol=1e-9)
        v = frame_velocity3(pb, sol, k, s=f.s, steps=steps)
        vx1, vx2 = frame_velocity(f, exterior_rates(f))
        # both integrate eq 17-18 to ~1e-10 (the NLPs' panels against the numeric curves): measured 4.4e-10
        assert np.allclose(v, np.stack([vx1, vx2, np.zeros_like(vx1)], 1), rtol=0, atol=1e-8)


@pytest.mark.gate
def test_between_segment_matches_central_differences():
    # two_tubes: frame 20 (depth 0.6) has a between segment whose rows bind (the sphere by the connector)
    from snakeopt.planner3 import spatial_path

    pb = load_spatial_problem(SPATIAL / "two_tubes.toml")
    legs = spatial_path(pb, spatial_nlp(pb.family))
    sol = _solution(pb, legs)
    steps = velocity_steps(pb, None, legs)
    k, h = 20, 5e-4
    fd, state, _ = _central(pb, sol, k, steps, h)
    assert state[1] and state[1][0].active > 0
    v, info = frame_velocity3(pb, sol, k, steps=steps, info=True)
    assert ("between", 0) in info["rates"]
    keep = _off_breaks(sol, k, h)
    assert np.allclose(v[keep], fd[keep], rtol=0, atol=_tolerance(h))


@pytest.mark.gate
def test_free_tip_with_a_goal_matches_central_differences():
    # tube_exit_goal: past the exit the free tip bends toward the goal (its penalty), no contact yet
    pb = dataclasses.replace(load_spatial_problem(SPATIAL / "tube_exit_goal.toml"), steps=3, depth=(0.2513, 0.3013))
    sol = _solution(pb)
    steps = velocity_steps(pb, None, None)
    k, h = 1, 5e-4
    fd, state, _ = _central(pb, sol, k, steps, h)
    assert state[2] is not None and state[2].active == 0 and sol.frames[k].has_tip
    v, info = frame_velocity3(pb, sol, k, steps=steps, info=True)
    assert np.max(np.abs(info["rates"]["tip"][0])) > 1e-3  # the tip's shape moves with the depth
    keep = _off_breaks(sol, k, h)
    assert np.allclose(v[keep], fd[keep], rtol=0, atol=_tolerance(h))


@pytest.mark.gate
def test_an_edge_contact_is_refused():
    # pipe_elbows with a cube in the sphere's place: the base is held at the cube's edge (frame 12 on),
    # where the supporting-plane row lacks the edge's curvature: not covered, a clear error
    from snakeopt.errors import PlanningError
    from snakeopt.obstacle3 import Box

    pb0 = load_spatial_problem(SPATIAL / "pipe_elbows.toml")
    pb = dataclasses.replace(pb0, steps=20, obstacles=(Box(pb0.obstacles[0].center, [0.035] * 3),))
    sol = _solution(pb)
    steps = velocity_steps(pb, None, None)
    assert not sol.frames[10].active
    frame_velocity3(pb, sol, 10, steps=steps)  # clear of the cube: covered
    with pytest.raises(PlanningError, match="edge or a vertex"):
        frame_velocity3(pb, sol, 12, steps=steps)

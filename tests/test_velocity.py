"""Velocity kinematics (eqs 13-18) against finite differences of re-solved neighbouring depths."""

import copy

import numpy as np
import pytest
from scipy.integrate import quad

from snakeopt.planner import Planner
from snakeopt.problem import load_problem
from snakeopt.velocity import add_velocities, exterior_rates, frame_velocity

from conftest import PROBLEMS, ROOT, gated


def _frames_at(pb, depths_wanted):
    """Frames at the given depths, each warm-started along the schedule, with their planner state."""
    pl = Planner(pb, certify=False)
    pl.build_legs()
    out = []
    for d in depths_wanted:
        st = {}
        grid = np.linspace(pb.schedule.depth[0], d, 8)
        for k, dd in enumerate(grid):
            f = pl.frame(k, float(dd), st)
        out.append((pl, f, st))
    return out


def _fd_velocity(pl, f, st, delta=1e-7):
    # delta small: where a boundary passes a sample, x(s, d) has a kink in dv/dd and the central
    # difference is only first order there (error ~ delta * jump)
    fp = pl.frame(0, f.depth + delta, copy.deepcopy(st))
    fm = pl.frame(0, f.depth - delta, copy.deepcopy(st))
    return (np.stack([fp.x1, fp.x2], 1) - np.stack([fm.x1, fm.x2], 1)) / (2 * delta)


def _fd4_velocity(pl, f, st, delta=1e-5):
    """Fourth-order central difference (Richardson of the central differences at delta and 2 delta):
    truncation ~delta**4, so delta can be large enough to keep the solver's noise (~1e-13) small."""
    def at(dd):
        fr = pl.frame(0, f.depth + dd, copy.deepcopy(st))
        return np.stack([fr.x1, fr.x2], 1)

    return (8 * (at(delta) - at(-delta)) - (at(2 * delta) - at(-2 * delta))) / (12 * delta)


def _depths(pb):
    """Three depths between the schedule's samples, off the grid where a boundary sits on a sampled s
    (half a sample spacing away), and one on it."""
    d0, d1 = Planner(pb).depths()[[0, -1]]  # a field runs to the path's end, found with the connectors
    L = pb.length
    ds = [d + 0.5 * L / 200 for d in np.linspace(d0, d1, 5)[1:-1]]
    # a depth where a boundary sits exactly on a sampled s (samples at multiples of L/200)
    ds.append(L - round((L - (d0 + d1) / 2) * 200) / 200)
    return ds


#: The problems whose velocities the suite checks against central differences: one tunnel, two
#: (a connector, a between segment), a field, a free tip with an active goal and with the curvature
#: bound active; the others (about 200 s) are ``gate`` tests that .ci/run runs after it.
VELOCITY_SUITE = {"paper_fig5", "s_bend", "multi_tunnel", "bind_goal", "bind_tip_kappa", "field_maze"}


@pytest.mark.parametrize("path", gated(PROBLEMS, VELOCITY_SUITE))
def test_velocity_matches_central_differences(path):
    pb = load_problem(path)
    assert pb.exterior.objective == "bending"
    frames = _frames_at(pb, _depths(pb))
    for k, (pl, f, st) in enumerate(frames):
        v = np.stack(frame_velocity(f, exterior_rates(f)), 1)
        # where the curvature bound is active the exchange's back-off (a relative ~1e-6 on kmax,
        # see snakeopt.avoidance) moves between neighbouring depths: measured up to 4.4e-2 there
        kappa_active = any(a["curvature"] for a in f.active)
        if k < len(frames) - 1:
            # smooth in the depth except where a curvature jump (a segment boundary or a junction of
            # tunnel pieces, moving along s) passes a sample: those samples are left out here
            fd = _fd4_velocity(pl, f, st)
            breaks = np.asarray(f.curve.breaks) / pb.length  # f.s is normalized, the curve in lengths
            near = np.min(np.abs(f.s[:, None] - breaks[None, :]), axis=1) <= 1e-4
            err = np.max(np.abs(fd - v)[~near]) / np.max(np.abs(v))
            assert err <= (5e-2 if kappa_active else 1e-8), err  # measured <= 9e-10 (bind_pinch)
        else:
            # a boundary on a sample: x(s, d) has a kink in dv/dd there, so only the second-order
            # difference at a small delta (error ~ delta * jump ~ 4e-7, the noise ~1e-13 / delta)
            fd = _fd_velocity(pl, f, st)
            assert np.max(np.abs(fd - v)) <= (5e-2 if kappa_active else 1e-6) * np.max(np.abs(v))


def test_velocity_where_a_tunnel_junction_passes_a_sample():
    pb = load_problem()  # paper: junctions at s1 + L and s1 + 2L
    pl, f, st = _frames_at(pb, [0.3])[0]
    junctions = [1 - 0.3 + 0.2, 1 - 0.3 + 0.4]
    assert any(np.isclose(f.s, j, atol=1e-12).any() for j in junctions)
    v = np.stack(frame_velocity(f, exterior_rates(f)), 1)
    assert np.max(np.abs(_fd_velocity(pl, f, st) - v)) <= 1e-6 * np.max(np.abs(v))


@pytest.mark.parametrize("name", ["paper_fig5", "multi_tunnel", "s_bend"])
def test_interior_points_move_tangentially(name):
    pb = load_problem(ROOT / "problems" / f"{name}.toml")
    pl = Planner(pb)
    sol = add_velocities(pb, pl.plan())
    for f in sol.frames[1:]:
        th = f.theta
        normal = f.vx1 * np.cos(th) - f.vx2 * np.sin(th)
        speed_t = f.vx1 * np.sin(th) + f.vx2 * np.cos(th)
        s = f.s * pb.length
        for g in f.segments:
            if g.role == "tunnel":
                m = (s > g.s0 + 1e-12) & (s <= g.s1)
                assert np.all(np.abs(normal[m]) <= 1e-9)
                assert np.allclose(speed_t[m], 1.0, rtol=0, atol=1e-9)  # one unit along the tunnel per unit depth
        assert abs(f.vx1[0]) < 1e-15 and abs(f.vx2[0]) < 1e-15  # the base is fixed


@pytest.mark.parametrize("name,modes", [("paper_fig5", "paper"), ("paper_fig5", "fourier"),
                                        ("s_bend", "legendre"), ("multi_tunnel", "fourier")])
def test_rates_satisfy_eqs_15_16(name, modes):
    pb = load_problem(ROOT / "problems" / f"{name}.toml").with_options(modes=modes, count=1 if modes == "paper" else 6)
    pl, f, st = _frames_at(pb, [0.35])[0]
    rates = exterior_rates(f)
    base = f.curve.pieces[0]
    rate, dl, ds0 = rates[0]
    l = base.span
    fam = base.family
    a = np.array(base.coeffs)
    # eq 15 with an independent adaptive quadrature: int_0^l dkappa/dd ds + kappa(l) ds1/dd = 0, ds1/dd = dl/dd
    eps = 1e-7
    dk = lambda s: float(sum(r * b for r, b in zip(rate, fam.basis(np.array(s), l)))) + dl * (
        float(fam.kappa(np.array(s), l + eps, a)) - float(fam.kappa(np.array(s), l - eps, a))) / (2 * eps)
    eq15 = quad(dk, 0, l, epsabs=1e-13, limit=200)[0] + float(fam.kappa(np.array(l), l, a)) * dl
    assert abs(eq15) <= 1e-7  # the l-derivative above is a central difference (error ~1e-8)
    # eq 11 and eq 16 (the end heading and position stay put: l(d) = L - d moves the end, a(d) keeps
    # it), again by adaptive quadrature with the l-derivative of theta by central differences
    th = lambda u, ll=l: float(fam.theta(np.array(u), ll, a))
    dth = lambda u: float(sum(r * b for r, b in zip(rate, fam.basis_integral(np.array(u), l)))) + dl * (
        th(u, l + eps) - th(u, l - eps)) / (2 * eps)
    eq11 = dth(l) + float(fam.kappa(np.array(l), l, a)) * dl
    eq16 = [quad(lambda u: dth(u) * np.cos(th(u)), 0, l, epsabs=1e-13, limit=200)[0] + np.sin(th(l)) * dl,
            quad(lambda u: -dth(u) * np.sin(th(u)), 0, l, epsabs=1e-13, limit=200)[0] + np.cos(th(l)) * dl]
    assert max(abs(eq11), *map(abs, eq16)) <= 1e-7
    assert f.rates[0].role == "base" and f.rates[0].piece == 0 and f.rates[0].length == dl == -1.0


def test_smooth_objective_velocities_keep_the_entrance_fixed():
    pb = load_problem().with_options(modes="fourier", count=6, objective="smooth", steps=30)
    sol = Planner(pb).plan()
    assert sol.success
    for f in sol.frames:
        s1 = f.segments[0].s1
        vx1, vx2 = frame_velocity(f, exterior_rates(f), s=np.array([s1]))
        # the entrance is fixed: d/dd x(s1(d), d) = v(s1) + x'(s1) ds1/dd = 0 with ds1/dd = -1
        th = f.curve.theta(np.array([s1]))[0]
        assert abs(vx1[0] - np.sin(th)) < 1e-9 and abs(vx2[0] - np.cos(th)) < 1e-9

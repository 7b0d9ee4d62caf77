"""Spatial solution.json: what is written is the curve (checked by an independent integration),
it reads back exactly, and a reader refuses every kind of file that is not what it says."""

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from snakeopt.planner3 import embed_problem, solve_spatial
from snakeopt.problem import load_problem
from snakeopt.problem3 import load_spatial_problem
from snakeopt.solution import Solution
from snakeopt.solution3 import MAX_PIECES3, MAX_SAMPLES3, SAMPLE_TOL, SpatialSolution

#: the module fixtures whose tests run in one pytest-xdist worker (conftest: each planned once)
XDIST_GROUPS = ("solved", "tipped", "multi")


@pytest.fixture(scope="module")
def solved():
    pb = dataclasses.replace(load_spatial_problem("problems/spatial/helical_tunnel.toml"), steps=3)
    sol = solve_spatial(pb)
    return pb, sol, sol.to_dict()


def test_it_reads_back_exactly(solved, tmp_path):
    _, sol, d = solved
    path = tmp_path / "solution.json"
    sol.to_json(path)
    back = SpatialSolution.from_json(path)
    assert back.to_dict() == d
    assert json.loads(path.read_text()) == d
    s = np.linspace(0.0, 1.0, 333)
    for f, g in zip(sol.frames, back.frames):
        assert np.array_equal(f.curve.position(s), g.curve.position(s))
        assert f.certificate == g.certificate and f.roll == g.roll


def test_a_file_from_before_the_self_check_reads_and_says_so(solved):
    # solution.json files written before certificates had self_clearance stay readable: the check
    # reads as not made (nan), and is written back absent
    _, sol, d = solved
    assert all(math.isfinite(f.certificate.self_clearance) for f in sol.frames)
    old = copy.deepcopy(d)
    for fr in old["frames"]:
        del fr["certificate"]["self_clearance"]
    back = SpatialSolution.from_dict(old)
    assert back.success and all(math.isnan(f.certificate.self_clearance) for f in back.frames)
    assert back.to_dict() == old


def _integrate(fr, L):
    """x(s) and R(s) by solve_ivp of R' = R [k1, k2, 0]^, x' = t with the file's own kappa1, kappa2
    (piece by piece from the curve table), an integration independent of the Magnus panels."""
    from snakeopt.solution3 import _curve_from_dict

    curve = _curve_from_dict(fr["curve"], "curve", L, [10 ** 9], fr["roles"][-1:] == ["tip"])
    R0, x0 = np.array(fr["curve"]["frame"]), np.array(fr["curve"]["origin"])

    def rhs(s, y):
        R = y[:9].reshape(3, 3)
        k1, k2 = curve.kappa(np.array([s]))[0]
        K = np.array([[0.0, 0.0, k2], [0.0, 0.0, -k1], [-k2, k1, 0.0]])
        return np.concatenate([(R @ K).ravel(), R[:, 2]])

    s = np.asarray(fr["s"]) * L
    out = solve_ivp(rhs, (0.0, L), np.concatenate([R0.ravel(), x0]), method="DOP853", rtol=1e-13, atol=1e-13,
                    t_eval=s, max_step=0.01)
    return out.y[:9].T.reshape(-1, 3, 3), out.y[9:].T


def test_the_samples_are_the_curve_by_an_independent_integration(solved):
    pb, _, d = solved
    fr = d["frames"][-1]
    R, x = _integrate(fr, d["length"])
    got = np.stack([fr["x1"], fr["x2"], fr["x3"]], axis=1)
    assert np.allclose(got, x, atol=1e-10, rtol=0)
    for j, key in enumerate(("n1", "n2", "t")):
        assert np.allclose(np.array(fr[key]), R[:, :, j], atol=1e-10, rtol=0)
    # the frame vectors orthonormal, the tip at the tunnel's centreline at the frame's depth
    F = np.stack([np.array(fr[k]) for k in ("n1", "n2", "t")], axis=2)
    assert np.allclose(np.einsum("mji,mjk->mik", F, F), np.eye(3), atol=1e-13, rtol=0)
    assert np.allclose(got[-1], pb.tunnel.point(np.array([fr["depth"]]))[0], atol=1e-9, rtol=0)


def test_a_planar_problem_writes_x3_zero_and_the_planar_samples():
    pb = load_problem("problems/s_bend.toml").with_options(steps=2, depth=(0.2, 0.4))
    from snakeopt.planner import Planner

    planar = Planner(pb).plan()
    d = solve_spatial(embed_problem(pb)).to_dict()
    for fr, g in zip(d["frames"], planar.frames):
        s = np.asarray(fr["s"]) * pb.length
        assert np.allclose(np.stack([fr["x1"], fr["x2"]], 1), g.curve.position(s), atol=1e-10, rtol=0)
        assert np.allclose(fr["x3"], 0.0, atol=1e-15, rtol=0)
        assert np.allclose(np.array(fr["n1"]), [0.0, 0.0, -1.0], atol=1e-15, rtol=0)
        assert np.allclose(fr["kappa2"], 0.0, atol=1e-12, rtol=0)  # interior arcs: kappa cos(pi / 2)


def _edit(d, fn):
    e = copy.deepcopy(d)
    fn(e)
    return e


def _set(path, value):
    def fn(e):
        *head, last = path
        for k in head:
            e = e[k]
        e[last] = value(e[last]) if callable(value) else value
    return fn


def _both(k, key, value):
    """The certificate's number and the frame's copy of it."""
    def fn(e):
        e["frames"][k][key] = value
        e["frames"][k]["certificate"][key] = value
    return fn


def _base(k, **changes):
    """The base piece of frame k changed, its coefficients row kept equal to it."""
    def fn(e):
        p = e["frames"][k]["curve"]["pieces"][0]
        p.update(changes)
        e["frames"][k]["coefficients"][0] = [*p["coeffs1"], *p["coeffs2"]]
    return fn


def _swap12(e):
    f = e["frames"]
    f[1], f[2] = f[2], f[1]
    f[1]["index"], f[2]["index"] = 1, 2


BAD = [
    ("planar format", _set(["format"], "snakeopt.solution/1"), r"^format: a planar solution"),
    ("other format", _set(["format"], "x"), r"^format: expected one of 'snakeopt.solution3/1'"),
    ("dimension 4", _set(["dimension"], 4), r"^dimension: expected 3, found 4"),
    ("NaN depth", _set(["frames", 0, "depth"], math.nan), r"^frames\[0\]\.depth: expected a finite number"),
    ("a short x3", _set(["frames", 1, "x3"], lambda v: v[:-1]), r"^frames\[1\]\.x3: expected a list of 201"),
    ("a moved sample", _set(["frames", 2, "x2"], lambda v: v[:5] + [v[5] + 2e-9] + v[6:]),
     r"^frames\[2\]\.x2: expected the samples of the frame's curve"),
    ("a turned frame vector", _set(["frames", 2, "n2", 7], lambda v: [v[0], v[1] + 1e-6, v[2]]),
     r"^frames\[2\]\.n2: expected the samples"),
    ("coefficients not the curve's", _set(["frames", 1, "coefficients", 0], lambda v: [v[0] + 1e-3, *v[1:]]),
     r"^frames\[1\]\.coefficients\[0\]: expected the base piece's"),
    ("a curve of another length", _set(["frames", 1, "curve", "pieces", 1, "length"], lambda v: v * 1.01),
     r"^frames\[1\]\.curve: expected pieces of total length"),
    ("a frame that is no rotation", _set(["frames", 0, "curve", "frame", 0], [2.0, 0.0, 0.0]),
     r"^frames\[0\]\.curve\.frame: expected a rotation"),
    ("bounds off the depth", _set(["frames", 2, "bounds", 1], lambda v: v * 0.99),
     r"^frames\[2\]\.bounds: expected the base segment's end"),
    ("frames out of order", _set(["frames", 1, "index"], 5), r"^frames\[1\]\.index: expected 1"),
    ("a modal piece inside", _set(["frames", 2, "curve", "pieces", 1], lambda v: {**v, "type": "modal",
                                  "family": "fourier", "coeffs1": [0.0] * 3, "coeffs2": [0.0] * 3, "span": 1.0,
                                  "start": 0.0}), r"^frames\[2\]\.curve\.pieces\[1\]\.type: expected 'helix'"),
    ("an unknown family", _set(["frames", 0, "curve", "pieces", 0, "family"], "chebyshev"),
     r"^frames\[0\]\.curve\.pieces\[0\]\.family: expected one of"),
    ("a failed certificate passed off", _set(["frames", 1, "certificate", "failures"], ["clearance 0 below"]),
     r"^frames\[1\]\.certificate\.failures: expected no failures \(success is true\)"),
    ("clearance below the margin", _both(1, "clearance", 0.0099),
     r"^frames\[1\]\.certificate\.clearance: expected >= the margin 0\.01"),
    ("wall clearance below", _set(["frames", 0, "certificate", "wall_clearance"], 0.005),
     r"^frames\[0\]\.certificate\.wall_clearance: expected >= the margin"),
    ("the body meeting itself", _set(["frames", 2, "certificate", "self_clearance"], 0.0099),
     r"^frames\[2\]\.certificate\.self_clearance: expected >= the margin 0\.01 \(success is true\)"),
    ("a residual too large", _both(2, "residual", 2e-9),
     r"^frames\[2\]\.certificate\.residual: expected <= 1e-09"),
    ("a frame's clearance not its certificate's", _set(["frames", 1, "clearance"], -5.0),
     r"^frames\[1\]\.clearance: expected the certificate's clearance"),
    ("a collision at margin 0", lambda e: (_set(["margin"], 0.0)(e), _both(0, "clearance", -1e-10)(e)),
     r"^frames\[0\]\.certificate: expected clearances above 0 \(success is true\), found -1e-10"),
    ("a first frame that moved", _set(["frames", 0, "certificate", "motion"], 5.0),
     r"^frames\[0\]\.certificate\.motion: expected 0 for the first frame"),
    ("frames out of depth order", _swap12, r"^frames\[2\]\.depth: expected a depth above the previous"),
    ("kappa above the bound on the curve", lambda e: (_set(["max_curvature"], 5.0)(e),
                                                       [f["certificate"].update(max_kappa=1.0) for f in e["frames"]]),
     r"^frames\[0\]\.curve: expected \|kappa\| <= max_curvature 5\.0 at the samples"),
    ("segments reversed", _set(["frames", 1, "kinds"], ["interior", "exterior"]),
     r"^frames\[1\]\.kinds: expected \['exterior', 'interior'\]"),
    ("an interior with coefficients", _set(["frames", 1, "coefficients", 1], [1.0]),
     r"^frames\[1\]\.coefficients: expected the base's coefficients, then \[\] for the interior"),
    ("41 modes", _set(["frames", 0, "curve", "pieces", 0, "coeffs1"], [0.0] * 41),
     r"^frames\[0\]\.curve\.pieces\[0\]\.coeffs1: expected a list of at most 40"),
    ("a span of 1e-300", _base(0, family="paper-pair", coeffs1=[1e12, 0.0], coeffs2=[0.0, 0.0], span=1e-300),
     r"^frames\[0\]\.curve\.pieces\[0\]\.span: expected at least 1e-09 x the length"),
    ("a base turning 1e8 radians", _base(0, coeffs1=[1e8] * 6),
     r"^frames\[0\]\.curve\.pieces\[0\]: expected a modal segment turning at most 204\.8 radians"),
    ("kappa above the bound", _set(["frames", 2, "certificate", "max_kappa"], 30.001),
     r"^frames\[2\]\.certificate\.max_kappa: expected <= max_curvature 30"),
    ("a jump between frames", _set(["frames", 2, "certificate", "motion"], 10.5),
     r"^frames\[2\]\.certificate\.motion: expected <= 10 \(success is true\), found 10\.5"),
    ("a certificate missing a check", _set(["frames", 2, "certificate"], {"residual": 0.0}),
     r"^frames\[2\]\.certificate: missing key 'interior_offset'"),
    ("success without a certificate", _set(["frames", 2, "certificate"], {}),
     r"^frames\[2\]\.certificate: expected the checks of a certified frame"),
    ("success without frames", _set(["frames"], []), r"^success: expected false for a solution without frames"),
    ("too many samples", _set(["frames", 0, "s"], [0.0] * (MAX_SAMPLES3 + 1)),
     rf"^frames\[0\]\.s: expected a list of at most {MAX_SAMPLES3}"),
    ("too many pieces", _set(["frames", 0, "curve", "pieces"], lambda v: v * (MAX_PIECES3 // len(v) + 1)),
     rf"^frames\[0\]\.curve\.pieces: expected a list of at most {MAX_PIECES3}"),
    ("a boolean length", _set(["length"], True), r"^length: expected a finite number in \(0, 1e\+12\], found true"),
]


@pytest.mark.parametrize("name,fn,message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_file_is_refused_in_one_line(solved, name, fn, message):
    text = json.dumps(_edit(solved[2], fn))
    with pytest.raises(ValueError, match=message) as info:
        SpatialSolution.from_json(text)
    assert "\n" not in str(info.value)


def test_the_sample_tolerance_binds(solved):
    """A sample moved by half the tolerance reads; by twice it does not."""
    d = solved[2]
    for shift, ok in ((0.5 * SAMPLE_TOL, True), (2 * SAMPLE_TOL, False)):
        e = _edit(d, _set(["frames", 1, "x1"], lambda v: [v[0] + shift, *v[1:]]))
        if ok:
            SpatialSolution.from_dict(e)
        else:
            with pytest.raises(ValueError, match=r"x1: expected the samples"):
                SpatialSolution.from_dict(e)


def test_a_failed_plan_may_say_so(solved):
    """With success false, a failing certificate is a record, not a lie: it reads."""
    d = _edit(solved[2], _both(1, "clearance", -0.5))
    d["success"], d["message"] = False, "step 1: the frame fails its certificate"
    sol = SpatialSolution.from_dict(d)
    assert not sol.success and sol.frames[1].certificate.clearance == -0.5


def test_the_reading_budget_binds(solved, monkeypatch):
    """The Magnus panels and pieces the frames need: a budget of exactly that reads, one less not."""
    import snakeopt.solution3 as solution3

    d = solved[2]
    need = sum(solution3._curve_from_dict(f["curve"], "c", d["length"], [10 ** 9]).pieces[0].panels()
               + len(f["curve"]["pieces"]) for f in d["frames"])
    monkeypatch.setattr(solution3, "MAX_WORK3", need)
    SpatialSolution.from_dict(d)
    monkeypatch.setattr(solution3, "MAX_WORK3", need - 1)
    with pytest.raises(ValueError, match=rf"^frames\[2\]\.curve: expected curves of at most {need - 1} Magnus panels"):
        SpatialSolution.from_dict(d)


def test_each_reader_points_to_the_other(solved, tmp_path):
    path = tmp_path / "solution.json"
    path.write_text(json.dumps(solved[2]))
    with pytest.raises(ValueError, match=r"solution\.json: format: a spatial solution \(snakeopt\.solution3/1\): read it "
                                         r"with snakeopt\.solution3\.SpatialSolution\.from_json$"):
        Solution.from_json(path)
    # a message about a file starts with its path
    path.write_text(json.dumps(_edit(solved[2], _set(["frames", 0, "x1"], "x"))))
    with pytest.raises(ValueError, match=r"solution\.json: frames\[0\]\.x1: expected a list, found 'x'"):
        SpatialSolution.from_json(path)


@pytest.fixture(scope="module")
def tipped():
    """Two frames past the exit of tests/test_planner3.py's tip problem (its sphere held off)."""
    from snakeopt.problem3 import parse_spatial_problem
    from test_planner3 import TIP

    pb = dataclasses.replace(parse_spatial_problem(TIP, "tip.toml"), steps=2, depth=(0.3, 0.4))
    sol = solve_spatial(pb)
    return pb, sol, sol.to_dict()


def test_a_free_tip_is_written_and_read_back(tipped, tmp_path):
    pb, sol, d = tipped
    assert all(f.has_tip for f in sol.frames)
    fr = d["frames"][-1]
    T, L = pb.tunnel.length, pb.length
    assert fr["roles"] == ["base", "tunnel", "tip"] and fr["kinds"] == ["exterior", "interior", "exterior"]
    assert fr["bounds"] == pytest.approx([0.0, (L - 0.4) / L, (L - 0.4 + T) / L, 1.0], abs=1e-15)
    assert fr["coefficients"][2] == [*sol.frames[-1].tip_coeffs1, *sol.frames[-1].tip_coeffs2]
    sol.to_json(tmp_path / "solution.json")
    back = SpatialSolution.from_json(tmp_path / "solution.json")
    assert back.to_dict() == d
    for f, g in zip(sol.frames, back.frames):
        assert np.array_equal(f.tip_coeffs1, g.tip_coeffs1) and np.array_equal(f.tip_coeffs2, g.tip_coeffs2)
    # snakeopt solve's summary: how near the tip came to the goal, from the file's last sample
    from snakeopt.commands3 import spatial_summary, spatial_summary_text

    summary = spatial_summary(pb, sol, [], "out", 1.0)
    end = np.array([fr["x1"][-1], fr["x2"][-1], fr["x3"][-1]])
    assert summary["goal_distance"] == pytest.approx(float(np.linalg.norm(end - pb.goal)), abs=1e-12)
    assert "distance from the goal (last)  " in spatial_summary_text(summary)
    # the samples, tip included, are the curve by solve_ivp
    R, x = _integrate(fr, L)
    assert np.allclose(np.stack([fr["x1"], fr["x2"], fr["x3"]], axis=1), x, atol=1e-10, rtol=0)
    assert np.allclose(np.array(fr["t"]), R[:, :, 2], atol=1e-10, rtol=0)


@pytest.mark.parametrize("fn,message", [
    (_set(["frames", 1, "coefficients", 2, 0], lambda v: v + 1.0),
     r"^frames\[1\]\.coefficients\[2\]: expected the tip piece's coeffs1 then coeffs2"),
    (lambda e: [_set(["frames", 1, k], lambda v: v[:2])(e) for k in ("roles", "kinds", "indices")],
     r"^frames\[1\]\.coefficients: expected the base's coefficients, then \[\] for the interior, found"),
    (_set(["frames", 1, "bounds", 2], lambda v: v * 0.99), r"^frames\[1\]\.bounds: expected the tip's start"),
    (_set(["frames", 1, "roles", 2], "tunnel"), r"^frames\[1\]\.roles: expected \['base', 'tunnel', 'tip'\] "
     r"\(depth 0\.4\), found"),
    (lambda e: [_set(["frames", 1, k], lambda v: v[:2])(e) for k in ("kinds", "indices")],
     r"^frames\[1\]\.kinds: expected \['exterior', 'interior', 'exterior'\] \(depth 0\.4\), found"),
    (_set(["frames", 1, "curve", "pieces", -1], lambda v: {"type": "helix", "length": v["length"], "curvature": 0.0,
                                                           "torsion": 0.0, "direction": 0.0}),
     r"^frames\[1\]\.curve\.pieces: expected the base, the interior's pieces and the modal tip"),
], ids=["tip coefficients", "tip not in the layout", "tip bound", "tip role", "tip roles alone", "tip not modal"])
def test_a_bad_tip_is_refused_in_one_line(tipped, fn, message):
    with pytest.raises(ValueError, match=message) as info:
        SpatialSolution.from_json(json.dumps(_edit(tipped[2], fn)))
    assert "\n" not in str(info.value)


def test_the_piece_cap_holds_the_most_tunnels_and_the_tip():
    # a file's curve may hold the base, the most tunnels of the most pieces, a connector or between
    # segment between each two, and the free tip
    from snakeopt.problem import LIMITS

    T, P = LIMITS["tunnels"], LIMITS["pieces"]
    assert MAX_PIECES3 == 1 + T * P + (T - 1) + 1


# -- several tunnels: the legs and eq 10's segments (a plan's frames, made without solving) ------

@pytest.fixture(scope="module")
def multi():
    """problems/spatial/two_tubes.toml's path with a connector of given coefficients and frames at
    depths in the first tunnel, on the connector, between the tunnels and past the last exit,
    their exterior segments' coefficients drawn at random (an uncertified plan: success false)."""
    from snakeopt.curve3 import ModalPiece3, SpatialCurve
    from snakeopt.path import Leg
    from snakeopt.planner3 import _assemble, spatial_path
    from snakeopt.solution3 import SpatialFrame

    pb = load_spatial_problem("problems/spatial/two_tubes.toml")
    n, rng = pb.family.count, np.random.default_rng(7)
    t0, t1 = pb.tunnels
    (R, x), c = t0.exit(), 0.25
    piece = ModalPiece3(pb.family, rng.normal(0, 2, n), rng.normal(0, 2, n), c)
    legs = (spatial_path(dataclasses.replace(pb, tunnels=(t0,)))[0],
            Leg("connector", 0, t0.length, c, (piece,), (R, x), SpatialCurve((piece,), x, R).end_pose()),
            Leg("tunnel", 1, t0.length + c, t1.length, tuple(t1.pieces), None, None))
    frames = []
    # the last depth is on a break of the first tunnel's pieces (its line and its arc): the
    # interior ends exactly there, not a rounding past it
    for depth in (0.1, 0.3, 0.55, 0.75, t0.pieces[0].length + t0.pieces[1].length):
        made = []

        def segment(role, leg, R, x, first):
            made.append((role, rng.normal(0, 2, 2 * n)))
            return made[-1][1]

        z = rng.normal(0, 2, 2 * n)
        curve, rolls = _assemble(pb, legs, depth, z, segment)
        between = [m for r, m in made if r == "between"]
        tip = [m for r, m in made if r == "tip"]
        frames.append(SpatialFrame(depth, z[:n], z[n:], rolls[0], curve,
                                   tip_coeffs1=tip[0][:n] if tip else None, tip_coeffs2=tip[0][n:] if tip else None,
                                   between_coeffs1=tuple(m[:n] for m in between),
                                   between_coeffs2=tuple(m[n:] for m in between)))
    path = tuple((g.kind, g.index, g.start, g.length) for g in legs)
    sol = SpatialSolution(pb.name, tuple(frames), pb.length, pb.margin, pb.max_curvature, False, "made", 0.0, path)
    return pb, legs, sol, sol.to_dict()


def test_frames_on_several_tunnels_are_written_and_read_back(multi, tmp_path):
    pb, legs, sol, d = multi
    assert d["legs"] == [{"kind": g.kind, "index": g.index, "start": g.start, "length": g.length} for g in legs]
    roles = [fr["roles"] for fr in d["frames"]]
    assert roles == [["base", "tunnel"], ["base", "tunnel", "connector"], ["base", "tunnel", "between", "tunnel"],
                     ["base", "tunnel", "between", "tunnel", "tip"], ["base", "tunnel"]]
    assert len(d["frames"][4]["curve"]["pieces"]) == 3  # the base, the line, the arc
    fr = d["frames"][3]
    L, T0, T1, c = pb.length, *(g.length for g in (legs[0], legs[2], legs[1]))
    ends = np.cumsum([L - 0.75, T0, c, T1])
    assert fr["bounds"] == pytest.approx([0.0, *(ends / L), 1.0], abs=1e-15)
    assert fr["indices"] == [-1, 0, 0, 1, -1] and fr["coefficients"][1] == [] and fr["coefficients"][3] == []
    f = sol.frames[3]
    assert fr["coefficients"][2] == [*f.between_coeffs1[0], *f.between_coeffs2[0]]
    sol.to_json(tmp_path / "solution.json")
    back = SpatialSolution.from_json(tmp_path / "solution.json")
    assert back.to_dict() == d and back.legs == sol.legs
    for f, g in zip(sol.frames, back.frames):
        assert len(f.between_coeffs1) == len(g.between_coeffs1)
        assert all(np.array_equal(a, b) for a, b in zip(f.between_coeffs1 + f.between_coeffs2,
                                                        g.between_coeffs1 + g.between_coeffs2))
    # the samples, connector and between segment included, are the curve by solve_ivp
    for fr in d["frames"][1:]:
        R, x = _integrate_pieces(fr, L)
        assert np.allclose(np.stack([fr["x1"], fr["x2"], fr["x3"]], axis=1), x, atol=1e-10, rtol=0)
        assert np.allclose(np.array(fr["t"]), R[:, :, 2], atol=1e-10, rtol=0)


def _integrate_pieces(fr, L):
    """solve_ivp of R' = R [k1, k2, 0]^, x' = t, kappa from the file's pieces evaluated directly
    (each modal piece's family at its own window, each helix's bending direction turned by its
    torsion), piece by piece."""
    from snakeopt.modes import mode_family

    starts = np.cumsum([0.0] + [p["length"] for p in fr["curve"]["pieces"]])

    def kappa(s):
        j = min(int(np.searchsorted(starts, s, side="right")) - 1, len(starts) - 2)
        p, u = fr["curve"]["pieces"][j], s - starts[j]
        if p["type"] == "helix":
            phi = p["direction"] + p["torsion"] * u
            # bending toward cos(phi) n1 + sin(phi) n2: the rotation rate (kappa1, kappa2) = k (-sin, cos)
            return -p["curvature"] * math.sin(phi), p["curvature"] * math.cos(phi)
        fam = mode_family(p["family"], len(p["coeffs1"]))
        v = np.array([p["start"] + u])
        return float(fam.kappa(v, p["span"], p["coeffs1"])[0]), float(fam.kappa(v, p["span"], p["coeffs2"])[0])

    def rhs(s, y):
        R = y[:9].reshape(3, 3)
        k1, k2 = kappa(s)
        K = np.array([[0.0, 0.0, k2], [0.0, 0.0, -k1], [-k2, k1, 0.0]])
        return np.concatenate([(R @ K).ravel(), R[:, 2]])

    R0, x0 = np.array(fr["curve"]["frame"]), np.array(fr["curve"]["origin"])
    y, out = np.concatenate([R0.ravel(), x0]), []
    s = np.asarray(fr["s"]) * L
    for a, b in zip(starts[:-1], starts[1:]):  # piece by piece: kappa jumps at the breaks
        pick = (s >= a) & ((s < b) | (b == starts[-1]))
        r = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-13, atol=1e-13, max_step=0.005, dense_output=True)
        if np.any(pick):
            out.append(r.sol(s[pick]).T)
        y = r.y[:, -1]
    Y = np.vstack(out)
    return Y[:, :9].reshape(-1, 3, 3), Y[:, 9:]


def _legs_edit(i, key, value):
    return _set(["legs", i, key], value)


@pytest.mark.parametrize("fn,message", [
    (_legs_edit(1, "kind", "tunnel"), r"^legs\[1\]: expected kind 'connector' with index 0 \(tunnels and connectors "
     r"alternate from tunnel 0\), found kind 'tunnel' with index 0"),
    (_legs_edit(2, "start", lambda v: v + 1e-6), r"^legs\[2\]\.start: expected 0\.4\d+ \(where the leg before ends\)"),
    (_legs_edit(1, "length", 0.0), r"^legs\[1\]\.length: expected a length above 0"),
    (lambda e: e["legs"].append({"kind": "connector", "index": 1, "start": 2.0, "length": 0.1}) or
     e["legs"][-1].update(start=e["legs"][2]["start"] + e["legs"][2]["length"]),
     r"^legs: expected a path that ends with a tunnel, found 4 legs"),
    (lambda e: e["legs"].pop(), r"^legs: expected a list of at least 3"),
    (_set(["frames", 2, "roles", 2], "connector"), r"^frames\[2\]\.roles: expected \['base', 'tunnel', 'between', "
     r"'tunnel'\] \(depth 0\.55 on the file's legs\)"),
    (_set(["frames", 2, "bounds", 2], lambda v: v + 1e-9), r"^frames\[2\]\.bounds: expected \[0\.0, "),
    (_set(["frames", 2, "coefficients", 2, 0], lambda v: v + 1.0),
     r"^frames\[2\]\.coefficients\[2\]: expected the between piece's coeffs1 then coeffs2"),
    (_set(["frames", 1, "coefficients", 2], [1.0]),
     r"^frames\[1\]\.coefficients\[2\]: expected \[\] \(a connector the tip is on has no coefficients\)"),
    (_set(["frames", 2, "curve", "pieces", 4], lambda v: {**v, "length": v["length"] * 0.5}),
     r"^frames\[2\]\.curve\.pieces\[4\]: expected a modal piece 0\.2\d+ long \(segment 2, between\)"),
    (_set(["frames", 2, "curve", "pieces", 4], lambda v: {"type": "helix", "length": v["length"], "curvature": 0.0,
                                                          "torsion": 0.0, "direction": 0.0}),
     r"^frames\[2\]\.curve\.pieces\[4\]\.type: expected 'modal' \(each exterior segment and connector is one "
     r"modal piece"),
    (_set(["frames", 2, "curve", "pieces"], lambda v: v + [v[1]]), r"^frames\[2\]\.curve\.pieces: expected \d+ "
     r"pieces \(the segments'\), found"),
    (_set(["frames", 3, "depth"], 1.0), r"^frames\[3\]\.depth: expected a depth below the length 1\.0"),
], ids=["leg kind", "leg start", "leg length", "ends with a connector", "too few legs", "role", "bound",
        "between coefficients", "connector coefficients", "between length", "between not modal", "extra piece",
        "no base"])
def test_a_bad_path_or_segment_is_refused_in_one_line(multi, fn, message):
    with pytest.raises(ValueError, match=message) as info:
        SpatialSolution.from_json(json.dumps(_edit(multi[3], fn)))
    assert "\n" not in str(info.value)


# -- the discrete arm's fits (issue 16) ---------------------------------------------------------------


@pytest.fixture(scope="module")
def fitted(solved):
    from snakeopt.fitting3 import fit_solution3

    pb, sol, _ = solved
    out, table = fit_solution3(pb, sol, 5)
    return pb, out, out.to_dict(), table


def test_fits_are_written_and_read_back_exactly(fitted, tmp_path):
    _, sol, d, _ = fitted
    path = tmp_path / "solution.json"
    sol.to_json(path)
    back = SpatialSolution.from_json(path)
    assert back.to_dict() == d
    for f, g in zip(sol.frames, back.frames):
        assert sorted(g.fits) == ["constrained", "iterated", "linear", "nonlinear"]
        for m, r in f.fits.items():
            s = g.fits[m]
            assert s.q.shape == (5, 2) and s.joints.shape == (6, 3) and s.qdot.shape == (5, 2)
            assert np.array_equal(s.q, r.q) and np.array_equal(s.joints, r.joints) and np.array_equal(s.qdot, r.qdot)
            assert (s.G, s.max_error, s.clearance, s.collides, s.max_eps) == (r.G, r.max_error, r.clearance,
                                                                              r.collides, r.max_eps)


def _fit(k, name, key, value):
    return _set(["frames", k, "fits", name, key], value)


def _drop_fit(k, name):
    def fn(e):
        del e["frames"][k]["fits"][name]
    return fn


def _rename_fit(k, old, new):
    def fn(e):
        e["frames"][k]["fits"][new] = e["frames"][k]["fits"].pop(old)
    return fn


BAD_FITS = [
    ("three angles a joint", _fit(1, "nonlinear", "q", lambda v: [[*p, 0.0] for p in v]),
     r"^frames\[1\]\.fits\.nonlinear\.q\[0\]: expected a list of 2"),
    ("a joint too few", _fit(0, "linear", "joints", lambda v: v[:-1]),
     r"^frames\[0\]\.fits\.linear\.joints: expected 6 joints \(P_0 \.\. P_n for the 5 angle pairs of q\)"),
    ("a rate too many", _fit(2, "iterated", "qdot", lambda v: v + [[0.0, 0.0]]),
     r"^frames\[2\]\.fits\.iterated\.qdot: expected 5 rate pairs"),
    ("a NaN angle", _fit(2, "constrained", "q", lambda v: [[math.nan, v[0][1]], *v[1:]]),
     r"^frames\[2\]\.fits\.constrained\.q\[0\]\[0\]: expected a finite number"),
    ("a negative G", _fit(1, "nonlinear", "G", -1.0), r"^frames\[1\]\.fits\.nonlinear\.G: expected a finite number"),
    ("collides a string", _fit(1, "nonlinear", "collides", "no"), r"^frames\[1\]\.fits\.nonlinear\.collides: expected"),
    ("an unknown method", _rename_fit(1, "linear", "best"), r"^frames\[1\]\.fits: expected fits named linear, "),
    ("a frame missing a fit", _drop_fit(2, "iterated"),
     r"^frames\[2\]\.fits: expected the fits of frames\[0\] \(linear, iterated, nonlinear, constrained\), found "
     r"linear, nonlinear, constrained$"),
    ("another arm in one fit", lambda e: (_fit(2, "nonlinear", "q", lambda v: v[:-1])(e),
                                          _fit(2, "nonlinear", "joints", lambda v: v[:-1])(e),
                                          _fit(2, "nonlinear", "qdot", lambda v: v[:-1])(e)),
     r"^frames\[2\]\.fits\.nonlinear\.q: expected 5 angle pairs \(as in frames\[0\]\.fits\.\w+\.q\)"),
    ("more links than a problem may have", _fit(0, "nonlinear", "q", [[0.0, 0.0]] * 10001),
     r"^frames\[0\]\.fits\.nonlinear\.q: expected a list of at most 10000"),
    ("a missing key", lambda e: e["frames"][0]["fits"]["linear"].pop("max_eps"),
     r"^frames\[0\]\.fits\.linear: missing key 'max_eps'"),
]


@pytest.mark.parametrize("name,fn,message", BAD_FITS, ids=[b[0] for b in BAD_FITS])
def test_a_bad_fit_is_refused_in_one_line(fitted, name, fn, message):
    text = json.dumps(_edit(fitted[2], fn))
    with pytest.raises(ValueError, match=message) as info:
        SpatialSolution.from_json(text)
    assert "\n" not in str(info.value)


def _moving(e):
    """Velocities in every frame (zeros: the reader checks their form, velocity3's tests their values)."""
    for fr in e["frames"]:
        for key in ("vx1", "vx2", "vx3"):
            fr[key] = [0.0] * len(fr["s"])


def test_velocities_are_read_back(solved):
    back = SpatialSolution.from_json(json.dumps(_edit(solved[2], _moving)))
    assert all(f.velocity.shape == (201, 3) and not f.velocity.any() for f in back.frames)


BAD_VX = [
    ("a component missing", lambda e: (_moving(e), e["frames"][1].pop("vx3")),
     r"^frames\[1\]: missing key 'vx3' \(the velocity has three components: vx1, vx2 given\)"),
    ("a short component", lambda e: (_moving(e), _set(["frames", 2, "vx2"], lambda v: v[:-1])(e)),
     r"^frames\[2\]\.vx2: expected a list of 201 \(one per sample, as s\)"),
    ("a NaN", lambda e: (_moving(e), _set(["frames", 0, "vx1", 7], math.nan)(e)),
     r"^frames\[0\]\.vx1\[7\]: expected a finite number"),
    ("a string", lambda e: (_moving(e), _set(["frames", 0, "vx1", 7], "0")(e)),
     r"^frames\[0\]\.vx1\[7\]: expected a finite number"),
    ("too many", lambda e: (_moving(e), _set(["frames", 0, "vx1"], [0.0] * (MAX_SAMPLES3 + 1))(e)),
     rf"^frames\[0\]\.vx1: expected a list of at most {MAX_SAMPLES3}"),
]


@pytest.mark.parametrize("name,fn,message", BAD_VX, ids=[b[0] for b in BAD_VX])
def test_a_bad_velocity_is_refused_in_one_line(solved, name, fn, message):
    text = json.dumps(_edit(solved[2], fn))
    with pytest.raises(ValueError, match=message) as info:
        SpatialSolution.from_json(text)
    assert "\n" not in str(info.value)

"""solution.json as hostile input: every tampered value refused with its key path; real solutions round-trip."""

import copy
import errno
import json
import math
import os
import re
import signal
import stat
from pathlib import Path

import pytest

import snakeopt.solution as S
from snakeopt.solution import Solution, check_solution_dict

from conftest import SUITE_PLANS, library, plans

NAN, INF = math.nan, math.inf


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A small real plan of the paper's example with velocities and fits: (path, parsed dict)."""
    from snakeopt.fitting import fit_solution
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem
    from snakeopt.velocity import add_velocities

    pb = load_problem().with_options(steps=4, links=6)
    sol = Planner(pb).plan()
    assert sol.success
    sol = add_velocities(pb, sol)
    sol, _ = fit_solution(pb, sol, links=pb.links)
    path = tmp_path_factory.mktemp("real") / "solution.json"
    sol.to_json(path)
    d = json.loads(path.read_text())
    # the layout the table below relies on
    assert len(d["frames"]) == 4 and d["frames"][1]["kinds"] == ["exterior", "interior"]
    assert len(d["frames"][1]["s"]) == 201 and len(d["frames"][1]["fits"]["linear"]["q"]) == 6
    assert d["frames"][1]["active"][0]["segment"] == 0 and d["frames"][1]["certificate"]["margin"] > 0
    return path, d


# -- mutations: small functions on the dict ---------------------------------------------------------


def _walk(d, keys):
    for k in keys:
        d = d[k]
    return d


def put(*keys_and_value):
    *keys, value = keys_and_value

    def mutate(d):
        _walk(d, keys[:-1])[keys[-1]] = copy.deepcopy(value)

    return mutate


def drop(*keys):
    def mutate(d):
        del _walk(d, keys[:-1])[keys[-1]]

    return mutate


def edit(*keys_and_fn):
    *keys, fn = keys_and_fn

    def mutate(d):
        parent = _walk(d, keys[:-1])
        parent[keys[-1]] = fn(parent[keys[-1]])

    return mutate


def both(*mutations):
    def mutate(d):
        for m in mutations:
            m(d)

    return mutate


def every_frame(key, value):
    """Set ``key`` of every frame and of its certificate (the frame's copy must agree)."""

    def mutate(d):
        for fr in d["frames"]:
            fr[key] = fr["certificate"][key] = value

    return mutate


def swap(*keys_i_j):
    *keys, i, j = keys_i_j

    def mutate(d):
        a = _walk(d, keys)
        a[i], a[j] = a[j], a[i]

    return mutate


def cert(key, value, frame=1):
    """Set a certificate value and the frame's copy of it (residual, clearance)."""
    muts = [put("frames", frame, "certificate", key, value)]
    if key in ("residual", "clearance"):
        muts.append(put("frames", frame, key, value))
    return both(*muts)


F1, FIT = ("frames", 1), ("frames", 1, "fits", "linear")

BAD = [
    # top level
    ("format missing", drop("format"), "solution: missing key 'format'"),
    ("format other", put("format", "snakeopt.solution/2"), "format: expected one of 'snakeopt.solution/1'"),
    ("problem number", put("problem", 3), "problem: expected a string, found 3"),
    ("success string", put("success", "yes"), "success: expected true or false, found 'yes'"),
    ("success number", put("success", 1), "success: expected true or false, found 1"),
    ("message null", put("message", None), "message: expected a string, found null"),
    ("solver list", put("solver", []), "solver: expected a string, found a list of 0"),
    ("seconds negative", put("seconds", -1.0), "seconds: expected a finite number >= 0, found -1.0"),
    ("length zero", put("length", 0), "length: expected a finite number > 0, found 0"),
    ("frames object", put("frames", {}), "frames: expected a list, found an object"),
    ("legs object", put("legs", {}), "legs: expected a list, found an object"),
    ("leg string", put("legs", 0, "x"), "legs[0]: expected an object, found 'x'"),
    ("leg kind", put("legs", 0, "kind", "pipe"), "legs[0].kind: expected one of 'tunnel', 'connector', found 'pipe'"),
    ("leg index", put("legs", 0, "index", -1), "legs[0].index: expected an integer in [0, 2^53], found -1"),
    ("leg start NaN", put("legs", 0, "start", NAN), "legs[0].start: expected a finite number >= 0, found NaN"),
    ("leg length missing", drop("legs", 0, "length"), "legs[0]: missing key 'length'"),
    # a frame and its scalars
    ("frame null", put(*F1, None), "frames[1]: expected an object, found null"),
    ("frame number", put(*F1, 3), "frames[1]: expected an object, found 3"),
    ("frame key missing", drop(*F1, "x1"), "frames[1]: missing key 'x1'"),
    ("index string", put(*F1, "index", "1"), "frames[1].index: expected an integer in [0, 2^53], found '1'"),
    ("index bool", put(*F1, "index", True), "frames[1].index: expected an integer in [0, 2^53], found true"),
    ("index float", put(*F1, "index", 1.0), "frames[1].index: expected an integer in [0, 2^53], found 1.0"),
    ("index 4000 digits", put(*F1, "index", 10 ** 4000 - 1), "frames[1].index: expected an integer in [0, 2^53], found a huge integer"),
    ("index 2^53 + 1", put(*F1, "index", 2 ** 53 + 1), "frames[1].index: expected an integer in [0, 2^53], found 9007199254740993"),
    ("index repeated", put(*F1, "index", 0), "frames[1].index: expected an index > 0 (indices increase), found 0"),
    ("depth NaN", put(*F1, "depth", NAN), "frames[1].depth: expected a finite number, found NaN"),
    ("depth inf", put(*F1, "depth", -INF), "frames[1].depth: expected a finite number, found -Infinity"),
    ("depth bool", put(*F1, "depth", True), "frames[1].depth: expected a finite number, found true"),
    ("depth huge", put(*F1, "depth", 10 ** 400), "frames[1].depth: expected a finite number, found a huge integer"),
    ("seconds frame", put(*F1, "seconds", -1), "frames[1].seconds: expected a finite number >= 0, found -1"),
    ("iterations float", put(*F1, "iterations", 1.5), "frames[1].iterations: expected an integer in [0, 2^53], found 1.5"),
    # the sampled backbone
    ("x1 string", put(*F1, "x1", 7, "abc"), "frames[1].x1[7]: expected a finite number, found 'abc'"),
    ("x1 null", put(*F1, "x1", 7, None), "frames[1].x1[7]: expected a finite number, found null"),
    ("x1 nested", put(*F1, "x1", 7, [1.0]), "frames[1].x1[7]: expected a finite number, found a list of 1"),
    ("x1 object", put(*F1, "x1", {}), "frames[1].x1: expected a list, found an object"),
    ("x2 short", edit(*F1, "x2", lambda a: a[:-1]), "frames[1].x2: expected 201 values (as many as s), found a list of 200"),
    ("theta long", edit(*F1, "theta", lambda a: a + [0.0]), "frames[1].theta: expected 201 values"),
    ("kappa inf", put(*F1, "kappa", 0, INF), "frames[1].kappa[0]: expected a finite number, found Infinity"),
    ("s empty", both(*(put(*F1, k, []) for k in ("s", "x1", "x2", "theta", "kappa", "vx1", "vx2"))),
     "frames[1].s: expected a list of at least 1, found a list of 0"),
    ("s above 1", put(*F1, "s", -1, 1.5), "frames[1].s[200]: expected a finite number in [0, 1], found 1.5"),
    ("s decreasing", swap(*F1, "s", 3, 4), "frames[1].s[4]: expected a value >= 0.02"),
    # segments
    ("bounds first", put(*F1, "bounds", 0, 0.1), "frames[1].bounds[0]: expected 0 (boundaries run from 0 to 1), found 0.1"),
    ("bounds last", put(*F1, "bounds", 2, 0.9), "frames[1].bounds[2]: expected 1"),
    ("bounds decreasing", put(*F1, "bounds", 1, 1.5), "frames[1].bounds[2]: expected a value >= 1.5"),
    ("bounds count", edit(*F1, "bounds", lambda b: b + [1.0]), "frames[1].bounds: expected 3 values (2 segments in kinds)"),
    ("bounds one", both(put(*F1, "bounds", [0.0])), "frames[1].bounds: expected a list of at least 2, found a list of 1"),
    ("bounds string", put(*F1, "bounds", 1, "half"), "frames[1].bounds[1]: expected a finite number, found 'half'"),
    ("kind unknown", put(*F1, "kinds", 0, "outside"), "frames[1].kinds[0]: expected one of 'exterior', 'interior'"),
    ("kinds empty", put("frames", 0, "kinds", []), "frames[0].kinds: expected a list of at least 1"),
    ("coefficients count", edit(*F1, "coefficients", lambda c: c[:1]), "frames[1].coefficients: expected 2 values"),
    ("coefficient string", put(*F1, "coefficients", 0, 0, "x"), "frames[1].coefficients[0][0]: expected a finite number"),
    ("coefficients flat", put(*F1, "coefficients", 0, 1.0), "frames[1].coefficients[0]: expected a list, found 1.0"),
    ("interior coefficients", put(*F1, "coefficients", 1, [1.0]), "frames[1].coefficients[1]: expected []"),
    ("roles count", edit(*F1, "roles", lambda r: r[:1]), "frames[1].roles: expected 2 values"),
    ("role unknown", put(*F1, "roles", 0, "arm"), "frames[1].roles[0]: expected one of 'base'"),
    ("role of another kind", put(*F1, "roles", 0, "tunnel"), "frames[1].roles[0]: expected a role of an exterior segment"),
    # the curve and the rates the planner stored (velocities and fits are re-derived from them)
    ("indices count", edit(*F1, "indices", lambda r: r[:1]), "frames[1].indices: expected 2 values (2 segments in kinds)"),
    ("index below -1", put(*F1, "indices", 0, -2), "frames[1].indices[0]: expected an integer in [-1, 2^53], found -2"),
    ("curve missing with rates", drop(*F1, "curve"), "frames[1]: missing key 'curve' (rates refer to its pieces)"),
    ("origin short", put(*F1, "curve", "origin", [0.0]), "frames[1].curve.origin: expected a list of 2, found a list of 1"),
    ("no pieces", put(*F1, "curve", "pieces", []), "frames[1].curve.pieces: expected a list of at least 1, found a list of 0"),
    ("piece type", put(*F1, "curve", "pieces", 0, "type", "spline"),
     "frames[1].curve.pieces[0].type: expected one of 'arc', 'modal', found 'spline'"),
    ("arc without curvature", drop(*F1, "curve", "pieces", 1, "curvature"),
     "frames[1].curve.pieces[1]: missing key 'curvature' (an arc piece)"),
    ("modal without span", drop(*F1, "curve", "pieces", 0, "span"), "frames[1].curve.pieces[0]: missing key 'span' (a modal piece)"),
    ("modal family", put(*F1, "curve", "pieces", 0, "family", "bessel"),
     "frames[1].curve.pieces[0].family: expected one of 'paper', 'paper-pair', 'fourier', 'legendre', found 'bessel'"),
    ("paper family of two", edit(*F1, "curve", "pieces", 0, "coeffs", lambda c: c + [1.0]),
     "frames[1].curve.pieces[0].coeffs: expected 1 coefficients (the paper family), found a list of 2"),
    ("modes beyond the limit", both(put(*F1, "curve", "pieces", 0, "family", "fourier"),
                                    put(*F1, "curve", "pieces", 0, "coeffs", [0.0] * 41)),
     "frames[1].curve.pieces[0].coeffs: expected at most 40 coefficients, found a list of 41"),
    ("window beyond its span", put(*F1, "curve", "pieces", 0, "start", 0.5),
     "frames[1].curve.pieces[0].length: expected a window inside the span 0.8133333333333334"),
    ("pieces too long", edit(*F1, "curve", "pieces", 1, "length", lambda l: 2 * l),
     "frames[1].curve.pieces: expected pieces as long as the manipulator (1.0), found 1.18666666666666"),
    ("negative piece", put(*F1, "curve", "pieces", 1, "length", -0.1),
     "frames[1].curve.pieces[1].length: expected a finite number in [0, 1e+12], found -0.1"),
    ("rate on no piece", put(*F1, "rates", 0, "piece", 7),
     "frames[1].rates[0].piece: expected the index of a modal piece of curve.pieces (2 pieces), found 7"),
    ("rate on an arc", put(*F1, "rates", 0, "piece", 1), "frames[1].rates[0].piece: expected the index of a modal piece"),
    ("rate role", put(*F1, "rates", 0, "role", "tunnel"), "frames[1].rates[0].role: expected one of 'base', 'between', 'tip'"),
    ("rates of another count", edit(*F1, "rates", 0, "coeffs", lambda c: c + [0.0]),
     "frames[1].rates[0].coeffs: expected 1 rates (the piece's coefficients), found a list of 2"),
    ("rate string", put(*F1, "rates", 0, "length", "fast"), "frames[1].rates[0].length: expected a finite number in [-1e+12, 1e+12], found 'fast'"),
    ("jacobian alone", put(*F1, "rates", 0, "end_jacobian", [[1.0]]),
     "frames[1].rates[0]: missing key 'end_offset' (end_jacobian and end_offset go together)"),
    ("jacobian row", both(put(*F1, "rates", 0, "end_jacobian", [[1.0, 2.0]]), put(*F1, "rates", 0, "end_offset", [0.0])),
     "frames[1].rates[0].end_jacobian[0]: expected 1 values (the piece's coefficients), found a list of 2"),
    ("offset of another size", both(put(*F1, "rates", 0, "end_jacobian", [[1.0]]), put(*F1, "rates", 0, "end_offset", [0.0, 1.0])),
     "frames[1].rates[0].end_offset: expected as many values as end_jacobian has rows (1, 1 to 3), found a list of 2"),
    ("huge coefficient", put(*F1, "curve", "pieces", 0, "coeffs", 0, 1e300),
     "frames[1].curve.pieces[0].coeffs[0]: expected a finite number in [-1e+12, 1e+12], found 1e+300"),
    ("huge piece", put(*F1, "curve", "pieces", 1, "length", 1e308),
     "frames[1].curve.pieces[1].length: expected a finite number in [0, 1e+12], found 1e+308"),
    ("huge rate", put(*F1, "rates", 0, "start", -1e13), "frames[1].rates[0].start: expected a finite number in [-1e+12, 1e+12]"),
    ("two rates for a piece", edit(*F1, "rates", lambda r: r + r),
     "frames[1].rates[1].piece: expected a piece no other rate is for (one rate per solved segment), found 0"),
    ("a rate of no segment", put(*F1, "rates", 0, "role", "tip"),
     "frames[1].rates[0].role: expected the role of a segment of the frame ('base', 'tunnel'), found 'tip'"),
    ("a tiny span", edit(*F1, "curve", "pieces", lambda p: p + [{"type": "modal", "family": "paper", "coeffs": [1.0],
                                                                 "span": 1e-12, "start": 0.0, "length": 1e-12}]),
     "frames[1].curve.pieces[2].span: expected a span >= 1e-09 (1e-9 of the length), found 1e-12"),
    ("one frame without a curve", both(drop("frames", 2, "curve"), drop("frames", 2, "rates")),
     "frames[2]: missing key 'curve' (every frame has one when the file has a definition)"),
    ("the same depth twice", edit("frames", lambda f: [f[0], dict(f[1], depth=f[0]["depth"])] + f[2:]),
     "frames[1].depth: expected a depth > 0.0 (depths increase), found 0.0"),
    # the frame's copies of the certificate
    ("residual copy", put(*F1, "residual", 0.5), "frames[1].residual: expected the certificate's residual"),
    ("clearance copy", put(*F1, "clearance", -0.5), "frames[1].clearance: expected the certificate's clearance"),
    ("residual string", put(*F1, "residual", "x"), "frames[1].residual: expected a finite number or null, found 'x'"),
    # certificate values
    ("certificate list", put(*F1, "certificate", []), "frames[1].certificate: expected an object, found a list of 0"),
    ("self_intersects string", put(*F1, "certificate", "self_intersects", "no"),
     "frames[1].certificate.self_intersects: expected true or false, found 'no'"),
    ("violation number", put(*F1, "certificate", "violations", [1]),
     "frames[1].certificate.violations[0]: expected a string, found 1"),
    ("certificate negative", cert("c1_jump", -1.0), "frames[1].certificate.c1_jump: expected a finite number >= 0 or null"),
    ("certificate clearance string", put(*F1, "certificate", "clearance", "far"),
     "frames[1].certificate.clearance: expected a finite number or null, found 'far'"),
    ("certificate extra object", put(*F1, "certificate", "note", {}),
     "frames[1].certificate.note: expected a string, number, true, false or null, found an object"),
    ("certificate extra NaN", put(*F1, "certificate", "note", NAN), "frames[1].certificate.note: expected a finite number"),
    # active constraints
    ("active object", put(*F1, "active", {}), "frames[1].active: expected a list, found an object"),
    ("active entry", put(*F1, "active", 0, "x"), "frames[1].active[0]: expected an object, found 'x'"),
    ("active segment missing", drop(*F1, "active", 0, "segment"), "frames[1].active[0]: missing key 'segment'"),
    ("active segment out", put(*F1, "active", 0, "segment", 5), "frames[1].active[0].segment: expected a segment index < 2"),
    ("active role", put(*F1, "active", 0, "role", "tip"), "frames[1].active[0].role: expected the role of segment 0"),
    ("active rounds", put(*F1, "active", 0, "rounds", 0), "frames[1].active[0].rounds: expected an integer in [1, 2^53], found 0"),
    ("active multiplier", put(*F1, "active", 0, "max_multiplier", "big"),
     "frames[1].active[0].max_multiplier: expected a finite number >= 0 or null"),
    ("active extra list", put(*F1, "active", 0, "x", [1]), "frames[1].active[0].x: expected a string, number"),
    # velocities
    ("vx1 missing", drop(*F1, "vx1"), "frames[1]: missing key 'vx1' (vx1, vx2 and boundary_rates go together)"),
    ("vx1 short", edit(*F1, "vx1", lambda a: a[:5]), "frames[1].vx1: expected 201 values (as many as s), found a list of 5"),
    ("vx2 NaN", put(*F1, "vx2", 3, NAN), "frames[1].vx2[3]: expected a finite number, found NaN"),
    ("boundary rates count", edit(*F1, "boundary_rates", lambda a: a[:2]), "frames[1].boundary_rates: expected 3 values"),
    # fits
    ("fits list", put(*F1, "fits", []), "frames[1].fits: expected an object, found a list of 0"),
    ("fit null", put(*FIT, None), "frames[1].fits.linear: expected an object, found null"),
    ("fit odd name", put(*F1, "fits", "my fit", None), "frames[1].fits['my fit']: expected an object, found null"),
    ("fit q missing", drop(*FIT, "q"), "frames[1].fits.linear: missing key 'q'"),
    ("fit q empty", both(put(*FIT, "q", []), drop(*FIT, "joints"), drop(*FIT, "qdot")),
     "frames[1].fits.linear.q: expected a list of at least 1, found a list of 0"),
    ("fit q string", put(*FIT, "q", 0, "x"), "frames[1].fits.linear.q[0]: expected a finite number in [-1e+12, 1e+12], found 'x'"),
    ("two angles for six links", edit(*FIT, "q", lambda q: q[:2]),
     "frames[1].fits.linear.q: expected 6 joint angles (one per link between the 7 joints), found a list of 2"),
    ("joints one short", edit(*FIT, "joints", lambda j: j[:-1]), "frames[1].fits.linear.q: expected 5 joint angles"),
    ("fewer links in one fit", both(edit(*FIT, "q", lambda q: q[:2]), edit(*FIT, "joints", lambda j: j[:3]),
                                    edit(*FIT, "qdot", lambda q: q[:2])),
     "frames[1].fits.linear.q: expected 6 joint angles (as in frames[0].fits.linear.q), found a list of 2"),
    ("joint not a pair", put(*FIT, "joints", 2, [1.0]), "frames[1].fits.linear.joints[2]: expected a list of 2, found a list of 1"),
    ("joint NaN", put(*FIT, "joints", 2, 0, NAN), "frames[1].fits.linear.joints[2][0]: expected a finite number in [-1e+12, 1e+12], found NaN"),
    ("qdot count", edit(*FIT, "qdot", lambda q: q + [0.0]), "frames[1].fits.linear.qdot: expected 6 joint velocities"),
    ("G negative", put(*FIT, "G", -1.0), "frames[1].fits.linear.G: expected a finite number >= 0, found -1.0"),
    ("G string", put(*FIT, "G", "small"), "frames[1].fits.linear.G: expected a finite number >= 0, found 'small'"),
    ("max_error NaN", put(*FIT, "max_error", NAN), "frames[1].fits.linear.max_error: expected a finite number >= 0"),
    ("fit clearance string", put(*FIT, "clearance", "ok"), "frames[1].fits.linear.clearance: expected a finite number or null"),
    ("collides string", put(*FIT, "collides", "no"), "frames[1].fits.linear.collides: expected true or false, found 'no'"),
    ("fit iterations", put(*FIT, "iterations", -1), "frames[1].fits.linear.iterations: expected an integer in [0, 2^53]"),
    # success must agree with the frames and their certificates
    ("success without frames", put("frames", []), "frames: expected at least one frame (success is true), found []"),
    ("clearance -0.5 everywhere", every_frame("clearance", -0.5),
     "frames[0].certificate.clearance: expected a clearance > 0 and >= the margin 0.01 (success is true), found -0.5"),
    ("clearance inside the margin", cert("clearance", 0.005, frame=2), "frames[2].certificate.clearance: expected a clearance > 0"),
    ("clearance null", cert("clearance", None), "frames[1].certificate.clearance: expected a clearance > 0"),
    ("violations listed", put(*F1, "certificate", "violations", ["the backbone crosses itself"]),
     "frames[1].certificate.violations: expected no violations (success is true), found 'the backbone crosses itself'"),
    ("self-intersecting", put(*F1, "certificate", "self_intersects", True),
     "frames[1].certificate.self_intersects: expected false (success is true), found true"),
    ("residual too large", cert("residual", 1e-3), "frames[1].certificate.residual: expected a number <= 1e-09 (success is true)"),
    ("residual null", cert("residual", None), "frames[1].certificate.residual: expected a number <= 1e-09 (success is true), found null"),
    ("c1 jump too large", cert("c1_jump", 0.1), "frames[1].certificate.c1_jump: expected a number <= 1e-09"),
    ("deviation too large", cert("interior_deviation", 0.1), "frames[1].certificate.interior_deviation: expected a number <= 1e-09"),
    ("motion too large", cert("motion", 11.0), "frames[1].certificate.motion: expected a number <= 10"),
    ("margin null", cert("margin", None), "frames[1].certificate.margin: expected a number (success is true), found null"),
    ("certificate key missing", drop(*F1, "certificate", "max_kappa"), "frames[1].certificate: missing key 'max_kappa' (success is true)"),
    ("certificate missing", both(drop(*F1, "certificate"), put(*F1, "residual", None), put(*F1, "clearance", None)),
     "frames[1]: missing key 'certificate' (success is true)"),
]


@pytest.mark.parametrize("mutate, message", [pytest.param(m, msg, id=name) for name, m, msg in BAD])
def test_tampered_solution_is_refused_with_its_key_path(real, tmp_path, mutate, message):
    d = copy.deepcopy(real[1])
    mutate(d)
    with pytest.raises(ValueError) as exc:
        check_solution_dict(d)
    assert message in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        Solution.from_dict(d)
    text = json.dumps(d)  # NaN and Infinity are written as such: from_json reads them and refuses them
    for source in (text, text.encode()):
        with pytest.raises(ValueError, match="^" + re.escape(message)):
            Solution.from_json(source)
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    with pytest.raises(ValueError) as exc:
        Solution.from_json(bad)
    assert str(exc.value).startswith(f"{bad}: ") and message in str(exc.value)


def test_not_an_object():
    for d in ([], None, "{}", 3):
        with pytest.raises(ValueError, match="^solution: expected an object"):
            check_solution_dict(d)
    with pytest.raises(ValueError, match="^solution: expected an object, found a list of 2"):
        Solution.from_json(b"[1, 2]")


def test_a_failed_plan_needs_no_passing_certificate(real):
    """success = false: no frames, a collision, no certificate all load (the rule gates success only)."""
    _, good = real
    for mutate in (put("frames", []), every_frame("clearance", -0.5),
                   both(put(*F1, "certificate", {}), put(*F1, "residual", None), put(*F1, "clearance", None)),
                   put(*F1, "certificate", "violations", ["collision: clearance -0.5 (base segment)"])):
        d = copy.deepcopy(good)
        d["success"] = False
        mutate(d)
        assert Solution.from_dict(d).to_dict() == d
    d = copy.deepcopy(good)
    d["success"] = False
    both(drop(*F1, "certificate"), put(*F1, "residual", None), put(*F1, "clearance", None))(d)
    assert Solution.from_dict(d).frames[1].certificate == {}  # written back as "certificate": {}


def test_null_certificate_values_read_as_nan(real):
    _, good = real
    d = copy.deepcopy(good)
    d["success"] = False
    for key in ("residual", "clearance"):
        d["frames"][1][key] = d["frames"][1]["certificate"][key] = None
    sol = Solution.from_dict(d)
    assert math.isnan(sol.frames[1].residual) and math.isnan(sol.frames[1].clearance) and sol.to_dict() == d


def test_scalar_extras_in_certificate_and_active_are_kept(real):
    _, good = real
    d = copy.deepcopy(good)
    d["frames"][1]["certificate"] |= {"note": "hand-checked", "checked": True, "by": None, "rev": 3}
    d["frames"][1]["active"][0]["note"] = "binding"
    assert Solution.from_dict(d).to_dict() == d


def test_fits_without_joints_load_and_write_back(real):
    _, good = real
    d = copy.deepcopy(good)
    for fr in d["frames"]:
        for f in fr["fits"].values():
            del f["joints"]
    again = Solution.from_dict(d).to_dict()  # written back as "joints": []
    assert all(f["joints"] == [] for fr in again["frames"] for f in fr["fits"].values())
    assert Solution.from_dict(again).to_dict() == again


def test_unknown_keys_are_ignored(real):
    _, good = real
    d = copy.deepcopy(good)
    d["comment"] = {"any": [NAN]}
    d["frames"][1]["comment"] = "x"
    assert Solution.from_dict(d).to_dict() == good


def test_values_of_no_json_type_in_a_dict(real):
    _, good = real
    d = copy.deepcopy(good)
    d["problem"] = object()
    with pytest.raises(ValueError, match="^problem: expected a string, found object$"):
        check_solution_dict(d)
    d = copy.deepcopy(good)
    d["frames"][1]["fits"][7] = d["frames"][1]["fits"]["linear"]
    with pytest.raises(ValueError, match=r"^frames\[1\]\.fits: expected names \(strings\) as keys, found 7$"):
        check_solution_dict(d)


# -- round trips -----------------------------------------------------------------------------------


def test_real_solution_round_trips_from_path_text_and_bytes(real):
    path, good = real
    text = path.read_text()
    for source in (path, str(path), text, "\n  " + text, text.encode(), bytearray(text.encode()),
                   memoryview(text.encode()), text.encode("utf-16")):
        sol = Solution.from_json(source)
        assert sol.to_dict() == good
        assert all(f.x1.dtype == float and f.fits["nonlinear"].q.dtype == float for f in sol.frames)
    assert Solution.from_dict(copy.deepcopy(good)).to_dict() == good


def test_plan_without_velocities_or_fits_round_trips(tmp_path):
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem

    sol = Planner(load_problem().with_options(steps=3)).plan()
    sol.to_json(tmp_path / "solution.json")
    d = json.loads((tmp_path / "solution.json").read_text())
    assert "vx1" not in d["frames"][0] and "fits" not in d["frames"][0]
    assert Solution.from_json(tmp_path / "solution.json").to_dict() == d


@pytest.mark.parametrize("name", library())
def test_every_library_plan_round_trips(solved, tmp_path, name):
    """The session's plans of every library problem (one, two tunnels, fields, binding) load back."""
    sol = solved[name][2]
    sol.to_json(tmp_path / f"{name}.json")
    d = json.loads((tmp_path / f"{name}.json").read_text())
    assert Solution.from_json(tmp_path / f"{name}.json").to_dict() == d, name


# -- the source: type, file kind, size, text ---------------------------------------------------------


@pytest.mark.parametrize("source", [None, 3, 2.5, {"format": S.FORMAT}, ["{}"], object()],
                         ids=["None", "int", "float", "dict", "list", "object"])
def test_source_of_another_type(source):
    with pytest.raises(ValueError, match=r"^Solution\.from_json: expected a path, JSON text or bytes, found "):
        Solution.from_json(source)


def test_file_object_and_bad_pathlike_are_refused(real):
    path, _ = real

    class BadPath(os.PathLike):
        def __fspath__(self):
            return 3

    with open(path) as fh, pytest.raises(ValueError, match="expected a path, JSON text or bytes"):
        Solution.from_json(fh)
    with pytest.raises(ValueError, match="expected a path, JSON text or bytes"):
        Solution.from_json(BadPath())


@pytest.mark.parametrize("source", ["nope.json", "", "[" + "1, " * 5000 + "1]", "null", "a\0b", "x" * 300],
                         ids=["missing", "empty", "long text not starting with {", "null", "NUL", "long name"])
def test_neither_a_file_nor_json_text(tmp_path, monkeypatch, source):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError) as exc:
        Solution.from_json(source)
    msg = str(exc.value)
    assert "no such file (and not JSON text, which starts with '{')" in msg
    assert "File name too long" not in msg and len(msg) < 300 and "\n" not in msg


def test_unreadable_path(tmp_path):
    loop = tmp_path / "loop.json"
    loop.symlink_to(loop)
    with pytest.raises(ValueError, match="cannot read the file") as exc:
        Solution.from_json(loop)
    assert os.strerror(errno.ELOOP) in str(exc.value)


def test_permission_denied(real, tmp_path, monkeypatch):
    p = tmp_path / "secret.json"
    p.write_bytes(real[0].read_bytes())
    if os.geteuid() == 0:  # root reads every file: the open is made to fail as it would for a user
        def refuse(*_):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

        monkeypatch.setattr(S.os, "open", refuse)
    else:
        p.chmod(0)
    with pytest.raises(ValueError, match=f"^{p}: cannot read the file \\({os.strerror(errno.EACCES)}\\)$"):
        Solution.from_json(p)


@pytest.mark.parametrize("text, message", [
    ("  {not json", "invalid JSON: Expecting property name"),
    (b'{"format": "\xff"}', "invalid JSON: 'utf-8' codec can't decode"),
    ('{"a": ' + "[" * 100000 + "]" * 100000 + "}", "invalid JSON: nested too deeply"),
    ('{"a": ' + "9" * 5000 + "}", "invalid JSON: Exceeds the limit"),
], ids=["syntax", "bad utf-8", "deep", "too many digits"])
def test_invalid_json(text, message):
    with pytest.raises(ValueError, match=message):
        Solution.from_json(text)


def test_invalid_json_in_a_file_names_the_file(tmp_path):
    p = tmp_path / "solution.json"
    p.write_text("{")
    with pytest.raises(ValueError, match=f"^{p}: invalid JSON"):
        Solution.from_json(p)


def test_json_infinity_and_nan_literals_are_refused_with_their_path(real):
    text = real[0].read_text()
    d = json.loads(text)
    depth = json.dumps(d["frames"][1]["depth"])
    assert text.count(f'"depth": {depth}') == 1
    for literal, shown in (("NaN", "NaN"), ("1e999", "Infinity"), ("-Infinity", "-Infinity")):
        with pytest.raises(ValueError, match=f"^frames\\[1\\].depth: expected a finite number, found {shown}"):
            Solution.from_json(text.replace(f'"depth": {depth}', f'"depth": {literal}'))


@pytest.fixture
def alarm():
    """Fail instead of hanging if a read blocks."""

    def hang(*_):
        raise TimeoutError("from_json blocked")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_fifo_is_refused_without_blocking(tmp_path, alarm):
    fifo = tmp_path / "solution.json"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match=f"^{fifo}: not a regular file$"):
        Solution.from_json(fifo)


@pytest.mark.parametrize("path", ["/dev/zero", "/dev/null", "."])
def test_devices_and_folders_are_refused(path, alarm):
    if not os.path.exists(path):
        pytest.skip(f"no {path}")
    with pytest.raises(ValueError, match="not a regular file"):
        Solution.from_json(path)


def test_oversize_file_text_and_bytes_are_refused(real, monkeypatch):
    path, good = real
    size = path.stat().st_size
    monkeypatch.setattr(S, "MAX_BYTES", size - 1)
    with pytest.raises(ValueError, match=f"^{path}: {size} bytes, more than the {size - 1} a solution file may have"):
        Solution.from_json(path)
    text = path.read_text()
    with pytest.raises(ValueError, match=f"^JSON text: {len(text)} characters, more than the {size - 1}"):
        Solution.from_json(text)
    with pytest.raises(ValueError, match=f"^JSON bytes: {size} bytes, more than the {size - 1}"):
        Solution.from_json(text.encode())
    monkeypatch.setattr(S, "MAX_BYTES", size)  # exactly at the cap still loads
    assert Solution.from_json(path).to_dict() == good


def _lying_stat(monkeypatch, target, stand_in):
    """os.stat reports ``stand_in`` for ``target``: the file is swapped between the look and the open."""
    real_stat = os.stat

    def fake(p, *args, **kwargs):
        return real_stat(stand_in if os.fspath(p) == os.fspath(target) else p, *args, **kwargs)

    monkeypatch.setattr(S.os, "stat", fake)


def test_fifo_swapped_in_after_the_stat_is_refused(real, tmp_path, monkeypatch, alarm):
    fifo = tmp_path / "solution.json"
    os.mkfifo(fifo)
    with monkeypatch.context() as m:
        _lying_stat(m, fifo, real[0])
        with pytest.raises(ValueError, match=f"^{fifo}: not a regular file$"):
            Solution.from_json(fifo)


def test_file_grown_after_the_stat_is_refused(real, tmp_path, monkeypatch):
    path, _ = real
    small = tmp_path / "small.json"
    small.write_text("{}")
    monkeypatch.setattr(S, "MAX_BYTES", 100)
    real_fstat = os.fstat

    def fstat_small(fd):
        st = real_fstat(fd)
        return os.stat_result(tuple(st)[:6] + (2,) + tuple(st)[7:])  # st_size is field 6

    with monkeypatch.context() as m:  # stat and fstat see 2 bytes, the read finds more than the cap
        _lying_stat(m, path, small)
        m.setattr(S.os, "fstat", fstat_small)
        with pytest.raises(ValueError, match=f"^{path}: more than the 100 bytes a solution file may have$"):
            Solution.from_json(path)


def test_pathlike_and_str_name_the_same_file(real):
    path, good = real
    assert Solution.from_json(Path(str(path))).to_dict() == Solution.from_json(os.fspath(path)).to_dict() == good


@pytest.mark.parametrize("kind", ["fifo", "folder", "link"])
def test_writing_over_a_fifo_folder_or_link_is_refused(real, tmp_path, kind):
    """``to_json('/dev/null')`` once replaced the device with a regular file (as root); a FIFO, a
    folder and a link are refused the same way, and left as they were."""
    from snakeopt.errors import ProblemError
    from snakeopt.export import write_joints_csv

    sol = Solution.from_json(real[0])
    target = tmp_path / "out"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    else:
        (tmp_path / "elsewhere").write_text("theirs")
        target.symlink_to(tmp_path / "elsewhere")
    for write in (lambda: sol.to_json(target), lambda: write_joints_csv(target, sol)):
        with pytest.raises(ProblemError, match="expected a regular file for the output"):
            write()
    assert (kind != "fifo" or stat.S_ISFIFO(os.lstat(target).st_mode)) and (kind != "folder" or target.is_dir())
    assert kind != "link" or (target.is_symlink() and (tmp_path / "elsewhere").read_text() == "theirs")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out"] + (["elsewhere"] if kind == "link" else []))


@pytest.mark.parametrize("name", plans(["bind_pinch", "bind_between", "bind_goal", "multi_tunnel", "smooth"],
                                       SUITE_PLANS | {"smooth"}))
def test_velocities_and_fits_are_rederived_from_a_reloaded_file(solved, tmp_path, name):
    """solution.json is lossless: the curves and the rates the planner stored give, read back from the
    file, the same velocities and fits as the plan in memory (active obstacles, between segments, a
    free tip, connectors, and the smooth objective's rates from neighbouring frames)."""
    import numpy as np

    from snakeopt.fitting import Field, fit_frame
    from snakeopt.planner import Planner
    from snakeopt.problem import load_problem
    from snakeopt.velocity import add_velocities

    if name == "smooth":
        pb = load_problem().with_options(modes="fourier", count=6, objective="smooth", steps=12)
        sol = Planner(pb).plan()
    else:
        pb, _, sol = solved[name]
    assert sol.success
    sol.to_json(tmp_path / "solution.json")
    back = Solution.from_json(tmp_path / "solution.json")
    assert all(f.curve is not None and f.rates for f in back.frames)
    assert [g.index for g in back.frames[-1].segments] == [g.index for g in sol.frames[-1].segments]
    v_mem, v_file = add_velocities(pb, sol), add_velocities(pb, back)
    for a, b in zip(v_mem.frames, v_file.frames):
        # the same numbers up to rounding (a curve's cached quadrature grids differ by a last bit or so)
        assert np.allclose(a.vx1, b.vx1, rtol=0, atol=1e-13) and np.allclose(a.vx2, b.vx2, rtol=0, atol=1e-13)
        assert np.max(np.abs(a.vx1)) > 0  # a maneuver moves
    field = Field(pb)
    for k in (1, len(sol.frames) // 2, len(sol.frames) - 1):
        fa, fb = fit_frame(sol.frames[k], pb.links, field=field), fit_frame(back.frames[k], pb.links, field=field)
        for method in fa:
            assert np.allclose(fa[method].q, fb[method].q, rtol=0, atol=1e-12), (name, k, method)


def test_the_problem_planned_comes_back_from_the_file(real):
    """solution.json carries the problem planned (its table, tunnels spelled out): read back, it is the
    same problem, and velocities and fits can be computed from the file alone."""
    from snakeopt.export import problem_toml
    from snakeopt.problem import load_problem

    back = Solution.from_dict(copy.deepcopy(real[1]))
    want = load_problem().with_options(steps=4, links=6)
    assert problem_toml(back.definition) == problem_toml(want)
    assert back.definition.name == back.problem and back.definition.length == back.length


@pytest.mark.parametrize("mutate, message", [
    (put("definition", "manipulator", "length", -1.0),
     "definition: manipulator.length: expected a positive number, found -1"),
    (put("definition", 3), "definition: expected an object, found 3"),
    (drop("definition", "tunnels"), "definition: tunnels: missing required key"),
    (put("definition", "synthesis", {"width": 0.1}),
     "definition.synthesis: expected no [synthesis] (a definition spells its tunnels out), found a table"),
    (put("definition", "name", "other"), "problem: expected the definition's name 'other', found 'paper-fig5'"),
    (put("definition", "manipulator", "length", 2.0),
     "length: expected the definition's manipulator.length 2.0, found 1.0"),
    (put("definition", "schedule", "steps", 2), "frames: expected at most the definition's 2 steps, found a list of 4"),
    (put("definition", "base", "position", [0.0, 0.01]), "frames[0].curve.origin: expected the definition's base [0.0, 0.01]"),
    (edit("frames", 1, "curve", "pieces", 0, "coeffs", lambda c: [1.01 * c[0]]),
     "frames[1].curve: expected a curve through the frame's samples x1, x2 (to 1e-9 of the length), found one"),
    (put("definition", "exterior", "clearance", 0.005),
     "frames[0].certificate.margin: expected the definition's clearance margin 0.005, found 0.01"),
    (put("frames", 1, "certificate", "kappa_bound", 61.0),
     "frames[1].certificate.kappa_bound: expected at most the definition's max_curvature 60.0 (success is true), found 61.0"),
], ids=["negative length", "not an object", "no tunnels", "synthesis", "another name", "another length", "more frames than steps",
        "another base", "a curve off its samples", "another margin", "a curvature beyond the bound"])
def test_a_tampered_definition_is_refused_with_its_key_path(real, mutate, message):
    d = copy.deepcopy(real[1])
    mutate(d)
    with pytest.raises(ValueError) as exc:
        Solution.from_dict(d)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_the_size_limits_of_curves_frames_and_definitions_trip(real, monkeypatch):
    d = real[1]
    for name, value, message in (("MAX_PIECES", 1, "frames[1].curve.pieces: expected at most 1 pieces, found a list of 2"),
                                 ("MAX_FRAMES", 3, "frames: expected at most 3 frames, found a list of 4"),
                                 ("MAX_DEFINITION", 100, "definition: expected a problem table of at most 100 characters")):
        with monkeypatch.context() as m:
            m.setattr(S, name, value)
            with pytest.raises(ValueError) as exc:
                Solution.from_dict(copy.deepcopy(d))
            assert message in str(exc.value), name


def test_velocities_and_fits_of_a_file_without_curves_are_one_line(real):
    """A solution.json written before curves were kept loads, but its velocities and fits cannot be
    computed from it: one line each, not an AttributeError deep inside."""
    from snakeopt.errors import ProblemError
    from snakeopt.fitting import fit_solution
    from snakeopt.problem import load_problem
    from snakeopt.velocity import add_velocities

    d = copy.deepcopy(real[1])
    del d["definition"]
    for fr in d["frames"]:
        del fr["curve"], fr["rates"]
    old = Solution.from_dict(d)
    pb = load_problem().with_options(steps=4, links=6)
    with pytest.raises(ProblemError, match=r"^add_velocities: frame 0 has no curve .*: plan the problem again$"):
        add_velocities(pb, old)
    with pytest.raises(ProblemError, match=r"^fit: frame 0 has no curve"):
        fit_solution(pb, old)
    with pytest.raises(ProblemError, match=r"^fit: the solution has no frames to fit$"):
        fit_solution(pb, old.with_frames([]))

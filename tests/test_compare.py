"""snakeopt.compare, snakeopt.testing and `snakeopt compare`: regression tests of maneuvers."""

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from snakeopt.compare import compare_solutions, report
from snakeopt.solution import Solution
from snakeopt.testing import assert_solutions_close

from conftest import ROOT, call

GOLDEN = ROOT / "tests" / "golden"

#: Tolerances of the golden regression test, per key (rtol, atol in problem units). IPOPT stops at
#: 1e-12; these leave room for another BLAS or platform while catching any change of method.
GOLDEN_TOL = {"x1": (0.0, 1e-8), "x2": (0.0, 1e-8), "s": (0.0, 1e-12), "theta": (0.0, 1e-8),
              "kappa": (1e-7, 1e-7), "coefficients": (1e-6, 1e-8), "bounds": (0.0, 1e-10),
              "vx1": (1e-6, 1e-7), "vx2": (1e-6, 1e-7), "boundary_rates": (1e-6, 1e-7), "fits": (1e-6, 1e-8),
              "certificate": (1e-6, 1e-9), "certificate.clearance": (0.25, 1e-9), "legs": (0.0, 1e-10),
              "depth": (0.0, 1e-12)}


def _golden(name):
    return Solution.from_json(GOLDEN / f"{name}.json")


def _with_frame(sol, k, **changes):
    frames = list(sol.frames)
    frames[k] = replace(frames[k], **changes)
    return sol.with_frames(frames)


def test_a_solution_agrees_with_itself_after_a_round_trip(tmp_path):
    a = _golden("bind_pinch")
    a.to_json(tmp_path / "a.json")
    assert compare_solutions(Solution.from_json(tmp_path / "a.json"), a, rtol=0.0, atol=0.0) == []


def test_a_difference_trips_just_past_the_tolerance():
    a = _golden("paper_fig5")
    x1 = a.frames[2].x1.copy()
    for delta, trips in ((2e-9, True), (0.5e-9, False)):
        x = x1.copy()
        x[17] += delta
        d = compare_solutions(_with_frame(a, 2, x1=x), a, rtol=0.0, atol=1e-9)
        assert bool(d) == trips, d
        if trips:
            (only,) = d
            assert (only.frame, only.key) == (2, "x1") and " at 17 " in only.detail
            assert abs(only.size - delta) <= 1e-15
    # relative: 1e-6 of |b| passes rtol 2e-6 and trips rtol 5e-7
    k = a.frames[1].kappa.copy()
    i = int(np.argmax(np.abs(k)))
    k[i] *= 1 + 1e-6
    assert compare_solutions(_with_frame(a, 1, kappa=k), a, rtol=2e-6, atol=0.0) == []
    assert [x.key for x in compare_solutions(_with_frame(a, 1, kappa=k), a, rtol=5e-7, atol=0.0)] == ["kappa"]


def test_every_part_of_a_frame_is_compared():
    a = _golden("bind_pinch")
    f = a.frames[3]
    g = f.segments[0]
    seg = replace(g, coeffs=(g.coeffs[0] + 1e-6,) + tuple(g.coeffs[1:]))
    method = sorted(f.fits)[0]
    fit = f.fits[method]
    q = fit.q.copy()
    q[0] += 1e-6
    cases = {
        "segments[0].coefficients": dict(segments=(seg,) + f.segments[1:]),
        f"fits.{method}.q": dict(fits=dict(f.fits, **{method: replace(fit, q=q)})),
        "certificate.violations": dict(certificate=dict(f.certificate, violations=["the backbone crosses itself"])),
        "certificate.clearance": dict(certificate=dict(f.certificate, clearance=f.certificate["clearance"] + 1e-6)),
        "vx1": dict(vx1=f.vx1 + 1e-6),
        "theta": dict(theta=np.where(np.arange(f.theta.size) == 5, math.nan, f.theta)),  # NaN against a number
    }
    for key, change in cases.items():
        d = compare_solutions(_with_frame(a, 3, **change), a)
        assert [x.key for x in d] == [key] and d[0].frame == 3, (key, d)
    qdot = fit.qdot.copy()
    qdot[1] += 1e-6
    more = {"boundary_rates": dict(boundary_rates=f.boundary_rates + 1e-6),
            f"fits.{method}.qdot": dict(fits=dict(f.fits, **{method: replace(fit, qdot=qdot)})),
            f"fits.{method}.joints": dict(fits=dict(f.fits, **{method: replace(fit, joints=fit.joints + 1e-6)})),
            "index": dict(index=f.index + 10)}
    for key, change in more.items():
        d = compare_solutions(_with_frame(a, 3, **change), a)
        assert [x.key for x in d] == [key], (key, d)
    legs = list(a.legs)
    legs[0] = legs[0][:2] + (legs[0][2] + 1e-6, legs[0][3])
    assert [x.key for x in compare_solutions(replace(a, legs=tuple(legs)), a)] == ["legs[0].start"]
    d = compare_solutions(a.with_frames(a.frames[:-1]), a)
    assert [x.key for x in d] == ["frames"]
    assert compare_solutions(replace(a, success=False), a)[0].key == "success"
    nan = _with_frame(a, 0, theta=np.full(f.theta.size, math.nan))
    assert compare_solutions(nan, nan) == []  # NaN agrees with NaN


def test_reports_stay_short_and_quiet():
    a = _golden("paper_fig5")
    f = a.frames[0]
    long = _with_frame(a, 0, certificate=dict(f.certificate, violations=["x" * 100000]))
    (d,) = compare_solutions(long, a)
    assert len(str(d)) < 300 and len(report([d] * 50)) < 300 * 11
    huge = _with_frame(a, 0, x1=np.where(np.arange(f.x1.size) == 3, 1e308, f.x1))
    neg = _with_frame(a, 0, x1=np.where(np.arange(f.x1.size) == 3, -1e308, f.x1))
    with np.errstate(all="raise"):  # no overflow warning escapes: the difference of the two is inf
        (d,) = compare_solutions(huge, neg)
    assert d.size == math.inf


def test_tolerances_are_checked():
    a = _golden("paper_fig5")
    for bad in (dict(rtol=-1.0), dict(atol=math.nan), dict(tolerances={"x1": (0.0, math.inf)})):
        with pytest.raises(ValueError, match="finite number"):
            compare_solutions(a, a, **bad)


def test_assert_solutions_close_reports_the_differences(tmp_path):
    a = _golden("paper_fig5")
    x = a.frames[4].x2.copy()
    x[:3] += 1e-5
    b = _with_frame(a, 4, x2=x)
    assert_solutions_close(a, GOLDEN / "paper_fig5.json", rtol=0.0, atol=0.0)
    with pytest.raises(AssertionError, match=r"1 difference:\n  frame 4: x2: .*3 of 201 beyond 1e-09"):
        assert_solutions_close(b, a)
    assert report([]) == "no differences"


@pytest.mark.parametrize("name", ["paper_fig5", "bind_pinch"])
def test_golden_solutions_of_the_library(tmp_path, name):
    """The library problem solved now, end to end through `snakeopt solve` (5 steps), against the
    solution kept in tests/golden at the tolerances of GOLDEN_TOL."""
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "snakeopt", "solve", str(ROOT / "problems" / f"{name}.toml"),
                        "--steps", "5", "--no-gif", "--quiet", "--out", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert_solutions_close(out / "solution.json", GOLDEN / f"{name}.json", tolerances=GOLDEN_TOL)


def run(args):
    return call(["compare"] + args)  # in this process (conftest.call)


def test_compare_command(tmp_path):
    gold = str(GOLDEN / "bind_pinch.json")
    r = run([gold, gold])
    assert r.returncode == 0 and "agree (5 frames" in r.stdout, r.stderr
    a = _golden("bind_pinch")
    x = a.frames[1].x1.copy()
    x[40] += 3e-7
    _with_frame(a, 1, x1=x).to_json(tmp_path / "b.json")
    r = run([str(tmp_path / "b.json"), gold])
    assert r.returncode == 1 and "frame 1: x1:" in r.stdout and "at 40" in r.stdout, (r.stdout, r.stderr)
    assert run([str(tmp_path / "b.json"), gold, "--atol", "1e-6"]).returncode == 0
    (tmp_path / "bad.json").write_text("{not json")
    brace = tmp_path / "{golden}.json"  # a file name that starts like JSON text is still a file name
    brace.write_bytes((GOLDEN / "bind_pinch.json").read_bytes())
    assert run([str(brace), gold]).returncode == 0
    for args, text in (([str(tmp_path / "nope.json"), gold], "nope.json"),
                       ([str(tmp_path / "bad.json"), gold], "invalid JSON"),
                       ([gold, gold, "--rtol", "-1"], "--rtol: expected a finite number >= 0"),
                       ([gold, gold, "--atol", "nan"], "--atol: expected a finite number >= 0")):
        r = run(args)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and text in lines[0] and "Traceback" not in r.stderr, r.stderr

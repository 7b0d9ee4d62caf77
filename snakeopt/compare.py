"""Two maneuvers compared frame by frame, for regression tests (``snakeopt compare``).

:func:`compare_solutions` lists every difference between two :class:`~snakeopt.solution.Solution`
objects beyond a tolerance: the problem, success and frame count; per frame the depth, the sampled
backbone (s, x1, x2, theta, kappa), the velocities and boundary rates when both have them, every
segment's kind, role, bounds and coefficients, the legs, every fit (joint angles, joint positions,
joint velocities, G, the largest error and eps, clearance) and the certificate (its figures, and its
violations exactly); frames are paired in order and their indices must match. Numbers agree when
``|a - b| <= atol + rtol * |b|`` (numpy's ``isclose``; NaN agrees with NaN), with ``atol`` in the
problem's units. Timings, iteration counts, the message, the solver's name and the exchange's
bookkeeping (``active``) are not compared: they are not results.

The certificate's ``clearance`` is a certified lower bound, refined only as far as the margin needs:
above the margin it can stop early, where the search happened to sample (the planner's contacts seed
it), so two frames whose curves agree can report clearances that differ by a few percent there; at the
margin it is tight to 1e-9. Give it a tolerance of its own (``tolerances={"certificate.clearance":
(0.25, 1e-9)}``) when comparing runs of different code.

:func:`snakeopt.testing.assert_solutions_close` raises the same report as an AssertionError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Difference", "check_tolerance", "compare_solutions", "compare_tables", "report", "DEFAULT_RTOL",
           "DEFAULT_ATOL", "TABLE_SKIPPED"]

#: Default tolerances of ``snakeopt compare`` (relative; absolute, in the problem's units).
DEFAULT_RTOL, DEFAULT_ATOL = 1e-9, 1e-9

#: Certificate figures compared as numbers (``violations`` and ``self_intersects`` exactly).
_CERT_NUMBERS = ("residual", "c1_jump", "interior_deviation", "clearance", "margin", "max_kappa",
                 "kappa_bound", "motion")


@dataclass(frozen=True)
class Difference:
    """One disagreement: ``frame`` (index, or None for the whole solution), ``key`` (a path such
    as ``x1`` or ``fits.nonlinear.q``), the largest absolute difference (nan where the values are
    not numbers) and a one-line ``detail``."""

    frame: int | None
    key: str
    size: float
    detail: str
    case: str | None = None  # a sweep table's case (its key, problem and links)

    def __str__(self):
        where = f"case {self.case}" if self.case is not None else "solution" if self.frame is None else f"frame {self.frame}"
        detail = self.detail if len(self.detail) <= 200 else self.detail[:197] + "..."
        return f"{where}: {self.key}: {detail}"


def _numbers(out, frame, key, a, b, rtol, atol):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        out.append(Difference(frame, key, math.nan, f"shape {a.shape} against {b.shape}"))
        return
    if a.size == 0:
        return
    with np.errstate(over="ignore"):  # |a - b| of two huge numbers of opposite sign is inf, which is fine
        ok = np.isclose(a, b, rtol=rtol, atol=atol, equal_nan=True)
        if np.all(ok):
            return
        diff = np.where(ok, 0.0, np.abs(a - b))
    diff = np.where(np.isnan(diff), np.inf, diff)  # a NaN against a number
    i = int(np.argmax(diff))
    at = "" if a.ndim == 0 else f" at {np.unravel_index(i, a.shape) if a.ndim > 1 else i}"
    out.append(Difference(frame, key, float(diff.flat[i]),
                          f"{a.flat[i]:.17g} against {b.flat[i]:.17g}{at} ({int(np.sum(~ok))} of {a.size} beyond "
                          f"{atol:g} + {rtol:g} |b|)"))


def _exact(out, frame, key, a, b):
    if a != b:
        out.append(Difference(frame, key, math.nan, f"{a!r} against {b!r}"))


def check_tolerance(name, v):
    """Raise ValueError (one line naming ``name``) unless ``v`` is a finite number >= 0."""
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
        raise ValueError(f"{name}: expected a finite number >= 0, found {v:g}" if isinstance(v, float)
                         else f"{name}: expected a finite number >= 0, found {v!r}")


def compare_solutions(a, b, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, tolerances=None):
    """Every difference between the solutions ``a`` and ``b`` beyond the tolerances.

    Parameters
    ----------
    a, b : Solution
    rtol, atol : float
        Relative tolerance and absolute tolerance (problem units), both >= 0.
    tolerances : dict, optional
        Per key, ``name -> (rtol, atol)``: a whole key without indices (``certificate.clearance``,
        ``segments.coefficients``), a key's own name (``x1``, ``coefficients``, ``q``) or its group
        (``fits``, ``certificate``, ``segments``, ``legs``), tried in that order.

    Returns
    -------
    list of Difference
        Empty when the solutions agree.
    """
    check_tolerance("rtol", rtol)
    check_tolerance("atol", atol)
    tolerances = dict(tolerances or {})
    for name, (r, t) in tolerances.items():
        check_tolerance(f"tolerances[{name!r}] rtol", r)
        check_tolerance(f"tolerances[{name!r}] atol", t)

    def num(frame, key, va, vb):
        parts = key.split(".")
        r, t = rtol, atol
        whole = ".".join(q.split("[")[0] for q in parts)
        for name in (whole, parts[-1], parts[0].split("[")[0]):  # the key, its own name, its group
            if name in tolerances:
                r, t = tolerances[name]
                break
        _numbers(out, frame, key, va, vb, r, t)

    out = []
    _exact(out, None, "problem", a.problem, b.problem)
    _exact(out, None, "success", a.success, b.success)
    num(None, "length", a.length, b.length)
    if len(a.legs) != len(b.legs):
        out.append(Difference(None, "legs", math.nan, f"{len(a.legs)} legs against {len(b.legs)}"))
    for j, (la, lb) in enumerate(zip(a.legs, b.legs)):
        _exact(out, None, f"legs[{j}].kind", tuple(la[:2]), tuple(lb[:2]))
        num(None, f"legs[{j}].start", la[2:], lb[2:])
    if len(a.frames) != len(b.frames):
        out.append(Difference(None, "frames", math.nan, f"{len(a.frames)} frames against {len(b.frames)}"))
    for fa, fb in zip(a.frames, b.frames):
        k = fa.index
        _exact(out, k, "index", fa.index, fb.index)
        _exact(out, k, "phase", fa.phase, fb.phase)
        num(k, "depth", fa.depth, fb.depth)
        for key in ("s", "x1", "x2", "theta", "kappa"):
            num(k, key, getattr(fa, key), getattr(fb, key))
        if fa.vx1 is not None and fb.vx1 is not None:
            num(k, "vx1", fa.vx1, fb.vx1)
            num(k, "vx2", fa.vx2, fb.vx2)
            num(k, "boundary_rates", fa.boundary_rates, fb.boundary_rates)
        elif (fa.vx1 is None) != (fb.vx1 is None):
            out.append(Difference(k, "vx1", math.nan, "velocities in one solution only"))
        if len(fa.segments) != len(fb.segments):
            out.append(Difference(k, "segments", math.nan, f"{len(fa.segments)} segments against {len(fb.segments)}"))
        for j, (ga, gb) in enumerate(zip(fa.segments, fb.segments)):
            _exact(out, k, f"segments[{j}].kind", (ga.kind, ga.role), (gb.kind, gb.role))
            num(k, f"segments[{j}].bounds", (ga.s0, ga.s1), (gb.s0, gb.s1))
            num(k, f"segments[{j}].coefficients", ga.coeffs, gb.coeffs)
        _exact(out, k, "fits", sorted(fa.fits), sorted(fb.fits))
        for m in sorted(set(fa.fits) & set(fb.fits)):
            xa, xb = fa.fits[m], fb.fits[m]
            for key in ("q", "joints", "G", "max_error", "max_eps", "clearance"):
                num(k, f"fits.{m}.{key}", getattr(xa, key), getattr(xb, key))
            _exact(out, k, f"fits.{m}.collides", bool(xa.collides), bool(xb.collides))
            if (xa.qdot is None) != (xb.qdot is None):
                out.append(Difference(k, f"fits.{m}.qdot", math.nan, "joint velocities in one solution only"))
            elif xa.qdot is not None:
                num(k, f"fits.{m}.qdot", xa.qdot, xb.qdot)
        ca, cb = fa.certificate, fb.certificate
        for key in _CERT_NUMBERS:
            if key in ca or key in cb:
                va, vb = ca.get(key), cb.get(key)
                if va is None or vb is None:
                    _exact(out, k, f"certificate.{key}", va, vb)
                else:
                    num(k, f"certificate.{key}", va, vb)
        for key in ("self_intersects", "violations"):
            _exact(out, k, f"certificate.{key}", ca.get(key), cb.get(key))
    return out


#: Columns of a sweep table that are not compared: timings and memory are not results.
TABLE_SKIPPED = frozenset({"seconds", "plan_seconds", "fit_seconds", "peak_rss_mb", "plan_reused"})


def compare_tables(a, b, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, tolerances=None):
    """Every difference between two sweep tables (lists of rows, as
    :meth:`snakeopt.cluster.ResultsTable.read` gives them), case by case.

    Cases are paired by their key; a case in one table only is a difference. Every column but
    :data:`TABLE_SKIPPED` is compared: numbers with ``|a - b| <= atol + rtol |b|`` (per column
    ``tolerances[name] = (rtol, atol)``), everything else (success, stage, message, the frames
    where links collide) exactly.
    """
    tolerances = tolerances or {}
    out = []
    ia, ib = {}, {}
    for which, rows, index in (("first", a, ia), ("second", b, ib)):
        for r in rows:
            if r["key"] in index:
                out.append(Difference(None, "key", math.nan, f"more than one row in the {which} table",
                                      case=f"{r['key']} ({r.get('problem')}, links {r.get('links')})"))
            index[r["key"]] = r

    def label(r):
        return f"{r['key']} ({r.get('problem')}, links {r.get('links')})"

    for k in sorted(ia.keys() - ib.keys()):
        out.append(Difference(None, "key", math.nan, "only in the first table", case=label(ia[k])))
    for k in sorted(ib.keys() - ia.keys()):
        out.append(Difference(None, "key", math.nan, "only in the second table", case=label(ib[k])))
    for k in [k for k in ia if k in ib]:
        ra, rb = ia[k], ib[k]
        for col in sorted((set(ra) | set(rb)) - TABLE_SKIPPED - {"key"}):
            va, vb = ra.get(col), rb.get(col)
            found = []
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (va, vb)):
                _numbers(found, None, col, va, vb, *tolerances.get(col, (rtol, atol)))
            else:
                _exact(found, None, col, va, vb)
            out += [replace(d, case=label(ra)) for d in found]
    return out


def report(differences, limit=10):
    """A short report: the number of differences and the first ``limit`` of them, one per line."""
    if not differences:
        return "no differences"
    lines = [f"{len(differences)} difference{'s' if len(differences) != 1 else ''}:"]
    lines += [f"  {d}" for d in differences[:limit]]
    if len(differences) > limit:
        lines.append(f"  ... and {len(differences) - limit} more")
    return "\n".join(lines)

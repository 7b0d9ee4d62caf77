"""Two maneuvers compared frame by frame, for regression tests (``snakeopt compare``).

:func:`compare_solutions` lists every difference between two :class:`~snakeopt.solution.Solution`
objects beyond a tolerance: the problem, success and frame count; per frame the depth, the sampled
backbone (s, x1, x2, theta, kappa), the velocities when both have them, every segment's kind, role,
bounds and coefficients, every fit (joint angles, G, the largest error, clearance) and the
certificate (its figures, and its violations exactly). Numbers agree when
``|a - b| <= atol + rtol * |b|`` (numpy's ``isclose``; NaN agrees with NaN), with ``atol`` in the
problem's units. Timings, iteration counts and the exchange's bookkeeping (``active``) are not
compared: they are not results.

:func:`snakeopt.testing.assert_solutions_close` raises the same report as an AssertionError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Difference", "compare_solutions", "report", "DEFAULT_RTOL", "DEFAULT_ATOL"]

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

    def __str__(self):
        where = "solution" if self.frame is None else f"frame {self.frame}"
        return f"{where}: {self.key}: {self.detail}"


def _numbers(out, frame, key, a, b, rtol, atol):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        out.append(Difference(frame, key, math.nan, f"shape {a.shape} against {b.shape}"))
        return
    if a.size == 0:
        return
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


def compare_solutions(a, b, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, tolerances=None):
    """Every difference between the solutions ``a`` and ``b`` beyond the tolerances.

    Parameters
    ----------
    a, b : Solution
    rtol, atol : float
        Relative tolerance and absolute tolerance (problem units), both >= 0.
    tolerances : dict, optional
        Per key, ``name -> (rtol, atol)``: a key's own name (``x1``, ``coefficients``, ``q``,
        ``clearance``) or its group (``fits``, ``certificate``, ``segments``); the own name wins.

    Returns
    -------
    list of Difference
        Empty when the solutions agree.
    """
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: expected a finite number >= 0, found {v!r}")
    tolerances = dict(tolerances or {})
    for name, (r, t) in tolerances.items():
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in (r, t)):
            raise ValueError(f"tolerances[{name!r}]: expected (rtol, atol), finite numbers >= 0, found {(r, t)!r}")

    def num(frame, key, va, vb):
        parts = key.split(".")
        r, t = rtol, atol
        for name in (parts[-1], parts[0].split("[")[0]):  # the key's own name first, then its group
            if name in tolerances:
                r, t = tolerances[name]
                break
        _numbers(out, frame, key, va, vb, r, t)

    out = []
    _exact(out, None, "problem", a.problem, b.problem)
    _exact(out, None, "success", a.success, b.success)
    num(None, "length", a.length, b.length)
    if len(a.frames) != len(b.frames):
        out.append(Difference(None, "frames", math.nan, f"{len(a.frames)} frames against {len(b.frames)}"))
    for fa, fb in zip(a.frames, b.frames):
        k = fa.index
        num(k, "depth", fa.depth, fb.depth)
        for key in ("s", "x1", "x2", "theta", "kappa"):
            num(k, key, getattr(fa, key), getattr(fb, key))
        if fa.vx1 is not None and fb.vx1 is not None:
            num(k, "vx1", fa.vx1, fb.vx1)
            num(k, "vx2", fa.vx2, fb.vx2)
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
            for key in ("q", "G", "max_error", "clearance"):
                num(k, f"fits.{m}.{key}", getattr(xa, key), getattr(xb, key))
            _exact(out, k, f"fits.{m}.collides", bool(xa.collides), bool(xb.collides))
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


def report(differences, limit=10):
    """A short report: the number of differences and the first ``limit`` of them, one per line."""
    if not differences:
        return "no differences"
    lines = [f"{len(differences)} difference{'s' if len(differences) != 1 else ''}:"]
    lines += [f"  {d}" for d in differences[:limit]]
    if len(differences) > limit:
        lines.append(f"  ... and {len(differences) - limit} more")
    return "\n".join(lines)

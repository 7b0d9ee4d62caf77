"""Results: frozen frames and solutions, and the ``solution.json`` file (format snakeopt.solution/1)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Segment", "Frame", "Solution", "FitResult", "write_atomic", "FORMAT"]

FORMAT = "snakeopt.solution/1"


@dataclass(frozen=True)
class Segment:
    """One segment of a frame (eq 10): kind "exterior"/"interior", role, arc-length span."""

    kind: str
    role: str  # base, tunnel, connector, between, tip
    s0: float
    s1: float
    index: int  # tunnel or connector index, -1 for base and tip
    coeffs: tuple = ()


@dataclass(frozen=True)
class FitResult:
    """A discrete fit of one frame (section 3): joint angles q (eqs 28-31) and its figures."""

    q: np.ndarray
    joints: np.ndarray
    G: float
    max_error: float
    clearance: float
    seconds: float
    iterations: int = 1
    max_eps: float = 0.0
    collides: bool = False
    qdot: np.ndarray | None = None
    reconstruction: float = 0.0


@dataclass(frozen=True)
class Frame:
    """One time step of a maneuver.

    Attributes
    ----------
    s : ndarray, shape (m,)
        Sampled arc length, normalized to [0, 1].
    x1, x2, theta, kappa : ndarray, shape (m,)
        Backbone position (problem units), orientation and curvature (1 / problem length unit).
    certificate : dict
        residual, c1_jump, interior_deviation, clearance, self_intersects, max_kappa, motion, violations.
    """

    index: int
    depth: float
    segments: tuple
    s: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    curve: object = field(default=None, repr=False, compare=False)
    seconds: float = 0.0
    iterations: int = 0
    certificate: dict = field(default_factory=dict)
    vx1: np.ndarray | None = None
    vx2: np.ndarray | None = None
    boundary_rates: np.ndarray | None = None
    fits: dict = field(default_factory=dict)
    solver_data: tuple = field(default=(), repr=False, compare=False)

    @property
    def bounds(self) -> np.ndarray:
        """Segment boundaries s_0 .. s_n, normalized to [0, 1]."""
        L = self.segments[-1].s1 if self.segments else 1.0
        return np.array([self.segments[0].s0] + [g.s1 for g in self.segments]) / L

    @property
    def kinds(self):
        return [g.kind for g in self.segments]

    @property
    def residual(self) -> float:
        return float(self.certificate.get("residual", math.nan))

    @property
    def clearance(self) -> float:
        return float(self.certificate.get("clearance", math.nan))

    @property
    def xy(self) -> np.ndarray:
        """Backbone samples, shape (m, 2)."""
        return np.stack([self.x1, self.x2], axis=1)

    def to_dict(self) -> dict:
        d = {
            "index": self.index,
            "depth": self.depth,
            "bounds": self.bounds.tolist(),
            "kinds": self.kinds,
            "roles": [g.role for g in self.segments],
            "coefficients": [list(g.coeffs) if g.kind == "exterior" else [] for g in self.segments],
            "s": self.s.tolist(),
            "x1": self.x1.tolist(),
            "x2": self.x2.tolist(),
            "theta": self.theta.tolist(),
            "kappa": self.kappa.tolist(),
            "residual": _num(self.certificate.get("residual")),
            "clearance": _num(self.certificate.get("clearance")),
            "seconds": self.seconds,
            "iterations": self.iterations,
            "certificate": {k: (_num(v) if isinstance(v, float) else v) for k, v in self.certificate.items()},
        }
        if self.vx1 is not None:
            d["vx1"] = self.vx1.tolist()
            d["vx2"] = self.vx2.tolist()
            d["boundary_rates"] = self.boundary_rates.tolist()
        if self.fits:
            d["fits"] = {name: _fit_dict(f) for name, f in self.fits.items()}
        return d


def _fit_dict(f: FitResult) -> dict:
    d = {"q": f.q.tolist(), "G": f.G, "max_error": f.max_error, "clearance": _num(f.clearance),
         "seconds": f.seconds, "iterations": f.iterations, "max_eps": f.max_eps, "collides": bool(f.collides)}
    if f.qdot is not None:
        d["qdot"] = f.qdot.tolist()
    return d


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class Solution:
    """A planned maneuver: one :class:`Frame` per step, ``success`` and a message."""

    problem: str
    success: bool
    message: str
    frames: tuple
    seconds: float = 0.0
    solver: str = "ipopt"
    legs: tuple = ()
    length: float = 1.0

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "problem": self.problem,
            "success": self.success,
            "message": self.message,
            "solver": self.solver,
            "seconds": self.seconds,
            "length": self.length,
            "legs": [{"kind": k, "index": i, "start": s, "length": l} for k, i, s, l in self.legs],
            "frames": [f.to_dict() for f in self.frames],
        }

    def to_json(self, path):
        """Write ``solution.json`` atomically (a temporary file renamed into place)."""
        write_atomic(path, json.dumps(self.to_dict(), indent=1, allow_nan=False))

    @property
    def max_residual(self) -> float:
        return max((f.residual for f in self.frames), default=math.nan)

    @property
    def min_clearance(self) -> float:
        return min((f.clearance for f in self.frames), default=math.nan)

    def with_frames(self, frames) -> "Solution":
        return replace(self, frames=tuple(frames))

    def plot(self, problem, ax=None, **kwargs):
        """Figure 5 style picture (see :func:`snakeopt.plotting.plot_maneuver`)."""
        from .plotting import plot_maneuver

        return plot_maneuver(problem, self, ax=ax, **kwargs)


def write_atomic(path, text: str):
    """Write text to ``path`` through a temporary file in the same folder, then rename."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

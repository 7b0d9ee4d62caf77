"""Results: frozen frames and solutions, and the ``solution.json`` file (format snakeopt.solution/1)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Segment", "Frame", "Solution", "FitResult", "write_atomic", "FORMAT", "SCHEMA", "check_solution_dict"]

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
        residual, c1_jump, interior_deviation, clearance, margin, self_intersects, max_kappa,
        kappa_bound, motion, violations.
    active : tuple of dict
        Per exterior segment solved at this step: segment (index), role, obstacles and curvature
        (active constraints), max_multiplier, rounds (exchange rounds), clearance, max_kappa and,
        after a cold start, starts (first shapes tried).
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
    active: tuple = ()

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
            "active": [{k: (_num(v) if isinstance(v, float) else v) for k, v in a.items()} for a in self.active],
        }
        if self.vx1 is not None:
            d["vx1"] = self.vx1.tolist()
            d["vx2"] = self.vx2.tolist()
            d["boundary_rates"] = self.boundary_rates.tolist()
        if self.fits:
            d["fits"] = {name: _fit_dict(f) for name, f in self.fits.items()}
        return d


def _fit_dict(f: FitResult) -> dict:
    d = {"q": f.q.tolist(), "joints": np.asarray(f.joints).tolist(), "G": f.G, "max_error": f.max_error,
         "clearance": _num(f.clearance),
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

    @classmethod
    def from_dict(cls, d) -> "Solution":
        """Rebuild a solution from its ``solution.json`` dict (frames carry no curve objects)."""
        check_solution_dict(d)
        L = float(d.get("length", 1.0))
        frames = []
        for fr in d["frames"]:
            b = np.asarray(fr["bounds"], dtype=float) * L
            roles = fr.get("roles", [""] * len(fr["kinds"]))
            segs = tuple(Segment(k, r, float(b[i]), float(b[i + 1]), -1, tuple(c))
                         for i, (k, r, c) in enumerate(zip(fr["kinds"], roles, fr["coefficients"])))
            fits = {}
            for name, f in fr.get("fits", {}).items():
                fits[name] = FitResult(q=np.asarray(f["q"]), joints=np.asarray(f.get("joints", [])), G=f["G"],
                                       max_error=f["max_error"],
                                       clearance=math.nan if f["clearance"] is None else f["clearance"],
                                       seconds=f.get("seconds", 0.0), iterations=f.get("iterations", 1),
                                       max_eps=f.get("max_eps", 0.0), collides=f.get("collides", False),
                                       qdot=None if "qdot" not in f else np.asarray(f["qdot"]))
            cert = dict(fr.get("certificate", {}))
            frames.append(Frame(index=fr["index"], depth=fr["depth"], segments=segs, s=np.asarray(fr["s"]),
                                x1=np.asarray(fr["x1"]), x2=np.asarray(fr["x2"]), theta=np.asarray(fr["theta"]),
                                kappa=np.asarray(fr["kappa"]), seconds=fr["seconds"],
                                iterations=fr.get("iterations", 0), certificate=cert,
                                vx1=None if "vx1" not in fr else np.asarray(fr["vx1"]),
                                vx2=None if "vx2" not in fr else np.asarray(fr["vx2"]),
                                boundary_rates=None if "boundary_rates" not in fr else np.asarray(fr["boundary_rates"]),
                                fits=fits, active=tuple(dict(a) for a in fr.get("active", []))))
        legs = tuple((g["kind"], g["index"], g["start"], g["length"]) for g in d.get("legs", []))
        return cls(problem=d["problem"], success=d["success"], message=d["message"], frames=tuple(frames),
                   seconds=d.get("seconds", 0.0), solver=d.get("solver", "ipopt"), legs=legs, length=L)

    @classmethod
    def from_json(cls, path) -> "Solution":
        """Read a ``solution.json`` written by :meth:`to_json`."""
        with open(path) as fh:
            return cls.from_dict(json.load(fh))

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


#: The documented keys of solution.json: key -> type (frames: per-frame keys; fits: per-method keys).
SCHEMA = {
    "top": {"format": str, "problem": str, "success": bool, "message": str, "frames": list},
    "frame": {"index": int, "depth": float, "bounds": list, "kinds": list, "coefficients": list, "s": list,
              "x1": list, "x2": list, "theta": list, "kappa": list, "residual": (float, type(None)),
              "clearance": (float, type(None)), "seconds": float},
    "velocity": {"vx1": list, "vx2": list, "boundary_rates": list},
    "fit": {"q": list, "G": float, "max_error": float, "clearance": (float, type(None))},
}


def check_solution_dict(d) -> None:
    """Raise ValueError if ``d`` does not follow :data:`SCHEMA` (the documented solution.json format)."""

    def need(obj, spec, where):
        for key, typ in spec.items():
            if key not in obj:
                raise ValueError(f"{where}: missing key {key!r}")
            ok = isinstance(obj[key], typ) or (typ is float and isinstance(obj[key], int) and not isinstance(obj[key], bool))
            if not ok:
                raise ValueError(f"{where}.{key}: expected {typ}, found {type(obj[key]).__name__}")

    need(d, SCHEMA["top"], "solution")
    if d["format"] != FORMAT:
        raise ValueError(f"solution.format: expected {FORMAT!r}, found {d['format']!r}")
    for i, fr in enumerate(d["frames"]):
        need(fr, SCHEMA["frame"], f"frames[{i}]")
        m = len(fr["s"])
        for key in ("x1", "x2", "theta", "kappa") + (("vx1", "vx2") if "vx1" in fr else ()):
            if len(fr[key]) != m:
                raise ValueError(f"frames[{i}].{key}: expected {m} values, found {len(fr[key])}")
        if len(fr["bounds"]) != len(fr["kinds"]) + 1 or len(fr["coefficients"]) != len(fr["kinds"]):
            raise ValueError(f"frames[{i}]: bounds, kinds and coefficients do not match")
        if "vx1" in fr:
            need(fr, SCHEMA["velocity"], f"frames[{i}]")
        for name, f in fr.get("fits", {}).items():
            need(f, SCHEMA["fit"], f"frames[{i}].fits.{name}")


def write_atomic(path, text: str):
    """Write text to ``path`` through a temporary file in the same folder, then rename."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

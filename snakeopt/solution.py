"""Results: frozen frames and solutions, and the ``solution.json`` file (format snakeopt.solution/1).

A ``solution.json`` is read as hostile input: :meth:`Solution.from_json` reads at most
:data:`MAX_BYTES` from a regular file (or takes the JSON text itself), and
:func:`check_solution_dict` checks every value -- types, finite numbers, array lengths, the fits'
joint counts and that ``success`` agrees with the frames' certificates -- before anything is built.
Every failure is a one-line :class:`ValueError` naming the key path (``frames[3].x1[7]: expected a
finite number, found 'abc'``).
"""

from __future__ import annotations

import errno
import json
import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from .approach import PHASES
from .outdir import write_atomic

#: The fitting methods (:mod:`snakeopt.fitting`), the only names a frame's fits may have.
FIT_METHODS = ("linear", "iterated", "nonlinear", "constrained")

__all__ = ["Segment", "Frame", "Solution", "FitResult", "SegmentRate", "Certificate", "write_atomic", "FORMAT", "SCHEMA",
           "MAX_BYTES", "check_solution_dict", "check_fit_names", "require_curves"]

FORMAT = "snakeopt.solution/1"

#: The largest ``solution.json`` (bytes, or characters of JSON text) :meth:`Solution.from_json` reads.
MAX_BYTES = 64 * 1024 * 1024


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

    @property
    def max_joint(self) -> float:
        """The largest relative joint angle max |q_i| (radians), for ``[manipulator] joint_limit``."""
        return float(np.max(np.abs(self.q))) if np.size(self.q) else 0.0


class Certificate(Mapping):
    """A frame's certificate (:func:`snakeopt.certify.certify_frame`): its figures and violations.

    Read-only. A mapping of figure name -> value, as written to ``solution.json``: residual,
    c1_jump, interior_deviation, clearance, margin, self_intersects, max_kappa, kappa_bound, motion
    and violations (plus any scalar a file adds). ``ok`` is true when the frame was certified and
    nothing was violated; ``violations`` is the tuple of one-line reasons.
    """

    __slots__ = ("_values",)

    def __init__(self, values=(), **more):
        d = dict(values, **more)
        if "violations" in d:
            d["violations"] = tuple(d["violations"])
        object.__setattr__(self, "_values", d)

    def __setattr__(self, name, value):
        raise AttributeError("a Certificate is read-only")

    def __delattr__(self, name):
        raise AttributeError("a Certificate is read-only")

    def __getitem__(self, key):
        return self._values[key]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __repr__(self):
        return f"Certificate({self._values!r})"

    @property
    def ok(self) -> bool:
        """True when the frame was certified (the certificate has figures) and nothing is violated."""
        return bool(self._values) and "violations" in self._values and not self._values["violations"]

    @property
    def violations(self) -> tuple:
        """One line per violated check (empty when ``ok``)."""
        return tuple(self._values.get("violations", ()))

    def to_dict(self) -> dict:
        """The JSON form: non-finite numbers as null, violations as a list."""
        return {k: (_num(v) if isinstance(v, float) else list(v) if isinstance(v, tuple) else v)
                for k, v in self._values.items()}


@dataclass(frozen=True)
class SegmentRate:
    """How one solved exterior segment of a frame moves per unit insertion depth (eqs 13-16).

    Stored by the planner at the step it solves the segment, so velocities can be computed later,
    from this frame or from its ``solution.json``, without the solver.

    Attributes
    ----------
    piece : int
        The segment's piece in the frame's curve.
    role : {"base", "between", "tip"}
    coeffs : ndarray, shape (count,), or None
        da/dd in problem units: the KKT sensitivity of the optimum (bending objective, and the
        between segments of every objective). None where the shape also depends on the previous
        step (the smooth objective's base and tip): :mod:`snakeopt.velocity` then differentiates the
        frames' coefficients and projects the result with ``end_jacobian``.
    length, start : float
        dl/dd of the segment's length and ds/dd of its start (problem units per unit depth).
    end_jacobian : ndarray, shape (k, count), or None
        The rows of eqs 11-12 the segment is held to (k = 3, or 1 for the ``paper`` family), as
        derivatives of the end pose with respect to the problem-unit coefficients; None when the
        end is free.
    end_offset : ndarray, shape (k,), or None
        The same rows' derivative with respect to depth at fixed coefficients.
    """

    piece: int
    role: str
    coeffs: np.ndarray | None
    length: float
    start: float
    end_jacobian: np.ndarray | None = None
    end_offset: np.ndarray | None = None

    def to_dict(self) -> dict:
        d = {"piece": self.piece, "role": self.role, "coeffs": None if self.coeffs is None else self.coeffs.tolist(),
             "length": self.length, "start": self.start}
        if self.end_jacobian is not None:
            d["end_jacobian"] = self.end_jacobian.tolist()
            d["end_offset"] = self.end_offset.tolist()
        return d

    @classmethod
    def from_dict(cls, d) -> "SegmentRate":
        arr = lambda v: None if v is None else np.asarray(v, dtype=float)
        return cls(d["piece"], d["role"], arr(d["coeffs"]), float(d["length"]), float(d["start"]),
                   arr(d.get("end_jacobian")), arr(d.get("end_offset")))


def _piece_dict(piece) -> dict:
    from .curve import ArcPiece

    if isinstance(piece, ArcPiece):
        return {"type": "arc", "length": float(piece.length), "curvature": float(piece.curvature)}
    return {"type": "modal", "family": piece.family.name, "coeffs": list(piece.coeffs), "span": float(piece.span),
            "start": float(piece.start), "length": float(piece.length)}


def _curve_dict(curve) -> dict:
    return {"origin": curve.origin.tolist(), "heading": float(curve.heading),
            "pieces": [_piece_dict(p) for p in curve.pieces]}


def _curve_from_dict(d):
    from .curve import ArcPiece, Curve, ModalPiece
    from .modes import mode_family

    pieces = []
    for p in d["pieces"]:
        if p["type"] == "arc":
            pieces.append(ArcPiece(float(p["length"]), float(p["curvature"])))
        else:
            pieces.append(ModalPiece(mode_family(p["family"], len(p["coeffs"])), tuple(p["coeffs"]), float(p["span"]),
                                     float(p["start"]), float(p["length"])))
    return Curve(tuple(pieces), origin=np.asarray(d["origin"], dtype=float), heading=float(d["heading"]))


@dataclass(frozen=True)
class Frame:
    """One time step of a maneuver.

    Attributes
    ----------
    s : ndarray, shape (m,)
        Sampled arc length, normalized to [0, 1].
    x1, x2, theta, kappa : ndarray, shape (m,)
        Backbone position (problem units), orientation and curvature (1 / problem length unit).
    certificate : Certificate
        residual, c1_jump, interior_deviation, clearance, margin, self_intersects, max_kappa,
        kappa_bound, motion, violations; ``.ok`` and ``.violations`` (a mapping given here becomes one).
    active : tuple of dict
        Per exterior segment solved at this step: segment (index), role, obstacles and curvature
        (active constraints), max_multiplier, rounds (exchange rounds), clearance, max_kappa,
        contacts (tuple of arc lengths s where the margin is touched) and, after a cold start,
        starts (first shapes tried).
    curve : Curve
        The backbone as pieces (written to ``solution.json`` and read back exactly).
    rates : tuple of SegmentRate
        Per solved exterior segment, its rates (eqs 13-16), for :func:`snakeopt.velocity.add_velocities`.
    phase : {"approach", "insert", "return"}
        The part of the maneuver (:mod:`snakeopt.approach`): from the start shape to the first
        frame, the insertion of the schedule, the way back out.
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
    certificate: Certificate = field(default_factory=Certificate)
    vx1: np.ndarray | None = None
    vx2: np.ndarray | None = None
    boundary_rates: np.ndarray | None = None
    fits: dict = field(default_factory=dict)
    rates: tuple = field(default=(), compare=False)
    active: tuple = ()
    phase: str = "insert"

    def __post_init__(self):
        if not isinstance(self.certificate, Certificate):
            object.__setattr__(self, "certificate", Certificate(self.certificate))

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
        """The certificate's residual; NaN when absent or not finite (``null`` in solution.json)."""
        v = self.certificate.get("residual")
        return math.nan if v is None else float(v)

    @property
    def clearance(self) -> float:
        """The certificate's clearance; NaN when absent or not finite (``null`` in solution.json)."""
        v = self.certificate.get("clearance")
        return math.nan if v is None else float(v)

    @property
    def xy(self) -> np.ndarray:
        """Backbone samples, shape (m, 2)."""
        return np.stack([self.x1, self.x2], axis=1)

    def to_dict(self) -> dict:
        d = {
            "index": self.index,
            "depth": self.depth,
            "phase": self.phase,
            "bounds": self.bounds.tolist(),
            "kinds": self.kinds,
            "roles": [g.role for g in self.segments],
            "indices": [g.index for g in self.segments],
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
            "certificate": self.certificate.to_dict(),
            "active": [{k: (_num(v) if isinstance(v, float) else list(v) if isinstance(v, tuple) else v)
                        for k, v in a.items()} for a in self.active],
        }
        if self.curve is not None:
            d["curve"] = _curve_dict(self.curve)
            d["rates"] = [r.to_dict() for r in self.rates]
        if self.vx1 is not None:
            d["vx1"] = self.vx1.tolist()
            d["vx2"] = self.vx2.tolist()
            d["boundary_rates"] = self.boundary_rates.tolist()
        if self.fits:
            d["fits"] = {name: _fit_dict(f) for name, f in self.fits.items()}
        return d


#: The largest ``definition`` (characters of its JSON): a problem file's largest
#: (:data:`snakeopt.problem.MAX_FILE_BYTES`).
MAX_DEFINITION = 4 * 1024 * 1024


def _check_definition(pb, d, frames, L):
    """The frames against the problem they say they plan: its name, length, steps and base; every
    curve through the frame's own samples; a passing certificate's margin and curvature bound."""
    from .avoidance import KAPPA_RTOL

    if pb.name != d["problem"]:
        _fail("problem", f"the definition's name {_show(pb.name)}", _show(d["problem"]))
    if pb.length != L:
        _fail("length", f"the definition's manipulator.length {_show(pb.length)}", _show(L))
    count = {p: sum(1 for f in frames if f.phase == p) for p in _PHASES}
    if count["insert"] > pb.schedule.steps:
        _fail("frames", f"at most the definition's {pb.schedule.steps} steps"
              + (" of insertion" if count["insert"] < len(frames) else ""), _show(d["frames"]))
    if count["approach"] and pb.start is None:
        _fail("frames", "no approach frames (the definition has no [start])", f"{count['approach']} of them")
    if count["return"] and not pb.schedule.returns:
        _fail("frames", "no return frames (the definition's schedule has no return)", f"{count['return']} of them")
    if count["return"] and count["return"] > count["approach"] + count["insert"] - 1:
        _fail("frames", f"at most {max(count['approach'] + count['insert'] - 1, 0)} return frames (the way in "
              f"reversed)", f"{count['return']}")
    if d["success"]:
        _check_complete(pb, frames, count, L)
    for k, f in enumerate(frames):
        c = f.curve
        if np.max(np.abs(c.origin - pb.base_position)) > 1e-12 * L or abs(c.heading - pb.base_heading) > 1e-12:
            pt = lambda v: "[" + ", ".join(_show(float(x)) for x in v) + "]"  # noqa: E731
            _fail(f"frames[{k}].curve.origin", f"the definition's base {pt(pb.base_position)} heading "
                  f"{_show(pb.base_heading)}", f"{pt(c.origin)} heading {_show(c.heading)}")
        xy = c.position(f.s * L)
        err = float(np.max(np.hypot(xy[:, 0] - f.x1, xy[:, 1] - f.x2)))
        if not err <= 1e-9 * L:
            _fail(f"frames[{k}].curve", "a curve through the frame's samples x1, x2 (to 1e-9 of the length)",
                  f"one {err:.3g} away")
        if d["success"]:
            cert, margin = f.certificate, pb.backbone_clearance
            if abs(cert["margin"] - margin) > 1e-12 * max(margin, L):
                _fail(f"frames[{k}].certificate.margin", f"the definition's clearance margin {_show(margin)}",
                      _show(cert["margin"]))
            bound = cert["kappa_bound"]
            if math.isfinite(pb.max_curvature) and bound is not None and bound > pb.max_curvature * (1 + KAPPA_RTOL):
                _fail(f"frames[{k}].certificate.kappa_bound",
                      f"at most the definition's max_curvature {_show(pb.max_curvature)} (success is true)",
                      _show(cert["kappa_bound"]))


def _check_complete(pb, frames, count, L):
    """A successful plan against its definition: every step of the schedule at its depth, an approach
    from the start shape where there is a [start], the whole way back where there is a return."""
    if count["insert"] != pb.schedule.steps:
        _fail("frames", f"the definition's {pb.schedule.steps} steps of insertion (success is true)",
              f"{count['insert']}")
    if pb.schedule.depth[1] is not None:
        want = pb.schedule.depths()
        got = np.array([f.depth for f in frames if f.phase == "insert"])
        k = int(np.argmax(np.abs(got - want))) if got.size else 0
        if got.size and not abs(got[k] - want[k]) <= 1e-12 * L:
            i = [j for j, f in enumerate(frames) if f.phase == "insert"][k]
            _fail(f"frames[{i}].depth", f"the schedule's depth {_show(float(want[k]))} (success is true)",
                  _show(float(got[k])))
    way_in = count["approach"] + count["insert"]
    if pb.schedule.returns and count["return"] != way_in - 1:
        _fail("frames", f"{way_in - 1} return frames, the way in reversed (success is true)", f"{count['return']}")
    if pb.start is not None:
        from .approach import start_coefficients
        from .curve import ModalPiece

        first = frames[0]
        piece = first.curve.pieces[0] if len(first.curve.pieces) == 1 else None
        if count["approach"] < 2 or first.phase != "approach" or not isinstance(piece, ModalPiece):
            _fail("frames[0]", "the start shape, the first of at least 2 approach frames (the definition has a "
                  "[start]; success is true)", f"a {first.phase} frame of {len(first.curve.pieces)} pieces")
        fam = piece.family
        if fam.name != pb.exterior.modes or fam.count != pb.exterior.count:
            _fail("frames[0].curve.pieces[0].family", f"the definition's modes {pb.exterior.modes!r} x"
                  f"{pb.exterior.count}", f"{fam.name!r} x{fam.count}")
        a, _ = start_coefficients(pb, fam)
        err = float(np.max(np.abs(np.asarray(piece.coeffs) - a)))
        if not err <= 1e-9 * max(1.0, float(np.max(np.abs(a)))):
            _fail("frames[0].curve.pieces[0].coeffs", "the definition's start shape", f"coefficients {err:.3g} from it")


def require_curves(func, frames):
    """Raise a one-line ProblemError unless every frame has its curve (velocities and fits need it; a
    solution.json written before curves were kept has none). ``func`` names the caller."""
    from .errors import ProblemError

    k = next((k for k, f in enumerate(frames) if f.curve is None), None)
    if k is not None:
        raise ProblemError(f"{func}: frame {k} has no curve (a solution.json written by an older snakeopt keeps "
                           f"none): plan the problem again")


def _definition_table(problem) -> dict:
    """The problem table of ``problem`` (:func:`snakeopt.problem.problem_from_dict` reads it back)."""
    from .problem import _problem_table, _Validator

    return _problem_table(problem, _Validator(problem.source or "<Problem>"))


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
    """A planned maneuver: one :class:`Frame` per step, ``success`` and a message.

    Attributes
    ----------
    problem : str
        The problem's name.
    definition : Problem or None
        The problem planned (written to ``solution.json`` as its problem table, tunnels spelled
        out, and validated like a problem file when read back), so a file alone is enough to
        compute velocities and fits again.
    legs : tuple of (kind, index, start, length)
        The tip's path: tunnels and connectors in order, where each starts along it.
    length : float
        The manipulator's length L (problem units).
    """

    problem: str
    success: bool
    message: str
    frames: tuple
    seconds: float = 0.0
    solver: str = "ipopt"
    legs: tuple = ()
    length: float = 1.0
    definition: object = field(default=None, repr=False, compare=False)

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
        } | ({} if self.definition is None else {"definition": _definition_table(self.definition)})

    def to_json(self, path):
        """Write ``solution.json`` atomically (a temporary file renamed into place)."""
        write_atomic(path, json.dumps(self.to_dict(), indent=1, allow_nan=False))

    @classmethod
    def from_dict(cls, d) -> "Solution":
        """Rebuild a solution from its ``solution.json`` dict (curves and rates too, where written).

        Parameters
        ----------
        d : dict
            The parsed ``solution.json``; checked by :func:`check_solution_dict` first.

        Returns
        -------
        Solution

        Raises
        ------
        ValueError
            ``d`` breaks the format; the message names the key path.
        """
        if isinstance(d, dict) and d.get("format") == "snakeopt.solution3/1":
            raise ValueError("format: a spatial solution (snakeopt.solution3/1): read it with "
                             "snakeopt.solution3.SpatialSolution.from_json")
        check_solution_dict(d)
        L = float(d.get("length", 1.0))

        def arr(v):
            return np.asarray(v, dtype=float)

        frames = []
        for fr in d["frames"]:
            b = arr(fr["bounds"]) * L
            roles = fr.get("roles", [""] * len(fr["kinds"]))
            indices = fr.get("indices", [-1] * len(fr["kinds"]))
            segs = tuple(Segment(k, r, float(b[i]), float(b[i + 1]), j, tuple(c))
                         for i, (k, r, j, c) in enumerate(zip(fr["kinds"], roles, indices, fr["coefficients"])))
            fits = {}
            for name, f in fr.get("fits", {}).items():
                fits[name] = FitResult(q=arr(f["q"]), joints=arr(f.get("joints", [])), G=f["G"],
                                       max_error=f["max_error"],
                                       clearance=math.nan if f["clearance"] is None else f["clearance"],
                                       seconds=f.get("seconds", 0.0), iterations=f.get("iterations", 1),
                                       max_eps=f.get("max_eps", 0.0), collides=f.get("collides", False),
                                       qdot=None if "qdot" not in f else arr(f["qdot"]))
            cert = Certificate(fr.get("certificate", {}))
            frames.append(Frame(index=fr["index"], depth=fr["depth"], segments=segs, s=arr(fr["s"]),
                                x1=arr(fr["x1"]), x2=arr(fr["x2"]), theta=arr(fr["theta"]),
                                kappa=arr(fr["kappa"]), seconds=fr["seconds"],
                                iterations=fr.get("iterations", 0), certificate=cert,
                                vx1=None if "vx1" not in fr else arr(fr["vx1"]),
                                vx2=None if "vx2" not in fr else arr(fr["vx2"]),
                                boundary_rates=None if "boundary_rates" not in fr else arr(fr["boundary_rates"]),
                                fits=fits, curve=_curve_from_dict(fr["curve"]) if "curve" in fr else None,
                                rates=tuple(SegmentRate.from_dict(r) for r in fr.get("rates", ())),
                                active=tuple({k: tuple(v) if isinstance(v, list) else v for k, v in a.items()}
                                                        for a in fr.get("active", [])),
                                phase=fr.get("phase", "insert")))
        legs = tuple((g["kind"], g["index"], g["start"], g["length"]) for g in d.get("legs", []))
        definition = None
        if "definition" in d:
            from .problem import problem_from_dict

            if "synthesis" in d["definition"]:  # never synthesized (nor any NLP solved) while reading
                _fail("definition.synthesis", "no [synthesis] (a definition spells its tunnels out)", "a table")
            size = len(json.dumps(d["definition"]))
            if size > MAX_DEFINITION:
                _fail("definition", f"a problem table of at most {MAX_DEFINITION} characters (a problem file's "
                      f"most)", f"{size} characters")
            definition = problem_from_dict(d["definition"], source="definition")
            _check_definition(definition, d, frames, L)
        return cls(problem=d["problem"], success=d["success"], message=d["message"], frames=tuple(frames),
                   seconds=d.get("seconds", 0.0), solver=d.get("solver", "ipopt"), legs=legs, length=L,
                   definition=definition)

    @classmethod
    def from_json(cls, source) -> "Solution":
        """Read a ``solution.json`` written by :meth:`to_json`, trusting nothing in it.

        Parameters
        ----------
        source : str, os.PathLike, bytes or bytearray
            A path naming an existing regular file; or the JSON text itself, as a ``str`` whose first
            character after whitespace is ``{``, or as ``bytes`` (UTF-8, -16 or -32).

        Returns
        -------
        Solution

        Raises
        ------
        ValueError
            One line: the source is of another type, names no regular file (a FIFO, a device, a
            folder) or cannot be read, is larger than :data:`MAX_BYTES`, is not JSON, or breaks the
            format (see :func:`check_solution_dict`). Messages about a file start with its path.
        """
        data, where = _read_source(source)
        prefix = f"{where}: " if where else ""
        try:
            d = json.loads(data)
        except RecursionError:
            raise ValueError(f"{prefix}invalid JSON: nested too deeply") from None
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError, an integer of too many digits
            raise ValueError(f"{prefix}invalid JSON: {exc}") from None
        try:
            return cls.from_dict(d)
        except ValueError as exc:
            raise ValueError(f"{prefix}{exc}") from None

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


# -- reading and checking solution.json ------------------------------------------------------------


def _read_source(source):
    """The JSON document of :meth:`Solution.from_json`'s ``source``: (text or bytes, file label or None)."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        if len(data) > MAX_BYTES:
            raise ValueError(f"JSON bytes: {len(data)} bytes, more than the {MAX_BYTES} a solution may have")
        return data, None
    if isinstance(source, str) and source.lstrip().startswith("{"):
        if len(source) > MAX_BYTES:
            raise ValueError(f"JSON text: {len(source)} characters, more than the {MAX_BYTES} a solution may have")
        return source, None
    if not isinstance(source, (str, os.PathLike)):
        raise ValueError(f"Solution.from_json: expected a path, JSON text or bytes, found {type(source).__name__}")
    try:
        path = os.fspath(source)
    except TypeError as exc:
        raise ValueError(f"Solution.from_json: expected a path, JSON text or bytes ({exc})") from None
    return _read_file(path), _label(path)


def _label(path) -> str:
    p = os.fsdecode(path)
    return p if len(p) <= 200 and p.isprintable() else _show(p)


def _read_file(path) -> bytes:
    """At most :data:`MAX_BYTES` of a regular file; never opens a FIFO, a device or a folder."""
    from .outdir import read_regular

    where = _label(path)

    def refuse(reason, detail):
        if reason == "unreadable" and detail.errno in (errno.ENAMETOOLONG, errno.ENOTDIR):
            reason = "missing"
        raise ValueError(where + ": " + {
            "missing": "no such file (and not JSON text, which starts with '{')",
            "unreadable": f"cannot read the file ({getattr(detail, 'strerror', None) or detail})",
            "directory": "not a regular file",
            "special": "not a regular file",
            "large": f"{detail} bytes, more than the {MAX_BYTES} a solution file may have",
            "grown": f"more than the {MAX_BYTES} bytes a solution file may have",
        }[reason])

    return read_regular(path, MAX_BYTES, refuse)


def _show(v) -> str:
    """A short JSON-style rendering of a found value, for messages."""
    if v is None:
        return "null"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):
        return str(int(v)) if int(v).bit_length() < 200 else "a huge integer"
    if isinstance(v, numbers.Real):
        f = float(v)
        return "NaN" if math.isnan(f) else ("Infinity" if f > 0 else "-Infinity") if math.isinf(f) else repr(f)
    if isinstance(v, str):
        r = repr(v)
        return r if len(r) <= 42 else r[:38] + "...'"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def _fail(path, expected, found):
    raise ValueError(f"{path or 'solution'}: expected {expected}, found {found}")


def _at(path, key) -> str:
    """The key path of ``key`` (an int index or an object key) inside ``path``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if key.isidentifier():
        return f"{path}.{key}" if path else key
    return f"{path}[{key!r}]"


def _is_num(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


class _Num:
    """A finite real number (never a boolean) in [lo, hi] (lo excluded if ``open``), or null if allowed."""

    pytype = float

    def __init__(self, lo=None, hi=None, open=False, null=False):
        self.lo, self.hi, self.open, self.null = lo, hi, open, null
        if null:
            self.pytype = (float, type(None))

    def describe(self):
        what = "a finite number"
        if self.lo is not None and self.hi is not None:
            what += f" in {'(' if self.open else '['}{self.lo:g}, {self.hi:g}]"
        elif self.lo is not None:
            what += f" {'>' if self.open else '>='} {self.lo:g}"
        return what + (" or null" if self.null else "")

    def walk(self, v, path):
        if v is None and self.null:
            return
        try:
            ok = _is_num(v) and math.isfinite(float(v))
        except OverflowError:  # an int too large for a float
            ok = False
        if ok:
            f = float(v)
            ok = ((self.lo is None or f > self.lo or (f == self.lo and not self.open))
                  and (self.hi is None or f <= self.hi))
        if not ok:
            _fail(path, self.describe(), _show(v))


#: Largest integer a solution file may hold (a float holds it exactly; the problem files' rule too).
MAX_INTEGER = 2 ** 53


class _Int:
    """An integer (never a boolean) in [lo, MAX_INTEGER]."""

    pytype = int

    def __init__(self, lo=0):
        self.lo = lo

    def walk(self, v, path):
        if not (isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
                and self.lo <= v <= MAX_INTEGER):
            _fail(path, f"an integer in [{self.lo}, 2^53]", _show(v))


class _Bool:
    pytype = bool

    def walk(self, v, path):
        if not isinstance(v, (bool, np.bool_)):
            _fail(path, "true or false", _show(v))


class _Str:
    """A string, one of ``choices`` if given."""

    pytype = str

    def __init__(self, choices=None):
        self.choices = choices

    def walk(self, v, path):
        if not isinstance(v, str):
            _fail(path, "a string", _show(v))
        if self.choices is not None and v not in self.choices:
            _fail(path, "one of " + ", ".join(repr(c) for c in self.choices), _show(v))


class _Scalar:
    """Any JSON scalar: a string, true/false, null or a finite number."""

    def walk(self, v, path):
        if v is None or isinstance(v, (str, bool, np.bool_)):
            return
        if not _is_num(v):
            _fail(path, "a string, number, true, false or null", _show(v))
        _NUMBER.walk(v, path)


class _List:
    """A list of ``item``: exactly ``size`` items if given, else at least ``least``."""

    pytype = list

    def __init__(self, item, least=0, size=None):
        self.item, self.least, self.size = item, least, size

    def walk(self, v, path):
        if not isinstance(v, list):
            _fail(path, "a list", _show(v))
        if self.size is not None and len(v) != self.size:
            _fail(path, f"a list of {self.size}", _show(v))
        if len(v) < self.least:
            _fail(path, f"a list of at least {self.least}", _show(v))
        for i, x in enumerate(v):
            self.item.walk(x, _at(path, i))


class _Nullable:
    """null, or a value following ``spec``."""

    def __init__(self, spec):
        self.spec = spec
        self.pytype = (spec.pytype, type(None))

    def walk(self, v, path):
        if v is not None:
            self.spec.walk(v, path)


class _Obj:
    """An object with ``required`` and ``optional`` keys (key -> spec); other keys are ignored, or
    checked against ``extra`` when given; ``rules(obj, path)`` then checks relations between keys."""

    pytype = dict

    def __init__(self, required, optional=None, extra=None, rules=None):
        self.required, self.optional, self.extra, self.rules = required, optional or {}, extra, rules

    def walk(self, v, path):
        if not isinstance(v, dict):
            _fail(path, "an object", _show(v))
        for key in self.required:
            if key not in v:
                raise ValueError(f"{path or 'solution'}: missing key {key!r}")
        for key, x in v.items():
            spec = self.required.get(key) or self.optional.get(key) or self.extra
            if spec is not None:
                spec.walk(x, _at(path, key))
        if self.rules is not None:
            self.rules(v, path)


class _Map:
    """An object whose keys are names (strings) and whose values all follow ``value``."""

    pytype = dict

    def __init__(self, value):
        self.value = value

    def walk(self, v, path):
        if not isinstance(v, dict):
            _fail(path, "an object", _show(v))
        for key, x in v.items():
            if not isinstance(key, str):
                _fail(path, "names (strings) as keys", _show(key))
            self.value.walk(x, _at(path, key))


# relations between the keys of one object, run after its keys were walked


def _fit_rules(f, path):
    # n links: joints P_0 .. P_n (n + 1 points), one relative angle per link in q, qdot like q
    # (snakeopt.fitting); joints is [] when the file the solution was read from had none
    joints = f.get("joints")
    if joints and len(f["q"]) != len(joints) - 1:
        _fail(_at(path, "q"), f"{len(joints) - 1} joint angles (one per link between the {len(joints)} joints)",
              _show(f["q"]))
    if "qdot" in f and len(f["qdot"]) != len(f["q"]):
        _fail(_at(path, "qdot"), f"{len(f['q'])} joint velocities (as many as the angles of q)", _show(f["qdot"]))


def check_fit_names(frames, unit="joint angles"):
    """Every frame (parsed frames of a solution.json, planar or spatial) has the fits of the first,
    named as :data:`FIT_METHODS`, each with as many ``unit`` in q (the same n links)."""
    links = None  # the number of links: the length of the first fit's q, the same in every fit
    names = list(frames[0].get("fits", {})) if frames else []
    for i, fr in enumerate(frames):
        got = list(fr.get("fits", {}))
        for name in got:
            if name not in FIT_METHODS:
                _fail(f"frames[{i}].fits", "fits named " + ", ".join(FIT_METHODS), _show(name))
        if sorted(got) != sorted(names):
            _fail(f"frames[{i}].fits", f"the fits of frames[0] ({', '.join(names) or 'none'})", ", ".join(got) or "none")
        for name, f in fr.get("fits", {}).items():
            where = _at(_at(f"frames[{i}]", "fits"), name)
            if links is None:
                links, first = len(f["q"]), where
            elif len(f["q"]) != links:
                _fail(_at(where, "q"), f"{links} {unit} (as in {first}.q)", _show(f["q"]))


def _piece_rules(p, path):
    from .modes import FAMILIES
    from .problem import LIMITS

    need = ("curvature",) if p["type"] == "arc" else ("family", "coeffs", "span", "start")
    for key in need:
        if key not in p:
            raise ValueError(f"{path}: missing key {key!r} (a{'n' if p['type'] == 'arc' else ''} {p['type']} piece)")
    if p["type"] == "modal":
        if p["family"] not in FAMILIES:
            _fail(_at(path, "family"), "one of " + ", ".join(repr(f) for f in FAMILIES), _show(p["family"]))
        size = {"paper": 1, "paper-pair": 2}.get(p["family"])
        if (size is not None and len(p["coeffs"]) != size) or len(p["coeffs"]) > LIMITS["count"]:
            want = f"{size} coefficients (the {p['family']} family)" if size else f"at most {LIMITS['count']} coefficients"
            _fail(_at(path, "coeffs"), want, _show(p["coeffs"]))
        if p["start"] + p["length"] > p["span"] * (1 + 1e-9) + 1e-300:
            _fail(_at(path, "length"), f"a window inside the span {_show(p['span'])} (start + length <= span)",
                  f"start + length = {_show(p['start'] + p['length'])}")


def _rate_rules(r, path):
    if ("end_jacobian" in r) != ("end_offset" in r):
        raise ValueError(f"{path}: missing key {'end_offset' if 'end_jacobian' in r else 'end_jacobian'!r} "
                         f"(end_jacobian and end_offset go together)")
    if "end_jacobian" in r:
        k = len(r["end_jacobian"])
        if not 1 <= k <= 3 or len(r["end_offset"]) != k:
            _fail(_at(path, "end_offset"), f"as many values as end_jacobian has rows ({k}, 1 to 3)",
                  _show(r["end_offset"]))


_KIND_OF_ROLE = {"base": "exterior", "between": "exterior", "tip": "exterior", "tunnel": "interior",
                 "connector": "interior", "approach": "exterior"}
_PHASES = PHASES  # the phases in their order (snakeopt.approach)
_VELOCITY = ("vx1", "vx2", "boundary_rates")


def _increasing(values, path):
    for i in range(1, len(values)):
        if values[i] < values[i - 1]:
            _fail(_at(path, i), f"a value >= {_show(values[i - 1])} (the values increase)", _show(values[i]))


def _frame_rules(fr, path):
    m = len(fr["s"])
    for key in ("x1", "x2", "theta", "kappa", "vx1", "vx2"):
        if key in fr and len(fr[key]) != m:
            _fail(_at(path, key), f"{m} values (as many as s)", _show(fr[key]))
    _increasing(fr["s"], _at(path, "s"))
    n = len(fr["kinds"])
    for key, size in (("bounds", n + 1), ("coefficients", n), ("roles", n), ("indices", n), ("boundary_rates", n + 1)):
        if key in fr and len(fr[key]) != size:
            _fail(_at(path, key), f"{size} values ({n} segments in kinds)", _show(fr[key]))
    b = fr["bounds"]  # normalized s_0 .. s_n (Frame.bounds): 0 to 1
    for i, want in ((0, 0), (len(b) - 1, 1)):
        if b[i] != want:
            _fail(_at(_at(path, "bounds"), i), f"{want} (boundaries run from 0 to 1)", _show(b[i]))
    _increasing(b, _at(path, "bounds"))
    for i, (kind, c) in enumerate(zip(fr["kinds"], fr["coefficients"])):
        if kind == "interior" and c:
            _fail(_at(_at(path, "coefficients"), i), "[] (an interior segment has no coefficients)", _show(c))
    roles = fr.get("roles")
    for i, role in enumerate(roles or ()):
        if role and _KIND_OF_ROLE[role] != fr["kinds"][i]:
            _fail(_at(_at(path, "roles"), i), f"a role of an {fr['kinds'][i]} segment", _show(role))
    present = [k for k in _VELOCITY if k in fr]
    if present and len(present) < len(_VELOCITY):
        missing = next(k for k in _VELOCITY if k not in fr)
        raise ValueError(f"{path}: missing key {missing!r} (vx1, vx2 and boundary_rates go together)")
    if "rates" in fr and "curve" not in fr:
        raise ValueError(f"{path}: missing key 'curve' (rates refer to its pieces)")
    pieces = fr["curve"]["pieces"] if "curve" in fr else ()
    if len(pieces) > MAX_PIECES:
        _fail(_at(_at(path, "curve"), "pieces"), f"at most {MAX_PIECES} pieces", _show(pieces))
    seen = set()
    for j, r in enumerate(fr.get("rates", ())):
        where = _at(_at(path, "rates"), j)
        if r["piece"] >= len(pieces) or pieces[r["piece"]]["type"] != "modal":
            _fail(_at(where, "piece"), f"the index of a modal piece of curve.pieces ({len(pieces)} pieces)",
                  _show(r["piece"]))
        if r["piece"] in seen:
            _fail(_at(where, "piece"), "a piece no other rate is for (one rate per solved segment)", _show(r["piece"]))
        seen.add(r["piece"])
        if roles is not None and r["role"] not in roles:
            _fail(_at(where, "role"), f"the role of a segment of the frame ({', '.join(map(repr, roles))})",
                  _show(r["role"]))
        count = len(pieces[r["piece"]]["coeffs"])
        if r["coeffs"] is not None and len(r["coeffs"]) != count:
            _fail(_at(where, "coeffs"), f"{count} rates (the piece's coefficients)", _show(r["coeffs"]))
        for i, row in enumerate(r.get("end_jacobian", ())):
            if len(row) != count:
                _fail(_at(_at(where, "end_jacobian"), i), f"{count} values (the piece's coefficients)", _show(row))
    cert = fr.get("certificate", {})
    for key in ("residual", "clearance"):  # copies of the certificate's values (Frame.to_dict)
        if fr[key] != cert.get(key):
            _fail(_at(path, key), f"the certificate's {key} ({_show(cert.get(key))})", _show(fr[key]))
    for j, a in enumerate(fr.get("active", ())):
        where = _at(_at(path, "active"), j)
        if a["segment"] >= n:
            _fail(_at(where, "segment"), f"a segment index < {n}", _show(a["segment"]))
        if roles is not None and roles[a["segment"]] != a["role"]:
            _fail(_at(where, "role"), f"the role of segment {a['segment']} ({roles[a['segment']]!r})", _show(a["role"]))


#: What a passing certificate holds (snakeopt.certify.certify_frame).
_CERT_KEYS = ("residual", "c1_jump", "interior_deviation", "clearance", "margin", "self_intersects", "max_kappa",
              "kappa_bound", "motion", "violations")


def _certificate_passes(cert, path):
    """A certificate ``certify_frame`` accepts: no violations, and its own numbers within the limits."""
    from .avoidance import CLEARANCE_TOL
    from .certify import TOLERANCES

    why = " (success is true)"
    for key in _CERT_KEYS:
        if key not in cert:
            raise ValueError(f"{path}: missing key {key!r}{why}")
    if cert["violations"]:
        _fail(_at(path, "violations"), "no violations" + why, _show(cert["violations"][0]))
    if cert["self_intersects"]:
        _fail(_at(path, "self_intersects"), "false" + why, "true")
    for key in ("residual", "c1_jump", "interior_deviation", "motion"):
        v = cert[key]
        if v is None or v > TOLERANCES[key]:
            _fail(_at(path, key), f"a number <= {TOLERANCES[key]:g}{why}", _show(v))
    if cert["margin"] is None:
        _fail(_at(path, "margin"), "a number" + why, "null")
    c, margin = cert["clearance"], cert["margin"]
    if c is None or c <= 0 or c < margin - CLEARANCE_TOL:  # certify_frame: a collision, or inside the margin
        _fail(_at(path, "clearance"), f"a clearance > 0 and >= the margin {margin:g}{why}", _show(c))


def _solution_rules(d, path):
    frames = d["frames"]
    for i in range(1, len(frames)):
        if frames[i]["index"] <= frames[i - 1]["index"]:
            _fail(f"frames[{i}].index", f"an index > {frames[i - 1]['index']} (indices increase)",
                  _show(frames[i]["index"]))
    if len(frames) > MAX_FRAMES:
        _fail("frames", f"at most {MAX_FRAMES} frames", _show(frames))
    phases = [_PHASES.index(fr.get("phase", "insert")) for fr in frames]
    for i in range(1, len(frames)):
        if phases[i] < phases[i - 1]:
            _fail(f"frames[{i}].phase", f"a phase no earlier than {_PHASES[phases[i - 1]]!r} (approach, insert, "
                  f"return in this order)", _show(_PHASES[phases[i]]))
        if phases[i] == 2 and phases[i - 1] == 2:
            if not frames[i]["depth"] < frames[i - 1]["depth"]:
                _fail(f"frames[{i}].depth", f"a depth < {_show(frames[i - 1]['depth'])} (on the way back depths "
                      f"decrease)", _show(frames[i]["depth"]))
        elif phases[i] != 2 and not frames[i]["depth"] > frames[i - 1]["depth"]:
            _fail(f"frames[{i}].depth", f"a depth > {_show(frames[i - 1]['depth'])} (depths increase)",
                  _show(frames[i]["depth"]))

    way_in = sum(1 for p in phases if p != 2)
    for i in range(way_in):
        if frames[i]["depth"] < 0 and phases[i] != 0:
            _fail(f"frames[{i}].depth", "a depth >= 0 (only approach frames come before the entrance)",
                  _show(frames[i]["depth"]))
    for i in range(way_in, len(frames)):  # the way back is the way in reversed, the turning frame once
        src = 2 * way_in - 2 - i
        if src < 0 or frames[i]["depth"] != frames[src]["depth"]:
            _fail(f"frames[{i}].depth", f"the depth of frames[{src}] (the way back is the way in reversed)"
                  if src >= 0 else "no such frame (the way back is at most the way in reversed)",
                  _show(frames[i]["depth"]))
        a, b = frames[i], frames[src]
        for key in ("x1", "x2"):
            if a[key] != b[key]:
                _fail(f"frames[{i}].{key}", f"the samples of frames[{src}] (the way back is the way in reversed)",
                      "others")
        for key in ("vx1", "vx2"):
            if key in a and key in b and (len(a[key]) != len(b[key]) or any(u != -w for u, w in zip(a[key], b[key]))):
                _fail(f"frames[{i}].{key}", f"the velocities of frames[{src}] negated (on the way back the "
                      f"progress grows as the depth falls)", "others")
    L = d.get("length", 1.0)
    with_curve = [i for i, fr in enumerate(frames) if "curve" in fr]
    if with_curve and len(with_curve) < len(frames) or "definition" in d and len(with_curve) < len(frames):
        i = next(i for i, fr in enumerate(frames) if "curve" not in fr)
        raise ValueError(f"frames[{i}]: missing key 'curve' (every frame has one "
                         f"{'when the file has a definition' if 'definition' in d else 'when one has'})")
    for i in with_curve:
        pieces = frames[i]["curve"]["pieces"]
        try:
            total = math.fsum(p["length"] for p in pieces)
        except OverflowError:
            total = math.inf
        if abs(total - L) > 1e-9 * L:
            _fail(f"frames[{i}].curve.pieces", f"pieces as long as the manipulator ({_show(float(L))})",
                  f"{total!r} in all")
        for j, p in enumerate(pieces):
            if p["type"] == "modal" and p["span"] < 1e-9 * L:
                _fail(f"frames[{i}].curve.pieces[{j}].span", f"a span >= {1e-9 * L:g} (1e-9 of the length)",
                      _show(p["span"]))
    check_fit_names(frames)
    if d["success"]:
        if not frames:
            _fail("frames", "at least one frame (success is true)", "[]")
        for i, fr in enumerate(frames):
            if "certificate" not in fr:
                raise ValueError(f"frames[{i}]: missing key 'certificate' (success is true)")
            _certificate_passes(fr["certificate"], f"frames[{i}].certificate")


_NUMBER, _NUMBER_OR_NULL, _NONNEG = _Num(), _Num(null=True), _Num(lo=0)
_ARRAY = _List(_NUMBER)

_CERTIFICATE = _Obj({}, {key: _Num(lo=0, null=True) for key in ("residual", "c1_jump", "interior_deviation", "margin",
                                                                   "max_kappa", "kappa_bound", "motion")}
                    | {"clearance": _NUMBER_OR_NULL, "self_intersects": _Bool(), "violations": _List(_Str())},
                    extra=_Scalar())

_ACTIVE = _Obj({"segment": _Int(), "role": _Str(tuple(_KIND_OF_ROLE))},
               {"obstacles": _Int(), "curvature": _Int(), "max_multiplier": _Num(lo=0, null=True),
                "rounds": _Int(1), "clearance": _NUMBER_OR_NULL, "max_kappa": _Num(lo=0, null=True),
                "starts": _Int(1), "contacts": _List(_NUMBER)}, extra=_Scalar())

#: The largest magnitude of a number of a curve, a rate or a fit in solution.json: far beyond any plan
#: (a problem file's lengths are at most 1e6), small enough that velocities and fits stay finite.
MAX_MAGNITUDE = 1e12

_FIT = _Obj({"q": _List(_Num(-MAX_MAGNITUDE, MAX_MAGNITUDE), least=1), "G": _NONNEG, "max_error": _NONNEG,
             "clearance": _NUMBER_OR_NULL},
            {"joints": _List(_List(_Num(-MAX_MAGNITUDE, MAX_MAGNITUDE), size=2)), "seconds": _NONNEG, "iterations": _Int(),
             "max_eps": _NONNEG, "collides": _Bool(), "qdot": _List(_Num(-MAX_MAGNITUDE, MAX_MAGNITUDE))},
            rules=_fit_rules)

#: The most pieces a frame's curve may have: a base, every piece of the most tunnels a problem may
#: have (:data:`snakeopt.problem.LIMITS`), a connector or between segment per tunnel, a tip.
MAX_PIECES = 64 * (256 + 1) + 2

#: The most frames a solution may have: a problem's most steps (:data:`snakeopt.problem.LIMITS`), an
#: approach of at most twice as many, and the way back out as many again.
MAX_FRAMES = 6 * 5000

_BIG = _Num(-MAX_MAGNITUDE, MAX_MAGNITUDE)
_BIG_ARRAY = _List(_BIG)

_PIECE = _Obj({"type": _Str(("arc", "modal")), "length": _Num(0, MAX_MAGNITUDE)},
               {"curvature": _BIG, "family": _Str(), "coeffs": _List(_BIG, least=1),
                "span": _Num(0, MAX_MAGNITUDE, open=True), "start": _Num(0, MAX_MAGNITUDE)}, rules=_piece_rules)

_CURVE = _Obj({"origin": _List(_BIG, size=2), "heading": _BIG, "pieces": _List(_PIECE, least=1)})

_RATE = _Obj({"piece": _Int(), "role": _Str(("base", "between", "tip", "approach")), "coeffs": _Nullable(_BIG_ARRAY),
              "length": _BIG, "start": _BIG},
             {"end_jacobian": _List(_BIG_ARRAY), "end_offset": _BIG_ARRAY}, rules=_rate_rules)

_FRAME = _Obj({"index": _Int(), "depth": _NUMBER, "bounds": _List(_NUMBER, least=2),
               "kinds": _List(_Str(("exterior", "interior")), least=1), "coefficients": _List(_ARRAY),
               "s": _List(_Num(0, 1), least=1), "x1": _ARRAY, "x2": _ARRAY, "theta": _ARRAY, "kappa": _ARRAY,
               "residual": _NUMBER_OR_NULL, "clearance": _NUMBER_OR_NULL, "seconds": _NONNEG},
              {"roles": _List(_Str(tuple(_KIND_OF_ROLE) + ("",))), "indices": _List(_Int(lo=-1)), "iterations": _Int(),
               "curve": _CURVE, "rates": _List(_RATE),
               "certificate": _CERTIFICATE, "active": _List(_ACTIVE),
               "vx1": _ARRAY, "vx2": _ARRAY, "boundary_rates": _ARRAY, "fits": _Map(_FIT),
               "phase": _Str(_PHASES)}, rules=_frame_rules)

_LEG = _Obj({"kind": _Str(("tunnel", "connector")), "index": _Int(), "start": _NONNEG, "length": _NONNEG})

_SOLUTION = _Obj({"format": _Str((FORMAT,)), "problem": _Str(), "success": _Bool(), "message": _Str(),
                  "frames": _List(_FRAME)},
                 {"solver": _Str(), "seconds": _NONNEG, "length": _Num(lo=0, open=True), "legs": _List(_LEG),
                  "definition": _Obj({})},
                 rules=_solution_rules)

#: The documented keys of solution.json: key -> type (frames: per-frame keys; fits: per-method keys).
#: The full rules are the specs above, which :func:`check_solution_dict` walks.
SCHEMA = {
    "top": {k: v.pytype for k, v in _SOLUTION.required.items()},
    "frame": {k: v.pytype for k, v in _FRAME.required.items()},
    "velocity": {k: _FRAME.optional[k].pytype for k in _VELOCITY},
    "fit": {k: v.pytype for k, v in _FIT.required.items()},
}


def check_solution_dict(d) -> None:
    """Check a parsed ``solution.json`` value by value, trusting nothing.

    Types (a boolean is not a number), finite numbers, the lengths of each frame's arrays (s, x1,
    x2, theta, kappa and the velocities alike; bounds, kinds, coefficients and roles per segment),
    the fits (n angles q, n + 1 joints, n velocities qdot, the same n in every fit), increasing
    frame indices, and ``success``: true needs at least one frame and every frame's certificate
    passing (no violations, residuals and motion within :data:`snakeopt.certify.TOLERANCES`, no
    self-intersection, clearance above the margin). Unknown keys are ignored, except in
    certificates and ``active`` entries (kept by :meth:`Solution.from_dict`), where they must be
    JSON scalars.

    Parameters
    ----------
    d : object
        The value of a parsed ``solution.json``.

    Raises
    ------
    ValueError
        One line naming the key path, what was expected and what was found, e.g.
        ``frames[3].x1[7]: expected a finite number, found 'abc'``.
    """
    _SOLUTION.walk(d, "")

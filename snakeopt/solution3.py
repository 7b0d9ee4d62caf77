"""Spatial results: the frames of a spatial plan, frozen, and their ``solution.json`` (format
``snakeopt.solution3/1``), written and read back trusting nothing.

A spatial ``solution.json`` keeps the planar file's keys where they mean the same thing
(``format``, ``problem``, ``success``, ``message``, ``seconds``, ``length``, and per frame ``index``,
``depth``, ``phase``, ``bounds``, ``kinds``, ``roles``, ``indices``, ``coefficients``, ``s``, ``x1``,
``x2``, ``residual``, ``clearance``, ``seconds``, ``iterations``, ``certificate``, ``curve``) and adds
what space needs: per frame ``x3``, the frame vectors ``n1``, ``n2``, ``t`` (each a list of
[x1, x2, x3], one per sample), ``kappa1``, ``kappa2`` (curvatures about n1 and n2,
:mod:`snakeopt.curve3`), ``roll`` (the base segment's roll at the entrance,
:meth:`snakeopt.tunnel3.SpatialTunnel.body_kappa`), ``active`` (how many obstacle rows held at the
margin), and at the top ``dimension`` = 3, ``margin`` and ``max_curvature`` (what the certificates
were held to). ``coefficients`` of the base segment are kappa1's then kappa2's, and so are the
free tip's (role ``tip``, the third segment, past the tunnel's exit: its modal piece is the curve's
last). ``theta`` has no meaning in space and is absent. The README's "Spatial solution.json" table lists every key.

Reading (:meth:`SpatialSolution.from_json`) checks every value's type and range, the lengths of
every per-sample array, rebuilds each frame's curve from its ``curve`` table and requires the
samples to be that curve's (:data:`SAMPLE_TOL`), the base's and the tip's coefficients to be the curve's, and, when
``success`` is true, every certificate to pass at the file's own margin and curvature bound. The
curve is the source of truth; the samples are there for readers without snakeopt.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .curve3 import HelixPiece, ModalPiece3, SpatialCurve
from .modes import FAMILIES, mode_family
from .problem import LIMITS
from .solution import (MAX_FRAMES, MAX_MAGNITUDE, FitResult, _at, _Bool, _fail, _fit_dict, _Int, _List, _Map, _num,
                       _Num, _Obj, _read_source, _show, _Str, check_fit_names, write_atomic)

__all__ = ["SpatialFrame", "Certificate3", "SpatialSolution", "FORMAT3", "SAMPLES3", "SAMPLE_TOL", "RESIDUAL_TOL",
           "CLEARANCE_TOL3", "OFFSET_TOL", "KAPPA_RTOL", "MOTION_TOL"]

#: The format tag of a spatial solution.json.
FORMAT3 = "snakeopt.solution3/1"
#: Samples written per frame (evenly spaced in s, both ends included).
SAMPLES3 = 201
#: Largest difference allowed between a frame's samples and its curve when read back.
SAMPLE_TOL = 1e-9
#: Largest end-constraint error of a certified frame (position and tangent).
RESIDUAL_TOL = 1e-9
#: Certified clearance may fall short of the margin by this much.
CLEARANCE_TOL3 = 1e-9
#: Largest distance of a certified interior from the tunnel's centreline.
OFFSET_TOL = 1e-9
#: A certified |kappa| may exceed the bound by this fraction of it.
KAPPA_RTOL = 1e-6
#: Largest motion (material-point displacement per unit depth) of a certified frame: the planar
#: certificate's (:data:`snakeopt.certify.TOLERANCES`).
MOTION_TOL = 10.0
#: Most pieces of a frame's curve: the base segment, the most tunnels' most pieces, a connector or
#: between segment between each two, and the free tip.
MAX_PIECES3 = LIMITS["tunnels"] * (LIMITS["pieces"] + 1) + 1
#: Most segments of a frame: the base, each tunnel and a connector or between segment between two,
#: the tip.
MAX_SEGMENTS3 = 2 * LIMITS["tunnels"] + 1
#: Most samples of a frame (a written file has SAMPLES3).
MAX_SAMPLES3 = 4097
#: Most modes a base segment may have per bending direction (the problem files' limit).
MAX_COUNT3 = 40
#: A base segment read back may turn at most this much (|kappa| x length, radians): 4096 Magnus panels.
MAX_TURN3 = 4096 * 0.05
#: The span of a modal piece is at least this fraction of the arm's length.
MIN_SPAN = 1e-9
#: Magnus panels and pieces all the frames of a file may need when read (about 8 s of rebuilding).
MAX_WORK3 = 1_000_000


@dataclass(frozen=True)
class Certificate3:
    """The checks of one spatial frame (each a number; ``failures`` names those beyond tolerance).

    Attributes
    ----------
    residual : float
        The base segment's end position and tangent against the entrance's.
    interior_offset : float
        The interior's largest distance from the tunnel's centreline.
    clearance : float
        The backbone's certified distance from the obstacles (inf without obstacles).
    wall_clearance : float
        The backbone's certified distance from the tube's wall.
    max_kappa : float
        The largest |kappa| sampled.
    motion : float
        The largest displacement of a material point since the previous frame per unit depth (0
        for a first frame).
    self_clearance : float
        Half the certified smallest distance between two backbone points pi / K or more apart in
        arc length (K the curvature bound; :func:`snakeopt.certify.certify3`): the arm's body, a
        tube of radius margin, is free of itself when it is at least the margin. inf when no two
        points are that far apart; nan for a certificate read from a file written before the check
        (its key absent).
    """

    residual: float
    interior_offset: float
    clearance: float
    wall_clearance: float
    max_kappa: float
    failures: tuple = ()
    motion: float = 0.0
    self_clearance: float = math.inf

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class SpatialFrame:
    """One frame: the depth, the base segment's coefficients and roll, the whole backbone.

    Attributes
    ----------
    coeffs1, coeffs2 : ndarray, shape (count,)
        The base segment's modal coefficients of kappa1 and kappa2.
    roll : float
        The roll psi at the entrance: R_base(l) = R_tunnel(0) Rz(psi).
    curve : SpatialCurve
        Base segment, the interior's pieces, then the free tip's (past the exit), s in [0, L].
    iterations, active : int
        IPOPT iterations, and obstacle rows held at the margin, of the exterior NLPs (the base's
        and the tip's together).
    settled : bool
        The exterior's contacts settled within its rounds (False: certified clear, its optimality
        not settled to :data:`snakeopt.exterior3.SETTLED_RTOL`).
    tip_coeffs1, tip_coeffs2 : ndarray, shape (count,), or None
        The free tip's modal coefficients past the last exit (None before it); the curve's
        last piece.
    between_coeffs1, between_coeffs2 : tuple of ndarray, each shape (count,)
        The modal coefficients of each ``between`` segment (a connector the tip has passed, two
        tunnels apart), in path order; empty with one tunnel.
    fits : dict of str to FitResult
        The discrete arm's fits (:func:`snakeopt.fitting3.fit_solution3`): the planar record with q
        shape (n, 2) (alpha, beta per joint), joints shape (n + 1, 3), qdot shape (n, 2); empty
        until fitted.
    velocity : ndarray, shape (SAMPLES3, 3), or None
        dx/dd of the material points at the written samples (s = linspace(0, 1, SAMPLES3) x L), per
        unit depth (:func:`snakeopt.velocity3.add_velocities3`); None until computed.
    """

    depth: float
    coeffs1: np.ndarray
    coeffs2: np.ndarray
    roll: float
    curve: SpatialCurve = field(repr=False)
    iterations: int = 0
    active: int = 0
    seconds: float = 0.0
    certificate: Certificate3 | None = None
    settled: bool = True
    tip_coeffs1: np.ndarray | None = None
    tip_coeffs2: np.ndarray | None = None
    between_coeffs1: tuple = ()
    between_coeffs2: tuple = ()
    fits: dict = field(default_factory=dict)
    velocity: np.ndarray | None = field(default=None, repr=False)

    @property
    def has_tip(self) -> bool:
        """Whether the frame has a free tip past the tunnel's exit."""
        return self.tip_coeffs1 is not None


@dataclass(frozen=True)
class SpatialSolution:
    """A spatial plan: its frames and what their certificates were held to.

    Attributes
    ----------
    problem : str
        The problem's name.
    frames : tuple of SpatialFrame
    length : float
        The arm's length L (s in solution.json is arc length / L).
    margin, max_curvature : float
        The clearance and curvature bound of the problem.
    legs : tuple of (kind, index, start, length)
        With several tunnels, the tip's path (:func:`snakeopt.planner3.spatial_path`): each tunnel
        and connector in order, its kind (``"tunnel"`` or ``"connector"``), index, path position
        and length, which set each frame's segments (eq 10, :func:`snakeopt.path.layout`); empty
        with one tunnel (the frames' segments are then the base, the tunnel and the tip).
    """

    problem: str
    frames: tuple
    length: float
    margin: float
    max_curvature: float
    success: bool = True
    message: str = ""
    seconds: float = 0.0
    legs: tuple = ()

    @property
    def min_clearance(self) -> float:
        return min((f.certificate.clearance for f in self.frames if f.certificate), default=math.nan)

    @property
    def max_residual(self) -> float:
        return max((f.certificate.residual for f in self.frames if f.certificate), default=math.nan)

    def with_frames(self, frames) -> "SpatialSolution":
        """The same solution with ``frames`` (velocities or fits added)."""
        return replace(self, frames=tuple(frames))

    def samples(self, k, count=SAMPLES3):
        """Frame k sampled evenly: (s / L shape (m,), R shape (m, 3, 3), x shape (m, 3))."""
        s = np.linspace(0.0, 1.0, count)
        R, x = self.frames[k].curve.pose(s * self.length)
        return s, R, x

    def to_dict(self) -> dict:
        frames = []
        for k, f in enumerate(self.frames):
            s, R, x = self.samples(k)
            kap = f.curve.kappa(s * self.length)
            L, l = self.length, self.length - f.depth
            interior = f.depth > 0
            c = f.certificate
            tip = [[*map(float, f.tip_coeffs1), *map(float, f.tip_coeffs2)]] if f.has_tip else []
            segments = _segments(f, L, self.legs) if self.legs else {
                "bounds": [0.0, l / L] + ([(L - f.curve.pieces[-1].length) / L] if f.has_tip else []) + [1.0]
                if interior else [0.0, 1.0],
                **_layout(f.depth, f.has_tip),
                "coefficients": [[*map(float, f.coeffs1), *map(float, f.coeffs2)]] + ([[]] if interior else []) + tip}
            frames.append({
                "index": k, "depth": float(f.depth), "phase": "insert",
                **segments,
                "roll": float(f.roll),
                "s": s.tolist(), "x1": x[:, 0].tolist(), "x2": x[:, 1].tolist(), "x3": x[:, 2].tolist(),
                "n1": R[:, :, 0].tolist(), "n2": R[:, :, 1].tolist(), "t": R[:, :, 2].tolist(),
                "kappa1": kap[:, 0].tolist(), "kappa2": kap[:, 1].tolist(),
                "residual": None if c is None else _num(c.residual),
                "clearance": None if c is None else _num(c.clearance),
                "seconds": float(f.seconds), "iterations": int(f.iterations), "active": int(f.active),
                "settled": bool(f.settled),
                "certificate": {} if c is None else {
                    **{key: _num(getattr(c, key)) for key in _CERT_NUMBERS}, "failures": list(c.failures),
                    **({} if math.isnan(c.self_clearance) else {"self_clearance": _num(c.self_clearance)})},
                "curve": _curve_dict(f.curve),
                **({"fits": {name: _fit_dict(r) for name, r in f.fits.items()}} if f.fits else {}),
                **({} if f.velocity is None else {f"vx{i + 1}": np.asarray(f.velocity)[:, i].tolist() for i in range(3)}),
            })
        out = {"format": FORMAT3, "dimension": 3, "problem": self.problem, "success": bool(self.success),
               "message": self.message, "seconds": float(self.seconds), "length": float(self.length),
               "margin": float(self.margin), "max_curvature": float(self.max_curvature), "frames": frames}
        if self.legs:
            out["legs"] = [{"kind": g[0], "index": int(g[1]), "start": float(g[2]), "length": float(g[3])}
                           for g in self.legs]
        return out

    def to_json(self, path):
        """Write ``solution.json`` atomically (a temporary file renamed into place)."""
        write_atomic(path, json.dumps(self.to_dict(), indent=1, allow_nan=False))

    @classmethod
    def from_dict(cls, d) -> "SpatialSolution":
        """Rebuild a spatial solution from its parsed ``solution.json``, checking every value.

        Raises
        ------
        ValueError
            One line naming the key path, what was expected and what was found.
        """
        if isinstance(d, dict) and "format" in d:  # a planar file: say so before its keys are missed
            _format(d["format"], "format")
        _SOLUTION3.walk(d, "")
        L = float(d["length"])
        legs = tuple((g["kind"], g["index"], g["start"], g["length"]) for g in d.get("legs", ()))
        frames, kmax, budget = [], [], [MAX_WORK3]
        for k, fr in enumerate(d["frames"]):
            path = f"frames[{k}]"
            if legs:
                types, owners = _check_segments(fr, L, legs, path)
            else:
                _check_layout(fr, L, path)
                types = owners = None
            for key in ("residual", "clearance"):  # the frame's copies of the certificate's numbers
                c = fr["certificate"]
                if c and fr[key] != c.get(key):
                    _fail(_at(path, key), f"the certificate's {key} ({_show(c.get(key))})", _show(fr[key]))
            curve = _curve_from_dict(fr["curve"], _at(path, "curve"), L, budget, fr["roles"][-1:] == ["tip"], types)
            kmax.append(_check_samples(fr, curve, L, path))
            c = fr["certificate"]
            cert = None
            if c:
                cert = Certificate3(**{key: _inf(c[key]) for key in _CERT_NUMBERS}, failures=tuple(c["failures"]),
                                    self_clearance=_inf(c["self_clearance"]) if "self_clearance" in c else math.nan)
            base, end = curve.pieces[0], curve.pieces[-1] if fr["roles"][-1:] == ["tip"] else None
            between = [curve.pieces[owners[i]] for i, r in enumerate(fr["roles"]) if r == "between"] if owners else []
            frames.append(SpatialFrame(float(fr["depth"]), np.array(base.coeffs1), np.array(base.coeffs2),
                                       float(fr["roll"]), curve, fr["iterations"], fr["active"],
                                       float(fr["seconds"]), cert, bool(fr["settled"]),
                                       None if end is None else np.array(end.coeffs1),
                                       None if end is None else np.array(end.coeffs2),
                                       tuple(np.array(p.coeffs1) for p in between),
                                       tuple(np.array(p.coeffs2) for p in between)))
        check_fit_names(d["frames"], "angle pairs")
        for k, fr in enumerate(d["frames"]):
            if "fits" in fr:
                frames[k] = replace(frames[k], fits={name: _fit_from_dict(f) for name, f in fr["fits"].items()})
            if _check_velocity(fr, f"frames[{k}]"):
                frames[k] = replace(frames[k], velocity=np.column_stack([fr["vx1"], fr["vx2"], fr["vx3"]]).astype(float))
        sol = cls(d["problem"], tuple(frames), L, float(d["margin"]), float(d["max_curvature"]), bool(d["success"]),
                  d["message"], float(d["seconds"]), legs)
        if sol.success:
            _check_success(sol, kmax)
        return sol

    @classmethod
    def from_json(cls, source) -> "SpatialSolution":
        """Read a spatial ``solution.json`` (a path, JSON text or bytes, as
        :meth:`snakeopt.solution.Solution.from_json`), trusting nothing in it.

        Raises
        ------
        ValueError
            One line; messages about a file start with its path.
        """
        data, where = _read_source(source)
        prefix = f"{where}: " if where else ""
        try:
            d = json.loads(data)
        except RecursionError:
            raise ValueError(f"{prefix}invalid JSON: nested too deeply") from None
        except ValueError as exc:
            raise ValueError(f"{prefix}invalid JSON: {exc}") from None
        try:
            return cls.from_dict(d)
        except ValueError as exc:
            raise ValueError(f"{prefix}{exc}") from None


def _inf(v):
    return math.inf if v is None else float(v)


def _piece_dict(p) -> dict:
    if isinstance(p, HelixPiece):
        return {"type": "helix", "length": float(p.length), "curvature": float(p.curvature),
                "torsion": float(p.torsion), "direction": float(p.direction)}
    return {"type": "modal", "family": p.family.name, "coeffs1": list(p.coeffs1), "coeffs2": list(p.coeffs2),
            "span": float(p.span), "start": float(p.start), "length": float(p.length)}


def _curve_dict(curve: SpatialCurve) -> dict:
    return {"origin": curve.origin.tolist(), "frame": curve.frame.tolist(),
            "pieces": [_piece_dict(p) for p in curve.pieces]}


def _curve_from_dict(d, path, L, budget, tip=False, types=None) -> SpatialCurve:
    """The frame's curve from its table, each piece checked before anything is built: a modal
    base first, helices after (and with ``tip`` a modal tip last; or the piece types ``types``
    of :func:`_check_segments`), finite curvature of at most
    MAX_TURN3 radians over each modal piece (so at most MAX_TURN3 / PANEL_TURN Magnus panels), and
    the file's ``budget`` (a one-item list: panels and pieces left) not overdrawn."""
    pieces = []
    last = len(d["pieces"]) - 1
    for i, p in enumerate(d["pieces"]):
        at = _at(_at(path, "pieces"), i)
        # (the types of _check_segments are the pieces' own: checked there)
        want = types[i] if types is not None else "modal" if i == 0 or (tip and i == last) else "helix"
        if p["type"] != want:
            _fail(_at(at, "type"), f"{want!r} (the base segment, the first piece, is modal; the interior's pieces "
                  f"are helices" + ("; the free tip, the last, is modal)" if tip else ")"), _show(p["type"]))
        if want == "helix":
            for key in ("curvature", "torsion", "direction"):
                if key not in p:
                    raise ValueError(f"{at}: missing key {key!r}")
            pieces.append(HelixPiece(float(p["length"]), float(p["curvature"]), float(p["torsion"]),
                                     float(p["direction"])))
            continue
        for key in ("family", "coeffs1", "coeffs2", "span", "start"):
            if key not in p:
                raise ValueError(f"{at}: missing key {key!r}")
        n = len(p["coeffs1"])
        if not 1 <= n <= MAX_COUNT3:
            _fail(_at(at, "coeffs1"), f"a list of 1 to {MAX_COUNT3}", _show(p["coeffs1"]))
        if len(p["coeffs2"]) != n:
            _fail(_at(at, "coeffs2"), f"a list of {n} (as coeffs1)", _show(p["coeffs2"]))
        if p["family"] not in FAMILIES:
            _fail(_at(at, "family"), "one of " + ", ".join(repr(f) for f in FAMILIES), _show(p["family"]))
        if not p["span"] >= MIN_SPAN * L:
            _fail(_at(at, "span"), f"at least {MIN_SPAN:g} x the length", _show(p["span"]))
        if p["start"] + p["length"] > p["span"] * (1 + 1e-12):
            _fail(at, "start + length <= span", f"{p['start'] + p['length']!r} > {p['span']!r}")
        try:
            fam = mode_family(p["family"], n)
        except ValueError as exc:
            raise ValueError(f"{_at(at, 'family')}: {exc}") from None
        piece = ModalPiece3(fam, tuple(p["coeffs1"]), tuple(p["coeffs2"]), float(p["span"]), float(p["start"]),
                            float(p["length"]))
        with np.errstate(all="ignore"):
            k = np.hypot(*piece.kappa(np.linspace(0.0, piece.length, 257)).T)
        turn = float(np.max(k)) * piece.length
        if not turn <= MAX_TURN3:
            _fail(at, f"a modal segment turning at most {MAX_TURN3:g} radians (|kappa| x length)",
                  "not a finite number" if not math.isfinite(turn) else f"{turn:.4g}")
        pieces.append(piece)
        budget[0] -= piece.panels()
        if budget[0] < 0:
            _fail(path, f"curves of at most {MAX_WORK3} Magnus panels and pieces in all the frames (the reading's "
                  f"budget)", "more")
    budget[0] -= len(d["pieces"])  # building the curve: its pieces' end poses
    if budget[0] < 0:
        _fail(path, f"curves of at most {MAX_WORK3} Magnus panels and pieces in all the frames (the reading's "
              f"budget)", "more")
    R0 = np.asarray(d["frame"], dtype=float)
    if not np.allclose(R0.T @ R0, np.eye(3), rtol=0, atol=1e-12) or np.linalg.det(R0) < 0:
        _fail(_at(path, "frame"), "a rotation (orthonormal, right-handed columns n1, n2, t, to 1e-12)",
              "another matrix")
    return SpatialCurve(tuple(pieces), np.asarray(d["origin"], dtype=float), R0)


_PER_SAMPLE = ("x1", "x2", "x3", "kappa1", "kappa2", "n1", "n2", "t")
#: The certificate's numbers, in solution.json and in :class:`Certificate3` alike.
_CERT_NUMBERS = ("residual", "interior_offset", "clearance", "wall_clearance", "max_kappa", "motion")


def _layout(depth, tip=False) -> dict:
    """A frame's segments: the base, then the tunnel's interior where the depth is positive, then
    the free tip where it is past the exit."""
    n = 3 if tip else 2 if depth > 0 else 1
    return {"kinds": ["exterior", "interior", "exterior"][:n], "roles": ["base", "tunnel", "tip"][:n],
            "indices": [-1, 0, -1][:n]}


def _check_arrays(fr, path):
    """Every per-sample array as long as ``s``, and ``s`` increasing."""
    m = len(fr["s"])
    for key in _PER_SAMPLE:
        if len(fr[key]) != m:
            _fail(_at(path, key), f"a list of {m} (one per sample, as s)", _show(fr[key]))
    if any(y <= x for x, y in zip(fr["s"], fr["s"][1:])):
        _fail(_at(path, "s"), "increasing values", "a value not above the one before")


def _check_layout(fr, L, path):
    """Before any curve is built: the arrays' lengths, the segments (base, then the tunnel where
    the depth is positive, then the free tip where the lists have three entries) against the
    bounds, the depth and the curve table's pieces."""
    _check_arrays(fr, path)
    interior = fr["depth"] > 0
    tip = interior and any(len(fr[key]) == 3 for key in ("kinds", "roles", "indices"))
    segments = _layout(fr["depth"], tip)
    n = len(segments["kinds"])
    for key, want in segments.items():
        if fr[key] != want:
            other = f", or {_layout(fr['depth'], True)[key]} with a free tip" if interior and not tip else ""
            _fail(_at(path, key), f"{want} (depth {fr['depth']!r}){other}", _show(fr[key]))
    pieces = fr["curve"]["pieces"]
    if interior != (len(pieces) > 1) or (tip and (len(pieces) < 3 or pieces[-1].get("type") != "modal")):
        _fail(_at(_at(path, "curve"), "pieces"), "the base, the interior's pieces and the modal tip" if tip else
              "the base and the interior's pieces" if interior else "the base alone (depth 0)", _show(pieces))
    if len(fr["coefficients"]) != n or (interior and fr["coefficients"][1] != []):
        _fail(_at(path, "coefficients"), "the base's coefficients" + (", then [] for the interior" if interior else "")
              + (", then the tip's" if tip else ""), _show(fr["coefficients"]))
    b = fr["bounds"]
    if len(b) != n + 1 or b[0] != 0.0 or b[-1] != 1.0 or any(y <= x for x, y in zip(b, b[1:])):
        _fail(_at(path, "bounds"), f"{n + 1} increasing values from 0 to 1", _show(b))
    total = sum(p["length"] for p in pieces)
    if abs(total - L) > 1e-12 * max(1.0, L):
        _fail(_at(path, "curve"), f"pieces of total length {L!r} (the solution's length)", repr(total))
    base = pieces[0]
    if abs(b[1] * L - base["length"]) > 1e-12 * max(1.0, L) or abs(L - base["length"] - fr["depth"]) > 1e-12 * max(1.0, L):
        _fail(_at(path, "bounds"), f"the base segment's end at (length - depth) / length = "
              f"{(L - fr['depth']) / L!r} (its curve's base is {base['length']!r} long)", _show(b[1]))
    if base.get("type") == "modal" and fr["coefficients"][0] != [*base.get("coeffs1", []), *base.get("coeffs2", [])]:
        _fail(_at(_at(path, "coefficients"), 0), "the base piece's coeffs1 then coeffs2", "other values")
    if tip:
        end = pieces[-1]
        if abs(b[2] * L - (L - end["length"])) > 1e-12 * max(1.0, L):
            _fail(_at(path, "bounds"), f"the tip's start at (length - tip length) / length = "
                  f"{(L - end['length']) / L!r} (its curve's tip is {end['length']!r} long)", _show(b[2]))
        if fr["coefficients"][2] != [*end.get("coeffs1", []), *end.get("coeffs2", [])]:
            _fail(_at(_at(path, "coefficients"), 2), "the tip piece's coeffs1 then coeffs2", "other values")


def _legs(legs):
    """:class:`snakeopt.path.Leg` stand-ins (kind, index, start and length) for the layout."""
    from .path import Leg

    return tuple(Leg(k, int(i), float(a), float(n), (), None, None) for k, i, a, n in legs)


def _segments(frame, L, legs) -> dict:
    """A frame's segments on a path of several tunnels (eq 10, :func:`snakeopt.path.layout`): the
    bounds, kinds, roles, indices and coefficients (the base's, each between segment's in order,
    the tip's; [] for an interior)."""
    from .path import layout

    segs = layout(L, _legs(legs), frame.depth)
    betweens = iter(zip(frame.between_coeffs1, frame.between_coeffs2))
    coeffs = []
    for role, kind, *_ in segs:
        pair = ((frame.coeffs1, frame.coeffs2) if role == "base" else next(betweens) if role == "between" else
                (frame.tip_coeffs1, frame.tip_coeffs2) if role == "tip" else None)
        coeffs.append([] if pair is None else [*map(float, pair[0]), *map(float, pair[1])])
    return {**_segment_lists(segs, L), "coefficients": coeffs}


def _segment_lists(segs, L) -> dict:
    """solution.json's bounds, kinds, roles and indices of :func:`snakeopt.path.layout`'s segments."""
    return {"bounds": [g[2] / L for g in segs] + [1.0], "kinds": [g[1] for g in segs], "roles": [g[0] for g in segs],
            "indices": [-1 if g[4] is None else g[4].index for g in segs]}


def _check_legs(legs):
    """The tip's path of a file with several tunnels: tunnels and connectors alternating from tunnel
    0 to the last tunnel, each index its own, each leg starting where the one before ends."""
    for i, (kind, index, start, length) in enumerate(legs):
        at = f"legs[{i}]"
        want = ("tunnel" if i % 2 == 0 else "connector", i // 2)
        if (kind, index) != want:
            _fail(at, f"kind {want[0]!r} with index {want[1]} (tunnels and connectors alternate from tunnel 0)",
                  f"kind {kind!r} with index {index}")
        if not length > 0:
            _fail(_at(at, "length"), "a length above 0", _show(length))
        begin = legs[i - 1][2] + legs[i - 1][3] if i else 0.0
        if abs(start - begin) > 1e-12 * max(1.0, begin):
            _fail(_at(at, "start"), f"{begin!r} (where the leg before ends)", _show(start))
    if len(legs) % 2 == 0:
        _fail("legs", "a path that ends with a tunnel", f"{len(legs)} legs")


def _check_segments(fr, L, legs, path):
    """Before any curve is built, on a path of several tunnels: the arrays' lengths, the segments
    against eq 10's at the frame's depth (:func:`snakeopt.path.layout`), their bounds, coefficients
    and pieces (each exterior segment and connector one modal piece as long as the segment, each
    tunnel's interior helices). Returns (the type of each piece, the first piece of each segment)."""
    from .path import layout

    _check_arrays(fr, path)
    depth = fr["depth"]
    if not depth < L:
        _fail(_at(path, "depth"), f"a depth below the length {L!r} (a base segment)", _show(depth))
    segs = layout(L, _legs(legs), depth)
    want = _segment_lists(segs, L)
    for key in ("kinds", "roles", "indices"):
        if fr[key] != want[key]:
            _fail(_at(path, key), f"{want[key]} (depth {depth!r} on the file's legs)", _show(fr[key]))
    n, tol = len(segs), 1e-12 * max(1.0, L)
    b = fr["bounds"]
    if len(b) != n + 1 or any(abs(x - y) > 1e-12 for x, y in zip(b, want["bounds"])):
        _fail(_at(path, "bounds"), f"{want['bounds']} (the segments' ends over the length)", _show(b))
    if len(fr["coefficients"]) != n:
        _fail(_at(path, "coefficients"), f"a list of {n} (one per segment)", _show(fr["coefficients"]))
    pieces, types, owners, j = fr["curve"]["pieces"], [], [], 0
    for i, (role, kind, s0, s1, _) in enumerate(segs):
        at = _at(_at(path, "curve"), "pieces")
        owners.append(j)
        if role == "tunnel":
            got = 0.0
            while (j < len(pieces) and pieces[j]["type"] == "helix"
                   and got + pieces[j]["length"] <= (s1 - s0) + tol):
                got += pieces[j]["length"]
                types.append("helix")
                j += 1
            if abs(got - (s1 - s0)) > tol:
                _fail(at, f"helices {s1 - s0!r} long in all for segment {i} (the interior of tunnel "
                      f"{fr['indices'][i]})", _show(pieces))
        else:
            if j >= len(pieces) or abs(pieces[j]["length"] - (s1 - s0)) > tol:
                _fail(_at(at, j), f"a modal piece {s1 - s0!r} long (segment {i}, {role})",
                      _show(pieces[j] if j < len(pieces) else None))
            types.append("modal")
            p = pieces[j]
            if p.get("type") != "modal":
                _fail(_at(_at(at, j), "type"), "'modal' (each exterior segment and connector is one modal piece, a "
                      "tunnel's interior helices)", _show(p.get("type")))
            span = s1 - s0 if role != "connector" else legs[fr["indices"][i] * 2 + 1][3]
            if abs(p.get("span", -1.0) - span) > tol or p.get("start") != 0.0:
                _fail(_at(at, j), f"a modal piece of span {span!r} from start 0 (segment {i}, {role}: "
                      + ("the connector's length)" if role == "connector" else "its own length)"),
                      f"span {_show(p.get('span'))}, start {_show(p.get('start'))}")
            c = fr["coefficients"][i]
            if kind == "exterior" and c != [*p.get("coeffs1", []), *p.get("coeffs2", [])]:
                _fail(_at(_at(path, "coefficients"), i), f"the {role} piece's coeffs1 then coeffs2", "other values")
            if kind == "interior" and c != []:
                _fail(_at(_at(path, "coefficients"), i), "[] (a connector the tip is on has no coefficients)",
                      _show(c))
            j += 1
    if j != len(pieces):
        _fail(_at(_at(path, "curve"), "pieces"), f"{j} pieces (the segments')", f"{len(pieces)}")
    return types, owners


def _check_samples(fr, curve, L, path):
    """The frame's samples are its curve's (SAMPLE_TOL); returns the largest sampled |kappa|."""
    s = np.asarray(fr["s"], dtype=float)
    R, x = curve.pose(s * L)
    kap = curve.kappa(s * L)
    checks = [("x1", x[:, 0]), ("x2", x[:, 1]), ("x3", x[:, 2]), ("n1", R[:, :, 0]), ("n2", R[:, :, 1]),
              ("t", R[:, :, 2]), ("kappa1", kap[:, 0]), ("kappa2", kap[:, 1])]
    for key, want in checks:
        got = np.asarray(fr[key], dtype=float)
        off = float(np.max(np.abs(got - want)))
        if not off <= SAMPLE_TOL * max(1.0, float(np.max(np.abs(want), initial=0.0))):
            _fail(_at(path, key), f"the samples of the frame's curve (to {SAMPLE_TOL:g})", f"values {off:.3g} off")
    return float(np.max(np.hypot(kap[:, 0], kap[:, 1])))


def _check_success(sol: SpatialSolution, kmax):
    """success = true needs frames in increasing depth, each certified within the file's own
    bounds (its curve's sampled |kappa| too, ``kmax``), clear of obstacles (clearance > 0 even at
    margin 0), a first frame without motion."""
    if not sol.frames:
        _fail("success", "false for a solution without frames", "true")
    for k, f in enumerate(sol.frames):
        c, at = f.certificate, f"frames[{k}].certificate"
        if c is None:
            _fail(at, "the checks of a certified frame (success is true)", "an empty object")
        if k and not f.depth > sol.frames[k - 1].depth:
            _fail(f"frames[{k}].depth", f"a depth above the previous frame's {sol.frames[k - 1].depth!r} (success is "
                  f"true)", repr(f.depth))
        if not kmax[k] <= sol.max_curvature * (1 + KAPPA_RTOL):
            _fail(f"frames[{k}].curve", f"|kappa| <= max_curvature {sol.max_curvature!r} at the samples (success is "
                  f"true)", f"{kmax[k]!r}")
        if not (c.clearance > 0 and c.wall_clearance > 0):
            _fail(at, "clearances above 0 (success is true)", f"{min(c.clearance, c.wall_clearance)!r}")
        if k == 0 and c.motion != 0:
            _fail(f"{at}.motion", "0 for the first frame (success is true)", repr(c.motion))
        bad = [(c.failures, "no failures", _show(list(c.failures))) if c.failures else None,
               None if c.residual <= RESIDUAL_TOL else ("residual", f"<= {RESIDUAL_TOL:g}", repr(c.residual)),
               None if c.interior_offset <= OFFSET_TOL else ("interior_offset", f"<= {OFFSET_TOL:g}",
                                                             repr(c.interior_offset)),
               None if c.clearance >= sol.margin - CLEARANCE_TOL3 else
               ("clearance", f">= the margin {sol.margin!r}", repr(c.clearance)),
               None if c.wall_clearance >= sol.margin - CLEARANCE_TOL3 else
               ("wall_clearance", f">= the margin {sol.margin!r}", repr(c.wall_clearance)),
               None if c.max_kappa <= sol.max_curvature * (1 + KAPPA_RTOL) else
               ("max_kappa", f"<= max_curvature {sol.max_curvature!r}", repr(c.max_kappa)),
               None if c.motion <= MOTION_TOL else ("motion", f"<= {MOTION_TOL:g}", repr(c.motion)),
               None if not c.self_clearance < sol.margin - CLEARANCE_TOL3 else
               ("self_clearance", f">= the margin {sol.margin!r}", repr(c.self_clearance))]
        for b in bad:
            if b is not None:
                key = "failures" if isinstance(b[0], tuple) else b[0]
                _fail(f"{at}.{key}", b[1] + " (success is true)", b[2])


_BIG = _Num(-MAX_MAGNITUDE, MAX_MAGNITUDE)
_NONNEG = _Num(0, MAX_MAGNITUDE)
_VEC3 = _List(_BIG, size=3)
_NULLNUM = _Num(0, MAX_MAGNITUDE, null=True)

class _Most(_List):
    """A list of at most ``most`` items (checked before its items are walked)."""

    def __init__(self, item, most, least=0):
        super().__init__(item, least=least)
        self.most = most

    def walk(self, v, path):
        if isinstance(v, list) and len(v) > self.most:
            _fail(path, f"a list of at most {self.most}", _show(v))
        super().walk(v, path)


_PIECE3 = _Obj({"type": _Str(("modal", "helix")), "length": _Num(0, MAX_MAGNITUDE)},
               {"curvature": _Num(0, MAX_MAGNITUDE), "torsion": _BIG, "direction": _Num(-1e6, 1e6),
                "family": _Str(), "coeffs1": _Most(_BIG, MAX_COUNT3), "coeffs2": _Most(_BIG, MAX_COUNT3),
                "span": _Num(0, MAX_MAGNITUDE, open=True), "start": _Num(0, MAX_MAGNITUDE)})


_CURVE3 = _Obj({"origin": _VEC3, "frame": _List(_VEC3, size=3), "pieces": _Most(_PIECE3, MAX_PIECES3, least=1)})

_CERT_KEYS3 = (*_CERT_NUMBERS, "failures")


def _cert_rules(c, path):
    """A certificate is empty (an uncertified frame) or has every check."""
    for key in _CERT_KEYS3:
        if c and key not in c:
            raise ValueError(f"{path}: missing key {key!r}")


_SIGNED = _Num(-MAX_MAGNITUDE, MAX_MAGNITUDE, null=True)
_CERT3 = _Obj({}, {"residual": _NULLNUM, "interior_offset": _NULLNUM, "clearance": _SIGNED, "wall_clearance": _SIGNED,
                   "max_kappa": _NULLNUM, "motion": _NULLNUM, "self_clearance": _NULLNUM,
                   "failures": _Most(_Str(), 16)}, rules=_cert_rules)

def _fit3_rules(f, path):
    # n links: joints P_0 .. P_n, a pair of angles (alpha, beta) per joint in q, qdot like q
    n = len(f["q"])
    if "joints" in f and len(f["joints"]) != n + 1:
        _fail(_at(path, "joints"), f"{n + 1} joints (P_0 .. P_n for the {n} angle pairs of q)", _show(f["joints"]))
    if "qdot" in f and len(f["qdot"]) != n:
        _fail(_at(path, "qdot"), f"{n} rate pairs (as many as the angle pairs of q)", _show(f["qdot"]))


_PAIR = _List(_BIG, size=2)
_FIT3 = _Obj({"q": _Most(_PAIR, LIMITS["links"], least=1), "joints": _Most(_VEC3, LIMITS["links"] + 1),
              "G": _NONNEG, "max_error": _NONNEG, "clearance": _SIGNED, "seconds": _NONNEG, "iterations": _Int(),
              "max_eps": _NONNEG, "collides": _Bool()},
             {"qdot": _Most(_PAIR, LIMITS["links"])}, rules=_fit3_rules)


def _check_velocity(fr, path) -> bool:
    """Whether the frame has velocities: all of vx1, vx2, vx3 or none, one per sample, and the samples
    the written ones (SAMPLES3 even values of s, where :meth:`SpatialSolution.to_dict` writes them)."""
    have = [key for key in ("vx1", "vx2", "vx3") if key in fr]
    if not have:
        return False
    for key in ("vx1", "vx2", "vx3"):
        if key not in fr:
            raise ValueError(f"{path}: missing key {key!r} (the velocity has three components: {', '.join(have)} given)")
    m = len(fr["s"])
    if m != SAMPLES3 or not np.allclose(fr["s"], np.linspace(0.0, 1.0, SAMPLES3), atol=1e-12, rtol=0):
        _fail(_at(path, "s"), f"the {SAMPLES3} even samples of s in [0, 1] (a frame with velocities)",
              f"{m} other values" if m != SAMPLES3 else "other values")
    for key in ("vx1", "vx2", "vx3"):
        if len(fr[key]) != m:
            _fail(_at(path, key), f"a list of {m} (one per sample, as s)", _show(fr[key]))
    return True


def _fit_from_dict(f) -> FitResult:
    return FitResult(q=np.array(f["q"], dtype=float).reshape(-1, 2), joints=np.array(f["joints"], dtype=float).reshape(-1, 3),
                     G=float(f["G"]), max_error=float(f["max_error"]), clearance=_inf(f["clearance"]),
                     seconds=float(f["seconds"]), iterations=int(f["iterations"]), max_eps=float(f["max_eps"]),
                     collides=bool(f["collides"]),
                     qdot=None if "qdot" not in f else np.array(f["qdot"], dtype=float).reshape(-1, 2))


_SAMPLES = _Most(_BIG, MAX_SAMPLES3)
_FRAME3 = _Obj({"index": _Int(), "depth": _Num(0, MAX_MAGNITUDE),
                "bounds": _Most(_Num(0, 1), MAX_SEGMENTS3 + 1, least=2),
                "kinds": _Most(_Str(("exterior", "interior")), MAX_SEGMENTS3, least=1),
                "roles": _Most(_Str(("base", "tunnel", "connector", "between", "tip")), MAX_SEGMENTS3),
                "indices": _Most(_Int(lo=-1), MAX_SEGMENTS3),
                "coefficients": _Most(_Most(_BIG, 2 * MAX_COUNT3), MAX_SEGMENTS3),
                "roll": _Num(-1e6, 1e6), "s": _Most(_Num(0, 1), MAX_SAMPLES3, least=2),
                "x1": _SAMPLES, "x2": _SAMPLES, "x3": _SAMPLES, "kappa1": _SAMPLES, "kappa2": _SAMPLES,
                "n1": _Most(_VEC3, MAX_SAMPLES3), "n2": _Most(_VEC3, MAX_SAMPLES3), "t": _Most(_VEC3, MAX_SAMPLES3),
                "residual": _NULLNUM, "clearance": _SIGNED,
                "seconds": _NONNEG, "iterations": _Int(), "active": _Int(), "settled": _Bool(), "certificate": _CERT3, "curve": _CURVE3},
               {"phase": _Str(("insert",)), "fits": _Map(_FIT3), "vx1": _SAMPLES, "vx2": _SAMPLES, "vx3": _SAMPLES})


def _solution3_rules(d, path):
    if d["dimension"] != 3:
        _fail("dimension", "3", _show(d["dimension"]))
    if "legs" in d:
        _check_legs([(g["kind"], g["index"], g["start"], g["length"]) for g in d["legs"]])
    for k, fr in enumerate(d["frames"]):
        if fr["index"] != k:
            _fail(f"frames[{k}].index", f"{k} (frames in order)", _show(fr["index"]))


def _format(v, path):
    if v == "snakeopt.solution/1":
        raise ValueError("format: a planar solution (snakeopt.solution/1): read it with "
                         "snakeopt.solution.Solution.from_json")
    _Str((FORMAT3,)).walk(v, path)


class _Format:
    pytype = str

    def walk(self, v, path):
        _format(v, path)


_LEG3 = _Obj({"kind": _Str(("tunnel", "connector")), "index": _Int(), "start": _NONNEG, "length": _NONNEG})

_SOLUTION3 = _Obj({"format": _Format(), "dimension": _Int(lo=3), "problem": _Str(), "success": _Bool(),
                   "message": _Str(), "seconds": _NONNEG, "length": _Num(0, MAX_MAGNITUDE, open=True),
                   "margin": _Num(0, MAX_MAGNITUDE), "max_curvature": _Num(0, MAX_MAGNITUDE, open=True),
                   "frames": _Most(_FRAME3, MAX_FRAMES)},
                  {"legs": _Most(_LEG3, MAX_SEGMENTS3 - 2, least=3)}, rules=_solution3_rules)

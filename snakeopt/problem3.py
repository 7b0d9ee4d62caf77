"""Spatial problem files: the planar TOML with 3-vectors (loading only loads).

A file is spatial when ``[base] position`` has three coordinates; a planar file (two) stays what it
was and :func:`snakeopt.problem.load_problem` refuses a spatial one in one line that points here.
The keys (README, "Spatial problem files"):

- ``[manipulator]`` ``length``, ``max_curvature``;
- ``[base]`` ``position`` [x1, x2, x3], ``direction`` (the tangent at s = 0), ``normal`` (n1 there;
  its part orthogonal to the direction);
- one or more ``[[tunnels]]``, in the order the tip passes them (between two the planner builds a
  connector, :func:`snakeopt.planner3.spatial_path`; every two tubes at least their half widths
  plus twice the clearance apart): ``entrance``, ``direction``, ``normal``, ``width`` and ``pieces``: ``{ line = L }``,
  ``{ arc = L, curvature = K, direction = PHI }``, ``{ helix = L, curvature = K, torsion = T,
  direction = PHI }`` (PHI the bending direction about the tangent from n1 toward n2, radians);
- ``[[obstacles]]``, each one of ``sphere = { center, radius }``, ``box = { center, half,
  rotation }`` (rotation a 3 x 3 matrix, optional), ``capsule = { a, b, radius }``, ``cylinder = { a,
  b, radius }``, ``prism = { polygon = [[x1, x2], ...], z = [z0, z1] }``, ``polyhedron = { points }``,
  ``mesh = { file }`` (an STL/OBJ/PLY/OFF file inside the problem file's folder);
- ``[exterior]`` ``modes`` (fourier or legendre), ``count`` (>= 3), ``clearance`` (default 0.2 x the
  narrowest width), ``planar`` (hold kappa2 at zero; the problem must lie in the base's (n2, t) plane);
- ``[schedule]`` ``steps``, ``depth`` = [start, end] (the tip's arc length past the first entrance,
  along the tunnels and the connectors; ``end`` may be ``"end"``, the last exit, as in a planar
  file); past the path's end the tip leaves the last exit as a free exterior segment;
- ``[goal]`` ``position`` [x1, x2, x3], ``weight`` (default 100, as in the plane): the free tip is
  pulled toward the goal by the penalty (weight / L^3) |x(L) - goal|^2 beside its bending energy
  (the planar tip's objective divided by L, so a planar file means what it meant); a goal needs a
  schedule that takes the tip past the exit.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import GeometryError, ProblemError
from .modes import FAMILIES, ModeFamily, mode_family
from .obstacle3 import Box, Capsule, Cylinder, Mesh, Polyhedron, Prism, Sphere, load_mesh
from .curve3 import lipschitz_minimum
from .problem import LIMITS, _label, _one_line, _read_file, _short, _typename, _Validator, _walk, base_dimension, parse_toml
from .tunnel3 import SpatialTunnel, arc, helix, line

__all__ = ["SpatialProblem", "load_spatial_problem", "parse_spatial_problem", "spatial_problem_from_dict", "is_spatial_file", "MAX_MESH_BYTES", "MAX_MESH_FACES",
           "MAX_POLYHEDRON_POINTS"]

#: Largest mesh file read (bytes) and most triangles all mesh obstacles of a problem may hold.
MAX_MESH_BYTES = 16 * 1024 * 1024
MAX_MESH_FACES = 200_000
#: Mesh formats read: single files without archives or side files (no materials or buffers fetched).
MESH_FORMATS = ("stl", "obj", "ply", "off")
#: Most points of a polyhedron's hull.
MAX_POLYHEDRON_POINTS = 4096


@dataclass(frozen=True)
class SpatialProblem:
    """A spatial insertion problem: an arm of ``length`` from the base frame through its tunnels.

    Attributes
    ----------
    base_point : ndarray, shape (3,)
    base_frame : ndarray, shape (3, 3)
        [n1 n2 t] at s = 0.
    tunnel : SpatialTunnel
        The first tunnel (``tunnels[0]``).
    obstacles : tuple
        :mod:`snakeopt.obstacle3` obstacles.
    family : ModeFamily
        The exterior segments' modes (the base's and the free tip's; both bending directions).
    margin : float
        Clearance the backbone keeps from obstacles and the tube's wall.
    depth : (float, float or None)
        First and last insertion depth; ``steps`` frames evenly between. A last depth of None
        (``"end"`` in a file) is the end of the tip's path, the last exit: the planner resolves it
        (:meth:`resolved`), since with several tunnels it needs the connectors.
    planar : bool
        The problem lies in the plane of the base frame's n2 and t (kappa2 held at zero).
    goal : ndarray, shape (3,), or None
        Where the free tip (depth past the tunnel's length) is pulled.
    goal_weight : float
        The goal's weight w: the tip's objective is its bending energy plus (w / L^3) |x(L) - goal|^2.
    tunnels : tuple of SpatialTunnel
        The tunnels in the order the tip passes them, the first ``tunnel`` (given empty: that one
        alone); between two, the planner builds a connector (:func:`snakeopt.planner3.spatial_path`).
    """

    length: float
    max_curvature: float
    base_point: np.ndarray
    base_frame: np.ndarray
    tunnel: SpatialTunnel
    obstacles: tuple
    family: ModeFamily
    margin: float
    steps: int
    depth: tuple
    planar: bool = False
    name: str = "spatial"
    goal: np.ndarray | None = None
    goal_weight: float = 100.0
    tunnels: tuple = ()

    def __post_init__(self):
        if not self.tunnels:
            object.__setattr__(self, "tunnels", (self.tunnel,))
        object.__setattr__(self, "tunnels", tuple(self.tunnels))
        if self.tunnels[0] is not self.tunnel:
            raise ValueError("SpatialProblem: tunnels[0] must be the tunnel")

    def depths(self, path_end=None):
        """The depth of every frame, shape (steps,); ``path_end`` (the tip's path's length) resolves
        a last depth of None."""
        return np.linspace(*self.resolved(path_end).depth, self.steps)

    def resolved(self, path_end) -> "SpatialProblem":
        """This problem with a last depth of None (``"end"``) replaced by ``path_end`` (itself when
        the last depth is set).

        Raises
        ------
        ValueError
            The last depth is None and ``path_end`` is None.
        """
        if self.depth[1] is not None:
            return self
        if path_end is None:
            raise ValueError('this schedule runs to "end", the end of the tip\'s path: give path_end '
                             "(snakeopt.path.path_end of snakeopt.planner3.spatial_path(problem))")
        return replace(self, depth=(self.depth[0], float(path_end)))


def schedule_rules(d0, d1, steps, length, chord, shown, exact=True):
    """What a schedule from depth ``d0`` to ``d1`` (written ``shown``) breaks, as two messages or
    None: (``schedule.depth``'s) start < end for more than one step, start = end for one; and
    (``schedule.depth[1]``'s) a base segment ``length - d1`` longer than the distance ``chord``
    from the base to the first entrance. ``exact`` False: ``d1`` is a lower bound of the last
    depth (the tunnels' length without the connectors), so only the base segment rule is decided."""
    order = None
    if (d1 < d0 and exact) or (steps > 1 and d1 == d0) or (steps == 1 and d1 != d0):
        order = f"expected start < end for {steps} steps (start = end for one), found [{d0:g}, {shown}]"
    short = None
    if length - d1 <= chord:
        short = (f"depth {shown} leaves a base segment of {'' if exact else 'at most '}{length - d1:.6g}, not longer "
                 f"than the distance {chord:.6g} from the base to the entrance")
    return order, short


def load_spatial_problem(path) -> SpatialProblem:
    """Load and validate a spatial problem file (see the module notes).

    Raises
    ------
    ProblemError
        One line naming the file, the key, what was expected and what was found.
    """
    if isinstance(path, (bytes, bytearray, memoryview)) or not isinstance(path, (str, os.PathLike)):
        raise ProblemError(f"load_spatial_problem expected a path (str or os.PathLike), found {_typename(path)}")
    p = os.fspath(path)
    if not isinstance(p, str):
        raise ProblemError(f"load_spatial_problem expected a path that is a str, found {_typename(p)}")
    if "\x00" in p:
        raise ProblemError("expected a path, found a str with a NUL character", path=_label(p))
    label = _label(p)
    text = _read_file(p, label)
    return parse_spatial_problem(text, label, folder=Path(p).resolve().parent)


def is_spatial_file(path) -> bool:
    """Whether ``path`` names a readable problem file whose ``[base] position`` has 3 coordinates.

    False for anything else (a planar file, a missing or malformed one: the planar loader then says
    what is wrong). Reads at most the problem files' byte limit and validates nothing.
    """
    if not isinstance(path, (str, os.PathLike)):
        return False
    p = os.fspath(path)
    if not isinstance(p, str) or "\x00" in p or "\n" in p or len(p) > 4096 or not os.path.isfile(p):
        return False
    try:
        return base_dimension(parse_toml(_read_file(p, _label(p)), _label(p))) == 3
    except ProblemError:
        return False


def parse_spatial_problem(text: str, source: str = "<string>", folder=None) -> SpatialProblem:
    """Parse and validate spatial problem-file text; mesh files are read from ``folder``."""
    return spatial_problem_from_dict(parse_toml(text, source), source, folder)


def spatial_problem_from_dict(data, source: str = "<dict>", folder=None) -> SpatialProblem:
    """Validate an already-parsed spatial problem table (the dict ``tomllib`` gives for a file);
    mesh files are read from ``folder``."""
    v = _SpatialValidator(source, folder)
    if not isinstance(data, dict):
        v.fail("", f"expected a table, found {_typename(data)}")
    _walk(data, v.fail)  # nesting, integers beyond 2**53, non-string keys: the planar loader's checks
    if base_dimension(data) == 2:
        v.fail("base.position", "a planar problem (base.position has 2 coordinates): load it with "
               "snakeopt.problem.load_problem")
    return v.problem3(data)


class _SpatialValidator(_Validator):
    def __init__(self, source, folder=None):
        super().__init__(source)
        self.folder = None if folder is None else Path(folder)
        self.faces_left = MAX_MESH_FACES

    def vector(self, v, key, unit=False):
        if not isinstance(v, list) or len(v) != 3:
            self.fail(key, f"expected an array of 3 numbers [x1, x2, x3], found {_short(v)}")
        x = np.array([self.number(c, f"{key}[{i}]") for i, c in enumerate(v)])
        if unit and not np.linalg.norm(x) > 1e-12:
            self.fail(key, f"expected a direction of length above 1e-12, found {x.tolist()}")
        return x

    def frame(self, t, key):
        """(point, direction, normal) of a table with position/entrance, direction and normal."""
        d = self.vector(t["direction"], f"{key}.direction", unit=True)
        n = self.vector(t.get("normal", [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 * np.linalg.norm(d) else [0.0, 1.0, 0.0]),
                        f"{key}.normal", unit=True)
        if np.linalg.norm(np.cross(d, n)) <= 1e-6 * np.linalg.norm(d) * np.linalg.norm(n):
            self.fail(f"{key}.normal", f"expected a normal not parallel to the direction {d.tolist()}, found {n.tolist()}")
        return d, n

    def problem3(self, d):
        top = ("name", "description", "manipulator", "base", "tunnels", "obstacles", "exterior", "schedule", "goal")
        self.table(d, "", top, required=("name", "manipulator", "base", "tunnels", "schedule"), path="")
        name = self.name(d["name"])
        self.string(d.get("description", ""), "description")
        m = self.table(d["manipulator"], "manipulator", ("length", "max_curvature"))
        length = self.number(m.get("length", 1.0), "manipulator.length", positive=True)
        kmax = self.number(m["max_curvature"], "manipulator.max_curvature", positive=True) \
            if "max_curvature" in m else math.inf
        b = self.table(d["base"], "base", ("position", "direction", "normal"), required=("position", "direction"))
        base = self.vector(b["position"], "base.position")
        bd, bn = self.frame(b, "base")
        from .tunnel3 import frame_from

        base_frame = frame_from(bd, bn)
        v = d["tunnels"]
        most = LIMITS["tunnels"]
        if not isinstance(v, list) or not 1 <= len(v) <= most:
            self.fail("tunnels", f"expected 1 to {most} [[tunnels]], found "
                      f"{len(v) if isinstance(v, list) else _typename(v)}")
        pieces = sum(len(t["pieces"]) for t in v if isinstance(t, dict) and isinstance(t.get("pieces"), list))
        if pieces > LIMITS["pieces"]:
            self.fail("tunnels", f"expected at most {LIMITS['pieces']} pieces in all the tunnels together, found {pieces}")
        tunnels = tuple(self.tunnel(t, f"tunnels[{i}]", kmax, length) for i, t in enumerate(v))
        tunnel = tunnels[0]
        if sum(t.length for t in tunnels) >= length:
            self.fail("tunnels", f"expected tunnels shorter than the manipulator ({length:g}) together, found "
                      f"{sum(t.length for t in tunnels):.6g}")
        obstacles = self.obstacles3(d.get("obstacles", []))
        e = self.table(d.get("exterior", {}), "exterior", ("modes", "count", "clearance", "planar"))
        # the paper's one or two modes cannot meet five end equations in space
        modes = self.string(e.get("modes", "fourier"), "exterior.modes",
                            choices=tuple(f for f in FAMILIES if f not in ("paper", "paper-pair")))
        count = self.integer(e.get("count", 6), "exterior.count", minimum=3, limit="count")
        narrow = min(t.width for t in tunnels)
        margin = self.number(e["clearance"], "exterior.clearance", positive=True) if "clearance" in e \
            else 0.2 * narrow
        if margin >= narrow / 2:
            self.fail("exterior.clearance", f"expected less than half the narrowest tunnel's width ({narrow / 2:g}), "
                      f"found {margin:g}")
        planar = self.boolean(e.get("planar", False), "exterior.planar")
        if planar:
            for i, t in enumerate(tunnels):
                self.in_plane(base, base_frame, t, i)
        self.apart(tunnels, margin)
        s = self.table(d["schedule"], "schedule", ("steps", "depth"), required=("steps", "depth"))
        steps = self.integer(s["steps"], "schedule.steps", minimum=1, limit="steps")
        dv = s["depth"]
        if not isinstance(dv, list) or len(dv) != 2:
            self.fail("schedule.depth", f"expected an array [start, end], found {_short(dv)}")
        d0 = self.number(dv[0], "schedule.depth[0]", nonneg=True)
        # "end": to the end of the tip's path (the last exit), a depth the planner finds (it needs
        # the connectors between tunnels), as in a planar file
        if isinstance(dv[1], str) and dv[1] != "end":
            self.fail("schedule.depth[1]", f'expected a number or "end", found str {_short(dv[1])}')
        to_end = dv[1] == "end"
        if to_end and steps < 2:
            self.fail("schedule.steps", 'expected at least 2 steps for a depth range to "end"')
        inside = sum(t.length for t in tunnels)  # the path's length without its connectors
        d1 = inside if to_end else self.number(dv[1], "schedule.depth[1]", nonneg=True)
        exact = not to_end or len(tunnels) == 1  # else the connectors add to d1 (the planner checks again)
        shown = f"{d1:g}" if not to_end else f'"end" ({"" if exact else "at least "}{d1:g})'
        chord = float(np.linalg.norm(tunnel.entrance - base))
        order, short = schedule_rules(d0, d1, steps, length, chord, shown, exact)
        if order is not None:
            self.fail("schedule.depth", order)
        goal, weight = None, 100.0
        if "goal" in d:
            g = self.table(d["goal"], "goal", ("position", "weight"), required=("position",))
            goal = self.vector(g["position"], "goal.position")
            weight = self.number(g.get("weight", 100.0), "goal.weight", positive=True)
            if to_end or not d1 > inside:
                self.fail("goal", f"a goal pulls the free tip past the last exit: expected schedule.depth[1] above "
                          f"the tunnels' length {inside:.6g}" + (" (and the connectors')" if len(tunnels) > 1 else "")
                          + (', found "end" (the last exit)' if to_end else f", found {d1:g}"))
            off = abs(float((goal - base) @ base_frame[:, 0]))
            if planar and off > 1e-9 * max(1.0, float(np.linalg.norm(goal - base))):
                self.fail("goal.position", f"exterior.planar: expected the goal in the plane normal to base.normal, "
                          f"found it {off:.3g} off it")
        if short is not None:  # to "end": d1 the tunnels' length, a lower bound the planner checks again
            self.fail("schedule.depth[1]", short)
        for i, o in enumerate(obstacles):
            for j, t in enumerate(tunnels):
                # certified between samples: a distance is 1-Lipschitz along the centreline (so an
                # obstacle farther than need + length / 2 from its middle is clear of all of it)
                need = t.width / 2 + margin
                if float(o.signed_distance(t.point(np.array([t.length / 2])))[0]) >= need + t.length / 2:
                    continue
                near = lipschitz_minimum(t.centreline, o.signed_distance, 0.0, t.length, need, 1e-9 * need)[0]
                if near < need:
                    which = "the tunnel's" if len(tunnels) == 1 else f"tunnels[{j}]'s"
                    self.fail(f"obstacles[{i}]", f"{which} centreline comes within {max(near, 0.0):.6g} of it, "
                              f"expected at least half the width plus the clearance ({need:g})")
            at_base = float(o.signed_distance(base[None])[0])
            if at_base < margin:
                self.fail(f"obstacles[{i}]", f"the base is {at_base:.6g} from it, expected at least the clearance "
                          f"{margin:g}")
        return SpatialProblem(length, kmax, base, base_frame, tunnel, obstacles, mode_family(modes, count), margin,
                              steps, (d0, None if to_end else d1), planar, name, goal, weight, tunnels)

    def apart(self, tunnels, margin):
        """Every two tubes apart: each tunnel's centreline at least the two half widths plus twice the
        clearance from the other's (certified between samples: the distance from a centreline is
        1-Lipschitz along the other), so that an interior in one keeps the clearance from the other's
        wall."""
        mids = [t.point(np.array([t.length / 2]))[0] for t in tunnels]
        for i, a in enumerate(tunnels):
            for j in range(i + 1, len(tunnels)):
                b = tunnels[j]
                need = (a.width + b.width) / 2 + 2 * margin
                if float(np.linalg.norm(mids[i] - mids[j])) - (a.length + b.length) / 2 >= need:
                    continue  # each centreline within half its length of its middle
                near = lipschitz_minimum(b.centreline, a.distance_to_centreline, 0.0, b.length, need, 1e-9 * need)[0]
                if near < need:
                    self.fail(f"tunnels[{j}]", f"its centreline comes within {max(near, 0.0):.6g} of tunnels[{i}]'s, "
                              f"expected at least the two half widths plus twice the clearance ({need:g})")

    def in_plane(self, base, frame, tunnel, index=0):
        """``planar``: the entrance and the tunnel's direction in the base's (n2, t) plane, and every
        piece bending within it (a line, or an arc without torsion whose bending direction is normal
        to the plane's normal n1 at the piece's start): exact, piece by piece."""
        m = frame[:, 0]
        tol = 1e-9 * max(1.0, float(np.linalg.norm(tunnel.entrance - base)))
        off = abs(float((tunnel.entrance - base) @ m))
        if off > tol or abs(float(tunnel.direction @ m)) > 1e-12:
            self.fail("exterior.planar", f"expected the tunnel's entrance and direction in the plane normal to "
                      f"base.normal, found the entrance {off:.3g} off it and the direction at "
                      f"{float(tunnel.direction @ m):.3g} to it")
        R, _ = tunnel.pose(tunnel.breaks[:-1])
        for j, (p, Rj) in enumerate(zip(tunnel.pieces, R)):
            if p.curvature == 0:
                continue
            d = math.cos(p.direction) * Rj[:, 0] + math.sin(p.direction) * Rj[:, 1]
            if p.torsion != 0 or abs(float(d @ m)) > 1e-12:
                self.fail(f"tunnels[{index}].pieces[{j}]", f"exterior.planar: expected a bend within the base's plane "
                          f"(no torsion, bending direction normal to base.normal), found torsion {p.torsion:g} "
                          f"and a bend {float(d @ m):.3g} out of it")

    def tunnel(self, t, key, kmax, length):
        self.table(t, key, ("entrance", "direction", "normal", "width", "pieces"),
                   required=("entrance", "direction", "width", "pieces"))
        ent = self.vector(t["entrance"], f"{key}.entrance")
        d, n = self.frame(t, key)
        width = self.number(t["width"], f"{key}.width", positive=True)
        pcs = self.pieces(t["pieces"], f"{key}.pieces")
        pieces = []
        for j, p in enumerate(pcs):
            pk = f"{key}.pieces[{j}]"
            self.table(p, pk, ("line", "arc", "helix", "curvature", "torsion", "direction"))
            kinds = [k for k in ("line", "arc", "helix") if k in p]
            if len(kinds) != 1:
                self.fail(pk, "expected exactly one of 'line = L', 'arc = L, curvature = K, direction = PHI' or "
                          "'helix = L, curvature = K, torsion = T, direction = PHI'")
            kind = kinds[0]
            l = self.number(p[kind], f"{pk}.{kind}", positive=True)
            allowed = {"line": (), "arc": ("curvature", "direction"), "helix": ("curvature", "torsion", "direction")}
            for k in ("curvature", "torsion", "direction"):
                if k in p and k not in allowed[kind]:
                    self.fail(f"{pk}.{k}", f"{'an' if kind == 'arc' else 'a'} {kind} has no {k}")
            if kind == "line":
                pieces.append(line(l))
                continue
            if "curvature" not in p:
                self.fail(f"{pk}.curvature", f"missing required key (an {kind} needs its curvature)")
            k = self.number(p["curvature"], f"{pk}.curvature", positive=True)
            if k > kmax:
                self.fail(f"{pk}.curvature", f"curvature {k:g} exceeds manipulator.max_curvature {kmax:g}")
            if k * width / 2 >= 1:
                self.fail(f"{pk}.curvature", f"radius {1 / k:.6g} must exceed half the width {width / 2:.6g} (the "
                          "inner wall would be degenerate)")
            phi = self.angle(p.get("direction", 0.0), f"{pk}.direction")
            if kind == "arc":
                pieces.append(arc(l, k, phi))
            else:
                if "torsion" not in p:
                    self.fail(f"{pk}.torsion", "missing required key (a helix needs its torsion; an arc has none)")
                pieces.append(helix(l, k, self.number(p["torsion"], f"{pk}.torsion"), phi))
        try:
            tun = SpatialTunnel(ent, d, n, width, tuple(pieces))
        except GeometryError as exc:  # pragma: no cover - the rules above are the tunnel's
            self.fail(key, str(exc))
        if tun.length >= length:
            self.fail(f"{key}.pieces", f"tunnel length {tun.length:.6g} is not shorter than the manipulator ({length:g})")
        return tun

    def obstacles3(self, v):
        self.array(v, "obstacles", "obstacles", "an array of tables [[obstacles]]")
        kinds = ("sphere", "box", "capsule", "cylinder", "prism", "polyhedron", "mesh")
        out = []
        for i, o in enumerate(v):
            key = f"obstacles[{i}]"
            self.table(o, key, kinds)
            have = [k for k in kinds if k in o]
            if len(have) != 1:
                self.fail(key, f"expected exactly one of {', '.join(kinds)}, found {len(have)}")
            kind = have[0]
            ok = f"{key}.{kind}"
            spec = {"sphere": (("center", "radius"), ("center", "radius")), "box": (("center", "half", "rotation"),
                                                                                  ("center", "half")),
                    "capsule": (("a", "b", "radius"),) * 2, "cylinder": (("a", "b", "radius"),) * 2,
                    "prism": (("polygon", "z"),) * 2, "polyhedron": (("points",),) * 2, "mesh": (("file",),) * 2}[kind]
            t = self.table(o[kind], ok, spec[0], required=spec[1])
            try:
                out.append(self.obstacle(kind, t, ok))
            except GeometryError as exc:
                self.fail(ok, str(exc))
        return tuple(out)

    def obstacle(self, kind, t, ok):
        if kind == "sphere":
            return Sphere(self.vector(t["center"], f"{ok}.center"), self.number(t["radius"], f"{ok}.radius", positive=True))
        if kind == "box":
            R = None
            if "rotation" in t:
                r = t["rotation"]
                if not isinstance(r, list) or len(r) != 3:
                    self.fail(f"{ok}.rotation", f"expected a 3 x 3 matrix (3 rows of 3 numbers), found {_short(r)}")
                R = np.array([self.vector(row, f"{ok}.rotation[{j}]") for j, row in enumerate(r)])
            half = self.vector(t["half"], f"{ok}.half")
            return Box(self.vector(t["center"], f"{ok}.center"), half, R)
        if kind in ("capsule", "cylinder"):
            cls = Capsule if kind == "capsule" else Cylinder
            return cls(self.vector(t["a"], f"{ok}.a"), self.vector(t["b"], f"{ok}.b"),
                       self.number(t["radius"], f"{ok}.radius", positive=True))
        if kind == "prism":
            p = t["polygon"]
            if not isinstance(p, list) or len(p) < 3:
                self.fail(f"{ok}.polygon", f"expected at least 3 points [[x1, x2], ...], found {_short(p)}")
            self.limit("vertices", len(p), f"{ok}.polygon")
            z = t["z"]
            if not isinstance(z, list) or len(z) != 2:
                self.fail(f"{ok}.z", f"expected [z0, z1], found {_short(z)}")
            return Prism(np.array([self.point(q, f"{ok}.polygon[{j}]") for j, q in enumerate(p)]),
                         self.number(z[0], f"{ok}.z[0]"), self.number(z[1], f"{ok}.z[1]"))
        if kind == "polyhedron":
            p = t["points"]
            if not isinstance(p, list):
                self.fail(f"{ok}.points", f"expected an array of points [[x1, x2, x3], ...], found {_short(p)}")
            if len(p) > MAX_POLYHEDRON_POINTS:
                self.fail(f"{ok}.points", f"expected at most {MAX_POLYHEDRON_POINTS} points, found {len(p)}")
            return Polyhedron(np.array([self.vector(q, f"{ok}.points[{j}]") for j, q in enumerate(p)]).reshape(-1, 3))
        return self.mesh(t, ok)

    def mesh(self, t, ok):
        f = self.string(t["file"], f"{ok}.file")
        if self.folder is None:
            self.fail(f"{ok}.file", "a mesh file needs the problem's folder (load the problem from its file)")
        if "\x00" in f or len(f) > 1024 or not f.strip():
            self.fail(f"{ok}.file", f"expected a relative path of at most 1024 characters without NUL, found "
                      f"{_short(f)}")
        rel = Path(f)
        if rel.is_absolute() or ".." in rel.parts:
            self.fail(f"{ok}.file", f"expected a path inside the problem's folder, relative and without '..', "
                      f"found {_short(f)}")
        ext = rel.suffix.lower().lstrip(".")
        if ext not in MESH_FORMATS:
            self.fail(f"{ok}.file", f"expected a mesh file ending in {', '.join('.' + e for e in MESH_FORMATS)}, "
                      f"found {_short(f)}")
        try:
            path = (self.folder / rel).resolve()
            inside = path.is_relative_to(self.folder.resolve())
            regular = path.is_file()
            exists = path.exists()
        except (OSError, RuntimeError, ValueError) as exc:  # too long, a symlink loop
            self.fail(f"{ok}.file", f"cannot resolve {_short(f)}: {_one_line(str(exc))}")
        if not inside:
            self.fail(f"{ok}.file", f"expected a file inside the problem's folder, found {_short(f)} leading outside it")
        if not regular:
            self.fail(f"{ok}.file", f"expected a regular mesh file, found {'nothing' if not exists else 'no regular file'} "
                      f"at {_short(f)}")
        from .outdir import read_regular

        def refuse(reason, detail):
            if reason in ("large", "grown"):
                self.fail(f"{ok}.file", f"expected a mesh file of at most {MAX_MESH_BYTES} bytes, found "
                          + (f"{detail}" if reason == "large" else "more (it grew while read)"))
            self.fail(f"{ok}.file", f"cannot read {_short(f)} as a regular mesh file ({reason}: {_one_line(str(detail))})")

        data = read_regular(str(path), MAX_MESH_BYTES, refuse)
        try:
            m = load_mesh(data, file_type=ext, name=f)
        except GeometryError as exc:
            self.fail(f"{ok}.file", _one_line(str(exc)))
        if len(m.faces) > self.faces_left:
            self.fail(f"{ok}.file", f"expected at most {MAX_MESH_FACES} triangles in all mesh obstacles, found "
                      f"{MAX_MESH_FACES - self.faces_left + len(m.faces)}")
        self.faces_left -= len(m.faces)
        return Mesh(m.vertices, m.faces)

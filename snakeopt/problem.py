"""Problem files (TOML): loading, validation and the frozen :class:`Problem`.

Every rule is checked when the file loads. A failure raises :class:`~snakeopt.errors.ProblemError`
whose one-line message names the file, the TOML key path (``tunnels[1].pieces[2].arc``, indices
from 0), what was expected and what was found. The format is documented in the README.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np
import shapely

from .errors import GeometryError, ProblemError
from .modes import FAMILIES
from .tunnel import CHORD_TOL, Obstacle, Tunnel, circle_obstacle, polygon_obstacle

__all__ = [
    "Problem",
    "Goal",
    "ExteriorOptions",
    "Schedule",
    "load_problem",
    "parse_problem",
    "problem_from_dict",
    "default_problem_path",
    "SOLVERS",
    "OBJECTIVES",
]

SOLVERS = ("ipopt", "sqpmethod")
OBJECTIVES = ("bending", "smooth")
MODES = ("paper", "fourier", "legendre", "paper-pair")


@dataclass(frozen=True)
class Goal:
    """Where the free tip goes after the last tunnel: position (2,) and optional heading."""

    position: np.ndarray
    heading: float | None = None
    weight: float = 100.0


@dataclass(frozen=True)
class ExteriorOptions:
    """How exterior segments are parameterized and solved (eqs 5, 11, 12)."""

    modes: str = "fourier"
    count: int = 6
    objective: str = "bending"
    solver: str = "ipopt"
    clearance: float | None = None
    smooth_weight: float = 1.0
    samples: int = 16


@dataclass(frozen=True)
class Schedule:
    """Insertion-depth schedule: ``steps`` frames equally spaced over ``depth`` = (start, end)."""

    steps: int
    depth: tuple

    def depths(self) -> np.ndarray:
        """The insertion depth of every frame, shape (steps,)."""
        return np.linspace(self.depth[0], self.depth[1], self.steps)


@dataclass(frozen=True)
class Problem:
    """A whole tunneling problem, validated; lengths in the file's units.

    Attributes
    ----------
    tunnels : tuple of Tunnel
        In the order the tip meets them.
    obstacles : tuple of Obstacle
    """

    name: str
    description: str
    length: float
    links: int
    max_curvature: float
    base_position: np.ndarray
    base_heading: float
    tunnels: tuple
    obstacles: tuple
    exterior: ExteriorOptions
    schedule: Schedule
    goal: Goal | None = None
    source: str | None = None
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    synthesis: dict | None = field(default=None, compare=False)

    @property
    def clearance_margin(self) -> float:
        """Clearance the exterior NLP keeps from obstacles and walls (default 0.2 x narrowest width)."""
        if self.exterior.clearance is not None:
            return self.exterior.clearance
        return 0.2 * min(t.width for t in self.tunnels)

    def with_options(self, **changes) -> "Problem":
        """A copy with fields of :class:`ExteriorOptions` (or ``steps``/``depth``/``links``) replaced."""
        from dataclasses import replace

        ext = {k: changes.pop(k) for k in list(changes) if k in ExteriorOptions.__dataclass_fields__}
        sched = {k: changes.pop(k) for k in list(changes) if k in ("steps", "depth")}
        out = replace(self, exterior=replace(self.exterior, **ext), **changes)
        if sched:
            out = replace(out, schedule=replace(out.schedule, **sched))
        return out


# -- reading ----------------------------------------------------------------------------------

def default_problem_path():
    """Path of the paper's example (section 2.3, Figures 4-5) shipped inside the package."""
    return resources.files("snakeopt") / "data" / "paper_fig5.toml"


def load_problem(path=None) -> Problem:
    """Load and validate a problem file; with no path, the paper's example shipped in the package.

    A bare name of a problem of the library that does not exist as a file (``"multi_tunnel"``) loads
    the copy shipped in the package.

    Raises
    ------
    ProblemError
        One line naming the file, the key, what was expected and what was found.
    """
    builtin = None
    if path is not None and not os.path.exists(path):
        name = os.path.basename(os.fspath(path))
        name = name[:-5] if name.endswith(".toml") else name
        candidate = resources.files("snakeopt") / "data" / f"{name}.toml"
        if os.sep not in os.fspath(path) and candidate.is_file():
            builtin = candidate
    if path is None or builtin is not None:
        path = builtin or default_problem_path()
        label = f"{path.name} (built in)"
        text = path.read_text()
    else:
        label = os.fspath(path)
        try:
            with open(path, "rb") as fh:
                data = fh.read()
        except FileNotFoundError:
            raise ProblemError("no such file", path=label) from None
        except IsADirectoryError:
            raise ProblemError("is a directory, expected a TOML problem file", path=label) from None
        except OSError as exc:
            raise ProblemError(f"cannot read ({exc.strerror})", path=label) from None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProblemError(f"not UTF-8 text (byte {exc.start})", path=label) from None
    return parse_problem(text, source=label)


def problem_from_dict(data: dict, source: str = "<dict>") -> Problem:
    """Validate an already-parsed problem table (the dict ``tomllib`` gives for a problem file)."""
    return _Validator(source).problem(data)


def parse_problem(text: str, source: str = "<string>") -> Problem:
    """Parse and validate problem-file text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"malformed TOML: {exc}", path=source) from None
    return _Validator(source).problem(data)


# -- validation -------------------------------------------------------------------------------

class _Validator:
    def __init__(self, source):
        self.source = source

    def fail(self, key, msg):
        raise ProblemError(msg, path=self.source, key=key)

    # primitive checks
    def table(self, d, key, allowed, required=(), path=None):
        path = path or key
        if not isinstance(d, dict):
            self.fail(path, f"expected a table, found {_typename(d)}")
        for k in d:
            if k not in allowed:
                near = difflib.get_close_matches(k, allowed, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else f" (allowed: {', '.join(allowed)})"
                self.fail(_join(path, k), f"unknown key{hint}")
        for k in required:
            if k not in d:
                self.fail(_join(path, k), "missing required key")
        return d

    def number(self, v, key, positive=False, nonneg=False):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(key, f"expected a number, found {_typename(v)} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(key, f"expected a finite number, found {v}")
        if abs(v) > 1e6:
            self.fail(key, f"expected a number of magnitude at most 1e6, found {v:g}")
        if positive and v <= 0:
            self.fail(key, f"expected a positive number, found {v:g}")
        if nonneg and v < 0:
            self.fail(key, f"expected a number >= 0, found {v:g}")
        return v

    def integer(self, v, key, minimum=1):
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"expected an integer, found {_typename(v)} {v!r}")
        if v < minimum:
            self.fail(key, f"expected an integer >= {minimum}, found {v}")
        return v

    def string(self, v, key, choices=None):
        if not isinstance(v, str):
            self.fail(key, f"expected a string, found {_typename(v)} {v!r}")
        if choices is not None and v not in choices:
            self.fail(key, f"expected one of {', '.join(map(repr, choices))}, found {v!r}")
        return v

    def point(self, v, key):
        if not isinstance(v, list) or len(v) != 2:
            self.fail(key, f"expected an array of 2 numbers [x1, x2], found {_short(v)}")
        return np.array([self.number(x, f"{key}[{i}]") for i, x in enumerate(v)])

    # the file
    def problem(self, d):
        if isinstance(d, dict) and "synthesis" in d:
            return self.synthesized(d)
        top = ("name", "description", "manipulator", "base", "tunnels", "obstacles", "exterior", "schedule", "goal")
        self.table(d, "", top, required=("name", "manipulator", "base", "tunnels", "schedule"), path="")
        name = self.string(d["name"], "name")
        if not name.strip():
            self.fail("name", "expected a non-empty string")
        desc = self.string(d.get("description", ""), "description")

        length, links, kmax = self.manipulator(d["manipulator"])
        base, base_heading = self.base(d["base"])

        tunnels = self.tunnels(d["tunnels"], kmax, length)
        obstacles = self.obstacles(d.get("obstacles", []))

        e = self.table(d.get("exterior", {}), "exterior",
                       ("modes", "count", "objective", "solver", "clearance", "smooth_weight", "samples"))
        modes = self.string(e.get("modes", "fourier"), "exterior.modes", MODES)
        natural = {"paper": 1, "paper-pair": 2}
        count = self.integer(e.get("count", natural.get(modes, 6)), "exterior.count", minimum=1)
        if modes in natural and count != natural[modes]:
            self.fail("exterior.count", f"modes = {modes!r} has exactly {natural[modes]} mode(s), found {count}")
        if count > 40:
            self.fail("exterior.count", f"expected at most 40 modes, found {count}")
        ext = ExteriorOptions(
            modes=modes,
            count=count,
            objective=self.string(e.get("objective", "bending"), "exterior.objective", OBJECTIVES),
            solver=self.string(e.get("solver", "ipopt"), "exterior.solver", SOLVERS),
            clearance=self.number(e["clearance"], "exterior.clearance", nonneg=True) if "clearance" in e else None,
            smooth_weight=self.number(e.get("smooth_weight", 1.0), "exterior.smooth_weight", nonneg=True),
            samples=self.integer(e.get("samples", 16), "exterior.samples", minimum=4),
        )
        if ext.clearance is not None and ext.clearance >= min(t.width for t in tunnels) / 2:
            self.fail("exterior.clearance", f"expected less than half the narrowest tunnel width "
                      f"({min(t.width for t in tunnels) / 2:g}), found {ext.clearance:g}")

        s = self.table(d["schedule"], "schedule", ("steps", "depth"), required=("steps", "depth"))
        steps = self.integer(s["steps"], "schedule.steps", minimum=1)
        if steps > 100000:
            self.fail("schedule.steps", f"expected at most 100000 steps, found {steps}")
        dv = s["depth"]
        if not isinstance(dv, list) or len(dv) != 2:
            self.fail("schedule.depth", f"expected an array [start, end], found {_short(dv)}")
        d0 = self.number(dv[0], "schedule.depth[0]", nonneg=True)
        d1 = self.number(dv[1], "schedule.depth[1]", nonneg=True)
        if d1 < d0:
            self.fail("schedule.depth", f"expected start <= end, found [{d0:g}, {d1:g}]")
        if steps == 1 and d1 != d0:
            self.fail("schedule.steps", "expected at least 2 steps for a depth range with start != end")

        goal = None
        if "goal" in d:
            g = self.table(d["goal"], "goal", ("position", "heading", "weight"), required=("position",))
            goal = Goal(self.point(g["position"], "goal.position"),
                        self.number(g["heading"], "goal.heading") if "heading" in g else None,
                        self.number(g.get("weight", 100.0), "goal.weight", positive=True))

        problem = Problem(name, desc, length, links, kmax, base, base_heading, tunnels, obstacles, ext,
                          Schedule(steps, (d0, d1)), goal, self.source, d)
        self.geometry(problem)
        return problem

    def manipulator(self, m):
        """[manipulator] -> (length, links, max_curvature)."""
        self.table(m, "manipulator", ("length", "links", "max_curvature"), required=("links",))
        length = self.number(m.get("length", 1.0), "manipulator.length", positive=True)
        links = self.integer(m["links"], "manipulator.links", minimum=1)
        kmax = self.number(m["max_curvature"], "manipulator.max_curvature", positive=True) if "max_curvature" in m else math.inf
        return length, links, kmax

    def base(self, b):
        """[base] -> (position, heading)."""
        self.table(b, "base", ("position", "heading"), required=("position",))
        return self.point(b["position"], "base.position"), self.number(b.get("heading", 0.0), "base.heading")

    def synthesized(self, d):
        """A field file: [synthesis] and [goal] instead of [[tunnels]]; tunnels and depth are computed."""
        import copy
        from dataclasses import replace

        from .synthesis import SynthesisError, synthesize_tunnels

        top = ("name", "description", "manipulator", "base", "synthesis", "obstacles", "exterior", "schedule", "goal")
        if "tunnels" in d:
            self.fail("tunnels", "give either [[tunnels]] or [synthesis], not both")
        self.table(d, "", top, required=("name", "manipulator", "base", "synthesis", "goal", "schedule"), path="")
        length, _, kmax = self.manipulator(d["manipulator"])
        base, _ = self.base(d["base"])
        sy = self.table(d["synthesis"], "synthesis", ("width", "margin", "max_curvature", "waypoints", "gap"),
                        required=("width",))
        width = self.number(sy["width"], "synthesis.width", positive=True)
        margin = self.number(sy.get("margin", 0.1 * width), "synthesis.margin", nonneg=True)
        skmax = self.number(sy["max_curvature"], "synthesis.max_curvature", positive=True) if "max_curvature" in sy else kmax
        if skmax > kmax:
            self.fail("synthesis.max_curvature", f"expected at most manipulator.max_curvature {kmax:g}, found {skmax:g}")
        gap = self.number(sy["gap"], "synthesis.gap", positive=True) if "gap" in sy else None
        wps = sy.get("waypoints", [])
        if not isinstance(wps, list):
            self.fail("synthesis.waypoints", f"expected an array of points [[x1, x2], ...], found {_short(wps)}")
        waypoints = [self.point(w, f"synthesis.waypoints[{i}]") for i, w in enumerate(wps)]
        g = self.table(d["goal"], "goal", ("position", "heading", "weight"), required=("position",))
        goal = self.point(g["position"], "goal.position")
        gh = self.number(g["heading"], "goal.heading") if "heading" in g else None
        s = self.table(d["schedule"], "schedule", ("steps",), required=("steps",))
        self.integer(s["steps"], "schedule.steps", minimum=2)
        obstacles = self.obstacles(d.get("obstacles", []))
        try:
            tunnels, route, report = synthesize_tunnels(obstacles, base, goal, width, margin, skmax, length,
                                                        waypoints, gap, gh)
        except SynthesisError as exc:
            self.fail("synthesis", str(exc))
        d2 = {k: copy.deepcopy(v) for k, v in d.items() if k not in ("synthesis",)}
        d2["tunnels"] = tunnels
        # denser clearance samples for the exterior segments of a cluttered field
        d2.setdefault("exterior", {}).setdefault("samples", 32)
        d2["schedule"] = {"steps": s["steps"], "depth": [0.0, 0.0]}
        try:
            pb = self.problem(d2)
        except ProblemError as exc:
            self.fail("synthesis", f"the synthesized tunnels are invalid ({exc})")
        from .planner import Planner

        pl = Planner(pb, certify=False)
        try:
            pl.build_legs()
        except Exception as exc:  # a connector the planner cannot build
            self.fail("synthesis", f"the planner cannot connect the synthesized tunnels ({exc})")
        depth = float(pl.path_end)
        chord = float(np.hypot(*(pb.tunnels[0].entrance - base)))
        if depth + chord >= length:
            self.fail("synthesis", f"the route is too long: it needs length {depth + chord:.4g} (base to first "
                      f"entrance {chord:.4g}, then {depth:.4g} along the tunnels), the manipulator has {length:g}")
        # a base segment much longer than its chord coils (and sweeps a wide area, or crosses itself):
        # start with the tip inside the first tunnel, at most 2.5 chords of base (the paper's 1/0.4)
        start = max(0.0, length - 2.5 * chord)
        if start >= 0.9 * depth:
            self.fail("synthesis", f"the first entrance is {chord:.4g} from the base: the manipulator ({length:g}) "
                      f"would coil before reaching it (the route needs a base segment of at most 2.5 times its "
                      f"chord at the start)")
        d2["schedule"]["depth"] = [start, depth]
        pb = self.problem(d2)
        report = dict(report, depth=depth, route=[list(map(float, p)) for p in route.corners])
        return replace(pb, raw=d, synthesis=report)

    def tunnels(self, v, kmax, length):
        if not isinstance(v, list) or not v:
            self.fail("tunnels", f"expected a non-empty array of tables [[tunnels]], found {_short(v)}")
        out = []
        for i, t in enumerate(v):
            key = f"tunnels[{i}]"
            self.table(t, key, ("entrance", "heading", "width", "pieces"), required=("entrance", "width", "pieces"))
            ent = self.point(t["entrance"], f"{key}.entrance")
            hd = self.number(t.get("heading", 0.0), f"{key}.heading")
            width = self.number(t["width"], f"{key}.width", positive=True)
            pcs = t["pieces"]
            if not isinstance(pcs, list) or not pcs:
                self.fail(f"{key}.pieces", f"expected a non-empty array of pieces, found {_short(pcs)}")
            pieces = []
            for j, p in enumerate(pcs):
                pk = f"{key}.pieces[{j}]"
                self.table(p, pk, ("line", "arc", "curvature"))
                if ("line" in p) == ("arc" in p):
                    self.fail(pk, "expected exactly one of 'line = LENGTH' or 'arc = LENGTH, curvature = K'")
                if "line" in p:
                    if "curvature" in p:
                        self.fail(f"{pk}.curvature", "a line has no curvature (use 'arc')")
                    pieces.append((self.number(p["line"], f"{pk}.line", positive=True), 0.0))
                    continue
                l = self.number(p["arc"], f"{pk}.arc", positive=True)
                if "curvature" not in p:
                    self.fail(f"{pk}.curvature", "missing required key (an arc needs its signed curvature)")
                k = self.number(p["curvature"], f"{pk}.curvature")
                if k == 0:
                    self.fail(f"{pk}.curvature", "expected a non-zero curvature for an arc (use 'line' instead)")
                if abs(k) > kmax:
                    self.fail(f"{pk}.curvature", f"|curvature| {abs(k):g} exceeds manipulator.max_curvature {kmax:g}")
                if 1 / abs(k) <= width / 2:
                    self.fail(f"{pk}.curvature", f"arc radius {1 / abs(k):.6g} must exceed half the width "
                              f"{width / 2:.6g} (the inner wall would be degenerate)")
                pieces.append((l, k))
            try:
                tun = Tunnel(ent, hd, width, tuple(pieces))
            except GeometryError as exc:  # pragma: no cover - every rule is checked above
                self.fail(key, str(exc))
            if tun.length >= length:
                self.fail(f"{key}.pieces", f"tunnel length {tun.length:.6g} is not shorter than the manipulator ({length:g})")
            out.append(tun)
        return tuple(out)

    def obstacles(self, v):
        if not isinstance(v, list):
            self.fail("obstacles", f"expected an array of tables [[obstacles]], found {_short(v)}")
        out = []
        for i, o in enumerate(v):
            key = f"obstacles[{i}]"
            self.table(o, key, ("polygon", "circle"))
            if ("polygon" in o) == ("circle" in o):
                self.fail(key, "expected exactly one of 'polygon = [[x1, x2], ...]' or 'circle = [x1, x2, r]'")
            if "circle" in o:
                c = o["circle"]
                if not isinstance(c, list) or len(c) != 3:
                    self.fail(f"{key}.circle", f"expected [centre x1, centre x2, radius], found {_short(c)}")
                x, y, r = (self.number(c[j], f"{key}.circle[{j}]") for j in range(3))
                if r <= 0:
                    self.fail(f"{key}.circle[2]", f"expected a positive radius, found {r:g}")
                out.append(circle_obstacle((x, y), r))
                continue
            p = o["polygon"]
            if not isinstance(p, list) or len(p) < 3:
                self.fail(f"{key}.polygon", f"expected at least 3 points [[x1, x2], ...], found {_short(p)}")
            pts = [self.point(q, f"{key}.polygon[{j}]") for j, q in enumerate(p)]
            try:
                out.append(polygon_obstacle(pts))
            except GeometryError as exc:
                self.fail(f"{key}.polygon", str(exc))
        return tuple(out)

    def geometry(self, pb: Problem):
        base = shapely.Point(pb.base_position)
        for i, ob in enumerate(pb.obstacles):
            if ob.signed_distance(pb.base_position[None, :])[0] <= 0:
                self.fail(f"obstacles[{i}]", f"the base {pb.base_position.tolist()} lies inside this obstacle")
        for i, t in enumerate(pb.tunnels):
            line = shapely.LineString(t.sample())
            for j, ob in enumerate(pb.obstacles):
                d = ob.distance_to_line(t.sample()) - CHORD_TOL  # the sampled centreline is within CHORD_TOL
                if d < t.width / 2:
                    self.fail(f"tunnels[{i}]", f"centreline comes within {d:.6g} of obstacles[{j}], "
                              f"less than half the width ({t.width / 2:g})")
            if shapely.distance(base, line) < t.width / 2:
                self.fail(f"tunnels[{i}]", "the tunnel passes over the base")
        regions = [t.region() for t in pb.tunnels]
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                ov = regions[i].intersection(regions[j]).area
                if ov > 1e-12:
                    self.fail(f"tunnels[{j}]", f"overlaps tunnels[{i}] (common area {ov:.3g})")
        # reachability: the base exterior segment must be longer than the straight-line distance
        first = pb.tunnels[0]
        chord = float(np.hypot(*(first.entrance - pb.base_position)))
        if chord >= pb.length:
            self.fail("tunnels[0].entrance", f"the entrance is {chord:.6g} from the base; the manipulator "
                      f"({pb.length:g}) cannot reach it")
        need = chord
        for i in range(1, len(pb.tunnels)):
            ex, _ = pb.tunnels[i - 1].exit()
            need += pb.tunnels[i - 1].length + float(np.hypot(*(pb.tunnels[i].entrance - ex)))
        need += pb.tunnels[-1].length if len(pb.tunnels) > 1 else 0.0
        if need >= pb.length:
            self.fail("tunnels", f"the tunnels and the gaps between them need length {need:.6g}, "
                      f"the manipulator has {pb.length:g}")
        d1 = pb.schedule.depth[1]
        room = pb.length - chord
        if d1 >= room:
            self.fail("schedule.depth[1]", f"depth {d1:g} leaves a base segment of {pb.length - d1:.6g}, not longer "
                      f"than the distance {chord:.6g} from the base to the first entrance (expected depth < {room:.6g})")
        if pb.exterior.modes in ("paper", "paper-pair"):
            rel = _relative(pb.base_position, pb.base_heading, first.entrance, first.heading)
            if pb.exterior.modes == "paper" and (abs(rel[0]) > 1e-12 or abs(rel[2]) > 1e-12 or rel[1] <= 0):
                self.fail("exterior.modes", "modes = 'paper' (eq 24) needs the first entrance straight ahead "
                          "of the base with the same heading")
            if len(pb.tunnels) > 1:
                self.fail("exterior.modes", f"modes = {pb.exterior.modes!r} supports one tunnel; use 'fourier' or 'legendre'")


def _relative(p0, th0, p1, th1):
    """(lateral, axial, dtheta) of pose 1 in the frame of pose 0."""
    d = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    t = np.array([math.sin(th0), math.cos(th0)])
    n = np.array([math.cos(th0), -math.sin(th0)])
    return float(d @ n), float(d @ t), float(th1 - th0)


def _join(path, k):
    return f"{path}.{k}" if path else k


def _typename(v):
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean", int: "an integer",
            float: "a float"}.get(type(v), type(v).__name__)


def _short(v):
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."

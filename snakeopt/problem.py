"""Problem files (TOML): loading, validation and the frozen :class:`Problem`.

Every rule is checked when the file loads, but for the two that need the lengths of the connectors
between tunnels, which only the planner solves (a schedule to the path's ``"end"`` against the
manipulator's length, a field's coiling base: :func:`snakeopt.path.check_path`), and the geometry of
a ``[start]`` shape (:func:`snakeopt.approach.check_start`), raised as the same kind of error when
planning starts; loading solves no NLP. A failure raises :class:`~snakeopt.errors.ProblemError`
whose one-line message names the file, the TOML key path (``tunnels[1].pieces[2].arc``, indices
from 0), what was expected and what was found. The format is documented in the README.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
import tomllib
import unicodedata
from dataclasses import dataclass, field
from importlib import resources

import numpy as np
import shapely

from .errors import GeometryError, ProblemError
from .pose import relative_pose
from .tunnel import CHORD_RTOL, Obstacle, Tunnel, circle_obstacle, polygon_obstacle

__all__ = [
    "Problem",
    "Goal",
    "ExteriorOptions",
    "Schedule",
    "Start",
    "load_problem",
    "parse_problem",
    "problem_from_dict",
    "default_problem_path",
    "validate_problem",
    "check_limit",
    "LIMITS",
    "MAX_FILE_BYTES",
    "MAX_NESTING",
    "MAX_INTEGER",
    "SOLVERS",
    "OBJECTIVES",
]

SOLVERS = ("ipopt", "sqpmethod")
OBJECTIVES = ("bending", "smooth")
MODES = ("paper", "fourier", "legendre", "paper-pair")

MAX_FILE_BYTES = 4 * 1024 * 1024
"""Largest problem file :func:`load_problem` reads (4 MB; the largest library file is a few kB).

Only regular files are read, at most ``MAX_FILE_BYTES + 1`` bytes of them; a larger file, a FIFO,
a device or a directory is a :class:`~snakeopt.errors.ProblemError`.
"""

MAX_NESTING = 16
#: Longest ``name`` (it titles every picture and, as a slug, names the default output folder).
MAX_NAME = 200
"""Deepest nesting of arrays and tables in a problem (the format itself needs 5: ``obstacles[i].polygon[j]``)."""

MAX_INTEGER = 2 ** 53
"""Largest integer magnitude accepted for any key: beyond it a float no longer holds every integer."""

LIMITS = {
    "links": 10000,
    "steps": 5000,
    "links*steps": 200000,
    "samples": 256,
    "count": 40,
    "samples*count": 1280,
    "tunnels": 64,
    "pieces": 256,
    "centreline": 1000000,
    "vertices": 1024,
    "obstacles": 1024,
    "waypoints": 256,
    "corners": 8192,
}
"""Largest value of every size a problem file sets, checked when it loads (name -> maximum).

=================  ==============================  =============================================
name               key                             what it sizes
=================  ==============================  =============================================
``links``          ``[manipulator] links``         the discrete arm of the fits (and ``--links``)
``steps``          ``[schedule] steps``            frames planned, certified, fitted (``--steps``)
``links*steps``    both                            the fits keep about 6.5 kB per link and frame
``samples``        ``[exterior] samples``          quadrature panels of every exterior NLP
``count``          ``[exterior] count``            modes N of an exterior segment
``samples*count``  both                            an exterior NLP takes about 1 MB per panel-mode
``tunnels``        ``[[tunnels]]``                 tunnels (every pair is checked for overlap)
``pieces``         ``tunnels[i].pieces``           line and arc pieces of one tunnel
``centreline``     ``[[tunnels]]``                 points sampling all centrelines and walls (to a
                                                   chord error of 1e-9 in the file's length unit)
``vertices``       ``obstacles[i].polygon``        points of one polygon obstacle
``obstacles``      ``[[obstacles]]``               obstacles
``waypoints``      ``[synthesis] waypoints``       points a synthesized route passes
``corners``        ``[[obstacles]]`` of a field    corners of the inflated obstacles (a circle has
                                                   12); the route search pairs them all
=================  ==============================  =============================================

The caps are far above the library's problems (at most 16 links, 120 steps, 32 samples, 8 modes,
50 obstacles, 785 corners, 58000 centreline points) and keep a solve within about 2 GB of memory.
:func:`check_limit` applies one of them, for example to a command-line override.
"""

_NOUNS = {"count": "modes", "corners": "corners of the inflated obstacles (the route search's graph)"}


def check_limit(name, value, where=None, *, source=None):
    """Check ``value`` against ``LIMITS[name]``; returns it, or raises :class:`ProblemError`.

    ``where`` is the key (or option, ``"--links"``) the message names, ``source`` the file. Only the
    maximum is checked (and that ``value`` is an integer); minimums stay with the caller.
    """
    cap = LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProblemError(f"expected an integer, found {_typename(value)} {_short(value)}", path=source,
                           key=where or name)
    if value > cap:
        raise ProblemError(f"expected at most {cap} {_NOUNS.get(name, name)}, found {_size(value)}",
                           path=source, key=where or name)
    return value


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
    """Insertion-depth schedule: ``steps`` frames equally spaced over ``depth`` = (start, end).

    ``end`` is None where the schedule runs to the end of the tip's path (the last tunnel's exit;
    ``depth = [start, "end"]`` in a file, and every field file): that depth needs the connectors'
    lengths, which the planner finds (:meth:`snakeopt.planner.Planner.depths`), so loading never
    solves an NLP.
    """

    steps: int
    depth: tuple
    #: ``[schedule] return``: the maneuver is followed by itself reversed in time (the way back out)
    returns: bool = False

    def depths(self, path_end=None) -> np.ndarray:
        """The insertion depth of every frame, shape (steps,); ``path_end`` resolves an end of None."""
        return np.linspace(*self.resolved(path_end).depth, self.steps)

    def resolved(self, path_end) -> "Schedule":
        """This schedule with an end of None replaced by ``path_end`` (itself when the end is set)."""
        if self.depth[1] is not None:
            return self
        if path_end is None:
            raise ValueError("this schedule runs to the end of the tip's path: give path_end "
                             "(Planner.depths() resolves it)")
        return Schedule(self.steps, (self.depth[0], float(path_end)), self.returns)


#: The start shapes of ``[start]`` (``shape = "straight"``, ``joints = [...]``, ``curvature = [...]``).
START_KINDS = ("straight", "joints", "curvature")


@dataclass(frozen=True)
class Start:
    """``[start]``: the shape the arm rests in; an approach phase plans from it to the first frame.

    Attributes
    ----------
    kind : {"straight", "joints", "curvature"}
        ``straight``: along the base heading; ``joints``: the discrete arm's relative joint angles
        (``values``, shape (links,), radians, the convention of :mod:`snakeopt.fitting`);
        ``curvature``: modal coefficients of the ``[exterior]`` family over the whole length
        (``values``, shape (count,), problem units).
    values : tuple of float
    steps : int or None
        Frames of the approach's path of shapes (the start shape included); None: as many as the
        schedule's spacing of depths gives over the path's length, at most ``[schedule] steps``.
    """

    kind: str
    values: tuple = ()
    steps: int | None = None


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
    start: Start | None = None
    radius: float = 0.0
    joint_limit: float | None = None

    @property
    def clearance_margin(self) -> float:
        """The safety margin beyond the arm's radius (``[exterior] clearance``; by default 0.2 x the
        narrowest tunnel's free width, ``width - 2 radius``)."""
        if self.exterior.clearance is not None:
            return self.exterior.clearance
        return 0.2 * min(t.width - 2 * self.radius for t in self.tunnels)

    @property
    def backbone_clearance(self) -> float:
        """What the backbone keeps from obstacles and walls: ``radius + clearance_margin`` (the
        exterior NLP, the certificate, the approach's shapes)."""
        return self.radius + self.clearance_margin

    def with_options(self, **changes) -> "Problem":
        """A copy with fields of :class:`ExteriorOptions` (or ``steps``/``depth``/``returns``/``links``) replaced."""
        from dataclasses import replace

        ext = {k: changes.pop(k) for k in list(changes) if k in ExteriorOptions.__dataclass_fields__}
        sched = {k: changes.pop(k) for k in list(changes) if k in ("steps", "depth", "returns")}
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

    ``path`` is a ``str`` or ``os.PathLike`` (TOML text goes to :func:`parse_problem`, a parsed table
    to :func:`problem_from_dict`). A bare name of a problem of the library that does not exist as a
    file (``"multi_tunnel"``) loads the copy shipped in the package. Only a regular file of at most
    :data:`MAX_FILE_BYTES` is read.

    Raises
    ------
    ProblemError
        One line naming the file, the key, what was expected and what was found.
    """
    if path is None:
        return _load_builtin(default_problem_path())
    if isinstance(path, (bytes, bytearray, memoryview)) or not isinstance(path, (str, os.PathLike)):
        hint = {dict: " (problem_from_dict validates a parsed table)",
                bytes: " (parse_problem parses TOML text)"}.get(type(path), "")
        raise ProblemError(f"load_problem expected a path (str or os.PathLike) or None, found "
                           f"{_typename(path)}{hint}")
    try:
        p = os.fspath(path)
    except TypeError as exc:
        raise ProblemError(f"load_problem expected a path, found {_typename(path)} ({exc})") from None
    if not isinstance(p, str):
        raise ProblemError(f"load_problem expected a path that is a str, found {_typename(path)} giving {_typename(p)}")
    label = _label(p)
    if "\x00" in p:
        raise ProblemError("expected a path, found a str with a NUL character", path=label)
    if "\n" in p or len(p) > 4096:
        raise ProblemError("expected the path of a problem file, found what looks like TOML text "
                           "(parse_problem parses text)", path=label)
    if not os.path.lexists(p):
        name = os.path.basename(p)
        name = name[:-5] if name.endswith(".toml") else name
        if os.sep not in p and name and len(name) <= 100 and name.replace("_", "").replace("-", "").isalnum():
            candidate = resources.files("snakeopt") / "data" / f"{name}.toml"  # a library name
            if candidate.is_file():
                return _load_builtin(candidate)
    return parse_problem(_read_file(p, label), source=label)


def _load_builtin(path):
    return parse_problem(path.read_text(), source=f"{path.name} (built in)")


def _read_file(p, label):
    """The UTF-8 text of a regular file of at most MAX_FILE_BYTES, or a ProblemError."""
    from .outdir import read_regular

    def refuse(reason, detail):
        raise ProblemError({
            "missing": "no such file",
            "unreadable": f"cannot read ({getattr(detail, 'strerror', None) or detail})",
            "directory": "is a directory, expected a TOML problem file",
            "special": f"is {detail}, expected a regular TOML problem file",
            "large": f"is {detail} bytes, expected a problem file of at most {MAX_FILE_BYTES} bytes (4 MB)",
            "grown": f"is larger than {MAX_FILE_BYTES} bytes (4 MB), expected a smaller problem file",
        }[reason], path=label)

    data = read_regular(p, MAX_FILE_BYTES, refuse)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(f"not UTF-8 text (byte {exc.start})", path=label) from None


def problem_from_dict(data: dict, source: str = "<dict>") -> Problem:
    """Validate an already-parsed problem table (the dict ``tomllib`` gives for a problem file)."""
    return _Validator(source).validate(data)


def parse_problem(text: str, source: str = "<string>") -> Problem:
    """Parse and validate problem-file text; ``source`` names it in error messages."""
    data = parse_toml(text, source)
    if base_dimension(data) == 3:
        raise ProblemError("a spatial problem (base.position has 3 coordinates): load it with "
                           "snakeopt.problem3.load_spatial_problem and plan it with snakeopt.planner3.plan3 "
                           "(snakeopt solve takes it; the other commands take planar problems so far)", path=source, key="base.position")
    return _Validator(source).validate(data)


def base_dimension(data):
    """The number of coordinates of a parsed file's ``[base] position`` (2 planar, 3 spatial), or
    None where there is no such array (the validator then says what is missing)."""
    try:
        pos = data["base"]["position"]
    except (KeyError, TypeError):
        return None
    return len(pos) if isinstance(pos, list) else None


def parse_toml(text: str, source: str = "<string>") -> dict:
    """The table of problem-file text, or a ProblemError naming ``source`` (malformed TOML, nesting
    deeper than the parser takes, integers beyond int's digit limit)."""
    if not isinstance(text, str):
        raise ProblemError(f"parse_problem expected TOML text (a str), found {_typename(text)}", path=source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"malformed TOML: {exc}", path=source) from None
    except RecursionError:
        line, key = _deep_line(text)
        where = f" (line {line})" if line else ""
        raise ProblemError(f"arrays or tables nested too deeply for the TOML parser, expected at most "
                           f"{MAX_NESTING} levels{where}", path=source, key=key) from None
    except ValueError as exc:  # an integer beyond int's digit limit (4300 digits)
        line, key, digits = _long_integer(text)
        if line is None:
            raise ProblemError(f"malformed TOML: {_one_line(str(exc))}", path=source) from None
        raise ProblemError(f"expected an integer of magnitude at most 2**53, found an integer of {digits} digits "
                           f"(line {line})", path=source, key=key) from None
    return data


def validate_problem(pb: Problem) -> Problem:
    """Check an already-built :class:`Problem` (one changed with ``dataclasses.replace``) by the file's rules.

    The problem's fields are written back into a problem table (tunnels and obstacles as the file
    keys that make them, an unbounded ``max_curvature`` left out) and that table goes through the
    validator that loads files, so every rule, limit and message is the same, keys named as in a
    file. A synthesized problem is checked as its tunnels (nothing is synthesized or solved again).
    Returns ``pb`` itself.

    Raises
    ------
    ProblemError
        The first broken rule, naming ``pb.source`` and the key.
    """
    source = pb.source if isinstance(pb, Problem) and isinstance(pb.source, str) else "<Problem>"
    v = _Validator(source)
    if not isinstance(pb, Problem):
        v.fail(None, f"expected a Problem, found {_typename(pb)}")
    v.validate(_problem_table(pb, v))
    return pb


def _plain(x):
    """numpy scalars and arrays as Python numbers and lists (what tomllib gives); anything else as is."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return [_plain(y) for y in x]
    return x


def _problem_table(pb, v):
    """The problem table (as tomllib would give it) that builds the fields of ``pb``."""
    for name, cls in (("exterior", ExteriorOptions), ("schedule", Schedule)):
        if not isinstance(getattr(pb, name), cls):
            v.fail(name, f"expected {cls.__name__}, found {_typename(getattr(pb, name))}")
    if pb.goal is not None and not isinstance(pb.goal, Goal):
        v.fail("goal", f"expected a Goal or None, found {_typename(pb.goal)}")
    if pb.start is not None and not isinstance(pb.start, Start):
        v.fail("start", f"expected a Start or None, found {_typename(pb.start)}")
    man = {"length": _plain(pb.length), "links": _plain(pb.links)}
    kmax = _plain(pb.max_curvature)
    if not (isinstance(kmax, float) and kmax == math.inf):
        man["max_curvature"] = kmax
    if not (isinstance(pb.radius, (int, float)) and not isinstance(pb.radius, bool) and pb.radius == 0):
        man["radius"] = _plain(pb.radius)
    if pb.joint_limit is not None:
        man["joint_limit"] = _plain(pb.joint_limit)
    tunnels = []
    if not isinstance(pb.tunnels, (tuple, list)):
        v.fail("tunnels", f"expected a tuple of Tunnel, found {_typename(pb.tunnels)}")
    for i, t in enumerate(pb.tunnels):
        if not isinstance(t, Tunnel):
            v.fail(f"tunnels[{i}]", f"expected a Tunnel, found {_typename(t)}")
        pieces = []
        for j, p in enumerate(_plain(t.pieces)):
            if not isinstance(p, list) or len(p) != 2:
                v.fail(f"tunnels[{i}].pieces[{j}]", f"expected (length, curvature), found {_short(p)}")
            line = p[1] == 0 and not isinstance(p[1], bool)
            pieces.append({"line": p[0]} if line else {"arc": p[0], "curvature": p[1]})
        tunnels.append({"entrance": _plain(t.entrance), "heading": _plain(t.heading), "width": _plain(t.width),
                        "pieces": pieces})
    obstacles = []
    if not isinstance(pb.obstacles, (tuple, list)):
        v.fail("obstacles", f"expected a tuple of Obstacle, found {_typename(pb.obstacles)}")
    for i, ob in enumerate(pb.obstacles):
        if not isinstance(ob, Obstacle) or ob.kind not in ("circle", "polygon"):
            v.fail(f"obstacles[{i}]", f"expected an Obstacle, found {_typename(ob)}")
        if ob.kind == "circle":
            c = _plain(ob.center)
            obstacles.append({"circle": (c if isinstance(c, list) else [c]) + [_plain(ob.radius)]})
        else:
            obstacles.append({"polygon": _plain(ob.vertices)})
    e = pb.exterior
    ext = {k: _plain(getattr(e, k)) for k in ExteriorOptions.__dataclass_fields__}
    if ext["clearance"] is None:
        del ext["clearance"]
    d = {"name": pb.name, "description": pb.description, "manipulator": man,
         "base": {"position": _plain(pb.base_position), "heading": _plain(pb.base_heading)},
         "tunnels": tunnels, "obstacles": obstacles, "exterior": ext,
         "schedule": {"steps": _plain(pb.schedule.steps),
                      "depth": _plain(pb.schedule.depth) if pb.schedule.depth[1] is not None
                      else [_plain(pb.schedule.depth[0]), "end"]}}
    if pb.schedule.returns is not False:
        d["schedule"]["return"] = _plain(pb.schedule.returns)
    if pb.start is not None:
        st = pb.start
        if st.kind not in START_KINDS:
            v.fail("start", f"expected a Start of kind {', '.join(map(repr, START_KINDS))}, found kind {_short(st.kind)}")
        if st.kind == "straight" and len(st.values):
            v.fail("start", f"expected no values for a straight start, found {_short(st.values)}")
        d["start"] = {"shape": st.kind} if st.kind == "straight" else {st.kind: _plain(st.values)}
        if st.steps is not None:
            d["start"]["steps"] = _plain(st.steps)
    if pb.goal is not None:
        g = pb.goal
        d["goal"] = {"position": _plain(g.position), "weight": _plain(g.weight)}
        if g.heading is not None:
            d["goal"]["heading"] = _plain(g.heading)
    return d


def _walk(data, fail):
    """Reject nesting beyond MAX_NESTING, integers beyond MAX_INTEGER and non-string keys, anywhere.

    Iterative (a cyclic or very deep structure built in Python cannot overflow the stack); key paths
    are only spelt out for the message.
    """

    def path(node, key=None):
        parts = [] if key is None else [key]
        while node is not None:
            node, k = node[1], node[2]
            if k is not None:
                parts.append(k)
        out = ""
        for k in reversed(parts):
            out = f"{out}[{k}]" if isinstance(k, int) else _join(out, k)
        return out or None

    stack = [(data, None, None, 0)]  # (value, parent entry, key in the parent, level)
    while stack:
        node = stack.pop()
        v, depth = node[0], node[3]
        if isinstance(v, dict):
            for k in v:
                if not isinstance(k, str):
                    fail(path(node), f"expected string keys, found {_typename(k)} {_short(k)}")
            items = v.items()
        else:
            items = enumerate(v)
        for k, x in items:
            if isinstance(x, (dict, list)):
                if depth >= MAX_NESTING:  # top-level keys are level 1
                    fail(path(node, k), f"arrays or tables nested deeper than {MAX_NESTING} levels")
                stack.append((x, node, k, depth + 1))
            elif isinstance(x, int) and not isinstance(x, bool) and abs(x) > MAX_INTEGER:
                fail(path(node, k), f"expected an integer of magnitude at most 2**53, found {_size(x)}")


def _deep_line(text):
    """(line, key) where arrays or inline tables in ``text`` first nest beyond MAX_NESTING ((None, None) if not found).

    A small scanner that knows strings, comments and table headers, used only to place an error the
    TOML parser gives up on (it recurses once per level).
    """
    depth, line, i, n = 0, 1, 0, len(text)
    line_start, table, key = 0, "", None
    while i < n:
        c = text[i]
        if c == "\n":
            line, line_start = line + 1, i + 1
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "\"'":
            q = text[i:i + 3] if text[i:i + 3] in ('"""', "'''") else c
            j = i + len(q)
            while j < n and text[j:j + len(q)] != q:
                if c == '"' and text[j] == "\\":
                    j += 1
                if text[j:j + 1] == "\n":
                    line, line_start = line + 1, j + 1
                    if len(q) == 1:
                        break
                j += 1
            i = j + len(q)
            continue
        elif c == "=" and depth == 0:
            key = _text_key(table, text[line_start:i])
        elif c == "[" and depth == 0 and not text[line_start:i].strip():  # a table header
            j = text.find("\n", i)
            j = n if j < 0 else j
            table = text[i:j].split("#")[0].strip().strip("[]").strip()
            i = j
            continue
        elif c in "[{":
            depth += 1
            if depth > MAX_NESTING:
                return line, key
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return None, None


_LONG_INT = re.compile(r"(?<![\w.\"'])[+-]?(\d[\d_]{4299,})")
_KEY_LINE = re.compile(r"^[ \t]*([^=\n#\[]+?)[ \t]*=", re.M)
_HEADER_LINE = re.compile(r"^[ \t]*\[+([^\]\n]*)\]", re.M)


def _long_integer(text):
    """(line, key, digits) of a decimal integer too long for int(), or (None, None, None)."""
    m = _LONG_INT.search(text)
    if m is None:
        return None, None, None
    keys = list(_KEY_LINE.finditer(text, 0, m.start()))
    headers = list(_HEADER_LINE.finditer(text, 0, m.start()))
    table = headers[-1].group(1) if headers and keys and headers[-1].start() < keys[-1].start() else ""
    key = _text_key(table, keys[-1].group(1)) if keys else None
    return text.count("\n", 0, m.start()) + 1, key, len(m.group(1).replace("_", ""))


def _text_key(table, key):
    """``table.key`` as written in the text (dotted keys kept), one printable line, or None."""
    table, key = table.strip(), key.strip()
    k = f"{table}.{key}" if table and key else key
    return (k if k.isprintable() and len(k) <= 80 else _short(k)) if k else None


def _label(p):
    """A path as it appears in a message: itself, or its repr shortened when it is not one printable line."""
    return p if p and p.isprintable() and len(p) <= 1000 else _short(p)


def _one_line(s):
    return " ".join(s.split())


def _size(n):
    """An integer for a message: itself, or its number of digits when it is huge."""
    if abs(n) < 10 ** 30:
        return str(n)
    try:
        return f"an integer of {len(str(abs(n)))} digits"
    except ValueError:  # beyond int's digit limit for str()
        return f"an integer of about {int(abs(n).bit_length() * math.log10(2)) + 1} digits"


# -- validation -------------------------------------------------------------------------------

class _Validator:
    def __init__(self, source):
        self.source = source

    def fail(self, key, msg):
        raise ProblemError(msg, path=self.source, key=key)

    def validate(self, d):
        """The problem of a parsed table: the structural checks on the whole tree, then every rule."""
        _walk(d, self.fail)
        return self.problem(d)

    def limit(self, name, value, key):
        return check_limit(name, value, key, source=self.source)

    def product(self, name, a, b, key):
        """LIMITS["x*y"] on the product of two sizes that are each within their own limit."""
        x, y = name.split("*")
        if a * b > LIMITS[name]:
            self.fail(key, f"expected {_NOUNS.get(x, x)} × {_NOUNS.get(y, y)} at most {LIMITS[name]}, found "
                      f"{a} × {b} = {a * b}")

    def array(self, v, key, limit, what):
        """An array (list) of at most LIMITS[limit] entries."""
        if not isinstance(v, list):
            self.fail(key, f"expected {what}, found {_short(v)}")
        self.limit(limit, len(v), key)
        return v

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
            self.fail(key, f"expected a number, found {_typename(v)} {_short(v)}")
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

    def integer(self, v, key, minimum=1, limit=None):
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"expected an integer, found {_typename(v)} {_short(v)}")
        if v < minimum:
            self.fail(key, f"expected an integer >= {minimum}, found {_size(v)}")
        if limit is not None:
            self.limit(limit, v, key)
        return v

    def angle(self, v, key):
        """A heading in radians; |value| > 2 pi is taken for degrees and rejected."""
        a = self.number(v, key)
        if abs(a) > 2 * math.pi * (1 + 1e-12):
            self.fail(key, f"expected an angle in radians, |angle| <= 2π, found {a:g}: looks like degrees; "
                      f"angles are in radians ({a:g}° = {math.radians(a):.5g})")
        return a

    def string(self, v, key, choices=None):
        if not isinstance(v, str):
            self.fail(key, f"expected a string, found {_typename(v)} {_short(v)}")
        if choices is not None and v not in choices:
            self.fail(key, f"expected one of {', '.join(map(repr, choices))}, found {_short(v)}")
        return v

    def name(self, v):
        """``name``: free text, non-empty, one line without control characters."""
        name = self.string(v, "name")
        if not name.strip():
            self.fail("name", "expected a non-empty string")
        if len(name) > MAX_NAME:  # it titles every picture: 300000 characters ran out of memory there
            self.fail("name", f"expected at most {MAX_NAME} characters, found {len(name)}")
        # control characters, and the format ones (U+202E reverses the text that follows); lone
        # surrogates and noncharacters, which no UTF-8 file and no XML document may hold
        def unfit(c):
            o = ord(c)
            return (unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp", "Cs")
                    or 0xFDD0 <= o <= 0xFDEF or (o & 0xFFFE) == 0xFFFE)

        bad = next((c for c in name if unfit(c)), None)
        if bad is not None:
            self.fail("name", f"expected a name without NUL, control characters, surrogates or noncharacters, "
                      f"found {bad!r} at position {name.index(bad)}")
        return name

    def pieces(self, pcs, key):
        """A tunnel's ``pieces``: a non-empty array of at most LIMITS["pieces"] entries."""
        if not isinstance(pcs, list) or not pcs:
            self.fail(key, f"expected a non-empty array of pieces, found {_short(pcs)}")
        self.limit("pieces", len(pcs), key)
        return pcs

    def point(self, v, key):
        if not isinstance(v, list) or len(v) != 2:
            self.fail(key, f"expected an array of 2 numbers [x1, x2], found {_short(v)}")
        return np.array([self.number(x, f"{key}[{i}]") for i, x in enumerate(v)])

    # the file
    def problem(self, d):
        if isinstance(d, dict) and "synthesis" in d:
            return self.synthesized(d)
        top = ("name", "description", "manipulator", "base", "tunnels", "obstacles", "exterior", "schedule", "goal",
               "start")
        self.table(d, "", top, required=("name", "manipulator", "base", "tunnels", "schedule"), path="")
        name = self.name(d["name"])
        desc = self.string(d.get("description", ""), "description")

        length, links, kmax, radius, jlim = self.manipulator(d["manipulator"])
        base, base_heading = self.base(d["base"])

        tunnels = self.tunnels(d["tunnels"], kmax, length)
        obstacles = self.obstacles(d.get("obstacles", []))
        for i, t in enumerate(tunnels):
            if not t.width > 2 * radius:
                self.fail(f"tunnels[{i}].width", f"expected wider than the arm, 2 x manipulator.radius "
                          f"({2 * radius:g}), found {t.width:g}")

        ext = self.exterior(d.get("exterior", {}))
        room = min(t.width for t in tunnels) / 2 - radius
        if ext.clearance is not None and ext.clearance >= room:
            self.fail("exterior.clearance", "expected less than half the narrowest tunnel width "
                      + (f"minus manipulator.radius ({room:g})" if radius else f"({room:g})")
                      + f", found {ext.clearance:g}")

        s = self.table(d["schedule"], "schedule", ("steps", "depth", "return"), required=("steps", "depth"))
        steps = self.integer(s["steps"], "schedule.steps", minimum=1, limit="steps")
        self.product("links*steps", links, steps, "schedule.steps")
        returns = self.boolean(s.get("return", False), "schedule.return")
        start = self.start(d["start"], links, ext) if "start" in d else None
        self.frames_limit(links, steps, start, returns)
        dv = s["depth"]
        if not isinstance(dv, list) or len(dv) != 2:
            self.fail("schedule.depth", f"expected an array [start, end], found {_short(dv)}")
        d0 = self.number(dv[0], "schedule.depth[0]", nonneg=True)
        # "end": to the end of the tip's path, a depth the planner finds (it needs the connectors)
        if isinstance(dv[1], str) and dv[1] != "end":
            self.fail("schedule.depth[1]", f'expected a number or "end", found str {_short(dv[1])}')
        d1 = None if dv[1] == "end" else self.number(dv[1], "schedule.depth[1]", nonneg=True)
        if d1 is None:
            if steps < 2:
                self.fail("schedule.steps", 'expected at least 2 steps for a depth range to "end"')
        elif d1 < d0:
            self.fail("schedule.depth", f"expected start <= end, found [{d0:g}, {d1:g}]")
        elif steps == 1 and d1 != d0:
            self.fail("schedule.steps", "expected at least 2 steps for a depth range with start != end")
        elif steps > 1 and d1 == d0:
            # every frame would be the same and the joint rates (per unit depth) 0/0
            self.fail("schedule.depth", f"expected start < end for {steps} steps, found a flat range "
                      f"[{d0:g}, {d1:g}] (for a single frame at one depth use steps = 1)")

        goal = None
        if "goal" in d:
            g = self.table(d["goal"], "goal", ("position", "heading", "weight"), required=("position",))
            goal = Goal(self.point(g["position"], "goal.position"),
                        self.angle(g["heading"], "goal.heading") if "heading" in g else None,
                        self.number(g.get("weight", 100.0), "goal.weight", positive=True))

        problem = Problem(name, desc, length, links, kmax, base, base_heading, tunnels, obstacles, ext,
                          Schedule(steps, (d0, d1), returns), goal, self.source, d, start=start, radius=radius,
                          joint_limit=jlim)
        self.geometry(problem)
        return problem

    def frames_limit(self, links, steps, start, returns):
        """LIMITS["links*steps"] on every planned frame: the approach has at most [start] steps
        (default: the schedule's) frames on its path of shapes and as many as the schedule from depth 0
        to its start; the way back out as many as the way in."""
        if start is None and not returns:
            return
        way_in = steps if start is None else 2 * steps + (start.steps or steps)
        frames = way_in * (2 if returns else 1)
        if links * frames > LIMITS["links*steps"]:
            parts = f"{steps} steps" + ("" if start is None else f" + up to {start.steps or steps} on the approach's "
                                        f"path + up to {steps} from depth 0 to the schedule's start")
            self.fail("start" if start is not None else "schedule.return",
                      f"expected manipulator.links × planned frames at most {LIMITS['links*steps']}, found "
                      f"{links} × {frames} = {links * frames} (the way in: {parts}"
                      f"{'; the way back as many' if returns else ''})")

    def boolean(self, v, key):
        if not isinstance(v, bool):
            self.fail(key, f"expected true or false, found {_typename(v)} {_short(v)}")
        return v

    def start(self, t, links, ext):
        """[start] -> Start (its shape's clearance and reach are checked when planning starts:
        :func:`snakeopt.approach.check_start`)."""
        t = self.table(t, "start", ("shape", "joints", "curvature", "steps"))
        given = [k for k in ("shape", "joints", "curvature") if k in t]
        if len(given) != 1:
            self.fail("start", "expected exactly one of 'shape = \"straight\"', 'joints = [q1, ...]' or "
                      f"'curvature = [a1, ...]', found {len(given)}" + (f" ({', '.join(given)})" if given else ""))
        if ext.modes in ("paper", "paper-pair"):
            # the approach moves the tip off the base's axis: eq 24's single mode holds it there
            self.fail("start", f"an approach phase needs a general family of modes ([exterior] modes = 'fourier' "
                      f"or 'legendre'), found modes = {ext.modes!r}")
        steps = self.integer(t["steps"], "start.steps", minimum=2, limit="steps") if "steps" in t else None
        kind = given[0]
        if kind == "shape":
            self.string(t["shape"], "start.shape", ("straight",))
            return Start("straight", (), steps)
        want, what = (links, "joint angles (manipulator.links)") if kind == "joints" else (ext.count, "coefficients (exterior.count)")
        v = t[kind]
        if not isinstance(v, list) or len(v) != want:
            self.fail(f"start.{kind}", f"expected an array of {want} {what}, found {_short(v)}")
        if kind == "joints":
            vals = [self.number(q, f"start.joints[{i}]") for i, q in enumerate(v)]
            for i, q in enumerate(vals):
                if abs(q) > math.pi:  # a relative angle beyond pi folds a link back over the last
                    looks = f": looks like degrees ({q:g}° = {math.radians(q):.5g})" if 2 * math.pi < abs(q) <= 360 else ""
                    self.fail(f"start.joints[{i}]", f"expected a relative joint angle in radians, |q| <= π, found "
                              f"{q:g}{looks}")
        else:
            vals = [self.number(a, f"start.curvature[{i}]") for i, a in enumerate(v)]
        return Start(kind, tuple(vals), steps)

    def exterior(self, e, samples=16):
        """[exterior] -> ExteriorOptions (the clearance is compared with the tunnels by the caller)."""
        e = self.table(e, "exterior",
                       ("modes", "count", "objective", "solver", "clearance", "smooth_weight", "samples"))
        modes = self.string(e.get("modes", "fourier"), "exterior.modes", MODES)
        natural = {"paper": 1, "paper-pair": 2}
        count = self.integer(e.get("count", natural.get(modes, 6)), "exterior.count", minimum=1, limit="count")
        if modes in natural and count != natural[modes]:
            self.fail("exterior.count", f"modes = {modes!r} has exactly {natural[modes]} mode(s), found {count}")
        samples = self.integer(e.get("samples", samples), "exterior.samples", minimum=4, limit="samples")
        self.product("samples*count", samples, count, "exterior.samples")
        return ExteriorOptions(
            modes=modes,
            count=count,
            objective=self.string(e.get("objective", "bending"), "exterior.objective", OBJECTIVES),
            solver=self.string(e.get("solver", "ipopt"), "exterior.solver", SOLVERS),
            clearance=self.number(e["clearance"], "exterior.clearance", nonneg=True) if "clearance" in e else None,
            smooth_weight=self.number(e.get("smooth_weight", 1.0), "exterior.smooth_weight", nonneg=True),
            samples=samples,
        )

    def manipulator(self, m):
        """[manipulator] -> (length, links, max_curvature, radius, joint_limit or None).

        A joint limit J needs the curvature bound: an arc of curvature K fitted by links of length
        h = length / links has relative joint angles K h between links (chords of a circle) and
        K h / 2 at the base, so the bound must keep K h <= J."""
        self.table(m, "manipulator", ("length", "links", "max_curvature", "radius", "joint_limit"), required=("links",))
        length = self.number(m.get("length", 1.0), "manipulator.length", positive=True)
        links = self.integer(m["links"], "manipulator.links", minimum=1, limit="links")
        kmax = self.number(m["max_curvature"], "manipulator.max_curvature", positive=True) if "max_curvature" in m else math.inf
        radius = self.number(m.get("radius", 0.0), "manipulator.radius", nonneg=True)
        if radius >= length / 2:
            self.fail("manipulator.radius", f"expected less than half the length ({length / 2:g}), found {radius:g}")
        jlim = None
        if "joint_limit" in m:
            jlim = self.number(m["joint_limit"], "manipulator.joint_limit", positive=True)
            if jlim > math.pi * (1 + 1e-12):
                self.fail("manipulator.joint_limit", f"expected radians in (0, pi], found {jlim!r}"
                          + (" (it looks like degrees)" if 2 * math.pi < jlim <= 360 else ""))
            jlim = min(jlim, math.pi)  # pi written with a rounding above it
            h = length / links
            if not math.isfinite(kmax):
                self.fail("manipulator.joint_limit", f"expected manipulator.max_curvature as well, at most joint_limit "
                          f"x links / length = {jlim / h:.6g} (the backbone's bound the joints must follow)")
            if kmax * h > jlim * (1 + 1e-12):
                self.fail("manipulator.joint_limit", f"an arc at max_curvature {kmax:g} needs joints of {kmax * h:.6g} "
                          f"rad with {links} links of {h:g}; expected a joint_limit at least that (or max_curvature "
                          f"at most {jlim / h:.6g}), found {jlim:g}")
        return length, links, kmax, radius, jlim

    def base(self, b):
        """[base] -> (position, heading)."""
        self.table(b, "base", ("position", "heading"), required=("position",))
        return self.point(b["position"], "base.position"), self.angle(b.get("heading", 0.0), "base.heading")

    def synthesized(self, d):
        """A field file: [synthesis] and [goal] instead of [[tunnels]]; tunnels and depth are computed."""
        import copy
        from dataclasses import replace

        from .synthesis import SynthesisError, _inflate, synthesize_tunnels

        top = ("name", "description", "manipulator", "base", "synthesis", "obstacles", "exterior", "schedule", "goal",
               "start")
        if "tunnels" in d:
            self.fail("tunnels", "give either [[tunnels]] or [synthesis], not both")
        self.table(d, "", top, required=("name", "manipulator", "base", "synthesis", "goal", "schedule"), path="")
        # the keys the synthesis does not read are checked first, so that their errors are not
        # reported as errors of the synthesized tunnels
        self.name(d["name"])
        self.string(d.get("description", ""), "description")
        ext = self.exterior(d.get("exterior", {}), samples=32)
        length, links, kmax, radius, _ = self.manipulator(d["manipulator"])
        base, _ = self.base(d["base"])
        sy = self.table(d["synthesis"], "synthesis", ("width", "margin", "max_curvature", "waypoints", "gap"),
                        required=("width",))
        width = self.number(sy["width"], "synthesis.width", positive=True)
        if not width > 2 * radius:
            self.fail("synthesis.width", f"expected wider than the arm, 2 x manipulator.radius ({2 * radius:g}), "
                      f"found {width:g}")
        margin = self.number(sy.get("margin", 0.1 * width), "synthesis.margin", nonneg=True)
        skmax = self.number(sy["max_curvature"], "synthesis.max_curvature", positive=True) if "max_curvature" in sy else kmax
        if skmax > kmax:
            self.fail("synthesis.max_curvature", f"expected at most manipulator.max_curvature {kmax:g}, found {skmax:g}")
        gap = self.number(sy["gap"], "synthesis.gap", positive=True) if "gap" in sy else None
        wps = self.array(sy.get("waypoints", []), "synthesis.waypoints", "waypoints",
                         "an array of points [[x1, x2], ...]")
        waypoints = [self.point(w, f"synthesis.waypoints[{i}]") for i, w in enumerate(wps)]
        g = self.table(d["goal"], "goal", ("position", "heading", "weight"), required=("position",))
        goal = self.point(g["position"], "goal.position")
        gh = self.angle(g["heading"], "goal.heading") if "heading" in g else None
        self.number(g.get("weight", 100.0), "goal.weight", positive=True)
        far = float(np.hypot(*(goal - base)))
        if far < max(width / 2, 1e-9):
            # the last tunnel ends at the goal: closer than half its width to the base it passes over it
            self.fail("goal.position", f"the goal is {far:.6g} from the base, expected at least half the width "
                      f"({width / 2:g}) away")
        s = self.table(d["schedule"], "schedule", ("steps", "return"), required=("steps",))
        steps = self.integer(s["steps"], "schedule.steps", minimum=2, limit="steps")
        self.product("links*steps", links, steps, "schedule.steps")
        # the frames of an approach and a way back are counted before the synthesis runs
        self.frames_limit(links, steps, self.start(d["start"], links, ext) if "start" in d else None,
                          self.boolean(s.get("return", False), "schedule.return"))
        obstacles = self.obstacles(d.get("obstacles", []))
        # the route search's visibility graph pairs every corner of the inflated obstacles: its
        # memory grows with the square of their number
        corners = sum(int(shapely.get_num_coordinates(p)) for p in _inflate(obstacles, width / 2 + margin))
        self.limit("corners", corners, "obstacles")
        try:
            tunnels, route, report = synthesize_tunnels(obstacles, base, goal, width, margin, skmax, length,
                                                        waypoints, gap, gh)
        except SynthesisError as exc:
            self.fail("synthesis", str(exc))
        d2 = {k: copy.deepcopy(v) for k, v in d.items() if k not in ("synthesis",)}
        d2["tunnels"] = tunnels
        # denser clearance samples for the exterior segments of a cluttered field
        d2.setdefault("exterior", {}).setdefault("samples", 32)
        # a base segment much longer than its chord coils (and sweeps a wide area, or crosses itself):
        # start with the tip inside the first tunnel, at most 2.5 chords of base (the paper's 1/0.4);
        # the frames run to the end of the path, whose depth the planner finds with the connectors
        # (and checks: snakeopt.path.check_path)
        chord = float(np.hypot(*(np.asarray(tunnels[0]["entrance"], dtype=float) - base)))
        d2["schedule"] = {"steps": steps, "depth": [max(0.0, length - 2.5 * chord), "end"]} | (
            {"return": s["return"]} if "return" in s else {})
        try:
            pb = self.problem(d2)
        except ProblemError as exc:
            self.fail("synthesis", f"the synthesized tunnels are invalid ({exc})")
        report = dict(report, route=[list(map(float, p)) for p in route.corners])
        return replace(pb, raw=d, synthesis=report)

    def tunnels(self, v, kmax, length):
        if not isinstance(v, list) or not v:
            self.fail("tunnels", f"expected a non-empty array of tables [[tunnels]], found {_short(v)}")
        self.limit("tunnels", len(v), "tunnels")
        out, total = [], 0
        for i, t in enumerate(v):
            key = f"tunnels[{i}]"
            self.table(t, key, ("entrance", "heading", "width", "pieces"), required=("entrance", "width", "pieces"))
            ent = self.point(t["entrance"], f"{key}.entrance")
            hd = self.angle(t.get("heading", 0.0), f"{key}.heading")
            width = self.number(t["width"], f"{key}.width", positive=True)
            pcs = self.pieces(t["pieces"], f"{key}.pieces")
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
            n = _tunnel_samples(tun)
            total += n
            if total > LIMITS["centreline"]:
                self.fail(key, f"needs {n if n < 1e12 else 'more than 1e12'} points to sample its centreline and walls (to a chord error of "
                          f"{CHORD_RTOL:g} x its width), expected at most {LIMITS['centreline']} in all tunnels")
            out.append(tun)
        return tuple(out)

    def obstacles(self, v):
        self.array(v, "obstacles", "obstacles", "an array of tables [[obstacles]]")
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
            self.limit("vertices", len(p), f"{key}.polygon")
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
            cl = t.sample()
            line = shapely.LineString(cl)
            for j, ob in enumerate(pb.obstacles):
                d = ob.distance_to_line(cl) - t.chord_error  # the sampled centreline is within chord_error
                if d < t.width / 2:
                    self.fail(f"tunnels[{i}]", f"centreline comes within {d:.6g} of obstacles[{j}], "
                              f"less than half the width ({t.width / 2:g})")
            if shapely.distance(base, line) < t.width / 2:
                self.fail(f"tunnels[{i}]", "the tunnel passes over the base")
        regions = [t.region() for t in pb.tunnels]
        for i, (t, reg) in enumerate(zip(pb.tunnels, regions)):
            # a band that does not overlap itself covers length x width (lines and arcs alike)
            cover = reg.area / (t.length * t.width)
            if cover < 1 - SELF_OVERLAP_RTOL:
                self.fail(f"tunnels[{i}].pieces", f"the tunnel crosses or winds over itself (its band covers "
                          f"{cover:.4g} of length x width, expected 1)")
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                ov = regions[i].intersection(regions[j]).area
                if ov > 1e-12 * pb.length ** 2:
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
        # to "end": the start is checked here, the path's end by the planner (it needs the connectors)
        key, d1 = ("schedule.depth[1]", d1) if d1 is not None else ("schedule.depth[0]", pb.schedule.depth[0])
        if d1 >= room:
            self.fail(key, f"depth {d1:g} leaves a base segment of {pb.length - d1:.6g}, not longer "
                      f"than the distance {chord:.6g} from the base to the first entrance (expected depth < {room:.6g})")
        if pb.exterior.modes in ("paper", "paper-pair"):
            (lat, ax), turn = relative_pose(pb.base_position, pb.base_heading, first.entrance, first.heading)
            if pb.exterior.modes == "paper" and (abs(lat) > 1e-12 * pb.length or abs(turn) > 1e-12 or ax <= 0):
                self.fail("exterior.modes", "modes = 'paper' (eq 24) needs the first entrance straight ahead "
                          "of the base with the same heading")
            if len(pb.tunnels) > 1:
                self.fail("exterior.modes", f"modes = {pb.exterior.modes!r} supports one tunnel; use 'fourier' or 'legendre'")


#: A tunnel's band (Tunnel.region) may cover this much less than length x width (sampling) before
#: the tunnel counts as overlapping itself.
SELF_OVERLAP_RTOL = 1e-3


def _tunnel_samples(t):
    """The most points a tunnel is sampled with: its centreline and walls to a chord error of
    CHORD_RTOL x width (Tunnel.sample, Tunnel.walls); the same in any length unit."""
    tol = CHORD_RTOL * t.width
    k = t.max_curvature * (1 + t.width / 2 * t.max_curvature)
    centre_h = math.sqrt(8 * tol / k) if k > 0 else math.inf
    if centre_h == 0.0:  # a width so small that the tolerance underflows: no number of samples does
        return math.inf
    n = t.length * (1 + t.width / 2 * t.max_curvature) / centre_h
    return int(max(n, 200.0)) + 2 if math.isfinite(n) else math.inf


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _join(path, k):
    """``path.k``; a key that is not a bare TOML key is quoted (escaped, shortened: one line)."""
    k = str(k)
    if len(k) > 40 or not _BARE_KEY.fullmatch(k):
        k = json.dumps(k if len(k) <= 40 else k[:37] + "...")
    return f"{path}.{k}" if path else k


def _typename(v):
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean", int: "an integer",
            float: "a float"}.get(type(v), type(v).__name__)


def _short(v):
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."

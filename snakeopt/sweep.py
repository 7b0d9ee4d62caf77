"""Sweep files: a study's cases (problems x random fields x a grid of overrides).

A sweep file (TOML) names what to run; :func:`load_sweep` reads it (and nothing more: no problem is
solved or validated while loading, a problem's own errors become its rows) and
:meth:`Sweep.cases` yields the cases, the product of every problem with every combination of the
grid. Running one case and its row (:func:`snakeopt.study.run_case`, :data:`snakeopt.study.COLUMNS`;
the names are also here) is :mod:`snakeopt.study`; running many cases on Dask is
:mod:`snakeopt.cluster`; the tables and pictures of a finished sweep are :mod:`snakeopt.report`.

The sweep file
--------------
::

    name = "links-study"                       # optional, for the report
    problems = ["paper_fig5", "problems/bind_*.toml", "my/field.toml"]
                                               # library names, paths and globs (relative to this file)

    [random]                                   # optional: seeded random obstacle fields
    count = 20                                 # fields per obstacle count
    obstacles = [10, 25]                       # an integer or a list
    seed = 0                                   # field i of each count has seed seed + i
    width = 0.04                               # tunnel width the synthesis makes (default 0.04)
    steps = 80                                 # frames per field (default 80)
                                               # also margin (0.003), links (16), max_curvature (50)

    [grid]                                     # optional: every key a list of values (or one value)
    links = [5, 8, 10, 20]                     # manipulator.links
    modes = ["fourier"]                        # exterior.modes
    count = [6]                                # exterior.count
    solver = ["ipopt", "sqpmethod"]            # exterior.solver
    fit = ["all"]                              # the fits made: "all" or one of linear, iterated,
                                               # nonlinear, constrained
    width_scale = [1.0, 0.8]                   # every tunnel's width (and synthesis.width) times this
    steps = [40]                               # schedule.steps

A case is keyed by the SHA-256 of its problem text, its overrides and the snakeopt version
(:attr:`Case.key`): a sweep that is run again skips the cases whose rows are already written, and
a changed problem file or a new snakeopt version runs them again.
"""

from __future__ import annotations

import copy
import glob
import hashlib
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources

from .errors import ProblemError
from .problem import _short

__all__ = ["Sweep", "Case", "load_sweep", "parse_sweep", "problem_sweep", "GRID_KEYS", "RANDOM_DEFAULTS", "MAX_CASES",
           "version", "apply_overrides", "random_field_text"]

#: Grid keys and the type of their values.
GRID_KEYS = {"links": int, "modes": str, "count": int, "solver": str, "fit": str, "width_scale": float,
             "steps": int}
#: The random fields' defaults (the library's field_random_* problems).
RANDOM_DEFAULTS = {"seed": 0, "width": 0.04, "margin": 0.003, "steps": 80, "links": 16, "max_curvature": 50.0}
#: The most cases one sweep may hold (the product of the problems and the grid).
MAX_CASES = 10_000_000
#: The most problem entries (after globs) and values per grid key.
MAX_ENTRIES = 100_000
#: The most bytes of problem text one sweep reads (every named problem is held in memory).
MAX_TEXT_BYTES = 256 * 1024 * 1024
_FIT_CHOICES = ("all", "linear", "iterated", "nonlinear", "constrained")
_MODES = ("fourier", "legendre", "chebyshev", "paper", "paper-pair")

def version() -> str:
    """The installed snakeopt version (part of every case key)."""
    try:
        from importlib.metadata import version as v

        return v("snakeopt")
    except Exception:  # pragma: no cover - a source tree
        from . import __version__

        return __version__


@dataclass(frozen=True)
class Case:
    """One case of a sweep: a problem's text and the overrides applied to it.

    Attributes
    ----------
    problem : str
        The label of the problem in the rows (a library name, a path, ``random-25-7``).
    text : str
        The problem file's TOML text (a case carries its problem: a remote worker needs no files).
    overrides : tuple of (str, object)
        Sorted (grid key, value) pairs.
    seed, obstacles : int or None
        For a random field, its seed and obstacle count.
    """

    problem: str
    text: str
    overrides: tuple = ()
    seed: int | None = None
    obstacles: int | None = None

    @cached_property
    def nlp_group(self) -> str:
        """Cases of one group build the same NLPs (the problem text, modes, count and solver): the
        sweep's driver sends them to one worker, where the NLPs are built once (and the cases that
        differ only in links or fit share one plan)."""
        return self.digest(("modes", "count", "solver"))[:16]

    def digest(self, names) -> str:
        """SHA-256 (hex) of the problem text and the overrides named in ``names`` (a set of grid keys)."""
        o = {k: v for k, v in self.overrides if k in names}
        return hashlib.sha256((self.text + json.dumps(o, sort_keys=True)).encode("utf-8", "surrogatepass")).hexdigest()

    @cached_property
    def key(self) -> str:
        """16 hex digits of the SHA-256 of the problem text, the overrides and the snakeopt version."""
        h = hashlib.sha256()
        h.update(self.text.encode("utf-8", "surrogatepass"))
        h.update(b"\0" + json.dumps(list(self.overrides), sort_keys=True).encode())
        h.update(b"\0" + version().encode())
        return h.hexdigest()[:16]


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file: problems (label, text), random fields and the override grid.

    Attributes
    ----------
    problems : tuple of (str, str)
        (label, TOML text) of every named problem, in the file's order.
    random : dict or None
        The ``[random]`` table with defaults filled in.
    grid : dict
        Grid key -> tuple of values (keys in :data:`GRID_KEYS` order).
    """

    name: str
    source: str
    problems: tuple
    random: dict | None
    grid: dict
    text: str = field(default="", repr=False)

    def _fields(self):
        r = self.random
        if not r:
            return 0
        return r["count"] * len(r["obstacles"])

    def __len__(self) -> int:
        combos = math.prod(len(v) for v in self.grid.values())
        return (len(self.problems) + self._fields()) * combos

    def combos(self):
        """Every combination of the grid, as sorted (key, value) tuples."""
        # links and fit change fastest: the cases that share a plan (study._plan) come one after another
        keys = [k for k in self.grid if k not in ("links", "fit")] + [k for k in ("links", "fit") if k in self.grid]
        for values in itertools.product(*(self.grid[k] for k in keys)):
            yield tuple(sorted(zip(keys, values)))

    def cases(self):
        """Yield every :class:`Case` (problems first, then the random fields), lazily."""
        for label, text in self.problems:
            for combo in self.combos():
                yield Case(label, text, combo)
        r = self.random
        if r:
            for n in r["obstacles"]:
                for i in range(r["count"]):
                    seed = r["seed"] + i
                    text = random_field_text(n, seed, r)
                    for combo in self.combos():
                        yield Case(f"random-{n}-{seed}", text, combo, seed=seed, obstacles=n)


# -- reading a sweep file ----------------------------------------------------------------------

def load_sweep(path) -> Sweep:
    """Read a sweep file (see the module docstring); problems are read, not validated.

    Raises
    ------
    ProblemError
        One line naming the file, the key, what was expected and what was found: a key not known,
        a problem that is not found, a glob matching nothing, more than :data:`MAX_CASES` cases.
    """
    from .problem import _label, _read_file

    p = os.fspath(path)
    label = _label(p)
    return parse_sweep(_read_file(p, label), source=label, folder=os.path.dirname(os.path.abspath(p)))


def parse_sweep(text: str, source: str = "<string>", folder: str = ".") -> Sweep:
    """Parse sweep-file text; relative problem paths and globs are taken from ``folder``."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"malformed TOML: {exc}", path=source) from None
    except (RecursionError, ValueError) as exc:
        raise ProblemError(f"malformed TOML: {type(exc).__name__}", path=source) from None
    return _sweep(d, source, folder, text)


def problem_sweep(entries, name="sweep", grid=None, folder=".", source="<arguments>") -> Sweep:
    """A sweep of the named problems (library names, paths, globs taken from ``folder``) and a grid
    (``{"fit": ["linear"]}``), checked as a sweep file's ``problems`` and ``[grid]`` are."""
    return _sweep({"name": name, "problems": list(entries), "grid": dict(grid or {})}, source, folder, "")


def _sweep(d, source, folder, text):
    def fail(key, msg):
        raise ProblemError(msg, path=source, key=key)

    unknown = sorted(set(d) - {"name", "description", "problems", "random", "grid"})
    if unknown:
        fail(unknown[0], "unknown key, expected one of name, description, problems, random, grid")
    name = d.get("name", os.path.splitext(os.path.basename(source))[0] or "sweep")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        fail("name", f"expected a non-empty string of at most 200 characters, found {_short(name)}")
    entries = d.get("problems", [])
    if isinstance(entries, str):
        entries = [entries]
    if not isinstance(entries, list) or not all(isinstance(e, str) and e for e in entries):
        fail("problems", f"expected an array of non-empty strings (library names, paths, globs), found {_short(entries)}")
    if len(entries) > MAX_ENTRIES:
        fail("problems", f"expected at most {MAX_ENTRIES} entries, found {len(entries)}")
    problems, size = [], 0
    for i, e in enumerate(entries):
        for lab, body in _resolve(e, folder, f"problems[{i}]", fail):
            problems.append((lab, body))
            size += len(body)
            if len(problems) > MAX_ENTRIES:
                fail("problems", f"expected at most {MAX_ENTRIES} problems after the globs, found more")
            if size > MAX_TEXT_BYTES:
                fail(f"problems[{i}]", f"expected at most {MAX_TEXT_BYTES} bytes of problem files in all, found more")
    problems = _short_labels(problems)
    random = _random_table(d.get("random"), fail) if "random" in d else None
    grid = _grid_table(d.get("grid", {}), fail)
    sw = Sweep(name=name, source=source, problems=tuple(problems), random=random, grid=grid, text=text)
    if len(sw) == 0:
        fail("problems", "expected at least one problem or a [random] table, found none")
    if len(sw) > MAX_CASES:
        fail("grid", f"expected at most {MAX_CASES} cases (problems x grid), found {len(sw)}")
    return sw


def _short_labels(problems):
    """Label each problem by its file name without ``.toml`` where no other file has that name."""
    stem = lambda lab: os.path.basename(lab)[:-5] if lab.endswith(".toml") else os.path.basename(lab)
    paths = {}
    for lab, _ in problems:
        paths.setdefault(stem(lab), set()).add(os.path.normpath(lab))
    return [(stem(lab) if len(paths[stem(lab)]) == 1 else lab, text) for lab, text in problems]


def _resolve(entry, folder, key, fail):
    """(label, text) of the problems an entry names: a library name, a path or a glob."""
    from .problem import _read_file

    def read(path, shown):
        try:
            return (shown, _read_file(path, shown))
        except ProblemError as exc:
            fail(key, f"{exc}")

    if any(c in entry for c in "*?["):
        # not recursive ("**" is "*"): a pattern cannot walk a whole file system
        pattern = entry if os.path.isabs(entry) else os.path.join(folder, entry)
        hits = []
        for p in _bounded_glob(pattern, key, fail):
            if os.path.isfile(p):
                hits.append(p)
                if len(hits) > MAX_ENTRIES:
                    fail(key, f"expected a glob matching at most {MAX_ENTRIES} files, found more")
        hits.sort()
        if not hits:
            fail(key, f"expected a glob matching problem files, found none for {entry!r}")
        return [read(p, os.path.relpath(p, folder) if not os.path.isabs(entry) else p) for p in hits]
    path = entry if os.path.isabs(entry) else os.path.join(folder, entry)
    if os.path.lexists(path):
        return [read(path, entry)]
    name = entry[:-5] if entry.endswith(".toml") else entry
    if os.sep not in entry and name.replace("_", "").replace("-", "").isalnum():
        candidate = resources.files("snakeopt") / "data" / f"{name}.toml"
        if candidate.is_file():
            return [(name, candidate.read_text())]
    fail(key, f"expected a library name, a problem file or a glob, found {entry!r} (no such file or "
              f"library problem)")


#: The most paths a glob may look at (over all its levels) before it is refused.
MAX_GLOB_VISITS = 1_000_000


def _bounded_glob(pattern, key, fail):
    """glob.glob one path component at a time: a Ctrl-C is taken between directories and a pattern
    such as ``/*/*/*/*/*/*/*/x`` is refused after :data:`MAX_GLOB_VISITS` paths, not walked for hours."""
    from . import interrupt

    paths, seen = [os.sep if os.path.isabs(pattern) else ""], 0
    for part in [p for p in pattern.split(os.sep) if p]:
        nxt = []
        for base in paths:
            interrupt.check()
            here = os.path.join(base, part) if base else part
            found = glob.glob(os.path.join(glob.escape(base), part) if base else part) if glob.has_magic(part) \
                else [here] if os.path.lexists(here) else []
            seen += len(found)
            if seen > MAX_GLOB_VISITS:
                fail(key, f"expected a glob that looks at most {MAX_GLOB_VISITS} paths, found more")
            nxt += found
        paths = nxt
    return paths


def _random_table(r, fail):
    if not isinstance(r, dict):
        fail("random", f"expected a table, found {_short(r)}")
    allowed = ("count", "obstacles", "seed") + tuple(k for k in RANDOM_DEFAULTS if k != "seed")
    unknown = sorted(set(r) - set(allowed))
    if unknown:
        fail(f"random.{unknown[0]}", f"unknown key, expected one of {', '.join(allowed)}")
    for k in ("count", "obstacles"):
        if k not in r:
            fail(f"random.{k}", "missing")
    out = dict(RANDOM_DEFAULTS)
    out.update(r)
    out["count"] = _int(out["count"], "random.count", fail, 1, MAX_ENTRIES)
    obs = out["obstacles"] if isinstance(out["obstacles"], list) else [out["obstacles"]]
    if not obs:
        fail("random.obstacles", "expected an integer or a non-empty array of integers, found []")
    out["obstacles"] = tuple(_int(v, f"random.obstacles[{i}]", fail, 0, 50) for i, v in enumerate(obs[:52]))
    if len(obs) > 51 or len(set(out["obstacles"])) != len(out["obstacles"]):
        fail("random.obstacles", f"expected distinct integers in [0, 50], found {_short(obs)}")
    out["seed"] = _int(out["seed"], "random.seed", fail, 0, 2**62)
    out["steps"] = _int(out["steps"], "random.steps", fail, 2, 1000)
    out["links"] = _int(out["links"], "random.links", fail, 1, 10_000)
    for k in ("width", "margin", "max_curvature"):
        v = out[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or \
                (v == 0 and k != "margin"):
            fail(f"random.{k}", f"expected a {'non-negative' if k == 'margin' else 'positive'} number, found {_short(v)}")
        out[k] = float(v)
    return out


def _grid_table(g, fail):
    if not isinstance(g, dict):
        fail("grid", f"expected a table, found {_short(g)}")
    unknown = sorted(set(g) - set(GRID_KEYS))
    if unknown:
        fail(f"grid.{unknown[0]}", f"unknown key, expected one of {', '.join(GRID_KEYS)}")
    out = {}
    for k, typ in GRID_KEYS.items():
        if k not in g:
            continue
        values = g[k] if isinstance(g[k], list) else [g[k]]
        if not values or len(values) > MAX_ENTRIES:
            fail(f"grid.{k}", f"expected a value or a non-empty array of at most {MAX_ENTRIES}, found {_short(g[k])}")
        checked = []
        for i, v in enumerate(values):
            where = f"grid.{k}[{i}]"
            if typ is int:
                from .problem import LIMITS

                cap = LIMITS["links"] if k == "links" else LIMITS["steps"] if k == "steps" else LIMITS["count"]
                v = _int(v, where, fail, 2 if k == "steps" else 1, cap)
            elif typ is float:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                    fail(where, f"expected a positive number, found {_short(v)}")
                v = float(v)
            else:
                choices = _FIT_CHOICES if k == "fit" else ("ipopt", "sqpmethod") if k == "solver" else _MODES
                if v not in choices:
                    fail(where, f"expected one of {', '.join(choices)}, found {_short(v)}")
            checked.append(v)
        if len(set(checked)) != len(checked):
            fail(f"grid.{k}", f"expected distinct values, found {_short(values)}")
        out[k] = tuple(checked)
    return out


def _int(v, key, fail, lo, hi):
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        fail(key, f"expected an integer in [{lo}, {hi}], found {_short(v)}")
    return v


# -- random fields ----------------------------------------------------------------------------

def random_field_text(obstacles, seed, options=None) -> str:
    """The field file (TOML) of the seeded random field with ``obstacles`` obstacles.

    The layout of the library's ``field_random_*`` problems: base at the origin heading up, goal at
    (0, 0.8), obstacles from :func:`snakeopt.synthesis.random_field` in the box between, none
    within 0.15 of the base or 0.08 of the goal; the tunnels are synthesized when the case loads.
    """
    from .export import _toml_value
    from .synthesis import random_field

    o = dict(RANDOM_DEFAULTS, **(options or {}))
    obs = random_field(seed, obstacles, keep_clear=[((0.0, 0.0), 0.15), ((0.0, 0.8), 0.08)])
    lines = [f'name = "random-{obstacles}-{seed}"',
             f'description = "snakeopt.synthesis.random_field(seed={seed}, count={obstacles})"', "",
             "[manipulator]", "length = 1.0", f"links = {o['links']}", f"max_curvature = {_toml_value(o['max_curvature'])}", "",
             "[base]", "position = [0.0, 0.0]", "heading = 0.0", "",
             "[synthesis]", f"width = {_toml_value(o['width'])}", f"margin = {_toml_value(o['margin'])}", ""]
    for ob in obs:
        lines += ["[[obstacles]]"] + [f"{k} = {_toml_value(v)}" for k, v in ob.items()] + [""]
    lines += ["[goal]", "position = [0.0, 0.8]", "", "[schedule]", f"steps = {o['steps']}", ""]
    return "\n".join(lines)


# -- one case ---------------------------------------------------------------------------------

def apply_overrides(data: dict, overrides) -> dict:
    """A copy of a parsed problem table with the grid's overrides applied (``fit`` is not a file key)."""
    d = copy.deepcopy(data)
    for k, v in overrides:
        if k == "links":
            d.setdefault("manipulator", {})["links"] = v
        elif k in ("modes", "count", "solver"):
            d.setdefault("exterior", {})[k] = v
        elif k == "steps":
            d.setdefault("schedule", {})["steps"] = v
        elif k == "width_scale":
            for t in d.get("tunnels", []) if isinstance(d.get("tunnels"), list) else []:
                if isinstance(t, dict) and isinstance(t.get("width"), (int, float)) and not isinstance(t["width"], bool):
                    t["width"] = t["width"] * v
            sy = d.get("synthesis")
            if isinstance(sy, dict) and isinstance(sy.get("width"), (int, float)) and not isinstance(sy["width"], bool):
                sy["width"] = sy["width"] * v
    return d


#: Names of :mod:`snakeopt.study` (one case's run and its row) that stay importable from here.
_STUDY = frozenset({"COLUMNS", "MIN_LINKS_COLUMNS", "blank_min_links_row", "blank_row", "follow_the_leader",
                    "min_links", "run_case"})


def __getattr__(name):
    if name in _STUDY:
        from . import study

        return getattr(study, name)
    raise AttributeError(f"module 'snakeopt.sweep' has no attribute {name!r}")

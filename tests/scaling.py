"""Scaling a problem file by a factor c: every length times c, every curvature divided by c.

``scale_problem_dict(d, c)`` works on the table ``tomllib`` gives for a problem file (ordinary or a
field file with ``[synthesis]``); ``scale_problem_text`` on TOML text. Angles (headings), counts,
weights and the options of ``[exterior]`` other than ``clearance`` are unchanged: the goal weight and
``smooth_weight`` are read relative to the manipulator length by the planner.
"""

from __future__ import annotations

import copy
import tomllib

__all__ = ["scale_problem_dict", "scale_problem_text", "to_toml"]


def _pt(p, c):
    return [float(x) * c for x in p]


def scale_problem_dict(d: dict, c: float) -> dict:
    """A deep copy of the problem table ``d`` with every length times ``c``."""
    c = float(c)
    d = copy.deepcopy(d)
    m = d.get("manipulator", {})
    m["length"] = float(m.get("length", 1.0)) * c
    if "max_curvature" in m:
        m["max_curvature"] = float(m["max_curvature"]) / c
    b = d.get("base", {})
    if "position" in b:
        b["position"] = _pt(b["position"], c)
    for t in d.get("tunnels", []):
        t["entrance"] = _pt(t["entrance"], c)
        t["width"] = float(t["width"]) * c
        for p in t["pieces"]:
            if "line" in p:
                p["line"] = float(p["line"]) * c
            if "arc" in p:
                p["arc"] = float(p["arc"]) * c
            if "curvature" in p:
                p["curvature"] = float(p["curvature"]) / c
    for o in d.get("obstacles", []):
        if "polygon" in o:
            o["polygon"] = [_pt(q, c) for q in o["polygon"]]
        if "circle" in o:
            o["circle"] = [float(x) * c for x in o["circle"]]
    e = d.get("exterior", {})
    if "clearance" in e:
        e["clearance"] = float(e["clearance"]) * c
    s = d.get("schedule", {})
    if "depth" in s:
        s["depth"] = [x if x == "end" else float(x) * c for x in s["depth"]]
    g = d.get("goal")
    if g is not None and "position" in g:
        g["position"] = _pt(g["position"], c)
    sy = d.get("synthesis")
    if sy is not None:
        for k in ("width", "margin", "gap"):
            if k in sy:
                sy[k] = float(sy[k]) * c
        if "max_curvature" in sy:
            sy["max_curvature"] = float(sy["max_curvature"]) / c
        if "waypoints" in sy:
            sy["waypoints"] = [_pt(w, c) for w in sy["waypoints"]]
    return d


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    """TOML text for a problem table (scalars, one level of tables and arrays of tables)."""
    out = [f"{k} = {_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list)) or
           (isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v)))]
    for k, v in d.items():
        if isinstance(v, dict):
            out.append(f"\n[{k}]")
            out += [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                out.append(f"\n[[{k}]]")
                out += [f"{kk} = {_value(vv)}" for kk, vv in x.items()]
    return "\n".join(out) + "\n"


def scale_problem_text(text: str, c: float) -> str:
    """TOML text of the problem ``text`` scaled by ``c``."""
    return to_toml(scale_problem_dict(tomllib.loads(text), c))

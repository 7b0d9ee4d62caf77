"""Exports: ``joints.csv`` (one row per frame: depth, joint angles, joint velocities of one fit, progress,
phase) and
problem files written back as TOML (a synthesized problem with its tunnels spelled out)."""

from __future__ import annotations

import io

import numpy as np

from .outdir import write_atomic

__all__ = ["joints_csv", "write_joints_csv", "problem_toml", "write_problem"]


def joints_csv(solution, fit="nonlinear") -> str:
    """The ``joints.csv`` text: one row per frame.

    Planar (q shape (n,)): header ``depth,q1..qn,qdot1..qdotn,progress,phase``; ``q`` are the
    relative joint angles theta_1..theta_n of eqs 28-30 (radians).

    Spatial (q shape (n, 2), :mod:`snakeopt.fitting3`): header
    ``depth,alpha1,beta1,..,alphan,betan,alphadot1,betadot1,..,alphadotn,betadotn,progress,phase``:
    two angles per universal joint (about the link before's n1, then about the turned n2) and their
    two rates.

    The rates are per unit of the maneuver's ``progress`` (radians per length unit): the insertion
    depth, which grows on through the way back out while the depth falls
    (:func:`snakeopt.approach.progress`); ``phase`` is ``approach``, ``insert`` or ``return`` (a
    spatial plan is all ``insert``).
    """
    from .approach import progress

    frames = solution.frames
    if not frames or fit not in frames[0].fits:
        raise ValueError(f"the solution has no {fit!r} fit; run snakeopt.fit first")
    q0 = np.asarray(frames[0].fits[fit].q)
    n = q0.shape[0]
    if q0.ndim == 2:
        names = [f"{a}{i}" for i in range(1, n + 1) for a in ("alpha", "beta")]
        rates = [f"{a}dot{i}" for i in range(1, n + 1) for a in ("alpha", "beta")]
    else:
        names, rates = [f"q{i}" for i in range(1, n + 1)], [f"qdot{i}" for i in range(1, n + 1)]
    out = io.StringIO()
    out.write(",".join(["depth"] + names + rates + ["progress", "phase"]) + "\n")
    for f, t in zip(frames, progress(frames)):
        r = f.fits[fit]
        q = np.ravel(r.q)  # row by row: alpha1, beta1, alpha2, ...
        qdot = np.ravel(r.qdot) if r.qdot is not None else np.full(q.size, np.nan)
        phase = getattr(f, "phase", "insert")
        out.write(",".join(f"{v:.17g}" for v in np.concatenate([[f.depth], q, qdot, [t]])) + f",{phase}\n")
    return out.getvalue()


def write_joints_csv(path, solution, fit="nonlinear"):
    """Write ``joints.csv`` atomically."""
    write_atomic(path, joints_csv(solution, fit))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, str):
        return '"""' + v.replace("\\", "\\\\").replace('"""', '\\"\\"\\"') + '"""' if "\n" in v else \
            '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if hasattr(v, "tolist"):
        return _toml_value(v.tolist())
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def problem_toml(problem, note=None) -> str:
    """A problem file (TOML text) of ``problem``'s own fields (tunnels written out, so a synthesized
    problem becomes an ordinary one; a problem changed with ``with_options`` is written as changed).

    The table is the one :func:`snakeopt.problem.validate_problem` checks: loading the text gives a
    problem with the same fields.
    """
    from .problem import _Validator, _problem_table

    d = _problem_table(problem, _Validator(problem.source or "<Problem>"))
    desc = d["description"]
    if note:
        desc = (desc.rstrip() + "\n" + note) if desc else note
    lines = [f"name = {_toml_value(d['name'])}", f"description = {_toml_value(desc)}", ""]

    def table(name, t):
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in t.items())
        lines.append("")

    table("manipulator", d["manipulator"])
    table("base", d["base"])
    for t in d["tunnels"]:
        lines.append("[[tunnels]]")
        lines.extend(f"{k} = {_toml_value(t[k])}" for k in ("entrance", "heading", "width"))
        lines.append("pieces = [ " + ",\n           ".join(_toml_value(p) for p in t["pieces"]) + " ]")
        lines.append("")
    for ob in d["obstacles"]:
        lines.append("[[obstacles]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in ob.items())
        lines.append("")
    table("exterior", d["exterior"])
    table("schedule", d["schedule"])
    if "goal" in d:
        table("goal", d["goal"])
    if "start" in d:
        table("start", d["start"])
    return "\n".join(lines)


def write_problem(path, problem, note=None):
    """Write ``problem`` as a problem file atomically."""
    write_atomic(path, problem_toml(problem, note))

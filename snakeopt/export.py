"""Exports: ``joints.csv`` (one row per frame: depth, joint angles, joint velocities of one fit)."""

from __future__ import annotations

import io

import numpy as np

from .solution import write_atomic

__all__ = ["joints_csv", "write_joints_csv"]


def joints_csv(solution, fit="nonlinear") -> str:
    """The ``joints.csv`` text: header ``depth,q1..qn,qdot1..qdotn``, one row per frame.

    ``q`` are the relative joint angles theta_1..theta_n of eqs 28-30 (radians); ``qdot`` their rates
    per unit insertion depth (radians per length unit).
    """
    frames = solution.frames
    if not frames or fit not in frames[0].fits:
        raise ValueError(f"the solution has no {fit!r} fit; run snakeopt.fit first")
    n = frames[0].fits[fit].q.size
    out = io.StringIO()
    out.write(",".join(["depth"] + [f"q{i}" for i in range(1, n + 1)] + [f"qdot{i}" for i in range(1, n + 1)]) + "\n")
    for f in frames:
        r = f.fits[fit]
        qdot = r.qdot if r.qdot is not None else np.full(n, np.nan)
        out.write(",".join(f"{v:.17g}" for v in np.concatenate([[f.depth], r.q, qdot])) + "\n")
    return out.getvalue()


def write_joints_csv(path, solution, fit="nonlinear"):
    """Write ``joints.csv`` atomically."""
    write_atomic(path, joints_csv(solution, fit))

"""Certification of every frame (planner issue, item 5).

For each frame: the residual of eqs 11-12 measured on the composed curve by independent quadrature,
the orientation mismatch at every pinned boundary (C1 continuity), the largest distance of interior
points from their tunnel's centreline at the matching arclength, the minimum clearance of the whole
backbone from every obstacle and tunnel wall (a certified lower bound: exact polygon/circle distance
to a dense polyline minus its sagitta), self-intersection, the curvature bound and the motion since
the previous frame per unit depth.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely

from .clearance import sagitta
from .curve import Curve
from .exterior import wrap_angle

__all__ = ["certify_frame", "TOLERANCES"]

#: Limits a frame must meet; ``motion`` is the largest material-point displacement per unit depth.
TOLERANCES = {"residual": 1e-9, "c1_jump": 1e-9, "interior_deviation": 1e-9, "motion": 10.0}


def _leg_curve(leg):
    return Curve(leg.pieces, origin=leg.entry[0], heading=leg.entry[1])


def certify_frame(planner, frame, prev=None, spacing=1e-3):
    """Return ``frame`` with its ``certificate`` filled in (see the module docstring)."""
    pb = planner.problem
    L = pb.length
    curve = frame.curve
    legs = {(l.kind, l.index): l for l in planner.legs}
    residual = c1 = deviation = 0.0
    own_clear = math.inf
    parts = []  # (xy polyline, tunnels whose walls are skipped)
    samples = []
    for g in frame.segments:
        n = max(8, int(math.ceil((g.s1 - g.s0) / (spacing * L))) + 1)
        s = np.linspace(g.s0, g.s1, n)
        xy = curve.position(s)
        samples.append(s)
        skip = ()
        if g.role in ("base", "between"):
            target = pb.tunnels[0] if g.role == "base" else pb.tunnels[g.index + 1]
            p, th = curve.frame(g.s1)
            residual = max(residual, float(np.hypot(*(p - target.entrance))), abs(wrap_angle(th - target.heading)))
        if g.role in ("tunnel", "connector"):
            leg_curve = _leg_curve(legs[(g.role, g.index)])
            exact = leg_curve.position(s - g.s0)
            deviation = max(deviation, float(np.max(np.hypot(*(xy - exact).T))))
            th = curve.theta(np.array([g.s0, g.s1]))
            want = leg_curve.theta(np.array([0.0, g.s1 - g.s0]))
            c1 = max(c1, float(np.max(np.abs([wrap_angle(a - b) for a, b in zip(th, want)]))))
            if g.role == "tunnel":
                skip = (g.index,)
                own_clear = min(own_clear, pb.tunnels[g.index].width / 2 - deviation)
        if g.role == "between":
            th = curve.theta(np.array([g.s0]))[0]
            c1 = max(c1, abs(wrap_angle(th - legs[("connector", g.index)].entry[1])))
        parts.append((xy, skip))
    dense = np.vstack([p for p, _ in parts])
    kap = np.abs(curve.kappa(np.concatenate(samples)))
    kmax_seen = float(np.max(kap))
    k_bound = pb.max_curvature if math.isfinite(pb.max_curvature) else 1.1 * kmax_seen
    h = float(np.max(np.hypot(*np.diff(dense, axis=0).T))) if len(dense) > 1 else 0.0
    sag = sagitta(k_bound, h)
    clear = planner.field.obstacle_distance(dense) - sag if planner.field.obstacles else math.inf
    for xy, skip in parts:
        clear = min(clear, planner.field.wall_distance(xy, skip=skip) - sag)
    clear = min(clear, own_clear)
    # self-intersection: consecutive duplicate points at segment joins are removed first
    keep = np.concatenate(([True], np.hypot(*np.diff(dense, axis=0).T) > 1e-12))
    simple = bool(shapely.LineString(dense[keep]).is_simple)
    motion = 0.0
    if prev is not None and frame.depth != prev.depth:
        motion = float(np.max(np.hypot(frame.x1 - prev.x1, frame.x2 - prev.x2)) / abs(frame.depth - prev.depth))
    cert = {"residual": residual, "c1_jump": c1, "interior_deviation": deviation, "clearance": clear,
            "self_intersects": not simple, "max_kappa": kmax_seen, "motion": motion, "sagitta": sag}
    v = []
    for key in ("residual", "c1_jump", "interior_deviation", "motion"):
        if cert[key] > TOLERANCES[key]:
            v.append(f"{key} {cert[key]:.3g} > {TOLERANCES[key]:g}")
    if clear <= 0:
        v.append(f"collision: clearance {clear:.3g}")
    if not simple:
        v.append("the backbone crosses itself")
    if kmax_seen > pb.max_curvature * (1 + 1e-9):
        v.append(f"|kappa| {kmax_seen:.6g} exceeds max_curvature {pb.max_curvature:g}")
    cert["violations"] = v
    return replace(frame, certificate=cert)

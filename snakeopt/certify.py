"""Certification of every frame (planner issue, item 5; binding-constraints issue, item 3).

For each frame: the residual of eqs 11-12 measured on the composed curve by independent quadrature,
the orientation mismatch at every pinned boundary (C1 continuity), the largest distance of interior
points from their tunnel's centreline at the matching arclength, the clearance of the whole
backbone from every obstacle and tunnel wall, the curvature bound, self-intersection and the motion
since the previous frame per unit depth.

Clearance and curvature are certified between samples, with the same tolerances as the planner's
exchange loop (:data:`snakeopt.avoidance.CLEARANCE_TOL`, :data:`snakeopt.avoidance.KAPPA_RTOL`):
the clearance by branch and bound on exact chord distances minus the sagitta
(:meth:`snakeopt.clearance.Geometry.curve_clearance`), the curvature by branch and bound with the
modes' second-derivative bound (:func:`snakeopt.curve.kappa_peaks`). Every segment must keep the
problem's clearance margin; a frame the planner accepts is a frame this certificate accepts.

Like the planner's exterior solves, the certificate is scale-free: the position residual and the
interior deviation are measured in units of the manipulator length L, the clearance is certified on
the problem's geometry in units of L (``planner.unit_geometry``, tolerance ``CLEARANCE_TOL * L`` in
problem units), so a problem scaled by any factor certifies exactly like the original.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely

from .avoidance import CLEARANCE_TOL, KAPPA_RTOL
from .curve import Curve, kappa_peaks
from .pose import wrap_angle
from .solution import Certificate

__all__ = ["certify_frame", "frame_motion", "TOLERANCES"]

#: Limits a frame must meet, all scale-free: ``residual`` (positions in units of the manipulator
#: length, angles in radians), ``interior_deviation`` (units of the length), ``clearance`` (units of
#: the length, below the margin), ``motion`` (the largest material-point displacement per unit depth).
TOLERANCES = {"residual": 1e-9, "c1_jump": 1e-9, "interior_deviation": 1e-9, "motion": 10.0,
              "clearance": CLEARANCE_TOL, "kappa": KAPPA_RTOL}


def _leg_curve(leg):
    return Curve(leg.pieces, origin=leg.entry[0], heading=leg.entry[1])


def frame_motion(a, b):
    """The largest distance between a material point's positions on two frames' backbones (their
    common samples of s) per unit depth between them."""
    return float(np.max(np.hypot(b.x1 - a.x1, b.x2 - a.x2)) / abs(b.depth - a.depth))


def certify_frame(planner, frame, prev=None, spacing=1e-3):
    """Return ``frame`` with its :class:`~snakeopt.solution.Certificate` filled in (see the module docstring).

    ``spacing`` (a fraction of the manipulator length) is the sampling of the interior deviation
    and self-intersection checks; clearance and curvature refine their own samples.
    """
    pb = planner.problem
    L = pb.length
    curve = frame.curve
    geometry = getattr(planner, "unit_geometry", planner.geometry) if L != 1.0 else planner.geometry
    unit_position = curve.position if L == 1.0 else (lambda s: curve.position(s * L) / L)
    margin = pb.backbone_clearance
    kmax = pb.max_curvature
    legs = {(l.kind, l.index): l for l in planner.legs}
    residual = c1 = deviation = 0.0
    own_clear = math.inf
    kmax_seen, k_upper = 0.0, 0.0
    clear, worst_role = math.inf, ""
    roles = {"residual": "", "kappa": ""}  # the segment where each worst figure was found
    polyline = []
    br = curve.breaks
    for g in frame.segments:
        n = max(8, int(math.ceil((g.s1 - g.s0) / (spacing * L))) + 1)
        s = np.linspace(g.s0, g.s1, n)
        xy = curve.position(s)
        polyline.append(xy)
        skip = ()
        if g.role in ("base", "between", "approach"):
            if g.role == "approach":  # the tip on its route to the first entrance (snakeopt.approach)
                goal = planner.route.pose(frame.depth)[:2]
            else:
                target = pb.tunnels[0] if g.role == "base" else pb.tunnels[g.index + 1]
                goal = (target.entrance, target.heading)
            p, th = curve.frame(g.s1)
            r = max(float(np.hypot(*(p - goal[0]))) / L, abs(wrap_angle(th - goal[1])))
            if r > residual:
                residual, roles["residual"] = r, g.role
        if g.role in ("tunnel", "connector"):
            leg_curve = _leg_curve(legs[(g.role, g.index)])
            exact = leg_curve.position(s - g.s0)
            dev = float(np.max(np.hypot(*(xy - exact).T)))
            deviation = max(deviation, dev / L)
            th = curve.theta(np.array([g.s0, g.s1]))
            want = leg_curve.theta(np.array([0.0, g.s1 - g.s0]))
            c1 = max(c1, float(np.max(np.abs([wrap_angle(a - b) for a, b in zip(th, want)]))))
            if g.role == "tunnel":
                skip = tuple(f for f in range(geometry.n_features) if geometry.tunnel_of[f] == g.index)
                own_clear = min(own_clear, pb.tunnels[g.index].width / 2 - dev)
        if g.role == "between":
            th = curve.theta(np.array([g.s0]))[0]
            c1 = max(c1, abs(wrap_angle(th - legs[("connector", g.index)].entry[1])))
        # the curvature of every piece in the segment, certified between samples
        seg_upper = 0.0
        for j in np.flatnonzero((br[:-1] < g.s1 - 1e-15 * L) & (br[1:] > g.s0 + 1e-15 * L)):
            rep = kappa_peaks(curve.pieces[j], threshold=kmax if math.isfinite(kmax) else math.inf, tol=KAPPA_RTOL)
            kmax_seen, seg_upper = max(kmax_seen, rep.worst), max(seg_upper, rep.upper)
        if seg_upper > k_upper:
            k_upper, roles["kappa"] = seg_upper, g.role
        # in units of L, as the planner's exchange loop measures it; the contacts the planner reports
        # only seed the first samples (the bound is proven all the same, wherever they are)
        seeds = [u / L for a in frame.active for u in a.get("contacts", ()) if g.s0 < u < g.s1]
        rep = geometry.curve_clearance(unit_position, g.s0 / L, g.s1 / L, kbound=seg_upper * L, floor=margin / L,
                                       skip=skip, tol=CLEARANCE_TOL, seeds=seeds)
        if rep.lower * L < clear:
            clear, worst_role = rep.lower * L, g.role
    clear = min(clear, own_clear)
    dense = np.vstack(polyline)
    # self-intersection: consecutive duplicate points at segment joins are removed first
    keep = np.concatenate(([True], np.hypot(*np.diff(dense, axis=0).T) > 1e-12 * L))
    simple = bool(shapely.LineString(dense[keep]).is_simple)
    motion = 0.0
    if prev is not None and frame.depth != prev.depth:
        motion = frame_motion(prev, frame)
    cert = {"residual": residual, "c1_jump": c1, "interior_deviation": deviation, "clearance": clear,
            "self_intersects": not simple, "max_kappa": kmax_seen, "kappa_bound": k_upper, "motion": motion,
            "margin": margin}
    v = []
    for key in ("residual", "c1_jump", "interior_deviation", "motion"):
        if cert[key] > TOLERANCES[key]:
            where = f" ({roles['residual']} segment)" if key == "residual" and roles["residual"] else ""
            v.append(f"{key} {cert[key]:.3g} > {TOLERANCES[key]:g}{where}")
    if clear <= 0:
        v.append(f"collision: clearance {clear:.3g} ({worst_role} segment)")
    elif clear < margin - CLEARANCE_TOL * L:
        v.append(f"clearance {clear:.10g} below the margin {margin:g} ({worst_role} segment)")
    if not simple:
        v.append("the backbone crosses itself")
    if math.isfinite(kmax) and k_upper > kmax * (1 + KAPPA_RTOL):
        v.append(f"|kappa| {max(kmax_seen, k_upper):.10g} exceeds max_curvature {kmax:g} ({roles['kappa']} segment)")
    cert["violations"] = tuple(v)
    return replace(frame, certificate=Certificate(cert))

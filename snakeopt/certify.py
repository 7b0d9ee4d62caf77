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

In space (:func:`certify3`, below) the same checks are made on a
:class:`~snakeopt.solution3.SpatialFrame` with exact 3D geometry: the end position and tangent of
each two-ended exterior segment, the interiors on their legs, the clearance from the obstacles and
from every tube's wall (:func:`snakeopt.curve3.lipschitz_minimum`, the second-order bound), the
curvature bound, the tube's self-distance and the motion since the previous frame; both planners
certify every frame through this module (the stepper's ``certified``, :mod:`snakeopt.stepper`).

Like the planner's exterior solves, the planar certificate is scale-free: the position residual and the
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
from .curve3 import SpatialCurve, kept_positions, lipschitz_minimum, self_distance
from .obstacle3 import nearest_distance
from .path import layout, tunnel_leg
from .pose import wrap_angle
from .solution import Certificate
from .problem3 import SpatialProblem
from .solution3 import CLEARANCE_TOL3, KAPPA_RTOL as KAPPA_RTOL3, MOTION_TOL, OFFSET_TOL, RESIDUAL_TOL, Certificate3, SpatialFrame
from .tunnel3 import NEAREST_PAIRS, SpatialTunnel, distance_bounds, nearest_on_curve

__all__ = ["certify_frame", "frame_motion", "TOLERANCES", "certify3", "tube_wall_distance", "TubeWall", "wall_distance",
           "motion_rate", "MOTION_SAMPLES", "SELF_CELLS"]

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


# -- in space -------------------------------------------------------------------------------
def _even_positions(curve, samples):
    """``curve.position`` at ``samples`` even arc lengths over its length, shape (samples, 3), read-only
    (:func:`snakeopt.curve3.kept_positions`: a frame's are the next frame's previous ones)."""
    return kept_positions(curve, np.linspace(0.0, curve.length, samples))


#: Even samples of the certificate's motion check, shared with its clearance check's first samples.
MOTION_SAMPLES = 1025


def motion_rate(curve, previous, ddepth, samples=MOTION_SAMPLES):
    """The largest distance between a material point's positions on two backbones (``samples``
    even arc lengths over the whole length) per unit depth between them."""
    return float(np.max(np.linalg.norm(_even_positions(curve, samples) - _even_positions(previous, samples), axis=1))
                 / abs(ddepth))


def tube_wall_distance(tunnel: SpatialTunnel, points, tol=1e-12, above=None):
    """Distance of points (shape (m, 3)) from the tube's wall, a thin surface at width / 2 from the
    centreline between its two end rims; shape (m,).

    Where the nearest centreline point is inside the tunnel the distance is |d - width / 2|;
    where it is an end, the distance to that end's rim circle. With ``above``, a point whose
    distance is certainly at least ``above`` is not refined: its value is a lower bound of its
    distance, itself at least ``above`` (|d - width / 2| over the bracket of d, which is no more
    than the rim's distance either; :func:`snakeopt.tunnel3.distance_bounds`); the others are
    exact to ``tol`` as without it.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    h = tunnel.width / 2
    if above is None:
        d, u = nearest_on_curve(tunnel.centreline, P, tol, tunnel.max_curvature)
        out, exact = np.abs(d - h), np.ones(P.shape[0], dtype=bool)
    else:
        d, u, lo = distance_bounds(tunnel.centreline, P, tol, tunnel.max_curvature, away=(h, above))
        inside, outside = d <= h - above, lo >= h + above
        out = np.where(inside, h - d, np.where(outside, lo - h, np.abs(d - h)))
        exact = ~(inside | outside)
    for end in (0.0, tunnel.length):
        at = exact & (np.abs(u - end) <= 1e-12)
        if np.any(at):
            R, c = tunnel.pose(np.array([end]))
            t = R[0][:, 2]
            rel = P[at] - c[0]
            axial = rel @ t
            radial = np.linalg.norm(rel - np.outer(axial, t), axis=1)
            out[at] = np.hypot(axial, radial - h)
    return out


class TubeWall:
    """The wall of one tube, its pieces' geometry computed once: :meth:`distance` of points from it.

    The distance is :func:`snakeopt.certify.tube_wall_distance`'s: |d - width / 2| where the nearest
    centreline point (distance d) is inside the tunnel, the end rim's distance where it is an end;
    in closed form for lines and arcs (a tunnel with a helix is passed to tube_wall_distance).
    """

    def __init__(self, tunnel):
        self.tunnel = tunnel
        self.exact = not any(p.torsion != 0.0 and p.curvature != 0.0 for p in tunnel.pieces)
        br = tunnel.breaks
        R, x = tunnel.pose(br)
        self.length, self.half = tunnel.length, tunnel.width / 2
        self.ends = ((R[0][:, 2], x[0]), (R[-1][:, 2], x[-1]))
        pieces = []
        for j, p in enumerate(tunnel.pieces):
            t0, x0 = R[j][:, 2], x[j]
            if p.curvature == 0.0:
                pieces.append((p.length, 0.0, t0, x0, None, None, None, None))
                continue
            # R' = R [kappa1, kappa2, 0]^ with (kappa1, kappa2) = k (-sin phi, cos phi) turns t toward
            # m = cos(phi) n1 + sin(phi) n2: the arc is c - rho m cos(psi) + rho t0 sin(psi), psi in [0, k l]
            m = R[j] @ np.array([math.cos(p.direction), math.sin(p.direction), 0.0])
            rho = 1.0 / p.curvature
            c = x0 + rho * m
            x1 = c - rho * m * math.cos(p.curvature * p.length) + rho * t0 * math.sin(p.curvature * p.length)
            pieces.append((p.length, p.curvature, t0, x0, m, c, np.cross(t0, m), x1))
        # the lines' and the arcs' data stacked, for one numpy pass over each kind; the columns put
        # back in the pieces' order (argmin then breaks ties as the tunnel's order does)
        lines = [j for j, p in enumerate(pieces) if p[1] == 0.0]
        arcs = [j for j, p in enumerate(pieces) if p[1] != 0.0]
        self._columns = np.argsort(np.array(lines + arcs, dtype=int))
        self._lines = tuple(np.array([pieces[j][i] for j in lines], dtype=float) for i in range(4)) if lines else None
        self._arcs = tuple(np.array([pieces[j][i] for j in arcs], dtype=float) for i in range(8)) if arcs else None
        self._starts = br[:-1]

    def distance(self, points):
        """Distance of points (shape (m, 3)) from the wall, shape (m,); in blocks of at most
        NEAREST_PAIRS (point, piece) pairs."""
        X = np.asarray(points, dtype=float).reshape(-1, 3)
        if not self.exact:
            return tube_wall_distance(self.tunnel, X)
        block = max(1, NEAREST_PAIRS // len(self.tunnel.pieces))
        if X.shape[0] > block:
            return np.concatenate([self._distance(X[i:i + block]) for i in range(0, X.shape[0], block)])
        return self._distance(X)

    def _distance(self, X):
        # differences first, then norms (the expanded |X|^2 - 2 X.x0 + |x0|^2 loses all digits of a
        # distance near 0: 1e-8 off on the centreline)
        d, u = [], []
        if self._lines is not None:
            ell, _, t0, x0 = self._lines
            rel = X[:, None, :] - x0[None]  # (m, pieces, 3)
            along = np.einsum("mpi,pi->mp", rel, t0)
            s = np.clip(along, 0.0, ell[None])
            d.append(np.linalg.norm(rel - s[:, :, None] * t0[None], axis=2))
            u.append(s)
        if self._arcs is not None:
            ell, k, t0, x0, m, c, bn, x1 = self._arcs
            rel = X[:, None, :] - c[None]
            a = -np.einsum("mpi,pi->mp", rel, m)
            b = np.einsum("mpi,pi->mp", rel, t0)
            z = np.einsum("mpi,pi->mp", rel, bn)
            psi = np.mod(np.arctan2(b, a), 2 * math.pi)
            on = psi <= (k * ell)[None]
            d0 = np.linalg.norm(X[:, None, :] - x0[None], axis=2)
            d1 = np.linalg.norm(X[:, None, :] - x1[None], axis=2)
            # off the arc's angles the nearest point is an end (the distance grows with the angle between)
            d.append(np.where(on, np.hypot(z, np.hypot(a, b) - 1.0 / k[None]), np.minimum(d0, d1)))
            u.append(np.where(on, psi / k[None], np.where(d0 <= d1, 0.0, ell[None])))
        D = np.concatenate(d, axis=1)[:, self._columns]
        j = np.argmin(D, axis=1)
        rows = np.arange(X.shape[0])
        best = D[rows, j]
        uu = np.concatenate(u, axis=1)[:, self._columns][rows, j] + self._starts[j]
        out = np.abs(best - self.half)
        L = self.length
        for (t, c), at in zip(self.ends, (uu <= 1e-12 * L, uu >= L * (1 - 1e-12))):
            if np.any(at):
                rel = X[at] - c
                axial = rel @ t
                radial = np.linalg.norm(rel - np.outer(axial, t), axis=1)
                out[at] = np.hypot(axial, radial - self.half)
        return out


_WALLS = {}  # id(tunnel) -> (tunnel, TubeWall): a tunnel's wall built once (the tunnel kept alive)


def wall_distance(tunnel, points):
    """Distance of points (shape (m, 3)) from a tube's wall (:class:`TubeWall`, built once per
    tunnel), shape (m,): :func:`tube_wall_distance`'s, in closed form for lines and arcs."""
    key = id(tunnel)
    if key not in _WALLS or _WALLS[key][0] is not tunnel:
        if len(_WALLS) > 256:
            _WALLS.clear()
        _WALLS[key] = (tunnel, TubeWall(tunnel))
    return _WALLS[key][1].distance(points)



#: The first grid of :func:`certify3`'s self-distance check: SELF_CELLS^2 / 2 cells, each closed once its
#: bound passes the floor, so the certified value reported is a lower bound above the floor rather
#: than the nearest distance itself (256 cells: 9.5 ms a frame, 64: 3.3 ms).
SELF_CELLS = 64


def certify3(problem: SpatialProblem, frame: SpatialFrame, previous: SpatialFrame | None = None,
             legs=None) -> Certificate3:
    """Check one frame with exact geometry (and its motion from ``previous``, when given).

    ``legs`` is the tip's path the frame was planned on (:func:`snakeopt.planner3.spatial_path`; needed with several
    tunnels, built for one). The segments are eq 10's at the frame's depth
    (:func:`snakeopt.path.layout`):

    - residual: each two-ended exterior segment's end position and tangent (the base's, and each
      between segment's) against the entrance it ends at (<= RESIDUAL_TOL);
    - interior_offset: the largest distance of an interior's samples (257 a segment) from the
      point at the same arc length along its leg: a tunnel's centreline, or the connector the tip
      is still on (<= OFFSET_TOL; at least their distance from the centreline); the free tip past
      the last exit has no end constraint;
    - clearance: the backbone's distance from the obstacles, certified between samples by
      :func:`lipschitz_minimum` (>= margin - CLEARANCE_TOL3);
    - wall_clearance: the distance of the exterior segments and the connectors from every tube's
      wall, and of each tunnel's interior from the other tubes' walls (the same way), and each
      interior's own (width / 2 less its offset) (>= margin - CLEARANCE_TOL3);
    - max_kappa: the largest |kappa| sampled (<= max_curvature (1 + KAPPA_RTOL3));
    - self_clearance: half the smallest distance between two backbone points pi / K or more apart
      in arc length (K = max_curvature (1 + KAPPA_RTOL3), or the largest |kappa| sampled without a
      bound), certified by :func:`snakeopt.curve3.self_distance`: the arm's body, a tube of radius
      margin, is free of itself when this is >= margin - CLEARANCE_TOL3 and K margin < 1;
    - motion: the largest distance between a material point's positions in ``previous`` and here
      (MOTION_SAMPLES, 1025) per unit depth (<= MOTION_TOL, the planar certificate's): a branch switch
      between frames (a jump of the base segment) is a failure, not a motion.

    Raises
    ------
    ValueError
        A problem with several tunnels without ``legs``.
    """
    if legs is None:
        if len(problem.tunnels) > 1:
            raise ValueError("certify3 needs the path (legs = spatial_path(problem)) for several tunnels")
        legs = (tunnel_leg(problem.tunnels[0], 0, 0.0),)  # the path of one tunnel
    tunnels, L, c = problem.tunnels, problem.length, frame.curve
    segs = layout(L, legs, frame.depth)
    floor = problem.margin + 1e-6
    residual = interior_offset = 0.0
    own_wall = math.inf

    kb = c.kappa_bound()

    def walls(a, b, skip=None):
        if not b > a:
            return math.inf
        # a wall distance above the floor by the first samples' spacing closes their interval (the
        # Lipschitz bound): such points are left at a lower bound of theirs (tube_wall_distance),
        # which keeps the second-order bound a bound (it grows with the values; the wall, its rims
        # included, is a closed set)
        n0 = 256
        above = floor + (b - a) / n0
        return lipschitz_minimum(c, lambda X: np.min([tube_wall_distance(t, X, above=above)
                                                      for i, t in enumerate(tunnels) if i != skip], axis=0),
                                 a, b, floor, CLEARANCE_TOL3 / 10, n0=n0, kappa=kb)[0]

    wall = math.inf
    for role, kind, s0, s1, leg in segs:
        if role in ("base", "between"):
            t = tunnels[0 if role == "base" else leg.index + 1]
            R, x = c.pose(np.array([s1]))
            residual = max(residual, float(np.max(np.abs(x[0] - t.entrance))),
                           float(np.linalg.norm(np.cross(R[0][:, 2], t.direction))))
        if kind == "interior":
            si = np.linspace(s0, s1, 257)
            if role == "tunnel":
                want = tunnels[leg.index].point(si - s0)
            else:  # the connector the tip is on: its own curve from the exit it leaves
                want = SpatialCurve(leg.pieces, leg.entry[1], leg.entry[0]).position(si - s0)
            off = float(np.max(np.linalg.norm(c.position(si) - want, axis=1)))
            interior_offset = max(interior_offset, off)
            if role == "tunnel":
                own_wall = min(own_wall, tunnels[leg.index].width / 2 - off)
                if len(tunnels) > 1:
                    wall = min(wall, walls(s0, s1, skip=leg.index))
                continue
        wall = min(wall, walls(s0, s1))
    wall = min(wall, own_wall)
    clearance = math.inf
    if problem.obstacles:
        clearance = lipschitz_minimum(c, lambda X: nearest_distance(problem.obstacles, X), 0.0, c.length, floor,
                                      CLEARANCE_TOL3 / 10, n0=MOTION_SAMPLES - 1, kappa=c.kappa_bound(),
                                      first=_even_positions(c, MOTION_SAMPLES))[0]
    kap = float(np.max(np.linalg.norm(c.kappa(np.linspace(0.0, L, 4097)), axis=1)))
    K = (problem.max_curvature if math.isfinite(problem.max_curvature) else kap) * (1 + KAPPA_RTOL3)
    own = math.inf
    if K > 0:
        own, _, pair = self_distance(c, K, 2 * problem.margin + 2e-6, CLEARANCE_TOL3 / 5, n0=SELF_CELLS)
        own /= 2
    motion = 0.0
    if previous is not None and previous.depth != frame.depth:
        motion = motion_rate(c, previous.curve, frame.depth - previous.depth)
    failures = []
    if not residual <= RESIDUAL_TOL:
        failures.append(f"end constraints off by {residual:.3e} (> {RESIDUAL_TOL:g})")
    if not interior_offset <= OFFSET_TOL:
        failures.append(f"interior {interior_offset:.3e} off the centreline")
    if not clearance >= problem.margin - CLEARANCE_TOL3:
        failures.append(f"clearance {clearance:.6g} below the margin {problem.margin:.6g}")
    if not wall >= problem.margin - CLEARANCE_TOL3:
        failures.append(f"clearance from the tube wall {wall:.6g} below the margin {problem.margin:.6g}")
    if not kap <= problem.max_curvature * (1 + KAPPA_RTOL3):
        failures.append(f"|kappa| {kap:.6g} above the bound {problem.max_curvature:.6g}")
    if not K * problem.margin < 1:
        failures.append(f"the curvature bound {K:.6g} times the margin {problem.margin:.6g} is not below 1: "
                        f"the arm's body (a tube of radius margin) may fold on itself")
    if not own >= problem.margin - CLEARANCE_TOL3:
        failures.append(f"the backbone comes within {2 * own:.6g} of itself near s = {pair[0] / L:.4g} and "
                        f"{pair[1] / L:.4g} (the arm's body, radius margin {problem.margin:.6g}, meets itself)")
    if not motion <= MOTION_TOL:
        failures.append(f"material points move {motion:.4g} per unit depth since the previous frame (> {MOTION_TOL:g}): "
                        f"a jump; a finer schedule may help")
    return Certificate3(residual, interior_offset, clearance, wall, kap, tuple(failures), motion, own)

"""Spatial insertion through one tunnel: the base segment and the interior, stepped in depth.

At insertion depth d the backbone s in [0, L] is the ``base`` exterior segment of length L - d
from the base frame to the tunnel's entrance (the spatial eqs 11-12 of :mod:`snakeopt.exterior3`:
end position and tangent, roll free) and the ``tunnel`` interior of length d, the tunnel's
curvature as a travelling wave turned by the roll the base segment arrives with
(:meth:`snakeopt.tunnel3.SpatialTunnel.body_kappa`). The first step tries the planar planner's
cold starts and keeps the lowest bending energy; each later step starts IPOPT from the previous
step's coefficients; every frame is certified (:func:`certify3`).

Past the tunnel's length T the tip leaves the exit as the ``tip``: a free-ended exterior segment of
length d - T (:class:`snakeopt.exterior3.SpatialExteriorNLP` with ``free_end``) from the exit frame
the roll gives the interior, its objective the bending energy plus the goal's penalty
(goal_weight / L^3) |x(L) - goal|^2, the planar tip's objective over L. It is solved after the base
segment at each depth (the base does not depend on it), warm from the previous step's tip and
straight where it first appears.

This is the spatial stepper for the base, tunnel and tip phases of one tunnel (problems from
:mod:`snakeopt.problem3`); the connector and between segments and several tunnels are the planar
planner's, still to be made dimension-generic (issue 15's notes say where this stands).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .continuation import continue_in_depth, screen_jump, stands_out
from .curve3 import HelixPiece, ModalPiece3, SpatialCurve, lipschitz_minimum, planar_frame, self_distance
from .errors import PlanningError
from .exterior import initial_guess
from .exterior3 import SpatialExteriorNLP, solve_exterior3
from .modes import mode_family
from .obstacle3 import Cylinder, Prism, nearest_distance
from .planner import cached_nlp
from .problem3 import SpatialProblem
from .solution3 import (CLEARANCE_TOL3, KAPPA_RTOL, MIN_SPAN, MOTION_TOL, OFFSET_TOL, RESIDUAL_TOL, Certificate3,
                        SpatialFrame, SpatialSolution)
from .tunnel3 import SpatialTunnel, arc, line, nearest_on_curve

__all__ = ["SpatialProblem", "SpatialFrame", "Certificate3", "SpatialSolution", "plan3", "solve_spatial", "certify3",
           "embed_problem", "spatial_nlp", "frame_depths", "tube_wall_distance", "RESIDUAL_TOL", "CLEARANCE_TOL3"]


def _roll(R_end, R_tunnel):
    """The roll psi with R_end = R_tunnel Rz(psi) (the tangents agree)."""
    M = R_tunnel.T @ R_end
    return math.atan2(M[1, 0], M[0, 0])


def _interior_pieces(tunnel, depth, roll):
    """The tunnel's pieces over [0, depth], bending directions turned by -roll (body curvature)."""
    out, b = [], tunnel.breaks
    for j, p in enumerate(tunnel.pieces):
        lo, hi = b[j], min(depth, b[j + 1])
        if hi > lo:
            out.append(HelixPiece(hi - lo, p.curvature, p.torsion, p.direction - roll))
    return out


def _first_guesses(problem, length, periods=(1, 2, 3)):
    """Buckled first guesses (:func:`snakeopt.exterior.initial_guess`, both branches of eq 8 for
    each number of periods, as the planar planner's cold starts) in the plane that holds the base
    tangent and the entrance: the base frame turned about its tangent by psi so that the entrance
    has no n1' component, each planar guess bending in (n2', t) as kappa1' (toward -n2'), then
    turned back, kappa = Rz(psi) (kappa1', 0). A planar problem has psi = 0. Where the entrance is
    on the base tangent's line every plane through it holds it: the guesses bend in the base's
    (n2, t) plane and, unless the problem is planar, also in its (n1, t) plane (a planar maze's walls
    are then left by its loops, out of their plane). Shape (k, 2 count)."""
    R0 = problem.base_frame
    d = R0.T @ (problem.tunnel.entrance - problem.base_point)
    tT = R0.T @ problem.tunnel.direction
    on_axis = math.hypot(d[0], d[1]) < 1e-12
    psis = [0.0] if problem.planar else [0.0, math.pi / 2] if on_axis else [math.atan2(-d[0], d[1])]
    out = []
    for psi in psis:
        c, s = math.cos(psi), math.sin(psi)
        dp = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
        tp = np.array([c * tT[0] + s * tT[1], -s * tT[0] + c * tT[1], tT[2]])
        target = (math.atan2(-tp[1], tp[2]), -dp[1], dp[2])
        for k in periods:
            for branch in (+1, -1):
                a = initial_guess(problem.family, length, target, branch, periods=k)
                z = np.concatenate([c * a, s * a])
                if not any(np.allclose(z, y, rtol=0, atol=1e-12) for y in out):
                    out.append(z)
    return np.array(out)


def _energy(family, length, z):
    n = family.count
    M = family.energy_matrix(length)
    return float(z[:n] @ M @ z[:n] + z[n:] @ M @ z[n:])


def solve_spatial(problem: SpatialProblem, nlp: SpatialExteriorNLP | None = None, progress=None) -> SpatialSolution:
    """Plan and certify every frame (:func:`plan3`) as a :class:`SpatialSolution` (what
    ``snakeopt solve`` writes as solution.json).

    Raises
    ------
    PlanningError
        As :func:`plan3`.
    """
    t0 = time.perf_counter()
    frames = plan3(problem, nlp, certify=True, progress=progress)
    return SpatialSolution(problem.name, frames, problem.length, problem.margin, problem.max_curvature, True,
                           f"{len(frames)} frames planned and certified", time.perf_counter() - t0)


def plan3(problem: SpatialProblem, nlp: SpatialExteriorNLP | None = None, certify=True, progress=None):
    """Plan the insertion: one certified :class:`SpatialFrame` per depth.

    ``progress(k, n)``, when given, is called after frame k of n. ``nlp`` is the base segment's;
    the free tip's is :func:`spatial_nlp` ``(family, free_end=True)``. The depths are
    :func:`frame_depths`.

    A warm step that fails is halved (:func:`snakeopt.continuation.continue_in_depth`); a step
    whose motion stands out from the step before's is screened for a jump
    (:func:`snakeopt.continuation.screen_jump`).

    Raises
    ------
    PlanningError
        An exterior solve fails (the message names the step and depth), the shape jumps (a snap:
        the message names the two depths) or a frame fails its certificate.
    """
    nlp = nlp or spatial_nlp(problem.family)
    tunnel, L, T = problem.tunnel, problem.length, problem.tunnel.length
    frames = []
    depths = frame_depths(problem)

    def solve(d, z0, lam0=None, offset=None):
        try:
            return solve_exterior3(nlp, problem.obstacles, L - d, problem.base_frame, problem.base_point,
                                   tunnel.entrance, tunnel.direction, z0, margin=problem.margin,
                                   kmax=problem.max_curvature, planar=problem.planar, lam0=lam0, offset=offset)
        except PlanningError as exc:
            raise PlanningError(f"segment base: {exc}") from None

    def solve_tip(d, base, tip0):
        # the free tip from the exit frame the base segment's roll gives the interior: warm from
        # the previous step's tip, straight where the tip first appears
        R, x = _frame_curve(problem, _coeffs(base), d)[0].end_pose()
        goal, w = (problem.goal, problem.goal_weight / L**3) if problem.goal is not None else (x, 0.0)
        try:
            return solve_exterior3(spatial_nlp(problem.family, free_end=True), problem.obstacles, d - T, R, x, goal,
                                   R[:, 2], None if tip0 is None else _coeffs(tip0), margin=problem.margin,
                                   kmax=problem.max_curvature, planar=problem.planar,
                                   lam0=None if tip0 is None else tip0.multipliers, goal_weight=w)
        except PlanningError as exc:
            raise PlanningError(f"segment tip (free end): {exc}") from None

    def advance(d, base, tip0=None):
        # the state of a depth: (base result, tip result or None); the tip solved after the base,
        # whose roll sets the exit frame it starts from
        return base, (solve_tip(d, base, tip0) if d > T else None)

    shapes = {}

    def shape(state, d):
        # _frame_curve for the last few (state, depth): the branch screen and the frames share them
        tip = None if state[1] is None else _coeffs(state[1])
        key = (float(d), _coeffs(state[0]).tobytes(), None if tip is None else tip.tobytes())
        if key not in shapes:
            if len(shapes) >= 4:
                shapes.pop(next(iter(shapes)))
            shapes[key] = _frame_curve(problem, _coeffs(state[0]), d, tip)
        return shapes[key]

    def warm(d0, state0, d1):
        # a warm step that lands on another branch (a jump of the shape) is refused like a failed
        # one, so that the continuation halves it (129 samples: a screen; the certificate's 4097 decide)
        base0, tip0 = state0
        state = advance(d1, solve(d1, _coeffs(base0), base0.multipliers, base0.offset), tip0)
        moved = rate(state0, d0, state, d1)
        if not moved <= MOTION_TOL:
            raise PlanningError(f"exterior segment: the solution moved {moved:.4g} per unit depth from depth {d0:.6g} "
                                f"(> {MOTION_TOL:g}): another branch")
        return state

    def rate(state_a, da, state_b, db):
        return _motion(shape(state_b, db)[0], shape(state_a, da)[0], db - da, samples=129)

    state, previous_rate = None, None
    for k, d in enumerate(depths):
        t0 = time.perf_counter()
        l = L - d
        try:
            if state is None:
                # a cold start: every first guess, the lowest bending energy kept
                found, last = [], None
                for z0 in _first_guesses(problem, l):
                    try:
                        found.append(solve(d, z0))
                    except PlanningError as exc:
                        last = exc
                if not found:
                    raise last
                state = advance(d, min(found, key=lambda r: _energy(problem.family, l, _coeffs(r))))
            else:
                last, d0 = state, frames[-1].depth
                state = continue_in_depth(warm, d0, d, last)
                moved = rate(last, d0, state, d)
                if stands_out(moved, previous_rate):
                    screen_jump(warm, rate, d0, last, d, state, moved, MOTION_TOL)
                previous_rate = moved
        except PlanningError as exc:
            # a solve names its segment; a motion refused or a jump is the whole backbone's
            msg = str(exc)
            where = "" if msg.startswith("segment") else "segments base and tip: " if d > T else "segment base: "
            raise PlanningError(f"step {k} (depth {d:.6g}), {where}{msg}") from None
        res, tip = state
        curve, roll = shape(state, d)
        parts = (res,) if tip is None else (res, tip)
        frame = SpatialFrame(float(d), res.coeffs1, res.coeffs2, roll, curve, sum(r.iterations for r in parts),
                             sum(r.active for r in parts), time.perf_counter() - t0,
                             settled=all(r.settled for r in parts),
                             tip_coeffs1=None if tip is None else tip.coeffs1,
                             tip_coeffs2=None if tip is None else tip.coeffs2)
        if certify:
            cert = certify3(problem, frame, frames[-1] if frames else None)
            if not cert.ok:
                raise PlanningError(f"step {k} (depth {d:.6g}): the frame fails its certificate: {'; '.join(cert.failures)}")
            frame = replace(frame, certificate=cert)
        frames.append(frame)
        if progress is not None:
            progress(k + 1, len(depths))
    return tuple(frames)


def frame_depths(problem: SpatialProblem):
    """The depths of the frames, shape (steps,): the schedule's, with a depth less than
    :data:`snakeopt.solution3.MIN_SPAN` x L past the tunnel's exit put at the exit (a tip shorter
    than that is the rounding of ``linspace``, e.g. 0.30000000000000004 for an exit at 0.3)."""
    d, T = problem.depths(), problem.tunnel.length
    return np.where((d > T) & (d - T <= MIN_SPAN * problem.length), T, d)


def spatial_nlp(family, free_end=False) -> SpatialExteriorNLP:
    """The spatial exterior NLP of a mode family (``free_end``: the tip's), built on first use and
    kept in the planar planner's process-wide cache (:data:`snakeopt.planner._NLP_CACHE`, at most
    :data:`snakeopt.planner.NLP_CACHE_SIZE` NLPs of either kind): building one (about 8 s) costs far
    more than a plan's steps."""
    return cached_nlp(("spatial", family, bool(free_end)), lambda: SpatialExteriorNLP(family, free_end=free_end))


def _coeffs(res):
    """A spatial exterior result's coefficients (a, b) as one vector, shape (2 count,)."""
    return np.concatenate([res.coeffs1, res.coeffs2])


def _frame_curve(problem, z, depth, tip=None):
    """The backbone at ``depth`` from the base segment's coefficients z (shape (2 count,)): the
    modal base segment, then the tunnel's interior turned by the roll it arrives with, then the
    free tip's modal segment from its coefficients ``tip`` (shape (2 count,)) where given (depth
    past the tunnel's length; without it the curve ends at the exit); (curve, roll)."""
    n, l = problem.family.count, problem.length - depth
    base = ModalPiece3(problem.family, np.asarray(z[:n], dtype=float), np.asarray(z[n:], dtype=float), l)
    R_end = base.pose(np.array([l]))[0][0]
    roll = _roll(problem.base_frame @ R_end, problem.tunnel.pose(np.array(0.0))[0])
    pieces = (base, *_interior_pieces(problem.tunnel, depth, roll))
    if tip is not None:
        tip = np.asarray(tip, dtype=float)
        pieces += (ModalPiece3(problem.family, tip[:n], tip[n:], depth - problem.tunnel.length),)
    return SpatialCurve(pieces, problem.base_point, problem.base_frame), roll


def _motion(curve, previous, ddepth, samples=4097):
    """The largest distance between a material point's positions on two backbones (``samples``
    even arc lengths over the whole length) per unit depth between them."""
    sm = np.linspace(0.0, curve.length, samples)
    return float(np.max(np.linalg.norm(curve.position(sm) - previous.position(sm), axis=1)) / abs(ddepth))


def tube_wall_distance(tunnel: SpatialTunnel, points, tol=1e-12):
    """Distance of points (shape (m, 3)) from the tube's wall, a thin surface at width / 2 from the
    centreline between its two end rims; shape (m,).

    Where the nearest centreline point is inside the tunnel the distance is |d - width / 2|;
    where it is an end, the distance to that end's rim circle.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    d, u = nearest_on_curve(tunnel.centreline, P, tol, tunnel.max_curvature)
    h = tunnel.width / 2
    out = np.abs(d - h)
    for end in (0.0, tunnel.length):
        at = np.abs(u - end) <= 1e-12
        if np.any(at):
            R, c = tunnel.pose(np.array([end]))
            t = R[0][:, 2]
            rel = P[at] - c[0]
            axial = rel @ t
            radial = np.linalg.norm(rel - np.outer(axial, t), axis=1)
            out[at] = np.hypot(axial, radial - h)
    return out


def certify3(problem: SpatialProblem, frame: SpatialFrame, previous: SpatialFrame | None = None) -> Certificate3:
    """Check one frame with exact geometry (and its motion from ``previous``, when given).

    - residual: the base segment's end position and tangent against the entrance's (<= RESIDUAL_TOL);
    - interior_offset: the largest distance of the interior's samples (257) from the centreline
      point at the same arc length into the tunnel, as in the plane (<= OFFSET_TOL; at least their
      distance from the centreline); the free tip past the exit has no end constraint;
    - clearance: the backbone's distance from the obstacles, certified between samples by
      :func:`lipschitz_minimum` (>= margin - CLEARANCE_TOL3);
    - wall_clearance: the base segment's and the free tip's distance from the tube wall (the same
      way) and the interior's (width / 2 less its offset) (>= margin - CLEARANCE_TOL3);
    - max_kappa: the largest |kappa| sampled (<= max_curvature (1 + KAPPA_RTOL));
    - self_clearance: half the smallest distance between two backbone points pi / K or more apart
      in arc length (K = max_curvature (1 + KAPPA_RTOL), or the largest |kappa| sampled without a
      bound), certified by :func:`snakeopt.curve3.self_distance`: the arm's body, a tube of radius
      margin, is free of itself when this is >= margin - CLEARANCE_TOL3 and K margin < 1;
    - motion: the largest distance between a material point's positions in ``previous`` and here
      (4097 samples) per unit depth (<= MOTION_TOL, the planar certificate's): a branch switch
      between frames (a jump of the base segment) is a failure, not a motion.
    """
    tunnel, L, c = problem.tunnel, problem.length, frame.curve
    l = L - frame.depth
    R, x = c.pose(np.array([l]))
    residual = max(float(np.max(np.abs(x[0] - tunnel.entrance))),
                   float(np.linalg.norm(np.cross(R[0][:, 2], tunnel.direction))))
    interior_offset = 0.0
    T = tunnel.length
    tip = frame.has_tip
    if frame.depth > 0:
        si = np.linspace(l, l + min(frame.depth, T), 257)
        # each material point against the centreline point at its own arc length into the tunnel:
        # the travelling wave itself, and an upper bound on the distance from the centreline
        interior_offset = float(np.max(np.linalg.norm(c.position(si) - tunnel.point(si - l), axis=1)))
    floor = problem.margin + 1e-6
    clearance = math.inf
    if problem.obstacles:
        clearance = lipschitz_minimum(c, lambda X: nearest_distance(problem.obstacles, X), 0.0, L, floor,
                                      CLEARANCE_TOL3 / 10)[0]
    wall = (lipschitz_minimum(c, lambda X: tube_wall_distance(tunnel, X), 0.0, l, floor, CLEARANCE_TOL3 / 10)[0]
            if l > 0 else math.inf)
    if tip:
        wall = min(wall, lipschitz_minimum(c, lambda X: tube_wall_distance(tunnel, X), l + T, L, floor,
                                           CLEARANCE_TOL3 / 10)[0])
    if frame.depth > 0:
        wall = min(wall, tunnel.width / 2 - interior_offset)
    kap = float(np.max(np.linalg.norm(c.kappa(np.linspace(0.0, L, 4097)), axis=1)))
    K = (problem.max_curvature if math.isfinite(problem.max_curvature) else kap) * (1 + KAPPA_RTOL)
    own = math.inf
    if K > 0:
        own, _, pair = self_distance(c, K, 2 * problem.margin + 2e-6, CLEARANCE_TOL3 / 5)
        own /= 2
    motion = 0.0
    if previous is not None and previous.depth != frame.depth:
        motion = _motion(c, previous.curve, frame.depth - previous.depth)
    failures = []
    if not residual <= RESIDUAL_TOL:
        failures.append(f"end constraints off by {residual:.3e} (> {RESIDUAL_TOL:g})")
    if not interior_offset <= OFFSET_TOL:
        failures.append(f"interior {interior_offset:.3e} off the centreline")
    if not clearance >= problem.margin - CLEARANCE_TOL3:
        failures.append(f"clearance {clearance:.6g} below the margin {problem.margin:.6g}")
    if not wall >= problem.margin - CLEARANCE_TOL3:
        failures.append(f"clearance from the tube wall {wall:.6g} below the margin {problem.margin:.6g}")
    if not kap <= problem.max_curvature * (1 + KAPPA_RTOL):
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


def embed_problem(problem, depth=None, steps=None) -> SpatialProblem:
    """A planar :class:`snakeopt.problem.Problem` with one tunnel as a spatial one in the plane x3 = 0.

    Circles become cylinders and polygons prisms, both 10 lengths tall about x3 = 0; the tunnel's arcs bend toward -n2 (planar kappa > 0) or +n2; the base frame is
    :func:`snakeopt.curve3.planar_frame` of the base heading; a goal (without a heading, under the
    bending objective) keeps its position and weight. The problem is ``planar``.

    Raises
    ------
    ValueError
        The problem has several tunnels, a goal with a heading, or an objective other than
        ``bending`` (the spatial NLP minimizes the bending energy alone).
    """
    if len(problem.tunnels) != 1:
        raise ValueError(f"embed_problem takes a problem with one tunnel, got {len(problem.tunnels)}")
    T = problem.tunnels[0]
    pieces = [line(l) if k == 0 else arc(l, abs(k), -math.copysign(math.pi / 2, k)) for l, k in T.pieces]
    th = T.heading
    tunnel = SpatialTunnel([*T.entrance, 0.0], [math.sin(th), math.cos(th), 0.0], [0.0, 0.0, -1.0], T.width, pieces)
    H = 10 * problem.length
    obstacles = []
    for o in problem.obstacles:
        if o.kind == "circle":
            obstacles.append(Cylinder([*o.center, -H / 2], [*o.center, H / 2], o.radius))
        else:
            obstacles.append(Prism(o.vertices, -H / 2, H / 2))
    d = problem.schedule.depth if depth is None else depth
    g = problem.goal
    if g is not None and g.heading is not None:
        raise ValueError("embed_problem takes a goal without a heading (a spatial goal is a position)")
    if problem.exterior.objective != "bending":
        raise ValueError(f"embed_problem takes the bending objective, got {problem.exterior.objective!r}")
    return SpatialProblem(problem.length, problem.max_curvature, np.array([*problem.base_position, 0.0]),
                          planar_frame(problem.base_heading), tunnel, tuple(obstacles),
                          mode_family(problem.exterior.modes, problem.exterior.count),
                          problem.backbone_clearance, steps or problem.schedule.steps, tuple(d), True, problem.name,
                          None if g is None else np.array([*g.position, 0.0]), 100.0 if g is None else float(g.weight))

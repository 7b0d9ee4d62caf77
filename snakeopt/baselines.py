"""Baselines for the discrete arm: OMPL sampling planners and a pseudo-inverse follow-the-leader planner.

Both use the same collision geometry as snakeopt (:class:`ArmChecker`: the links of the n-link arm as
segments against the obstacles and the tunnel walls, plus self-intersection), the same start (the
nonlinear fit of the first frame) and the same goal (the fit of the last frame).

* :func:`ompl_plan` plans in joint space (q in [-pi, pi]^n) with OMPL (``pip install 'snakeopt[bench]'``),
  RRTConnect or another geometric planner, under a time cap; a path is valid when every state on it,
  at OMPL's checking resolution, is collision-free. It does not know about tunnels: the walls are
  just obstacles.
* :func:`pseudo_inverse_plan` is resolved-rate follow-the-leader control: at every step the joints
  that have entered the tunnels are driven toward the point of the path that the joint ahead of them
  occupied (the tip along the path), by damped least squares on the Jacobian of the joint positions,
  with an obstacle-repulsion gradient projected into the null space of that task. It succeeds when it
  reaches the last step without a collision.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely

from .clearance import Field
from .curve import Curve
from .fitting import joints_from_angles

__all__ = ["ArmChecker", "ompl_available", "ompl_plan", "ompl_solve", "pseudo_inverse_plan", "BaselineResult", "path_curve"]


@dataclass(frozen=True)
class BaselineResult:
    """Outcome of one baseline run."""

    name: str
    success: bool
    seconds: float
    steps: int = 0
    collisions: int = 0
    note: str = ""
    trajectory: tuple = ()


class ArmChecker:
    """Collision checking of an n-link arm against a problem's obstacles and tunnel walls (exact on the
    link segments; walls sampled as in :class:`~snakeopt.clearance.Field`)."""

    def __init__(self, problem, n, field=None):
        self.problem, self.n = problem, n
        self.field = field or Field(problem)
        geoms = self.field.geometries
        self.tree = shapely.STRtree(geoms) if geoms else None
        self.geoms = geoms
        for g in geoms:
            shapely.prepare(g)

    def joints(self, q):
        return joints_from_angles(q, self.problem.base_position, self.problem.base_heading, self.problem.length)

    def collides(self, q) -> bool:
        """True if any link comes within the arm's radius (``[manipulator] radius``; touches, for a
        line arm) of an obstacle or a wall, or the arm crosses itself."""
        P = self.joints(q)
        line = shapely.LineString(P)
        r = float(getattr(self.problem, "radius", 0.0))
        if self.tree is not None:
            near = (self.tree.query(line, predicate="dwithin", distance=r) if r > 0
                    else self.tree.query(line, predicate="intersects"))
            if len(near):
                return True
        return not line.is_simple

    def clearance(self, q) -> float:
        return self.field.polyline_clearance(self.joints(q))


def ompl_available() -> bool:
    try:
        import ompl  # noqa: F401
    except ImportError:
        return False
    return True


def ompl_plan(checker, start, goal, planner="RRTConnect", cap=10.0, seed=0, resolution=0.005):
    """Plan from joint angles ``start`` to ``goal`` (shape (n,)) with an OMPL geometric planner.

    Returns a :class:`BaselineResult`; ``seconds`` is OMPL's planning time (the cap on a timeout).
    """
    _, status, dt, exact = ompl_solve(checker.collides, start, goal, math.pi, planner, cap, seed, resolution)
    return BaselineResult(f"OMPL {planner}", exact, dt if exact else max(dt, cap), note=str(status))


def ompl_solve(collides, start, goal, bound, planner="RRTConnect", cap=10.0, seed=0, resolution=0.005):
    """One OMPL query in a box of joint angles, in the plane (n angles) and in space (2 n).

    Parameters
    ----------
    collides : callable
        ``collides(q)`` of a state, q shape (m,).
    start, goal : array_like, shape (m,)
    bound : float
        Every angle in [-bound, bound].
    planner : str
        An OMPL geometric planner's name (``RRTConnect``, ``KPIECE1``, ...).
    cap : float
        Seconds.
    seed : int
        OMPL's random seed (+ 1).
    resolution : float
        Motions checked at this fraction of the space's extent.

    Returns
    -------
    (SimpleSetup, status, seconds, exact)
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    start, goal = np.asarray(start, dtype=float).ravel(), np.asarray(goal, dtype=float).ravel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)
    m = start.size
    space = ob.RealVectorStateSpace(m)
    bounds = ob.RealVectorBounds(m)
    bounds.setLow(-bound)
    bounds.setHigh(bound)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    buf = np.empty(m)

    def valid(state):
        for i in range(m):
            buf[i] = state[i]
        return not collides(buf)

    si.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(resolution)
    si.setup()
    s, g = si.allocState(), si.allocState()
    for i in range(m):
        s[i], g[i] = float(start[i]), float(goal[i])
    ss = og.SimpleSetup(si)
    ss.setStartAndGoalStates(s, g)
    ss.setPlanner(getattr(og, planner)(si))
    t0 = time.perf_counter()
    status = ss.solve(float(cap))
    dt = time.perf_counter() - t0
    return ss, status, dt, str(status) == "Exact solution"


def path_curve(planner):
    """The tip's path (tunnels and connectors, then straight on) as one :class:`Curve`."""
    legs = planner.legs
    pieces = []
    for leg in legs:
        pieces += list(leg.pieces)
    from .curve import ArcPiece

    pieces.append(ArcPiece(planner.problem.length, 0.0))  # straight on past the last tunnel
    return Curve(tuple(pieces), origin=legs[0].entry[0], heading=legs[0].entry[1])


def _jacobian(q, heading, length):
    """d P_k / d q_j for every joint, shape (n, 2, n)."""
    n = q.size
    h = length / n
    psi = heading + np.cumsum(q)
    t = h * np.stack([np.cos(psi), -np.sin(psi)], axis=1)  # d(step_i)/d psi_i
    J = np.zeros((n, 2, n))
    csum = np.cumsum(t, axis=0)  # sum_{i<=k} t_i
    for j in range(n):
        before = csum[j - 1] if j > 0 else 0.0
        J[j:, :, j] = csum[j:] - before
    return J


def pseudo_inverse_plan(planner, checker, start, depths, damping=1e-2, repulsion=2e-4, influence=0.03, iters=3,
                        max_rate=0.1):
    """Resolved-rate follow-the-leader with damped least squares and null-space obstacle repulsion.

    ``depths`` are the insertion depths of the schedule; ``start`` the joint angles at the first.
    """
    pb = planner.problem
    n, L = checker.n, pb.length
    h = L / n
    path = path_curve(planner)
    q = np.array(start, dtype=float)
    collisions = 0
    traj = [q.copy()]
    t0 = time.perf_counter()
    for d in depths[1:]:
        for _ in range(iters):
            P = checker.joints(q)
            Jall = _jacobian(q, pb.base_heading, L)
            rows, errs = [], []
            for k in range(1, n + 1):
                u = d - (L - k * h)  # joint k's place along the path, if it has entered
                if u < 0:
                    continue
                target = path.position(np.array([u]))[0]
                rows.append(Jall[k - 1])
                errs.append(target - P[k])
            if not rows:
                break
            J = np.concatenate(rows, axis=0)
            e = np.concatenate(errs)
            JJt = J @ J.T
            dq = J.T @ np.linalg.solve(JJt + damping**2 * np.eye(JJt.shape[0]), e)
            # obstacle repulsion of the joints in the null space of the follow-the-leader task
            grad = np.zeros(n)
            for k in range(1, n + 1):
                p = P[k]
                best = None
                for geom in checker.field.geometries:
                    dist = float(shapely.distance(geom, shapely.Point(p)))
                    if dist < influence and (best is None or dist < best[0]):
                        q_near = shapely.get_coordinates(shapely.shortest_line(geom, shapely.Point(p)))[0]
                        best = (dist, q_near)
                if best is not None and best[0] > 1e-9:
                    away = (p - best[1]) / best[0]
                    mag = min(repulsion * (1 / best[0] - 1 / influence) / best[0] ** 2, 1.0)
                    grad += Jall[k - 1].T @ (mag * away)
            N = np.eye(n) - np.linalg.pinv(J) @ J
            step = dq + N @ grad
            norm = np.max(np.abs(step))
            if norm > max_rate:  # a joint-rate limit, as on a real arm
                step *= max_rate / norm
            q = q + step
        if checker.collides(q):
            collisions += 1
        traj.append(q.copy())
    dt = time.perf_counter() - t0
    steps = len(depths) - 1
    return BaselineResult("pseudo-inverse", collisions == 0, dt, steps, collisions,
                          note="reached the end" if collisions == 0 else f"collided in {collisions} of {steps} steps",
                          trajectory=tuple(traj))

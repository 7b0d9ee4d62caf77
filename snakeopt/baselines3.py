"""Baselines for the spatial arm: OMPL in the 2n joint angles and a pseudo-inverse follow-the-leader.

The arm is :mod:`snakeopt.fitting3`'s: n links of length h = L / n from the problem's base point and
frame, joined by universal joints F_k = F_{k-1} Rx(alpha_k) Ry(beta_k), joint angles q shape (n, 2).
Both baselines use one collision test, :class:`ArmChecker3`, the same start (the nonlinear fit of the
tunneling plan's first frame) and the same goal (the fit of its last frame).

**The collision test.** The arm's body is a chain of capsules of radius r = the problem's margin
(what :func:`snakeopt.fitting3.fit_frames` takes as the arm's radius, and the certificate's
self-distance check as its body). An arm collides when

* a point of a link is nearer than r to an obstacle (its signed distance, negative inside) or to a
  tube's wall: the thin surface width / 2 from the centreline between its end rims, as
  :func:`snakeopt.certify.tube_wall_distance` and :func:`snakeopt.fitting3.arm_clearance` take it,
  so a link inside a tube keeps within width / 2 - r of the centreline and a link outside keeps
  width / 2 + r from it, the walls being obstacles there too; or
* two links that do not share a joint come nearer than 2 r (their capsules overlap; adjacent links
  meet at their joint, and the joint bounds below keep them from folding onto each other).

The distance to the obstacles and walls W(x) is the distance to a closed set, so it is 1-Lipschitz:
along a piece of link of length l between points where W is fa and fb, W >= (fa + fb - l) / 2. The
links are sampled about every r, the pieces whose bound is below r halved until they are clear or a
point with W < r is found, down to ``tol`` (an arm reported clear has W >= r - tol everywhere; one
reported colliding has a point with W < r). The wall distance has closed forms for lines and arcs
(:func:`snakeopt.certify.wall_distance`; a helix falls back to :func:`snakeopt.certify.tube_wall_distance`):
:func:`snakeopt.fitting3.arm_clearance` itself costs 5-40 ms an arm, too slow for a sampling planner.

* :func:`ompl_plan3` plans in the 2n joint angles, each in [-pi/2, pi/2] (a joint turns a link by at
  most 90 degrees: cos(turn) = cos(alpha) cos(beta), and the box is one chart of the forward
  hemisphere, every direction t3 >= 0 of the frame before reached once, where [-pi, pi]^2 covers
  every direction twice).
* :func:`pseudo_inverse_plan3` is the planar :func:`snakeopt.baselines.pseudo_inverse_plan` in space.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .baselines import BaselineResult, ompl_available, ompl_solve
from .certify import TubeWall
from .fitting3 import arm_clearance, joint_frames, joints_from_angles
from .obstacle3 import Box, Sphere

__all__ = ["ArmChecker3", "FollowResult3", "segment_distances", "joint_jacobian",
           "path_points", "ompl_plan3", "recheck_path", "pseudo_inverse_plan3", "run_baselines3", "JOINT_BOUND"]

#: The joint-angle bound of the sampling planners: |alpha|, |beta| <= pi / 2 (module notes).
JOINT_BOUND = math.pi / 2


class _Solids:
    """The obstacles' signed distance at points, the boxes and spheres in one numpy pass each
    (their closed forms, :mod:`snakeopt.obstacle3`'s), the others by their own ``signed_distance``."""

    def __init__(self, obstacles):
        boxes = [o for o in obstacles if isinstance(o, Box)]
        spheres = [o for o in obstacles if isinstance(o, Sphere)]
        self.others = tuple(o for o in obstacles if not isinstance(o, (Box, Sphere)))
        if boxes:
            # (x - c) R for every box at once: x Rcat less the c R, Rcat the rotations side by side
            R = np.array([b.rotation for b in boxes])
            c = np.array([b.center for b in boxes])
            self.box = (np.concatenate(list(R), axis=1), np.einsum("bi,bij->bj", c, R).reshape(-1),
                        np.array([b.half for b in boxes]))
        else:
            self.box = None
        self.sphere = ((np.array([s.center for s in spheres]), np.array([s.radius for s in spheres])) if spheres
                       else None)

    def distance(self, X):
        """The smallest signed distance of points X (shape (m, 3)) from the obstacles, shape (m,)."""
        d = [np.full(X.shape[0], np.inf)]
        if self.box is not None:
            Rcat, cR, half = self.box
            q = np.abs((X @ Rcat - cR[None]).reshape(X.shape[0], -1, 3)) - half[None]
            out = np.maximum(q, 0.0)
            box = np.sqrt(np.einsum("mbi,mbi->mb", out, out)) + np.minimum(np.max(q, axis=2), 0.0)
            d.append(np.min(box, axis=1))
        if self.sphere is not None:
            c, r = self.sphere
            d.append(np.min(np.linalg.norm(X[:, None, :] - c[None], axis=2) - r[None], axis=1))
        d += [o.signed_distance(X) for o in self.others]
        return np.min(d, axis=0)


def segment_distances(A, B, C, D):
    """Distances between segments A-B and C-D (each shape (m, 3), none of zero length), shape (m,):
    the closest points' parameters clamped in turn (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = B - A, D - C, A - C
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    den = a * e - b * b
    parallel = den <= 1e-14 * a * e
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, den), 0.0, 1.0))
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(A + s[:, None] * d1 - C - t[:, None] * d2, axis=1)


class ArmChecker3:
    """The collision test of the n-link spatial arm of a problem (module notes).

    Parameters
    ----------
    problem : SpatialProblem
        Its base point and frame, length, obstacles and tunnels.
    n : int
        Links.
    radius : float, optional
        The capsules' radius (default: the problem's margin, fit_frames' radius).
    tol : float, optional
        The certified links' resolution (default 1e-9 L): an arm reported clear has every point at
        least radius - tol from the obstacles and walls.
    """

    def __init__(self, problem, n, radius=None, tol=None):
        self.problem, self.n = problem, int(n)
        self.radius = float(problem.margin if radius is None else radius)
        self.tol = 1e-9 * problem.length if tol is None else float(tol)
        self.h = problem.length / self.n
        # samples per link about every radius: a piece's bound (fa + fb - l) / 2 is then at most r / 2
        # below its samples'
        self.per_link = max(2, int(math.ceil(self.h / max(self.radius, 1e-3 * self.h))))
        i, j = np.triu_indices(self.n, k=2)
        self._pairs = (i, j)
        self._solids = _Solids(problem.obstacles)
        self._walls = tuple(TubeWall(t) for t in problem.tunnels)

    def angles(self, q):
        """Joint angles as shape (n, 2) (from shape (n, 2) or the planner's flat (2 n,) state)."""
        q = np.asarray(q, dtype=float)
        if q.size != 2 * self.n:
            raise ValueError(f"joint angles: expected {2 * self.n} values (shape (n, 2), n = {self.n}), "
                             f"found shape {q.shape}")
        return q.reshape(self.n, 2)

    def joints(self, q):
        """Joint positions P_0 (the base) .. P_n, shape (n + 1, 3)."""
        pb = self.problem
        return joints_from_angles(self.angles(q), pb.base_point, pb.base_frame, pb.length)

    def distances(self, points):
        """The distance W of points (shape (m, 3)) from the nearest obstacle (signed) or tube wall, shape (m,)."""
        X = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.min([self._solids.distance(X)] + [w.distance(X) for w in self._walls], axis=0)

    def links_collide(self, P):
        """Whether a link of joints P (shape (n + 1, 3)) comes within the radius of an obstacle or a
        wall (the certified halving of the module notes)."""
        r = self.radius
        k = self.per_link
        w = np.linspace(0.0, 1.0, k + 1)
        A, B = P[:-1], P[1:]
        X = A[:, None, :] + w[None, :, None] * (B - A)[:, None, :]  # (n, k + 1, 3)
        f = self.distances(X.reshape(-1, 3)).reshape(self.n, k + 1)
        if np.any(f < r):
            return True
        # the pieces between samples: their ends, values and length
        a, b = X[:, :-1].reshape(-1, 3), X[:, 1:].reshape(-1, 3)
        fa, fb = f[:, :-1].reshape(-1), f[:, 1:].reshape(-1)
        ell = self.h / k
        while True:
            open_ = (fa + fb - ell) / 2 < r
            if not np.any(open_) or ell < self.tol:
                return False
            a, b, fa, fb = a[open_], b[open_], fa[open_], fb[open_]
            mid = 0.5 * (a + b)
            fm = self.distances(mid)
            if np.any(fm < r):
                return True
            a, b = np.vstack([a, mid]), np.vstack([mid, b])
            fa, fb = np.concatenate([fa, fm]), np.concatenate([fm, fb])
            ell /= 2

    def self_distance(self, P):
        """The smallest distance between two links of joints P (shape (n + 1, 3)) that share no joint
        (inf for fewer than three links)."""
        i, j = self._pairs
        if i.size == 0:
            return math.inf
        return float(np.min(segment_distances(P[i], P[i + 1], P[j], P[j + 1])))

    def collides(self, q) -> bool:
        """True if the arm of joint angles ``q`` (shape (n, 2) or (2 n,)) collides (module notes)."""
        P = self.joints(q)
        return self.self_distance(P) < 2 * self.radius or self.links_collide(P)

    def clearance(self, q) -> float:
        """The links' certified distance from the obstacles and walls
        (:func:`snakeopt.fitting3.arm_clearance`, exact to 1e-10: slow, for reports and tests)."""
        return arm_clearance(self.joints(q), self.problem.obstacles, self.problem.tunnels)


def joint_jacobian(q, frame=np.eye(3), length=1.0):
    """The Jacobian of the joint positions P_1..P_n with respect to the 2n joint angles.

    Column 2 j is d/d alpha_(j+1), column 2 j + 1 d/d beta_(j+1) (the order of ``q.reshape(-1)``);
    dP_k / d alpha_j = a_j x (P_k - P_(j-1)) and dP_k / d beta_j = b_j x (P_k - P_(j-1)) for j <= k,
    with the joint axes a_j = F_(j-1) e1, b_j = F_(j-1) Rx(alpha_j) e2 (:mod:`snakeopt.fitting3`'s notes).

    Parameters
    ----------
    q : array_like, shape (n, 2)
    frame : array_like, shape (3, 3)
        The base frame F_0.
    length : float

    Returns
    -------
    J : ndarray, shape (n, 3, 2 n)
        J[k - 1] = dP_k / dq.
    """
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    n = q.shape[0]
    F = joint_frames(q, frame)
    P = joints_from_angles(q, np.zeros(3), frame, length)
    a = F[:-1, :, 0]
    b = np.cos(q[:, :1]) * F[:-1, :, 1] + np.sin(q[:, :1]) * F[:-1, :, 2]  # F_(j-1) (0, cos a, sin a)
    lever = P[1:, None, :] - P[None, :-1, :]  # (k, j, 3): P_k - P_(j-1)
    mask = (np.arange(n)[:, None] >= np.arange(n)[None, :])[:, :, None]
    J = np.empty((n, 3, n, 2))
    J[..., 0] = np.transpose(np.cross(a[None], lever) * mask, (0, 2, 1))
    J[..., 1] = np.transpose(np.cross(b[None], lever) * mask, (0, 2, 1))
    return J.reshape(n, 3, 2 * n)


def path_points(problem, legs, u):
    """Points of the tip's path at path positions u (shape (m,), from the first entrance): each
    tunnel's centreline, each connector's curve (:func:`snakeopt.planner3.spatial_path`), then
    straight on past the last exit; shape (m, 3)."""
    from .curve3 import SpatialCurve

    u = np.asarray(u, dtype=float).reshape(-1)
    out = np.empty((u.size, 3))
    done = np.zeros(u.size, dtype=bool)
    for leg in legs:
        at = ~done & (u <= leg.start + leg.length)
        if np.any(at):
            s = np.clip(u[at] - leg.start, 0.0, leg.length)
            if leg.kind == "tunnel":
                out[at] = problem.tunnels[leg.index].point(s)
            else:
                out[at] = SpatialCurve(leg.pieces, leg.entry[1], leg.entry[0]).position(s)
            done |= at
    if not np.all(done):
        R, x = legs[-1].exit
        end = legs[-1].start + legs[-1].length
        out[~done] = x + (u[~done] - end)[:, None] * R[:, 2]
    return out


def ompl_plan3(checker, start, goal, planner="RRTConnect", cap=10.0, seed=0, resolution=0.005, bound=JOINT_BOUND):
    """Plan from joint angles ``start`` to ``goal`` (shape (n, 2)) with an OMPL geometric planner in
    the 2n angles, each in [-bound, bound] (module notes), states valid where ``checker`` finds no
    collision, motions checked at ``resolution`` (a fraction of the space's extent, OMPL's).

    Returns a :class:`~snakeopt.baselines.BaselineResult`; ``seconds`` is OMPL's planning time (the
    cap on a timeout); ``success`` is an exact solution.

    Raises
    ------
    ValueError
        ``start`` or ``goal`` outside the bounds.
    """
    s0, g0 = checker.angles(start).reshape(-1), checker.angles(goal).reshape(-1)
    if np.any(np.abs(s0) > bound) or np.any(np.abs(g0) > bound):
        raise ValueError(f"start or goal: a joint angle beyond the bound {bound:.6g} "
                         f"(largest {max(np.abs(s0).max(), np.abs(g0).max()):.6g})")
    ss, status, dt, exact = ompl_solve(checker.collides, s0, g0, bound, planner, cap, seed, resolution)
    m = s0.size
    path = ()
    if exact:
        sp = ss.getSolutionPath()
        path = tuple(np.array([sp.getState(k)[i] for i in range(m)]).reshape(checker.n, 2)
                     for k in range(sp.getStateCount()))
    return BaselineResult(f"OMPL {planner}", exact, dt if exact else max(dt, cap), note=str(status), trajectory=path)


def recheck_path(checker, path, step=0.002):
    """The states of a joint-space path (a sequence of shape (n, 2) angles, straight between them as
    OMPL interpolates) every ``step`` (Euclidean, radians) that ``checker`` finds colliding: (colliding,
    checked). OMPL checks a motion at its resolution, a fraction of the space's extent (0.005 x
    pi sqrt(2 n) = 0.07 rad at 10 links), where a joint near the base moves the tip by up to as much
    times the arm's length: more than a tube's clearance."""
    bad = total = 0
    for a, b in zip(path, path[1:]):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for w in np.arange(1, k + 1) / k:
            bad += checker.collides((1 - w) * a + w * b)
            total += 1
    return bad, total


@dataclass(frozen=True)
class FollowResult3(BaselineResult):
    """A :class:`~snakeopt.baselines.BaselineResult` of :func:`pseudo_inverse_plan3`, with

    Attributes
    ----------
    rate_limited : int
        Iterations whose step the joint-rate limit shortened.
    max_error : float
        The largest distance of an entered joint from its target after a depth's iterations.
    trajectory : tuple of ndarray, each shape (n, 2)
        The joint angles at every depth, the start's first.
    """

    rate_limited: int = 0
    max_error: float = 0.0


def pseudo_inverse_plan3(problem, checker, start, depths, legs=None, damping=1e-2, repulsion=2e-4, influence=0.03,
                         iters=3, max_rate=0.1, probe=1e-6):
    """Resolved-rate follow-the-leader in space: damped least squares with null-space obstacle repulsion.

    At every depth d after the first, ``iters`` times: joint k (its path position u_k = d - (L - k h),
    where the tip at depth d has left joint k's trail) is driven, once it has entered (u_k >= 0), to
    the path point at u_k (:func:`path_points`); the step is the damped least-squares solution
    J^T (J J^T + damping^2 I)^-1 e of those joints' errors e (J their rows of :func:`joint_jacobian`)
    plus, in the null space of J, the repulsion sum_k J_k^T g_k grad W(P_k) of every joint whose
    clearance c = W(P_k) - radius beyond the arm's radius is below ``influence`` (g = min(repulsion
    (1 / c - 1 / influence) / c^2, 1), grad W by central differences of step ``probe``); a step whose
    largest angle change exceeds ``max_rate`` is scaled to it (a joint-rate limit). The arm collides
    at a depth when ``checker`` says so after its iterations.

    Parameters
    ----------
    problem : SpatialProblem
    checker : ArmChecker3
    start : array_like, shape (n, 2)
        The joint angles at the first depth.
    depths : array_like, shape (m,)
        The schedule's depths.
    legs : tuple of Leg, optional
        The tip's path (:func:`snakeopt.planner3.spatial_path`; built here for one tunnel).

    Returns
    -------
    FollowResult3
        ``success`` when no depth collides.
    """
    if legs is None:
        from .planner3 import spatial_path

        legs = spatial_path(problem)
    n, L = checker.n, problem.length
    h = L / n
    frame = problem.base_frame
    q = checker.angles(start).copy()
    k_all = np.arange(1, n + 1)
    offsets = probe * np.vstack([np.eye(3), -np.eye(3)])
    collisions = limited = 0
    worst = 0.0
    traj = [q.copy()]
    t0 = time.perf_counter()
    for d in np.asarray(depths, dtype=float)[1:]:
        u = d - (L - k_all * h)
        entered = u >= 0
        targets = path_points(problem, legs, u[entered]) if np.any(entered) else np.empty((0, 3))
        for _ in range(iters):
            P = checker.joints(q)
            Jall = joint_jacobian(q, frame, L)
            J = Jall[entered].reshape(-1, 2 * n)
            e = (targets - P[1:][entered]).reshape(-1)
            if J.shape[0]:
                dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), e)
                N = np.eye(2 * n) - np.linalg.pinv(J) @ J
            else:
                dq, N = np.zeros(2 * n), np.eye(2 * n)
            # obstacle repulsion of the joints, in the null space of the follow-the-leader task
            W = checker.distances(P[1:])
            c = W - checker.radius
            near = c < influence
            grad = np.zeros(2 * n)
            if np.any(near):
                X = (P[1:][near][:, None, :] + offsets[None]).reshape(-1, 3)
                Wp = checker.distances(X).reshape(-1, 6)
                gW = (Wp[:, :3] - Wp[:, 3:]) / (2 * probe)
                cn = np.maximum(c[near], 1e-9)
                g = np.minimum(repulsion * (1 / cn - 1 / influence) / cn**2, 1.0)
                grad = np.einsum("kij,ki->j", Jall[near], g[:, None] * gW)
            step = dq + N @ grad
            top = float(np.max(np.abs(step)))
            if top > max_rate:  # a joint-rate limit, as on a real arm
                step *= max_rate / top
                limited += 1
            q = q + step.reshape(n, 2)
        if np.any(entered):
            worst = max(worst, float(np.max(np.linalg.norm(checker.joints(q)[1:][entered] - targets, axis=1))))
        if checker.collides(q):
            collisions += 1
        traj.append(q.copy())
    dt = time.perf_counter() - t0
    steps = len(depths) - 1
    note = "reached the end" if collisions == 0 else f"collided in {collisions} of {steps} steps"
    return FollowResult3("pseudo-inverse", collisions == 0, dt, steps, collisions, note=note, trajectory=tuple(traj),
                         rate_limited=limited, max_error=worst)


def _spatial_problem(p):
    """A SpatialProblem from itself, a library name (problems/spatial/NAME.toml) or a path."""
    from pathlib import Path

    from .problem3 import SpatialProblem, load_spatial_problem

    if isinstance(p, SpatialProblem):
        return p, p.name
    path = Path(p)
    if not path.suffix:
        from .bench import _spatial_file

        return load_spatial_problem(_spatial_file(str(p))), str(p)
    return load_spatial_problem(path), path.stem


def run_baselines3(problems=("pipe_elbows", "wing_box"), ns=(10, 20), cap=10.0, seeds=3,
                   planners=("RRTConnect", "KPIECE1"), progress=None):
    """The tunneling planner against OMPL and the pseudo-inverse planner on the same spatial arms.

    For each problem (a SpatialProblem, a library name of ``problems/spatial`` or a file): its plan
    (:func:`snakeopt.planner3.solve_spatial`, planned and certified once), then for each n: the
    nonlinear fit of every frame and the constrained fit from it (the tunneling row: success when
    :class:`ArmChecker3`, the baselines' test, finds no frame's constrained fit colliding, checked at
    the frames; its time the plan's and both fits'), the pseudo-inverse from the first frame's fit over the plan's depths, and each OMPL
    planner from the first frame's fit to the last's (``seeds`` runs of at most ``cap`` s; an exact
    path re-checked every 0.002 rad, :func:`recheck_path`, the row's ``collisions`` the paths with a
    colliding state). Where the nonlinear fit of the first or last frame collides and its constrained
    fit does not, the baselines start or end at the constrained fit (the row's note says so).
    Returns rows of :func:`snakeopt.bench.format_baselines`.
    """
    from .fitting3 import ConstrainedFit3, NonlinearFit3, constrained_fit, fit_curve
    from .planner3 import solve_spatial, spatial_path

    rows = []
    have_ompl = ompl_available()
    for p in problems:
        pb, name = _spatial_problem(p)
        t0 = time.perf_counter()
        sol = solve_spatial(pb)
        t_solve = time.perf_counter() - t0
        legs = spatial_path(pb)
        depths = np.array([f.depth for f in sol.frames])
        for n in ns:
            nlp = NonlinearFit3(n)
            t0 = time.perf_counter()
            fits = [fit_curve(f.curve, n, "nonlinear", nlp) for f in sol.frames]
            t_fit = time.perf_counter() - t0
            cnlp = ConstrainedFit3(n)
            t0 = time.perf_counter()
            held = [constrained_fit(f.curve, n, pb.obstacles, pb.tunnels, pb.margin, start=fit, nlp=cnlp)
                    for f, fit in zip(sol.frames, fits)]
            t_check = time.perf_counter() - t0
            checker = ArmChecker3(pb, n)
            seen = sum(checker.collides(f.q) for f in fits)
            seen_held = sum(checker.collides(f.q) for f, _ in held)
            # the row's verdict is the checker's, as the baselines' (it also holds non-adjacent links
            # 2 r apart, which the constrained fit's certificate does not check); at the frames only
            coll = int(seen_held)
            ok = sol.success and coll == 0
            t_snake = t_solve + t_fit + t_check
            rows.append({"problem": name, "links": n, "method": "snakeopt (plan + constrained fit)",
                         "success": "yes" if ok else "no", "collisions": coll, "seconds": t_snake,
                         "per_frame": t_snake / len(depths), "ratio": 1.0,
                         "note": f"solve {t_solve:.1f} s, nonlinear fits {t_fit:.1f} s, constrained {t_check:.1f} s; "
                                 f"the checker: {seen} nonlinear, {seen_held} constrained fits of {len(fits)} collide"})
            if progress:
                progress(f"{name} n={n}: planned and fitted, {coll} constrained fits collide (the checker)")
            # the baselines' start and goal: the nonlinear fits of the first and last frames, or where
            # one collides the constrained fit of that frame (when the checker finds that one clear)
            ends, swapped = [], []
            for k, label in ((0, "start"), (-1, "goal")):
                q = fits[k].q
                if checker.collides(q) and not checker.collides(held[k][0].q):
                    q = held[k][0].q
                    swapped.append(label)
                ends.append(q)
            start, goal = ends
            swap = f"; {' and '.join(swapped)} from the constrained fit" if swapped else ""
            r = pseudo_inverse_plan3(pb, checker, start, depths, legs)
            rows.append({"problem": name, "links": n, "method": "pseudo-inverse follow-the-leader",
                         "success": "yes" if r.success else "no", "collisions": r.collisions, "seconds": r.seconds,
                         "per_frame": r.seconds / max(r.steps, 1), "ratio": r.seconds / t_snake,
                         "note": f"{r.note}; rate limit in {r.rate_limited} iterations, tracking error "
                                 f"<= {r.max_error:.3g}{swap}"})
            if progress:
                progress(f"{name} n={n} pseudo-inverse: {r.note}")
            for planner in planners:
                blank = {"problem": name, "links": n, "method": f"OMPL {planner}", "success": "-",
                         "collisions": None, "seconds": None, "per_frame": None, "ratio": None}
                if not have_ompl:
                    rows.append({**blank, "note": "OMPL not installed (pip install 'snakeopt[bench]')"})
                    continue
                if checker.collides(start) or checker.collides(goal):
                    rows.append({**blank, "note": "start or goal arm collides (the fit's links cross a wall)"})
                    continue
                if max(np.abs(start).max(), np.abs(goal).max()) > JOINT_BOUND:
                    rows.append({**blank, "note": "start or goal has a joint angle beyond pi/2"})
                    continue
                times, wins, broken, rechecks = [], 0, 0, []
                for seed in range(seeds):
                    res = ompl_plan3(checker, start, goal, planner, cap=cap, seed=seed)
                    times.append(res.seconds)
                    wins += res.success
                    if res.success:  # its path, every 0.002 rad
                        bad, total = recheck_path(checker, res.trajectory)
                        broken += bad > 0
                        rechecks.append(f"{bad}/{total}")
                    if progress:
                        progress(f"{name} n={n} {planner} seed {seed}: {res.note} in {res.seconds:.1f} s"
                                 + (f", re-checked: {rechecks[-1]} states collide" if res.success else ""))
                med = float(np.median(times))
                again = f"; paths re-checked every 0.002 rad, states colliding: {', '.join(rechecks)}" if rechecks else ""
                rows.append({"problem": name, "links": n, "method": f"OMPL {planner}",
                             "success": f"{wins}/{seeds}", "collisions": broken, "seconds": med, "per_frame": None,
                             "ratio": med / t_snake,
                             "note": f"median of {seeds} seeds; cap {cap:g} s"
                                     + ("" if wins == seeds else " (timeouts count as the cap: ratio is a lower bound)")
                                     + again + swap})
    return rows

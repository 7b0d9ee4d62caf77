"""MuJoCo as an independent judge of a fitted plan (``snakeopt verify``).

The scene of :func:`snakeopt.arm.mjcf` is compiled by MuJoCo; every frame's joint angles are set as
``qpos`` and MuJoCo's own kinematics and collision code are run. Three things are compared:

* **Kinematics**: MuJoCo's position of every joint (the bodies ``link_i``) and of the tip site against
  the fit's joint positions P_0..P_n (eqs 28-30), in the plane.
* **Distances**: for every link, MuJoCo's distance (``mj_geomDistance``) to the nearest obstacle geom
  and to the nearest wall geom, plus the capsules' radii, against snakeopt's exact distance of that
  link segment to the obstacles and to the walls (:meth:`snakeopt.clearance.Geometry.chord_distances`).
  The nearest geom is found by branch and bound on planar bounding circles taken from MuJoCo's own
  bounding boxes, so every geom that could be nearest is asked. Obstacles are exact in the scene
  (cylinders and convex mesh prisms); walls are chords within :data:`snakeopt.arm.WALL_TOL` of the
  true walls, so they agree to that tolerance. Only separated links are compared (inside an obstacle
  MuJoCo reports a penetration depth, snakeopt a signed distance of another kind).
* **Contacts**: a frame where MuJoCo's collision pipeline finds the arm's capsules in contact with an
  obstacle or wall (deeper than the scene's tolerance for that geom) while the fit says it does not
  collide is a failure.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["verify", "Verification", "KINEMATICS_TOL", "OBSTACLE_TOL"]

#: Joint and tip positions from MuJoCo against the fit's, absolute (x the manipulator length).
KINEMATICS_TOL = 1e-12
#: Link-obstacle distances from MuJoCo against snakeopt's exact ones (x the manipulator length).
OBSTACLE_TOL = 1e-6


@dataclass(frozen=True)
class Verification:
    """The result of :func:`verify`.

    Attributes
    ----------
    frames, links : int
    fit : str
    kinematics_error : float
        Largest distance between a MuJoCo joint or tip position and the fit's (problem units).
    obstacle_error, wall_error : float
        Largest |MuJoCo - snakeopt| link distance to the obstacles and to the walls (problem units;
        nan when there are none).
    obstacle_tol, wall_tol, kinematics_tol : float
        What they must stay within (problem units).
    contacts : tuple of int
        Frames where MuJoCo finds the arm in contact.
    collides : tuple of int
        Frames whose fit snakeopt reports colliding.
    missed : tuple of int
        Frames in ``contacts`` but not in ``collides``: failures.
    calls : int
        ``mj_geomDistance`` calls made.
    seconds : float
    """

    frames: int
    links: int
    fit: str
    kinematics_error: float
    obstacle_error: float
    wall_error: float
    obstacle_tol: float
    wall_tol: float
    kinematics_tol: float
    contacts: tuple
    collides: tuple
    missed: tuple
    calls: int
    seconds: float

    @property
    def ok(self) -> bool:
        """All three comparisons within their tolerances and no missed contact."""
        def within(e, tol):
            return math.isnan(e) or e <= tol

        return (within(self.kinematics_error, self.kinematics_tol) and within(self.obstacle_error, self.obstacle_tol)
                and within(self.wall_error, self.wall_tol) and not self.missed)

    def lines(self):
        """The report as lines of text."""
        def e(x):
            return "none" if math.isnan(x) else f"{x:.2e}"

        return [f"{self.frames} frames of the {self.fit} fit, {self.links} links, replayed in MuJoCo "
                f"({self.calls} distance queries, {self.seconds:.1f} s)",
                f"  joint and tip positions   largest difference {e(self.kinematics_error)} (within {self.kinematics_tol:.1e})",
                f"  link-obstacle distances   largest difference {e(self.obstacle_error)} (within {self.obstacle_tol:.1e})",
                f"  link-wall distances       largest difference {e(self.wall_error)} (within {self.wall_tol:.1e}: "
                "the walls' chords)",
                f"  frames in contact         MuJoCo {len(self.contacts)}, snakeopt {len(self.collides)}, "
                f"missed by snakeopt {len(self.missed)}" + (f" (frames {list(self.missed)[:10]})" if self.missed else "")]


def _planar_bounds(m, d, ids):
    """Planar bounding circles (centres (k, 2), radii (k,)) of geoms ``ids`` from MuJoCo's boxes."""
    centres, radii = [], []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for g in ids:
        aabb = m.geom_aabb[g]
        corners = aabb[:3] + signs * aabb[3:]
        world = d.geom_xpos[g] + corners @ d.geom_xmat[g].reshape(3, 3).T
        lo, hi = world[:, :2].min(axis=0), world[:, :2].max(axis=0)
        centres.append((lo + hi) / 2)
        radii.append(float(np.hypot(*(hi - lo)) / 2))
    return np.array(centres).reshape(-1, 2), np.array(radii)


def verify(problem, solution, fit="nonlinear") -> Verification:
    """Replay the ``fit`` of every frame in MuJoCo and compare (see the module docstring).

    Raises
    ------
    ProblemError
        The solution has no such fit; mujoco is not installed.
    """
    from .arm import LINE_RADIUS, WALL_RADIUS, WALL_TOL, mjcf, scene_geoms
    from .clearance import Geometry
    from .errors import ProblemError, expect_arguments

    expect_arguments("verify", problem, solution)
    try:
        import mujoco
    except ImportError:
        raise ProblemError("snakeopt verify needs MuJoCo: pip install mujoco (the 'verify' extra: "
                           "pip install '.[verify]' in a checkout)") from None
    frames = solution.frames
    if not frames or fit not in frames[0].fits:
        raise ProblemError(f"expected frames with a {fit!r} fit (snakeopt solve writes them), found none",
                           key="frames")
    t0 = time.perf_counter()
    n = frames[0].fits[fit].q.size
    L = problem.length
    m = mujoco.MjModel.from_xml_string(mjcf(problem, links=n))
    d = mujoco.MjData(m)
    r_arm = float(problem.radius) if problem.radius > 0 else LINE_RADIUS * L
    eps = WALL_RADIUS * L
    scene = scene_geoms(problem)
    ids = np.array([m.geom(g.name).id for g in scene], dtype=int)
    is_wall = np.array([g.kind == "wall" for g in scene], dtype=bool)
    pad = np.where(is_wall, eps, 0.0)  # the wall capsules' radius, added back
    link_ids = [m.geom(f"link_{i}").id for i in range(1, n + 1)]
    body_ids = [m.body(f"link_{i}").id for i in range(1, n + 1)]
    tip = m.site("tip").id
    arm_set = set(link_ids)
    kind_of = {int(g): bool(w) for g, w in zip(ids, is_wall)}
    geometry = Geometry(problem)
    n_obs = len(problem.obstacles)
    wall_tol = WALL_TOL * L + 1e-9 * L
    obst_tol = OBSTACLE_TOL * L
    mujoco.mj_forward(m, d)
    centres, radii = _planar_bounds(m, d, ids)  # the scene does not move
    # per kind (obstacles, walls): its scene geoms and its columns of the exact distances
    kinds = [(wall, np.flatnonzero(is_wall == wall), np.arange(n_obs) if not wall else np.arange(n_obs, len(geometry.labels)))
             for wall in (False, True)]
    kin = 0.0
    errs = {False: [], True: []}
    contacts, calls = [], 0
    ft = None
    for k, f in enumerate(frames):
        r = f.fits[fit]
        d.qpos[:] = r.q
        mujoco.mj_forward(m, d)
        P = np.asarray(r.joints, dtype=float)
        got = np.vstack([d.xpos[b][:2] for b in body_ids] + [d.site_xpos[tip][:2]])
        kin = max(kin, float(np.max(np.hypot(*(got - P).T))))
        exact = geometry.chord_distances(P[:-1], P[1:]) if geometry.labels else np.zeros((n, 0))
        for i, g in enumerate(link_ids):
            # a lower bound of every geom's distance: the link's axis (MuJoCo's joint positions) to the
            # geom's bounding circle, minus the capsule's radius
            a, e = got[i], got[i + 1]
            ab = e - a
            t = np.clip((centres - a) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
            lb = np.hypot(*(centres - a - t[:, None] * ab).T) - radii - r_arm
            for wall, sel, cols in kinds:
                if not sel.size:
                    continue
                order = sel[np.argsort(lb[sel])]
                best = math.inf
                for j in order:
                    if lb[j] > best:
                        break
                    dist = mujoco.mj_geomDistance(m, d, g, int(ids[j]), 10.0 * L, ft) + r_arm + pad[j]
                    calls += 1
                    best = min(best, dist)
                ours = float(np.min(exact[i, cols])) if cols.size else math.inf
                if ours > 0 and math.isfinite(best):
                    errs[wall].append(abs(best - ours))
        deep = False
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            other = g2 if g1 in arm_set else g1 if g2 in arm_set else None
            if other is None or other not in kind_of:
                continue
            if c.dist < -(wall_tol if kind_of[other] else obst_tol):
                deep = True
        if deep:
            contacts.append(k)
    collides = tuple(k for k, f in enumerate(frames) if f.fits[fit].collides)
    missed = tuple(k for k in contacts if k not in set(collides))
    return Verification(frames=len(frames), links=n, fit=fit, kinematics_error=kin,
                        obstacle_error=max(errs[False]) if errs[False] else math.nan,
                        wall_error=max(errs[True]) if errs[True] else math.nan,
                        obstacle_tol=obst_tol, wall_tol=wall_tol, kinematics_tol=KINEMATICS_TOL * L, contacts=tuple(contacts), collides=collides,
                        missed=missed, calls=calls, seconds=time.perf_counter() - t0)

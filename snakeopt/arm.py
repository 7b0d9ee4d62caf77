"""The discrete arm for other tools: URDF, an MJCF scene, and a trajectory file.

Frames. The plane of the problem is the x-y plane of the robot tools (x = x1, y = x2, z up). A
heading theta (clockwise from x2, the paper's convention) is the yaw pi/2 - theta about +z, and a
positive (clockwise) joint angle q is a rotation about -z, so every joint's axis is (0, 0, -1) and the
tools' joint positions are snakeopt's ``q`` unchanged.

The arm. ``base`` sits at the problem's base position with its x axis along the base heading;
``link_i`` (i = 1..n) starts at joint ``joint_i`` and runs h = length / n along its own x axis;
``joint_1`` sits at the base, ``joint_{i+1}`` at h along ``link_i``; ``tip`` is fixed at the end of
``link_n``. So joint i is at P_{i-1} and the tip at P_n of eqs 28-30. Each link's collision geometry
is a cylinder of the arm's radius (``[manipulator] radius``) along it and a sphere at its start (the
tip a sphere too): together the capsules of the arm. An arm of radius 0 is a line, and has no
collision geometry in the URDF (a comment says so).

The MJCF scene adds the obstacles and the tunnel walls as MuJoCo geoms, extruded along z by
:data:`HEIGHT` x length each way: a circle a cylinder; a polygon a mesh prism per convex part (MuJoCo
collides with a mesh's convex hull, so a non-convex polygon is split: constrained Delaunay
triangles merged while convex, Hertel-Mehlhorn style); a straight wall piece a thin capsule
(radius :data:`WALL_RADIUS` x length) and an arc wall a chain of thin capsules along chords whose
sagitta is at most :data:`WALL_TOL` x length. The plan is a ``<keyframe>`` per frame (qpos = the
fit's joint angles, time = the maneuver's progress / speed). Each link carries a nominal mass of 1/n
(MuJoCo compiles moving bodies only with one; the replay is kinematic, and snakeopt models no
dynamics), the URDF none.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import numpy as np
import shapely

__all__ = ["urdf", "mjcf", "trajectory", "convex_parts", "wall_chords", "scene_geoms", "SceneGeom",
           "HEIGHT", "WALL_RADIUS", "WALL_TOL", "LINE_RADIUS", "MJCF_MAX_LINKS", "SPEED_RANGE", "joint_range",
           "too_many_links"]

#: Obstacles and walls are extruded this many manipulator lengths above and below the plane.
HEIGHT = 0.5
#: Radius of the thin capsules that stand for the tunnel walls (x the manipulator length).
WALL_RADIUS = 1e-6
#: Largest sagitta of a wall chord (x the manipulator length): the walls' tolerance in the scene.
WALL_TOL = 1e-5
#: Capsule radius given to an arm of radius 0 in the MJCF scene (x the manipulator length).
LINE_RADIUS = 1e-6
#: The insertion speeds ``export`` accepts (length units per second): times and rates stay finite.
SPEED_RANGE = (1e-6, 1e6)
#: The most links an MJCF arm may have: its bodies nest, and the XML reader MuJoCo bundles
#: (tinyxml2) refuses elements nested deeper than 500 (measured: 495 links load, 496 do not).
MJCF_MAX_LINKS = 495


def _check_speed(speed):
    lo, hi = SPEED_RANGE
    if not (isinstance(speed, (int, float)) and not isinstance(speed, bool) and math.isfinite(speed)
            and lo <= speed <= hi):
        raise ValueError(f"speed: expected a number in [{lo:g}, {hi:g}] (length units per second), found {speed!r}")


def _f(x) -> str:
    return repr(float(x))


def _yaw(heading) -> float:
    """Yaw about +z of a heading measured clockwise from x2 (= y)."""
    return math.pi / 2 - float(heading)


def _links(problem, solution, links):
    if links is not None:
        return int(links)
    if solution is not None and solution.frames and solution.frames[0].fits:
        return next(iter(solution.frames[0].fits.values())).q.size
    return problem.links


def joint_range(problem) -> float:
    """The largest |q| a joint may turn: ``[manipulator] joint_limit``, pi without one."""
    return math.pi if problem.joint_limit is None else float(problem.joint_limit)


def too_many_links(n) -> str:
    """Why an arm of ``n`` links has no MJCF scene (above :data:`MJCF_MAX_LINKS`)."""
    return (f"expected at most {MJCF_MAX_LINKS} links for an MJCF scene (its bodies nest, and MuJoCo's XML reader "
            f"refuses deeper nesting), found {n}")


# -- URDF -------------------------------------------------------------------------------------

def urdf(problem, links=None, solution=None, fit="nonlinear", speed=None) -> str:
    """The n-link arm as URDF text (see the module docstring for frames and names).

    Parameters
    ----------
    problem : Problem
        Length, base pose, radius and joint limit.
    links : int, optional
        n (default: the solution's fits, else ``problem.links``).
    solution, fit, speed : optional
        With a fitted solution and an insertion ``speed`` (length units per second), each joint's
        ``velocity`` limit is the largest rate the plan asks of it at that speed; otherwise 0
        (snakeopt models no dynamics; ``effort`` is always 0).
    """
    n = _links(problem, solution, links)
    if speed is not None:
        _check_speed(speed)
    h = problem.length / n
    r = float(problem.radius)
    lim = joint_range(problem)
    vel = np.zeros(n)
    if solution is not None and speed is not None and solution.frames and fit in solution.frames[0].fits:
        rates = np.array([f.fits[fit].qdot for f in solution.frames if f.fits[fit].qdot is not None])
        if rates.size:
            vel = np.max(np.abs(rates), axis=0) * float(speed)
    from .outdir import slug

    out = ['<?xml version="1.0"?>',
           f"<!-- snakeopt: {n} links of {_f(h)}; joint_i at P_(i-1), tip at P_n (eqs 28-30);"
           ' positive q clockwise in the plane (axis 0 0 -1) -->',
           f'<robot name="{slug(problem.name)}">', '  <link name="world"/>',
           '  <joint name="base_mount" type="fixed">', '    <parent link="world"/>', '    <child link="base"/>',
           f'    <origin xyz="{_f(problem.base_position[0])} {_f(problem.base_position[1])} 0" '
           f'rpy="0 0 {_f(_yaw(problem.base_heading))}"/>', '  </joint>', '  <link name="base"/>']
    if r == 0:
        out.append("  <!-- radius 0: the arm is a line; no collision geometry -->")

    def shapes(length, sphere_at_end=False):
        vis = max(r, 0.02 * h)
        body = []
        for tag in ("visual", "collision") if r > 0 else ("visual",):
            rad = r if tag == "collision" else vis
            if length > 0:
                body += [f"    <{tag}>", f'      <origin xyz="{_f(length / 2)} 0 0" rpy="0 {_f(math.pi / 2)} 0"/>',
                         f'      <geometry><cylinder radius="{_f(rad)}" length="{_f(length)}"/></geometry>',
                         f"    </{tag}>"]
            body += [f"    <{tag}>", '      <origin xyz="0 0 0"/>',
                     f'      <geometry><sphere radius="{_f(rad)}"/></geometry>', f"    </{tag}>"]
        return body

    parent = "base"
    for i in range(1, n + 1):
        out += [f'  <joint name="joint_{i}" type="revolute">', f'    <parent link="{parent}"/>',
                f'    <child link="link_{i}"/>', f'    <origin xyz="{_f(0.0 if i == 1 else h)} 0 0"/>',
                '    <axis xyz="0 0 -1"/>',
                f'    <limit lower="{_f(-lim)}" upper="{_f(lim)}" effort="0" velocity="{_f(vel[i - 1])}"/>',
                '  </joint>', f'  <link name="link_{i}">'] + shapes(h) + ["  </link>"]
        parent = f"link_{i}"
    out += ['  <joint name="tip_mount" type="fixed">', f'    <parent link="link_{n}"/>', '    <child link="tip"/>',
            f'    <origin xyz="{_f(h)} 0 0"/>', "  </joint>", '  <link name="tip">'] + shapes(0.0) + ["  </link>",
                                                                                                  "</robot>"]
    return "\n".join(out) + "\n"


# -- the scene's geometry ---------------------------------------------------------------------

def convex_parts(vertices, rtol=1e-12):
    """Convex pieces (each an (k, 2) array, counter-clockwise) whose union is the polygon.

    Constrained Delaunay triangles (shapely), merged across shared edges while the union stays
    convex (Hertel-Mehlhorn style; not the fewest pieces, but few).
    """
    poly = shapely.Polygon(np.asarray(vertices, dtype=float))
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    hull = poly.convex_hull
    if abs(hull.area - poly.area) <= rtol * hull.area:
        return [np.asarray(shapely.geometry.polygon.orient(hull).exterior.coords)[:-1]]
    parts = [shapely.geometry.polygon.orient(t) for t in shapely.constrained_delaunay_triangles(poly).geoms]
    merged = True
    while merged:
        merged = False
        for i in range(len(parts)):
            for j in range(i + 1, len(parts)):
                a, b = parts[i], parts[j]
                if a.intersection(b).length <= 0:  # no shared edge
                    continue
                u = shapely.union(a, b)
                if u.geom_type == "Polygon" and abs(u.convex_hull.area - u.area) <= rtol * u.convex_hull.area:
                    parts[i] = shapely.geometry.polygon.orient(shapely.simplify(u, 0.0))
                    del parts[j]
                    merged = True
                    break
            if merged:
                break
    return [np.asarray(p.exterior.coords)[:-1] for p in parts]


def wall_chords(tunnel, tol):
    """The two walls of ``tunnel`` as chords: a list of (side, (m, 2) points) per piece, each piece's
    polyline within ``tol`` (sagitta) of the exact wall (lines: their two ends)."""
    out = []
    h = tunnel.width / 2
    for (l, k), u0 in zip(tunnel.pieces, tunnel.breaks[:-1]):
        if k == 0:
            u = np.array([u0, u0 + l])
        else:
            # the outer wall has the larger radius 1/|k| + h: its chords set the count
            R = 1 / abs(k) + h
            angle = abs(k) * l
            m = max(1, int(math.ceil(angle / (2 * math.acos(max(-1.0, 1 - tol / R))))))
            u = np.linspace(u0, u0 + l, m + 1)
        c, nr = tunnel.point(u), tunnel.normal(u)
        out.append(("right", c + h * nr))
        out.append(("left", c - h * nr))
    return out


@dataclass(frozen=True)
class SceneGeom:
    """One geom of the scene: ``name``, ``kind`` ("obstacle" or "wall"), ``feature`` (the index of
    the obstacle, or of the wall as :class:`snakeopt.clearance.Geometry` numbers them: obstacles
    first, then two per tunnel, right then left), ``xml`` (its ``<geom>``) and ``mesh`` (its
    ``<mesh>`` asset or "")."""

    name: str
    kind: str
    feature: int
    xml: str
    mesh: str = ""


def scene_geoms(problem):
    """The obstacles and walls as MuJoCo geoms (list of :class:`SceneGeom`)."""
    L = problem.length
    H = HEIGHT * L
    cls = 'contype="1" conaffinity="2"'
    out = []
    for i, ob in enumerate(problem.obstacles):
        if ob.kind == "circle":
            out.append(SceneGeom(f"obstacle_{i}", "obstacle", i,
                                 f'<geom name="obstacle_{i}" type="cylinder" pos="{_f(ob.center[0])} {_f(ob.center[1])} 0" '
                                 f'size="{_f(ob.radius)} {_f(H)}" {cls} rgba="0.6 0.6 0.6 1"/>'))
            continue
        for j, part in enumerate(convex_parts(ob.vertices)):
            name = f"obstacle_{i}_{j}"
            verts = " ".join(f"{_f(x)} {_f(y)} {_f(z)}" for z in (-H, H) for x, y in part)
            out.append(SceneGeom(name, "obstacle", i,
                                 f'<geom name="{name}" type="mesh" mesh="{name}" {cls} rgba="0.6 0.6 0.6 1"/>',
                                 f'<mesh name="{name}" vertex="{verts}"/>'))
    n_obs = len(problem.obstacles)
    eps = WALL_RADIUS * L
    for t_i, t in enumerate(problem.tunnels):
        for p_i, (side, pts) in enumerate(wall_chords(t, WALL_TOL * L)):
            f = n_obs + 2 * t_i + (0 if side == "right" else 1)
            for c in range(len(pts) - 1):
                name = f"wall_{t_i}_{side}_{p_i // 2}_{c}"
                a, b = pts[c], pts[c + 1]
                out.append(SceneGeom(name, "wall", f,
                                     f'<geom name="{name}" type="capsule" fromto="{_f(a[0])} {_f(a[1])} 0 '
                                     f'{_f(b[0])} {_f(b[1])} 0" size="{_f(eps)}" {cls} rgba="0.2 0.6 0.2 1"/>'))
    return out


# -- MJCF -------------------------------------------------------------------------------------

def mjcf(problem, solution=None, fit="nonlinear", links=None, speed=1.0) -> str:
    """The scene as MJCF text: the arm (hinges about -z with the joint limit, capsules of the
    radius), the obstacles and walls (:func:`scene_geoms`), and with a fitted ``solution`` a keyframe
    per frame (qpos = ``fit``'s joint angles, time = progress / ``speed``)."""
    n = _links(problem, solution, links)
    _check_speed(speed)
    if n > MJCF_MAX_LINKS:
        from .errors import ProblemError

        raise ProblemError(too_many_links(n), key="links")
    h = problem.length / n
    L = problem.length
    r = float(problem.radius) if problem.radius > 0 else LINE_RADIUS * L
    lim = joint_range(problem)
    geoms = scene_geoms(problem)
    name = html.escape(problem.name, quote=True)
    out = [f'<mujoco model="snakeopt: {name}">',
           '  <compiler angle="radian" autolimits="true"/>',
           # a kinematic replay: no gravity; distances to 1e-10 from MuJoCo's convex solver
           '  <option gravity="0 0 0" ccd_tolerance="1e-12" ccd_iterations="500"/>']
    meshes = [g.mesh for g in geoms if g.mesh]
    if meshes:
        out += ["  <asset>"] + [f"    {m}" for m in meshes] + ["  </asset>"]
    out.append("  <worldbody>")
    out += [f"    {g.xml}" for g in geoms]
    b = problem.base_position
    out.append(f'    <body name="base" pos="{_f(b[0])} {_f(b[1])} 0" euler="0 0 {_f(_yaw(problem.base_heading))}">')
    indent = "      "
    arm = 'contype="2" conaffinity="1" rgba="0.85 0.2 0.2 1"'
    # MuJoCo compiles moving bodies only with a mass: a nominal one (1/n each, a solid rod's inertia);
    # the replay is kinematic, snakeopt models no dynamics
    mass, rho = 1.0 / n, max(r, 0.01 * h)
    inertia = f"{_f(mass * rho ** 2 / 2)} {_f(mass * (3 * rho ** 2 + h ** 2) / 12)} {_f(mass * (3 * rho ** 2 + h ** 2) / 12)}"
    for i in range(1, n + 1):
        pos = "0 0 0" if i == 1 else f"{_f(h)} 0 0"
        out.append(f'{indent}<body name="link_{i}" pos="{pos}">')
        out.append(f'{indent}  <inertial pos="{_f(h / 2)} 0 0" mass="{_f(mass)}" diaginertia="{inertia}"/>')
        out.append(f'{indent}  <joint name="joint_{i}" type="hinge" axis="0 0 -1" range="{_f(-lim)} {_f(lim)}"/>')
        out.append(f'{indent}  <geom name="link_{i}" type="capsule" fromto="0 0 0 {_f(h)} 0 0" size="{_f(r)}" {arm}/>')
        indent += "  "
    out.append(f'{indent}<site name="tip" pos="{_f(h)} 0 0"/>')
    for i in range(n, 0, -1):
        indent = indent[:-2]
        out.append(f"{indent}</body>")
    out += ["    </body>", "  </worldbody>"]
    if solution is not None and solution.frames and fit in solution.frames[0].fits:
        from .approach import progress

        out.append("  <keyframe>")
        t = progress(solution.frames)
        for k, (f, tk) in enumerate(zip(solution.frames, t)):
            q = " ".join(_f(v) for v in f.fits[fit].q)
            out.append(f'    <key name="frame_{k}" time="{_f((tk - t[0]) / speed)}" qpos="{q}"/>')
        out.append("  </keyframe>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


# -- trajectory -------------------------------------------------------------------------------

def trajectory(solution, fit="nonlinear", speed=1.0) -> dict:
    """The plan as a joint trajectory (``trajectory.json``): joint names, and per frame the time from
    start (the maneuver's progress / ``speed``, length units per second), the joint positions (the
    fit's ``q``, radians) and velocities (its ``qdot`` x ``speed``, radians per second), with the
    frame's depth and phase."""
    from .approach import progress

    _check_speed(speed)
    frames = solution.frames
    if not frames or fit not in frames[0].fits:
        raise ValueError(f"the solution has no {fit!r} fit; run snakeopt.fit first")
    t = progress(frames)
    n = frames[0].fits[fit].q.size
    points = []
    for k, (f, tk) in enumerate(zip(frames, t)):
        r = f.fits[fit]
        if r.qdot is None:
            raise ValueError(f"frames[{k}].fits.{fit}.qdot: expected the fit's joint rates, found none")
        points.append({"time_from_start": float((tk - t[0]) / speed), "positions": r.q.tolist(),
                       "velocities": [float(v) * speed for v in r.qdot], "depth": f.depth, "phase": f.phase})
    if not all(math.isfinite(v) for p in points for v in [p["time_from_start"]] + p["velocities"]):
        raise ValueError("the trajectory's times or velocities are not finite at this speed")
    return {"format": "snakeopt-trajectory-1", "fit": fit, "speed": float(speed),
            "joint_names": [f"joint_{i}" for i in range(1, n + 1)], "points": points}

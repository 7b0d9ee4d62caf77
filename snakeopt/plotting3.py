"""Spatial pictures: the tube as a translucent surface, obstacles as solids, backbones as lines.

Every function takes ``ax=None`` (a new 3D axes), draws, and returns the artists it made;
matplotlib is imported inside the functions, as in :mod:`snakeopt.plotting`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tube_surface", "obstacle_mesh", "plot_spatial_field", "plot_spatial_maneuver", "plot_spatial_arm", "equal_limits",
           "scene_points", "VIEW"]

#: The fixed view of the spatial pictures (elevation, azimuth in degrees).
VIEW = (22.0, -58.0)


def tube_surface(tunnel, n_along=120, n_around=24):
    """The tube wall as a grid: points shape (n_along, n_around, 3) at width / 2 from the centreline,
    around it in the transported frame (n1, n2)."""
    u = np.linspace(0.0, tunnel.length, n_along)
    R, c = tunnel.pose(u)
    phi = np.linspace(0.0, 2 * np.pi, n_around)
    h = tunnel.width / 2
    ring = np.cos(phi)[None, :, None] * R[:, None, :, 0] + np.sin(phi)[None, :, None] * R[:, None, :, 1]
    return c[:, None, :] + h * ring


def obstacle_mesh(obstacle):
    """A triangle mesh (trimesh) of an obstacle of :mod:`snakeopt.obstacle3`, for drawing."""
    import trimesh

    from .obstacle3 import Box, Capsule, Cylinder, Mesh, Polyhedron, Prism, Sphere

    if isinstance(obstacle, Sphere):
        m = trimesh.creation.icosphere(subdivisions=3, radius=obstacle.radius)
        m.apply_translation(obstacle.center)
        return m
    if isinstance(obstacle, Box):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = obstacle.rotation, obstacle.center
        return trimesh.creation.box(extents=2 * obstacle.half, transform=T)
    if isinstance(obstacle, (Capsule, Cylinder)):
        axis = obstacle.b - obstacle.a
        L = float(np.linalg.norm(axis))
        T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / L) if L > 0 else np.eye(4)
        T[:3, 3] = 0.5 * (obstacle.a + obstacle.b)
        if isinstance(obstacle, Capsule):
            return trimesh.creation.capsule(height=L, radius=obstacle.radius, transform=T)
        return trimesh.creation.cylinder(radius=obstacle.radius, height=L, transform=T)
    if isinstance(obstacle, Prism):
        m = trimesh.creation.extrude_polygon(obstacle.polygon, obstacle.z1 - obstacle.z0)
        m.apply_translation([0.0, 0.0, obstacle.z0])
        return m
    if isinstance(obstacle, (Mesh, Polyhedron)):
        return obstacle.mesh
    raise TypeError(f"no drawing for {type(obstacle).__name__}")


def _axes3d(ax):
    if ax is None:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        ax.view_init(*VIEW)
    return ax


def plot_spatial_field(problem, ax=None, clip=None):
    """The tubes (translucent), the obstacles (solid; prisms clipped to x3 in ``clip``) and the free
    tip's goal (a red star) where the problem has one.

    Returns the list of artists.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ax = _axes3d(ax)
    artists = []
    for t in problem.tunnels:
        W = tube_surface(t)
        artists.append(ax.plot_surface(W[..., 0], W[..., 1], W[..., 2], color="tab:blue", alpha=0.18, linewidth=0))
        c = t.point(np.linspace(0.0, t.length, 200))
        artists += ax.plot(c[:, 0], c[:, 1], c[:, 2], color="tab:blue", lw=0.6, ls="--")
    for o in problem.obstacles:
        m = obstacle_mesh(o)
        if clip is not None:
            import trimesh

            m = trimesh.intersections.slice_mesh_plane(m, [0, 0, 1], [0, 0, clip[0]], cap=True)
            m = trimesh.intersections.slice_mesh_plane(m, [0, 0, -1], [0, 0, clip[1]], cap=True)
        coll = Poly3DCollection(m.vertices[m.faces], facecolor="0.55", edgecolor="none", alpha=0.6)
        ax.add_collection3d(coll)
        artists.append(coll)
    if getattr(problem, "goal", None) is not None:
        g = problem.goal
        artists += ax.plot([g[0]], [g[1]], [g[2]], marker="*", ms=11, color="tab:red", ls="none")
    return artists


def _picks(count, every):
    """Every ``every``-th frame of ``count``, the last always."""
    picks = list(range(0, count, every))
    if picks[-1] != count - 1:
        picks.append(count - 1)
    return picks


def plot_spatial_maneuver(problem, frames, ax=None, every=None, samples=201):
    """The field and the backbone of frames (every ``every``-th, the last always), colored by depth.

    Returns the list of artists (the backbones' lines last, one a frame drawn).
    """
    import matplotlib

    ax = _axes3d(ax)
    artists = plot_spatial_field(problem, ax)
    picks = _picks(len(frames), every or max(1, len(frames) // 8))
    cmap = matplotlib.colormaps["viridis"]
    s = np.linspace(0.0, problem.length, samples)
    pts = [problem.base_point]
    for k, i in enumerate(picks):
        x = frames[i].curve.position(s)
        pts.append(x)
        artists += ax.plot(x[:, 0], x[:, 1], x[:, 2], color=cmap(k / max(len(picks) - 1, 1)), lw=1.6)
    equal_limits(ax, [*pts, scene_points(problem)])
    ax.set_title(f"{problem.name}: {len(frames)} frames, depth {frames[0].depth:g} to {frames[-1].depth:g}",
                 parse_math=False)  # names are plain text
    return artists


def plot_spatial_arm(problem, solution, fit="nonlinear", ax=None, every=None, samples=201):
    """The field, the backbone and the discrete arm of ``fit`` (joints and links) in frames (every
    ``every``-th, the last always), colored by depth as in :func:`plot_spatial_maneuver`.

    Returns the list of artists (per frame drawn, its backbone then its arm).
    """
    import matplotlib

    frames = solution.frames
    if not frames or fit not in frames[0].fits:
        raise ValueError(f"the solution has no {fit!r} fit to draw")
    ax = _axes3d(ax)
    artists = plot_spatial_field(problem, ax)
    picks = _picks(len(frames), every or max(1, len(frames) // 5))
    cmap = matplotlib.colormaps["viridis"]
    s = np.linspace(0.0, problem.length, samples)
    pts = [problem.base_point]
    for k, i in enumerate(picks):
        color = cmap(k / max(len(picks) - 1, 1))
        x = frames[i].curve.position(s)
        j = np.asarray(frames[i].fits[fit].joints)
        pts += [x, j]
        artists += ax.plot(x[:, 0], x[:, 1], x[:, 2], color=color, lw=0.8, alpha=0.6)
        artists += ax.plot(j[:, 0], j[:, 1], j[:, 2], "-o", color=color, lw=1.6, ms=2.5)
    equal_limits(ax, [*pts, scene_points(problem)])
    n = len(frames[0].fits[fit].q)
    ax.set_title(f"{problem.name}: the {fit} fit, {n} links (thin: the backbone)", parse_math=False)
    return artists


def scene_points(problem, reach=0.5):
    """Points a picture of the problem should hold, shape (m, 3): the base, the tunnels' centrelines,
    the goal and the corners of the obstacles' bounding boxes, clipped to ``reach`` x the arm's
    length around the base, tunnel and goal (a tall prism does not shrink the picture)."""
    goal = [] if getattr(problem, "goal", None) is None else [problem.goal]
    core = np.vstack([problem.base_point, *(t.point(np.linspace(0.0, t.length, 50)) for t in problem.tunnels), *goal])
    lo, hi = core.min(axis=0) - reach * problem.length, core.max(axis=0) + reach * problem.length
    boxes = [np.clip(obstacle_mesh(o).bounds, lo, hi) for o in problem.obstacles]
    return np.vstack([core, *boxes])


def equal_limits(ax, points, pad=1.05):
    """Cube limits (one scale on the three axes) holding ``points`` (a list of arrays of 3-vectors),
    and the axes' labels."""
    allp = np.vstack([np.atleast_2d(p) for p in points])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * pad
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_zlabel("x3")

"""Spatial pictures: the drawn geometry is the geometry (tube radius, mesh vertices, backbones)."""

import numpy as np
import pytest

from snakeopt import lie
from snakeopt.curve3 import HelixPiece, SpatialCurve
from snakeopt.modes import mode_family
from snakeopt.obstacle3 import Box, Capsule, Cylinder, Prism, Sphere
from snakeopt.planner3 import SpatialFrame, SpatialProblem
from snakeopt.plotting3 import obstacle_mesh, plot_spatial_maneuver, tube_surface
from snakeopt.tunnel3 import SpatialTunnel, arc, helix, line, nearest_on_curve

TUNNEL = SpatialTunnel([0.05, 0.1, 0.45], [0.2, 0.3, 1.0], [1.0, 0.0, 0.0], 0.05,
                       (line(0.05), helix(0.35, 8.0, 6.0, 0.5), arc(0.1, 5.0, 1.0)))


def test_the_tube_surface_is_at_half_the_width():
    W = tube_surface(TUNNEL, 60, 12).reshape(-1, 3)
    d, _ = nearest_on_curve(TUNNEL.centreline, W, 1e-13, TUNNEL.max_curvature)
    assert np.allclose(d, 0.025, atol=1e-12, rtol=0)


R = lie.rotation_matrix(lie.exp_twist((0.3, -0.5, 0.9, 0.0, 0.0, 0.0)))


@pytest.mark.parametrize("obstacle", [
    Sphere([0.1, 0.2, 0.3], 0.05), Box([0.1, 0.2, 0.3], [0.02, 0.03, 0.04], R),
    Capsule([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], 0.03), Cylinder([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], 0.03),
    Prism([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.05, 0.03], [0.0, 0.1]], -0.1, 0.2),
], ids=lambda o: type(o).__name__)
def test_drawn_obstacles_have_their_vertices_on_the_surface(obstacle):
    m = obstacle_mesh(obstacle)
    assert m.is_watertight
    assert np.allclose(obstacle.signed_distance(m.vertices), 0.0, atol=1e-12, rtol=0)


def test_the_maneuver_draws_each_picked_backbone():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fam = mode_family("fourier", 2)
    frames = [SpatialFrame(d, np.zeros(2), np.zeros(2), 0.0,
                           SpatialCurve((HelixPiece(1.0, 2.0 + d, 1.0, d),), np.zeros(3), np.eye(3)))
              for d in np.linspace(0, 0.3, 10)]
    pb = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), TUNNEL, (Sphere([0.3, 0.0, 0.5], 0.05),), fam, 0.01,
                        10, (0.0, 0.3), name="drawn")
    artists = plot_spatial_maneuver(pb, frames, every=4)
    # frames 0, 4, 8 and the last (9): the last four artists
    s = np.linspace(0.0, 1.0, 201)
    for line_, i in zip(artists[-4:], (0, 4, 8, 9)):
        x, y, z = line_.get_data_3d()
        assert np.allclose(np.c_[x, y, z], frames[i].curve.position(s), atol=1e-15, rtol=0)
    plt.close("all")


def test_the_goal_is_drawn_and_in_view():
    import dataclasses

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from snakeopt.plotting3 import plot_spatial_field, scene_points

    fam = mode_family("fourier", 2)
    pb = SpatialProblem(1.0, 30.0, np.zeros(3), np.eye(3), TUNNEL, (), fam, 0.01, 10, (0.0, 0.6), name="goal",
                        goal=np.array([0.9, -0.7, 1.2]))
    artists = plot_spatial_field(pb)
    x, y, z = artists[-1].get_data_3d()
    assert np.array_equal(np.c_[x, y, z], pb.goal[None]) and artists[-1].get_marker() == "*"
    assert any(np.array_equal(p, pb.goal) for p in scene_points(pb))
    assert not any(np.array_equal(p, pb.goal) for p in scene_points(dataclasses.replace(pb, goal=None)))
    plt.close("all")

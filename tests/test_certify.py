"""The certificate's tube-wall distances: the closed form (:class:`snakeopt.certify.TubeWall`) against
the branch and bound of :func:`snakeopt.certify.tube_wall_distance`."""

import numpy as np
import pytest

from snakeopt.certify import tube_wall_distance, wall_distance
from snakeopt.problem3 import load_spatial_problem

from conftest import ROOT


@pytest.fixture(scope="module")
def library():
    return {name: load_spatial_problem(ROOT / "problems" / "spatial" / f"{name}.toml") for name in ("pipe_elbows", "wing_box")}


@pytest.mark.parametrize("name", ["pipe_elbows", "wing_box"])
def test_wall_distance_matches_certify(library, name):
    """The closed-form wall distance (lines and arcs) against certify's branch and bound, 1e-10,
    on points around the whole tube, past both ends (the rims) among them."""
    t = library[name].tunnel
    rng = np.random.default_rng(3)
    u = rng.uniform(-0.06, t.length + 0.06, 1500)
    X = t.point(np.clip(u, 0.0, t.length)) + rng.normal(scale=0.025, size=(1500, 3))
    assert np.sum(u < 0) > 50 and np.sum(u > t.length) > 50
    assert np.allclose(wall_distance(t, X), tube_wall_distance(t, X), rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["pipe_elbows", "wing_box"])
def test_wall_distance_is_exact_on_and_near_the_centreline(library, name):
    """On the centreline the wall is width / 2 away (1e-12; an expanded |x - x0|^2 lost it to 6.5e-9),
    and near it the closed form is the branch and bound's (its tol 1e-12)."""
    t = library[name].tunnel
    u = np.linspace(1e-3, t.length - 1e-3, 400)
    on = t.point(u)
    assert np.allclose(wall_distance(t, on), t.width / 2, rtol=0, atol=1e-12)
    near = on + np.random.default_rng(5).normal(scale=1e-6, size=on.shape)
    assert np.allclose(wall_distance(t, near), tube_wall_distance(t, near), rtol=0, atol=2e-12)

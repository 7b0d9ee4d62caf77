"""snakeopt.paper: the closed form of the paper's example against a hand-written eq 27 and the planner."""

import numpy as np

from snakeopt.paper import closed_form_curve, closed_form_frames
from snakeopt.planner import Planner
from snakeopt.problem import load_problem

from test_planner import eq27


def test_the_closed_form_is_eq_27_and_what_the_planner_solves():
    pb = load_problem().with_options(steps=7)
    sol = Planner(pb).plan()
    frames = closed_form_frames(pb, [f.depth for f in sol.frames], samples=201)
    for f, (xy, th) in zip(sol.frames, frames):
        s1 = pb.length - f.depth
        assert np.max(np.abs(th - eq27(f.s, s1))) <= 1e-12  # the hand-written formula of eq 27
        assert np.allclose(xy, f.xy, rtol=0, atol=1e-10) and np.allclose(th, f.theta, rtol=0, atol=1e-10)
        # eq 23: the base segment's tip at the entrance (0, h) for every s1
        c = closed_form_curve(pb, f.depth)
        assert np.allclose(c.position(np.array([s1])), [pb.tunnels[0].entrance], rtol=0, atol=1e-12)


def test_the_direct_numpy_evaluation_gives_the_same_frames():
    """bench's lower limit (eq 27 in numpy, no curve objects) computes the frames the curve pipeline does."""
    from snakeopt.paper import closed_form_samples

    pb = load_problem()
    depths = np.linspace(0.0, 0.55, 23)
    for d, (xy, th) in zip(depths, closed_form_frames(pb, depths, samples=201)):
        xy2, th2 = closed_form_samples(pb, d, samples=201)
        assert np.allclose(xy2, xy, rtol=0, atol=1e-13) and np.allclose(th2, th, rtol=0, atol=1e-13), d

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

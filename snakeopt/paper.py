"""The paper's example in closed form (section 2.3): the maneuver of Figure 5 without a solver.

The base segment is the one-mode shape of eq 24 whose coefficient eq 23 gives, so that its tip is
at the tunnel entrance (0, h) heading along x2 for every s1 = L - d; the rest is the tunnel's own
curvature as a travelling wave (eq 25); together they are eq 27. The planner solves the same frames
with IPOPT (``tests/test_planner.py`` compares both to a hand-written eq 27), and ``snakeopt
bench`` times this closed form as the lower limit of a planner step.
"""

from __future__ import annotations

import math

import numpy as np

from .curve import ArcPiece, Curve, ModalPiece, clip_chain
from .modes import J0_FIRST_ZERO, inverse_j0, mode_family

__all__ = ["closed_form_curve", "closed_form_frames"]


def closed_form_curve(problem, depth) -> Curve:
    """The backbone of the paper's example at insertion depth ``depth`` (eqs 23-25, 27).

    ``problem`` is a problem of the paper's shape: the base at the origin heading along x2, one
    tunnel whose entrance lies on the x2 axis at distance h, heading along x2.
    """
    t = problem.tunnels[0]
    h = float(np.hypot(*(t.entrance - problem.base_position)))
    s1 = problem.length - depth
    a = 2 * math.pi / s1 * inverse_j0(h / s1, J0_FIRST_ZERO)  # eq 23
    pieces = [ModalPiece(mode_family("paper"), (a,), s1)]  # eq 24
    pieces += [ArcPiece(l, k) for l, k in clip_chain(t.pieces, 0.0, depth)]  # eq 25: the occupied part
    return Curve(tuple(pieces), origin=problem.base_position, heading=problem.base_heading)


def closed_form_frames(problem, depths, samples=201):
    """(positions (samples, 2), theta (samples,)) of every depth, at ``samples`` arc lengths uniform in s."""
    s = np.linspace(0.0, problem.length, samples)
    return [(c.position(s), c.theta(s)) for c in (closed_form_curve(problem, d) for d in depths)]

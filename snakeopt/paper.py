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

from .curve import ArcPiece, Curve, ModalPiece, arc_displacement, clip_chain
from .modes import J0_FIRST_ZERO, inverse_j0, mode_family

__all__ = ["closed_form_curve", "closed_form_frames", "closed_form_samples"]

#: Gauss-Legendre nodes per sample interval of the direct evaluation (an interval of the base is at
#: most L / (samples - 1) long, where theta turns by at most a few hundredths of a radian: 6 nodes
#: integrate sin and cos of it to machine precision).
_NODES = 6
_XI, _W = np.polynomial.legendre.leggauss(_NODES)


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


def closed_form_samples(problem, depth, samples=201):
    """Eq 27 evaluated directly in numpy, no curve objects: (positions (samples, 2), theta (samples,)).

    The honest lower limit of a planner step (``snakeopt bench``): theta of the base from eq 24 with
    the coefficient of eq 23, theta and position of the tunnel part from its arcs in closed form, and
    the base's position by Gauss-Legendre quadrature of (sin theta, cos theta) over each interval
    between consecutive samples (:data:`_NODES` nodes), summed. The same numbers as
    :func:`closed_form_frames` (``tests/test_paper.py``).
    """
    t = problem.tunnels[0]
    p0, th0, L = np.asarray(problem.base_position, dtype=float), float(problem.base_heading), problem.length
    h = float(np.hypot(*(t.entrance - p0)))
    s1 = L - depth
    a = 2 * math.pi / s1 * inverse_j0(h / s1, J0_FIRST_ZERO)  # eq 23
    c = a * s1 / (2 * math.pi)  # eq 24 integrated: theta = theta0 + c sin(2 pi s / s1)
    s = np.linspace(0.0, L, samples)
    theta = np.empty(samples)
    xy = np.empty((samples, 2))
    base = s <= s1
    sb = s[base]
    theta[base] = th0 + c * np.sin(2 * math.pi * sb / s1)
    # the base: quadrature over each interval between consecutive samples (the last one up to s1)
    ends = np.append(sb, s1) if sb[-1] < s1 else sb
    xi, w = _XI, _W
    lo, hi = ends[:-1], ends[1:]
    u = lo[:, None] + (hi - lo)[:, None] * (xi + 1) / 2
    th = th0 + c * np.sin(2 * math.pi * u / s1)
    half = (hi - lo)[:, None] / 2 * w
    steps = np.stack([np.sum(half * np.sin(th), axis=1), np.sum(half * np.cos(th), axis=1)], axis=1)
    cum = np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])
    xy[base] = p0 + cum[: sb.size]
    # the tunnel part (eq 25): its arcs from the entrance, where the base ends (eq 23)
    rest = ~base
    if np.any(rest):
        u = s[rest] - s1
        lengths = np.array([l for l, _ in t.pieces], dtype=float)
        kap = np.array([k for _, k in t.pieces], dtype=float)
        starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        head = t.heading + np.concatenate([[0.0], np.cumsum(kap * lengths)[:-1]])
        pos = [np.asarray(t.entrance, dtype=float)]
        for l, k, h0 in zip(lengths[:-1], kap[:-1], head[:-1]):
            pos.append(pos[-1] + arc_displacement(l, h0, k))
        j = np.clip(np.searchsorted(starts, u, side="right") - 1, 0, len(lengths) - 1)
        v = u - starts[j]
        theta[rest] = head[j] + kap[j] * v
        xy[rest] = np.asarray(pos)[j] + arc_displacement(v, head[j], kap[j])
    return xy, theta


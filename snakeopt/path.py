"""The tip's path: the tunnels in order and the connectors between them (Figure 3), and the
segments of eq 10 at a depth.

The path starts at the first entrance (path position 0) and runs through every tunnel; between two
tunnels the tip follows a *connector*, the optimum of the exterior NLP between the two frames with
the length that minimizes the scale-free bending energy l * int kappa^2 (found by a coarse scan and
scipy's bounded Brent method), so when the tip enters the next tunnel the ``between`` segment starts
exactly where the connector was. The path is built once per plan, before the time stepper
(:mod:`snakeopt.planner`) runs; :func:`layout` is the pure function of eq 10 that the stepper
calls at every depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .curve import ArcPiece, ModalPiece
from .errors import PlanningError, ProblemError
from .pose import relative_pose

__all__ = ["Leg", "build_path", "connector", "connector_length", "path_end", "check_path", "layout"]


@dataclass(frozen=True)
class Leg:
    """A stretch of the tip's path: a tunnel or a connector, starting at path position ``start``."""

    kind: str  # "tunnel" or "connector"
    index: int
    start: float
    length: float
    pieces: tuple  # ArcPiece... for tunnels, one ModalPiece for connectors (in space: HelixPiece, ModalPiece3)
    entry: tuple  # (point (2,), heading); in space (R (3, 3), x (3,)) (snakeopt.planner3.spatial_path)
    exit: tuple


def build_path(problem, solve, family):
    """The legs of ``problem``'s path in order: tunnels, with a connector between each two.

    ``solve(length, start, end, x0=None, label=None, fallback=True, rescue=True)`` solves the
    exterior segment between two frames (the planner's ``solve_segment`` for the ``between`` role)
    and ``family`` is its mode family. Returns a tuple of :class:`Leg`; checks the path with
    :func:`check_path`.
    """
    legs, pos = [], 0.0
    for i, t in enumerate(problem.tunnels):
        if i > 0:
            legs.append(connector(i - 1, legs[-1].exit, (t.entrance, t.heading), pos, solve, family))
            pos += legs[-1].length
        pcs = tuple(ArcPiece(l, k) for l, k in t.pieces)
        legs.append(Leg("tunnel", i, pos, t.length, pcs, (t.entrance.copy(), t.heading), t.exit()))
        pos += t.length
    legs = tuple(legs)
    check_path(problem, legs)
    return legs


def tunnel_leg(tunnel, index, start):
    """The leg of a spatial tunnel (:class:`snakeopt.tunnel3.SpatialTunnel`) number ``index`` at path
    position ``start``: its pieces, ``entry`` and ``exit`` its frames (R shape (3, 3), x shape (3,))
    at its ends."""
    R0, x0 = tunnel.pose(np.array([0.0]))
    return Leg("tunnel", index, start, tunnel.length, tuple(tunnel.pieces), (R0[0], x0[0]), tunnel.exit())


def path_end(legs):
    """The path position where the last leg ends (the tip leaves the last tunnel)."""
    return legs[-1].start + legs[-1].length if legs else 0.0


def connector(index, start, end, pos, solve, family):
    """The connector from frame ``start`` to frame ``end`` (each (point, heading)) at path position
    ``pos``: the exterior optimum of the length minimizing l * E(l), as a :class:`Leg`.

    Raises PlanningError when no length from 1.01 to 1.8 chords is feasible.
    """
    z, _ = relative_pose(start[0], start[1], end[0], end[1])
    chord = float(np.hypot(*z))

    def energy(length, x0, rescue):
        res, _, _ = solve(length, start, end, x0=x0, label=f"connector {index}", fallback=x0 is None, rescue=rescue)
        x = res.coeffs
        return length * float(x @ family.energy_matrix(length) @ x), x

    length, x = connector_length(index, chord, energy)
    # the final connector, solved once more at exactly this length
    res, _, _ = solve(length, start, end, x0=x, label=f"connector {index}")
    piece = ModalPiece(family, tuple(res.coeffs), length)
    return Leg("connector", index, pos, length, (piece,), (np.asarray(start[0]), start[1]),
               (np.asarray(end[0]), end[1]))


def connector_length(index, chord, energy, patience=None):
    """The length of connector ``index`` (between tunnels index and index + 1, ``chord`` apart)
    minimizing the scale-free bending energy l * E(l), in any dimension: (length, coefficients
    of the solve nearest it).

    ``energy(length, x0, rescue)`` solves the exterior segment of that length (warm from
    coefficients ``x0``, or cold with ``x0`` None; ``rescue``: with the last resorts) and returns
    (l * E(l), coefficients), raising PlanningError where it fails. A coarse scan over 1.01 to 1.8
    chords, warm-started from the short end, where the connector is nearly straight (again with
    the last resorts when no length solves), then Brent's bounded method (scipy) between the
    scan's neighbours of its best length, each solve warm from the nearest length solved so far.
    With ``patience`` the scan stops after that many lengths in a row past its best that do not
    improve on it (a failed length counts): the spatial planner's, where a length the obstacles
    block costs IPOPT seconds.

    Raises
    ------
    PlanningError
        No length from 1.01 to 1.8 chords is feasible.
    """
    best = {}
    rescue = [False]  # the scan first without the multistart's last resorts (seconds per infeasible length)

    def value(length, x0):
        try:
            return energy(length, x0, rescue[0])
        except PlanningError as exc:
            best.setdefault("error", str(exc))
            return math.inf, x0

    grid = chord * np.linspace(1.01, 1.8, 12)
    while True:
        vals, xs, x = [], [], None
        for length in grid:
            f, xn = value(length, x)
            vals.append(f)
            xs.append(xn)
            if math.isfinite(f):
                x = xn
            best_at = int(np.argmin(vals))
            if patience is not None and math.isfinite(vals[best_at]) and len(vals) - 1 - best_at >= patience:
                break
        if any(math.isfinite(v) for v in vals) or rescue[0]:
            break
        rescue[0] = True  # no length solved from the plain starts: again with the last resorts
    j = int(np.argmin(vals))
    if not math.isfinite(vals[j]):
        raise PlanningError(f"step 0: connector between tunnels {index} and {index + 1}: no feasible "
                            f"connector of length {1.01 * chord:.4g} to {1.8 * chord:.4g} "
                            f"({best.get('error', 'solver failure')})")
    solved = {float(grid[i]): xs[i] for i in range(len(vals)) if math.isfinite(vals[i])}

    def refine(length):
        near = min(solved, key=lambda l: abs(l - length))
        f, xn = value(length, solved[near])
        if math.isfinite(f):
            solved[float(length)] = xn
        return f

    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(vals) - 1)]
    opt = minimize_scalar(refine, bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-6 * chord, "maxiter": 60})
    length = float(opt.x) if math.isfinite(opt.fun) and opt.fun <= vals[j] else float(grid[j])
    return length, solved[min(solved, key=lambda l: abs(l - length))]


def check_path(pb, legs):
    """The rules of a schedule that runs to the end of the tip's path (``depth = [start, "end"]``,
    every field file), checked once the connectors are known (loading solves no NLP).

    Raises
    ------
    ProblemError
        The path is too long for the manipulator (the base segment at its end would not reach
        the first entrance), or, for a field, a base segment at the start would coil.
    """
    if pb.schedule.depth[1] is not None:
        return
    depth = path_end(legs)
    chord = float(np.hypot(*(pb.tunnels[0].entrance - pb.base_position)))
    field = pb.synthesis is not None
    if depth + chord >= pb.length:
        if field:
            raise ProblemError(f"the route is too long: it needs length {depth + chord:.4g} (base to first "
                               f"entrance {chord:.4g}, then {depth:.4g} along the tunnels), the manipulator has "
                               f"{pb.length:g}", path=pb.source, key="synthesis")
        raise ProblemError(f'"end" is depth {depth:.6g} (the end of the tip\'s path), which leaves a base segment '
                           f"of {pb.length - depth:.6g}, not longer than the distance {chord:.6g} from the base to "
                           f"the first entrance (expected a path shorter than {pb.length - chord:.6g})",
                           path=pb.source, key="schedule.depth[1]")
    if field and pb.schedule.depth[0] >= 0.9 * depth:
        raise ProblemError(f"the first entrance is {chord:.4g} from the base: the manipulator ({pb.length:g}) "
                           f"would coil before reaching it (the route needs a base segment of at most 2.5 times its "
                           f"chord at the start)", path=pb.source, key="synthesis")


def layout(length, legs, depth):
    """The segments of eq 10 at insertion depth ``depth``: a list of (role, kind, s0, s1, leg or None).

    ``length`` is the manipulator's length L and ``legs`` the tip's path (:class:`Leg`, in order,
    starting at path position 0 at the first entrance). Arc lengths s0 < s1 are physical, from the
    base: the base segment is [0, L - d]; a leg occupied by the tip up to depth d is interior (a
    tunnel, or a connector the tip is still on), a connector passed completely is the exterior
    segment ``between`` its tunnels, and past the last leg the rest is the free ``tip``.
    Zero-length segments are left out (depths within 1e-12 L of a leg's start or end are at it).
    """
    eps = 1e-12 * length
    out = []
    sb = length - depth
    if sb > 0:
        out.append(("base", "exterior", 0.0, sb, None))
    for leg in legs:
        if leg.start >= depth - eps:
            break
        occ = min(leg.length, depth - leg.start)
        s0 = sb + leg.start
        if leg.kind == "tunnel":
            out.append(("tunnel", "interior", s0, s0 + occ, leg))
        elif depth > leg.start + leg.length + eps:
            out.append(("between", "exterior", s0, s0 + leg.length, leg))
        else:
            out.append(("connector", "interior", s0, s0 + occ, leg))
    end = legs[-1].start + legs[-1].length if legs else 0.0
    if depth > end + eps:
        out.append(("tip", "exterior", sb + end, length, None))
    return out

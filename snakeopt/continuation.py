"""Continuation in depth: halving a step that fails, and telling a jump of the shape from a motion.

Both planners step their exterior solutions from depth to depth, each warm from the last. Two
things can go wrong between two frames that neither frame shows by itself:

- the warm solve fails, or lands on another branch (a motion the certificate refuses), though a
  shorter step would go: :func:`continue_in_depth` halves it, HALVINGS deep;
- the solution snaps: a fold of the branch being followed ends it, and the solver lands on
  another branch a distance J away. The motion check (at most ``tol`` per unit depth between
  frames: the planar ``certify.TOLERANCES["motion"]``, the spatial ``solution3.MOTION_TOL``)
  reads that as J / delta for a step delta, so a coarse enough schedule lets any snap through.
  :func:`screen_jump` solves the middle of a step whose motion stands out (:func:`stands_out`)
  and tells the two apart by how the rate scales with the step.

The states are the planners' own (opaque here): ``advance(d0, state, d1)`` solves depth d1 warm
from ``state`` at d0 and returns the state there (raising :class:`PlanningError` where it fails),
and ``rate(state_a, d_a, state_b, d_b)`` is the largest material-point displacement between the
two backbones per unit depth.
"""

from __future__ import annotations

from .errors import PlanningError

__all__ = ["HALVINGS", "SNAP_FLOOR", "SNAP_RATIO", "SNAP_GROWTH", "SNAP_LEVELS", "continue_in_depth", "screen_jump",
           "stands_out"]

#: A warm step that fails is retried as two half steps, down to 2**-HALVINGS of the schedule's step.
HALVINGS = 4

#: A step whose motion (per unit depth) is over SNAP_FLOOR and over SNAP_RATIO times the previous
#: step's is screened for a jump (:func:`stands_out`, :func:`screen_jump`). Material points of a
#: backbone that follows its tunnels move about 1 per unit depth.
SNAP_FLOOR = 2.0
SNAP_RATIO = 2.0
#: In the screen, a half step whose rate is at least SNAP_GROWTH times its whole step's is followed.
SNAP_GROWTH = 1.5
#: The screen's deepest halving (2**-SNAP_LEVELS of the step).
SNAP_LEVELS = 8

_SNAP = "a snap, which no finer schedule removes; an obstacle that lets the contact go gradually would"


def continue_in_depth(advance, d0, d1, start, level=0):
    """The state at depth d1 from ``start`` at d0: one warm solve ``advance(d0, start, d1)``, or,
    where it fails, the two halves in turn (each halved again as needed, HALVINGS deep): a
    continuation in depth whose intermediate solutions are not frames.

    Raises
    ------
    PlanningError
        The step fails at 2**-HALVINGS of its length; the message is the last failure's, with how
        deep it was halved.
    """
    try:
        return advance(d0, start, d1)
    except PlanningError as exc:
        if level == HALVINGS:
            raise PlanningError(f"{exc} (the step from depth {d0:.6g} halved {HALVINGS} times)") from None
    mid = 0.5 * (d0 + d1)
    half = continue_in_depth(advance, d0, mid, start, level + 1)
    return continue_in_depth(advance, mid, d1, half, level + 1)


def stands_out(moved, previous):
    """Whether a step's rate ``moved`` is screened: over SNAP_FLOOR and over SNAP_RATIO times the
    previous step's rate ``previous`` (None for the first step: the floor alone)."""
    return moved > SNAP_FLOOR and (previous is None or moved > SNAP_RATIO * previous)


def screen_jump(advance, rate, d0, start, d1, end, moved, tol):
    """Tell a jump of the shape from a fast continuous motion over the step d0 -> d1.

    ``start`` and ``end`` are the states at d0 and d1, ``moved`` the rate between them and ``tol``
    the certificate's motion tolerance. The middle of the step is solved warm from d0. A motion
    that is continuous over the step is spread over both halves, so the larger half's rate stays
    near ``moved`` (for a motion at constant speed it is ``moved`` itself). A jump J lies in one
    half, whose rate is (J + v delta / 2) / (delta / 2) against (J + v delta) / delta for the whole
    step (v the continuous part's speed): nearly twice ``moved`` once J dominates. The half whose
    rate grew by SNAP_GROWTH or more is followed and halved again; the rate of a jump doubles at
    every level until it passes ``tol``, while a continuous motion's settles (the screen returns).
    At most SNAP_LEVELS halvings, and a rate still growing after them is a jump too: from
    SNAP_FLOOR, a rate growing by SNAP_GROWTH at every level passes a ``tol`` of 10 within five.
    The half's rate grows by SNAP_GROWTH only when J >= v delta: a jump smaller than the step's
    continuous motion is not told apart (nor, under twice the previous step's rate, screened at
    all).

    Raises
    ------
    PlanningError
        A half moves more than ``tol`` per unit depth, or the rate still grows after SNAP_LEVELS
        halvings: a snap (the message names the depths between which the shape jumps); or the
        middle's solve fails.
    """
    for _ in range(SNAP_LEVELS):
        mid = 0.5 * (d0 + d1)
        try:
            half = advance(d0, start, mid)
        except PlanningError as exc:
            raise PlanningError(f"{exc} (in the jump screen of the step to depth {d1:.6g})") from None
        first, second = rate(start, d0, half, mid), rate(half, mid, end, d1)
        faster = max(first, second)
        lo, hi = (mid, d1) if second >= first else (d0, mid)
        if not faster <= tol:
            raise PlanningError(f"the shape jumps between depths {lo:.6g} and {hi:.6g} ({faster:.4g} per unit depth "
                                f"over {mid - d0:.3g}, {moved:.4g} over twice that): {_SNAP}")
        if faster < SNAP_GROWTH * moved:
            return
        if second >= first:
            d0, start = mid, half
        else:
            d1, end = mid, half
        moved = faster
    raise PlanningError(f"the shape jumps between depths {d0:.6g} and {d1:.6g} ({moved:.4g} per unit depth over "
                        f"{d1 - d0:.3g}, still growing after {SNAP_LEVELS} halvings): {_SNAP}")

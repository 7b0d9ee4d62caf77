"""Continuation in depth: the halving of a failed step and the jump screen, on scalar "shapes"
z(depth) whose motion is known in closed form (the planners' own cases are in test_planner3 and
test_planner)."""

import math
import re

import numpy as np
import pytest

from snakeopt.continuation import (HALVINGS, SNAP_FLOOR, SNAP_LEVELS, SNAP_RATIO, continue_in_depth, screen_jump,
                                   stands_out)
from snakeopt.errors import PlanningError

TOL = 10.0


def test_a_failed_warm_step_is_halved_until_it_goes():
    """A solver that only takes steps of at most 0.03 gets from 0.1 to 0.2 in four steps of 0.025,
    each from the last solution; one that takes none says how deep it halved."""
    calls = []

    def advance(d0, z, d):
        calls.append((z, d))
        if d - z > 0.03 + 1e-12:
            raise PlanningError("exterior segment: IPOPT Maximum_Iterations_Exceeded in round 1")
        return d

    assert continue_in_depth(advance, 0.1, 0.2, 0.1) == 0.2
    solved = [c for c in calls if c[1] - c[0] <= 0.03 + 1e-12]
    assert [round(d, 12) for _, d in solved] == [0.125, 0.15, 0.175, 0.2]
    assert all(round(a, 12) == round(b, 12) for (a, _), (_, b) in zip(solved[1:], solved))  # each from the last

    def never(d0, z, d):
        raise PlanningError("exterior segment: IPOPT Infeasible_Problem_Detected in round 1")

    with pytest.raises(PlanningError, match=rf"Infeasible_Problem_Detected in round 1 \(the step from depth 0\.1 "
                                            rf"halved {HALVINGS} times\)$"):
        continue_in_depth(never, 0.1, 0.2, 0.1)


def _scalar(z_of, calls):
    def advance(d0, z, d):
        calls.append(d)
        return z_of(d)

    def rate(za, da, zb, db):
        return abs(zb - za) / (db - da)

    return advance, rate


@pytest.mark.parametrize("z_of,jumps", [
    (lambda d: 5.0 * d, False),                               # constant speed 5
    (lambda d: 0.02 * np.tanh((d - 0.337) / 0.0025), False),  # a fast smooth turn, at most 8 per unit depth
    (lambda d: d + 0.05 * (d > 0.3371), True),                # a jump of 0.05 on a speed of 1
    (lambda d: d + 0.015 * (d > 0.3371), True),               # a jump of 1.5 steps' continuous motion
    (lambda d: 0.02 * np.tanh((d - 0.337) / 0.001), True),    # smooth, but 20 per unit depth at its fastest
])
def test_the_jump_screen_tells_a_snap_from_a_fast_motion(z_of, jumps):
    """Over the step 0.33 -> 0.34, each under the tolerance of 10 per unit depth the motion check
    applies: a continuous motion within the tolerance passes after a few middles; a jump is
    followed into ever smaller halves until its rate passes the tolerance, and the message brackets
    it (at 0.3371) between depths 2**-k of the step apart, k the middles solved."""
    calls = []
    advance, rate = _scalar(z_of, calls)
    d0, d1 = 0.33, 0.34
    moved = rate(z_of(d0), d0, z_of(d1), d1)
    assert moved <= TOL  # what the motion check alone lets through
    if not jumps:
        screen_jump(advance, rate, d0, z_of(d0), d1, z_of(d1), moved, TOL)
        assert len(calls) <= 3
        return
    with pytest.raises(PlanningError, match=r"^the shape jumps between depths") as info:
        screen_jump(advance, rate, d0, z_of(d0), d1, z_of(d1), moved, TOL)
    assert len(calls) <= SNAP_LEVELS
    lo, hi = (float(v) for v in re.search(r"between depths ([\d.e-]+) and ([\d.e-]+)", str(info.value)).groups())
    assert d0 <= lo < hi <= d1 and math.isclose(hi - lo, (d1 - d0) / 2 ** len(calls), rel_tol=1e-4)
    if z_of(d1) - z_of(d0) > 0.01:  # the two jumps
        assert lo < 0.3371 <= hi


def test_a_rate_still_growing_after_the_last_halving_is_a_jump():
    """With a tolerance no halving reaches (1e6), a jump of 0.05 doubles its rate at each of the
    SNAP_LEVELS middles and is called a jump when they run out, bracketed 2**-SNAP_LEVELS of the
    step apart."""
    calls = []
    z_of = lambda d: d + 0.05 * (d > 0.3371)  # noqa: E731
    advance, rate = _scalar(z_of, calls)
    moved = rate(z_of(0.33), 0.33, z_of(0.34), 0.34)
    with pytest.raises(PlanningError, match=rf"still growing after {SNAP_LEVELS} halvings\): a snap") as info:
        screen_jump(advance, rate, 0.33, z_of(0.33), 0.34, z_of(0.34), moved, 1e6)
    assert len(calls) == SNAP_LEVELS
    lo, hi = (float(v) for v in re.search(r"between depths ([\d.e-]+) and ([\d.e-]+)", str(info.value)).groups())
    # the depths are printed to 6 digits: 1e-6 on a width of 3.9e-5
    assert lo < 0.3371 <= hi and math.isclose(hi - lo, 0.01 / 2 ** SNAP_LEVELS, rel_tol=0, abs_tol=1e-6)


def test_a_jump_smaller_than_a_steps_motion_is_not_told_apart():
    """The screen's stated limit: a jump of 2e-3 on a speed of 1 over a step of 0.01 reads 1.2 per
    unit depth, under the floor (so it is not screened), and screened anyway its halves grow by
    1.17, under SNAP_GROWTH: it passes."""
    calls = []
    z_of = lambda d: d + 0.002 * (d > 0.3371)  # noqa: E731
    advance, rate = _scalar(z_of, calls)
    moved = rate(z_of(0.33), 0.33, z_of(0.34), 0.34)
    assert math.isclose(moved, 1.2, rel_tol=1e-9) and not stands_out(moved, 1.0)
    screen_jump(advance, rate, 0.33, z_of(0.33), 0.34, z_of(0.34), moved, TOL)
    assert len(calls) == 1


def test_a_step_stands_out_above_the_floor_and_the_ratio():
    assert stands_out(SNAP_FLOOR * 1.01, None) and not stands_out(SNAP_FLOOR, None)
    assert stands_out(3.0, 3.0 / SNAP_RATIO * 0.99) and not stands_out(3.0, 3.0 / SNAP_RATIO)
    assert not stands_out(0.9 * SNAP_FLOOR, 0.0)


def test_a_failing_middle_names_the_screened_step():
    def advance(d0, z, d):
        raise PlanningError("exterior segment: IPOPT Restoration_Failed in round 1")

    with pytest.raises(PlanningError, match=r"Restoration_Failed in round 1 \(in the jump screen of the step to "
                                            r"depth 0\.34\)$"):
        screen_jump(advance, lambda *a: 0.0, 0.33, 0.0, 0.34, 0.05, 5.0, TOL)

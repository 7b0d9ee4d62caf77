"""The time stepper of both planners (:func:`snakeopt.stepper.march`) on toy step models whose
shapes are closed forms of the depth: a scalar x(d), its motion |x(b) - x(a)| / |b - a|."""

import math

import pytest

from snakeopt.continuation import HALVINGS, SNAP_FLOOR
from snakeopt.errors import PlanningError
from snakeopt.stepper import march


class Toy:
    """x(d) = speed * d (at 0.5 up to ``slow_until``, continuous), plus ``jump`` from ``at`` on; a
    warm step longer than ``reach`` fails."""

    motion_tol = 10.0

    def __init__(self, halve=True, reach=math.inf, speed=1.0, jump=0.0, at=math.inf, slow_until=-math.inf):
        self.halve, self.reach, self.speed, self.jump, self.at = halve, reach, speed, jump, at
        self.slow_until = slow_until
        self.calls, self.accepted, self.certified_against = [], [], []

    def x(self, d):
        v = 0.5 * d if d <= self.slow_until else 0.5 * self.slow_until + self.speed * (d - self.slow_until) \
            if self.slow_until > -math.inf else self.speed * d
        return v + (self.jump if d >= self.at else 0.0)

    def cold(self, k, d):
        self.calls.append(("cold", k, d))
        return {"d": d, "x": self.x(d)}

    def warm(self, k, d0, state, d1):
        self.calls.append(("warm", k, d0, d1))
        assert state["d"] == d0  # the state handed back is the one at d0, untouched
        if d1 - d0 > self.reach:
            raise PlanningError(f"toy: a step of {d1 - d0:.4g} is too long")
        return {"d": d1, "x": self.x(d1)}

    def rate(self, a, da, b, db):
        return abs(b["x"] - a["x"]) / abs(db - da)

    def accept(self, before, d0, state, d1):
        self.accepted.append((d0, d1))

    def frame(self, k, d, state, seconds):
        assert seconds >= 0.0
        return {"k": k, "d": d, "x": state["x"]}

    def certified(self, k, frame, previous, state):
        assert state["x"] == frame["x"]  # the frame's own state
        self.certified_against.append(None if previous is None else previous["k"])
        return dict(frame, ok=True)

    def failed(self, k, d, exc, stage):
        return PlanningError(f"{stage} at step {k} (depth {d:g}): {exc}")


def test_frames_come_in_order_cold_then_warm_each_certified_against_the_one_before():
    toy = Toy()
    depths = [0.0, 0.1, 0.2, 0.3]
    frames = list(march(toy, depths, k0=5, previous={"k": 4}))
    assert [f["k"] for f in frames] == [5, 6, 7, 8]
    assert [f["x"] for f in frames] == pytest.approx(depths, abs=0, rel=0)  # x(d) = d
    assert toy.calls[0] == ("cold", 5, 0.0) and [c[0] for c in toy.calls[1:]] == ["warm"] * 3
    assert toy.certified_against == [4, 5, 6, 7]
    assert toy.accepted == [(0.0, 0.1), (0.1, 0.2), (0.2, 0.3)]


def test_a_given_first_state_is_not_solved():
    toy = Toy()
    frames = list(march(toy, [0.0, 0.5], first={"d": 0.0, "x": 1e-3}))
    assert frames[0]["x"] == 1e-3 and toy.calls == [("warm", 1, 0.0, 0.5)]


def test_a_failed_warm_step_is_halved_where_the_model_says_so_and_fails_where_not():
    # a step of 0.1 with a reach of 0.03: halves of 0.05 fail, quarters of 0.025 go (2 levels)
    toy = Toy(reach=0.03)
    frames = list(march(toy, [0.0, 0.1]))
    assert frames[-1]["x"] == pytest.approx(0.1, abs=1e-15, rel=0)
    solved = [c[3] for c in toy.calls if c[0] == "warm" and c[3] - c[2] <= 0.03]
    assert solved == pytest.approx([0.025, 0.05, 0.075, 0.1], abs=1e-15, rel=0)
    assert toy.accepted == [(0.0, 0.1)]  # the intermediate depths are not frames
    with pytest.raises(PlanningError, match=r"^solve at step 1 \(depth 0.1\): toy: a step of 0.1 is too long$"):
        list(march(Toy(halve=False, reach=0.03), [0.0, 0.1]))
    # beyond HALVINGS levels the step fails, naming how deep it was halved
    short = 0.1 / 2 ** (HALVINGS + 1)
    with pytest.raises(PlanningError, match=f"halved {HALVINGS} times"):
        list(march(Toy(reach=short), [0.0, 0.1]))


def test_a_jump_of_the_shape_is_told_from_a_fast_motion():
    # a jump of 0.2 at depth 0.537 inside the step 0.5 -> 0.6 (a rate of 3 there, under the
    # tolerance of 10): the screen follows the half that holds it, three levels down, until its
    # rate (17) passes the tolerance, and names two depths that bracket it
    toy = Toy(jump=0.2, at=0.537)
    with pytest.raises(PlanningError) as info:
        list(march(toy, [0.4, 0.5, 0.6]))
    msg = str(info.value)
    assert msg.startswith("screen at step 2 (depth 0.6): the shape jumps between depths ")
    lo, hi = (float(t) for t in msg.split("between depths ")[1].split(" (")[0].split(" and "))
    assert lo < 0.537 <= hi and hi - lo <= 0.1 / 2 ** 3
    assert toy.accepted == [(0.4, 0.5)]
    # a continuous motion as fast as a small jump (4 per unit depth, 8x the step before's and over
    # SNAP_FLOOR, under the tolerance) is screened and passes
    fast = Toy(speed=2.0 * SNAP_FLOOR, slow_until=0.5)
    frames = list(march(fast, [0.4, 0.5, 0.6]))
    assert any(c[0] == "warm" and c[3] == pytest.approx(0.55, abs=1e-15, rel=0) for c in fast.calls)  # screened
    assert frames[-1]["x"] == pytest.approx(0.25 + 0.4, abs=1e-12, rel=0)
    assert fast.accepted == [(0.4, 0.5), (0.5, 0.6)]


def test_a_repeated_depth_is_solved_warm_without_a_screen():
    toy = Toy()  # its rate over a zero step would divide by zero
    frames = list(march(toy, [0.5, 0.5]))
    assert len(frames) == 2 and toy.accepted == [(0.5, 0.5)]

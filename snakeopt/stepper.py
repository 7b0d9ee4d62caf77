"""The time stepper: one loop in depth for the planar and the spatial planner (eqs 10, 26).

A maneuver is a sequence of frames, one per insertion depth of the schedule. Each frame is solved
warm from the one before it, and between any two frames the same things are checked, whatever
the dimension:

1. the first depth is solved cold (the dimension's first guesses, the best kept), or taken as given
   (the planar approach phase solves it ahead, as its goal);
2. every later depth is solved warm from the state before it; where ``halve`` is set, a warm step
   that fails is retried as two half steps (:func:`snakeopt.continuation.continue_in_depth`);
3. a step whose motion stands out from the step before's (:func:`snakeopt.continuation.stands_out`)
   is screened for a jump of the shape (:func:`snakeopt.continuation.screen_jump`);
4. the step is accepted (the dimension may update its predictor), its frame is composed and
   certified against the frame before it.

What differs between the dimensions is in the *step model*, the object :func:`march` is given:

- ``cold(k, d) -> state``: the state at depth d without a warm start;
- ``warm(k, d0, state, d1) -> state``: depth d1 warm from ``state`` at d0, raising
  :class:`~snakeopt.errors.PlanningError` where it fails (the screen and the halving call it at
  intermediate depths too: it must leave ``state`` as it was);
- ``rate(state_a, d_a, state_b, d_b) -> float``: the largest material-point displacement between
  the two backbones per unit depth;
- ``accept(state_before, d0, state, d1)``: called once a step is accepted (before its frame);
- ``frame(k, d, state, seconds) -> frame``: the frame of an accepted state (``seconds`` the time
  of the step's solves and screens);
- ``certified(k, frame, previous, state) -> frame``: the frame with its certificate (``previous`` the
  frame before it, or the one :func:`march` is given; ``state`` the frame's, for the message of a
  failure); raises PlanningError where it fails;
- ``failed(k, d, exc, stage) -> PlanningError``: the error to raise for a failure ``exc`` of the
  solves (``stage`` "solve") or of the jump screen (``stage`` "screen") at step k;
- ``motion_tol``: the certificate's motion tolerance (per unit depth), the screen's;
- ``halve``: whether a failed warm step is halved.

The planar model is :class:`snakeopt.planner.PlanarSteps`, the spatial one
:class:`snakeopt.planner3.SpatialSteps`.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Iterator, Protocol, Sequence

from .continuation import continue_in_depth, screen_jump, stands_out
from .errors import PlanningError

__all__ = ["StepModel", "march"]


class StepModel(Protocol):
    """What a dimension gives :func:`march` (see the module docstring)."""

    motion_tol: float
    halve: bool

    def cold(self, k: int, d: float) -> Any: ...

    def warm(self, k: int, d0: float, state: Any, d1: float) -> Any: ...

    def rate(self, state_a: Any, d_a: float, state_b: Any, d_b: float) -> float: ...

    def accept(self, state_before: Any, d0: float, state: Any, d1: float) -> None: ...

    def frame(self, k: int, d: float, state: Any, seconds: float) -> Any: ...

    def certified(self, k: int, frame: Any, previous: Any, state: Any) -> Any: ...

    def failed(self, k: int, d: float, exc: PlanningError, stage: str) -> PlanningError: ...


def march(model: StepModel, depths: Sequence[float], k0: int = 0, first: Any = None,
          previous: Any = None) -> Iterator[Any]:
    """Step ``model`` through ``depths`` in order, yielding each certified frame as it is made.

    Parameters
    ----------
    model : StepModel
    depths : sequence of float, shape (m,)
        The frames' depths, nondecreasing (a repeated depth is solved warm, without a screen).
    k0 : int
        The step index of ``depths[0]`` (frames before it belong to another phase).
    first : state, optional
        The state at ``depths[0]``, solved already (else it is solved cold).
    previous : frame, optional
        The frame before ``depths[0]`` (another phase's last), which the first frame's certificate
        checks its motion against.

    Yields
    ------
    frame
        ``model.frame`` of each accepted state, certified by ``model.certified``.

    Raises
    ------
    PlanningError
        From ``model.failed`` (a solve or the screen failed) or ``model.certified``.
    """
    state, d0, previous_rate = None, None, None
    for j, d in enumerate(depths):
        k = k0 + j
        t0 = time.perf_counter()
        warm = functools.partial(model.warm, k)
        stage = "solve"
        try:
            if state is None:
                state = first if first is not None else model.cold(k, d)
            else:
                last = state
                state = continue_in_depth(warm, d0, d, last) if model.halve else warm(d0, last, d)
                if d != d0:
                    moved = model.rate(last, d0, state, d)
                    if stands_out(moved, previous_rate):
                        stage = "screen"
                        screen_jump(warm, model.rate, d0, last, d, state, moved, model.motion_tol)
                    previous_rate = moved
                model.accept(last, d0, state, d)
        except PlanningError as exc:
            raise model.failed(k, d, exc, stage) from None
        frame = model.certified(k, model.frame(k, d, state, time.perf_counter() - t0), previous, state)
        yield frame
        previous, d0 = frame, d

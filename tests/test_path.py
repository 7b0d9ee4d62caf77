"""The tip's path (snakeopt.path): the connector's length search, in any dimension."""

import numpy as np
import pytest

from snakeopt.errors import PlanningError
from snakeopt.path import connector_length

CHORD = 2.0
GRID = CHORD * np.linspace(1.01, 1.8, 12)


def _energy(calls, infeasible_below=0.0):
    # a smooth l E(l) with its minimum at 1.3 chords (closed form), infeasible below a length
    def energy(length, x0, rescue):
        calls.append(length)
        if length < infeasible_below * CHORD:
            raise PlanningError("exterior segment: IPOPT Infeasible_Problem_Detected")
        return 1.0 + (length / CHORD - 1.3) ** 2, np.array([length])
    return energy


@pytest.mark.parametrize("options", [{}, {"patience": 1}])
def test_the_length_is_the_minimum_of_the_scale_free_energy(options):
    calls = []
    length, x = connector_length(0, CHORD, _energy(calls), **options)
    assert abs(length - 1.3 * CHORD) <= 1e-5 * CHORD  # Brent's xatol is 1e-6 chords
    assert abs(x[0] - length) <= 1e-5 * CHORD  # the solve nearest the length


def test_a_patient_scan_stops_at_the_first_length_past_its_best_that_does_not_improve():
    # the spatial planner's scan (patience 1): infeasible short lengths, then the minimum at 1.3
    # chords; the scan stops at 1.369 chords, the first after the best (1.297) that is worse
    calls = []
    length, _ = connector_length(0, CHORD, _energy(calls, infeasible_below=1.1), patience=1)
    on_grid = [c for c in calls if np.any(np.abs(GRID - c) <= 1e-12)]
    assert np.allclose(on_grid[:6], GRID[:6], atol=1e-12, rtol=0)
    assert not any(abs(c - GRID[6]) <= 1e-12 for c in calls)  # 1.44 chords: never solved
    assert abs(length - 1.3 * CHORD) <= 1e-5 * CHORD
    full = []
    connector_length(0, CHORD, _energy(full, infeasible_below=1.1))
    assert np.allclose(full[:12], GRID, atol=1e-12, rtol=0)  # the planar planner's: every length


def test_no_feasible_length_is_one_line():
    with pytest.raises(PlanningError, match=r"^step 0: connector between tunnels 2 and 3: no feasible connector of "
                                            r"length 2\.02 to 3\.6 \(exterior segment: IPOPT Infeasible"):
        connector_length(2, CHORD, _energy([], infeasible_below=9.0), patience=1)

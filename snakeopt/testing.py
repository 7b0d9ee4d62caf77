"""Helpers for users' regression tests (pytest or unittest).

Example
-------
>>> from snakeopt.testing import assert_solutions_close
>>> assert_solutions_close("out/solution.json", "tests/golden/solution.json", atol=1e-8)  # doctest: +SKIP
"""

from __future__ import annotations

from .compare import DEFAULT_ATOL, DEFAULT_RTOL, compare_solutions, report

__all__ = ["assert_solutions_close"]


def _solution(x):
    from .solution import Solution

    return x if isinstance(x, Solution) else Solution.from_json(x)


def assert_solutions_close(actual, expected, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, tolerances=None, limit=10):
    """Raise AssertionError listing the differences between two solutions beyond the tolerances.

    Parameters
    ----------
    actual, expected : Solution, str or os.PathLike
        Solutions, or paths of ``solution.json`` files (read with :meth:`Solution.from_json`).
    rtol, atol, tolerances
        As :func:`snakeopt.compare.compare_solutions` (``|a - b| <= atol + rtol |expected|``, and
        per key).
    limit : int
        How many differences the message lists.
    """
    diffs = compare_solutions(_solution(actual), _solution(expected), rtol=rtol, atol=atol, tolerances=tolerances)
    if diffs:
        raise AssertionError(report(diffs, limit))

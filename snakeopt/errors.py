"""The error hierarchy of snakeopt.

Every error the library raises on purpose derives from :class:`SnakeoptError`; the ones caused by
bad input also derive from :class:`ValueError`, so ``except ValueError`` keeps working for callers
who do not know snakeopt.
"""

from __future__ import annotations

__all__ = [
    "SnakeoptError",
    "UnreachableError",
    "ProblemError",
    "GeometryError",
    "PlanningError",
    "expect_arguments",
]


class SnakeoptError(Exception):
    """Base class of every error raised by snakeopt."""


class UnreachableError(SnakeoptError, ValueError):
    """A target lies outside the set a curve or a closed form can reach."""


class GeometryError(SnakeoptError, ValueError):
    """A tunnel or obstacle is geometrically impossible (for example a degenerate inner wall)."""


class ProblemError(SnakeoptError, ValueError):
    """A problem file is malformed or violates a rule; the message names file, key and cause."""

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None):
        self.path = path
        self.key = key
        where = ""
        if path is not None:
            where = f"{path}: "
        if key is not None:
            where += f"{key}: "
        super().__init__(where + message)


class PlanningError(SnakeoptError):
    """The planner could not produce a certified frame (solver failure, unreachable entrance)."""


_UNCHECKED = object()


def expect_arguments(func: str, problem=_UNCHECKED, solution=_UNCHECKED):
    """Raise ProblemError unless ``problem`` is a Problem and ``solution`` a Solution (each when passed).

    The API's entry points call it first, so a wrong argument gives one line naming the function,
    the argument and what was expected, not an AttributeError deep inside.
    """
    from .problem import Problem
    from .solution import Solution

    for name, value, cls, where in (("problem", problem, Problem, "from load_problem"),
                                    ("solution", solution, Solution, "from solve or Solution.from_json")):
        if value is not _UNCHECKED and not isinstance(value, cls):
            raise ProblemError(f"{func}: {name}: expected a {cls.__name__} ({where}), found {type(value).__name__}")

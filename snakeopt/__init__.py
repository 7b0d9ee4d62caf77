"""snakeopt: obstacle avoidance for planar hyper-redundant manipulators by tunneling.

An implementation of G. S. Chirikjian and J. W. Burdick, "An Obstacle Avoidance Algorithm for
Hyper-Redundant Manipulators". Four lines do what ``snakeopt solve`` does::

    import snakeopt
    problem = snakeopt.load_problem()            # the paper's example (section 2.3)
    solution = snakeopt.solve(problem)           # eqs 10-12, 19-27, every frame certified
    solution = snakeopt.fit(problem, solution)   # the discrete arm (section 3, eqs 28-33)
    snakeopt.plot_maneuver(problem, solution)    # Figure 5

Conventions follow the paper: arc length s in [0, 1] of the manipulator length, theta measured
clockwise from the x2 axis, x1 = int sin theta, x2 = int cos theta, positive curvature bends
clockwise.
"""

from .curve import ArcPiece, Curve, FunctionPiece, ModalPiece
from .export import joints_csv, write_joints_csv
from .fitting import fit, fit_solution
from .errors import GeometryError, PlanningError, ProblemError, SnakeoptError, UnreachableError
from .modes import ModeFamily, fk_two_mode, ik_two_mode, inverse_j0, mode_family
from .planner import Planner, solve
from .plotting import plot_arm, plot_field, plot_fit_errors, plot_maneuver, plot_two_mode_examples
from .problem import ExteriorOptions, Goal, Problem, Schedule, load_problem, parse_problem
from .solution import FitResult, Frame, Segment, Solution
from .velocity import add_velocities
from .tunnel import Obstacle, Tunnel, circle_obstacle, polygon_obstacle

__all__ = [
    "ArcPiece", "Curve", "FunctionPiece", "ModalPiece",
    "SnakeoptError", "ProblemError", "GeometryError", "PlanningError", "UnreachableError",
    "ModeFamily", "mode_family", "fk_two_mode", "ik_two_mode", "inverse_j0",
    "Planner", "solve", "fit", "fit_solution", "add_velocities", "joints_csv", "write_joints_csv",
    "plot_field", "plot_maneuver", "plot_arm", "plot_fit_errors", "plot_two_mode_examples",
    "Problem", "ExteriorOptions", "Goal", "Schedule", "load_problem", "parse_problem",
    "Solution", "Frame", "Segment", "FitResult",
    "Tunnel", "Obstacle", "circle_obstacle", "polygon_obstacle",
]
__version__ = "0.1.0"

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

# Loaded on first use (PEP 562): `import snakeopt` and the command line start without CasADi,
# numpy or matplotlib, so `snakeopt --help` is quick and a Ctrl-C while the heavy modules load
# meets the CLI's handler instead of an import traceback.
_HOMES = {
    'ArcPiece': 'curve',
    'Curve': 'curve',
    'FunctionPiece': 'curve',
    'ModalPiece': 'curve',
    'GeometryError': 'errors',
    'PlanningError': 'errors',
    'ProblemError': 'errors',
    'SnakeoptError': 'errors',
    'UnreachableError': 'errors',
    'joints_csv': 'export',
    'write_joints_csv': 'export',
    'fit': 'fitting',
    'fit_solution': 'fitting',
    'ModeFamily': 'modes',
    'fk_two_mode': 'modes',
    'ik_two_mode': 'modes',
    'inverse_j0': 'modes',
    'mode_family': 'modes',
    'Planner': 'planner',
    'solve': 'planner',
    'plot_arm': 'plotting',
    'plot_field': 'plotting',
    'plot_fit_errors': 'plotting',
    'plot_maneuver': 'plotting',
    'plot_two_mode_examples': 'plotting',
    'ExteriorOptions': 'problem',
    'Goal': 'problem',
    'Problem': 'problem',
    'Schedule': 'problem',
    'load_problem': 'problem',
    'parse_problem': 'problem',
    'Certificate': 'solution',
    'FitResult': 'solution',
    'Frame': 'solution',
    'SegmentRate': 'solution',
    'Segment': 'solution',
    'Solution': 'solution',
    'Obstacle': 'tunnel',
    'Tunnel': 'tunnel',
    'circle_obstacle': 'tunnel',
    'polygon_obstacle': 'tunnel',
    'add_velocities': 'velocity',
    'viewer_html': 'viewer',
    'write_viewer': 'viewer',
    'urdf': 'arm',
    'mjcf': 'arm',
    'trajectory': 'arm',
    'Verification': 'verify',
}


def __getattr__(name):
    if name in _HOMES:
        import importlib

        value = getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'snakeopt' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_HOMES))


__all__ = [
    "ArcPiece", "Curve", "FunctionPiece", "ModalPiece",
    "SnakeoptError", "ProblemError", "GeometryError", "PlanningError", "UnreachableError",
    "ModeFamily", "mode_family", "fk_two_mode", "ik_two_mode", "inverse_j0",
    "Planner", "solve", "fit", "fit_solution", "add_velocities", "joints_csv", "write_joints_csv",
    "plot_field", "plot_maneuver", "plot_arm", "plot_fit_errors", "plot_two_mode_examples",
    "Problem", "ExteriorOptions", "Goal", "Schedule", "load_problem", "parse_problem",
    "Solution", "Frame", "Segment", "FitResult", "Certificate", "SegmentRate",
    "Tunnel", "Obstacle", "circle_obstacle", "polygon_obstacle",
    "viewer_html", "write_viewer", "urdf", "mjcf", "trajectory", "Verification",
]
__version__ = "0.1.0"

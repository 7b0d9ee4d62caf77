"""The approach phase from the shape the arm rests in, and the way back out (``[start]``, ``[schedule] return``).

Today's first frame is whatever the method needs (a base segment already buckled with its tip at the
entrance, or the tip already inside the first tunnel). With a ``[start]`` table the plan begins in
the arm's real shape and reaches that frame first:

1. **The start shape** (:func:`start_coefficients`): ``straight`` is zero curvature along the base
   heading; ``curvature`` the coefficients given (the ``[exterior]`` family over the whole length);
   ``joints`` the discrete arm of eqs 28-29 at the given relative angles, represented by the curve
   of the family nearest its joints (least squares over the joint positions, scipy's
   ``least_squares``: a polyline has no curvature to certify; the largest distance from the curve
   to the joints is the fit error, at most the clearance margin).
2. **The first frame** at depth 0 (the tip at the entrance) is solved first, exactly as a plan
   without a start solves it; its base segment is the whole arm, a_goal.
3. **A path in shape space** (:func:`shape_path`) from a_start to a_goal: coefficient vectors of the
   whole arm, each shape clear of obstacles and walls by the clearance margin, within the curvature
   bound and not crossing itself (:class:`ShapeChecker`: the chord lower bound of
   :meth:`snakeopt.clearance.Geometry.chord_distances` minus the sagitta, on a dense sampling; a
   straight segment by Lipschitz bounds, bisected where the clear neighbourhoods of its checked
   shapes do not cover it). The straight segment a_start -> a_goal when it is clear, else a bidirectional RRT
   (RRT-Connect, a fixed seed) in coefficient space, shortened by shortcuts. The tip's route is the
   path's tip; the whole arm is planned, not the tip alone (a tip route from the synthesis router
   left the body to fold over itself or jump between branches in the field problems).
4. **The frames**: the whole arm is one exterior segment (role ``approach``) from the fixed base to
   the tip pose of the path's shape a_ref at that point, under the objective

       int kappa^2 + W int (kappa - kappa_ref)^2      (W = :data:`APPROACH_WEIGHT`)

   with eqs 11-12, the clearance rows with their exchange points and the curvature bound held at
   every step (the base segment's binding-constraint machinery: the path is checked on samples, the
   NLP holds the margin everywhere). Consecutive shapes stay close because their references do. At
   the path's end a_ref = a_goal is a KKT point of this NLP (it is one of int kappa^2 under the same
   constraints, and the reference term and its gradient vanish there), so the approach ends in the
   first frame: the planner solves that NLP from the last route frame and requires the first frame's
   coefficients to :data:`REACH_RTOL`. An approach frame's depth is minus the path's length still
   ahead, measured as the largest displacement of any point of the arm, so the certificate's motion
   (per unit depth) stays near 1 and the velocities (eqs 13-18; da/dd the KKT sensitivity to the
   moving end pose and reference) mean what they mean during insertion. Where the schedule starts
   deeper (fields), the frames from depth 0 to its start are planned like any other and belong to the
   approach too.

**The way back** (:func:`reversed_frames`). A kinematic plan is valid backwards: every frame is a
configuration certified on its own, and the motion between two frames is the same in either order.
The return phase is the frames in reverse order (the turning frame not repeated), each certified
again; velocities are per unit of the maneuver's progress (:func:`progress`: the depth during the
approach and the insertion, and growing on while the depth falls back), so on the way back they
are the negated velocities of the way in (dx/dt = dx/dd dd/dt with dd/dt = -1).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from . import interrupt
from .curve import Curve, ModalPiece, kappa_peaks
from .errors import ProblemError

__all__ = ["PHASES", "ShapeChecker", "ShapePath", "shape_path", "start_coefficients", "start_curve", "check_start",
           "reversed_frames", "progress"]

#: The phases of a maneuver, in the order they come (``Frame.phase``).
PHASES = ("approach", "insert", "return")

#: Weight of the approach's reference term, W in int kappa^2 + W int (kappa - kappa_ref)^2 (both in
#: units of the manipulator length, so the weight is scale-free).
APPROACH_WEIGHT = 100.0

#: The longest stretch of the approach's path (largest displacement, units of the manipulator length)
#: between two NLP solves: frames farther apart are reached through solves between them.
APPROACH_SUBSTEP = 0.02

#: The approach's end may differ from the first frame by this much (largest coefficient, relative
#: to the largest of the first frame's, at least 1).
REACH_RTOL = 1e-9


def start_coefficients(problem, family):
    """The start shape's coefficients (shape (count,), problem units) and its fit error.

    Returns
    -------
    coeffs : ndarray, shape (family.count,)
        Modal coefficients of the whole arm (length L), in problem units.
    fit_error : float
        For ``joints``, the largest distance from the curve to the arm's joints (problem units); 0
        otherwise.
    """
    st = problem.start
    n = family.count
    if st.kind == "straight":
        return np.zeros(n), 0.0
    if st.kind == "curvature":
        return np.asarray(st.values, dtype=float), 0.0
    from scipy.optimize import least_squares

    from .exterior import coeff_scale
    from .fitting import joints_from_angles

    L = problem.length
    f = coeff_scale(family, L)  # solved in units of L (scale-free tolerances)
    P = joints_from_angles(np.asarray(st.values, dtype=float), problem.base_position, problem.base_heading, L)[1:]
    s = np.linspace(0.0, L, len(P) + 1)[1:]

    def residual(a):
        c = Curve((ModalPiece(family, tuple(a * f), L),), origin=problem.base_position, heading=problem.base_heading)
        return ((c.position(s) - P) / L).ravel()

    sol = least_squares(residual, np.zeros(n), xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    err = float(np.max(np.hypot(*sol.fun.reshape(-1, 2).T))) * L
    return sol.x * f, err


def start_curve(problem, family, coeffs=None) -> Curve:
    """The start shape as a curve (one modal piece of length L from the base frame)."""
    if coeffs is None:
        coeffs, _ = start_coefficients(problem, family)
    return Curve((ModalPiece(family, tuple(coeffs), problem.length),), origin=problem.base_position,
                 heading=problem.base_heading)


class ShapeChecker:
    """Whole-arm shapes (coefficients of the family over the length 1) screened for clearance,
    curvature and self-intersection on a dense sampling (a screen: the NLP and the certificate are
    exact), and straight segments between shapes by Lipschitz bounds.

    Parameters
    ----------
    planner : Planner
        Its unit geometry (lengths in units of the manipulator), family, margin and bound.
    samples : int
        Arc-length samples; positions by the trapezoid rule of theta (error far below the margin).

    Notes
    -----
    Between shapes a and a + da every material point moves at most sum_i |da_i| int_0^1 |Phi_i| (the
    displacement is the integral of the change of theta) and the curvature changes at most
    sum_i |da_i| max |phi_i|; so a shape with clearance c above the margin and curvature k below the
    bound has a clear neighbourhood, and :meth:`segment` bisects only where those do not cover.
    """

    def __init__(self, planner, samples=257):
        pb = planner.problem
        L = pb.length
        fam = self.family = planner.family
        self.geometry = planner.unit_geometry
        self.unit = float(L)
        self.origin = np.asarray(pb.base_position, dtype=float) / L
        self.heading = float(pb.base_heading)
        self.margin = pb.backbone_clearance / L * (1 - 1e-3)
        self.kmax = pb.max_curvature * L * (1 + 1e-6)
        self.s = np.linspace(0.0, 1.0, samples)
        self.h = float(self.s[1])
        self.K = np.array([np.broadcast_to(b, self.s.shape) for b in fam.basis(self.s, 1.0)])  # (n, m)
        self.T = np.array([np.broadcast_to(b, self.s.shape) for b in fam.basis_integral(self.s, 1.0)])
        fine = np.linspace(0.0, 1.0, 4097)
        self.move = np.array([np.mean(np.abs(np.broadcast_to(b, fine.shape))) for b in fam.basis_integral(fine, 1.0)])
        self.bend = np.array([np.max(np.abs(np.broadcast_to(b, fine.shape))) for b in fam.basis(fine, 1.0)])
        self.checks = 0

    def points(self, A):
        """Backbone samples of shapes A (shape (k, n), units of the length), shape (k, m, 2)."""
        A = np.atleast_2d(A)
        th = self.heading + A @ self.T
        w = 0.5 * self.h
        dx = np.concatenate([np.zeros((len(A), 1)), np.cumsum(w * (np.sin(th[:, 1:]) + np.sin(th[:, :-1])), 1)], 1)
        dy = np.concatenate([np.zeros((len(A), 1)), np.cumsum(w * (np.cos(th[:, 1:]) + np.cos(th[:, :-1])), 1)], 1)
        return np.stack([self.origin[0] + dx, self.origin[1] + dy], axis=-1)

    def room(self, a):
        """(clearance above the margin, curvature below the bound) of shape ``a``; both > 0 for a
        clear shape, and the clearance -inf where the shape crosses itself."""
        import shapely

        from .clearance import sagitta

        a = np.asarray(a, dtype=float)
        self.checks += 1
        kap = float(np.max(np.abs(a @ self.K)))
        k_room = self.kmax - kap
        P = self.points(a)[0]
        d = self.geometry.chord_distances(P[:-1], P[1:]).min(initial=np.inf)
        # the chord bound, minus the sagitta of the sampled curvature and the trapezoid's error
        c_room = d - sagitta(1.05 * kap, self.h) - kap * self.h ** 2 - self.margin
        if c_room > 0 and not shapely.LineString(P).is_simple:
            c_room = -math.inf
        return c_room, k_room

    def displacement(self, a, b):
        """The largest distance between the same material point of shapes a and b."""
        P = self.points(np.vstack([a, b]))
        return float(np.max(np.hypot(*(P[0] - P[1]).T)))

    def segment(self, a, b, ra=None, rb=None):
        """Whether every shape on the straight segment a -> b is clear (``ra``, ``rb``: the ends'
        :meth:`room`, computed if not given): bisection until the ends' clear neighbourhoods meet."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        ra = self.room(a) if ra is None else ra
        rb = self.room(b) if rb is None else rb
        if min(ra + rb) <= 0:
            return False
        todo = [(a, ra, b, rb)]
        while todo:
            x, rx, y, ry = todo.pop()
            da = np.abs(y - x)
            move, bend = float(da @ self.move), float(da @ self.bend)
            # the fraction of the segment each end's neighbourhood covers
            cover = sum(min(r[0] / move if move > 0 else math.inf, r[1] / bend if bend > 0 else math.inf)
                        for r in (rx, ry))
            if cover >= 1.0:
                continue
            if move < 1e-9:  # too short to split further, and still not covered
                return False
            m = 0.5 * (x + y)
            rm = self.room(m)
            if min(rm) <= 0:
                return False
            todo += [(x, rx, m, rm), (m, rm, y, ry)]
            interrupt.check()
        return True


#: Most shapes an RRT of :func:`shape_path` draws before it gives up.
RRT_SAMPLES = 4000


def shape_path(checker, a0, a1, seed=0, samples=RRT_SAMPLES):
    """A clear path of shapes from a0 to a1 (both clear; shape (n,), units of the length), as the
    corners of a polyline in coefficient space, shape (k, n).

    The straight segment when it is clear; else RRT-Connect (trees from both ends, each extension
    at most a tenth of |a1 - a0| in coefficient space, every edge checked by
    :meth:`ShapeChecker.segment`), then
    shortcuts. Raises PlanningError when no path is found within ``samples`` draws.
    """
    from .errors import PlanningError

    a0, a1 = np.asarray(a0, float), np.asarray(a1, float)
    if checker.segment(a0, a1):
        return np.vstack([a0, a1])
    rng = np.random.default_rng(seed)
    span = np.abs(a1 - a0)
    lo = np.minimum(a0, a1) - 0.5 * span - 1.0
    hi = np.maximum(a0, a1) + 0.5 * span + 1.0
    reach = max(0.1 * float(np.linalg.norm(a1 - a0)), 0.25)
    trees = [([a0], [-1]), ([a1], [-1])]

    def extend(tree, q):
        nodes, parent = tree
        i = int(np.argmin([np.linalg.norm(n - q) for n in nodes]))
        d = q - nodes[i]
        dist = float(np.linalg.norm(d))
        new = q if dist <= reach else nodes[i] + d * (reach / dist)
        if not checker.segment(nodes[i], new):
            return None
        nodes.append(new)
        parent.append(i)
        return len(nodes) - 1

    def branch(tree, k):
        nodes, parent = tree
        out = []
        while k >= 0:
            out.append(nodes[k])
            k = parent[k]
        return out

    for it in range(samples):
        interrupt.check()
        q = rng.uniform(lo, hi) if it % 5 else trees[1][0][-1]  # now and then straight at the other tree
        a, b = trees[it % 2], trees[(it + 1) % 2]
        k = extend(a, q)
        if k is None:
            continue
        target = a[0][k]
        # the other tree goes straight for the new node as far as it can
        while True:
            j = extend(b, target)
            if j is None:
                break
            if float(np.linalg.norm(b[0][j] - target)) <= 1e-12:
                pa, pb_ = branch(a, k), branch(b, j)
                path = (pa[::-1] + pb_[1:]) if it % 2 == 0 else (pb_[::-1] + pa[1:])
                return _shortcut(checker, np.array(path), rng)
    # where it got stuck: the shape reached from the start that is nearest the first frame
    near = min(trees[0][0], key=lambda n: checker.displacement(n, a1))
    tip = checker.points(near)[0, -1] * checker.unit
    raise PlanningError(f"approach: no path of clear shapes from the start shape to the first frame in {samples} "
                        f"draws (RRT-Connect in coefficient space); the nearest shape reached is "
                        f"{checker.displacement(near, a1) * checker.unit:.3g} from it (largest point distance), "
                        f"its tip at {np.round(tip, 4).tolist()}; try another start shape, a smaller clearance "
                        f"margin or more room around the base")


def _shortcut(checker, path, rng, tries=100):
    """The path with corners removed wherever the straight segment between two of them is clear."""
    path = list(path)
    for _ in range(tries):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i > 1 and checker.segment(path[i], path[j]):
            path = path[: i + 1] + path[j:]
    return np.array(path)


class ShapePath:
    """The approach's references along a path of shapes, by depth (see the module docstring).

    Parameters
    ----------
    checker : ShapeChecker
        Its family, base frame and unit (the manipulator length).
    corners : ndarray, shape (k, n)
        The path (units of the length), from the start shape to the first frame.
    fine : float
        The largest displacement between consecutive samples of the path that measure its length.

    Notes
    -----
    Depth d in [-length, 0] (units of the manipulator length times L: problem units) is minus the
    path length still ahead, the length measured as the sum of the largest point displacements
    between consecutive samples.
    """

    def __init__(self, checker, corners, fine=1e-3):
        self.checker = checker
        self.unit = checker.unit
        pts, cum = [corners[0]], [0.0]
        for a, b in zip(corners[:-1], corners[1:]):
            k = max(1, int(math.ceil(checker.displacement(a, b) / fine)))
            for t in np.linspace(0.0, 1.0, k + 1)[1:]:
                q = a + t * (b - a)
                cum.append(cum[-1] + checker.displacement(pts[-1], q))
                pts.append(q)
        self.samples = np.array(pts)
        self.cum = np.array(cum) * self.unit
        self.length = float(self.cum[-1])

    def _where(self, depth):
        u = min(max(self.length + float(depth), 0.0), self.length)
        i = int(np.clip(np.searchsorted(self.cum, u, side="right") - 1, 0, len(self.cum) - 2))
        t = (u - self.cum[i]) / (self.cum[i + 1] - self.cum[i])
        return i, t

    def reference(self, depth):
        """The reference shape at ``depth`` (coefficients, units of the length), shape (n,)."""
        i, t = self._where(depth)
        return self.samples[i] + t * (self.samples[i + 1] - self.samples[i])

    def reference_rate(self, depth):
        """d(reference)/dd at ``depth`` (per unit depth in problem units), shape (n,)."""
        i, _ = self._where(depth)
        return (self.samples[i + 1] - self.samples[i]) / (self.cum[i + 1] - self.cum[i])

    def pose(self, depth):
        """(tip position shape (2,), heading, total turn) of the reference at ``depth`` (problem units)."""
        a = self.reference(depth)
        fam = self.checker.family
        c = Curve((ModalPiece(fam, tuple(a), 1.0),), origin=self.checker.origin, heading=self.checker.heading)
        p, th = c.frame(1.0)
        turn = float(fam.theta(np.float64(1.0), 1.0, a))
        return p * self.unit, self.checker.heading + turn, turn


def check_start(planner):
    """The start shape: checked when planning starts (geometry only, no NLP).

    Returns
    -------
    coeffs : ndarray, shape (count,)
        The start shape's coefficients (problem units).
    fit_error : float
        (``joints``) the curve's largest distance to the arm's joints.

    Raises
    ------
    ProblemError
        (key ``start``, one line) The start shape comes closer than the clearance margin to an
        obstacle or a tunnel wall, bends more than ``max_curvature``, crosses itself, or (``joints``)
        its links hit an obstacle or its curve is farther than the margin from the joints.
    """
    import shapely

    from .avoidance import CLEARANCE_TOL, KAPPA_RTOL

    pb = planner.problem
    L = pb.length
    fam = planner.family
    coeffs, err = start_coefficients(pb, fam)
    curve = start_curve(pb, fam, coeffs)
    fail = lambda msg: ProblemError(msg, path=pb.source, key="start")  # noqa: E731
    margin = pb.backbone_clearance
    what = {"straight": "the straight start", "joints": "the start joints' curve",
            "curvature": "the start curve"}[pb.start.kind]
    if pb.start.kind == "joints":
        from .clearance import Field
        from .fitting import joints_from_angles

        P = joints_from_angles(np.asarray(pb.start.values, dtype=float), pb.base_position, pb.base_heading, L)
        clear = Field(pb).polyline_clearance(P)
        if clear <= pb.radius:
            raise fail(f"the start joints put a link into an obstacle or a tunnel wall (clearance {clear:.3g}"
                       + (f", within the arm's radius {pb.radius:g})" if pb.radius else ")"))
        if err > margin:
            raise fail(f"no curve of the family ({fam.name}, {fam.count} modes) passes within the clearance margin "
                       f"{margin:g} of the start joints (the nearest is {err:.3g} away); give more modes or "
                       f"'curvature' coefficients")
    rep = kappa_peaks(curve.pieces[0], threshold=pb.max_curvature, tol=KAPPA_RTOL)
    if math.isfinite(pb.max_curvature) and rep.upper > pb.max_curvature * (1 + KAPPA_RTOL):
        raise fail(f"{what} bends to |kappa| {max(rep.worst, rep.upper):.6g}, beyond max_curvature {pb.max_curvature:g}")
    geo = planner.unit_geometry
    pos = curve.position if L == 1.0 else (lambda s: curve.position(s * L) / L)
    c = geo.curve_clearance(pos, 0.0, 1.0, kbound=rep.upper * L, floor=margin / L, tol=CLEARANCE_TOL)
    if c.lower <= 0:
        raise fail(f"{what} runs into an obstacle or a tunnel wall (clearance {c.lower * L:.6g})")
    if c.lower * L < margin - CLEARANCE_TOL * L:
        raise fail(f"{what} keeps only {c.lower * L:.6g} from the obstacles and tunnel walls, less than the "
                   f"clearance margin {margin:g}")
    s = np.linspace(0.0, L, 2001)
    if not shapely.LineString(curve.position(s)).is_simple:
        raise fail(f"{what} crosses itself")
    return coeffs, err


def progress(frames):
    """The maneuver's progress at every frame, shape (n,): the first frame's depth plus the depth
    travelled since, |d_k - d_(k-1)| summed (the depth itself while it grows; on the way back it
    keeps growing while the depth falls). Velocities and joint rates are per unit of it."""
    d = np.array([f.depth for f in frames], dtype=float)
    if d.size == 0:
        return d
    return d[0] + np.concatenate(([0.0], np.cumsum(np.abs(np.diff(d)))))


def reversed_frames(frames, first_index):
    """The way back out: ``frames`` in reverse order without the last (the turning frame), each a
    copy with ``phase = "return"`` and indices from ``first_index``; certificates are the caller's."""
    out = []
    for j, f in enumerate(reversed(frames[:-1])):
        out.append(replace(f, index=first_index + j, phase="return", vx1=None, vx2=None, boundary_rates=None,
                           fits={}))
    return out

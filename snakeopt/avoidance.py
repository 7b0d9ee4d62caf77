"""Obstacle avoidance that holds when it binds: the constrained exterior solve.

An exterior segment must keep the clearance margin from every obstacle and tunnel wall and
|kappa| <= max_curvature at *every* arc length, not only at the NLP's samples: both are
semi-infinite constraints. :func:`solve_exterior` solves them by exchange:

1. the NLP (:class:`~snakeopt.exterior.ExteriorNLP`) imposes the constraints at its fixed sample
   points (panel ends; for the curvature 8 points a panel) and at exchange points;
2. after each solve, the worst points are found densely with a proven bound between samples
   (:meth:`~snakeopt.clearance.Geometry.curve_clearance` for the clearance,
   :func:`~snakeopt.curve.kappa_peaks` for the curvature);
3. the local minima of the clearance (and maxima of |kappa|) that come near the bound become the
   exchange points, and the NLP is solved again, until the dense worst point keeps the margin to
   1e-9 (of the manipulator length) and the bound to 1e-9 (relative): :data:`CLEARANCE_TOL`, :data:`KAPPA_RTOL`,
   the tolerances of the certificate (:mod:`snakeopt.certify`), so a frame the NLP accepts is one
   the certificate accepts. Each clearance contact is tracked by its own exchange point until the
   point sits on it (:data:`CONTACT_TOL`), so the result is the semi-infinite optimum.

An exchange point near its nearest obstacle is *held* (local reduction of the semi-infinite
problem): its arc length is a variable of the solve, constrained to the extremum of that
obstacle's row, d g / d u = 0, so the solve ends with the point on the moving contact and a step
whose contacts are known takes one solve (bind_pinch: 99 of 100 steps; the exchange of fixed
points alone took three, contacts moved by secant steps). A held solve counts only where the
multipliers of the holding equalities vanish (:data:`HELD_MULTIPLIER_RTOL`: a point held off its
contact bends the shape); otherwise, or where it fails, the round is solved again with the points
fixed. From step to step the contacts are
extrapolated quadratically in the segment length (:func:`_predict`) and a point not held moves by
a Newton step with the slope of its exchange map measured the step before (:func:`_track`).

The obstacle rows are locally exact (circles and arcs exactly, edges as their lines, vertices as
circles of radius zero, see :meth:`~snakeopt.clearance.Geometry.rows`) and stay meaningful from
inside an obstacle (the outward normal). When the NLP is infeasible as linearized -- a start that
penetrates an obstacle -- an elastic phase minimizes the largest violation t under the end
constraints; each round re-linearizes at its result, so the start is pushed out (a homotopy that
grows the obstacles back from the clearance the start has). If t stays positive the step is
reported as blocked, naming the constraints that hold it. A solve that starts from a clear shape
can still slip through an obstacle between its constraint points (a large first step); the next
solve then starts again from the last clear shape, with points at the slip and rows that separate
it from the whole obstacle (:data:`MAX_RESTARTS`).

A cold start tries several first shapes (:func:`starts`): both branches of eq 8 and shapes with
more periods at the same chord (eq 24 with k periods keeps x2 = s1 J0(A), with 1/k the lateral
reach), and keeps the best certified optimum; warm starts from the previous step are the fast path.
Each start is screened by one NLP solve and the full exchange runs from the best-screened starts
only (:func:`solve_multistart`). Where every start fails, two homotopies follow: the curvature bound
tightened from 4x (:func:`_continuation`), then the obstacles grown from the start's own clearance
to the margin (:func:`_grow`), from the free optimum, from the first starts, and from the free
optimum led round the obstacles it cuts on their other sides (:func:`_side_starts`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar

from .clearance import UNUSED_ROW
from .curve import Curve, ModalPiece, kappa_peaks
from .errors import PlanningError
from .exterior import KAPPA_PER_PANEL, initial_guess
from .pose import relative_pose

__all__ = ["ExteriorSpec", "ExteriorState", "solve_exterior", "solve_multistart", "starts", "CLEARANCE_TOL",
           "KAPPA_RTOL", "BlockedError"]

#: Tolerance on the clearance margin, in units of the manipulator length (the planner poses every
#: segment in them), shared with the certificate.
CLEARANCE_TOL = 1e-9
#: Relative tolerance on the curvature bound, shared with the certificate.
KAPPA_RTOL = 1e-9
#: Multipliers above this count a constraint as active.
ACTIVE_TOL = 1e-8
#: A clearance minimum within NEAR_ACTIVE * l of the margin is a contact; the exchange has
#: converged when every contact is within CONTACT_TOL * l of a constraint point (each minimum is
#: bracketed from distance values, then found by Newton steps on the exact derivative: a point
#: off the contact by du moves the optimum by O(du), which a velocity check would see).
NEAR_ACTIVE = 1e-7
CONTACT_TOL = 1e-12


class BlockedError(PlanningError):
    """An exterior step that cannot be solved; ``blockers`` names the constraint families."""

    def __init__(self, message, blockers=()):
        super().__init__(message)
        self.blockers = tuple(blockers)


@dataclass(frozen=True)
class ExteriorSpec:
    """One exterior segment to solve.

    Attributes
    ----------
    length : float
        Segment length l (problem units).
    start : tuple
        (point shape (2,), heading) of the start frame.
    end : tuple or None
        The end frame for a two-ended segment (eqs 11-12); None for the free tip.
    margin : float
        Clearance to keep from every obstacle and wall.
    kmax : float
        Curvature bound (inf for none).
    goal : tuple or None
        (x1, x2, weight, heading, heading weight) for the free tip.
    prev : array or None
        The previous step's coefficients (the smooth objective).
    label : str
        The segment's name in messages.
    step : int or None
        The time step, for messages.
    turn : float or None
        The end heading's total turn from the start (eq 11) where it is not the wrapped difference
        of the two headings (the approach phase's turn may pass pi).
    """

    length: float
    start: tuple
    end: tuple | None
    margin: float
    kmax: float
    goal: tuple | None = None
    prev: np.ndarray | None = None
    label: str = "exterior"
    step: int | None = None
    turn: float | None = None


@dataclass(frozen=True)
class ExteriorState:
    """What one solve hands the next as a warm start: the solution, its multipliers, the rows
    of the fixed points, the exchange points (local arc lengths), whether any inequality was active,
    the curvature-bound back-off (the scale of kmax in the NLP) reached, the segment length, the
    ``trail`` of (length, exchange points) of the two solves before (to extrapolate the contacts to
    the next step, see :func:`_predict`), and the slopes of the contacts' exchange map [(u, dF/du)]
    (see :func:`_track`)."""

    coeffs: np.ndarray
    multipliers: np.ndarray
    rows: np.ndarray
    features: np.ndarray
    exchange: tuple
    kappa_exchange: tuple
    active: bool
    backoff: float = 1.0
    length: float = math.nan
    trail: tuple = ()
    slopes: tuple = ()


def _target(spec):
    if spec.end is None:
        return (0.0, 0.0, 0.0)
    z, dth = relative_pose(spec.start[0], spec.start[1], spec.end[0], spec.end[1])
    return (dth if spec.turn is None else spec.turn, z[0], z[1])


#: A two-ended segment whose end heading differs from its start's by more than this (radians) is
#: also started turning the other way round (see :func:`starts`).
TURN_OTHER_WAY = 2 * math.pi / 3


def starts(family, spec, periods=(1, 2, 3)):
    """First shapes for a cold start, shape (k, count) (see the module docstring).

    Two-ended segments: both branches of eq 8 for each number of periods (the paper's single mode
    has one start, the closed form of eq 23) and, where the end heading differs from the start's by
    more than :data:`TURN_OTHER_WAY`, the first two turning the other way round to it (eq 11 is a
    total turning: the wrapped dtheta and dtheta - 2 pi sign(dtheta) are both the end frame's
    heading); the free tip: straight and two constant bends.
    """
    if spec.end is None:
        n = family.count
        out = [np.zeros(n)]
        if family.name in ("fourier", "legendre") and math.isfinite(spec.kmax):
            for sgn in (1.0, -1.0):
                c = np.zeros(n)
                c[0] = sgn * 0.5 * spec.kmax
                out.append(c)
        return out
    tgt = _target(spec)
    if family.name == "paper":
        return [initial_guess(family, spec.length, tgt)]
    out = []
    for k in periods:
        for branch in (+1, -1):
            x = initial_guess(family, spec.length, tgt, branch, periods=k)
            if not any(np.allclose(x, y, rtol=0, atol=1e-12) for y in out):
                out.append(x)
    if abs(tgt[0]) > TURN_OTHER_WAY:
        # the end heading reached the other way round (dtheta - 2 pi sign(dtheta)): the same shapes
        # with a constant curvature added that turns them by that much (mode 0 is the constant)
        other = tgt[0] - math.copysign(2 * math.pi, tgt[0])
        out += [x + np.eye(family.count)[0] * (other - _turning(family, spec.length, x)) / spec.length
                for x in out[:2]]
    return out


def _turning(family, length, x):
    """The segment's total turning theta(l) - theta(0) for coefficients ``x`` (radians)."""
    return float(np.asarray(family.theta(np.array([length]), length, np.asarray(x, dtype=float))).ravel()[0])


def _base_args(spec, x0, family):
    """The parameters of the NLP that a solve does not change (see ExteriorNLP.pack).

    The end heading is an angle, eq 11 a total turning: of the targets dtheta + 2 pi k that meet the
    end frame, the one nearest the start's own turning is imposed (for the paper's single mode eq 11
    holds by symmetry). A warm start keeps the branch of the step before; a cold
    start turning the other way round (see :func:`starts`) tries the other branch.
    """
    tgt = _target(spec)
    if spec.end is not None and family.name != "paper":
        k = round((_turning(family, spec.length, x0) - tgt[0]) / (2 * math.pi))
        tgt = (tgt[0] + 2 * math.pi * k, tgt[1], tgt[2])
    return dict(target=tgt, start=(spec.start[0][0], spec.start[0][1], spec.start[1]),
                prev=spec.prev if spec.prev is not None else x0, goal=spec.goal)


def _check(geometry, family, spec, coeffs, seeds=()):
    """Dense checks of one shape: (clearance report, kappa report); ``seeds`` the arc lengths of
    known contacts (they speed up the clearance bound, see Geometry.curve_clearance)."""
    l = spec.length
    piece = ModalPiece(family, tuple(coeffs), l)
    kap = kappa_peaks(piece, threshold=spec.kmax if math.isfinite(spec.kmax) else math.inf, tol=KAPPA_RTOL)
    curve = Curve((piece,), origin=spec.start[0], heading=spec.start[1])
    clr = geometry.curve_clearance(curve.position, 0.0, l, kbound=kap.upper, floor=spec.margin,
                                   tol=CLEARANCE_TOL, band=max(0.5 * spec.margin, 1e-3 * l), seeds=seeds)
    return clr, kap


class _Rows:
    """Assembles the NLP's constraint rows: fixed points plus exchange points."""

    def __init__(self, nlp, geometry, spec):
        self.nlp, self.geometry, self.spec = nlp, geometry, spec
        l = spec.length
        self.radius = max(4 * spec.margin, 0.25 * l, 2 * l / nlp.panels)

    def build(self, coeffs, p, exchange, margin, radius=None, separate=False):
        """Rows at the fixed points and ``exchange`` points of the shape ``coeffs``: for each, the
        nearest features within ``radius`` (default: the assembler's). With ``separate``, a polygon's
        vertex row (its distance, which a curve can keep while it crosses the polygon elsewhere) is
        replaced by the line through the vertex facing the point: it separates the point from the
        whole polygon when the polygon is convex."""
        nlp, P, F = self.nlp, self.nlp.panels, self.nlp.planes
        radius = self.radius if radius is None else radius
        pts = nlp.sample_points(coeffs, p)
        rows, feats = self.geometry.rows(pts, F, radius, margin)
        if separate:
            self._separate(rows, feats, pts, margin)
        if self.spec.end is not None:  # the fixed end point (a tunnel entrance) is not constrained
            rows[-1] = UNUSED_ROW
            feats[-1] = -1
        all_rows = np.tile(UNUSED_ROW, (P + nlp.exchange, F, 1))
        all_rows[:P] = rows
        all_feats = np.full((P + nlp.exchange, F), -1, dtype=int)
        all_feats[:P] = feats
        if exchange:
            piece = ModalPiece(nlp.family, tuple(coeffs), self.spec.length)
            c = Curve((piece,), origin=self.spec.start[0], heading=self.spec.start[1])
            xp = c.position(np.array(exchange))
            xr, xf = self.geometry.rows(xp, F, radius, margin)
            if separate:
                self._separate(xr, xf, xp, margin)
            all_rows[P:P + len(exchange)] = xr
            all_feats[P:P + len(exchange)] = xf
        return all_rows, all_feats

    def _separate(self, rows, feats, pts, margin):
        geo = self.geometry
        for j, r in zip(*np.nonzero((feats >= 0) & (feats < geo.n_obstacles))):
            f = feats[j, r]
            row = rows[j, r]
            if f in geo.circ_own or row[0] == 0.0:
                continue
            v = pts[j] - row[2:4]
            nv = math.hypot(*v)
            if nv > 1e-14:
                n = v / nv
                rows[j, r] = (0.0, 0.0, 0.0, 0.0, 0.0, n[0], n[1], float(n @ row[2:4]) + margin)


def _predict(warm, l):
    """The exchange points for a step of length ``l`` after ``warm``: each contact extrapolated in
    the segment length (the length moves with the depth) through its positions in this solve and
    the ones before (``warm.trail``): quadratically through three, so the first solve starts
    O(step^3) from it, linearly through two. Points without a predecessor within l/32 stay where
    they were; a jump in the length (a new leg, a finite-difference probe) extrapolates nothing."""
    ex, l1 = warm.exchange, warm.length
    trail = [(lt, np.asarray(e, dtype=float)) for lt, e in warm.trail if e and math.isfinite(lt)]
    if not ex or not trail or not math.isfinite(l1):
        return ex
    out = []
    for u in ex:
        ls, us = [l1], [u]
        for lt, e in reversed(trail):  # the newest first
            j = int(np.argmin(np.abs(e - us[-1])))
            if abs(e[j] - us[-1]) > l / 32 or lt == ls[-1]:
                break
            ls.append(lt)
            us.append(float(e[j]))
        v = u
        if len(ls) >= 2 and abs((l - ls[0]) / (ls[0] - ls[1])) <= 4.0:
            # Lagrange extrapolation through the points kept (in the segment length)
            v = 0.0
            for i, (li, ui) in enumerate(zip(ls, us)):
                wgt = 1.0
                for k, lk in enumerate(ls):
                    if k != i:
                        wgt *= (l - lk) / (li - lk)
                v += wgt * ui
        out.append(float(v) if 0.0 < v < l else u)
    return tuple(out)


#: Where the bracketing search of a contact or curvature peak hands over to Newton's method.
POLISH_TOL = 1e-5


def _polish(fun, u, h, l):
    """The local minimizer of the scalar ``fun`` near ``u`` on [u - h, u + h] within [0, l]."""
    lo, hi = max(0.0, u - h), min(l, u + h)
    # to POLISH_TOL l: Newton steps on the exact derivative take it from there (ExteriorNLP.extremum)
    r = minimize_scalar(fun, bounds=(lo, hi), method="bounded", options={"xatol": POLISH_TOL * max(l, 1e-300)})
    return float(r.x) if fun(r.x) <= fun(u) else float(u)


def _track(found, used, history, h, l, slopes=()):
    """Where the exchange points go next: ([(u, score)] for every extremum ``found`` [(m, score)],
    the pairs (point used, extremum found) that the next round's secant steps start from, and the
    slopes of F(u) = m(u) - u measured [(u, dF/du)]).

    The extremum m(u) that a solve finds with its point at u is a smooth function of u, and the
    point must sit at the extremum, m(u) = u. Moving the point to m(u) converges only linearly (m
    moves a fixed fraction of the way); a secant step on F through the last round's pair
    (``history``) converges superlinearly. Without a usable pair, a slope of the previous step
    (``slopes``, within h: F is a smooth function of the depth too) gives a Newton step at once;
    without either the point moves to m.
    """
    out, pairs, measured = [], [], []
    for m, score in found:
        u = m
        if used:
            u_used = used[int(np.argmin(np.abs(np.asarray(used) - m)))]
            pairs.append((u_used, m))
            F = m - u_used
            prev = [(a, b) for a, b in history if abs(a - u_used) <= h]
            old = [sg for us, sg in slopes if abs(us - u_used) <= h]
            if prev and abs(F) <= h:
                a0, m0 = prev[0]
                F0 = m0 - a0
                if u_used != a0 and F != F0:
                    sigma = (F - F0) / (u_used - a0)
                    u = u_used - F / sigma
                    measured.append((u, sigma))
            elif old and abs(F) <= h and old[0] != 0.0:
                u = u_used - F / old[0]
                measured.append((u, old[0]))
            if not (min(u_used, m) - 2 * abs(F) <= u <= max(u_used, m) + 2 * abs(F)) or not 0 < u < l:
                u = m
        out.append((u, score))
    return out, pairs, measured


def _pick(candidates, fixed, limit, l):
    """Exchange points: ``candidates`` [(u, score)], smallest score first; at most ``limit``,
    none within 1e-9 l of a fixed sample or of each other."""
    out = []
    ranked = [u for u, _ in sorted(candidates, key=lambda c: c[1])]
    for u in ranked:
        if len(out) >= limit:
            break
        if np.min(np.abs(np.asarray(fixed) - u)) <= 1e-9 * l or any(abs(u - v) <= 1e-9 * l for v in out):
            continue
        out.append(u)
    return tuple(sorted(out))


#: Hold the exchange points on their contacts in the solve (the local reduction, see the module
#: notes); False gives the exchange of fixed points alone (three solves an active step, not one).
HOLD_CONTACTS = True

#: A held solve counts only where the multipliers of the equalities that hold its points vanish (to
#: this fraction of the largest multiplier): a point held away from its contact bends the shape to
#: put an extremum there (measured on bind_pinch: 6e-14 on the contact, 37 three panels off).
HELD_MULTIPLIER_RTOL = 1e-8

#: Restarts from the last clear shape after a solve slipped through an obstacle (see solve_exterior).
MAX_RESTARTS = 4

#: Exchange rounds after which a curvature bound still overshot between the exchange points is
#: backed off by the overshoot measured (a saturated stretch, where the exchange alone converges slowly).
BACKOFF_AFTER = 3


def solve_exterior(nlp, geometry, spec: ExteriorSpec, x0, warm: ExteriorState | None = None,
                   max_rounds=16, max_elastic=4, exact=True):
    """Solve one exterior segment with the clearance and curvature held between samples.

    Each round solves the NLP, measures the dense worst points and, unless both hold, moves the
    clearance exchange points onto the new local minima (each tracks its contact by secant steps,
    see :func:`_track`) and adds the new curvature maxima to the curvature exchange points. From round
    :data:`BACKOFF_AFTER` on, a curvature bound still overshot is also tightened in the NLP by the
    overshoot measured (kmax scaled by kmax / max|kappa|): a trigonometric or polynomial kappa
    touches its bound at isolated but nearly degenerate maxima where a bound is saturated over a
    stretch, and there the exchange alone converges slowly. The back-off is carried to the next
    step as it is (halving it there made the shape jump between steps by the back-off's effect).

    Parameters
    ----------
    nlp : ExteriorNLP
    geometry : Geometry
    spec : ExteriorSpec
    x0 : array, shape (count,)
        First guess (the warm start's predicted coefficients, or a cold start).
    warm : ExteriorState, optional
        The previous step's state: its rows, exchange points, back-off and multipliers start
        this solve.
    exact : bool
        False for the intermediate solves of a homotopy: the margin and bound must hold, but the
        contacts need not sit exactly on exchange points.

    Returns
    -------
    (ExteriorResult, ExteriorState, p)
        The result (``active`` filled in), the state for the next step and the final parameter
        vector (for the KKT sensitivity).

    Raises
    ------
    BlockedError
        When the step cannot be solved: the message names the step, the segment, the solver
        status, the residual, the constraints that block it and what would help.
    """
    t0 = time.perf_counter()
    l = spec.length
    P = nlp.panels
    fixed_u = np.arange(1, P + 1) * l / P
    fixed_k = np.arange(0, KAPPA_PER_PANEL * P + 1) * l / (KAPPA_PER_PANEL * P)
    base = _base_args(spec, x0, nlp.family)
    assembler = _Rows(nlp, geometry, spec)
    x = np.asarray(x0, dtype=float)
    bounded = math.isfinite(spec.kmax)
    if warm is not None:
        exch, kex, lam = _predict(warm, l), warm.kappa_exchange, warm.multipliers
        # the curvature back-off of the last step: the plan stays a smooth function of the depth
        kscale = warm.backoff
        screen = not warm.active
    else:
        exch, kex, lam, screen, kscale = (), (), None, True, 1.0

    def pack(rows, xw=None):
        kpts = np.zeros((nlp.kappa_exchange, 2))
        for e, u in enumerate(kex):
            kpts[e] = (u / l, 1.0)
        return nlp.pack(l, rows=rows, xpts=nlp.exchange_params(exch, l), kpts=kpts, kmax=spec.kmax * kscale,
                        xw=xw, **base)

    band = max(0.5 * spec.margin, 1e-3 * l)

    def held(rows, feats, x):
        """The weights that hold the exchange points at the extremum of their nearest row (the
        local reduction, see ExteriorNLP): every point whose nearest feature is within the band."""
        if not exch:
            return None
        g = nlp.inequalities(x, pack(rows))[nlp.n_kappa:].reshape(P + nlp.exchange, nlp.planes)
        w = np.zeros((nlp.exchange, nlp.planes))
        for e in range(len(exch)):
            if feats[P + e][0] >= 0 and g[P + e, 0] <= band:
                w[e, 0] = 1.0
        return w if w.any() else None

    if warm is not None and warm.rows is not None and len(exch) == len(warm.exchange) and \
            all(abs(u - v) <= 1e-3 * l for u, v in zip(exch, warm.exchange)):
        # the points moved by the prediction only: the same features (the rows are exact for each,
        # so they hold wherever the points go; rows_hold below checks them at the result)
        rows, feats = warm.rows, warm.features
    else:
        rows, feats = assembler.build(x, pack(None), exch, spec.margin)
    iters, elastic_rounds, status, residual, blockers = 0, 0, "", math.nan, []
    history = []  # (point used, contact found) of the last round, per clearance exchange point
    x_start, clear_x, start_checked, restarts = x, None, False, 0  # for the restarts after a slip
    slopes = warm.slopes if warm is not None else ()  # dF/du of the contacts (see _track)
    # held points: off for a round after a restart (its rows are separating lines, not contacts) and
    # for the rest of the solve once a held solve failed (a shape still far from its contacts)
    hold, holding = True, HOLD_CONTACTS
    for rnd in range(max_rounds):
        xw = held(rows, feats, x) if hold and holding else None
        p = pack(rows, xw)
        res = nlp.solve(p, x, lam, screen=screen)
        iters += max(res.iterations, 0)
        if res.success and xw is not None and res.point_multipliers is not None:
            mu = np.abs(res.point_multipliers[: nlp.exchange][xw.any(axis=1)])
            if mu.size and float(np.max(mu)) > HELD_MULTIPLIER_RTOL * max(1.0, float(np.max(np.abs(res.multipliers)))):
                res = replace(res, success=False)  # holding bent the shape: not the semi-infinite optimum
        if not res.success and xw is not None:  # a point whose extremum left its window: fixed points
            xw, p, holding = None, pack(rows), False
            res = nlp.solve(p, x, lam, screen=screen)
            iters += max(res.iterations, 0)
        hold = True
        status, residual = res.status, res.residual
        if res.success and xw is not None and res.points is not None:
            # the held points moved with the solve, onto their contacts
            exch = tuple(float(res.points[e]) * l if xw[e].any() else u for e, u in enumerate(exch))
            p = pack(rows, xw)
        if not res.success:
            # the elastic phase: the least violation reachable under the end constraints
            f0 = nlp.objective_value(x, p)
            pe = replace(p, wf=1e-6 / max(1.0, abs(f0)) if math.isfinite(f0) else 1e-9)
            xe, t, st_e, it_e, g = nlp.solve_elastic(pe, x)
            iters += max(it_e, 0)
            elastic_rounds += 1
            if not math.isfinite(t):
                blockers = ["the end constraints (eqs 11-12)"]
                status = f"{res.status}; elastic phase {st_e}"
                break
            if t > 1e-9:
                blockers = _blockers(nlp, geometry, g, feats, t)
                if elastic_rounds >= max_elastic:
                    status, residual = f"{res.status}; least violation {t:.3g}", t
                    break
            x, lam, screen = xe, None, False
            rows, feats = assembler.build(x, p, exch, spec.margin)
            if t > 1e-9:
                continue
            p = pack(rows)
            res = nlp.solve(p, x, None, screen=False)
            iters += max(res.iterations, 0)
            status, residual = res.status, res.residual
            if not res.success:
                continue
        x, lam = res.coeffs, res.multipliers
        clr, kap = _check(geometry, nlp.family, spec, x, seeds=exch)
        ok_clear = clr.lower >= spec.margin - CLEARANCE_TOL
        ok_kap = (not bounded) or kap.upper <= spec.kmax * (1 + KAPPA_RTOL)
        new_rows, new_feats = assembler.build(x, p, exch, spec.margin)
        rows_hold = bool(np.all(nlp.inequalities(x, pack(new_rows))[nlp.n_kappa:] >= -CLEARANCE_TOL))
        # the near-active local minima of the clearance, polished to the exact local minimum: the
        # exchange has converged when every contact sits at a constraint point (so the result is
        # the semi-infinite optimum, a smooth function of the depth, not one of its neighbours)
        piece = ModalPiece(nlp.family, tuple(x), l)
        curve = Curve((piece,), origin=spec.start[0], heading=spec.start[1])
        h = l / 32
        mins = []
        for s_, f, d in clr.minima:
            dist = lambda v, f=f: geometry.point_distances(curve.position(np.array([v])))[0, f]

            def newton(u, radius, f=f, dist=dist):
                """Newton on the derivative of the primitive's exact distance (values are flat there)."""
                r, fs = geometry.rows(curve.position(np.array([u])), nlp.planes, math.inf, spec.margin)
                if f in fs[0]:
                    un = nlp.extremum(x, p, u, r[0][list(fs[0]).index(f)])
                    if un is not None and abs(un - u) <= radius and 0 < un < l and dist(un) <= dist(u) + 1e-15:
                        return un
                return None

            # a minimum found at or next to an exchange point (the ladder of samples around it) is
            # within Newton's reach at once; elsewhere a bracketing search comes first
            u = newton(s_, h / 64)
            if u is None:
                u = _polish(dist, s_, h, l)
                u = newton(u, h) or u
            mins.append((u, dist(u)))
        peaks = []
        for u_, v in kap.peaks if bounded else ():
            neg = lambda v_: -abs(float(piece.kappa(np.array([v_]))[0]))
            u = _polish(neg, u_, h, l)
            un = nlp.extremum(x, p, u, UNUSED_ROW, kappa=True)
            if un is not None and abs(un - u) <= h and 0 < un < l and neg(un) <= neg(u) + 1e-15 * spec.kmax:
                u = un
            peaks.append((u, neg(u) / spec.kmax))  # the score: -|kappa| / kmax, largest first
        points = np.concatenate([fixed_u, np.asarray(exch, dtype=float)])
        tracked = not exact or all(np.min(np.abs(points - u)) <= CONTACT_TOL * l for u, d in mins
                                   if d <= spec.margin + NEAR_ACTIVE * l)

        if ok_clear and ok_kap and rows_hold and tracked:
            ineq = np.abs(lam[nlp.n_eq:]) if lam.size else np.zeros(0)
            kap_active = int(np.sum(ineq[: nlp.n_kappa] > ACTIVE_TOL))
            obs_active = int(np.sum(ineq[nlp.n_kappa:] > ACTIVE_TOL))
            active = {"obstacles": obs_active, "curvature": kap_active,
                      "max_multiplier": float(np.max(ineq)) if ineq.size else 0.0, "rounds": rnd + 1,
                      "clearance": float(clr.lower), "max_kappa": float(kap.worst),
                      "contacts": tuple(sorted(float(u) for u, d in mins if d <= spec.margin + NEAR_ACTIVE * l))}
            trail = ((warm.trail + ((warm.length, warm.exchange),))[-2:]) if warm is not None else ()
            if history and mins:  # the last secant's slope, kept for the next step's first Newton step
                slopes = tuple(_track(mins, exch, history, h, l, slopes)[2]) or slopes
            state = ExteriorState(x, lam, rows, feats, exch, kex, bool(kap_active + obs_active), kscale, l,
                                  trail, slopes)
            out = replace(res, iterations=iters, seconds=time.perf_counter() - t0, active=active)
            return out, state, p
        # exchange: every point moves toward its contact or peak (see _track)
        moved, history, measured = _track(mins, exch, history, h, l, slopes)
        slopes = tuple(measured) or slopes
        if ok_clear:
            clear_x = x
        elif clr.worst < 0.0 and clear_x is None and not start_checked:
            start_checked = True
            if _check(geometry, nlp.family, spec, x_start)[0].lower >= spec.margin - CLEARANCE_TOL:
                clear_x = x_start
        back = clr.worst < 0.0 and clear_x is not None and restarts < MAX_RESTARTS
        if back:
            # the solve slipped through an obstacle between its constraint points (from a shape that
            # was clear of it): the points where it slipped join the ones it had (those away from
            # every new one, ranked after the new contacts), and the next solve starts again from
            # the last clear shape, whose rows (separating lines at polygon vertices, every obstacle
            # in reach) hold it on its own side
            restarts += 1
            olds = [(u, spec.margin + 1e-3 * l) for u in exch if all(abs(u - m) > 1e-3 * l for m, _ in moved)]
            exch = _pick(moved + olds, fixed_u, nlp.exchange, l)
            x, lam, history = clear_x, None, []
        else:
            exch = _pick(moved, fixed_u, nlp.exchange, l)
        if bounded:  # the new peaks join the curvature points (kept: near-degenerate peaks cycle)
            kex = _pick(peaks + [(u, 0.0) for u in kex], fixed_k, nlp.kappa_exchange, l)
        if rnd + 1 >= BACKOFF_AFTER:
            if bounded and not ok_kap:  # by the true peak (kap.upper may stop early, loose, once over)
                kscale *= spec.kmax / kappa_peaks(piece, tol=KAPPA_RTOL).upper
        # after a slip the features it went into may lie beyond the usual radius of the clear shape
        rows, feats = assembler.build(x, p, exch, spec.margin, radius=math.inf if back else None, separate=back)
        hold = not back
        screen = False
    else:
        blockers = blockers or [f"the exchange of worst points (no convergence in {max_rounds} rounds)"]
        status = status or "exchange did not converge"
    raise BlockedError(_message(nlp, spec, status, residual, iters, blockers), blockers)


def _blockers(nlp, geometry, g, feats, t):
    """The constraint families at the elastic phase's largest violation t."""
    out = []
    kap = g[: nlp.n_kappa]
    if kap.size and np.any(np.abs(kap) >= 1 + t - 1e-7):
        out.append("the curvature bound")
    rows = g[nlp.n_kappa:]
    fl = feats.reshape(-1)
    for j in np.flatnonzero(rows <= -t + 1e-7):
        if j < fl.size and fl[j] >= 0:
            name = geometry.labels[fl[j]]
            if name not in out:
                out.append(name)
    return out or ["the obstacle constraints"]


def _message(nlp, spec, status, residual, iters, blockers):
    hints = []
    if any("curvature" in b for b in blockers):
        hints.append("a larger max_curvature")
    if any("obstacle" in b or "end constraints" in b or "exchange" in b for b in blockers):
        hints.append("more modes ([exterior] count)")
    if any("wall" in b for b in blockers):
        hints.append("a wider tunnel")
    step = f"step {spec.step}: " if spec.step is not None else ""
    return (f"{step}{spec.label} segment: blocked by {', '.join(blockers)} ({nlp.solver} status {status}, "
            f"residual {residual:.3g}, {iters} iterations); try {' or '.join(hints) or 'another start'}")


def _screen(nlp, geometry, spec, x0):
    """One NLP solve from ``x0`` with the rows of its own shape (no exchange points): the objective
    and the coefficients, or (inf, x0) when that solve fails. With exact rows for the nearest
    features this is nearly a relaxation of the semi-infinite problem from the same start, so its
    objective ranks the starts at a fraction of the cost of a full solve."""
    x0 = np.asarray(x0, dtype=float)
    base = _base_args(spec, x0, nlp.family)
    l = spec.length
    p = nlp.pack(l, rows=None, xpts=nlp.exchange_params((), l), kpts=np.zeros((nlp.kappa_exchange, 2)),
                 kmax=spec.kmax, **base)
    rows, _ = _Rows(nlp, geometry, spec).build(x0, p, (), spec.margin)
    p = nlp.pack(l, rows=rows, xpts=nlp.exchange_params((), l), kpts=np.zeros((nlp.kappa_exchange, 2)),
                 kmax=spec.kmax, **base)
    res = nlp.solve(p, x0, None, screen=True)
    if not res.success or not math.isfinite(res.objective):
        return math.inf, x0
    return float(res.objective), np.asarray(res.coeffs, dtype=float)


def solve_multistart(nlp, geometry, spec, candidates, near=None, rescue=True):
    """:func:`solve_exterior` from the starts in ``candidates``; the best certified optimum.

    Every start is first screened (:func:`_screen`: one NLP solve); the full solve (exchange
    rounds) runs from the best-screened start first, then from every other start whose screened
    objective is below the best certified one (a start that screens higher cannot end lower, up to
    the exchange's small corrections) and whose screened shape is not one solved already, and from
    the starts that failed screening only while none is certified. Where the full solve from a
    screened shape fails or ends more than :data:`SCREEN_SLACK` above the screened objective, the
    start itself is solved too. Returns (result, state, p) of the lowest objective, with
    ``active["starts"]`` the number of starts tried. Optima that tie (mirror images, equal to
    1e-9) are decided by ``near`` (the previous step's coefficients: the one closest to it, so the
    motion stays continuous), else by :func:`_precedence` of their coefficients: a rule of the
    shapes alone, so the choice does not depend on which start rounding lets reach which image.
    Raises the first start's BlockedError when none succeeds.
    With ``rescue`` False the last resorts (:func:`_continuation`, :func:`_grow`, seconds each) are
    skipped: for a search that tries many lengths and only needs the feasible ones.
    """
    candidates = [np.asarray(x, dtype=float) for x in candidates]
    screened = [_screen(nlp, geometry, spec, x0) for x0 in candidates] if len(candidates) > 1 else \
        [(0.0, x) for x in candidates]
    # starts whose screened optima tie (mirror images, to rounding) are ordered by ``near``, else by
    # the shapes themselves (_precedence), never by the order rounding happens to give
    fmin = min((f for f, _ in screened if math.isfinite(f)), default=math.inf)
    tied = [math.isfinite(f) and f <= fmin + 1e-9 * abs(fmin) for f, _ in screened]
    dist = [0.0 if near is None else float(np.linalg.norm(x - near)) for _, x in screened]
    rank = _precedence([x for _, x in screened])
    order = sorted(range(len(candidates)),
                   key=lambda i: (not tied[i], (dist[i], rank[i]) if tied[i] else (screened[i][0], rank[i]), i))
    done, first_err, tried = [], None, []
    for i in order:
        f_i, x_i = screened[i]
        if done and not f_i < min(o[0].objective for o in done) * (1 - 1e-6):
            continue
        if any(np.allclose(x_i, y, rtol=1e-9, atol=0) for y in tried):
            continue  # screened to a shape solved already (the same start, for the full solve)
        tried.append(x_i)
        out = None
        try:
            out = solve_exterior(nlp, geometry, spec, x_i if math.isfinite(f_i) else candidates[i])
            done.append(out)
        except BlockedError as exc:
            first_err = first_err or exc
        if math.isfinite(f_i) and (out is None or out[0].objective > f_i * (1 + SCREEN_SLACK)):
            # the screened shape led the exchange astray (its optimum was a near relaxation): the
            # start itself may not (bind_pinch at 0.99 max_curvature: 114.8 from the screened
            # shape, 68.76 from the start, as at 1.0 and 1.01)
            try:
                done.append(solve_exterior(nlp, geometry, spec, candidates[i]))
            except BlockedError as exc:
                first_err = first_err or exc
    best = None
    if done:
        e = min(o[0].objective for o in done)
        ties = [o for o in done if o[0].objective <= e + 1e-9 * max(1.0, abs(e))]
        if near is None:
            best = ties[int(np.argmin(_precedence([o[0].coeffs for o in ties])))]
        else:
            best = min(ties, key=lambda o: float(np.linalg.norm(o[0].coeffs - near)))
    if best is None and rescue and math.isfinite(spec.kmax):
        best = _continuation(nlp, geometry, spec, candidates)
    if best is None and rescue:
        best = _grow(nlp, geometry, spec, candidates)
    if best is None:
        msg = str(first_err).replace(" segment: blocked", f" segment ({len(candidates)} starts): blocked", 1)
        raise BlockedError(msg, first_err.blockers)
    res, state, p = best
    return replace(res, active=dict(res.active, starts=len(candidates))), state, p


#: A full solve from a screened shape ending more than this fraction above the screened objective
#: (or failing) is followed by one from the start itself (see solve_multistart).
SCREEN_SLACK = 0.1

#: Shapes closer than this (relative to the larger norm) count as one in :func:`_precedence`.
PRECEDENCE_RTOL = 1e-6


def _precedence(shapes):
    """The rank of each shape (shape (count,)) in a fixed order that depends on the shapes alone:
    the first coefficient in which two differ by more than PRECEDENCE_RTOL of the larger norm
    decides, the smaller first (mirror images differ in sign there). Ties between optima are
    decided by it, so which of two mirror images a multistart returns does not depend on the order
    in which rounding lets it find them."""
    shapes = [np.asarray(x, dtype=float) for x in shapes]

    def before(i, j):
        a, b = shapes[i], shapes[j]
        tol = PRECEDENCE_RTOL * max(1.0, float(np.linalg.norm(a)), float(np.linalg.norm(b)))
        d = np.flatnonzero(np.abs(a - b) > tol)
        return -1 if d.size and a[d[0]] < b[d[0]] else (1 if d.size else 0)

    order = sorted(range(len(shapes)), key=functools.cmp_to_key(before))
    rank = [0] * len(shapes)
    for r, i in enumerate(order):
        rank[i] = r
    return rank


#: The curvature bounds, as multiples of max_curvature, of the continuation (see _continuation).
CONTINUATION = (4.0, 2.0, 1.5, 1.25, 1.1, 1.0)


def _continuation(nlp, geometry, spec, candidates):
    """The last resort of a multistart: a homotopy in the curvature bound.

    Where every start is stuck at an infeasible point of the clearance and curvature constraints
    together, the obstacles alone are often easy to clear with a looser bound; the bound is then
    tightened step by step (:data:`CONTINUATION`), each solve warm-started from the last. Returns
    (result, state, p) at the true bound, or None.
    """
    for x0 in candidates:
        warm, x = None, x0
        try:
            for scale in CONTINUATION:
                res, warm, p = solve_exterior(nlp, geometry, replace(spec, kmax=spec.kmax * scale), x, warm)
                x = res.coeffs
            return res, warm, p
        except BlockedError:
            continue
    return None


#: Steps of the obstacle homotopy (see _grow).
GROW_STEPS = 6


def _grow(nlp, geometry, spec, candidates):
    """The last resort after :func:`_continuation`: a homotopy that grows the obstacles.

    A start that penetrates obstacles is solved with the margin lowered to its own clearance d0
    (negative inside an obstacle: the constraints hold there as they are), then the margin is
    raised to the true one in :data:`GROW_STEPS` steps, each warm-started from the last, so the
    shape is pushed out of every obstacle on the side it already leans to. The first shapes are
    the optimum with the obstacles ignored (margin -1e6 l), grown under the true curvature bound,
    and the first two cold starts (both branches of eq 8), grown with the bound tightened from 4x
    alongside (each recovers cases the other does not: planted-solution test), then the free
    optimum led round the obstacles it cuts on other sides (:func:`_side_starts`): growing pushes a
    shape out on the side it leans to, which is not always the side a feasible shape passes on.
    Returns (result, state, p) at the true margin and bound, or None.
    """
    l = spec.length
    bounded = math.isfinite(spec.kmax)
    firsts = []  # (first shape, whether the curvature bound is tightened alongside)
    try:
        free = solve_multistart_free(nlp, geometry, spec, candidates[:2])
        firsts.append((free, False))
    except BlockedError:
        free = None
    firsts += [(np.asarray(x, dtype=float), bounded) for x in candidates[:2]]
    if free is not None:  # the free optimum, led round the obstacles it cuts on the other sides
        firsts += [(x, bounded) for x in _side_starts(nlp, geometry, spec, free)]
    for x0, kgrow in firsts:
        clr, _ = _check(geometry, nlp.family, replace(spec, margin=-1e6 * l, kmax=math.inf), x0)
        d0 = min(clr.worst, spec.margin) - 1e-3 * l
        warm, x = None, x0
        try:
            for i in range(GROW_STEPS + 1):
                t = i / GROW_STEPS
                step = replace(spec, margin=d0 + t * (spec.margin - d0),
                               kmax=spec.kmax * (1 + 3 * (1 - t) if kgrow else 1.0))
                res, warm, p = solve_exterior(nlp, geometry, step, x, warm, exact=i == GROW_STEPS)
                x = res.coeffs
            return res, warm, p
        except BlockedError:
            continue
    return None


#: Obstacles cut by the free optimum whose sides are varied by _side_starts (2^k - 1 starts).
SIDE_OBSTACLES = 3


def _side_starts(nlp, geometry, spec, x):
    """Shapes that pass the obstacles cut by ``x`` (shape (count,)) on other sides, shape (k, count).

    For every obstacle that ``x`` comes within the margin of (at most :data:`SIDE_OBSTACLES`, the
    deepest first; an obstacle counts as the disc round it: a circle, or a polygon's vertices'
    centroid and farthest vertex), the side ``x`` passes on is the sign of its offset from the
    centre along the normal at the deepest point. For every other assignment of sides, the panel
    ends within reach of each obstacle are held by a half-plane beyond its far side (normal: the
    chosen side of that normal; offset: radius + margin past the centre) and the NLP is solved
    with those rows alone under the curvature bound relaxed 4x. The shapes it reaches are starts
    for the obstacle homotopy; they need not be clear of everything.
    """
    l, P, F = spec.length, nlp.panels, nlp.planes
    piece = ModalPiece(nlp.family, tuple(x), l)
    curve = Curve((piece,), origin=spec.start[0], heading=spec.start[1])
    s = np.linspace(0.0, l, 401)
    pts, th = curve.position(s), curve.theta(s)
    discs = [(geometry.circ_c[i], float(geometry.circ_r[i])) for i in range(geometry.circ_c.shape[0])]
    for own in np.unique(geometry.seg_own[geometry.seg_own < geometry.n_obstacles]):
        v = geometry.seg_a[geometry.seg_own == own]
        c = v.mean(axis=0)
        discs.append((c, float(np.max(np.hypot(*(v - c).T)))))
    cut = []
    for c, r in discs:
        d = np.hypot(*(pts - c).T) - r
        i = int(np.argmin(d))
        if d[i] < spec.margin:
            nrm = np.array([math.cos(th[i]), -math.sin(th[i])])
            side = 1.0 if float(np.dot(pts[i] - c, nrm)) >= 0 else -1.0
            cut.append((float(d[i]), s[i], c, r, nrm, side))
    cut = sorted(cut, key=lambda t: t[0])[:SIDE_OBSTACLES]
    if not cut:
        return []
    ends = np.arange(1, P + 1) * l / P
    out = []
    for k in range(1, 2 ** len(cut)):  # every assignment of sides but the one x has
        rows = nlp.unused_rows().reshape(P + nlp.exchange, F, -1)
        used = np.zeros(P, dtype=int)
        for j, (_, sj, c, r, nrm, side) in enumerate(cut):
            n = nrm * (side if not (k >> j) & 1 else -side)
            for q in np.flatnonzero(np.abs(ends - sj) <= 1.5 * (r + spec.margin)):
                if used[q] < F:
                    rows[q, used[q]] = (0.0, 0.0, 0.0, 0.0, 0.0, n[0], n[1], float(n @ c) + r + spec.margin)
                    used[q] += 1
        if not used.any():
            continue
        p = nlp.pack(l, rows=rows.reshape(-1, rows.shape[-1]), kmax=4.0 * spec.kmax, **_base_args(spec, x, nlp.family))
        res = nlp.solve(p, x, None, screen=False)
        if res.success:
            out.append(np.asarray(res.coeffs, dtype=float))
    return out


def solve_multistart_free(nlp, geometry, spec, candidates):
    """The lowest optimum over ``candidates`` with the obstacles and walls ignored (the curvature
    bound kept), shape (count,); raises BlockedError when no start converges."""
    free = replace(spec, margin=-1e6 * spec.length)
    best, err = None, None
    for x0 in candidates:
        try:
            res = solve_exterior(nlp, geometry, free, x0, exact=False)[0]
        except BlockedError as exc:
            err = err or exc
            continue
        if best is None or res.objective < best.objective:
            best = res
    if best is None:
        raise err
    return np.asarray(best.coeffs, dtype=float)

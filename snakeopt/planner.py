"""The tunneling planner: time stepping of the composite curvature (eqs 10, 26).

At insertion depth d (the tip's arc length past the first tunnel entrance, measured along the
tunnels and the connectors between them) the manipulator s in [0, L] is split into segments:

* ``base``: exterior, from the base frame to the first entrance, length L - d (eqs 11-12, 19-24);
* ``tunnel``: interior, the tunnel's curvature as a travelling wave kappa_T(s - s_entry) (eq 25);
* ``connector``: the tip is guided along the connector from one tunnel's exit to the next
  entrance (a travelling wave of the connector's modal curvature);
* ``between``: once the tip is in the next tunnel, the part between two tunnels is a two-ended
  exterior segment under eqs 11-12 (Figure 3);
* ``tip``: past the last tunnel, a free-ended exterior segment, pulled toward ``[goal]``;
* ``approach``: before the first frame, with a ``[start]`` shape, the whole arm is one exterior
  segment kept near a path of shapes from the start shape to the first frame (:mod:`snakeopt.approach`).

The connector between two tunnels is itself the optimum of the exterior NLP between the two
frames, with the length that minimizes the scale-free bending energy l * int kappa^2; so when the
tip enters the next tunnel the ``between`` segment starts exactly where the connector was and the
motion is continuous.
"""

from __future__ import annotations

import collections
import functools
import math
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from .approach import APPROACH_SUBSTEP, APPROACH_WEIGHT, REACH_RTOL, ShapeChecker, ShapePath, check_start, reversed_frames, shape_path
from .avoidance import BlockedError, ExteriorSpec, solve_exterior, solve_multistart, starts
from .clearance import Geometry
from .curve import ArcPiece, Curve, ModalPiece, clip_chain
from .errors import PlanningError, ProblemError
from .exterior import ExteriorNLP, coeff_scale
from .modes import mode_family
from .path import Leg, build_path, layout, path_end
from .solution import Frame, Segment, SegmentRate, Solution
from .certify import TOLERANCES, certify_frame, frame_motion
from .stepper import march
from .tunnel import Tunnel, circle_obstacle, polygon_obstacle

__all__ = ["Planner", "PlanarSteps", "solve", "Leg", "layout"]

#: Exterior NLPs by structure (family, free end, objective, solver, panels, bound, weight), built
#: once per process: building one costs far more than a solve. At most :data:`NLP_CACHE_SIZE` are
#: kept (each holds 20-60 MB of CasADi functions; a sweep over many structures evicts the oldest).
_NLP_CACHE = collections.OrderedDict()
NLP_CACHE_SIZE = 16


def cached_nlp(key, build):
    """The NLP kept under ``key`` in :data:`_NLP_CACHE`, or ``build()`` kept there (the least
    recently used dropped beyond :data:`NLP_CACHE_SIZE`); planar and spatial NLPs share it."""
    if key in _NLP_CACHE:
        _NLP_CACHE.move_to_end(key)
        return _NLP_CACHE[key]
    nlp = _NLP_CACHE[key] = build()
    while len(_NLP_CACHE) > NLP_CACHE_SIZE:
        _NLP_CACHE.popitem(last=False)
    return nlp


class Planner:
    """Plans a whole maneuver for a :class:`~snakeopt.problem.Problem`.

    Parameters
    ----------
    problem : Problem
    solver : {"ipopt", "sqpmethod"}, optional
        Overrides ``[exterior] solver``.
    samples : int
        Number of sampled arc lengths per frame (uniform in s).
    certify : bool
        Run the per-frame certification (exact geometry); off only for timing the bare plan.

    Notes
    -----
    Every exterior segment is posed to the NLP and its exchange loop in units of the manipulator
    length (``unit``; :attr:`unit_geometry` is the problem's geometry in those units), so the
    solver's and the exchange's tolerances (:data:`snakeopt.avoidance.CLEARANCE_TOL`, ...) are
    relative to it and a problem scaled by any factor is planned exactly like the original, scaled.
    :meth:`solve_segment` takes and returns coefficients in problem units; the warm-start states,
    the parameter vectors and the multipliers are in units of ``unit``; the rates each frame keeps
    (``Frame.rates``) are in problem units.
    """

    def __init__(self, problem, solver=None, samples=201, certify=True, predictor=True):
        self.problem = problem
        self.solver = solver or problem.exterior.solver
        self.samples = samples
        self.certify = certify
        self.predictor = predictor
        ext = problem.exterior
        self.family = mode_family(ext.modes, ext.count)
        # connectors and the segments between tunnels need a general family
        self.link_family = self.family if ext.modes not in ("paper", "paper-pair") else mode_family("fourier", 6)
        self.geometry = Geometry(problem)
        self.unit = float(problem.length)
        self.unit_geometry = self.geometry if self.unit == 1.0 else Geometry(_scaled(problem, 1.0 / self.unit))
        self.margin = problem.backbone_clearance
        self.kmax = problem.max_curvature
        self.legs = []
        self.build_times = {}
        #: the approach's path of shapes (:class:`snakeopt.approach.ShapePath`), set by :meth:`plan`
        self.route = None
        #: (``[start] joints``) the start curve's largest distance to the arm's joints
        self.start_fit_error = 0.0
        #: the approach's end against the first frame: largest coefficient difference (problem units)
        self.approach_gap = math.nan

    # -- NLPs ----------------------------------------------------------------------------------
    def nlp(self, role):
        """The NLP for a segment role, built on first use and kept (process-wide, per structure).

        ``approach`` is the base's family under the smooth objective of weight
        :data:`snakeopt.approach.APPROACH_WEIGHT` (its reference a shape on the approach's path)."""
        free = role == "tip"
        fam = self.family if role in ("base", "tip", "approach") else self.link_family
        ext = self.problem.exterior
        objective, weight = (ext.objective, ext.smooth_weight) if role != "approach" else ("smooth", APPROACH_WEIGHT)
        key = (fam, free, objective, self.solver, ext.samples, math.isfinite(self.kmax), weight)

        def build():
            t0 = time.perf_counter()
            nlp = ExteriorNLP(fam, free_end=free, objective=objective, solver=self.solver, panels=ext.samples,
                              kappa_bound=math.isfinite(self.kmax), smooth_weight=weight)
            self.build_times[f"{fam.name}{'/free' if free else ''}"] = time.perf_counter() - t0
            return nlp

        return cached_nlp(key, build)

    def solve_segment(self, role, length, start, end=None, x0=None, warm=None, prev=None, goal=None,
                      step=None, label=None, fallback=True, rescue=True, turn=None):
        """Solve one exterior segment with the clearance margin and curvature bound held everywhere.

        Without ``x0`` and ``warm`` (a cold start) every first shape of
        :func:`snakeopt.avoidance.starts` is tried and the best certified optimum kept; a warm
        start that fails falls back to the same (with ``rescue`` False, without the multistart's
        slow last resorts). Returns (ExteriorResult, ExteriorState, p).
        Raises BlockedError (a PlanningError) on failure.

        ``turn`` is the end heading's total turn from the start where it is not the wrapped
        difference of the headings. Lengths, frames, ``x0`` and ``prev`` are in problem units, and
        so are the result's coefficients and its ``active`` clearance and max_kappa; the segment is
        solved in units of the manipulator length (:attr:`unit`), and the result's objective and
        multipliers, the state and ``p`` are those of that NLP (the same numbers at unit 1).
        """
        nlp = self.nlp(role)
        L = self.unit
        f = coeff_scale(nlp.family, L)  # problem-unit coefficients = f * coefficients in units of L
        gvec = None
        if goal is not None:
            gh = goal.heading if goal.heading is not None else 0.0
            # the goal weights are relative to the manipulator length, as every other quantity here
            gvec = (goal.position[0] / L, goal.position[1] / L, goal.weight, gh,
                    goal.weight if goal.heading is not None else 0.0)
        unit = lambda fr: None if fr is None else (np.asarray(fr[0], dtype=float) / L, fr[1])
        spec = ExteriorSpec(length=length / L, start=unit(start), end=unit(end), margin=self.margin / L,
                            kmax=self.kmax * L, goal=gvec, prev=None if prev is None else np.asarray(prev, dtype=float) / f,
                            label=label or role, step=step, turn=turn)
        x0 = None if x0 is None else np.asarray(x0, dtype=float) / f
        if x0 is not None or warm is not None:
            try:
                out = solve_exterior(nlp, self.unit_geometry, spec, x0 if x0 is not None else warm.coeffs, warm,
                                     max_elastic=4 if fallback else 1)
                return _in_problem_units(out, f, L)
            except BlockedError:
                if not fallback:
                    raise
                # the branch followed so far is gone: start afresh
        near = None if warm is None else np.asarray(warm.coeffs, dtype=float)  # keep the motion continuous
        return _in_problem_units(solve_multistart(nlp, self.unit_geometry, spec, starts(nlp.family, spec), near=near,
                                                  rescue=rescue), f, L)

    def state_coeffs(self, role, state):
        """The coefficients of a warm-start state (kept in units of :attr:`unit`) in problem units."""
        return np.asarray(state.coeffs, dtype=float) * coeff_scale(self.nlp(role).family, self.unit)

    # -- the path of the tip -------------------------------------------------------------------
    def build_legs(self):
        """The tip's path (:func:`snakeopt.path.build_path`): tunnels and connectors in order, the
        connectors solved here, once; the path is checked against the schedule."""
        self.legs = list(build_path(self.problem, functools.partial(self.solve_segment, "between"), self.link_family))
        return self.legs

    def depths(self):
        """The insertion depth of every frame, shape (steps,): the schedule, run to the end of the
        tip's path where it says ``"end"`` (the legs are built first, once)."""
        if not self.legs:
            self.build_legs()
        return self.problem.schedule.depths(self.path_end)

    def resolved_problem(self):
        """The problem with its schedule's end resolved to a depth (what ``solution.json`` records)."""
        pb = self.problem
        return pb if pb.schedule.depth[1] is not None else replace(pb, schedule=pb.schedule.resolved(self.path_end))

    @property
    def path_end(self):
        """The path position where the last leg ends."""
        return path_end(self.legs)

    # -- one frame -----------------------------------------------------------------------------
    def layout(self, depth):
        """Segments at a depth (:func:`layout` of this problem's length and legs)."""
        return layout(self.problem.length, self.legs, depth)

    def plan(self, progress=None) -> Solution:
        """Solve every frame of the schedule; failures end the plan with ``success = False``.

        With ``[start]`` an approach phase comes first (:mod:`snakeopt.approach`), with
        ``[schedule] return`` the way back out last; ``progress(k, n)`` counts the frames of all phases.
        """
        pb = self.problem
        t_start = time.perf_counter()
        frames = []
        message = "all frames solved and certified"
        success = True
        try:
            depths = self.depths()  # the legs built first, unless built already
            jobs = [(float(d), "insert") for d in depths]
            state = {}
            ready = {}  # frames solved ahead of their turn (the approach's goal)
            ahead = 0  # the approach's path frames, which come first
            if pb.start is not None:
                jobs, ahead = self._prepare_approach(jobs, state, ready)
            total = len(jobs) * (2 if pb.schedule.returns else 1) - (1 if pb.schedule.returns else 0)
            prev_frame = None
            for k in range(ahead):
                frame = self._certified(k, self.approach_frame(k, jobs[k][0], state), prev_frame, state)
                frames.append(frame)
                prev_frame = frame
                if progress is not None:
                    progress(k, total)
            if ahead:
                self._check_reached(ahead - 1, state)
            # every frame from depth 0 on: the stepper of both dimensions (the approach's goal, solved
            # ahead, is the first state where there is one)
            steps = PlanarSteps(self, [phase for _, phase in jobs], state)
            first = (ready.pop(ahead), state) if ahead in ready else None
            for frame in march(steps, [d for d, _ in jobs[ahead:]], k0=ahead, first=first, previous=prev_frame):
                frames.append(frame)
                prev_frame = frame
                if progress is not None:
                    progress(frame.index, total)
            if pb.schedule.returns:
                for frame in reversed_frames(frames, len(frames)):
                    frame = self._certified(frame.index, frame, prev_frame, {})
                    frames.append(frame)
                    prev_frame = frame
                    if progress is not None:
                        progress(frame.index, total)
        except PlanningError as exc:
            success = False
            message = str(exc.args[0]) if exc.args else str(exc)
            if len(exc.args) > 1 and isinstance(exc.args[1], Frame):
                frames.append(exc.args[1])
        return Solution(problem=pb.name, success=success, message=message, frames=tuple(frames),
                        seconds=time.perf_counter() - t_start, solver=self.solver,
                        legs=tuple((l.kind, l.index, l.start, l.length) for l in self.legs),
                        length=pb.length, definition=self.resolved_problem() if self.legs else pb)

    def _certified(self, k, frame, prev_frame, state):
        """``frame`` certified (against ``prev_frame`` for the motion); a failing certificate ends the
        plan with the step's solves from ``state``."""
        if not self.certify:
            return frame
        frame = certify_frame(self, frame, prev_frame)
        if not frame.certificate.ok:
            raise PlanningError(_certificate_message(k, frame, state.get("solves", ())), frame)
        return frame

    # -- the approach phase --------------------------------------------------------------------
    def _prepare_approach(self, jobs, state, ready):
        """The approach's frames ahead of the schedule's (``jobs``: (depth, phase) in order): the
        start shape checked, the first frame at depth 0 solved (the approach's goal, kept in
        ``ready``), the path of shapes between them found; returns the jobs with the approach's in
        front and the number m of the path's frames (the goal's index; their depths are -R .. -R / m
        for a path of length R, all 0 where R is 0) (:mod:`snakeopt.approach`)."""
        pb = self.problem
        start, self.start_fit_error = check_start(self)  # ProblemError (exit 2) before any NLP
        d0 = jobs[0][0]
        # the first frame at depth 0 (the schedule's first, or the first of those that bring the tip
        # from the entrance to the schedule's start): solved as the plan without a start solves it
        try:
            goal_frame = self.frame(0, 0.0, state)
        except PlanningError as exc:
            raise PlanningError(f"the approach's goal, the first frame at depth 0: {exc.args[0] if exc.args else exc}") \
                from None
        if self.certify:
            goal_frame = certify_frame(self, goal_frame)
            if not goal_frame.certificate.ok:
                raise PlanningError("the approach's goal, the first frame at depth 0: "
                                    + _certificate_message(0, goal_frame, state.get("solves", ())), goal_frame)
        f = coeff_scale(self.family, self.unit)
        goal = np.asarray(goal_frame.segments[0].coeffs, dtype=float)
        checker = ShapeChecker(self)
        spacing = float(jobs[1][0] - jobs[0][0]) if len(jobs) > 1 else 0.01 * pb.length
        corners = shape_path(checker, start / f, goal / f)
        self.route = ShapePath(checker, corners)
        R = self.route.length
        m = pb.start.steps or int(min(max(math.ceil(R / spacing), 2), pb.schedule.steps))
        ahead = [(-R + R * j / m, "approach") for j in range(m)]
        if d0 > 0:
            k = int(min(max(math.ceil(d0 / spacing), 1), pb.schedule.steps))
            ahead += [(d0 * j / k, "approach") for j in range(k)]
        ready[m] = goal_frame
        state["approach"] = {"start": start, "goal": goal, "depth": None}
        return ahead + jobs, m

    def approach_frame(self, k, depth, state) -> Frame:
        """One frame of the approach's path (depth < 0): the whole arm from the base to the tip pose
        of the path's reference shape at ``depth``, kept near that shape (the start shape itself at
        the path's start, not solved)."""
        pb = self.problem
        L = pb.length
        t0 = time.perf_counter()
        info = state["approach"]
        active = ()
        iters = 0
        state["solves"] = solves = []
        if info["depth"] is None:  # the start shape
            nlp = self.nlp("approach")
            f = coeff_scale(nlp.family, self.unit)
            unit_p = nlp.pack(L / self.unit)
            # the end pose of the path's shape moves with the path (the start frame is the path's start)
            dtarget = nlp.end_jacobians(self.route.reference(depth), unit_p, 0.0)[0] @ self.route.reference_rate(depth)
            coeffs = np.asarray(info["start"], dtype=float)
            Ja, _ = nlp.end_jacobians(coeffs / f, unit_p, 0.0)
            # the start shape is no optimum: its rate is the frames' own (velocity.exterior_rates)
            rate = SegmentRate(0, "approach", None, 0.0, 0.0, Ja / f, -dtarget)
            info.update(warm=None, depth=depth, rate=None, coeffs=coeffs)
        else:
            res = self._approach_solve(k, depth, info)
            coeffs = res.coeffs
            iters = res.iterations
            rate = SegmentRate(0, "approach", np.asarray(info["rate"], dtype=float), 0.0, 0.0)
            active = (dict({"segment": 0, "role": "approach"}, **res.active),)
            solves.append(f"approach {self.solver} status {res.status}, residual {res.residual:.3g}")
        segs = (Segment("exterior", "approach", 0.0, L, -1, tuple(float(c) for c in coeffs)),)
        curve = Curve((ModalPiece(self.family, tuple(coeffs), L),), origin=pb.base_position, heading=pb.base_heading)
        s = np.linspace(0.0, L, self.samples)
        xy = curve.position(s)
        return Frame(index=k, depth=depth, segments=segs, s=s / L, x1=xy[:, 0], x2=xy[:, 1], theta=curve.theta(s),
                     kappa=curve.kappa(s), curve=curve, seconds=time.perf_counter() - t0, iterations=iters,
                     rates=(rate,), active=active, phase="approach")

    def _approach_solve(self, k, depth, info, prev=None, label=None, fallback=True):
        """The approach's NLP at ``depth`` from the last solved one in ``info`` (updated): through
        intermediate solves where the path between them is longer than
        :data:`snakeopt.approach.APPROACH_SUBSTEP` (a coarse schedule keeps a fine continuation).
        ``prev`` (problem units) replaces the path's reference at ``depth`` itself."""
        pb = self.problem
        L = pb.length
        nlp = self.nlp("approach")
        f = coeff_scale(nlp.family, self.unit)
        base = (pb.base_position, pb.base_heading)
        unit_p = nlp.pack(L / self.unit)
        n = max(1, int(math.ceil((depth - info["depth"]) / (APPROACH_SUBSTEP * self.unit))))
        for d in np.linspace(info["depth"], depth, n + 1)[1:]:  # the last one is ``depth`` itself
            d = float(d)
            ref = self.route.reference(d)
            tip, heading, turn = self.route.pose(d)
            if d == 0.0:  # the path's end: the entrance itself
                tip, heading = pb.tunnels[0].entrance, pb.tunnels[0].heading
            dprev = self.route.reference_rate(d)
            dtarget = nlp.end_jacobians(ref, unit_p, 0.0)[0] @ dprev  # the reference's end pose, moving
            x0 = info["coeffs"] if info["rate"] is None else info["coeffs"] + info["rate"] * (d - info["depth"])
            res, st, p = self.solve_segment(
                "approach", L, base, (tip, heading), x0=x0 if info["warm"] is None else None, warm=info["warm"],
                prev=prev if prev is not None and d == depth else ref * f, step=k, turn=turn, fallback=fallback,
                label=label or f"approach ({-d:.4g} of its path ahead, the tip at {np.round(tip, 4).tolist()})")
            da = nlp.sensitivity(st.coeffs, res.multipliers, p, 0.0, dtarget=dtarget, dprev=dprev) * f
            info.update(warm=st, depth=d, rate=da, coeffs=res.coeffs)
        return res

    def _check_reached(self, k, state):
        """After the approach's last path frame: its NLP at the path's end (depth 0, the reference
        the first frame itself), solved from there, must give the first frame (its coefficients
        within :data:`snakeopt.approach.REACH_RTOL`); else the approach ends elsewhere."""
        info = dict(state["approach"])
        res = self._approach_solve(k + 1, 0.0, info, prev=info["goal"], label="approach (at the first entrance)",
                                   fallback=False)
        gap = float(np.max(np.abs(res.coeffs - info["goal"])))
        self.approach_gap = gap
        if not gap <= REACH_RTOL * max(1.0, float(np.max(np.abs(info["goal"])))):
            raise PlanningError(f"step {k + 1}: the approach reaches the first entrance in another shape than the "
                                f"first frame (coefficients {gap:.3g} apart, status {res.status}, residual "
                                f"{res.residual:.3g}); try more approach frames ([start] steps) or another start shape")

    def frame(self, k, depth, state) -> Frame:
        """Solve and compose the frame at one depth. ``state`` carries warm starts between steps."""
        pb = self.problem
        t0 = time.perf_counter()
        pieces, segs, rates, active, solves = [], [], [], [], []
        iters = 0
        state["solves"] = solves  # read by plan() for the message when the certificate fails
        for role, kind, s0, s1, leg in self.layout(depth):
            length = s1 - s0
            coeffs = ()
            res = None
            if role == "base":
                res, p, rate = self._base(k, depth, length, state)
                rates.append(self._rate("base", len(pieces), res, p, -1.0, 0.0, rate))
                pieces.append(ModalPiece(self.family, tuple(res.coeffs), length))
            elif role == "tunnel":
                pieces += [ArcPiece(l, k) for l, k in clip_chain([(p.length, p.curvature) for p in leg.pieces],
                                                                 0.0, length)]
            elif role == "connector":
                c = leg.pieces[0]
                pieces.append(ModalPiece(c.family, c.coeffs, c.span, 0.0, length))
            elif role == "between":
                key = ("between", leg.index)
                warm = state.get(key)
                res, st, p = self.solve_segment("between", leg.length, leg.entry, leg.exit,
                                                x0=np.array(leg.pieces[0].coeffs) if warm is None else None,
                                                warm=warm, step=k,
                                                label=f"between tunnels {leg.index} and {leg.index + 1}")
                state[key] = st
                rates.append(self._rate("between", len(pieces), res, p, 0.0, -1.0))
                pieces.append(ModalPiece(self.link_family, tuple(res.coeffs), leg.length))
            elif role == "tip":
                start = self.legs[-1].exit
                warm = state.get("tip")
                res, st, p = self.solve_segment("tip", length, start, None, warm=warm,
                                                prev=self.state_coeffs("tip", warm) if warm is not None else None,
                                                goal=pb.goal, step=k, label="tip (free end)")
                state["tip"] = st
                rates.append(self._rate("tip", len(pieces), res, p, 1.0, -1.0))
                pieces.append(ModalPiece(self.family, tuple(res.coeffs), length))
            if res is not None:
                coeffs = res.coeffs
                iters += res.iterations
                seg_active = dict({"segment": len(segs), "role": role}, **res.active)
                if "contacts" in seg_active:  # arc lengths along the whole backbone
                    seg_active["contacts"] = tuple(s0 + u for u in seg_active["contacts"])
                active.append(seg_active)
                solves.append(f"{role} {self.solver} status {res.status}, residual {res.residual:.3g}")
            segs.append(Segment(kind, role, s0, s1, -1 if leg is None else leg.index, tuple(float(c) for c in coeffs)))
        curve = Curve(tuple(pieces), origin=pb.base_position, heading=pb.base_heading)
        s = np.linspace(0.0, pb.length, self.samples)
        xy = curve.position(s)
        return Frame(index=k, depth=depth, segments=tuple(segs), s=s / pb.length, x1=xy[:, 0], x2=xy[:, 1],
                     theta=curve.theta(s), kappa=curve.kappa(s), curve=curve, seconds=time.perf_counter() - t0,
                     iterations=iters, rates=tuple(rates), active=tuple(active))

    def _rate(self, role, piece, res, p, dl, ds0, rate=None) -> SegmentRate:
        """The rates of a segment just solved (eqs 13-16), in problem units.

        ``res`` is the solve in problem units, ``p`` its NLP's parameters (units of :attr:`unit`);
        ``dl`` and ``ds0`` are dl/dd and ds_start/dd. For the bending objective (and every between
        segment, whose ends and length are fixed) da/dd is the KKT sensitivity of the optimum, or
        ``rate`` where the caller has it already; for the smooth objective the shape depends on the
        previous step too, and the end constraints' Jacobians are kept for
        :func:`snakeopt.velocity.exterior_rates` to project the frames' own coefficient rate.
        """
        nlp = self.nlp(role)
        f = coeff_scale(nlp.family, self.unit)
        a = np.asarray(res.coeffs, dtype=float) / f
        if role == "between":  # fixed ends and length: the optimum does not move (the sensitivity is 0)
            return SegmentRate(piece, role, np.zeros(a.size), dl, ds0)
        if self.problem.exterior.objective == "bending":
            if rate is None:
                rate = nlp.sensitivity(a, res.multipliers, p, dl / self.unit) * f
            return SegmentRate(piece, role, np.asarray(rate, dtype=float), dl, ds0)
        if not nlp.n_eq:
            return SegmentRate(piece, role, None, dl, ds0)
        Ja, Jp = nlp.end_jacobians(a, p, dl / self.unit)
        rows = slice(2, 3) if nlp.family.name == "paper" else slice(0, 3)  # the rows of eqs 11-12 imposed
        return SegmentRate(piece, role, None, dl, ds0, Ja[rows] / f, Jp[rows])

    def _base(self, k, depth, length, state):
        pb = self.problem
        t = pb.tunnels[0]
        start = (pb.base_position, pb.base_heading)
        end = (t.entrance, t.heading)
        prev = state.get("base")
        h = float(np.hypot(*(t.entrance - pb.base_position)))
        if length <= h:
            if self.family.name == "paper":
                raise PlanningError(f"step {k}: base segment: s1 = {length:.6g} <= h = {h:.6g}, so J0^-1(h/s1) of "
                                    f"eq 23 has no solution; the entrance is out of reach (residual {h - length:.3g})")
            raise PlanningError(f"step {k}: base segment: length {length:.6g} is not longer than the distance "
                                f"{h:.6g} to the first entrance, which is out of reach (residual {h - length:.3g})")
        x0, warm, a_prev = None, None, None
        if prev is not None:
            warm, d_prev, rate = prev
            x0 = a_prev = self.state_coeffs("base", warm)
            if self.predictor and rate is not None:
                x0 = x0 + rate * (depth - d_prev)
        res, st, p = self.solve_segment("base", length, start, end, x0=x0, warm=warm, prev=a_prev, step=k,
                                        label="base (exterior 1)")
        rate = None
        if pb.exterior.objective == "bending":
            # the optimum is a function of depth alone: its rate is the KKT sensitivity (l = L - d),
            # of the NLP in units of the manipulator length (dl/dd = -1 / unit there)
            nlp = self.nlp("base")
            rate = nlp.sensitivity(st.coeffs, res.multipliers, p, -1.0 / self.unit) * coeff_scale(nlp.family, self.unit)
        elif prev is not None and depth != prev[1]:
            rate = (res.coeffs - a_prev) / (depth - prev[1])
        state["base"] = (st, depth, rate)
        return res, p, rate


class PlanarSteps:
    """The planar step model of :func:`snakeopt.stepper.march` (what :meth:`Planner.plan` steps from
    depth 0 on).

    A state is (frame, warm starts): the warm starts are the dict :meth:`Planner.frame` reads and
    updates, copied for every solve so that the jump screen's middle depths leave the frames and
    their warm starts untouched. A planar warm solve that fails falls back to the multistart itself
    (:meth:`Planner.solve_segment`), so a failed step is not halved (``halve`` False), and a solve's
    message names its step already (the screen's is prefixed with the step and depth).

    Parameters
    ----------
    planner : Planner
    phases : list of str
        The phase of every step index ("approach", "insert").
    start : dict
        The warm starts the first depth is solved from cold (the approach's, or empty).
    """

    motion_tol = TOLERANCES["motion"]
    halve = False

    def __init__(self, planner, phases, start):
        self.planner, self.phases, self.start = planner, phases, start

    def cold(self, k, d):
        warm = dict(self.start)
        return self.planner.frame(k, d, warm), warm

    def warm(self, k, d0, state, d1):
        warm = dict(state[1])
        return self.planner.frame(k, d1, warm), warm

    def rate(self, a, da, b, db):
        return frame_motion(a[0], b[0])

    def accept(self, before, d0, state, d1):
        pass  # the warm starts carry the predictor's rates (Planner._base)

    def frame(self, k, d, state, seconds):
        return replace(state[0], index=k, phase=self.phases[k])

    def certified(self, k, frame, previous, state):
        return self.planner._certified(k, frame, previous, state[1])  # its solves: the failure's message

    def failed(self, k, d, exc, stage):
        if stage == "solve":
            return exc
        return PlanningError(f"step {k} (depth {d:.6g}): {exc.args[0] if exc.args else exc}")


def _in_problem_units(out, f, L):
    """(result, state, p) of a segment solved in units of L, with the result's coefficients (times
    ``f``) and its reported clearance and curvature in problem units."""
    res, st, p = out
    active = dict(res.active)
    if "clearance" in active:
        active["clearance"] = active["clearance"] * L
    if "max_kappa" in active:
        active["max_kappa"] = active["max_kappa"] / L
    if "contacts" in active:
        active["contacts"] = tuple(u * L for u in active["contacts"])
    return replace(res, coeffs=np.asarray(res.coeffs, dtype=float) * f, active=active), st, p


def _scaled(problem, c):
    """The obstacles and tunnels of ``problem`` with every length times ``c`` (for :class:`Geometry`)."""
    obs = tuple(circle_obstacle(ob.center * c, ob.radius * c) if ob.kind == "circle"
                else polygon_obstacle(np.asarray(ob.vertices, dtype=float) * c) for ob in problem.obstacles)
    tunnels = tuple(Tunnel(t.entrance * c, t.heading, t.width * c, tuple((l * c, k / c) for l, k in t.pieces))
                    for t in problem.tunnels)
    return SimpleNamespace(obstacles=obs, tunnels=tunnels)


def _certificate_message(k, frame, solves):
    """One line for a frame whose solves converged but whose certificate fails: the step, the
    violations with their segments, each exterior solve's status and residual, and what would help."""
    v = frame.certificate.violations
    hints = []
    text = " ".join(v)
    if "kappa" in text:
        hints.append("more modes ([exterior] count) or a larger max_curvature")
    if "clearance" in text:
        hints.append("a smaller [exterior] clearance or manipulator.radius, or a wider gap between the obstacles")
    if "residual" in text or "c1_jump" in text:
        hints.append("more modes ([exterior] count) or an entrance nearer the base")
    if "crosses itself" in text or "deviation" in text or "motion" in text:
        hints.append("more steps ([schedule] steps) or more modes")
    solved = f" (solves: {'; '.join(solves)})" if solves else ""
    return (f"step {k}: certification failed: {'; '.join(v)}{solved}; "
            f"try {' or '.join(dict.fromkeys(hints)) or 'more modes'}")


def solve(problem, solver=None, samples=201, certify=True, progress=None) -> Solution:
    """Plan and certify a whole tunneling maneuver (eqs 10-12, 26).

    Parameters
    ----------
    problem : Problem
        From :func:`~snakeopt.problem.load_problem`.
    solver : {"ipopt", "sqpmethod"}, optional
        Overrides the problem's ``[exterior] solver``.
    samples : int
        Sampled arc lengths per frame.
    certify : bool
        Certify every frame (see :func:`~snakeopt.certify.certify_frame`).
    progress : callable(k, n), optional
        Called after every frame.

    Returns
    -------
    Solution
        ``success`` is False, with the frames solved so far and a message naming the step, the
        segment, the solver status and the residual, when a step fails.

    Raises
    ------
    ProblemError
        ``problem`` breaks a rule of the problem files (it is checked again here: a Problem changed
        with ``dataclasses.replace`` may hold a NaN bound, no steps or a negative length), or
        ``solver`` / ``samples`` are not allowed.
    """
    from .problem import Problem, validate_problem

    if not isinstance(problem, Problem):
        raise ProblemError(f"solve: expected a Problem (from load_problem), found {type(problem).__name__}")
    validate_problem(problem)
    if solver not in (None, "ipopt", "sqpmethod"):
        raise ProblemError(f"solve: solver: expected 'ipopt' or 'sqpmethod', found {solver!r}")
    if isinstance(samples, bool) or not isinstance(samples, int) or not 2 <= samples <= 100_000:
        raise ProblemError(f"solve: samples: expected an integer in [2, 100000], found {samples!r}")
    return Planner(problem, solver=solver, samples=samples, certify=certify).plan(progress=progress)

"""Spatial insertion through tunnels: the segments of eq 10 in space, stepped in depth.

At insertion depth d (the tip's arc length past the first entrance, along the tunnels and the
connectors between them: the tip's path, :func:`spatial_path`) the backbone s in [0, L] is split
as in the plane (:func:`snakeopt.path.layout`, the planar planner's own function):

* ``base``: exterior, from the base frame to the first entrance, length L - d (the spatial eqs
  11-12 of :mod:`snakeopt.exterior3`: end position and tangent, roll free);
* ``tunnel``: interior, the tunnel's curvature as a travelling wave turned by the roll psi the
  backbone arrives with (R = R_tunnel(0) Rz(psi); :meth:`snakeopt.tunnel3.SpatialTunnel.body_kappa`);
* ``connector``: while the tip is between two tunnels, the travelling wave of the connector built
  between them, turned by the roll of the tunnel before it;
* ``between``: once the tip is in the next tunnel, the two-ended exterior segment from the arm's
  exit frame to the next entrance (its end roll sets that tunnel's psi), first solved warm from the
  turned connector, which is its optimum (the NLP is invariant under a roll of its start frame);
* ``tip``: past the last exit, a free-ended exterior segment (:class:`snakeopt.exterior3.
  SpatialExteriorNLP` with ``free_end``) from the exit frame, its objective the bending energy plus
  the goal's penalty (goal_weight / L^3) |x(L) - goal|^2, the planar tip's objective over L; warm
  from the previous step's tip and straight where it first appears.

Each segment is solved after the ones before it (it starts from the frame they arrive with). The
first step tries the planar planner's cold starts for the base and keeps the lowest bending energy;
each later step starts IPOPT from the previous step's coefficients; every frame is certified
(:func:`snakeopt.certify.certify3`, kept here under its old name too). The connector is built once, before the steps, as the two-ended optimum between
the two tunnels with the length minimizing l * int |kappa|^2 (:func:`snakeopt.path.connector_length`,
the planar planner's search), so the motion is continuous where the tip enters the next tunnel.

The steps are the planar planner's own loop (:func:`snakeopt.stepper.march`: the cold first
depth, the warm steps halved where they fail, the jump screen, the certificate against the frame
before); what is spatial is its step model, :class:`SpatialSteps`. The path layout
(:func:`snakeopt.path.layout`), the connector search (:func:`snakeopt.path.connector_length`) and
the NLP cache are the planar planner's too.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .certify import motion_rate, certify3, tube_wall_distance
from .curve3 import HelixPiece, ModalPiece3, SpatialCurve, planar_frame, rotation_about_tangent
from .errors import PlanningError, ProblemError
from .exterior import initial_guess
from .exterior3 import SpatialExteriorNLP, solve_exterior3
from .modes import mode_family
from .path import Leg, connector_length, layout, path_end, tunnel_leg
from .obstacle3 import Cylinder, Prism
from .planner import cached_nlp
from .problem3 import SpatialProblem, schedule_rules
from .solution3 import CLEARANCE_TOL3, MIN_SPAN, MOTION_TOL, RESIDUAL_TOL, Certificate3, SpatialFrame, SpatialSolution
from .stepper import march
from .tunnel3 import SpatialTunnel, arc, line

__all__ = ["SpatialProblem", "SpatialFrame", "Certificate3", "SpatialSolution", "SpatialSteps", "plan3", "solve_spatial", "certify3",
           "embed_problem", "spatial_nlp", "spatial_path", "frame_depths", "tube_wall_distance", "RESIDUAL_TOL", "CLEARANCE_TOL3"]


def _roll(R_end, R_tunnel):
    """The roll psi with R_end = R_tunnel Rz(psi) (the tangents agree)."""
    M = R_tunnel.T @ R_end
    return math.atan2(M[1, 0], M[0, 0])


def _interior_pieces(tunnel, depth, roll):
    """The tunnel's pieces over [0, depth], bending directions turned by -roll (body curvature)."""
    out, b = [], tunnel.breaks
    for j, p in enumerate(tunnel.pieces):
        lo, hi = b[j], min(depth, b[j + 1])
        if hi > lo:
            out.append(HelixPiece(hi - lo, p.curvature, p.torsion, p.direction - roll))
    return out


def _first_guesses(problem, length, periods=(1, 2, 3), start=None, target=None):
    """Buckled first guesses (:func:`snakeopt.exterior.initial_guess`, both branches of eq 8 for
    each number of periods, as the planar planner's cold starts) in the plane that holds the base
    tangent and the entrance (or, given ``start`` = (R0, x0) and ``target`` = (point, direction),
    the start frame's tangent and that target: a connector's): the base frame turned about its tangent by psi so that the entrance
    has no n1' component, each planar guess bending in (n2', t) as kappa1' (toward -n2'), then
    turned back, kappa = Rz(psi) (kappa1', 0). A planar problem has psi = 0. Where the entrance is
    on the base tangent's line every plane through it holds it: the guesses bend in the base's
    (n2, t) plane and, unless the problem is planar, also in its (n1, t) plane (a planar maze's walls
    are then left by its loops, out of their plane). Shape (k, 2 count)."""
    R0, x0 = (problem.base_frame, problem.base_point) if start is None else start
    point, direction = (problem.tunnel.entrance, problem.tunnel.direction) if target is None else target
    d = R0.T @ (point - x0)
    tT = R0.T @ direction
    on_axis = math.hypot(d[0], d[1]) < 1e-12
    psis = [0.0] if problem.planar else [0.0, math.pi / 2] if on_axis else [math.atan2(-d[0], d[1])]
    out = []
    for psi in psis:
        c, s = math.cos(psi), math.sin(psi)
        dp = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
        tp = np.array([c * tT[0] + s * tT[1], -s * tT[0] + c * tT[1], tT[2]])
        target = (math.atan2(-tp[1], tp[2]), -dp[1], dp[2])
        for k in periods:
            for branch in (+1, -1):
                a = initial_guess(problem.family, length, target, branch, periods=k)
                z = np.concatenate([c * a, s * a])
                if not any(np.allclose(z, y, rtol=0, atol=1e-12) for y in out):
                    out.append(z)
    return np.array(out)


def _energy(family, length, z):
    n = family.count
    M = family.energy_matrix(length)
    return float(z[:n] @ M @ z[:n] + z[n:] @ M @ z[n:])


def solve_spatial(problem: SpatialProblem, nlp: SpatialExteriorNLP | None = None, progress=None,
                  note=None) -> SpatialSolution:
    """Plan and certify every frame (:func:`plan3`) as a :class:`SpatialSolution` (what
    ``snakeopt solve`` writes as solution.json), after the path (:func:`spatial_path`; ``note(message)``
    is called before each connector is built).

    Raises
    ------
    PlanningError
        As :func:`plan3`, or no connector is found (:func:`spatial_path`).
    ProblemError
        As :func:`plan3`.
    """
    t0 = time.perf_counter()
    legs = spatial_path(problem, nlp, progress=note)
    frames = plan3(problem, nlp, certify=True, progress=progress, legs=legs)
    path = tuple((g.kind, g.index, g.start, g.length) for g in legs) if len(legs) > 1 else ()
    return SpatialSolution(problem.name, frames, problem.length, problem.margin, problem.max_curvature, True,
                           f"{len(frames)} frames planned and certified", time.perf_counter() - t0, path)


def plan3(problem: SpatialProblem, nlp: SpatialExteriorNLP | None = None, certify=True, progress=None, legs=None,
          predictor=True):
    """Plan the insertion: one certified :class:`SpatialFrame` per depth.

    ``progress(k, n)``, when given, is called after frame k of n. ``nlp`` is the two-ended exterior
    segments' (the base's, the connectors' and the between segments'); the free tip's is
    :func:`spatial_nlp` ``(family, free_end=True)``. ``legs`` is the tip's path
    (:func:`spatial_path`, built here when not given). The depths are :func:`frame_depths`.

    The steps are :func:`snakeopt.stepper.march` of :class:`SpatialSteps`: a warm step that fails is
    halved (:func:`snakeopt.continuation.continue_in_depth`); a step whose motion stands out from
    the step before's is screened for a jump (:func:`snakeopt.continuation.screen_jump`). A warm start begins at the previous step's
    exchange points (its contacts), without the equality-only screen where contacts bound; with
    ``predictor`` it also moves along each segment's secant over the last accepted step (its
    coefficients, deferred correction and exchange points per unit depth, :func:`_trends`): the
    same optimum in fewer IPOPT iterations.

    Raises
    ------
    PlanningError
        An exterior solve fails (the message names the step, depth and segment), the shape jumps
        (a snap: the message names the two depths) or a frame fails its certificate.
    ProblemError
        The schedule does not fit the path: a goal with a last depth not past the path's end, or a
        schedule to ``"end"`` that starts past it or leaves too short a base segment.
    """
    nlp = nlp or spatial_nlp(problem.family)
    legs = spatial_path(problem, nlp) if legs is None else tuple(legs)
    end = path_end(legs)
    problem = _resolved(problem, end)
    if problem.goal is not None and not problem.depth[1] > end:
        raise ProblemError(f"a goal pulls the free tip past the last exit: expected schedule.depth[1] above the "
                           f"path's length {end:.6g} (the tunnels and the connectors between them), found "
                           f"{problem.depth[1]:g}", key="goal")
    depths = frame_depths(problem, legs)
    frames = []
    for frame in march(SpatialSteps(problem, nlp, legs, certify=certify, predictor=predictor), depths):
        frames.append(frame)
        if progress is not None:
            progress(len(frames), len(depths))
    return tuple(frames)


class SpatialSteps:
    """The spatial step model of :func:`snakeopt.stepper.march` (what :func:`plan3` steps).

    A state is (base result, {between index: result}, tip result or None, {between index or "tip":
    the frame R it starts from}), each a :class:`snakeopt.exterior3.SpatialExteriorResult`. A
    warm step that fails is halved (``halve``); a warm step whose motion exceeds
    :data:`snakeopt.solution3.MOTION_TOL` is refused like a failed one (another branch). With
    ``predictor`` a warm start moves along each segment's secant over the last accepted step
    (:func:`_trends`, set by :meth:`accept`).

    Parameters
    ----------
    problem : SpatialProblem
        Its schedule resolved (:func:`_resolved`).
    nlp : SpatialExteriorNLP
        The two-ended segments' NLP.
    legs : tuple of Leg
        The tip's path (:func:`spatial_path`).
    certify : bool
        Certify every frame (:func:`certify3`).
    predictor : bool
    """

    motion_tol = MOTION_TOL
    halve = True

    def __init__(self, problem, nlp, legs, certify=True, predictor=True):
        self.problem, self.nlp, self.legs = problem, nlp, tuple(legs)
        self.end = path_end(self.legs)
        self.certify, self.predictor = certify, predictor
        #: each segment's secant rates over the last accepted step (:func:`_trends`)
        self.trends = {}
        self._shapes = {}  # the curves of the last few (state, depth): the screen and the frames share them

    # -- the solves ----------------------------------------------------------------------------
    def _base(self, d, z0, lam0=None, offset=None, tau0=None, screen=True, fallback=True):
        pb, t = self.problem, self.problem.tunnels[0]
        try:
            return solve_exterior3(self.nlp, pb.obstacles, pb.length - d, pb.base_frame, pb.base_point,
                                   t.entrance, t.direction, z0, margin=pb.margin, kmax=pb.max_curvature,
                                   planar=pb.planar, lam0=lam0, offset=offset, tau0=tau0, screen=screen,
                                   fallback=fallback)
        except PlanningError as exc:
            raise PlanningError(f"segment base: {exc}") from None

    def _segment(self, role, leg, R, x, d, warm, first, turn=0.0, trend=None, step=0.0):
        # a between segment or the free tip from the frame (R, x) the backbone arrives with; warm
        # from the previous step's (its coefficients turned by the roll ``turn`` its start frame
        # made since, moved along the predictor's ``trend`` by ``step``), else from ``first`` (a
        # between: the connector it replaces, turned by the roll; the tip: straight)
        pb = self.problem
        z0, lam0, offset, tau0, screen = first, None, None, None, True
        if warm is not None:
            z0 = _coeffs(warm) if abs(turn) <= 1e-15 else _turn(_coeffs(warm), turn)
            z0, offset, tau0 = _warm_start(warm, z0, trend, step)
            lam0, screen = warm.multipliers, not warm.active  # no equality-only screen where contacts bound
        try:
            if role == "tip":
                L = pb.length
                goal, wt = (pb.goal, pb.goal_weight / L**3) if pb.goal is not None else (x, 0.0)
                return solve_exterior3(spatial_nlp(pb.family, free_end=True), pb.obstacles, d - self.end, R, x,
                                       goal, R[:, 2], z0, margin=pb.margin, kmax=pb.max_curvature,
                                       planar=pb.planar, lam0=lam0, goal_weight=wt, tau0=tau0, screen=screen)
            t = pb.tunnels[leg.index + 1]
            return solve_exterior3(self.nlp, pb.obstacles, leg.length, R, x, t.entrance, t.direction, z0,
                                   margin=pb.margin, kmax=pb.max_curvature, planar=pb.planar,
                                   lam0=lam0, offset=offset, tau0=tau0, screen=screen)
        except PlanningError as exc:
            name = "tip (free end)" if role == "tip" else f"between {leg.index}"
            raise PlanningError(f"segment {name}: {exc}") from None

    def _advance(self, d, base, previous=None, step=0.0):
        # the state of a depth from its base result: every later segment solved from the frame the
        # backbone arrives with (the base's roll sets the first), ``step`` past ``previous``'s depth
        before = ({}, None, {}) if previous is None else previous[1:]
        solved, starts = {}, {}

        def segment(role, leg, R, x, first):
            key = "tip" if role == "tip" else leg.index
            warm = before[1] if role == "tip" else before[0].get(leg.index)
            turn = 0.0 if warm is None else _roll(R, before[2][key])  # R = R_before Rz(turn)
            solved[key] = self._segment(role, leg, R, x, d, warm, first, turn, self.trends.get(key), step)
            starts[key] = R
            return _coeffs(solved[key])

        built = _assemble(self.problem, self.legs, d, _coeffs(base), segment)
        state = base, {k: v for k, v in solved.items() if k != "tip"}, solved.get("tip"), starts
        self._keep(state, d, built)  # the curve the solves were assembled into: the frame's and the screen's
        return state

    # -- the curves of states ------------------------------------------------------------------
    @staticmethod
    def _key(state, d):
        return (float(d), _coeffs(state[0]).tobytes(), tuple((k, _coeffs(v).tobytes()) for k, v in state[1].items()),
                None if state[2] is None else _coeffs(state[2]).tobytes())

    def _keep(self, state, d, built):
        if len(self._shapes) >= 4:
            self._shapes.pop(next(iter(self._shapes)))
        self._shapes[self._key(state, d)] = built

    def shape(self, state, d):
        """(curve, the rolls at the entrances reached) of a state at depth d (:func:`_assemble`)."""
        key = self._key(state, d)
        if key not in self._shapes:
            self._keep(state, d, _assemble(self.problem, self.legs, d, _coeffs(state[0]), _stored(state)))
        return self._shapes[key]

    # -- the step model ------------------------------------------------------------------------
    def cold(self, k, d):
        """Every first guess of the base (:func:`_first_guesses`), the lowest bending energy kept (the
        first guess's of those within :data:`ENERGY_TIE` of it: mirror images of one optimum).

        The guesses are solved without IPOPT's second try first (a guess that leads into an
        infeasible region takes 1-3 s to be told so, twice with the second try); only where none of
        them is solved so are they all tried again with it. So where some guess is solved without
        it, a guess that needs the second try is not among those compared: the kept optimum is the
        lowest of the first pass's."""
        pb, l = self.problem, self.problem.length - d
        found, last = [], None
        for fallback in (False, True):
            for z0 in _first_guesses(pb, l):
                try:
                    found.append(self._base(d, z0, fallback=fallback))
                except PlanningError as exc:
                    last = exc
            if found:
                break
        if not found:
            raise last
        return self._advance(d, _lowest(found, [_energy(pb.family, l, _coeffs(r)) for r in found]))

    def warm(self, k, d0, state0, d1):
        """Depth d1 warm from ``state0`` at d0 (the predictor's secant, the previous exchange points
        and multipliers); a step that lands on another branch (a jump of the shape) is refused like
        a failed one, so that the continuation halves it (129 samples: a screen; the certificate's
        1025 decide)."""
        base0 = state0[0]
        z0, offset, tau0 = _warm_start(base0, _coeffs(base0), self.trends.get("base"), d1 - d0)
        base = self._base(d1, z0, base0.multipliers, offset, tau0, screen=not base0.active)
        state = self._advance(d1, base, state0, d1 - d0)
        moved = self.rate(state0, d0, state, d1)
        if not moved <= MOTION_TOL:
            raise PlanningError(f"exterior segment: the solution moved {moved:.4g} per unit depth from depth {d0:.6g} "
                                f"(> {MOTION_TOL:g}): another branch")
        return state

    def rate(self, state_a, da, state_b, db):
        """The largest motion per unit depth between two states' backbones (129 samples)."""
        return motion_rate(self.shape(state_b, db)[0], self.shape(state_a, da)[0], db - da, samples=129)

    def accept(self, before, d0, state, d1):
        """The predictor's trends from the accepted step (none over a repeated depth)."""
        self.trends = _trends(state, before, d1 - d0) if self.predictor and d1 != d0 else {}

    def frame(self, k, d, state, seconds):
        """The :class:`SpatialFrame` of a state."""
        res, betweens, tip, _ = state
        curve, rolls = self.shape(state, d)
        parts = (res, *betweens.values(), *(() if tip is None else (tip,)))
        order = sorted(betweens)
        return SpatialFrame(float(d), res.coeffs1, res.coeffs2,
                            rolls[0] if rolls else _base_roll(self.problem, curve, d),
                            curve, sum(r.iterations for r in parts), sum(r.active for r in parts), seconds,
                            settled=all(r.settled for r in parts),
                            tip_coeffs1=None if tip is None else tip.coeffs1,
                            tip_coeffs2=None if tip is None else tip.coeffs2,
                            between_coeffs1=tuple(betweens[i].coeffs1 for i in order),
                            between_coeffs2=tuple(betweens[i].coeffs2 for i in order))

    def certified(self, k, frame, previous, state):
        """The frame with its :func:`certify3` certificate (unless ``certify`` is off)."""
        if not self.certify:
            return frame
        cert = certify3(self.problem, frame, previous, self.legs)
        if not cert.ok:
            raise PlanningError(f"step {k} (depth {frame.depth:.6g}): the frame fails its certificate: "
                                f"{'; '.join(cert.failures)}")
        return replace(frame, certificate=cert)

    def failed(self, k, d, exc, stage):
        """A solve names its segment; a motion refused or a jump is the whole backbone's: the message
        names every exterior segment at the depth (the base first)."""
        msg = str(exc)
        if not msg.startswith("segment"):
            names = [r if r != "between" else f"between {g.index}"
                     for r, kd, _, _, g in layout(self.problem.length, self.legs, d) if kd == "exterior"]
            msg = (f"segment {names[0]}: " if len(names) == 1 else
                   f"segments {', '.join(names[:-1])} and {names[-1]}: ") + msg
        return PlanningError(f"step {k} (depth {d:.6g}), {msg}")


def _base_roll(problem, curve, depth):
    """The roll the base segment arrives at the first entrance with (a frame at depth 0 too)."""
    R = curve.pose(np.array([problem.length - depth]))[0][0]
    return _roll(R, problem.tunnels[0].pose(np.array(0.0))[0])


#: Relative difference of bending energy under which two cold-start optima tie (mirror images of
#: one optimum, 1e-13 apart by rounding): the earlier first guess's is kept.
ENERGY_TIE = 1e-9


def _lowest(results, energies):
    """The result of the lowest energy, the first of those within :data:`ENERGY_TIE` of it: a
    choice that rounding does not flip between mirror images."""
    e = np.asarray(energies, dtype=float)
    return results[int(np.flatnonzero(e <= e.min() + ENERGY_TIE * max(abs(e.min()), 1e-300))[0])]


def _trends(state, before, step):
    """Each segment's secant rates over one accepted step of ``step`` in depth, {"base", between
    index or "tip": :func:`_rates`}: a segment's earlier coefficients are turned first into the
    frame it starts from now (:func:`_turn`)."""
    out = {"base": _rates(state[0], before[0], _coeffs(before[0]), step)}
    now = dict(state[1], **({} if state[2] is None else {"tip": state[2]}))
    then = dict(before[1], **({} if before[2] is None else {"tip": before[2]}))
    for key, res in now.items():
        if key in then:
            old = _turn(_coeffs(then[key]), _roll(state[3][key], before[3][key]))
            out[key] = _rates(res, then[key], old, step)
    return out


def _rates(res, before, z_before, step):
    """(coefficients, deferred correction, exchange points) per unit depth from ``before`` (its
    coefficients ``z_before`` in the frame ``res`` starts from) to ``res``; the exchange points'
    rate is None where the two use different slots."""
    dtau = None
    if res.exchange is not None and before.exchange is not None and \
            np.array_equal(res.exchange > 0, before.exchange > 0):
        dtau = (res.exchange - before.exchange) / step
    return (_coeffs(res) - z_before) / step, (res.offset - before.offset) / step, dtau


def _warm_start(res, z, trend, step):
    """(coefficients, deferred correction, exchange points) of a warm solve from the result ``res``
    (its coefficients ``z``, turned as needed), each moved ``step`` in depth along ``trend``
    (:func:`_rates`; None: as they were)."""
    offset, tau = res.offset, res.exchange
    if trend is not None:
        z, offset = z + trend[0] * step, offset + trend[1] * step
        if trend[2] is not None and tau is not None:
            tau = tau + trend[2] * step  # a slot pushed out of (0, 1) is freed (solve_exterior3)
    return z, offset, tau


def _stored(state):
    """The segment callback of :func:`_assemble` that gives a state's own coefficients."""
    def segment(role, leg, R, x, first):
        return _coeffs(state[2] if role == "tip" else state[1][leg.index])
    return segment


def spatial_path(problem: SpatialProblem, nlp: SpatialExteriorNLP | None = None, progress=None):
    """The tip's path (:class:`snakeopt.path.Leg`, in order from the first entrance at path
    position 0): each tunnel, and between two tunnels a connector, built once before the steps.

    A tunnel's leg has the tunnel's pieces (:class:`snakeopt.curve3.HelixPiece`); its ``entry`` and
    ``exit`` are the tunnel's frames (R shape (3, 3), x shape (3,)) at its ends. A connector's is
    one :class:`snakeopt.curve3.ModalPiece3` in tunnel i's frame at its exit: the two-ended
    exterior optimum (``nlp``, roll free at the next entrance) of the length minimizing the
    scale-free bending energy l * int |kappa|^2 (:func:`snakeopt.path.connector_length`: a scan
    up from 1.01 chords to the first length past the best that does not improve, then Brent's
    method between the best's neighbours), clear of the obstacles. ``progress(message)``
    is called before each connector.

    Raises
    ------
    PlanningError
        No connector length from 1.01 to 1.8 chords is feasible.
    """
    legs, pos = [], 0.0
    for i, t in enumerate(problem.tunnels):
        if i > 0:
            if progress is not None:
                progress(f"connector {i - 1}: between tunnels {i - 1} and {i}")
            legs.append(_connector3(problem, i - 1, legs[-1].exit, t, pos, nlp or spatial_nlp(problem.family)))
            pos += legs[-1].length
        legs.append(tunnel_leg(t, i, pos))
        pos += t.length
    return tuple(legs)


def _connector3(problem, index, start, tunnel, pos, nlp):
    """Connector ``index`` from the frame ``start`` = (R, x) (tunnel index's exit) to ``tunnel``'s
    entrance, as a :class:`Leg` (:func:`spatial_path`)."""
    R0, x = start
    fam = problem.family
    # a planar problem holds kappa2 at zero in the frame it solves from: the exit frame turned by
    # psi0 about its tangent so that its n1 is the plane's normal (the base's n1); the connector
    # is kept in the exit frame itself, its coefficients turned back by -psi0
    m = R0.T @ problem.base_frame[:, 0]
    psi0 = math.atan2(m[1], m[0]) if problem.planar else 0.0
    R = R0 @ rotation_about_tangent(psi0)

    def run(length, z0, fallback=True):
        return solve_exterior3(nlp, problem.obstacles, length, R, x, tunnel.entrance, tunnel.direction, z0,
                               margin=problem.margin, kmax=problem.max_curvature, planar=problem.planar,
                               fallback=fallback)

    def energy(length, z0, rescue):
        # the scan's solves without IPOPT's second try (rescue: with it); a length the obstacles block
        # fails in one run
        if z0 is None:
            # cold: every first guess from the exit frame toward the entrance, the lowest energy kept
            found, last = [], None
            for g in _first_guesses(problem, length, start=(R, x), target=(tunnel.entrance, tunnel.direction)):
                try:
                    found.append(_coeffs(run(length, g, rescue)))
                except PlanningError as exc:
                    last = exc
            if not found:
                raise last
            z = min(found, key=lambda y: _energy(fam, length, y))
        else:
            z = _coeffs(run(length, z0, rescue))
        return length * _energy(fam, length, z), z

    chord = float(np.linalg.norm(tunnel.entrance - x))
    try:
        length, z = connector_length(index, chord, energy, patience=1)
        res = run(length, z)
    except PlanningError as exc:
        raise PlanningError(f"connector {index} (between tunnels {index} and {index + 1}): {exc}") from None
    z = _turn(_coeffs(res), -psi0)
    piece = ModalPiece3(fam, z[:fam.count], z[fam.count:], length)
    Re, xe = SpatialCurve((piece,), x, R0).end_pose()
    return Leg("connector", index, pos, length, (piece,), (R0, x), (Re, xe))


def _turned(piece, roll):
    """A connector's modal piece as the body curvature of a backbone that follows it turned by
    ``roll`` about the tangent (R_body = R_connector Rz(roll)), shape (2 count,): :func:`_turn`."""
    return _turn(np.concatenate([piece.coeffs1, piece.coeffs2]), roll)


def _turn(z, roll):
    """Modal coefficients z = (a, b) (shape (2 count,)) of a segment whose start frame R is turned
    to R Rz(roll) about its tangent, the curve unchanged: kappa' = Rz(-roll) kappa, so
    a' = cos(roll) a + sin(roll) b and b' = -sin(roll) a + cos(roll) b."""
    z = np.asarray(z, dtype=float)
    n = z.size // 2
    c, s = math.cos(roll), math.sin(roll)
    return np.concatenate([c * z[:n] + s * z[n:], -s * z[:n] + c * z[n:]])


def _assemble(problem, legs, depth, base, segment):
    """The backbone at ``depth`` (eq 10's layout, :func:`snakeopt.path.layout`): the modal base
    segment from its coefficients ``base`` (shape (2 count,)), then along the path each tunnel's
    interior turned by the roll psi the backbone arrives with (R = R_tunnel(0) Rz(psi)), each
    connector the tip is still on as the travelling wave of the connector turned by the roll of the
    tunnel before it (:func:`_turned`), each connector passed as the two-ended ``between`` segment,
    and past the last exit the free ``tip``. The coefficients of a between segment and of the tip
    come from ``segment(role, leg, R, x, first)``, given the frame (R, x) the backbone arrives
    with and a first guess (the turned connector; the tip's: None, straight); (curve, the rolls
    at the entrances reached)."""
    L, n, fam = problem.length, problem.family.count, problem.family

    def modal(z, span, length=None):
        z = np.asarray(z, dtype=float)
        return ModalPiece3(fam, z[:n], z[n:], span, 0.0, span if length is None else length)

    pieces, rolls = [modal(base, L - depth)], []
    segs = layout(L, legs, depth)
    if segs and segs[0][0] != "base":  # a zero-length base (never planned: the loader keeps it long)
        raise ValueError(f"depth {depth!r} leaves no base segment")
    R = x = None
    for role, kind, s0, s1, leg in segs[1:]:
        R, x = SpatialCurve(tuple(pieces), problem.base_point, problem.base_frame).end_pose()
        # how far the tip is along the leg (not s1 - s0, which may round an ulp past a piece's end)
        occ = None if leg is None else min(leg.length, depth - leg.start)
        if role == "tunnel":
            t = problem.tunnels[leg.index]
            rolls.append(_roll(R, t.pose(np.array(0.0))[0]))
            pieces += _interior_pieces(t, occ, rolls[-1])
        elif role == "connector":
            pieces.append(modal(_turned(leg.pieces[0], rolls[-1]), leg.length, occ))
        elif role == "between":
            pieces.append(modal(segment(role, leg, R, x, _turned(leg.pieces[0], rolls[-1])), leg.length))
        else:
            pieces.append(modal(segment(role, leg, R, x, None), s1 - s0))
    return SpatialCurve(tuple(pieces), problem.base_point, problem.base_frame), tuple(rolls)


def frame_depths(problem: SpatialProblem, legs=None):
    """The depths of the frames, shape (steps,): the schedule's, with a depth less than
    :data:`snakeopt.solution3.MIN_SPAN` x L past the path's end (the last exit) put at the end (a
    tip shorter than that is the rounding of ``linspace``, e.g. 0.30000000000000004 for an exit at
    0.3). ``legs``: the path (:func:`spatial_path`; without it, the one tunnel's)."""
    if legs is None and len(problem.tunnels) > 1:
        raise ValueError("frame_depths needs the path (legs = spatial_path(problem)) for several tunnels")
    T = path_end(legs) if legs is not None else problem.tunnel.length
    d = problem.depths(T)
    return np.where((d > T) & (d - T <= MIN_SPAN * problem.length), T, d)


def _resolved(problem: SpatialProblem, end):
    """The problem with a schedule to ``"end"`` resolved to the path's end ``end``, checked as the
    loader checks a numeric last depth (the loader knew only the tunnels' length, without the
    connectors). Raises ProblemError."""
    if problem.depth[1] is not None:
        return problem
    chord = float(np.linalg.norm(problem.tunnel.entrance - problem.base_point))
    order, short = schedule_rules(problem.depth[0], end, problem.steps, problem.length, chord,
                                  f'"end" ({end:.6g}, the tunnels and the connectors between them)')
    for key, message in (("schedule.depth", order), ("schedule.depth[1]", short)):
        if message is not None:
            raise ProblemError(message, key=key)
    return problem.resolved(end)


def spatial_nlp(family, free_end=False) -> SpatialExteriorNLP:
    """The spatial exterior NLP of a mode family (``free_end``: the tip's), built on first use and
    kept in the planar planner's process-wide cache (:data:`snakeopt.planner._NLP_CACHE`, at most
    :data:`snakeopt.planner.NLP_CACHE_SIZE` NLPs of either kind): building one (about 3 s) costs far
    more than a plan's steps."""
    return cached_nlp(("spatial", family, bool(free_end)), lambda: SpatialExteriorNLP(family, free_end=free_end))


def _coeffs(res):
    """A spatial exterior result's coefficients (a, b) as one vector, shape (2 count,)."""
    return np.concatenate([res.coeffs1, res.coeffs2])


def embed_problem(problem, depth=None, steps=None) -> SpatialProblem:
    """A planar :class:`snakeopt.problem.Problem` as a spatial one in the plane x3 = 0.

    Circles become cylinders and polygons prisms, both 10 lengths tall about x3 = 0; the tunnel's arcs bend toward -n2 (planar kappa > 0) or +n2; the base frame is
    :func:`snakeopt.curve3.planar_frame` of the base heading; a goal (without a heading, under the
    bending objective) keeps its position and weight. The problem is ``planar``.

    Raises
    ------
    ValueError
        A goal with a heading, an objective other than ``bending`` (the spatial NLP minimizes the
        bending energy alone).

    A schedule to ``"end"`` stays one (the spatial planner resolves it at its own path's end).
    """
    tunnels = []
    for T in problem.tunnels:
        pieces = [line(l) if k == 0 else arc(l, abs(k), -math.copysign(math.pi / 2, k)) for l, k in T.pieces]
        th = T.heading
        tunnels.append(SpatialTunnel([*T.entrance, 0.0], [math.sin(th), math.cos(th), 0.0], [0.0, 0.0, -1.0],
                                     T.width, pieces))
    H = 10 * problem.length
    obstacles = []
    for o in problem.obstacles:
        if o.kind == "circle":
            obstacles.append(Cylinder([*o.center, -H / 2], [*o.center, H / 2], o.radius))
        else:
            obstacles.append(Prism(o.vertices, -H / 2, H / 2))
    d = problem.schedule.depth if depth is None else depth
    g = problem.goal
    if g is not None and g.heading is not None:
        raise ValueError("embed_problem takes a goal without a heading (a spatial goal is a position)")
    if problem.exterior.objective != "bending":
        raise ValueError(f"embed_problem takes the bending objective, got {problem.exterior.objective!r}")
    return SpatialProblem(problem.length, problem.max_curvature, np.array([*problem.base_position, 0.0]),
                          planar_frame(problem.base_heading), tunnels[0], tuple(obstacles),
                          mode_family(problem.exterior.modes, problem.exterior.count),
                          problem.backbone_clearance, steps or problem.schedule.steps, tuple(d), True, problem.name,
                          None if g is None else np.array([*g.position, 0.0]), 100.0 if g is None else float(g.weight),
                          tuple(tunnels))

"""The spatial exterior-segment solve: modal kappa1, kappa2 under symbolic end constraints.

The spatial analogue of eqs 11-12. An exterior segment of length l leaves the start frame
g0 = (R0, x0) with modal curvatures kappa1 = sum_i a_i phi_i, kappa2 = sum_i b_i phi_i (eq 5 in each
bending direction) and is integrated by the sixth-order Magnus step of :mod:`snakeopt.lie`, one
step per panel, written once and evaluated symbolically (here) and numerically
(:class:`snakeopt.curve3.ModalPiece3`). A two-ended segment meets

    x(l) = x_T                          (3 equations: the end position)
    e1 . t(l) = 0,  e2 . t(l) = 0       (2 equations: the end tangent, e1, e2 normal to t_T)
    t(l) . t_T >= 0                     (the tangent's sense, an inequality)

and the roll about the tangent is free: an untwisted interior follows its tunnel at any constant
roll offset (:mod:`snakeopt.tunnel3`), so the segment's end normal n1(l) is not constrained. Five
equations against 2N unknowns; the objective is the bending energy int kappa1^2 + kappa2^2 (exactly,
by the family's Gram matrix).

A free-ended segment (``free_end``: the tip past the tunnel's exit) has none of the five end
equations and no sense inequality; its objective is the bending energy plus the goal's penalty
w |x(l) - x_G|^2, with x_G in the target point's place and w the parameter ``goal_weight`` (zero:
no goal, and the optimum is straight where no obstacle binds). (The smooth objective of the planar
NLP is not here yet.)

A planar optimum can be a saddle in space: bent in its plane under end loads, a segment may lower
its energy by buckling out of it (tests/test_exterior3.py has a base segment whose reduced Hessian
of the Lagrangian has the eigenvalue -0.88 in its out-of-plane coefficients; IPOPT, regularizing
the inertia there, crawls, and nudged out of the plane it finds a lower energy). A problem that is planar by construction is solved with
kappa2 held at zero (``planar``), which gives the planar optimum exactly.

Obstacles enter as rows g = wc (|x - c| - rho) + n . x - c0 >= 0 (:func:`snakeopt.obstacle3.row_value`)
at the panel ends and at exchange points between them; a sphere's row is exact, every convex
obstacle's is its supporting plane at the nearest point, offset by the margin, so a solution that
meets its rows keeps the margin at those points. :func:`solve_exterior3` re-linearizes the rows at
each solution and moves the exchange points onto the dense local minima of the exact clearance
until the certified clearance (:func:`snakeopt.curve3.lipschitz_minimum`) holds.

The Hessian IPOPT steps with is not the 64-panel chain's. IPOPT stops on the KKT conditions, which
hold the gradient of f and the Jacobian of g only: those are the full chain's, so every point it
accepts is a KKT point of the 64-panel NLP whatever Hessian shaped the steps (on a nonconvex NLP
another Hessian may lead to another local optimum, as another start may); an approximate Hessian
H~ turns Newton's quadratic convergence into a linear one of rate of order |H~ - H| / |H| (times
the reduced Hessian's conditioning). The Hessian of the Lagrangian
here is that of the same Lagrangian on a chain of HESSIAN_PANELS panels, each row's point (a panel
end or an exchange point) on the cubic Hermite interpolant of that chain's node positions and
tangents, and the curvature bound's exact (a quadratic form). Its error is the coarse chain's: about
1e-7 of the Hessian for the end equations, 1e-4 with the rows, at |kappa| l ~ 17
(tests/test_exterior3.py), and evaluating it takes a quarter of the time (the full chain's exact
Hessian was 1.15 M SX instructions, 9.6 ms, most of a warm step's time). :meth:`SpatialExteriorNLP.newton`
steps with it too.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import interrupt, lie
from .curve3 import ModalPiece3, SpatialCurve, lipschitz_minimum
from .errors import PlanningError
from .modes import ModeFamily
from .obstacle3 import ROW3_WIDTH, UNUSED_ROW3, nearest_distance, row_value

__all__ = ["SpatialExteriorNLP", "SpatialExteriorResult", "solve_exterior3", "end_normals", "segment_curve",
           "SOLVER_OPTIONS3"]

#: IPOPT options: tolerances at the certificate's 1e-12, warm starts that keep the multipliers.
SOLVER_OPTIONS3 = {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                   "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.acceptable_iter": 0,
                   "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                   "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6, "ipopt.max_iter": 300}

#: IPOPT returns after which :meth:`SpatialExteriorNLP.solve` tries :data:`FALLBACK_OPTIONS3`.
FALLBACK_ON = ("Maximum_Iterations_Exceeded", "Restoration_Failed", "Error_In_Step_Computation",
               "Infeasible_Problem_Detected")
#: The second try: the same tolerances, the adaptive barrier (mu chosen each iteration by
#: Mehrotra's probing) instead of the monotone one from the warm start's 1e-6.
FALLBACK_OPTIONS3 = {**SOLVER_OPTIONS3, "ipopt.mu_strategy": "adaptive"}

#: Curvature-bound points per panel.
KAPPA_PER_PANEL = 4


def end_normals(tangent):
    """Two unit vectors e1, e2 normal to ``tangent`` (shape (3,)) and to each other: shape (2, 3)."""
    t = np.asarray(tangent, dtype=float).reshape(3)
    t = t / np.linalg.norm(t)
    k = int(np.argmin(np.abs(t)))
    e = np.zeros(3)
    e[k] = 1.0
    e1 = e - (e @ t) * t
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(t, e1)])


def segment_curve(family, coeffs1, coeffs2, length, origin, frame):
    """The segment as a numeric :class:`SpatialCurve` (the certificate's and the planner's view)."""
    return SpatialCurve((ModalPiece3(family, coeffs1, coeffs2, length),), origin, frame)


@dataclass(frozen=True)
class SpatialExteriorResult:
    """One spatial exterior solve.

    Attributes
    ----------
    coeffs1, coeffs2 : ndarray, shape (count,)
        The modal coefficients of kappa1 and kappa2.
    success : bool
    status : str
    iterations : int
        IPOPT iterations, all rounds.
    residual : float
        Largest end-constraint error by the numeric integrator (position and tangent).
    clearance : float
        Certified clearance of the segment from the obstacles (inf without obstacles).
    active : int
        Obstacle rows active at the end: multiplier above ACTIVE_TOL3 and value within ACTIVE_SLACK3
        of the bound (:func:`_binding`).
    rounds : int
        Exchange rounds.
    seconds : float
    multipliers : ndarray
        The NLP's constraint multipliers at the end (for warm starts).
    offset : ndarray, shape (5,)
        The deferred correction's shift of the end targets (position 3, tangent equations 2).
    settled : bool
        The contacts' re-linearization settled (:data:`SETTLED_RTOL`) within the rounds; False: the
        segment is certified clear but its last rounds still moved the coefficients.
    exchange : ndarray, shape (exchange,)
        The exchange points of the last round as fractions of the length (0: a free slot), for a
        warm start (``tau0`` of :func:`solve_exterior3`).
    """

    coeffs1: np.ndarray
    coeffs2: np.ndarray
    success: bool
    status: str
    iterations: int
    residual: float
    clearance: float
    active: int
    rounds: int
    seconds: float
    multipliers: np.ndarray
    offset: np.ndarray
    settled: bool = True
    exchange: np.ndarray | None = None


#: Magnus panels of the chain whose Hessian of the Lagrangian IPOPT steps with (module notes).
HESSIAN_PANELS = 16


def _chain(g0, L, P, kap, a, b):
    """The poses at the ends of P Magnus panels over [0, L] from ``g0`` (symbolic): a list of P
    poses. ``kap(u, coeffs)`` is the modal curvature at arc lengths u; a, b the coefficients."""
    h = L / P
    # the panels: twists at the Gauss nodes, one Magnus step each
    nodes = ca.vertcat(*[(i + c) * h for i in range(P) for c in lie.GAUSS3])
    k1, k2 = kap(nodes, a), kap(nodes, b)
    g, ends = g0, []
    for i in range(P):
        tw = [(k1[3 * i + j], k2[3 * i + j], 0, 0, 0, 1) for j in range(3)]
        g = lie.compose(g, lie.exp_twist(lie.magnus_step(tw, h), ca))
        ends.append(g)
    return ends


def _pose_at(poses, idx):
    """The pose ``poses[idx]`` for a symbolic index (a function of parameters alone): the sum of the
    poses with indicator weights, so exact, and constant for the solver."""
    R, x = [[0] * 3 for _ in range(3)], [0, 0, 0]
    for i, (Ri, xi) in enumerate(poses):
        w = ca.if_else(idx == i, 1, 0)
        for r in range(3):
            x[r] = x[r] + w * xi[r]
            for c in range(3):
                R[r][c] = R[r][c] + w * Ri[r][c]
    return tuple(tuple(row) for row in R), tuple(x)


def _hermite(nodes, L, fractions):
    """Points at ``fractions`` of the length L (numbers or symbols in [0, 1]) by the cubic Hermite
    interpolant of the poses ``nodes`` (P + 1 of them, P equal panels: positions and tangents)."""
    P = len(nodes) - 1
    hc = L / P
    out = []
    for frac in fractions:
        if isinstance(frac, (int, float)):
            j = min(int(frac * P), P - 1)
            ga, gb = nodes[j], nodes[j + 1]
        else:  # a parameter: the panel by indicator weights (constant for the solver)
            j = ca.fmin(ca.fmax(ca.floor(frac * P), 0), P - 1)
            ga, gb = _pose_at(nodes[:-1], j), _pose_at(nodes[1:], j)
        w = frac * P - j
        h00, h10, h01, h11 = 2 * w**3 - 3 * w**2 + 1, w**3 - 2 * w**2 + w, 3 * w**2 - 2 * w**3, w**3 - w**2
        out.append(tuple(h00 * ga[1][r] + h10 * hc * ga[0][r][2] + h01 * gb[1][r] + h11 * hc * gb[0][r][2]
                         for r in range(3)))
    return out


def _hessian_of_lagrangian(z, p, f, g):
    """The Function IPOPT takes as ``hess_lag``: (x, p, lam_f, lam_g) -> the upper triangle of the
    Hessian of lam_f f + lam_g . g in z (``g`` a list of expressions, stacked)."""
    g = ca.vertcat(*g) if g else ca.SX(0, 1)
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    H = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), z)[0])
    return ca.Function("hess_lag", [z, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


class SpatialExteriorNLP:
    """A spatial exterior-segment NLP, built once, solved many times.

    Parameters
    ----------
    family : ModeFamily
        The modes of eq 5 (both bending directions).
    panels : int
        Magnus panels; their ends are the fixed clearance points.
    planes : int
        Obstacle rows per clearance point.
    exchange : int
        Exchange-point slots between the panel ends.
    free_end : bool
        The tip: no end equations, the goal's penalty in the objective (module notes).

    Notes
    -----
    Parameter vector p (:attr:`layout`): length (1), start rotation (9, row-major), start point
    (3), target point (3; a free end's goal), target tangent (3), target normals e1, e2 (6), the
    tangent equations' right-hand sides (2, zero but in the deferred correction), kmax (1), rows
    ((panels + exchange) * planes * ROW3_WIDTH), exchange fractions (exchange), the goal's weight
    (1; a free end's). Constraint order: the 5 end equations and the tangent's sense (none at a
    free end), the curvature bound ((kappa1^2 + kappa2^2) / kmax^2 <= 1 at ``KAPPA_PER_PANEL`` points a panel and
    u = l), then the rows.
    """

    def __init__(self, family: ModeFamily, panels=64, planes=2, exchange=8, free_end=False):
        self.family, self.free_end = family, bool(free_end)
        self.panels, self.planes, self.exchange = panels, planes, exchange
        n, P, F, E = family.count, panels, planes, exchange
        sizes = [("length", 1), ("R0", 9), ("x0", 3), ("xT", 3), ("tT", 3), ("eT", 6), ("eshift", 2), ("kmax", 1),
                 ("rows", (P + E) * F * ROW3_WIDTH), ("tau", E), ("goal_weight", 1)]
        self.layout, k0, syms = {}, 0, {}
        for name, size in sizes:
            syms[name] = ca.SX.sym(name, size)
            self.layout[name] = slice(k0, k0 + size)
            k0 += size
        self.n_params = k0
        p = ca.vertcat(*syms.values())
        a, b = ca.SX.sym("a", n), ca.SX.sym("b", n)
        L = syms["length"]
        h = L / P
        R0 = ca.reshape(syms["R0"], 3, 3).T  # row-major in p
        g0 = (tuple(tuple(R0[i, j] for j in range(3)) for i in range(3)), tuple(syms["x0"][i] for i in range(3)))

        def kap(u, coeffs):
            return family.kappa(u, L, coeffs, ca)

        ends = _chain(g0, L, P, kap, a, b)
        g = ends[-1]
        # exchange points: from the start of their panel, one Magnus step of the rest of the way
        tau = syms["tau"]
        xs = [e[1] for e in ends]
        for e in range(E):
            ue = tau[e] * L
            # the pose at the start of the panel the point lies in (tau alone picks it)
            idx = ca.fmin(ca.fmax(ca.floor(tau[e] * P), 0), P - 1)
            start = _pose_at([g0] + ends[:-1], idx)
            ua = idx * h
            he = ue - ua
            nd = ca.vertcat(*[ua + c * he for c in lie.GAUSS3])
            ke1, ke2 = kap(nd, a), kap(nd, b)
            tw = [(ke1[j], ke2[j], 0, 0, 0, 1) for j in range(3)]
            xs.append(lie.compose(start, lie.exp_twist(lie.magnus_step(tw, he), ca))[1])
        # objective: int kappa1^2 + kappa2^2 = a^T M a + b^T M b exactly, with the family's Gram matrix
        # M(l) = l M(1) (modes of u / l), or M(1) / l for paper-pair (its modes carry 1 / l)
        M = ca.DM(family.energy_matrix(1.0)) * (1 / L if family.name == "paper-pair" else L)
        f = ca.bilin(M, a, a) + ca.bilin(M, b, b)
        xT, tT, eT = syms["xT"], syms["tT"], syms["eT"]

        def at_end(g_end):
            """(objective's end term, end equations, sense) of the chain's end pose ``g_end``."""
            R_end, x_end = g_end
            t_end = [R_end[i][2] for i in range(3)]
            if self.free_end:
                # the tip: no end equations; the goal's penalty w |x(l) - x_G|^2 (x_G in xT's place)
                return syms["goal_weight"] * sum((x_end[i] - xT[i]) ** 2 for i in range(3)), [], []
            if family.name == "paper":
                # eq 24's single mode (an embedded planar paper problem): the segment bends in one
                # plane through its start tangent t0 and is antisymmetric about its middle, so it ends
                # on the line of t0 with tangent t0 whatever its amplitude; only the axial distance
                # (eq 21) is an equation, as in the plane (the others would be zero rows, breaking LICQ)
                eq = [sum(R0[i, 2] * (x_end[i] - xT[i]) for i in range(3))]
            else:
                eq = [x_end[i] - xT[i] for i in range(3)]
                eq += [sum(eT[3 * k + i] * t_end[i] for i in range(3)) - syms["eshift"][k] for k in range(2)]
            return 0, eq, [sum(tT[i] * t_end[i] for i in range(3))]

        R_end, x_end = g
        t_end = [R_end[i][2] for i in range(3)]
        f_end, eq, sense = at_end(g)
        f += f_end
        kn = ca.vertcat(*[(i + (j + 1) / KAPPA_PER_PANEL) * h for i in range(P) for j in range(KAPPA_PER_PANEL)], 0)
        kmax = syms["kmax"]
        kb = (kap(kn, a) ** 2 + kap(kn, b) ** 2) / kmax**2
        rows = ca.reshape(syms["rows"], ROW3_WIDTH, (P + E) * F)
        X = [ca.vertcat(*[x[r] for x in xs for _ in range(F)]) for r in range(3)]
        g_rows = row_value(rows, X, ca)
        self.n_eq, self.n_sense, self.n_kappa, self.n_rows = len(eq), len(sense), int(kb.numel()), int(g_rows.numel())
        G = ca.vertcat(*eq, *sense, kb, g_rows)
        self._lbg = np.concatenate([np.zeros(self.n_eq), np.zeros(self.n_sense), np.full(self.n_kappa, -np.inf),
                                    np.zeros(self.n_rows)])
        self._ubg = np.concatenate([np.zeros(self.n_eq), np.full(self.n_sense, np.inf), np.ones(self.n_kappa),
                                    np.full(self.n_rows, np.inf)])
        z = ca.vertcat(a, b)
        self._problem = {"x": z, "p": p, "f": f, "g": G}
        # IPOPT's Hessians of the Lagrangian: the chain's on HESSIAN_PANELS panels, every row's point
        # interpolated on it (module notes); the curvature bound's is exact (a quadratic form)
        coarse = [g0] + _chain(g0, L, HESSIAN_PANELS, kap, a, b)
        f_c, eq_c, sense_c = at_end(coarse[-1])
        f_c = f_c + ca.bilin(M, a, a) + ca.bilin(M, b, b)
        fractions = [(i + 1) / P for i in range(P)] + [tau[e] for e in range(E)]
        X_c = [ca.vertcat(*[x[r] for x in _hermite(coarse, L, fractions) for _ in range(F)]) for r in range(3)]
        hess = _hessian_of_lagrangian(z, p, f_c, [*eq_c, *sense_c, kb, row_value(rows, X_c, ca)])
        self._solver = ca.nlpsol("exterior3", "ipopt", self._problem, {**SOLVER_OPTIONS3, "hess_lag": hess})
        self._fallback = None  # built on first need (FALLBACK_OPTIONS3)
        self._fallback_options = {**FALLBACK_OPTIONS3, "hess_lag": hess}
        self._eq_solver = ca.nlpsol("exterior3_eq", "ipopt", {"x": z, "p": p, "f": f,
                                                              "g": ca.vertcat(*eq) if eq else ca.SX(0, 1)},
                                    {**SOLVER_OPTIONS3, "hess_lag": _hessian_of_lagrangian(z, p, f_c, eq_c)})
        self._g = ca.Function("g", [z, p], [G])
        self._points = ca.Function("points", [z, p], [ca.horzcat(*[ca.vertcat(*x) for x in xs]).T])
        self._end = ca.Function("end", [z, p], [ca.vertcat(*x_end), ca.vertcat(*t_end)])

    def pack(self, length, start_rotation, start_point, target_point, target_tangent, kmax=math.inf, rows=None,
             tau=None, goal_weight=0.0):
        """The parameter vector of one solve, shape (n_params,). A free end's target point is the
        goal and its tangent is not used."""
        P, F, E = self.panels, self.planes, self.exchange
        tT = np.array([0.0, 0.0, 1.0]) if self.free_end else np.asarray(target_tangent, dtype=float)
        tT = tT / np.linalg.norm(tT)
        parts = {
            "length": [float(length)], "R0": np.asarray(start_rotation, dtype=float).reshape(9),
            "x0": np.asarray(start_point, dtype=float).reshape(3),
            "xT": np.asarray(target_point, dtype=float).reshape(3),
            "tT": tT, "eT": end_normals(tT).reshape(6), "eshift": np.zeros(2),
            "kmax": [float(kmax) if math.isfinite(kmax) else 1e150],
            "rows": (np.tile(UNUSED_ROW3, ((P + E) * F, 1)) if rows is None else np.asarray(rows, dtype=float)).reshape(-1),
            "tau": np.zeros(E) if tau is None else np.asarray(tau, dtype=float).reshape(E),
            "goal_weight": [float(goal_weight)],
        }
        return np.concatenate([np.asarray(parts[k], dtype=float).reshape(-1) for k in self.layout])

    def with_rows(self, p, rows, tau):
        """``p`` with new rows (shape ((panels + exchange) * planes, ROW3_WIDTH)) and exchange fractions."""
        q = np.array(p, dtype=float)
        q[self.layout["rows"]] = np.asarray(rows, dtype=float).reshape(-1)
        q[self.layout["tau"]] = np.asarray(tau, dtype=float).reshape(-1)
        return q

    def points(self, z, p):
        """World positions of the panel ends then the exchange points, shape (panels + exchange, 3)."""
        return np.array(self._points(z, p))

    def end(self, z, p):
        """(x(l), t(l)) by this NLP's panels, each shape (3,)."""
        x, t = self._end(z, p)
        return np.array(x).ravel(), np.array(t).ravel()

    def constraints(self, z, p):
        """Every constraint value (order as in the class notes), shape (n_g,)."""
        return np.array(self._g(z, p)).ravel()

    def violation(self, z, p) -> float:
        """The largest violation of any constraint at ``z``."""
        g = self.constraints(z, p)
        return float(max(0.0, np.max(np.concatenate([self._lbg - g, g - self._ubg]))))

    def newton(self, z, p, lam, planar=False):
        """One Newton step on the KKT conditions of the end equations at the parameters ``p``: (z,
        multipliers), or None where it does not serve (see below).

        The step solves [H J'; J 0] [dz; dlam] = -[grad f + J' lam; g] for the end equations g with
        the Hessian of their Lagrangian IPOPT uses (the coarse chain's, module notes: 1e-7 of the
        exact one) and their exact Jacobian (CasADi's ``nlp_hess_l`` and ``nlp_jac_g`` of the
        equality-only NLP IPOPT solves here); with ``planar`` the coefficients b stay 0 and the end
        rows that do not depend on a (the plane's normal components) are left out. It is the
        deferred correction's re-solve for its small moves of the targets: from an optimum, a move of
        the end targets by e puts the new optimum within O(e^2 + 1e-7 e) of the step.
        None where an inequality is strongly active (multiplier above :data:`ACTIVE_TOL3` and above
        its slack: a contact, whose re-linearized rows IPOPT re-solves), where the KKT matrix is
        singular, or where the step leaves any constraint violated by more than 1e-12.
        """
        n, m = self.family.count, self.n_eq
        lam = np.asarray(lam, dtype=float)
        g_all = self.constraints(z, p)
        slack = np.minimum(np.abs(g_all - self._lbg), np.abs(g_all - self._ubg))[m:]
        if m == 0 or np.any((np.abs(lam[m:]) > ACTIVE_TOL3) & (slack < np.abs(lam[m:]))):
            return None
        f = self._eq_solver
        g, J = (np.array(v) for v in f.get_function("nlp_jac_g")(z, p))
        _, grad = f.get_function("nlp_grad_f")(z, p)
        Hu = np.array(ca.densify(f.get_function("nlp_hess_l")(z, p, 1.0, lam[:m])))
        H = Hu + Hu.T - np.diag(np.diag(Hu))
        free = np.arange(n) if planar else np.arange(2 * n)
        # with ``planar`` the out-of-plane rows (the end's x along the plane's normal, the tangent's
        # component along it) do not depend on the free coefficients (their Jacobian is rounding,
        # 1e-12 of the largest row's, in a plane other than x3 = 0): they hold identically
        big = np.max(np.abs(J[:, free]), axis=1)
        rows = np.flatnonzero(big > 1e-12 * max(float(np.max(big)), 1e-300)) if planar else np.arange(m)
        Jf = J[np.ix_(rows, free)]
        K = np.block([[H[np.ix_(free, free)], Jf.T], [Jf, np.zeros((rows.size, rows.size))]])
        rhs = -np.concatenate([(np.array(grad).ravel() + J.T @ lam[:m])[free], g.ravel()[rows]])
        try:
            step = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        z_new, lam_new = np.array(z, dtype=float), lam.copy()
        z_new[free] += step[: free.size]
        lam_new[rows] += step[free.size:]
        if self.violation(z_new, p) > 1e-12:
            return None
        return z_new, lam_new

    def solve(self, p, z0, lam0=None, screen=True, planar=False, fallback=True):
        """IPOPT from ``z0`` (shape (2 count,)): (z, status, success, iterations, multipliers).

        With ``screen`` the NLP with only the end equations is tried first (from the end equations'
        multipliers in ``lam0`` where given: a warm step's); its optimum, when it meets every
        inequality, is a KKT point of the whole NLP with zero inequality multipliers.
        With ``planar`` kappa2 is held at zero (the coefficients b fixed): the segment bends in the
        plane of its start frame's n2 and t alone. Where IPOPT stops on one of :data:`FALLBACK_ON`
        it is run again from ``z0`` with :data:`FALLBACK_OPTIONS3` (unless ``fallback`` is False: a
        connector's scan of lengths); the iterations are both runs'.
        """
        n = self.family.count
        bounds = {}
        if planar:
            z0 = np.concatenate([np.asarray(z0, dtype=float)[:n], np.zeros(n)])
            bounds = {"lbx": np.r_[np.full(n, -np.inf), np.zeros(n)], "ubx": np.r_[np.full(n, np.inf), np.zeros(n)]}
        if screen:
            warm = {} if lam0 is None else {"lam_g0": np.asarray(lam0, dtype=float)[: self.n_eq]}
            out = self._eq_solver(x0=z0, p=p, lbg=0, ubg=0, **bounds, **warm)
            interrupt.check()
            st = self._eq_solver.stats()
            z = np.array(out["x"]).ravel()
            g = self.constraints(z, p)
            if st.get("success") and np.all(g >= self._lbg - 1e-12) and np.all(g <= self._ubg + 1e-12):
                lam = np.zeros(g.size)
                lam[: self.n_eq] = np.array(out["lam_g"]).ravel()
                return z, str(st.get("return_status")), True, int(st.get("iter_count", -1)), lam
        args = {"x0": z0, "p": p, "lbg": self._lbg, "ubg": self._ubg, **bounds}
        if lam0 is not None:
            args["lam_g0"] = lam0
        out = self._solver(**args)
        interrupt.check()
        st = self._solver.stats()
        z = np.array(out["x"]).ravel()
        ok = bool(st.get("success")) and bool(np.all(np.isfinite(z))) and self.violation(z, p) <= 1e-8
        iters = int(st.get("iter_count", -1))
        if fallback and not ok and st.get("return_status") in FALLBACK_ON:
            # the monotone barrier at the warm mu stalls (steps of 1e-6 along a long Newton
            # direction): the same NLP from the same start with the adaptive barrier
            if self._fallback is None:
                self._fallback = ca.nlpsol("exterior3_adaptive", "ipopt", self._problem, self._fallback_options)
            out = self._fallback(**args)
            interrupt.check()
            st = self._fallback.stats()
            z = np.array(out["x"]).ravel()
            ok = bool(st.get("success")) and bool(np.all(np.isfinite(z))) and self.violation(z, p) <= 1e-8
            iters += int(st.get("iter_count", -1))
        return z, str(st.get("return_status")), ok, iters, np.array(out["lam_g"]).ravel()


#: End-constraint error (problem units) the deferred correction works down to.
CORRECTION_TOL = 5e-13
#: Most deferred-correction re-solves a round.
MAX_CORRECTIONS = 4


def _correct(nlp, p, z, lam, curve, target_point, planar):
    """Deferred correction of the panels' discretization error in the end constraints.

    The NLP's panels meet the end constraints to their own accuracy (about 1e-9 for a segment that
    turns a few radians on 32 panels); the numeric curve's adaptive panels are accurate to ~1e-13.
    Each pass moves the NLP's targets by the difference of the two at the current coefficients and
    re-solves from there (one or two IPOPT iterations), until the numeric curve meets the targets
    within :data:`CORRECTION_TOL`. The re-solves skip the equality-only screen when obstacle rows
    bind. Returns (z, curve, iterations, multipliers, the corrected parameters).
    """
    n, iters = nlp.family.count, 0
    xT = np.asarray(target_point, dtype=float)
    eT = p[nlp.layout["eT"]].reshape(2, 3)
    q = np.array(p, dtype=float)
    for _ in range(MAX_CORRECTIONS):
        R_end, x_end = curve.end_pose()
        err = np.concatenate([x_end - xT, eT @ R_end[:, 2]])
        if np.max(np.abs(err)) <= CORRECTION_TOL:
            break
        x_nlp, t_nlp = nlp.end(z, q)
        q[nlp.layout["xT"]] = xT + (x_nlp - x_end)
        q[nlp.layout["eshift"]] = eT @ (t_nlp - R_end[:, 2])
        # the targets moved by about the panels' error: a Newton step of the KKT conditions, or IPOPT
        # where that does not serve
        stepped = None if lam is None else nlp.newton(z, q, lam, planar)
        if stepped is not None:
            z, lam = stepped
        else:
            binds = lam is not None and np.any(np.abs(lam[nlp.n_eq + nlp.n_sense + nlp.n_kappa:]) > 1e-8)
            z, status, ok, it, lam = nlp.solve(q, z, lam, screen=not binds, planar=planar)
            iters += it
            if not ok:
                raise PlanningError(f"exterior segment: IPOPT {status} in the deferred correction (end error "
                                    f"{np.max(np.abs(err)):.3e}); more panels may help")
        curve = segment_curve(nlp.family, z[:n], z[n:], curve.length, curve.origin, curve.frame)
    return z, curve, iters, lam, q


def _refine(curve, obstacles, s, i):
    """The arc length of the clearance's local minimum bracketed by the samples either side of s[i]
    (Brent's method to 1e-13 of the length): an exchange point on the contact itself."""
    from scipy.optimize import minimize_scalar

    lo, hi = s[max(i - 1, 0)], s[min(i + 1, s.size - 1)]
    r = minimize_scalar(lambda u: float(nearest_distance(obstacles, curve.position(np.array([u])))[0]),
                        bounds=(lo, hi), method="bounded", options={"xatol": 1e-13 * curve.length})
    return float(r.x)


def _next_exchange(curve, obstacles, tau, s, d, margin):
    """The exchange points of the next round, shape (E,) as fractions of the length (0 = unused).

    New points go to the deepest local minima of the clearance samples ``d`` at arc lengths ``s``
    (shape (m,)) that may dip below ``margin`` between samples (their Lipschitz slack is one
    sample spacing), each refined to the exact minimum (:func:`_refine`). The free slots keep
    the earlier points ``tau`` nearest the obstacles now: a contact that moves between two
    places from round to round keeps a point at both (keeping the earliest in s instead dropped
    the older one, and the exchange cycled between the two until the rounds ran out).
    """
    E, length = len(tau), curve.length
    lo = np.flatnonzero((d < margin + (s[1] - s[0])) & np.r_[True, d[1:] <= d[:-1]] & np.r_[d[:-1] <= d[1:], True])
    pick = lo[np.argsort(d[lo])][:E]
    old = np.array([t for t in tau if t > 0])
    if old.size:
        X = curve.position(old * length)
        old = old[np.argsort(nearest_distance(obstacles, X), kind="stable")]
    new = sorted(set(old[: E - len(pick)].tolist()) | {_refine(curve, obstacles, s, i) / length for i in pick})
    out = np.zeros(E)
    out[: len(new)] = np.clip(new, 1e-12, 1 - 1e-12)[:E]
    return out


def _rows(nlp, obstacles, z, p, tau, margin):
    """The obstacle rows at the clearance points of ``z`` (the panel ends and the exchange points
    ``tau`` in use; the ``planes`` nearest obstacles of each), shape ((panels + exchange) * planes,
    ROW3_WIDTH), unused slots :data:`UNUSED_ROW3`."""
    P, E, F = nlp.panels, nlp.exchange, nlp.planes
    pts = nlp.points(z, p)
    used = np.r_[np.ones(P, dtype=bool), np.asarray(tau) > 0]  # an exchange slot at 0 is unused
    rows = np.tile(UNUSED_ROW3, (P + E, F, 1))
    dist = np.stack([o.signed_distance(pts[used]) for o in obstacles])  # (obstacles, points)
    near = np.argsort(dist, axis=0)[:F]  # the F nearest obstacles of each point
    idx = np.flatnonzero(used)
    for oi, o in enumerate(obstacles):
        hit = np.any(near == oi, axis=0)
        if np.any(hit):
            slot = np.argmax(near[:, hit] == oi, axis=0)
            rows[idx[hit], slot] = o.rows(pts[idx[hit]], margin)
    return rows.reshape(-1, ROW3_WIDTH)


#: First samples of a round's certified clearance (the second-order bound of
#: :func:`snakeopt.curve3.lipschitz_minimum` refines a contact in a few points), and the even samples
#: whose local minima place the next round's exchange points where the clearance fails.
ROUND_SAMPLES = 256
EXCHANGE_SAMPLES = 1025

#: A row counts as active where its multiplier is above ACTIVE_TOL3 and its value (a distance less
#: the margin, problem units) at most ACTIVE_SLACK3: IPOPT leaves multipliers of order mu / slack on
#: rows far from their bound, which are not contacts.
ACTIVE_TOL3 = 1e-8
ACTIVE_SLACK3 = 1e-6


def _binding(nlp, z, p, lam):
    """Which obstacle rows bind at ``z`` (multiplier and value, above), shape (n_rows,) bool."""
    if lam is None:
        return np.zeros(nlp.n_rows, dtype=bool)
    start = nlp.n_eq + nlp.n_sense + nlp.n_kappa
    return (np.abs(lam[start:]) > ACTIVE_TOL3) & (nlp.constraints(z, p)[start:] <= ACTIVE_SLACK3)


#: Rows that bind are re-linearized at each solution until the coefficients move less than this
#: (relative): a plane through the nearest point of a stale shape holds the segment off the obstacle.
SETTLED_RTOL = 1e-9


def solve_exterior3(nlp: SpatialExteriorNLP, obstacles, length, start_rotation, start_point, target_point,
                    target_tangent, z0=None, margin=0.0, kmax=math.inf, max_rounds=24, tol=1e-9, planar=False,
                    lam0=None, offset=None, goal_weight=0.0, fallback=True, tau0=None, screen=True):
    """Solve one spatial exterior segment with the clearance held between samples.

    Each round linearizes every obstacle at every clearance point (the panel ends and the exchange
    points; the ``planes`` nearest obstacles of each), solves, and certifies the result
    (:func:`snakeopt.curve3.lipschitz_minimum` over exact distances). Where the certified clearance is below
    ``margin - tol`` the exchange points move to the dense local minima of the clearance, and the
    next round begins from the solution; where it holds but rows bind, the rows are linearized
    again at the solution until the coefficients settle (:data:`SETTLED_RTOL`), so a contact ends
    on the obstacle rather than on a plane through an earlier shape's nearest point. With ``planar`` kappa2 is held at zero
    (:meth:`SpatialExteriorNLP.solve`). A free-ended NLP (the tip) takes the goal as
    ``target_point`` with ``goal_weight`` (its ``target_tangent`` is not used) and has no end
    equations to correct: its residual is 0. ``fallback`` False skips IPOPT's second try
    (:meth:`SpatialExteriorNLP.solve`): a scan that only needs to know a length fails fast.
    ``tau0`` (shape (exchange,), fractions of the length, 0 a free slot) are the first round's
    exchange points: a warm step's, where the previous step's contacts are (the result's
    ``exchange``); values outside (0, 1) free their slot. ``screen`` False skips the first round's
    equality-only screen (:meth:`SpatialExteriorNLP.solve`): a warm step whose contacts bound.
    Rows that bind are settled at once where linearizing them again at the solution gives the
    same rows (the exact rows of a sphere or a capsule's side).

    Returns
    -------
    SpatialExteriorResult

    Raises
    ------
    PlanningError
        IPOPT fails, or the clearance cannot be certified in ``max_rounds`` rounds.
    """
    t_start = time.perf_counter()
    n, E = nlp.family.count, nlp.exchange
    obstacles = tuple(obstacles)
    z = np.zeros(2 * n) if z0 is None else np.asarray(z0, dtype=float)
    tau = np.zeros(E)
    if tau0 is not None:
        given = np.asarray(tau0, dtype=float).reshape(E)
        tau = np.where((given > 0) & (given < 1), given, 0.0)
    p = nlp.pack(length, start_rotation, start_point, target_point, target_tangent, kmax, tau=tau,
                 goal_weight=goal_weight)
    if offset is not None:
        # the previous step's deferred correction: the panels' error moves little between steps
        p[nlp.layout["xT"]] += np.asarray(offset, dtype=float)[:3]
        p[nlp.layout["eshift"]] = np.asarray(offset, dtype=float)[3:]
    iters, lam, status, z_prev, exhausted = 0, lam0, "not solved", None, False
    for rnd in range(1, max_rounds + 1):
        if obstacles:
            rows = _rows(nlp, obstacles, z, p, tau, margin)
            p = nlp.with_rows(p, rows, tau)
        z, status, ok, it, lam = nlp.solve(p, z, lam, screen=screen and rnd == 1, planar=planar, fallback=fallback)
        iters += it
        if not ok:
            raise PlanningError(f"exterior segment: IPOPT {status} in round {rnd} (constraint violation "
                                f"{nlp.violation(z, p):.3e}); a finer schedule, another first guess or a "
                                f"different mode family may help")
        curve = segment_curve(nlp.family, z[:n], z[n:], length, start_point, start_rotation)
        # the corrected targets stay for the later rounds (the panels' error changes little)
        if not nlp.free_end:
            z, curve, it, lam, p = _correct(nlp, p, z, lam, curve, target_point, planar)
            iters += it
        if not obstacles:
            clearance = math.inf
            break
        clearance = lipschitz_minimum(
            curve, lambda X: nearest_distance(obstacles, X), 0.0, length, margin + 1e-6,
            tol / 10, n0=ROUND_SAMPLES, kappa=curve.kappa_bound())[0]  # resolved finer than it is held to
        bound = _binding(nlp, z, p, lam)
        settled = z_prev is not None and np.max(np.abs(z - z_prev)) <= SETTLED_RTOL * max(1.0, np.max(np.abs(z)))
        if clearance >= margin - tol and np.any(bound) and not settled:
            # the binding rows linearized again at the solution: where each comes out the same (an
            # exact row: a sphere, a capsule's round side), the next round's NLP has this solution
            # as its optimum (its other rows hold here, the segment being clear), so it is settled
            settled = np.array_equal(_rows(nlp, obstacles, z, p, tau, margin)[bound], rows[bound])
        if clearance >= margin - tol and (not np.any(bound) or settled):
            break
        z_prev = z
        if clearance >= margin - tol:
            continue  # certified, but rows bind: re-linearize at the solution until it settles
        # exchange points at the deepest local minima of EXCHANGE_SAMPLES even samples that may dip
        # below the margin between samples (their Lipschitz slack is one sample spacing)
        s = np.linspace(0.0, length, EXCHANGE_SAMPLES)
        tau = _next_exchange(curve, obstacles, tau, s, nearest_distance(obstacles, curve.position(s)), margin)
    else:
        if not clearance >= margin - tol:
            raise PlanningError(f"exterior segment: clearance {clearance:.6e} below the margin {margin:.6e} by "
                                f"{margin - clearance:.3e} after {max_rounds} rounds; more exchange points or panels "
                                f"may help")
        # certified, the contact still creeping along the obstacle (linear convergence of
        # the re-linearization): the segment is clear, its optimality not settled (settled = False)
        exhausted = True
    R_end, x_end = curve.end_pose()
    residual = 0.0
    if not nlp.free_end:
        tT = np.asarray(target_tangent, dtype=float) / np.linalg.norm(target_tangent)
        residual = max(float(np.max(np.abs(x_end - np.asarray(target_point, dtype=float)))),
                       float(np.max(np.abs(end_normals(tT) @ R_end[:, 2]))))
    active = int(np.sum(_binding(nlp, z, p, lam)))
    offset = np.concatenate([p[nlp.layout["xT"]] - np.asarray(target_point, dtype=float), p[nlp.layout["eshift"]]])
    return SpatialExteriorResult(z[:n].copy(), z[n:].copy(), True, status, iters, residual, clearance, active, rnd,
                                 time.perf_counter() - t_start, lam, offset, not exhausted, tau.copy())

"""The exterior-segment solve: modal curvature under symbolic end constraints (eqs 5, 11, 12).

An exterior segment of length ``l`` leaves a start frame (point p0, heading theta0) with local
orientation theta(u) = sum_i a_i Phi_i(u) (eqs 4-5). Its end frame relative to the start is

    theta(l)                                  = dtheta     (eq 11)
    int_0^l (sin theta(u), cos theta(u)) du  = z           (eq 12, lateral and axial components)

The position integral is evaluated symbolically by composite Gauss-Legendre quadrature of the
analytic theta, so IPOPT (or CasADi's sqpmethod) sees exact derivatives. The NLP is built once per
family, kind and solver with the segment length, the end frames, the obstacle half-planes, the
previous shape and the goal as parameters, and is solved at every time step from a warm start.

Obstacle clearance enters as half-planes n . x(u_k) >= c at the panel ends u_k: for every sample
point and each of its nearest obstacles (tunnel walls included) the plane through the nearest
obstacle point, normal to the separating direction, offset by the clearance margin. For a convex
obstacle that half-plane excludes the whole obstacle; the planner re-linearizes at the solution and
certifies the result with exact geometry (see :mod:`snakeopt.clearance`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import interrupt
from .clearance import ROW_WIDTH, UNUSED_ROW
from .errors import UnreachableError
from .pose import frame_to_world
from .modes import ModeFamily, ik_two_mode, inverse_j0, J0_FIRST_ZERO

__all__ = ["ExteriorNLP", "ExteriorParams", "ExteriorResult", "initial_guess", "coeff_scale"]


def coeff_scale(family, unit):
    """Factor from modal coefficients of a segment posed in units of the length ``unit`` to problem units.

    Curvature scales as 1 / unit, so do the coefficients of modes that are functions of u / l alone
    (``fourier``, ``legendre``, ``paper``); the ``paper-pair`` modes carry 1 / l themselves, so their
    coefficients are dimensionless.
    """
    return 1.0 if family.name == "paper-pair" else 1.0 / unit


@dataclass(frozen=True)
class ExteriorResult:
    """One exterior solve: coefficients shape (count,), solver status and figures.

    ``objective`` is the NLP's objective at the solution; ``active`` (filled by
    :func:`snakeopt.avoidance.solve_exterior`) counts the active inequality constraints;
    ``points`` (shape (exchange,)) are the clearance exchange points the solve ended at, as
    fractions of the length (they move where the parameters ``xw`` hold them stationary), and
    ``point_multipliers`` the multipliers of the equalities that hold them: zero at an optimum of
    the semi-infinite problem, nonzero where holding a point bends the shape.
    """

    coeffs: np.ndarray
    success: bool
    status: str
    iterations: int
    residual: float
    seconds: float
    multipliers: np.ndarray | None = None
    objective: float = math.nan
    active: dict | None = None
    points: np.ndarray | None = None
    point_multipliers: np.ndarray | None = None


@dataclass(frozen=True)
class ExteriorParams:
    """The parameters of one exterior solve, by name (:meth:`ExteriorNLP.pack` builds them).

    Attributes
    ----------
    length : float
        The segment's length l.
    target : ndarray, shape (3,)
        The end frame relative to the start: dtheta, lateral, axial (eqs 11-12).
    start : ndarray, shape (3,)
        The start frame: p0 (2) and theta0.
    prev : ndarray, shape (count,)
        The previous shape's coefficients (the smooth objective).
    goal : ndarray, shape (5,)
        The free tip's goal: position (2), weight, heading, heading weight.
    rows : ndarray, shape ((panels + exchange) * planes, ROW_WIDTH)
        Obstacle constraint rows (:meth:`snakeopt.clearance.Geometry.rows`), per clearance point.
    xpts : ndarray, shape (exchange, panels + 2)
        Per clearance exchange point: the panel it lies in (one-hot), then the fractions of the
        length where that panel starts and where the point is.
    kpts : ndarray, shape (kappa_exchange, 2)
        Per curvature exchange point: its fraction of the length and a weight (0: unused).
    kmax : float
        The curvature bound (1e300 for none).
    wf : float
        The objective's weight in the elastic phase.
    xw : ndarray, shape (exchange, planes)
        Per clearance exchange point one weight per row: a point with a weight is held at the
        extremum of its weighted row (see :class:`ExteriorNLP`).
    vector : ndarray
        The NLP's parameter vector p: the fields in this order, flattened (``ExteriorNLP.layout``).
    """

    length: float
    target: np.ndarray
    start: np.ndarray
    prev: np.ndarray
    goal: np.ndarray
    rows: np.ndarray
    xpts: np.ndarray
    kpts: np.ndarray
    kmax: float
    wf: float
    xw: np.ndarray
    vector: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        parts = [np.atleast_1d(np.asarray(getattr(self, name), dtype=float)).reshape(-1) for name in _PARAMS]
        object.__setattr__(self, "vector", np.concatenate(parts))


#: The fields of ExteriorParams in the order of the NLP's parameter vector.
_PARAMS = ("length", "target", "start", "prev", "goal", "rows", "xpts", "kpts", "kmax", "wf", "xw")


#: Fixed curvature-bound points per panel (the bound is linear in the coefficients, so they are cheap).
KAPPA_PER_PANEL = 8


#: Solver options of the main and equality-only NLPs, per solver: tolerances at the certificate's
#: 1e-12, warm starts that keep the previous step's multipliers.
SOLVER_OPTIONS = {
    "ipopt": {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
              "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.acceptable_iter": 0,
              "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
              "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6, "ipopt.max_iter": 200},
    "sqpmethod": {"print_time": False, "show_eval_warnings": False, "print_header": False, "print_iteration": False,
                  "print_status": False, "qpsol": "qrqp",
                  "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                    "error_on_fail": False, "max_iter": 50},
                  "tol_pr": 1e-13, "tol_du": 1e-11, "max_iter": 100, "error_on_fail": False},
}


def _parameters(n, P, E, F, K):
    """The NLP's parameter symbols in the order of :data:`_PARAMS`: name -> (symbol, slice of p)."""
    sizes = {"length": 1, "target": 3, "start": 3, "prev": n, "goal": 5, "rows": ROW_WIDTH * (P + E) * F,
             "xpts": E * (P + 2), "kpts": 2 * K, "kmax": 1, "wf": 1, "xw": E * F}
    out, k0 = {}, 0
    for name in _PARAMS:
        out[name] = (ca.SX.sym(name, sizes[name]), slice(k0, k0 + sizes[name]))
        k0 += sizes[name]
    return out


def obstacle_rows(rows, x1, x2, xp=ca):
    """Obstacle constraint values g >= 0 of rows at points (the formula of
    :meth:`snakeopt.clearance.Geometry.rows`): wc sig (|x - c| - rho) + n . x - c0.

    ``rows`` has shape (ROW_WIDTH, m), one row a column; ``x1``, ``x2`` shape (m,) or (m, 1).
    """
    wc, sig, c1, c2, rho, n1, n2, c0 = (rows[i, :].T for i in range(ROW_WIDTH))
    dist = xp.sqrt((x1 - c1) ** 2 + (x2 - c2) ** 2 + 1e-24)
    return wc * sig * (dist - rho) + n1 * x1 + n2 * x2 - c0


class _Quadrature:
    """Eq 12 by a composite Gauss-Legendre rule of ``panels`` panels of ``nodes`` nodes (symbolic).

    The running sums of the rule give the local displacement (lateral, axial) at every panel end
    (``lat_ends``, ``ax_ends``, shape (panels, 1)) and at u = l (``lat_end``, ``ax_end``); the
    nodes ``u`` and weights ``weights`` (shape (panels * nodes, 1)) serve the objective too.
    """

    def __init__(self, family, a, length, panels, nodes):
        self.family, self.a, self.length, self.panels, self.nodes = family, a, length, panels, nodes
        self.xi, self.w = np.polynomial.legendre.leggauss(nodes)
        P = panels
        frac = np.array([k + (1 + x) / 2 for k in range(P) for x in self.xi])
        self.u = length * ca.DM(frac) / P
        self.weights = length * ca.DM(np.tile(self.w, P)) / (2 * P)
        th = family.theta(self.u, length, a, ca)
        lat, ax = ca.cumsum(self.weights * ca.sin(th)), ca.cumsum(self.weights * ca.cos(th))
        ends = list(range(nodes - 1, P * nodes, nodes))
        self.lat_ends, self.ax_ends = lat[ends], ax[ends]
        self.lat_end, self.ax_end = lat[-1], ax[-1]

    def kappa(self, coeffs):
        """Curvature of ``coeffs`` at the nodes, shape (panels * nodes, 1)."""
        return self.family.kappa(self.u, self.length, coeffs, ca)

    def kappa_at(self, coeffs):
        """Curvature at u = 0 and at KAPPA_PER_PANEL evenly spaced points a panel."""
        q = KAPPA_PER_PANEL
        frac = np.array([0.0] + [k + (j + 1) / q for k in range(self.panels) for j in range(q)])
        return self.family.kappa(self.length * ca.DM(frac) / self.panels, self.length, coeffs, ca)

    def exchange(self, sel, start, tau):
        """Local displacements of the panel ends and of exchange points, shape (panels + E, 1) each.

        Exchange point e lies at the fraction ``tau[e]`` of the length in the panel ``sel[:, e]``
        (one-hot, shape (panels, E)) that starts at the fraction ``start[e]``: the running sum up
        to that panel's start plus the rule over the rest of the way.
        """
        E = int(tau.numel())
        if not E:
            return self.lat_ends, self.ax_ends
        l, xi, w = self.length, self.xi, self.w
        ua, ub = start * l, tau * l
        span = (ub - ua).T  # (1, E)
        U = ca.repmat(ua.T, self.nodes, 1) + ca.mtimes(ca.DM(1 + xi), span) / 2  # (nodes, E)
        th = self.family.theta(U, l, self.a, ca)
        Wt = ca.mtimes(ca.DM(w), span) / 2
        zero = ca.SX.zeros(1, 1)
        lat0 = ca.mtimes(ca.vertcat(zero, self.lat_ends[:-1]).T, sel)
        ax0 = ca.mtimes(ca.vertcat(zero, self.ax_ends[:-1]).T, sel)
        lat = ca.sum1(ca.vertcat(lat0, Wt * ca.sin(th)))
        ax = ca.sum1(ca.vertcat(ax0, Wt * ca.cos(th)))
        return ca.vertcat(self.lat_ends, lat.T), ca.vertcat(self.ax_ends, ax.T)


def _sip_function(family, panels, nodes):
    """The constraints at a free arc length u with their derivatives in u (see ``sensitivity``):
    ``sip(a, u, row, length, start, kmax)`` -> g_u, g_uu, g_ua, g_ul of an obstacle row, then of kappa."""
    a, u = ca.SX.sym("a", family.count), ca.SX.sym("u")
    row, length, start, kmax = ca.SX.sym("row", ROW_WIDTH), ca.SX.sym("length"), ca.SX.sym("start", 3), ca.SX.sym("kmax")
    xi, w = np.polynomial.legendre.leggauss(nodes)
    frac = np.array([k + (1 + x) / 2 for k in range(panels) for x in xi])
    th = family.theta(u * ca.DM(frac) / panels, length, a, ca)
    wt = u * ca.DM(np.tile(w, panels)) / (2 * panels)
    lu, axu = ca.sum1(wt * ca.sin(th)), ca.sum1(wt * ca.cos(th))
    x1, x2 = frame_to_world(start[:2], start[2], (lu, axu), ca)
    g_obs = obstacle_rows(row, x1, x2)
    g_kap = family.kappa(u, length, a, ca) / kmax
    outs = []
    for g in (g_obs, g_kap):
        gu = ca.jacobian(g, u)
        outs += [gu, ca.jacobian(gu, u), ca.jacobian(gu, a), ca.jacobian(gu, length)]
    return ca.Function("sip", [a, u, row, length, start, kmax], outs)


class ExteriorNLP:
    """An exterior-segment NLP, built once, solved many times (eqs 11-12).

    Parameters
    ----------
    family : ModeFamily
        The modes of eq 5.
    free_end : bool
        False for a segment between two frames (eqs 11-12 imposed); True for the tip past the last
        tunnel (no end constraint, optional goal penalty).
    objective : {"bending", "smooth"}
        ``bending``: int kappa^2 du; ``smooth``: plus ``smooth_weight`` int (kappa - kappa_prev)^2 du.
    solver : {"ipopt", "sqpmethod"}
    panels, nodes : int
        Composite Gauss-Legendre rule: ``panels`` panels of ``nodes`` nodes; the panel ends are the
        fixed clearance sample points.
    planes : int
        Obstacle constraint rows per clearance point (the nearest features).
    kappa_bound : bool
        Whether |kappa| <= max_curvature is imposed (at :data:`KAPPA_PER_PANEL` points per panel
        and at the curvature exchange points).
    exchange, kappa_exchange : int
        Slots for clearance and curvature exchange points: arc lengths between the fixed samples
        where the semi-infinite constraints are imposed (worst points found after a solve).

    Notes
    -----
    The parameters of a solve are an :class:`ExteriorParams` (:meth:`pack`); the NLP's parameter
    vector is its ``vector``, laid out as :attr:`layout` says (name -> slice). A clearance exchange
    point with a weight in ``xw`` is *held*: its fraction of the length is a variable of the main
    solve, constrained to the extremum of the weighted row, d g / d tau = 0 -- the local reduction
    of the semi-infinite constraint; a point without is fixed at its ``xpts`` fraction. Everywhere
    but the main solve (the elastic phase, the constraint values, the KKT sensitivity) the point is
    where ``xpts`` puts it, so parameters repacked with the solved points describe the solution.

    Constraint order: eqs 11-12 (``n_eq``), curvature at the fixed points and then the exchange
    points (``n_kappa``), then the obstacle rows (``n_rows``).
    """

    def __init__(self, family: ModeFamily, free_end=False, objective="bending", solver="ipopt",
                 panels=8, nodes=6, planes=2, kappa_bound=True, smooth_weight=1.0, exchange=12,
                 kappa_exchange=24):
        if solver not in SOLVER_OPTIONS:
            raise ValueError(f"unknown solver {solver!r}; expected 'ipopt' or 'sqpmethod'")
        self.family, self.free_end, self.objective, self.solver = family, free_end, objective, solver
        self.panels, self.nodes, self.planes, self.kappa_bound = panels, nodes, planes, kappa_bound
        self.exchange, self.kappa_exchange = exchange, kappa_exchange
        n, P, E, F = family.count, panels, exchange, planes
        sym = _parameters(n, P, E, F, kappa_exchange)
        self.layout = {name: sl for name, (_, sl) in sym.items()}
        P_all = ca.vertcat(*[s for s, _ in sym.values()])
        a, length, target, start = ca.SX.sym("a", n), sym["length"][0], sym["target"][0], sym["start"][0]
        kmax, xpts = sym["kmax"][0], sym["xpts"][0]
        quad = _Quadrature(family, a, length, P, nodes)

        # objective: int kappa^2 du (plus the smooth term), by the composite rule
        kap = quad.kappa(a)
        f = ca.sum1(quad.weights * kap**2)
        if objective == "smooth":
            f += smooth_weight * ca.sum1(quad.weights * (kap - quad.kappa(sym["prev"][0])) ** 2)
        # clearance points: the panel ends (fixed) and the exchange points, at tau (a variable of the
        # main solve, the parameter tbs everywhere else)
        tau = ca.SX.sym("tau", E)
        X = ca.reshape(xpts, P + 2, E)  # column e: panel one-hot (P), panel start, point (fractions)
        tbs = X[P + 1, :].T
        lat, ax = quad.exchange(X[:P, :], X[P, :].T, tau)
        th_end = family.theta(length, length, a, ca)
        eq = []
        if not free_end:
            if family.name == "paper":
                # eq 24's single mode keeps eq 11 and the lateral part of eq 12 by symmetry; only the
                # axial distance (eq 21) is a constraint (the others would be zero rows, breaking LICQ)
                eq = [quad.ax_end - target[2]]
            else:
                eq = [th_end - target[0], quad.lat_end - target[1], quad.ax_end - target[2]]  # eqs 11, 12
        else:
            goal = sym["goal"][0]
            gx, gy = frame_to_world(start[:2], start[2], (quad.lat_end, quad.ax_end), ca)
            f += goal[2] * ((gx - goal[0]) ** 2 + (gy - goal[1]) ** 2)
            f += goal[4] * (start[2] + th_end - goal[3]) ** 2
        self.n_eq = len(eq)
        # curvature at 0, KAPPA_PER_PANEL points a panel, then the weighted exchange points
        kp = ca.reshape(sym["kpts"][0], 2, kappa_exchange)
        kap_pts = ca.vertcat(quad.kappa_at(a), kp[1, :].T * family.kappa(kp[0, :].T * length, length, a, ca))
        self.n_kappa_fixed = 1 + P * KAPPA_PER_PANEL
        kap_g = kap_pts / kmax if kappa_bound else ca.SX(0, 1)
        self.n_kappa = int(kap_g.numel())
        x1, x2 = frame_to_world(start[:2], start[2], (lat, ax), ca)
        obs_tau = obstacle_rows(ca.reshape(sym["rows"][0], ROW_WIDTH, (P + E) * F), ca.vec(ca.repmat(x1.T, F, 1)),
                                ca.vec(ca.repmat(x2.T, F, 1)))
        self.n_rows = int(obs_tau.numel())
        # local reduction of the semi-infinite constraint: an exchange point that tracks a contact
        # (weights xw on its rows, summing to 1) is a variable held at the extremum of its row,
        # d g / d tau = 0, so the solve ends with the point on the contact; the others are fixed,
        # tau = tb. At the optimum the multipliers of these equalities vanish (lambda g_tau = 0
        # there), so the NLP's multipliers are those of the semi-infinite problem.
        # (each exchange row depends on its own point's tau alone: one forward sweep gives them all)
        xw = ca.reshape(sym["xw"][0], F, E)
        d_tau = ca.reshape(ca.jtimes(obs_tau[P * F:], tau, ca.DM.ones(E)), F, E) if E else ca.SX(F, 0)
        d = wsum = 0
        for r in range(F):
            d, wsum = d + xw[r, :] * d_tau[r, :], wsum + xw[r, :]
        stat = (d + (1 - wsum) * (tau - tbs).T).T if E else ca.SX(0, 1)
        self.n_stat = E
        g_tau = ca.vertcat(*eq, kap_g, obs_tau)
        g_all = ca.substitute(g_tau, tau, tbs) if E else g_tau
        obs_g = g_all[self.n_eq + self.n_kappa:]
        self._lbg = np.array([0.0] * self.n_eq + [-1.0] * self.n_kappa + [0.0] * self.n_rows)
        self._ubg = np.array([0.0] * self.n_eq + [1.0] * self.n_kappa + [math.inf] * self.n_rows)
        opts = SOLVER_OPTIONS[solver]
        self._solver = ca.nlpsol("exterior", solver, {"x": ca.vertcat(a, tau), "p": P_all, "f": f,
                                                      "g": ca.vertcat(g_tau, stat)}, opts)
        # the same NLP with only the equality constraints (eqs 11-12): when every inequality is
        # inactive at its optimum, that optimum is also a KKT point of the full NLP (zero multipliers
        # for the inequalities), and it is found in fewer, cheaper iterations
        nlp_eq = {"x": a, "p": P_all, "f": f, "g": g_all[: self.n_eq]} if self.n_eq else {"x": a, "p": P_all, "f": f}
        self._solver_eq = ca.nlpsol("exterior_eq", solver, nlp_eq, opts)
        # the elastic phase: every inequality relaxed by one shared amount t >= 0, minimized (with
        # the objective as a small tie-break); feasible from any start, t = 0 exactly when the
        # constraints as linearized can all be met (the way out of a penetrating start)
        t = ca.SX.sym("t")
        kg = g_all[self.n_eq: self.n_eq + self.n_kappa]
        g_el = ca.vertcat(*eq, kg + t, kg - t, obs_g + t)
        self._lbg_el = np.array([0.0] * self.n_eq + [-1.0] * self.n_kappa + [-math.inf] * self.n_kappa
                                + [0.0] * self.n_rows)
        self._ubg_el = np.array([0.0] * self.n_eq + [math.inf] * self.n_kappa + [1.0] * self.n_kappa
                                + [math.inf] * self.n_rows)
        # built on first use (most segments never need it; building costs a sixth of the NLP's)
        self._elastic_nlp = {"x": ca.vertcat(a, t), "p": P_all, "f": t + sym["wf"][0] * f, "g": g_el}
        self._objective = ca.Function("objective", [a, P_all], [f])
        self._ineq = ca.Function("ineq", [a, P_all], [g_all[self.n_eq:]])
        # KKT derivatives for the sensitivity of the optimum to the parameters (implicit function
        # theorem on grad_a L = 0, g_active = 0); CasADi differentiates the same expressions
        lam = ca.SX.sym("lam", g_all.numel())
        dP = ca.SX.sym("dP", P_all.numel())
        grad_l = ca.gradient(f + ca.dot(lam, g_all), a)
        self._kkt = ca.Function("kkt", [a, lam, P_all, dP], [ca.jacobian(grad_l, a), ca.jacobian(g_all, a),
                                                             ca.jtimes(grad_l, P_all, dP), ca.jtimes(g_all, P_all, dP)])
        end = ca.vertcat(th_end, quad.lat_end, quad.ax_end)
        self._end_jac = ca.Function("end_jac", [a, P_all, dP], [ca.jacobian(end, a), ca.jtimes(end, P_all, dP)])
        # the same formulas, as functions for the planner: panel-end world positions, end pose
        self._points = ca.Function("points", [a, P_all], [ca.horzcat(x1[:P], x2[:P])])
        self._end = ca.Function("end", [a, P_all], [end])
        self._sip = _sip_function(family, P, nodes)

    # -- parameters ----------------------------------------------------------------------------
    def pack(self, length, target=(0.0, 0.0, 0.0), start=(0.0, 0.0, 0.0), prev=None, goal=None,
             rows=None, xpts=None, kpts=None, kmax=math.inf, wf=0.0, xw=None) -> ExteriorParams:
        """The parameters of one solve, unused parts filled in (see :class:`ExteriorParams`)."""
        n, P, E, F = self.family.count, self.panels, self.exchange, self.planes
        prev = np.zeros(n) if prev is None else prev
        goal = (0.0, 0.0, 0.0, 0.0, 0.0) if goal is None else goal
        rows = self.unused_rows() if rows is None else rows
        xpts = self.unused_exchange() if xpts is None else xpts
        kpts = np.zeros((self.kappa_exchange, 2)) if kpts is None else kpts
        xw = np.zeros((E, F)) if xw is None else xw
        f = lambda v, shape: np.asarray(v, dtype=float).reshape(shape)  # noqa: E731
        return ExteriorParams(float(length), f(target, 3), f(start, 3), f(prev, n), f(goal, 5),
                              f(rows, ((P + E) * F, ROW_WIDTH)), f(xpts, (E, P + 2)), f(kpts, (self.kappa_exchange, 2)),
                              float(kmax) if math.isfinite(kmax) else 1e300, float(wf), f(xw, (E, F)))

    def _direction(self, dlength, dtarget=None, dprev=None):
        """The parameter-vector direction of a change ``dlength`` of the length (and ``dtarget``,
        shape (3,), of the end frame relative to the start, ``dprev``, shape (count,), of the smooth
        objective's reference shape: the approach phase's moving end and reference)."""
        dp = np.zeros(self.layout["xw"].stop)
        dp[self.layout["length"]] = dlength
        if dtarget is not None:
            dp[self.layout["target"]] = dtarget
        if dprev is not None:
            dp[self.layout["prev"]] = dprev
        return dp

    def unused_rows(self):
        """Constraint rows that never bind (g = 1), shape ((panels + exchange) * planes, ROW_WIDTH)."""
        return np.tile(UNUSED_ROW, ((self.panels + self.exchange) * self.planes, 1))

    def unused_exchange(self):
        """Exchange-point parameters of unused slots (at u = 0), shape (exchange, panels + 2)."""
        x = np.zeros((self.exchange, self.panels + 2))
        x[:, 0] = 1.0
        return x

    def exchange_params(self, u, length):
        """Parameters of exchange points at local arc lengths ``u`` (shape (k,), k <= exchange)."""
        x = self.unused_exchange()
        for e, ue in enumerate(np.asarray(u, dtype=float)):
            k = min(int(ue / length * self.panels), self.panels - 1)
            x[e] = 0.0
            x[e, k] = 1.0
            x[e, self.panels:] = (k / self.panels, ue / length)
        return x

    def sample_points(self, coeffs, p):
        """World positions of the fixed clearance sample points (panel ends), shape (panels, 2)."""
        return np.array(self._points(coeffs, p.vector))

    def end_pose(self, coeffs, p):
        """(dtheta, lateral, axial) at u = l by this NLP's own quadrature."""
        return np.array(self._end(coeffs, p.vector)).ravel()

    def objective_value(self, coeffs, p) -> float:
        """The objective at ``coeffs``."""
        return float(self._objective(coeffs, p.vector))

    def inequalities(self, coeffs, p):
        """Curvature then obstacle-row constraint values, shape (n_kappa + n_rows,)."""
        return np.array(self._ineq(coeffs, p.vector)).ravel()

    def sensitivity(self, coeffs, lam, p, dlength, active_tol=1e-8, dtarget=None, dprev=None):
        """da*/dd: the derivative of the optimum when the length changes by ``dlength`` per unit depth
        (and the end frame relative to the start by ``dtarget``, shape (3,): dtheta, lateral, axial;
        the smooth objective's reference by ``dprev``, shape (count,)).

        Differentiates the KKT conditions of the active set (eqs 11-12 and any active inequality):
        [H J^T; J 0] [da; dlam] = -[dgradL/dp . dp; dg/dp . dp]. For the bending objective the
        exterior shape is a function of depth alone, and this is its rate (eqs 13-16).

        An active clearance or curvature constraint stands for the semi-infinite one: it holds at
        the extremum u* of g(a, u) over the arc length, and u* moves with a and with the length.
        The reduced constraint g*(a, l) = g(a, u*(a, l), l) has the gradient g_a (g_u = 0 at u*)
        but the Hessian g_aa - g_au g_au^T / g_uu and the mixed derivative g_al - g_au g_ul / g_uu
        (u absolute), where the NLP's point, a fixed fraction tau of the length, has g_aa and
        g_al + tau g_au. Those differences, times the multiplier, are added for every active
        constraint at an interior extremum (found from the NLP's point by Newton steps on g_u = 0).
        Every other parameter is held (without ``dtarget`` the segment's ends are fixed in its own
        frame); the obstacle rows depend on neither the end frame nor the reference, so ``dtarget``
        enters through eqs 11-12 alone and ``dprev`` through the objective alone.
        """
        H, J, Lp, Gp = (np.array(m) for m in self._kkt(coeffs, lam, p.vector,
                                                          self._direction(dlength, dtarget, dprev)))
        Lp = Lp.ravel().copy()
        lam = np.asarray(lam, dtype=float)
        active = np.zeros(J.shape[0], dtype=bool)
        active[: self.n_eq] = True
        active[self.n_eq:] = np.abs(lam[self.n_eq:]) > active_tol
        for i in np.flatnonzero(active[self.n_eq:]):
            corr = self._extremum_terms(coeffs, p, i)
            if corr is not None:
                gau, guu, gul, u = corr
                H -= lam[self.n_eq + i] * np.outer(gau, gau) / guu
                # the NLP's point moves with the length (u = tau l), the extremum by du*/dl = -g_ul / g_uu
                Lp -= lam[self.n_eq + i] * gau * (gul / guu + u / p.length) * dlength
        JA = J[active]
        n, m = H.shape[0], JA.shape[0]
        K = np.zeros((n + m, n + m))
        K[:n, :n], K[:n, n:], K[n:, :n] = H, JA.T, JA
        rhs = -np.concatenate([Lp, Gp.ravel()[active]])
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        return sol[:n]

    def extremum(self, coeffs, p, u, row, kappa=False, steps=8):
        """The extremum of an obstacle row's g (or of kappa, with ``kappa``) in the arc length near
        ``u``: Newton steps on g_u = 0 with exact derivatives; None if g_uu vanishes."""
        l, start, kmax = p.length, p.start, p.kmax
        for _ in range(steps):
            out = self._sip(coeffs, u, row, l, start, kmax)
            gu, guu = (float(np.array(v).item()) for v in (out[4:6] if kappa else out[:2]))
            if guu == 0.0:
                return None
            step = gu / guu
            u -= step
            if abs(step) <= 1e-14 * l:
                break
        return u

    def _extremum_terms(self, coeffs, p, i):
        """(g_au, g_uu, g_ul, u*) of inequality ``i`` (curvature, then rows) at its extremum, or None
        where it holds at a fixed point (a segment end) rather than at an interior extremum."""
        l, start, kmax = p.length, p.start, p.kmax
        P, F = self.panels, self.planes
        if i < self.n_kappa:
            kappa, row = True, np.zeros(ROW_WIDTH)
            if i < self.n_kappa_fixed:
                if i in (0, self.n_kappa_fixed - 1):
                    return None  # the segment's ends: fixed points, not extrema
                u = i * l / (KAPPA_PER_PANEL * P)
            else:
                e = i - self.n_kappa_fixed
                u = float(p.kpts[e, 0]) * l
        else:
            kappa, r = False, i - self.n_kappa
            q = r // F
            row = p.rows[r]
            if q < P:
                u = (q + 1) * l / P
            else:
                u = float(p.xpts[q - P, P + 1]) * l
        u0 = u
        u = self.extremum(coeffs, p, u, row, kappa)
        if u is None:
            return None
        if not (0.0 < u < l) or abs(u - u0) > l / P:
            return None
        out = [np.array(v, dtype=float) for v in self._sip(coeffs, u, row, l, start, kmax)]
        gu, guu, gau, gul = out[4:] if kappa else out[:4]
        return gau.ravel(), guu.item(), gul.item(), u

    def end_jacobians(self, coeffs, p, dlength):
        """Derivatives of (dtheta, lateral, axial) at u = l: the Jacobian w.r.t. the coefficients
        (shape (3, count)) and the derivative when the length changes by ``dlength`` (shape (3,))."""
        Ja, Jp = self._end_jac(coeffs, p.vector, self._direction(dlength))
        return np.array(Ja), np.array(Jp).ravel()

    def end_rate(self, coeffs, rate, p, dlength):
        """d/dd of (dtheta, lateral, axial) at u = l for coefficient rate ``rate`` (eqs 13-14)."""
        Ja, Jp = self.end_jacobians(coeffs, p, dlength)
        return Ja @ rate + Jp

    # -- solve ---------------------------------------------------------------------------------
    def solve(self, p, x0, lam_g0=None, screen=True) -> ExteriorResult:
        """Solve from the initial guess ``x0`` (shape (count,)) with parameters ``p``.

        With ``screen`` the equality-constrained NLP is solved first and its optimum is accepted
        when it satisfies every inequality (curvature bound, obstacle rows): it is then a KKT
        point of the full NLP with zero inequality multipliers. Otherwise the full NLP is solved.
        """
        t0 = time.perf_counter()
        lb_in, ub_in = self._lbg[self.n_eq:], self._ubg[self.n_eq:]
        if screen and lb_in.size:
            res = self._run(self._solver_eq, p, x0, None if lam_g0 is None else lam_g0[: self.n_eq],
                            self._lbg[: self.n_eq], self._ubg[: self.n_eq])
            x = res[0]
            gi = self.inequalities(x, p)
            if res[2] and np.all(gi >= lb_in - 1e-12) and np.all(gi <= ub_in + 1e-12):
                lam = np.zeros(self._lbg.size)
                lam[: self.n_eq] = res[4]
                return ExteriorResult(x, True, res[1], res[3], res[5], time.perf_counter() - t0, lam,
                                      self.objective_value(x, p))
        n, E, P = self.family.count, self.exchange, self.panels
        tb = p.xpts[:, P + 1] if E else np.zeros(0)
        # the exchange points' variables: fixed (tau = tb) unless held stationary, then within a
        # panel either side of the panel their quadrature starts from
        xp = p.xpts
        held = p.xw.sum(axis=1) > 0
        lbx = np.concatenate([np.full(n, -np.inf), np.where(held, np.maximum(0.0, xp[:, P] - 1.0 / P), -1.0)])
        ubx = np.concatenate([np.full(n, np.inf), np.where(held, np.minimum(1.0, xp[:, P] + 2.0 / P), 2.0)])
        lam0 = None if lam_g0 is None else np.concatenate([np.asarray(lam_g0, dtype=float)[: self._lbg.size],
                                                          np.zeros(self.n_stat)])
        z0 = np.concatenate([np.asarray(x0, dtype=float), np.clip(tb, lbx[n:], ubx[n:])])
        z, status, ok, iters, lam, residual = self._run(
            self._solver, p, z0, lam0, np.concatenate([self._lbg, np.zeros(self.n_stat)]),
            np.concatenate([self._ubg, np.zeros(self.n_stat)]), lbx, ubx)
        x, mu, lam = z[:n], lam[self._lbg.size:], lam[: self._lbg.size]
        return ExteriorResult(x, ok, status, iters, residual, time.perf_counter() - t0, lam,
                              self.objective_value(x, p) if np.all(np.isfinite(x)) else math.nan, points=z[n:],
                              point_multipliers=mu)

    @functools.cached_property
    def _solver_el(self):
        opts = {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": 1e-11, "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 500}
        return ca.nlpsol("exterior_elastic", "ipopt", self._elastic_nlp, opts)

    def solve_elastic(self, p, x0):
        """The elastic phase from ``x0``: returns (coeffs, t, status, iterations, constraint values).

        Minimizes the largest violation t of the inequalities (curvature, obstacle rows) under the
        end constraints, with ``p``'s ``wf`` times the objective as a tie-break. The constraint
        values are those of the ordinary NLP at the result (curvature, then rows).
        """
        out = self._solver_el(x0=np.append(np.asarray(x0, dtype=float), 1.0), p=p.vector, lbg=self._lbg_el,
                              ubg=self._ubg_el, lbx=np.append(np.full(self.family.count, -np.inf), 0.0))
        interrupt.check()
        st = self._solver_el.stats()
        z = np.array(out["x"]).ravel()
        x, t = z[:-1], float(z[-1])
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(z)))
        return x, t if ok else math.inf, str(st.get("return_status", "unknown")), int(st.get("iter_count", -1)), \
            self.inequalities(x, p)

    def _run(self, solver, p, x0, lam_g0, lbg, ubg, lbx=None, ubx=None):
        args = {"x0": x0, "p": p.vector}
        if lbx is not None:
            args.update(lbx=lbx, ubx=ubx)
        if lbg.size:
            args.update(lbg=lbg, ubg=ubg)
            if lam_g0 is not None and self.solver == "ipopt":
                args["lam_g0"] = lam_g0
        out = solver(**args)
        interrupt.check()
        st = solver.stats()
        x = np.array(out["x"]).ravel()
        g = np.array(out["g"]).ravel() if lbg.size else np.zeros(0)
        viol = np.concatenate([lbg - g, g - ubg])
        residual = float(np.max(np.abs(g[: self.n_eq]))) if self.n_eq else 0.0
        infeas = float(max(0.0, np.max(viol))) if viol.size else 0.0
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(x))) and infeas <= 1e-8
        lam = np.array(out["lam_g"]).ravel() if lbg.size else np.zeros(0)
        return x, str(st.get("return_status", "unknown")), ok, int(st.get("iter_count", -1)), lam, max(residual, infeas)


def initial_guess(family: ModeFamily, length: float, target, branch=+1, periods=1) -> np.ndarray:
    """A buckled first guess for a two-ended segment (a straight start is degenerate for eq 12).

    The target position, scaled to unit length, is reached by the closed form of eqs 6-8 when it can
    be; otherwise by the single mode of eq 24 at the same axial distance. The resulting curvature is
    projected (least squares) onto ``family``.

    With ``periods`` = k the same participation factors are spread over k periods,
    kappa = (2 pi k / l)(a1 cos(2 pi k u / l) + a2 sin(2 pi k u / l)): theta returns to its start
    value after every period, so each period is the one-period shape scaled by 1/k and the k of them
    reach the same end point, with 1/k of the lateral reach.

    Parameters
    ----------
    target : array_like, shape (3,)
        (dtheta, lateral, axial) of the end frame.
    """
    dth, lat, ax = (float(v) for v in target)
    xs, ys = lat / length, ax / length
    u = np.linspace(0.0, length, 400)
    try:
        a1, a2 = ik_two_mode(xs, ys, branch)
        w = 2 * math.pi * periods / length
        kap = w * (a1 * np.cos(w * u) + a2 * np.sin(w * u))
    except UnreachableError:
        r = min(max(math.hypot(xs, ys), 1e-3), 0.999)
        amp = branch * inverse_j0(r, J0_FIRST_ZERO)
        w = 2 * math.pi * periods / length
        kap = w * amp * np.cos(w * u)
    kap = kap + dth / length  # a constant bend toward the requested heading change
    if family.name == "paper":
        return np.array([float(np.mean(kap * np.cos(2 * math.pi * u / length)) * 2)])
    B = np.array([np.broadcast_to(b, u.shape) for b in family.basis(u, length)]).T
    coeffs, *_ = np.linalg.lstsq(B, kap, rcond=None)
    return coeffs

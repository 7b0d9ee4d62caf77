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

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import UnreachableError
from .modes import ModeFamily, ik_two_mode, inverse_j0, J0_FIRST_ZERO

__all__ = ["ExteriorNLP", "ExteriorResult", "initial_guess", "relative_pose", "frame_to_world", "wrap_angle"]


def wrap_angle(a):
    """Angle wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def relative_pose(p0, th0, p1, th1):
    """Pose 1 in the frame of pose 0: (lateral, axial) shape (2,) and dtheta wrapped to (-pi, pi].

    The frame's axial axis is the tangent (sin th0, cos th0), its lateral axis the right-hand normal
    (cos th0, -sin th0), so a curve with local orientation theta(u) starting there has local
    displacement int (sin theta, cos theta), exactly eq 12.
    """
    d = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    lat = d[0] * math.cos(th0) - d[1] * math.sin(th0)
    ax = d[0] * math.sin(th0) + d[1] * math.cos(th0)
    return np.array([lat, ax]), wrap_angle(th1 - th0)


def frame_to_world(p0, th0, local, xp=np):
    """World coordinates of local (lateral, axial) displacements; works on CasADi expressions."""
    c, s = xp.cos(th0), xp.sin(th0)
    return p0[0] + local[0] * c + local[1] * s, p0[1] - local[0] * s + local[1] * c


@dataclass(frozen=True)
class ExteriorResult:
    """One exterior solve: coefficients shape (count,), solver status and figures."""

    coeffs: np.ndarray
    success: bool
    status: str
    iterations: int
    residual: float
    seconds: float
    multipliers: np.ndarray | None = None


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
        clearance sample points.
    planes : int
        Obstacle half-planes per sample point.
    kappa_bound : bool
        Whether |kappa| <= max_curvature is imposed (at the panel ends and midpoints).
    """

    def __init__(self, family: ModeFamily, free_end=False, objective="bending", solver="ipopt",
                 panels=8, nodes=6, planes=2, kappa_bound=True, smooth_weight=1.0):
        self.family, self.free_end, self.objective, self.solver = family, free_end, objective, solver
        self.panels, self.nodes, self.planes, self.kappa_bound = panels, nodes, planes, kappa_bound
        n = family.count
        a = ca.SX.sym("a", n)
        length = ca.SX.sym("length")
        target = ca.SX.sym("target", 3)  # dtheta, lateral, axial
        start = ca.SX.sym("start", 3)  # p0 (2), theta0
        prev = ca.SX.sym("prev", n)
        goal = ca.SX.sym("goal", 5)  # position (2), weight, heading, heading weight
        hp = ca.SX.sym("hp", 3 * panels * planes)  # (n1, n2, c) per plane
        kmax = ca.SX.sym("kmax")
        params = [length, target, start, prev, goal, hp, kmax]
        self._sizes = [int(p.numel()) for p in params]

        xi, w = np.polynomial.legendre.leggauss(nodes)
        lat = ax = 0
        energy = change = 0
        pts = []
        kap_pts = []
        for k in range(panels):
            for j in range(nodes):
                u = length * (k + (1 + xi[j]) / 2) / panels
                wt = length * w[j] / (2 * panels)
                th = family.theta(u, length, a, ca)
                lat += wt * ca.sin(th)
                ax += wt * ca.cos(th)
                kap = family.kappa(u, length, a, ca)
                energy += wt * kap**2
                if objective == "smooth":
                    change += wt * (kap - family.kappa(u, length, prev, ca)) ** 2
            pts.append((lat, ax))  # local displacement at the end of panel k (eq 12 up to u_k)
            kap_pts += [family.kappa(length * (k + 0.5) / panels, length, a, ca),
                        family.kappa(length * (k + 1.0) / panels, length, a, ca)]
        kap_pts.insert(0, family.kappa(0 * length, length, a, ca))
        th_end = family.theta(length, length, a, ca)
        f = energy + (smooth_weight * change if objective == "smooth" else 0)
        g, lbg, ubg = [], [], []
        if not free_end:
            if family.name == "paper":
                # eq 24's single mode keeps eq 11 and the lateral part of eq 12 by symmetry; only the
                # axial distance (eq 21) is a constraint (the others would be zero rows, breaking LICQ)
                eq = [ax - target[2]]
            else:
                eq = [th_end - target[0], lat - target[1], ax - target[2]]  # eqs 11, 12
            g += eq
            self.n_eq = len(eq)
        else:
            self.n_eq = 0
            gx, gy = frame_to_world(start[:2], start[2], (lat, ax), ca)
            f += goal[2] * ((gx - goal[0]) ** 2 + (gy - goal[1]) ** 2)
            f += goal[4] * (start[2] + th_end - goal[3]) ** 2
        lbg += [0.0] * self.n_eq
        ubg += [0.0] * self.n_eq
        self.n_kappa = 0
        if kappa_bound:
            for kp in kap_pts:
                g += [kp / kmax]
            self.n_kappa = len(kap_pts)
            lbg += [-1.0] * self.n_kappa
            ubg += [1.0] * self.n_kappa
        # obstacle half-planes at the panel ends (the end point of a two-ended segment is the fixed
        # tunnel entrance and is left out)
        world = [frame_to_world(start[:2], start[2], p, ca) for p in pts]
        m = 0
        for k in range(panels):
            for _ in range(planes):
                n1, n2, c = hp[3 * m], hp[3 * m + 1], hp[3 * m + 2]
                g.append(n1 * world[k][0] + n2 * world[k][1] - c)
                m += 1
        self.n_planes = panels * planes
        lbg += [0.0] * self.n_planes
        ubg += [ca.inf] * self.n_planes
        self._lbg, self._ubg = np.array(lbg), np.array(ubg, dtype=float)
        nlp = {"x": a, "p": ca.vertcat(*params), "f": f, "g": ca.vertcat(*g)}
        if solver == "ipopt":
            opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                    "ipopt.constr_viol_tol": 1e-12, "ipopt.acceptable_iter": 0,
                    "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                    "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6,
                    "ipopt.max_iter": 200}
        elif solver == "sqpmethod":
            opts = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
                    "qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                                       "error_on_fail": False},
                    "tol_pr": 1e-13, "tol_du": 1e-11, "max_iter": 100, "error_on_fail": False}
        else:
            raise ValueError(f"unknown solver {solver!r}; expected 'ipopt' or 'sqpmethod'")
        self._solver = ca.nlpsol("exterior", solver, nlp, opts)
        # the same NLP with only the equality constraints (eqs 11-12): when every inequality is
        # inactive at its optimum, that optimum is also a KKT point of the full NLP (zero multipliers
        # for the inequalities), and it is found in fewer, cheaper iterations
        g_all = ca.vertcat(*g)
        nlp_eq = {"x": a, "p": nlp["p"], "f": f, "g": g_all[: self.n_eq]} if self.n_eq else {"x": a, "p": nlp["p"], "f": f}
        self._solver_eq = ca.nlpsol("exterior_eq", solver, nlp_eq, opts)
        self._ineq = ca.Function("ineq", [a, nlp["p"]], [g_all[self.n_eq:]])
        self._eq_first = True
        # KKT derivatives for the sensitivity of the optimum to the parameters (implicit function
        # theorem on grad_a L = 0, g_active = 0); CasADi differentiates the same expressions
        lam = ca.SX.sym("lam", g_all.numel())
        P = nlp["p"]
        grad_l = ca.gradient(f + ca.dot(lam, g_all), a)
        self._kkt = ca.Function("kkt", [a, lam, P], [ca.jacobian(grad_l, a), ca.jacobian(g_all, a),
                                                     ca.jacobian(grad_l, P), ca.jacobian(g_all, P)])
        self._end_jac = ca.Function("end_jac", [a, P], [ca.jacobian(ca.vertcat(th_end, lat, ax), a),
                                                        ca.jacobian(ca.vertcat(th_end, lat, ax), P)])
        # the same formulas, as functions for the planner: sample-point world positions, end pose
        self._points = ca.Function("points", [a, ca.vertcat(*params)],
                                   [ca.horzcat(*[ca.vertcat(*p) for p in world]).T])
        self._end = ca.Function("end", [a, ca.vertcat(*params)], [ca.vertcat(th_end, lat, ax)])
        self._last_lam = None

    # -- parameters ----------------------------------------------------------------------------
    def pack(self, length, target=(0.0, 0.0, 0.0), start=(0.0, 0.0, 0.0), prev=None, goal=None,
             planes=None, kmax=math.inf):
        """The parameter vector for one solve (see the class docstring for the meaning)."""
        n = self.family.count
        prev = np.zeros(n) if prev is None else np.asarray(prev, dtype=float)
        if goal is None:
            goal = (0.0, 0.0, 0.0, 0.0, 0.0)
        if planes is None:
            planes = self.inactive_planes()
        kmax = float(kmax) if math.isfinite(kmax) else 1e300
        return np.concatenate([[length], target, start, prev, goal, np.asarray(planes).reshape(-1), [kmax]])

    def inactive_planes(self):
        """Half-planes that never bind (0 . x >= -1), shape (panels * planes, 3)."""
        hp = np.zeros((self.panels * self.planes, 3))
        hp[:, 2] = -1.0
        return hp

    def sample_points(self, coeffs, p):
        """World positions of the clearance sample points (panel ends), shape (panels, 2)."""
        return np.array(self._points(coeffs, p))

    def end_pose(self, coeffs, p):
        """(dtheta, lateral, axial) at u = l by this NLP's own quadrature."""
        return np.array(self._end(coeffs, p)).ravel()

    def sensitivity(self, coeffs, lam, p, dp, active_tol=1e-8):
        """da*/dd: the derivative of the optimum along a parameter direction ``dp`` (shape like p).

        Differentiates the KKT conditions of the active set (eqs 11-12 and any active inequality):
        [H J^T; J 0] [da; dlam] = -[dgradL/dp . dp; dg/dp . dp]. For the bending objective the
        exterior shape is a function of depth alone, and this is its rate (eqs 13-16).
        """
        H, J, Lp, Gp = (np.array(m) for m in self._kkt(coeffs, lam, p))
        lam = np.asarray(lam, dtype=float)
        active = np.zeros(J.shape[0], dtype=bool)
        active[: self.n_eq] = True
        active[self.n_eq:] = np.abs(lam[self.n_eq:]) > active_tol
        JA = J[active]
        n, m = H.shape[0], JA.shape[0]
        K = np.zeros((n + m, n + m))
        K[:n, :n], K[:n, n:], K[n:, :n] = H, JA.T, JA
        rhs = -np.concatenate([Lp @ dp, (Gp @ dp)[active]])
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        return sol[:n]

    def end_jacobians(self, coeffs, p):
        """Jacobians of (dtheta, lateral, axial) at u = l: w.r.t. the coefficients (3, count) and p (3, len(p))."""
        return tuple(np.array(m) for m in self._end_jac(coeffs, p))

    def end_rate(self, coeffs, rate, p, dp):
        """d/dd of (dtheta, lateral, axial) at u = l for coefficient rate ``rate`` (eqs 13-14)."""
        Ja, Jp = self.end_jacobians(coeffs, p)
        return Ja @ rate + Jp @ dp

    # -- solve ---------------------------------------------------------------------------------
    def solve(self, p, x0, lam_g0=None, screen=True) -> ExteriorResult:
        """Solve from the initial guess ``x0`` (shape (count,)) with parameters ``p``.

        With ``screen`` the equality-constrained NLP is solved first (unless an inequality was active
        in the previous solve) and its optimum is accepted when it satisfies every inequality
        (curvature bound, obstacle half-planes): it is then a KKT point of the full NLP with zero
        inequality multipliers. Otherwise the full NLP is solved.
        """
        t0 = time.perf_counter()
        lb_in, ub_in = self._lbg[self.n_eq:], self._ubg[self.n_eq:]
        if screen and lb_in.size and self._eq_first:
            res = self._run(self._solver_eq, p, x0, None if lam_g0 is None else lam_g0[: self.n_eq],
                            self._lbg[: self.n_eq], self._ubg[: self.n_eq])
            x = res[0]
            gi = np.array(self._ineq(x, p)).ravel()
            if res[2] and np.all(gi >= lb_in - 1e-12) and np.all(gi <= ub_in + 1e-12):
                lam = np.zeros(self._lbg.size)
                lam[: self.n_eq] = res[4]
                return ExteriorResult(x, True, res[1], res[3], res[5], time.perf_counter() - t0, lam)
        x, status, ok, iters, lam, residual = self._run(self._solver, p, x0, lam_g0, self._lbg, self._ubg)
        # try the equality-only NLP first next time unless an inequality is active now
        self._eq_first = not bool(np.any(np.abs(lam[self.n_eq:]) > 1e-8)) if lam.size else True
        return ExteriorResult(x, ok, status, iters, residual, time.perf_counter() - t0, lam)

    def _run(self, solver, p, x0, lam_g0, lbg, ubg):
        args = {"x0": x0, "p": p}
        if lbg.size:
            args.update(lbg=lbg, ubg=ubg)
            if lam_g0 is not None and self.solver == "ipopt":
                args["lam_g0"] = lam_g0
        out = solver(**args)
        st = solver.stats()
        x = np.array(out["x"]).ravel()
        g = np.array(out["g"]).ravel() if lbg.size else np.zeros(0)
        viol = np.concatenate([lbg - g, g - ubg])
        residual = float(np.max(np.abs(g[: self.n_eq]))) if self.n_eq else 0.0
        infeas = float(max(0.0, np.max(viol))) if viol.size else 0.0
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(x))) and infeas <= 1e-8
        lam = np.array(out["lam_g"]).ravel() if lbg.size else np.zeros(0)
        return x, str(st.get("return_status", "unknown")), ok, int(st.get("iter_count", -1)), lam, max(residual, infeas)


def initial_guess(family: ModeFamily, length: float, target, branch=+1) -> np.ndarray:
    """A buckled first guess for a two-ended segment (a straight start is degenerate for eq 12).

    The target position, scaled to unit length, is reached by the closed form of eqs 6-8 when it can
    be; otherwise by the single mode of eq 24 at the same axial distance. The resulting curvature is
    projected (least squares) onto ``family``.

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
        kap = (2 * math.pi / length) * (a1 * np.cos(2 * math.pi * u / length) + a2 * np.sin(2 * math.pi * u / length))
    except UnreachableError:
        r = min(max(math.hypot(xs, ys), 1e-3), 0.999)
        amp = branch * inverse_j0(r, J0_FIRST_ZERO)
        kap = (2 * math.pi / length) * amp * np.cos(2 * math.pi * u / length)
    kap = kap + dth / length  # a constant bend toward the requested heading change
    if family.name == "paper":
        return np.array([float(np.mean(kap * np.cos(2 * math.pi * u / length)) * 2)])
    B = np.array([np.broadcast_to(b, u.shape) for b in family.basis(u, length)]).T
    coeffs, *_ = np.linalg.lstsq(B, kap, rcond=None)
    return coeffs

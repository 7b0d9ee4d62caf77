"""Fitting the continuous backbone to an n-link arm (section 3, eqs 28-33).

Joint angles q = (theta_1 .. theta_n) are relative (eq 30: theta_ee = sum q); link i has absolute
heading psi_i = theta_base + q_1 + ... + q_i and length h = L / n; joint k sits at
P_k = base + h sum_{i<=k} (sin psi_i, cos psi_i) (eqs 28-29). The fitting error is eq 32:

    G = 1/2 sum_{k=1}^n |x(k h) - P_k|^2.

The seed (eq 31) puts every link along the continuous heading at its midpoint: psi_i = theta((2i-1) h/2),
so q_1 = theta(h/2) - theta_base and q_{j+1} = theta((2j+1) h/2) - theta((2j-1) h/2) + eps_j.

Linearizing P_k in eps: d P_k / d eps_m = h sum_{i=m}^{k} (cos psi_i, -sin psi_i) = (c_{m,k}, -s_{m,k}) for
m <= k with c_{r,k} = h sum_{i=r}^k cos psi_i, s_{r,k} = h sum_{i=r}^k sin psi_i, and the normal equations
of the linearized G are, for m = 1 .. n,

    sum_{p=m}^{n} [ (x_p - s_{1,p} - sum_{i=1}^p eps_i c_{i,p}) c_{m,p} - (y_p - c_{1,p} + sum_{i=1}^p eps_i s_{i,p}) s_{m,p} ] = 0

which is eq 33 with the link headings taken at the link midpoints, theta((2i-1)/2n); the printed
definitions of s_{r,k} and c_{r,k} use theta((2i+1)/2n), one link too far (an index slip). These are
exactly the Gauss-Newton equations J^T J eps = -J^T r of eq 32 at the seed (proved in the tests
against a finite-difference Jacobian). They are solved here in O(n) as a sparse KKT system in the
joint displacements, not as the dense n x n matrix.

The nonlinear fit minimizes eq 32 itself with IPOPT in joint positions (2n variables, n link-length
equalities |P_k - P_{k-1}|^2 / h^2 = 1): sparse, so the cost grows about linearly with n. The
constrained fit adds, for every link, half-planes that keep both of its end joints -- hence the
whole link segment -- on the free side of its nearest obstacles and tunnel walls, re-linearized
until the exact link-segment clearance is non-negative.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import interrupt
from .clearance import Field
from .errors import ProblemError
from .solution import FIT_METHODS, FitResult, require_curves

__all__ = ["fit", "fit_solution", "seed_angles", "joints_from_angles", "angles_from_joints", "fit_error",
           "linearized_step", "fit_frame", "METHODS", "Fitter", "beyond_limit", "JOINT_RTOL"]

METHODS = FIT_METHODS


# -- eqs 28-32 --------------------------------------------------------------------------------

def joints_from_angles(q, base=(0.0, 0.0), heading=0.0, length=1.0):
    """Joint positions P_0 .. P_n of an n-link arm (eqs 28-30), array shape (n + 1, 2)."""
    q = np.asarray(q, dtype=float)
    n = q.size
    psi = heading + np.cumsum(q)
    steps = (length / n) * np.stack([np.sin(psi), np.cos(psi)], axis=1)
    return np.vstack([np.asarray(base, dtype=float)[None, :], np.asarray(base, dtype=float) + np.cumsum(steps, axis=0)])


def angles_from_joints(P, heading=0.0, reference=None):
    """Relative joint angles q (shape (n,)) of the links between consecutive joints P (shape (n + 1, 2)).

    Absolute link headings are unwrapped toward ``reference`` (shape (n,), e.g. the seed's) when given.
    """
    d = np.diff(np.asarray(P, dtype=float), axis=0)
    psi = np.arctan2(d[:, 0], d[:, 1])
    if reference is not None:
        psi = psi + 2 * np.pi * np.round((np.asarray(reference) - psi) / (2 * np.pi))
    else:
        psi = np.unwrap(np.concatenate(([heading], psi)))[1:]
    return np.diff(np.concatenate(([heading], psi)))


def fit_error(P, targets):
    """G of eq 32 for joints P (shape (n + 1, 2), P_0 the base) and targets x(k h) (shape (n, 2))."""
    r = np.asarray(targets) - np.asarray(P)[1:]
    return 0.5 * float(np.sum(r * r))


def seed_angles(curve, n, heading=None):
    """The seed of eq 31 (eps = 0): relative joint angles, shape (n,)."""
    L = curve.length
    mid = (np.arange(n) + 0.5) * L / n
    psi = curve.theta(mid)
    h0 = curve.heading if heading is None else heading
    return np.diff(np.concatenate(([h0], psi)))


def linearized_step(q, targets, base, heading, length):
    """One linearized fit (eq 33, corrected indices): eps of shape (n,) from the angles ``q``.

    Solves min_eps sum_k |r_k - dP_k(eps)|^2 with dP_k = h sum_{i<=k} (cos psi_i, -sin psi_i) dpsi_i and
    dpsi = cumsum(eps), as a sparse KKT system in (dP, dpsi, multipliers): O(n).
    """
    q = np.asarray(q, dtype=float)
    n = q.size
    h = length / n
    P0 = joints_from_angles(q, base, heading, length)
    r = np.asarray(targets) - P0[1:]  # (n, 2)
    psi = heading + np.cumsum(q)
    nx, ny = h * np.cos(psi), -h * np.sin(psi)
    # unknowns: dP (2n: x then y), dpsi (n), mu (2n); rows: stationarity in dP (2n), in dpsi (n), constraints (2n)
    N = 5 * n
    rows, cols, vals = [], [], []

    def add(r_, c_, v_):
        rows.append(r_)
        cols.append(c_)
        vals.append(v_)

    k = np.arange(n)
    iP, iPy, ipsi, imu, imuy = 0, n, 2 * n, 3 * n, 4 * n
    # d/d dP_k: (dP_k - r_k) + mu_k - mu_{k+1} = 0
    for off, mo in ((iP, imu), (iPy, imuy)):
        add(off + k, off + k, np.ones(n))
        add(off + k, mo + k, np.ones(n))
        add(off + k[:-1], mo + k[1:], -np.ones(n - 1))
    # d/d dpsi_k: -(nx_k mu_k + ny_k muy_k) = 0
    add(ipsi + k, imu + k, -nx)
    add(ipsi + k, imuy + k, -ny)
    # constraints: dP_k - dP_{k-1} - n_k dpsi_k = 0
    for off, nn, mo in ((iP, nx, imu), (iPy, ny, imuy)):
        add(mo + k, off + k, np.ones(n))
        add(mo + k[1:], off + k[:-1], -np.ones(n - 1))
        add(mo + k, ipsi + k, -nn)
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(N, N))
    rhs = np.zeros(N)
    rhs[iP:iP + n], rhs[iPy:iPy + n] = r[:, 0], r[:, 1]
    z = spla.spsolve(A, rhs)
    dpsi = z[ipsi:ipsi + n]
    return np.diff(np.concatenate(([0.0], dpsi)))


def _targets(curve, n):
    L = curve.length
    return curve.position(np.arange(1, n + 1) * L / n)


# -- the nonlinear NLPs (built once per n) ----------------------------------------------------

class Fitter:
    """Fits one arm of ``n`` links to backbone frames; the IPOPT NLPs are built once and warm-started.

    Parameters
    ----------
    n : int
        Number of links.
    field : Field, optional
        Collision geometry for link clearances and the constrained fit.
    planes : int
        Half-planes per link in the constrained fit.
    margin : float
        What the constrained fit's links keep from obstacles and walls beyond ``radius``.
    radius : float
        The arm's radius: a fit whose links come within it of an obstacle or wall collides; the
        constrained fit keeps its links ``radius + margin`` clear.
    joint_limit : float, optional
        The largest relative joint angle |q_i| (radians) the constrained fit may use.
    """

    def __init__(self, n, field=None, planes=2, margin=1e-6, radius=0.0, joint_limit=None):
        self.n, self.field, self.k_planes = n, field, planes
        # the planes are taken at the sampled walls, the clearance is certified against the true
        # ones (the samples' sagitta subtracted): the margin covers that difference
        self.margin = margin + max((sag for _, _, sag in field.walls), default=0.0) if field is not None else margin
        self.radius = float(radius)
        self.joint_limit = None if joint_limit is None or joint_limit >= math.pi else float(joint_limit)
        self._nlp = None
        self._cnlp = None
        self._warm = {}
        self._clear_arm = None

    def _build(self, constrained):
        n = self.n
        X = ca.MX.sym("X", 2 * n)  # joints P_1..P_n as (x1, x2) pairs
        tgt = ca.MX.sym("tgt", 2 * n)
        base = ca.MX.sym("base", 2)
        h = ca.MX.sym("h")
        P = ca.reshape(X, 2, n)
        prev = ca.horzcat(base, P[:, : n - 1])
        d = P - prev
        g = [((d[0, :] ** 2 + d[1, :] ** 2) / h**2 - 1).T]  # link lengths, scaled (n)
        f = 0.5 * ca.sumsqr(X - tgt)  # eq 32
        params = [tgt, base, h]
        lbg, ubg = [0.0] * n, [0.0] * n
        if constrained and self.joint_limit is not None:
            # |q_j| <= J between link j - 1 and link j (link 0: the base's heading, unit vector bdir):
            # with |d_j| = h, d_{j-1} . d_j = h^2 cos q_j, and cos is decreasing on [0, pi]
            bdir = ca.MX.sym("bdir", 2)
            params.append(bdir)
            before = ca.horzcat(h * bdir, d[:, : n - 1])
            g.append(((before[0, :] * d[0, :] + before[1, :] * d[1, :]) / h**2).T)
            lbg += [math.cos(self.joint_limit)] * n
            ubg += [math.inf] * n
        if constrained:
            k = self.k_planes
            hp = ca.MX.sym("hp", 3, n * k)
            params.append(ca.vec(hp))
            # each plane of link j binds both end joints: P_{j-1} (prev) and P_j
            ends = []
            for e in (prev, P):
                ends.append(ca.horzcat(*[e for _ in range(k)]) if k > 1 else e)
            # order planes as [link0 plane0, link1 plane0, ..., link0 plane1, ...]
            for e in ends:
                g.append((hp[0, :] * e[0, :] + hp[1, :] * e[1, :] - hp[2, :]).T)
            lbg += [0.0] * (2 * n * k)
            ubg += [math.inf] * (2 * n * k)
        nlp = {"x": X, "p": ca.vertcat(*[ca.vec(p) for p in params]), "f": f, "g": ca.vertcat(*g)}
        opts = {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                "ipopt.constr_viol_tol": 1e-12, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 300,
                "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6 if not constrained else 1e-4,
                "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
                "ipopt.hessian_constant": "no", "expand": True}
        solver = ca.nlpsol("fit", "ipopt", nlp, opts)
        return solver, np.array(lbg), np.array(ubg, dtype=float)

    def _solve(self, constrained, tgt, base, h, x0, lam0, planes=None):
        if constrained:
            if self._cnlp is None:
                self._cnlp = self._build(True)
            solver, lbg, ubg = self._cnlp
        else:
            if self._nlp is None:
                self._nlp = self._build(False)
            solver, lbg, ubg = self._nlp
        p = [tgt.reshape(-1), base, [h]]
        if constrained and self.joint_limit is not None:
            p.append(self._bdir)
        if constrained:
            # reorder (n, k, 3) -> columns link-major within each plane slot
            p.append(np.transpose(planes, (1, 0, 2)).reshape(-1, 3).T.reshape(-1, order="F"))
        args = {"x0": x0, "p": np.concatenate(p), "lbg": lbg, "ubg": ubg}
        if lam0 is not None and lam0.size == lbg.size:
            args["lam_g0"] = lam0
        out = solver(**args)
        interrupt.check()
        st = solver.stats()
        g = np.array(out["g"]).ravel()
        viol = max(float(np.max(np.maximum(lbg - g, g - ubg), initial=0.0)), 0.0)
        # at thousands of links the last digits of G stop IPOPT with "search direction too small",
        # which is convergence to machine precision when the iterate is feasible
        ok = bool(st["success"]) or (st["return_status"] == "Search_Direction_Becomes_Too_Small" and viol < 1e-10)
        return (np.array(out["x"]).ravel(), np.array(out["lam_g"]).ravel(), ok,
                str(st["return_status"]), int(st["iter_count"]))

    # -- methods -------------------------------------------------------------------------------
    def fit(self, curve, method, base, heading, candidates=None, start=None):
        """Fit one backbone ``curve`` by ``method``; returns a :class:`FitResult`.

        Parameters
        ----------
        method : {"seed", "linear", "iterated", "nonlinear", "constrained"}
        candidates : list of ndarray, optional
            Joint angles of cheaper fits of the same frame; the nonlinear fit restarts from the best
            of them when its warm start ends in a worse local minimum, so its G is never larger.
        start : ndarray, optional
            Joint angles to start the constrained fit from (default: its previous frame's result).
        """
        n = self.n
        L = curve.length
        h = L / n
        tgt = _targets(curve, n)
        q0 = seed_angles(curve, n, heading)
        t0 = time.perf_counter()
        iters = 1
        collides = False
        if method == "seed":
            q = q0
        elif method == "linear":
            q = q0 + linearized_step(q0, tgt, base, heading, L)
        elif method == "iterated":
            q = q0.copy()
            for iters in range(1, 101):
                eps = linearized_step(q, tgt, base, heading, L)
                q = q + eps
                if np.max(np.abs(eps)) < 1e-13:
                    break
        elif method in ("nonlinear", "constrained"):
            self._bdir = np.array([math.sin(heading), math.cos(heading)])
            if method == "constrained" and start is not None and self.field is not None:
                # the eq 32 optimum already clear of everything (and within the joint limit) is also
                # the constrained optimum
                P_start = joints_from_angles(start, base, heading, L)
                if self.link_clearance(P_start) > self.radius and self.within_limit(start):
                    return self._result(start, tgt, q0, base, heading, L, time.perf_counter() - t0, 0, False,
                                        0.0)
            warm = self._warm.get(method)
            # warm start: the previous frame's corrections to its seed, applied to this frame's seed;
            # the material slides along the backbone between frames, the corrections change slowly
            qw = q0 + warm[0] if warm is not None else q0
            if method == "constrained" and start is not None:
                qw = start
            x0 = joints_from_angles(qw, base, heading, L)[1:].reshape(-1)
            lam0 = warm[1] if warm is not None else None
            if method == "nonlinear":
                x, lam, ok, status, iters = self._solve(False, tgt, base, h, x0, lam0)
                # the warm start may lead to another local minimum: restart from the best of the
                # given candidates (the linearized fits of this frame) when one of them is better
                G_warm = fit_error(np.vstack([base, x.reshape(n, 2)]), tgt) if ok else math.inf
                arms = [joints_from_angles(qc, base, heading, L) for qc in candidates or ()]
                if arms:
                    Pc = min(arms, key=lambda P: fit_error(P, tgt))
                    if fit_error(Pc, tgt) < G_warm - 1e-15:
                        x2, lam2, ok2, status2, it2 = self._solve(False, tgt, base, h, Pc[1:].reshape(-1), None)
                        iters += it2
                        if ok2 and fit_error(np.vstack([base, x2.reshape(n, 2)]), tgt) < G_warm:
                            x, lam, ok, status = x2, lam2, ok2, status2
            else:
                x, lam, ok, status, iters = self._constrained(curve, tgt, base, h, x0, lam0)
            if not ok:
                from .errors import PlanningError

                raise PlanningError(f"{method} fit of {n} links: IPOPT status {status}")
            collides = status == "no collision-free arm found"
            P_raw = np.vstack([base, x.reshape(n, 2)])
            q = angles_from_joints(P_raw, heading, reference=heading + np.cumsum(q0))
            self._warm[method] = (q - q0, lam)
        else:
            raise ValueError(f"unknown fitting method {method!r}")
        P = joints_from_angles(q, base, heading, L)  # eqs 28-30: the arm the angles describe
        recon = float(np.max(np.abs(P - P_raw))) if method in ("nonlinear", "constrained") else 0.0
        return self._result(q, tgt, q0, base, heading, L, time.perf_counter() - t0, iters, collides, recon)

    def _result(self, q, tgt, q0, base, heading, L, seconds, iters, collides, recon):
        P = joints_from_angles(q, base, heading, L)
        err = np.hypot(*(tgt - P[1:]).T)
        clear = self.link_clearance(P) if self.field is not None else math.nan
        return FitResult(q=q, joints=P, G=fit_error(P, tgt), max_error=float(err.max()), clearance=clear,
                         seconds=seconds, iterations=iters, max_eps=float(np.max(np.abs(q - q0))),
                         collides=bool(clear <= self.radius or collides) if self.field is not None else False,
                         reconstruction=recon)

    def _constrained(self, curve, tgt, base, h, x0, lam0):
        """Eq 32 with every link kept on the free side of half-planes, re-linearized until clear.

        First try: planes separating each feature from the backbone's own stretch for that link (the
        backbone is certified clear, so they are consistent), re-linearized at the links. Second try,
        when that fails: planes separating each feature from the links of the last clear arm (the
        previous frame's constrained fit), started from that arm, which satisfies them. If no clear
        arm is found the best one is returned and reported as colliding.
        """
        n = self.n
        L = curve.length
        arcs = [curve.position(np.linspace(j * L / n, (j + 1) * L / n, 12)) for j in range(n)]
        tries = [(self.link_planes(arcs, curve.position((np.arange(n) + 0.5) * L / n)), x0, lam0)]
        if self._clear_arm is not None:
            Pc = self._clear_arm
            tries.append((self.link_planes([Pc[j:j + 2] for j in range(n)]), Pc[1:].reshape(-1), None))
        total = 0
        best = (x0, lam0)
        for planes, x, lam in tries:
            for _ in range(6):
                x_new, lam_new, ok, status, it = self._solve(True, tgt, base, h, x, lam, planes)
                total += it
                if not ok:
                    break
                x, lam = x_new, lam_new
                best = (x, lam)
                P = np.vstack([base, x.reshape(n, 2)])
                if self.link_clearance(P) > self.radius:
                    self._clear_arm = P
                    return x, lam, True, status, total
                fresh = self.link_planes([P[j:j + 2] for j in range(n)])
                keep = fresh[:, :, 2] == -1.0  # keep the earlier planes where a link has no near feature
                planes = np.where(keep[:, :, None], planes, fresh)
        return best[0], best[1], True, "no collision-free arm found", total

    def link_planes(self, pieces, mids=None):
        """Half-planes (n, k, 3) keeping each link on the free side of its nearest features
        (:meth:`snakeopt.clearance.Field.nearest_planes`, offset by this fit's margin); both end
        joints of a link kept on a plane keep the whole link there. For a convex feature such as an
        arc's inner wall, the plane at the middle of a backbone stretch is the tangent that leaves the
        most room for a chord; for a clear link, its own nearest point gives a plane it satisfies."""
        return self.field.nearest_planes(pieces, self.k_planes, self.radius + self.margin, mids)

    def within_limit(self, q) -> bool:
        """Whether every |q_i| is within the joint limit (always, without one)."""
        return not beyond_limit(float(np.max(np.abs(q))), self.joint_limit)

    def link_clearance(self, P):
        """Certified clearance of the links (segments between joints) from obstacles and walls."""
        return self.field.polyline_clearance(P)


#: A joint angle counts as beyond the joint limit J when |q| > J (1 + JOINT_RTOL) (IPOPT's tolerance).
JOINT_RTOL = 1e-9


def beyond_limit(max_joint, joint_limit) -> bool:
    """Whether a largest joint angle ``max_joint`` exceeds ``joint_limit`` (None: no limit)."""
    return joint_limit is not None and max_joint > joint_limit * (1 + JOINT_RTOL)


def fit_frame(frame, n, methods=METHODS, field=None, fitter=None, base=None, heading=None):
    """Fit one frame with the seed and each method; returns dict method -> FitResult."""
    fitter = fitter or Fitter(n, field)
    c = frame.curve
    base = c.origin if base is None else base
    heading = c.heading if heading is None else heading
    out = {"seed": fitter.fit(c, "seed", base, heading)}
    for m in methods:
        cands = [out[k].q for k in ("seed", "linear", "iterated") if k in out]
        start = out["nonlinear"].q if (m == "constrained" and "nonlinear" in out) else None
        out[m] = fitter.fit(c, m, base, heading, candidates=cands, start=start)
    return out


def fit_solution(problem, solution, links=None, methods=METHODS, progress=None):
    """Fit every frame of a solution (section 3); returns (solution with ``fits``, comparison table).

    Joint velocities ``qdot`` (per unit depth) are central differences of the fitted angles along
    the frames (one-sided at the ends); the frames of the way back out (phase ``return``) are the way
    in's, fitted once, with the rates negated (per unit of the maneuver's progress).
    ``progress(k, n)`` is called after every frame.
    """
    from .errors import expect_arguments

    expect_arguments("fit", problem, solution)
    if links is not None:
        from .problem import LIMITS

        if isinstance(links, bool) or not isinstance(links, (int, np.integer)) or not 1 <= links <= LIMITS["links"]:
            raise ProblemError(f"links: expected an integer in [1, {LIMITS['links']}], found {links!r}")
    n = int(links) if links is not None else problem.links
    if not solution.frames:
        raise ProblemError("fit: the solution has no frames to fit")
    require_curves("fit", solution.frames)
    field = Field(problem)
    fitter = Fitter(n, field, radius=problem.radius, joint_limit=problem.joint_limit)
    per = {m: [] for m in ("seed",) + tuple(methods)}
    frames = []
    # the way back out (phase "return") is the way in reversed: the same shapes, the same fits, the
    # joint rates negated (per unit of the maneuver's progress, snakeopt.approach)
    way_in = [f for f in solution.frames if f.phase != "return"]
    for f in way_in:
        res = fit_frame(f, n, methods, field, fitter, problem.base_position, problem.base_heading)
        for m, r in res.items():
            per[m].append(r)
        frames.append(res)
        if progress is not None:
            progress(len(frames), len(solution.frames))
    depths = np.array([f.depth for f in way_in])
    rates = {m: np.gradient(np.array([r.q for r in per[m]]), depths, axis=0) if len(depths) > 1
             else np.zeros((1, n)) for m in methods}
    out = [replace(f, fits={m: replace(per[m][k], qdot=rates[m][k]) for m in methods}) for k, f in enumerate(way_in)]
    for j, f in enumerate(solution.frames[len(way_in):]):
        src = out[len(way_in) - 2 - j]
        out.append(replace(f, fits={m: replace(r, qdot=-r.qdot) for m, r in src.fits.items()}))
        if progress is not None:
            progress(len(out), len(solution.frames))
    table = fit_table(per, n, depths, fitter.joint_limit)
    return solution.with_frames(out), table


def fit(problem, solution, links=None, methods=METHODS):
    """Fit the discrete arm to every frame (section 3, eqs 28-33).

    Parameters
    ----------
    problem : Problem
    solution : Solution
        From :func:`snakeopt.solve`.
    links : int, optional
        Number of links n (default ``problem.links``).
    methods : tuple of str
        Any of ``"linear"`` (eq 33, one step), ``"iterated"`` (eq 33 repeated: Gauss-Newton),
        ``"nonlinear"`` (eq 32 by IPOPT), ``"constrained"`` (eq 32 with links clear of obstacles).

    Returns
    -------
    Solution
        Every frame has ``fits[method]`` -> :class:`FitResult` (q shape (n,), joints shape (n + 1, 2),
        G, max_error, clearance, qdot).
    """
    return fit_solution(problem, solution, links, methods)[0]


def fit_table(per, n, depths, joint_limit=None) -> dict:
    """The comparison table of the fits of every frame (``snakeopt fit --compare``, in the plane and in
    space): per method its largest and median G, largest error, correction to the seed, smallest
    clearance, collisions, joint angles, time and iterations.

    Parameters
    ----------
    per : dict of str to list of FitResult
        Each method's fits, one per frame, "seed" among them.
    n : int
        Links.
    depths : array_like, shape (frames,)
    joint_limit : float, optional
    """
    seed_G = np.array([r.G for r in per["seed"]])
    best_G = np.array([r.G for r in per["nonlinear"]]) if "nonlinear" in per else None
    rows = {}
    for m, rs in per.items():
        G = np.array([r.G for r in rs])
        rows[m] = {"max_G": float(G.max()), "median_G": float(np.median(G)),
                   "max_error": max(r.max_error for r in rs), "max_eps": max(r.max_eps for r in rs),
                   "min_clearance": min(r.clearance for r in rs),
                   "collisions": int(sum(r.collides for r in rs)),
                   "max_joint": max(r.max_joint for r in rs),
                   "over_joint_limit": int(sum(beyond_limit(r.max_joint, joint_limit) for r in rs)),
                   "seconds": float(sum(r.seconds for r in rs)),
                   "iterations": float(np.mean([r.iterations for r in rs])),
                   "worse_than_seed": int(np.sum(G > seed_G * (1 + 1e-12) + 1e-300)) if m != "seed" else 0,
                   "max_ratio_to_nonlinear": float(np.max(G / np.maximum(best_G, 1e-300))) if best_G is not None else None}
    collide_fixed = [k for k in range(len(depths))
                     if "constrained" in per and "nonlinear" in per
                     and per["nonlinear"][k].collides and not per["constrained"][k].collides]
    return {"links": n, "frames": len(depths), "methods": rows, "joint_limit": joint_limit,
            "per_frame": {f"{m}_G": [r.G for r in rs] for m, rs in per.items()},
            "nonlinear_collides_constrained_clear": collide_fixed}


def __getattr__(name):
    if name == "compare_table":  # moved to snakeopt.report (text, not numerics); the old name stays
        from .report import compare_table

        return compare_table
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

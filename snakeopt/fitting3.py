"""Fitting a spatial backbone to an n-link arm of universal joints (section 3, eqs 28-33, in space).

**The arm.** Link k (k = 1..n) has length h = L / n and the frame F_k = [n1 n2 t]_k; F_0 is the base
frame. Joint k turns the frame of the link before it about two of its axes, first about its n1 by
alpha_k, then about the turned n2 by beta_k:

    F_k = F_{k-1} Rx(alpha_k) Ry(beta_k),    t_k = F_k e3 = F_{k-1} (sin b, -sin a cos b, cos a cos b),

a universal joint: no roll about the link. The joints are P_0 = base, P_k = P_{k-1} + h t_k (eqs 28-29
in space) and the angles q have shape (n, 2), columns (alpha, beta), each in the frame of the link
before. alpha is the in-plane angle of a planar arm: in the frame of :func:`snakeopt.curve3.planar_frame`
(n1 = -e3, the plane's normal) a turn about n1 by alpha raises the heading by alpha (t' = cos a t -
sin a n2 = (sin(theta + a), cos(theta + a), 0)), so a planar arm has alpha_k = the planar q_k of eq 30
and beta_k = 0. Bending by kappa1 > 0 (R' = R [kappa1, kappa2, 0]^ gives t' = kappa2 n1 - kappa1 n2)
is a turn about n1 too: a positive alpha follows a positive kappa1, as a positive q follows kappa.

**Eq 32** is the same: G = 1/2 sum_k |x(k h) - P_k|^2.

**The seed (eq 31)** puts every link along the backbone's tangent at its midpoint, t((2k - 1) h / 2):
the angles that turn F_{k-1} onto a unit vector u are, with w = F_{k-1}^T u, beta = asin(w1) and
alpha = atan2(-w2, w3) (:func:`angles_from_tangents`; |beta| < pi / 2 unless u = +-n1 of the frame before).

**The linearized fit (eq 33 in space)** is one Gauss-Newton step of eq 32 in the 2n angles. A change
eps of the angles turns frame k by the small rotation phi_k (world axes) with

    phi_k = phi_{k-1} + a_k eps_alpha,k + b_k eps_beta,k,    a_k = F_{k-1} e1,  b_k = F_{k-1} Rx(alpha_k) e2,

since dF_k/dalpha_k = [a_k]^ F_k and dF_k/dbeta_k = [b_k]^ F_k, and every later frame turns with
F_k. So dt_k = phi_k x t_k and

    dP_k = dP_{k-1} + h phi_k x t_k = sum_{j <= k} (a_j eps_alpha,j + b_j eps_beta,j) x (P_k - P_{j-1}),

(P_k - P_{j-1} = h sum_{i=j..k} t_i): the columns of the Jacobian J of P(q) are the joint axes crossed
with the lever arms, and the planar eq 33 is the case a_j = -e3, b_j unused (a_j x (P_k - P_{j-1}) =
(c_{j,k}, -s_{j,k}) in the planar notation). The step minimizes sum_k |r_k - dP_k|^2 (r_k = x(k h) - P_k)
under the two recurrences: the normal equations J^T J eps = J^T r without forming J (dense, 3n x 2n).
Its Lagrangian's stationarity and the recurrences are one sparse symmetric system in (dP, phi, eps)
and the multipliers (mu of the dP recurrence, nu of the phi one): with D the first difference
(D y_k = y_k - y_{k-1}, y_0 = 0), T = blockdiag [t_k]^ and W = blockdiag [a_k b_k],

    dP - r + D^T mu = 0,   -h T mu + D^T nu = 0,   -W^T nu = 0,   D dP + h T phi = 0,   D phi - W eps = 0

(phi_k x t_k = -[t_k]^ phi_k; T^T = -T keeps the system symmetric), 14 n unknowns in bands, solved
in O(n) by a sparse LU (tested against the dense Gauss-Newton step of a finite-difference Jacobian).

**The iterated fit** repeats the step until the angles move less than 1e-13; **the nonlinear fit**
minimizes eq 32 with IPOPT over the joint positions (3n variables) under the n link-length equalities
|P_k - P_{k-1}|^2 / h^2 = 1: sparse, its cost about linear in n, from the seed's joints. Both end at a
stationary point of the same G (the joints of any angles have link length h, and any joints of link
length h have angles, :func:`angles_from_joints`), a second method for each other.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import interrupt
from .certify import wall_distance
from .curve3 import lipschitz_minimum
from .errors import PlanningError
from .obstacle3 import nearest_distance
from .tunnel3 import nearest_on_curve

__all__ = ["SpatialFit", "FIT_METHODS3", "joint_frames", "joints_from_angles", "angles_from_tangents",
           "angles_from_joints", "seed_angles", "fit_error", "linearized_step", "fit_curve", "NonlinearFit3",
           "Polyline", "arm_clearance", "ConstrainedFit3", "constrained_fit", "fit_frames", "fit_solution3"]

#: The spatial fitting methods, cheapest first.
FIT_METHODS3 = ("seed", "linear", "iterated", "nonlinear")

#: The most links x frames of a spatial plan's fits (:func:`fit_solution3`): solution.json holds about
#: 1 KB a link a frame for the four fits, and its reader takes at most
#: :data:`snakeopt.solution.MAX_BYTES` (64 MiB).
MAX_LINK_FRAMES3 = 50_000

#: The iterated fit stops when no angle moves more than this (radians), or after ITERATED_MAX steps.
ITERATED_TOL = 1e-13
ITERATED_MAX = 100


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(b):
    c, s = np.cos(b), np.sin(b)
    o, z = np.ones_like(b), np.zeros_like(b)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _angles(q):
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2 or q.shape[0] < 1:
        raise ValueError(f"joint angles: expected shape (n, 2) with n >= 1, found {q.shape}")
    return q


def joint_frames(q, frame=np.eye(3)):
    """The link frames F_0 (the base's) .. F_n of joint angles ``q`` (shape (n, 2)), shape (n + 1, 3, 3)."""
    q = _angles(q)
    turns = _rx(q[:, 0]) @ _ry(q[:, 1])
    F = np.empty((q.shape[0] + 1, 3, 3))
    F[0] = np.asarray(frame, dtype=float).reshape(3, 3)
    for k in range(q.shape[0]):
        F[k + 1] = F[k] @ turns[k]
    return F


def joints_from_angles(q, base=np.zeros(3), frame=np.eye(3), length=1.0):
    """Joint positions P_0 .. P_n (shape (n + 1, 3)) of joint angles ``q`` (shape (n, 2))."""
    q = _angles(q)
    h = length / q.shape[0]
    t = joint_frames(q, frame)[1:, :, 2]
    return np.vstack([np.asarray(base, dtype=float).reshape(1, 3),
                      np.asarray(base, dtype=float) + h * np.cumsum(t, axis=0)])


def angles_from_tangents(u, frame=np.eye(3)):
    """The joint angles (shape (n, 2)) whose links point along the unit vectors ``u`` (shape (n, 3)),
    each joint turning the frame of the link before it (the first: ``frame``) without roll."""
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    F = np.asarray(frame, dtype=float).reshape(3, 3)
    # the chain in plain floats (a numpy call per 3x3 product costs more than the product). The
    # turned frame has n1' = cos(b) n1 - sin(b) n3'' (n3'' = F Rx(a) e3), which is n1 less its
    # component along the new link t' = sin(b) n1 + cos(b) n3'', normalized; n2' = t' x n1'
    n1, n2, t = F[:, 0].tolist(), F[:, 1].tolist(), F[:, 2].tolist()
    out = []
    asin, atan2, sqrt = math.asin, math.atan2, math.sqrt
    for x, y, z in u.tolist():
        w0 = n1[0] * x + n1[1] * y + n1[2] * z
        w1 = n2[0] * x + n2[1] * y + n2[2] * z
        w2 = t[0] * x + t[1] * y + t[2] * z
        out.append((atan2(-w1, w2), asin(min(1.0, max(-1.0, w0)))))
        p0, p1, p2 = n1[0] - w0 * x, n1[1] - w0 * y, n1[2] - w0 * z
        r = 1.0 / sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        n1 = [p0 * r, p1 * r, p2 * r]
        n2 = [y * n1[2] - z * n1[1], z * n1[0] - x * n1[2], x * n1[1] - y * n1[0]]
        t = [x, y, z]
    return np.array(out, dtype=float).reshape(-1, 2)


def angles_from_joints(P, frame=np.eye(3)):
    """The joint angles (shape (n, 2)) of joints P (shape (n + 1, 3), P_0 the base): the links' unit
    directions (:func:`angles_from_tangents`)."""
    return angles_from_tangents(np.diff(np.asarray(P, dtype=float), axis=0), frame)


def fit_error(P, targets):
    """G of eq 32 for joints P (shape (n + 1, 3)) and targets x(k h) (shape (n, 3))."""
    r = np.asarray(targets, dtype=float) - np.asarray(P, dtype=float)[1:]
    return 0.5 * float(np.sum(r * r))


def _targets(curve, n):
    return curve.position(np.arange(1, n + 1) * curve.length / n)


def seed_angles(curve, n):
    """The seed of eq 31 in space: every link along the backbone's tangent at its midpoint, joint
    angles shape (n, 2) in the frames of ``curve`` (a :class:`snakeopt.curve3.SpatialCurve`)."""
    R, _ = curve.pose((np.arange(n) + 0.5) * curve.length / n)
    return angles_from_tangents(R[:, :, 2], curve.frame)


def _hat_blocks(v):
    """[v_k]^ of vectors v (shape (n, 3)) as n 3x3 blocks, shape (n, 3, 3)."""
    z = np.zeros(v.shape[0])
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1), np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], -2)


def _block_diagonal(blocks):
    """The sparse block-diagonal matrix of ``blocks`` (shape (n, r, c)), shape (n r, n c)."""
    n, r, c = blocks.shape
    k, i, j = np.meshgrid(np.arange(n), np.arange(r), np.arange(c), indexing="ij")
    return sp.csc_matrix((blocks.reshape(-1), ((k * r + i).reshape(-1), (k * c + j).reshape(-1))), shape=(n * r, n * c))


def linearized_step(q, targets, base=np.zeros(3), frame=np.eye(3), length=1.0):
    """One linearized fit (eq 33 in space, module notes): the Gauss-Newton step of eq 32, in O(n).

    Parameters
    ----------
    q : array_like, shape (n, 2)
        The joint angles it steps from.
    targets : array_like, shape (n, 3)
        x(k h), k = 1..n.
    base : array_like, shape (3,)
    frame : array_like, shape (3, 3)
        The base frame F_0.
    length : float
        The arm's length (h = length / n).

    Returns
    -------
    eps : ndarray, shape (n, 2)
        The step in (alpha, beta).
    """
    q = _angles(q)
    n = q.shape[0]
    h = length / n
    F = joint_frames(q, frame)
    P = np.asarray(base, dtype=float) + np.vstack([np.zeros((1, 3)), h * np.cumsum(F[1:, :, 2], axis=0)])
    r = np.asarray(targets, dtype=float).reshape(n, 3) - P[1:]
    a = F[:-1, :, 0]  # F_{k-1} e1
    b = (F[:-1] @ _rx(q[:, 0]))[:, :, 1]  # F_{k-1} Rx(alpha_k) e2
    I3n = sp.identity(3 * n, format="csc")
    D = sp.kron(sp.identity(n) - sp.eye(n, k=-1), sp.identity(3), format="csc")
    T = _block_diagonal(_hat_blocks(F[1:, :, 2]))
    W = _block_diagonal(np.stack([a, b], axis=2))
    Z3, Z32, Z2 = sp.csc_matrix((3 * n, 3 * n)), sp.csc_matrix((3 * n, 2 * n)), sp.csc_matrix((2 * n, 2 * n))
    K = sp.bmat([[I3n, Z3, Z32, D.T, Z3],
                 [Z3, Z3, Z32, -h * T, D.T],
                 [Z32.T, Z32.T, Z2, Z32.T, -W.T],
                 [D, h * T, Z32, Z3, Z3],
                 [Z3, D, -W, Z3, Z3]], format="csc")
    rhs = np.zeros(14 * n)
    rhs[: 3 * n] = r.reshape(-1)
    z = spla.spsolve(K, rhs)
    return z[6 * n: 8 * n].reshape(n, 2)


@dataclass(frozen=True)
class SpatialFit:
    """One fit of an n-link universal-joint arm to one backbone.

    Attributes
    ----------
    method : str
        One of :data:`FIT_METHODS3`, or "constrained" (:func:`constrained_fit`).
    q : ndarray, shape (n, 2)
        Joint angles (alpha, beta) in the frame of the link before (module notes).
    joints : ndarray, shape (n + 1, 3)
        P_0 (the base) .. P_n.
    error : float
        G of eq 32.
    max_deviation : float
        The largest |x(k h) - P_k|.
    iterations : int
        Gauss-Newton steps (iterated), IPOPT iterations (nonlinear), 1 or 0 (linear, seed).
    seconds : float
    """

    method: str
    q: np.ndarray
    joints: np.ndarray
    error: float
    max_deviation: float
    iterations: int
    seconds: float

    def __post_init__(self):
        for name in ("q", "joints"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


#: IPOPT options both fit NLPs share: the certificate's tolerances, no output.
_FIT_IPOPT = {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
              "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.acceptable_iter": 0, "expand": True}


def _link_lengths(P, base, h):
    """The n link-length equalities of joints P (CasADi, shape (3, n)) from ``base``, scaled:
    |P_k - P_{k-1}|^2 / h^2 - 1, shape (n, 1); and the links' start joints P_0..P_{n-1}."""
    prev = ca.horzcat(base, P[:, : P.shape[1] - 1])
    d = P - prev
    return ((d[0, :] ** 2 + d[1, :] ** 2 + d[2, :] ** 2) / h**2 - 1).T, prev


class NonlinearFit3:
    """The nonlinear fit's IPOPT NLP for ``n`` links (module notes), built once and reused.

    Variables: the joints P_1..P_n (3n); parameters: the targets (3n), the base point and the link
    length; constraints: the n link lengths, scaled, |P_k - P_{k-1}|^2 / h^2 - 1 = 0.
    """

    def __init__(self, n):
        self.n = int(n)
        #: the last fit's correction to its seed (shape (n, 2)) and multipliers: the next frame's warm
        #: start (:func:`fit_curve`), or None
        self.warm = None
        X, tgt, base, h = ca.MX.sym("X", 3 * n), ca.MX.sym("tgt", 3 * n), ca.MX.sym("base", 3), ca.MX.sym("h")
        g, _ = _link_lengths(ca.reshape(X, 3, n), base, h)
        nlp = {"x": X, "p": ca.vertcat(tgt, base, h), "f": 0.5 * ca.sumsqr(X - tgt), "g": g}
        opts = {**_FIT_IPOPT, "ipopt.max_iter": 300, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6}
        self._solver = ca.nlpsol("fit3", "ipopt", nlp, opts)

    def solve(self, targets, base, length, x0, lam0=None):
        """(joints P_1..P_n shape (n, 3), multipliers, iterations) from the joints ``x0`` (shape (n, 3)).

        Raises
        ------
        PlanningError
            IPOPT does not converge to a point whose link lengths hold to 1e-10.
        """
        n = self.n
        args = {"x0": np.asarray(x0, dtype=float).reshape(-1), "lbg": 0.0, "ubg": 0.0,
                "p": np.concatenate([np.asarray(targets, dtype=float).reshape(-1), np.asarray(base, dtype=float),
                                     [length / n]])}
        if lam0 is not None:
            args["lam_g0"] = lam0
        out = self._solver(**args)
        interrupt.check()
        st = self._solver.stats()
        viol = float(np.max(np.abs(np.array(out["g"]).ravel())))
        # at thousands of links the last digits of G stop IPOPT with "search direction too small":
        # convergence to machine precision where the iterate is feasible (as in the plane)
        if not (st["success"] or (st["return_status"] == "Search_Direction_Becomes_Too_Small" and viol < 1e-10)):
            raise PlanningError(f"nonlinear fit of {n} links: IPOPT {st['return_status']} after {st['iter_count']} "
                                f"iterations (link-length residual {viol:.3e}); a seed nearer the backbone "
                                f"(more links) may help")
        return np.array(out["x"]).reshape(n, 3), np.array(out["lam_g"]).ravel(), int(st["iter_count"])


def fit_curve(curve, n, method, nlp=None) -> SpatialFit:
    """Fit ``curve`` (a :class:`snakeopt.curve3.SpatialCurve`, its base the arm's) with ``n`` links.

    Parameters
    ----------
    curve : SpatialCurve
    n : int
        Links, at least 1.
    method : {"seed", "linear", "iterated", "nonlinear"}
    nlp : NonlinearFit3, optional
        The nonlinear fit's NLP for ``n`` links (built here when not given). Reused across the frames
        of a maneuver it starts each fit warm: from this frame's seed plus the last fit's correction
        to its seed (the material slides along the backbone between frames, the corrections change
        slowly), with the last fit's multipliers.

    Raises
    ------
    ValueError
        An unknown method, n < 1, or an ``nlp`` for another n.
    PlanningError
        The nonlinear fit's IPOPT fails.
    """
    if method not in FIT_METHODS3:
        raise ValueError(f"method: expected one of {', '.join(FIT_METHODS3)}, found {method!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected an integer >= 1, found {n!r}")
    L, base, F0 = curve.length, curve.origin, curve.frame
    t0 = time.perf_counter()
    tgt = _targets(curve, n)
    q = seed_angles(curve, n)
    iters = 0
    if method == "linear":
        q, iters = q + linearized_step(q, tgt, base, F0, L), 1
    elif method == "iterated":
        for iters in range(1, ITERATED_MAX + 1):
            eps = linearized_step(q, tgt, base, F0, L)
            q = q + eps
            if np.max(np.abs(eps)) < ITERATED_TOL:
                break
    elif method == "nonlinear":
        if nlp is None:
            nlp = NonlinearFit3(n)
        elif nlp.n != n:
            raise ValueError(f"nlp: built for {nlp.n} links, asked for {n}")
        seed, lam0 = q, None
        if nlp.warm is not None:
            q, lam0 = seed + nlp.warm[0], nlp.warm[1]
        X, lam, iters = nlp.solve(tgt, base, L, joints_from_angles(q, base, F0, L)[1:], lam0)
        q = angles_from_joints(np.vstack([base, X]), F0)
        nlp.warm = (q - seed, lam)
    P = joints_from_angles(q, base, F0, L)
    dev = float(np.max(np.linalg.norm(tgt - P[1:], axis=1)))
    return SpatialFit(method, q, P, fit_error(P, tgt), dev, iters, time.perf_counter() - t0)


class Polyline:
    """The arm's links as one curve of arc length, straight between joints.

    Parameters
    ----------
    joints : array_like, shape (n + 1, 3)
        P_0 .. P_n, every link of one length (to 1e-9 of it).

    Raises
    ------
    ValueError
        Fewer than two joints, or links of different lengths.
    """

    def __init__(self, joints):
        self.joints = np.asarray(joints, dtype=float).reshape(-1, 3)
        d = np.diff(self.joints, axis=0)
        lengths = np.linalg.norm(d, axis=1)
        if lengths.size == 0 or not np.all(np.abs(lengths - lengths.mean()) <= 1e-9 * lengths.mean()):
            raise ValueError("joints: expected two or more joints with links of one length (to 1e-9 of it)")
        self.h = float(lengths.mean())
        self.n = d.shape[0]
        self.length = self.n * self.h
        self._u = d / self.h

    def position(self, s):
        """Points at arc lengths s (shape (m,)), shape (m, 3)."""
        s = np.asarray(s, dtype=float).reshape(-1)
        k = np.clip(np.floor(s / self.h).astype(int), 0, self.n - 1)
        return self.joints[k] + (s - k * self.h)[:, None] * self._u[k]


def arm_clearance(joints, obstacles=(), tunnels=(), floor=math.inf, tol=1e-10, per_link=8) -> float:
    """A certified lower bound of the links' distance from the obstacles and every tube's wall.

    Parameters
    ----------
    joints : array_like, shape (n + 1, 3)
        The arm's joints, links of one length (:class:`Polyline`).
    obstacles : sequence of :mod:`snakeopt.obstacle3` obstacles
    tunnels : sequence of SpatialTunnel
        Their walls: the side and the end rims (:func:`snakeopt.certify.tube_wall_distance`'s distance, in
        closed form for lines and arcs: :func:`snakeopt.certify.wall_distance`).
    floor, tol : float
        Exact to ``tol`` below ``floor`` (above it only a bound above ``floor``).
    per_link : int
        First samples a link.

    The links (joints shape (n + 1, 3), equal lengths) are one polyline of arc length
    (:class:`Polyline`); the distance to the obstacles and the walls together (a closed set) is
    bounded between samples by :func:`snakeopt.curve3.lipschitz_minimum` with curvature 0 (a link is
    straight). Its first samples are ``per_link`` a link, the joints among them, and every interval
    it halves stays within one link, so the second-order bound holds on each. Within ``tol`` of the
    true minimum wherever that is below ``floor``; inf without obstacles and tunnels.
    """
    obstacles, tunnels = tuple(obstacles), tuple(tunnels)
    if not obstacles and not tunnels:
        return math.inf
    arm = Polyline(joints)

    def fn(X):
        d = [nearest_distance(obstacles, X)] if obstacles else []
        d += [wall_distance(t, X) for t in tunnels]
        return np.min(d, axis=0)

    return lipschitz_minimum(arm, fn, 0.0, arm.length, floor, tol, n0=per_link * arm.n, kappa=0.0)[0]


#: Points a link is sampled at for its rows (both ends among them), and the rows a link
#: keeps (its nearest features): the constrained fit's.
LINK_SAMPLES = 9
LINK_PLANES = 2
#: Most re-linearizations of the constrained fit.
CONSTRAINED_ROUNDS = 20


class ConstrainedFit3:
    """The obstacle-constrained fit's NLP for ``n`` links: eq 32 over the joints under the link
    lengths and, per link, :data:`LINK_PLANES` rows n . ((1 - t) P_{j-1} + t P_j) >= c: the link's point
    at the fraction t (its nearest to a feature) on the far side of a plane ``c`` off the feature.
    Unused slots are 0 >= -1."""

    def __init__(self, n, planes=LINK_PLANES):
        self.n, self.planes = int(n), int(planes)
        k = self.planes
        X, tgt, base, h = ca.MX.sym("X", 3 * n), ca.MX.sym("tgt", 3 * n), ca.MX.sym("base", 3), ca.MX.sym("h")
        H = ca.MX.sym("H", 5, n * k)  # (normal, offset, t) of plane slot s of link j in column s n + j
        P = ca.reshape(X, 3, n)
        lengths, prev = _link_lengths(P, base, h)
        g = [lengths]
        A, B = ca.horzcat(*[prev] * k), ca.horzcat(*[P] * k)
        t = ca.repmat(H[4, :], 3, 1)
        E = (1 - t) * A + t * B
        g.append((H[0, :] * E[0, :] + H[1, :] * E[1, :] + H[2, :] * E[2, :] - H[3, :]).T)
        self._lbg = np.r_[np.zeros(n), np.zeros(n * k)]
        self._ubg = np.r_[np.zeros(n), np.full(n * k, np.inf)]
        nlp = {"x": X, "p": ca.vertcat(tgt, base, h, ca.vec(H)), "f": 0.5 * ca.sumsqr(X - tgt), "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol("fit3_constrained", "ipopt", nlp, {**_FIT_IPOPT, "ipopt.max_iter": 500,
                                                                    "ipopt.mu_init": 1e-4})

    def solve(self, targets, base, length, x0, planes):
        """Joints P_1..P_n (shape (n, 3)) and IPOPT's iterations, from ``x0`` (shape (n, 3)), under the
        rows ``planes`` (shape (n, planes, 5): normal, offset, t).

        Raises
        ------
        PlanningError
            IPOPT does not converge.
        """
        n = self.n
        H = np.transpose(np.asarray(planes, dtype=float), (1, 0, 2)).reshape(n * self.planes, 5).T
        out = self._solver(x0=np.asarray(x0, dtype=float).reshape(-1), lbg=self._lbg, ubg=self._ubg,
                           p=np.concatenate([np.asarray(targets, dtype=float).reshape(-1),
                                             np.asarray(base, dtype=float), [length / n], H.reshape(-1, order="F")]))
        interrupt.check()
        st = self._solver.stats()
        if not st["success"]:
            g = np.array(out["g"]).ravel()
            viol = float(np.max(np.maximum(self._lbg - g, g - self._ubg)))
            raise PlanningError(f"constrained fit of {n} links: IPOPT {st['return_status']} after "
                                f"{st['iter_count']} iterations (constraint violation {viol:.3e}); fewer links "
                                f"or a larger clearance of the backbone may help")
        return np.array(out["x"]).reshape(n, 3), int(st["iter_count"])


def _distance(kind, o, X):
    """A feature's distance at points X (shape (m, 3)): an obstacle's signed distance, a tube wall's
    exact distance (its side and its end rims, :func:`snakeopt.certify.wall_distance`: closed forms for
    lines and arcs, :func:`snakeopt.certify.tube_wall_distance`'s branch and bound for helices)."""
    return o.signed_distance(X) if kind == "obstacle" else wall_distance(o, X)


def _wall_row(tunnel, x, inside):
    """(y, v) for points x (shape (m, 3)) near a tube's wall: the wall's point y nearest each and the
    direction v the link is held along (zero where none: x on the centreline, where the side is width
    / 2 away whichever way). The side's nearest point is c + (width / 2) e (c the centreline's
    nearest point, e the unit vector from it to x), v = -e for a link held inside, e outside; past
    an end (the nearest centreline point an end) the nearest point is on that end's rim circle and
    v = x - y."""
    d, u = nearest_on_curve(tunnel.centreline, x, 1e-12, tunnel.max_curvature)
    R, c = tunnel.pose(u)
    h = tunnel.width / 2
    rel = x - c
    axial = np.einsum("ij,ij->i", rel, R[:, :, 2])
    radial = rel - axial[:, None] * R[:, :, 2]
    rn = np.linalg.norm(radial, axis=1)
    on_axis = rn <= 1e-12 * tunnel.width
    e = radial / np.where(on_axis, 1.0, rn)[:, None]
    y = c + h * e
    v = np.where(inside[:, None], -e, e)
    end = (u <= 1e-12) | (u >= tunnel.length - 1e-12)
    v = np.where(end[:, None], x - y, v)  # the rim: held off the circle, from its nearest point
    v = np.where(on_axis[:, None], 0.0, v)
    return y, v


def _nearest_fractions(P, j, kind, o, lo, hi, iterations=14):
    """The fractions t in [lo, hi] (shape (m,)) of links j (shape (m,)) of joints P where each is
    nearest the feature, on all of them at once: golden-section search (the distance along a link is
    unimodal near its minimum; the bracket shrinks 0.618 a step, 14 steps: from the 0.25 of two
    sample intervals to 3e-4), then the vertex of the parabola through the best of the bracket's four
    points and its two neighbours (a smooth minimum is a parabola to third order on so short a
    bracket), kept where it is nearer than the four. The golden search alone ends where the values
    of a quadratic minimum tie within rounding (about sqrt(eps) from it: 1.1e-7 after 40 steps); the
    parabola's points are 1e-4 apart, where they do not, and its vertex is good to 7.8e-11 (measured
    against the closed-form fraction of a sphere's nearest point on random links a third as long as
    their distance from it). 19 distance evaluations (42 for the golden search's 40 steps)."""
    A, B = P[j], P[j + 1]

    def dist(t):
        return _distance(kind, o, (1 - t)[:, None] * A + t[:, None] * B)

    g = (math.sqrt(5) - 1) / 2
    flo, fhi = dist(lo), dist(hi)
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = dist(c), dist(d)
    for _ in range(iterations):
        left = fc < fd
        # the bracket's ends move onto an inner point, whose value is known
        fhi, flo = np.where(left, fd, fhi), np.where(left, flo, fc)
        hi, lo = np.where(left, d, hi), np.where(left, lo, c)
        c_new, d_new = hi - g * (hi - lo), lo + g * (hi - lo)
        # one of the two inner points is kept (golden ratio); evaluate the other
        t_new = np.where(left, c_new, d_new)
        f_new = dist(t_new)
        fc, fd, c, d = (np.where(left, f_new, fd), np.where(left, fc, f_new), np.where(left, c_new, d),
                        np.where(left, c, d_new))
    T = np.stack([lo, c, d, hi], axis=1)  # in order along the link
    F = np.stack([flo, fc, fd, fhi], axis=1)
    rows = np.arange(T.shape[0])
    k = np.clip(np.argmin(F, axis=1), 1, 2)  # the best inner point, with its neighbours
    t0, t1, t2 = T[rows, k - 1], T[rows, k], T[rows, k + 1]
    f0, f1, f2 = F[rows, k - 1], F[rows, k], F[rows, k + 1]
    num = (t1 - t0) ** 2 * (f1 - f2) - (t1 - t2) ** 2 * (f1 - f0)
    den = (t1 - t0) * (f1 - f2) - (t1 - t2) * (f1 - f0)
    ok = np.abs(den) > 0
    v = np.clip(np.where(ok, t1 - 0.5 * num / np.where(ok, den, 1.0), t1), lo, hi)
    fv = dist(v)
    best = np.argmin(F, axis=1)
    return np.where(fv < F[rows, best], v, T[rows, best])


def _inside(tunnel, A, B):
    """Whether each link from A to B (shapes (m, 3)) has an end inside the tube: within width / 2 of
    a centreline point that is not an end (its nearest centreline point inside the tunnel)."""
    d, u = nearest_on_curve(tunnel.centreline, np.vstack([A, B]), 1e-12, tunnel.max_curvature)
    within = (d < tunnel.width / 2) & (u > 1e-12) & (u < tunnel.length - 1e-12)
    return np.any(within.reshape(2, -1), axis=0)


def _link_planes(P, obstacles, tunnels, clear, planes=LINK_PLANES):
    """Rows (shape (n, planes, 5): normal, offset, t) of the links of joints P: for each link its
    ``planes`` nearest features (obstacles, tube walls), each at the link's point x nearest it (the
    fraction t along the link: the best of LINK_SAMPLES samples, refined by golden-section search
    between its neighbours) the plane ``clear`` off the feature's point y nearest x, its normal the
    feature's outward normal there (x - y, turned where x is inside an obstacle). A wall's side is the
    link's ends': a link with an end inside a tube is held inside it (normal toward the centreline;
    a chord that cuts the inside of a bend has its middle beyond the wall), one with both ends
    outside, outside; past a tube's end the row holds the link off the end's rim (:func:`_wall_row`).
    A row with no direction (a link point on a centreline) is left unused."""
    n = P.shape[0] - 1
    w = np.linspace(0.0, 1.0, LINK_SAMPLES)
    X = (P[:-1, None, :] * (1 - w)[None, :, None] + P[1:, None, :] * w[None, :, None]).reshape(-1, 3)
    out = np.tile([0.0, 0.0, 0.0, -1.0, 0.0], (n, planes, 1))
    features = [("obstacle", o) for o in obstacles] + [("wall", t) for t in tunnels]
    if not features:
        return out
    dist = np.stack([_distance(kind, o, X) for kind, o in features]).reshape(len(features), n, LINK_SAMPLES)
    near = np.argmin(dist, axis=2)  # (features, n): each feature's nearest sample of each link
    order = np.argsort(np.min(dist, axis=2), axis=0)[:planes]  # (planes, n): each link's nearest features
    step = 1.0 / (LINK_SAMPLES - 1)
    for fi, (kind, o) in enumerate(features):
        slots, links = np.nonzero(order == fi)
        if links.size == 0:
            continue
        w0 = w[near[fi, links]]
        t = _nearest_fractions(P, links, kind, o, np.maximum(0.0, w0 - step), np.minimum(1.0, w0 + step))
        x = (1 - t)[:, None] * P[links] + t[:, None] * P[links + 1]
        better = _distance(kind, o, x) <= dist[fi, links, near[fi, links]]
        t = np.where(better, t, w0)  # a sample at an end (or a kink) may be nearer than the search
        x = (1 - t)[:, None] * P[links] + t[:, None] * P[links + 1]
        if kind == "obstacle":
            y = o.nearest_points(x)
            v = (x - y) * np.where(o.signed_distance(x) >= 0, 1.0, -1.0)[:, None]
        else:
            y, v = _wall_row(o, x, _inside(o, P[links], P[links + 1]))
        nv = np.linalg.norm(v, axis=1)
        ok = nv > 1e-14
        normal = v[ok] / nv[ok, None]
        out[links[ok], slots[ok]] = np.column_stack([normal, np.einsum("ij,ij->i", normal, y[ok]) + clear, t[ok]])
    return out


def constrained_fit(curve, n, obstacles=(), tunnels=(), radius=0.0, margin=1e-6, start=None,
                    nlp=None) -> tuple[SpatialFit, bool]:
    """The fit of eq 32 whose links keep ``radius + margin`` from the obstacles and tube walls.

    From the nonlinear fit (``start``: its SpatialFit, made here when not given): where that is clear
    it is the answer. Else the links' rows (:func:`_link_planes`) are taken at the current joints
    (each link's point nearest a feature held off it: at convergence the rows' gradients are those of
    the links' exact clearances, so the fit is a KKT point of the exact problem), the NLP
    (:class:`ConstrainedFit3`) solved, and the rows taken again at its joints, until the joints move
    less than 1e-10, at most :data:`CONSTRAINED_ROUNDS` times.

    Parameters
    ----------
    curve : SpatialCurve
        The backbone; its start is the arm's base.
    n : int
        Links.
    obstacles : sequence of :mod:`snakeopt.obstacle3` obstacles
    tunnels : sequence of SpatialTunnel
        Their walls (the side and the end rims).
    radius : float
        The arm's radius: a link nearer a feature than this collides.
    margin : float
        What the rows keep beyond ``radius``.
    start : SpatialFit, optional
        The nonlinear fit of the same curve and n.
    nlp : ConstrainedFit3, optional
        The NLP for n links (built here where needed).

    Returns
    -------
    fit : SpatialFit
        method "constrained"; its joints are the ones its angles give (eqs 28-29 in space).
    collides : bool
        The certified clearance (:func:`arm_clearance`) of ``fit``'s joints is below ``radius`` less
        1e-9: no collision-free arm was found (``fit`` is the last round's). Without a solve where a
        link is held inside a tube no wider than 2 (radius + margin): no arm keeps the margin there,
        and ``fit`` is the nonlinear fit's.

    Raises
    ------
    PlanningError
        IPOPT fails on a round's NLP.
    """
    t0 = time.perf_counter()
    L, base, F0 = curve.length, curve.origin, curve.frame
    tgt = _targets(curve, n)
    start = fit_curve(curve, n, "nonlinear") if start is None else start
    P = np.asarray(start.joints, dtype=float)
    obstacles, tunnels = tuple(obstacles), tuple(tunnels)
    iters = 0

    def result(P):
        # the fit of the joints' angles, and its certified clearance
        q = angles_from_joints(P, F0)
        Pq = joints_from_angles(q, base, F0, L)
        dev = float(np.max(np.linalg.norm(tgt - Pq[1:], axis=1)))
        fit = SpatialFit("constrained", q, Pq, fit_error(Pq, tgt), dev, iters, time.perf_counter() - t0)
        return fit, arm_clearance(Pq, obstacles, tunnels, floor=radius + margin)

    fit, clear = result(P)
    if clear >= radius + margin or any(t.width / 2 <= radius + margin and np.any(_inside(t, P[:-1], P[1:]))
                                       for t in tunnels):
        return fit, clear < radius - 1e-9  # clear already, or no link held inside that tube keeps the margin
    nlp = ConstrainedFit3(n) if nlp is None else nlp
    for _ in range(CONSTRAINED_ROUNDS):
        planes = _link_planes(P, obstacles, tunnels, radius + margin)
        X, it = nlp.solve(tgt, base, L, P[1:], planes)
        iters += it
        P_new = np.vstack([base, X])
        moved = float(np.max(np.abs(P_new - P)))
        P = P_new
        if moved < 1e-10:  # settled: clear, or no clear arm near (its rows hold it where it is)
            break
    fit, clear = result(P)
    return fit, clear < radius - 1e-9


def fit_frames(problem, frames, n, methods=FIT_METHODS3 + ("constrained",), radius=None, progress=None):
    """Every frame of a spatial plan fitted by each method, the NLPs built once and warm from frame
    to frame: a tuple of {method: SpatialFit} (with "constrained" also {"collides": bool}), one per
    frame.

    Parameters
    ----------
    problem : SpatialProblem
        Its obstacles and tunnels are what the constrained fit's links keep clear of.
    frames : sequence of SpatialFrame
        From :func:`snakeopt.planner3.plan3` (or a solution read back).
    n : int
        Links.
    methods : sequence of str
        Of :data:`FIT_METHODS3` and "constrained" (which needs "nonlinear": its start).
    radius : float, optional
        The arm's radius for the constrained fit (default: the problem's margin, the arm's body as
        the certificate's self-distance check takes it).
    progress : callable, optional
        ``progress(k, frames)`` after frame k (1-based) is fitted.

    Raises
    ------
    ValueError
        An unknown method, or "constrained" without "nonlinear".
    PlanningError
        A nonlinear or constrained fit's IPOPT fails (the message names the frame).
    """
    methods = tuple(methods)
    unknown = [m for m in methods if m not in FIT_METHODS3 + ("constrained",)]
    if unknown:
        raise ValueError(f"methods: expected of {', '.join(FIT_METHODS3)}, constrained; found {unknown[0]!r}")
    if "constrained" in methods and "nonlinear" not in methods:
        raise ValueError("methods: the constrained fit starts from the nonlinear fit: name both")
    radius = problem.margin if radius is None else float(radius)
    nonlinear = NonlinearFit3(n) if "nonlinear" in methods else None
    constrained = None
    out = []
    for k, frame in enumerate(frames):
        fits = {}
        try:
            for m in sorted(methods, key=lambda m: m == "constrained"):  # after its start, the nonlinear
                if m == "constrained":
                    if constrained is None:
                        constrained = ConstrainedFit3(n)
                    fit, collides = constrained_fit(frame.curve, n, problem.obstacles, problem.tunnels, radius,
                                                    start=fits["nonlinear"], nlp=constrained)
                    fits[m], fits["collides"] = fit, collides
                else:
                    fits[m] = fit_curve(frame.curve, n, m, nonlinear if m == "nonlinear" else None)
        except PlanningError as exc:
            raise PlanningError(f"frame {k} (depth {frame.depth:.6g}): {exc}") from None
        out.append(fits)
        if progress is not None:
            progress(k + 1, len(frames))
    return tuple(out)


def fit_solution3(problem, solution, links, methods=("linear", "iterated", "nonlinear", "constrained"), radius=None,
                  progress=None):
    """Fit every frame of a spatial plan (the planar :func:`snakeopt.fitting.fit_solution` in space).

    Each fit is a :class:`snakeopt.solution.FitResult`, the planar record, with q shape (n, 2)
    (alpha, beta per joint, in the frame of the link before: the module notes), joints shape
    (n + 1, 3), G (eq 32), max_error (the largest |x(k h) - P_k|), clearance (the links' certified
    distance from the obstacles and the tube walls, :func:`arm_clearance`), max_eps (the largest
    correction to the seed's angles, eq 31), collides (the clearance below ``radius``, or the
    constrained fit found no clear arm) and qdot shape (n, 2): the angles' rates per unit depth,
    central differences along the frames (one-sided at the ends), as in the plane.

    Parameters
    ----------
    problem : SpatialProblem
    solution : SpatialSolution
    links : int
        n, in [1, LIMITS["links"]].
    methods : sequence of str
        Of :data:`snakeopt.solution.FIT_METHODS` (the planar names).
    radius : float, optional
        The arm's radius (default: the problem's margin).
    progress : callable, optional
        ``progress(k, frames)`` after every frame.

    Returns
    -------
    solution : SpatialSolution
        Every frame with ``fits[method]``.
    table : dict
        The comparison (:func:`snakeopt.fitting.fit_table`, the seed's row among them).

    Raises
    ------
    ProblemError
        ``links`` out of range (links x frames at most :data:`MAX_LINK_FRAMES3`), an unknown method, or
        a solution without frames.
    PlanningError
        A fit's IPOPT fails (the message names the frame).
    """
    from .errors import ProblemError
    from .fitting import fit_table
    from .problem import LIMITS
    from .solution import FIT_METHODS, FitResult

    if isinstance(links, bool) or not isinstance(links, (int, np.integer)) or not 1 <= links <= LIMITS["links"]:
        raise ProblemError(f"links: expected an integer in [1, {LIMITS['links']}], found {links!r}")
    methods = tuple(methods)
    for m in methods:
        if m not in FIT_METHODS:
            raise ProblemError(f"methods: expected of {', '.join(FIT_METHODS)}, found {m!r}")
    if not solution.frames:
        raise ProblemError("fit: the solution has no frames to fit")
    if links * len(solution.frames) > MAX_LINK_FRAMES3:
        raise ProblemError(f"links: expected at most {MAX_LINK_FRAMES3 // len(solution.frames)} links for "
                           f"{len(solution.frames)} frames (links x frames <= {MAX_LINK_FRAMES3}: the size of "
                           f"solution.json), found {links}")
    n = int(links)
    radius = problem.margin if radius is None else float(radius)
    solved = ("seed",) + tuple(dict.fromkeys(methods + (("nonlinear",) if "constrained" in methods else ())))
    per_frame = fit_frames(problem, solution.frames, n, solved, radius, progress)
    depths = np.array([f.depth for f in solution.frames])
    per = {m: [] for m in ("seed",) + methods}
    for fits in per_frame:
        seed = fits["seed"].q
        for m in per:
            f = fits[m]
            clear = arm_clearance(f.joints, problem.obstacles, problem.tunnels)
            per[m].append(FitResult(q=np.array(f.q), joints=np.array(f.joints), G=f.error, max_error=f.max_deviation,
                                    clearance=clear, seconds=f.seconds, iterations=f.iterations,
                                    max_eps=float(np.max(np.abs(f.q - seed))),
                                    collides=bool(clear < radius - 1e-9 or (m == "constrained" and fits["collides"]))))
    rates = {m: np.gradient(np.array([r.q for r in per[m]]), depths, axis=0) if len(depths) > 1
             else np.zeros((1, n, 2)) for m in methods}
    out = [replace(frame, fits={m: replace(per[m][k], qdot=rates[m][k]) for m in methods})
           for k, frame in enumerate(solution.frames)]
    return solution.with_frames(out), fit_table(per, n, depths)

"""Velocity kinematics of the spatial backbone (section 2.2, eqs 13-18 in space).

Velocities are per unit insertion depth d, at fixed material points s (s in [0, L]); the frames of
a :class:`snakeopt.solution3.SpatialSolution` are the insertion's (phase ``insert``).

The spatial eqs 17-18
---------------------
The backbone frame g = (R, x) is untwisted, R' = R kappa^ with kappa = (kappa1, kappa2, 0) in the
body frame and x' = t = R e3 (:mod:`snakeopt.curve3`). Vary it with the depth at fixed s and write
the rotation's variation in the world frame, dR/dd = W^ R (W the angular rate per unit depth).
Differentiating R' = R kappa^ in d gives W'^ R + W^ R kappa^ = W^ R kappa^ + R (dkappa/dd)^, so

    W(s) = int_0^s R(sigma) dkappa/dd(sigma) dsigma                          (the spatial eq 18)
    v(s) = dx/dd(s) = int_0^s W(sigma) x t(sigma) dsigma
         = int_0^s R(rho) dkappa/dd(rho) x (x(s) - x(rho)) drho              (the spatial eq 17)

(the second form by exchanging the integrals; W(0) = 0 and v(0) = 0, the base is fixed). In the plane
(kappa2 = 0, n1 = (0, 0, -1), t = (sin theta, cos theta, 0)) W = -(dtheta/dd) e3 and W x t =
(dtheta/dd) (cos theta, -sin theta, 0): eqs 17-18 exactly. dkappa/dd is the derivative of the
curvature at the fixed material point: inside a segment (a modal piece on [s_a, s_a + l] at the
local u = s - s_a, kappa = K(u; c(d), l(d)))

    dkappa/dd = K_u(u) (-ds_a/dd) + K_c(u) . dc/dd + K_l(u) dl/dd,

and where a curvature discontinuity s_i moves (every internal break moves with the material,
ds_i/dd = -1, as in the plane) the step function of the jump gives a delta: W jumps across s_i by
R(s_i) (kappa(s_i^+) - kappa(s_i^-)) (-ds_i/dd), the analogue of eq 18's term ds_i/dd j(s_i) with
j = kappa(s_i^-) - kappa(s_i^+). The velocity v is continuous.

Segment by segment (:func:`snakeopt.path.layout`):

* base, s in [0, l], l = L - d (dl/dd = -1, s_a = 0): dkappa/dd = K_c . dc/dd - K_l, with dc/dd
  the KKT sensitivity of the exterior optimum (below). The base's start frame is fixed and its
  roll at the entrance is an output, not a variable (the start frame is the base's, fixed). The
  end equations x(l) = x_T, e_k . t(l) = 0 hold at every depth, so (eqs 13-16 in space, with
  dl/dd = -1 and t' = R (kappa x e3)) d/dd x(l(d), d) = v(l) - t(l) = 0 and
  d/dd t(l(d), d) = W(l) x t(l) - R(l) (kappa(l) x e3) = 0, i.e. (W - R kappa) x t = 0: the rates
  keep them through the sensitivity's linearised end equations. So W(l^-) = R kappa(l^-) + psi' t
  with the roll psi (R(l) = R_T(0) Rz(psi)) moving at psi' = t(l) . W(l^-) (R kappa is normal to
  t). :func:`frame_velocity3` reports the residual |v(l) - t(l)| ("closure", measured 2e-10 to
  5e-10: the NLP's 64 panels against the numeric curve).
* tunnel (and a connector the tip is still on): the travelling wave. The material point s sits
  at the centreline's u = s - s_a (s_a = L - d + the leg's start, ds_a/dd = -1), R(s) =
  R_T(u) Rz(psi), so v(s) = t(s) -- one unit along the tunnel per unit depth (the analogue of
  eq 15's s_{2i+1}' = s_{2i}' for an interior) -- and W(s) = R(s) kappa(s) + psi' t(s): the
  jumps at the tunnel's junctions travel with the wave and are in R(s) kappa(s) already. They are
  written so, not integrated.
* between (a connector the tip has passed, two-ended, its length fixed): it starts at the exit
  of tunnel i (x fixed in space, s_a moving at -1, its start frame rolling at psi_i'), so
  dkappa/dd = K_u + K_c . dc/dd, with dc/dd the sensitivity of its NLP to the roll of its start
  frame (dR0/dd = R0 e3^ psi_i'); W starts from R kappa(0^+) + psi_i' t (the jump at its start) and
  the next tunnel's psi_{i+1}' = t . W(end^-).
* tip (free end past the last exit, length l = d - T, dl/dd = +1, s_a moving at -1): dkappa/dd
  = K_u + K_c . dc/dd + K_l, dc/dd from the free-ended NLP's sensitivity to its length and the
  roll of its start frame.

The KKT sensitivity
-------------------
Each exterior segment is re-solved at the frame's depth warm from the frame's coefficients (the
planner's own solve, :class:`snakeopt.planner3.SpatialSteps`: its multipliers, its exchange points,
its deferred correction), and its parameter vector p rebuilt as :func:`snakeopt.exterior3.solve_exterior3`
builds it (the rows linearized at the solution). With the Lagrangian f + lam . g of the NLP's own
symbolic expressions (``SpatialExteriorNLP._problem``: the 64-panel chain, not the coarse Hessian
IPOPT steps with), differentiating the KKT conditions of the active set A along p'(d):

    [H  J_A^T] [dc/dd  ]      [d/dd (grad_z L) . p']
    [J_A   0 ] [dlam/dd] = - [d/dd g_A . p'       ]

(H = Hessian of the Lagrangian in z, J_A the Jacobian of the active rows, the right-hand sides
CasADi's forward derivatives jtimes in the direction p'), the spatial analogue of eqs 15-16 held
by the rates. A holds the end equations (5 of them; 1 for the planar ``paper`` family), and every
inequality whose multiplier exceeds :data:`snakeopt.exterior3.ACTIVE_TOL3` and whose value is
within :data:`snakeopt.exterior3.ACTIVE_SLACK3` of its bound (:func:`snakeopt.exterior3._binding`'s
rule, also for the tangent's sense and the curvature bound): those are held as equalities. A
weakly active row (at its bound with a zero multiplier, or with a multiplier but away from its
bound: IPOPT's mu / slack) is left out: the derivative is then the one-sided one of the side where
it stays inactive (a neighbouring depth on the other side may activate it; the FD test picks a
frame whose active set is the same at d +- h). With ``planar`` the coefficients b are held (the
NLP's bounds) and the rows that do not depend on a (out of the plane) are dropped, as
:meth:`snakeopt.exterior3.SpatialExteriorNLP.newton` does.

An active row at an exchange point stands for the semi-infinite constraint min_u g >= 0: the
planner moves the exchange points onto the local minima of the exact clearance (Brent's method),
so the neighbouring depth's contact sits at its own minimum. The reduced constraint
g*(z, p) = g(z, tau*(z, p), p), tau the exchange point's fraction of the length (a parameter of the
NLP), has the gradient g_z (g_tau = 0 at the minimum) but the Hessian g_zz - g_ztau g_ztau^T / g_tautau
and the mixed derivative g_zp - g_ztau g_taup / g_tautau; the differences, times the multiplier,
are added (the planar :meth:`snakeopt.exterior.ExteriorNLP.sensitivity`'s correction, here with
the NLP's own tau, so exact). Without it the rates are off by ~1e-4 per unit depth on pipe_elbows
(measured). Two details make it hold:

* one row a contact (:func:`_one_row_a_contact`): next to a contact, a panel end or an earlier
  exchange point 1e-4 of the length away sits within ACTIVE_SLACK3 of the bound with a multiplier
  of IPOPT's barrier (1e-5 of the contact's) and passes the binding test; held as an equality too it
  pins the contact in place (measured: velocities off by 0.05-0.19). Such rows (the same obstacle's,
  within CONTACT_PANELS panels) are merged into the row of the largest multiplier, which carries
  their total;
* the contact's point on the minimum (:func:`_contacts_on_minima`): the planner's exchange point
  sits up to ~1e-5 of the length off the clearance's minimum (g_tau up to 9e-5); the slot's tau is
  moved there by Newton steps (a panel-end contact moves to a free slot first) before the KKT
  matrices are evaluated (the rates otherwise depend on the planner's tolerance: 1e-5 between two
  re-solves of one frame, 3e-7 after).

Spheres' and the capsule's or cylinder's side rows are exact distances, so the re-linearized rows
add nothing; the supporting-plane rows (a box's, a prism's, a polyhedron's edge or vertex contacts)
lack the obstacle's curvature term lam J^T D_xx J: a face contact (D_xx = 0) is exact and covered;
at an edge or a vertex :func:`frame_velocity3` raises PlanningError (not covered: besides the
missing term, the planner's re-linearization of such a contact creeps -- on pipe_elbows with a cube
for the sphere, edge contacts re-solved from the frame land 1e-7 to 5e-5 away in the coefficients
after 13-22 rounds, both "settled" -- so no sensitivity is checkable there to better than that).
The curvature bound is held at its fixed points (the NLP's), without such a correction.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .curve3 import ModalPiece3
from .errors import PlanningError
from .exterior3 import ACTIVE_SLACK3, ACTIVE_TOL3, _rows
from .path import layout, path_end, tunnel_leg
from .solution3 import SAMPLES3

__all__ = ["frame_velocity3", "add_velocities3", "kkt_sensitivity3", "frame_states3",
           "velocity_steps", "QUAD_PANELS", "CLOSURE_TOL"]

#: Gauss-Legendre panels per exterior segment for the integrals of eq 17-18 (8 nodes each, plus the
#: samples as panel ends): the modal curvature is smooth, the quadrature exact to rounding.
QUAD_PANELS = 64
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
#: Largest |v(end) - t(end)| of a two-ended segment (the rates' eqs 15-16 in space) before
#: :func:`frame_velocity3` raises: the linearised end equations hold to the KKT solve's rounding.
CLOSURE_TOL = 1e-6

_KKT = {}  # id(nlp) -> (nlp, functions)
_FAM = {}


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _kkt_functions(nlp):
    """CasADi functions of the NLP's own expressions: (z, p, lam, dp) -> H, J, d(grad_z L).dp, dg.dp,
    and for each exchange-point row its g_ztau, g_tautau, g_taup . dp (module notes)."""
    hit = _KKT.get(id(nlp))
    if hit is not None and hit[0] is nlp:
        return hit[1]
    prob = nlp._problem  # the NLP's symbolic z, p, f, g (snakeopt.exterior3.SpatialExteriorNLP)
    z, p, f, G = prob["x"], prob["p"], prob["f"], prob["g"]
    lam, dp = ca.SX.sym("lam", G.numel()), ca.SX.sym("dp", p.numel())
    gz = ca.gradient(f + ca.dot(lam, G), z)
    main = ca.Function("kkt3", [z, p, lam, dp], [ca.jacobian(gz, z), ca.jacobian(G, z), ca.jtimes(gz, p, dp),
                                                   ca.jtimes(G, p, dp)])
    P, F, E = nlp.panels, nlp.planes, nlp.exchange
    start = nlp.n_eq + nlp.n_sense + nlp.n_kappa
    tau = p[nlp.layout["tau"]]
    rows = [start + (P + e) * F + j for e in range(E) for j in range(F)]
    gt = ca.vertcat(*[ca.jacobian(G[r], tau[e]) for e in range(E) for r in rows[e * F:(e + 1) * F]])
    gtt = ca.vertcat(*[ca.jacobian(gt[e * F + j], tau[e]) for e in range(E) for j in range(F)])
    ex = ca.Function("exchange3", [z, p, dp], [gt, ca.jacobian(gt, z), gtt, ca.jtimes(gt, p, dp)])
    out = (main, ex, np.array(rows))
    _KKT[id(nlp)] = (nlp, out)
    return out


def kkt_sensitivity3(nlp, z, p, lam, dp, planar=False, zero=False):
    """dz/dd of a spatial exterior optimum z (multipliers ``lam``, parameters ``p``) when the
    parameters move at ``dp`` per unit depth: the KKT conditions of the active set differentiated
    (module notes). Returns (dz shape (2 count,), info dict: active rows, the exchange corrections).
    ``zero`` returns zeros (the test's check that the sensitivity matters)."""
    n = nlp.family.count
    if zero:
        return np.zeros(2 * n), {"active": np.zeros(0, dtype=int)}
    main, ex, xrows = _kkt_functions(nlp)
    z, p, lam, dp = (np.array(v, dtype=float).ravel() for v in (z, p, lam, dp))
    g = nlp.constraints(z, p)
    lo, hi = nlp._lbg, nlp._ubg
    slack = np.minimum(np.abs(g - lo), np.abs(g - hi))
    active = np.zeros(g.size, dtype=bool)
    active[: nlp.n_eq] = True
    active[nlp.n_eq:] = (np.abs(lam[nlp.n_eq:]) > ACTIVE_TOL3) & (slack[nlp.n_eq:] <= ACTIVE_SLACK3)
    lam, merged = _one_row_a_contact(nlp, z, p, lam, active)
    p, lam, moved = _contacts_on_minima(nlp, z, p, lam, active, ex, xrows, dp)
    H, J, Lp, Gp = (np.array(ca.densify(v)) for v in main(z, p, lam, dp))
    Lp, Gp = Lp.ravel(), Gp.ravel()
    corrected = []
    if np.any(active[xrows]):
        gt, gzt, gtt, gtp = (np.array(ca.densify(v)) for v in ex(z, p, dp))
        for k, r in enumerate(xrows):
            if active[r] and gtt[k, 0] > 0:  # a contact at the exchange point, a minimum in tau
                H -= lam[r] * np.outer(gzt[k], gzt[k]) / gtt[k, 0]  # eq 18's rates: the reduced Hessian
                Lp -= lam[r] * gzt[k] * gtp[k, 0] / gtt[k, 0]  # and the reduced mixed derivative
                corrected.append((int(r), float(gt[k, 0]), float(gtt[k, 0])))
    free = np.arange(n) if planar else np.arange(2 * n)
    idx = np.flatnonzero(active)
    JA = J[np.ix_(idx, free)]
    if planar and idx.size:  # the out-of-plane rows do not depend on a (rounding): they hold identically
        big = np.max(np.abs(JA), axis=1)
        keep = big > 1e-10 * max(float(np.max(big)), 1e-300)
        idx, JA = idx[keep], JA[keep]
    m = idx.size
    K = np.block([[H[np.ix_(free, free)], JA.T], [JA, np.zeros((m, m))]])
    rhs = -np.concatenate([Lp[free], Gp[idx]])
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        # a singular KKT matrix: the active rows dependent (LICQ fails: two rows of one contact that
        # _one_row_a_contact did not merge) or the optimum not isolated (on the axis every bending
        # plane is one); the least-squares rate is one of the rates, not the planner's own
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    dz = np.zeros(2 * n)
    dz[free] = sol[: free.size]
    return dz, {"active": idx, "exchange": corrected, "merged": merged, "moved": moved,
                "cond": float(np.linalg.cond(K))}


def _contacts_on_minima(nlp, z, p, lam, active, ex, xrows, dp, steps=6):
    """Each active obstacle row (one a contact, :func:`_one_row_a_contact`) on an exchange point at
    the exact minimum of its row in tau (Newton steps on g_tau = 0 with the NLP's own derivatives):
    a panel-end row's contact moves to a free exchange slot first (its row copied there). The
    planner's exchange point sits within ~1e-5 of the length of the minimum (its row held at a
    point of the previous round's refinement), and the reduced Hessian's correction is evaluated at
    the minimum itself. Returns (p, lam, [(row, tau before, tau after)]); ``active`` in place."""
    P, F = nlp.panels, nlp.planes
    start = nlp.n_eq + nlp.n_sense + nlp.n_kappa
    lay_t, lay_r = nlp.layout["tau"], nlp.layout["rows"]
    p, lam = p.copy(), lam.copy()
    moved = []
    for r in np.flatnonzero(active[start:]):
        q = r // F
        row = start + r
        if q < P:  # a panel end: to a free slot's first plane (its other planes unused)
            tau = p[lay_t]
            free = np.flatnonzero(tau <= 0)
            if not free.size:
                continue
            e = int(free[0])
            rows = p[lay_r].reshape(-1, 12).copy()
            rows[(P + e) * F:(P + e + 1) * F] = rows[(P + e) * F + F - 1]  # (all unused: tau was 0)
            rows[(P + e) * F] = rows[r]
            tau = tau.copy()
            tau[e] = (q + 1) / P
            p[lay_r], p[lay_t] = rows.reshape(-1), tau
            new = start + (P + e) * F
            lam[new], lam[row] = lam[row], 0.0
            active[new], active[row] = True, False
            row = new
        k = int(np.flatnonzero(xrows == row)[0])
        e = (row - start) // F - P
        t0 = float(p[lay_t][e])
        for _ in range(steps):
            gt, _, gtt, _ = (np.array(ca.densify(v)) for v in ex(z, p, dp))
            if not gtt[k, 0] > 0:
                break
            step = gt[k, 0] / gtt[k, 0]
            tau = p[lay_t].copy()
            tau[e] = min(max(tau[e] - step, 1e-12), 1 - 1e-12)
            p[lay_t] = tau
            if abs(step) <= 1e-15:
                break
        moved.append((int(row), t0, float(p[lay_t][e])))
    return p, lam, moved


#: Active rows whose points are within this many panel lengths of each other, of the same obstacle
#: (the same sphere / line row, or plane rows whose normals agree to CONTACT_NORMAL), are one contact.
CONTACT_PANELS = 2.5
CONTACT_NORMAL = 0.1


def _one_row_a_contact(nlp, z, p, lam, active):
    """Merge the active obstacle rows of one contact into its row of the largest multiplier (in place
    on ``active``; returns the multipliers, those of the merged rows added to it, and the merged rows).

    At a contact the planner keeps an exchange point on the clearance's minimum, and points near it
    (a panel end, an earlier exchange point 1e-4 of the length away) sit within ACTIVE_SLACK3 of the
    bound with multipliers of IPOPT's barrier (1e-5 of the contact's): they pass the binding test,
    but held as equalities too they pin the contact in place (two nearby points at the bound), which
    the semi-infinite constraint does not. So one row a contact: the one of the largest multiplier,
    carrying the cluster's total force."""
    start = nlp.n_eq + nlp.n_sense + nlp.n_kappa
    rows_p = np.asarray(p[nlp.layout["rows"]]).reshape(-1, 12)
    obs = np.flatnonzero(active[start:])
    lam = np.array(lam, dtype=float)
    if obs.size < 2:
        return lam, []
    pts = nlp.points(z, p)
    F = nlp.planes
    reach = CONTACT_PANELS * float(p[nlp.layout["length"]][0]) / nlp.panels
    order = obs[np.argsort(-np.abs(lam[start + obs]))]
    taken, merged = set(), []
    for r in order:
        if r in taken:
            continue
        taken.add(r)
        for q in order:
            if q in taken or np.linalg.norm(pts[q // F] - pts[r // F]) > reach:
                continue
            a, b = rows_p[r], rows_p[q]
            same = np.allclose(a[:5], b[:5], rtol=0, atol=1e-12) and np.allclose(a[9:], b[9:], rtol=0, atol=1e-12)
            if a[0] == 0 and b[0] == 0:  # plane rows: the same face if the normals agree
                same = float(a[5:8] @ b[5:8]) >= math.cos(CONTACT_NORMAL)
            if same:
                taken.add(q)
                lam[start + r] += lam[start + q]
                lam[start + q] = 0.0
                active[start + q] = False
                merged.append((int(start + q), int(start + r)))
    return lam, merged


def _family_functions(family):
    """kappa(u, l, c), dkappa/dl, dkappa/du and the basis phi (dkappa/dc) of a family, from its own
    definition (CasADi), evaluated for arrays of u."""
    if family not in _FAM:
        u, l = ca.SX.sym("u"), ca.SX.sym("l")
        c = ca.SX.sym("c", family.count)
        k = family.kappa(u, l, c, ca)
        phi = ca.vertcat(*family.basis(u, l, ca))
        _FAM[family] = ca.Function("modal3", [u, l, c], [ca.jacobian(k, l), ca.jacobian(k, u), phi])
    return _FAM[family]


def _modal_rate(piece, u, dc, du, dl):
    """dkappa/dd (body, shape (m, 2)) of a modal piece (start 0, span l) at local u (shape (m,)):
    K_u du + K_c . dc + K_l dl (module notes)."""
    F = _family_functions(piece.family)
    n = piece.family.count
    out = np.zeros((u.size, 2))
    for j, c in enumerate((piece.coeffs1, piece.coeffs2)):
        kl, ku, phi = (np.array(v) for v in F(u[None, :], piece.span, np.array(c)))
        out[:, j] = du * ku.ravel() + dl * kl.ravel() + dc[j * n:(j + 1) * n] @ phi.reshape(n, -1)
    return out


def _integrate(curve, sa, sb, rate, s_out, W0, v0):
    """v at the arc lengths s_out (in [sa, sb]) and W(sb^-) of an exterior segment on [sa, sb]:
    v(s) = v0 + W0 x (x(s) - x(sa)) + int_sa^s w(rho) x (x(s) - x(rho)) drho, w = R dkappa/dd
    (eq 17), W(s) = W0 + int w (eq 18). ``rate(u)`` gives dkappa/dd (body) at local u = rho - sa."""
    edges = np.unique(np.concatenate([np.linspace(sa, sb, QUAD_PANELS + 1), np.clip(s_out, sa, sb)]))
    a, b = edges[:-1], edges[1:]
    h = 0.5 * (b - a)
    rho = (0.5 * (a + b))[:, None] + h[:, None] * _GL_X[None, :]
    wts = (h[:, None] * _GL_W[None, :]).ravel()
    R, x = curve.pose(rho.ravel())
    kap = np.concatenate([rate(rho.ravel() - sa), np.zeros((rho.size, 1))], axis=1)
    w = np.einsum("mij,mj->mi", R, kap)
    i1 = np.cumsum(np.r_[np.zeros((1, 3)), (w * wts[:, None]).reshape(a.size, -1, 3).sum(1)], axis=0)
    i2 = np.cumsum(np.r_[np.zeros((1, 3)), (np.cross(w, x) * wts[:, None]).reshape(a.size, -1, 3).sum(1)], axis=0)
    xe = curve.position(edges)
    k = np.searchsorted(edges, np.clip(s_out, sa, sb))
    xs = xe[k]
    v = v0 + np.cross(W0, xs - xe[0]) + np.cross(i1[k], xs) - i2[k]
    return v, W0 + i1[-1], v0 + np.cross(W0, xe[-1] - xe[0]) + np.cross(i1[-1], xe[-1]) - i2[-1]


# -- the frame's exterior optima, re-solved -------------------------------------------------------

def _legs(problem, nlp, legs):
    if legs is not None:
        return tuple(legs)
    if len(problem.tunnels) == 1:
        return (tunnel_leg(problem.tunnels[0], 0, 0.0),)
    from .planner3 import spatial_path
    return spatial_path(problem, nlp)


def frame_states3(problem, frame, steps, previous=None):
    """The planner state of a frame (:class:`snakeopt.planner3.SpatialSteps`: base result,
    {between index: result}, tip result or None, {key: start rotation}), each segment re-solved at
    the frame's depth warm from the frame's own coefficients (its multipliers and exchange points
    are not kept in the frame). ``previous``: the state of a neighbouring frame, whose base
    multipliers, exchange points and deferred correction start the base's solve (the same optimum in
    fewer rounds where contacts bind)."""
    from .planner3 import _assemble, _coeffs

    d = frame.depth
    z0 = np.concatenate([frame.coeffs1, frame.coeffs2])
    base = None
    if previous is not None:
        b0 = previous[0]
        try:
            base = steps._base(d, z0, b0.multipliers, b0.offset, b0.exchange, screen=not b0.active)
        except PlanningError:
            base = None
        if base is not None and np.max(np.abs(np.concatenate([base.coeffs1, base.coeffs2]) - z0)) > 1e-6 * max(
                1.0, float(np.max(np.abs(z0)))):
            base = None  # another optimum: solve from the frame alone
    if base is None:
        base = steps._base(d, z0)
    _same_optimum("base", z0, base, d)
    betweens = dict(enumerate(zip(frame.between_coeffs1, frame.between_coeffs2)))
    order = sorted(g.index for r, _, _, _, g in layout(problem.length, steps.legs, d) if r == "between")
    given = {i: np.concatenate(betweens[j]) for j, i in enumerate(order)}
    solved, starts = {}, {}

    def segment(role, leg, R, x, first):
        key = "tip" if role == "tip" else leg.index
        if role == "tip":
            z0 = np.concatenate([frame.tip_coeffs1, frame.tip_coeffs2]) if frame.has_tip else None
        else:
            z0 = given.get(leg.index, first)
        solved[key] = steps._segment(role, leg, R, x, d, None, z0)
        if z0 is not None and (role == "tip" or leg.index in given):
            _same_optimum(role, z0, solved[key], d)
        starts[key] = R
        return _coeffs(solved[key])

    _assemble(problem, steps.legs, d, _coeffs(base), segment)
    return base, {k: v for k, v in solved.items() if k != "tip"}, solved.get("tip"), starts


#: Largest difference (relative to the largest coefficient, at least 1) between a frame's coefficients
#: and their re-solve warm from them: the frame's optimum, re-found to the planner's tolerances.
RESOLVE_TOL = 1e-6


def _same_optimum(role, z0, res, d):
    z = np.concatenate([res.coeffs1, res.coeffs2])
    gap = float(np.max(np.abs(z - z0)))
    if gap > RESOLVE_TOL * max(1.0, float(np.max(np.abs(z0)))):
        raise PlanningError(f"velocity3: the {role} segment at depth {d:.6g}, re-solved warm from the frame's "
                            f"coefficients, lands {gap:.3e} away (another optimum): its sensitivity is not the frame's")


def _params(problem, nlp, res, length, R0, x0, target, tangent, goal_weight=0.0):
    """The parameter vector the result's last solve had (:func:`snakeopt.exterior3.solve_exterior3`),
    its rows linearized at the solution."""
    z = np.concatenate([res.coeffs1, res.coeffs2])
    tau = np.zeros(nlp.exchange) if res.exchange is None else res.exchange
    p = nlp.pack(length, R0, x0, target, tangent, problem.max_curvature, tau=tau, goal_weight=goal_weight)
    p[nlp.layout["xT"]] += res.offset[:3]
    p[nlp.layout["eshift"]] = res.offset[3:]
    if problem.obstacles:
        p = nlp.with_rows(p, _rows(nlp, problem.obstacles, z, p, tau, problem.margin), tau)
    return z, p


def _walk(problem, frame, state, steps, s, zero=False):
    """v at the arc lengths s (physical, shape (m,)) of a frame, with its diagnostics."""
    from .planner3 import spatial_nlp

    L, d, curve = problem.length, frame.depth, frame.curve
    br = curve.breaks
    base_res, betweens, tip_res, _ = state
    segs = layout(L, steps.legs, d)
    v = np.full((s.size, 3), np.nan)
    info = {"closure": [], "rates": {}, "rolls": []}
    W = np.zeros(3)
    vcur = np.zeros(3)
    psi_rate = None
    for role, kind, s0, s1, leg in segs:
        m = (s >= s0 - 1e-12 * L) & (s <= s1 + 1e-12 * L)
        j = int(np.clip(np.searchsorted(br, 0.5 * (s0 + s1), side="right") - 1, 0, len(curve.pieces) - 1))
        if kind == "interior":
            # the travelling wave (eq 15's s_{2i+1}' = s_{2i}'): v = t, W = R kappa + psi' t
            if role == "tunnel":
                R_in = curve.pose(np.array([s0]))[0][0]
                psi_rate = float(R_in[:, 2] @ W)  # the roll the backbone arrives with, per unit depth
                info["rolls"].append(psi_rate)
            R, _ = curve.pose(s[m])
            v[m] = R[:, :, 2]
            Re = curve.pose(np.array([s1]))[0][0]
            last = curve.pieces[int(np.clip(np.searchsorted(br, s1, side="left") - 1, 0, len(curve.pieces) - 1))]
            ke = np.r_[last.kappa(np.array([last.length]))[0], 0.0]
            W, vcur = Re @ ke + psi_rate * Re[:, 2], Re[:, 2]
            continue
        piece = curve.pieces[j]
        if not isinstance(piece, ModalPiece3):
            raise PlanningError(f"velocity3: the {role} segment at [{s0:.6g}, {s1:.6g}] is not a modal piece")
        R0, x0 = (a[0] for a in curve.pose(np.array([s0])))
        dp = np.zeros(steps.nlp.n_params)
        if role == "base":
            res, nlp, planar = base_res, steps.nlp, problem.planar
            t = problem.tunnels[0]
            z, p = _params(problem, nlp, res, L - d, problem.base_frame, problem.base_point, t.entrance, t.direction)
            dp[nlp.layout["length"]] = -1.0
            du, dl = 0.0, -1.0
        else:
            dR0 = R0 @ _hat([0.0, 0.0, psi_rate])  # the start frame rolls with the tunnel before
            if role == "between":
                res, nlp = betweens[leg.index], steps.nlp
                t = problem.tunnels[leg.index + 1]
                z, p = _params(problem, nlp, res, leg.length, R0, x0, t.entrance, t.direction)
                du, dl = 1.0, 0.0
            elif role == "tip":
                res, nlp = tip_res, spatial_nlp(problem.family, free_end=True)
                dp = np.zeros(nlp.n_params)
                goal, wt = ((problem.goal, problem.goal_weight / L**3) if problem.goal is not None else (x0, 0.0))
                z, p = _params(problem, nlp, res, s1 - s0, R0, x0, goal, R0[:, 2], wt)
                dp[nlp.layout["length"]] = 1.0
                du, dl = 1.0, 1.0
            else:
                raise PlanningError(f"velocity3: no velocity for the segment role {role!r}")
            dp[nlp.layout["R0"]] = dR0.reshape(9)
            planar = problem.planar
            # W just past the moving start: the jump R (kappa(0^+) - kappa(s0^-)) (eq 18's j term)
            W = W + R0 @ np.r_[piece.kappa(np.array([0.0]))[0] - _kappa_before(curve, j), 0.0]
        dz, kinfo = kkt_sensitivity3(nlp, z, p, res.multipliers, dp, planar=planar, zero=zero)
        if not zero:
            _plane_contacts_on_faces(problem, nlp, z, p, kinfo["active"], role, d)
        info["rates"][role if role != "between" else ("between", leg.index)] = (dz, kinfo)
        vm, W, v_end = _integrate(curve, s0, s1, lambda u: _modal_rate(piece, u, dz, du, dl), s[m], W, vcur)
        v[m] = vm
        if role != "tip":
            Re = curve.pose(np.array([s1]))[0][0]
            info["closure"].append(float(np.max(np.abs(v_end - Re[:, 2]))))
            # W(s1^-) as the interior after it continues it: its psi' is t . W (R kappa is normal to t)
            vcur = Re[:, 2]
    return v, info


def _plane_contacts_on_faces(problem, nlp, z, p, active, role, d):
    """Raise where a supporting-plane row binds at an edge or a vertex of its obstacle (module notes:
    the row lacks the obstacle's curvature there, and the planner's re-linearization of such a
    contact creeps: its optimum is kept to ~1e-5 only). A face contact (the nearest-point map's
    derivative the projection I - n n^T, by central differences of the obstacle's own
    ``nearest_points``) is exact and passes."""
    start = nlp.n_eq + nlp.n_sense + nlp.n_kappa
    rows = np.asarray(p[nlp.layout["rows"]]).reshape(-1, 12)
    pts = None
    for r in np.asarray(active)[np.asarray(active) >= start] - start:
        row = rows[r]
        if row[0] != 0:
            continue  # a sphere's or a line row: an exact distance
        pts = nlp.points(z, p) if pts is None else pts
        x = pts[r // nlp.planes]
        n = row[5:8]
        face = False
        for o in problem.obstacles:
            if abs(float(o.signed_distance(x[None])[0]) - problem.margin - float(n @ x - row[8])) > 1e-6:
                continue
            delta = 1e-7 * problem.length
            Q = np.stack([(o.nearest_points((x + delta * e)[None])[0] - o.nearest_points((x - delta * e)[None])[0])
                          / (2 * delta) for e in np.eye(3)], axis=1)
            face = np.allclose(Q, np.eye(3) - np.outer(n, n), rtol=0, atol=1e-4)
            if face:
                break
        if not face:
            raise PlanningError(f"velocity3: the {role} segment at depth {d:.6g} is held at an edge or a vertex of a "
                                f"polyhedral obstacle (a supporting-plane row binds at {np.round(x, 6).tolist()}): "
                                f"its sensitivity is not covered (the row lacks the obstacle's curvature)")


def _kappa_before(curve, j):
    """The body curvature at the end of piece j - 1 (the left limit at piece j's start)."""
    q = curve.pieces[j - 1]
    return q.kappa(np.array([q.length]))[0]


def frame_velocity3(problem, solution, k, s=None, nlp=None, legs=None, steps=None, zero=False, info=False,
                    previous=None):
    """v(s) = dx(s, d)/dd at fixed material s for frame k of a spatial solution, shape (m, 3).

    ``s`` are fractions of the length L (as :meth:`SpatialSolution.samples` and solution.json; default
    the frame's SAMPLES3 samples). ``nlp`` is the two-ended segments' NLP
    (:func:`snakeopt.planner3.spatial_nlp` by default), ``legs`` the tip's path
    (:func:`snakeopt.planner3.spatial_path`; built here when not given, which for several tunnels
    builds the connectors again). ``steps`` a :class:`snakeopt.planner3.SpatialSteps` to reuse.
    ``info`` True also returns the diagnostics (each segment's dc/dd and active rows, the closure
    |v(end) - t(end)| of each two-ended segment, the rolls' rates). ``zero`` replaces the KKT
    sensitivity by zero (a test's check). ``previous`` a neighbouring frame's state (``info``'s
    ``"state"``) to start the re-solve of the base from (:func:`frame_states3`). Raises PlanningError where a segment's closure exceeds
    :data:`CLOSURE_TOL` (a sensitivity that does not keep the end equations), or the velocities are not
    finite (a singular sensitivity).
    """
    steps = velocity_steps(problem, nlp, legs) if steps is None else steps
    frame = solution.frames[k]
    s = (np.linspace(0.0, 1.0, SAMPLES3) if s is None else np.asarray(s, dtype=float).ravel()) * problem.length
    state = frame_states3(problem, frame, steps, previous)
    try:
        v, diag = _walk(problem, frame, state, steps, s, zero=zero)
    except np.linalg.LinAlgError as exc:  # lstsq's SVD did not converge: a KKT matrix of non-finite numbers
        raise PlanningError(f"velocity3: frame {k} (depth {frame.depth:.6g}): the KKT sensitivity failed ({exc})") \
            from None
    if not np.all(np.isfinite(v)):
        raise PlanningError(f"velocity3: frame {k} (depth {frame.depth:.6g}): non-finite velocities (the KKT "
                            f"sensitivity of a segment is singular)")
    if not zero and diag["closure"] and max(diag["closure"]) > CLOSURE_TOL:
        raise PlanningError(f"velocity3: frame {k} (depth {frame.depth:.6g}): the rates miss the end equations by "
                            f"{max(diag['closure']):.3e} (v(end) - t(end))")
    diag["state"] = state
    return (v, diag) if info else v


def velocity_steps(problem, nlp, legs):
    from .planner3 import SpatialSteps, _resolved, spatial_nlp

    nlp = nlp or spatial_nlp(problem.family)
    legs = _legs(problem, nlp, legs)
    return SpatialSteps(_resolved(problem, path_end(legs)), nlp, legs, certify=False, predictor=False)


def add_velocities3(problem, solution, nlp=None, legs=None, progress=None, strict=True, skipped=None):
    """The solution with every frame's ``velocity`` (shape (SAMPLES3, 3), at ``solution.samples(k)``'s
    s, per unit depth), as :func:`snakeopt.velocity.add_velocities` in the plane.

    Parameters
    ----------
    problem : SpatialProblem
    solution : SpatialSolution
    nlp, legs
        As :func:`frame_velocity3` (built here when not given).
    progress : callable, optional
        ``progress(k, n)`` after every frame.
    strict : bool
        True: a frame whose velocity is not covered (an edge contact, a re-solve that lands on
        another optimum, rates that miss the end equations) raises. False: that frame keeps
        ``velocity`` None, and ``skipped`` (a list, if given) gets (k, message); the next frame's
        re-solve then starts from its own coefficients.

    Raises
    ------
    PlanningError
        With ``strict``: the first frame not covered, its message naming the frame and the segment.
    """
    from dataclasses import replace

    steps = velocity_steps(problem, nlp, legs)
    frames, state = [], None
    for k, frame in enumerate(solution.frames):
        try:
            v, diag = frame_velocity3(problem, solution, k, steps=steps, info=True, previous=state)
            frames.append(replace(frame, velocity=v))
            state = diag["state"]
        except PlanningError as exc:
            if strict:
                raise
            if skipped is not None:
                skipped.append((k, str(exc)))
            frames.append(replace(frame, velocity=None))
            state = None
        if progress is not None:
            progress(k + 1, len(solution.frames))
    return solution.with_frames(frames)

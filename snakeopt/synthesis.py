"""Tunnels from an obstacle field: a G1 line-arc route from the base to the goal, split into tunnels.

The paper leaves the tunnels to the user (sections 1.4 and 4); this module builds them:

1. **Inflate** every obstacle by r = width/2 + margin + delta (shapely buffers, circumscribed so the
   polygonal buffer contains the true one); delta is the room a corner fillet may cut.
2. **Shortest path** from the base to the goal (through the waypoints, in order) in the visibility
   graph of the inflated obstacles' convex corners (edges tested against the inflated union; the
   search is scipy's Dijkstra).
3. **Fillets**: every corner becomes a tangent arc whose radius is as large as the neighbouring
   segments and the allowance delta permit; where that is below 1/kappa_max, the corner is replaced by
   the shortest curvature-bounded (Dubins) path between the middles of its two segments, kept if it
   stays clear; otherwise the corner is reported.
4. **Split**: stretches of the route within half a width (plus half the width and the margin) of an
   obstacle become tunnels, with a lead of half a width on each side; open stretches longer than
   ``gap`` (default 0.1 of the manipulator length) between them become exterior segments between
   tunnels (the planner's connectors, Figure 3); the last tunnel ends at the goal, so at the end of
   the schedule the tip is there. The first entrance is where the route is first 0.3 of the length
   away from the base (at least 0.15 of the length along it, at most 0.6 of the route).

The result is an ordinary problem (validated by the same rules as a hand-written file). The schedule
ends at the end of the last tunnel along the planner's path; it starts at depth 0 unless the base
segment would then be more than 2.5 times longer than its chord (the paper's example starts at
1/0.4), in which case the tip starts that far inside the first tunnel.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import interrupt
from .curve import ArcPiece, Curve, clip_chain
from .pose import wrap_angle

__all__ = ["SynthesisError", "Route", "shortest_polyline", "fillet_route", "dubins", "split_route", "synthesize_tunnels",
           "random_field"]


#: Largest number of route samples :func:`split_route` takes (a quarter of a width apart): a width
#: below 4 * route length / SPLIT_SAMPLES is refused rather than sampled into gigabytes.
SPLIT_SAMPLES = 200_000


class SynthesisError(ValueError):
    """No route: the goal is blocked, or the route is longer than the manipulator allows."""


@dataclass(frozen=True)
class Route:
    """A G1 route: start pose, pieces (length, curvature), its corner polyline and timings."""

    start: np.ndarray
    heading: float
    pieces: tuple
    corners: np.ndarray
    seconds: float

    @property
    def curve(self) -> Curve:
        return Curve(tuple(ArcPiece(l, k) for l, k in self.pieces), origin=self.start, heading=self.heading)

    @property
    def length(self) -> float:
        return float(sum(l for l, _ in self.pieces))


def _inflate(obstacles, r, quad_segs=3):
    """Inflated obstacles as polygons that contain the true inflation (r around each obstacle).

    A circle becomes a regular polygon circumscribing the circle of radius (radius + r); a polygon is
    buffered with its rounded corners' vertices pushed out so the chords lie outside the true buffer.
    """
    grow = 1.0 / math.cos(math.pi / (4 * quad_segs))
    out = []
    for ob in obstacles:
        if ob.kind == "circle":
            m = 4 * quad_segs
            a = 2 * math.pi * (np.arange(m) + 0.5) / m
            R = (ob.radius + r) / math.cos(math.pi / m)
            out.append(shapely.Polygon(np.stack([ob.center[0] + R * np.cos(a), ob.center[1] + R * np.sin(a)], 1)))
        else:
            out.append(shapely.buffer(shapely.Polygon(ob.vertices), r * grow, quad_segs=quad_segs))
    return out


def _convex_vertices(poly):
    """Convex vertices of a polygon's rings with their ring neighbours: arrays (m, 2), (m, 2), (m, 2)."""
    out, prevs, nexts = [], [], []
    rings = [poly.exterior] + list(poly.interiors)
    for ring in rings:
        c = np.asarray(ring.coords)[:-1]
        if len(c) < 3:
            continue
        ccw = ring.is_ccw
        prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
        cross = (c[:, 0] - prev[:, 0]) * (nxt[:, 1] - c[:, 1]) - (c[:, 1] - prev[:, 1]) * (nxt[:, 0] - c[:, 0])
        # a vertex where the ring turns the way of its orientation is convex for the solid it bounds
        # (for a hole the free side is inside the ring, so its reflex vertices are the useful ones)
        convex = cross > 0 if ccw else cross < 0
        if ring is not poly.exterior:
            convex = np.ones(len(c), dtype=bool)  # inside an enclosed free region: keep every vertex
        out.append(c[convex])
        prevs.append(prev[convex])
        nexts.append(nxt[convex])
    if not out:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(out), np.concatenate(prevs), np.concatenate(nexts)


#: Node pairs tested for visibility at a time by shortest_polyline (memory, and the Ctrl-C latency).
VISIBILITY_BLOCK = 200_000


def shortest_polyline(obstacles, start, goal, r, waypoints=(), goal_heading=None, approach=(), scale=1.0):
    """Shortest polyline from ``start`` to ``goal`` keeping ``r`` from every obstacle (visibility graph).

    With ``goal_heading`` the route arrives along it: a last waypoint is put back from the goal by the
    first of the ``approach`` distances whose point is free. ``scale`` is the problem's length unit
    (the manipulator length): the geometric tolerances are relative to it.
    Returns an array of corners, shape (m, 2). Raises SynthesisError when the goal is unreachable.
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    inflated = _inflate(obstacles, r)
    union = shapely.union_all(inflated) if inflated else shapely.Polygon()
    solid = shapely.buffer(union, -1e-9 * scale) if not union.is_empty else union
    shapely.prepare(solid)
    waypoints = [np.asarray(w, float) for w in waypoints]
    if goal_heading is not None:
        tangent = np.array([math.sin(goal_heading), math.cos(goal_heading)])
        for back in approach:
            p = goal - back * tangent
            seg = shapely.LineString([p, goal])
            if solid.is_empty or not shapely.intersects(solid, seg):
                waypoints.append(p)
                break
        else:
            raise SynthesisError(f"no route: there is no room to arrive at the goal along heading {goal_heading:.4g} "
                                 f"(the approach of {min(approach):.4g} meets an inflated obstacle)")
    stops = [start] + waypoints + [goal]
    for i, p in enumerate(stops[1:], 1):
        if not solid.is_empty and solid.contains(shapely.Point(p)):
            what = "the goal" if i == len(stops) - 1 else f"waypoint {i - 1}"
            raise SynthesisError(f"no route: {what} {p.tolist()} is within {r:.4g} (half the width plus the "
                                 f"margin) of an obstacle")
    polys = [] if union.is_empty else (list(union.geoms) if hasattr(union, "geoms") else [union])
    parts = [_convex_vertices(p) for p in polys]
    verts = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, 2))
    vprev = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, 2))
    vnext = np.concatenate([p[2] for p in parts]) if parts else np.zeros((0, 2))
    if len(verts):
        keep = ~shapely.contains_xy(solid, verts[:, 0], verts[:, 1])
        verts, vprev, vnext = verts[keep], vprev[keep], vnext[keep]
    route = [start]
    for a, b in zip(stops[:-1], stops[1:]):
        nodes = np.vstack([a, b, verts])
        prev = np.vstack([a, b, vprev])
        nxt = np.vstack([a, b, vnext])
        m = len(nodes)
        edges_i, edges_j, edges_w = [], [], []
        rows = max(1, VISIBILITY_BLOCK // m)
        # the pairs (i < j) in blocks of rows: memory stays at a block's size, and a Ctrl-C is
        # acted on between blocks (a field with thousands of corners takes seconds)
        for r0 in range(0, m, rows):
            I, J = np.meshgrid(np.arange(r0, min(m, r0 + rows)), np.arange(m), indexing="ij")
            keep_ij = J > I
            i, j = I[keep_ij], J[keep_ij]
            # a shortest path leaves and meets an obstacle corner tangentially: both ring neighbours of
            # the corner lie on one side of the edge (a cheap test that removes most pairs before the exact one)
            d = nodes[j] - nodes[i]

            def side(p, q, d=d):
                return d[:, 0] * (q[:, 1] - p[:, 1]) - d[:, 1] * (q[:, 0] - p[:, 0])

            tangent = np.ones(i.size, dtype=bool)
            for end in (i, j):
                corner = end >= 2
                s1, s2 = side(nodes[end], prev[end]), side(nodes[end], nxt[end])
                tangent &= ~corner | (s1 * s2 >= -1e-15 * scale**4)
            i, j = i[tangent], j[tangent]
            segs = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
            ok = ~shapely.intersects(solid, segs) if not solid.is_empty else np.ones(i.size, bool)
            edges_i.append(i[ok])
            edges_j.append(j[ok])
            edges_w.append(np.hypot(*(nodes[i] - nodes[j]).T)[ok])
            interrupt.check()
        i, j, w = (np.concatenate(e) for e in (edges_i, edges_j, edges_w))
        g = csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(m, m))
        dist, pred = dijkstra(g, indices=0, return_predecessors=True)
        if not math.isfinite(dist[1]):
            raise SynthesisError(f"no route: the way from {a.tolist()} to {b.tolist()} is blocked (obstacles "
                                 f"inflated by half the width plus the margin, {r:.4g}, close every passage)")
        path, k = [], 1
        while k != 0:
            path.append(nodes[k])
            k = pred[k]
        route += path[::-1]
    return np.array(route)


def _mod2pi(a):
    return a % (2 * math.pi)


def dubins(p0, th0, p1, th1, r, scale=1.0):
    """Shortest Dubins path (curvature bound 1/r) between two poses, as (length, curvature) pieces.

    Headings are clockwise from +x2 (the paper's); every word (LSL, RSR, LSR, RSL, RLR, LRL) is built
    and the shortest whose end pose matches to 1e-9 (positions relative to ``scale``) is returned
    (None if none does).
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    phi0, phi1 = math.pi / 2 - th0, math.pi / 2 - th1  # counter-clockwise from +x1
    dx, dy = p1 - p0
    D = math.hypot(dx, dy)
    d = D / r
    ang = math.atan2(dy, dx)
    a, b = _mod2pi(phi0 - ang), _mod2pi(phi1 - ang)
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    words = []
    p2 = 2 + d * d - 2 * math.cos(a - b) + 2 * d * (sa - sb)
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        words.append(("LSL", _mod2pi(-a + tmp), math.sqrt(p2), _mod2pi(b - tmp)))
    p2 = 2 + d * d - 2 * math.cos(a - b) + 2 * d * (sb - sa)
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        words.append(("RSR", _mod2pi(a - tmp), math.sqrt(p2), _mod2pi(-b + tmp)))
    p2 = -2 + d * d + 2 * math.cos(a - b) + 2 * d * (sa + sb)
    if p2 >= 0:
        pp = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, pp)
        words.append(("LSR", _mod2pi(-a + tmp), pp, _mod2pi(-_mod2pi(b) + tmp)))
    p2 = -2 + d * d + 2 * math.cos(a - b) - 2 * d * (sa + sb)
    if p2 >= 0:
        pp = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, pp)
        words.append(("RSL", _mod2pi(a - tmp), pp, _mod2pi(b - tmp)))
    tmp = (6 - d * d + 2 * math.cos(a - b) + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        pp = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + pp / 2)
        words.append(("RLR", t, pp, _mod2pi(a - b - t + pp)))
    tmp = (6 - d * d + 2 * math.cos(a - b) + 2 * d * (-sa + sb)) / 8
    if abs(tmp) <= 1:
        pp = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + pp / 2)
        words.append(("LRL", t, pp, _mod2pi(b - a - t + pp)))
    best = None
    for name, t, pmid, q in sorted(words, key=lambda w: w[1] + w[2] + w[3]):
        k = {"L": -1.0 / r, "R": 1.0 / r, "S": 0.0}
        pieces = [(t * r, k[name[0]]), (pmid * r, k[name[1]]), (q * r, k[name[2]])]
        pieces = [(l, c) for l, c in pieces if l > 1e-12 * scale]
        if not pieces:
            continue
        c = Curve(tuple(ArcPiece(l, kk) for l, kk in pieces), origin=p0, heading=th0)
        end, th = c.end_frame()
        if np.hypot(*(end - p1)) < 1e-9 * scale and abs(wrap_angle(th - th1)) < 1e-9:
            best = tuple(pieces)
            break
    return best


def fillet_route(corners, r_min, allowance, heading=None, clear=None, scale=1.0):
    """Replace every corner of a polyline by a tangent arc (G1 chain of lines and arcs).

    Each arc's radius is the largest that keeps the arc within ``allowance`` of its corner and its
    tangent points within half of each neighbouring segment; it must be at least ``r_min``. Where no
    such arc fits, the corner is replaced by the shortest curvature-bounded (Dubins) path between the
    midpoints of its two segments, accepted if ``clear(xy)`` (a polyline test; default: accept) holds.

    Lengths below 1e-12 ``scale`` (the problem's length unit) are dropped.

    Returns (start point, start heading, pieces) with pieces as (length, signed curvature).
    """
    P = np.asarray(corners, float)
    # drop repeated points
    keep = np.concatenate(([True], np.hypot(*np.diff(P, axis=0).T) > 1e-12 * scale))
    P = P[keep]
    d = np.diff(P, axis=0)
    L = np.hypot(*d.T)
    head = np.arctan2(d[:, 0], d[:, 1])  # clockwise from +x2
    pieces = []
    used_start = np.zeros(len(L))
    used_end = np.zeros(len(L))
    arcs = []
    for c in range(1, len(P) - 1):
        turn = wrap_angle(head[c] - head[c - 1])  # + = clockwise
        if abs(turn) < 1e-12:
            arcs.append(None)
            continue
        t = math.tan(abs(turn) / 2)
        dev = 1 / math.cos(abs(turn) / 2) - 1
        R = min(allowance / dev if dev > 0 else math.inf, 0.5 * L[c - 1] / t, 0.5 * L[c] / t)
        if R < r_min:
            # a Dubins path from the middle of the incoming segment to the middle of the outgoing one
            ta, tb = 0.5 * L[c - 1], 0.5 * L[c]
            if used_end[c - 1] or used_start[c - 1] > 0.5 * L[c - 1] - 1e-12 * scale:
                ta = 0.5 * (L[c - 1] - used_start[c - 1])
            A = P[c] - ta * d[c - 1] / L[c - 1]
            B = P[c] + tb * d[c] / L[c]
            path = dubins(A, head[c - 1], B, head[c], r_min, scale)
            ok = path is not None
            if ok and clear is not None:
                cv = Curve(tuple(ArcPiece(l, k) for l, k in path), origin=A, heading=head[c - 1])
                ok = clear(cv.position(np.linspace(0, cv.length, 200)))
            if not ok:
                raise SynthesisError(f"no route within the curvature bound: the corner at {P[c].round(4).tolist()} "
                                     f"turns {math.degrees(abs(turn)):.1f} deg, only a radius {R:.4g} fits (below "
                                     f"1/max_curvature = {r_min:.4g}) and no clear Dubins path replaces it")
            used_end[c - 1] = ta
            used_start[c] = tb
            arcs.append(("dubins", path))
            continue
        T = R * t
        used_end[c - 1] = T
        used_start[c] = T
        arcs.append((R * abs(turn), math.copysign(1 / R, turn)))
    for s in range(len(L)):
        line = L[s] - used_start[s] - used_end[s]
        if line > 1e-12 * scale:
            pieces.append((float(line), 0.0))
        if s < len(arcs) and arcs[s] is not None:
            if arcs[s][0] == "dubins":
                pieces.extend((float(l), float(k)) for l, k in arcs[s][1])
            else:
                pieces.append((float(arcs[s][0]), float(arcs[s][1])))
    return P[0], float(head[0]), tuple(pieces)


def split_route(route: Route, obstacles, width, margin, close, gap, lead, min_entry, scale=1.0):
    """Tunnel spans [a, b] (route arclength) where the route passes within ``close`` of obstacles.

    The last span always ends at the goal (the route's end); the first starts no earlier than
    ``min_entry`` along the route.
    """
    curve = route.curve
    total = route.length
    need = total / (0.25 * width)  # samples a quarter of a width apart
    if not need <= SPLIT_SAMPLES:
        raise SynthesisError(f"a width of {width:.4g} would need {need:.3g} samples along the route of length "
                             f"{total:.4g}, more than the {SPLIT_SAMPLES} allowed; use a width of at least "
                             f"{4 * total / SPLIT_SAMPLES:.3g}")
    s = np.linspace(0.0, total, max(400, int(need)))
    xy = curve.position(s)
    pts = shapely.points(xy)
    clear = np.full(s.size, np.inf)
    for ob in obstacles:
        clear = np.minimum(clear, shapely.distance(ob.geometry, pts))
    near = clear < width / 2 + margin + close
    spans = []
    i = 0
    while i < s.size:
        if near[i]:
            j = i
            while j + 1 < s.size and near[j + 1]:
                j += 1
            spans.append([max(s[i] - lead, min_entry), min(s[j] + lead, total)])
            i = j + 1
        else:
            i += 1
    if not spans:
        spans = [[max(total - 2 * lead, min_entry), total]]
    spans[-1][1] = total
    merged = [spans[0]]
    for a, b in spans[1:]:
        if a - merged[-1][1] < gap:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    merged = [sp for sp in merged if sp[1] - sp[0] > 1e-9 * scale]
    return [(float(a), float(b)) for a, b in merged]


def synthesize_tunnels(obstacles, base, goal, width, margin, max_curvature, length, waypoints=(), gap=None,
                       goal_heading=None):
    """Synthesize tunnels for a field; returns (list of tunnel dicts, Route, report dict).

    Tunnel dicts have the problem-file keys (``entrance``, ``heading``, ``width``, ``pieces``).
    """
    t0 = time.perf_counter()
    r_min = 1.0 / max_curvature if math.isfinite(max_curvature) else 0.0
    r_min = max(r_min, 0.6 * width)  # an arc tighter than half the width has a degenerate inner wall
    allowance = max(0.25 * width, r_min * 0.05)
    r = width / 2 + margin + allowance
    approach = [f * max(width, r_min) for f in (3.0, 2.0, 1.5, 1.0)]
    corners = shortest_polyline(obstacles, base, goal, r, waypoints, goal_heading, approach, scale=length)
    inflated = shapely.union_all(_inflate(obstacles, width / 2 + margin)) if obstacles else None

    def clear(xy):
        return inflated is None or not shapely.intersects(inflated, shapely.LineString(xy))

    start, heading, pieces = fillet_route(corners, r_min, allowance, clear=clear, scale=length)
    route = Route(np.asarray(start), heading, pieces, corners, time.perf_counter() - t0)
    if route.length >= length:
        raise SynthesisError(f"the shortest route is too long: it needs length {route.length:.4g} from the base to "
                             f"the goal, the manipulator has {length:g}")
    gap = 0.1 * length if gap is None else gap
    # the first entrance: where the base is at least 0.3 of the length away (so the base segment does
    # not coil at the start; the paper's example has 0.4), and never beyond 0.6 of the route
    ss = np.linspace(0.0, route.length, 2000)
    chord = np.hypot(*(route.curve.position(ss) - np.asarray(base, float)).T)
    far = ss[chord >= 0.3 * length]
    min_entry = min(max(0.15 * length, far[0] if far.size else 0.0), 0.6 * route.length)
    spans = split_route(route, obstacles, width, margin, close=0.5 * width, gap=gap, lead=0.5 * width,
                        min_entry=min_entry, scale=length)
    curve = route.curve
    tunnels = []
    for a, b in spans:
        p, th = curve.frame(a)
        pcs = clip_chain(pieces, a, b, tol=1e-12 * length)
        tunnels.append({"entrance": [float(p[0]), float(p[1])], "heading": float(th), "width": float(width),
                        "pieces": [{"line": l} if k == 0 else {"arc": l, "curvature": k} for l, k in pcs]})
    report = {"route_length": route.length, "tunnels": len(tunnels), "spans": spans,
              "corners": len(corners), "seconds": time.perf_counter() - t0}
    return tunnels, route, report


def random_field(seed, count, box=((-0.45, 0.25), (0.45, 0.75)), keep_clear=(), radius=(0.015, 0.05)):
    """A seeded random field of ``count`` polygons and circles inside ``box`` (for problems/ files).

    ``keep_clear`` is a list of (point, distance) that no obstacle may come within.
    Returns a list of problem-file obstacle tables.
    """
    rng = np.random.default_rng(seed)
    (x0, y0), (x1, y1) = box
    out, tries = [], 0
    geoms = []
    while len(out) < count and tries < 100 * count:
        tries += 1
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        rad = rng.uniform(*radius)
        if any(np.hypot(*(c - np.asarray(p))) < d + rad for p, d in keep_clear):
            continue
        if rng.random() < 0.5:
            g = shapely.Point(c).buffer(rad, quad_segs=32)
            tab = {"circle": [round(float(c[0]), 6), round(float(c[1]), 6), round(float(rad), 6)]}
        else:
            k = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            rr = rad * rng.uniform(0.6, 1.0, k)
            pts = np.stack([c[0] + rr * np.sin(ang), c[1] + rr * np.cos(ang)], 1)
            g = shapely.Polygon(pts)
            if not g.is_valid or g.area < 1e-5:
                continue
            tab = {"polygon": [[round(float(x), 6), round(float(y), 6)] for x, y in pts]}
        if any(g.distance(h) < 0.07 for h in geoms):  # leave passages between obstacles
            continue
        geoms.append(g)
        out.append(tab)
    return out

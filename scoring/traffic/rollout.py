"""NAVSIM v2.2's IDM traffic rolled out against K simulated egos at once, compiled
(`NavsimIDMAgentManager.propagate_agents`, nuPlan's `IDMAgent` and `IDMPolicy`).

Per 0.1 s step, in the builder's order (each vehicle sees the ones before it already moved):
agents farther than 100 m from the ego's rear axle are removed for good; each vehicle's lead is the
nearest occupancy entry (the ego, or another vehicle's footprint stretched by speed x headway) that
meets its remaining path buffered by half its width, measured from its own stored footprint; with
no lead the path's end is a stopped obstacle. IDM then moves it by one forward-Euler step.

Shapes are shapely's: a buffered path with flat caps is the union of its segments' rectangles and
round-join fans (GEOS's fillet, 8 segments a quadrant), so each geometry is a set of convex pieces
and `intersects` / `distance` are exact on them. GEOS's input simplification (1 % of the buffer
distance) is not reproduced; it moves a corridor's inner edge by millimetres.

All pieces live in one pool: each vehicle's path pieces (piece 2j the rectangle of segment j,
2j - 1 the fan at vertex j, empty where the path runs straight on), then three slots per
occupancy entry (its box and the two cut ends of its path span). An entry is those slots plus a
range of its vehicle's path pieces, so nothing is copied as vehicles move.
"""

from __future__ import annotations

import numba
import numpy as np

from navplan.data.constants import EGO_HALF_LENGTH, EGO_HALF_WIDTH, SIM_DT, SIM_STATES
from navplan.scoring.traffic.parameters import NAVSIM_IDM, IdmParameters
from navplan.scoring.traffic.placement import IdmScene

MAX_VERTICES = 20  # a fan of a half turn: the vertex, 17 arc points
QUADRANT_SEGMENTS = 8  # shapely's default `quad_segs`
OWN = 3  # an entry's own pieces: box, span head, span tail


@numba.njit(cache=True)
def _search(path_progress, i, m, s, right):
    """np.searchsorted(path_progress[i, :m], s, side), without a view."""
    lo, hi = 0, m
    while lo < hi:
        mid = (lo + hi) // 2
        if path_progress[i, mid] < s or (right and path_progress[i, mid] == s):
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _pose(path_xy, path_heading, path_progress, i, m, s):
    """`InterpolatedPath.get_state_at_progress` of path i at s (within its ends): scipy's linear
    `interp1d` of x, y and the unwrapped heading."""
    hi = min(max(_search(path_progress, i, m, s, False), 1), m - 1)
    lo = hi - 1
    span = path_progress[i, hi] - path_progress[i, lo]
    ds = s - path_progress[i, lo]
    x = (path_xy[i, hi, 0] - path_xy[i, lo, 0]) / span * ds + path_xy[i, lo, 0]
    y = (path_xy[i, hi, 1] - path_xy[i, lo, 1]) / span * ds + path_xy[i, lo, 1]
    h = (path_heading[i, hi] - path_heading[i, lo]) / span * ds + path_heading[i, lo]
    return x, y, (h + np.pi) % (2 * np.pi) - np.pi


@numba.njit(cache=True)
def _bounded(progress, path_progress, i, m):
    """`IDMAgent._clamp_progress`: progress held to path i's ends."""
    return min(max(progress, path_progress[i, 0]), path_progress[i, m - 1])


# --- the piece pool: vertices [S, V, 2], counts [S], boxes [S, 4] (xmin, ymin, xmax, ymax) ---


@numba.njit(cache=True)
def _fit_box(verts, counts, boxes, p):
    """Piece p's bounding box and bounding circle: boxes[p] = xmin, ymin, xmax, ymax, cx, cy, r."""
    boxes[p, 0], boxes[p, 1] = verts[p, 0, 0], verts[p, 0, 1]
    boxes[p, 2], boxes[p, 3] = verts[p, 0, 0], verts[p, 0, 1]
    for v in range(1, counts[p]):
        boxes[p, 0] = min(boxes[p, 0], verts[p, v, 0])
        boxes[p, 1] = min(boxes[p, 1], verts[p, v, 1])
        boxes[p, 2] = max(boxes[p, 2], verts[p, v, 0])
        boxes[p, 3] = max(boxes[p, 3], verts[p, v, 1])
    cx, cy = 0.5 * (boxes[p, 0] + boxes[p, 2]), 0.5 * (boxes[p, 1] + boxes[p, 3])
    r2 = 0.0
    for v in range(counts[p]):
        dx, dy = verts[p, v, 0] - cx, verts[p, v, 1] - cy
        r2 = max(r2, dx * dx + dy * dy)
    boxes[p, 4], boxes[p, 5], boxes[p, 6] = cx, cy, np.sqrt(r2)


@numba.njit(cache=True)
def _apart(boxes, p, q):
    """A lower bound on the distance between pieces p and q: their bounding circles' gap."""
    dx, dy = boxes[p, 4] - boxes[q, 4], boxes[p, 5] - boxes[q, 5]
    return np.sqrt(dx * dx + dy * dy) - boxes[p, 6] - boxes[q, 6]


@numba.njit(cache=True)
def _circles_meet(boxes, p, q):
    dx, dy, r = boxes[p, 4] - boxes[q, 4], boxes[p, 5] - boxes[q, 5], boxes[p, 6] + boxes[q, 6]
    return dx * dx + dy * dy <= r * r


@numba.njit(cache=True)
def _empty(box):
    box[0], box[1], box[2], box[3] = np.inf, np.inf, -np.inf, -np.inf


@numba.njit(cache=True)
def _grow(box, other):
    box[0], box[1] = min(box[0], other[0]), min(box[1], other[1])
    box[2], box[3] = max(box[2], other[2]), max(box[3], other[3])


@numba.njit(cache=True)
def _gap(a, b):
    """Distance between two boxes, 0 where they meet (inf for an empty one)."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return np.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True)
def _rectangle(verts, counts, boxes, p, ax, ay, bx, by, ux, uy, r):
    """Piece p: the flat-capped buffer by r of segment a -> b (unit direction u)."""
    ox, oy = -uy * r, ux * r
    verts[p, 0, 0], verts[p, 0, 1] = ax + ox, ay + oy
    verts[p, 1, 0], verts[p, 1, 1] = ax - ox, ay - oy
    verts[p, 2, 0], verts[p, 2, 1] = bx - ox, by - oy
    verts[p, 3, 0], verts[p, 3, 1] = bx + ox, by + oy
    counts[p] = 4
    _fit_box(verts, counts, boxes, p)


@numba.njit(cache=True)
def _oriented_box(verts, counts, boxes, p, cx, cy, heading, half_length, half_width):
    """Piece p: an oriented box, corners FL, RL, RR, FR (nuPlan's `OrientedBox`)."""
    c, s = np.cos(heading), np.sin(heading)
    lon_x, lon_y = half_length * c, half_length * s
    lat_x, lat_y = -half_width * s, half_width * c
    verts[p, 0, 0], verts[p, 0, 1] = cx + (lat_x + lon_x), cy + (lat_y + lon_y)
    verts[p, 1, 0], verts[p, 1, 1] = cx + (lat_x - lon_x), cy + (lat_y - lon_y)
    verts[p, 2, 0], verts[p, 2, 1] = cx + (-lat_x - lon_x), cy + (-lat_y - lon_y)
    verts[p, 3, 0], verts[p, 3, 1] = cx + (-lat_x + lon_x), cy + (-lat_y + lon_y)
    counts[p] = 4
    _fit_box(verts, counts, boxes, p)


@numba.njit(cache=True)
def _fan(verts, counts, boxes, p, vx, vy, pux, puy, ux, uy, r):
    """Piece p: the round join at vertex v between directions pu and u, on the outer side
    (GEOS's `addCornerFillet`: arc points every turn / round(turn / quantum), none for a slight bend)."""
    cross = pux * uy - puy * ux
    if cross == 0.0:
        counts[p] = 0
        _empty(boxes[p])
        return
    turn = np.arctan2(cross, pux * ux + puy * uy)
    side = -1.0 if cross > 0 else 1.0  # the outer side: right of a left turn
    verts[p, 0, 0], verts[p, 0, 1] = vx, vy
    verts[p, 1, 0], verts[p, 1, 1] = vx - side * r * puy, vy + side * r * pux
    c = 2
    segments = int(abs(turn) / (np.pi / 2 / QUADRANT_SEGMENTS) + 0.5)
    if segments >= 1:
        a0 = np.arctan2(side * pux, -side * puy)  # the normal on that side
        step = turn / segments
        for k in range(1, segments):
            verts[p, c, 0], verts[p, c, 1] = vx + r * np.cos(a0 + k * step), vy + r * np.sin(a0 + k * step)
            c += 1
    verts[p, c, 0], verts[p, c, 1] = vx - side * r * uy, vy + side * r * ux
    counts[p] = c + 1
    _fit_box(verts, counts, boxes, p)


@numba.njit(cache=True)
def _separated(verts, a, na, b, nb):
    """Whether an edge normal of piece a separates it from piece b (closed intervals)."""
    for i in range(na):
        j = i + 1 if i + 1 < na else 0
        ex, ey = verts[a, j, 0] - verts[a, i, 0], verts[a, j, 1] - verts[a, i, 1]
        if ex == 0.0 and ey == 0.0:
            continue
        pmin = pmax = -ey * verts[a, 0, 0] + ex * verts[a, 0, 1]
        for v in range(1, na):
            d = -ey * verts[a, v, 0] + ex * verts[a, v, 1]
            pmin, pmax = min(pmin, d), max(pmax, d)
        qmin = qmax = -ey * verts[b, 0, 0] + ex * verts[b, 0, 1]
        for v in range(1, nb):
            d = -ey * verts[b, v, 0] + ex * verts[b, v, 1]
            qmin, qmax = min(qmin, d), max(qmax, d)
        if pmax < qmin or qmax < pmin:
            return True
    return False


@numba.njit(cache=True)
def _pieces_meet(verts, counts, a, b):
    na, nb = counts[a], counts[b]
    return not (_separated(verts, a, na, b, nb) or _separated(verts, b, nb, a, na))


@numba.njit(cache=True)
def _point_segment_squared(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    denominator = dx * dx + dy * dy
    t = 0.0 if denominator == 0.0 else ((px - ax) * dx + (py - ay) * dy) / denominator
    t = min(max(t, 0.0), 1.0)
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return ex * ex + ey * ey


@numba.njit(cache=True)
def _point_segment(px, py, ax, ay, bx, by):
    return np.sqrt(_point_segment_squared(px, py, ax, ay, bx, by))


@numba.njit(cache=True)
def _pieces_distance(verts, counts, boxes, a, b):
    """Distance between convex pieces a and b: 0 where they meet, else the nearest vertex-edge pair."""
    if _circles_meet(boxes, a, b) and _pieces_meet(verts, counts, a, b):
        return 0.0
    best = np.inf
    for first, second in ((a, b), (b, a)):
        n1, n2 = counts[first], counts[second]
        for i in range(n1):
            j = i + 1 if i + 1 < n1 else 0
            ax, ay, bx, by = verts[first, i, 0], verts[first, i, 1], verts[first, j, 0], verts[first, j, 1]
            for v in range(n2):
                best = min(best, _point_segment_squared(verts[second, v, 0], verts[second, v, 1], ax, ay, bx, by))
    return np.sqrt(best)


@numba.njit(cache=True)
def _slot(e, t, own0, first):
    return own0 + OWN * e + t if t < OWN else first[e] + t - OWN


@numba.njit(cache=True)
def _corridor_meets(a, b, i, r, path_xy, stride, own0, first, stop, verts, counts, boxes, entry_box):
    """shapely's `intersects` between entry a, vehicle i's path span buffered by r, and entry b.
    Path pieces are culled by their segment's distance to b's bounding circle: every piece of
    segment j (its rectangle, the fan at its first vertex) lies within r of it."""
    if _gap(entry_box[a], entry_box[b]) > 0.0:
        return False
    cx, cy = 0.5 * (entry_box[b, 0] + entry_box[b, 2]), 0.5 * (entry_box[b, 1] + entry_box[b, 3])
    w, h = entry_box[b, 2] - entry_box[b, 0], entry_box[b, 3] - entry_box[b, 1]
    reach = r + 0.5 * np.sqrt(w * w + h * h)
    base = i * stride
    for s in range(OWN + stop[a] - first[a]):
        p = _slot(a, s, own0, first)
        if counts[p] == 0 or _gap(boxes[p], entry_box[b]) > 0.0:
            continue
        if s >= OWN:
            j = (p - base + 1) // 2
            if (
                _point_segment(cx, cy, path_xy[i, j, 0], path_xy[i, j, 1], path_xy[i, j + 1, 0], path_xy[i, j + 1, 1])
                > reach
            ):
                continue
        for t in range(OWN + stop[b] - first[b]):
            q = _slot(b, t, own0, first)
            if counts[q] and _circles_meet(boxes, p, q) and _pieces_meet(verts, counts, p, q):
                return True
    return False


@numba.njit(cache=True)
def _entries_distance(a, b, own0, first, stop, verts, counts, boxes, entry_box):
    """shapely's `distance` between entries a and b: bounded first by their boxes' distance, then
    every pair of pieces whose circles lie closer than the best so far."""
    best = _pieces_distance(verts, counts, boxes, own0 + OWN * a, own0 + OWN * b)
    for s in range(OWN + stop[a] - first[a]):
        if best == 0.0:
            return 0.0
        p = _slot(a, s, own0, first)
        if counts[p] == 0 or _gap(boxes[p], entry_box[b]) >= best:
            continue
        for t in range(OWN + stop[b] - first[b]):
            q = _slot(b, t, own0, first)
            if counts[q] and _apart(boxes, p, q) < best:
                best = min(best, _pieces_distance(verts, counts, boxes, p, q))
    return best


@numba.njit(cache=True)
def _path_pieces(path_xy, path_points, half_width, verts, counts, boxes, stride):
    """Each vehicle's path buffered by half its width, from pool index i * stride; returns unit
    segment directions [N, P, 2] and the suffix boxes [N, stride + 1, 4] (pieces q onward)."""
    n, points = path_xy.shape[0], path_xy.shape[1]
    directions = np.zeros((n, points, 2))
    suffix = np.empty((n, stride + 1, 4))
    for i in range(n):
        base, m, r = i * stride, path_points[i], half_width[i]
        for q in range(stride):
            counts[base + q] = 0
            _empty(boxes[base + q])
        for j in range(m - 1):
            dx, dy = path_xy[i, j + 1, 0] - path_xy[i, j, 0], path_xy[i, j + 1, 1] - path_xy[i, j, 1]
            length = np.sqrt(dx * dx + dy * dy)
            ux, uy = dx / length, dy / length
            directions[i, j, 0], directions[i, j, 1] = ux, uy
            ax, ay = path_xy[i, j, 0], path_xy[i, j, 1]
            _rectangle(
                verts, counts, boxes, base + 2 * j, ax, ay, path_xy[i, j + 1, 0], path_xy[i, j + 1, 1], ux, uy, r
            )
            if j > 0:
                pux, puy = directions[i, j - 1, 0], directions[i, j - 1, 1]
                _fan(verts, counts, boxes, base + 2 * j - 1, ax, ay, pux, puy, ux, uy, r)
        _empty(suffix[i, stride])
        for q in range(stride - 1, -1, -1):
            suffix[i, q] = suffix[i, q + 1]
            _grow(suffix[i, q], boxes[base + q])
    return directions, suffix


@numba.njit(cache=True)
def _set_span(
    e,
    i,
    lo,
    hi,
    path_xy,
    path_heading,
    path_progress,
    m,
    direction,
    r,
    stride,
    suffix,
    own0,
    first,
    stop,
    verts,
    counts,
    boxes,
    entry_box,
):
    """Entry e's path part: vehicle i's path from lo to hi (nuPlan's `trim_path`) buffered by r, as
    its two cut ends (own slots 1, 2) and the range of whole pieces between them; its box (slot 0)
    is kept. The entry's box is refitted over all of it."""
    base, head, tail = i * stride, own0 + OWN * e + 1, own0 + OWN * e + 2
    counts[head], counts[tail] = 0, 0
    front = _search(path_progress, i, m, lo, True)  # the first vertex beyond lo (m: none)
    last = _search(path_progress, i, m, hi, False) - 1  # the last vertex before hi (-1: none)
    if front == m:  # at or past the end: the last segment
        first[e], stop[e] = base + 2 * (m - 2), base + 2 * (m - 2) + 1
    elif last < 0:  # before the start: the first segment
        first[e], stop[e] = base, base + 1
    else:
        ax, ay, _ = _pose(path_xy, path_heading, path_progress, i, m, lo)
        bx, by, _ = _pose(path_xy, path_heading, path_progress, i, m, hi)
        ux, uy = direction[i, front - 1, 0], direction[i, front - 1, 1]
        if front > last:  # both cuts on one segment
            _rectangle(verts, counts, boxes, head, ax, ay, bx, by, ux, uy, r)
            first[e], stop[e] = base, base
        else:  # cut, the join at `front`, segment `front`, ..., the join at `last`, cut
            _rectangle(verts, counts, boxes, head, ax, ay, path_xy[i, front, 0], path_xy[i, front, 1], ux, uy, r)
            ux, uy = direction[i, last, 0], direction[i, last, 1]
            _rectangle(verts, counts, boxes, tail, path_xy[i, last, 0], path_xy[i, last, 1], bx, by, ux, uy, r)
            first[e], stop[e] = base + 2 * front - 1, base + 2 * last
    _empty(entry_box[e])
    for t in range(OWN):
        if counts[own0 + OWN * e + t]:
            _grow(entry_box[e], boxes[own0 + OWN * e + t])
    if first[e] < stop[e] and stop[e] == base + 2 * (m - 2):  # to the path's end: its suffix box
        _grow(entry_box[e], suffix[i, first[e] - base])
    else:
        for q in range(first[e], stop[e]):
            _grow(entry_box[e], boxes[q])


@numba.njit(cache=True)
def _set_box(e, own0, first, stop, verts, counts, boxes, entry_box, cx, cy, heading, half_length, half_width):
    """Entry e holds only a box (the ego, or a vehicle before it first moves)."""
    p = own0 + OWN * e
    _oriented_box(verts, counts, boxes, p, cx, cy, heading, half_length, half_width)
    counts[p + 1], counts[p + 2] = 0, 0
    first[e], stop[e] = 0, 0
    entry_box[e] = boxes[p, :4]


@numba.njit(cache=True)
def _rollout(
    ego_states,
    half_length,
    half_width,
    progress0,
    speed0,
    target_speed,
    init_poses,
    path_xy,
    path_heading,
    path_progress,
    path_points,
    parked_boxes,
    min_gap,
    headway,
    accel_max,
    decel_max,
    radius,
):
    k_plans, steps = ego_states.shape[0], ego_states.shape[1]
    n, f = half_length.shape[0], parked_boxes.shape[0]
    poses = np.zeros((k_plans, n, steps, 3))
    speeds = np.zeros((k_plans, n, steps))
    alive = np.zeros((k_plans, n, steps), np.bool_)
    parked = np.zeros((k_plans, f, steps), np.bool_)
    # the pool: path pieces, then entries 0..n-1 (vehicles), n (the ego), n + 1 (a corridor), then parked boxes
    stride = 2 * path_xy.shape[1]
    ego, corridor = n, n + 1
    own0 = n * stride
    parked0 = own0 + OWN * (n + 2)
    verts = np.zeros((parked0 + f, MAX_VERTICES, 2))
    counts = np.zeros(parked0 + f, np.int64)
    boxes = np.zeros((parked0 + f, 7))
    direction, suffix = _path_pieces(path_xy, path_points, half_width, verts, counts, boxes, stride)
    for q in range(f):
        verts[parked0 + q, :4] = parked_boxes[q]
        counts[parked0 + q] = 4
        _fit_box(verts, counts, boxes, parked0 + q)
    first = np.zeros(n + 2, np.int64)
    stop = np.zeros(n + 2, np.int64)
    entry_box = np.zeros((n + 2, 4))
    start_pose = np.zeros((n, 3))
    for i in range(n):
        m = path_points[i]
        start_pose[i] = _pose(path_xy, path_heading, path_progress, i, m, _bounded(progress0[i], path_progress, i, m))
    sqrt_ab = np.sqrt(accel_max * decel_max)
    bounds, order = np.zeros(n + 1), np.zeros(n + 1, np.int64)
    for k in range(k_plans):
        progress, speed = progress0.copy(), speed0.copy()
        pose = start_pose.copy()  # each vehicle's box centre now (`to_se2`)
        active = np.ones(n, np.bool_)
        for i in range(n):  # until it first moves, a vehicle occupies its box moved onto the baseline
            x, y, h = init_poses[i]
            _set_box(i, own0, first, stop, verts, counts, boxes, entry_box, x, y, h, half_length[i], half_width[i])
        for t in range(1, steps):
            ex, ey, eh = ego_states[k, t - 1, 0], ego_states[k, t - 1, 1], ego_states[k, t - 1, 2]
            ego_speed = np.hypot(ego_states[k, t - 1, 3], ego_states[k, t - 1, 4])
            _set_box(
                ego, own0, first, stop, verts, counts, boxes, entry_box, ex, ey, eh, EGO_HALF_LENGTH, EGO_HALF_WIDTH
            )
            for i in range(n):
                dx, dy = pose[i, 0] - ex, pose[i, 1] - ey
                if active[i] and np.sqrt(dx * dx + dy * dy) > radius:  # scipy's `cdist`
                    active[i] = False
            for i in range(n):
                if not active[i]:
                    continue
                m = path_points[i]
                end = path_progress[i, m - 1]
                bounded = _bounded(progress[i], path_progress, i, m)
                _set_span(
                    corridor,
                    i,
                    bounded,
                    end,
                    path_xy,
                    path_heading,
                    path_progress,
                    m,
                    direction,
                    half_width[i],
                    stride,
                    suffix,
                    own0,
                    first,
                    stop,
                    verts,
                    counts,
                    boxes,
                    entry_box,
                )
                # the entries the corridor meets, nearest first: candidates in order of a lower bound
                # on their distance, until the bound passes the nearest found (ties keep the lower index)
                count = 0
                for j in range(n + 1):
                    if j == i or (j < n and not active[j]) or _gap(entry_box[corridor], entry_box[j]) > 0.0:
                        continue
                    bound = _gap(entry_box[i], entry_box[j])
                    c = count
                    while c > 0 and bounds[c - 1] > bound:
                        bounds[c], order[c] = bounds[c - 1], order[c - 1]
                        c -= 1
                    bounds[c], order[c] = bound, j
                    count += 1
                lead, gap = -1, np.inf
                for c in range(count):
                    j = order[c]
                    if bounds[c] > gap:
                        break
                    if _corridor_meets(
                        corridor,
                        j,
                        i,
                        half_width[i],
                        path_xy,
                        stride,
                        own0,
                        first,
                        stop,
                        verts,
                        counts,
                        boxes,
                        entry_box,
                    ):
                        d = _entries_distance(i, j, own0, first, stop, verts, counts, boxes, entry_box)
                        if d < gap or (d == gap and j < lead):
                            lead, gap = j, d
                if lead < 0:  # free road: the path's end is a stopped obstacle
                    distance, lead_speed, length_rear = end - progress[i], 0.0, half_length[i]
                else:
                    if lead == ego:
                        relative = (eh - pose[i, 2] + np.pi) % (2 * np.pi) - np.pi
                        lead_speed = ego_speed * np.cos(relative)
                    else:
                        relative = (pose[lead, 2] - pose[i, 2] + np.pi) % (2 * np.pi) - np.pi
                        lead_speed = speed[lead] * np.cos(relative)
                    distance, length_rear = gap, 0.0
                v = speed[i]
                s_star = min_gap + v * headway + (v * (v - lead_speed)) / (2 * sqrt_ab)
                s_alpha = max(distance - length_rear, min_gap)
                acceleration = accel_max * (1 - (v / target_speed[i]) ** 4 - (s_star / s_alpha) ** 2)
                progress[i] += SIM_DT * v
                speed[i] = max(v + SIM_DT * min(max(-decel_max, acceleration), accel_max), 0.0)
                # its occupancy now: its box, and its path from its rear to its front plus speed x headway
                x, y, h = _pose(path_xy, path_heading, path_progress, i, m, _bounded(progress[i], path_progress, i, m))
                pose[i, 0], pose[i, 1], pose[i, 2] = x, y, h
                _oriented_box(verts, counts, boxes, own0 + OWN * i, x, y, h, half_length[i], half_width[i])
                start = path_progress[i, 0]
                lo = min(max(progress[i] - half_length[i], start), end)
                hi = min(max(progress[i] + half_length[i] + speed[i] * headway, start), end)
                _set_span(
                    i,
                    i,
                    lo,
                    hi,
                    path_xy,
                    path_heading,
                    path_progress,
                    m,
                    direction,
                    half_width[i],
                    stride,
                    suffix,
                    own0,
                    first,
                    stop,
                    verts,
                    counts,
                    boxes,
                    entry_box,
                )
            for i in range(n):
                alive[k, i, t] = active[i]
                poses[k, i, t] = pose[i]
                speeds[k, i, t] = speed[i]
            for q in range(f):  # NAVSIM appends them one by one, each checked against those already in
                clear = True
                for i in range(n):
                    p = own0 + OWN * i
                    if (
                        active[i]
                        and _gap(boxes[p], boxes[parked0 + q]) == 0.0
                        and _pieces_meet(verts, counts, p, parked0 + q)
                    ):
                        clear = False
                        break
                for r in range(q):
                    if clear and parked[k, r, t] and _pieces_meet(verts, counts, parked0 + r, parked0 + q):
                        clear = False
                parked[k, q, t] = clear
    return poses, speeds, alive, parked


def roll_out_traffic(
    scene: IdmScene, ego_states: np.ndarray, parameters: IdmParameters = NAVSIM_IDM
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """IDM vehicles against simulated egos [K, S, 11]: (box poses [K, N, S, 3], speeds [K, N, S],
    present [K, N, S], parked vehicles present [K, F, S]); step 0 is left to the log."""
    states = np.ascontiguousarray(ego_states[..., :5], dtype=np.float64)
    if states.ndim != 3 or states.shape[1] != SIM_STATES:
        raise ValueError(f"ego_states: expected [K, {SIM_STATES}, 11] simulated states, got {ego_states.shape}")
    return _rollout(
        states,
        scene.half_length,
        scene.half_width,
        scene.progress,
        scene.speed,
        scene.target_speed,
        scene.snapped_poses,
        scene.path_xy,
        scene.path_heading,
        scene.path_progress,
        scene.path_points,
        np.ascontiguousarray(scene.parked_boxes),
        parameters.min_gap_to_lead_agent,
        parameters.headway_time,
        parameters.accel_max,
        parameters.decel_max,
        parameters.radius,
    )

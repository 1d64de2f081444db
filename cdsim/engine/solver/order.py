"""The order of the sweep: parts, sweep-local body slots and point segments.

Contract: :func:`split_bodies` cuts the bodies in two parts along the longer side
(``solver.threads: 2``); :func:`local_numbering` gives the bodies sweep-local slots
(parts padded apart); :func:`sweep_order` orders the points by segment (per part,
across the cut, on moving walls) and returns the segment bounds.
"""

from __future__ import annotations

import numpy as np

from cdsim.engine import jit


@jit.kernel
def split_bodies(n_bodies, body_x, body_y, min_points, n_c, c_i, c_j, out_part):
    """Part (0 or 1) of every body for the two-part sweep; returns the number of parts.

    The bodies are cut across the sample's longer side where the work is
    halved: each body weighs 1 + its number of grain-grain points, and the
    cut is the weighted median of the body coordinate along that side. So the
    two parts hold about as many contact points each (a cut at the median
    body left 38 % / 62 % of the points of a 10000-disk packing in the two
    halves) and only the points across the cut line join both. With fewer
    than `min_points` contact points the split is not worth it: every body is
    in part 0 and 1 is returned. Deterministic (ties broken by index). Only
    ``solver.threads: 2`` splits (the caller does not call it for one thread).
    """
    if n_bodies < 2 or n_c < min_points:
        for b in range(n_bodies):
            out_part[b] = 0
        return 1
    x0 = body_x[:n_bodies].min()
    x1 = body_x[:n_bodies].max()
    y0 = body_y[:n_bodies].min()
    y1 = body_y[:n_bodies].max()
    coord = body_x[:n_bodies] if x1 - x0 > y1 - y0 else body_y[:n_bodies]
    weight = np.ones(n_bodies, np.int64)
    for k in range(n_c):
        if c_j[k] >= 0:
            weight[c_i[k]] += 1
            weight[c_j[k]] += 1
    total = weight.sum()
    rank = np.argsort(coord, kind="mergesort")
    acc = 0
    for r in range(n_bodies):
        b = rank[r]
        out_part[b] = 0 if 2 * acc < total else 1
        acc += weight[b]
    return 2


@jit.kernel
def local_numbering(n_bodies, body_part, n_parts, pad, out_local, out_body):
    """Sweep-local body numbers: part 0's bodies, `pad` empty slots, then part 1's.

    out_local (n_bodies,) gets each body's local number, out_body (n_bodies
    + pad,) the body of each local slot (-1 in the gap); returns the number of
    local slots. The gap keeps the two parts' velocities on different cache
    lines (pad = 8 float64 = 64 bytes): bodies of the two threads sharing a
    line would make every write near the cut a transfer between the cores
    (false sharing; measured to undo most of the two-thread gain). With one
    part the numbering is the identity. Bodies keep their relative order.
    """
    if n_parts < 2:
        for b in range(n_bodies):
            out_local[b] = b
            out_body[b] = b
        return n_bodies
    n0 = 0
    for b in range(n_bodies):
        if body_part[b] == 0:
            n0 += 1
    q0 = 0
    q1 = n0 + pad
    for b in range(n_bodies):
        if body_part[b] == 0:
            out_local[b] = q0
            q0 += 1
        else:
            out_local[b] = q1
            q1 += 1
    for q in range(n_bodies + pad):
        out_body[q] = -1
    for b in range(n_bodies):
        out_body[out_local[b]] = b
    return n_bodies + pad


@jit.kernel
def sweep_order(n_c, c_i, c_j, body_part, wall_shared, n_bodies, tile, out_order, out_bounds):
    """Sweep order of the n_c points in seven segments; out_bounds (8,) gets their limits.

    Segments, in order: 0 grain-grain points of part 0, 1 its points on
    fixed or velocity-driven walls, 2 and 3 the same for part 1, 4 grain-grain
    points across the cut, 5 and 6 the points of part 0's and part 1's bodies
    on walls whose velocity is an unknown (`wall_shared`: an imposed-force
    wall, touched by both parts). Segments 0-1 and 2-3 share no body and no
    moving wall, so the two parts can be swept at the same time; segments
    4-6 are swept one after the other (:func:`nlgs`).

    Inside each grain-grain segment the (spatial) detection order is cut into
    tiles of `tile` points, each tile sorted by a greedy colouring so that
    consecutive points share no body (the update of a point then does not wait
    on the previous one's velocities); wall points stay in detection order.
    Deterministic.
    """
    label = np.empty(n_c, np.int64)
    count_seg = np.zeros(7, np.int64)
    for k in range(n_c):
        i = c_i[k]
        j = c_j[k]
        if j >= 0:
            s = 2 * body_part[i] if body_part[i] == body_part[j] else 4
        else:
            s = 5 + body_part[i] if wall_shared[-1 - j] else 2 * body_part[i] + 1
        label[k] = s
        count_seg[s] += 1
    out_bounds[0] = 0
    for s in range(7):
        out_bounds[s + 1] = out_bounds[s] + count_seg[s]
    mask = np.zeros(n_bodies, np.int64)
    colour = np.empty(tile, np.int64)
    idx = np.empty(tile, np.int64)
    count = np.zeros(65, np.int64)
    for s in range(7):
        q = out_bounds[s]
        if count_seg[s] == 0:
            continue
        if s in (1, 3, 5, 6):
            for k in range(n_c):
                if label[k] == s:
                    out_order[q] = k
                    q += 1
            continue
        start = 0
        while start < n_c:
            # gather the next tile of this segment's points
            m = 0
            k = start
            while k < n_c and m < tile:
                if label[k] == s:
                    idx[m] = k
                    m += 1
                k += 1
            start = k
            for c in range(65):
                count[c] = 0
            for a in range(m):
                k = idx[a]
                used = mask[c_i[k]] | mask[c_j[k]]
                c = 0
                while c < 64 and (used >> c) & 1:
                    c += 1
                colour[a] = c
                count[c + 1] += 1
                if c < 64:
                    bit = np.int64(1) << c
                    mask[c_i[k]] |= bit
                    mask[c_j[k]] |= bit
            for c in range(64):
                count[c + 1] += count[c]
            for a in range(m):
                out_order[q + count[colour[a]]] = idx[a]
                count[colour[a]] += 1
            for a in range(m):
                k = idx[a]
                mask[c_i[k]] = 0
                mask[c_j[k]] = 0
            q += m

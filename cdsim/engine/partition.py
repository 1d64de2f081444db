"""Broad phase: cell grid and Verlet-style candidate lists.

Contract: :func:`build_pairs` lists every pair (i < j) of bodies whose centres
are closer than ``R_i + R_j + margin`` (R the circumscribed radius), using a
uniform cell grid of side ``2 R_max + margin`` (so only the 3x3 neighbouring
cells need a look). The engine builds the list with ``margin = alert + skin``
and reuses it until some body has moved more than ``skin / 2`` since the
build: two bodies then cannot have come closer than ``R_i + R_j + alert``
without one of them having moved more than ``skin / 2``, so no contact whose
gap is below ``alert`` is ever missed (tests check it against brute force).
Rotation does not matter since the test uses circumscribed circles.
"""

from __future__ import annotations

import math

import numpy as np

from . import jit


@jit.kernel
def _pairs_kernel(x, y, radius, margin, out_i, out_j):
    """Cell-grid pair search; returns the pair count or -(needed) on overflow."""
    n = x.size
    if n < 2:
        return 0
    rmax = 0.0
    xmin = x[0]
    xmax = x[0]
    ymin = y[0]
    ymax = y[0]
    for k in range(n):
        if radius[k] > rmax:
            rmax = radius[k]
        if x[k] < xmin:
            xmin = x[k]
        if x[k] > xmax:
            xmax = x[k]
        if y[k] < ymin:
            ymin = y[k]
        if y[k] > ymax:
            ymax = y[k]
    cell = 2.0 * rmax + margin
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    # guard against absurd grids (bodies flying far apart): coarsen the cells
    while nx * ny > 4 * n + 16:
        cell *= 2.0
        nx = int((xmax - xmin) / cell) + 1
        ny = int((ymax - ymin) / cell) + 1
    ncell = nx * ny
    cell_of = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for k in range(n):
        cx = int((x[k] - xmin) / cell)
        cy = int((y[k] - ymin) / cell)
        c = cy * nx + cx
        cell_of[k] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for k in range(n):
        c = cell_of[k]
        order[fill[c]] = k
        fill[c] += 1
    cap = out_i.size
    count = 0
    for cy in range(ny):
        for cx in range(nx):
            c = cy * nx + cx
            for a in range(start[c], start[c + 1]):
                i = order[a]
                # neighbour cells: self (later entries), then 4 of the 8 (half stencil)
                for d in range(5):
                    if d == 0:
                        ox, oy = 0, 0
                    elif d == 1:
                        ox, oy = 1, 0
                    elif d == 2:
                        ox, oy = -1, 1
                    elif d == 3:
                        ox, oy = 0, 1
                    else:
                        ox, oy = 1, 1
                    qx = cx + ox
                    qy = cy + oy
                    if qx < 0 or qx >= nx or qy >= ny:
                        continue
                    q = qy * nx + qx
                    b0 = start[q]
                    if d == 0:
                        b0 = a + 1
                    for b in range(b0, start[q + 1]):
                        j = order[b]
                        dx = x[j] - x[i]
                        dy = y[j] - y[i]
                        lim = radius[i] + radius[j] + margin
                        if dx * dx + dy * dy < lim * lim:
                            if count < cap:
                                if i < j:
                                    out_i[count] = i
                                    out_j[count] = j
                                else:
                                    out_i[count] = j
                                    out_j[count] = i
                            count += 1
    if count > cap:
        return -count
    return count


def build_pairs(x: np.ndarray, y: np.ndarray, radius: np.ndarray, margin: float) -> np.ndarray:
    """All pairs (i < j) with centre distance < R_i + R_j + margin, as a (2, m) int32 array.

    Pairs are sorted by (i, j) so the list, and every contact order that derives
    from it, is deterministic.
    """
    cap = max(64, 4 * x.size)
    while True:
        out_i = np.empty(cap, np.int32)
        out_j = np.empty(cap, np.int32)
        m = _pairs_kernel(x, y, radius, float(margin), out_i, out_j)
        if m >= 0:
            break
        cap = -m + 16
    pairs = np.vstack([out_i[:m], out_j[:m]])
    order = np.lexsort((pairs[1], pairs[0]))
    return np.ascontiguousarray(pairs[:, order])


def brute_force_pairs(
    x: np.ndarray, y: np.ndarray, radius: np.ndarray, margin: float
) -> np.ndarray:
    """Oracle for tests: the same pairs by an all-pairs search, (2, m) sorted by (i, j)."""
    n = x.size
    ii, jj = np.triu_indices(n, 1)
    d2 = (x[jj] - x[ii]) ** 2 + (y[jj] - y[ii]) ** 2
    lim = radius[ii] + radius[jj] + margin
    keep = d2 < lim * lim
    return np.vstack([ii[keep], jj[keep]]).astype(np.int32)


@jit.kernel
def max_displacement(x, y, x0, y0):
    """Largest |x - x0| over bodies (m)."""
    best = 0.0
    for k in range(x.size):
        dx = x[k] - x0[k]
        dy = y[k] - y0[k]
        d = dx * dx + dy * dy
        if d > best:
            best = d
    return math.sqrt(best)

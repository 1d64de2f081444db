"""Narrow phase for disks and walls.

Contract (see :mod:`cdsim.engine.contacts`): kernels take candidate lists and body
arrays, write contact points whose gap is below ``alert`` into the output
arrays from index ``start`` and return the new count, or -1 when the
capacity would be exceeded.

- disk-disk: n = (x_j - x_i)/|x_j - x_i|, gap = |x_j - x_i| - R_i - R_j, the
  point midway between the two surfaces: x_i + (R_i + gap/2) n.
- disk-wall: the wall is the line through p with unit normal n_w (towards the
  grains); gap = (x - p).n_w - R, n = -n_w, point = x - (R + gap/2) n_w.
"""

from __future__ import annotations

import math

from . import jit
from .contacts import KIND_DISK_DISK, KIND_DISK_WALL


@jit.kernel
def disk_disk(
    pair_i, pair_j, n_pairs, body_x, body_y, body_radius, alert,
    out_i, out_j, out_kind, out_slot, out_fa, out_fb, out_x, out_y, out_nx, out_ny, out_gap, start,
):  # fmt: skip
    """Disk-disk contact points of candidate pairs (pair_i[k], pair_j[k]), k < n_pairs."""
    cap = out_i.size
    c = start
    for k in range(n_pairs):
        i = pair_i[k]
        j = pair_j[k]
        dx = body_x[j] - body_x[i]
        dy = body_y[j] - body_y[i]
        d = math.sqrt(dx * dx + dy * dy)
        gap = d - body_radius[i] - body_radius[j]
        if gap >= alert:
            continue
        if c >= cap:
            return -1
        if d > 0.0:
            nx = dx / d
            ny = dy / d
        else:  # coincident centres: any direction, deterministic
            nx = 1.0
            ny = 0.0
        s = body_radius[i] + 0.5 * gap
        out_i[c] = i
        out_j[c] = j
        out_kind[c] = KIND_DISK_DISK
        out_slot[c] = 0
        out_fa[c] = 0
        out_fb[c] = 0
        out_x[c] = body_x[i] + s * nx
        out_y[c] = body_y[i] + s * ny
        out_nx[c] = nx
        out_ny[c] = ny
        out_gap[c] = gap
        c += 1
    return c


@jit.kernel
def disk_wall(
    body_index, n_idx, body_x, body_y, body_radius, wall_px, wall_py, wall_nx, wall_ny, n_walls,
    alert, out_i, out_j, out_kind, out_slot, out_fa, out_fb, out_x, out_y, out_nx, out_ny,
    out_gap, start,
):  # fmt: skip
    """Contact points between the disks body_index[:n_idx] and every wall."""
    cap = out_i.size
    c = start
    for w in range(n_walls):
        wnx = wall_nx[w]
        wny = wall_ny[w]
        for a in range(n_idx):
            i = body_index[a]
            r = body_radius[i]
            gap = (body_x[i] - wall_px[w]) * wnx + (body_y[i] - wall_py[w]) * wny - r
            if gap >= alert:
                continue
            if c >= cap:
                return -1
            s = r + 0.5 * gap
            out_i[c] = i
            out_j[c] = -1 - w
            out_kind[c] = KIND_DISK_WALL
            out_slot[c] = 0
            out_fa[c] = 0
            out_fb[c] = 0
            out_x[c] = body_x[i] - s * wnx
            out_y[c] = body_y[i] - s * wny
            out_nx[c] = -wnx
            out_ny[c] = -wny
            out_gap[c] = gap
            c += 1
    return c

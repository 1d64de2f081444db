"""Nonlinear Gauss-Seidel (NLGS) for the contact impulses of one Moreau-Jean step.

Stages, as in Box2D v3's solver: :func:`split_bodies` and :func:`sweep_order`
(the order of the points), :func:`prepare` (arms and Delassus blocks),
:func:`warm_start` (impulses of the previous step matched by contact key),
:func:`apply_impulses` (velocities of the warm-started impulses), the sweeps,
then the caller stores the impulses. The sweeps: :func:`nlgs_one_part` for
one part (``solver.threads: 1``, the default: grain-grain points, then wall
points), disks and polygons alike; :func:`nlgs` and :func:`nlgs_threads` for
the two-part layout of ``solver.threads: 2`` (the same numbers on one thread
or two, the second using :mod:`cdsim.engine.sync`). All three are built from one
point update per kind of point (grain-grain or grain-wall, with friction or
normal-only: the loops of :func:`_grain_range` and :func:`_wall_range`),
inlined into each sweep. Body velocities are in sweep-local slots (:func:`local_numbering`),
gathered before and scattered after by the caller.

Local problem of contact alpha (2D, one point)
----------------------------------------------
With n the unit normal from i to j, t = (-n_y, n_x), a_i = point - x_i and
a_j = point - x_j, the relative velocity u = v_j + w_j x a_j - v_i - w_i x a_i
in the local frame is u = H^T v with

    u_n = n.(v_j - v_i) + w_j (a_j x n) - w_i (a_i x n)
    u_t = t.(v_j - v_i) + w_j (a_j x t) - w_i (a_i x t)

(2D cross product a x b = a_x b_y - a_y b_x). The impulse r_n n + r_t t acts
on j and its opposite on i, so the Delassus block W = H^T M^-1 H is

    W_nn = 1/m_i + 1/m_j + (a_i x n)^2 / I_i + (a_j x n)^2 / I_j
    W_tt = 1/m_i + 1/m_j + (a_i x t)^2 / I_i + (a_j x t)^2 / I_j
    W_nt = (a_i x n)(a_i x t) / I_i + (a_j x n)(a_j x t) / I_j

For a disk the arm is parallel to n so W_nt = 0; for a polygon it is not.
A wall moved by an imposed force adds its inverse mass along its own normal
n_w: W_nn += (n.n_w)^2 / M, W_tt += (t.n_w)^2 / M, W_nt += (n.n_w)(t.n_w) / M.

Given the other contacts' impulses, u = W r + b. The law solved exactly is
Signorini with the gap term (LMGC90's IQS idea), with g_m the gap on the
predicted configuration x_m = x + (1 - theta) h v:

    u~_n = u_n + max(0, g_m) / (theta h),   0 <= r_n  _|_  u~_n >= 0

so the end-of-step gap g_m + theta h u_n is >= 0 when the predicted gap was
open, and a penetration is never pushed apart (u_n >= 0 then). Why not close
a predicted penetration too: with theta = 1/2 that would ask for u_n^+ =
-u_n^- after an impact, an elastic rebound; the inelastic law u_n^+ >= 0 of
Moreau is kept instead, and a pair approaching at speed u may end an impact
step penetrated by at most (1 - theta) h |u| (bounded, tested, never growing
while the contact persists, for an exact solve).

What an inexact solve leaves, though, does accumulate: NLGS stops at its
tolerance with small u_n < 0 at some points, and over tens of thousands of
quasi-static steps these add up (the full-size shears under Moreau's law: the
deepest penetration grew from 5.4 % to 11.8 % of the mean radius for S2, from 8.6 %
to 54 % for S1; BENCHMARKS.md, "Penetration drift and the position projection").
The remedy (``solver.gap_recovery_time`` T > 0) is by default
a projection of the positions after the step, outside this law
(:mod:`cdsim.engine.projection`: impulses, stresses and the kinetic energy untouched;
with ``solver.gap_recovery_slop`` only the penetration beyond the slop).
The alternative, ``solver.gap_recovery: velocity``, extends the gap term to
a predicted penetration g_m < 0:

    u~_n = u_n + g_m / (theta T)   (g_m < 0),

so a loaded point ends the step with g_m + theta h u_n >= g_m (1 - h / T):
each step removes the fraction h/T of the penetration, and an unloaded pair
separates at -g_m / (theta T) (a kinetic energy of at most
m_eff g_m^2 / (2 theta^2 T^2), created: T well above h keeps it negligible).
Its impulses push, though: they enter the contact forces and the stresses
(S2's residual q/p moved by 3.6 times its chaos floor; BENCHMARKS.md,
"Penetration drift and the position projection").
With T = 0 (the default) the law is the one above. Coulomb is exact:
|r_t| <= mu r_n; |r_t| < mu r_n implies u_t = 0; otherwise r_t = -mu r_n
sign(u_t). :func:`local_solve` enumerates the three cases (stick, slide
forward, slide backward) with the W_nt coupling, which the bare clip of r_t
to [-mu r_n, mu r_n] ignores.

Relaxation (``solver.relaxation`` omega in (0, 2), LMGC90's RELAX), one form
for every point, disk or polygon, with friction or without: with r0 the
point's impulse before its update and r* the exact local solution,

    r = proj_C(r0 + omega (r* - r0)),
    proj_C: r_n <- max(0, r_n), then r_t <- clip(r_t, -mu r_n, mu r_n),

(:func:`_relaxed`); omega = 1 is plain NLGS (r = r*). A fixed point (r = r0)
has r* = r0, every local law satisfied, for any omega.

Convergence (LMGC90's relative-change idea): after each sweep,
quad = sqrt(sum |W dr|^2 / sum |W r|^2) with |W x|^2 = (W_nn x_n)^2 +
(W_tt x_t)^2 summed over contacts (dr the change of the sweep), or
max = max |W dr| / mean |W r|; the solve stops when the chosen norm is below
the tolerance or at the iteration cap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from cdsim.engine import jit, sync


@jit.hot
def local_solve(wnn, wtt, wnt, bn, bt, mu):
    """Exact solution (r_n, r_t) of the 2x2 Signorini-Coulomb problem u = W r + b.

    bn already includes the gap term max(0, g)/(theta h). Returns r = 0 when
    bn >= 0 (the contact opens). Cases: stick r = -W^-1 b if it lies in the
    cone; else sliding with r_t = -s mu r_n and u_n = 0, i.e.
    r_n = -bn / (W_nn - s mu W_nt), accepted when r_n >= 0 and s u_t >= 0.
    """
    if bn >= 0.0:
        return 0.0, 0.0
    if mu == 0.0:
        return -bn / wnn, 0.0
    det = wnn * wtt - wnt * wnt
    rn = (wnt * bt - wtt * bn) / det
    rt = (wnt * bn - wnn * bt) / det
    if rn >= 0.0 and abs(rt) <= mu * rn:
        return rn, rt
    # sliding: the friction impulse points opposite to the slip direction s
    s = -1.0 if rt > 0.0 else 1.0
    for _ in range(2):
        den = wnn - s * mu * wnt
        if den > 0.0:
            rn = -bn / den
            rt = -s * mu * rn
            ut = wnt * rn + wtt * rt + bt
            if rn >= 0.0 and s * ut >= 0.0:
                return rn, rt
        s = -s
    # not reachable for mu * |W_nt| < W_nn; keep a cone-admissible answer
    rn = -bn / wnn
    rt = -bt / wtt
    lim = mu * rn
    if rt > lim:
        rt = lim
    elif rt < -lim:
        rt = -lim
    return rn, rt


@jit.hot
def factor_blocks(
    n_c, coupled, c_wnn, c_wtt, c_wnt, c_mu, out_inn, out_int, out_itt, out_gp, out_gm
):  # fmt: skip
    """What the sweeps' local solutions need of each point's block, once per solve.

    Shapes (n_c,). W^-1 = [[W_tt, -W_nt], [-W_nt, W_nn]] / det (out_inn,
    out_int, out_itt), and the sliding reciprocals out_gp = 1/(W_nn - mu W_nt)
    (s = +1) and out_gm = 1/(W_nn + mu W_nt) (s = -1), stored as -1 where the
    denominator is not positive (:func:`local_solve_factored` then defers to
    :func:`local_solve`). A frictionless point (mu = 0) gets out_gp = 1/W_nn,
    the reciprocal its normal-only update multiplies by.

    coupled False: every W_nt is zero (disks, :func:`prepare`), and the same
    quantities are the plain reciprocals out_inn = out_gp = out_gm = 1/W_nn,
    out_itt = 1/W_tt, out_int = 0 (no det, whose rounding would make
    out_inn differ from 1/W_nn).
    """
    for k in range(n_c):
        wnn = c_wnn[k]
        wtt = c_wtt[k]
        if not coupled:
            g = 1.0 / wnn
            out_inn[k] = g
            out_int[k] = 0.0
            out_itt[k] = 1.0 / wtt
            out_gp[k] = g
            out_gm[k] = g
            continue
        wnt = c_wnt[k]
        det = wnn * wtt - wnt * wnt
        out_inn[k] = wtt / det
        out_int[k] = -wnt / det
        out_itt[k] = wnn / det
        den = wnn - c_mu[k] * wnt
        out_gp[k] = 1.0 / den if den > 0.0 else -1.0
        den = wnn + c_mu[k] * wnt
        out_gm[k] = 1.0 / den if den > 0.0 else -1.0


@jit.hot
def local_solve_factored(wnn, wtt, wnt, bn, bt, mu, inn, int_, itt, gp, gm):
    """:func:`local_solve` with the block's inverse and sliding reciprocals given.

    Same solution, with multiplications where :func:`local_solve` divides, and
    one sliding case instead of two tries. Why one: let r_s = -W^-1 b be the
    stick solution and r a sliding solution (u_n = 0, r_t = -s mu r_n,
    s u_t >= 0). Then u = W (r - r_s); u_n = 0 gives W_nn dn = -W_nt dt with
    d = r - r_s, so u_t = dt (W_nn W_tt - W_nt^2) / W_nn has the sign of
    r_t - rt_s. For s = +1 (r_t = -mu r_n <= 0) admissibility needs
    r_t >= rt_s, impossible when rt_s > 0 unless r_n = 0; symmetrically s = -1
    is impossible when rt_s < 0. So once stick fails, s = -sign(rt_s) is the
    only sliding case that can hold, and for W_nn - s mu W_nt > 0 the 2x2
    problem with b_n < 0 has a solution (the one :func:`local_solve` finds on
    its first try; tested against it). Where that denominator is not positive
    (mu |W_nt| >= W_nn: a very thin lever, e.g. a triangle's corner at mu >= 1),
    :func:`local_solve` decides. The selections compile to conditional moves:
    no branch to mispredict between stick and slide.
    """
    rn_s = -(inn * bn + int_ * bt)
    rt_s = -(int_ * bn + itt * bt)
    lim = mu * rn_s
    stick = (rn_s >= 0.0) & (rt_s <= lim) & (rt_s >= -lim)
    back = rt_s > 0.0  # sliding with r_t = +mu r_n (s = -1)
    g = gm if back else gp
    if g <= 0.0 and not stick and bn < 0.0:
        return local_solve(wnn, wtt, wnt, bn, bt, mu)
    rn_l = -bn * g
    rt_l = mu * rn_l if back else -mu * rn_l
    rn1 = rn_s if stick else rn_l
    rt1 = rt_s if stick else rt_l
    if bn >= 0.0:
        rn1 = 0.0
        rt1 = 0.0
    return rn1, rt1


@jit.kernel
def prepare(
    n_c, order, c_i, c_j, c_x, c_y, c_nx, c_ny, c_gap,
    body_x, body_y, inv_mass, inv_inertia,
    wall_nx, wall_ny, wall_inv_mass, mu_grain, mu_wall, gap_scale, recovery_scale, local,
    disks, out_i, out_j, out_nx, out_ny, out_cni, out_cti, out_cnj, out_ctj, out_wnn, out_wtt,
    out_wnt, out_bias, out_mu,
):  # fmt: skip
    """Arms, Delassus blocks, gap terms and friction of the n_c contact points.

    Output slot q holds point order[q] (the sweep order, hot data apart from
    the detection buffer). gap_scale = 1/(theta h): out_bias = g_m * gap_scale for an
    open predicted gap g_m > 0; recovery_scale = 1/(theta T) (0: off) for a predicted
    penetration: out_bias = g_m * recovery_scale (see the module docstring).
    out_i/out_j are sweep-local body numbers local[i] (:func:`local_numbering`);
    a wall stays j = -1 - wall. disks (no polygon in the scene): every point
    lies on the line through the disk centres (or through the centre, normal
    to the wall), so the normal arms a x n are zero by construction; they and
    W_nt are stored as exact zeros rather than the rounding of the geometry,
    so the warm start (:func:`apply_impulses`) and the sweeps (whose disk path,
    coupled False, does not read them) apply the same H.
    """
    for q in range(n_c):
        k = order[q]
        i = c_i[k]
        j = c_j[k]
        nx = c_nx[k]
        ny = c_ny[k]
        tx = -ny
        ty = nx
        ax = c_x[k] - body_x[i]
        ay = c_y[k] - body_y[i]
        cni = 0.0 if disks else ax * ny - ay * nx
        cti = ax * ty - ay * tx
        mi = inv_mass[i]
        ii = inv_inertia[i]
        wnn = mi + ii * cni * cni
        wtt = mi + ii * cti * cti
        wnt = ii * cni * cti
        if j >= 0:
            bx = c_x[k] - body_x[j]
            by = c_y[k] - body_y[j]
            cnj = 0.0 if disks else bx * ny - by * nx
            ctj = bx * ty - by * tx
            mj = inv_mass[j]
            ij = inv_inertia[j]
            wnn += mj + ij * cnj * cnj
            wtt += mj + ij * ctj * ctj
            wnt += ij * cnj * ctj
            out_mu[q] = mu_grain
        else:
            w = -1 - j
            cnj = 0.0
            ctj = 0.0
            m = wall_inv_mass[w]
            dn = nx * wall_nx[w] + ny * wall_ny[w]
            dt = tx * wall_nx[w] + ty * wall_ny[w]
            wnn += m * dn * dn
            wtt += m * dt * dt
            wnt += m * dn * dt
            out_mu[q] = mu_wall
        out_i[q] = local[i]
        out_j[q] = local[j] if j >= 0 else j
        out_nx[q] = nx
        out_ny[q] = ny
        out_cni[q] = cni
        out_cti[q] = cti
        out_cnj[q] = cnj
        out_ctj[q] = ctj
        out_wnn[q] = wnn
        out_wtt[q] = wtt
        out_wnt[q] = 0.0 if disks else wnt
        g = c_gap[k]
        out_bias[q] = g * gap_scale if g > 0.0 else g * recovery_scale


@jit.kernel
def warm_start(
    new_key, n_new, new_rank, old_key_sorted, old_rn_sorted, old_rt_sorted, out_rn, out_rt
):  # fmt: skip
    """Impulses of the previous step for matching keys, zero for new points; returns matches.

    new_key (n_new,) in sweep order, new_rank (n_new,) the indices that sort it
    ascending; old_key_sorted (m,) ascending with its impulses. One merge pass
    over both sorted sequences, O(n_new + m) (a binary search per point cost
    65 ns each at 20000 points: 1.3 ms a step, more than the sweeps of a
    quasi-static shear step need); equal keys get the first old match, as
    np.searchsorted would give.
    """
    m = old_key_sorted.size
    hits = 0
    p = 0
    for a in range(n_new):
        k = new_rank[a]
        key = new_key[k]
        while p < m and old_key_sorted[p] < key:
            p += 1
        if p < m and old_key_sorted[p] == key:
            out_rn[k] = old_rn_sorted[p]
            out_rt[k] = old_rt_sorted[p]
            hits += 1
        else:
            out_rn[k] = 0.0
            out_rt[k] = 0.0
    return hits


@jit.kernel
def apply_impulses(
    n_c, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, rn, rt,
    vx, vy, om, inv_mass, inv_inertia, wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass,
):  # fmt: skip
    """v += M^-1 H r for the impulses (rn, rt) of the n_c points (bodies and force walls)."""
    for k in range(n_c):
        i = c_i[k]
        j = c_j[k]
        nx = c_nx[k]
        ny = c_ny[k]
        px = rn[k] * nx - rt[k] * ny
        py = rn[k] * ny + rt[k] * nx
        mi = inv_mass[i]
        vx[i] -= mi * px
        vy[i] -= mi * py
        om[i] -= inv_inertia[i] * (rn[k] * c_cni[k] + rt[k] * c_cti[k])
        if j >= 0:
            mj = inv_mass[j]
            vx[j] += mj * px
            vy[j] += mj * py
            om[j] += inv_inertia[j] * (rn[k] * c_cnj[k] + rt[k] * c_ctj[k])
        else:
            w = -1 - j
            ds = wall_inv_mass[w] * (px * wall_nx[w] + py * wall_ny[w])
            wall_vx[w] += ds * wall_nx[w]
            wall_vy[w] += ds * wall_ny[w]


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


# --- the point updates, each written once ------------------------------------------------
#
# Every sweep (one part: nlgs_one_part; two parts: nlgs, nlgs_threads) runs _grain_range
# and _wall_range, whose four loops (grain-grain or grain-wall points, with friction or
# normal-only) are the only place a point is updated; the local solution, its relaxation
# and the norm terms are the scalar helpers below. All of them are inlined into their
# callers at numba's IR level (jit.inline), so a sweep compiles to the loops it would be
# if written out by hand. The helpers called once per point take and return scalars
# only: an array argument of an inlined call is still reference-counted at every call
# (an atomic increment and decrement per array), which a loop over points should not
# pay. _grain_range and _wall_range, called once per range of points, take their arrays
# in tuples (a call of more than 30 arguments compiles to a *args call, which numba does
# not inline):
#
#   pts    = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias,
#             c_mu), each (n_c,) per point in sweep order (prepare);
#   fac    = (inn, int_, itt, gp, gm), each (n_c,) (factor_blocks);
#   bodies = (vx, vy, om, inv_mass, inv_inertia), each (n_local,) (local_numbering);
#   walls  = (wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass), each (n_walls,).


@jit.inline
def _relaxed(rn0, rt0, rn_s, rt_s, mu, relax):
    """The relaxed update of a point: proj_C(r0 + omega (r* - r0)); omega = 1 gives r*.

    r* = (rn_s, rt_s) the exact local solution, r0 = (rn0, rt0) the impulse before
    the update, omega = relax; proj_C the projection on the Coulomb cone,
    componentwise: r_n <- max(0, r_n), then r_t <- clip(r_t, -mu r_n, mu r_n).
    """
    if relax == 1.0:
        return rn_s, rt_s
    rn1 = max(0.0, rn0 + relax * (rn_s - rn0))
    lim = mu * rn1
    rt1 = min(max(rt0 + relax * (rt_s - rt0), -lim), lim)
    return rn1, rt1


@jit.inline
def _local_solution(
    coupled, relax, un, ut, rn0, rt0, wnn, wtt, wnt, bias, mu, inn, int_, itt, gp, gm
):  # fmt: skip
    """The relaxed exact solution (r_n, r_t) of one point's Signorini-Coulomb problem.

    u = (un, ut) the relative velocity with the point's current impulse
    r0 = (rn0, rt0) applied, so the velocity at impulse r is u + W (r - r0);
    W = [[wnn, wnt], [wnt, wtt]], bias the gap term, mu the friction; inn .. gm
    the point's :func:`factor_blocks`. coupled (W_nt may be non-zero: polygons):
    :func:`local_solve_factored` on b = u - W r0 + (bias, 0). Otherwise
    W_nt = 0 (disks, :func:`prepare`) and the exact solution is the branchless

        r_n* = max(0, r_n0 - (u_n + bias) / W_nn)
        r_t* = clip(r_t0 - u_t / W_tt, -mu r_n*, mu r_n*)

    with inn = 1/W_nn, itt = 1/W_tt. Then :func:`_relaxed`.
    """
    if coupled:
        bn = un - wnn * rn0 - wnt * rt0 + bias
        bt = ut - wnt * rn0 - wtt * rt0
        rn_s, rt_s = local_solve_factored(wnn, wtt, wnt, bn, bt, mu, inn, int_, itt, gp, gm)
    else:
        rn_s = max(0.0, rn0 - (un + bias) * inn)
        lim = mu * rn_s
        rt_s = min(max(rt0 - ut * itt, -lim), lim)
    return _relaxed(rn0, rt0, rn_s, rt_s, mu, relax)


@jit.inline
def _normal_solution(relax, un, rn0, bias, gp):
    """The relaxed exact solution r_n of a frictionless point (mu = 0, r_t = 0).

    r_n* = max(0, r_n0 - (u_n + bias) / W_nn) whatever W_nt (with r_t = 0 the
    law is one-dimensional), with gp = 1/(W_nn - mu W_nt) = 1/W_nn at mu = 0
    (:func:`factor_blocks`); then r_n = max(0, r_n0 + omega (r_n* - r_n0)),
    :func:`_relaxed`'s form.
    """
    rn_s = max(0.0, rn0 - (un + bias) * gp)
    if relax == 1.0:
        return rn_s
    return max(0.0, rn0 + relax * (rn_s - rn0))


@jit.inline
def _norm_terms(wnn, wtt, drn, drt, rn1, rt1):
    """(|W dr|^2, |W r|^2) of one point, with |W x|^2 = (W_nn x_n)^2 + (W_tt x_t)^2."""
    a = wnn * drn
    b = wtt * drt
    d2 = a * a + b * b
    a = wnn * rn1
    b = wtt * rt1
    r2 = a * a + b * b
    return d2, r2


@jit.inline
def _grain_range(k0, k1, friction, coupled, relax, sum_d, sum_r, pts, fac, rn, rt, bodies):
    """Update the grain-grain points k0 .. k1-1 in turn (Gauss-Seidel); returns (sum_d,
    sum_r) plus their norm terms |W dr|^2 and |W r|^2, added point by point in order.

    Point k joins grains i and j: u_n = n.(v_j - v_i) + w_j c_nj - w_i c_ni and
    u_t = t.(v_j - v_i) + w_j c_tj - w_i c_ti (c_n = a x n, c_t = a x t, the
    arms), r <- :func:`_local_solution`, then for the change dr:
    v_j += M_j^-1 H_j dr, v_i -= M_i^-1 H_i dr. coupled False (disks): the normal
    arms are zero (:func:`prepare`) and not read. friction False: every point of
    the range is frictionless (mu = 0) and takes the normal-only update
    (:func:`_normal_solution`; r_t stays 0, no friction work).

    The callers pass coupled as the constant True or False (and
    :func:`nlgs_one_part` relax as 1.0 on its disk path's plain NLGS): each
    inlined copy then compiles with its branches on them folded away, so the
    disk copy reads no normal arm and no coupled-solve factor.
    """
    c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu = pts
    inn, int_, itt, gp, gm = fac
    vx, vy, om, inv_mass, inv_inertia = bodies
    if friction:
        for k in range(k0, k1):
            i = c_i[k]
            j = c_j[k]
            nx = c_nx[k]
            ny = c_ny[k]
            cti = c_cti[k]
            ctj = c_ctj[k]
            dvx = vx[j] - vx[i]
            dvy = vy[j] - vy[i]
            un = dvx * nx + dvy * ny
            if coupled:
                un = un + om[j] * c_cnj[k] - om[i] * c_cni[k]
            ut = -dvx * ny + dvy * nx + om[j] * ctj - om[i] * cti
            wnn = c_wnn[k]
            wtt = c_wtt[k]
            rn0 = rn[k]
            rt0 = rt[k]
            rn1, rt1 = _local_solution(
                coupled, relax, un, ut, rn0, rt0, wnn, wtt, c_wnt[k], c_bias[k], c_mu[k],
                inn[k], int_[k], itt[k], gp[k], gm[k],
            )  # fmt: skip
            drn = rn1 - rn0
            drt = rt1 - rt0
            rn[k] = rn1
            rt[k] = rt1
            px = drn * nx - drt * ny
            py = drn * ny + drt * nx
            mi = inv_mass[i]
            mj = inv_mass[j]
            vx[i] -= mi * px
            vy[i] -= mi * py
            if coupled:
                om[i] -= inv_inertia[i] * (drn * c_cni[k] + drt * cti)
            else:
                om[i] -= inv_inertia[i] * drt * cti
            vx[j] += mj * px
            vy[j] += mj * py
            if coupled:
                om[j] += inv_inertia[j] * (drn * c_cnj[k] + drt * ctj)
            else:
                om[j] += inv_inertia[j] * drt * ctj
            d2, r2 = _norm_terms(wnn, wtt, drn, drt, rn1, rt1)
            sum_d += d2
            sum_r += r2
    else:
        for k in range(k0, k1):
            i = c_i[k]
            j = c_j[k]
            nx = c_nx[k]
            ny = c_ny[k]
            un = (vx[j] - vx[i]) * nx + (vy[j] - vy[i]) * ny
            if coupled:
                un = un + om[j] * c_cnj[k] - om[i] * c_cni[k]
            rn0 = rn[k]
            rn1 = _normal_solution(relax, un, rn0, c_bias[k], gp[k])
            drn = rn1 - rn0
            rn[k] = rn1
            mi = inv_mass[i]
            mj = inv_mass[j]
            vx[i] -= mi * drn * nx
            vy[i] -= mi * drn * ny
            if coupled:
                om[i] -= inv_inertia[i] * drn * c_cni[k]
            vx[j] += mj * drn * nx
            vy[j] += mj * drn * ny
            if coupled:
                om[j] += inv_inertia[j] * drn * c_cnj[k]
            wnn = c_wnn[k]
            sum_d += (wnn * drn) ** 2
            sum_r += (wnn * rn1) ** 2
    return sum_d, sum_r


@jit.inline
def _wall_range(k0, k1, friction, coupled, relax, sum_d, sum_r, pts, fac, rn, rt, bodies, walls):
    """:func:`_grain_range` for the grain-wall points k0 .. k1-1 (grain i, wall
    w = -1 - j): the wall's velocity in place of v_j, no spin. A wall with an
    inverse mass m_w (imposed force) takes the reaction along its normal n_w,
    v_w += m_w n_w (n_w . (dr_n n + dr_t t)); the other walls are never written
    (two threads may read them at once)."""
    c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu = pts
    inn, int_, itt, gp, gm = fac
    vx, vy, om, inv_mass, inv_inertia = bodies
    wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass = walls
    if friction:
        for k in range(k0, k1):
            i = c_i[k]
            w = -1 - c_j[k]
            nx = c_nx[k]
            ny = c_ny[k]
            cti = c_cti[k]
            dvx = wall_vx[w] - vx[i]
            dvy = wall_vy[w] - vy[i]
            un = dvx * nx + dvy * ny
            if coupled:
                un = un - om[i] * c_cni[k]
            ut = -dvx * ny + dvy * nx - om[i] * cti
            wnn = c_wnn[k]
            wtt = c_wtt[k]
            rn0 = rn[k]
            rt0 = rt[k]
            rn1, rt1 = _local_solution(
                    coupled, relax, un, ut, rn0, rt0, wnn, wtt, c_wnt[k], c_bias[k], c_mu[k],
                    inn[k], int_[k], itt[k], gp[k], gm[k],
                )  # fmt: skip
            drn = rn1 - rn0
            drt = rt1 - rt0
            rn[k] = rn1
            rt[k] = rt1
            px = drn * nx - drt * ny
            py = drn * ny + drt * nx
            mi = inv_mass[i]
            vx[i] -= mi * px
            vy[i] -= mi * py
            if coupled:
                om[i] -= inv_inertia[i] * (drn * c_cni[k] + drt * cti)
            else:
                om[i] -= inv_inertia[i] * drt * cti
            wm = wall_inv_mass[w]
            if wm > 0.0:
                ds = wm * (px * wall_nx[w] + py * wall_ny[w])
                wall_vx[w] += ds * wall_nx[w]
                wall_vy[w] += ds * wall_ny[w]
            d2, r2 = _norm_terms(wnn, wtt, drn, drt, rn1, rt1)
            sum_d += d2
            sum_r += r2
    else:
        for k in range(k0, k1):
            i = c_i[k]
            w = -1 - c_j[k]
            nx = c_nx[k]
            ny = c_ny[k]
            un = (wall_vx[w] - vx[i]) * nx + (wall_vy[w] - vy[i]) * ny
            if coupled:
                un = un - om[i] * c_cni[k]
            rn0 = rn[k]
            rn1 = _normal_solution(relax, un, rn0, c_bias[k], gp[k])
            drn = rn1 - rn0
            rn[k] = rn1
            mi = inv_mass[i]
            vx[i] -= mi * drn * nx
            vy[i] -= mi * drn * ny
            if coupled:
                om[i] -= inv_inertia[i] * drn * c_cni[k]
            wm = wall_inv_mass[w]
            if wm > 0.0:
                ds = wm * drn * (nx * wall_nx[w] + ny * wall_ny[w])
                wall_vx[w] += ds * wall_nx[w]
                wall_vy[w] += ds * wall_ny[w]
            wnn = c_wnn[k]
            sum_d += (wnn * drn) ** 2
            sum_r += (wnn * rn1) ** 2
    return sum_d, sum_r


# The segments of sweep_order in the order a two-part sweep visits them: the serial
# points (across the cut, on moving walls), then part 0, then part 1 (see nlgs).
_SEGMENT_ORDER = (4, 5, 6, 0, 1, 2, 3)


@jit.hot
def _sweep_segments(
    lo, hi, bounds, pts, fac, rn, rt, bodies, walls, coupled, grain_friction, wall_friction,
    relax, sums,
):  # fmt: skip
    """One Gauss-Seidel pass over the segments _SEGMENT_ORDER[lo:hi] of :func:`sweep_order`.

    Segments 0, 2, 4 join two grains, the others a grain and a wall
    (:func:`_grain_range`, :func:`_wall_range`, with grain_friction /
    wall_friction as their friction flag). Each segment's norm terms (sum |W dr|^2, sum |W r|^2) go
    to columns 0 and 1 of row (0, 0, 1, 1, 2, 2, 3)[seg] of sums (rows 0, 1:
    the parts, 2: thread 0's serial points, 3: thread 1's), which this call
    clears first; the max norm's terms (columns 2, 3) come from
    :func:`_max_norm_terms` after the sweep. All the segments of a call are
    swept inside it: one call per sweep and thread phase. lo and hi are int64
    (not literals), so this kernel is compiled once.
    """
    for a in range(lo, hi):
        seg = _SEGMENT_ORDER[a]
        row = seg // 2 if seg < 6 else 3
        sums[row, 0] = 0.0
        sums[row, 1] = 0.0
    for a in range(lo, hi):
        seg = _SEGMENT_ORDER[a]
        row = seg // 2 if seg < 6 else 3
        k0 = bounds[seg]
        k1 = bounds[seg + 1]
        # coupled as a constant in each copy (see _grain_range)
        if seg == 0 or seg == 2 or seg == 4:
            if coupled:
                sum_d, sum_r = _grain_range(
                    k0, k1, grain_friction, True, relax, 0.0, 0.0, pts, fac, rn, rt, bodies
                )
            else:
                sum_d, sum_r = _grain_range(
                    k0, k1, grain_friction, False, relax, 0.0, 0.0, pts, fac, rn, rt, bodies
                )
        elif coupled:
            sum_d, sum_r = _wall_range(
                k0, k1, wall_friction, True, relax, 0.0, 0.0, pts, fac, rn, rt, bodies, walls
            )
        else:
            sum_d, sum_r = _wall_range(
                k0, k1, wall_friction, False, relax, 0.0, 0.0, pts, fac, rn, rt, bodies, walls
            )
        sums[row, 0] += sum_d
        sums[row, 1] += sum_r


@jit.hot
def _keep_impulses(n_c, rn, rt, rn_prev, rt_prev):
    """rn_prev, rt_prev <- rn, rt (the max norm's reference at the start of a sweep)."""
    for k in range(n_c):
        rn_prev[k] = rn[k]
        rt_prev[k] = rt[k]


@jit.hot
def _max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev):
    """(max |W dr|^2, sum |W r|) of a sweep: the max norm's terms.

    A pass after the sweep over each point's change since :func:`_keep_impulses`,
    so the point updates carry no `if norm == 1` branch.
    """
    max_d = 0.0
    sum_abs_r = 0.0
    for k in range(n_c):
        a = c_wnn[k] * (rn[k] - rn_prev[k])
        b = c_wtt[k] * (rt[k] - rt_prev[k])
        max_d = max(max_d, a * a + b * b)
        a = c_wnn[k] * rn[k]
        b = c_wtt[k] * rt[k]
        sum_abs_r += math.sqrt(a * a + b * b)
    return max_d, sum_abs_r


@jit.kernel
def _store_max_norm_terms(max_d, sum_abs_r, sums):
    """Put the max norm's terms in row 0 of sums (rows 1-3 get zeros there)."""
    for row in range(1, 4):
        sums[row, 2] = 0.0
        sums[row, 3] = 0.0
    sums[0, 2] = sum_abs_r
    sums[0, 3] = max_d


@jit.kernel
def _residual(sums, n_c, norm):
    """(residual, stop) of a sweep from the four rows of norm terms, summed in a fixed order.

    quad = sqrt(sum |W dr|^2 / sum |W r|^2); max = max |W dr| / mean |W r|.
    stop without a residual when every impulse is zero (nothing to converge).
    """
    sum_d = ((sums[0, 0] + sums[1, 0]) + sums[2, 0]) + sums[3, 0]
    sum_r = ((sums[0, 1] + sums[1, 1]) + sums[2, 1]) + sums[3, 1]
    sum_abs_r = ((sums[0, 2] + sums[1, 2]) + sums[2, 2]) + sums[3, 2]
    max_d = max(max(max(sums[0, 3], sums[1, 3]), sums[2, 3]), sums[3, 3])
    return _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm)


@jit.kernel
def _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm):
    """(residual, stop) of a sweep from its norm terms (scalars in, scalars out).

    quad (norm 0) = sqrt(sum |W dr|^2 / sum |W r|^2); max (norm 1) =
    max |W dr| / mean |W r| (max_d is max |W dr|^2). stop without a residual
    when every impulse is zero (nothing to converge).
    """
    if sum_r <= 0.0:
        return 0.0, True
    if norm == 0:
        return math.sqrt(sum_d / sum_r), False
    return math.sqrt(max_d) * n_c / sum_abs_r, False


@jit.hot
def _factors(n_c, coupled, c_wnn, c_wtt, c_wnt, c_mu):
    """fac = (inn, int_, itt, gp, gm), each (n_c,): :func:`factor_blocks` of the n_c points."""
    inn = np.empty(n_c)
    int_ = np.empty(n_c)
    itt = np.empty(n_c)
    gp = np.empty(n_c)
    gm = np.empty(n_c)
    factor_blocks(n_c, coupled, c_wnn, c_wtt, c_wnt, c_mu, inn, int_, itt, gp, gm)
    return inn, int_, itt, gp, gm


@jit.inline
def _one_part_sweep(
    n_c, n_g, coupled, grain_friction, wall_friction, relax, pts, fac, rn, rt, bodies, walls
):  # fmt: skip
    """One sweep of :func:`nlgs_one_part`: the grain-grain points [0, n_g), then the wall
    points [n_g, n_c); returns (sum |W dr|^2, sum |W r|^2) over both, in that order."""
    sum_d, sum_r = _grain_range(
        0, n_g, grain_friction, coupled, relax, 0.0, 0.0, pts, fac, rn, rt, bodies
    )
    return _wall_range(
        n_g, n_c, wall_friction, coupled, relax, sum_d, sum_r, pts, fac, rn, rt, bodies, walls
    )


@jit.hot
def nlgs_one_part(
    n_c, n_g, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias,
    c_mu, rn, rt, vx, vy, om, inv_mass, inv_inertia,
    wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass,
    tol, max_iter, norm, coupled, grain_friction, wall_friction, relax,
):  # fmt: skip
    """One-part NLGS (solver.threads: 1): each sweep updates the grain-grain points
    [0, n_g), then the grain-wall points [n_g, n_c), in that order.

    Shapes: (n_c,) per point in sweep order (:func:`prepare`), (n_bodies,) per
    body, (n_walls,) per wall; j = -1 - wall for a wall point. On entry
    (vx, vy, om, wall velocities) must equal v_free + M^-1 H r for the entry
    impulses (rn, rt); they, rn and rt are updated in place, velocities after
    every point update (Gauss-Seidel). Returns (iterations, residual,
    converged): the sweeps stop when the norm (module docstring; norm 0 quad,
    1 max) is below tol, or after max_iter sweeps.

    The point updates (:func:`_grain_range`, :func:`_wall_range`) are those of
    the two-part sweep :func:`nlgs`: r <- proj_C(r0 + omega (r* - r0)) with r*
    the exact solution of the point's Signorini-Coulomb problem given the
    others' impulses (:func:`_local_solution`), relax = omega in (0, 2), 1
    plain NLGS. Its fixed points, where every local law holds, are those of
    omega = 1.

    coupled: some point may have W_nt != 0 (polygons): the exact 2x2 solve
    :func:`local_solve_factored`, the blocks factored once per call by
    :func:`factor_blocks`. False: every W_nt and normal arm is zero (disks:
    :func:`prepare` stores them so) and the branchless decoupled solution runs,
    reading no normal arm. grain_friction / wall_friction: False when every
    grain-grain / grain-wall point is frictionless; their points then take the
    normal-only update.
    """
    if n_c == 0:
        return 0, 0.0, True
    pts = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu)
    fac = _factors(n_c, coupled, c_wnn, c_wtt, c_wnt, c_mu)
    bodies = (vx, vy, om, inv_mass, inv_inertia)
    walls = (wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass)
    rn_prev = np.empty(n_c if norm == 1 else 0)
    rt_prev = np.empty(n_c if norm == 1 else 0)
    it = 0
    res = 0.0
    while it < max_iter:
        it += 1
        if norm == 1:
            _keep_impulses(n_c, rn, rt, rn_prev, rt_prev)
        # coupled passed as a constant (see _grain_range); on the disk path omega = 1 as
        # well, so plain NLGS there carries no relaxation step (the polygon path tests
        # relax per point, a small part of its work)
        if coupled:
            sum_d, sum_r = _one_part_sweep(
                n_c, n_g, True, grain_friction, wall_friction, relax, pts, fac, rn, rt,
                bodies, walls,
            )  # fmt: skip
        elif relax == 1.0:
            sum_d, sum_r = _one_part_sweep(
                n_c, n_g, False, grain_friction, wall_friction, 1.0, pts, fac, rn, rt,
                bodies, walls,
            )  # fmt: skip
        else:
            sum_d, sum_r = _one_part_sweep(
                n_c, n_g, False, grain_friction, wall_friction, relax, pts, fac, rn, rt,
                bodies, walls,
            )  # fmt: skip
        max_d = 0.0
        sum_abs_r = 0.0
        if norm == 1:
            max_d, sum_abs_r = _max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev)
        res, empty = _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm)
        if empty or res < tol:
            return it, res, True
    return it, res, False


@jit.hot
def _nlgs_serial(
    bounds, pts, fac, rn, rt, bodies, walls, tol, max_iter, norm, coupled, grain_friction,
    wall_friction, relax, sums,
):  # fmt: skip
    """The sweeps of :func:`nlgs` on one thread: the serial points, part 0, part 1."""
    n_c = bounds[7]
    c_wnn, c_wtt = pts[8], pts[9]
    it = 0
    res = 0.0
    rn_prev = np.empty(n_c if norm == 1 else 0)
    rt_prev = np.empty(n_c if norm == 1 else 0)
    while it < max_iter:
        it += 1
        if norm == 1:
            _keep_impulses(n_c, rn, rt, rn_prev, rt_prev)
        # the serial points (across the cut, on moving walls), then part 0 and part 1
        _sweep_segments(
            np.int64(0), np.int64(7), bounds, pts, fac, rn, rt, bodies, walls, coupled,
            grain_friction, wall_friction, relax, sums,
        )  # fmt: skip
        if norm == 1:
            max_d, sum_abs_r = _max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev)
            _store_max_norm_terms(max_d, sum_abs_r, sums)
        res, stop = _residual(sums, n_c, norm)
        if stop or res < tol:
            return it, res, True
    return it, res, False


@jit.hot
def nlgs(
    bounds, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias,
    c_mu, rn, rt, vx, vy, om, inv_mass, inv_inertia,
    wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass,
    tol, max_iter, norm, coupled, grain_friction, wall_friction, relax,
):  # fmt: skip
    """Two-part NLGS (solver.threads: 2) on one thread; arguments and result as
    :func:`nlgs_one_part`, with bounds (8,) the seven segments of :func:`sweep_order`
    in place of (n_c, n_g).

    Each sweep updates the serial points (segment 4 across the cut, 5 and 6 on
    imposed-force walls), then part 0 (segments 0-1) and part 1 (segments
    2-3), with the point updates of :func:`nlgs_one_part` (the same local
    solution, relaxation and friction flags). :func:`nlgs_threads` runs the
    same sweeps with parts 0 and 1 on two threads and gives the same numbers.
    The norm terms are summed per part and per thread's serial points, then in
    a fixed order (:func:`_residual`), so one thread or two give the same
    residual.
    """
    if bounds[7] == 0:
        return 0, 0.0, True
    pts = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu)
    fac = _factors(bounds[7], coupled, c_wnn, c_wtt, c_wnt, c_mu)
    bodies = (vx, vy, om, inv_mass, inv_inertia)
    walls = (wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass)
    sums = np.zeros((4, 8))  # norm terms: part 0, part 1, serial points of thread 0, 1
    return _nlgs_serial(
        bounds, pts, fac, rn, rt, bodies, walls, tol, max_iter, norm, coupled, grain_friction,
        wall_friction, relax, sums,
    )  # fmt: skip


_REGISTERED = 16  # sync slots (64 bytes apart): threads started, stop flag
_STOP = 24
_SERIAL = 1000  # _REGISTERED value once thread 0 has taken the whole solve
_START_SPINS = 20000  # rounds thread 0 waits for thread 1 before solving alone


@jit.hot
def _nlgs_worker(
    p, state, sums, bounds, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn,
    c_wtt, c_wnt, c_bias, c_mu, inn, int_, itt, gp, gm, rn, rt, vx, vy, om, inv_mass,
    inv_inertia, wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass,
    tol, max_iter, norm, coupled, grain_friction, wall_friction, relax,
):  # fmt: skip
    """Thread p of :func:`nlgs_threads`: sweeps its part; thread 0 also the serial points.

    Returns (iterations, residual, converged) on thread 0, (0, 0.0, True) on
    thread 1 (the caller keeps thread 0's).

    Per sweep: thread 0 sweeps the points across the cut and part 0's points
    on moving walls, barrier, thread 1 part 1's points on moving walls (on the
    core whose cache holds those bodies: a point swept by the other core costs
    about 270 ns here instead of 15, BENCHMARKS.md), barrier, both parts at once,
    barrier; thread 0 then evaluates the norm and starts the next sweep or
    raises the stop flag, which both read after the next barrier. If thread 1
    has not started after _START_SPINS rounds (a machine too loaded to give it a core,
    or a runtime running both prange iterations on one thread), thread 0
    solves alone with the serial sweeps (same order, same numbers) and
    thread 1 returns at once when it starts.
    """
    pts = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu)
    fac = (inn, int_, itt, gp, gm)
    bodies = (vx, vy, om, inv_mass, inv_inertia)
    walls = (wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass)
    flags = (coupled, grain_friction, wall_friction, relax, sums)
    # positions in _SEGMENT_ORDER, as int64 whatever the type of p: the serial points of
    # thread 0 [zero, two), of thread 1 [two, two + 1), this thread's part [mine, mine + 2)
    zero = np.int64(0)
    two = np.int64(2)
    mine = np.int64(3) + 2 * np.int64(p)
    it = 0
    res = 0.0
    ok = True
    before = sync.atomic_add(state, _REGISTERED, 1)
    if p == 1:
        if before >= _SERIAL:
            return it, res, ok
    else:
        spins = 0
        while sync.atomic_load(state, _REGISTERED) < 2:
            spins += 1
            if spins > sync.SPINS_BEFORE_YIELD:
                sync.yield_core()
            if spins > _START_SPINS and sync.atomic_cas(state, _REGISTERED, 1, _SERIAL):
                return _nlgs_serial(
                    bounds, pts, fac, rn, rt, bodies, walls, tol, max_iter, norm, *flags
                )
    n_c = bounds[7]
    rn_prev = np.empty(n_c if norm == 1 and p == 0 else 0)
    rt_prev = np.empty(n_c if norm == 1 and p == 0 else 0)
    moving_1 = bounds[7] > bounds[6]
    if not moving_1:
        sums[3, 0] = 0.0
        sums[3, 1] = 0.0
    gen = 0
    while True:
        if p == 0:
            if it > 0:  # end of sweep `it`: the norm
                if norm == 1:
                    terms = _max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev)
                    _store_max_norm_terms(terms[0], terms[1], sums)
                res, stop = _residual(sums, n_c, norm)
                ok = stop or res < tol
                if ok or it >= max_iter:
                    sync.atomic_add(state, _STOP, 1)
            if sync.atomic_load(state, _STOP) == 0:  # sweep it + 1 starts: the serial points
                it += 1
                if norm == 1:  # thread 1 waits at the barrier: nothing moves
                    _keep_impulses(n_c, rn, rt, rn_prev, rt_prev)
                _sweep_segments(zero, two, bounds, pts, fac, rn, rt, bodies, walls, *flags)
        gen = sync.barrier(state, gen)
        if sync.atomic_load(state, _STOP) > 0:
            return it, res, ok
        if moving_1:  # part 1's points on moving walls, on the core that holds part 1
            if p == 1:
                _sweep_segments(two, two + 1, bounds, pts, fac, rn, rt, bodies, walls, *flags)
            gen = sync.barrier(state, gen)
        # this thread's part
        _sweep_segments(mine, mine + 2, bounds, pts, fac, rn, rt, bodies, walls, *flags)
        gen = sync.barrier(state, gen)


@jit.hot_parallel
def nlgs_threads(
    bounds, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias,
    c_mu, rn, rt, vx, vy, om, inv_mass, inv_inertia,
    wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass,
    tol, max_iter, norm, coupled, grain_friction, wall_friction, relax,
):  # fmt: skip
    """:func:`nlgs` with parts 0 and 1 swept at the same time on two threads; same result.

    Parts 0 and 1 share no body and no moving wall (:func:`sweep_order`), so
    sweeping them at the same time or one after the other gives the same
    numbers; the serial points and the norm follow on thread 0 between two
    spin barriers (:mod:`cdsim.engine.sync`). The threads are launched once per call
    (a numba parallel region per sweep would cost more than it saves).
    Needs two threads (numba.get_num_threads() >= 2) to gain anything; with
    one it still returns the right answer after a short wait.
    """
    if bounds[7] == 0:
        return 0, 0.0, True
    state = np.empty(32, np.int64)
    for a in range(32):
        state[a] = 0
    inn, int_, itt, gp, gm = _factors(bounds[7], coupled, c_wnn, c_wtt, c_wnt, c_mu)
    sums = np.zeros((4, 8))  # rows 64 bytes apart: the two threads write their own
    # each thread's answer, written here rather than inside the worker: a store the
    # parallel region cannot see would not be read back reliably after it
    out_it = np.zeros(2, np.int64)
    out_res = np.zeros(2)
    out_ok = np.zeros(2, np.bool_)
    for p in prange(2):
        it, res, ok = _nlgs_worker(
            p, state, sums, bounds, c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj,
            c_wnn, c_wtt, c_wnt, c_bias, c_mu, inn, int_, itt, gp, gm, rn, rt, vx, vy, om,
            inv_mass, inv_inertia, wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass, tol,
            max_iter, norm, coupled, grain_friction, wall_friction, relax,
        )  # fmt: skip
        out_it[p] = it
        out_res[p] = res
        out_ok[p] = ok
    return out_it[0], out_res[0], out_ok[0]

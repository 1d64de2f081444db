"""The NLGS sweeps: each point update written once, the one- and two-part sweeps built from them.

Contract: :func:`nlgs_one_part` (``solver.threads: 1``) and :func:`nlgs` (the two-part
layout on one thread) iterate sweeps over the points in the order of
:func:`cdsim.engine.solver.order.sweep_order` until the convergence norm of
:mod:`cdsim.engine.solver` is below the tolerance or the iteration cap, updating the
impulses and the sweep-local body velocities in place; they return the iteration
count and the last norm value.
"""

from __future__ import annotations

import math

import numpy as np

from cdsim.engine import jit
from cdsim.engine.solver.local import factor_blocks, local_solve_factored
from cdsim.engine.solver.residual import natural_terms, natural_value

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
# pay. The public kernels, _grain_range and _wall_range take their arrays in these tuples,
# which the caller packs once a step (cdsim.engine.simulate.prepare), and the solve's
# scalars as opts = (tol, max_iter, norm, coupled, grain_friction, wall_friction, relax,
# method):
#
#   pts    = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias,
#             c_mu), each (n_c,) per point in sweep order (prepare);
#   fac    = (inn, int_, itt, gp, gm), each (n_c,) (factors: factor_blocks);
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
def sweep_segments(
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
    :func:`max_norm_terms` after the sweep. All the segments of a call are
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
def keep_impulses(n_c, rn, rt, rn_prev, rt_prev):
    """rn_prev, rt_prev <- rn, rt (the max norm's reference at the start of a sweep)."""
    for k in range(n_c):
        rn_prev[k] = rn[k]
        rt_prev[k] = rt[k]


@jit.hot
def max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev):
    """(max |W dr|^2, sum |W r|) of a sweep: the max norm's terms.

    A pass after the sweep over each point's change since :func:`keep_impulses`,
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
def store_max_norm_terms(max_d, sum_abs_r, sums):
    """Put the max norm's terms in row 0 of sums (rows 1-3 get zeros there)."""
    for row in range(1, 4):
        sums[row, 2] = 0.0
        sums[row, 3] = 0.0
    sums[0, 2] = sum_abs_r
    sums[0, 3] = max_d


@jit.kernel
def sums_residual(sums, n_c, norm):
    """(residual, stop) of a sweep from the four rows of norm terms, summed in a fixed order.

    quad = sqrt(sum |W dr|^2 / sum |W r|^2); max = max |W dr| / mean |W r|.
    stop without a residual when every impulse is zero (nothing to converge).
    """
    sum_d = ((sums[0, 0] + sums[1, 0]) + sums[2, 0]) + sums[3, 0]
    sum_r = ((sums[0, 1] + sums[1, 1]) + sums[2, 1]) + sums[3, 1]
    sum_abs_r = ((sums[0, 2] + sums[1, 2]) + sums[2, 2]) + sums[3, 2]
    max_d = max(max(max(sums[0, 3], sums[1, 3]), sums[2, 3]), sums[3, 3])
    return _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm)


@jit.hot
def natural_norm(n_c, pts, rn, rt, bodies, walls):
    """(residual, stop) of a sweep for norm 2 (natural): the natural-map residual of the
    points' impulses and velocities (:func:`cdsim.engine.solver.residual.natural_terms`);
    stop is always False (a zero residual is below any tolerance)."""
    sum_e, sum_r = natural_terms(n_c, pts, rn, rt, bodies, walls)
    return natural_value(sum_e, sum_r), False


@jit.kernel
def _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm):
    """(residual, stop) of a sweep from its norm terms (scalars in, scalars out).

    quad (norm 0) = sqrt(sum |W dr|^2 / sum |W r|^2); max (norm 1) =
    max |W dr| / mean |W r| (max_d is max |W dr|^2). stop without a residual
    when every impulse is zero (nothing to converge). Norm 2 (natural) is not a
    sweep's change: the callers evaluate it with :func:`natural_norm`.
    """
    if sum_r <= 0.0:
        return 0.0, True
    if norm == 0:
        return math.sqrt(sum_d / sum_r), False
    return math.sqrt(max_d) * n_c / sum_abs_r, False


@jit.hot
def factors(n_c, coupled, pts):
    """fac = (inn, int_, itt, gp, gm), each (n_c,): :func:`factor_blocks` of the n_c points
    of pts (the points' packed arrays, module comment); what prepare builds once a step."""
    inn = np.empty(n_c)
    int_ = np.empty(n_c)
    itt = np.empty(n_c)
    gp = np.empty(n_c)
    gm = np.empty(n_c)
    factor_blocks(n_c, coupled, pts[8], pts[9], pts[10], pts[12], inn, int_, itt, gp, gm)
    return inn, int_, itt, gp, gm


@jit.inline
def _one_part_sweep(
    n_c, n_g, coupled, grain_friction, wall_friction, relax, pts, fac, rn, rt, bodies, walls
):  # fmt: skip
    """One sweep of the one-part layout: the grain-grain points [0, n_g), then the wall
    points [n_g, n_c); returns (sum |W dr|^2, sum |W r|^2) over both, in that order."""
    sum_d, sum_r = _grain_range(
        0, n_g, grain_friction, coupled, relax, 0.0, 0.0, pts, fac, rn, rt, bodies
    )
    return _wall_range(
        n_g, n_c, wall_friction, coupled, relax, sum_d, sum_r, pts, fac, rn, rt, bodies, walls
    )


@jit.inline
def _sweep_once(two_parts, bounds, pts, fac, rn, rt, bodies, walls, opts, sums, prev):
    """One Gauss-Seidel sweep of the layout: (residual, stop) by opts' norm, and the
    sweep's sum |W dr|^2 (the quad norm's numerator, whatever the norm).

    two_parts False: :func:`_one_part_sweep` (segments 0-1 and 5 of
    :func:`cdsim.engine.solver.order.sweep_order` are then [0, n_g) and [n_g, n_c));
    True: :func:`sweep_segments` over the serial points, part 0, part 1, with the
    norm terms summed per part in a fixed order (:func:`sums_residual`). prev (2, n_c):
    the max norm's copy of the impulses (norm 1 only).
    """
    norm, coupled, grain_friction, wall_friction, relax = opts[2:7]
    n_c = bounds[7]
    rn_prev = prev[0]
    rt_prev = prev[1]
    if norm == 1:
        keep_impulses(n_c, rn, rt, rn_prev, rt_prev)
    if two_parts:
        sweep_segments(
            np.int64(0), np.int64(7), bounds, pts, fac, rn, rt, bodies, walls, coupled,
            grain_friction, wall_friction, relax, sums,
        )  # fmt: skip
        if norm == 1:
            max_d, sum_abs_r = max_norm_terms(n_c, pts[8], pts[9], rn, rt, rn_prev, rt_prev)
            store_max_norm_terms(max_d, sum_abs_r, sums)
        res, stop = sums_residual(sums, n_c, norm)
        sum_d = ((sums[0, 0] + sums[1, 0]) + sums[2, 0]) + sums[3, 0]
    else:
        n_g = bounds[1]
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
            max_d, sum_abs_r = max_norm_terms(n_c, pts[8], pts[9], rn, rt, rn_prev, rt_prev)
        res, stop = _norm_value(sum_d, sum_r, sum_abs_r, max_d, n_c, norm)
    if norm == 2:  # the natural-map residual (cdsim.engine.solver.residual)
        res, stop = natural_norm(n_c, pts, rn, rt, bodies, walls)
    return res, stop, sum_d


@jit.inline
def _conjugate_step(n, beta, x, keep, p):
    """NNCG's step on one array after a sweep (keep: x before the sweep, x: after it):
    d = x - keep; x += beta p; p <- beta p + d; keep <- x (the next sweep's start).
    beta = 0 is the restart p = d. Applied alike to the impulses and to the velocities
    (bodies, walls): v = v_free + M^-1 H r is linear in r, so the velocities follow the
    impulses' step without a pass over the points."""
    for k in range(n):
        inc = beta * p[k]
        d = x[k] - keep[k]
        x[k] += inc
        p[k] = inc + d
        keep[k] = x[k]


@jit.inline
def _until_converged(two_parts, bounds, pts, fac, rn, rt, bodies, walls, opts, method):
    """The until-converged loop, written once: sweeps until the norm is below tol or
    max_iter sweeps; returns (iterations, residual, converged).

    method 0 (nlgs): plain sweeps. method 1 (nncg): the nonsmooth nonlinear conjugate
    gradient of Silcowitz, Niebe and Erleben (2010, The Visual Computer 26, Algorithm 2)
    over the sweeps: with g_k = |W (x_k - x_{k-1}^+)|^2 the sweep's change (x^+ the
    sweep's output), beta = g_k / g_{k-1}; beta > 1 restarts (p = dx); otherwise
    x += beta p, p <- beta p + dx (:func:`_conjugate_step`, on the impulses and on the
    velocities alike). The norm is read after the sweep, before the step, so the
    impulses returned are a sweep's (inside the Coulomb cone).
    """
    tol = opts[0]
    max_iter = opts[1]
    if bounds[7] == 0:
        return 0, 0.0, True
    n_c = bounds[7]
    sums = np.zeros((4, 8))  # norm terms: part 0, part 1, serial points of thread 0, 1
    prev = np.empty((2, n_c if opts[2] == 1 else 0))
    # NNCG's state (method 1): the arrays x it steps (impulses, body and wall velocities),
    # their values before the sweep and their directions p
    xs = (rn, rt, bodies[0], bodies[1], bodies[2], walls[0], walls[1])
    sizes = (n_c, n_c, bodies[0].size, bodies[0].size, bodies[0].size, walls[0].size,
             walls[0].size)  # fmt: skip
    keeps = [np.empty(m if method == 1 else 0) for m in sizes]
    ps = [np.zeros(m if method == 1 else 0) for m in sizes]
    if method == 1:
        for a in range(7):
            keeps[a][:] = xs[a][: sizes[a]]
    g_prev = 0.0
    it = 0
    res = 0.0
    while it < max_iter:
        it += 1
        res, stop, g = _sweep_once(
            two_parts, bounds, pts, fac, rn, rt, bodies, walls, opts, sums, prev
        )
        if stop or res < tol:
            return it, res, True
        if method == 1:
            beta = g / g_prev if g_prev > 0.0 else 2.0
            if beta > 1.0:  # restart: p = dx
                beta = 0.0
            for a in range(7):
                _conjugate_step(sizes[a], beta, xs[a], keeps[a], ps[a])
            g_prev = g
    return it, res, False


@jit.hot
def nlgs_one_part(bounds, pts, fac, rn, rt, bodies, walls, opts):
    """One-part NLGS (solver.threads: 1): each sweep updates the grain-grain points
    [0, n_g), then the grain-wall points [n_g, n_c), in that order (n_g = bounds[1],
    n_c = bounds[7]: the one-part layout of :func:`cdsim.engine.solver.order.sweep_order`).

    Arguments, packed once a step by the caller (module comment): pts (13 arrays,
    (n_c,) per point in sweep order, j = -1 - wall for a wall point), fac
    (:func:`factors` of pts), rn and rt ((n_c,) or longer), bodies ((n_local,)
    per sweep-local body slot), walls ((n_walls,) each), opts = (tol, max_iter,
    norm, coupled, grain_friction, wall_friction, relax, method: 0 nlgs, 1 nncg,
    :func:`_until_converged`). On
    entry (vx, vy, om, wall velocities) must equal v_free + M^-1 H r for the entry
    impulses (rn, rt); they, rn and rt are updated in place, velocities after every
    point update (Gauss-Seidel). Returns (iterations, residual, converged): the
    sweeps stop when the norm (module docstring; norm 0 quad, 1 max, 2 natural:
    :mod:`cdsim.engine.solver.residual`) is below tol, or after max_iter sweeps.

    The point updates (:func:`_grain_range`, :func:`_wall_range`) are those of
    the two-part sweep :func:`nlgs`: r <- proj_C(r0 + omega (r* - r0)) with r*
    the exact solution of the point's Signorini-Coulomb problem given the
    others' impulses (:func:`_local_solution`), relax = omega in (0, 2), 1
    plain NLGS. Its fixed points, where every local law holds, are those of
    omega = 1.

    coupled: some point may have W_nt != 0 (polygons): the exact 2x2 solve
    :func:`local_solve_factored` with the blocks' factors fac. False: every W_nt
    and normal arm is zero (disks: :func:`prepare` stores them so) and the
    branchless decoupled solution runs, reading no normal arm. grain_friction /
    wall_friction: False when every grain-grain / grain-wall point is
    frictionless; their points then take the normal-only update.
    """
    # the method as a run-time value: one copy of the loop (a constant would compile two)
    return _until_converged(False, bounds, pts, fac, rn, rt, bodies, walls, opts, opts[7])


@jit.hot
def nlgs(bounds, pts, fac, rn, rt, bodies, walls, opts):
    """Two-part NLGS (solver.threads: 2) on one thread; arguments and result as
    :func:`nlgs_one_part`, bounds (8,) the seven segments of :func:`sweep_order`.

    Each sweep updates the serial points (segment 4 across the cut, 5 and 6 on
    imposed-force walls), then part 0 (segments 0-1) and part 1 (segments
    2-3), with the point updates of :func:`nlgs_one_part` (the same local
    solution, relaxation and friction flags). :func:`nlgs_threads` runs the
    same sweeps with parts 0 and 1 on two threads and gives the same numbers.
    The norm terms are summed per part and per thread's serial points, then in
    a fixed order (:func:`sums_residual`), so one thread or two give the same
    residual.
    """
    # the method as a run-time value: one copy of the loop (a constant would compile two)
    return _until_converged(True, bounds, pts, fac, rn, rt, bodies, walls, opts, opts[7])

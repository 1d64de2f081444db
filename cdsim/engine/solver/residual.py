"""The natural-map residual of a step's Signorini-Coulomb problem, whatever solved it.

Contract: :func:`natural_terms` takes the points of a prepared solve (the ``pts`` tuple
of :mod:`cdsim.engine.solver.sweeps`, in sweep order), their impulses and the body and
wall velocities that go with them (v = v_free + M^-1 H r), and returns
(sum_k |e_k|^2, sum_k |r_k|^2) over the points, with per point k

    u~ = (u_n + bias, u_t)                   (the law's velocity, gap term included)
    z  = r - rho (u~_n + mu |u_t|, u_t)      (De Saxce's modified velocity)
    e  = r - proj_C(z),   rho = 1 / W_nn,

proj_C the Euclidean projection on the Coulomb cone C = {|r_t| <= mu r_n}. e = 0 at a
point if and only if its law holds: r in C, u~_n >= 0 with r_n u~_n = 0, and Coulomb's
friction (stick u_t = 0 inside the cone, slip opposite to r_t on its boundary). It is
the error measure of Siconos's friction-contact solvers and of the FCLIB collection
(Acary, Brémond and Huber 2018, "On solving contact problems with Coulomb friction:
formulations and numerical comparisons"), here with rho = 1 / W_nn per point, so e is an
impulse like r. :func:`natural_value` turns the sums into the relative residual
||e|| / ||r|| (1 for r = 0 when some point violates its law, 0 when none does).

Unlike the sweeps' own norms (the relative change of a sweep's impulses), it does not
depend on the algorithm, and it is what a method should be judged by: it is zero only
at a solution. tests/test_residual.py checks it on hand-computed points (at rest,
sliding, open, penetrating) and against a dense evaluation of u = W r + q.
"""

from __future__ import annotations

import math

from cdsim.engine import jit


@jit.inline
def point_residual2(rn, rt, un, ut, mu, rho):
    """|e|^2 = |r - proj_C(r - rho (u_n + mu |u_t|, u_t))|^2 of one point (scalars).

    proj_C on the 2D cone {|t| <= mu n}: z itself inside it; 0 in its polar cone
    {mu |z_t| <= -z_n}; otherwise the projection on the boundary ray along
    (1, mu sign z_t): ((z_n + mu |z_t|) / (1 + mu^2)) (1, mu sign z_t). mu = 0 gives
    proj_C(z) = (max(z_n, 0), 0).
    """
    zn = rn - rho * (un + mu * abs(ut))
    zt = rt - rho * ut
    azt = abs(zt)
    if azt <= mu * zn and zn >= 0.0:  # (zn >= 0: mu = 0 with z_t = 0 exactly)
        pn = zn
        pt = zt
    elif mu * azt <= -zn:
        pn = 0.0
        pt = 0.0
    else:
        a = (zn + mu * azt) / (1.0 + mu * mu)
        pn = a
        pt = mu * a if zt > 0.0 else -mu * a
    en = rn - pn
    et = rt - pt
    return en * en + et * et


@jit.hot
def natural_terms(n_c, pts, rn, rt, bodies, walls):
    """(sum |e_k|^2, sum |r_k|^2) over the n_c points (module docstring).

    pts = (c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt,
    c_bias, c_mu), each (n_c,) in sweep order with sweep-local body numbers (j < 0 a
    wall, w = -1 - j); bodies = (vx, vy, om, inv_mass, inv_inertia) in sweep-local
    slots; walls = (wall_vx, wall_vy, wall_nx, wall_ny, wall_inv_mass). The relative
    velocity is the sweeps' (:func:`cdsim.engine.solver.sweeps._grain_range`); the
    normal arms are read for every point (zero for disks). Read only.
    """
    c_i, c_j, c_nx, c_ny, c_cni, c_cti, c_cnj, c_ctj, c_wnn, c_wtt, c_wnt, c_bias, c_mu = pts
    vx, vy, om = bodies[0], bodies[1], bodies[2]
    wall_vx, wall_vy = walls[0], walls[1]
    sum_e = 0.0
    sum_r = 0.0
    for k in range(n_c):
        i = c_i[k]
        j = c_j[k]
        nx = c_nx[k]
        ny = c_ny[k]
        if j >= 0:
            dvx = vx[j] - vx[i]
            dvy = vy[j] - vy[i]
            wn = om[j] * c_cnj[k]
            wt = om[j] * c_ctj[k]
        else:
            w = -1 - j
            dvx = wall_vx[w] - vx[i]
            dvy = wall_vy[w] - vy[i]
            wn = 0.0
            wt = 0.0
        un = dvx * nx + dvy * ny + wn - om[i] * c_cni[k] + c_bias[k]
        ut = -dvx * ny + dvy * nx + wt - om[i] * c_cti[k]
        r_n = rn[k]
        r_t = rt[k]
        sum_e += point_residual2(r_n, r_t, un, ut, c_mu[k], 1.0 / c_wnn[k])
        sum_r += r_n * r_n + r_t * r_t
    return sum_e, sum_r


@jit.kernel
def natural_value(sum_e, sum_r):
    """||e|| / ||r|| from :func:`natural_terms`; for r = 0: 0 if e = 0, else 1."""
    if sum_r <= 0.0:
        return 0.0 if sum_e <= 0.0 else 1.0
    return math.sqrt(sum_e / sum_r)

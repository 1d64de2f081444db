"""The local problem of one contact point: the exact Signorini-Coulomb solution of a 2x2 block.

Contract: :func:`local_solve` takes the Delassus block (W_nn, W_tt, W_nt), the free
relative velocity (b_n, b_t) and mu, and returns (r_n, r_t) satisfying the law of
:mod:`cdsim.engine.solver` exactly; :func:`factor_blocks` precomputes per point what
:func:`local_solve_factored` needs to give the same answer with fewer operations.
"""

from __future__ import annotations

from cdsim.engine import jit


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

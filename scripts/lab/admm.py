"""ADMM in the velocities, with a sparse direct solve: a method of the solver laboratory that
sees the whole packing at every iteration (BENCHMARKS.md, "ADMM with a direct solve").

The step's problem (cdsim.engine.solver.problem) in the velocity change x = M^-1 H r of the
degrees of freedom, for a fixed De Saxce shift s = mu |u~_t| e_n per point, is the convex
problem

    min_x 1/2 x^T M x   subject to   z = H^T x + q + s in C*  (the dual cones, per point)

whose multiplier is the impulse: r = -P w at the solution, r in C, r . z = 0, and
x = M^-1 H r, so u~ = W r + q = H^T x + q. The shift s is updated from the current
velocities at every iteration (the fixed point on s of the exact Coulomb law, De Saxce and
Feng 1998, Math. Comput. Modelling 28; Acary, Cadoux, Lemarechal and Malick 2011, ZAMM
91(2)). Scaled ADMM with
per-point penalties P = beta / W_nn,k on both rows of point k (Boyd, Parikh, Chu, Peleato
and Eckstein 2011, Found. Trends Mach. Learn. 3(1), section 3.1; relaxation alpha, 3.4.3;
its application to frictional contact: Tasora, Mangoni, Negrini, Benatti and Masarati 2021,
IJNME 122, "Solving variational inequalities and cone complementarity problems in
nonsmooth dynamics using the alternating direction method of multipliers"):

    x <- solve (M + H P H^T) x = -H P (q + s - z + w)       one sparse factorisation a beta
    y <- alpha H^T x + (1 - alpha) (z - q - s)
    z <- proj_C*(y + q + s + w)                              per point
    w <- w + y + q + s - z

Residual balancing (Boyd et al. 3.4.1) multiplies beta by ``tau`` when the primal residual
|P (H^T x + q + s - z)| is ``mu_rb`` times the dual one |P (z - z_prev)| or more (and
divides it when the other way round), checked every ``adapt_every`` iterations (0: beta
fixed); w is rescaled so that r is unchanged, and the matrix is factorised again.

Work is counted in sweep-equivalents of time: the seconds the method has taken over the
seconds of one of the lab's NLGS sweeps on the same problem (measured at the start), so
factorisations and triangular solves are charged what they cost on this machine.
``main`` prints, per problem, what ADMM reaches after a number of iterations against what
the engine's NLGS reached, and ADMM's cost floor: the factorisation's and one iteration's
pair of triangular solves (SuperLU, COLAMD order) over the time of an engine sweep (the
step's points times 15 ns, the cost of the engine's point update over a full-size state's
44465 points in BENCHMARKS.md, "S1 at full size"; 12-13 ns for fewer points).

    python -m scripts.lab.admm bench-results/problems/admm/*.h5 --betas 1 10
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from cdsim.engine.solver.problem import project_cone
from scripts.lab import methods as lm


def project_dual_cone(zn: np.ndarray, zt: np.ndarray, mu: np.ndarray) -> tuple:
    """Euclidean projection on the dual cones C* = {z_n >= mu |z_t|} of the Coulomb cones
    C = {|r_t| <= mu r_n}, by Moreau's decomposition (the polar of C* is -C):
    proj_C*(y) = y + proj_C(-y)."""
    pn, pt = project_cone(-zn, -zt, mu)
    return zn + pn, zt + pt


def _project_dual(v: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """:func:`project_dual_cone` of the interleaved (n, t) vector v (2 n_c,)."""
    out = np.empty_like(v)
    out[0::2], out[1::2] = project_dual_cone(v[0::2], v[1::2], mu)
    return out


def _shift(u: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """The De Saxce shift (mu |u_t|, 0) per point of the interleaved velocities u (2 n_c,)."""
    s = np.zeros_like(u)
    s[0::2] = mu * np.abs(u[1::2])
    return s


def penalty_matrix(P: lm.Problem, beta: float) -> tuple[np.ndarray, sp.csc_matrix]:
    """(P's diagonal per row, M + H P H^T in CSC) for the penalties beta / W_nn,k."""
    pk = np.repeat(beta / P.wnn, 2)
    return pk, sp.csc_matrix(sp.diags(1.0 / P.inv_mass) + P.H @ sp.diags(pk) @ P.H.T)


def sweep_seconds(P: lm.Problem, r0: np.ndarray, sweeps: int = 20) -> float:
    """Median seconds of one lab NLGS sweep on P from r0 (after a compiling sweep)."""
    r = r0.copy()
    P.sweep(r)
    times = []
    for _ in range(sweeps):
        t0 = time.perf_counter()
        P.sweep(r)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def admm(P: lm.Problem, r0: np.ndarray, beta: float = 1.0, alpha: float = 1.6,
         adapt_every: int = 10, tau: float = 2.0, mu_rb: float = 10.0,
         max_factor: int = 20):  # fmt: skip
    """Generator of (work, r): the ADMM above from the warm start r0."""
    if P.H is None or getattr(P, "inv_mass", None) is None:
        raise ValueError("admm needs the problem's H and M^-1 (scripts.lab.export_problem)")
    t_sweep = sweep_seconds(P, r0)
    t0 = time.perf_counter()
    mu = P.mu
    H = P.H
    HT = sp.csr_matrix(H.T)
    q = P.q

    def factor(b: float):
        pk, K = penalty_matrix(P, b)
        return pk, spl.splu(K, permc_spec="COLAMD")

    pk, lu = factor(beta)
    n_factor = 1
    # warm start: w from r0, z the velocities of r0 with their shift, on the dual cones
    w = -r0 / pk
    u = P.W @ r0 + q
    s = _shift(u, mu)
    z = _project_dual(u + s, mu)
    it = 0
    while True:
        it += 1
        x = lu.solve(-(H @ (pk * (q + s - z + w))))
        hx = HT @ x
        y = alpha * hx + (1.0 - alpha) * (z - q - s)
        v = y + q + s + w
        z_prev = z
        z = _project_dual(v, mu)
        w = w + y + q + s - z
        s = _shift(hx + q, mu)  # from the velocities u~ = H^T x + q
        if adapt_every and it % adapt_every == 0 and n_factor < max_factor:
            prim = np.linalg.norm(pk * (hx + q + s - z))  # in impulse units
            dual = np.linalg.norm(pk * (z - z_prev))
            b_new = beta
            if prim > mu_rb * dual:
                b_new = beta * tau
            elif dual > mu_rb * prim:
                b_new = beta / tau
            if b_new != beta:
                r_keep = -pk * w
                beta = b_new
                pk, lu = factor(beta)
                n_factor += 1
                w = -r_keep / pk
        r = -pk * w
        yield (time.perf_counter() - t0) / t_sweep, r


POINT_UPDATE_S = 15e-9  # s per NLGS point update of the engine (BENCHMARKS.md)
CHECKS = (20, 50, 100, 200, 500, 1000)


def cost_floor(P: lm.Problem, beta: float = 1.0, repeats: int = 10) -> tuple[float, float]:
    """(factorisation s, one iteration's solve s): median over ``repeats``."""
    _, K = penalty_matrix(P, beta)
    tf, ts = [], []
    b = np.ones(K.shape[0])
    for _ in range(repeats):
        t0 = time.perf_counter()
        lu = spl.splu(K, permc_spec="COLAMD")
        tf.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        lu.solve(b)
        ts.append(time.perf_counter() - t0)
    return float(np.median(tf)), float(np.median(ts))


def main() -> None:
    from scripts.lab.indeterminacy import referenced_problems
    from scripts.lab.solve import force_errors

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--betas", type=float, nargs="+", default=[1.0, 10.0])
    ap.add_argument("--ref-work", type=float, default=20000)
    a = ap.parse_args()
    print(
        "| problem | points | solve | iterations | natural map | wall forces off | q/p off |"
        " factorisation (engine sweeps) | an iteration (engine sweeps) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for path, p, engine, P, r_ref in referenced_problems(a.problems, a.ref_work):
        t_sweep = p.n_c * POINT_UPDATE_S
        tf, ts = cost_floor(P)
        name = Path(path).stem
        ef, eq = force_errors(p, engine["r"], r_ref)
        print(f"| {name} | {p.n_c} | engine NLGS | {engine['iterations']} sweeps "
              f"| {P.residual(engine['r']):.1e} | {ef:.1e} | {eq:+.4f} | | |")  # fmt: skip
        for beta in a.betas:
            gen = admm(P, p.r0, beta=beta, adapt_every=0)
            for it in range(1, CHECKS[-1] + 1):
                _, r = next(gen)
                if it in CHECKS:
                    ef, eq = force_errors(p, r, r_ref)
                    print(f"| {name} | {p.n_c} | ADMM beta {beta:g} | {it} | {P.residual(r):.1e} "
                          f"| {ef:.1e} | {eq:+.4f} | {tf / t_sweep:.0f} "
                          f"| {ts / t_sweep:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()

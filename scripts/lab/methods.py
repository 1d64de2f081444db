"""Solvers of one step's contact problem u~ = W r + q (cdsim.engine.solver.problem), for the
solver laboratory (scripts/lab/solve.py, scripts/lab/profiles.py).

Every method starts from the same warm start and is a generator: each ``next()`` does one
iteration and yields ``(work, r)``, work the cumulated cost in sweep-equivalents:

- one Gauss-Seidel pass over the points (an NLGS sweep) = 1;
- one product W x = 1 (in the engine's body form H^T M^-1 H x: two passes over the
  points without local solves; no more than a sweep's memory traffic);
- one velocity update M^-1 H x alone (what adding a correction to the impulses costs
  the body form) = 0.5;
- a product with a sub-matrix of W = its share of W's nonzeros;
- vector operations over the points (projections, dot products) = 0.

The methods (each with its paper):

- ``nlgs``: projected Gauss-Seidel with the engine's exact local solution
  (cdsim.engine.solver.local_solve) over W's rows in the engine's sweep order, and its
  relaxation proj_C(r0 + omega (r* - r0)) (``solver.relaxation``); ``order`` forward,
  ``symmetric`` (a forward then a backward pass: 2 per iteration) or ``shuffle`` (a new
  random order every sweep, LMGC90's idea).
- ``apgd``: Nesterov-accelerated projected gradient with gradient restart (Mazhar,
  Heyn, Negrut and Tasora 2015, ACM TOG 34(3) 32, "APGD"), on the point-wise scaled
  problem (step rho_k / L per point, rho_k = 1 / W_nn,k, L the largest eigenvalue of
  D^1/2 W D^1/2 by power iteration), the De Saxce shift mu |u_t| on the normal gradient
  taken at the current iterate (the Coulomb problem, not its cone-complementarity
  relaxation).
- ``nncg``: nonsmooth nonlinear conjugate gradient over PGS iterates (Silcowitz, Niebe
  and Erleben 2010, VRIPHYS): x <- PGS(x) + beta p, Fletcher-Reeves beta on the PGS
  steps, restart when beta > 1.
- ``pgs_sm``: PGS with subspace minimisation (Silcowitz, Niebe and Erleben 2009,
  "Projected Gauss-Seidel subspace minimization", GRAPP): sweeps give each point a
  status (open r = 0, stick |r_t| < mu r_n, slide r_t = +-mu r_n); then the linear
  problem of the active set (stick: u~ = 0; slide: u~_n = 0 with r_t = s mu r_n; open:
  r = 0) is solved for the change of r by LSMR (the minimum-norm change on a singular
  consistent system: the hyperstatic packings' impulses are not unique), the result
  projected on the cones and kept if it lowers the natural-map residual; repeat.
- ``nlgs_coarse``: NLGS with a two-level (coarse) correction every few sweeps: the
  coarse vectors are the current impulses scaled by smooth functions of the position
  (bilinear hats or cells of a grid, times 1 or n_x^2, n_y^2, n_x n_y), the coarse
  problem the active-set problem's Petrov-Galerkin projection (or its least-squares
  form), its step kept where it lowers the natural-map residual (coarse_space,
  coarse_correction; BENCHMARKS.md, "A coarse correction").
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import lsmr

from cdsim.config import DEFAULT_SEED
from cdsim.engine import jit
from cdsim.engine.solver.local import local_solve
from cdsim.engine.solver.problem import project_cone
from cdsim.engine.solver.residual import point_residual2


@jit.hot
def diagonal_blocks(n_c, indptr, indices, data, wnn, wtt, wnt):
    """Per point k: W_nn, W_tt, W_nt read from W's rows 2k and 2k + 1 (CSR)."""
    for k in range(n_c):
        for p in range(indptr[2 * k], indptr[2 * k + 1]):
            c = indices[p]
            if c == 2 * k:
                wnn[k] = data[p]
            elif c == 2 * k + 1:
                wnt[k] = data[p]
        for p in range(indptr[2 * k + 1], indptr[2 * k + 2]):
            if indices[p] == 2 * k + 1:
                wtt[k] = data[p]


@jit.inline
def _velocity(k, indptr, indices, data, q, r):
    """u~ = q + W r at point k's rows 2k (n) and 2k+1 (t), W in CSR (indptr, indices, data);
    inlined at numba's IR level into the sweeps (no call in their inner loop)."""
    un = q[2 * k]
    for p in range(indptr[2 * k], indptr[2 * k + 1]):
        un += data[p] * r[indices[p]]
    ut = q[2 * k + 1]
    for p in range(indptr[2 * k + 1], indptr[2 * k + 2]):
        ut += data[p] * r[indices[p]]
    return un, ut


@jit.hot
def gs_sweep(perm, indptr, indices, data, q, mu, wnn, wtt, wnt, omega, r):
    """One projected Gauss-Seidel pass over the points perm[0], perm[1], ... (in place).

    Point k: u = q_k + W_k. r (its rows), b = u - W_kk r_k, r* the exact local solution
    of u = W_kk r + b (local_solve; with W_nt = 0 the decoupled form of the engine's disk
    path), then the engine's relaxation r = proj(r0 + omega (r* - r0)) with the
    componentwise projection r_n >= 0, |r_t| <= mu r_n. Returns the engine's quad norm
    sqrt(sum |W dr|^2 / sum |W r|^2) of the pass (|W x|^2 = (W_nn x_n)^2 + (W_tt x_t)^2),
    -1 when every impulse is zero.
    """
    sum_d = 0.0
    sum_r = 0.0
    for a in range(perm.size):
        k = perm[a]
        un, ut = _velocity(k, indptr, indices, data, q, r)
        rn0 = r[2 * k]
        rt0 = r[2 * k + 1]
        a_nn = wnn[k]
        a_tt = wtt[k]
        a_nt = wnt[k]
        bn = un - a_nn * rn0 - a_nt * rt0
        bt = ut - a_nt * rn0 - a_tt * rt0
        m = mu[k]
        if a_nt == 0.0:
            rn1 = max(0.0, rn0 - (un) / a_nn)
            lim = m * rn1
            rt1 = min(max(rt0 - ut / a_tt, -lim), lim)
        else:
            rn1, rt1 = local_solve(a_nn, a_tt, a_nt, bn, bt, m)
        if omega != 1.0:
            rn1 = max(0.0, rn0 + omega * (rn1 - rn0))
            lim = m * rn1
            rt1 = min(max(rt0 + omega * (rt1 - rt0), -lim), lim)
        r[2 * k] = rn1
        r[2 * k + 1] = rt1
        dn = a_nn * (rn1 - rn0)
        dt = a_tt * (rt1 - rt0)
        sum_d += dn * dn + dt * dt
        sn = a_nn * rn1
        st = a_tt * rt1
        sum_r += sn * sn + st * st
    if sum_r <= 0.0:
        return -1.0
    return np.sqrt(sum_d / sum_r)


@jit.hot
def natural_map(n_c, indptr, indices, data, q, mu, wnn, r, e):
    """natural_map_residual of cdsim.engine.solver.problem, in one pass (for monitoring);
    e (n_c,) receives the per-point values; returns the global relative value."""
    u = np.empty(2 * n_c)
    for k in range(n_c):
        u[2 * k], u[2 * k + 1] = _velocity(k, indptr, indices, data, q, r)
    return natural_map_u(n_c, u, mu, wnn, r, e)


@jit.hot
def natural_map_u(n_c, u, mu, wnn, r, e):
    """natural_map with the velocities u~ = W r + q given (2 n_c,)."""
    tot = 0.0
    rr = 0.0
    for k in range(n_c):
        rn = r[2 * k]
        rt = r[2 * k + 1]
        # the engine's point formula
        e2 = point_residual2(rn, rt, u[2 * k], u[2 * k + 1], mu[k], 1.0 / wnn[k])
        e[k] = np.sqrt(e2)
        tot += e2
        rr += rn * rn + rt * rt
    if rr > 0.0:
        return np.sqrt(tot / rr)
    return np.sqrt(tot)


class Problem:
    """A StepProblem's arrays as the methods use them (CSR W, its diagonal blocks)."""

    def __init__(self, p) -> None:
        W = sp.csr_matrix(p.W)
        W.sort_indices()
        self.W = W
        self.indptr = W.indptr.astype(np.int64)
        self.indices = W.indices.astype(np.int64)
        self.data = W.data
        self.q = np.asarray(p.q, float)
        self.mu = np.asarray(p.mu, float)
        self.n_c = int(self.mu.size)
        self.wnn = np.zeros(self.n_c)
        self.wtt = np.zeros(self.n_c)
        self.wnt = np.zeros(self.n_c)
        diagonal_blocks(self.n_c, self.indptr, self.indices, self.data, self.wnn, self.wtt,
                        self.wnt)  # fmt: skip
        self.forward = np.arange(self.n_c, dtype=np.int64)
        self.backward = self.forward[::-1].copy()
        self._e = np.zeros(self.n_c)
        self.px = getattr(p, "px", None)  # contact point positions (coarse_space's grid)
        self.py = getattr(p, "py", None)
        self.nx = np.asarray(p.nx, float)
        self.ny = np.asarray(p.ny, float)
        self.H = sp.csr_matrix(p.H)
        self.inv_mass = getattr(p, "inv_mass", None)  # (n_dof,) diagonal of M^-1

    def residual_at(self, r: np.ndarray, u: np.ndarray) -> float:
        """The natural-map residual of r whose velocities u~ = W r + q are given."""
        return natural_map_u(self.n_c, u, self.mu, self.wnn, r, self._e)

    def residual(self, r: np.ndarray) -> float:
        return natural_map(self.n_c, self.indptr, self.indices, self.data, self.q, self.mu,
                           self.wnn, r, self._e)  # fmt: skip

    def sweep(self, r: np.ndarray, perm: np.ndarray | None = None, omega: float = 1.0) -> float:
        perm = self.forward if perm is None else perm
        return gs_sweep(perm, self.indptr, self.indices, self.data, self.q, self.mu, self.wnn,
                        self.wtt, self.wnt, omega, r)  # fmt: skip

    def project(self, r: np.ndarray) -> np.ndarray:
        pn, pt = project_cone(r[0::2], r[1::2], self.mu)
        out = np.empty_like(r)
        out[0::2], out[1::2] = pn, pt
        return out


# --- the methods ---------------------------------------------------------------------


def nlgs(
    P: Problem, r0: np.ndarray, omega: float = 1.0, order: str = "forward", seed: int = DEFAULT_SEED
):
    """NLGS: one sweep per iteration (symmetric: a forward and a backward pass, work 2)."""
    r = r0.copy()
    rng = np.random.default_rng(seed)
    work = 0.0
    while True:
        if order == "force":  # the strong network first (warm-start normal impulses)
            P.sweep(r, force_order(r0), omega)
            work += 1.0
        elif order == "symmetric":
            P.sweep(r, P.forward, omega)
            P.sweep(r, P.backward, omega)
            work += 2.0
        elif order == "shuffle":
            P.sweep(r, rng.permutation(P.n_c).astype(np.int64), omega)
            work += 1.0
        else:
            P.sweep(r, P.forward, omega)
            work += 1.0
        yield work, r


def force_order(r0: np.ndarray) -> np.ndarray:
    """The points by decreasing warm-start normal impulse (an order along force chains)."""
    return np.argsort(-r0[0::2], kind="stable").astype(np.int64)


def nlgs_engine_count(P: Problem, r0: np.ndarray, tol: float, max_iter: int) -> tuple[int, float]:
    """(sweeps, quad norm) of plain NLGS to the engine's own stop rule (quad norm < tol)."""
    r = r0.copy()
    res = 0.0
    for it in range(1, max_iter + 1):
        res = P.sweep(r)
        if res < tol:
            return it, res
    return max_iter, res


def _largest_eigenvalue(
    P: Problem, d: np.ndarray, n_it: int = 30, seed: int = DEFAULT_SEED
) -> float:
    """Largest eigenvalue of D^1/2 W D^1/2 (D = diag(d)) by power iteration."""
    s = np.sqrt(d)
    x = np.random.default_rng(seed).normal(size=d.size)
    lam = 0.0
    for _ in range(n_it):
        x /= np.linalg.norm(x)
        y = s * (P.W @ (s * x))
        lam = float(x @ y)
        x = y
    return lam


def _shifted_gradient(P: Problem, r: np.ndarray) -> np.ndarray:
    """u~ + (mu |u~_t|, 0): the De Saxce-modified velocity (the natural map's gradient)."""
    g = P.W @ r + P.q
    g[0::2] += P.mu * np.abs(g[1::2])
    return g


def apgd(P: Problem, r0: np.ndarray, power_iterations: int = 30, safety: float = 1.0):
    """APGD (Mazhar et al. 2015): Nesterov momentum, restart when g.(x_new - x) > 0."""
    d = np.repeat(1.0 / P.wnn, 2)  # rho_k on both rows of point k
    lam = _largest_eigenvalue(P, d, power_iterations) * safety
    work = float(power_iterations)
    t = 1.0 / lam
    x = P.project(r0)
    y = x.copy()
    theta = 1.0
    while True:
        g = _shifted_gradient(P, y)
        work += 1.0
        x_new = P.project(y - t * d * g)
        theta_new = 0.5 * (-theta * theta + theta * np.sqrt(theta * theta + 4.0))
        beta = theta * (1.0 - theta) / (theta * theta + theta_new)
        if g @ (x_new - x) > 0.0:  # restart (O'Donoghue and Candes' gradient test)
            y = x_new.copy()
            theta_new = 1.0
        else:
            y = x_new + beta * (x_new - x)
        x, theta = x_new, theta_new
        yield work, x


def nncg(P: Problem, r0: np.ndarray, omega: float = 1.0, symmetric: bool = False,
         polak_ribiere: bool = False, weighted: bool = False,
         update_cost: float = 0.5, order: np.ndarray | None = None):  # fmt: skip
    """NNCG (Silcowitz, Niebe and Erleben 2010) over NLGS sweeps.

    x_{k+1} = PGS(x_k) (symmetric: a forward and a backward pass), g_k = x_k - x_{k+1},
    beta = |g_k|^2 / |g_{k-1}|^2 (Fletcher-Reeves; polak_ribiere: max(0, g_k.(g_k -
    g_{k-1})) / |g_{k-1}|^2); beta > 1 restarts (p = 0), else x_{k+1} += beta p and
    p = beta p - g_k. weighted: the norms weigh each point's change by its diagonal block
    (|g|^2 = sum (W_nn g_n)^2 + (W_tt g_t)^2: the engine's quad-norm terms, which its
    sweep sums anyway).
    """
    wgt = np.repeat(P.wnn, 2) ** 2
    wgt[1::2] = P.wtt**2
    if not weighted:
        wgt[:] = 1.0
    x = r0.copy()
    work = 0.0

    perm = P.forward if order is None else order

    def pgs(x):
        nonlocal work
        P.sweep(x, perm, omega)
        work += 1.0
        if symmetric:
            P.sweep(x, P.backward, omega)
            work += 1.0

    x_prev = x.copy()
    pgs(x)
    grad = x_prev - x
    grad_prev = grad
    p = -grad
    g2 = float(grad @ (wgt * grad))
    yield work, x
    while True:
        x_prev = x.copy()
        pgs(x)
        grad = x_prev - x
        g2_new = float(grad @ (wgt * grad))
        if polak_ribiere:
            beta = max(0.0, float(grad @ (wgt * (grad - grad_prev)))) / g2 if g2 > 0.0 else 0.0
        else:
            beta = g2_new / g2 if g2 > 0.0 else 0.0
        grad_prev = grad
        if beta > 1.0:
            p = np.zeros_like(x)
        else:
            x += beta * p
            p = beta * p - grad
            work += update_cost  # the body form's velocity update for beta p
        g2 = g2_new
        yield work, x


def tight_solve(P: Problem, r0: np.ndarray, work: float, omega: float = 1.3) -> np.ndarray:
    """NNCG over omega sweeps from r0 for `work` sweep-equivalents (the laboratory's tight
    solve of a problem); a copy of its last iterate."""
    gen = nncg(P, r0, omega=omega)
    w, r = 0.0, r0
    while w < work:
        w, r = next(gen)
    return r.copy()


def point_status(r: np.ndarray, mu: np.ndarray, stick_tol: float = 1e-10) -> np.ndarray:
    """Per point of impulses r (2 n_c,): 0 open (r_n <= 0), 2 sliding (mu > 0 and
    |r_t| >= mu r_n (1 - stick_tol): on the cone's edge), 1 sticking (inside the cone, or
    closed and frictionless); int8 (n_c,)."""
    rn, rt = r[0::2], r[1::2]
    closed = rn > 0.0
    slide = closed & (mu > 0.0) & (np.abs(rt) >= mu * rn * (1.0 - stick_tol))
    return np.where(closed, np.where(slide, 2, 1), 0).astype(np.int8)


def _active_set_system(P: Problem, r: np.ndarray, stick_tol: float = 1e-10):
    """(A, C, rows, counts) of the linear problem on the active set of r.

    C (2 n_c, m) maps the reduced unknowns to a change of r: a sticking point's
    (dr_n, dr_t); a sliding point's dr_n with dr_t = s mu dr_n; rows: the rows of W
    whose u~ the linear problem zeroes (stick: both, slide: the normal).
    """
    rt = r[1::2]
    status = point_status(r, P.mu, stick_tol)
    k_stick = np.flatnonzero(status == 1)
    k_slide = np.flatnonzero(status == 2)
    ms = k_stick.size
    cols_r = np.concatenate([2 * k_stick, 2 * k_stick + 1, 2 * k_slide, 2 * k_slide + 1])
    cols_c = np.concatenate([np.arange(ms), ms + np.arange(ms), 2 * ms + np.arange(k_slide.size),
                             2 * ms + np.arange(k_slide.size)])  # fmt: skip
    s = np.sign(rt[k_slide])
    vals = np.concatenate([np.ones(2 * ms), np.ones(k_slide.size), s * P.mu[k_slide]])
    m = 2 * ms + k_slide.size
    C = sp.csr_matrix((vals, (cols_r, cols_c)), shape=(2 * P.n_c, m))
    rows = np.concatenate([2 * k_stick, 2 * k_stick + 1, 2 * k_slide])
    A = (P.W[rows] @ C).tocsr()
    return A, C, rows, (int((status == 0).sum()), ms, int(k_slide.size))


def pgs_sm(P: Problem, r0: np.ndarray, pgs_sweeps: int = 10, krylov_iterations: int = 50,
           omega: float = 1.0, stats: list | None = None):  # fmt: skip
    """PGS-SM (Silcowitz et al. 2009) with an LSMR subspace solve (minimum-norm change)."""
    r = r0.copy()
    work = 0.0
    nnz = P.W.nnz
    while True:
        for _ in range(pgs_sweeps):
            P.sweep(r, P.forward, omega)
            work += 1.0
            yield work, r
        A, C, rows, counts = _active_set_system(P, r)
        if A.shape[1] == 0:
            continue
        b = -(P.W[rows] @ r + P.q[rows])
        work += A.nnz / nnz  # the right-hand side: the active rows of W r
        sol = lsmr(A, b, atol=1e-14, btol=1e-14, maxiter=krylov_iterations)
        d, n_it = sol[0], int(sol[2])
        work += 2.0 * n_it * A.nnz / nnz  # LSMR: one product with A and one with A^T
        trial = P.project(r + C @ d)
        before = P.residual(r)
        after = P.residual(trial)
        work += 2.0  # the two natural-map evaluations of the acceptance test
        if stats is not None:
            stats.append({"work": work, "open": counts[0], "stick": counts[1],
                          "slide": counts[2], "lsmr_it": n_it, "before": before,
                          "after": after})  # fmt: skip
        if after < before:
            r[:] = trial
        yield work, r


METHODS = {
    "nlgs": lambda P, r0: nlgs(P, r0),
    "nlgs-shuffle": lambda P, r0: nlgs(P, r0, order="shuffle"),
    "nlgs-symmetric": lambda P, r0: nlgs(P, r0, order="symmetric"),
    "nlgs-relax1.3": lambda P, r0: nlgs(P, r0, omega=1.3),
    "nlgs-relax1.5": lambda P, r0: nlgs(P, r0, omega=1.5),
    "apgd": lambda P, r0: apgd(P, r0),
    "nncg": lambda P, r0: nncg(P, r0),
    "nncg-symmetric": lambda P, r0: nncg(P, r0, symmetric=True),
    "nncg-relax1.3": lambda P, r0: nncg(P, r0, omega=1.3),
    "nncg-w": lambda P, r0: nncg(P, r0, weighted=True),
    "nncg-sweeps": lambda P, r0: nncg(P, r0, update_cost=0.0),
    "nlgs-force-order": lambda P, r0: nlgs(P, r0, order="force"),
    "nncg-force-order": lambda P, r0: nncg(P, r0, order=force_order(r0)),
    "pgs-sm": lambda P, r0: pgs_sm(P, r0),
}


# --- the Coulomb problem as a sequence of bound-constrained QPs ------------------------


def cone_generators(mu: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """(G, point) with r = G lam, lam >= 0 <=> r in the 2D cones.

    A point with mu > 0 has two generators e+- = (1, +-mu) (its cone is polyhedral in
    2D), lam+- = (r_n +- r_t / mu) / 2; a frictionless point one, (1, 0). point[j] is the
    point of variable j.
    """
    n = mu.size
    fr = mu > 0.0
    k_f = np.flatnonzero(fr)
    k_0 = np.flatnonzero(~fr)
    nf = k_f.size
    col_p = np.arange(nf)
    col_m = nf + np.arange(nf)
    col_0 = 2 * nf + np.arange(k_0.size)
    rows = np.concatenate([2 * k_f, 2 * k_f + 1, 2 * k_f, 2 * k_f + 1, 2 * k_0])
    cols = np.concatenate([col_p, col_p, col_m, col_m, col_0])
    vals = np.concatenate([np.ones(nf), mu[k_f], np.ones(nf), -mu[k_f], np.ones(k_0.size)])
    G = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * nf + k_0.size))
    return G, np.concatenate([k_f, k_f, k_0])


def _lam_of_r(r: np.ndarray, mu: np.ndarray) -> np.ndarray:
    fr = mu > 0.0
    rn, rt = r[0::2], r[1::2]
    lp = 0.5 * (rn[fr] + rt[fr] / mu[fr])
    lm = 0.5 * (rn[fr] - rt[fr] / mu[fr])
    return np.maximum(np.concatenate([lp, lm, rn[~fr]]), 0.0)


def mprgp_fp(P: Problem, r0: np.ndarray, inner_drop: float = 0.1, max_inner: int = 200,
             gamma: float = 1.0, power_iterations: int = 20):  # fmt: skip
    """Fixed point on the De Saxce shift, each shifted problem a bound-constrained QP by MPRGP.

    For s = mu |u~_t| fixed, the law is the cone complementarity problem of
    min 1/2 r.W r + (q + s e_n).r over the cones, and with the 2D cones' generators
    (cone_generators: r = G lam, lam >= 0) a convex QP with simple bounds,
    min 1/2 lam.A lam + c.lam, A = G^T W G, c = G^T (q + s e_n); bounded below on the
    hyperstatic packings' self-stress states (c.z = (bias + s).(G z)_n >= 0 there) and with
    unique velocities. It is solved, Jacobi-scaled (y = diag(A)^1/2 lam, bounds kept), by
    MPRGP (Dostal and Schoberl 2005, Comput. Optim. Appl. 30: conjugate gradients on the
    free set, expansion by projected steps of length alpha = 1.9 / ||A||, proportioning
    when the chopped gradient dominates, Gamma = gamma), until its projected gradient
    falls by inner_drop or max_inner iterations; then s is updated from the iterate's
    velocities (the fixed point of Cadoux 2009 / Acary et al. 2011) and MPRGP restarts
    from its iterate. Work: 1 per product with A (an expansion step takes two) or W.
    """
    G, _ = cone_generators(P.mu)
    A = (G.T @ P.W @ G).tocsr()
    dA = A.diagonal()
    dA = np.where(dA > 0.0, dA, 1.0)
    sc = 1.0 / np.sqrt(dA)
    As = sp.diags(sc) @ A @ sp.diags(sc)
    As = As.tocsr()
    lam_max = _largest_eigenvalue_plain(As, power_iterations)
    work = float(power_iterations)
    abar = 1.9 / lam_max
    y = _lam_of_r(r0, P.mu) / sc

    def r_of(y):
        return G @ (sc * y)

    while True:
        r = r_of(y)
        u = P.W @ r + P.q
        work += 1.0
        shift = np.zeros_like(u)
        shift[0::2] = P.mu * np.abs(u[1::2])
        c = sc * (G.T @ (P.q + shift))
        g = As @ y + c
        work += 1.0
        free = y > 0.0
        phi = np.where(free, g, 0.0)
        beta = np.where(free, 0.0, np.minimum(g, 0.0))
        gp0 = np.linalg.norm(phi + beta)
        p = phi.copy()
        for _ in range(max_inner):
            free = y > 0.0
            phi = np.where(free, g, 0.0)
            beta = np.where(free, 0.0, np.minimum(g, 0.0))
            gp = np.linalg.norm(phi + beta)
            if gp <= inner_drop * gp0 or gp == 0.0:
                break
            phit = np.where(free, np.minimum(y / abar, phi), 0.0)
            if beta @ beta <= gamma * gamma * (phit @ phi):
                Ap = As @ p
                work += 1.0
                pAp = p @ Ap
                if pAp <= 0.0:
                    p = phi.copy()
                    continue
                a_cg = (g @ p) / pAp
                pos = p > 0.0
                a_f = np.min(y[pos] / p[pos]) if pos.any() else np.inf
                if a_cg <= a_f:
                    y = y - a_cg * p
                    g = g - a_cg * Ap
                    free = y > 0.0
                    phi = np.where(free, g, 0.0)
                    p = phi - ((phi @ Ap) / pAp) * p
                else:  # expansion
                    y = y - a_f * p
                    g = g - a_f * Ap
                    free = y > 0.0
                    phi = np.where(free, g, 0.0)
                    y = np.maximum(y - abar * phi, 0.0)
                    g = As @ y + c
                    work += 1.0
                    p = np.where(y > 0.0, g, 0.0)
            else:  # proportioning
                d = beta
                Ad = As @ d
                work += 1.0
                y = y - ((g @ d) / (d @ Ad)) * d
                y = np.maximum(y, 0.0)
                g = g - ((g @ d) / (d @ Ad)) * Ad
                p = np.where(y > 0.0, g, 0.0)
            yield work, r_of(y)
        yield work, r_of(y)


def _largest_eigenvalue_plain(A: sp.spmatrix, n_it: int, seed: int = DEFAULT_SEED) -> float:
    x = np.random.default_rng(seed).normal(size=A.shape[0])
    lam = 0.0
    for _ in range(n_it):
        x /= np.linalg.norm(x)
        y = A @ x
        lam = float(x @ y)
        x = y
    return lam * 1.05  # power iteration approaches from below


METHODS["mprgp-fp"] = lambda P, r0: mprgp_fp(P, r0)


# --- a coarse (two-level) correction of the Gauss-Seidel sweeps ------------------------


def coarse_space(P: Problem, r: np.ndarray, grid: tuple[int, int] = (1, 1),
                 hats: str = "bilinear", modes: str = "iso", stick_tol: float = 1e-10):  # fmt: skip
    """(B, T, status) of the coarse correction at impulses r.

    Columns of B (2 n_c x m): smooth scalings of the current impulses,
    B[:, (a, v)] = phi_a(x_k) w_v(n_k) (r_n,k, r_t,k) on the closed points (r_n > 0; an
    open point keeps r = 0: the truncated basis of monotone multigrid, Kornhuber 1994,
    Numer. Math. 69), phi_a the hat functions (``bilinear``) or cell indicators
    (``constant``) of a grid x grid over the points' box (P.px, P.py; one cell: the
    whole sample), w_v = 1 (``iso``) or n_x^2, n_y^2, n_x n_y (``aniso``: a change of the
    stress phi_a (a n_x^2 + b n_y^2 + c n_x n_y) carried by the current force network).
    A sliding point (|r_t| = mu r_n) keeps its slip law r_t = s mu r_n under B's columns.
    T is B with the sliding points' tangential rows zeroed (the rows whose velocity the
    active-set problem sets to zero: both at a sticking point, the normal one at a sliding
    point). Empty columns are dropped. status (n_c,): 0 open, 1 stick, 2 slide.
    """
    rn, rt = r[0::2], r[1::2]
    status = point_status(r, P.mu, stick_tol)
    slide = status == 2
    k = np.flatnonzero(status > 0)
    gx, gy = grid
    if P.px is None or (gx == 1 and gy == 1):
        node = np.zeros((k.size, 1), np.int64)
        phi = np.ones((k.size, 1))
        n_nodes = 1
    else:
        x0, x1 = P.px.min(), P.px.max()
        y0, y1 = P.py.min(), P.py.max()
        fx = np.clip((P.px[k] - x0) / max(x1 - x0, 1e-300) * gx, 0.0, gx * (1 - 1e-12))
        fy = np.clip((P.py[k] - y0) / max(y1 - y0, 1e-300) * gy, 0.0, gy * (1 - 1e-12))
        ix, iy = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        if hats == "constant":
            node = (iy * gx + ix)[:, None]
            phi = np.ones((k.size, 1))
            n_nodes = gx * gy
        else:  # bilinear hats on the (gx + 1) x (gy + 1) nodes
            a, b = fx - ix, fy - iy
            node = np.stack(
                [
                    iy * (gx + 1) + ix,
                    iy * (gx + 1) + ix + 1,
                    (iy + 1) * (gx + 1) + ix,
                    (iy + 1) * (gx + 1) + ix + 1,
                ],
                axis=1,
            )
            phi = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=1)
            n_nodes = (gx + 1) * (gy + 1)  # fmt: skip
    nx, ny = P.nx[k], P.ny[k]
    if modes == "aniso":
        w = np.stack([nx * nx, ny * ny, nx * ny], axis=1)
    else:
        w = np.ones((k.size, 1))
    nv = w.shape[1]
    # entries: point k (rows 2k, 2k+1), node a, mode v
    col = (node[:, :, None] * nv + np.arange(nv)[None, None, :]).reshape(k.size, -1)
    val = (phi[:, :, None] * w[:, None, :]).reshape(k.size, -1)
    kk = np.repeat(k, col.shape[1])
    col = col.ravel()
    val = val.ravel()
    rows = np.concatenate([2 * kk, 2 * kk + 1])
    cols = np.concatenate([col, col])
    vals = np.concatenate([val * rn[kk], val * rt[kk]])
    B = sp.csc_matrix((vals, (rows, cols)), shape=(2 * P.n_c, n_nodes * nv))
    B.eliminate_zeros()
    keep = np.flatnonzero(np.diff(B.indptr) > 0)
    B = B[:, keep].tocsr()
    t_slide = np.zeros(2 * P.n_c)
    t_slide[1::2] = slide
    T = (sp.diags(1.0 - t_slide) @ B).tocsr()
    return B, T, status


def coarse_correction(P: Problem, r: np.ndarray, u: np.ndarray, B: sp.csr_matrix,
                      T: sp.csr_matrix, solve: str = "galerkin", rcond: float = 1e-10):  # fmt: skip
    """(c, W B, work) of the coarse step dr = B c on the active set of the iterate r.

    With u~ = W r + q the velocities at r, the active-set problem linearised at r asks
    u~ + W B c = 0 on the rows of T (coarse_space). ``galerkin``: T^T W B c = -T^T u~
    (the Petrov-Galerkin coarse problem; with every point sticking, T = B and c minimises
    the energy 1/2 r.W r + q.r over r + range(B): the two-level correction of
    multigrid); ``minres``: c minimises |D (u~ + W B c)| (D the rows of T), which never
    raises the linearised residual. The m x m system is solved by a truncated SVD (rcond:
    the packings' self-stress states can make it singular). work: the multiply-adds in
    the engine's body form (W B = H^T M^-1 (H B), the Gram matrix over the degrees of
    freedom, T^T u~, B c; coarse_flops) over the 2 nnz(H) of one product W x.
    """
    WB = (P.W @ B).tocsr()
    if solve == "minres":
        D = np.diff(T.indptr) > 0
        A = WB[D]
        G = (A.T @ A).toarray()
        c = np.linalg.lstsq(G, -(A.T @ u[D]), rcond=rcond)[0]
        extra = float(np.sum(np.diff(A.indptr).astype(float) ** 2))  # A^T A by rows
    else:
        G = (T.T @ WB).toarray()
        c = np.linalg.lstsq(G, -(T.T @ u), rcond=rcond)[0]
        extra = 0.0
    work = (coarse_flops(P, B, T) + extra) / (2.0 * P.H.nnz)
    return c, WB, work


def coarse_flops(P: Problem, B: sp.csr_matrix, T: sp.csr_matrix) -> float:
    """Multiply-adds of H B and H T (a point's <= 6 arms per entry), of the Gram matrix
    (H T)^T M^-1 (H B) over the degrees of freedom, of T^T u~, B c and W B c."""
    nb = np.diff((P.H @ B).tocsr().indptr).astype(float)
    nt = np.diff((P.H @ T).tocsr().indptr).astype(float)
    return float(6 * (B.nnz + T.nnz) + nb @ nt + T.nnz + B.nnz + nb.sum() + 6 * B.shape[0] // 2)


def nlgs_coarse(P: Problem, r0: np.ndarray, period: int = 10, grid: tuple[int, int] = (1, 1),
                hats: str = "bilinear", modes: str = "iso", solve: str = "galerkin",
                accept: str = "residual", omega: float = 1.0,
                stats: list | None = None):  # fmt: skip
    """NLGS sweeps with a coarse correction every ``period`` sweeps (a two-level method).

    After a sweep, at the iterate r with u~ = W r + q (work 1): the coarse space of
    scaled impulses B (coarse_space) and its step dr (coarse_correction); the trial
    proj_C(r + dr) (the cones' projection, problem.project_cone) replaces r if
    ``accept`` is ``residual`` and its natural-map residual is below r's (the trial's
    velocities u~ + W (trial - r) from W B: no further product), or always
    (``always``). The sweeps damp the local error; the coarse step the error that is
    smooth over the sample, the pressure level and its gradients, which a sweep moves
    by one contact a pass (Gauss-Seidel's (L/d)^2 sweeps). A coarse space on a domain
    decomposition of the same problems (Alart, Iceta and Dureisseix 2012, CMAME 205-208,
    59-67) did not by itself speed up NSCD; here the coarse vectors carry the current
    force network.
    """
    r = r0.copy()
    work = 0.0
    n = 0
    while True:
        P.sweep(r, P.forward, omega)
        work += 1.0
        n += 1
        if n % period == 0:
            u = P.W @ r + P.q
            work += 1.0
            B, T, status = coarse_space(P, r, grid, hats, modes)
            if B.shape[1] > 0:
                c, WB, w = coarse_correction(P, r, u, B, T, solve)
                work += w
                dr = B @ c
                trial = P.project(r + dr)
                # the trial's velocities: W B c, and W's columns where the projection acted
                cut = trial - r - dr
                hit = np.flatnonzero(cut)
                u_trial = u + WB @ c + P.W[:, hit] @ cut[hit]
                work += P.W[:, hit].nnz / P.W.nnz
                before = P.residual_at(r, u)
                after = P.residual_at(trial, u_trial)
                ok = accept == "always" or after < before
                if stats is not None:
                    stats.append({"work": work, "m": B.shape[1], "before": before,
                                  "after": after, "accepted": ok,
                                  "slide": int((status == 2).sum())})  # fmt: skip
                if ok:
                    r[:] = trial
        yield work, r


COARSE_DEFAULT = {"period": 10, "grid": (4, 4), "hats": "bilinear", "modes": "aniso",
                  "solve": "galerkin", "accept": "residual"}  # fmt: skip
METHODS["nlgs-coarse"] = lambda P, r0: nlgs_coarse(P, r0, **COARSE_DEFAULT)
METHODS["nlgs-coarse-global"] = lambda P, r0: nlgs_coarse(P, r0, period=10, grid=(1, 1))

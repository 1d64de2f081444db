"""How far a step's wall stresses are determined by the step's contact problem: the range of
the box's sigma_xx, sigma_yy and q/p over exact solutions that share one velocity field.

A packing of rigid grains with more contacts than degrees of freedom carries states of
self-stress: impulses t with H t = 0 (no body and no force-driven wall feels them). If r
solves the step's problem (cdsim.engine.solver.problem), so does every r' with
H r' = H r (the same velocities, so the same u~ = W r' + q) that keeps r's contact
statuses: zero at r's open points, on the same edge of the cone at its sliding points
(r'_t = s mu r'_n, r'_n >= 0), inside the cone at its sticking points. The box walls that
are not force-driven (the fixed bottom, the velocity-driven top in the shear) are not
degrees of freedom, so such a self-stress can move their forces, and with them sigma_yy and
q/p, without changing anything else in the step (Unger, Kertesz and Wolf 2005, PRL 94,
178001, "Force indeterminacy in the jammed state of hard disks", on the same question for
contact dynamics).

This script takes a tight solve of an exported step (NNCG over omega = 1.3 sweeps, as
scripts/lab/solve.py's reference), fixes its velocities and statuses, and finds the least
and the greatest sigma_yy and sigma_xx by linear programming (scipy's HiGHS). Keeping the
statuses makes the set smaller than the whole solution set, so the range is a lower bound
on the indeterminacy. It also places the engine's own solve of the step, and the warm
start, within that range.

    python -m scripts.lab.indeterminacy bench-results/problems/admm/*.h5 --ref-work 20000
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from cdsim.engine.solver.problem import POINT_WALL
from scripts.lab import methods as lm
from scripts.lab.export_problem import read_problem

STICK_TOL = 1e-9  # a point is sliding when |r_t| >= mu r_n (1 - STICK_TOL)


def stress_rows(p) -> tuple[np.ndarray, np.ndarray]:
    """(a_xx, a_yy) with sigma_xx = a_xx . r and sigma_yy = a_yy . r, the box walls' stresses
    of cdsim.engine.solver.problem.StepProblem.wall_q_over_p (walls 0, 1 left and right,
    2, 3 bottom and top)."""
    width, height = p.box
    w = p.kind == POINT_WALL
    fx_n = np.where(w, -p.nx / p.dt, 0.0)  # d f_x / d r_n, d f_x / d r_t
    fx_t = np.where(w, p.ny / p.dt, 0.0)
    fy_n = np.where(w, -p.ny / p.dt, 0.0)
    fy_t = np.where(w, -p.nx / p.dt, 0.0)
    sign_x = np.select([p.wall == 0, p.wall == 1], [0.5 / height, -0.5 / height], 0.0)
    sign_y = np.select([p.wall == 2, p.wall == 3], [0.5 / width, -0.5 / width], 0.0)
    a_xx = np.zeros(2 * p.n_c)
    a_yy = np.zeros(2 * p.n_c)
    a_xx[0::2], a_xx[1::2] = sign_x * fx_n, sign_x * fx_t
    a_yy[0::2], a_yy[1::2] = sign_y * fy_n, sign_y * fy_t
    return a_xx, a_yy


def solution_set(p, r: np.ndarray):
    """The impulses with r's velocities and statuses, as a linear program in reduced
    variables y, r' = T y: a sticking point with friction keeps (r_n, r_t) with
    |r_t| <= mu r_n, a frictionless one r_n, a sliding one r_n (r'_t = s mu r'_n, s the
    sign of r's r_t), an open one nothing (r' = 0). Returns (T, A_eq, b_eq, A_ub, b_ub,
    bounds, statuses) with A_eq = H T without its empty rows and b_eq = H r there (r put
    exactly on its statuses first, so that r itself is in the set)."""
    n = p.n_c
    mu = p.mu
    st = lm.point_status(r, mu, STICK_TOL)
    r = r.copy()
    k = np.flatnonzero(st == 2)
    r[2 * k + 1] = np.sign(r[2 * k + 1]) * mu[k] * r[2 * k]
    k = np.flatnonzero(st == 0)  # an open point: r = 0 (a solve may leave r_n a little below)
    r[2 * k] = r[2 * k + 1] = 0.0
    k = np.flatnonzero((st == 1) & (mu == 0.0))  # frictionless: r_t = 0
    r[2 * k + 1] = 0.0
    rows, cols, vals, lo, hi = [], [], [], [], []
    m = 0
    for k in range(n):
        if st[k] == 0:
            continue
        rows.append(2 * k), cols.append(m), lo.append(0.0), hi.append(np.inf)
        if st[k] == 2:
            vals.append(1.0)
            rows.append(2 * k + 1), cols.append(m), vals.append(np.sign(r[2 * k + 1]) * mu[k])
            m += 1
        elif mu[k] == 0.0:
            vals.append(1.0)
            m += 1
        else:
            vals.append(1.0)
            rows.append(2 * k + 1), cols.append(m + 1), vals.append(1.0)
            lo.append(-np.inf), hi.append(np.inf)
            m += 2
    T = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, m))
    HT = (sp.csr_matrix(p.H) @ T).tocsr()
    keep = np.diff(HT.indptr) > 0
    A_eq = HT[keep]
    b_eq = (sp.csr_matrix(p.H) @ r)[keep]
    # |r_t| <= mu r_n at the sticking points with friction: r_t - mu r_n <= 0, -r_t - mu r_n <= 0
    k_stick = np.flatnonzero((st == 1) & (mu > 0.0))
    A_ub = b_ub = None
    if k_stick.size:
        y_n = np.asarray(T[2 * k_stick].argmax(axis=1)).ravel()
        y_t = y_n + 1
        c = k_stick.size
        rr = np.repeat(np.arange(2 * c), 2)
        cc = np.concatenate([np.column_stack([y_n, y_t]).ravel()] * 2)
        vv = np.concatenate([np.column_stack([-mu[k_stick], np.ones(c)]).ravel(),
                             np.column_stack([-mu[k_stick], -np.ones(c)]).ravel()])  # fmt: skip
        A_ub = sp.csr_matrix((vv, (rr, cc)), shape=(2 * c, m))
        b_ub = np.zeros(2 * c)
    return T, A_eq, b_eq, A_ub, b_ub, list(zip(lo, hi)), st


def stress_range(p, r: np.ndarray) -> dict:
    """Least and greatest sigma_xx and sigma_yy (Pa) over solution_set(p, r), and q/p at
    sigma_yy's extremes (each LP's own sigma_xx); +-inf where the LP is unbounded (a
    self-stress that can grow without limit), q/p nan there. p: a StepProblem (or any
    object with its fields n_c, mu, H, kind, wall, nx, ny, dt, box)."""
    a_xx, a_yy = stress_rows(p)
    scale = float(np.max(r[0::2]))  # impulses in units of the largest, for the LP's tolerances
    r = r / scale
    T, A_eq, b_eq, A_ub, b_ub, bounds, st = solution_set(p, r)
    out = {"sxx": scale * float(a_xx @ r), "syy": scale * float(a_yy @ r), "status": st,
           "open": int((st == 0).sum()), "stick": int((st == 1).sum()),
           "slide": int((st == 2).sum()), "unknowns": T.shape[1],
           "dofs": int(p.H.shape[0])}  # fmt: skip
    for name, a in (("sxx", a_xx), ("syy", a_yy)):
        for sense, c in (("min", T.T @ a), ("max", -(T.T @ a))):
            # the simplex, then HiGHS's interior-point method where the simplex fails
            for method in ("highs-ds", "highs-ipm"):
                res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                              method=method)  # fmt: skip
                if res.status in (0, 3):  # solved, or unbounded
                    break
            if res.status == 3:  # a self-stress that grows without bound
                out[f"{name}_{sense}"] = -np.inf if sense == "min" else np.inf
                if name == "syy":
                    out[f"qp_at_syy_{sense}"] = np.nan
                continue
            if res.status != 0:
                raise RuntimeError(f"{name} {sense}: linprog status {res.status}: {res.message}")
            x = T @ res.x
            out[f"{name}_{sense}"] = scale * float(a @ x)
            if name == "syy":
                sxx = scale * float(a_xx @ x)
                syy = out[f"syy_{sense}"]
                total = syy + sxx
                out[f"qp_at_syy_{sense}"] = abs(syy - sxx) / total if total > 0 else np.nan
    return out


def referenced_problems(paths: list[str], work: float) -> Iterator[tuple]:
    """(path, problem, engine solve, lab Problem, reference impulses) of each exported
    problem, the reference the laboratory's tight solve from the warm start
    (scripts.lab.methods.tight_solve: NNCG over omega 1.3, `work` sweep-equivalents)."""
    for path in paths:
        p, engine, _ = read_problem(path)
        P = lm.Problem(p)
        yield path, p, engine, P, lm.tight_solve(P, p.r0, work)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--ref-work", type=float, default=20000)
    a = ap.parse_args()
    print(
        "| problem | points | open / stick / slide | unknowns / dofs "
        "| open points' u~_n, 10-90 % (m/s) | reference residual | sigma_xx range / p "
        "| sigma_yy range / p | q/p: reference [min, max] | engine | warm start |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path, p, engine, P, r_ref in referenced_problems(a.problems, a.ref_work):
        out = stress_range(p, r_ref)
        pr = 0.5 * (out["sxx"] + out["syy"])
        qp_ref = p.wall_q_over_p(r_ref)
        un = (P.W @ r_ref + P.q)[0::2][out["status"] == 0]
        u10, u90 = np.quantile(un, [0.1, 0.9]) if un.size else (np.nan, np.nan)
        print(f"| {Path(path).stem} | {p.n_c} | {out['open']} / {out['stick']} / {out['slide']} "
              f"| {out['unknowns']} / {out['dofs']} | {u10:.2g}-{u90:.2g} "
              f"| {P.residual(r_ref):.1e} | {(out['sxx_max'] - out['sxx_min']) / pr:.2e} "
              f"| {(out['syy_max'] - out['syy_min']) / pr:.3f} | {qp_ref:.4f} "
              f"[{out['qp_at_syy_min']:.4f}, {out['qp_at_syy_max']:.4f}] "
              f"| {p.wall_q_over_p(engine['r']):.4f} | {p.wall_q_over_p(p.r0):.4f} |")  # fmt: skip


if __name__ == "__main__":
    main()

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
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from cdsim.engine.solver.problem import POINT_WALL
from scripts.lab import methods as lm
from scripts.lab.export_problem import read_problem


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


def statuses(r: np.ndarray, mu: np.ndarray, slide_tol: float = 1e-9) -> np.ndarray:
    """Per point 0 open (r = 0), 1 stick (inside the cone), 2 slide (on its edge)."""
    rn, rt = r[0::2], r[1::2]
    closed = rn > 0.0
    slide = closed & (mu > 0.0) & (np.abs(rt) >= mu * rn * (1.0 - slide_tol))
    return np.where(closed, np.where(slide, 2, 1), 0).astype(np.int8)


def solution_set(p, r: np.ndarray):
    """(A_eq, b_eq, A_ub, b_ub, bounds) of the impulses with r's velocities and statuses."""
    n = p.n_c
    mu = p.mu
    st = statuses(r, mu)
    r = r.copy()  # exactly on its statuses, so that r itself is in the set
    k = np.flatnonzero(st == 2)
    r[2 * k + 1] = np.sign(r[2 * k + 1]) * mu[k] * r[2 * k]
    H = sp.csr_matrix(p.H)
    eq_rows, ub_rows = [H], []
    b_eq = [H @ r]
    k_slide = np.flatnonzero(st == 2)
    if k_slide.size:
        s = np.sign(r[2 * k_slide + 1])
        rows = np.repeat(np.arange(k_slide.size), 2)
        cols = np.column_stack([2 * k_slide, 2 * k_slide + 1]).ravel()
        vals = np.column_stack([-s * mu[k_slide], np.ones(k_slide.size)]).ravel()
        eq_rows.append(sp.csr_matrix((vals, (rows, cols)), shape=(k_slide.size, 2 * n)))
        b_eq.append(np.zeros(k_slide.size))
    k_free = np.flatnonzero((st == 1) & (mu == 0.0))  # frictionless: r_t = 0
    k_stick = np.flatnonzero((st == 1) & (mu > 0.0))
    if k_stick.size:
        m = k_stick.size
        rows = np.repeat(np.arange(2 * m), 2)
        cols = np.concatenate([np.column_stack([2 * k_stick, 2 * k_stick + 1]).ravel()] * 2)
        vals = np.concatenate([np.column_stack([-mu[k_stick], np.ones(m)]).ravel(),
                               np.column_stack([-mu[k_stick], -np.ones(m)]).ravel()])  # fmt: skip
        ub_rows.append(sp.csr_matrix((vals, (rows, cols)), shape=(2 * m, 2 * n)))
    lo = np.zeros(2 * n)
    hi = np.full(2 * n, np.inf)
    lo[1::2] = -np.inf
    open_ = np.flatnonzero(st == 0)
    hi[2 * open_] = 0.0
    lo[2 * open_ + 1] = hi[2 * open_ + 1] = 0.0
    lo[2 * k_free + 1] = hi[2 * k_free + 1] = 0.0
    A_ub = sp.vstack(ub_rows).tocsr() if ub_rows else None
    b_ub = np.zeros(A_ub.shape[0]) if ub_rows else None
    return sp.vstack(eq_rows).tocsr(), np.concatenate(b_eq), A_ub, b_ub, list(zip(lo, hi)), st


def stress_range(p, r: np.ndarray) -> dict:
    """Least and greatest sigma_xx and sigma_yy (Pa) over solution_set(p, r), and q/p at
    sigma_yy's extremes (each LP's own sigma_xx); +-inf where the LP is unbounded (a
    self-stress that can grow without limit), q/p nan there. p: a StepProblem (or any
    object with its fields n_c, mu, H, kind, wall, nx, ny, dt, box)."""
    a_xx, a_yy = stress_rows(p)
    scale = float(np.max(r[0::2]))  # impulses in units of the largest, for the LP's tolerances
    r = r / scale
    A_eq, b_eq, A_ub, b_ub, bounds, st = solution_set(p, r)
    out = {"sxx": scale * float(a_xx @ r), "syy": scale * float(a_yy @ r),
           "open": int((st == 0).sum()), "stick": int((st == 1).sum()),
           "slide": int((st == 2).sum()),
           "unknowns": int(2 * ((st == 1) & (p.mu > 0)).sum() + ((st == 1) & (p.mu == 0)).sum()
                           + (st == 2).sum()), "dofs": int(p.H.shape[0])}  # fmt: skip
    for name, a in (("sxx", a_xx), ("syy", a_yy)):
        for sense, c in (("min", a), ("max", -a)):
            for method in ("highs-ds", "highs-ipm"):  # the simplex first, HiGHS's IPM
                res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                              method=method)  # fmt: skip  # if it stalls on the scaling
                if res.status in (0, 3):  # solved, or unbounded
                    break
            if res.status == 3:  # a self-stress that grows without bound
                out[f"{name}_{sense}"] = -np.inf if sense == "min" else np.inf
                if name == "syy":
                    out[f"qp_at_syy_{sense}"] = np.nan
                continue
            if res.status != 0:
                raise RuntimeError(f"{name} {sense}: linprog status {res.status}: {res.message}")
            out[f"{name}_{sense}"] = scale * float(a @ res.x)
            if name == "syy":
                sxx = scale * float(a_xx @ res.x)
                syy = out[f"syy_{sense}"]
                total = syy + sxx
                out[f"qp_at_syy_{sense}"] = abs(syy - sxx) / total if total > 0 else np.nan
    return out


def reference(P: lm.Problem, r0: np.ndarray, work: float) -> np.ndarray:
    """NNCG over omega = 1.3 sweeps for `work` sweep-equivalents from r0."""
    gen = lm.nncg(P, r0, omega=1.3)
    w, r = 0.0, r0
    while w < work:
        w, r = next(gen)
    return r.copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--ref-work", type=float, default=20000)
    a = ap.parse_args()
    print(
        "| problem | points | open / stick / slide | unknowns / dofs | reference residual "
        "| sigma_xx range / p | sigma_yy range / p | q/p: reference [min, max] | engine "
        "| warm start |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in a.problems:
        p, engine, _ = read_problem(path)
        P = lm.Problem(p)
        r_ref = reference(P, p.r0, a.ref_work)
        out = stress_range(p, r_ref)
        pr = 0.5 * (out["sxx"] + out["syy"])
        qp_ref = p.wall_q_over_p(r_ref)
        print(f"| {Path(path).stem} | {p.n_c} | {out['open']} / {out['stick']} / {out['slide']} "
              f"| {out['unknowns']} / {out['dofs']} "
              f"| {P.residual(r_ref):.1e} | {(out['sxx_max'] - out['sxx_min']) / pr:.2e} "
              f"| {(out['syy_max'] - out['syy_min']) / pr:.3f} | {qp_ref:.4f} "
              f"[{out['qp_at_syy_min']:.4f}, {out['qp_at_syy_max']:.4f}] "
              f"| {p.wall_q_over_p(engine['r']):.4f} | {p.wall_q_over_p(p.r0):.4f} |")  # fmt: skip


if __name__ == "__main__":
    main()

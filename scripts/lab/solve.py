"""The solver laboratory: methods on exported step problems, residual against work.

Each method of scripts/lab/methods.py starts from the problem's warm start (cdsim's) and
runs until its natural-map residual (cdsim.engine.solver.problem.natural_map_residual)
is below --floor or its work reaches --max-work sweep-equivalents (lab_methods' accounting:
an NLGS sweep = 1, a product W x = 1). The residual is measured on a schedule (every
iteration up to work 50, then every 1 % of the work done), outside the timed work.
Against a tight solve of the same problem (the lower natural-map residual of plain NLGS
and of NNCG over omega = 1.3 sweeps, each --ref-sweeps of work from the warm start) the
table gives, where a method stopped: the error of the step's wall forces
(|F - F_ref| / |F_ref| over the box walls' components) and of the walls' q/p: the
impulses of a hyperstatic packing are not unique, and these are what a step's outcome
is read from.

    python -m scripts.lab.solve bench-results/problems/p400-r24.h5 --max-work 20000
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from scripts.lab import methods as lm
from scripts.lab.export_problem import read_problem

TARGETS = (1e-5, 1e-6)


def run_method(P: lm.Problem, gen, max_work: float, floor: float) -> dict:
    """History (work, residual, seconds) of a method generator, and its last iterate."""
    hist = [(0.0, P.residual(P_r0(P)), 0.0)]
    elapsed = 0.0
    next_check = 0.0
    r = None
    work = 0.0
    while work < max_work:
        t0 = time.perf_counter()
        work, r = next(gen)
        elapsed += time.perf_counter() - t0
        if work >= next_check or work >= max_work:
            res = P.residual(r)
            hist.append((work, res, elapsed))
            if res < floor or not np.isfinite(res):
                break
            next_check = work + (1.0 if work < 50 else 0.01 * work)
    return {"history": np.array(hist), "r": None if r is None else r.copy()}


def P_r0(P: lm.Problem) -> np.ndarray:
    return P.r0


def first_below(hist: np.ndarray, target: float) -> tuple[float, float]:
    """(work, seconds) where the residual first falls below target (nan if never)."""
    k = np.flatnonzero(hist[:, 1] < target)
    if k.size == 0:
        return float("nan"), float("nan")
    return float(hist[k[0], 0]), float(hist[k[0], 2])


def force_errors(p, r: np.ndarray, r_ref: np.ndarray) -> tuple[float, float]:
    """(|F - F_ref| / |F_ref|, q/p - q/p_ref) of the box walls at r against r_ref."""
    f, f_ref = p.wall_forces(r), p.wall_forces(r_ref)
    ef = float(np.linalg.norm(f - f_ref) / np.linalg.norm(f_ref))
    if p.n_walls != 4:
        return ef, float("nan")
    return ef, p.wall_q_over_p(r) - p.wall_q_over_p(r_ref)


def lab(path: str, methods: list[str], max_work: float, floor: float, ref_sweeps: int,
        quiet: bool = False, zero_start: bool = False) -> tuple[list[dict], dict]:  # fmt: skip
    """Run the methods on one problem file; returns (rows, context). zero_start: every
    method (and the reference) from r = 0 instead of the warm start."""
    p, engine, info = read_problem(path)
    if zero_start:
        p.r0 = np.zeros_like(p.r0)
    P = lm.Problem(p)
    P.r0 = p.r0
    t0 = time.perf_counter()
    sweeps, quad = lm.nlgs_engine_count(P, p.r0, p.tolerance, p.max_iterations)
    t_count = time.perf_counter() - t0
    # the tight reference: the lower residual of ref_sweeps NLGS sweeps and of as much
    # work of NNCG over omega = 1.3 sweeps (which converges further on these problems)
    t0 = time.perf_counter()
    r_ref = p.r0.copy()
    for _ in range(ref_sweeps):
        P.sweep(r_ref)
    t_ref = time.perf_counter() - t0
    res_nlgs = P.residual(r_ref)
    r_cg = lm.tight_solve(P, p.r0, ref_sweeps)
    res_cg = P.residual(r_cg)
    ref_method = "nlgs"
    if res_cg < res_nlgs:
        r_ref, ref_method = r_cg, "nncg-relax1.3"
    res_ref = min(res_nlgs, res_cg)
    ef, eqp = force_errors(p, engine["r"], r_ref)
    ctx = {"file": path, "engine_force_error": ef, "engine_qp_error": eqp, "n_c": p.n_c,
           "info": info, "engine_sweeps": engine["iterations"],
           "lab_sweeps": sweeps, "lab_quad": quad, "ref_sweeps": ref_sweeps,
           "ref_residual": res_ref, "ref_seconds": t_ref, "ref_method": ref_method,
           "ref_nlgs_residual": res_nlgs, "ref_nncg_residual": res_cg, "count_seconds": t_count,
           "r0_residual": P.residual(p.r0), "engine_residual": P.residual(engine["r"]),
           "ref_q_over_p": p.wall_q_over_p(r_ref)}  # fmt: skip
    if not quiet:
        print(f"{path}: {p.n_c} points; engine {engine['iterations']} sweeps to quad "
              f"{engine['residual']:.3g} (natural map {ctx['engine_residual']:.3g}); lab NLGS "
              f"{sweeps} sweeps to quad {quad:.3g}; warm start natural map "
              f"{ctx['r0_residual']:.3g}; reference: NLGS {ref_sweeps} sweeps {res_nlgs:.3g}, "
              f"NNCG(1.3) {res_cg:.3g}; engine's solve against it: wall forces {ef:.2e}, "
              f"q/p {eqp:+.4f}")  # fmt: skip
    rows = []
    for name in methods:
        out = run_method(P, lm.METHODS[name](P, p.r0), max_work, floor)
        h = out["history"]
        row = {"method": name, "history": h}
        for tgt in TARGETS:
            row[f"work_{tgt:g}"], row[f"seconds_{tgt:g}"] = first_below(h, tgt)
        k = int(np.argmin(h[:, 1]))
        row["best_residual"], row["best_work"] = float(h[k, 1]), float(h[k, 0])
        row["end_work"], row["end_seconds"] = float(h[-1, 0]), float(h[-1, 2])
        row["ms_per_work"] = 1e3 * h[-1, 2] / h[-1, 0] if h[-1, 0] > 0 else float("nan")
        # errors where 1e-5 is first reached (else at the end)
        row["force_error"], row["qp_error"] = force_errors(p, out["r"], r_ref)
        rows.append(row)
        if not quiet:
            print(f"  {name:16s} 1e-5 at {row['work_1e-05']:8.0f}  1e-6 at "
                  f"{row['work_1e-06']:8.0f}  best {row['best_residual']:.2e} at "
                  f"{row['best_work']:.0f}  {row['ms_per_work']:.3f} ms/work  F err "
                  f"{row['force_error']:.1e}  q/p err {row['qp_error']:+.1e}")  # fmt: skip
    return rows, ctx


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--methods", nargs="+", default=list(lm.METHODS))
    ap.add_argument("--max-work", type=float, default=20000)
    ap.add_argument("--floor", type=float, default=1e-7)
    ap.add_argument("--ref-sweeps", type=int, default=40000)
    ap.add_argument("--zero-start", action="store_true", help="start from r = 0")
    a = ap.parse_args()
    for path in a.problems:
        lab(path, a.methods, a.max_work, a.floor, a.ref_sweeps, zero_start=a.zero_start)


if __name__ == "__main__":
    main()

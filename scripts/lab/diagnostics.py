"""Diagnostics of an exported step problem behind BENCHMARKS.md's "Solver convergence profiles".

python -m scripts.lab.diagnostics trace PROBLEM.h5 --sweeps 40000
    plain NLGS from the warm start: natural-map residual and the walls' q/p at
    1, 10, 100, 300, 1000, 2000, 3000, 5000, 8000, 12000, 20000, 30000, 40000 sweeps
python -m scripts.lab.diagnostics velocity PROBLEM.h5 --sweeps 2000 --ref-work 20000
    the body velocities' error of NLGS after --sweeps against NNCG over omega = 1.3
    sweeps after --ref-work (v - v_ref = M^-1 H (r - r_ref))
python -m scripts.lab.diagnostics active-set PROBLEM.h5 --sweeps 200
    PGS-SM's linear problem on the active set of the NLGS iterate after --sweeps: its
    size and rank (dense SVD: small problems only), LSMR's relative residual after 50,
    200 and 1000 iterations, and the natural map before and after the projected step
python -m scripts.lab.diagnostics coarse PROBLEM.h5 --marks 100 1000 2000 10000
    the coarse step of scripts.lab.methods.nlgs_coarse at NLGS iterates after --marks sweeps,
    against the tight reference of scripts/lab/coarse.py: how many points' statuses
    (open, stick, slide) differ from the reference's; the coarse coefficients and the
    wall-force error after the step (and 10 sweeps) with the right-hand side from the
    iterate's own active set, from the reference's active set, and the exact linear one
    T^T W (r - r_ref) (an oracle: it needs the reference); the own right-hand side split
    into that linear part and T^T u~_ref (what the points whose status is still wrong
    add); then, at the last mark, the natural-map residual and the wall-force error after
    a uniform scaling r (1 + c) and 20 sweeps, for a few c; and how many of
    nlgs_coarse's steps (4 x 4 anisotropic, and global) are kept within a work of 1000
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.sparse.linalg import lsmr

from scripts.lab import methods as lm
from scripts.lab.export_problem import read_problem

MARKS = (1, 10, 100, 300, 1000, 2000, 3000, 5000, 8000, 12000, 20000, 30000, 40000)


def trace(p, P: lm.Problem, sweeps: int) -> None:
    r = p.r0.copy()
    n = 0
    for m in (k for k in MARKS if k <= sweeps):
        while n < m:
            P.sweep(r)
            n += 1
        print(
            f"{n:6d} sweeps: natural map {P.residual(r):.3e}, walls' q/p {p.wall_q_over_p(r):.5f}"
        )


def velocity(p, P: lm.Problem, sweeps: int, ref_work: float) -> None:
    ref = lm.tight_solve(P, p.r0, ref_work)
    r = p.r0.copy()
    for _ in range(sweeps):
        P.sweep(r)
    nb = p.H.shape[0] // 3
    dv = p.inv_mass * (p.H @ (r - ref))
    speed = np.hypot(dv[0 : 3 * nb : 3], dv[1 : 3 * nb : 3])
    print(f"reference (NNCG(1.3), work {ref_work:.0f}): natural map {P.residual(ref):.3e}; NLGS "
          f"after {sweeps}: {P.residual(r):.3e}")  # fmt: skip
    print(f"body velocity error: rms {np.sqrt(np.mean(speed**2)):.3e} m/s, max {speed.max():.3e}"
          f" m/s; force-driven walls' velocity error {dv[3 * nb :]} m/s")  # fmt: skip


def active_set(p, P: lm.Problem, sweeps: int) -> None:
    r = p.r0.copy()
    for _ in range(sweeps):
        P.sweep(r)
    A, C, rows, counts = lm._active_set_system(P, r)
    b = -(P.W[rows] @ r + P.q[rows])
    print(f"after {sweeps} sweeps: natural map {P.residual(r):.3e}; open {counts[0]}, stick "
          f"{counts[1]}, slide {counts[2]}; system {A.shape[0]} x {A.shape[1]}")  # fmt: skip
    if A.shape[0] <= 4000:
        s = np.linalg.svd(A.toarray(), compute_uv=False)
        print(f"rank {(s > s[0] * 1e-12).sum()} (singular values above 1e-12 of the largest)")
    for it in (50, 200, 1000):
        d = lsmr(A, b, atol=1e-14, btol=1e-14, maxiter=it)[0]
        trial = P.project(r + C @ d)
        print(f"LSMR {it:4d} iterations: relative residual "
              f"{np.linalg.norm(A @ d - b) / np.linalg.norm(b):.3f}; natural map of the "
              f"projected step {P.residual(trial):.3e}")  # fmt: skip


def stop_rule(p, P: lm.Problem, target: float, max_sweeps: int = 20000) -> None:
    """Sweeps and quad norm where each method first reaches target (natural map)."""
    out = []
    for name in ("nlgs", "nncg"):
        x = p.r0.copy()
        prev = None
        found = None
        for it in range(1, max_sweeps + 1):
            before = x.copy()
            quad = P.sweep(x)
            if name == "nncg":
                g = before - x
                if prev is not None:
                    beta = (g @ g) / (prev[0] @ prev[0]) if prev[0] @ prev[0] > 0 else 0.0
                    if beta > 1.0:
                        pdir = np.zeros_like(x)
                    else:
                        x += beta * prev[1]
                        pdir = beta * prev[1] - g
                else:
                    pdir = -g
                prev = (g, pdir)
            if P.residual(x) < target:
                found = (it, quad)
                break
        out.append(f"{name} {found[0] if found else '-'} sweeps, quad {found[1]:.2e}"
                   if found else f"{name} not within {max_sweeps}")  # fmt: skip
    print("; ".join(out))


def coarse(path: str, p, P: lm.Problem, marks: list[int], ref_sweeps: int, cache: str) -> None:
    import scipy.sparse as sp

    from scripts.lab.coarse import reference

    r_ref = reference(path, P, p, ref_sweeps, Path(cache))
    f_ref = p.wall_forces(r_ref)

    def werr(x):
        return np.linalg.norm(p.wall_forces(x) - f_ref) / np.linalg.norm(f_ref)

    st_ref = lm.coarse_space(P, r_ref)[2]
    u_ref = P.W @ r_ref + P.q
    print(f"reference: natural map {P.residual(r_ref):.2e}; open / stick / slide "
          f"{np.bincount(st_ref, minlength=3).tolist()}")  # fmt: skip
    r = p.r0.copy()
    n = 0
    for m in marks:
        while n < m:
            P.sweep(r)
            n += 1
        u = P.W @ r + P.q
        st = lm.coarse_space(P, r)[2]
        print(f"{n} sweeps: natural map {P.residual(r):.2e}, wall-force error {werr(r):.3f}, "
              f"statuses differing from the reference's {(st != st_ref).sum()}")  # fmt: skip
        for grid, modes in (((1, 1), "iso"), ((4, 4), "aniso")):
            B, T, _ = lm.coarse_space(P, r, grid, modes=modes)
            keep = np.zeros(2 * P.n_c)
            keep[0::2] = st_ref > 0
            keep[1::2] = st_ref == 1
            T_ref = (sp.diags(keep) @ B).tocsr()
            WB = P.W @ B
            cases = (
                ("own active set", T, T.T @ u),
                ("reference's active set", T_ref, T_ref.T @ u),
                ("oracle T^T W (r - r_ref)", T, T.T @ (P.W @ (r - r_ref))),
            )
            line = []
            for name, TT, rhs in cases:
                c = np.linalg.lstsq((TT.T @ WB).toarray(), -rhs, rcond=1e-10)[0]
                x = P.project(r + B @ c)
                e0 = werr(x)
                for _ in range(10):
                    P.sweep(x)
                line.append(f"{name}: c in [{c.min():+.4f}, {c.max():+.4f}], wall-force error "
                            f"{e0:.3f} ({werr(x):.3f} after 10 sweeps)")  # fmt: skip
            lin, nonlin = T.T @ (P.W @ (r - r_ref)), T.T @ u_ref
            print(f"  {grid[0]}x{grid[1]} {modes} ({B.shape[1]} vectors): " + "; ".join(line))
            print(f"    own right-hand side: |T^T W (r - r_ref)| {np.linalg.norm(lin):.2e}, "
                  f"|T^T u~_ref| {np.linalg.norm(nonlin):.2e}")  # fmt: skip
    for c in (-0.06, -0.04, -0.02, 0.0, 0.02):
        x = P.project(r * (1.0 + c))
        res0, e0 = P.residual(x), werr(x)
        for _ in range(20):
            P.sweep(x)
        print(f"  r (1 {c:+.2f}): natural map {res0:.2e} -> {P.residual(x):.2e} after 20 sweeps;"
              f" wall-force error {e0:.3f} -> {werr(x):.3f}")  # fmt: skip
    for name, kw in (("4x4 aniso", lm.COARSE_DEFAULT), ("global", {"grid": (1, 1)})):
        stats = []
        gen = lm.nlgs_coarse(P, p.r0, stats=stats, **kw)
        work = 0.0
        while work < 1000.0:
            work, _ = next(gen)
        kept = sum(s["accepted"] for s in stats)
        print(f"  nlgs_coarse ({name}) to work {work:.0f}: {kept} of {len(stats)} coarse steps "
              f"kept; {10 * len(stats)} sweeps, {(work - 10 * len(stats)) / len(stats):.1f} "
              f"of work a coarse step")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=("trace", "velocity", "active-set", "stop-rule", "coarse"))
    ap.add_argument("problem", nargs="+")
    ap.add_argument("--target", type=float, default=3.5e-5)
    ap.add_argument("--sweeps", type=int, default=2000)
    ap.add_argument("--ref-work", type=float, default=20000)
    ap.add_argument("--marks", nargs="+", type=int, default=[100, 1000, 2000, 10000])
    ap.add_argument("--ref-sweeps", type=int, default=40000)
    ap.add_argument("--ref-cache", default="bench-results/coarse-ref")
    a = ap.parse_args()
    if a.what == "stop-rule":
        for path in a.problem:
            p, _, _ = read_problem(path)
            print(f"{Path(path).stem}: ", end="")
            stop_rule(p, lm.Problem(p), a.target)
        return
    p, _, _ = read_problem(a.problem[0])
    P = lm.Problem(p)
    if a.what == "coarse":
        coarse(a.problem[0], p, P, a.marks, a.ref_sweeps, a.ref_cache)
    elif a.what == "trace":
        trace(p, P, a.sweeps)
    elif a.what == "velocity":
        velocity(p, P, a.sweeps, a.ref_work)
    else:
        active_set(p, P, a.sweeps)


if __name__ == "__main__":
    main()

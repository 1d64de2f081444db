"""The coarse correction against NLGS, over-relaxed NLGS and NNCG on exported shear steps.

For each exported problem (scripts/lab/export_problem.py) every method starts from cdsim's
warm start and runs to --max-work sweep-equivalents (scripts/lab/methods.py's accounting).
At the work marks (--marks) the table gives the natural-map residual, the error of the
step's wall forces (|F - F_ref| / |F_ref| over the box walls' components) and of the
walls' q/p against a tight reference (scripts/lab/solve.py's: the lower residual of
--ref-sweeps NLGS sweeps and as much work of NNCG over omega = 1.3 sweeps; cached in
--ref-cache), and the work each method needs to bring the wall-force error down to what
plain NLGS has after 2000 sweeps (the configs' cap) and to half the warm start's
wall-force error, checked every iteration up to work 50 and then every 1 % of the work
done. Medians over the problems of a sample.

A method is a name of scripts.lab.methods.METHODS or ``nlgs-coarse:KEY=VALUE,...`` with the
keywords of scripts.lab.methods.nlgs_coarse (``grid=4`` for a 4 x 4 grid, ``modes=aniso``,
``solve=minres``, ``accept=always``, ``every=25``, ``omega=1.5``).

    python -m scripts.lab.coarse bench-results/problems/coarse/*.h5 --methods nlgs \\
        nlgs-relax1.5 nncg nlgs-coarse nlgs-coarse:accept=always
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from scripts.lab import methods as lm
from scripts.lab.export_problem import read_problem
from scripts.lab.solve import force_errors

CAP = 2000  # the configs' max_iterations: NLGS's error there is the target


def make_method(spec: str):
    """A generator factory (P, r0) of a method spec (module docstring)."""
    name, _, kw = spec.partition(":")
    if not kw:
        return lm.METHODS[name]
    if name != "nlgs-coarse":
        raise ValueError(f"{spec}: keywords are for nlgs-coarse only")
    args = {}
    for item in kw.split(","):
        key, _, val = item.partition("=")
        if key == "grid":
            args[key] = (int(val), int(val))
        elif key == "every":  # sweeps between two coarse steps
            args["period"] = int(val)
        elif key == "omega":
            args[key] = float(val)
        elif key in ("modes", "solve", "accept", "hats"):
            args[key] = val
        else:
            raise ValueError(f"{spec}: unknown keyword {key!r}")
    base = dict(lm.COARSE_DEFAULT, **args)
    return lambda P, r0: lm.nlgs_coarse(P, r0, **base)


def reference(path: str, P: lm.Problem, p, ref_sweeps: int, cache: Path) -> np.ndarray:
    """The tight solve of scripts.lab.solve.lab (cached per problem and ref_sweeps)."""
    f = cache / f"{Path(path).stem}-ref{ref_sweeps}.npy"
    if f.exists():
        return np.load(f)
    r = p.r0.copy()
    for _ in range(ref_sweeps):
        P.sweep(r)
    x = lm.tight_solve(P, p.r0, ref_sweeps)
    if P.residual(x) < P.residual(r):
        r = x
    cache.mkdir(parents=True, exist_ok=True)
    np.save(f, r)
    return r


def trace(P: lm.Problem, p, gen, r_ref: np.ndarray, marks: list[float], max_work: float):
    """(values at the marks, history (work, wall-force error)) of one method."""
    at = {}
    hist = []
    work, next_check = 0.0, 0.0
    todo = sorted(marks)
    while work < max_work:
        work, r = next(gen)
        while todo and work >= todo[0]:
            ef, eq = force_errors(p, r, r_ref)
            at[todo.pop(0)] = (P.residual(r), ef, eq)
        if work >= next_check:
            hist.append((work, force_errors(p, r, r_ref)[0]))
            next_check = work + (1.0 if work < 50 else 0.01 * work)
    return at, np.array(hist)


def bench(paths: list[str], methods: list[str], marks: list[float], max_work: float,
          ref_sweeps: int, cache: Path) -> pd.DataFrame:  # fmt: skip
    rows = []
    for path in paths:
        p, _, info = read_problem(path)
        P = lm.Problem(p)
        r_ref = reference(path, P, p, ref_sweeps, cache)
        shape = "S1" if "pentagon" in str(info.get("config", "")) else "S2"
        base = None
        for spec in methods:
            at, hist = trace(P, p, make_method(spec)(P, p.r0), r_ref, marks + [CAP], max_work)
            if base is None:  # the first method (nlgs) sets the target
                base = at[CAP][1]
            half = 0.5 * force_errors(p, p.r0, r_ref)[0]
            k = np.flatnonzero(hist[:, 1] <= base * (1 + 1e-12))
            h = np.flatnonzero(hist[:, 1] <= half)
            row = {"problem": Path(path).stem, "sample": f"{shape} {p.n_c} points",
                   "shape": shape, "method": spec, "target": base, "warm_error": 2 * half,
                   "work_to_target": float(hist[k[0], 0]) if k.size else math.nan,
                   "work_to_half": float(hist[h[0], 0]) if h.size else math.nan,
                   "ref_residual": P.residual(r_ref)}  # fmt: skip
            for m in marks:
                row[f"res_{m:g}"], row[f"force_{m:g}"], row[f"qp_{m:g}"] = at[m]
            rows.append(row)
            print(f"{row['problem']} {spec:40s} warm start {200 * half:.1f} %, to NLGS-2000's "
                  f"{100 * base:.1f} %: {row['work_to_target']:6.0f}, to half the warm start's: "
                  f"{row['work_to_half']:6.0f}  " + "  ".join(
                      f"{at[m][0]:.1e}/{100 * at[m][1]:.1f}%/{at[m][2]:+.4f}" for m in marks),
                  flush=True)  # fmt: skip
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame, marks: list[float]) -> str:
    head = [
        "shape",
        "method",
        "steps",
        "median work to NLGS-2000's wall-force error (ratio)",
        "steps halving the warm start's wall-force error (median work)",
    ]
    for m in marks:
        head.append(f"at work {m:g}: residual / wall force / q/p error")
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    first = df["method"].iloc[0]
    base = df[df["method"] == first].set_index("problem")["work_to_target"]
    df = df.assign(ratio=df["work_to_target"] / df["problem"].map(base))
    for (shape, meth), g in df.groupby(["shape", "method"], sort=False):
        reach = g["work_to_target"].notna().sum()
        w = g["work_to_target"].median() if reach == len(g) else math.nan
        cell = [shape, meth, f"{len(g)}",
                f"{w:.0f} ({g['ratio'].median():.2f})" if np.isfinite(w) else
                f"- ({reach} of {len(g)})"]  # fmt: skip
        halved = g["work_to_half"].notna()
        cell.append(f"{int(halved.sum())} ({g.loc[halved, 'work_to_half'].median():.0f})"
                    if halved.any() else "0")  # fmt: skip
        for m in marks:
            cell.append(f"{g[f'res_{m:g}'].median():.1e} / {100 * g[f'force_{m:g}'].median():.1f} "
                        f"% / {g[f'qp_{m:g}'].abs().median():.4f}")  # fmt: skip
        out.append("| " + " | ".join(cell) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--methods", nargs="+",
                    default=["nlgs", "nlgs-relax1.5", "nncg", "nlgs-coarse"])  # fmt: skip
    ap.add_argument("--marks", nargs="+", type=float, default=[50, 200, 1000, 4000])
    ap.add_argument("--max-work", type=float, default=4000)
    ap.add_argument("--ref-sweeps", type=int, default=40000)
    ap.add_argument("--ref-cache", default="bench-results/coarse-ref")
    ap.add_argument("--out", default="bench-results/bench-coarse.csv")
    a = ap.parse_args()
    if a.methods[0] != "nlgs":
        ap.error("--methods: the first method must be nlgs (it sets the target)")
    df = bench(a.problems, a.methods, a.marks, a.max_work, a.ref_sweeps, Path(a.ref_cache))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(a.out, index=False)
    print(markdown(df, a.marks))


if __name__ == "__main__":
    main()

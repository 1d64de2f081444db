"""Why twins scatter: the scatter of perturbed twins of one packing, per engine setting.

Reads the sweep directories of configs/sweeps/scatter-*.yaml (twins of one compacted packing,
every grain moved by 1e-6 d, seeds 1-8 or more, one engine choice switched per setting), after
`cdsim sweep ... --analyze --eq-from 0.2` (the members' curves, ``members/<id>.curves.csv``;
computed from the run file when absent). ``DIR+DIR2`` pools the members of sweeps of the same
start, by their setting. Per setting:

- n twins; mean +- SE (sd) over the twins of the residual state (the mean over the biaxial
  records with eq >= --eq-from) of q/p from the internal stress (contacts, the column
  ``q_over_p``: what the study and the front report), q/p from the walls, a, a_n, a_t;
- within one run, over its residual records (every 100 steps): the record-to-record sd of
  the internal q/p and its lag-1 autocorrelation rho, averaged over the twins; and
  ``var_window``: the variance of a run's residual mean that these fluctuations alone give,
  sd^2 / N (1 + rho) / (1 - rho) over its N records (an AR(1) estimate), as a share of the
  twins' variance (about 1: the twins differ by the window's sampling of the same
  fluctuations, no lasting difference between them);
- the deepest penetration of the residual records over the mean radius <R> (median over
  the twins: the run files' ``max_penetration``);
- CPU s per twin (the median of the members' process CPU: a member that compiled the
  kernels costs 60-80 s more), the share of steps stopped at the iteration cap, and
  the cost of an ensemble result, CPU x var(q/p);
- the ratio of the twins' variance of q/p to the first setting's, with the factor of one
  standard error of its logarithm, sqrt(2/(n1 - 1) + 2/(n2 - 1)) (normal twins).

``noise`` mode reruns one member from one of its residual records for --steps steps with a
record every step (no perturbation) and prints the step-to-step sd and autocorrelation of
the internal and wall q/p: white step-to-step noise is in the measure (one step's impulses),
correlated fluctuations are in the packing.

``--against A:B`` (sweep names, repeatable) prints A's means minus B's per measure, with the
standard errors added in quadrature and the difference in standard errors; when B has one
twin, its standard error is taken from A's scatter (A's sd over sqrt(1)).

    python -m scripts.study.scatter runs/sweeps/scatter-pentagons \
        runs/sweeps/scatter-pentagons-more --eq-from 0.2 --markdown
    python -m scripts.study.scatter --members-in docs/data/scatter/members.csv --markdown
    python -m scripts.study.scatter noise runs/sweeps/scatter-pentagons/members/s000-r00.h5

``--members-out`` keeps the member table (one row per twin, its ``spec`` the sweeps it was
pooled from) in the repository; ``--members-in`` prints the tables from it.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

MEASURES = ("q_over_p", "q_over_p_walls", "a", "an", "at")
LABELS = {"q_over_p": "q/p", "q_over_p_walls": "q/p walls", "a": "a", "an": "a_n", "at": "a_t"}


def _curves(run_file: Path) -> pd.DataFrame:
    cache = run_file.with_suffix(".curves.csv")
    if cache.exists() and cache.stat().st_mtime >= run_file.stat().st_mtime:
        return pd.read_csv(cache)
    from cdsim.analysis import curves
    from cdsim.io import read_run

    with read_run(run_file) as run:
        return curves(run)


def _steps(run_file: Path, eq_from: float) -> tuple[int, int, float]:
    """Biaxial steps stopped at the cap, all biaxial steps, and the deepest penetration (m)
    of the residual records."""
    from cdsim.io import read_run

    with read_run(run_file) as run:
        s = run.steps
        s = s[s["stage_kind"].astype(str) == "biaxial"]
        pen = s.loc[s["eq"] >= eq_from, "max_penetration"].to_numpy(float)
        deepest = float(pen.max()) if pen.size else math.nan
        return int(s["unconverged_steps"].sum()), int(s["interval_steps"].sum()), deepest


def lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation of x about its mean (NaN for fewer than 3 values)."""
    x = np.asarray(x, float)
    if x.size < 3:
        return math.nan
    d = x - x.mean()
    den = float(np.dot(d, d))
    return float(np.dot(d[:-1], d[1:]) / den) if den > 0 else math.nan


def member_row(run_file: Path, eq_from: float) -> dict:
    """Residual means, within-run fluctuations and unconverged steps of one member."""
    cv = _curves(run_file)
    b = cv[(cv["stage_kind"].astype(str) == "biaxial") & (cv["eq"] >= eq_from)]
    row: dict = {"n_records": len(b)}
    for m in MEASURES:
        row[m] = float(b[m].mean()) if len(b) else math.nan
    for m in ("q_over_p", "q_over_p_walls"):
        x = b[m].to_numpy(float)
        sd, rho = (float(np.std(x, ddof=1)), lag1(x)) if x.size > 2 else (math.nan, math.nan)
        row[f"{m}_within_sd"], row[f"{m}_lag1"] = sd, rho
        r = min(max(rho, -0.99), 0.99) if math.isfinite(rho) else 0.0
        row[f"{m}_var_window"] = sd * sd / max(x.size, 1) * (1 + r) / (1 - r)
    row["unconverged"], row["steps"], deepest = _steps(run_file, eq_from)
    row["penetration"] = deepest / (0.5 * float(b["mean_diameter"].iloc[0])) if len(b) else math.nan
    return row


def members(spec: str, eq_from: float) -> pd.DataFrame:
    """Every complete member of the sweeps of ``spec`` (DIR or DIR+DIR2+...)."""
    parts = []
    for d in (Path(s) for s in spec.split("+")):
        man = pd.read_csv(d / "manifest.csv")
        man = man[man["status"] == "complete"]
        for _, r in man.iterrows():
            row = member_row(d / r["run_file"], eq_from)
            row.update(sweep=d.name, member=r["member"], setting=r["setting"],
                       seed=int(r["seed"]), cpu=float(r["cpu_seconds"]))  # fmt: skip
            parts.append(row)
    return pd.DataFrame(parts)


def table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per setting (in first-seen order), as the module docstring says."""
    rows = []
    for setting, g in df.groupby("setting", sort=False):
        n = len(g)
        r: dict = {"setting": _label(setting), "n": n}
        for m in MEASURES:
            v = g[m].to_numpy(float)
            sd = float(np.std(v, ddof=1)) if n > 1 else math.nan
            r[f"{m}_mean"], r[f"{m}_sd"], r[f"{m}_se"] = float(v.mean()), sd, sd / math.sqrt(n)
        r["within_sd"] = float(g["q_over_p_within_sd"].mean())
        r["within_lag1"] = float(g["q_over_p_lag1"].mean())
        r["window_share"] = float(g["q_over_p_var_window"].mean()) / r["q_over_p_sd"] ** 2
        r["walls_within_sd"] = float(g["q_over_p_walls_within_sd"].mean())
        r["cpu"] = float(g["cpu"].median())
        r["capped"] = float(g["unconverged"].sum() / max(g["steps"].sum(), 1))
        r["penetration"] = float(g["penetration"].median())
        r["cost"] = r["cpu"] * r["q_over_p_sd"] ** 2
        rows.append(r)
    out = pd.DataFrame(rows)
    v0, n0 = out["q_over_p_sd"].iloc[0] ** 2, out["n"].iloc[0]
    out["var_ratio"] = out["q_over_p_sd"] ** 2 / v0
    out["var_ratio_factor"] = [
        math.exp(math.sqrt(2 / (n0 - 1) + 2 / (n - 1))) if n > 1 and n0 > 1 else math.nan
        for n in out["n"]
    ]
    return out


def difference(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """Members ``a`` minus members ``b`` per measure: mean difference, its standard error
    (the two SEs in quadrature; a one-twin ``b`` borrows ``a``'s sd) and their ratio."""
    rows = []
    for m in ("q_over_p", "a", "an", "at"):
        va, vb = a[m].to_numpy(float), b[m].to_numpy(float)
        sa = float(np.std(va, ddof=1)) if va.size > 1 else math.nan
        sb = float(np.std(vb, ddof=1)) if vb.size > 1 else sa
        d = float(va.mean() - vb.mean())
        se = math.hypot(sa / math.sqrt(va.size), sb / math.sqrt(vb.size))
        rows.append({"measure": m, "difference": d, "se": se, "in_se": d / se})
    return pd.DataFrame(rows)


def _label(setting: str) -> str:
    values = json.loads(setting)
    return ", ".join(f"{k.split('.')[-1]} {v}" for k, v in values.items())


def markdown(t: pd.DataFrame) -> str:
    def ms(r: pd.Series, m: str) -> str:
        return f"{r[f'{m}_mean']:.3f} +- {r[f'{m}_se']:.3f} ({r[f'{m}_sd']:.3f})"

    head = (
        "| setting | n | q/p | q/p walls | a | a_n | a_t | within-run sd, lag-1 | "
        "window share | deepest pen. / <R> | CPU s / twin | capped | CPU x var(q/p) | "
        "var / first (SE factor) |"
    )
    lines = [head, "|" + "---|" * 14]
    for _, r in t.iterrows():
        lines.append(
            f"| {r['setting']} | {r['n']} | {ms(r, 'q_over_p')} | {ms(r, 'q_over_p_walls')} | "
            f"{ms(r, 'a')} | {ms(r, 'an')} | {ms(r, 'at')} | {r['within_sd']:.3f}, "
            f"{r['within_lag1']:.2f} | {r['window_share']:.2f} | {r['penetration']:.3f} | "
            f"{r['cpu']:.0f} | "
            f"{100 * r['capped']:.1f} % | {r['cost']:.4f} | {r['var_ratio']:.2f} "
            f"(x {r['var_ratio_factor']:.2f}) |"
        )
    return "\n".join(lines)


def noise(run_file: Path, record: int, steps: int, out: Path) -> None:
    """Rerun ``run_file`` from its record ``record`` with a record every step (see above)."""
    from cdsim.io import read_run

    with read_run(run_file) as run:
        cfg = dict(run.config)
    dt = float(cfg["solver"]["dt"])
    cfg["name"] = f"{cfg['name']}-noise"
    cfg["initial"] = {"run": str(run_file.resolve()), "record": record}
    for st in cfg["stages"]:
        st["until"] = {"duration": steps * dt}
    cfg["output"] = {"every": 1, "bodies": False}
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{run_file.stem}-noise.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    h5 = path.with_suffix(".h5")
    cdsim = Path(sys.executable).with_name("cdsim")
    subprocess.run([str(cdsim), "run", str(path), "-o", str(h5), "--force", "--quiet"],
                   check=True)  # fmt: skip
    from cdsim.analysis import curves

    with read_run(h5) as run:
        cv = curves(run)
    b = cv[cv["stage_kind"].astype(str) == "biaxial"]
    print(f"{run_file}: from its record {record}, {len(b)} steps, a record every step")
    for m in ("q_over_p", "q_over_p_walls"):
        x = b[m].to_numpy(float)
        blocks = x[: x.size // 10 * 10].reshape(-1, 10).mean(axis=1)
        print(
            f"  {LABELS[m]:10s} mean {x.mean():.4f}  step-to-step sd {np.std(x, ddof=1):.4f}  "
            f"lag-1 {lag1(x):.2f}  lag-10 {np.corrcoef(x[:-10], x[10:])[0, 1]:.2f}  "
            f"sd of 10-step means {np.std(blocks, ddof=1):.4f}  "
            f"sd of the step differences / sqrt 2 {np.std(np.diff(x), ddof=1) / math.sqrt(2):.4f}"
        )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "noise":
        ap = argparse.ArgumentParser(description="step-to-step noise of one member's q/p")
        ap.add_argument("mode")
        ap.add_argument("run", type=Path)
        ap.add_argument("--record", type=int, default=-20, help="record to start from")
        ap.add_argument("--steps", type=int, default=300)
        ap.add_argument("--out", type=Path, default=Path("runs/scatter"))
        a = ap.parse_args()
        noise(a.run, a.record, a.steps, a.out)
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweeps", nargs="*", help="sweep directories (DIR or DIR+DIR2: pooled)")
    ap.add_argument("--eq-from", type=float, default=0.2)
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--members-out", type=Path, help="write the member table (CSV) here")
    ap.add_argument("--members-in", type=Path,
                    help="read a member table written by --members-out")  # fmt: skip
    ap.add_argument("--against", action="append", default=[], metavar="A:B",
                    help="print sweep A's means minus sweep B's (sweep names)")  # fmt: skip
    a = ap.parse_args()
    if a.members_in:
        df = pd.read_csv(a.members_in)
        specs = list(dict.fromkeys(df["spec"]))
        frames = [df[df["spec"] == s] for s in specs]
    else:
        specs = a.sweeps
        frames = [members(s, a.eq_from).assign(spec=s) for s in specs]
        df = pd.concat(frames, ignore_index=True)
    if a.members_out:
        a.members_out.parent.mkdir(parents=True, exist_ok=True)
        df.to_csv(a.members_out, index=False)
    for spec, part in zip(specs, frames):
        t = table(part)
        print(f"\n{spec}\n")
        if a.markdown:
            print(markdown(t))
        else:
            with pd.option_context("display.width", 250, "display.max_columns", 50):
                print(t.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    for pair in a.against:
        na, _, nb = pair.partition(":")
        if not nb or not {na, nb} <= set(df["sweep"]):
            raise SystemExit(f"--against {pair}: want A:B, two of {sorted(set(df['sweep']))}")
        d = difference(df[df["sweep"] == na], df[df["sweep"] == nb])
        print(f"\n{na} - {nb}\n")
        print(d.to_string(index=False, float_format=lambda v: f"{v:+.4f}"))


if __name__ == "__main__":
    main()

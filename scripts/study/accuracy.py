"""Accuracy benchmark: run time against error for the time step, NLGS tolerance and cap.

Method
------
Per shape (disks, pentagons) the base config ``configs/accuracy/<shape>s.yaml`` (the
protocol of ``configs/small/*.yaml``: the study's three size classes, mu 0.4 / 0, no
gravity, sigma0 = 1e4 Pa, top wall at 1 cm/s, lateral walls at sigma0 x height) is
built with :func:`cdsim.protocol.scene.build_scene` and compacted ONCE with the config's
solver (its isotropic stage, :func:`cdsim.protocol.driver.run_stages`). The compacted scene
is the common start of every variant: each variant is the biaxial stage, to the same
shear strain eq, run by the same driver from a copy of it under the config with other
solver settings (``dt``, ``tolerance``, ``max_iterations``, relaxation, projection:
:func:`cdsim.config.with_overrides`, checked by the schema, and
:func:`cdsim.protocol.driver.with_solver`). The stored impulses (N s) that warm-start
the first solve are rescaled by dt_variant / dt_compaction, so every variant starts from
the same forces.

Records (every ``RECORD_INTERVAL`` s of simulated time, whatever dt, plus the start
state and the last step) are kept in memory as the contact/body/wall tables of
:mod:`cdsim.run` and reduced by :func:`cdsim.analysis.curves` through a
:class:`cdsim.analysis.TableRun`; curves are compared point by point in strain, each
interpolated on a common grid eq = 0 .. eq_end (151 points; the abscissa is the
running maximum of eq, which is monotone). A per-step hook (``on_step`` of
``run_stages``) collects every step's NLGS iterations, residual and convergence flag
and the smallest contact gap, and enforces a wall-clock and a CPU-time cap per variant.

Variants (``VARIANTS``): the reference ``ref`` (dt 2e-4, tolerance 1e-5, cap 1e5),
its convergence check ``check`` (dt halved, tolerance ten times tighter: 1e-4, 1e-6),
three one-factor sweeps around the default ``base`` (dt 1e-3, tolerance 1.666e-4,
cap 10000): dt in {2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2} s (the top wall moves
1e-2 x dt m per step: at most 1e-4 m = 0.3 % of <d>), tolerance in {1e-6, 1e-5,
1.666e-4, 1e-3}, cap in {50, 200, 1000, 10000}, the NLGS relaxation omega in
{1.3, 1.45} (fewer sweeps a step; same fixed point), the study's law (position
projection, ``PROJECTION``: T 0.05 s beyond a slop of 1e-4 m) at dt in {1e-3, 2e-3,
5e-3} (``proj,dt=...``), and ``TWINS`` twins: ``base`` from
the start with every grain moved by ``TWIN_EPS`` x its diameter (random, seeded),
compared with ``twin0`` (``base`` itself, run in the same invocation), which measure
how far two runs drift apart by chaos alone. The reference is at the
finest dt of the sweep and a tolerance within its range because a tolerance-1e-6
reference and its check cost more than the 45-minute budget.

Measured per variant (errors against ``ref``; twins against ``twin0``): q/p (internal
stress) RMS over the grid and the residual-state error |mean(q/p) - mean(q/p)_ref|
over the last third of the eq range; RMS of phi, a, a_n, a_t; the internal-versus-wall
stress gap mean |p - p_walls| / p_walls over the biaxial records; the largest
penetration -min(gap) / <R> over every step (<R> the mean circumscribed radius; the
compacted start's own penetration is ``start_penetration``; ``engine`` is the git
version of the tree the engine was imported from); the mean NLGS residual
and iterations of the steps and the share of steps that hit the cap (``converged``
false). Run time: the stage's wall and CPU time, in-memory recording excluded. The
engine is single-threaded, so CPU time equals wall time on an idle core; the Pareto
front and the recommendation use CPU time because the machine is shared (wall time
is in the CSV too).

Noise floor: the pooled mean of each error over ``check`` (the reference's own
error) and the twins (chaos). A granular sample this small is chaotic: any
perturbation, however small, makes the stick-slip events of q/p happen at other
strains, so an error below the floor says nothing about the setting. Recommended
(BENCHMARKS.md's rule): the cheapest sweep variant whose residual-state q/p error is
below ``QP_TARGET`` = 0.005, flagged as unresolved when the floor is above the
target. ``indistinguishable``: every RMS error within ``FLOOR_FACTOR`` x the floor
and the penetration within ``FLOOR_FACTOR`` x the reference's.

A variant that raises or hits a cap is reported with its status (errors over the
strain it reached; no residual-state error), never a crash. Everything is
deterministic (the configs' seeds, seeded twins, sequential NLGS).

Outputs: ``bench-results/accuracy.csv`` (one row per shape and variant),
``bench-results/accuracy_pareto_<shape>.png``, ``bench-results/accuracy_curves_<shape>.csv``
(every variant on the eq grid) and a printed table. ``--variants`` reruns some
variants only: the other rows and curves of the shape are kept from the last run at
the same size and strain (same seed, hence the same start). ``--report`` reruns
nothing and prints the summary and plots of the CSV again.

    python -m scripts.study.accuracy                  # 150 disks, 100 pentagons: ~40 CPU min
    python -m scripts.study.accuracy --shapes disk    # one shape
    python -m scripts.study.accuracy --full           # 400 grains, eq 0.4 (hours)
    python -m scripts.study.accuracy --variants twin0 twin1 twin2 twin3 twin4
    python -m scripts.study.accuracy --report         # summary and plots of the CSV again
"""

from __future__ import annotations

import argparse
import math
import platform
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cdsim.analysis import TableRun, curves
from cdsim.config import (
    DEFAULT_GAP_RECOVERY_SLOP,
    DEFAULT_GAP_RECOVERY_TIME,
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_RELAXATION,
    DEFAULT_TOLERANCE,
    Config,
    load_config,
    with_overrides,
)
from cdsim.protocol.driver import run_stages, with_solver
from cdsim.protocol.scene import Scene, build_scene
from cdsim.protocol.stages import stage_model
from cdsim.run import body_table, contact_table, step_row, wall_table
from scripts import ROOT

CONFIGS = {"disk": ROOT / "configs/accuracy/disks.yaml",
           "pentagon": ROOT / "configs/accuracy/pentagons.yaml"}  # fmt: skip
OUT = ROOT / "bench-results"
FULL = {"count": 400, "eq": 0.4}  # --full: the size and strain of configs/small/*.yaml
RECORD_INTERVAL = 0.03  # s of simulated time between two records
GRID_POINTS = 151
RESIDUAL_FRACTION = 1.0 / 3.0  # the residual state: the last third of the eq range
QP_TARGET = 0.005  # residual-state q/p error a recommended setting must stay below
BASE = dict(dt=1e-3, tolerance=DEFAULT_TOLERANCE, max_iterations=DEFAULT_MAX_ITERATIONS)
QUANTITIES = ("q_over_p", "phi", "a", "an", "at", "p", "p_walls")
ERROR_RMS = ("qp_rms", "phi_rms", "a_rms", "an_rms", "at_rms")
FLOOR_FACTOR = 1.5  # "indistinguishable": errors within this factor of the noise floor
TWINS = 4  # base runs from the start with positions perturbed by TWIN_EPS x d (chaos floor)
TWIN_EPS = 1e-8
PROJECTION = (0.05, 1e-4)  # s, m: the study's configs' gap_recovery_time and _slop


@dataclass(frozen=True)
class Variant:
    name: str
    group: str  # ref | check | base | dt | tolerance | cap | relaxation | projection | twin
    dt: float
    tolerance: float
    max_iterations: int
    twin_seed: int = 0  # twin: seed of the start perturbation (0: none)
    relaxation: float = DEFAULT_RELAXATION  # NLGS relaxation omega (solver.relaxation)
    gap_recovery_time: float = DEFAULT_GAP_RECOVERY_TIME  # s, the position projection's
    gap_recovery_slop: float = DEFAULT_GAP_RECOVERY_SLOP  # m, solver.gap_recovery_slop


def _variants() -> list[Variant]:
    out = [Variant("ref", "ref", 2e-4, 1e-5, 100000),
           Variant("check", "check", 1e-4, 1e-6, 100000),
           Variant("base", "base", **BASE)]  # fmt: skip
    for dt in (2e-4, 5e-4, 2e-3, 5e-3, 1e-2):
        out.append(Variant(f"dt={dt:g}", "dt", **{**BASE, "dt": dt}))
    for tol in (1e-6, 1e-5, 1e-3):
        out.append(Variant(f"tol={tol:g}", "tolerance", **{**BASE, "tolerance": tol}))
    for cap in (50, 200, 1000):
        out.append(Variant(f"cap={cap}", "cap", **{**BASE, "max_iterations": cap}))
    for omega in (1.3, 1.45):
        out.append(Variant(f"relax={omega:g}", "relaxation", **BASE, relaxation=omega))
    for dt in (1e-3, 2e-3, 5e-3):  # the study's law: projection T 0.05 s beyond 1e-4 m
        out.append(
            Variant(
                f"proj,dt={dt:g}",
                "projection",
                **{**BASE, "dt": dt},
                gap_recovery_time=PROJECTION[0],
                gap_recovery_slop=PROJECTION[1],
            )
        )
    for k in range(TWINS + 1):  # twin0: base itself, run with its twins
        out.append(Variant(f"twin{k}", "twin", **BASE, twin_seed=k))
    return out


VARIANTS = _variants()


# --- config and common start ------------------------------------------------------------
def load_base(shape: str, count: int | None, eq: float | None) -> Config:
    """The shape's base config, with the grain count and the final eq overridden."""
    config = load_config(CONFIGS[shape])
    shear = next(s.name for s in config.stages if s.kind == "biaxial")
    overrides = {"sample.count": None if count is None else int(count),
                 f"stages.{shear}.until": None if eq is None else {"eq": float(eq)}}  # fmt: skip
    return with_overrides(config, {k: v for k, v in overrides.items() if v is not None})


@dataclass
class Start:
    """The compacted state every variant starts from."""

    scene: Scene  # its data: the compacted state (never stepped again)
    tables: tuple  # contact, body, wall tables of that state
    row: dict  # its steps row
    info: dict  # compaction outcome


def compact(config: Config) -> Start:
    """Build the scene and run the isotropic stage once (the config's solver)."""
    scene = build_scene(config)
    model, data = scene.model, scene.data
    spec = next(s for s in config.stages if s.kind == "isotropic")
    last = []
    t0, c0 = time.perf_counter(), time.process_time()
    state = run_stages(config, scene, stages=[spec.name], every=10**9,
                       on_record=lambda run, p: last.append(p))  # fmt: skip
    p = last[-1]
    smodel = stage_model(model, "isotropic", scene.wall_mass, state.phase)
    tables = (contact_table(smodel, data), body_table(smodel, data), wall_table(smodel, data))
    row = step_row(p, 0)
    gap = data.contacts.gap[: data.contacts.count]
    pen = max(0.0, -float(gap.min())) if gap.size else 0.0
    info = dict(reason=p.reason, steps=state.steps, time=p.time, wall_s=time.perf_counter() - t0,
                cpu_s=time.process_time() - c0, width=p.width, height=p.height,
                q_over_p_walls=p.q_over_p_walls,
                penetration=pen / float(np.mean(model.body_radius)))  # fmt: skip
    return Start(scene, tables, row, info)


# --- one variant ---------------------------------------------------------------------------
class _Hook:
    """Per-step statistics and the wall-clock cap (run_stages' on_step)."""

    def __init__(self, cap_s: float, cpu_cap_s: float) -> None:
        self.cap_s = cap_s
        self.cpu_cap_s = cpu_cap_s
        self.t0 = time.perf_counter()
        self.c0 = time.process_time()
        self.iterations: list[int] = []
        self.residual: list[float] = []
        self.converged: list[bool] = []
        self.min_gap = math.inf
        self.capped = False

    def __call__(self, run) -> bool:  # noqa: ANN001
        d = run.data
        self.iterations.append(d.iterations)
        self.residual.append(d.residual)
        self.converged.append(d.converged)
        n = d.contacts.count
        if n:
            self.min_gap = min(self.min_gap, float(d.contacts.gap[:n].min()))
        if len(self.iterations) % 16 == 0 and (
            time.perf_counter() - self.t0 > self.cap_s
            or time.process_time() - self.c0 > self.cpu_cap_s
        ):
            self.capped = True
        return self.capped


def variant_config(config: Config, v: Variant) -> Config:
    """The config with v's solver settings, through the schema."""
    return with_overrides(config, {
        "solver.dt": v.dt, "solver.tolerance": v.tolerance,
        "solver.max_iterations": v.max_iterations, "solver.relaxation": v.relaxation,
        "solver.gap_recovery_time": v.gap_recovery_time,
        "solver.gap_recovery_slop": v.gap_recovery_slop,
    })  # fmt: skip


def run_variant(config: Config, start: Start, v: Variant, cap_s: float, cpu_cap_s: float) -> dict:
    """The biaxial stage from the common start with v's solver; curves and statistics."""
    spec = next(s for s in config.stages if s.kind == "biaxial")
    out: dict = {"status": "ok"}
    variant = variant_config(config, v)
    scene = with_solver(start.scene, variant)  # a copy of the start, impulses rescaled by dt
    if v.twin_seed:
        rng = np.random.default_rng(v.twin_seed)
        d = 2.0 * scene.model.body_radius
        scene.data.body_x += TWIN_EPS * d * rng.standard_normal(d.size)
        scene.data.body_y += TWIN_EPS * d * rng.standard_normal(d.size)
    rows, tabs = [start.row], [start.tables]
    rec_time = [0.0, 0.0]  # wall, CPU s spent recording

    def on_record(run, p) -> None:  # noqa: ANN001
        t, c = time.perf_counter(), time.process_time()
        rows.append(step_row(p, 1))
        tabs.append((contact_table(run.model, run.data), body_table(run.model, run.data),
                     wall_table(run.model, run.data)))  # fmt: skip
        rec_time[0] += time.perf_counter() - t
        rec_time[1] += time.process_time() - c

    hook = _Hook(cap_s, cpu_cap_s)
    every = max(1, int(round(RECORD_INTERVAL / v.dt)))
    t0, c0 = time.perf_counter(), time.process_time()
    state = None
    try:
        state = run_stages(variant, scene, stages=[spec.name], every=every,
                           on_record=on_record, on_step=hook)  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - a failing variant is reported, not fatal
        out["status"] = f"error: {type(exc).__name__}: {exc}"[:200]
        traceback.print_exc(file=sys.stderr)
    wall = time.perf_counter() - t0 - rec_time[0]
    cpu = time.process_time() - c0 - rec_time[1]
    if hook.capped:
        out["status"] = "cap"
    elif out["status"] == "ok" and not state.done:
        out["status"] = "stopped"
    nsteps = len(hook.iterations)
    mean_r = float(np.mean(scene.model.body_radius))
    out.update(
        steps=nsteps, wall_s=wall, cpu_s=cpu,
        ms_per_step=1e3 * cpu / nsteps if nsteps else math.nan,
        eq_reached=float(rows[-1]["eq"]) if len(rows) > 1 else 0.0,
        iterations_mean=float(np.mean(hook.iterations)) if nsteps else math.nan,
        residual_mean=float(np.mean(hook.residual)) if nsteps else math.nan,
        capped_share=float(1.0 - np.mean(hook.converged)) if nsteps else math.nan,
        penetration=max(0.0, -hook.min_gap) / mean_r if math.isfinite(hook.min_gap) else math.nan,
    )  # fmt: skip
    out["curves"] = None
    if len(rows) > 1:
        steps = pd.DataFrame(rows)
        run = TableRun(steps, [pd.DataFrame(t[0]) for t in tabs],
                       [pd.DataFrame(t[1]) for t in tabs], [pd.DataFrame(t[2]) for t in tabs],
                       config={"density": config.density, "name": config.name})  # fmt: skip
        cv = curves(run)
        out["curves"] = cv
        bi = cv[cv["stage_kind"] == "biaxial"]
        gap = (bi["p"] - bi["p_walls"]).abs() / bi["p_walls"]
        out["stress_gap"] = float(gap.mean())
    return out


# --- errors ---------------------------------------------------------------------------------
def on_grid(cv: pd.DataFrame, grid: np.ndarray) -> dict[str, np.ndarray]:
    """Each quantity interpolated on the eq grid (abscissa: running maximum of eq).

    NaN beyond the largest eq the run reached (a capped run).
    """
    x = np.maximum.accumulate(cv["eq"].to_numpy(float))
    keep = np.r_[True, np.diff(x) > 0]
    inside = grid <= x[-1] + 1e-9
    res = {}
    for q in QUANTITIES:
        y = cv[q].to_numpy(float)[keep]
        ok = np.isfinite(y)
        res[q] = np.full_like(grid, np.nan)
        if ok.sum() >= 2:
            res[q][inside] = np.interp(grid[inside], x[keep][ok], y[ok])
    return res


def errors(g: dict[str, np.ndarray], ref: dict[str, np.ndarray], grid: np.ndarray) -> dict:
    """Error metrics of one variant's grid curves against the reference's.

    RMS errors over the grid points both curves cover (all of them unless a run was
    capped); the residual-state error only when the variant covers the whole window.
    """
    res = grid >= grid[-1] * (1.0 - RESIDUAL_FRACTION)
    e = {}
    for q, key in (("q_over_p", "qp"), ("phi", "phi"), ("a", "a"), ("an", "an"), ("at", "at")):
        d = g[q] - ref[q]
        d = d[np.isfinite(d)]
        e[f"{key}_rms"] = float(np.sqrt(np.mean(d**2))) if d.size else math.nan
    v, r = g["q_over_p"][res], ref["q_over_p"][res]
    full = bool(np.all(np.isfinite(v)) and np.all(np.isfinite(r)))
    e["qp_res"] = float(np.mean(v)) if full else math.nan
    e["qp_res_err"] = float(abs(np.mean(v) - np.mean(r))) if full else math.nan
    return e


def pareto(cost: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Boolean mask of the points no other point beats in both cost and error."""
    mask = np.zeros(cost.size, bool)
    best = math.inf
    for k in np.lexsort((err, cost)):
        if np.isfinite(err[k]) and err[k] < best:
            mask[k] = True
            best = err[k]
    return mask


# --- outputs --------------------------------------------------------------------------------
def plot_pareto(df: pd.DataFrame, shape: str, path: Path, floor: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    ok = df[np.isfinite(df["qp_res_err"]) & ~df["variant"].isin(["ref", "twin0"])]
    lo = 1e-5
    marks = {"base": "*", "dt": "o", "tolerance": "s", "cap": "^", "check": "D", "twin": "v"}
    for grp, sub in ok.groupby("group"):
        ax.scatter(sub["cpu_s"], np.maximum(sub["qp_res_err"], lo), marker=marks.get(grp, "x"),
                   s=60, label=grp, zorder=3)  # fmt: skip
        for _, r in sub.iterrows():
            ax.annotate(r["variant"], (r["cpu_s"], max(r["qp_res_err"], lo)), fontsize=7,
                        xytext=(4, 3), textcoords="offset points")  # fmt: skip
    same = ok[ok["indistinguishable"].astype(bool)] if "indistinguishable" in ok else ok[:0]
    if len(same):
        ax.scatter(same["cpu_s"], np.maximum(same["qp_res_err"], lo), s=200, facecolors="none",
                   edgecolors="g", zorder=2, label="indistinguishable from ref")  # fmt: skip
    front = ok[ok["pareto"].astype(bool)].sort_values("cpu_s")
    if len(front):
        ax.step(front["cpu_s"], np.maximum(front["qp_res_err"], lo), where="post", color="k",
                lw=1, label="Pareto front (sweep)")  # fmt: skip
    ax.axhline(QP_TARGET, color="r", ls="--", lw=1, label=f"target {QP_TARGET:g}")
    if np.isfinite(floor):
        ax.axhline(max(floor, lo), color="gray", ls=":", lw=1,
                   label=f"noise floor (check, twins) {floor:.2g}")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("run time of the biaxial stage (CPU s, single-threaded)")
    ax.set_ylabel("residual-state |<q/p> - <q/p>_ref|")
    ax.set_title(f"{shape}: error against run time")
    ax.legend(fontsize=7, loc="best", framealpha=0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


COLUMNS = ["shape", "variant", "group", "dt", "tolerance", "max_iterations", "relaxation",
           "gap_recovery_time", "gap_recovery_slop", "status", "n_grains",
           "eq_end", "eq_reached", "steps", "wall_s", "cpu_s", "ms_per_step", "iterations_mean",
           "residual_mean", "capped_share", "qp_rms", "qp_res_err", "qp_res", "phi_rms",
           "a_rms", "an_rms", "at_rms", "against", "stress_gap", "penetration", "compaction",
           "start_penetration", "engine", "pareto", "recommended", "indistinguishable"]  # fmt: skip


def print_table(df: pd.DataFrame) -> None:
    cols = ["shape", "variant", "status", "eq_reached", "cpu_s", "wall_s", "iterations_mean",
            "capped_share", "qp_rms", "qp_res_err", "phi_rms", "a_rms", "an_rms", "at_rms",
            "stress_gap", "penetration", "residual_mean"]  # fmt: skip
    with pd.option_context("display.width", 250, "display.max_columns", 30,
                           "display.float_format", lambda x: f"{x:.3g}"):  # fmt: skip
        print(df[cols].to_string(index=False))


# --- driver ---------------------------------------------------------------------------------
def engine_version() -> str:
    """``git describe --always --dirty`` of the tree the engine is imported from."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10)  # fmt: skip
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _stored(shape: str, n: int, eq_end: float) -> tuple[pd.DataFrame, dict]:
    """Rows and grid curves of an earlier run of this shape at the same size and strain."""
    path, cpath = OUT / "accuracy.csv", OUT / f"accuracy_curves_{shape}.csv"
    if not (path.exists() and cpath.exists()):
        return pd.DataFrame(columns=COLUMNS), {}
    rows = pd.read_csv(path)
    rows = rows[rows["shape"] == shape]
    same = (rows["n_grains"] == n) & np.isclose(rows["eq_end"], eq_end)
    if not len(rows) or not same.all():
        return pd.DataFrame(columns=COLUMNS), {}
    cv = pd.read_csv(cpath)
    grids = {k: {q: g[q].to_numpy(float) for q in QUANTITIES} for k, g in cv.groupby("variant")}
    return rows, {k: g for k, g in grids.items() if g["q_over_p"].size == GRID_POINTS}


def bench_shape(shape: str, args: argparse.Namespace) -> pd.DataFrame:
    """Compact once, run the variants, return every row of the shape with its errors.

    Rows and curves of variants not rerun are kept from an earlier run at the same size
    and strain (same seed, so the same start); errors are against ``ref`` (twins:
    against ``twin0``), run now or stored.
    """
    config = load_base(shape, args.count, args.eq)
    eq_end = next(s for s in config.stages if s.kind == "biaxial").until.eq
    n = config.sample.count
    print(f"== {shape}: {n} grains, biaxial to eq = {eq_end:g}", flush=True)
    start = compact(config)
    ci = start.info
    print(f"compaction: {ci['reason']} after {ci['steps']} steps ({ci['cpu_s']:.1f} CPU s), "
          f"box {ci['width']:.3f} x {ci['height']:.3f} m, q/p(walls) "
          f"{ci['q_over_p_walls']:.4f}, penetration {ci['penetration']:.3g} <R>",
          flush=True)  # fmt: skip
    todo = [v for v in VARIANTS if not args.variants or v.name in args.variants]
    grid = np.linspace(0.0, eq_end, GRID_POINTS)
    old_rows, grids = _stored(shape, n, eq_end)
    rows = []
    for v in todo:
        cap = args.ref_cap if v.group in ("ref", "check") else args.cap
        cpu_cap = args.ref_cpu_cap if v.group in ("ref", "check") else args.cpu_cap
        r = run_variant(config, start, v, cap, cpu_cap)
        cv = r.pop("curves")
        row = {"shape": shape, "variant": v.name, "group": v.group, "dt": v.dt,
               "tolerance": v.tolerance, "max_iterations": v.max_iterations,
               "relaxation": v.relaxation, "gap_recovery_time": v.gap_recovery_time,
               "gap_recovery_slop": v.gap_recovery_slop, "n_grains": n,
               "eq_end": eq_end, **r, "compaction": ci["reason"],
               "start_penetration": ci["penetration"], "engine": args.engine}  # fmt: skip
        grids.pop(v.name, None)
        if r["status"] in ("ok", "cap") and cv is not None:
            grids[v.name] = on_grid(cv, grid)
        rows.append(row)
        print(f"  {v.name:10s} {r['status']:8s} {r['cpu_s']:8.1f} CPU s  {r['steps']:6d} steps  "
              f"it {r['iterations_mean']:8.1f}  eq {r['eq_reached']:.4f}", flush=True)  # fmt: skip
    done = {r["variant"] for r in rows}
    kept = old_rows[~old_rows["variant"].isin(done)].to_dict("records")
    rows = kept + rows
    for row in rows:
        against = "twin0" if row["group"] == "twin" else "ref"
        row["against"] = against
        for k in ERROR_RMS + ("qp_res", "qp_res_err"):
            row[k] = math.nan
        if against in grids and row["variant"] in grids:
            row.update(errors(grids[row["variant"]], grids[against], grid))
    OUT.mkdir(exist_ok=True)
    long = [pd.DataFrame({"variant": k, "eq": grid, **g}) for k, g in grids.items()]
    if long:
        pd.concat(long).to_csv(OUT / f"accuracy_curves_{shape}.csv", index=False)
    order = {v.name: k for k, v in enumerate(VARIANTS)}
    rows.sort(key=lambda r: order.get(r["variant"], len(order)))
    return pd.DataFrame(rows).reindex(columns=COLUMNS)


def noise_floor(df: pd.DataFrame) -> dict[str, float]:
    """Per error metric, the mean over the runs that differ only by chaos or by the
    reference's own error: the check (against ref) and the twins (against twin0)."""
    noise = df[df["group"].isin(["check", "twin"]) & (df["status"] == "ok")]
    noise = noise[noise["variant"] != "twin0"]
    return {m: float(noise[m].mean()) if len(noise) else math.nan
            for m in ERROR_RMS + ("qp_res_err",)}  # fmt: skip


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """One shape's rows with pareto, recommended and indistinguishable filled in.

    ``recommended``: the cheapest (CPU s) sweep variant with residual-state q/p error
    below QP_TARGET. ``indistinguishable``: every RMS error (q/p, phi, a, a_n, a_t)
    within FLOOR_FACTOR x the noise floor (:func:`noise_floor`) and the penetration
    within FLOOR_FACTOR x the reference's: not told apart from the reference at the
    resolution a single comparison of two chaotic runs has.
    """
    df = df.reset_index(drop=True).copy()
    sweep = (~df["group"].isin(["ref", "check", "twin"])).to_numpy()
    ok = (df["status"] == "ok").to_numpy()
    cost = df["cpu_s"].to_numpy(float)
    err = df["qp_res_err"].to_numpy(float)
    df["pareto"] = pareto(np.where(sweep, cost, np.inf), np.where(sweep & ok, err, np.nan))
    df["recommended"] = False
    good = df[sweep & ok & (df["qp_res_err"] < QP_TARGET).to_numpy()]
    if len(good):
        df.loc[good["cpu_s"].idxmin(), "recommended"] = True
    df["indistinguishable"] = False
    floor = noise_floor(df)
    ref = df[df["variant"] == "ref"]
    if len(ref) and np.isfinite(floor["qp_rms"]):
        same = sweep & ok
        for m in ERROR_RMS:
            same &= (df[m] <= FLOOR_FACTOR * floor[m]).to_numpy()
        same &= (df["penetration"] <= FLOOR_FACTOR * ref["penetration"].iloc[0]).to_numpy()
        df["indistinguishable"] = same
    return df


def _setting(r: pd.Series) -> str:
    text = f"dt {r['dt']:g} s, tolerance {r['tolerance']:g}, max_iterations {r['max_iterations']}"
    t = r.get("gap_recovery_time", DEFAULT_GAP_RECOVERY_TIME)
    if t == t and t > 0:  # not NaN (rows of older CSVs) and on
        text += f", gap_recovery_time {t:g} s, gap_recovery_slop {r['gap_recovery_slop']:g} m"
    return text


def report(df: pd.DataFrame) -> None:
    """Plots and printed summary of the shapes in df (rows of :func:`summarize`)."""
    print_table(df)
    for shape, f in df.groupby("shape", sort=False):
        floor = noise_floor(f)
        plot_pareto(f, shape, OUT / f"accuracy_pareto_{shape}.png", floor["qp_res_err"])
        head = f.iloc[0]
        comp = f["compaction"].dropna() if "compaction" in f else f["shape"][:0]
        pen = f["start_penetration"].dropna() if "start_penetration" in f else comp
        print(f"\n{shape}: {head['n_grains']} grains, eq 0 .. {head['eq_end']:g}; compaction "
              f"{comp.iloc[-1] if len(comp) else '?'}, start penetration "
              f"{float(pen.iloc[-1]) if len(pen) else math.nan:.3g} <R>")  # fmt: skip
        for label, sub in (("reference convergence (check = dt/2, tolerance/10, against ref)",
                            f[f["group"] == "check"]),
                           ("chaos floor (twins = base from perturbed starts, against twin0)",
                            f[(f["group"] == "twin") & (f["variant"] != "twin0")]),
                           ("noise floor (pooled mean of check and twins)", None)):  # fmt: skip
            vals = floor if sub is None else {m: sub[m].mean() for m in floor}
            if sub is not None and not len(sub):
                continue
            if sub is not None and (sub["status"] != "ok").any():
                label += f" [{', '.join(sub['status'])}, eq reached {sub['eq_reached'].min():.3g}]"
            print(f"{shape}: {label}: residual q/p {vals['qp_res_err']:.2g}, q/p RMS "
                  f"{vals['qp_rms']:.2g}, phi RMS {vals['phi_rms']:.2g}, a RMS "
                  f"{vals['a_rms']:.2g}, an RMS {vals['an_rms']:.2g}, at RMS "
                  f"{vals['at_rms']:.2g}")  # fmt: skip
        rec = f[f["recommended"].astype(bool)]
        if len(rec):
            r = rec.iloc[0]
            print(
                f"{shape}: recommended (cheapest with residual q/p error < {QP_TARGET:g}): "
                f"{_setting(r)} (error {r['qp_res_err']:.2g}, {r['cpu_s']:.1f} CPU s)"
            )
        else:
            print(f"{shape}: no variant reaches residual q/p error < {QP_TARGET:g}")
        if not floor["qp_res_err"] < QP_TARGET:
            print(f"{shape}: warning: the noise floor of the residual q/p error "
                  f"({floor['qp_res_err']:.2g}) is not below the target {QP_TARGET:g}: the "
                  "recommendation above is not resolved by this sample")  # fmt: skip
        same = f[f["indistinguishable"].astype(bool)].sort_values("cpu_s")
        if len(same):
            r = same.iloc[0]
            print(f"{shape}: cheapest indistinguishable from the reference (RMS errors within "
                  f"{FLOOR_FACTOR:g} x the noise floor, penetration within {FLOOR_FACTOR:g} x "
                  f"the reference's): {_setting(r)} ({r['cpu_s']:.1f} CPU s); all such: "
                  f"{', '.join(same['variant'])}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    global OUT
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shapes", nargs="+", choices=sorted(CONFIGS), default=["disk", "pentagon"])
    ap.add_argument(
        "--count", type=int, help="grains (default: the base config's: 150 disks, 100 pentagons)"
    )
    ap.add_argument("--eq", type=float, help="final shear strain (default: the config's, 0.15)")
    ap.add_argument(
        "--full",
        action="store_true",
        help=f"full-budget variant: {FULL['count']} grains, eq {FULL['eq']} (hours)",
    )
    ap.add_argument("--variants", nargs="+", choices=[v.name for v in VARIANTS], metavar="NAME",
                    help="run only these (the others' rows and curves are kept from the last "
                    "run of the same size and strain)")  # fmt: skip
    ap.add_argument("--cap", type=float, default=600.0, help="wall-clock cap per variant (s)")
    ap.add_argument("--ref-cap", type=float, default=3600.0, help="wall-clock cap, ref and check")
    ap.add_argument("--cpu-cap", type=float, default=400.0, help="CPU-time cap per variant (s)")
    ap.add_argument("--ref-cpu-cap", type=float, default=1200.0, help="CPU-time cap, ref and check")
    ap.add_argument("--report", action="store_true",
                    help="run nothing: summarise bench-results/accuracy.csv again")  # fmt: skip
    ap.add_argument("--out", type=Path, default=OUT, help="output directory (bench-results)")
    args = ap.parse_args(argv)
    OUT = args.out
    path = OUT / "accuracy.csv"
    if args.report:
        old = pd.read_csv(path)
        old = old[old["shape"].isin(args.shapes)]
        report(pd.concat([summarize(f) for _, f in old.groupby("shape", sort=False)]))
        return 0
    if args.full:
        args.count = args.count or FULL["count"]
        args.eq = args.eq or FULL["eq"]
        args.cap, args.ref_cap = 10 * args.cap, 10 * args.ref_cap
        args.cpu_cap, args.ref_cpu_cap = 10 * args.cpu_cap, 10 * args.ref_cpu_cap
    args.engine = engine_version()  # the tree this process imported the engine from
    t0, c0 = time.perf_counter(), time.process_time()
    df = pd.concat([summarize(bench_shape(shape, args)) for shape in args.shapes])
    df_all = df
    if path.exists():  # keep the rows of the shapes not rerun
        old = pd.read_csv(path)
        old = old[~old["shape"].isin(args.shapes)]
        if len(old):
            df_all = pd.concat([old, df], ignore_index=True)
    OUT.mkdir(exist_ok=True)
    df_all.reindex(columns=COLUMNS).to_csv(path, index=False)
    print()
    report(df)
    print(f"\ntotal: {time.perf_counter() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU "
          f"on {platform.node()}; wrote {path} and {OUT}/accuracy_*")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The chaos floor at full size: the shear of a run, rerun from a perturbed start.

Restores the state that ended the compaction stage of RUN.h5 (the start of its
shear: the last compaction record), moves every grain by ``--eps`` x its
diameter (random, seeded), runs the config's biaxial stage with the same
settings and records every ``every`` steps, and compares q/p (from the wall
stresses, the steps table's ``q_over_p_walls``) point by point in strain with
the run's own shear records: RMS over the whole shear and the residual-state
error |mean - mean_run| over the last third of the eq range (bench_accuracy's
definitions). The twin differs from the run by a perturbation far below any
physical or numerical tolerance, so its distance to the run is the floor below
which no setting's error can be resolved at this size (bench_accuracy.py's
0.005 target).

    python -m scripts.study.twin_shear configs/disks.yaml runs/disks.h5   # ~ the shear's time
    python -m scripts.study.twin_shear configs/disks.yaml runs/disks.h5 --eps 1e-8 --seed 2
    python -m scripts.study.twin_shear configs/disks.yaml runs/disks.h5 --eps 0 --dt 2e-3
    python -m scripts.study.twin_shear configs/disks.yaml runs/disks.h5 --eps 0 \
        --gap-recovery-time 1

With --dt, --tolerance or --gap-recovery-time the rerun is a variant of the settings
instead (use --eps 0):
its distance to the run, set against the twin's, says whether that setting changes the
curve by more than chaos does at this size (the stored impulses are scaled by the dt
ratio so the warm start stays an impulse per step).

Also the largest penetration over the records (rerun and run), over the mean radius, and
at the last record the number of points deeper than 1e-4 m.
Writes the rerun's curve to bench-results/twin_<name>_<tag>.csv (and its settings and
timing beside it, .json), then compares it with the run's shear records as they are
when the rerun ends: a rerun started beside a run still shearing is compared over
the strain both have reached. ``--compare CSV`` redoes the comparison later, e.g.
once the run is complete:

    python -m scripts.study.twin_shear configs/pentagons.yaml runs/pentagons.h5 \
        --compare bench-results/twin_S1-pentagons_1_dt0.002.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from cdsim import read_run
from cdsim.config import DEFAULT_GAP_RECOVERY_SLOP, load_config, with_overrides
from cdsim.protocol.driver import run_stages, with_solver
from cdsim.protocol.scene import build_scene, restore_state

RESIDUAL_FRACTION = 1.0 / 3.0  # the residual state: the last third of the eq range


def rerun_config(cfg, a: argparse.Namespace, shear: str):  # noqa: ANN001, ANN201
    """The config of the rerun: the run's, with the options' settings (through the schema)."""
    overrides = {}
    if a.gap_recovery_time is not None:
        overrides |= {"solver.gap_recovery_time": a.gap_recovery_time,
                      "solver.gap_recovery": a.gap_recovery}  # fmt: skip
    if a.gap_recovery_slop is not None:
        overrides["solver.gap_recovery_slop"] = a.gap_recovery_slop
    if a.dt:
        overrides["solver.dt"] = a.dt
    if a.tolerance:
        overrides["solver.tolerance"] = a.tolerance
    if a.until_eq:
        overrides[f"stages.{shear}.until"] = {"eq": a.until_eq}
    return with_overrides(cfg, overrides)


def rerun(a: argparse.Namespace) -> Path:
    """Run the shear from the run's compacted state; write its curve; return the CSV path."""
    cfg = load_config(a.config)
    si, shear = next((k, s) for k, s in enumerate(cfg.stages) if s.kind == "biaxial")
    scene = build_scene(cfg)
    with read_run(a.run) as run:
        steps = run.steps
        comp = np.flatnonzero((steps["stage_index"] < si).to_numpy())
        restore_state(scene.data, run.state(int(comp[-1])))
    variant = rerun_config(cfg, a, shear.name)
    scene = with_solver(scene, variant)  # impulses rescaled by the dt ratio
    data = scene.data
    rng = np.random.default_rng(a.seed)
    d = 2.0 * scene.model.body_radius
    data.body_x += a.eps * d * rng.standard_normal(d.size)
    data.body_y += a.eps * d * rng.standard_normal(d.size)
    base = scene.model
    rows: list[tuple[int, float, float, float]] = []

    def record(run, p) -> None:  # noqa: ANN001
        gap = float(run.data.contacts.gap[: p.n_contacts].min(initial=0.0))
        rows.append((p.step, p.eq, p.q_over_p_walls, -min(0.0, gap)))

    t0 = time.perf_counter()
    run_stages(variant, scene, stages=[si], on_record=record)
    wall = time.perf_counter() - t0
    a.out.mkdir(parents=True, exist_ok=True)
    tag = (
        f"{a.seed}"
        + (f"_dt{a.dt:g}" if a.dt else "")
        + (f"_tol{a.tolerance:g}" if a.tolerance else "")
        + (f"_rec{a.gap_recovery_time:g}" if a.gap_recovery_time is not None else "")
        + ("v" if a.gap_recovery_time is not None and a.gap_recovery == "velocity" else "")
        + (f"_slop{a.gap_recovery_slop:g}" if a.gap_recovery_slop is not None else "")
        + (f"_to{a.until_eq:g}" if a.until_eq else "")
    )
    path = a.out / f"twin_{cfg.name}_{tag}.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "eq", "q_over_p_walls", "penetration"])
        w.writerows(rows)
    meta = {
        "eps": a.eps, "seed": a.seed, "dt": base.dt, "tolerance": base.tolerance,
        "gap_recovery_time": base.gap_recovery_time, "gap_recovery": base.gap_recovery,
        "gap_recovery_slop": base.gap_recovery_slop,
        "wall_s": wall,
        "deep_points_end": int((data.contacts.gap[: data.contacts.count] < -1e-4).sum()),
        "mean_radius": float(np.mean(scene.model.body_radius)), "name": cfg.name,
    }  # fmt: skip
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1))
    return path


def compare(config: str, run_path: str, path: Path) -> None:
    """Compare the rerun curve at `path` with the run's shear records as they are now."""
    cfg = load_config(config)
    si = next(k for k, s in enumerate(cfg.stages) if s.kind == "biaxial")
    meta = json.loads(path.with_suffix(".json").read_text())
    twin_rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    eq, qp, pen = twin_rows[:, 1], twin_rows[:, 2], float(twin_rows[:, 3].max())
    with read_run(run_path) as run:
        ref = run.steps[run.steps["stage_index"] == si]
        upto = ref.index[ref["eq"].to_numpy() <= eq.max() + 1e-12]
        ref_pen = max(-min(0.0, float(run.contacts(int(k))["gap"].min())) for k in upto)
        # the deep points at the run's record nearest the rerun's last strain
        last = int(ref.index[np.argmin(np.abs(ref["eq"].to_numpy() - eq[-1]))])
        ref_deep = int((run.contacts(last)["gap"] < -1e-4).sum())
    ref_eq = ref["eq"].to_numpy()
    ref_qp = ref["q_over_p_walls"].to_numpy()
    grid = ref_eq[(ref_eq >= max(eq.min(), 0.0)) & (ref_eq <= eq.max())]
    twin = np.interp(grid, eq, qp)
    mine = np.interp(grid, ref_eq, ref_qp)
    rms = float(np.sqrt(np.mean((twin - mine) ** 2)))
    top = grid.max()
    late = grid >= top * (1.0 - RESIDUAL_FRACTION)
    res_err = abs(float(twin[late].mean() - mine[late].mean()))
    rbar = meta["mean_radius"]
    slop = meta.get("gap_recovery_slop", DEFAULT_GAP_RECOVERY_SLOP)
    print(
        f"{meta['name']}: rerun (eps {meta['eps']:g} d, seed {meta['seed']}, dt "
        f"{meta['dt']:g}, tolerance {meta['tolerance']:g}, gap recovery "
        f"{meta['gap_recovery_time']:g} s, slop {slop:g} m) "
        f"against the run, {len(grid)} points "
        f"in eq [{grid.min():.3f}, {top:.3f}]: q/p(walls) RMS {rms:.4f}, residual-state "
        f"(eq >= {top * (1 - RESIDUAL_FRACTION):.3f}) error {res_err:.4f}, mean "
        f"{mine[late].mean():.4f} (run) {twin[late].mean():.4f} (rerun); largest penetration at "
        f"the records / <R> {pen / rbar:.2e} (run {ref_pen / rbar:.2e}), points deeper than "
        f"1e-4 m at the end {meta['deep_points_end']} (run {ref_deep}); "
        f"{meta['wall_s'] / 60:.1f} min; curve {path}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config")
    ap.add_argument("run")
    ap.add_argument("--eps", type=float, default=1e-8, help="perturbation / diameter")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, help="time step of the rerun (default: the config's)")
    ap.add_argument("--tolerance", type=float, help="NLGS tolerance of the rerun")
    ap.add_argument("--gap-recovery-time", type=float, help="solver.gap_recovery_time, s")
    ap.add_argument("--gap-recovery", default="position", choices=("position", "velocity"),
                    help="solver.gap_recovery (with --gap-recovery-time)")  # fmt: skip
    ap.add_argument("--gap-recovery-slop", type=float,
                    help="solver.gap_recovery_slop, m (default: the config's)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=Path("bench-results"))
    ap.add_argument("--compare", type=Path, help="only compare this saved rerun curve")
    ap.add_argument("--until-eq", type=float, help="stop the rerun at this eq (default: config)")
    a = ap.parse_args()
    path = a.compare or rerun(a)
    compare(a.config, a.run, path)


if __name__ == "__main__":
    main()

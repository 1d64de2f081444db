"""Engine benchmark: ms per step, NLGS iterations per step, contact updates per second.

The LMGC90 anchor scene (BENCHMARKS.md, "Engine speed against LMGC90";
configs/bench/anchor.yaml): N polydisperse grains (the study's size classes) in a box, zero
gravity, mu 0.4 grains / 0 walls, theta 0.5, NLGS, quad tolerance 1.666e-4, dt 2e-4,
confining stress 1e4 on the walls. Shape, size, seed and every solver setting are overrides
of that config (cdsim.config.with_overrides), checked by the schema.
Isotropic compaction from the loose lattice for `--compaction` seconds of simulated
time, then biaxial compression (top wall at 1 cm/s) for `--biaxial` steps. A contact
update is one local solve of one contact point.
The script steps the engine itself, not through the stage driver
(cdsim.protocol.driver): the anchor's walls are stress-controlled from the loose lattice
on, as in the LMGC90 runs it is compared with, which no config stage does (an isotropic
stage closes the box at a strain rate first).

    python -m scripts.bench.engine                       # 1000 disks
    python -m scripts.bench.engine --shape polygon       # 1000 pentagons
    python -m scripts.bench.engine --n 10000 --compaction 0.2 --biaxial 50
    python -m scripts.bench.engine --threads 1,2         # one thread against two
    python -m scripts.bench.engine --gap-recovery-times 0,0.05  # the projection's cost
    python -m scripts.bench.engine --shape polygon --gap-recovery-times 0,0.05 \
        --gap-recovery-slops 0,5e-5                          # the slop (m)

With `--threads 1,2` (the default is 1, the config's default) or several
`--gap-recovery-times` each phase is run from the same state once per setting
(every combination of the two), interleaved in
chunks of `--chunk` steps, so the ratio of their times is measured under the
same machine load even on a shared, noisy machine. The two settings sweep in
different orders (2 cuts the bodies in two parts), so their iteration counts
differ a little; the biaxial phase of both starts from the first setting's
compacted state.

Prints one line per phase and thread count and appends them to
bench-results/engine.csv.
"""

from __future__ import annotations

import argparse
import copy
import csv
import os
import platform
import time
from pathlib import Path

import numpy as np

from cdsim.config import Config, load_config, with_overrides
from cdsim.engine.model import with_solver
from cdsim.engine.simulate import step
from cdsim.protocol.scene import build_scene
from cdsim.protocol.stages import StageState, set_box_forces, stage_model, start_stage
from scripts import ROOT

ANCHOR = ROOT / "configs/bench/anchor.yaml"

LMGC90 = {  # ms per step, mean NLGS iterations (1000 grains, measured on this machine)
    ("disk", "isotropic"): (161.0, 1515),
    ("disk", "biaxial"): (77.0, 614),
    ("polygon", "isotropic"): (490.0, 2062),
    ("polygon", "biaxial"): (254.0, 1049),
}


def anchor_config(shape: str = "disk", n: int = 1000, seed: int = 1,
                  overrides: dict | None = None) -> Config:  # fmt: skip
    """The anchor scene's config for a shape, size and seed, and more overrides by dotted
    key (``{"solver.relaxation": 1.3, "gravity": [0, -9.81]}``)."""
    over = {"sample.shape": shape, "sample.count": n, "seed": seed}
    over |= {"sample.sides": 5} if shape == "polygon" else {}
    return with_overrides(load_config(ANCHOR), over | (overrides or {}))


def build(config: Config):  # noqa: ANN201
    """The anchor scene of a config: (model, data on the loose lattice, wall masses)."""
    scene = build_scene(config)
    return scene.model, scene.data, scene.wall_mass


def phase(model, data, steps: int, sigma0: float, config: Config, variants=((1, 0.0, 0.0),),
          chunk: int = 10):  # fmt: skip
    """Run `steps` steps once per variant (solver.threads, solver.gap_recovery_time,
    solver.gap_recovery_slop: overrides of ``config``), interleaved by chunks; one result
    dict each.

    Returns ({variant: result}, the first run's final data).
    """
    runs = {
        (t, rec_t, slop): (
            with_solver(model, with_overrides(config, {
                "solver.threads": t, "solver.gap_recovery_time": rec_t,
                "solver.gap_recovery_slop": slop}).solver),
            copy.deepcopy(data),
        )
        for t, rec_t, slop in variants
    }  # fmt: skip
    keys = tuple(runs)
    rec = {t: ([], [], []) for t in keys}
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        for t, (m, d) in runs.items():
            its, ncs, times = rec[t]
            for _ in range(n):
                set_box_forces(m, d, sigma0)
                t0 = time.perf_counter()
                step(m, d)
                times.append(time.perf_counter() - t0)
                its.append(d.iterations)
                ncs.append(d.contacts.count)
        done += n
    return {t: _summary(*rec[t]) for t in keys}, runs[keys[0]][1]


def _summary(its, ncs, times):
    its, ncs, times = np.array(its), np.array(ncs), np.array(times)
    updates = float(np.sum(its * ncs))
    return {
        "ms_per_step_mean": 1e3 * times.mean(),
        "ms_per_step_median": 1e3 * float(np.median(times)),
        "iterations_mean": its.mean(),
        "contacts_mean": ncs.mean(),
        "updates_per_s": updates / times.sum(),
        "ns_per_update": 1e9 * times.sum() / max(updates, 1.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shape", default="disk", choices=["disk", "polygon"])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--dt", type=float, help="solver.dt (default: the anchor config's)")
    ap.add_argument("--tol", type=float, help="solver.tolerance (default: the anchor config's)")
    ap.add_argument("--compaction", type=float, default=0.6, help="simulated seconds")
    ap.add_argument("--biaxial", type=int, default=300, help="steps")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--relaxation", type=float, help="solver.relaxation, NLGS's omega")
    ap.add_argument("--threads", default="1", help="comma-separated solver.threads (1, 2)")
    ap.add_argument("--gap-recovery-times", default="0",
                    help="comma-separated solver.gap_recovery_time, s (0: off; position "
                         "projection otherwise)")  # fmt: skip
    ap.add_argument("--gap-recovery-slops", default="0",
                    help="comma-separated solver.gap_recovery_slop, m")  # fmt: skip
    ap.add_argument("--chunk", type=int, default=10, help="steps per interleaved chunk")
    ap.add_argument("--out", default="bench-results/engine.csv")
    a = ap.parse_args()
    variants = tuple(
        (int(t), float(r), float(s)) for t in a.threads.split(",")
        for r in a.gap_recovery_times.split(",") for s in a.gap_recovery_slops.split(",")
        if float(r) > 0 or float(s) == 0  # a slop without the projection is the same run
    )  # fmt: skip
    given = {"solver.dt": a.dt, "solver.tolerance": a.tol, "solver.relaxation": a.relaxation}
    cfg = anchor_config(a.shape, a.n, a.seed, {k: v for k, v in given.items() if v is not None})
    a.dt, a.tol, a.relaxation = cfg.solver.dt, cfg.solver.tolerance, cfg.solver.relaxation
    iso, shear = (next(s for s in cfg.stages if s.kind == k) for k in ("isotropic", "biaxial"))
    model, data, wall_mass = build(cfg)
    # compile outside the timings
    m_iso = stage_model(model, "isotropic", wall_mass, 1)
    start_stage(m_iso, data, "isotropic", StageState(), 0.0)
    step(m_iso, data)
    rows = []
    n_iso = int(round(a.compaction / a.dt))
    res, data = phase(m_iso, data, n_iso, iso.confining_stress, cfg, variants, a.chunk)
    rows += [("isotropic", n_iso, t, r) for t, r in res.items()]
    m_bi = stage_model(model, "biaxial", wall_mass)
    start_stage(m_bi, data, "biaxial", StageState(), shear.velocity)
    res, data = phase(m_bi, data, a.biaxial, shear.confining_stress, cfg, variants, a.chunk)
    rows += [("biaxial", a.biaxial, t, r) for t, r in res.items()]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    header = ["shape", "n", "dt", "tol", "relaxation", "phase", "steps", "ms_per_step_mean",
              "ms_per_step_median", "iterations_mean", "contacts_mean", "updates_per_s",
              "ns_per_update", "lmgc90_ms", "speedup", "host", "threads",
              "gap_recovery_time", "gap_recovery_slop"]  # fmt: skip
    if os.path.exists(a.out):
        with open(a.out, newline="") as f:
            if next(csv.reader(f), None) != header:  # an older layout: keep it aside
                os.replace(a.out, a.out + ".old")
    new = not os.path.exists(a.out)
    base = {ph: r["ms_per_step_mean"] for ph, _, t, r in rows if t == variants[0]}
    t0, r0, s0 = variants[0]
    with open(a.out, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(header)
        for ph, steps, t, r in rows:
            ref = LMGC90.get((a.shape, ph)) if a.n == 1000 else None
            speed = ref[0] / r["ms_per_step_mean"] if ref else float("nan")
            vs = base[ph] / r["ms_per_step_mean"]
            print(
                f"{a.shape:7s} n={a.n:6d} w={a.relaxation:.2f} {ph:9s} steps={steps:5d} "
                f"t={t[0]} T={t[1]:g} slop={t[2]:g} "
                f"{r['ms_per_step_mean']:8.2f} ms/step (median {r['ms_per_step_median']:.2f}) "
                f"it={r['iterations_mean']:7.1f} contacts={r['contacts_mean']:8.1f} "
                f"{r['updates_per_s']:.3e} updates/s ({r['ns_per_update']:.1f} ns)"
                + (f"  LMGC90 {ref[0]:.0f} ms, {ref[1]} it -> x{speed:.2f}" if ref else "")
                + (f"  ({vs:.2f}x t={t0} T={r0:g} slop={s0:g})" if t != variants[0] else "")
            )
            w.writerow([a.shape, a.n, a.dt, a.tol, a.relaxation, ph, steps, r["ms_per_step_mean"],
                        r["ms_per_step_median"], r["iterations_mean"], r["contacts_mean"],
                        r["updates_per_s"], r["ns_per_update"], ref[0] if ref else "",
                        speed, platform.node(), t[0], t[1], t[2]])  # fmt: skip


if __name__ == "__main__":
    main()

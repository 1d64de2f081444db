"""Isotropic compaction benchmark: the homothetic relaxation of phase 0 against none.

The study's compaction (configs/pentagons.yaml and configs/disks.yaml, same solver and
stage settings) of an N-grain sample, run once per `--relaxation-times` value from the
same generated lattice: 0 leaves the grains to the walls (the moving walls heat the loose
lattice into a granular gas), 0.01 s is the default drag toward the box's homothetic
field (`cdsim.protocol.stages.relax_to_homothetic`). For each run: wall time, the step where
stress control (phase 1) began, how the stage ended (equilibrium or max_duration) and
when, the mean and largest NLGS sweeps per step in each phase, and the packing at the
end: solid fraction, aspect ratio, q/p and the largest relative gap of a wall stress to
sigma0.

    python -m scripts.bench.compaction                       # 1000 pentagons and disks
    python -m scripts.bench.compaction --shape polygon --n 4000
    python -m scripts.bench.compaction --relaxation-times 0,0.003,0.01,0.03
    python -m scripts.bench.compaction --shape polygon --n 4000 --rate-scales 0.5,1,2 \
        --gap-recovery-time 0.05 --gap-recovery-slop 1e-4 --trace

`--rate-scales` multiplies phase 0's auto strain rate (`strain_rate`); `--trace` writes
each run's per-step solid fraction, sweeps, contacts and wall stresses.

Runs are sequential (one core); numba compiles before the first timed run. Prints a line
per run and appends them to bench-results/compaction.csv.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from cdsim.config import DEFAULT_STRESS_CONTROL_FROM, parse_text, with_overrides
from cdsim.engine.simulate import kinetic_energy
from cdsim.protocol.driver import run_stages
from cdsim.protocol.scene import build_scene
from cdsim.protocol.stages import auto_strain_rate, box_dimensions, wall_loads, wall_stresses

SIGMA0 = 1.0e4
TRACE_COLUMNS = (
    "step", "phase", "solid_fraction", "sweeps", "contacts",
    "sxx_over_sigma0", "syy_over_sigma0", "kinetic_energy", "wall_s",
)  # fmt: skip

# the solver's tolerance and theta are the schema's defaults (cdsim/config/schema.py)
CONFIG = """
name: bench-compaction
seed: {seed}
density: 2600.0
friction: {{grain_grain: 0.4, grain_wall: 0.0}}
sample:
  shape: {shape}
{sides}  count: {n}
  size_classes:
    - {{diameter: 0.025, fraction: 0.50}}
    - {{diameter: 0.0375, fraction: 0.34}}
    - {{diameter: 0.05, fraction: 0.16}}
  aspect_ratio: 2.0
  wall_mass: auto
solver: {{dt: {dt}, max_iterations: 2000,
         gap_recovery_time: {recovery}, gap_recovery_slop: {slop}}}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: {max_duration}
    relaxation_time: {tau}
    until: {{kinetic_energy: 1.0e-6, stress_error: 0.01, checks: 10, check_every: 50}}
output: {{every: 1000000}}
"""


def compact(
    shape: str, n: int, seed: int, dt: float, tau: float, max_duration: float,
    recovery: float = 0.0, slop: float = 0.0, rate_scale: float = 1.0,
    trace: str | None = None, phase1_stress: float = DEFAULT_STRESS_CONTROL_FROM,
) -> dict:  # fmt: skip
    """One compaction; `rate_scale` multiplies the auto strain rate of phase 0.

    `phase1_stress`: stress control begins once both moving walls carry this x sigma0
    (the stage's `stress_control_from`).

    `trace`: a CSV path that gets one row per step (phase, solid fraction, sweeps,
    contacts, the wall stresses sxx and syy over sigma0, kinetic energy, wall time).
    """
    text = CONFIG.format(
        seed=seed, shape=shape, sides="  sides: 5\n" if shape == "polygon" else "", n=n,
        dt=dt, tau=tau, max_duration=max_duration, recovery=recovery, slop=slop,
    )  # fmt: skip
    cfg = parse_text(text, source="bench-compaction.yaml")
    scene = build_scene(cfg)
    model, data = scene.model, scene.data
    rate = rate_scale * auto_strain_rate(model, *box_dimensions(data))  # the loose box's
    cfg = with_overrides(cfg, {"stages.compaction.strain_rate": rate,
                               "stages.compaction.stress_control_from": phase1_stress})  # fmt: skip
    its = {0: [], 1: []}
    grain_area = float(model.body_mass.sum()) / model.density  # mass = density x area
    rows: list[tuple] = []

    def record(run, p):  # noqa: ANN001
        phase = run.state.phase
        its[phase].append(p.iterations)
        if trace is not None:
            rows.append((
                p.step, phase, grain_area / (p.width * p.height), p.iterations, p.n_contacts,
                p.sxx_walls / SIGMA0, p.syy_walls / SIGMA0, p.kinetic_energy,
                time.perf_counter() - t0,
            ))  # fmt: skip

    t0 = time.perf_counter()
    st = run_stages(cfg, scene, every=1, on_record=record)
    wall = time.perf_counter() - t0
    if trace is not None:
        Path(trace).parent.mkdir(parents=True, exist_ok=True)
        with open(trace, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(TRACE_COLUMNS)
            w.writerows(rows)
    width, height = box_dimensions(data)
    loads = wall_loads(data, width, height)
    sxx, syy = wall_stresses(data, width, height)

    def stats(a):
        return (float(np.mean(a)), int(np.max(a))) if a else (math.nan, 0)

    return {
        "shape": shape, "n": n, "seed": seed, "dt": dt, "relaxation_time": tau,
        "wall_s": wall, "steps": st.steps, "phase1_step": len(its[0]),
        "reason": st.reason, "end_time": data.time,
        "sweeps_phase0_mean": stats(its[0])[0], "sweeps_phase0_max": stats(its[0])[1],
        "sweeps_phase1_mean": stats(its[1])[0], "sweeps_phase1_max": stats(its[1])[1],
        "solid_fraction": grain_area / (width * height), "h_over_l": height / width,
        "q_over_p": abs(syy - sxx) / (sxx + syy),
        "stress_error": max(abs(s / SIGMA0 - 1.0) for s in loads),
        "gap_recovery_time": recovery, "gap_recovery_slop": slop, "rate_scale": rate_scale,
        "phase1_stress": phase1_stress,
        "kinetic_ratio": kinetic_energy(model, data) / (SIGMA0 * width * height),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shape", default="polygon,disk", help="comma-separated: polygon, disk")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--max-duration", type=float, default=20.0, help="s of simulated time")
    ap.add_argument("--relaxation-times", default="0,0.01", help="comma-separated, s")
    ap.add_argument("--gap-recovery-time", type=float, default=0.0,
                    help="solver.gap_recovery_time, s (0: Moreau's law)")  # fmt: skip
    ap.add_argument("--gap-recovery-slop", type=float, default=0.0,
                    help="solver.gap_recovery_slop, m")  # fmt: skip
    ap.add_argument("--rate-scales", default="1",
                    help="comma-separated multiples of phase 0's auto strain rate")  # fmt: skip
    ap.add_argument("--phase1-stresses", default=str(DEFAULT_STRESS_CONTROL_FROM),
                    help="comma-separated: stress control from this x sigma0")  # fmt: skip
    ap.add_argument("--trace", action="store_true",
                    help="per-step CSV: bench-results/compaction_trace_*.csv")  # fmt: skip
    ap.add_argument("--out", default="bench-results/compaction.csv")
    a = ap.parse_args()
    compact("disk", 30, 1, a.dt, 0.01, 0.05)  # compile outside the timings
    compact("polygon", 30, 1, a.dt, 0.01, 0.05)
    rows = []
    for shape in a.shape.split(","):
        for tau, scale, p1 in itertools.product(
            [float(x) for x in a.relaxation_times.split(",")],
            [float(x) for x in a.rate_scales.split(",")],
            [float(x) for x in a.phase1_stresses.split(",")],
        ):
            tag = (f"{shape}_{a.n}_s{a.seed}_tau{tau:g}_rate{scale:g}_p1{p1:g}"
                   f"_T{a.gap_recovery_time:g}_slop{a.gap_recovery_slop:g}")  # fmt: skip
            trace = f"bench-results/compaction_trace_{tag}.csv" if a.trace else None
            r = compact(
                shape, a.n, a.seed, a.dt, tau, a.max_duration, a.gap_recovery_time,
                a.gap_recovery_slop, scale, trace, p1,
            )  # fmt: skip
            rows.append(r)
            print(
                f"{shape:7s} n={r['n']} seed={r['seed']} tau={tau:g} s: {r['wall_s']:7.1f} s wall,"
                f" phase 1 from step {r['phase1_step']}, {r['reason']} at t = "
                f"{r['end_time']:.2f} s ({r['steps']} steps); sweeps phase 0 mean "
                f"{r['sweeps_phase0_mean']:.0f} max {r['sweeps_phase0_max']}, phase 1 mean "
                f"{r['sweeps_phase1_mean']:.0f} max {r['sweeps_phase1_max']}; phi "
                f"{r['solid_fraction']:.4f} h/l {r['h_over_l']:.3f} q/p {r['q_over_p']:.4f} "
                f"stress error {r['stress_error']:.4f} KE/(sigma0 A) {r['kinetic_ratio']:.2e} "
                f"(recovery {r['gap_recovery_time']:g} s, slop {r['gap_recovery_slop']:g} m, "
                f"rate x{r['rate_scale']:g}, phase 1 from {p1:g} sigma0)",
                flush=True,
            )
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    header = list(rows[0]) + ["host"]
    new = not os.path.exists(a.out)
    with open(a.out, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(header)
        for r in rows:
            w.writerow(list(r.values()) + [platform.node()])


if __name__ == "__main__":
    main()

"""Does a sweep's cost per point update grow with the number of points (the cache)?

From a record of a run file (`cdsim run CONFIG`), one step of the biaxial stage is
prepared as the engine prepares it (predict, detect, prepare, free velocity, warm start,
the warm-start impulses applied), then the one-part NLGS kernel
(`cdsim.engine.solver.nlgs_one_part`, solver.threads 1) sweeps the first n grain-grain
points in sweep order, a fixed number of sweeps (tolerance 0), from the same start each
repeat. Prints the median ns per point update for each n: a working set that outgrows
the caches shows as a rise with n.

    python -m scripts.bench.sweep_points configs/pentagons.yaml RUN.h5 --record -1 --sweeps 20
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cdsim import read_run
from cdsim.config import load_config
from cdsim.engine import simulate, solver
from cdsim.protocol.stages import set_box_forces, stage_model, start_stage
from cdsim.run import build_scene, restore_state
from scripts.lab.export_problem import add_record_arguments

PREPARE = ("predict", "detect", "prepare", "free_velocity", "warm_start")  # step()'s first stages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_record_arguments(ap)
    ap.add_argument("--sweeps", type=int, default=20, help="sweeps per timing")
    ap.add_argument("--repeat", type=int, default=5, help="timings per size (median)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[1000, 2000, 5000, 10000, 20000],
                    help="numbers of points; all the grain-grain points are added")  # fmt: skip
    a = ap.parse_args()
    assert tuple(simulate.STAGES[: len(PREPARE)]) == PREPARE
    cfg = load_config(a.config)
    scene = build_scene(cfg)
    with read_run(a.run) as run:
        k = a.record if a.record >= 0 else len(run) - 1
        st = restore_state(scene.data, run.state(k))
    shear = next(s for s in cfg.stages if s.kind == "biaxial")
    model = stage_model(scene.model, "biaxial", scene.wall_mass)
    data = scene.data
    start_stage(model, data, "biaxial", st, shear.velocity)
    set_box_forces(model, data, shear.confining_stress)
    for name in PREPARE:
        getattr(simulate, name)(model, data)
    work = data.work.solver
    if not work.one_part:
        ap.error("the config sweeps in two parts (solver.threads 2): give one with threads 1")
    nc = data.contacts.count
    bodies = simulate.gather_bodies(model, data, work)
    walls = (data.wall_vx, data.wall_vy, model.wall_nx, model.wall_ny, model.wall_inv_mass)
    solver.apply_impulses(nc, *work.pts[:8], work.rn, work.rt, *bodies, *walls)
    opts = simulate.solve_options(model, tol=0.0, max_iter=a.sweeps)
    n_grain = int(work.bounds[1])

    def ns_per_update(n: int) -> float:
        bounds = work.bounds.copy()
        bounds[1:] = n  # grain-grain points [0, n), no wall point
        times = []
        for _ in range(a.repeat):
            rn, rt = work.rn.copy(), work.rt.copy()
            v = tuple(x.copy() for x in bodies)
            w = tuple(x.copy() for x in walls)
            t0 = time.perf_counter()
            it, _, _ = solver.nlgs_one_part(bounds, work.pts, work.fac, rn, rt, v, w, opts)
            times.append((time.perf_counter() - t0) / (it * n))
        return 1e9 * float(np.median(times))

    ns_per_update(min(1000, n_grain))  # compile outside the timings
    print(f"record {k}: {model.n_bodies} grains, {nc} points ({n_grain} grain-grain)")
    for n in sorted({min(s, n_grain) for s in a.sizes} | {n_grain}):
        print(f"{n:7d} points: {ns_per_update(n):6.1f} ns per point update")


if __name__ == "__main__":
    main()

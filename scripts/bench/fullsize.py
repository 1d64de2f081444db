"""Time per step of a full-size sample in biaxial compression, from a run file's state.

Restores the engine state of a record of RUN.h5 (made by `cdsim run CONFIG`, for
example interrupted during or after compaction), switches to the biaxial stage of the
config and times `--steps` steps. Prints ms per step, NLGS iterations and contact points,
and the estimated time of the whole biaxial stage at the config's dt (to eq = until.eq,
from the mean height reduction e1 ~ eq / 1.5 assumed for a dilatant packing).

    python -m scripts.bench.fullsize configs/disks.yaml runs/disks.h5 --steps 30
    python -m scripts.bench.fullsize configs/disks.yaml runs/disks.h5 --record 100 --stages

--record K starts from record K (default: the last); a record of the shear stage
restarts the biaxial stage from that state, which is what the shear's steps cost.
--set KEY=VALUE ... overrides the config through the schema (``solver.method=nncg``).
--stages also times each named stage of `simulate.step` (the same calls, in the same
order) and prints where a step's time goes.

The steps run through the stage driver (:func:`cdsim.protocol.driver.run_stages`, the loop
of `cdsim run`: its wall drive, guards and records, timed from one step's end to the
next); --stages steps the engine itself, stage by stage, since the driver cannot time
inside a step.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import yaml

from cdsim import read_run
from cdsim.config import load_config, with_overrides
from cdsim.engine import simulate
from cdsim.protocol.driver import run_stages
from cdsim.protocol.stages import box_dimensions, set_box_forces, stage_model, start_stage
from cdsim.run import build_scene, restore_state
from scripts.lab.export_problem import add_record_arguments


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_record_arguments(ap)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--stages", action="store_true", help="time each stage of a step")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides, e.g. solver.method=nncg (schema-checked)")  # fmt: skip
    a = ap.parse_args()
    cfg = load_config(a.config)
    if a.set:
        pairs = [kv.split("=", 1) for kv in a.set]
        if any(len(p) != 2 for p in pairs):
            ap.error("--set takes KEY=VALUE pairs")
        cfg = with_overrides(cfg, {k: yaml.safe_load(v) for k, v in pairs})
    scene = build_scene(cfg)
    with read_run(a.run) as run:
        k = a.record if a.record >= 0 else len(run) - 1
        st = restore_state(scene.data, run.state(k))
        print(f"record {k}: step {scene.data.step}, stage {run.steps['stage'].iloc[k]}")
    shear = next(s for s in cfg.stages if s.kind == "biaxial")
    model = stage_model(scene.model, "biaxial", scene.wall_mass)
    data = scene.data
    times, its, ncs = [], [], []
    if a.stages:
        start_stage(model, data, "biaxial", st, shear.velocity)
        split = time_stages(model, data, shear.confining_stress, a.steps, times, its, ncs)
    else:  # a shear record continues its stage; any other starts the shear from it
        last = [time.perf_counter()]

        def on_step(r) -> bool:
            now = time.perf_counter()
            times.append(now - last[0])
            its.append(r.data.iterations)
            ncs.append(r.data.contacts.count)
            last[0] = now
            return len(times) > a.steps

        run_stages(cfg, scene, state=st, stages=[shear.name], on_step=on_step)
    times, its, ncs = np.array(times[1:]), np.array(its[1:]), np.array(ncs[1:])
    if a.stages:
        total = sum(float(np.sum(v[1:])) for v in split.values())
        for name, v in split.items():
            t = np.array(v[1:])
            print(f"  {name:20s} {1e3 * t.mean():8.3f} ms/step  {100 * t.sum() / total:5.1f} %")
    report(cfg, model, data, shear, a.steps, times, its, ncs)


def time_stages(model, data, sigma0: float, steps: int, times: list, its: list, ncs: list) -> dict:
    """Step the biaxial stage's engine ``steps`` + 1 times, each named stage of
    `simulate.step` timed on its own (the wall forces set first, as the stage does);
    appends each step's time, sweeps and contact points, returns the stages' times."""
    # simulate.step's stages, in its order (timed one by one with --stages)
    stages = tuple(getattr(simulate, name) for name in simulate.STAGES)
    split = {f.__name__: [] for f in (set_box_forces, *stages)}
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        set_box_forces(model, data, sigma0)
        split["set_box_forces"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for f in stages:
            t1 = time.perf_counter()
            f(model, data)
            split[f.__name__].append(time.perf_counter() - t1)
        data.time += model.dt
        data.step += 1
        times.append(time.perf_counter() - t0)
        its.append(data.iterations)
        ncs.append(data.contacts.count)
    return split


def report(cfg, model, data, shear, steps: int, times, its, ncs) -> None:
    """Print the steps' medians and the estimated time of the shear to its eq."""
    width, height = box_dimensions(data)
    eq = shear.until.eq or 0.4
    e1 = eq / 1.5
    duration = height * (1 - math.exp(-e1)) / shear.velocity
    nsteps = duration / model.dt
    ms = 1e3 * float(np.median(times))
    print(
        f"{cfg.name}: {model.n_bodies} grains, {ncs.mean():.0f} contact points, "
        f"{its.mean():.0f} NLGS it/step, {ms:.0f} ms/step (median of {steps}), "
        f"{np.sum(its * ncs) / times.sum():.3e} updates/s"
    )
    print(
        f"biaxial to eq = {eq}: ~{duration:.0f} s simulated = {nsteps:.0f} steps at dt "
        f"{model.dt:g} -> ~{nsteps * ms / 3.6e6:.1f} h at this rate"
    )


if __name__ == "__main__":
    main()

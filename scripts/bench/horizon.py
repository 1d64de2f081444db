"""A short stretch of a shear at two solver settings from one state: does a step's error last?

A step solved loosely is off the converged solution of that step (scripts/bench/methods.py),
but the next step starts from its impulses, so in a run the solve goes on from step to step.
This takes the state of record K of RUN.h5 (scripts/lab/export_problem.py's record_step) and runs
--steps steps of the biaxial stage from it with each setting (bench_methods.py's names:
``configs``, ``METHOD+OMEGA@TOL`` on the natural-map residual), the box's forces set before
every step as the stage driver does. Per setting it prints the mean over the stretch of the
walls' q/p and stresses, the sweeps and ms per step, and, against the first setting (the
reference, e.g. a tight solve), the mean and rms over the steps of the difference of the walls'
q/p and forces, and how far the grains have moved apart at the end (rms over grains, in mean
diameters).

A setting may end in ``^A`` (e.g. ``configs^0.5``): its warm start extrapolated from the last
two steps, r0 = r_n + A (r_n - r_{n-1}) at every point matched in both (by contact key, as the
engine matches one step), then projected on the point's Coulomb cone (r_n >= 0,
|r_t| <= mu r_n); a point matched in one step only keeps the engine's warm start
(:func:`extrapolate_impulses`).

    python -m scripts.bench.horizon CONFIG RUN.h5 --record -3 --steps 200 \\
        --settings nncg+1.3@1e-7 configs nlgs@1e-4 configs^0.5
"""

from __future__ import annotations

import argparse
import copy
import sys
import time

import numpy as np

from cdsim.config import load_config
from cdsim.engine import simulate, solver
from cdsim.engine.model import with_solver
from cdsim.protocol.stages import set_box_forces
from scripts.bench.methods import setting_config, walls_q_over_p
from scripts.lab.export_problem import add_record_arguments, record_config, record_step


def extrapolate_impulses(model, d, before, alpha: float) -> tuple:  # noqa: ANN001
    """Step n's stored impulses (the next warm start's source) moved to r_n + alpha (r_n -
    r_{n-1}) where step n-1 (before: its (key, rn, rt)) has the point, on the point's Coulomb
    cone (r_n >= 0, |r_t| <= mu r_n); the engine's warm start then matches them as it matches
    any step's. Returns step n's own (key, rn, rt), the next call's before."""
    key, rn, rt = d.contact_key, d.contact_rn, d.contact_rt
    stored = (key.copy(), rn.copy(), rt.copy())
    if before is None:
        return stored
    n = key.size
    assert d.contacts.count == n, "the stored impulses are not the contacts' of the last step"
    rank = np.argsort(key, kind="stable")
    old = np.argsort(before[0], kind="stable")
    old_key = before[0][old]
    rn1, rt1, hit, ones = np.empty(n), np.empty(n), np.empty(n), np.ones(old.size)
    solver.warm_start(key, n, rank, old_key, before[1][old], before[2][old], rn1, rt1)
    solver.warm_start(key, n, rank, old_key, ones, ones, hit, np.empty(n))  # 1 where matched
    both = hit > 0.5
    mu = np.where(d.contacts.j[:n] < 0, model.friction_grain_wall, model.friction_grain_grain)
    e_n = np.maximum(np.where(both, rn + alpha * (rn - rn1), rn), 0.0)
    d.contact_rt = np.clip(np.where(both, rt + alpha * (rt - rt1), rt), -mu * e_n, mu * e_n)
    d.contact_rn = e_n
    return stored


def stretch(model, data, steps: int, sigma0: float, alpha: float = 0.0) -> dict:
    """Per-step wall forces, q/p, sweeps and seconds over `steps` steps from data (copied);
    alpha > 0: the warm start extrapolated (:func:`extrapolate_impulses`)."""
    d = copy.deepcopy(data)
    out = {"f": [], "qp": [], "sweeps": [], "sec": []}
    before = None
    for _ in range(steps):
        set_box_forces(model, d, sigma0)
        t0 = time.perf_counter()
        if alpha:
            before = extrapolate_impulses(model, d, before, alpha)
        simulate.step(model, d)
        out["sec"].append(time.perf_counter() - t0)
        out["f"].append(d.wall_reaction.copy())
        out["qp"].append(walls_q_over_p(d))
        out["sweeps"].append(d.iterations)
    out["x"] = np.column_stack([d.body_x, d.body_y])
    return {k: np.asarray(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_record_arguments(ap, -3)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--settings", nargs="+", default=["nncg+1.3@1e-7", "configs", "nlgs@1e-4"])
    ap.add_argument("--cap", type=int, default=2000, help="sweeps cap of the settings")
    ap.add_argument("--reference-cap", type=int, default=40000, help="the first setting's")
    a = ap.parse_args()
    cfg = load_config(a.config)
    sigma0 = next(s for s in cfg.stages if s.kind == "biaxial").confining_stress
    model, data, info = record_step(a.config, a.run, a.record)
    if info.get("kind") != "biaxial":
        sys.exit(f"record {a.record} is not in a biaxial stage ({info})")
    simulate.step(model, copy.deepcopy(data))  # compile, caches warm
    d_mean = float(2.0 * model.body_radius.mean())
    config = record_config(a.config)
    runs, caps = {}, {}
    for k, s in enumerate(a.settings):
        name, _, alpha = s.partition("^")
        solver_spec = setting_config(config, name, a.reference_cap if k == 0 else a.cap).solver
        caps[s] = solver_spec.max_iterations  # the cap its solve stops at (configs: its own)
        runs[s] = stretch(with_solver(model, solver_spec), data, a.steps, sigma0,
                          float(alpha or 0.0))  # fmt: skip
    ref = runs[a.settings[0]]
    print(f"record {a.record} (step {info.get('step')}): {a.steps} steps; reference "
          f"{a.settings[0]}")  # fmt: skip
    print("| setting | sweeps/step | at the cap | ms/step | mean q/p | mean q/p - ref | "
          "rms q/p - ref | rms wall force - ref (/ ref) | "
          "grains apart at the end (rms, <d>) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    fscale = np.sqrt(np.mean(np.sum(ref["f"] ** 2, axis=(1, 2))))
    for s, r in runs.items():
        dq = r["qp"] - ref["qp"]
        df = np.sqrt(np.mean(np.sum((r["f"] - ref["f"]) ** 2, axis=(1, 2)))) / fscale
        apart = np.sqrt(np.mean(np.sum((r["x"] - ref["x"]) ** 2, axis=1))) / d_mean
        capped = float(np.mean(r["sweeps"] >= caps[s]))
        print(f"| {s} | {r['sweeps'].mean():.0f} | {100 * capped:.0f} % | "
              f"{1e3 * r['sec'].mean():.1f} | {r['qp'].mean():.4f} | {dq.mean():+.4f} | "
              f"{np.sqrt(np.mean(dq**2)):.4f} | {df:.3f} | {apart:.2e} |")  # fmt: skip


if __name__ == "__main__":
    main()

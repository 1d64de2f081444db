"""Stage drivers: a stress-controlled wall is steady, and the stopping rules hold."""

from __future__ import annotations

import numpy as np
import pytest

from cdsim.config import parse_text
from cdsim.run import build_scene
from cdsim.simulate import step
from cdsim.stages import (
    RIGHT,
    TOP,
    StageState,
    box_dimensions,
    run_stage,
    set_box_forces,
    stage_model,
    start_stage,
)

SIGMA0 = 1.0e4

CONFIG = """
name: steady-wall
seed: 5
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 120
  size_classes:
    - {diameter: 0.025, fraction: 0.5}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 5000}
stages:
  - {name: compaction, kind: isotropic, confining_stress: 1.0e4, max_duration: 6.0,
     until: {checks: 5, check_every: 20}}
output: {every: 1000000}
"""


@pytest.fixture(scope="module", params=[1.0, 0.1])
def compacted(request):
    """A compacted packing; the wall mass is the auto one (10 x grain density x side x <d>)
    or ten times lighter, i.e. a wall of the grains' density, the case that chattered in
    LMGC90 (PROTOCOL.md). The imposed force enters v_free and the wall's 1/M enters W_nn,
    so the wall and its contacts are solved together, implicitly."""
    cfg = parse_text(CONFIG, source="steady.yaml")
    scene = build_scene(cfg)
    scene.wall_mass = scene.wall_mass * request.param
    st = StageState()
    model0 = stage_model(scene.model, "isotropic", scene.wall_mass, 0)
    start_stage(model0, scene.data, "isotropic", st, 0.0)
    u = cfg.stages[0].until
    run_stage(
        scene.model, scene.data, name="compaction", kind="isotropic", state=st,
        every=10**9, on_record=lambda p, s: None, confining_stress=SIGMA0, max_duration=6.0,
        kinetic_tol=u.kinetic_energy, stress_tol=u.stress_error, checks=u.checks,
        check_every=u.check_every, wall_mass=scene.wall_mass,
    )  # fmt: skip
    return scene, st


def test_compaction_reaches_equilibrium_before_the_cap(compacted):
    _, st = compacted
    assert st.done and st.reason == "equilibrium reached"
    assert st.phase == 1


def test_stress_controlled_walls_stay_steady(compacted):
    scene, _ = compacted
    model = stage_model(scene.model, "isotropic", scene.wall_mass, 1)
    data = scene.data
    right, top, speed = [], [], []
    for _ in range(400):
        set_box_forces(model, data, SIGMA0)
        step(model, data)
        width, height = box_dimensions(data)
        right.append(-data.wall_reaction[RIGHT, 0] / (SIGMA0 * height))
        top.append(-data.wall_reaction[TOP, 1] / (SIGMA0 * width))
        speed.append(max(abs(data.wall_vx[RIGHT]), abs(data.wall_vy[TOP])))
    right, top = np.array(right), np.array(top)
    # in contact on every step (no chatter), reaction steady at sigma0 x length
    assert right.min() > 0.9 and top.min() > 0.9
    assert right.max() < 1.1 and top.max() < 1.1
    assert abs(right.mean() - 1) < 0.01 and abs(top.mean() - 1) < 0.01
    # and at rest: it moves less than 1e-4 grain diameters per step
    assert max(speed) * model.dt < 1e-4 * 0.025


FAST_SHEAR = """
name: fast-shear
seed: 2
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 40
  size_classes:
    - {diameter: 0.025, fraction: 0.6}
    - {diameter: 0.03, fraction: 0.4}
solver: {dt: 1.0e-3}
stages:
  - {name: compaction, kind: isotropic, confining_stress: 1.0e4, max_duration: 2.0,
     until: {checks: 3, check_every: 20}}
  - {name: shear, kind: biaxial, confining_stress: 1.0e4, velocity: %s,
     until: {e1: 0.004}}
output: {every: 10}
"""


@pytest.mark.parametrize("velocity, warns", [(0.01, False), (1.0, True)])
def test_inertia_number_is_recorded_and_a_fast_shear_warns(tmp_path, capsys, velocity, warns):
    from cdsim import read_run
    from cdsim.run import run_config

    cfg = parse_text(FAST_SHEAR % velocity, source="fast.yaml")
    run_config(cfg, tmp_path / "f.h5")
    err = capsys.readouterr().err
    with read_run(tmp_path / "f.h5") as run:
        s = run.steps
        shear = s[s["stage"] == "shear"]
        inertia = shear["inertia_number"].to_numpy()
        # I = (v / h) <d> sqrt(rho / p), GDR MiDi form
        d = 0.6 * 0.025 + 0.4 * 0.03
        p = 0.5 * (shear["sxx_walls"] + shear["syy_walls"]).to_numpy()
        expected = velocity / shear["height"].to_numpy() * d * np.sqrt(2600.0 / p)
        assert np.allclose(inertia, expected, rtol=0.02)
        # the e1 stopping rule: stops on the first step past it
        last = shear.iloc[-1]
        assert 0.004 <= last["e1"] < 0.004 + 1.5 * velocity * 1e-3 / last["height"]
    assert ("not quasi-static" in err) == warns

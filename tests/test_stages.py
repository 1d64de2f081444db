"""Stage drivers: a stress-controlled wall is steady, and the stopping rules hold."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import BOX, DELETE, STUDY_SIZES
from scenes import scene as yaml_scene

from cdsim.config import IsotropicStage, IsotropicUntil, parse_text
from cdsim.engine.simulate import step
from cdsim.protocol import stages
from cdsim.protocol.stages import (
    BOTTOM,
    JAMMED_SHARE,
    LEFT,
    RIGHT,
    TOP,
    StageState,
    box_dimensions,
    jammed_share,
    relax_to_homothetic,
    run_stage,
    set_box_forces,
    stage_model,
    start_stage,
)
from cdsim.run import build_scene

SIGMA0 = 1.0e4

CONFIG = yaml_scene(BOX, {
    "name": "steady-wall", "sample.count": 120, "sample.size_classes": STUDY_SIZES,
    "solver": {"dt": 1.0e-3, "tolerance": 1.666e-4, "max_iterations": 5000},
    "stages.shear": DELETE, "stages.compaction.max_duration": 6.0,
    "stages.compaction.until": {"checks": 5, "check_every": 20}, "output.every": 1000000,
})  # fmt: skip


@pytest.fixture(scope="module", params=[(1.0, 0.0), (0.1, 0.0), (1.0, 0.01)])
def compacted(request):
    """A compacted packing; the wall mass is the auto one (10 x grain density x side x <d>)
    or ten times lighter, i.e. a wall of the grains' density, the case that chattered in
    LMGC90 (docs/protocol.md). The imposed force enters v_free and the wall's 1/M enters W_nn,
    so the wall and its contacts are solved together, implicitly. Phase 0 with the
    grains' velocities left alone (relaxation time 0) or relaxed toward the homothetic
    field (0.01 s, the default). The light wall with a relaxed phase 0 is left out: its
    packing has one rearrangement in the 400 steps below that lifts both walls to 1.09-1.11
    sigma0 for a single step (a collapse, not the chatter this test is about).
    Moreau's law (gap_recovery_time 0, written out): with the velocity-level recovery
    (T = 1 s) the packing is not at rest 1.5 s after the start, it still dilates as the
    compaction's penetrations are pushed apart on the time scale T (box height +0.3 to
    +1.1 % of <d> over the 400 steps against under 0.1 % without; the walls reach 1.2e-4
    <d> a step); the recovery's own law is tested in test_simulate.py."""
    mass_factor, relaxation_time = request.param
    moreau = yaml_scene(CONFIG, {"solver.gap_recovery_time": 0})
    cfg = parse_text(moreau, source="steady.yaml")
    scene = build_scene(cfg)
    scene.wall_mass = scene.wall_mass * mass_factor
    st = StageState()
    model0 = stage_model(scene.model, "isotropic", scene.wall_mass, 0)
    start_stage(model0, scene.data, "isotropic", st, 0.0)
    spec = IsotropicStage("compaction", SIGMA0, max_duration=6.0, until=cfg.stages[0].until,
                          relaxation_time=relaxation_time)  # fmt: skip
    run_stage(scene.model, scene.data, spec, state=st, every=10**9, on_record=lambda p, s: None,
              mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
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


def _loose_box(seed: int = 5):
    """The CONFIG scene as generated, its walls in the isotropic phase-0 drive."""
    cfg = parse_text(yaml_scene(CONFIG, {"seed": seed}), source="loose.yaml")
    scene = build_scene(cfg)
    st = StageState()
    model0 = stage_model(scene.model, "isotropic", scene.wall_mass, 0)
    start_stage(model0, scene.data, "isotropic", st, 0.0)
    return scene, model0, st


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.9])
def test_relaxation_is_a_drag_toward_the_homothetic_field(keep):
    """v <- v_aff + keep (v - v_aff), omega <- keep omega, with v_aff the field of the box
    whose left and bottom walls are fixed and whose right and top walls move."""
    scene, _, _ = _loose_box()
    d = scene.data
    rng = np.random.default_rng(0)
    d.body_vx[:] = rng.normal(size=d.body_vx.size)
    d.body_vy[:] = rng.normal(size=d.body_vx.size)
    d.body_omega[:] = rng.normal(size=d.body_vx.size)
    d.wall_vx[RIGHT], d.wall_vy[TOP] = -0.3, -0.7
    width, height = box_dimensions(d)
    vx, vy, om = d.body_vx.copy(), d.body_vy.copy(), d.body_omega.copy()
    relax_to_homothetic(d, width, height, keep)
    # the field, written independently: zero on the fixed walls, the wall's speed on the moving ones
    sx = (d.body_x - d.wall_px[LEFT]) / (d.wall_px[RIGHT] - d.wall_px[LEFT])
    sy = (d.body_y - d.wall_py[BOTTOM]) / (d.wall_py[TOP] - d.wall_py[BOTTOM])
    ax, ay = -0.3 * sx, -0.7 * sy
    np.testing.assert_allclose(d.body_vx, ax + keep * (vx - ax), rtol=0, atol=1e-14)
    np.testing.assert_allclose(d.body_vy, ay + keep * (vy - ay), rtol=0, atol=1e-14)
    np.testing.assert_allclose(d.body_omega, keep * om, rtol=0, atol=1e-14)


def _phase0_temperature(relaxation_time: float, steps: int = 400) -> float:
    """Mean kinetic energy (J) of the grains relative to the homothetic field over steps
    50-`steps` of a compaction (phase 0 throughout; the first 50 steps are the start from
    rest, when the relaxed grains catch up with the field)."""
    scene, _, st = _loose_box()
    d = scene.data
    temps = []

    def record(p, s):
        width, height = box_dimensions(d)
        sx = (d.body_x - d.wall_px[LEFT]) / width
        sy = (d.body_y - d.wall_py[BOTTOM]) / height
        dvx = d.body_vx - d.wall_vx[RIGHT] * sx
        dvy = d.body_vy - d.wall_vy[TOP] * sy
        m = scene.model
        temps.append(0.5 * float(np.sum(m.body_mass * (dvx**2 + dvy**2)
                                        + m.body_inertia * d.body_omega**2)))  # fmt: skip

    spec = IsotropicStage("compaction", SIGMA0, max_duration=steps * scene.model.dt,
                          relaxation_time=relaxation_time)  # fmt: skip
    run_stage(scene.model, d, spec, state=st, every=1, on_record=record,
              mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
    assert st.phase == 0  # the comparison is of phase 0 alone
    return float(np.mean(temps[50:]))


def test_relaxed_homothetic_phase_keeps_the_grains_cold():
    """The walls of phase 0 heat a loose lattice into a granular gas; the drag toward the
    homothetic field (time constant 0.01 s) keeps the grains' agitation about the mean
    flow far lower (the reason it exists: at full size the gas took 1000-2000 sweeps a
    step). Relative to that flow, not absolute: the field itself moves the grains."""
    hot = _phase0_temperature(0.0)
    cold = _phase0_temperature(0.01)
    assert hot > 0.0
    assert cold < 0.1 * hot, (cold, hot)


def test_relaxation_time_does_not_touch_phase_1():
    """Equilibrium is judged on undamped dynamics: once stress control starts, a stage
    relaxed in phase 0 and one that is not take the same steps from the same state."""
    outs = []
    for tau in (0.0, 0.01):
        scene, _, st = _loose_box()
        st.phase = 1  # straight to stress control from the loose lattice
        d = scene.data
        spec = IsotropicStage("compaction", SIGMA0, max_duration=100 * scene.model.dt,
                              relaxation_time=tau)  # fmt: skip
        run_stage(scene.model, d, spec, state=st, every=10**9, on_record=lambda p, s: None,
                  mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
        outs.append((d.body_x.copy(), d.body_vx.copy(), d.body_omega.copy()))
    for a, b in zip(outs[0], outs[1], strict=True):
        np.testing.assert_array_equal(a, b)


def _moving_wall_stresses(scene) -> tuple[float, float]:
    """The right and top walls' normal stresses over sigma0, from their reactions."""
    d = scene.data
    width, height = box_dimensions(d)
    return (-d.wall_reaction[RIGHT, 0] / height / SIGMA0,
            -d.wall_reaction[TOP, 1] / width / SIGMA0)  # fmt: skip


@pytest.mark.parametrize("fraction", [0.1, 0.9])
def test_stress_control_begins_once_both_moving_walls_carry_the_set_stress(fraction):
    """Phase 0 drives the walls until both the right and top walls carry
    ``stress_control_from`` x sigma0 (their reactions after a step) and at least
    JAMMED_SHARE of the grains touch two bodies or walls with load; the next step is
    stress-controlled. Every earlier step failed one of the three."""
    scene, _, st = _loose_box()
    seen: list[tuple[int, float, float, float]] = []

    def record(p, s):
        seen.append((s.phase, *_moving_wall_stresses(scene), jammed_share(scene.model, scene.data)))

    spec = IsotropicStage("compaction", SIGMA0, max_duration=3.0, relaxation_time=0.01,
                          stress_control_from=fraction)  # fmt: skip
    run_stage(scene.model, scene.data, spec, state=st, every=1, on_record=record,
              mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
    phases = np.array([x[0] for x in seen])
    first = int(np.argmax(phases == 1))
    assert phases[first] == 1 and not phases[:first].any() and phases[first:].all()
    _, r, t, share = seen[first - 1]  # the state the switch was decided on
    assert min(r, t) >= fraction and share >= JAMMED_SHARE
    for _, r, t, share in seen[: first - 1]:
        assert min(r, t) < fraction or share < JAMMED_SHARE


def test_an_earlier_switch_to_stress_control_loads_the_walls_at_sigma0_sooner():
    """Switching at 0.1 sigma0 hands the last of the compaction to the stress-controlled
    walls: phase 1 starts earlier than at 0.9, and the packing still ends at rest under
    sigma0 (the equilibrium test met). On this 120-disk box phase 1 starts after 462
    steps against 528."""
    starts = {}
    for fraction in (0.1, 0.9):
        scene, _, st = _loose_box()
        phases: list[int] = []
        u = parse_text(CONFIG, source="c.yaml").stages[0].until
        spec = IsotropicStage("compaction", SIGMA0, max_duration=6.0, relaxation_time=0.01,
                              stress_control_from=fraction, until=u)  # fmt: skip
        run_stage(scene.model, scene.data, spec, state=st, every=1,
                  on_record=lambda p, s, ph=phases: ph.append(s.phase),
                  mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
        assert st.reason == "equilibrium reached", (fraction, st.reason)
        starts[fraction] = phases.index(1)
    assert starts[0.1] < starts[0.9]


def _impact_compaction(monkeypatch, share: float):
    """The loose box with its right and top walls moved onto the outermost grains (as
    the full-size disk lattice is generated), compacted with stress control from 0.1
    sigma0 and the jam test at `share`; returns the per-step (phase, right, top,
    jammed share), the end state's reason and the aspect ratios h/l at start and end."""
    monkeypatch.setattr(stages, "JAMMED_SHARE", share)
    scene, _, st = _loose_box()
    d, m = scene.data, scene.model
    d.wall_px[RIGHT] = float(np.max(d.body_x + m.body_radius))
    d.wall_py[TOP] = float(np.max(d.body_y + m.body_radius))
    st.l0, st.h0 = box_dimensions(d)
    seen: list[tuple[int, float, float, float]] = []
    spec = IsotropicStage("compaction", SIGMA0, max_duration=6.0, relaxation_time=0.01,
                          stress_control_from=0.1,
                          until=IsotropicUntil(checks=5, check_every=20))  # fmt: skip
    run_stage(m, d, spec, state=st, every=1,
              on_record=lambda p, s: seen.append(
                  (s.phase, *_moving_wall_stresses(scene), jammed_share(m, d))),
              mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
    width, height = box_dimensions(d)
    return seen, st.reason, st.h0 / st.l0, height / width


def test_an_impact_on_the_loose_lattice_does_not_start_stress_control(monkeypatch):
    """Walls generated touching the lattice: the first step's impact lifts both moving
    walls past 0.1 sigma0 while no grain touches two bodies with load. Without the jam test
    stress control starts there, from the loose lattice, and the box distorts (h/l 1.87
    -> 2.19 on this box; at full size S2 went to 2.86); with it phase 0 goes on until
    half the grains carry load, and the packing ends in equilibrium nearer the start's
    shape (2.00, as the box whose walls do not touch: 1.98)."""
    seen, reason, start, end = _impact_compaction(monkeypatch, JAMMED_SHARE)
    phase, r, t, share = seen[0]
    assert phase == 0 and min(r, t) >= 0.1 and share == 0.0  # the impact, unloaded network
    first = [x[0] for x in seen].index(1)
    assert first > 100 and seen[first - 1][3] >= JAMMED_SHARE
    assert reason == "equilibrium reached"
    ungated, _, start0, end0 = _impact_compaction(monkeypatch, 0.0)
    assert [x[0] for x in ungated].index(1) == 1  # switched on the impact
    assert start0 == start
    assert abs(end / start - 1.0) < 0.6 * abs(end0 / start0 - 1.0), (start, end, end0)


def test_jammed_share_counts_partners_not_rows():
    """Rows written by hand: grain 0 touches grain 1 through two rows given in both
    orders (1 partner), grain 2 touches grains 0 and 3 and the left wall (3 partners),
    grain 4 touches grain 5 with no load and the bottom wall twice (1 partner): only
    grains 0 (1 and 2) and 2 have two partners or more."""
    scene, _, _ = _loose_box()
    d = scene.data
    c = d.contacts
    rows = [(0, 1, 1.0), (1, 0, 2.0), (2, 0, 1.0), (2, 3, 1.0), (2, -1, 1.0),
            (4, 5, 0.0), (4, -3, 1.0), (4, -3, 1.0)]  # fmt: skip
    c.grow(len(rows))
    d.contact_rn = np.zeros(c.capacity)
    c.count = len(rows)
    for k, (i, j, rn) in enumerate(rows):
        c.i[k], c.j[k] = i, j
        d.contact_rn[k] = rn
    assert jammed_share(scene.model, d) == pytest.approx(2 / scene.model.n_bodies)


PENTAGONS = yaml_scene(CONFIG, {"sample.shape": "polygon", "sample.sides": 5, "sample.count": 60})


def test_jammed_share_counts_an_edge_to_edge_pair_once():
    """Brute force, written apart from the vectorised count: per grain the set of
    bodies and walls it touches through a contact with a positive normal impulse at
    any of its points. In a compacted pentagon packing the solve loads an edge-to-edge
    pair at both points; one pair in three has its first point's impulse zeroed and one
    in three its second, so that pairs loaded at one point and at both are counted; each
    is one contact."""
    scene = build_scene(parse_text(PENTAGONS, source="p.yaml"))
    st = StageState()
    start_stage(stage_model(scene.model, "isotropic", scene.wall_mass, 0), scene.data,
                "isotropic", st, 0.0)  # fmt: skip
    spec = IsotropicStage("compaction", SIGMA0, max_duration=1.5, relaxation_time=0.01)
    run_stage(scene.model, scene.data, spec, state=st, every=10**9, on_record=lambda p, s: None,
              mean_diameter=scene.mean_diameter, wall_mass=scene.wall_mass)  # fmt: skip
    d, c = scene.data, scene.data.contacts
    n = scene.model.n_bodies
    second = np.flatnonzero(c.slot[: c.count] == 1)
    d.contact_rn[second[0::3] - 1] = 0.0
    d.contact_rn[second[1::3]] = 0.0
    partners: list[set] = [set() for _ in range(n)]
    pairs_one = pairs_two = 0
    for k in range(c.count):
        if c.slot[k] == 1:
            continue
        rn = [d.contact_rn[k]]
        if k + 1 < c.count and c.slot[k + 1] == 1:
            rn.append(d.contact_rn[k + 1])
            loaded_points = sum(x > 0 for x in rn)
            pairs_one += loaded_points == 1
            pairs_two += loaded_points == 2
        if max(rn) > 0:
            i, j = int(c.i[k]), int(c.j[k])
            partners[i].add(j)
            if j >= 0:
                partners[j].add(i)
    assert pairs_one > 0 and pairs_two > 0  # both cases are exercised
    expected = sum(len(p) >= 2 for p in partners) / n
    assert expected > 0.5
    assert jammed_share(scene.model, d) == pytest.approx(expected, abs=1e-15)


FAST_SHEAR = yaml_scene(BOX, {
    "name": "fast-shear", "seed": 2, "solver": {"dt": 1.0e-3},
    "stages.compaction.until": {"checks": 3, "check_every": 20},
    "stages.shear.until": {"e1": 0.004}, "output.every": 10,
})  # fmt: skip


@pytest.mark.parametrize("velocity, warns", [(0.01, False), (1.0, True)])
def test_inertia_number_is_recorded_and_a_fast_shear_warns(tmp_path, capsys, velocity, warns):
    from cdsim import read_run
    from cdsim.run import run_config

    text = yaml_scene(FAST_SHEAR, {"stages.shear.velocity": velocity})
    cfg = parse_text(text, source="fast.yaml")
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

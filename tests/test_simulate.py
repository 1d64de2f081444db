"""Physics of the time step on analytic cases and invariants (disks and walls)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import disk_box, disk_column, on_wall, piston_box
from specs import specs

from cdsim.engine import simulate
from cdsim.engine.contacts import KIND_DISK_DISK
from cdsim.engine.model import make_data, make_model
from cdsim.engine.simulate import contact_forces, kinetic_energy, step


def run(model, data, n):
    for _ in range(n):
        step(model, data)


@pytest.mark.parametrize("relaxation", [1.0, 1.3, 0.7])
def test_static_column_forces_equal_weight_above(relaxation):
    n, d = 10, 0.025
    model, data = disk_column(n=n, d=d, tol=1e-7, relaxation=relaxation)
    run(model, data, 300)
    fn, _ = contact_forces(model, data)
    c = data.contacts
    weight = model.body_mass[0] * 9.81
    seen = 0
    for k in range(c.count):
        if fn[k] <= 0:
            continue
        seen += 1
        lower = c.i[k]
        above = n - 1 - lower if c.j[k] >= 0 else n
        assert fn[k] == pytest.approx(above * weight, rel=1e-4)
    assert seen == n
    # nothing sinks: penetrations stay a tiny fraction of the radius
    assert np.min(c.gap[: c.count]) > -1e-4 * d / 2
    assert np.max(np.abs(data.body_vy)) < 1e-6


@pytest.mark.parametrize("mu, rolls", [(0.5, True), (0.05, False)])
def test_disk_on_incline_rolls_or_slides(mu, rolls):
    alpha = math.radians(20.0)
    g = 9.81
    d = 0.05
    gravity = (g * math.sin(alpha), -g * math.cos(alpha))
    model, data = on_wall([d], [d / 2], wall="slope", gravity=gravity, mu=mu, tolerance=1e-10)
    nsteps = 400
    run(model, data, nsteps)
    t = data.time
    a = 2 * data.body_x[0] / t**2
    r = d / 2
    if rolls:
        assert a == pytest.approx(2.0 / 3.0 * g * math.sin(alpha), rel=1e-6)
        assert data.body_omega[0] * r == pytest.approx(-data.body_vx[0], rel=1e-6)
    else:
        assert a == pytest.approx(g * (math.sin(alpha) - mu * math.cos(alpha)), rel=1e-6)
        # friction torque: I dw/dt = -mu m g cos(alpha) r
        alpha_w = -2.0 * mu * g * math.cos(alpha) / r
        assert data.body_omega[0] == pytest.approx(alpha_w * t, rel=1e-6)
    assert data.body_y[0] == pytest.approx(r, abs=1e-9)


def test_head_on_impact_conserves_momentum():
    d = np.array([0.02, 0.04])
    model = make_model(
        shape=[0, 0],
        sides=[0, 0],
        diameter=d,
        density=2600.0,
        **specs(dt=1e-3, grain_grain=0.4, tolerance=1e-12),
    )
    data = make_data(model, x=[0.0, 0.05], y=[0.0, 0.0], vx=[1.5, -0.5])
    p0 = np.sum(model.body_mass * data.body_vx)
    e0 = kinetic_energy(model, data)
    run(model, data, 40)
    p1 = np.sum(model.body_mass * data.body_vx)
    assert p1 == pytest.approx(p0, rel=1e-12)
    # Moreau-Jean with Signorini at velocity level is a perfectly inelastic impact
    assert data.body_vx[0] == pytest.approx(data.body_vx[1], rel=1e-9)
    assert kinetic_energy(model, data) < e0


def test_closed_box_never_gains_energy_and_respects_the_cone():
    model, data = disk_box(n=150, seed=3, mu=0.4)
    e_prev = kinetic_energy(model, data)
    vmax = np.max(
        np.hypot(data.body_vx, data.body_vy) + model.body_radius * np.abs(data.body_omega)
    )
    for _ in range(150):
        step(model, data)
        e = kinetic_energy(model, data)
        assert e <= e_prev * (1 + 1e-9) + 1e-15
        e_prev = e
        fn, ft = contact_forces(model, data)
        assert np.all(fn >= 0.0)
        mu = np.where(
            data.contacts.j[: data.contacts.count] >= 0,
            model.friction_grain_grain,
            model.friction_grain_wall,
        )
        assert np.all(np.abs(ft) <= mu * fn * (1 + 1e-9) + 1e-12)
        # an impact at relative speed u leaves at most (1 - theta) h u of penetration
        c = data.contacts
        bound = (1 - model.theta) * model.dt * 2 * vmax
        assert np.min(c.gap[: c.count], initial=0.0) > -bound


def test_frictionless_contacts_carry_no_tangential_force():
    model, data = disk_box(n=100, seed=5, mu=0.0)
    run(model, data, 50)
    _, ft = contact_forces(model, data)
    assert np.all(ft == 0.0)


def test_force_driven_wall_reaches_equilibrium_with_its_load():
    force = 50.0
    model, data = piston_box(force=force)
    run(model, data, 1500)
    top = 1
    # the grains push back with the imposed force and the piston is at rest
    assert -data.wall_reaction[top, 1] == pytest.approx(force, rel=2e-3)
    assert abs(data.wall_vy[top]) < 1e-4
    # no gravity: the bottom carries exactly the piston force
    assert data.wall_reaction[0, 1] == pytest.approx(force, rel=2e-3)


def test_disk_pairs_are_disk_disk_kind():
    model, data = disk_box(n=50, seed=2)
    run(model, data, 5)
    c = data.contacts
    kinds = c.kind[: c.count][c.j[: c.count] >= 0]
    assert np.all(kinds == KIND_DISK_DISK)


def _sunk_disk(recovery_time: float, sink: float, method: str = "velocity"):
    """One disk on a floor under gravity, its centre `sink` below resting height, at rest."""
    d = 0.025
    return on_wall([d], [d / 2 - sink], tolerance=1e-9, gap_recovery_time=recovery_time,
                   gap_recovery=method)  # fmt: skip


def test_the_named_stages_run_in_turn_are_a_step():
    """simulate.STAGES, called one by one (how scripts/bench/fullsize.py --stages times a
    step), advance the state exactly as step() does: here with the position projection
    on, so a stage left out of the list (the projection was once) changes the result."""
    runs = []
    for by_stage in (False, True):
        model, data = _sunk_disk(0.02, 0.1 * 0.0125, method="position")
        for _ in range(30):
            if by_stage:
                for name in simulate.STAGES:
                    getattr(simulate, name)(model, data)
                data.time += model.dt
                data.step += 1
            else:
                step(model, data)
        runs.append((data.body_y.copy(), data.body_vy.copy(), data.time, data.step))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2:] == runs[1][2:]


@pytest.mark.parametrize("recovery_time", [0.02, 0.1])
def test_gap_recovery_lifts_a_sunk_disk_out_without_a_jump(recovery_time):
    """solver.gap_recovery velocity, gap_recovery_time T: a loaded penetration g is pushed
    apart at -g/(theta T) at most, so the disk rises no faster than that, never leaves the
    floor, is out within a few T, and then rests with the contact carrying its weight."""
    model, data = _sunk_disk(recovery_time, sink=0.1 * 0.0125)
    g0 = 0.1 * 0.0125
    gaps, speeds = [], []
    for _ in range(int(round(10 * recovery_time / model.dt))):
        step(model, data)
        gaps.append(data.body_y[0] - 0.0125)
        speeds.append(data.body_vy[0])
    gaps, speeds = np.array(gaps), np.array(speeds)
    assert speeds.max() <= g0 / (model.theta * recovery_time) * (1 + 1e-9)
    assert gaps.max() <= 1e-12 * g0  # never off the floor: no jump
    k = int(round(3 * recovery_time / model.dt)) - 1
    assert -gaps[k] < 0.01 * g0  # out within three recovery times
    assert -gaps[-1] < 1e-6 * g0
    fn, _ = contact_forces(model, data)
    assert fn[: data.contacts.count].sum() == pytest.approx(model.body_mass[0] * 9.81, rel=1e-6)


def test_without_gap_recovery_a_penetration_is_never_pushed_apart():
    """The default (T = 0) is Moreau's inelastic law: u_n >= 0, nothing more."""
    model, data = _sunk_disk(0.0, sink=0.1 * 0.0125)
    for _ in range(200):
        step(model, data)
    assert data.body_y[0] - 0.0125 == pytest.approx(-0.1 * 0.0125, rel=1e-9)
    assert abs(data.body_vy[0]) < 1e-12


def test_gap_recovery_separates_a_free_pair_at_the_stated_speed():
    """gap_recovery velocity: two disks at rest, overlapping by g, no load: one step gives
    them the relative normal velocity -g/(theta T) (the kinetic energy the recovery may
    create, m_eff g^2 / (2 theta^2 T^2)), with momentum conserved and nothing more after."""
    d, g, t_rec = 0.025, 0.002, 0.05
    model = make_model(
        shape=np.zeros(2),
        sides=np.zeros(2),
        diameter=np.full(2, d),
        density=2600.0,
        **specs(
            dt=1e-3,
            grain_grain=0.4,
            tolerance=1e-12,
            gap_recovery_time=t_rec,
            gap_recovery="velocity",
        ),
    )
    data = make_data(model, x=[0.0, d - g], y=[0.0, 0.0])
    step(model, data)
    rel = data.body_vx[1] - data.body_vx[0]
    assert rel == pytest.approx(g / (model.theta * t_rec), rel=1e-9)
    assert model.body_mass @ data.body_vx == pytest.approx(0.0, abs=1e-12)
    m_eff = 0.5 * model.body_mass[0]
    bound = 0.5 * m_eff * (g / (model.theta * t_rec)) ** 2
    for _ in range(100):
        step(model, data)
        assert kinetic_energy(model, data) <= bound * (1 + 1e-9)

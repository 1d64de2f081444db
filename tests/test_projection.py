"""cdsim.engine.projection (solver.gap_recovery "position"): penetrations pushed out by moving
positions, with the velocities, the contact forces and the kinetic energy untouched."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import on_wall
from specs import specs

from cdsim.engine.model import WALL_FORCE, make_data, make_model
from cdsim.engine.projection import PROJECTION_SOFTNESS, projected_displacements
from cdsim.engine.shapes import SHAPE_DISK, SHAPE_POLYGON
from cdsim.engine.simulate import contact_forces, detect, kinetic_energy, prepare, step

D = 0.025  # m
R = D / 2


def _floor_disks(y, gravity, recovery_time, d=D, slop=0.0):
    return on_wall(np.full(len(y), d), np.asarray(y), gravity=(0.0, gravity), tolerance=1e-10,
                   gap_recovery_time=recovery_time, gap_recovery_slop=slop)  # fmt: skip


@pytest.mark.parametrize("recovery_time", [0.02, 0.1])
def test_a_sunk_disk_rises_by_the_fraction_each_step_with_its_velocity_untouched(recovery_time):
    """A disk resting 10 % of R deep in the floor: each step takes off dt/T of the
    penetration, exactly; its velocity stays zero (nothing pushes) and the contact carries
    the weight on every step (the force is the dynamics', not the correction's)."""
    g0 = 0.1 * R
    model, data = _floor_disks([R - g0], -9.81, recovery_time)
    f = model.dt / recovery_time
    depth = g0
    for _ in range(int(round(3 * recovery_time / model.dt))):
        step(model, data)
        depth *= 1.0 - f
        assert R - data.body_y[0] == pytest.approx(depth, rel=1e-6, abs=1e-15)
        assert abs(data.body_vy[0]) < 1e-9 and data.body_vx[0] == 0.0
        fn, _ = contact_forces(model, data)
        assert fn[: data.contacts.count].sum() == pytest.approx(model.body_mass[0] * 9.81, rel=1e-6)
    assert 0.0 < R - data.body_y[0] < 0.051 * g0  # (1 - f)^(3T/dt) < e^-3 = 0.0498; never above


def test_the_slop_is_left_and_only_the_excess_recovered():
    """With slop s, a disk 10 % of R deep loses dt/T of its depth beyond s each step, the
    depth tends to s and never goes below it (no push once within the slop), the velocity
    stays zero and the contact carries the weight; a disk within the slop is not moved."""
    g0, slop, t_rec = 0.1 * R, 0.02 * R, 0.02
    model, data = _floor_disks([R - g0], -9.81, t_rec, slop=slop)
    f = model.dt / t_rec
    excess = g0 - slop
    for _ in range(200):
        step(model, data)
        excess *= 1.0 - f
        assert R - data.body_y[0] == pytest.approx(slop + excess, rel=1e-6, abs=1e-15)
        assert abs(data.body_vy[0]) < 1e-9
        fn, _ = contact_forces(model, data)
        assert fn[: data.contacts.count].sum() == pytest.approx(model.body_mass[0] * 9.81, rel=1e-6)
    assert slop < R - data.body_y[0] < slop + 1e-4 * g0
    model, data = _floor_disks([R - 0.5 * slop], -9.81, t_rec, slop=slop)
    for _ in range(50):
        step(model, data)
        assert data.body_y[0] == pytest.approx(R - 0.5 * slop, rel=1e-12)
        assert not data.contact_rp.any()


def test_a_slop_keeps_a_shallow_point_from_being_pushed_past_it():
    """Projected displacements with the slop: a point within the slop counts as open, so
    another point's push may deepen it to the slop and no further (the hard constraint
    moved to -slop). The deep point's target cannot be met, so its soft constraint gives
    way: the converged solution of the complementarity problem, not a sweep order's."""
    model, data = _floor_disks([0.0], 0.0, 0.05)  # geometry only
    # a disk between a deep point (below, on the floor) and a shallow one (above, a wall
    # of infinite mass): with the slop the shallow one may take up to s more
    nx = np.array([0.0, 0.0])
    ny = np.array([-1.0, 1.0])  # from the disk to the floor (down), to the lid (up)
    ci, cj = np.array([0, 0], np.int32), np.array([-1, -2], np.int32)
    zeros = np.zeros(2)
    wnn = np.full(2, model.body_inv_mass[0])
    slop, deep, shallow = 1e-4, -1e-3, -0.4e-4
    dx, dy, da, ds, p = projected_displacements(
        ci, cj, nx, ny, zeros, zeros, wnn, np.array([deep, shallow]), 0.5,
        model.body_inv_mass, model.body_inv_inertia, np.array([0.0, 0.0]),
        np.array([1.0, -1.0]), np.zeros(2), sweeps=500, slop=slop,
    )  # fmt: skip
    # wanted: 0.5 x (1e-3 - 1e-4) = 4.5e-4 up; allowed: the lid's point to -slop, 0.6e-4
    assert dy[0] == pytest.approx(0.6e-4, rel=1e-9)
    assert shallow - dy[0] == pytest.approx(-slop, rel=1e-9)
    assert p[0] > 0.0 and p[1] > 0.0


def test_without_recovery_the_disk_stays_sunk():
    model, data = _floor_disks([0.9 * R], -9.81, 0.0)
    for _ in range(100):
        step(model, data)
    assert data.body_y[0] == pytest.approx(0.9 * R, rel=1e-9)


def test_a_free_pair_separates_in_position_only():
    """Two disks of different masses at rest, overlapping by g, no load: the gap closes by
    the fraction f a step, displacements in inverse proportion to the masses (the centre
    of mass stays put), velocities exactly zero, no kinetic energy ever."""
    g, t_rec, d = 0.002, 0.05, (0.025, 0.04)
    model = make_model(
        shape=np.zeros(2),
        sides=np.zeros(2),
        diameter=np.array(d),
        density=2600.0,
        **specs(dt=1e-3, grain_grain=0.4, tolerance=1e-12, gap_recovery_time=t_rec),
    )
    x1 = (d[0] + d[1]) / 2 - g
    data = make_data(model, x=[0.0, x1], y=[0.0, 0.0])
    m = model.body_mass
    com = (m @ data.body_x) / m.sum()
    f = model.dt / t_rec
    depth = g
    for _ in range(60):
        x_before = data.body_x.copy()
        step(model, data)
        depth *= 1.0 - f
        gap = data.body_x[1] - data.body_x[0] - (d[0] + d[1]) / 2
        assert -gap == pytest.approx(depth, rel=1e-9)
        dx = data.body_x - x_before
        assert dx[0] < 0.0 < dx[1] and dx[0] * m[0] == pytest.approx(-dx[1] * m[1], rel=1e-9)
        assert (m @ data.body_x) / m.sum() == pytest.approx(com, abs=1e-15)
        assert np.all(data.body_vx == 0.0) and np.all(data.body_vy == 0.0)
        assert np.all(data.body_omega == 0.0) and kinetic_energy(model, data) == 0.0
        assert np.all(data.body_y == 0.0)


def test_an_open_point_is_not_pushed_into_penetration():
    """Disk B sunk g into the floor, disk C above it with an open gap smaller than what B
    rises by: C is pushed up with B, and B's penetration loses the fraction f every step,
    less what the softness of a penetrated point gives way to pushing C (under 2 % of the
    correction with PROJECTION_SOFTNESS 0.01). The B-C point, once touching, is soft too:
    it is pushed in by at most 1 % of B's penetration (0.7 % measured, then it shrinks)."""
    g, t_rec = 0.1 * R, 0.02
    model, data = _floor_disks([R - g, 0.0], 0.0, t_rec)
    f = model.dt / t_rec
    eps = 0.1 * f * g
    data.body_y[1] = data.body_y[0] + D + eps
    assert PROJECTION_SOFTNESS <= 0.01
    worst = 0.0
    for _ in range(40):
        before = R - data.body_y[0]
        step(model, data)
        rise = before - (R - data.body_y[0])
        assert 0.98 * f * before < rise <= f * before * (1 + 1e-9)
        gap_bc = data.body_y[1] - data.body_y[0] - D
        assert abs(gap_bc) < 0.01 * g  # in contact: not left behind, barely pushed in
        worst = min(worst, gap_bc)
        assert np.all(data.body_vy == 0.0)
    assert gap_bc > 0.9 * worst  # and the soft point's penetration is shrinking at the end


def test_a_force_driven_wall_gives_way_by_its_mass():
    """A disk pressed into a force-driven wall of mass M, no load: the penetration loses the
    fraction f, shared between disk and wall in inverse proportion to their masses."""
    g, t_rec, mass = 0.05 * R, 0.05, 0.5
    model = make_model(
        shape=np.zeros(1),
        sides=np.zeros(1),
        diameter=np.full(1, D),
        density=2600.0,
        wall_name=("top",),
        wall_normal=[[0.0, -1.0]],
        wall_mode=[WALL_FORCE],
        wall_mass=[mass],
        **specs(dt=1e-3, tolerance=1e-12, gap_recovery_time=t_rec),
    )
    data = make_data(model, x=[0.0], y=[0.0], wall_point=[[0.0, R - g]])
    step(model, data)
    f = model.dt / t_rec
    wall_up = data.wall_py[0] - (R - g)
    disk_down = -data.body_y[0]
    assert wall_up + disk_down == pytest.approx(f * g, rel=1e-9)
    assert wall_up * mass == pytest.approx(disk_down * model.body_mass[0], rel=1e-9)
    assert data.wall_vy[0] == 0.0 and data.body_vy[0] == 0.0


def _cluster(seed):
    """Disks and pentagons overlapping at random in free space (no walls, no load)."""
    rng = np.random.default_rng(seed)
    n = 12
    shape = np.where(rng.random(n) < 0.5, SHAPE_DISK, SHAPE_POLYGON)
    sides = np.where(shape == SHAPE_POLYGON, 5, 0)
    diam = rng.uniform(0.02, 0.04, n)
    side = 4
    gx, gy = np.meshgrid(np.arange(side), np.arange(3))
    x = gx.ravel()[:n] * 0.026 + rng.normal(0, 0.002, n)
    y = gy.ravel()[:n] * 0.026 + rng.normal(0, 0.002, n)
    model = make_model(shape=shape, sides=sides, diameter=diam, density=2600.0, **specs(dt=1e-3))
    data = make_data(model, x=x, y=y, angle=rng.uniform(0, 2 * np.pi, n))
    return model, data


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_projected_displacements_solve_the_complementarity_problem(seed):
    """Oracle: with H and M^-1 assembled here (dense, from the contact points and the body
    centres), the kernel's output satisfies d = M^-1 H p, p >= 0, w >= 0 and p w = 0 with
    w = dg - target + s W_nn p, dg = H^T d: for a penetration (g < 0) target = -(1 + s) f g
    (s the softness), for an open point target = -g and no softness (hard)."""
    model, data = _cluster(seed)
    detect(model, data)
    prepare(model, data)
    buf = data.contacts
    nc = buf.count
    gap = buf.gap[:nc].copy()
    assert (gap < 0).sum() >= 5  # the scene has penetrations to push out
    i, j = buf.i[:nc].astype(np.int64), buf.j[:nc].astype(np.int64)
    nx, ny = buf.nx[:nc], buf.ny[:nc]
    ax, ay = buf.x[:nc] - data.body_x[i], buf.y[:nc] - data.body_y[i]
    bx, by = buf.x[:nc] - data.body_x[j], buf.y[:nc] - data.body_y[j]
    cni, cnj = ax * ny - ay * nx, bx * ny - by * nx
    wnn = (model.body_inv_mass[i] + model.body_inv_inertia[i] * cni**2
           + model.body_inv_mass[j] + model.body_inv_inertia[j] * cnj**2)  # fmt: skip
    f = 0.1
    dx, dy, da, _, p = projected_displacements(
        i.astype(np.int32), j.astype(np.int32), nx, ny, cni, cnj, wnn, gap, f,
        model.body_inv_mass, model.body_inv_inertia, np.zeros(0), np.zeros(0), np.zeros(0),
        sweeps=20000,
    )  # fmt: skip
    nb = model.n_bodies
    H = np.zeros((3 * nb, nc))  # generalised force on (x, y, angle) of each body per unit p
    for k in range(nc):
        H[3 * i[k] : 3 * i[k] + 3, k] -= (nx[k], ny[k], cni[k])
        H[3 * j[k] : 3 * j[k] + 3, k] += (nx[k], ny[k], cnj[k])
    minv = np.ravel(np.column_stack([model.body_inv_mass] * 2 + [model.body_inv_inertia]))
    d = minv * (H @ p)
    assert np.allclose(np.ravel(np.column_stack([dx, dy, da])), d, rtol=0, atol=1e-15)
    dg = H.T @ d
    s = PROJECTION_SOFTNESS
    pen = gap < 0.0
    target = np.where(pen, -(1.0 + s) * f * gap, -gap)
    w = dg - target + np.where(pen, s * wnn * p, 0.0)
    scale = np.abs(target).max()
    assert np.all(p >= 0.0)
    assert np.all(w >= -1e-9 * scale)
    assert np.all(np.abs(p * w) <= 1e-9 * scale * p.max())
    assert np.any(p > 0.0)

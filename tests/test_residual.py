"""The natural-map residual (cdsim.engine.solver.residual): hand-computed points, a
brute-force evaluation of the engine's points, and what it says of real solves."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from scenes import disk_box, disk_column
from specs import specs

from cdsim.engine import simulate
from cdsim.engine.model import make_data, make_model
from cdsim.engine.solver.residual import natural_value, point_residual2


@pytest.mark.parametrize(
    "r, u, mu, rho, expected",
    [
        ((1.0, 0.0), (0.0, 0.0), 0.4, 1.0, 0.0),  # at rest, pressed: the law holds
        ((1.0, 0.0), (-0.5, 0.0), 0.4, 1.0, 0.25),  # pressed but approaching: e = (-0.5, 0)
        ((1.0, -0.5), (0.0, 2.0), 0.5, 1.0, 0.0),  # sliding at u_t = 2 on the cone's edge
        ((0.0, 0.0), (1.0, 0.3), 0.5, 1.0, 0.0),  # open and unloaded
        ((1.0, 0.0), (1.0, 0.0), 0.5, 1.0, 1.0),  # separating while loaded: e = (1, 0)
        ((1.0, 0.8), (0.0, 0.0), 0.5, 1.0, 0.072),  # outside the cone: e = (-0.12, 0.24)
        ((1.0, 0.2), (0.0, 0.1), 0.5, 1.0, 0.0125),  # inside the cone but slipping
        ((2.0, 0.0), (-1.0, 0.0), 0.0, 0.5, 0.25),  # frictionless, rho 0.5: e = (-0.5, 0)
        ((1.0, 0.3), (0.0, 0.0), 0.0, 1.0, 0.09),  # frictionless with a tangential impulse
        ((0.0, 0.0), (1.0, 0.0), 0.0, 1.0, 0.0),  # frictionless, open, no slip: z_t = 0 exactly
    ],
)
def test_point_residual_by_hand(r, u, mu, rho, expected):
    assert point_residual2(r[0], r[1], u[0], u[1], mu, rho) == pytest.approx(expected, abs=1e-14)


def _project_brute(zn, zt, mu):
    """proj_C(z) by enumeration: z if in the cone, else the nearest of 0 and the
    orthogonal projections on the cone's two boundary rays (clipped to the rays)."""
    if abs(zt) <= mu * zn:
        return zn, zt
    best, out = zn * zn + zt * zt, (0.0, 0.0)
    for s in (1.0, -1.0):
        d = np.array([1.0, s * mu]) / np.hypot(1.0, mu)
        a = max(0.0, zn * d[0] + zt * d[1])
        p = a * d
        dist = (zn - p[0]) ** 2 + (zt - p[1]) ** 2
        if dist < best:
            best, out = dist, (p[0], p[1])
    return out


def test_point_residual_against_brute_projection():
    rng = np.random.default_rng(3)
    for _ in range(3000):
        rn, rt, un, ut = rng.normal(size=4)
        mu = rng.choice([0.0, 0.3, 1.0])
        rho = rng.uniform(0.1, 3.0)
        zn, zt = rn - rho * (un + mu * abs(ut)), rt - rho * ut
        pn, pt = _project_brute(zn, zt, mu)
        want = (rn - pn) ** 2 + (rt - pt) ** 2
        got = point_residual2(rn, rt, un, ut, mu, rho)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-14)


def test_value_conventions():
    assert natural_value(0.0, 0.0) == 0.0  # nothing loaded, nothing violated
    assert natural_value(1e-9, 0.0) == 1.0  # nothing loaded, something violated
    assert natural_value(4.0, 16.0) == 0.5


def pentagon_box(n=60, seed=2, dt=1e-3, tol=1e-5, speed=0.3, **solver):
    """Random pentagons with random velocities in a closed fixed box, gravity on."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    pitch = 0.03
    L = side * pitch
    gx, gy = np.meshgrid(np.arange(side), np.arange(side))
    model = make_model(
        shape=np.ones(n),
        sides=np.full(n, 5),
        diameter=rng.uniform(0.02, 0.028, n),
        density=2600.0,
        wall_name=("bottom", "top", "left", "right"),
        wall_normal=[[0, 1], [0, -1], [1, 0], [-1, 0]],
        **specs(dt=dt, gravity=(0.0, -9.81), grain_wall=0.2, tolerance=tol, **solver),
    )
    v = rng.normal(size=(n, 2)) * speed
    data = make_data(
        model, x=(gx.ravel()[:n] + 0.5) * pitch, y=(gy.ravel()[:n] + 0.5) * pitch,
        angle=rng.uniform(0, 2 * np.pi, n), vx=v[:, 0], vy=v[:, 1],
        wall_point=[[0, 0], [0, L], [0, 0], [L, 0]],
    )  # fmt: skip
    return model, data


def _settle(model, data, steps):
    for _ in range(steps):
        simulate.step(model, data)
    return data


@pytest.fixture(scope="module")
def settled():
    """A pentagon box and a disk box after 150 steps (their grains touching)."""
    out = {}
    for name, make in (("pentagons", pentagon_box), ("disks", disk_box)):
        model, data = make() if name == "pentagons" else make(n=80, speed=0.3)
        if name == "disks":
            model = dataclasses.replace(model, gravity=(0.0, -9.81))
        out[name] = (model, _settle(model, data, 150))
    return out


def _brute_residual(model, data):
    """The step's natural-map residual from the body velocities after the step and the
    solve's prepared points, with numpy and the brute-force projection."""
    w = data.work.solver
    nc = data.contacts.count
    body = w.slot_body if not w.one_part else np.arange(model.n_bodies)
    vx, vy, om = data.body_vx, data.body_vy, data.body_omega
    se = sr = 0.0
    for k in range(nc):
        i = body[w.i[k]]
        j = w.j[k]
        n = np.array([w.nx[k], w.ny[k]])
        t = np.array([-n[1], n[0]])
        if j >= 0:
            jb = body[j]
            dv = np.array([vx[jb] - vx[i], vy[jb] - vy[i]])
            un, ut = dv @ n + om[jb] * w.cnj[k], dv @ t + om[jb] * w.ctj[k]
        else:
            wall = -1 - j
            dv = np.array([data.wall_vx[wall] - vx[i], data.wall_vy[wall] - vy[i]])
            un, ut = dv @ n, dv @ t
        un += -om[i] * w.cni[k] + w.bias[k]
        ut += -om[i] * w.cti[k]
        rn, rt, mu, rho = w.rn[k], w.rt[k], w.mu[k], 1.0 / w.wnn[k]
        pn, pt = _project_brute(rn - rho * (un + mu * abs(ut)), rt - rho * ut, mu)
        se += (rn - pn) ** 2 + (rt - pt) ** 2
        sr += rn * rn + rt * rt
    return np.sqrt(se / sr)


@pytest.mark.parametrize("name", ["pentagons", "disks"])
def test_engine_residual_against_brute_force(settled, name):
    model, data = settled[name]
    data = copy.deepcopy(data)
    simulate.step(model, data)
    assert data.contacts.count > 20
    assert data.natural_residual > 0.0
    assert data.natural_residual == pytest.approx(_brute_residual(model, data), rel=1e-9)


@pytest.mark.parametrize("name", ["pentagons", "disks"])
def test_residual_falls_as_the_solve_tightens(settled, name):
    """One step from one state solved to tighter quad tolerances: the natural-map
    residual falls with them; a one-sweep solve leaves it far above."""
    model, data = settled[name]
    out = []
    for tol, cap in ((1e-9, 1), (1e-2, 10000), (1e-4, 10000), (1e-7, 100000)):
        m = dataclasses.replace(model, tolerance=tol, max_iterations=cap)
        d = copy.deepcopy(data)
        simulate.step(m, d)
        out.append(d.natural_residual)
    assert out[0] > out[1] > out[2] > out[3]
    assert out[3] < 1e-4 * out[0]


@pytest.mark.parametrize("name", ["pentagons", "disks"])
def test_natural_norm_stops_below_its_tolerance(settled, name):
    model, data = settled[name]
    m = dataclasses.replace(model, tolerance=1e-6, max_iterations=100000, norm=2)
    d = copy.deepcopy(data)
    simulate.step(m, d)
    assert d.converged and d.iterations > 1
    assert d.residual < 1e-6
    assert d.residual == pytest.approx(_brute_residual(m, d), rel=1e-9)  # the stop's value
    assert d.natural_residual == d.residual
    # one sweep fewer had not got there: the stop is the first sweep below the tolerance
    m2 = dataclasses.replace(m, max_iterations=d.iterations - 1)
    d2 = copy.deepcopy(data)
    simulate.step(m2, d2)
    assert not d2.converged and d2.natural_residual >= 1e-6


def test_column_at_rest_has_no_residual():
    """A settled column under gravity: its tight solve satisfies every law."""
    model, data = disk_column(n=5, tol=1e-12)
    model = dataclasses.replace(model, max_iterations=100000)
    for _ in range(300):
        simulate.step(model, data)
    assert data.natural_residual < 1e-9


@pytest.mark.parametrize("name", ["pentagons", "disks"])
def test_engine_residual_equals_the_assembled_problems(settled, name):
    """The engine's kernel (velocities swept in place) against the natural map of the
    assembled sparse problem u = W r + q (cdsim.engine.solver.problem), same impulses."""
    from cdsim.engine.solver.problem import natural_map_residual, step_problem

    model, data = settled[name]
    d = copy.deepcopy(data)
    prob = step_problem(model, d)
    simulate.solve(model, d)
    nc = d.contacts.count
    r = np.empty(2 * nc)
    r[0::2] = d.work.solver.rn[:nc]
    r[1::2] = d.work.solver.rt[:nc]
    value, per_point = natural_map_residual(prob.W, prob.q, prob.mu, r)
    assert per_point.size == nc and value > 0.0
    assert d.natural_residual == pytest.approx(value, rel=1e-6)

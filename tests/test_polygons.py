"""Polygons in the engine: edge-to-edge contacts carrying bodies, friction, invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import on_wall

from cdsim.config import DEFAULT_PARALLEL_TOLERANCE
from cdsim.engine import partition
from cdsim.engine.collide_polygon import polygon_polygon
from cdsim.engine.contacts import KIND_EDGE_EDGE, KIND_POLYGON_WALL, ContactBuffer
from cdsim.engine.shapes import polygon_inertia
from cdsim.engine.simulate import contact_forces, step

G = 9.81


def flat_bottom_angle(sides: int) -> float:
    """Angle that puts an edge of a regular n-gon horizontal at the bottom."""
    return -math.pi / 2 - math.pi / sides


def run(model, data, n):
    for _ in range(n):
        step(model, data)


def test_regular_polygon_inertia_limits():
    m, r = 2.0, 0.1
    assert polygon_inertia(m, 4, r) == pytest.approx(m * (r * math.sqrt(2)) ** 2 / 6)
    assert polygon_inertia(m, 2000, r) == pytest.approx(0.5 * m * r * r, rel=1e-5)


def _pentagon_on_floor(gravity=(0.0, -G), angle0=0.0, rotate=0.0):
    d = 0.05
    sides = 5
    apothem = d / 2 * math.cos(math.pi / sides)
    c, s = math.cos(rotate), math.sin(rotate)

    def rot(v):
        return (c * v[0] - s * v[1], s * v[0] + c * v[1])

    x, y = rot((0.0, apothem))
    angle = flat_bottom_angle(sides) + angle0 + rotate
    return on_wall([d], [y], x=[x], sides=[sides], angle=[angle], normal=rot((0.0, 1.0)),
                   gravity=rot(gravity), mu=0.5, tolerance=1e-10)  # fmt: skip


def test_pentagon_resting_on_an_edge_on_a_floor():
    model, data = _pentagon_on_floor()
    run(model, data, 200)
    fn, ft = contact_forces(model, data)
    c = data.contacts
    assert c.count == 2
    assert np.all(c.kind[:2] == KIND_POLYGON_WALL)
    weight = model.body_mass[0] * G
    assert fn[0] == pytest.approx(weight / 2, rel=1e-6)
    assert fn[1] == pytest.approx(weight / 2, rel=1e-6)
    # tangential forces of the two points are statically indeterminate (a rigid body on two
    # points): only their resultant is fixed, zero, and each stays in its cone
    assert abs(ft.sum()) < 1e-9 * weight
    assert np.all(np.abs(ft) <= model.friction_grain_wall * fn * (1 + 1e-12))
    assert abs(data.body_omega[0]) < 1e-9  # no rocking
    assert abs(data.body_angle[0] - flat_bottom_angle(5)) < 1e-9


def _polygon_stack(n_squares=4, top_pentagon=True, rotate=0.0, mu=0.5):
    """Squares stacked on a floor (flat faces), optionally a pentagon on top, flat face down."""
    d_sq = 0.05 * math.sqrt(2)  # side 0.05
    side = 0.05
    sides, diam, pos, ang = [], [], [], []
    y = 0.0
    for _ in range(n_squares):
        sides.append(4)
        diam.append(d_sq)
        pos.append((0.0, y + side / 2))
        ang.append(math.pi / 4)
        y += side
    if top_pentagon:
        d = 0.04
        apothem = d / 2 * math.cos(math.pi / 5)
        sides.append(5)
        diam.append(d)
        pos.append((0.02, y + apothem))  # overhanging: the two points carry unequal loads
        ang.append(flat_bottom_angle(5))
    c, s = math.cos(rotate), math.sin(rotate)
    pos = np.array([(c * px - s * py, s * px + c * py) for px, py in pos])
    return on_wall(diam, pos[:, 1], x=pos[:, 0], sides=sides, angle=np.array(ang) + rotate,
                   normal=(-s, c), gravity=(G * s, -G * c), mu=mu, tolerance=1e-12)  # fmt: skip


def _pair_loads(model, data):
    fn, _ = contact_forces(model, data)
    c = data.contacts
    loads = {}
    for k in range(c.count):
        key = (int(c.i[k]), int(c.j[k]))
        loads.setdefault(key, []).append((int(c.kind[k]), float(fn[k]), float(c.x[k])))
    return loads


def test_stack_of_squares_and_edge_edge_contact_carry_the_weight_above():
    model, data = _polygon_stack()
    run(model, data, 300)
    loads = _pair_loads(model, data)
    masses = model.body_mass
    n = model.n_bodies
    for lower in range(n - 1):
        pts = loads[(lower, lower + 1)]
        assert len(pts) == 2
        assert all(kind == KIND_EDGE_EDGE for kind, _, _ in pts)
        above = masses[lower + 1 :].sum() * G
        assert sum(f for _, f, _ in pts) == pytest.approx(above, rel=1e-6)
    # the off-centre pentagon: moments about its centre balance (lever rule)
    pts = loads[(n - 2, n - 1)]
    xc = data.body_x[n - 1]
    moment = sum(f * (x - xc) for _, f, x in pts)
    assert abs(moment) < 1e-6 * masses[-1] * G * 0.02
    assert max(f for _, f, _ in pts) > 1.2 * min(f for _, f, _ in pts)
    floor = loads[(0, -1)]
    assert sum(f for _, f, _ in floor) == pytest.approx(masses.sum() * G, rel=1e-6)
    assert np.max(np.abs(data.body_omega)) < 1e-8


@pytest.mark.parametrize("alpha_deg, mu", [(20.0, 0.5), (30.0, 0.3)])
def test_square_on_incline_sticks_or_slides(alpha_deg, mu):
    alpha = math.radians(alpha_deg)
    side = 0.05
    gravity = (G * math.sin(alpha), -G * math.cos(alpha))
    model, data = on_wall([side * math.sqrt(2)], [side / 2], sides=[4], angle=[math.pi / 4],
                          wall="slope", gravity=gravity, mu=mu, tolerance=1e-12)  # fmt: skip
    run(model, data, 300)
    t = data.time
    if math.tan(alpha) < mu:
        assert abs(data.body_x[0]) < 1e-9
        assert abs(data.body_vx[0]) < 1e-9
    else:
        a = 2 * data.body_x[0] / t**2
        assert a == pytest.approx(G * (math.sin(alpha) - mu * math.cos(alpha)), rel=1e-6)
    assert abs(data.body_omega[0]) < 1e-6


def test_rotating_the_scene_rotates_the_solution():
    phi = 0.7
    m0, d0 = _polygon_stack(n_squares=3, rotate=0.0)
    m1, d1 = _polygon_stack(n_squares=3, rotate=phi)
    run(m0, d0, 100)
    run(m1, d1, 100)
    f0, t0 = contact_forces(m0, d0)
    f1, t1 = contact_forces(m1, d1)
    c0, c1 = d0.contacts, d1.contacts
    assert c0.count == c1.count
    order0 = np.lexsort((c0.fa[: c0.count], c0.j[: c0.count], c0.i[: c0.count]))
    order1 = np.lexsort((c1.fa[: c1.count], c1.j[: c1.count], c1.i[: c1.count]))
    scale = m0.body_mass.sum() * G
    assert np.allclose(f0[order0], f1[order1], atol=1e-6 * scale)
    assert np.allclose(t0[order0], t1[order1], atol=1e-6 * scale)
    c, s = math.cos(phi), math.sin(phi)
    nx = c * c0.nx[: c0.count] - s * c0.ny[: c0.count]
    ny = s * c0.nx[: c0.count] + c * c0.ny[: c0.count]
    assert np.allclose(nx[order0], c1.nx[: c1.count][order1], atol=1e-9)
    assert np.allclose(ny[order0], c1.ny[: c1.count][order1], atol=1e-9)
    x = c * d0.body_x - s * d0.body_y
    y = s * d0.body_x + c * d0.body_y
    assert np.allclose(x, d1.body_x, atol=1e-9)
    assert np.allclose(y, d1.body_y, atol=1e-9)


def _random_polygons(n, seed, sides=5):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.01, 0.02, n)
    x = rng.uniform(0, 0.5, n)
    y = rng.uniform(0, 0.5, n)
    a = rng.uniform(0, 2 * math.pi, n)
    return x, y, a, r, np.full(n, sides, np.int32)


def _points(pairs, x, y, a, r, k, alert):
    buf = ContactBuffer(16 * x.size + 64)
    c = polygon_polygon(pairs[0], pairs[1], pairs.shape[1], x, y, a, r, k, alert,
                        DEFAULT_PARALLEL_TOLERANCE, *buf.arrays(), 0)  # fmt: skip
    return {(int(buf.i[q]), int(buf.j[q]), int(buf.fa[q]), int(buf.fb[q])) for q in range(c)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_polygon_detection_through_the_grid_equals_all_pairs(seed):
    x, y, a, r, k = _random_polygons(300, seed)
    alert = 0.002
    fast = partition.build_pairs(x, y, r, alert)
    ii, jj = np.triu_indices(x.size, 1)
    brute = np.vstack([ii, jj]).astype(np.int32)
    assert _points(fast, x, y, a, r, k, alert) == _points(brute, x, y, a, r, k, alert)

"""The scatter benchmark's engine switches (solver.warm_start, open_gap_term, edge_edge_points).

Each against what it must do on a case whose answer is known: no warm start means the NLGS
starts from zero impulses; Moreau's law alone lets an open point close unhindered within a
step where the open-gap term stops it at contact; one edge-to-edge point carries the pair's
weight as the two points do, but no moment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from specs import specs

from cdsim.engine import solver
from cdsim.engine.collide_polygon import edge_edge_centres, polygon_polygon
from cdsim.engine.contacts import KIND_EDGE_EDGE, ContactBuffer
from cdsim.engine.model import make_data, make_model
from cdsim.engine.shapes import SHAPE_DISK, SHAPE_POLYGON
from cdsim.engine.simulate import contact_forces, step

G = 9.81


def _square_stack(offset: float, **solver_keys):
    """Two equal squares (diameter d, faces flat) on a floor under gravity, the upper one
    shifted by ``offset`` x its side; the lower one rests centred on the floor."""
    d = 0.05
    side = d / math.sqrt(2.0)
    model = make_model(
        shape=np.full(2, SHAPE_POLYGON), sides=np.full(2, 4), diameter=np.full(2, d),
        density=2600.0, wall_name=("floor",), wall_normal=[[0.0, 1.0]],
        **specs(gravity=(0.0, -G), tolerance=1e-8, grain_grain=0.5, grain_wall=0.5,
                **solver_keys),
    )  # fmt: skip
    a = 0.5 * side
    data = make_data(
        model, x=np.array([0.0, offset * side]), y=np.array([a, 3.0 * a]),
        angle=np.full(2, math.pi / 4), wall_point=[[0.0, 0.0]],
    )  # fmt: skip
    return model, data, side


def _pair_resultant(model, data):
    """Total normal force of the square-square points and their moment about the upper
    square's centre (N, N m), and the number of such points."""
    c = data.contacts
    fn, ft = contact_forces(model, data)
    sel = [k for k in range(c.count) if c.j[k] >= 0]
    fy = sum(fn[k] * c.ny[k] + ft[k] * c.nx[k] for k in sel)  # force on j (upper) is +f
    mom = 0.0
    for k in sel:
        fx_k = fn[k] * c.nx[k] - ft[k] * c.ny[k]
        fy_k = fn[k] * c.ny[k] + ft[k] * c.nx[k]
        rx, ry = c.x[k] - data.body_x[c.j[k]], c.y[k] - data.body_y[c.j[k]]
        mom += rx * fy_k - ry * fx_k
    return abs(fy), mom, len(sel)


@pytest.mark.parametrize("points", [2, 1])
def test_centred_face_pair_carries_the_weight_with_one_or_two_points(points):
    model, data, _ = _square_stack(0.0, edge_edge_points=points)
    for _ in range(200):
        step(model, data)
    fy, mom, n = _pair_resultant(model, data)
    weight = model.body_mass[1] * G
    assert n == points
    assert all(data.contacts.kind[k] == KIND_EDGE_EDGE for k in range(data.contacts.count)
               if data.contacts.j[k] >= 0)  # fmt: skip
    assert fy == pytest.approx(weight, rel=1e-5)
    assert abs(mom) < 1e-6 * weight * 0.05
    assert abs(data.body_angle[1] - math.pi / 4) < 1e-9


def test_off_centre_face_pair_needs_two_points_to_hold_its_moment():
    # the upper square a quarter side off: its weight acts off the overlap's centre
    held, held_data, side = _square_stack(0.25, edge_edge_points=2)
    free, free_data, _ = _square_stack(0.25, edge_edge_points=1)
    for _ in range(200):
        step(held, held_data)
        step(free, free_data)
    weight = held.body_mass[1] * G
    fy, mom, n = _pair_resultant(held, held_data)
    assert n == 2 and fy == pytest.approx(weight, rel=1e-5)
    # the two points' resultant passes under the upper centre: no moment about it
    assert abs(mom) < 1e-6 * weight * side
    assert abs(held_data.body_angle[1] - math.pi / 4) < 1e-9
    # one point at the overlap's centre carries no moment: the square tips over its edge
    # until its faces are more than solver.parallel_tolerance apart, when two vertex-edge
    # points take over
    assert abs(free_data.body_angle[1] - math.pi / 4) > 5e-4


def test_edge_edge_centres_merges_each_pair_into_its_midpoint():
    d = 0.05
    side = d / math.sqrt(2.0)
    x = np.array([0.0, 0.3 * side, 2.0, 2.0 + 0.3 * side])
    y = np.array([0.0, side - 1e-4, 0.0, side - 1e-4])
    a = np.full(4, math.pi / 4)
    a[3] += 1e-4  # tilted: the two ends' gaps differ
    r, k = np.full(4, d / 2), np.full(4, 4, np.int32)
    pairs = np.array([[0, 2], [1, 3]], np.int32)
    buf = ContactBuffer(16)
    c = polygon_polygon(pairs[0], pairs[1], 2, x, y, a, r, k, 1e-3, 1e-3, *buf.arrays(), 0)
    assert c == 4 and all(buf.kind[:4] == KIND_EDGE_EDGE)
    two = {f: getattr(buf, f)[:4].copy() for f in ("x", "y", "gap", "fa", "fb", "nx", "i")}
    m = edge_edge_centres(0, c, *buf.arrays())
    assert m == 2
    for q, p in ((0, 0), (1, 2)):
        assert buf.x[q] == pytest.approx(0.5 * (two["x"][p] + two["x"][p + 1]), abs=1e-15)
        assert buf.y[q] == pytest.approx(0.5 * (two["y"][p] + two["y"][p + 1]), abs=1e-15)
        assert buf.gap[q] == pytest.approx(0.5 * (two["gap"][p] + two["gap"][p + 1]), abs=1e-15)
        assert (buf.fa[q], buf.fb[q], buf.nx[q], buf.i[q]) == (
            two["fa"][p], two["fb"][p], two["nx"][p], two["i"][p])  # fmt: skip
        assert buf.slot[q] == 0
    assert two["gap"][2] != two["gap"][3]


def _disk_over_floor(**solver_keys):
    """A disk falling at 1 m/s onto a floor, 0.8 mm above it: its predicted gap (theta 0.5,
    h 1 ms) is 0.3 mm, open, and a free step would end 0.2 mm deep."""
    d = 0.02
    model = make_model(
        shape=np.full(1, SHAPE_DISK), sides=np.zeros(1), diameter=np.full(1, d),
        density=2600.0, wall_name=("floor",), wall_normal=[[0.0, 1.0]],
        **specs(tolerance=1e-10, **solver_keys),
    )  # fmt: skip
    data = make_data(model, x=np.zeros(1), y=np.array([d / 2 + 0.8e-3]), vy=np.array([-1.0]),
                     wall_point=[[0.0, 0.0]])  # fmt: skip
    return model, data


def test_open_gap_term_stops_a_closing_point_at_contact():
    model, data = _disk_over_floor()
    step(model, data)
    end_gap = data.body_y[0] - 0.01
    assert data.contact_rn[0] > 0.0
    assert end_gap == pytest.approx(0.0, abs=1e-12)


def test_moreau_law_alone_lets_an_open_point_close_then_holds_it():
    model, data = _disk_over_floor(open_gap_term=False)
    step(model, data)
    assert data.contacts.count == 1 and data.contact_rn[0] == 0.0
    assert data.body_vy[0] == -1.0
    assert data.body_y[0] - 0.01 == pytest.approx(-0.2e-3, rel=1e-9)  # penetrated, free
    step(model, data)  # now predicted closed: u_n >= 0 stops it, the penetration stays
    assert data.contact_rn[0] > 0.0
    assert data.body_vy[0] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("warm", [True, False])
def test_warm_start_off_starts_every_solve_from_zero_impulses(monkeypatch, warm):
    model, data, _ = _square_stack(0.0, warm_start=warm)
    for _ in range(50):
        step(model, data)
    previous = data.contact_rn.copy()
    seen = {}
    real = solver.nlgs_one_part

    def spy(bounds, pts, fac, rn, rt, *args):
        n_c = bounds[7]
        seen["rn"], seen["rt"] = rn[:n_c].copy(), rt[:n_c].copy()
        return real(bounds, pts, fac, rn, rt, *args)

    monkeypatch.setattr(solver, "nlgs_one_part", spy)
    step(model, data)
    assert seen["rn"].size == previous.size
    if warm:  # a resting stack: the same points, last step's impulses
        assert np.array_equal(np.sort(seen["rn"]), np.sort(previous))
    else:
        assert not seen["rn"].any() and not seen["rt"].any()
    # either way the converged impulses are the weights'
    assert np.sum(data.contact_rn[data.contacts.j[: data.contacts.count] >= 0]) == pytest.approx(
        model.body_mass[1] * G * model.dt, rel=1e-5
    )

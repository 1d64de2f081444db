"""Broad phase: the cell grid and the Verlet lists never miss a pair brute force finds."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import disk_box

from cdsim.engine import partition
from cdsim.engine.collide import disk_disk
from cdsim.engine.contacts import ContactBuffer
from cdsim.engine.simulate import detect, effective_alert, predict, step


@pytest.mark.parametrize(
    "seed, n, ratio", [(0, 300, 2.0), (1, 500, 10.0), (2, 2, 1.0), (3, 1, 1.0)]
)
def test_cell_grid_equals_brute_force(seed, n, ratio):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.01, 0.01 * ratio, n)
    x = rng.uniform(0, 1.5, n)
    y = rng.uniform(0, 0.7, n)
    for margin in (0.0, 0.003, 0.05):
        fast = partition.build_pairs(x, y, r, margin)
        slow = partition.brute_force_pairs(x, y, r, margin)
        assert fast.shape == slow.shape
        assert np.array_equal(fast, slow)


def _brute_disk_contacts(x, y, r, alert):
    n = x.size
    pairs = partition.brute_force_pairs(x, y, r, alert)
    buf = ContactBuffer(max(16, 4 * n))
    c = disk_disk(pairs[0], pairs[1], pairs.shape[1], x, y, r, alert, *buf.arrays(), 0)
    return {(int(buf.i[k]), int(buf.j[k])) for k in range(c)}


def test_verlet_lists_never_miss_a_contact_during_a_run():
    model, data = disk_box(n=200, seed=7, mu=0.3, speed=1.0)
    for _ in range(120):
        # reproduce what step() sees: detection on the predicted configuration
        x0, y0, a0 = data.body_x.copy(), data.body_y.copy(), data.body_angle.copy()
        wx, wy = data.wall_px.copy(), data.wall_py.copy()
        predict(model, data)
        alert = effective_alert(model, data)
        detect(model, data)
        c = data.contacts
        got = {(int(c.i[k]), int(c.j[k])) for k in range(c.count) if c.j[k] >= 0}
        want = _brute_disk_contacts(data.body_x, data.body_y, model.body_radius, alert)
        assert got == want
        data.body_x[:], data.body_y[:], data.body_angle[:] = x0, y0, a0
        data.wall_px[:], data.wall_py[:] = wx, wy
        step(model, data)
    # the lists were reused most of the time
    assert data.work.list_builds < 60

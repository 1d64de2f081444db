"""The two-part sweep (solver.threads: 2): parts share no body; one core or two, same numbers."""

from __future__ import annotations

import copy
import dataclasses

import numba
import numpy as np
import pytest
from scenes import dense_disk_box, disk_box

from cdsim.engine import simulate, solver, sync
from cdsim.engine.simulate import PARALLEL_MIN_POINTS, step


def _prepared(model, data):
    d = copy.deepcopy(data)
    simulate.predict(model, d)
    simulate.detect(model, d)
    simulate.prepare(model, d)
    simulate.free_velocity(model, d)
    return d


def test_parts_share_no_body_and_every_point_is_swept_once():
    model, data = dense_disk_box()
    d = _prepared(model, data)
    w = d.work.solver
    nc = d.contacts.count
    b = w.bounds
    assert nc >= PARALLEL_MIN_POINTS
    assert sorted(w.order[:nc]) == list(range(nc))  # a permutation: each point once
    assert b[0] == 0 and b[7] == nc and np.all(np.diff(b) >= 0)
    part = w.body_part
    # the split is balanced by work: the two parts hold about as many points
    assert abs((b[2] - b[0]) - (b[4] - b[2])) < 0.1 * nc
    # sweep-local numbers back to bodies; the parts' slots are a gap apart
    assert np.all(w.local[part == 1] >= w.local[part == 0].max() + 1 + simulate.PART_GAP)
    i = w.slot_body[w.i[:nc]]
    j = np.where(w.j[:nc] >= 0, w.slot_body[np.maximum(w.j[:nc], 0)], w.j[:nc])
    assert np.all(i >= 0) and np.all(w.local[i] == w.i[:nc])
    for p in (0, 1):
        g = slice(b[2 * p], b[2 * p + 1])
        assert np.all(j[g] >= 0) and np.all(part[i[g]] == p) and np.all(part[j[g]] == p)
        wl = slice(b[2 * p + 1], b[2 * p + 2])
        assert np.all(j[wl] < 0) and np.all(part[i[wl]] == p)
        assert np.all(model.wall_inv_mass[-1 - j[wl]] == 0.0)  # no moving wall in a part
    cut = slice(b[4], b[5])
    assert np.all(j[cut] >= 0) and np.all(part[i[cut]] != part[j[cut]])
    assert np.all(j[b[5] : b[7]] < 0)
    # both parts hold real work, the serial remainder is small
    assert b[1] - b[0] > 0.3 * nc and b[3] - b[2] > 0.3 * nc
    assert b[5] - b[4] < 0.15 * nc


def test_force_driven_wall_points_are_swept_serially():
    model, data = dense_disk_box(top_force=100.0)
    d = _prepared(model, data)
    w, b, nc = d.work.solver, d.work.solver.bounds, d.contacts.count
    moving = model.wall_inv_mass[-1 - w.j[:nc][w.j[:nc] < 0]] > 0.0
    assert moving.any()
    j = w.j[:nc]
    for p in (0, 1):
        wl = slice(b[2 * p + 1], b[2 * p + 2])
        assert np.all(model.wall_inv_mass[-1 - j[wl]] == 0.0)
    assert np.all(model.wall_inv_mass[-1 - j[b[5] : b[7]]] > 0.0)
    # each moving-wall point is swept by the thread that holds its body's part
    i = w.slot_body[w.i[:nc]]
    assert b[6] > b[5] and b[7] > b[6]
    assert np.all(w.body_part[i[b[5] : b[6]]] == 0) and np.all(w.body_part[i[b[6] : b[7]]] == 1)


def _kernel_args(model, d):
    w = d.work.solver
    v = [a.copy() for a in simulate.gather_bodies(model, d, w)]  # vx, vy, om, 1/m, 1/I
    wv = (d.wall_vx.copy(), d.wall_vy.copy())
    rn = np.zeros_like(w.rn)
    rt = np.zeros_like(w.rt)
    walls = (*wv, model.wall_nx, model.wall_ny, model.wall_inv_mass)
    return (w.bounds, w.pts, w.fac, rn, rt, tuple(v), walls)  # the kernels' arguments


@pytest.mark.skipif(not sync.SUPPORTED, reason="the threaded sweep needs x86-64 Linux")
@pytest.mark.parametrize(("coupled", "norm"), [(False, 0), (True, 0), (False, 1)])
def test_threaded_kernel_gives_the_serial_numbers(coupled, norm):
    model, data = dense_disk_box()
    d = _prepared(model, data)
    a = _kernel_args(model, d)
    b = _kernel_args(model, d)
    opts = (1e-9, 300, norm, coupled, True, True, 1.0, 0)  # norm 0: quad, 1: max
    r_serial = solver.nlgs(*a, opts)
    r_threads = solver.nlgs_threads(*b, opts)
    assert r_serial == r_threads
    assert r_serial[0] > 10  # real sweeps, not an immediate exit
    for x, y in zip((a[3], a[4], *a[5][:3]), (b[3], b[4], *b[5][:3])):  # rn, rt, vx, vy, om
        assert np.array_equal(x, y)
    assert np.array_equal(a[6][0], b[6][0]) and np.array_equal(a[6][1], b[6][1])  # walls


@pytest.mark.skipif(not sync.SUPPORTED, reason="the threaded sweep needs x86-64 Linux")
def test_threaded_kernel_with_one_thread_falls_back_to_the_same_numbers():
    model, data = dense_disk_box()
    d = _prepared(model, data)
    a = _kernel_args(model, d)
    b = _kernel_args(model, d)
    opts = (1e-6, 100, 0, False, True, True, 1.0, 0)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        r_one = solver.nlgs_threads(*a, opts)
    finally:
        numba.set_num_threads(before)
    assert r_one == solver.nlgs(*b, opts)
    assert np.array_equal(a[3], b[3]) and np.array_equal(a[5][0], b[5][0])


@pytest.mark.skipif(not sync.SUPPORTED, reason="the threaded sweep needs x86-64 Linux")
def test_two_part_runs_give_the_same_trajectory_on_one_core_or_two():
    runs = []
    before = numba.get_num_threads()
    for cores in (1, 2):
        model, data = dense_disk_box(top_force=100.0)
        numba.set_num_threads(min(cores, before))
        used = False
        try:
            for _ in range(40):
                step(model, data)
                used |= simulate.use_threads(model, data.work.solver.bounds)
        finally:
            numba.set_num_threads(before)
        assert used == (cores == 2 and before >= 2)
        runs.append((data.body_x.copy(), data.body_y.copy(), data.body_omega.copy(),
                     data.wall_px.copy(), data.wall_py.copy(), data.contact_rn.copy()))  # fmt: skip
    for x, y in zip(*runs):
        assert np.array_equal(x, y)


def test_one_thread_sweeps_one_part():
    model, data = dense_disk_box(top_force=100.0)
    one = dataclasses.replace(model, threads=1)
    d = _prepared(one, data)
    b = d.work.solver.bounds
    nc = d.contacts.count
    assert nc >= PARALLEL_MIN_POINTS
    assert b[2] == b[3] == b[4] and b[6] == b[7]  # no part 1, no cut
    j = d.work.solver.j[:nc]
    assert np.all(j[: b[1]] >= 0) and np.all(j[b[1] :] < 0)  # nlgs_one_part's layout
    assert np.all(d.work.solver.local == np.arange(model.n_bodies))
    # and it solves the same problem: both layouts converge to the same impulses
    d1 = copy.deepcopy(data)
    step(one, d1)
    d2 = copy.deepcopy(data)
    step(model, d2)
    f1 = np.sum(d1.contact_rn)
    f2 = np.sum(d2.contact_rn)
    assert abs(f1 - f2) <= 1e-3 * abs(f1)


def test_small_scenes_are_not_split():
    model, data = disk_box(n=30, seed=1)
    model = dataclasses.replace(model, threads=2)  # asked for two parts, too few points
    d = _prepared(model, data)
    b = d.work.solver.bounds
    assert d.contacts.count < PARALLEL_MIN_POINTS
    assert b[2] == b[3] == b[4] == b[5] and b[6] == b[7]  # only part 0 holds points
    assert not simulate.use_threads(model, b)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("norm", [0, 1])
def test_residual_is_the_documented_norm(norm, threads):
    """quad: sqrt(sum|W dr|^2 / sum|W r|^2); max: max|W dr| / mean|W r| over the last sweep,
    for the one-part kernel (threads 1) and the two-part one (threads 2)."""
    model, data = dense_disk_box(top_force=100.0)
    m = dataclasses.replace(model, threads=threads)
    d = _prepared(m, data)
    w = d.work.solver
    nc = d.contacts.count
    assert (w.bounds[4] > w.bounds[2]) == (threads == 2)

    def run(sweeps):
        a = _kernel_args(m, d)
        opts = (0.0, sweeps, norm, False, True, True, 1.0, 0)
        kernel = solver.nlgs_one_part if threads == 1 else solver.nlgs
        return kernel(*a, opts), a[3][:nc].copy(), a[4][:nc].copy()

    (_, _, _), rn0, rt0 = run(7)
    (it, res, ok), rn1, rt1 = run(8)
    assert it == 8 and not ok
    wd = np.hypot(w.wnn[:nc] * (rn1 - rn0), w.wtt[:nc] * (rt1 - rt0))
    wr = np.hypot(w.wnn[:nc] * rn1, w.wtt[:nc] * rt1)
    expected = np.sqrt(np.sum(wd**2) / np.sum(wr**2)) if norm == 0 else wd.max() / wr.mean()
    assert res == pytest.approx(expected, rel=1e-9)

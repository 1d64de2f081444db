"""The two-part sweep on two threads: the same numbers as :func:`cdsim.engine.solver.sweeps.nlgs`.

Contract: :func:`nlgs_threads` runs the two parts of each sweep at once on two
threads (:mod:`cdsim.engine.sync` barriers between the serial segment and the
parts), falling back to one thread when the second does not start; results equal
:func:`cdsim.engine.solver.sweeps.nlgs` bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from cdsim.engine import jit, sync
from cdsim.engine.solver.sweeps import (
    keep_impulses,
    max_norm_terms,
    natural_norm,
    nlgs,
    store_max_norm_terms,
    sums_residual,
    sweep_segments,
)

_REGISTERED = 16  # sync slots (64 bytes apart): threads started, stop flag
_STOP = 24
_SERIAL = 1000  # _REGISTERED value once thread 0 has taken the whole solve
_START_SPINS = 20000  # rounds thread 0 waits for thread 1 before solving alone


@jit.hot
def _nlgs_worker(p, state, sums, bounds, pts, fac, rn, rt, bodies, walls, opts):
    """Thread p of :func:`nlgs_threads`: sweeps its part; thread 0 also the serial points.

    Returns (iterations, residual, converged) on thread 0, (0, 0.0, True) on
    thread 1 (the caller keeps thread 0's).

    Per sweep: thread 0 sweeps the points across the cut and part 0's points
    on moving walls, barrier, thread 1 part 1's points on moving walls (on the
    core whose cache holds those bodies: a point swept by the other core costs
    about 270 ns here instead of 15, BENCHMARKS.md), barrier, both parts at once,
    barrier; thread 0 then evaluates the norm and starts the next sweep or
    raises the stop flag, which both read after the next barrier. If thread 1
    has not started after _START_SPINS rounds (a machine too loaded to give it a core,
    or a runtime running both prange iterations on one thread), thread 0
    solves alone with the serial sweeps (same order, same numbers) and
    thread 1 returns at once when it starts.
    """
    tol, max_iter, norm, coupled, grain_friction, wall_friction, relax = opts[:7]
    c_wnn, c_wtt = pts[8], pts[9]
    flags = (coupled, grain_friction, wall_friction, relax, sums)
    # positions in _SEGMENT_ORDER, as int64 whatever the type of p: the serial points of
    # thread 0 [zero, two), of thread 1 [two, two + 1), this thread's part [mine, mine + 2)
    zero = np.int64(0)
    two = np.int64(2)
    mine = np.int64(3) + 2 * np.int64(p)
    it = 0
    res = 0.0
    ok = True
    before = sync.atomic_add(state, _REGISTERED, 1)
    if p == 1:
        if before >= _SERIAL:
            return it, res, ok
    else:
        spins = 0
        while sync.atomic_load(state, _REGISTERED) < 2:
            spins += 1
            if spins > sync.SPINS_BEFORE_YIELD:
                sync.yield_core()
            if spins > _START_SPINS and sync.atomic_cas(state, _REGISTERED, 1, _SERIAL):
                return nlgs(bounds, pts, fac, rn, rt, bodies, walls, opts)
    n_c = bounds[7]
    rn_prev = np.empty(n_c if norm == 1 and p == 0 else 0)
    rt_prev = np.empty(n_c if norm == 1 and p == 0 else 0)
    moving_1 = bounds[7] > bounds[6]
    if not moving_1:
        sums[3, 0] = 0.0
        sums[3, 1] = 0.0
    gen = 0
    while True:
        if p == 0:
            if it > 0:  # end of sweep `it`: the norm
                if norm == 1:
                    terms = max_norm_terms(n_c, c_wnn, c_wtt, rn, rt, rn_prev, rt_prev)
                    store_max_norm_terms(terms[0], terms[1], sums)
                if norm == 2:  # thread 1 waits at the barrier: the velocities are still
                    res, stop = natural_norm(n_c, pts, rn, rt, bodies, walls)
                else:
                    res, stop = sums_residual(sums, n_c, norm)
                ok = stop or res < tol
                if ok or it >= max_iter:
                    sync.atomic_add(state, _STOP, 1)
            if sync.atomic_load(state, _STOP) == 0:  # sweep it + 1 starts: the serial points
                it += 1
                if norm == 1:  # thread 1 waits at the barrier: nothing moves
                    keep_impulses(n_c, rn, rt, rn_prev, rt_prev)
                sweep_segments(zero, two, bounds, pts, fac, rn, rt, bodies, walls, *flags)
        gen = sync.barrier(state, gen)
        if sync.atomic_load(state, _STOP) > 0:
            return it, res, ok
        if moving_1:  # part 1's points on moving walls, on the core that holds part 1
            if p == 1:
                sweep_segments(two, two + 1, bounds, pts, fac, rn, rt, bodies, walls, *flags)
            gen = sync.barrier(state, gen)
        # this thread's part
        sweep_segments(mine, mine + 2, bounds, pts, fac, rn, rt, bodies, walls, *flags)
        gen = sync.barrier(state, gen)


@jit.hot_parallel
def nlgs_threads(bounds, pts, fac, rn, rt, bodies, walls, opts):
    """:func:`nlgs` with parts 0 and 1 swept at the same time on two threads; same result.

    Parts 0 and 1 share no body and no moving wall (:func:`sweep_order`), so
    sweeping them at the same time or one after the other gives the same
    numbers; the serial points and the norm follow on thread 0 between two
    spin barriers (:mod:`cdsim.engine.sync`). The threads are launched once per call
    (a numba parallel region per sweep would cost more than it saves).
    Needs two threads (numba.get_num_threads() >= 2) to gain anything; with
    one it still returns the right answer after a short wait.
    """
    if bounds[7] == 0:
        return 0, 0.0, True
    state = np.empty(32, np.int64)
    for a in range(32):
        state[a] = 0
    sums = np.zeros((4, 8))  # rows 64 bytes apart: the two threads write their own
    # each thread's answer, written here rather than inside the worker: a store the
    # parallel region cannot see would not be read back reliably after it
    out_it = np.zeros(2, np.int64)
    out_res = np.zeros(2)
    out_ok = np.zeros(2, np.bool_)
    for p in prange(2):
        it, res, ok = _nlgs_worker(p, state, sums, bounds, pts, fac, rn, rt, bodies, walls, opts)
        out_it[p] = it
        out_res[p] = res
        out_ok[p] = ok
    return out_it[0], out_res[0], out_ok[0]

"""scripts/lab/methods.py: every laboratory method solves small step problems (natural-map
residual to 1e-8), from the engine's warm start, and counts its work as documented; and
scripts/lab/admm.py's ADMM and its dual-cone projection."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import piston_box

from cdsim.engine import simulate
from cdsim.engine.solver.problem import natural_map_residual, step_problem
from scripts.lab import admm, methods
from scripts.stress.scenes import pentagon_jam


@pytest.fixture(scope="module")
def lm():
    return methods


def _problem(scene: str):
    if scene == "pentagons":
        sc = pentagon_jam(n=20)
        model, data, steps = sc.model, sc.data, 120
    else:
        model, data = piston_box(n=30)
        steps = 250
    for _ in range(steps):
        simulate.step(model, data)
    return step_problem(model, data)


@pytest.fixture(scope="module", params=["pentagons", "piston"])
def problem(request):
    return _problem(request.param)


def test_every_method_solves_a_small_problem(problem, lm):
    P = lm.Problem(problem)
    assert P.residual(problem.r0) > 0.0
    for name, make in lm.METHODS.items():
        gen = make(P, problem.r0)
        work, res = 0.0, np.inf
        while work < 20000 and res > 1e-8:
            work, r = next(gen)
            res = P.residual(r)
        ref, _ = natural_map_residual(problem.W, problem.q, problem.mu, r)
        assert ref == pytest.approx(res, rel=1e-9)
        assert res <= 1e-8, f"{name}: {res:.2e} after work {work}"
        # in the cones at the end (the methods that leave them, NNCG, do so by little)
        rn, rt = r[0::2], r[1::2]
        tol = 1e-9 * np.abs(rn).max()
        assert np.all(rn >= -tol) and np.all(np.abs(rt) <= problem.mu * rn + tol), name


def test_work_accounting(problem, lm):
    """NLGS: 1 a sweep, symmetric 2; NNCG 1.5 once beta is used; APGD its power
    iterations, then 1 a gradient."""
    P = lm.Problem(problem)
    g = lm.nlgs(P, problem.r0)
    assert [next(g)[0] for _ in range(3)] == [1.0, 2.0, 3.0]
    g = lm.nlgs(P, problem.r0, order="symmetric")
    assert [next(g)[0] for _ in range(2)] == [2.0, 4.0]
    g = lm.apgd(P, problem.r0, power_iterations=30)
    assert [next(g)[0] for _ in range(2)] == [31.0, 32.0]
    g = lm.nncg(P, problem.r0)
    w = [next(g)[0] for _ in range(4)]
    assert w[0] == 1.0 and all(b - a in (1.0, 1.5) for a, b in zip(w, w[1:]))


def _swept(P, problem, n=30):
    r = problem.r0.copy()
    for _ in range(n):
        P.sweep(r)
    return r


@pytest.mark.parametrize("hats", ["bilinear", "constant"])
def test_coarse_space(problem, lm, hats):
    """The coarse vectors scale the current impulses: open points stay at zero, a sliding
    point keeps r_t = s mu r_n, the hats sum to one (r itself is in the span), and T drops
    exactly the sliding points' tangential rows."""
    P = lm.Problem(problem)
    r = _swept(P, problem)
    B, T, status = lm.coarse_space(P, r, (3, 2), hats=hats)
    Bd = B.toarray()
    assert Bd.shape[1] > 1
    closed = status > 0
    assert closed.any() and (~closed).any()
    assert np.all(Bd[2 * np.flatnonzero(~closed)] == 0.0)
    assert np.all(Bd[2 * np.flatnonzero(~closed) + 1] == 0.0)
    assert Bd.sum(axis=1) == pytest.approx(np.where(np.repeat(closed, 2), r, 0.0), abs=1e-14)
    sl = np.flatnonzero(status == 2)
    s = np.sign(r[2 * sl + 1])
    assert Bd[2 * sl + 1] == pytest.approx((s * P.mu[sl])[:, None] * Bd[2 * sl], abs=1e-14)
    Td = T.toarray()
    assert np.all(Td[2 * sl + 1] == 0.0)
    st = np.flatnonzero(status == 1)
    assert np.array_equal(Td[2 * st], Bd[2 * st]) and np.array_equal(Td[2 * st + 1], Bd[2 * st + 1])
    # the anisotropic modes span the isotropic ones (n_x^2 + n_y^2 = 1)
    Ba = lm.coarse_space(P, r, (3, 2), hats=hats, modes="aniso")[0].toarray()
    c = np.linalg.lstsq(Ba, Bd, rcond=None)[0]
    assert Ba @ c == pytest.approx(Bd, abs=1e-12 * np.abs(r).max())


@pytest.mark.parametrize("solve", ["galerkin", "minres"])
def test_coarse_correction(problem, lm, solve):
    """Galerkin: after dr = B c the test rows' velocities are orthogonal to T's columns
    (T^T (u~ + W B c) = 0); minres: the active rows' velocities are no larger than before."""
    P = lm.Problem(problem)
    r = _swept(P, problem)
    u = P.W @ r + P.q
    B, T, _ = lm.coarse_space(P, r, (2, 2), modes="aniso")
    c, WB, work = lm.coarse_correction(P, r, u, B, T, solve)
    u1 = u + P.W @ (B @ c)
    assert WB @ c == pytest.approx(P.W @ (B @ c), abs=1e-12 * np.abs(u).max())
    assert work > 0.0
    if solve == "galerkin":
        scale = np.abs(T.T @ u).max() + np.abs(T.T @ (P.W @ B)).max() * np.abs(c).max()
        assert np.abs(T.T @ u1).max() <= 1e-8 * scale
    else:
        rows = np.diff(T.indptr) > 0
        assert np.linalg.norm(u1[rows]) <= np.linalg.norm(u[rows]) * (1 + 1e-12)


def test_nlgs_coarse_descent_and_solution(problem, lm):
    """nlgs_coarse keeps a correction only where it lowers the natural-map residual (the
    residual it computes from W B equals the brute-force one), and reaches NLGS's
    solution: the same velocities u~ = W r + q at 1e-10."""
    P = lm.Problem(problem)
    stats = []
    gen = lm.nlgs_coarse(P, problem.r0, period=5, grid=(2, 2), modes="aniso", stats=stats)
    res, n_seen, work = np.inf, 0, 0.0
    while res > 1e-10 and work < 40000:
        work, r = next(gen)
        if len(stats) > n_seen:  # a coarse step was taken at this iteration
            n_seen = len(stats)
            s = stats[-1]
            now = natural_map_residual(problem.W, problem.q, problem.mu, r)[0]
            assert now == pytest.approx(s["after"] if s["accepted"] else s["before"], rel=1e-9)
            if s["accepted"]:
                assert s["after"] < s["before"]
        res = P.residual(r)
    assert res <= 1e-10 and any(s["accepted"] for s in stats)
    x = problem.r0.copy()
    while P.residual(x) > 1e-10:
        P.sweep(x)
    u, v = P.W @ r + P.q, P.W @ x + P.q
    assert u == pytest.approx(v, abs=1e-6 * np.abs(P.q).max())


def test_dual_cone_projection():
    """scripts/lab/admm.py: z = proj_C*(y) is in C* = {z_n >= mu |z_t|}, y - z is in -C and
    orthogonal to z (Moreau's decomposition), and a point of C* is its own projection."""
    rng = np.random.default_rng(3)
    y = rng.normal(size=(2, 500))
    mu = rng.uniform(0.0, 1.0, 500)
    mu[:50] = 0.0
    zn, zt = admm.project_dual_cone(y[0], y[1], mu)
    assert np.all(zn >= mu * np.abs(zt) - 1e-12)
    dn, dt = zn - y[0], zt - y[1]  # -(y - z), in C
    assert np.all(np.abs(dt) <= mu * dn + 1e-12)
    np.testing.assert_allclose(zn * dn + zt * dt, 0.0, atol=1e-12)
    zn2, zt2 = admm.project_dual_cone(zn, zt, mu)
    np.testing.assert_allclose(zn2, zn, atol=1e-12)
    np.testing.assert_allclose(zt2, zt, atol=1e-12)


def test_admm_solves_a_small_problem(problem, lm):
    """scripts/lab/admm.py: ADMM in the velocities reaches the natural-map residual 1e-6 from
    the engine's warm start, in the cones."""
    P = lm.Problem(problem)
    start = P.residual(problem.r0)
    gen = admm.admm(P, problem.r0, beta=10.0)
    res = np.inf
    for _ in range(5000):
        _, r = next(gen)
        res = P.residual(r)
        if res < 1e-6:
            break
    assert res < 1e-6 < start, f"{res:.2e} (warm start {start:.2e})"
    ref, _ = natural_map_residual(problem.W, problem.q, problem.mu, r)
    assert ref == pytest.approx(res, rel=1e-9)
    rn, rt = r[0::2], r[1::2]
    tol = 1e-9 * np.abs(rn).max()
    assert np.all(rn >= -tol) and np.all(np.abs(rt) <= problem.mu * rn + tol)

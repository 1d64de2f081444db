"""scripts/lab/admm.py: the dual-cone projection, and ADMM solving small step problems to the
natural-map residual 1e-6 from the engine's warm start, in the cones."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import piston_box

from cdsim.engine import simulate
from cdsim.engine.solver.problem import natural_map_residual, step_problem
from scripts.lab import admm
from scripts.lab import methods as lm
from scripts.stress.scenes import pentagon_jam


def test_dual_cone_projection():
    """z = proj_C*(y) is in C* = {z_n >= mu |z_t|}, y - z is in -C and orthogonal to z
    (Moreau's decomposition), and a point of C* is its own projection."""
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


@pytest.mark.parametrize("scene", ["pentagons", "piston"])
def test_admm_solves_a_small_problem(scene):
    p = _problem(scene)
    P = lm.Problem(p)
    start = P.residual(p.r0)
    gen = admm.admm(P, p.r0, beta=10.0)
    res = np.inf
    for _ in range(5000):
        _, r = next(gen)
        res = P.residual(r)
        if res < 1e-6:
            break
    assert res < 1e-6 < start, f"{scene}: {res:.2e} (warm start {start:.2e})"
    ref, _ = natural_map_residual(p.W, p.q, p.mu, r)
    assert ref == pytest.approx(res, rel=1e-9)
    rn, rt = r[0::2], r[1::2]
    tol = 1e-9 * np.abs(rn).max()
    assert np.all(rn >= -tol) and np.all(np.abs(rt) <= p.mu * rn + tol)

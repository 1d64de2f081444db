"""Every solver.method on the analytic cases and invariants the default one passes.

Each test here runs a test of tests/test_simulate.py or tests/test_polygons.py with the
scenes built for another method: the scenes take their solver settings from
tests/specs.py (the schema's defaults), whose SolverSpec is replaced for the test by one
with ``method`` set. The first test checks that the replacement reaches the engine, so
the others cannot pass by running the default method.
"""

from __future__ import annotations

import copy
import dataclasses
import functools

import numpy as np
import pytest
import specs as specs_module
import test_polygons
import test_simulate
from scenes import disk_box, disk_column

from cdsim.config import SolverSpec
from cdsim.engine import simulate
from cdsim.engine.codes import METHOD_NAMES

OTHER_METHODS = [m for m in METHOD_NAMES if m != "nlgs"]


@pytest.fixture(params=OTHER_METHODS)
def method(request, monkeypatch):
    monkeypatch.setattr(
        specs_module, "SolverSpec", functools.partial(SolverSpec, method=request.param)
    )
    return request.param


def test_the_scenes_run_the_method(method):
    model, _ = disk_column()
    assert model.method == METHOD_NAMES.index(method)


def test_static_column(method):
    test_simulate.test_static_column_forces_equal_weight_above(1.0)


@pytest.mark.parametrize("mu, rolls", [(0.5, True), (0.05, False)])
def test_rolling_or_sliding_disk(method, mu, rolls):
    test_simulate.test_disk_on_incline_rolls_or_slides(mu, rolls)


def test_impact(method):
    test_simulate.test_head_on_impact_conserves_momentum()


def test_no_energy_created_and_the_cone(method):
    test_simulate.test_closed_box_never_gains_energy_and_respects_the_cone()


def test_force_driven_wall(method):
    test_simulate.test_force_driven_wall_reaches_equilibrium_with_its_load()


def test_pentagon_at_rest(method):
    test_polygons.test_pentagon_resting_on_an_edge_on_a_floor()


def test_stack_of_polygons(method):
    test_polygons.test_stack_of_squares_and_edge_edge_contact_carry_the_weight_above()


@pytest.mark.parametrize("alpha_deg, mu", [(20.0, 0.5), (30.0, 0.3)])
def test_square_on_incline(method, alpha_deg, mu):
    test_polygons.test_square_on_incline_sticks_or_slides(alpha_deg, mu)


@pytest.mark.parametrize("name", OTHER_METHODS)
def test_same_solution_as_nlgs_when_converged(name):
    """One step of a dense disk box solved tightly by each method: the same body
    velocities (unique where impulses are not) and wall forces as NLGS's."""
    model, data = disk_box(n=120, seed=4, speed=0.3)
    model = dataclasses.replace(model, gravity=(0.0, -9.81))
    for _ in range(200):
        simulate.step(model, data)
    out = {}
    for m in ("nlgs", name):
        mm = dataclasses.replace(
            model, tolerance=1e-9, max_iterations=200000, norm=2, method=METHOD_NAMES.index(m)
        )
        d = copy.deepcopy(data)
        simulate.step(mm, d)
        assert d.converged and d.natural_residual < 1e-9
        out[m] = (d.body_vx.copy(), d.body_vy.copy(), d.wall_reaction.copy(), d.iterations)
    scale = np.abs(out["nlgs"][0]).max() + np.abs(out["nlgs"][1]).max()
    np.testing.assert_allclose(out[name][0], out["nlgs"][0], atol=1e-6 * scale)
    np.testing.assert_allclose(out[name][1], out["nlgs"][1], atol=1e-6 * scale)
    f = np.abs(out["nlgs"][2]).max()
    np.testing.assert_allclose(out[name][2], out["nlgs"][2], atol=1e-5 * f)

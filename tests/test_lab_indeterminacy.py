"""scripts/lab/indeterminacy.py on hand-made problems: a disk squeezed between the fixed
bottom wall and the velocity-driven top wall carries any vertical self-stress (sigma_yy from
0 to unbounded, at the same velocities), and the same disk resting on the bottom wall alone
carries exactly its own impulse (a zero range)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from cdsim.engine.solver.problem import POINT_WALL
from scripts.lab.indeterminacy import stress_range

R, DT, MASS = 0.01, 1e-3, 0.5


def _disk(points: str) -> SimpleNamespace:
    """One disk (3 degrees of freedom) at the centre of a 0.1 x 0.1 box, with a point on the
    bottom wall (2; normal (0, -1) from the disk to the wall) and, for "both", one on the top
    wall (3; normal (0, 1)). H's columns for a grain-wall point: -n, -a x n (normal) and -t,
    -a x t (tangent t = (-n_y, n_x)) on the disk's rows, a the contact point from the centre;
    neither wall is force-driven, so neither is a degree of freedom."""
    ns = [(0.0, -1.0)] + ([(0.0, 1.0)] if points == "both" else [])
    walls = [2, 3][: len(ns)]
    cols = []
    for nx, ny in ns:
        ax, ay = R * nx, R * ny
        tx, ty = -ny, nx
        cols.append([-nx, -ny, -(ax * ny - ay * nx)])
        cols.append([-tx, -ty, -(ax * ty - ay * tx)])
    H = sp.csr_matrix(np.array(cols).T)
    k = len(ns)
    return SimpleNamespace(
        n_c=k, mu=np.full(k, 0.5), H=H, kind=np.full(k, POINT_WALL, np.int8),
        wall=np.array(walls), nx=np.array([n[0] for n in ns]), ny=np.array([n[1] for n in ns]),
        dt=DT, box=(0.1, 0.1), inv_mass=np.array([1 / MASS, 1 / MASS, 2 / (MASS * R * R)]),
    )  # fmt: skip


def test_a_squeezed_disk_carries_any_vertical_self_stress():
    p = _disk("both")
    r = np.array([2e-3, 0.0, 2e-3, 0.0])  # equal and opposite: H r = 0
    assert np.allclose(p.H @ r, 0.0)
    out = stress_range(p, r)
    assert out["syy"] == pytest.approx(2e-3 / DT / 0.1)  # 0.5 (f_bottom - f_top) / width
    assert out["syy_min"] == pytest.approx(0.0, abs=1e-9)
    assert out["syy_max"] == np.inf
    assert out["sxx_min"] == out["sxx_max"] == 0.0


def test_a_resting_disk_carries_its_own_impulse_only():
    p = _disk("bottom")
    r = np.array([3e-3, 0.0])
    out = stress_range(p, r)
    assert out["syy_min"] == pytest.approx(out["syy"], rel=1e-9)
    assert out["syy_max"] == pytest.approx(out["syy"], rel=1e-9)
    assert out["syy"] == pytest.approx(0.5 * 3e-3 / DT / 0.1)

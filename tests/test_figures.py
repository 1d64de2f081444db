"""make_figures on small synthetic runs (pentagons and disks) writes the seven PNGs."""

from __future__ import annotations

import numpy as np
import pandas as pd

from cdsim.analysis import TableRun, curves
from cdsim.figures import FIGURE_FILES, make_figures, polygon_vertices


def synthetic_run(polygons: bool, seed: int = 3, nx: int = 6, ny: int = 12) -> TableRun:
    """A square lattice of grains in a shrinking box, random lattice-neighbour forces."""
    rng = np.random.default_rng(seed)
    d = 0.02
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    ix, iy = ix.ravel(), iy.ravel()
    n = ix.size
    diam = rng.choice([0.8 * d, d], n)
    bodies0 = pd.DataFrame(
        {
            "x": (ix + 0.5) * d,
            "y": (iy + 0.5) * d,
            "angle": rng.uniform(0, 2 * np.pi, n),
            "vx": 0.0,
            "vy": 0.0,
            "omega": 0.0,
            "shape": "polygon" if polygons else "disk",
            "diameter": diam,
            "sides": 5 if polygons else 0,
            "mass": 1.0,
        }
    )
    idx = ix * ny + iy
    right, up = ix < nx - 1, iy < ny - 1
    i = np.concatenate([idx[right], idx[up]])
    j = np.concatenate([idx[right] + ny, idx[up] + 1])
    nxv = np.concatenate([np.ones(right.sum()), np.zeros(up.sum())])
    nyv = 1.0 - nxv
    kinds = ["disk-disk"] * i.size
    if polygons:
        kinds = np.where(rng.uniform(size=i.size) < 0.3, "edge-edge", "vertex-edge")
    stages = ["compact"] * 2 + ["shear"] * 5
    kinds_stage = ["isotropic"] * 2 + ["biaxial"] * 5
    heights = [
        ny * d * 1.01,
        ny * d,
        ny * d,
        0.97 * ny * d,
        0.94 * ny * d,
        0.9 * ny * d,
        0.85 * ny * d,
    ]
    contacts, walls, bodies = [], [], []
    for k, h in enumerate(heights):
        fn = rng.exponential(1.0, i.size) * (1 + 0.5 * nyv * (k >= 2))
        fn[rng.uniform(size=i.size) < 0.1] = 0.0
        tab = pd.DataFrame(
            {
                "i": i,
                "j": j,
                "kind": kinds,
                "contact": np.arange(i.size),
                "x": 0.0,
                "y": 0.0,
                "nx": nxv,
                "ny": nyv,
                "fn": fn,
                "ft": 0.1 * rng.standard_normal(i.size),
                "gap": 0.0,
                "lx": d * nxv,
                "ly": d * nyv,
            }
        )
        ee = tab[tab["kind"] == "edge-edge"].copy()
        tab = pd.concat([tab, ee], ignore_index=True)  # second point of each edge-edge contact
        contacts.append(tab)
        bodies.append(bodies0.assign(y=bodies0["y"] * h / (ny * d)))
        walls.append(
            pd.DataFrame(
                {
                    "name": ["left", "right", "bottom", "top"],
                    "x": [0.0, nx * d, 0.0, 0.0],
                    "y": [0.0, 0.0, 0.0, h],
                    "nx": [1.0, -1.0, 0.0, 0.0],
                    "ny": [0.0, 0.0, 1.0, -1.0],
                    "fx": [10.0, -10.0, 0.0, 0.0],
                    "fy": [0.0, 0.0, 10.0 + k, -10.0 - k],
                    "vx": 0.0,
                    "vy": 0.0,
                }
            )
        )
    steps = pd.DataFrame(
        {
            "step": np.arange(len(heights)) * 10,
            "time": np.arange(len(heights)) * 0.01,
            "stage": stages,
            "stage_kind": kinds_stage,
            "iterations": 20,
            "residual": 1e-5,
            "n_contacts": [len(c) for c in contacts],
        }
    )
    name = "pentagons" if polygons else "disks"
    return TableRun(steps, contacts, bodies, walls, {"name": name, "density": 2600.0})


def test_polygon_vertices():
    b = pd.DataFrame({"x": [1.0], "y": [2.0], "angle": [0.0], "diameter": [2.0], "sides": [5]})
    (v,) = polygon_vertices(b)
    assert v.shape == (1, 5, 2)
    assert np.allclose(v[0, 0], [2.0, 2.0])
    assert np.allclose(np.hypot(v[0, :, 0] - 1.0, v[0, :, 1] - 2.0), 1.0)


def test_make_figures_writes_seven_pngs(tmp_path):
    runs = [synthetic_run(True), synthetic_run(False, seed=4)]
    cvs = [curves(r) for r in runs]
    paths = make_figures(runs, tmp_path / "figs", labels=["S1", "S2"], curves_list=cvs)
    assert [p.name for p in paths] == list(FIGURE_FILES)
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in (tmp_path / "figs").iterdir() if p.suffix != ".png"]


def test_make_figures_single_run_default_labels(tmp_path):
    paths = make_figures([synthetic_run(False)], tmp_path)
    assert len(paths) == 7 and all(p.stat().st_size > 0 for p in paths)

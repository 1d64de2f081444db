"""make_figures on small synthetic runs (pentagons and disks): the seven figures, their
formats, resolution, strain axis, titles, legends and keys, and the refusal to overwrite."""

from __future__ import annotations

import math
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection

from cdsim.analysis import TableRun, curves
from cdsim.analysis import figures as figmod
from cdsim.analysis.figures import (
    FIGURE_FILES,
    FIGURE_NAMES,
    FiguresError,
    make_figures,
    polygon_vertices,
)


def synthetic_run(
    polygons: bool, seed: int = 3, nx: int = 6, ny: int = 12, final: float = 0.85
) -> TableRun:
    """A square lattice of grains in a shrinking box, random lattice-neighbour forces.

    The box height ends at ``final`` x its start (eq = -ln(final) at the last record).
    """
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
    shear = [0.97, 0.94, 0.9, 0.85] if final == 0.85 else list(np.geomspace(0.97, final, 4))
    heights = [ny * d * f for f in [1.01, 1.0, 1.0, *shear]]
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


@pytest.fixture
def drawn(monkeypatch):
    """The figures make_figures draws, by file stem, kept open for inspection."""
    figs = {}
    save, close = figmod._save, figmod.plt.close

    def keep(fig, path, fmt, dpi):
        figs[Path(path).stem] = fig
        return save(fig, path, fmt, dpi)

    monkeypatch.setattr(figmod, "_save", keep)
    monkeypatch.setattr(figmod.plt, "close", lambda fig: None)
    yield figs
    for fig in figs.values():
        close(fig)


@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_formats(tmp_path, fmt, magic):
    paths = make_figures([synthetic_run(False)], tmp_path, fmt=fmt)
    assert [p.name for p in paths] == [f"{n}.{fmt}" for n in FIGURE_NAMES]
    assert all(p.read_bytes()[: len(magic)] == magic for p in paths)


def _png_size(p: Path) -> tuple[int, int]:
    head = p.read_bytes()[16:24]
    return int.from_bytes(head[:4], "big"), int.from_bytes(head[4:], "big")


def test_dpi_scales_the_pngs(tmp_path):
    run = synthetic_run(False)
    cv = [curves(run)]
    low = make_figures([run], tmp_path / "a", curves_list=cv, dpi=50)
    high = make_figures([run], tmp_path / "b", curves_list=cv, dpi=100)
    for lo, hi in zip(low, high):
        (w0, h0), (w1, h1) = _png_size(lo), _png_size(hi)
        # twice the pixels (within the few the tight bounding box's text extents move)
        assert abs(w1 / w0 - 2) < 0.15 and abs(h1 / h0 - 2) < 0.15


def test_bad_options_are_refused(tmp_path):
    run = synthetic_run(False)
    for kw, msg in (({"fmt": "jpg"}, "format 'jpg'"), ({"x": "e2"}, "x axis 'e2'"),
                    ({"dpi": 0}, "dpi 0")):  # fmt: skip
        with pytest.raises(FiguresError, match=msg):
            make_figures([run], tmp_path, **kw)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("x", ["eq", "e1"])
def test_strain_axis(tmp_path, drawn, x):
    run = synthetic_run(False)
    cv = curves(run)
    make_figures([run], tmp_path, curves_list=[cv], x=x)
    b = cv[cv["stage_kind"] == "biaxial"]
    ref = cv.iloc[[1]]  # the strain reference: the record before the first biaxial one
    want = pd.concat([ref, b])[x].to_numpy()
    for stem in ("fig2_q_over_p", "fig4_fabric", "fig5_force_anisotropy",
                 "fig7_stress_force_fabric"):  # fmt: skip
        ax = drawn[stem].axes[0]
        for line in ax.get_lines():
            np.testing.assert_array_equal(line.get_xdata(), want)
        assert ax.get_xlabel() == figmod.X_AXES[x]


def test_snapshot_titles_and_size_class_legend(tmp_path, drawn):
    run = synthetic_run(True)
    make_figures([run], tmp_path, labels=["S1"])
    fig = drawn["fig1_snapshots"]
    assert fig._suptitle.get_text() == "Packings: end of the isotropic compaction"
    ax = fig.axes[0]
    title = ax.get_title()
    assert title.startswith("S1\ncompact (isotropic), t = 0.01 s\nstep 10,")
    entries = [t.get_text() for t in ax.get_legend().get_texts()]
    d = run.bodies(1)["diameter"]
    want = [f"d = {v * 1e3:.4g} mm ({(d == v).sum()})" for v in sorted(set(d))]
    assert entries == want  # one entry per size class, with its count
    faces = [c for c in ax.collections if isinstance(c, PolyCollection)][0].get_facecolors()
    assert len({tuple(np.round(f, 6)) for f in faces}) == len(want)  # one shade a class


def test_polar_title_says_whether_the_residual_state_was_reached(tmp_path, drawn):
    make_figures([synthetic_run(False)], tmp_path / "a")  # eq ends at 0.16
    title = drawn["fig3_polar"].axes[0].get_title()
    assert title.endswith("last record, before the residual state (eq = 0.3)")
    run = synthetic_run(False, final=math.exp(-0.42))
    cv = curves(run)
    assert abs(cv["eq"].iloc[-2] - 0.3) < 0.02  # a record at the residual state
    make_figures([run], tmp_path / "b", curves_list=[cv])
    assert drawn["fig3_polar"].axes[0].get_title() == r"$P(\theta)$: residual state (eq = 0.3)"
    # the radial labels stand where the curve is lowest
    ax = drawn["fig3_polar"].axes[0]
    line = ax.get_lines()[0]
    th, r = line.get_xdata(), line.get_ydata()
    lowest = math.degrees(th[np.argmin(r[: len(r) // 2])])
    assert abs(ax.get_rlabel_position() - lowest) < 1e-9


def test_force_network_over_grains_with_a_width_key(tmp_path, drawn):
    run = synthetic_run(False)
    make_figures([run], tmp_path)
    ax = drawn["fig6_force_network"].axes[0]
    kinds = [type(c) for c in ax.collections]
    assert kinds.index(EllipseCollection) < kinds.index(LineCollection)  # grains under chains
    chains = ax.collections[kinds.index(LineCollection)]
    key = ax.get_legend()
    widths = [h.get_linewidth() for h in key.legend_handles]
    assert [t.get_text() for t in key.get_texts()] == ["1", "2", "4"]
    np.testing.assert_allclose(np.array(widths) / widths[0], [1, 2, 4])
    # the key's unit width is the chains' width of the mean force
    lw = np.asarray(chains.get_linewidths())
    np.testing.assert_allclose(lw.mean(), widths[0], rtol=1e-9)


def test_refuses_to_overwrite_unless_forced(tmp_path):
    run = synthetic_run(False)
    paths = make_figures([run], tmp_path)
    before = [p.stat().st_mtime_ns for p in paths]
    with pytest.raises(FiguresError, match="fig1_snapshots.png exists; use --force"):
        make_figures([run], tmp_path, force=False)
    assert [p.stat().st_mtime_ns for p in paths] == before
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o666 & ~_umask() for p in paths)


def _umask() -> int:
    import os

    m = os.umask(0o022)
    os.umask(m)
    return m

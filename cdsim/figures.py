"""The study's seven figures (PROTOCOL.md, "Figures the study shows") from runs.

Contract: :func:`make_figures` takes runs (objects with the interface of
:func:`cdsim.read_run`'s, e.g. :class:`cdsim.analysis.TableRun`, or paths of
run files) and writes seven PNG files into a directory, each overlaying every
run (S1 and S2): one colour per run, the same colour in every figure. It never
imports the engine; all quantities come from :mod:`cdsim.analysis`, whose
:func:`~cdsim.analysis.curves` is computed once per run (or passed in).

Figures (file names in ``FIGURE_FILES``):

1. ``fig1_snapshots.png``: the packings after isotropic compaction (last
   record of the isotropic stage, else the first biaxial record, else the
   first), one panel per run; polygons as polygons (PolyCollection), disks as
   circles (EllipseCollection), the walls as the box.
2. ``fig2_q_over_p.png``: q/p against eq (biaxial records from the strain
   reference; every record without a biaxial stage), solid; q/p from the
   walls dotted. Figures 4, 5 and 7 show the same records.
3. ``fig3_polar.png``: polar P(theta) (pi-periodic, drawn over 2 pi) in the
   residual state, the record nearest eq = 0.3 (else the last).
4. ``fig4_fabric.png``: a against eq.
5. ``fig5_force_anisotropy.png``: an (solid) and at (dashed) against eq.
6. ``fig6_force_network.png``: normal forces in the residual state, one panel
   per run: a segment between the centres of each force-carrying grain-grain
   contact (edge-edge once), width proportional to fn/<fn>.
7. ``fig7_stress_force_fabric.png``: q/p (solid) with (a + an + at)/2 (dashed)
   against eq.

Everything is vectorised: collections of all grains or contacts, no Python
loop over grains or contacts. matplotlib's Agg backend; each PNG is written to
a temporary file and renamed into place.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from . import analysis  # noqa: E402

FIGURE_FILES = (
    "fig1_snapshots.png",
    "fig2_q_over_p.png",
    "fig3_polar.png",
    "fig4_fabric.png",
    "fig5_force_anisotropy.png",
    "fig6_force_network.png",
    "fig7_stress_force_fabric.png",
)
DPI = 130
COLORS = ("C0", "C3", "C2", "C1", "C4", "C5", "C6", "C7")


def polygon_vertices(bodies: pd.DataFrame) -> list[np.ndarray]:
    """Vertices of the polygons of a body table: a list of (m, n, 2) arrays, one per n.

    Vertex k of a regular n-gon is x + R (cos(angle + 2 pi k/n), sin(...)),
    R = diameter/2 (circumscribed).
    """
    sides = bodies["sides"].to_numpy(dtype=int) if "sides" in bodies else np.zeros(len(bodies))
    out = []
    for n in np.unique(sides[sides >= 3]):
        sel = sides == n
        x, y = bodies["x"].to_numpy()[sel], bodies["y"].to_numpy()[sel]
        ang = bodies["angle"].to_numpy()[sel] if "angle" in bodies else np.zeros(sel.sum())
        r = 0.5 * bodies["diameter"].to_numpy()[sel]
        phase = ang[:, None] + 2.0 * math.pi * np.arange(n)[None, :] / n
        out.append(np.stack([x[:, None] + r[:, None] * np.cos(phase),
                             y[:, None] + r[:, None] * np.sin(phase)], axis=-1))  # fmt: skip
    return out


def _box_patch(row: pd.Series) -> Rectangle:
    return Rectangle(
        (row["x_left"], row["y_bottom"]),
        row["l"],
        row["h"],
        fill=False,
        edgecolor="k",
        linewidth=1.2,
    )


def _frame(ax: Any, row: pd.Series) -> None:
    """Equal aspect, limits on the box with a small margin."""
    m = 0.03 * max(row["l"], row["h"])
    ax.set_xlim(row["x_left"] - m, row["x_right"] + m)
    ax.set_ylim(row["y_bottom"] - m, row["y_top"] + m)
    ax.set_aspect("equal")
    ax.set_axis_off()


def draw_packing(ax: Any, bodies: pd.DataFrame, row: pd.Series, color: str = "C0") -> None:
    """Grains of one record on ``ax``: polygons (PolyCollection), disks (EllipseCollection)."""
    sides = bodies["sides"].to_numpy(dtype=int) if "sides" in bodies else np.zeros(len(bodies))
    d = bodies["diameter"].to_numpy()
    # shade by size class: the larger, the darker
    rel = (d - d.min()) / (np.ptp(d) or 1.0)
    face = matplotlib.colors.to_rgba_array([color] * len(d))
    face[:, 3] = 0.35 + 0.5 * rel
    for verts in polygon_vertices(bodies):
        n = verts.shape[1]
        sel = sides == n
        ax.add_collection(
            PolyCollection(verts, facecolors=face[sel], edgecolors="k", linewidths=0.2)
        )
    disk = sides < 3
    if disk.any():
        xy = np.column_stack([bodies["x"].to_numpy()[disk], bodies["y"].to_numpy()[disk]])
        ax.add_collection(
            EllipseCollection(
                d[disk],
                d[disk],
                np.zeros(disk.sum()),
                units="xy",
                offsets=xy,
                offset_transform=ax.transData,
                facecolors=face[disk],
                edgecolors="k",
                linewidths=0.2,
            )
        )
    ax.add_patch(_box_patch(row))
    _frame(ax, row)


def draw_force_network(
    ax: Any, contacts: pd.DataFrame, bodies: pd.DataFrame, row: pd.Series, width: float = 1.0
) -> None:
    """Force chains: segments centre i -> centre j, linewidth = width * fn/<fn>."""
    g = analysis.grain_contacts(contacts)
    if len(g):
        bx, by = bodies["x"].to_numpy(), bodies["y"].to_numpy()
        i, j = g["i"].to_numpy(), g["j"].to_numpy()
        seg = np.stack([np.column_stack([bx[i], by[i]]), np.column_stack([bx[j], by[j]])], axis=1)
        fn = g["fn"].to_numpy()
        lw = width * fn / fn.mean()
        order = np.argsort(fn)  # strongest on top
        ax.add_collection(LineCollection(seg[order], linewidths=lw[order], colors="k"))
    ax.add_patch(_box_patch(row))
    _frame(ax, row)


def _biaxial(cv: pd.DataFrame) -> pd.DataFrame:
    """The biaxial records of a curves table and the strain reference before them (eq = 0);
    every record without a biaxial stage."""
    kinds = cv["stage_kind"].to_numpy().astype(str) if "stage_kind" in cv else None
    if kinds is None or not (kinds == "biaxial").any():
        return cv
    sel = kinds == "biaxial"
    sel[analysis.reference_record(kinds)] = True
    return cv[sel]


def _snapshot_record(cv: pd.DataFrame, chosen: dict[str, int]) -> int:
    if "isotropic_end" in chosen:
        return chosen["isotropic_end"]
    return analysis.reference_record(cv["stage_kind"].to_numpy().astype(str))


def _save(fig: Any, path: Path) -> Path:
    analysis.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def _panels(n: int, row_list: Sequence[pd.Series]) -> tuple[Any, np.ndarray]:
    """One panel per run, sized on the boxes' aspect ratio and on the grains across.

    Panel width: 0.08 inch per mean diameter across the box, within [3.2, 8] inches.
    """
    aspect = max((r["h"] / r["l"]) if r["l"] > 0 else 1.0 for r in row_list)
    across = max(r["l"] / r["mean_diameter"] if r["mean_diameter"] > 0 else 0 for r in row_list)
    w = float(np.clip(0.08 * across, 3.2, 8.0))
    h = min(w * aspect, 2.5 * w) + 0.6
    fig, axes = plt.subplots(1, n, figsize=(w * n, h), squeeze=False)
    return fig, axes[0]


def _curve_axes(xlabel: str, ylabel: str) -> tuple[Any, Any]:
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return fig, ax


def _resolve(runs: Sequence[Any]) -> list[Any]:
    out = []
    for r in runs:
        if isinstance(r, (str, os.PathLike)):
            from . import read_run

            r = read_run(r)
        out.append(r)
    return out


def make_figures(
    runs: Sequence[Any],
    outdir: str | os.PathLike,
    labels: Sequence[str] | None = None,
    curves_list: Sequence[pd.DataFrame] | None = None,
) -> list[Path]:
    """Draw the PROTOCOL's seven figures for one or more runs into ``outdir``.

    runs: run objects or run-file paths (S1, S2, ...); labels: one per run
    (default: the config's ``name``, else "run k"); curves_list: their
    :func:`cdsim.analysis.curves` if already computed. Returns the seven PNG
    paths in figure order (``FIGURE_FILES``).
    """
    runs = _resolve(runs)
    if not runs:
        raise ValueError("make_figures: no run")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    if labels is None:
        labels = [
            str((getattr(r, "config", None) or {}).get("name") or f"run {k}")
            for k, r in enumerate(runs)
        ]
    labels = list(labels)
    cvs = list(curves_list) if curves_list is not None else [analysis.curves(r) for r in runs]
    chosen = [analysis.select_records(cv) for cv in cvs]
    colors = [COLORS[k % len(COLORS)] for k in range(len(runs))]
    paths: list[Path] = []
    n = len(runs)

    # 1. packings after isotropic compaction
    snap = [_snapshot_record(cv, ch) for cv, ch in zip(cvs, chosen)]
    rows = [cv.iloc[k] for cv, k in zip(cvs, snap)]
    fig, axes = _panels(n, rows)
    for ax, run, k, row, lab, col in zip(axes, runs, snap, rows, labels, colors):
        draw_packing(ax, run.bodies(k), row, col)
        ax.set_title(f"{lab}\nphi = {row['phi']:.3f} (step {int(row['step'])})", fontsize=9)
    fig.suptitle("Packings after isotropic compaction")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[0]))

    # 2. q/p against eq
    fig, ax = _curve_axes(r"$\varepsilon_q$", r"$q/p$")
    for cv, lab, col in zip(cvs, labels, colors):
        b = _biaxial(cv)
        ax.plot(b["eq"], b["q_over_p"], color=col, label=lab)
        ax.plot(b["eq"], b["q_over_p_walls"], color=col, ls=":", lw=0.8, label=f"{lab} (walls)")
    ax.legend(fontsize=8)
    ax.set_title("Normalised shear stress")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[1]))

    # 3. polar P(theta) in the residual state
    fig = plt.figure(figsize=(5.2, 5.2))
    ax = fig.add_subplot(projection="polar")
    for run, cv, ch, lab, col in zip(runs, cvs, chosen, labels, colors):
        k = ch["residual"]
        pt = analysis.polar_table(run.contacts(k))
        th = np.concatenate([pt["theta_mid"], pt["theta_mid"] + math.pi])
        pv = np.concatenate([pt["p_theta"], pt["p_theta"]])
        ax.plot(np.r_[th, th[:1]], np.r_[pv, pv[:1]], color=col,
                label=f"{lab} (eq = {cv['eq'].iloc[k]:.2f})")  # fmt: skip
    ax.plot(np.linspace(0, 2 * math.pi, 200), np.full(200, 1 / math.pi), "k:", lw=0.8)
    ax.set_title(r"$P(\theta)$, residual state", fontsize=10)
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, -0.12))
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[2]))

    # 4. fabric anisotropy
    fig, ax = _curve_axes(r"$\varepsilon_q$", r"$a$")
    for cv, lab, col in zip(cvs, labels, colors):
        b = _biaxial(cv)
        ax.plot(b["eq"], b["a"], color=col, label=lab)
    ax.legend(fontsize=8)
    ax.set_title("Fabric anisotropy")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[3]))

    # 5. force anisotropies
    fig, ax = _curve_axes(r"$\varepsilon_q$", r"$a_n$, $a_t$")
    for cv, lab, col in zip(cvs, labels, colors):
        b = _biaxial(cv)
        ax.plot(b["eq"], b["an"], color=col, label=f"{lab} $a_n$")
        ax.plot(b["eq"], b["at"], color=col, ls="--", label=f"{lab} $a_t$")
    ax.legend(fontsize=8)
    ax.set_title("Normal and tangential force anisotropies")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[4]))

    # 6. force networks in the residual state
    res = [ch["residual"] for ch in chosen]
    rows = [cv.iloc[k] for cv, k in zip(cvs, res)]
    fig, axes = _panels(n, rows)
    for ax, run, k, row, lab in zip(axes, runs, res, rows, labels):
        bodies = run.bodies(k)
        # mean force drawn about a fifth of a mean diameter wide
        bbox = ax.get_window_extent()
        pts_per_m = bbox.width * 72.0 / fig.dpi / max(row["l"], 1e-12)
        width = float(np.clip(0.2 * row["mean_diameter"] * pts_per_m, 0.05, 3.0))
        draw_force_network(ax, run.contacts(k), bodies, row, width)
        ax.set_title(f"{lab}\neq = {row['eq']:.2f} (step {int(row['step'])})", fontsize=9)
    fig.suptitle(r"Normal forces (width $\propto f_n/\langle f_n\rangle$)")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[5]))

    # 7. stress-force-fabric relation
    fig, ax = _curve_axes(r"$\varepsilon_q$", r"$q/p$")
    for cv, lab, col in zip(cvs, labels, colors):
        b = _biaxial(cv)
        ax.plot(b["eq"], b["q_over_p"], color=col, label=f"{lab} $q/p$")
        ax.plot(b["eq"], b["prediction"], color=col, ls="--",
                label=f"{lab} $(a + a_n + a_t)/2$")  # fmt: skip
        ax.plot(b["eq"], b["prediction_cross"], color=col, ls=":", lw=1.0,
                label=f"{lab} $(a + a_n + a_t)/(2 + a a_n)$")  # fmt: skip
    ax.legend(fontsize=8)
    ax.set_title("Stress-force-fabric relation")
    fig.tight_layout()
    paths.append(_save(fig, out / FIGURE_FILES[6]))
    return paths

"""`cdsim export`: the VTK files read back (meshio, and VTK's own XML reader, ParaView's)
match the run file record by record.

One tiny real run: disks, pentagons and a hexagon dropped into a three-wall box
under gravity, one disk thrown along the floor (a sliding wall contact), 25
records, the first ones before any force-carrying contact (empty contact files).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from cdsim import read_run
from cdsim.analysis import KIND_NAMES
from cdsim.analysis.vtk import (
    DISK_SEGMENTS,
    ExportError,
    clip_line,
    export_run,
    parse_records,
)
from cdsim.cli import main
from cdsim.config import load_config
from cdsim.run import run_config

MU = 0.3
MIXED = f"""\
name: export-mixed
density: 2600.0
gravity: [0.0, -9.81]
friction: {{grain_grain: {MU}, grain_wall: {MU}}}
walls:
  - {{name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}}
  - {{name: left, point: [0.0, 0.0], normal: [1.0, 0.0]}}
  - {{name: right, point: [0.24, 0.0], normal: [-1.0, 0.0]}}
bodies:
  - {{shape: disk, diameter: 0.03, position: [0.03, 0.02], velocity: [1.0, 0.0]}}
  - {{shape: disk, diameter: 0.03, position: [0.07, 0.02]}}
  - {{shape: disk, diameter: 0.025, position: [0.11, 0.02]}}
  - {{shape: polygon, sides: 5, diameter: 0.035, position: [0.15, 0.022], angle: 0.3}}
  - {{shape: polygon, sides: 5, diameter: 0.035, position: [0.19, 0.022], angle: 1.0}}
  - {{shape: polygon, sides: 6, diameter: 0.03, position: [0.05, 0.06]}}
  - {{shape: polygon, sides: 5, diameter: 0.035, position: [0.09, 0.06], angle: 0.7}}
  - {{shape: disk, diameter: 0.03, position: [0.13, 0.06]}}
  - {{shape: polygon, sides: 5, diameter: 0.035, position: [0.17, 0.06], angle: 2.0}}
solver: {{dt: 1.0e-3, tolerance: 1.0e-5, max_iterations: 1000}}
stages:
  - {{name: settle, kind: free, duration: 0.25}}
output: {{every: 10}}
"""


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(run file, export directory of all its records)."""
    d = tmp_path_factory.mktemp("export")
    cfg = d / "mixed.yaml"
    cfg.write_text(MIXED)
    run_path = run_config(load_config(cfg), d / "mixed.h5", quiet=True)
    with read_run(run_path) as run:
        export_run(run, d / "vtk")
    return run_path, d / "vtk"


def _pairs(contacts) -> dict[tuple[int, int], list[int]]:
    """Raw contact rows grouped by touching pair (i, j) with any fn > 0."""
    out: dict[tuple[int, int], list[int]] = {}
    for r, (i, j) in enumerate(zip(contacts["i"], contacts["j"])):
        key = (min(i, j), max(i, j)) if j >= 0 else (int(i), int(j))
        out.setdefault((int(key[0]), int(key[1])), []).append(r)
    fn = contacts["fn"].to_numpy()
    return {k: rows for k, rows in out.items() if (fn[rows] > 0).any()}


def _cells(mesh: meshio.Mesh) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
    """Cells (vertex index arrays) and cell data of a mesh, blocks concatenated."""
    cells = [c for block in mesh.cells for c in block.data]
    data = {k: np.concatenate(v) for k, v in mesh.cell_data.items()}
    return cells, data


def test_grains_match_the_bodies_table(mixed) -> None:
    run_path, out = mixed
    with read_run(run_path) as run:
        for k in range(len(run)):
            b = run.bodies(k)
            cells, data = _cells(meshio.read(out / f"grains_{k:06d}.vtu"))
            pts = meshio.read(out / f"grains_{k:06d}.vtu").points
            assert len(cells) == len(b)
            ids = data["id"]
            assert sorted(ids) == list(range(len(b)))
            for c, body in zip(cells, ids):
                row = b.iloc[body]
                v = pts[c]
                n = int(row["sides"]) if row["shape"] == "polygon" else DISK_SEGMENTS
                assert len(c) == n
                # a regular polygon's vertices: mean at the centre, all at R, vertex 0 on angle
                np.testing.assert_allclose(v[:, :2].mean(axis=0), [row["x"], row["y"]], atol=1e-12)
                r = np.hypot(v[:, 0] - row["x"], v[:, 1] - row["y"])
                np.testing.assert_allclose(r, row["diameter"] / 2, rtol=1e-12)
                a0 = np.arctan2(v[0, 1] - row["y"], v[0, 0] - row["x"])
                assert abs(np.angle(np.exp(1j * (a0 - row["angle"])))) < 1e-9
                assert np.allclose(v[:, 2], 0.0)
            order = np.argsort(ids)
            np.testing.assert_array_equal(data["velocity"][order, 0], b["vx"])
            np.testing.assert_array_equal(data["velocity"][order, 1], b["vy"])
            np.testing.assert_array_equal(data["spin"][order], b["omega"])
            np.testing.assert_array_equal(data["diameter"][order], b["diameter"])
            np.testing.assert_array_equal(data["shape"][order], (b["shape"] == "polygon"))
            # force-carrying contacts per grain: distinct touching pairs with a loaded point
            count = np.zeros(len(b), int)
            for i, j in _pairs(run.contacts(k)):
                count[i] += 1
                if j >= 0:
                    count[j] += 1
            np.testing.assert_array_equal(data["contacts"][order], count)


def test_contacts_match_the_contact_table(mixed) -> None:
    run_path, out = mixed
    seen_kinds, sliding_seen, empty_seen = set(), set(), False
    with read_run(run_path) as run:
        for k in range(len(run)):
            c, b = run.contacts(k), run.bodies(k)
            centres = b[["x", "y"]].to_numpy(dtype=float)
            pairs = _pairs(c)
            mesh = meshio.read(out / f"contacts_{k:06d}.vtu") if pairs else None
            if not pairs:  # meshio cannot read an empty grid back; VTK's reader can (below)
                empty_seen = True
                continue
            cells, data = _cells(mesh)
            assert len(cells) == len(pairs)
            for cell, i, j, fvec, kind, slide, br in zip(
                cells, data["i"], data["j"], data["force"], data["kind"], data["sliding"],
                data["branch"],
            ):  # fmt: skip
                rows = pairs[(min(i, j), max(i, j)) if j >= 0 else (int(i), int(j))]
                sub = c.iloc[rows]
                # the resultant of the pair's points
                fx = (sub["fn"] * sub["nx"] - sub["ft"] * sub["ny"]).sum()
                fy = (sub["fn"] * sub["ny"] + sub["ft"] * sub["nx"]).sum()
                np.testing.assert_allclose(fvec[:2], [fx, fy], rtol=1e-12, atol=1e-12)
                p0, p1 = mesh.points[cell]
                np.testing.assert_array_equal(p0[:2], centres[i])
                if j >= 0:
                    np.testing.assert_array_equal(p1[:2], centres[j])
                else:  # to the contact point (the mean of the pair's points)
                    mean_point = sub[["x", "y"]].to_numpy(dtype=float).mean(axis=0)
                    np.testing.assert_allclose(p1[:2], mean_point, atol=1e-15)
                mean_branch = sub[["lx", "ly"]].to_numpy(dtype=float).mean(axis=0)
                np.testing.assert_allclose(br[:2], mean_branch, atol=1e-15)
                seen_kinds.add(KIND_NAMES[int(kind)])
                if len(rows) == 1:  # one point: the flag is the table's own Coulomb test
                    fn, ft = float(sub["fn"].iloc[0]), float(sub["ft"].iloc[0])
                    assert slide == int(abs(ft) >= (1 - 1e-6) * MU * fn)
                    assert KIND_NAMES[int(kind)] == sub["kind"].iloc[0]
                sliding_seen.add(int(slide))
    assert empty_seen and sliding_seen == {0, 1}
    assert {"disk-disk", "disk-wall", "polygon-wall", "polygon-disk"} <= seen_kinds
    assert seen_kinds & {"vertex-edge", "edge-edge"}


def test_walls_are_the_box_sides_with_their_forces(mixed) -> None:
    run_path, out = mixed
    with read_run(run_path) as run:
        for k in (0, len(run) - 1):
            w, b = run.walls(k), run.bodies(k)
            mesh = meshio.read(out / f"walls_{k:06d}.vtu")
            cells, data = _cells(mesh)
            assert len(cells) == len(w) == 3
            np.testing.assert_array_equal(data["force"][:, 0], w["fx"])
            np.testing.assert_array_equal(data["force"][:, 1], w["fy"])
            r = b["diameter"] / 2  # the rectangle holds every grain and wall point
            x0, x1 = min(float((b["x"] - r).min()), 0.0), max(float((b["x"] + r).max()), 0.24)
            y0, y1 = min(float((b["y"] - r).min()), 0.0), float((b["y"] + r).max())
            for cell, wid in zip(cells, data["id"]):
                row = w.iloc[wid]
                for p in mesh.points[cell]:  # on the wall's line
                    d = (p[0] - row["x"]) * row["nx"] + (p[1] - row["y"]) * row["ny"]
                    assert abs(d) < 1e-12
            floor = mesh.points[cells[list(w["name"]).index("floor")]]
            np.testing.assert_allclose(sorted(floor[:, 0]), [x0, x1], atol=1e-12)
            left = mesh.points[cells[list(w["name"]).index("left")]]
            np.testing.assert_allclose(sorted(left[:, 1]), [y0, y1], atol=1e-12)


def test_time_series_lists_every_record_at_its_time(mixed) -> None:
    run_path, out = mixed
    with read_run(run_path) as run:  # step x dt, not the sum of dt (cdsim.analysis.vtk)
        times = run.steps["step"].to_numpy() * float(run.config["solver"]["dt"])
    for kind in ("grains", "contacts", "walls"):
        root = ET.parse(out / f"{kind}.pvd").getroot()
        assert root.get("type") == "Collection"
        ds = root.findall("./Collection/DataSet")
        assert [d.get("file") for d in ds] == [f"{kind}_{k:06d}.vtu" for k in range(len(times))]
        np.testing.assert_array_equal([float(d.get("timestep")) for d in ds], times)
        assert all((out / d.get("file")).is_file() for d in ds)


def test_vtk_reader_opens_every_file(mixed) -> None:
    """VTK's XML reader (the one ParaView uses) reads every file, the empty ones too."""
    vtk = pytest.importorskip("vtk", reason="vtk is a dev dependency (pyproject.toml)")
    from vtk.util.numpy_support import vtk_to_numpy

    run_path, out = mixed
    with read_run(run_path) as run:
        for k in range(len(run)):
            npairs = len(_pairs(run.contacts(k)))
            for kind, n in (("grains", len(run.bodies(k))), ("contacts", npairs),
                            ("walls", 3)):  # fmt: skip
                r = vtk.vtkXMLUnstructuredGridReader()
                r.SetFileName(str(out / f"{kind}_{k:06d}.vtu"))
                r.Update()
                assert r.GetErrorCode() == 0
                grid = r.GetOutput()
                assert grid.GetNumberOfCells() == n
                if kind == "grains":
                    fn = vtk_to_numpy(grid.GetCellData().GetArray("contacts"))
                    assert fn.shape == (n,)
                if kind == "contacts" and n:
                    fn = vtk_to_numpy(grid.GetCellData().GetArray("fn"))
                    assert (fn > 0).all()


def test_parse_records() -> None:
    assert parse_records(None, 5) == [0, 1, 2, 3, 4]
    assert parse_records("all", 3) == [0, 1, 2]
    assert parse_records("0,-1", 5) == [0, 4]
    assert parse_records("::2", 5) == [0, 2, 4]
    assert parse_records("-2:, 0", 5) == [0, 3, 4]
    for bad, msg in (("5", "out of range"), ("x", "not an index"), ("1:2:3:4", "not an"),
                     ("::0", "step 0"), ("3:1", "selects no record")):  # fmt: skip
        with pytest.raises(ExportError, match=msg):
            parse_records(bad, 5)


def test_clip_line_to_a_rectangle() -> None:
    np.testing.assert_allclose(clip_line(0, 0, 0, 1, (0, 0, 2, 1)), [[2, 0], [0, 0]])
    seg = clip_line(1, 1, 1, 1, (0, 0, 2, 2))  # the anti-diagonal x + y = 2
    np.testing.assert_allclose(sorted(map(tuple, seg)), [(0, 2), (2, 0)], atol=1e-15)


def test_cli_refuses_to_overwrite_and_forces(mixed, tmp_path: Path) -> None:
    run_path, _ = mixed
    out = tmp_path / "v"
    runner = CliRunner()
    args = ["export", str(run_path), "-o", str(out), "--records", "-1"]
    first = runner.invoke(main, args)
    assert first.exit_code == 0, first.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{k}.pvd" for k in ("contacts", "grains", "walls")]
        + [f"{k}_000024.vtu" for k in ("contacts", "grains", "walls")]
    )
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = runner.invoke(main, args)
    assert again.exit_code == 2
    assert again.stderr.strip().splitlines() == [
        f"error: {out / 'grains.pvd'} exists; use --force to overwrite"
    ]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    assert runner.invoke(main, [*args, "--force"]).exit_code == 0
    bad = runner.invoke(main, [*args[:-1], "7:3", "--force"])
    assert bad.exit_code == 2 and "selects no record" in bad.stderr


def test_a_run_without_body_tables_is_refused(tmp_path: Path) -> None:
    cfg = tmp_path / "nobodies.yaml"
    cfg.write_text(
        MIXED.replace("output: {every: 10}", "output: {every: 10, bodies: false}").replace(
            "duration: 0.25", "duration: 0.02"
        )
    )
    run_path = run_config(load_config(cfg), tmp_path / "nb.h5", quiet=True)
    with read_run(run_path) as run, pytest.raises(ExportError, match="no body table"):
        export_run(run, tmp_path / "vtk")
    assert not (tmp_path / "vtk").exists()

"""Hostile physics: configs that pass `cdsim check` but cannot run, and what is said.

Before, a collapsing box stopped with "math domain error", and a scene whose state blew
up (a force drive of 1e300 N on a wall of 1e-300 kg) or whose grains fell through the
floor (gravity 2e6 m/s^2) ran to exit 0 with NaN or absurd records that `cdsim analyze`
read happily. Now the run stops with exit 1 and one line that says what happened
physically, at which step, and which keys to look at, the file keeping the records
before (closed cleanly: no journal, no lock); and `cdsim analyze` and `cdsim figures`
refuse a file whose records are not finite (exit 2, nothing written).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scenes
import yaml
from scenes import DELETE, scene

from cdsim import read_run

CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 90

COLUMN = scene("column", {"stages.settle.duration": 0.02, "output.every": 2})

# 30 equal disks in a box, a compaction of 50 steps then a shear
BOX = scene(scenes.BOX, {
    "name": "box", "seed": 3, "sample.count": 30,
    "sample.size_classes": [{"diameter": 0.025, "fraction": 1.0}], "solver": {"dt": 1.0e-3},
    "stages.compaction.max_duration": 0.05, "stages.compaction.until": DELETE,
    "stages.shear.until": {"eq": 0.01},
})  # fmt: skip


def _config(tmp_path: Path, base: str, edit) -> Path:  # noqa: ANN001
    data = yaml.safe_load(base)
    edit(data)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    return cfg


def _run(cfg: Path, *extra: str) -> tuple[int, str]:
    proc = subprocess.run(
        [str(CDSIM), "run", str(cfg), "-o", "run.h5", "--quiet", *extra], cwd=cfg.parent,
        capture_output=True, text=True, timeout=TIMEOUT,
    )  # fmt: skip
    return proc.returncode, proc.stderr


def _failed(cfg: Path, *extra: str) -> str:
    """The run's one error line (exit 1); the check passed first (not again on a resume)."""
    if "--resume" not in extra:
        check = subprocess.run(
            [str(CDSIM), "check", str(cfg)], capture_output=True, text=True, timeout=TIMEOUT
        )
        assert check.returncode == 0, check.stderr
    rc, err = _run(cfg, *extra)
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def _closed_with(path: Path, n: int) -> None:
    """The run file is closed cleanly (nothing beside it) and holds n finite records."""
    assert sorted(p.name for p in path.parent.iterdir()) == ["c.yaml", path.name]
    with read_run(path) as run:
        assert len(run) == n
        for k in range(n):
            assert np.isfinite(run.bodies(k)[["x", "y", "vx", "vy"]].to_numpy()).all()


def test_a_collapsing_box_says_so_and_names_the_keys(tmp_path):
    def edit(d: dict) -> None:
        d["sample"]["wall_mass"] = 1e-300
        d["stages"][0].update(strain_rate=1e6, confining_stress=1e12)
        d["stages"][1]["velocity"] = 100.0

    cfg = _config(tmp_path, BOX, edit)
    line = _failed(cfg)
    assert "the box collapsed at step 1" in line and "math domain error" not in line
    for key in ("stages[0].strain_rate", "stages[0].confining_stress", "sample.wall_mass"):
        assert key in line
    _closed_with(tmp_path / "run.h5", 0)
    assert "the box collapsed at step 1" in _failed(cfg, "--resume")  # the same on resume


def test_a_state_that_blows_up_stops_the_run_exit_1(tmp_path):
    def edit(d: dict) -> None:
        d["walls"].append(
            {"name": "lid", "point": [0.0, 0.3], "normal": [0.0, -1.0],
             "drive": {"force": 1e300}, "mass": 1e-300}
        )  # fmt: skip

    line = _failed(_config(tmp_path, COLUMN, edit))
    assert "the simulation blew up at step 1" in line and "wall 'lid'" in line
    assert "keeps its 0 records" in line and "drive forces and masses" in line
    _closed_with(tmp_path / "run.h5", 0)


def test_grains_through_the_floor_stop_the_run_exit_1(tmp_path):
    """A grain 0.3 m above the floor under 2e6 m/s^2 crosses it in one step (its speed at the
    step's start, 0, is what the detection's alert distance is sized by)."""

    def edit(d: dict) -> None:
        d["gravity"] = [0.0, -2e6]
        d["bodies"] = [{"shape": "disk", "diameter": 0.025, "position": [0.0, 0.3]}]

    line = _failed(_config(tmp_path, COLUMN, edit))
    assert "1 grain(s) went through wall 'floor'" in line and "at step 2" in line
    assert "the time step is too long" in line and "solver.dt" in line
    _closed_with(tmp_path / "run.h5", 0)


@pytest.fixture
def nan_file(tmp_path, monkeypatch) -> Path:
    """A run file with non-finite records from record 2 (step 6) on (as runs that blew up wrote
    before the finite guard): the bodies table is spoiled as it is recorded."""
    import cdsim.run as run_module
    from cdsim.config import load_config

    real = run_module.body_table

    def spoiled(model, data):  # noqa: ANN001, ANN202
        table = real(model, data)
        if data.step >= 6:
            table["vy"] = table["vy"].copy()
            table["vy"][1] = np.nan
        return table

    monkeypatch.setattr(run_module, "body_table", spoiled)
    cfg = _config(tmp_path, COLUMN, lambda d: None)
    path = tmp_path / "nan.h5"
    run_module.run_config(load_config(cfg), path, quiet=True)
    monkeypatch.undo()
    with read_run(path) as run:
        assert len(run) == 10 and np.isnan(run.bodies(2)["vy"][1])
    return path


@pytest.mark.parametrize("command", ["analyze", "figures"])
def test_analyze_and_figures_refuse_non_finite_records(nan_file, command):
    proc = subprocess.run(
        [str(CDSIM), command, nan_file.name, "-o", "out"], cwd=nan_file.parent,
        capture_output=True, text=True, timeout=TIMEOUT,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert line.startswith("error: ") and "\n" not in line and "Traceback" not in line
    assert "record 2 (step 6) holds non-finite values: bodies.vy = nan (body 1)" in line
    assert not (nan_file.parent / "out").exists()


def test_non_finite_steps_columns_are_found_too(nan_file):
    from cdsim.io import first_non_finite

    class Steps:  # the run with an infinite kinetic energy in record 1's steps row
        def __init__(self, run) -> None:  # noqa: ANN001
            self.run = run
            self.steps = run.steps.copy()
            self.steps.loc[1, "kinetic_energy"] = np.inf

        def __len__(self) -> int:
            return len(self.run)

        def bodies(self, k: int):  # noqa: ANN201
            return self.run.bodies(k)

    with read_run(nan_file) as run:
        assert first_non_finite(Steps(run)) == (
            "record 1 (step 4) holds non-finite values: steps.kinetic_energy = inf"
        )
        assert first_non_finite(run).startswith("record 2 (step 6)")

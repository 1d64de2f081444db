"""Files cdsim writes get the mode the umask allows (0644 under umask 0022)."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from scenes import BOX, LOOSE_EQUILIBRIUM, run_scene, scene

from cdsim.analysis import atomic_write


@contextmanager
def umask(mask: int) -> Iterator[None]:
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def modes(root: Path) -> dict[str, int]:
    """Permission bits of every file under root, by relative path."""
    return {
        str(p.relative_to(root)): stat.S_IMODE(p.stat().st_mode)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_atomic_write_follows_the_umask(tmp_path: Path, mask: int, mode: int) -> None:
    with umask(mask):
        atomic_write(tmp_path / "a.csv", lambda tmp: Path(tmp).write_text("x\n"))
    assert modes(tmp_path) == {"a.csv": mode}


TINY = scene(BOX, {
    "name": "tiny-outputs", "seed": 2, "sample.count": 30,
    "solver": {"dt": 1.0e-3, "tolerance": 1.0e-4, "max_iterations": 500},
    "stages.compaction.max_duration": 0.3,
    "stages.compaction.until": LOOSE_EQUILIBRIUM,
    "stages.shear.until": {"eq": 0.003}, "output.every": 20,
})  # fmt: skip


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny run written under umask 0022 (its run file is checked below)."""
    d = tmp_path_factory.mktemp("outputs")
    with umask(0o022):
        return run_scene(TINY, d, out=d / "runs" / "tiny.h5")


def test_every_file_cdsim_writes_is_0644_under_umask_0022(tiny_run: Path, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from cdsim.cli import main

    runner = CliRunner()
    with umask(0o022):
        for args in (
            ["analyze", str(tiny_run), "-o", str(tmp_path / "analysis")],
            ["figures", str(tiny_run), "-o", str(tmp_path / "figures")],
            ["figures", str(tiny_run), "-o", str(tmp_path / "figures"), "--format", "pdf"],
            ["export", str(tiny_run), "-o", str(tmp_path / "vtk"), "--records", "0,-1"],
        ):
            res = runner.invoke(main, args)
            assert res.exit_code == 0, res.output
    written = modes(tmp_path)
    assert len(written) >= 5 + 14 + 8
    assert set(written.values()) == {0o644}, written
    assert modes(tiny_run.parent) == {"tiny.h5": 0o644}  # no journal or lock left either


def test_analyze_and_figures_refuse_to_overwrite(tiny_run: Path, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from cdsim.cli import main

    runner = CliRunner()
    for cmd, out, first in (("analyze", tmp_path / "a", "is not empty"),
                            ("figures", tmp_path / "f", "fig1_snapshots.png exists")):  # fmt: skip
        args = [cmd, str(tiny_run), "-o", str(out)]
        assert runner.invoke(main, args).exit_code == 0
        before = modes(out), {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
        res = runner.invoke(main, args)
        assert res.exit_code == 2
        assert res.stderr.startswith("error: ") and first in res.stderr
        assert res.stderr.rstrip().endswith("use --force to overwrite")
        assert (modes(out), {p.name: p.stat().st_mtime_ns for p in out.iterdir()}) == before
        res = runner.invoke(main, [*args, "--force"])
        assert res.exit_code == 0, res.output
    # another format is another set of files: no refusal
    assert runner.invoke(main, ["figures", str(tiny_run), "-o", str(tmp_path / "f"),
                                "--format", "svg"]).exit_code == 0  # fmt: skip


def test_default_output_places(tiny_run: Path, tmp_path: Path) -> None:
    """analyze, figures and export write beside the run file by default (README table)."""
    import shutil

    from click.testing import CliRunner

    from cdsim.cli import main

    run = tmp_path / "runs" / "r.h5"
    run.parent.mkdir()
    shutil.copy(tiny_run, run)
    other = tmp_path / "runs" / "s.h5"
    shutil.copy(tiny_run, other)
    runner = CliRunner()
    assert runner.invoke(main, ["analyze", str(run)]).exit_code == 0
    assert runner.invoke(main, ["figures", str(run)]).exit_code == 0
    assert runner.invoke(main, ["figures", str(run), str(other)]).exit_code == 0
    assert runner.invoke(main, ["export", str(run), "--records", "-1"]).exit_code == 0
    made = sorted(p.name for p in run.parent.iterdir() if p.is_dir())
    assert made == ["figures", "r-analysis", "r-figures", "r-vtk"]
    assert (run.parent / "r-analysis" / "curves.csv").is_file()
    assert len(list((run.parent / "figures").glob("fig*.png"))) == 7

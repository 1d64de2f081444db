"""`cdsim movie`: one GIF frame per chosen record of a stage, the refusals and the default."""

from __future__ import annotations

import shutil
import stat
from pathlib import Path

import pytest
from click.testing import CliRunner
from PIL import Image
from scenes import BOX, run_scene, scene

from cdsim import read_run
from cdsim.analysis.movie import MovieError, make_movie, movie_records
from cdsim.cli import main

TINY = scene(BOX, {
    "name": "tiny-movie", "seed": 3, "sample.shape": "polygon", "sample.sides": 5,
    "sample.count": 30, "solver": {"dt": 1.0e-3, "tolerance": 1.0e-4, "max_iterations": 500},
    "stages.compaction": {"name": "compaction", "kind": "isotropic",
                          "confining_stress": 1.0e4, "max_duration": 0.1},
    "stages.shear.until": {"duration": 0.035},
})  # fmt: skip


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_scene(TINY, tmp_path_factory.mktemp("movie"))


def test_records_of_a_stage(run_path: Path) -> None:
    with read_run(run_path) as r:
        names = list(r.steps["stage"])
        shear = [k for k, n in enumerate(names) if n == "shear"]
        assert movie_records(r) == ("shear", shear)  # the last biaxial stage by default
        assert len(shear) == 7  # 0.035 s of 1 ms steps, a record every 5 and the last
        assert movie_records(r, every=3) == ("shear", [shear[0], shear[3], shear[6]])
        assert movie_records(r, every=4) == ("shear", [shear[0], shear[4], shear[6]])
        comp = [k for k, n in enumerate(names) if n == "compaction"]
        assert movie_records(r, "compaction", every=100) == ("compaction", [comp[0], comp[-1]])
        with pytest.raises(MovieError, match="stage 'nope' has no records .* compaction, shear"):
            movie_records(r, "nope")


def test_gif_has_a_frame_per_record(run_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.gif"
    with read_run(run_path) as r:
        _, recs = movie_records(r, every=2)
        assert make_movie(r, out, every=2) == out
    with Image.open(out) as im:
        assert im.n_frames == len(recs) >= 3
    before = out.stat().st_mtime_ns
    with read_run(run_path) as r:
        with pytest.raises(MovieError, match="m.gif exists; use --force"):
            make_movie(r, out)
        assert out.stat().st_mtime_ns == before
        with pytest.raises(MovieError, match=r"must end in \.gif or \.mp4"):
            make_movie(r, tmp_path / "m.avi")
        if shutil.which("ffmpeg") is None:
            with pytest.raises(MovieError, match="MP4 needs the ffmpeg program"):
                make_movie(r, tmp_path / "m.mp4")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.gif"]  # no temporary left


def test_cli_default_name_and_mode(run_path: Path, tmp_path: Path) -> None:
    run = tmp_path / "r.h5"
    shutil.copy(run_path, run)
    res = CliRunner().invoke(main, ["movie", str(run), "--every", "4"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "r-shear.gif"
    assert res.output.strip() == f"wrote {out}"
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~_umask()
    again = CliRunner().invoke(main, ["movie", str(run)])
    assert again.exit_code == 2 and "use --force to overwrite" in again.stderr


def _umask() -> int:
    import os

    m = os.umask(0o022)
    os.umask(m)
    return m

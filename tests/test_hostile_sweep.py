"""Hostile inputs, places and signals for sweep, ensemble, initial:, export, movie,
figures and analyze: one ``error:`` line, the documented exit status, nothing half-done.

Each case reproduces a failure of these commands (a traceback, exit 0 on failure, a
partial output, a lost restart guarantee) and checks the contract's answer. The runs
are tiny: a 16-disk compaction (the source ``prep.h5``), and a sweep of two shears
started from it (a grid over ``gravity``, a list-valued key).
"""

from __future__ import annotations

import errno
import fcntl
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from cdsim import read_run
from cdsim.cli import main

BIN = Path(sys.executable).parent
CDSIM = str(BIN / "cdsim")
TIMEOUT = 240

EXAMPLES = Path(__file__).resolve().parents[1] / "configs" / "examples"
PREP = (EXAMPLES / "sweep-prep.yaml").read_text()
SHEAR = (EXAMPLES / "sweep-shear.yaml").read_text()
GRID = "base: shear.yaml\ngrid:\n  gravity: [[0.0, 0.0], [0.0, -1.0]]\n"


def _cli(*args: str, **kw) -> tuple[int, str]:
    """(exit status, stderr) of the command line run in this process."""
    res = CliRunner().invoke(main, list(args), catch_exceptions=False, **kw)
    return res.exit_code, res.stderr


def _cmd(*args: str, cwd: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    def set_limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([CDSIM, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT, preexec_fn=set_limit if limit else None)  # fmt: skip


def _one_error(stderr: str) -> str:
    """The one error line (the last line), after checking there is no traceback."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith("error: "), stderr
    assert sum(ln.startswith("error: ") for ln in lines) == 1, stderr
    return lines[-1]


def _tree(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.fixture(scope="module")
def prep(tmp_path_factory) -> Path:
    """prep.h5, a compaction stopped at its max_duration, and shear.yaml starting from it."""
    from cdsim.config import load_config
    from cdsim.run import run_config

    d = tmp_path_factory.mktemp("hostile-prep")
    (d / "prep.yaml").write_text(PREP)
    (d / "shear.yaml").write_text(SHEAR)
    run_config(load_config(d / "prep.yaml"), d / "prep.h5", quiet=True)
    return d


@pytest.fixture(scope="module")
def swept(prep, tmp_path_factory) -> Path:
    """A sweep of two shears from prep.h5 over a list-valued key, analysed (eq from 0)."""
    d = tmp_path_factory.mktemp("hostile-sweep")
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, d / f)
    (d / "grid.yaml").write_text(GRID)
    p = _cmd("sweep", "grid.yaml", "-o", "out", "--workers", "2", "--analyze", "--eq-from", "0",
             cwd=d)  # fmt: skip
    assert p.returncode == 0, p.stderr
    return d


# --- 1. one error line, the documented statuses ----------------------------------------
@pytest.mark.parametrize(
    "args, words",
    [
        (["export", "x.h5", "--disk-segments", "1000000000"], "--disk-segments"),
        (["sweep"], "Missing argument"),
        (["nosuch"], "No such command"),
        (["ensemble", "no/such/dir"], "does not exist"),
        (["run", "c.yaml", "--bogus"], "--bogus"),
        (["sweep", "s.yaml", "--workers", "0"], "--workers"),
    ],
)
def test_usage_errors_are_one_error_line_with_status_2(tmp_path, args, words, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = _cli(*args)
    assert rc == 2
    line = _one_error(err)
    assert words in line and "--help" in line
    assert err.count("\n") == 1 and not os.listdir(tmp_path)


def test_a_sweep_into_a_place_that_cannot_be_written_is_one_line(prep, tmp_path, monkeypatch):
    shutil.copy(prep / "shear.yaml", tmp_path)
    shutil.copy(prep / "prep.h5", tmp_path)
    (tmp_path / "grid.yaml").write_text(GRID)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("sweep", "grid.yaml", "-o", "/proc/cdsim-no-such/out")
    assert rc == 2 and "/proc/cdsim-no-such" in _one_error(err)


def test_a_sweep_on_a_full_disk_exits_1_and_leaves_nothing(prep, tmp_path):
    """ulimit -f 256 bytes: the first member config does not fit."""
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, tmp_path / f)
    (tmp_path / "grid.yaml").write_text(GRID)
    before = _tree(tmp_path)
    p = _cmd("sweep", "grid.yaml", "-o", "out", cwd=tmp_path, limit=256)
    assert p.returncode == 1, p.stderr
    assert "no room" in _one_error(p.stderr)
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("command", ["analyze", "figures", "export"])
def test_a_full_disk_exits_1_and_leaves_no_output(prep, tmp_path, command):
    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    p = _cmd(command, "prep.h5", "-o", "outdir", cwd=tmp_path, limit=4096)
    assert p.returncode == 1, p.stderr
    assert "no room" in _one_error(p.stderr)
    assert _tree(tmp_path) == ["prep.h5"]


def test_an_interrupted_export_leaves_nothing(prep, tmp_path, monkeypatch):
    """A Ctrl-C just before the .pvd series (the old export left the .vtu files)."""
    import cdsim.analysis.vtk as vtk

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")

    def interrupted(*a, **k) -> None:  # noqa: ANN002, ANN003
        raise KeyboardInterrupt

    monkeypatch.setattr(vtk, "_write_pvd", interrupted)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("export", "prep.h5")
    assert rc == 130 and "interrupted (SIGINT): nothing was written" in err
    assert "Aborted" not in err and _tree(tmp_path) == ["prep.h5"]


def test_an_export_that_would_not_fit_is_refused_before_its_second_record(
    prep, tmp_path, monkeypatch
):
    import cdsim.io.errors as errors

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    monkeypatch.setattr(errors, "free_space", lambda d: (10_000, None))
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("export", "prep.h5")
    assert rc == 1 and "no room for the export" in _one_error(err)
    assert _tree(tmp_path) == ["prep.h5"]


def test_the_export_series_times_are_step_times_dt(prep, tmp_path, monkeypatch):
    import re

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("export", "prep.h5")
    assert rc == 0, err
    pvd = (tmp_path / "prep-vtk/grains.pvd").read_text()
    times = [float(t) for t in re.findall(r'timestep="([^"]+)"', pvd)]
    with read_run(tmp_path / "prep.h5") as r:
        want = (r.steps["step"].to_numpy() * 1.0e-3).tolist()
        summed = r.steps["time"].to_numpy().tolist()  # dt added step after step
    assert times == want  # exactly, as written (full precision)
    assert summed != want  # what the series held before: off by rounding


def test_sigterm_stops_a_sweep_with_its_status_and_what_to_run_next(swept, tmp_path):
    for f in ("prep.h5", "shear.yaml", "grid.yaml"):
        shutil.copy(swept / f, tmp_path / f)
    proc = subprocess.Popen([CDSIM, "sweep", "grid.yaml", "-o", "out", "--workers", "1"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    end = time.monotonic() + TIMEOUT
    while not (tmp_path / "out/manifest.csv").exists() and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 143, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted (SIGTERM)") and "cdsim sweep grid.yaml -o out" in last
    assert "Traceback" not in err
    assert not (tmp_path / "out/.sweep.lock").exists()


def test_ctrl_c_while_a_sweep_is_validated_exits_130_not_aborted(prep, tmp_path):
    """3000 settings take seconds to validate; SIGINT then: 130, nothing written."""
    (tmp_path / "base.yaml").write_text(PREP)
    items = "".join(f"  - {{solver.tolerance: {1e-4 + k * 1e-9:.9e}}}\n" for k in range(3000))
    (tmp_path / "big.yaml").write_text("base: base.yaml\nsettings:\n" + items)
    proc = subprocess.Popen([CDSIM, "sweep", "big.yaml", "-o", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, err
    assert "interrupted (SIGINT)" in err and "Aborted" not in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


# --- 2. bounds before any work ---------------------------------------------------------
@pytest.mark.parametrize(
    "text, path, words",
    [
        ("replicas: 1000000000\n", "replicas", "at most"),
        ("replicas: {count: 1000000000}\n", "replicas", "at most"),
        ("grid:\n  solver.theta: [0.5, 0.6]\n  stages[0].until.checks: [1, 2, 3, 4, 5, 6, 7, 8, "
         "9, 10]\n", "member", ""),
    ],
)  # fmt: skip
def test_member_counts_are_bounded_before_members_are_built(tmp_path, text, path, words):
    from cdsim.sweep import SweepError, load_sweep

    (tmp_path / "base.yaml").write_text(PREP)
    (tmp_path / "s.yaml").write_text("base: base.yaml\n" + text)
    if path == "member":  # a small grid: accepted (the bound is on the product)
        assert len(load_sweep(tmp_path / "s.yaml").members) == 20
        return
    with pytest.raises(SweepError) as e:
        load_sweep(tmp_path / "s.yaml")
    assert e.value.path == path and words in str(e.value)


def test_a_grid_of_a_hundred_million_combinations_is_refused_at_once(tmp_path):
    from cdsim.sweep import MAX_MEMBERS, SweepError, load_sweep

    (tmp_path / "base.yaml").write_text(PREP)
    keys = ("solver.tolerance", "solver.theta", "solver.relaxation", "solver.max_iterations",
            "stages[0].max_duration", "stages[0].confining_stress", "density", "seed_")  # fmt: skip
    grid = "".join(f"  {k}: {list(range(1, 11))}\n" for k in keys)
    (tmp_path / "s.yaml").write_text("base: base.yaml\ngrid:\n" + grid)
    with pytest.raises(SweepError) as e:
        load_sweep(tmp_path / "s.yaml")
    assert e.value.path == "grid" and "100000000 combinations" in str(e.value)
    assert f"at most {MAX_MEMBERS}" in str(e.value)


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("density", "1.0e308", "density"),
        ("initial.perturb", "1.0e300", "initial.perturb"),
        ("stages[0].confining_stress", "1.0e300", "confining_stress"),
        ("stages[0].velocity", "1.0e300", "velocity"),
    ],
)
def test_physical_ranges_that_overflow_are_refused_by_check(
    prep, tmp_path, key, value, words, monkeypatch
):
    """density 1e308 used to run to exit 0 with wall stresses of 0; perturb 1e300 to
    segfault (exit 139) and leave a lock and an empty run file."""
    from cdsim.sweep import set_key

    cfg = yaml.safe_load(SHEAR.replace("1.0e4", "10000.0"))
    set_key(cfg, key, float(value))
    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("run", "c.yaml", "-o", "x.h5", "--quiet")
    assert rc == 2 and words in _one_error(err)
    assert _tree(tmp_path) == ["c.yaml", "prep.h5"]


def test_body_velocities_beyond_the_bound_are_refused():
    from cdsim.config import ConfigError, parse_text

    text = (Path(__file__).parents[1] / "configs/examples/disk-column.yaml").read_text()
    cfg = yaml.safe_load(text)
    cfg["bodies"][0]["velocity"] = [1e300, 0.0]
    with pytest.raises(ConfigError, match=r"bodies\[0\].velocity"):
        parse_text(yaml.safe_dump(cfg))


def test_sweep_perturb_is_bounded_relative_to_the_grain_size(prep, tmp_path):
    from cdsim.sweep import SweepError, load_sweep

    shutil.copy(prep / "shear.yaml", tmp_path)
    (tmp_path / "s.yaml").write_text("base: shear.yaml\nreplicas: {count: 2, perturb: 1.0e300}\n")
    with pytest.raises(SweepError, match="x grain diameter") as e:
        load_sweep(tmp_path / "s.yaml")
    assert e.value.path == "replicas.perturb"


# --- 3. sweep integrity -----------------------------------------------------------------
@pytest.mark.parametrize(
    "text, path",
    [
        ("set: {seed: 3}\n", "set.seed"),
        ("grid: {seed: [1, 2]}\n", "grid.seed"),
        ("settings: [{name: other}]\n", "settings: name"),
    ],
)
def test_settings_that_override_seed_or_name_are_refused(tmp_path, text, path):
    from cdsim.sweep import SweepError, load_sweep

    (tmp_path / "base.yaml").write_text(PREP)
    (tmp_path / "s.yaml").write_text("base: base.yaml\n" + text)
    with pytest.raises(SweepError, match="set by the sweep") as e:
        load_sweep(tmp_path / "s.yaml")
    assert e.value.path == path


def test_a_binary_base_is_refused_in_one_line(tmp_path, monkeypatch):
    (tmp_path / "base.yaml").write_bytes(b"\xff\xfe\x00binary\x89PNG")
    (tmp_path / "s.yaml").write_text("base: base.yaml\n")
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("sweep", "s.yaml")
    assert rc == 2 and "base" in _one_error(err)


def test_a_scheduler_address_that_is_no_address_is_refused_in_one_line(prep, tmp_path, monkeypatch):
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, tmp_path / f)
    (tmp_path / "grid.yaml").write_text(GRID)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("sweep", "grid.yaml", "-o", "out", "--scheduler", "nowhere")
    assert rc == 2 and "--scheduler nowhere" in _one_error(err)


@pytest.mark.parametrize(
    "initial, words",
    [("{run: missing.h5}", "no such run file"), ("{run: prep.h5, record: 999}", "out of range")],
)
def test_members_whose_source_cannot_be_started_from_fail_the_sweep(
    prep, tmp_path, initial, words, monkeypatch
):
    """They used to be marked invalid while the sweep exited 0."""
    shutil.copy(prep / "prep.h5", tmp_path)
    (tmp_path / "shear.yaml").write_text(SHEAR.replace("{run: prep.h5}", initial))
    (tmp_path / "grid.yaml").write_text(GRID)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("sweep", "grid.yaml", "-o", "out")
    line = _one_error(err)
    assert rc == 2 and "member s000-r00" in line and "initial" in line and words in line
    assert not (tmp_path / "out").exists()
    rc, err = _cli("sweep", "grid.yaml", "-o", "out", "--skip-invalid")
    line = _one_error(err)
    assert rc == 2 and "2 of 2 members not complete" in line and words in line
    man = pd.read_csv(tmp_path / "out/manifest.csv")
    assert set(man["status"]) == {"invalid"}


def test_one_sweep_per_directory_at_a_time(prep, tmp_path, monkeypatch):
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, tmp_path / f)
    (tmp_path / "grid.yaml").write_text(GRID)
    (tmp_path / "out").mkdir()
    fd = os.open(tmp_path / "out/.sweep.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        monkeypatch.chdir(tmp_path)
        rc, err = _cli("sweep", "grid.yaml", "-o", "out")
    finally:
        os.close(fd)
    assert rc == 2 and "another sweep is running" in _one_error(err)
    assert _tree(tmp_path / "out") == [".sweep.lock"]


DAMAGED = {
    "binary": b"\x89PNG\r\n\x1a\n\x00\x00",
    "no header": b"s000-r00,{},0,5,complete,1,1.0,1.0,members/s000-r00.h5,members/s000-r00.yaml,\n",
    "redirected run_file": (
        b"member,setting,replica,seed,status,attempts,run_seconds,cpu_seconds,run_file,config,"
        b"error\ns000-r00,{},0,5,complete,1,1.0,1.0,../../prep.h5,members/s000-r00.yaml,\n"
    ),
    "a short row": (
        b"member,setting,replica,seed,status,attempts,run_seconds,cpu_seconds,run_file,config,"
        b"error\ns000-r00,{},0\n"
    ),
    "a bad status": (
        b"member,setting,replica,seed,status,attempts,run_seconds,cpu_seconds,run_file,config,"
        b"error\ns000-r00,{},0,5,done,1,1.0,1.0,members/s000-r00.h5,members/s000-r00.yaml,\n"
    ),
}


@pytest.mark.parametrize("kind", list(DAMAGED))
def test_a_manifest_that_does_not_parse_is_refused_in_one_line(prep, tmp_path, kind, monkeypatch):
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, tmp_path / f)
    (tmp_path / "grid.yaml").write_text(GRID)
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.csv").write_bytes(DAMAGED[kind])
    monkeypatch.chdir(tmp_path)
    for args in (["ensemble", "out"], ["sweep", "grid.yaml", "-o", "out"]):
        rc, err = _cli(*args)
        assert rc == 2 and "manifest.csv" in _one_error(err), (args, err)
    assert _tree(out) == ["manifest.csv"]


def test_a_complete_sweep_analysed_over_a_list_valued_key(swept):
    ens = pd.read_csv(swept / "out/ensemble.csv")
    assert sorted(ens["gravity"]) == ["[0.0, -1.0]", "[0.0, 0.0]"]
    assert (ens["n"] == 1).all()


def test_a_rerun_keeps_the_cpu_time_of_complete_members(swept, tmp_path):
    """Also when the manifest lost their status (a sweep killed before writing it): the
    member's complete run file is not run again, and its time is not replaced."""
    d = tmp_path / "s"
    shutil.copytree(swept, d)
    man = d / "out/manifest.csv"
    before = pd.read_csv(man)
    assert (before["cpu_seconds"] > 0).all()
    for pending in (False, True):
        if pending:
            m = pd.read_csv(man)
            m["status"] = "pending"
            m.to_csv(man, index=False)
        p = _cmd("sweep", "grid.yaml", "-o", "out", cwd=d)
        assert p.returncode == 0, p.stderr
        after = pd.read_csv(man)
        assert list(after["status"]) == ["complete"] * 2
        assert after["cpu_seconds"].tolist() == before["cpu_seconds"].tolist()
        assert after["attempts"].tolist() == before["attempts"].tolist()


def test_a_changed_source_is_refused_by_the_sweep_and_by_a_resume(swept, prep, tmp_path):
    """The source of initial: replaced after the members ran: a sweep rerun refuses
    (naming the member), and so does a resume of a member (its file recorded the sha256)."""
    d = tmp_path / "s"
    shutil.copytree(swept, d)
    p = _cmd("run", "prep.yaml", "-o", "other.h5", "--quiet", cwd=prep)  # same grains, other bytes
    assert p.returncode == 0, p.stderr
    shutil.move(prep / "other.h5", d / "prep.h5")
    p = _cmd("sweep", "grid.yaml", "-o", "out", cwd=d)
    assert p.returncode == 2 and "changed" in _one_error(p.stderr)
    assert "member s000-r00" in p.stderr
    members = d / "out/members"
    p = _cmd("run", str(members / "s000-r00.yaml"), "-o", str(members / "s000-r00.h5"),
             "--resume", cwd=d)  # fmt: skip
    assert p.returncode == 2 and "initial.run" in _one_error(p.stderr)
    assert "changed since this run started" in p.stderr


# --- 4. initial: says what it starts from ------------------------------------------------
def test_a_start_from_a_record_not_in_equilibrium_is_a_warning(swept):
    """prep's compaction stopped at its max_duration: the members say so in their summary."""
    members = swept / "out/members"
    with read_run(members / "s000-r00.h5") as r:
        (w,) = r.meta["initial"]["warnings"]
    assert "max_duration" in w and "not in equilibrium" in w
    p = _cmd("check", "shear.yaml", cwd=swept)
    assert p.returncode == 0 and "warning: initial: record" in p.stderr
    p = _cmd("analyze", str(members / "s000-r00.h5"), "-o", "an", cwd=swept)
    assert p.returncode == 0 and "max_duration, short of its own criterion" in p.stderr


def test_a_start_from_the_middle_of_a_stage_is_a_warning(prep):
    from cdsim.protocol.initial import source_warnings

    with read_run(prep / "prep.h5") as r:
        (w,) = source_warnings(r, 1)
        assert "middle of its stage" in w
        assert len(source_warnings(r, len(r) - 1)) == 1  # the end, at the cap


def test_a_source_still_being_written_is_refused(prep, tmp_path, monkeypatch):
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(prep / f, tmp_path / f)
    fd = os.open(tmp_path / ".prep.h5.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        monkeypatch.chdir(tmp_path)
        rc, err = _cli("check", "shear.yaml")
    finally:
        os.close(fd)
    assert rc == 2 and "being written by another process" in _one_error(err)


# --- 5. ensembles that cannot say anything say so ---------------------------------------
def test_an_ensemble_with_no_record_in_the_residual_window_warns_and_strict_fails(
    swept, monkeypatch
):
    monkeypatch.chdir(swept)
    rc, err = _cli("ensemble", "out")  # an earlier ensemble is there
    assert rc == 2 and "--force" in _one_error(err)
    rc, err = _cli("ensemble", "out", "-o", "late", "--eq-from", "5")
    assert rc == 0, err
    assert err.count("none of its members have a biaxial record with eq >= 5") == 2
    ens = pd.read_csv(swept / "late/ensemble.csv")
    assert ens["q_over_p_mean"].isna().all()
    assert not list((swept / "late").glob("ensemble_gravity*.png"))  # no empty figure
    rc, err = _cli("ensemble", "out", "-o", "late", "--eq-from", "5", "--strict")
    assert rc == 2  # refused: the files are there
    rc, err = _cli("ensemble", "out", "-o", "late", "--eq-from", "5", "--strict", "--force")
    assert rc == 1 and "--strict" in _one_error(err)


def test_an_ensemble_on_a_full_disk_exits_1_and_leaves_no_output(swept, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(swept, d)
    before = _tree(d)
    p = _cmd("ensemble", "out", "-o", "e", cwd=d, limit=2048)
    assert p.returncode == 1, p.stderr
    assert "no room" in _one_error(p.stderr)
    assert _tree(d) == before


def test_an_oserror_that_means_no_room_is_recognised():
    from cdsim.io import is_space_error

    assert is_space_error(OSError(errno.ENOSPC, "No space left on device"))
    assert not is_space_error(OSError(errno.EACCES, "Permission denied"))


def test_an_interrupted_movie_exits_130_and_leaves_nothing(prep, tmp_path, monkeypatch):
    """A signal while the frames are drawn: the GIF writer's finish then failed on its
    missing frames (IndexError, exit 1 with a traceback); the signal is what is reported."""
    from matplotlib import animation

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    calls = []

    def grab(self, **kw) -> None:  # noqa: ANN001, ANN003
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(animation.PillowWriter, "grab_frame", grab)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("movie", "prep.h5", "--stage", "compaction", "-o", "sub/m.gif")
    assert rc == 130 and "interrupted (SIGINT): nothing was written" in err
    assert "Traceback" not in err and _tree(tmp_path) == ["prep.h5"]


def test_a_movie_into_a_place_that_cannot_be_written_is_one_line(prep, tmp_path, monkeypatch):
    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("movie", "prep.h5", "--stage", "compaction", "-o", "/proc/cdsim-x/m.gif")
    assert rc == 2 and "/proc/cdsim-x" in _one_error(err)
    assert "warn" not in err


def test_a_signal_that_lands_in_a_finalizer_still_stops_the_command(prep, tmp_path, monkeypatch):
    """Python only prints an exception raised in a __del__ (the command then ran to its end
    and exited 0, or 143 without a word): the signal is delivered again once out of it."""
    import cdsim.analysis as analysis

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    real = analysis.analyze_run

    class Dropped:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs here, inside __del__
                pass

    def slow(run, out, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        Dropped()
        time.sleep(1.0)  # the signal again, 50 ms later: out of the finalizer
        return real(run, out, *a, **k)

    monkeypatch.setattr(analysis, "analyze_run", slow)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("analyze", "prep.h5")
    assert rc == 143 and "interrupted (SIGTERM): nothing was written" in err
    assert "Exception ignored" not in err and _tree(tmp_path) == ["prep.h5"]


def test_cdsim_alone_shows_its_help_not_an_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, [], prog_name="cdsim")
    text = res.stdout + res.stderr
    assert "Usage: cdsim" in text and "Commands:" in text and "error:" not in text


@pytest.mark.parametrize("command", ["analyze", "figures", "export", "sweep", "ensemble"])
def test_a_place_without_permission_is_one_line_and_status_2(swept, tmp_path, monkeypatch,
                                                             command):  # fmt: skip
    """/sys refuses even root a new directory (EPERM), as a read-only place does."""
    d = tmp_path / "s"
    shutil.copytree(swept, d)
    monkeypatch.chdir(d)
    before = _tree(d)
    first = {"sweep": "grid.yaml", "ensemble": "out"}.get(command, "prep.h5")
    rc, err = _cli(command, first, "-o", "/sys/cdsim-no-such/out")
    assert rc == 2 and "/sys/cdsim-no-such" in _one_error(err)
    assert "not permitted" in err and _tree(d) == before


def test_a_signal_as_the_staging_directory_is_made_leaves_nothing(prep, tmp_path, monkeypatch):
    """The signal lands right after the hidden directory exists, before the with block
    (whose __exit__ then never runs): the staging directory went with it."""
    import tempfile

    shutil.copy(prep / "prep.h5", tmp_path / "prep.h5")
    real = tempfile.mkdtemp

    def mkdtemp(*a, **k):  # noqa: ANN002, ANN003, ANN202
        real(*a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
    monkeypatch.chdir(tmp_path)
    rc, err = _cli("export", "prep.h5", "-o", "new/vtk")
    assert rc == 130 and "nothing was written" in err
    assert _tree(tmp_path) == ["prep.h5"]

"""Reliability of `cdsim run`: SIGKILL at random moments, SIGINT, write errors, determinism.

All on one tiny generated sample (40 disks, the position projection on, so that its
pseudo-impulses and the compaction's wall-load sums, records falling between two
equilibrium checks, must resume bit for bit too; isotropic compaction to equilibrium
with short checks, a short biaxial compression, a record every 5 steps) run by
the installed `cdsim` command in subprocesses. Its uninterrupted run is the
reference; every other run (killed and resumed, interrupted and resumed,
stopped by a full disk and resumed, or simply run again) must give the same
records bit for bit: steps table, contact, body and wall tables and resume
state, floats compared by their bytes.
"""

from __future__ import annotations

import os
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from scenes import BOX, scene

from cdsim import read_run
from cdsim.config import load_config
from cdsim.run import RunInterrupted, run_config
from scripts.stress.io import records

CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 90  # s: bound on any one subprocess (a whole tiny run takes a few seconds)
TABLES = ("contacts", "bodies", "walls")

TINY = scene(BOX, {"name": "tiny-reliability"})
EVERY = 5


# --------------------------------------------------------------------------- helpers


def _start(cfg: Path, out: Path, *extra: str, env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [str(CDSIM), "run", str(cfg), "-o", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
        **kw,
    )


def _finish(proc: subprocess.Popen, timeout: float = TIMEOUT) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, out, err


def _run(cfg: Path, out: Path, *extra: str, **kw) -> tuple[int, str, str]:
    return _finish(_start(cfg, out, *extra, **kw))


def _wait_records(path: Path, n: int, proc: subprocess.Popen, timeout: float = 60) -> int:
    """Poll read_run until the file has n records or the process has ended."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        k = records(path)
        if k >= n or proc.poll() is not None:
            return k
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"{path}: {n} records not reached in {timeout} s")


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype == object:  # strings
        return a.tolist() == b.tolist()
    return a.tobytes() == b.tobytes()  # floats too: bit for bit, NaN included


def _assert_frame_bits(got: pd.DataFrame, want: pd.DataFrame, what: str) -> None:
    assert list(got.columns) == list(want.columns), what
    for col in want.columns:
        assert _same_bits(got[col].to_numpy(), want[col].to_numpy()), f"{what}: column {col}"


def _assert_record_bits(run, ref, k: int) -> None:
    for t in TABLES:
        _assert_frame_bits(getattr(run, t)(k), getattr(ref, t)(k), f"record {k} {t}")
    a, b = run.state(k), ref.state(k)
    assert sorted(a) == sorted(b), f"record {k} state keys"
    for key in b:
        assert _same_bits(a[key], b[key]), f"record {k} state {key}"


def _assert_prefix_of(path: Path, reference: Path) -> int:
    """Every complete record of path reads back and equals the reference's; returns their count."""
    with read_run(path) as run, read_run(reference) as ref:
        n = len(run)
        assert n <= len(ref) and len(run.steps) == n
        if n:  # (a file with no record yet has no steps columns either)
            _assert_frame_bits(run.steps, ref.steps.iloc[:n], "steps")
        for k in range(n):
            _assert_record_bits(run, ref, k)
    return n


def _assert_same_run(path: Path, reference: Path) -> None:
    with read_run(path) as run, read_run(reference) as ref:
        assert len(run) == len(ref)
        assert run.config_text == ref.config_text
        _assert_frame_bits(run.steps, ref.steps, "steps")
        for k in range(len(ref)):
            _assert_record_bits(run, ref, k)
        assert sorted(run.static) == sorted(ref.static)
        for key in ref.static:
            assert _same_bits(run.static[key], ref.static[key]), f"static {key}"


def _no_temporaries(directory: Path) -> None:
    assert not [p.name for p in directory.iterdir() if p.name.endswith(".tmp")]


# --------------------------------------------------------------------------- fixtures


@dataclass
class Tiny:
    cfg: Path  # the config
    ref: Path  # its uninterrupted run
    records: int  # records in it
    seconds: float  # wall time of that run (start-up included)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Tiny:
    """The tiny sample and one uninterrupted run of it by the command line: the reference."""
    d = tmp_path_factory.mktemp("reference")
    cfg = d / "tiny.yaml"
    cfg.write_text(TINY)
    ref = d / "reference.h5"
    t0 = time.monotonic()
    rc, out, err = _run(cfg, ref, env={"PYTHONHASHSEED": "0"})
    seconds = time.monotonic() - t0
    assert rc == 0, err
    assert "Traceback" not in err  # (warnings: the run summary may name unconverged steps)
    with read_run(ref) as run:
        stages = run.steps["stage"].tolist()
        # both stages ran; compaction ended on its equilibrium test, not on max_duration
        assert stages[0] == "compaction" and stages[-1] == "shear"
        assert "equilibrium reached" in err
        assert len(run) > 30
        return Tiny(cfg, ref, len(run), seconds)


# --------------------------------------------------------------------------- tests


def test_same_config_and_seed_give_the_same_bits(tiny, tmp_path):
    """Run after run the file's data are identical: here in this process (another hash
    seed, the engine already used by other tests) against the command line's reference."""
    cfg, ref = tiny.cfg, tiny.ref
    again = tmp_path / "again.h5"
    assert run_config(load_config(cfg), again, quiet=True) == again
    _assert_same_run(again, ref)


def test_stop_at_a_stage_boundary_then_resume(tiny, tmp_path):
    """Stopped on the last record of the compaction, the resume starts the shear afresh."""
    cfg, ref = tiny.cfg, tiny.ref
    config = load_config(cfg)
    path = tmp_path / "boundary.h5"
    with pytest.raises(RunInterrupted) as info:
        run_config(config, path, quiet=True, stop_after=lambda p: p.last)
    assert info.value.path == path
    with read_run(path) as run:
        assert set(run.steps["stage"]) == {"compaction"}
        assert int(run.steps["step"].iloc[-1]) == info.value.step
        n = len(run)
    assert _assert_prefix_of(path, ref) == n
    run_config(config, path, resume=True, quiet=True)
    _assert_same_run(path, ref)


def test_sigkill_at_random_moments_then_resume(tiny, tmp_path):
    """Kill -9 at random moments, resume each time: nothing lost, the end result is identical."""
    cfg, ref = tiny.cfg, tiny.ref
    path = tmp_path / "killed.h5"
    rng = random.Random(20251212)
    kills, kills_with_records, seen = 0, 0, 0
    delays = []
    for _ in range(30):  # processes started: bounded (about 7 are needed)
        if kills >= 6:
            break
        resume = path.exists()
        proc = _start(cfg, path, "--quiet", *(["--resume"] if resume else []))
        t0 = time.monotonic()
        if rng.random() < 0.3:  # anywhere: start-up, file set-up or rebuild, steps, appends
            time.sleep(rng.uniform(0.05, 0.6 * tiny.seconds))
        else:  # a few records further (never the last), then a little later
            _wait_records(path, min(seen + rng.randint(1, 8), tiny.records - 1), proc)
            time.sleep(rng.uniform(0.0, 0.05))
        proc.send_signal(signal.SIGKILL)
        rc, _, err = _finish(proc)
        delays.append(round(time.monotonic() - t0, 2))
        if rc == 0:  # it ran to the end before the kill: check it, then start afresh
            _assert_same_run(path, ref)
            # a complete run leaves nothing beside its file (a resume of a file whose writer
            # was killed after its last record closes it and removes its journal)
            assert sorted(p.name for p in tmp_path.iterdir()) == ["killed.h5"], delays
            path.unlink()
            seen = 0
            continue
        assert rc == -signal.SIGKILL, err
        kills += 1
        if not path.exists():  # killed before the file was first created
            assert seen == 0 and not resume
            continue
        # every record committed before the kill reads back, bit for bit the reference's
        n = _assert_prefix_of(path, ref)
        assert n >= seen, f"records lost: {seen} before the kill, {n} after"
        kills_with_records += n > 0
        seen = n
    assert kills >= 6 and kills_with_records >= 4, (kills, kills_with_records, delays)
    # the last round may have ended before its file existed, or run to the end (and its
    # file been checked and removed): then the run starts afresh
    rc, _, err = _run(cfg, path, *(["--resume"] if path.exists() else []), "--quiet")
    assert rc == 0, err
    _assert_same_run(path, ref)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed.h5"]  # nothing left beside


_KILL_AFTER_THE_LAST_RECORD = """
import os, signal, sys
import h5py
from cdsim.io import RunWriter
path, when = sys.argv[1], sys.argv[2]
with h5py.File(path, "r") as f:
    chash = f.attrs["config_hash"]
chash = chash.decode() if isinstance(chash, bytes) else str(chash)
w, n = RunWriter.resume(path, config_hash=chash)  # open for appending: journal, file open
if when == "while closing":
    w._end_session()  # the file closed cleanly; its journal not yet removed
os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_after_the_last_record(ref: Path, path: Path, when: str) -> Path:
    """A copy of the complete run ``ref`` at ``path``, reopened by a writer that is
    SIGKILLed before closing it or while closing it (its journal left beside it)."""
    shutil.copy2(ref, path)
    proc = subprocess.run(
        [sys.executable, "-c", _KILL_AFTER_THE_LAST_RECORD, str(path), when],
        capture_output=True, text=True, timeout=TIMEOUT,
    )  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert path.with_name(path.name + ".journal").exists()  # as the killed writer left it
    return path


def _closed_alone(path: Path, ref: Path) -> None:
    """``path`` as a clean close leaves it: nothing beside it, plain HDF5 opens it, the
    records of ``ref``."""
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    with h5py.File(path, "r"):
        pass
    _assert_same_run(path, ref)


@pytest.mark.parametrize("when", ["before closing", "while closing"])
def test_a_writer_killed_after_its_last_record_then_resume_closes_the_file(tiny, tmp_path, when):
    """Killed after its last record, before closing (the file left open beside its journal)
    or while closing (a clean file beside its journal): the resume has nothing to run and
    leaves the file as a clean close does, with nothing beside it, the same records."""
    path = _killed_after_the_last_record(tiny.ref, tmp_path / "last.h5", when)
    rc, out, err = _run(tiny.cfg, path, "--resume")
    assert rc == 0, err
    assert "run already complete" in out + err and "Traceback" not in err
    _closed_alone(path, tiny.ref)


@pytest.mark.parametrize("when", ["before closing", "while closing"])
def test_a_sweep_member_killed_after_its_last_record_is_settled_not_rerun(tiny, tmp_path, when):
    """A sweep counts such a member complete without a process, and leaves its file as a
    clean close does: nothing beside it, the same records."""
    from cdsim.sweep import run_member

    path = _killed_after_the_last_record(tiny.ref, tmp_path / "member.h5", when)
    res = run_member(str(tiny.cfg), str(path))
    assert res["status"] == "complete" and res["noop"], res
    _closed_alone(path, tiny.ref)


def test_resume_of_a_complete_run_changes_nothing(tiny, tmp_path):
    cfg, ref = tiny.cfg, tiny.ref
    path = tmp_path / "complete.h5"
    shutil.copy2(ref, path)
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    (tmp_path / ".complete.h5.lock").write_bytes(b"")  # of a writer killed while closing
    rc, out, err = _run(cfg, path, "--resume")
    assert rc == 0, err
    assert "run already complete" in out + err
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["complete.h5"]


def test_sigint_stops_at_a_step_end_then_resume_completes_identically(tiny, tmp_path):
    cfg, ref, total = tiny.cfg, tiny.ref, tiny.records
    path = tmp_path / "interrupted.h5"
    proc = _start(cfg, path)
    target = total // 3
    assert _wait_records(path, target, proc) >= target and proc.poll() is None
    proc.send_signal(signal.SIGINT)
    rc, out, err = _finish(proc)
    assert rc == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert "interrupted at step" in last and "--resume" in last and str(path) in last
    n = _assert_prefix_of(path, ref)  # all records written so far, as the reference's
    assert target <= n < total
    with read_run(path) as run:
        last_step = int(run.steps["step"].iloc[-1])
    stopped = int(re.search(r"interrupted at step (\d+)", last).group(1))
    assert 0 <= stopped - last_step < EVERY  # stopped at the end of a step after the record
    # the message's command continues it
    command = last.split("Continue with: ", 1)[1].split()
    assert command[:2] == ["cdsim", "run"] and command[-1] == "--resume"
    # (while someone keeps the file open with read_run: readers must not block the writer)
    with read_run(path) as watcher:
        rc, out, err = _finish(
            subprocess.Popen(
                [str(CDSIM), *command[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True,
            )
        )  # fmt: skip
        assert len(watcher) == n
    assert rc == 0, err
    assert f"after record {n - 1}" in err
    _assert_same_run(path, ref)


def _limit_file_size(limit: int):  # noqa: ANN202
    def set_limit() -> None:  # in the child, before exec
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes then fail with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return set_limit


@pytest.mark.parametrize("fraction", [0.5, 0.05])
def test_write_error_ends_cleanly_and_keeps_complete_records(tiny, tmp_path, fraction):
    """A full disk (file size limit): exit 1, one error line, the file readable, then resume."""
    cfg, ref = tiny.cfg, tiny.ref
    limit = int(ref.stat().st_size * fraction)
    path = tmp_path / "full.h5"
    proc = _start(cfg, path, "--quiet", preexec_fn=_limit_file_size(limit))
    rc, out, err = _finish(proc)
    assert rc == 1, err
    assert out == "" and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "File too large" in lines[0]
    if path.exists():
        assert path.stat().st_size <= limit
        n = _assert_prefix_of(path, ref)
        assert f"keeps its {n} complete records" in lines[0]
        assert "--resume" in lines[0]
        extra = ["--resume"]
    else:  # failed while creating the file (before any record): nothing left behind
        extra = []
    _no_temporaries(tmp_path)
    if fraction == 0.5:  # once there is room again, the run continues to the same end
        rc, _, err = _run(cfg, path, "--quiet", *extra)
        assert rc == 0, err
        _assert_same_run(path, ref)


# --------------------------------------------------------------------------- signals


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_like_sigint_then_resume_identically(tiny, tmp_path, sig):
    """What a batch scheduler sends before it kills a job: the step ends, the file keeps every
    record, the exit status is 128 + the signal, the message gives the --resume command."""
    cfg, ref, total = tiny.cfg, tiny.ref, tiny.records
    path = tmp_path / "stopped.h5"
    proc = _start(cfg, path)
    assert _wait_records(path, total // 3, proc) >= total // 3 and proc.poll() is None
    proc.send_signal(sig)
    rc, _, err = _finish(proc)
    assert rc == 128 + sig, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    name = signal.Signals(sig).name
    assert "interrupted at step" in last and f"({name})" in last and "--resume" in last
    n = _assert_prefix_of(path, ref)
    assert total // 3 <= n < total
    assert not (tmp_path / ".stopped.h5.lock").exists()  # closed cleanly, lock released
    command = last.split("Continue with: ", 1)[1].split()
    rc, _, err = _finish(
        subprocess.Popen(
            [str(CDSIM), *command[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    )
    assert rc == 0, err
    _assert_same_run(path, ref)


def _wait_for_imports(proc: subprocess.Popen, timeout: float = 30) -> None:
    """Until the process has loaded numpy: cdsim's command line runs (the run not started)."""
    maps = Path(f"/proc/{proc.pid}/maps")
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if "numpy" in maps.read_text():
                return
        except OSError:
            pass
        if proc.poll() is not None:
            raise AssertionError("the process ended before its imports")
        time.sleep(0.005)
    raise AssertionError("numpy not loaded in time")


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_start_up_ends_cleanly_and_says_nothing_was_written(tiny, tmp_path, sig):
    path = tmp_path / "early.h5"
    proc = _start(tiny.cfg, path)
    _wait_for_imports(proc)
    proc.send_signal(sig)
    rc, out, err = _finish(proc)
    name = signal.Signals(sig).name
    if rc == 0:  # the whole run finished first (an idle machine): nothing to check
        pytest.skip("the run ended before the signal")
    assert rc == 128 + sig, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"interrupted ({name})") or f"({name})" in last, err
    if "nothing was written" in last:  # stopped before the run file was made: it is not there
        assert sorted(p.name for p in tmp_path.iterdir()) == []
    else:  # stopped after it was made: what the message says is in the file
        n = int(re.search(r"the (\d+) records written so far are in", last).group(1))
        assert _assert_prefix_of(path, tiny.ref) == n and "--resume" in last


# --------------------------------------------------------------------------- guards


def _inject_after_step(monkeypatch, at_step: int, spoil) -> None:  # noqa: ANN001
    """Make the engine's step call spoil(data) right after step number at_step."""
    import cdsim.protocol.stages as stages

    real = stages.step

    def step(model, data) -> None:  # noqa: ANN001
        real(model, data)
        if data.step == at_step:
            spoil(data)

    monkeypatch.setattr(stages, "step", step)


def test_a_non_finite_state_stops_the_run_and_keeps_the_last_good_record(
    tiny, tmp_path, monkeypatch
):
    """A NaN velocity after step 23: the run stops there (RunFailed, the step and what), the
    file keeps the records of steps 5 to 20, bit for bit the reference's, and is closed
    cleanly; resumed (nothing spoiled now) it ends as the reference does."""
    from cdsim.run import RunFailed

    path = tmp_path / "nan.h5"

    def spoil(data) -> None:  # noqa: ANN001
        data.body_vy[3] = float("nan")

    _inject_after_step(monkeypatch, 23, spoil)
    with pytest.raises(RunFailed) as info:
        run_config(load_config(tiny.cfg), path, quiet=True)
    text = str(info.value)
    assert "blew up at step 23" in text and "the vy of grain 3 is nan" in text
    assert "keeps its 4 records" in text and "solver.dt" in text and "\n" not in text
    assert _assert_prefix_of(path, tiny.ref) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan.h5"]  # no journal, no lock
    monkeypatch.undo()
    run_config(load_config(tiny.cfg), path, resume=True, quiet=True)
    _assert_same_run(path, tiny.ref)


def test_a_grain_through_a_wall_stops_the_run_before_its_record(tiny, tmp_path, monkeypatch):
    """A grain moved behind the bottom wall after step 12: the record of step 15 is not
    written; the message names the wall, the grain and the step."""
    from cdsim.run import RunFailed

    path = tmp_path / "tunnel.h5"

    def spoil(data) -> None:  # noqa: ANN001
        data.body_y[7] = data.wall_py[2] - 0.01  # wall 2 is the bottom one

    _inject_after_step(monkeypatch, 12, spoil)
    with pytest.raises(RunFailed) as info:
        run_config(load_config(tiny.cfg), path, quiet=True)
    text = str(info.value)
    assert "1 grain(s) went through wall 'bottom'" in text and "grain 7" in text
    assert "at step 15" in text and "keeps its 2 records" in text
    assert _assert_prefix_of(path, tiny.ref) == 2


def test_the_finite_guard_runs_every_step_not_only_at_records(tiny, tmp_path, monkeypatch):
    """A NaN that appears at step 21 (between the records of steps 20 and 25) is caught at
    step 21, not 25."""
    from cdsim.run import RunFailed

    def spoil(data) -> None:  # noqa: ANN001
        data.wall_px[1] = float("inf")

    _inject_after_step(monkeypatch, 21, spoil)
    with pytest.raises(RunFailed, match=r"blew up at step 21 .*the px of wall 'right' is inf"):
        run_config(load_config(tiny.cfg), tmp_path / "inf.h5", quiet=True)

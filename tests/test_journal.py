"""Which journal counts (cdsim.io.journal's contract), with journals made by killed writers.

A journal belongs to the file whose generation it names, and counts only while that file
is left open: a new file never sits beside another's journal, not even when its writer is
killed right after the new file took the run file's name; a complete run's file left by a
writer killed after its last record (open beside its journal) or while closing (clean
beside a journal that no longer counts) is closed by :meth:`RunWriter.settle`.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from cdsim.io import RunFileError, RunWriter, read_run

HERE = Path(__file__).resolve().parent
N = 4  # records the killed writers append

# a writer that appends N records of tests/_kill_writer.py, then is killed before closing
# its file, or while closing it (after the clean close, before the journal is removed)
_KILLED = f"""
import importlib.util, os, signal, sys
spec = importlib.util.spec_from_file_location("kw", {str(HERE / "_kill_writer.py")!r})
kw = importlib.util.module_from_spec(spec)
spec.loader.exec_module(kw)
from cdsim.io import RunWriter
w = RunWriter.create(sys.argv[1], config_text=kw.CONFIG_TEXT, config_hash=kw.CONFIG_HASH,
                     meta=kw.META, static=kw.static())
for k in range({N}):
    w.append(*kw.record(k))
if sys.argv[2] == "while closing":
    w._end_session()
os.kill(os.getpid(), signal.SIGKILL)
"""


def _journal(path: Path) -> Path:
    return path.with_name(path.name + ".journal")


def _killed(path: Path, when: str) -> Path:
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED, str(path), when], capture_output=True, text=True
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert path.exists() and _journal(path).exists()
    return path


_spec = importlib.util.spec_from_file_location("_kill_writer", HERE / "_kill_writer.py")
kw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(kw)


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> dict[str, Path]:
    """Run files of N records left by a writer killed before closing and by one killed
    while closing, and the reference: the same records, written and closed."""
    d = tmp_path_factory.mktemp("killed")
    kw.write(str(d / "reference.h5"), N, "create")
    return {
        "before closing": _killed(d / "before.h5", "before closing"),
        "while closing": _killed(d / "while.h5", "while closing"),
        "reference": d / "reference.h5",
    }


def _copy(src: Path, dst: Path) -> Path:
    shutil.copy2(src, dst)
    if _journal(src).exists():
        shutil.copy2(_journal(src), _journal(dst))
    return dst


def _same_records(path: Path, reference: Path) -> None:
    with read_run(path) as run, read_run(reference) as ref:
        assert len(run) == len(ref)
        assert run.steps.equals(ref.steps)
        for k in range(len(ref)):
            for t in ("contacts", "bodies", "walls"):
                assert getattr(run, t)(k).equals(getattr(ref, t)(k)), (k, t)
            a, b = run.state(k), ref.state(k)
            assert sorted(a) == sorted(b)
            for key in b:
                assert np.asarray(a[key]).tobytes() == np.asarray(b[key]).tobytes(), (k, key)


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


class _Killed(BaseException):
    """Stands for a SIGKILL at that moment (no handler of the writer's catches it)."""


def test_a_new_file_never_sits_beside_the_journal_of_another(killed, tmp_path, monkeypatch):
    """An orphaned journal (its run file gone) where a fresh run creates its file: the
    writer is killed right after the new file took the name; the journal is gone already,
    the new file reads as a file without records, and the fresh run starts over."""
    path = tmp_path / "x.h5"
    shutil.copy2(_journal(killed["before closing"]), tmp_path / "x.h5.journal")
    real = os.replace

    def replace(src, dst):  # noqa: ANN001, ANN202
        real(src, dst)
        if Path(dst) == path:
            raise _Killed

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(_Killed):
        RunWriter.create(path, config_text=kw.CONFIG_TEXT, config_hash=kw.CONFIG_HASH,
                         meta=kw.META, static=kw.static())  # fmt: skip
    monkeypatch.undo()
    assert "x.h5.journal" not in _names(tmp_path)
    with read_run(path) as run:
        assert len(run) == 0
    w, n = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    assert n == 0
    with w:
        for k in range(N):
            w.append(*kw.record(k))
    assert _names(tmp_path) == ["x.h5"]
    _same_records(path, killed["reference"])


def test_a_fresh_run_over_an_orphaned_journal_leaves_only_its_file(killed, tmp_path):
    path = tmp_path / "x.h5"
    shutil.copy2(_journal(killed["before closing"]), tmp_path / "x.h5.journal")
    with RunWriter.create(path, config_text=kw.CONFIG_TEXT, config_hash=kw.CONFIG_HASH,
                          meta=kw.META, static=kw.static()) as w:  # fmt: skip
        assert _names(tmp_path) == [".x.h5.lock", "x.h5"]  # the orphan went first
        w.append(*kw.record(0))
    assert _names(tmp_path) == ["x.h5"]


def test_a_file_left_open_is_read_and_resumed_through_its_own_journal(killed, tmp_path):
    """The journal that belongs to a file left open is what says its records: without it
    the file is refused as damaged; with it a resume continues after record N - 1."""
    path = _copy(killed["before closing"], tmp_path / "open.h5")
    with read_run(path) as run:
        assert len(run) == N
    w, n = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    assert n == N
    w.close()
    _same_records(path, killed["reference"])
    lost = _copy(killed["before closing"], tmp_path / "lost.h5")
    _journal(lost).unlink()
    with pytest.raises(RunFileError, match="journal lost.h5.journal is missing"):
        read_run(lost)


def test_a_clean_file_beside_a_journal_of_another_generation_reads_as_itself(killed, tmp_path):
    path = _copy(killed["reference"], tmp_path / "r.h5")
    shutil.copy2(_journal(killed["before closing"]), tmp_path / "r.h5.journal")
    _same_records(path, killed["reference"])


@pytest.mark.parametrize("when", ["before closing", "while closing"])
def test_settle_closes_the_file_of_a_writer_killed_after_its_last_record(killed, tmp_path, when):
    path = _copy(killed[when], tmp_path / "k.h5")
    (tmp_path / ".k.h5.lock").write_bytes(b"")  # the dead writer's lock file
    before = path.read_bytes()
    assert RunWriter.settle(path) is (when == "before closing")  # rebuilt when left open
    assert _names(tmp_path) == ["k.h5"]
    with h5py.File(path, "r"):  # clean: plain HDF5 opens it
        pass
    if when == "while closing":  # already clean: its bytes are kept
        assert path.read_bytes() == before
    _same_records(path, killed["reference"])


def test_settle_leaves_a_clean_file_with_nothing_beside_it_untouched(killed, tmp_path):
    path = _copy(killed["reference"], tmp_path / "c.h5")
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    assert RunWriter.settle(path) is False
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before
    assert _names(tmp_path) == ["c.h5"]


def test_settle_refuses_a_file_a_live_writer_holds(killed, tmp_path):
    path = tmp_path / "live.h5"
    with RunWriter.create(path, config_text=kw.CONFIG_TEXT, config_hash=kw.CONFIG_HASH,
                          meta=kw.META, static=kw.static()) as w:  # fmt: skip
        w.append(*kw.record(0))
        with pytest.raises(RunFileError, match="being written by another process"):
            RunWriter.settle(path)
        assert (tmp_path / "live.h5.journal").exists()
    assert _names(tmp_path) == ["live.h5"]

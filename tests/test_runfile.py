"""Tests of the run file (cdsim.io): round trip, errors, resume, and SIGKILL at random moments."""

from __future__ import annotations

import importlib.util
import os
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from cdsim import read_run as read_run_reexport
from cdsim.io import SCHEMA_VERSION, RunFileError, RunWriter, read_run

HERE = Path(__file__).resolve().parent
HELPER = HERE / "_kill_writer.py"

_spec = importlib.util.spec_from_file_location("_kill_writer", HELPER)
kw = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(kw)


def _create(path: Path, **extra) -> RunWriter:
    args = dict(
        config_text=kw.CONFIG_TEXT,
        config_hash=kw.CONFIG_HASH,
        meta=kw.META,
        static=kw.static(),
    )
    args.update(extra)
    return RunWriter.create(path, **args)


def _write(path: Path, n: int, start: int = 0) -> None:
    if start == 0:
        w = _create(path)
    else:
        w, got = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
        assert got == start
    with w:
        for k in range(start, n):
            assert w.append(*kw.record(k)) == k


def _assert_column(got: np.ndarray, want: np.ndarray, what: str) -> None:
    if want.dtype.kind == "U":
        assert [str(v) for v in got] == want.tolist(), what
    else:
        assert got.dtype == want.dtype, (what, got.dtype, want.dtype)
        np.testing.assert_array_equal(got, want, err_msg=what)


def _assert_record(run, k: int) -> None:
    step, contacts, bodies, walls, state = kw.record(k)
    row = run.steps.iloc[k]
    for key, value in step.items():
        assert row[key] == value, (k, key)
    for name, want in (("contacts", contacts), ("bodies", bodies), ("walls", walls)):
        df = getattr(run, name)(k)
        assert list(df.columns) == list(want), (k, name)
        assert len(df) == len(next(iter(want.values())))
        for col, a in want.items():
            _assert_column(df[col].to_numpy(), a, f"record {k} {name}.{col}")
    got = run.state(k)
    assert list(got) == list(state)
    for key, a in state.items():
        _assert_column(got[key], a, f"record {k} state {key}")


# --------------------------------------------------------------------------- round trip


def test_round_trip_values_dtypes_strings(tmp_path):
    path = tmp_path / "sub" / "run.h5"  # parent directories are created
    _write(path, 12)
    with read_run(path) as run:
        assert len(run) == 12
        for k in range(12):
            _assert_record(run, k)
        assert run.attrs["schema_version"] == SCHEMA_VERSION
        assert run.attrs["format"] == "cdsim-run"
        assert run.attrs["config_hash"] == kw.CONFIG_HASH
        assert run.attrs["cdsim_version"] == "test"
        assert run.meta == kw.META
        assert run.config_text == kw.CONFIG_TEXT
        assert run.config == {"name": "kill-test", "seed": 7, "solver": {"dt": 0.001}}
        for name, a in kw.static().items():
            _assert_column(run.static[name], a, name)
        # negative index, out of range
        pd.testing.assert_frame_equal(run.contacts(-1), run.contacts(11))
        with pytest.raises(IndexError):
            run.contacts(12)
    with read_run_reexport(path) as run:
        assert len(run) == 12


def test_steps_dataframe(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 15)
    with read_run(path) as run:
        steps = run.steps
        assert isinstance(steps, pd.DataFrame)
        assert list(steps.columns) == list(kw.record(0)[0])
        assert len(steps) == 15
        assert steps["step"].tolist() == [10 * k for k in range(15)]
        assert steps["step"].dtype == np.int64
        assert steps["time"].dtype == np.float64
        assert steps["stage"].tolist() == ["compact"] * 12 + ["shear"] * 3
        assert all(isinstance(s, str) for s in steps["stage"])
        assert steps["n_contacts"].tolist() == [kw.n_contacts(k) for k in range(15)]


def test_layout_readable_with_plain_h5py(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 6)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "cdsim-run"
        assert f["config"][()].decode() == kw.CONFIG_TEXT
        assert f["steps/time"].attrs["units"] == "s"
        assert f["contacts/fn"].attrs["units"] == "N"
        assert f["contacts/fn"].compression == "gzip" and f["contacts/fn"].shuffle
        names = [s.decode() for s in f["contacts/kind"].attrs["names"] if s]
        chunk = f["contacts/x"].chunks[0]
        for k in range(6):
            _, contacts, _, _, state = kw.record(k)
            first, count = f["index/contacts"][k]
            assert first % chunk == 0  # each record starts its own chunk
            np.testing.assert_array_equal(f["contacts/fn"][first : first + count], contacts["fn"])
            codes = f["contacts/kind"][first : first + count]
            assert [names[c] for c in codes] == contacts["kind"].tolist()
            first, count = f["index/state/contact_impulses"][k]
            np.testing.assert_array_equal(
                f["state/contact_impulses"][first : first + count], state["contact_impulses"]
            )
        assert f["committed"][:].tolist() == list(range(6))


def test_absent_tables_new_table_and_name_table_growth(tmp_path):
    path = tmp_path / "run.h5"
    w = _create(path)
    labels = [f"label-{i:03d}" for i in range(160)]  # outgrows the 64-slot name table
    n = 30
    for k in range(6):
        contacts = None if k == 1 else {"fn": np.full(n, float(k)), "kind": labels[25 * k :][:n]}
        walls = {"fx": np.arange(2.0) + k} if k >= 3 else None  # a table appearing later
        state = {"progress": np.array([k])} if k != 2 else {}
        step = {"step": k, "time": 0.5 * k, "stage": "long-stage-name-" * (k + 1)}
        assert w.append(step, contacts, None, walls, state) == k
    w.close()
    with read_run(path) as run:
        assert len(run) == 6
        assert run.steps["stage"].tolist() == ["long-stage-name-" * (k + 1) for k in range(6)]
        for k in range(6):
            c = run.contacts(k)
            if k == 1:
                assert len(c) == 0 and list(c.columns) == ["fn", "kind"]
            else:
                assert c["fn"].tolist() == [float(k)] * n
                assert c["kind"].tolist() == labels[25 * k :][:n]
            wl = run.walls(k)
            assert wl["fx"].tolist() == ([k, k + 1.0] if k >= 3 else [])
            assert len(run.bodies(k)) == 0
            assert run.state(k) == ({} if k == 2 else {"progress": np.array([k])})


def test_empty_contact_table_and_nd_state(tmp_path):
    path = tmp_path / "run.h5"
    with _create(path) as w:
        for k, n in enumerate([0, 5, 0, 70000]):  # 70000 rows span several chunks
            contacts = {"i": np.arange(n, dtype=np.int32), "fn": np.linspace(0, 1, n)}
            state = {"keys": np.arange(4 * n, dtype=np.int64).reshape(n, 4)}
            w.append({"step": k, "time": 0.0, "stage": "s"}, contacts, None, None, state)
    with read_run(path) as run:
        for k, n in enumerate([0, 5, 0, 70000]):
            c = run.contacts(k)
            assert len(c) == n and c["i"].dtype == np.int32
            np.testing.assert_array_equal(c["fn"].to_numpy(), np.linspace(0, 1, n))
            assert run.state(k)["keys"].shape == (n, 4)
            np.testing.assert_array_equal(run.state(k)["keys"].ravel(), np.arange(4 * n))


def test_invalid_appends_change_nothing(tmp_path):
    path = tmp_path / "run.h5"
    w = _create(path)
    with pytest.raises(ValueError, match="at least step, time, stage"):
        w.append({"step": 0}, None, None, None, None)
    w.append(*kw.record(0))
    bad = [
        ({"step": 1, "time": 0.1}, None),  # missing step keys
        (kw.record(1)[0], {"i": np.arange(3), "fn": np.arange(4.0)}),  # ragged table
    ]
    for step, contacts in bad:
        with pytest.raises(ValueError):
            w.append(step, contacts, None, None, None)
    contacts = dict(kw.record(1)[1])
    contacts["extra"] = contacts["x"]
    with pytest.raises(ValueError, match="columns differ"):
        w.append(kw.record(1)[0], contacts, None, None, None)
    contacts = dict(kw.record(1)[1])
    contacts["i"] = contacts["x"]  # float into an int32 column
    with pytest.raises(TypeError):
        w.append(kw.record(1)[0], contacts, None, None, None)
    assert w.append(*kw.record(1)) == 1
    w.close()
    with read_run(path) as run:
        assert len(run) == 2
        _assert_record(run, 0)
        _assert_record(run, 1)


# --------------------------------------------------------------------------- errors


def test_error_not_hdf5(tmp_path):
    path = tmp_path / "notes.h5"
    path.write_text("this is not HDF5\n" * 100)
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        read_run(path)
    with pytest.raises(RunFileError, match="no such run file"):
        read_run(tmp_path / "missing.h5")


def _refused(path: Path, match: str) -> None:
    """Neither read_run nor RunWriter.resume (with the config hash the file was written
    with) opens the file: both raise RunFileError saying why."""
    with pytest.raises(RunFileError, match=match):
        read_run(path)
    with pytest.raises(RunFileError, match=match):
        RunWriter.resume(path, config_hash=kw.CONFIG_HASH)


def test_error_hdf5_but_not_a_run_file(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(10)
    _refused(path, "not a cdsim run file")


def test_error_truncated(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 8)
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    _refused(path, "truncated")


def test_error_newer_schema(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 2)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    _refused(path, "newer than this cdsim supports")


def test_refuses_overwrite_without_force(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 3)
    with pytest.raises(RunFileError, match="exists.*--force"):
        _create(path)
    with read_run(path) as run:
        assert len(run) == 3  # untouched
    _create(path, force=True, config_hash="other").close()
    with read_run(path) as run:
        assert len(run) == 0
        assert run.attrs["config_hash"] == "other"
        assert run.steps.empty


def test_resume_refuses_other_config_hash(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 3)
    with pytest.raises(RunFileError, match="config mismatch"):
        RunWriter.resume(path, config_hash="not-the-same")


# --------------------------------------------------------------------------- resume


def test_resume_after_clean_close_continues(tmp_path):
    path = tmp_path / "run.h5"
    _write(path, 5)
    inode = path.stat().st_ino
    _write(path, 9, start=5)
    assert path.stat().st_ino == inode  # a cleanly closed file is reused as is
    with read_run(path) as run:
        assert len(run) == 9
        for k in range(9):
            _assert_record(run, k)


def test_resume_of_empty_file(tmp_path):
    path = tmp_path / "run.h5"
    _create(path).close()
    w, n = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    assert n == 0
    with w:
        w.append(*kw.record(0))
    with read_run(path) as run:
        assert len(run) == 1
        _assert_record(run, 0)


# --------------------------------------------------------------------------- SIGKILL


def _spawn(path: Path, n: int, mode: str, delay: float = 0.0, **kw_popen) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE.parent), env.get("PYTHONPATH", "")])
    return subprocess.Popen(
        [sys.executable, str(HELPER), str(path), str(n), mode, str(delay)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        **kw_popen,
    )


def _kill_after(path: Path, n_printed: int, mode: str = "create") -> None:
    """Run the helper until it has committed n_printed records, then SIGKILL it."""
    proc = _spawn(path, 100_000, mode, delay=0.02)
    for line in proc.stdout:
        if line.strip().isdigit() and int(line) == n_printed - 1:
            break
    proc.send_signal(signal.SIGKILL)
    proc.communicate()


def test_read_while_writing_and_after_kill(tmp_path):
    path = tmp_path / "live.h5"
    proc = _spawn(path, 100_000, "create", delay=0.05)
    try:
        for line in proc.stdout:
            if line.strip() == "3":
                break
        with read_run(path) as run:  # the writer is alive: read through its journal
            n = len(run)
            assert n >= 4
            for k in range(n):
                _assert_record(run, k)
        with h5py.File(path, "r", swmr=True) as f:  # plain h5py sees the live file too
            assert f["committed"].shape[0] >= n - 1
            with pytest.raises(RunFileError, match="another process"):
                RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
    with read_run(path) as run:
        assert len(run) >= n
        _assert_record(run, len(run) - 1)


def test_killed_file_with_destroyed_hdf5_index_reads_from_journal(tmp_path):
    """A torn HDF5 index (as a kill between two pages of a write leaves) loses nothing."""
    path = tmp_path / "torn.h5"
    _kill_after(path, 6)
    with h5py.File(path, "r", swmr=True) as f:
        paths: list[str] = []

        def visit(name: str, obj) -> None:
            if isinstance(obj, h5py.Dataset):
                paths.append(name)

        f.visititems(visit)
        tables = [p for p in paths if not p.startswith(("static", "config"))]
        addrs = [h5py.h5o.get_info(f[p].id).addr for p in tables]
    assert len(addrs) > 20
    with open(path, "r+b") as fh:  # wreck every object header of the per-record datasets
        for a in addrs:
            fh.seek(a)
            fh.write(b"\xff" * 64)
    with read_run(path) as run:
        n = len(run)
        assert n >= 6
        for k in range(n):
            _assert_record(run, k)
    w, got = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    assert got == n
    with w:
        w.append(*kw.record(n))
    with read_run(path) as run:
        assert len(run) == n + 1
        for k in range(n + 1):
            _assert_record(run, k)


def test_torn_journal_tail_is_the_only_loss(tmp_path):
    path = tmp_path / "run.h5"
    _kill_after(path, 5)
    journal = path.with_name(path.name + ".journal")
    with read_run(path) as run:
        n = len(run)
    data = journal.read_bytes()
    journal.write_bytes(data[:-7])  # the last entry cut short, as by a kill during its write
    with read_run(path) as run:
        assert len(run) == n - 1
        for k in range(n - 1):
            _assert_record(run, k)
    w, got = RunWriter.resume(path, config_hash=kw.CONFIG_HASH)
    assert got == n - 1
    with w:
        w.append(*kw.record(n - 1))
    assert not journal.exists()  # a cleanly closed file needs no journal
    with read_run(path) as run:
        assert len(run) == n
        _assert_record(run, n - 1)


def test_sigkill_at_random_moments_then_resume(tmp_path):
    """Kill the writer at random moments; committed records always read back exactly."""
    path = tmp_path / "killed.h5"
    n_total = 100_000  # never reached: every writer is killed
    rng = random.Random(20240607)
    committed_max = -1
    kills_after_appends = 0
    for _ in range(7):
        mode = "resume" if path.exists() else "create"
        proc = _spawn(path, n_total, mode)
        seen = []
        if rng.random() < 0.25:
            time.sleep(rng.uniform(0.05, 0.8))  # anywhere: start-up, resume, appends
        else:
            first = proc.stdout.readline()  # "start N": the file is open for appending
            assert first.startswith("start"), first
            # after at least one append (however loaded the machine), then anywhere
            seen.append(proc.stdout.readline())
            time.sleep(rng.uniform(0.0, 0.35))
        proc.send_signal(signal.SIGKILL)
        out = seen + proc.communicate()[0].splitlines()
        assert "done" not in out
        printed = [int(s) for s in out if s.strip().isdigit()]
        if not path.exists():
            assert not printed
            continue
        with read_run(path) as run:
            n = len(run)
            if printed:
                kills_after_appends += 1
                # every record whose append returned is there; at most one more
                assert max(printed) + 1 <= n <= max(printed) + 2
            assert n >= committed_max + 1
            for k in sorted({0, n // 2, max(n - 3, 0), max(n - 2, 0), n - 1}) if n else []:
                _assert_record(run, k)
            committed_max = n - 1
    assert kills_after_appends >= 4
    # finish the run, then compare with an uninterrupted one
    with read_run(path) as run:
        n_final = len(run) + 5
    proc = _spawn(path, n_final, "resume")
    out = proc.communicate(timeout=60)[0].splitlines()
    assert proc.returncode == 0 and out[-1] == "done"
    reference = tmp_path / "reference.h5"
    kw.write(str(reference), n_final, "create")
    # no temporary, journal or lock file is left behind (dead writers' ones are cleaned up)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed.h5", "reference.h5"]
    with read_run(path) as run, read_run(reference) as ref:
        assert len(run) == len(ref) == n_final
        pd.testing.assert_frame_equal(run.steps, ref.steps)
        for k in range(n_final):
            for table in ("contacts", "bodies", "walls"):
                pd.testing.assert_frame_equal(getattr(run, table)(k), getattr(ref, table)(k))
            a, b = run.state(k), ref.state(k)
            assert list(a) == list(b)
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        assert run.static.keys() == ref.static.keys()
    with h5py.File(path, "r") as f:  # the resumed file is a clean, ordinary HDF5 file
        assert f["committed"].shape == (n_final,)


def test_disk_full_mid_append_keeps_complete_records(tmp_path):
    """A write error (file size limit) in the middle of an append: earlier records survive."""
    path = tmp_path / "full.h5"
    limit = 3_000_000

    def set_limit() -> None:  # in the child
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes then fail with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = _spawn(path, 100, "create", preexec_fn=set_limit, stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "File too large" in err, err
    printed = [int(s) for s in out.splitlines() if s.strip().isdigit()]
    assert len(printed) >= 3
    with read_run(path) as run:
        assert len(run) == len(printed)  # the failed append left nothing visible
        for k in range(len(run)):
            _assert_record(run, k)
    _write(path, len(printed) + 3, start=len(printed))
    with read_run(path) as run:
        assert len(run) == len(printed) + 3
        for k in range(len(run)):
            _assert_record(run, k)

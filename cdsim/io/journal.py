"""Crash safety: the journal (a crash-safe append log), fsync, temporaries, the writer's lock.

While a run is being written, ``<run>.h5.journal`` sits beside the run file.
It is the commit log: a header (JSON: the layout) and then one entry per
complete record (JSON: the steps row, the index rows, and the file address,
size and filter mask of every chunk the record wrote), each framed with its
length and a CRC32. An append:

1. writes the record's table and state rows (new chunks), index and steps
   rows into the HDF5 file and flushes it;
2. appends the record's journal entry with a single write: **this is the
   commit point**;
3. extends ``/committed`` and flushes again (for plain-HDF5 readers).

Why a journal: a SIGKILL can stop a write() between two memory pages, so
HDF5 metadata rewritten in place (chunk-index blocks, object headers) may be
left torn, with a bad checksum, hiding records committed long before (this
was observed in testing; SWMR readers then retry for minutes). Chunk data,
in contrast, is written once to fresh space and never moved or freed. So a
killed file is read - and resumed - from the journal and the raw chunk
bytes only: entries after the first torn or missing one are ignored. The
objects read through HDF5 from a killed file (root attributes, /config,
/static) are written once when the file is built and never modified. A
chunk's address is where the direct write ended the file (checked by reading
the bytes back; else HDF5's own, linear-time, lookup), so an append costs the
same at any record count.

Which journal counts. A journal belongs to the run file whose root attribute
``generation`` (a random id each physical file gets when it is built,
:func:`cdsim.io.build.build_file`) its header names, and it counts only while
that file is left open by its writer (live, or killed before closing it): then
it alone says which records are complete, and a resume rebuilds the file from
it. Any other journal is stale and is never trusted: one beside no run file,
one beside a cleanly closed file (its writer was killed between closing the
file and removing the journal: the closed file is complete on its own), one
naming another generation (beside a file left open, readers refuse the pair as
damaged). A writer, holding the lock, removes a stale journal:
``RunWriter.create`` before the new file takes the run file's name (so no
moment shows a new file beside a journal that is not its own; with ``force``,
the replaced file's records are given up from then on), ``RunWriter.resume``
(the journal of a new session replaces it; a clean file without records keeps
none), ``RunWriter.settle`` (a complete run: a resume that appends nothing) and
``RunWriter.close`` (after the clean close).

A writer holds an exclusive lock (``flock`` of the hidden ``.<run>.h5.lock``
beside the file, released by the kernel if it dies); a second writer is
refused. Its temporaries (``.<run>.h5.<pid>.tmp``, ``.<run>.h5.journal.<pid>.tmp``)
are renamed over their targets once complete; those of a killed writer are
removed by the next one (:func:`remove_stale_tmps`), and the lock file of a
writer killed while closing by :func:`clear_stale_lock`.

Contract of this module: the journal's framing (:func:`journal_frame`: ``b"J"``, the
payload length and its CRC32, then the JSON payload), its header
(:func:`journal_header`), its reading (:func:`read_journal` stops at the first
torn or invalid frame and returns only the leading entries numbered 0, 1, ...),
the entries that describe a cleanly written file (:func:`entries_from_clean`),
the fsync helpers, the temporary and journal paths, and the lock helpers
(:func:`acquire_lock`, :func:`release_lock`, :func:`clear_stale_lock`). The
records' layout is :mod:`cdsim.io.layout`'s docstring.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import h5py

from cdsim.io.layout import Column, Segment

try:
    import fcntl
except ImportError:  # Windows: run files read everywhere; a writer needs POSIX locks
    fcntl = None


JOURNAL_SUFFIX = ".journal"
JOURNAL_MAGIC = "cdsim-journal"
JOURNAL_VERSION = 1
_FRAME = struct.Struct("<cII")  # b"J", payload length, CRC32 of the payload
HAVE_LOCKS = fcntl is not None  # a writer needs them (RunWriter._lock)


# --------------------------------------------------------------------------- files


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def journal_path(path: Path) -> Path:
    """The journal beside a run file (``RUN.h5.journal``), there while it is open."""
    return path.with_name(path.name + JOURNAL_SUFFIX)


def tmp_path_of(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def remove_stale_tmps(path: Path) -> None:
    """Remove the temporaries beside path of writers that were killed.

    Called with the writer's lock held: no other writer can be using one.
    """
    prefixes = (f".{path.name}.", f".{path.name}{JOURNAL_SUFFIX}.")
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return
    for p in entries:
        name = p.name
        if name.endswith(".tmp") and any(
            name.startswith(pre) and name[len(pre) : -len(".tmp")].isdigit() for pre in prefixes
        ):
            p.unlink(missing_ok=True)


# --------------------------------------------------------------------------- lock


def lock_path(path: Path) -> Path:
    """The hidden writer's lock file beside the run file at path."""
    return path.with_name(f".{path.name}.lock")


class LockHeld(Exception):
    """The writer's lock is held by another process (the cause is flock's OSError)."""


def acquire_lock(lock: Path) -> int:
    """Take the exclusive lock ``lock`` (created if missing); returns its open descriptor.

    Raises :class:`LockHeld` if another process holds it. Needs ``HAVE_LOCKS``.
    """
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)  # the umask applies
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            raise LockHeld(str(lock)) from exc
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:  # not unlinked by a writer that was just releasing it
            return fd
        os.close(fd)


def release_lock(lock: Path, fd: int) -> None:
    """Remove the lock file ``lock`` and release the lock held through fd."""
    lock.unlink(missing_ok=True)  # still holding it: no race
    os.close(fd)


def clear_stale_lock(path: str | os.PathLike) -> bool:
    """Remove the hidden writer's lock beside path if no live process holds it.

    A writer killed after its last record (while closing) leaves its lock file; a
    resume of the complete run never opens a writer, so it clears it here. Returns
    whether a lock file was removed (False too when a live writer holds it).
    """
    path = Path(path)
    lock = lock_path(path)
    if fcntl is None:  # no writer can have run here (acquire_lock)
        return False
    try:
        fd = os.open(lock, os.O_RDWR)
    except FileNotFoundError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False  # a live writer holds it
        try:
            if os.stat(lock).st_ino != os.fstat(fd).st_ino:
                return False  # replaced meanwhile by a new writer's
        except FileNotFoundError:
            return False
        lock.unlink(missing_ok=True)
        return True
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- journal


def journal_frame(payload: dict) -> bytes:
    data = json.dumps(payload, separators=(",", ":")).encode("utf-8")
    return _FRAME.pack(b"J", len(data), zlib.crc32(data)) + data


def read_journal(path: Path) -> tuple[dict | None, list[dict]]:
    """(header, entries) of a journal; stops at the first torn or invalid frame."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, []
    frames: list[dict] = []
    pos = 0
    while pos + _FRAME.size <= len(data):
        tag, length, crc = _FRAME.unpack_from(data, pos)
        body = data[pos + _FRAME.size : pos + _FRAME.size + length]
        if tag != b"J" or len(body) != length or zlib.crc32(body) != crc:
            break
        try:
            frames.append(json.loads(body))
        except ValueError:
            break
        pos += _FRAME.size + length
    if not frames or frames[0].get("magic") != JOURNAL_MAGIC:
        return None, []
    entries = []
    for k, e in enumerate(frames[1:]):
        if e.get("k") != k:
            break
        entries.append(e)
    return frames[0], entries


def journal_header(
    generation: str, segs: dict[str, Segment], steps: dict[str, Column], base_size: int
) -> dict:
    return {
        "magic": JOURNAL_MAGIC,
        "version": JOURNAL_VERSION,
        "generation": generation,
        # the clean file's size when the session began: every object read through HDF5
        # from a file left open (root, /config, /static) lies below it
        "base_size": base_size,
        "segments": {k: s.to_json() for k, s in segs.items()},
        "steps": {n: c.to_json() for n, c in steps.items()},
    }


def _chunk_map(ds: h5py.Dataset) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}

    def visit(info: Any) -> None:
        out[int(info.chunk_offset[0])] = [int(info.byte_offset), int(info.size), info.filter_mask]

    ds.id.chunk_iter(visit)
    return out


def entries_from_clean(
    f: h5py.File, segs: dict[str, Segment], steps: dict[str, Column], n: int
) -> list[dict]:
    """Journal entries describing the n records of a cleanly written file."""
    if not n:
        return []
    step_vals = {name: f[f"steps/{name}"][:n].tolist() for name in steps}
    index = {key: f[seg.index_path][:n] for key, seg in segs.items()}
    maps = {
        seg.column_path(c): _chunk_map(f[seg.column_path(c)])
        for seg in segs.values()
        for c in seg.columns
    }
    entries = []
    for k in range(n):
        rows = {key: [int(v) for v in index[key][k]] for key in segs}
        chunks: dict[str, list] = {}
        for key, seg in segs.items():
            first, count = rows[key]
            for c in seg.columns:
                path = seg.column_path(c)
                chunks[path] = [
                    [r, *maps[path][r]]
                    for r in range(first, first + seg.padded(max(count, 0)), seg.chunk_rows)
                ]
        step = {name: step_vals[name][k] for name in steps}
        entries.append({"k": k, "step": step, "rows": rows, "chunks": chunks})
    return entries

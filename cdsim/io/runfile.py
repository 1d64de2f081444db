"""HDF5 run file: crash-safe appends, resume, and reading (``read_run``).

A run file holds one *record* per recorded step: a row of the steps table,
the contact, body and wall tables of that step, and the state needed to
resume exactly. A finished (or resumed) run file is an ordinary HDF5 file,
readable with plain h5py / h5ls / h5dump (HDF5 >= 1.10); cdsim is only a
convenience.

File layout (schema version 1) - this is the contract
-------------------------------------------------------

Root attributes::

    format          "cdsim-run"            (identifies a cdsim run file)
    schema_version  1                      (readers refuse a newer one)
    cdsim_version   str
    config_hash     str                    (resume refuses another hash)
    created         ISO 8601 UTC time of creation
    generation      random id of this physical file (ties it to its journal)
    name            str                    (meta["name"], if given)
    meta            JSON text of the meta dict (cdsim version, units, stage names, ...)
    units           JSON text of meta["units"] (if given)
    layout          short text: how to read a record without cdsim

Datasets and groups (R = number of records in the file)::

    /config                 scalar UTF-8 string: the config text as given (YAML)
    /static/<name>          arrays that never change (body_shape, body_mass, ...,
                            wall_name as UTF-8 strings)
    /steps/<col>            (R,) one value per record (step, time, stage, iterations, ...)
    /contacts/<col>         rows of all records, concatenated
    /bodies/<col>           idem
    /walls/<col>            idem
    /state/<key>            (rows, ...) arrays needed to resume exactly, one block per record
    /index/contacts         (R, 2) int64: [first row, row count] of record k in /contacts/*
    /index/bodies           idem for /bodies/*
    /index/walls            idem for /walls/*
    /index/state/<key>      idem for /state/<key>
    /committed              (R,) int64: committed[k] == k once record k is complete

Record k of table T is rows ``first : first + count`` of every ``/T/<col>``,
with ``first, count = /index/T[k]``; ``count == -1`` means the table (or state
key) was not given for that record. The number of complete records is the
number of leading entries with ``committed[k] == k``.

- String columns (e.g. ``kind``, ``stage``, ``name``, ``shape``) are stored as
  int16 codes; the dataset attribute ``names`` (fixed-length UTF-8 strings) is
  the code -> name table (``names[code]``; unused trailing slots are empty).
  ``read_run`` returns strings.
- A column dataset carries a ``units`` attribute when ``meta["units"]`` has an
  entry ``"<table>/<col>"`` or ``"<col>"`` for it.
- Every record of a table starts on a chunk boundary (rows after its last one
  up to the next boundary hold the fill value - NaN, 0 or code -1 - and are
  not data). So each chunk is written once, by one append, and never again
  (as a whole, through HDF5's direct chunk write, compressed by cdsim exactly
  as the declared shuffle + deflate filters do); reading a record reads only
  that record's chunks. Table and state datasets are chunked (chunk rows:
  bodies/walls = their row count, contacts >= max(4096, 2 * n_bodies), state
  keys >= 4096; at most 65536 rows and 1 MiB per chunk) and compressed
  (shuffle + gzip level 1, readable by any HDF5 tool). Per-record datasets
  (steps, index, committed) are small, chunked (1024 rows) and not compressed.
- The state of *every* record is kept (resuming uses the last one; older
  states allow restarting from an earlier point).

Crash safety
------------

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

- The file is written in HDF5 SWMR mode (``libver`` v1.10), so a live run can
  be read with ``h5py.File(path, "r", swmr=True)``; a killed one needs
  ``h5clear -s`` before plain HDF5 tools accept it, and may be torn as said
  above (``read_run`` needs nothing; a resume turns it into a clean file).
  A file left open is read through its journal only: one whose journal is
  missing or torn before its header, or that is shorter than the file its
  session began with (the header's ``base_size``) or than its journal's
  chunks reach, is refused at once as damaged (a half-finished copy looks
  like that), before HDF5 reads anything but its superblock.
  Datasets are created only in a temporary file, never in the live one: at
  the first append (and when a table or state key first appears, or a string
  column's name table outgrows its attribute), the complete records are
  copied (raw chunks, no recompression) into a fresh file beside the run
  file, which is fsynced and renamed over it (atomic), and a new journal is
  written for it.
- :meth:`RunWriter.resume` rebuilds a killed run file the same way, keeping
  exactly the journal's complete records; a cleanly closed file is reused.
  The rebuild needs about the file's size free beside it until the rename
  (:func:`resume_space_needed`); with less (free space, or the file size
  limit) it refuses before writing anything (:class:`DiskFullError`).
- Files are built through HDF5's file-object driver on a :class:`_Sink`,
  which turns a failed write (a full disk) into an OSError once the file is
  closed: HDF5 never sees a write fail, which it does not survive.
  A writer holds an exclusive lock (``flock`` of the hidden ``.<run>.h5.lock``
  beside the file, released by the kernel if it dies); a second writer is
  refused.
- :meth:`RunWriter.close` closes the HDF5 file cleanly, then deletes the
  journal (a clean file is authoritative; a stale journal beside it is
  ignored).
- Durability is against the process being killed (data are in the operating
  system once ``append`` returns); against a power loss pass ``fsync=True``.
"""

from __future__ import annotations

import datetime
import errno
import io
import json
import math
import os
import struct
import uuid
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
import yaml

from cdsim import __version__

try:
    import resource
except ImportError:  # Windows: no file size limit to read
    resource = None
try:
    import fcntl
except ImportError:  # Windows: run files read everywhere; a writer needs POSIX locks (_lock)
    fcntl = None

if TYPE_CHECKING:  # pandas is imported by the reader only: writers start faster
    import pandas as pd

SCHEMA_VERSION = 1
FORMAT = "cdsim-run"
TABLES = ("contacts", "bodies", "walls")
LIBVER = ("v110", "v110")  # SWMR needs >= 1.10; capped so that HDF5 1.10 tools read the files

MAX_CHUNK_ROWS = 65536
MAX_CHUNK_BYTES = 1 << 20
MIN_CONTACT_CHUNK = 4096
MIN_STATE_CHUNK = 4096
RECORD_CHUNK = 1024  # rows per chunk of the per-record datasets (steps, index, committed)
CODE_DTYPE = np.dtype(np.int16)
CODE_FILL = -1
NAMES_CAPACITY = 64  # initial slots of a string column's name table
NAMES_ITEMSIZE = 32  # initial bytes per name
CHUNK_CACHE_BYTES = MAX_CHUNK_BYTES + (1 << 20)
COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
FILTER_SHUFFLE, FILTER_DEFLATE = 2, 1  # HDF5 filter ids, in pipeline order

JOURNAL_SUFFIX = ".journal"
JOURNAL_MAGIC = "cdsim-journal"
JOURNAL_VERSION = 1
_FRAME = struct.Struct("<cII")  # b"J", payload length, CRC32 of the payload

LAYOUT_TEXT = (
    "cdsim run file. Record k of table T (contacts, bodies, walls, state/<key>): "
    "first, count = /index/T[k]; rows first:first+count of each /T/<col> "
    "(count -1: not given). /steps/<col>[k]: scalars of record k. Complete records: "
    "leading k with /committed[k] == k. String columns: int16 codes into the "
    "attribute 'names'. Config text: /config; never-changing arrays: /static."
)


class RunFileError(Exception):
    """A run file that cannot be used: not one, unreadable, too new, or mismatched."""


class DiskFullError(Exception):
    """No room to write (a full disk, a quota, a file size limit such as ``ulimit -f``).

    Raised before anything is changed when the room a step needs is known up front
    (:meth:`RunWriter.resume`'s rebuild), else after the failed write was undone:
    no temporary is left, and a run file keeps its complete records. ``str()`` says
    how much room is needed.
    """


SPACE_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)  # what DiskFullError stands for


def is_space_error(exc: BaseException) -> bool:
    """True for an OSError (or an h5py error carrying one) that says there is no room."""
    code = getattr(exc, "errno", None)
    if code in SPACE_ERRNOS:
        return True
    text = str(exc)
    return any(f"errno = {c}," in text or os.strerror(c) in text for c in SPACE_ERRNOS)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n / 1e3:.0f} kB"


def free_space(directory: str | os.PathLike) -> tuple[int, int | None]:
    """(bytes free for this user on directory's file system, the file size limit or None)."""
    try:
        st = os.statvfs(directory)
        free = st.f_bavail * st.f_frsize
    except OSError:
        free = 1 << 62
    if resource is None:
        return free, None
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    return free, None if soft == resource.RLIM_INFINITY else int(soft)


def resume_space_needed(path: str | os.PathLike) -> int:
    """Bytes a resume of the run file at path needs beside it (an upper bound).

    A file its writer did not close is rebuilt: its complete records are copied
    (raw chunks) into a fresh file that then replaces it, so the copy needs about
    the file's size until the rename frees the old one; 1 MiB covers the new
    file's metadata and journal.
    """
    path = Path(path)
    size = 0
    for p in (path, _journal_path(path)):
        try:
            size += p.stat().st_size
        except OSError:
            pass
    return size + (1 << 20)


def _space_message(what: str, need: int, directory: Path) -> str:
    free, limit = free_space(directory)
    if limit is not None and need > limit:
        room = f"the file size limit (ulimit -f) is {_mb(limit)}"
    else:
        room = f"{_mb(free)} free on its file system"
    return f"{what} needs about {_mb(need)}; {room}"


class _Sink(io.RawIOBase):
    """A file HDF5 writes through (h5py's file-object driver) that never fails a write.

    HDF5 cannot close a file whose writes failed (it crashed with a segfault when a
    disk filled up while a run file was built), so the first failing write is kept
    in ``error`` and every later write is dropped; the file is then removed by the
    caller (:func:`_build_file` raises ``error``). ``wanted`` is the size the file
    would have had.
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o666)
        self.pos = 0
        self.wanted = 0
        self.error: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        if whence == os.SEEK_SET:
            self.pos = offset
        elif whence == os.SEEK_CUR:
            self.pos += offset
        else:
            self.pos = max(os.fstat(self.fd).st_size, self.wanted) + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def readinto(self, buffer: Any) -> int:
        data = os.pread(self.fd, len(buffer), self.pos)
        n = len(data)
        buffer[:n] = data
        self.pos += n
        return n

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        n = len(view)
        if self.error is None:
            try:
                done = 0
                while done < n:
                    done += os.pwrite(self.fd, view[done:], self.pos + done)
            except OSError as exc:
                self.error = exc
        self.pos += n
        self.wanted = max(self.wanted, self.pos)
        return n

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        if self.error is None:
            try:
                os.ftruncate(self.fd, size)
            except OSError as exc:
                self.error = exc
        self.wanted = size
        return size

    def flush(self) -> None:
        pass

    def sync(self) -> None:
        if self.error is None:
            try:
                os.fsync(self.fd)
            except OSError as exc:
                self.error = exc

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        super().close()


# --------------------------------------------------------------------------- specs


@dataclass
class _Column:
    """Storage description of one column (or state key) dataset."""

    name: str
    dtype: np.dtype  # storage dtype (CODE_DTYPE for strings)
    trailing: tuple[int, ...] = ()
    is_str: bool = False
    names: list[str] = field(default_factory=list)
    capacity: int = 0  # slots in the 'names' attribute
    itemsize: int = 0  # bytes per name in the 'names' attribute
    units: str | None = None

    def code_of(self) -> dict[str, int]:
        return {s: i for i, s in enumerate(self.names)}

    @property
    def row_bytes(self) -> int:
        return int(self.dtype.itemsize * math.prod(self.trailing))

    def to_json(self) -> dict:
        return {
            "dtype": self.dtype.str,
            "trailing": list(self.trailing),
            "is_str": self.is_str,
            "names": list(self.names),
            "capacity": self.capacity,
            "itemsize": self.itemsize,
            "units": self.units,
        }

    @classmethod
    def from_json(cls, name: str, d: dict) -> _Column:
        return cls(
            name,
            np.dtype(d["dtype"]),
            tuple(d["trailing"]),
            bool(d["is_str"]),
            list(d["names"]),
            int(d["capacity"]),
            int(d["itemsize"]),
            d.get("units"),
        )


@dataclass
class _Segment:
    """A ragged table: columns sharing one row count per record, and its index."""

    key: str  # "contacts", "bodies", "walls" or "state/<name>"
    columns: dict[str, _Column]
    chunk_rows: int
    next_row: int = 0

    @property
    def group(self) -> str:
        return "state" if self.key.startswith("state/") else self.key

    @property
    def index_path(self) -> str:
        return f"index/{self.key}"

    def column_path(self, col: str) -> str:
        return f"{self.group}/{col}"

    def padded(self, n: int) -> int:
        return -(-n // self.chunk_rows) * self.chunk_rows if n > 0 else 0

    def to_json(self) -> dict:
        return {
            "chunk_rows": self.chunk_rows,
            "columns": {n: c.to_json() for n, c in self.columns.items()},
        }

    @classmethod
    def from_json(cls, key: str, d: dict) -> _Segment:
        cols = {n: _Column.from_json(n, c) for n, c in d["columns"].items()}
        return cls(key, cols, int(d["chunk_rows"]))


# --------------------------------------------------------------------------- helpers


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"meta value of type {type(obj).__name__} is not JSON-able")


def _finite_json(obj: Any) -> Any:
    """obj with every non-finite float as None: strict JSON has no NaN (meta is JSON)."""
    if isinstance(obj, (float, np.floating)) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return [_finite_json(v) for v in obj.tolist()]
    return obj


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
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


def _journal_path(path: Path) -> Path:
    return path.with_name(path.name + JOURNAL_SUFFIX)


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _remove_stale_tmps(path: Path) -> None:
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


def clear_stale_lock(path: str | os.PathLike) -> bool:
    """Remove the hidden writer's lock beside path if no live process holds it.

    A writer killed after its last record (while closing) leaves its lock file; a
    resume of the complete run never opens a writer, so it clears it here. Returns
    whether a lock file was removed (False too when a live writer holds it).
    """
    path = Path(path)
    lock = path.with_name(f".{path.name}.lock")
    if fcntl is None:  # no writer can have run here (_lock)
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


def _is_string_array(a: np.ndarray) -> bool:
    return a.dtype.kind in "USO"


def _as_str_list(a: np.ndarray) -> list[str]:
    out = []
    for v in a.ravel().tolist():
        if isinstance(v, bytes):
            v = v.decode("utf-8")
        if not isinstance(v, str):
            raise TypeError(f"string column holds a {type(v).__name__} ({v!r})")
        out.append(v)
    return out


def _names_dtype(itemsize: int) -> np.dtype:
    return h5py.string_dtype("utf-8", itemsize)


def _names_array(col: _Column) -> np.ndarray:
    arr = np.zeros(col.capacity, dtype=_names_dtype(col.itemsize))
    for i, s in enumerate(col.names):
        arr[i] = s.encode("utf-8")
    return arr


def _decode_names(raw: np.ndarray) -> list[str]:
    names = [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in raw.tolist()]
    while names and names[-1] == "":
        names.pop()
    return names


def _fill_value(dtype: np.dtype, is_str: bool) -> Any:
    if is_str:
        return CODE_FILL
    if dtype.kind == "f":
        return np.nan
    if dtype.kind == "b":
        return False
    return 0


def _chunk_rows(n0: int, floor: int, row_bytes: int) -> int:
    cap = max(1, min(MAX_CHUNK_ROWS, MAX_CHUNK_BYTES // max(1, row_bytes)))
    n = max(n0, floor, 1)
    k = -(-n // cap)
    return -(-n // k)


def _new_column(name: str, a: np.ndarray, units: str | None, what: str) -> _Column:
    if _is_string_array(a):
        if a.ndim != 1:
            raise ValueError(f"{what}: a string column must be 1-D, got shape {a.shape}")
        names = list(dict.fromkeys(_as_str_list(a)))
        col = _Column(name, CODE_DTYPE, (), True, names, units=units)
        col.capacity = max(NAMES_CAPACITY, 2 * len(names))
        col.itemsize = max([NAMES_ITEMSIZE] + [2 * len(s.encode()) for s in names])
        return col
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{what}: unsupported dtype {a.dtype} (numeric, bool or str only)")
    return _Column(name, np.dtype(a.dtype), tuple(a.shape[1:]), False, units=units)


def _infer_step_column(name: str, v: Any, units: str | None) -> _Column:
    if isinstance(v, str):
        return _new_column(name, np.asarray([v]), units, f"step[{name!r}]")
    if isinstance(v, (bool, np.bool_)):
        dt = np.dtype(bool)
    elif isinstance(v, int):
        dt = np.dtype(np.int64)
    elif isinstance(v, float):
        dt = np.dtype(np.float64)
    elif isinstance(v, np.generic) and v.dtype.kind in "biuf":
        dt = v.dtype
    else:
        raise TypeError(f"step[{name!r}] = {v!r}: not an int, float or str")
    return _Column(name, np.dtype(dt), (), False, units=units)


def _encode_chunk(block: np.ndarray) -> bytes:
    """One whole chunk through HDF5's shuffle then deflate filters (as the file declares)."""
    raw = np.ascontiguousarray(block).tobytes()
    size = block.dtype.itemsize
    if size > 1:
        raw = np.frombuffer(raw, dtype=np.uint8).reshape(-1, size).T.tobytes()
    return zlib.compress(raw, COMPRESSION["compression_opts"])


def _written_at(fd: int, size_before: int, raw: bytes) -> int:
    """File address of a chunk just written by H5Dwrite_chunk, or -1 if not found.

    HDF5 writes a direct chunk at once; when it goes to fresh space at the end of
    the file, that write is what extends the file, so the chunk ends at the new
    end of file. The bytes are checked: an address found here always holds
    exactly this chunk (HDF5's own lookup, H5Dget_chunk_info_by_coord, scans the
    chunk index linearly and would make appends slower as the file grows).
    """
    size = os.fstat(fd).st_size
    addr = size - len(raw)
    if size > size_before and addr >= 0 and os.pread(fd, len(raw), addr) == raw:
        return addr
    return -1


def _decode_chunk(raw: bytes, mask: int, col: _Column, chunk_rows: int) -> np.ndarray:
    """A raw chunk as written by HDF5 (shuffle, then deflate) -> (chunk_rows, *trailing)."""
    if not mask & 0b10:
        raw = zlib.decompress(raw)
    size = col.dtype.itemsize
    if not mask & 0b01 and size > 1:
        b = np.frombuffer(raw, dtype=np.uint8)
        raw = b.reshape(size, b.size // size).T.tobytes()
    return np.frombuffer(raw, dtype=col.dtype).reshape((chunk_rows, *col.trailing))


# --------------------------------------------------------------------------- journal


def _frame(payload: dict) -> bytes:
    data = json.dumps(payload, separators=(",", ":")).encode("utf-8")
    return _FRAME.pack(b"J", len(data), zlib.crc32(data)) + data


def _read_journal(path: Path) -> tuple[dict | None, list[dict]]:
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


def _journal_header(
    generation: str, segs: dict[str, _Segment], steps: dict[str, _Column], base_size: int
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


def _entries_from_clean(
    f: h5py.File, segs: dict[str, _Segment], steps: dict[str, _Column], n: int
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


# --------------------------------------------------------------------------- opening


def _open_read(path: Path) -> tuple[h5py.File | None, bool]:
    """Open a cleanly closed file read-only: (file, True); (None, False) for one left open.

    Raises RunFileError for what is no HDF5 file or cannot be opened.
    """
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    if path.is_dir():
        raise RunFileError(f"{path}: is a directory, not a run file")
    try:
        is_h5 = h5py.is_hdf5(path)
    except OSError as exc:
        raise RunFileError(f"{path}: unreadable ({exc})") from exc
    if not is_h5:
        raise RunFileError(f"{path}: not an HDF5 file, so not a cdsim run file")
    # Readers take no file lock: one held by a reader makes a writer that (re)opens the
    # file for SWMR writing - a resume, or a relayout - fail with "unable to lock file".
    try:
        return h5py.File(path, "r", locking=False), True
    except OSError as exc:
        msg = str(exc)
        # A writer that did not close the file (alive, killed, or failed on a full disk)
        # leaves it flagged "open", and its end may lie short of the space HDF5 had
        # reserved ("truncated"): the journal then says what is complete.
        left_open = "already open" in msg
        if not left_open and not ("truncated" in msg and _journal_path(path).exists()):
            raise RunFileError(f"{path}: truncated or unreadable HDF5 file ({msg})") from exc
    return None, False


def _open_left_open(path: Path) -> tuple[h5py.File, dict, list[dict]]:
    """A file its writer left open (alive or killed): (SWMR file, journal header, entries).

    Checked before HDF5 reads anything but the superblock: a file left open is only
    read through its journal, so without a usable journal, or cut shorter than the
    file the session began with, it is refused at once as damaged (HDF5's SWMR
    reader would retry a torn or missing object for minutes).
    """
    journal = _journal_path(path)
    header, entries = _read_journal(journal)
    if header is None:
        if journal.exists():
            n = journal.stat().st_size
            what = f"its journal {journal.name} is torn ({n} bytes, no valid header)"
        else:
            what = f"its journal {journal.name} is missing"
        raise RunFileError(
            f"{path}: damaged run file: it was not closed by its writer (killed, or still "
            f"writing) and {what}, so its records cannot be located (a cdsim writer always "
            "keeps a journal beside an open file)"
        )
    size = path.stat().st_size
    base = header.get("base_size")
    if isinstance(base, int) and size < base:
        raise RunFileError(
            f"{path}: damaged run file: truncated to {size} bytes, shorter than the "
            f"{base} bytes its writer started from (a partial copy?)"
        )
    for e in entries:
        end = max(
            (addr + length for chunks in e["chunks"].values() for _, addr, length, _ in chunks),
            default=0,
        )
        if end > size:
            raise RunFileError(
                f"{path}: damaged run file: truncated to {size} bytes, but its journal puts "
                f"record {e['k']} of {len(entries)} up to byte {end} (a partial copy?)"
            )
    # SWMR read-only mode ignores the "open" flag and the reserved end. Only objects that
    # are never modified after the file was built are read this way (see _JournalSource).
    try:
        return h5py.File(path, "r", swmr=True, locking=False), header, entries
    except OSError as exc:
        raise RunFileError(f"{path}: truncated or unreadable HDF5 file ({exc})") from exc


def _open_swmr_write(path: Path) -> h5py.File:
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_V110, h5py.h5f.LIBVER_V110)
    fapl.set_cache(0, 4099, CHUNK_CACHE_BYTES, 1.0)
    fapl.set_fclose_degree(h5py.h5f.CLOSE_STRONG)
    flags = h5py.h5f.ACC_RDWR | h5py.h5f.ACC_SWMR_WRITE
    try:
        fid = h5py.h5f.open(os.fsencode(path), flags, fapl=fapl)
    except OSError as exc:
        raise RunFileError(
            f"{path}: cannot open the run file for appending ({exc}); is it still open, "
            "e.g. by read_run in this process?"
        ) from exc
    return h5py.File(fid)


def _check_root(path: Path, f: h5py.File) -> None:
    fmt = _attr_value(f.attrs.get("format"))
    if fmt != FORMAT or "schema_version" not in f.attrs:
        raise RunFileError(
            f"{path}: an HDF5 file but not a cdsim run file (no format='{FORMAT}' attribute)"
        )
    version = int(f.attrs["schema_version"])
    if version > SCHEMA_VERSION:
        raise RunFileError(
            f"{path}: run file schema version {version} is newer than this cdsim supports "
            f"({SCHEMA_VERSION}); upgrade cdsim"
        )
    if version < 1:
        raise RunFileError(f"{path}: invalid schema version {version}")


def _attr_value(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray):
        if v.dtype.kind in "SO":
            return [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _read_static(f: h5py.File) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if "static" not in f:
        return out
    for name, ds in f["static"].items():
        if h5py.check_string_dtype(ds.dtype) is not None:
            out[name] = np.asarray(ds.asstr()[()], dtype=str)
        else:
            out[name] = ds[()]
    return out


def _read_config_text(f: h5py.File) -> str:
    if "config" not in f:
        return ""
    v = f["config"][()]
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def _column_from_ds(name: str, ds: h5py.Dataset) -> _Column:
    units = ds.attrs.get("units")
    units = _attr_value(units) if units is not None else None
    if "names" in ds.attrs:
        raw = ds.attrs["names"]
        return _Column(
            name,
            CODE_DTYPE,
            (),
            True,
            _decode_names(np.asarray(raw)),
            capacity=int(raw.shape[0]),
            itemsize=int(raw.dtype.itemsize),
            units=units,
        )
    return _Column(name, np.dtype(ds.dtype), tuple(ds.shape[1:]), False, units=units)


def _segments_from_file(f: h5py.File) -> dict[str, _Segment]:
    segs: dict[str, _Segment] = {}
    if "index" not in f:
        return segs
    keys = [t for t in TABLES if t in f["index"]]
    if "state" in f["index"]:
        keys += [f"state/{k}" for k in f["index/state"]]
    for key in keys:
        group = "state" if key.startswith("state/") else key
        names = [key.split("/", 1)[1]] if key.startswith("state/") else list(f[group])
        cols = {n: _column_from_ds(n, f[f"{group}/{n}"]) for n in names}
        segs[key] = _Segment(key, cols, int(f[f"{group}/{names[0]}"].chunks[0]))
    return segs


def _steps_from_file(f: h5py.File) -> dict[str, _Column]:
    if "steps" not in f:
        return {}
    return {n: _column_from_ds(n, ds) for n, ds in f["steps"].items()}


def _next_row(seg: _Segment, index: np.ndarray) -> int:
    if len(index) == 0:
        return 0
    first, count = (int(v) for v in index[-1])
    return first + seg.padded(max(count, 0))


# --------------------------------------------------------------------------- sources


class _Source:
    """Complete records of an existing run file, as needed to read or rebuild it."""

    path: Path
    f: h5py.File  # root attributes, /config, /static are read from it
    segs: dict[str, _Segment]
    steps: dict[str, _Column]
    n: int
    step_values: dict[str, np.ndarray]  # stored values (codes for strings), length n
    index: dict[str, np.ndarray]  # segment key -> (n, 2) [first, count]

    def rows(self, seg: _Segment, name: str, first: int, count: int) -> np.ndarray:
        raise NotImplementedError

    def raw_chunks(self, seg: _Segment, name: str, end: int):  # -> iterator of (row, mask, bytes)
        raise NotImplementedError

    def close(self) -> None:
        self.f.close()


class _H5Source(_Source):
    """A cleanly closed file (or, without a journal, whatever SWMR reading shows)."""

    def __init__(self, path: Path, f: h5py.File) -> None:
        self.path, self.f = path, f
        self._ds: dict[str, h5py.Dataset] = {}
        self.segs = _segments_from_file(f)
        self.steps = _steps_from_file(f)
        n = 0
        if "committed" in f:
            c = f["committed"][()]
            bad = np.nonzero(c != np.arange(c.shape[0]))[0]
            n = int(bad[0]) if bad.size else int(c.shape[0])
        lengths = [f[f"steps/{s}"].shape[0] for s in self.steps]
        lengths += [f[seg.index_path].shape[0] for seg in self.segs.values()]
        if lengths and min(lengths) < n:
            raise RunFileError(f"{path}: inconsistent run file (committed records without data)")
        self.n = n
        self.step_values = {s: f[f"steps/{s}"][:n] for s in self.steps}
        self.index = {
            k: f[s.index_path][:n] if n else np.zeros((0, 2), np.int64)
            for k, s in self.segs.items()
        }
        for key, seg in self.segs.items():
            seg.next_row = _next_row(seg, self.index[key])
            for name in seg.columns:
                if f[seg.column_path(name)].shape[0] < seg.next_row:
                    raise RunFileError(f"{path}: truncated run file ({key}/{name} is short)")

    def exact(self) -> bool:
        """True if the file holds nothing beyond its complete records."""
        f = self.f
        ok = all(f[f"steps/{s}"].shape[0] == self.n for s in self.steps)
        ok = ok and ("committed" not in f or f["committed"].shape[0] == self.n)
        for seg in self.segs.values():
            ok = ok and f[seg.index_path].shape[0] == self.n
            ok = ok and all(f[seg.column_path(c)].shape[0] == seg.next_row for c in seg.columns)
        return ok

    def rows(self, seg: _Segment, name: str, first: int, count: int) -> np.ndarray:
        path = seg.column_path(name)
        ds = self._ds.get(path)
        if ds is None:
            ds = self._ds[path] = self.f[path]
        return ds[first : first + count]

    def raw_chunks(self, seg: _Segment, name: str, end: int):
        dsid = self.f[seg.column_path(name)].id
        zeros = (0,) * len(seg.columns[name].trailing)
        for row in range(0, end, seg.chunk_rows):
            try:
                mask, raw = dsid.read_direct_chunk((row, *zeros))
            except (OSError, KeyError, ValueError):
                continue  # never written: all fill value
            yield row, mask, raw


class _JournalSource(_Source):
    """A file left open by its writer (live or killed): read through its journal."""

    def __init__(self, path: Path, f: h5py.File, header: dict, entries: list[dict]) -> None:
        self.path, self.f = path, f
        generation = _attr_value(f.attrs.get("generation"))
        if header.get("generation") != generation:
            raise RunFileError(
                f"{path}: its journal belongs to another file (generation "
                f"{header.get('generation')} != {generation})"
            )
        if int(header.get("version", 0)) > JOURNAL_VERSION:
            raise RunFileError(f"{path}: journal version {header.get('version')} is too new")
        self.segs = {k: _Segment.from_json(k, d) for k, d in header["segments"].items()}
        self.steps = {n: _Column.from_json(n, d) for n, d in header["steps"].items()}
        self.n = len(entries)
        cols = {
            seg.column_path(c): col for seg in self.segs.values() for c, col in seg.columns.items()
        }
        cols.update({f"steps/{n}": c for n, c in self.steps.items()})
        self.maps: dict[str, dict[int, list[int]]] = {p: {} for p in cols}
        for e in entries:
            for p, new in e.get("names", {}).items():
                cols[p].names.extend(new)
            for p, chunks in e["chunks"].items():
                m = self.maps[p]
                for row, addr, size, mask in chunks:
                    m[row] = [addr, size, mask]
        self.step_values = {
            n: np.array([e["step"][n] for e in entries], dtype=c.dtype)
            for n, c in self.steps.items()
        }
        self.index = {
            k: np.array([e["rows"][k] for e in entries], dtype=np.int64).reshape(-1, 2)
            for k in self.segs
        }
        for key, seg in self.segs.items():
            seg.next_row = _next_row(seg, self.index[key])
        self._fd = os.open(path, os.O_RDONLY)

    def _chunk(self, path: str, row: int) -> tuple[int, bytes]:
        addr, size, mask = self.maps[path][row]
        raw = os.pread(self._fd, size, addr)
        if len(raw) != size:
            raise RunFileError(f"{self.path}: truncated run file (chunk of {path} at {addr})")
        return mask, raw

    def rows(self, seg: _Segment, name: str, first: int, count: int) -> np.ndarray:
        col = seg.columns[name]
        path = seg.column_path(name)
        parts = []
        for row in range(first, first + count, seg.chunk_rows):
            mask, raw = self._chunk(path, row)
            try:
                parts.append(_decode_chunk(raw, mask, col, seg.chunk_rows))
            except (zlib.error, ValueError) as exc:
                raise RunFileError(f"{self.path}: corrupt chunk of {path} ({exc})") from exc
        if not parts:
            return np.zeros((0, *col.trailing), dtype=col.dtype)
        return np.concatenate(parts)[:count]

    def raw_chunks(self, seg: _Segment, name: str, end: int):
        path = seg.column_path(name)
        for row in sorted(r for r in self.maps[path] if r < end):
            mask, raw = self._chunk(path, row)
            yield row, mask, raw

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        self.f.close()


def _open_source(path: Path) -> _Source:
    f, clean = _open_read(path)
    header: dict = {}
    entries: list[dict] = []
    if f is None:
        try:
            f, header, entries = _open_left_open(path)
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise RunFileError(f"{path}: truncated or unreadable run file ({exc})") from exc
    try:
        _check_root(path, f)
        if not clean:
            return _JournalSource(path, f, header, entries)
        return _H5Source(path, f)
    except RunFileError:
        f.close()
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        f.close()
        raise RunFileError(f"{path}: truncated or unreadable run file ({exc})") from exc


# --------------------------------------------------------------------------- file building


def _write_root(f: h5py.File, *, config_text: str, config_hash: str, meta: dict) -> None:
    f.attrs["format"] = FORMAT
    f.attrs["schema_version"] = SCHEMA_VERSION
    f.attrs["cdsim_version"] = str(meta.get("cdsim_version", __version__))
    f.attrs["config_hash"] = str(config_hash)
    f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    if meta.get("name") is not None:
        f.attrs["name"] = str(meta["name"])
    f.attrs["meta"] = json.dumps(
        _finite_json(meta), default=_jsonable, sort_keys=True, allow_nan=False
    )
    if isinstance(meta.get("units"), dict):
        f.attrs["units"] = json.dumps(meta["units"], default=_jsonable, sort_keys=True)
    f.attrs["layout"] = LAYOUT_TEXT
    ds = f.create_dataset("config", data=config_text, dtype=h5py.string_dtype("utf-8"))
    ds.attrs["format"] = "yaml"


def _write_static(f: h5py.File, static: dict[str, Any]) -> None:
    g = f.create_group("static", track_order=True)
    for name, value in static.items():
        a = np.asarray(value)
        if _is_string_array(a):
            data = np.array(_as_str_list(a), dtype=object).reshape(a.shape)
            g.create_dataset(name, data=data, dtype=h5py.string_dtype("utf-8"))
        elif a.dtype.kind in "biuf":
            g.create_dataset(name, data=a, **(COMPRESSION if a.size >= 1024 else {}))
        else:
            raise TypeError(f"static[{name!r}]: unsupported dtype {a.dtype}")


def _set_column_attrs(ds: h5py.Dataset, col: _Column) -> None:
    if col.is_str:
        ds.attrs.create("names", _names_array(col), dtype=_names_dtype(col.itemsize))
    if col.units is not None:
        ds.attrs["units"] = col.units


def _create_record_ds(f: h5py.File, path: str, dtype: np.dtype, trailing=(), fill=0) -> Any:
    return f.create_dataset(
        path,
        shape=(0, *trailing),
        maxshape=(None, *trailing),
        chunks=(RECORD_CHUNK, *trailing),
        dtype=dtype,
        fillvalue=fill,
    )


def _build_file(
    tmp: Path,
    *,
    src: _Source | None,
    root_kw: dict | None,
    static: dict | None,
    segs: dict[str, _Segment],
    steps: dict[str, _Column],
) -> None:
    """Write a complete, closed, fsynced file at tmp: root, static, the layout, src's records.

    HDF5 writes through a :class:`_Sink`: a write that fails (no room) raises its
    OSError here once the file is closed, instead of crashing HDF5; the caller
    removes tmp.
    """
    sink = _Sink(tmp)
    try:
        try:
            with h5py.File(sink, "w", libver=LIBVER, track_order=True) as f:
                _fill_file(f, src=src, root_kw=root_kw, static=static, segs=segs, steps=steps)
        except Exception:
            if sink.error is None:
                raise
        if sink.error is None:
            sink.sync()  # the rename must never expose a half-written file
        if sink.error is not None:
            err = OSError(sink.error.errno, sink.error.strerror, str(tmp))
            err.wanted = sink.wanted  # bytes the file would have had
            raise err from sink.error
    finally:
        sink.close()


def _fill_file(
    f: h5py.File,
    *,
    src: _Source | None,
    root_kw: dict | None,
    static: dict | None,
    segs: dict[str, _Segment],
    steps: dict[str, _Column],
) -> None:
    """The content of :func:`_build_file`'s file, written into the open file f."""
    n = src.n if src is not None else 0
    if src is not None:
        for k, v in src.f.attrs.items():
            f.attrs[k] = v
        ds = f.create_dataset(
            "config", data=_read_config_text(src.f), dtype=h5py.string_dtype("utf-8")
        )
        ds.attrs["format"] = "yaml"
        g = f.create_group("static", track_order=True)
        if "static" in src.f:
            for name, sds in src.f["static"].items():
                src.f.copy(sds, g, name=name)
    else:
        _write_root(f, **root_kw)
        _write_static(f, static or {})
    f.attrs["generation"] = uuid.uuid4().hex
    if not (segs or steps):
        return
    f.create_group("index", track_order=True)
    for t in TABLES:
        if t in segs:
            f.create_group(t, track_order=True)
    if any(k.startswith("state/") for k in segs):
        f.create_group("state", track_order=True)
        f.create_group("index/state", track_order=True)
    f.create_group("steps", track_order=True)
    for name, col in steps.items():
        ds = _create_record_ds(
            f, f"steps/{name}", col.dtype, (), _fill_value(col.dtype, col.is_str)
        )
        _set_column_attrs(ds, col)
        if n:
            ds.resize((n,))
            ds[:] = src.step_values[name]
    for key, seg in segs.items():
        idx = _create_record_ds(f, seg.index_path, np.dtype(np.int64), (2,), -1)
        idx.attrs["columns"] = ["first_row", "row_count"]
        old = src.index.get(key) if src is not None else None
        if n:
            idx.resize((n, 2))
            idx[:] = old if old is not None else np.array([0, -1], dtype=np.int64)
        seg.next_row = _next_row(seg, old) if old is not None else 0
        old_seg = src.segs.get(key) if src is not None else None
        for name, col in seg.columns.items():
            ds = f.create_dataset(
                seg.column_path(name),
                shape=(seg.next_row, *col.trailing),
                maxshape=(None, *col.trailing),
                chunks=(seg.chunk_rows, *col.trailing),
                dtype=col.dtype,
                fillvalue=_fill_value(col.dtype, col.is_str),
                **COMPRESSION,
            )
            _set_column_attrs(ds, col)
            plist = ds.id.get_create_plist()
            pipeline = [plist.get_filter(i)[0] for i in range(plist.get_nfilters())]
            if pipeline != [FILTER_SHUFFLE, FILTER_DEFLATE]:  # what _encode_chunk writes
                raise RuntimeError(f"unexpected HDF5 filter pipeline {pipeline}")
            if old_seg is not None and seg.next_row:
                zeros = (0,) * len(col.trailing)
                for row, mask, raw in src.raw_chunks(old_seg, name, seg.next_row):
                    ds.id.write_direct_chunk((row, *zeros), raw, mask)
    c = _create_record_ds(f, "committed", np.dtype(np.int64), (), -1)
    if n:
        c.resize((n,))
        c[:] = np.arange(n, dtype=np.int64)


# --------------------------------------------------------------------------- writer


class RunWriter:
    """Appends records to a run file; see the module docstring for the guarantees.

    Use :meth:`create` or :meth:`resume`, then :meth:`append` once per record and
    :meth:`close` (or a ``with`` block).
    """

    def __init__(self, path: Path, *, fsync: bool = False) -> None:
        self.path = Path(path)
        self._journal = _journal_path(self.path)
        self._fsync = fsync
        self._f: h5py.File | None = None
        self._jfd: int | None = None
        self._segs: dict[str, _Segment] = {}
        self._steps: dict[str, _Column] = {}
        self._n = 0
        self._units: dict[str, str] = {}
        self._n_bodies = 0
        self._closed = False
        self._broken: str | None = None
        self._ds: dict[str, h5py.Dataset] = {}

    def _datasets(self, path: str) -> h5py.Dataset:
        ds = self._ds.get(path)
        if ds is None:
            assert self._f is not None
            ds = self._ds[path] = self._f[path]
        return ds

    # -- construction ---------------------------------------------------------------

    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        config_text: str,
        config_hash: str,
        meta: dict,
        static: dict[str, np.ndarray],
        force: bool = False,
        fsync: bool = False,
    ) -> RunWriter:
        """Create a new run file with no record yet (an existing one only if ``force``).

        ``fsync=True`` also makes each append durable against a power loss (slower).
        Raises :class:`DiskFullError` when there is no room for it; then nothing is
        left behind (no temporary, no lock, no directory it created).
        """
        path = Path(path)
        if path.is_dir():
            raise RunFileError(f"{path}: is a directory")
        if path.exists() and not force:
            raise RunFileError(f"{path}: run file exists (use --force to overwrite it)")
        made = [d for d in (path.parent, *path.parent.parents) if not d.exists()]
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            if is_space_error(exc):
                raise DiskFullError(f"{path.parent}: cannot create it: {exc.strerror}") from exc
            raise
        w = cls(path, fsync=fsync)
        tmp = _tmp_path(path)
        root_kw = {"config_text": config_text, "config_hash": config_hash, "meta": dict(meta)}
        try:
            w._lock()  # refuse to clobber a run that is being written
            _remove_stale_tmps(path)
            try:
                _build_file(tmp, src=None, root_kw=root_kw, static=static, segs={}, steps={})
            except OSError as exc:
                if not is_space_error(exc):
                    raise
                need = int(getattr(exc, "wanted", 0))
                raise DiskFullError(
                    f"{path}: cannot create the run file: {exc.strerror} (errno {exc.errno}), "
                    "the disk is full or a file size limit is reached: "
                    + _space_message("the run file without records", need, path.parent)
                    + ", and its records need more; nothing was written"
                ) from exc
            os.replace(tmp, path)
            w._journal.unlink(missing_ok=True)  # a stale one, of the file just replaced
            _fsync_dir(path.parent)
        except BaseException:
            w._unlock()
            tmp.unlink(missing_ok=True)
            for d in made:  # the directories this call made, innermost first, if still empty
                try:
                    d.rmdir()
                except OSError:
                    break
            raise
        finally:
            tmp.unlink(missing_ok=True)
        w._init_meta(meta, static)
        return w

    @classmethod
    def resume(
        cls, path: str | os.PathLike, *, config_hash: str, fsync: bool = False
    ) -> tuple[RunWriter, int]:
        """Reopen an existing (possibly killed) run file; returns (writer, n complete records).

        Refuses a file written with another config hash. Anything after the last
        complete record is dropped; the next append writes record n. A file its
        writer did not close is rebuilt beside itself (see the module docstring),
        which needs :func:`resume_space_needed` bytes: with less room (free space,
        or the file size limit) :class:`DiskFullError` says so before anything is
        written, and the file is left as it was.
        """
        path = Path(path)
        w = cls(path, fsync=fsync)
        w._lock()
        try:
            _remove_stale_tmps(path)
            src = _open_source(path)
            try:
                stored = _attr_value(src.f.attrs.get("config_hash"))
                if stored != config_hash:
                    raise RunFileError(
                        f"{path}: config mismatch on resume: the run file was written with "
                        f"config hash {stored}, this config has {config_hash} (use --force "
                        "to start over)"
                    )
                meta = json.loads(_attr_value(src.f.attrs.get("meta", "{}")))
                w._init_meta(meta, _read_static(src.f))
                w._segs, w._steps, w._n = src.segs, src.steps, src.n
                reuse = isinstance(src, _H5Source) and src.f.mode == "r" and src.exact()
                reuse = reuse and not src.f.swmr_mode
                if not reuse:
                    need = resume_space_needed(path)
                    free, limit = free_space(path.parent)
                    if need > free or (limit is not None and need > limit):
                        raise DiskFullError(
                            f"{path}: resuming copies its {src.n} complete records into a "
                            "fresh file beside it: "
                            + _space_message("the copy", need, path.parent)
                            + ": free some space (or raise the limit), then resume again; "
                            "the file is unchanged"
                        )
                    tmp = _tmp_path(path)
                    try:
                        _build_file(
                            tmp,
                            src=src,
                            root_kw=None,
                            static=None,
                            segs=w._segs,
                            steps=w._steps,
                        )
                        src.close()
                        os.replace(tmp, path)
                        _fsync_dir(path.parent)
                    finally:
                        tmp.unlink(missing_ok=True)
            finally:
                src.close()
            if w._steps:
                w._start_session()
            else:
                w._journal.unlink(missing_ok=True)
        except OSError as exc:
            w._unlock()
            if is_space_error(exc):  # the file is as it was (a failed copy is removed)
                raise DiskFullError(
                    f"{path}: resuming failed for lack of room: {exc.strerror} (errno "
                    f"{exc.errno}); the file keeps its complete records; "
                    + _space_message("a resume", resume_space_needed(path), path.parent)
                ) from exc
            raise RunFileError(f"{path}: truncated or unreadable run file ({exc})") from exc
        except (KeyError, ValueError) as exc:
            w._unlock()
            raise RunFileError(f"{path}: truncated or unreadable run file ({exc})") from exc
        except BaseException:
            w._unlock()
            raise
        return w, w._n

    def _init_meta(self, meta: dict, static: dict) -> None:
        units = meta.get("units")
        self._units = {str(k): str(v) for k, v in units.items()} if isinstance(units, dict) else {}
        for name in ("body_mass", "body_shape", "body_diameter", "body_radius"):
            if name in static:
                self._n_bodies = len(np.atleast_1d(np.asarray(static[name])))
                break

    def _unit(self, table: str, col: str) -> str | None:
        return self._units.get(f"{table}/{col}", self._units.get(col))

    # -- journal and session ----------------------------------------------------------

    def _lock_path(self) -> Path:
        return self.path.with_name(f".{self.path.name}.lock")

    def _lock(self) -> None:
        """Take the writer's exclusive lock (a hidden lock file beside the run file)."""
        lock = self._lock_path()
        if fcntl is None:
            raise RunFileError(
                f"{self.path}: writing a run file needs POSIX file locks (fcntl), which this "
                "platform lacks (reading, analysis, figures and export work)"
            )
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)  # the umask applies
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                raise RunFileError(f"{self.path}: being written by another process") from exc
            try:
                same = os.stat(lock).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:  # not unlinked by a writer that was just releasing it
                self._lock_fd: int | None = fd
                return
            os.close(fd)

    def abandon(self) -> None:
        """After a failed write: let go of the file without closing it, as a kill would.

        HDF5 is not asked to close the file (after a failed write it may crash or
        write more, see cdsim.run.RunWriteError); only the journal descriptor is
        closed and the lock released (its file removed), so the run file and its
        journal are left as a SIGKILL leaves them, resumable. The process must then
        exit without closing HDF5 files (``os._exit``).
        """
        self._closed = True
        if self._jfd is not None:
            try:
                os.close(self._jfd)
            except OSError:
                pass
            self._jfd = None
        self._unlock()

    def _unlock(self) -> None:
        fd = getattr(self, "_lock_fd", None)
        if fd is not None:
            self._lock_path().unlink(missing_ok=True)  # still holding it: no race
            os.close(fd)
            self._lock_fd = None

    def _start_session(self) -> None:
        """The file at self.path is clean and complete: journal it, then open it for SWMR."""
        with h5py.File(self.path, "r") as f:
            generation = _attr_value(f.attrs["generation"])
            entries = _entries_from_clean(f, self._segs, self._steps, self._n)
        header = _journal_header(generation, self._segs, self._steps, os.stat(self.path).st_size)
        tmp = _tmp_path(self._journal)
        try:
            with open(tmp, "wb") as fh:
                fh.write(_frame(header))
                for e in entries:
                    fh.write(_frame(e))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self._journal)
            _fsync_dir(self.path.parent)
        finally:
            tmp.unlink(missing_ok=True)
        self._jfd = os.open(self._journal, os.O_WRONLY | os.O_APPEND)
        self._f = _open_swmr_write(self.path)

    def _end_session(self) -> None:
        self._ds.clear()
        if self._f is not None:
            try:
                self._f.flush()
            finally:
                self._f.close()
                self._f = None
        if self._jfd is not None:
            os.close(self._jfd)
            self._jfd = None

    def __len__(self) -> int:
        return self._n

    # -- appending ------------------------------------------------------------------

    def append(
        self,
        step: dict[str, Any],
        contacts: dict[str, np.ndarray] | None,
        bodies: dict[str, np.ndarray] | None,
        walls: dict[str, np.ndarray] | None,
        state: dict[str, np.ndarray] | None,
    ) -> int:
        """Append one record and return its index; once it returns, it survives a SIGKILL.

        A table (or state) given as None or {} is recorded as absent for this record.
        The step keys, and the columns of each table, are fixed by their first record.
        """
        if self._closed:
            raise RunFileError(f"{self.path}: the writer is closed")
        if self._broken:
            raise RunFileError(f"{self.path}: the writer failed earlier ({self._broken})")
        # 1. validate and encode everything; nothing is changed before it all passes
        step_vals = self._prepare_steps(step)
        pieces: dict[str, dict[str, np.ndarray]] = {}
        for t, table in (("contacts", contacts), ("bodies", bodies), ("walls", walls)):
            cols = self._prepare_table(t, table)
            if cols is not None:
                pieces[t] = cols
        for key, value in (state or {}).items():
            a = np.asarray(value)
            pieces[f"state/{key}"] = {str(key): a.reshape(1) if a.ndim == 0 else a}
        steps_spec = self._steps or {
            name: _infer_step_column(name, v, self._unit("steps", name))
            for name, v in step_vals.items()
        }
        new_segs = {
            key: self._new_segment(key, cols)
            for key, cols in pieces.items()
            if key not in self._segs
        }
        segs = dict(self._segs)
        segs.update(new_segs)
        segs = {k: segs[k] for k in sorted(segs, key=lambda k: k not in TABLES)}
        pending: dict[int, tuple[_Column, list[str]]] = {}
        encoded: dict[str, dict[str, np.ndarray]] = {}
        for key, cols in pieces.items():
            seg = segs[key]
            if set(cols) != set(seg.columns):
                extra = sorted(set(cols) - set(seg.columns))
                lack = sorted(set(seg.columns) - set(cols))
                raise ValueError(
                    f"{key}: columns differ from its first record's (extra {extra}, missing {lack})"
                )
            encoded[key] = {
                name: self._encode(col, cols[name], f"{key}[{name!r}]", pending)
                for name, col in seg.columns.items()
            }
        step_codes = {
            name: self._encode(col, np.asarray([step_vals[name]]), f"step[{name!r}]", pending)[0]
            for name, col in steps_spec.items()
        }
        # 2. apply: grow name tables; rebuild the file if datasets or capacities change
        try:
            return self._write(segs, new_segs, steps_spec, pending, encoded, step_codes)
        except BaseException as exc:
            self._broken = f"{type(exc).__name__}: {exc}"
            raise

    def _write(self, segs, new_segs, steps_spec, pending, encoded, step_codes) -> int:
        relayout = not self._steps or bool(new_segs)
        for col, new in pending.values():
            col.names.extend(new)
            if len(col.names) > col.capacity:
                col.capacity = 2 * len(col.names)
                relayout = True
            longest = max(len(s.encode("utf-8")) for s in new)
            if longest > col.itemsize:
                col.itemsize = 2 * longest
                relayout = True
        self._steps = steps_spec
        if relayout:
            self._relayout(segs)  # the new file and journal header hold the new names
        self._segs = segs
        assert self._f is not None and self._jfd is not None
        f = self._f
        journal_names: dict[str, list[str]] = {}
        for col, new in pending.values() if not relayout else ():
            # grown within capacity: same shape and type, rewritten in place
            path = self._column_path_of(col)
            f[path].attrs.modify("names", _names_array(col))
            journal_names[path] = new
        # rows of the tables and state, then index rows, then the steps row
        k = self._n
        index_rows: dict[str, list[int]] = {}
        ds_of = self._datasets
        fd = f.id.get_vfd_handle()
        chunks: dict[str, list] = {}
        for key, seg in self._segs.items():
            data = encoded.get(key)
            if data is None:
                index_rows[key] = [seg.next_row, -1]
                continue
            nrows = len(next(iter(data.values())))
            start = seg.next_row
            end = start + seg.padded(nrows)
            for name, col in seg.columns.items():
                path = seg.column_path(name)
                ds = ds_of(path)
                ds.resize((end, *col.trailing))
                if nrows:  # whole chunks, compressed here exactly as HDF5's filters would
                    zeros = (0,) * len(col.trailing)
                    block = np.full(
                        (end - start, *col.trailing),
                        _fill_value(col.dtype, col.is_str),
                        dtype=col.dtype,
                    )
                    block[:nrows] = data[name]
                    lst = []
                    for row in range(0, end - start, seg.chunk_rows):
                        raw = _encode_chunk(block[row : row + seg.chunk_rows])
                        before = os.fstat(fd).st_size
                        ds.id.write_direct_chunk((start + row, *zeros), raw, 0)
                        lst.append([start + row, _written_at(fd, before, raw), len(raw), 0])
                    chunks[path] = lst
            index_rows[key] = [start, nrows]
            seg.next_row = end
        for key, row in index_rows.items():
            idx = ds_of(self._segs[key].index_path)
            idx.resize((k + 1, 2))
            idx[k] = row
        for name, value in step_codes.items():
            ds = ds_of(f"steps/{name}")
            ds.resize((k + 1,))
            ds[k] = value
        f.flush()
        if self._fsync:
            os.fsync(f.id.get_vfd_handle())
        # the journal entry: the commit point
        for path, lst in chunks.items():
            for item in lst:
                if item[1] < 0:  # not found where expected: ask HDF5 (a linear search)
                    dsid = ds_of(path).id
                    coord = (item[0],) + (0,) * (len(dsid.shape) - 1)
                    item[1] = int(dsid.get_chunk_info_by_coord(coord).byte_offset)
        entry = {
            "k": k,
            "step": {n: v.item() for n, v in step_codes.items()},
            "rows": index_rows,
            "chunks": chunks,
        }
        if journal_names:
            entry["names"] = journal_names
        frame = memoryview(_frame(entry))
        pos = os.lseek(self._jfd, 0, os.SEEK_END)
        try:
            done = 0
            while done < len(frame):  # one write unless the disk is (nearly) full
                done += os.write(self._jfd, frame[done:])
        except OSError:
            try:  # a partial entry fails its CRC anyway; keep the journal clean for readers
                os.ftruncate(self._jfd, pos)
            except OSError:
                pass
            raise
        if self._fsync:
            os.fsync(self._jfd)
        self._n = k + 1
        # for plain-HDF5 readers
        c = ds_of("committed")
        c.resize((k + 1,))
        c[k] = k
        f.flush()
        return k

    def _column_path_of(self, col: _Column) -> str:
        for name, c in self._steps.items():
            if c is col:
                return f"steps/{name}"
        for seg in self._segs.values():
            for name, c in seg.columns.items():
                if c is col:
                    return seg.column_path(name)
        raise KeyError(col.name)

    def _prepare_steps(self, step: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(step, dict) or not step:
            raise ValueError("step must be a non-empty dict of scalars")
        if not self._steps:
            missing = [c for c in ("step", "time", "stage") if c not in step]
            if missing:
                raise ValueError(f"step lacks {missing} (it needs at least step, time, stage)")
        elif set(step) != set(self._steps):
            extra = sorted(set(step) - set(self._steps))
            lack = sorted(set(self._steps) - set(step))
            raise ValueError(
                f"step keys differ from the first record's (extra {extra}, missing {lack})"
            )
        out: dict[str, Any] = {}
        for name, v in step.items():
            if isinstance(v, np.ndarray) and v.ndim == 0:
                v = v[()]
            if isinstance(v, bytes):
                v = v.decode("utf-8")
            if isinstance(v, np.str_):
                v = str(v)
            if not isinstance(v, (str, bool, int, float, np.generic)):
                raise TypeError(f"step[{name!r}] = {v!r}: not a scalar (int, float, str)")
            out[str(name)] = v
        return out

    def _prepare_table(self, t: str, table: dict | None) -> dict[str, np.ndarray] | None:
        if not table:
            return None
        cols: dict[str, np.ndarray] = {}
        n = None
        for name, value in table.items():
            a = np.asarray(value)
            if a.ndim != 1:
                raise ValueError(f"{t}[{name!r}]: must be 1-D, got shape {a.shape}")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(
                    f"{t}: columns differ in length ({name!r} has {a.shape[0]} rows, "
                    f"the first column {n})"
                )
            cols[str(name)] = a
        return cols

    def _encode(
        self, col: _Column, a: np.ndarray, what: str, pending: dict[int, tuple[_Column, list[str]]]
    ) -> np.ndarray:
        """Array as stored: numeric cast (same kind only) or string codes (new names pending)."""
        if col.is_str:
            if a.size and not _is_string_array(a):
                raise TypeError(f"{what}: expected strings, got dtype {a.dtype}")
            values = _as_str_list(a)
            codes = col.code_of()
            new = [v for v in dict.fromkeys(values) if v not in codes]
            if new:
                if len(col.names) + len(new) > np.iinfo(CODE_DTYPE).max:
                    raise ValueError(f"{what}: too many distinct strings")
                pending[id(col)] = (col, new)
                codes.update({s: len(col.names) + i for i, s in enumerate(new)})
            return np.fromiter((codes[v] for v in values), dtype=CODE_DTYPE, count=len(values))
        if _is_string_array(a) and a.size:
            raise TypeError(f"{what}: strings given for a numeric column ({col.dtype})")
        if a.size and not np.can_cast(a.dtype, col.dtype, "same_kind"):
            raise TypeError(f"{what}: dtype {a.dtype} cannot be stored as {col.dtype}")
        if tuple(a.shape[1:]) != col.trailing:
            raise ValueError(f"{what}: shape {a.shape} is not (rows, *{col.trailing})")
        return a.astype(col.dtype, copy=False)

    def _new_segment(self, key: str, cols: dict[str, np.ndarray]) -> _Segment:
        table = key.split("/")[0]
        columns = {
            name: _new_column(name, a, self._unit(table, name), f"{key}[{name!r}]")
            for name, a in cols.items()
        }
        n0 = len(next(iter(cols.values())))
        row_bytes = max(c.row_bytes for c in columns.values())
        if key == "contacts":
            floor = max(MIN_CONTACT_CHUNK, 2 * self._n_bodies)
        elif key.startswith("state/"):
            floor = MIN_STATE_CHUNK
        else:
            floor = 1
        return _Segment(key, columns, _chunk_rows(n0, floor, row_bytes))

    def _relayout(self, segs: dict[str, _Segment]) -> None:
        """Rebuild the file with the layout ``segs`` (complete records only), reopen it."""
        self._end_session()  # the file is now cleanly closed
        src = _open_source(self.path)
        tmp = _tmp_path(self.path)
        try:
            _build_file(tmp, src=src, root_kw=None, static=None, segs=segs, steps=self._steps)
            src.close()
            os.replace(tmp, self.path)
            _fsync_dir(self.path.parent)
        finally:
            src.close()
            tmp.unlink(missing_ok=True)
        self._segs = segs
        self._start_session()

    # -- closing --------------------------------------------------------------------

    def close(self) -> None:
        """Close the file cleanly (every appended record is already in it)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._end_session()
            if self._fsync:
                _fsync_file(self.path)
            self._journal.unlink(missing_ok=True)  # the closed file is complete on its own
        finally:
            self._unlock()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- reader


class Run:
    """A run file opened for reading: steps table, per-record tables and state.

    A cleanly closed file is read through HDF5; a file still open by its writer
    (live or killed) through its journal (see the module docstring).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        src = _open_source(self.path)
        self._src = src
        try:
            f = src.f
            self.attrs: dict[str, Any] = {k: _attr_value(v) for k, v in f.attrs.items()}
            self.meta: dict[str, Any] = json.loads(self.attrs.get("meta", "{}"))
            self.config_text: str = _read_config_text(f)
            self.static: dict[str, np.ndarray] = _read_static(f)
            import pandas as pd

            self.steps: pd.DataFrame = pd.DataFrame(
                {n: self._decode(c, src.step_values[n]) for n, c in src.steps.items()}
            )
        except RunFileError:
            src.close()
            raise
        except (OSError, KeyError, ValueError, TypeError) as exc:
            src.close()
            raise RunFileError(f"{self.path}: truncated or unreadable run file ({exc})") from exc
        self._config: dict | None = None

    @property
    def config(self) -> dict:
        """The config: ``yaml.safe_load`` of :attr:`config_text`."""
        if self._config is None:
            self._config = yaml.safe_load(self.config_text) if self.config_text else {}
        return self._config

    @property
    def warnings(self) -> list:
        """The run's warnings (:func:`cdsim.io.summary.run_warnings`, from the steps table):
        stages ended at max_duration, unconverged steps, inertia above the quasi-static
        limit, deep penetrations."""
        from .summary import run_warnings

        return run_warnings(self)

    def __len__(self) -> int:
        return self._src.n

    @staticmethod
    def _decode(col: _Column, raw: np.ndarray) -> np.ndarray:
        if not col.is_str:
            return raw
        table = np.asarray(col.names + [""], dtype=object)  # code -1 (fill) -> ""
        return table[np.where(raw < 0, len(col.names), raw)]

    def _record(self, k: int) -> int:
        k = int(k)
        n = self._src.n
        if k < 0:
            k += n
        if not 0 <= k < n:
            raise IndexError(f"record {k} out of range (the run file has {n} records)")
        return k

    def _read_segment(self, key: str, k: int) -> dict[str, np.ndarray] | None:
        seg = self._src.segs.get(key)
        if seg is None:
            return None
        first, count = (int(v) for v in self._src.index[key][k])
        if count < 0:
            return None
        out = {}
        try:
            for name, col in seg.columns.items():
                out[name] = self._decode(col, self._src.rows(seg, name, first, count))
        except OSError as exc:
            raise RunFileError(f"{self.path}: unreadable record {k} of {key} ({exc})") from exc
        return out

    def _table(self, t: str, k: int) -> pd.DataFrame:
        import pandas as pd

        k = self._record(k)
        data = self._read_segment(t, k)
        if data is None:
            seg = self._src.segs.get(t)
            cols = seg.columns if seg else {}
            data = {n: np.zeros(0, dtype=object if c.is_str else c.dtype) for n, c in cols.items()}
        return pd.DataFrame(data)

    def contacts(self, k: int) -> pd.DataFrame:
        """Contact table of record k (one row per contact point)."""
        return self._table("contacts", k)

    def bodies(self, k: int) -> pd.DataFrame:
        """Body table of record k."""
        return self._table("bodies", k)

    def walls(self, k: int) -> pd.DataFrame:
        """Wall table of record k."""
        return self._table("walls", k)

    def state(self, k: int) -> dict[str, np.ndarray]:
        """Resume state of record k (keys not given for that record are absent)."""
        k = self._record(k)
        out: dict[str, np.ndarray] = {}
        for key in self._src.segs:
            if key.startswith("state/"):
                data = self._read_segment(key, k)
                if data is not None:
                    name = key.split("/", 1)[1]
                    a = data[name]
                    out[name] = np.asarray(a.tolist(), dtype=str) if a.dtype == object else a
        return out

    def close(self) -> None:
        """Release the file."""
        self._src.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}, records={self._src.n})"


def read_run(path: str | os.PathLike) -> Run:
    """Open a run file for reading (also one being written or left by a killed writer)."""
    return Run(path)


# columns that are NaN by design: the inertia number outside biaxial stages (cdsim.run)
NAN_BY_DESIGN = {"inertia_number"}
BODY_STATE_COLUMNS = ("x", "y", "angle", "vx", "vy", "omega")


def first_non_finite(run: Any) -> str | None:
    """Where the records of a run first hold a non-finite number, or None if nowhere.

    Looks at the steps table's float columns (but NAN_BY_DESIGN) and at the
    positions and velocities of the bodies table of every record: what a run that
    blew up (NaN or infinite positions, velocities, kinetic energy) leaves. ``run``
    is what :func:`read_run` returns, or any object with its ``steps`` (one row per
    record) and ``bodies(k)``, such as :class:`cdsim.analysis.TableRun`. The text
    names the record, its step, the column and the value.
    """
    steps = run.steps
    worst: tuple[int, str] | None = None
    for col in steps.columns:
        if col in NAN_BY_DESIGN or steps[col].dtype.kind != "f":
            continue
        bad = np.flatnonzero(~np.isfinite(steps[col].to_numpy()))
        if bad.size and (worst is None or bad[0] < worst[0]):
            worst = (int(bad[0]), f"steps.{col} = {steps[col].iloc[bad[0]]}")
    src = getattr(run, "_src", None)
    seg = src.segs.get("bodies") if isinstance(run, Run) else None
    for k in range(len(steps) if worst is None else worst[0]):
        if seg is not None:  # a run file: only these columns' chunks, no table built
            first, count = (int(v) for v in src.index["bodies"][k])
            columns = {
                c: src.rows(seg, c, first, count) if count > 0 else np.zeros(0)
                for c in BODY_STATE_COLUMNS
                if c in seg.columns
            }
        else:
            bodies = run.bodies(k)
            columns = {c: bodies[c].to_numpy() for c in BODY_STATE_COLUMNS if c in bodies}
        for col, values in columns.items():
            values = np.asarray(values, dtype=float)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                worst = (k, f"bodies.{col} = {values[bad[0]]} (body {int(bad[0])})")
                break
        if worst is not None and worst[0] == k:
            break
    if worst is None:
        return None
    k, what = worst
    step = int(steps["step"].iloc[k]) if "step" in steps else k
    return f"record {k} (step {step}) holds non-finite values: {what}"


def usable_run(run: Any) -> Any:
    """``run`` itself if it has records and every one is finite; else RunFileError.

    What analysis and figures need: a run file with no record yet (a run stopped
    during its first steps leaves one) or with non-finite records
    (:func:`first_non_finite`: a run that blew up, written before cdsim run
    stopped such runs) is refused with a one-line message naming the file.
    """
    where = getattr(run, "path", "the run")
    if len(run.steps) == 0:
        raise RunFileError(
            f"{where}: no records yet (its run stopped before the first record; "
            "continue it with cdsim run CONFIG -o FILE --resume)"
        )
    bad = first_non_finite(run)
    if bad is not None:
        raise RunFileError(f"{where}: {bad}: the simulation had blown up there")
    return run

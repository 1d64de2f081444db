"""HDF5 run file: crash-safe appends, resume, and reading (``read_run``).

A run file holds one *record* per recorded step: a row of the steps table,
the contact, body and wall tables of that step, and the state needed to
resume exactly. It is readable with plain h5py / h5ls / h5dump; cdsim is only
a convenience.

File layout (schema version 1) - this is the contract
-------------------------------------------------------

Root attributes::

    format          "cdsim-run"            (identifies a cdsim run file)
    schema_version  1                      (readers refuse a newer one)
    cdsim_version   str
    config_hash     str                    (resume refuses another hash)
    created         ISO 8601 UTC time of creation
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
number of leading entries with ``committed[k] == k``; anything after them is
the debris of an interrupted append and is ignored (and dropped by a resume).

- String columns (e.g. ``kind``, ``stage``, ``name``, ``shape``) are stored as
  int16 codes; the dataset attribute ``names`` (fixed-length UTF-8 strings) is
  the code -> name table (``names[code]``; unused trailing slots are empty).
  ``read_run`` returns strings.
- A column dataset carries a ``units`` attribute when ``meta["units"]`` has an
  entry ``"<table>/<col>"`` or ``"<col>"`` for it.
- Every record of a table starts on a chunk boundary (the rows after its last
  one, up to the next boundary, hold the fill value: NaN, 0 or code -1 and
  are not data). So a chunk is written exactly once, by one append, and is
  never rewritten; reading a record reads only that record's chunks. Table
  and state datasets are chunked (chunk rows: bodies/walls = their row count,
  contacts >= max(4096, 2 * n_bodies), state keys >= 4096; at most 65536 rows
  and 1 MiB per chunk) and compressed (gzip level 1 + shuffle, readable by
  any HDF5 tool). Per-record datasets (steps, index, committed) are small,
  chunked (1024 rows) and not compressed, so their last chunk is rewritten in
  place.
- The state of *every* record is kept (the resume uses the last complete one;
  older states are useful to restart from an earlier point).

Crash safety
------------

- :meth:`RunWriter.create` writes the root attributes, config and static data
  into a temporary file beside the target, fsyncs it and renames it over the
  target (atomic): the file exists complete with zero records or not at all.
- Datasets are created only in such a temporary file, never in the live one:
  at the first append (and whenever a table or state key appears for the
  first time, or a string column's name table outgrows its capacity), the
  complete records are copied into a fresh temporary file with the new
  layout, which is fsynced and renamed over the original.
- The live file is then opened in HDF5 SWMR-write mode (single writer,
  multiple readers, ``libver="latest"``), in which the library writes its
  metadata in an order that keeps the file consistent at every moment, and
  nothing but dataset extents, raw data and in-place attribute values change.
- An append writes the tables' rows, the state, the index rows and the steps
  row, flushes the file, then extends ``/committed`` by one entry and
  flushes again. A SIGKILL at any moment leaves the records whose commit
  entry was written intact and readable; those are exactly the records whose
  ``append`` had returned (and at most the one in progress).
- A file left behind by a killed writer is marked "open for SWMR writing":
  h5ls/h5dump refuse it until ``h5clear -s FILE``; ``read_run`` opens it
  read-only in SWMR mode. :meth:`RunWriter.resume` copies its complete
  records into a fresh temporary file (raw chunk copy, no recompression),
  fsyncs it and renames it over the original, then continues appending.
- Durability is against the process being killed (the data are in the
  operating system once ``append`` returns); against a power loss pass
  ``fsync=True`` to :meth:`RunWriter.create` / :meth:`RunWriter.resume`.
"""

from __future__ import annotations

import datetime
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pandas as pd
import yaml

from . import __version__

SCHEMA_VERSION = 1
FORMAT = "cdsim-run"
TABLES = ("contacts", "bodies", "walls")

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

LAYOUT_TEXT = (
    "cdsim run file. Record k of table T (contacts, bodies, walls, state/<key>): "
    "first, count = /index/T[k]; rows first:first+count of each /T/<col> "
    "(count -1: not given). /steps/<col>[k]: scalars of record k. Complete records: "
    "leading k with /committed[k] == k. String columns: int16 codes into the "
    "attribute 'names'. Config text: /config; never-changing arrays: /static."
)


class RunFileError(Exception):
    """A run file that cannot be used: not one, unreadable, too new, or mismatched."""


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
    dirty: bool = False  # names grew since the attribute was last written

    def code_of(self) -> dict[str, int]:
        return {s: i for i, s in enumerate(self.names)}

    @property
    def row_bytes(self) -> int:
        return int(self.dtype.itemsize * math.prod(self.trailing))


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


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _remove_stale_tmps(path: Path) -> None:
    """Remove temporaries beside path left by writers that no longer run (killed mid-rename)."""
    prefix = f".{path.name}."
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return
    for p in entries:
        name = p.name
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        pid = name[len(prefix) : -len(".tmp")]
        if not pid.isdigit():
            continue
        if int(pid) != os.getpid():
            try:
                os.kill(int(pid), 0)
                continue  # still running
            except ProcessLookupError:
                pass
            except OSError:
                continue
        p.unlink(missing_ok=True)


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
        col = _Column(name, CODE_DTYPE, (), True, units=units)
        names = sorted(set(_as_str_list(a)))
        col.names = names
        col.capacity = max(NAMES_CAPACITY, 2 * len(names))
        col.itemsize = max([NAMES_ITEMSIZE] + [2 * len(s.encode()) for s in names])
        return col
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{what}: unsupported dtype {a.dtype} (numeric, bool or str only)")
    return _Column(name, np.dtype(a.dtype), tuple(a.shape[1:]), False, units=units)


# --------------------------------------------------------------------------- opening


def _open_read(path: Path) -> tuple[h5py.File, bool]:
    """Open read-only; returns (file, cleanly_closed). Raises RunFileError."""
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
    try:
        return h5py.File(path, "r"), True
    except OSError as exc:
        msg = str(exc)
        if "truncated" in msg:
            raise RunFileError(f"{path}: truncated or unreadable HDF5 file ({msg})") from exc
        if "already open" not in msg:
            raise RunFileError(f"{path}: truncated or unreadable HDF5 file ({msg})") from exc
    # Left "open for writing": a live writer or a killed one. SWMR read-only mode
    # ignores that flag and sees a consistent state.
    try:
        return h5py.File(path, "r", swmr=True), False
    except OSError as exc:
        raise RunFileError(
            f"{path}: unreadable HDF5 file, left open for writing by a writer that was not "
            f"in SWMR mode ({exc})"
        ) from exc


def _open_swmr_write(path: Path) -> h5py.File:
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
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
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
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
        if key.startswith("state/"):
            names = [key.split("/", 1)[1]]
        else:
            names = list(f[group])
        cols = {n: _column_from_ds(n, f[f"{group}/{n}"]) for n in names}
        first = f[f"{group}/{names[0]}"]
        segs[key] = _Segment(key, cols, int(first.chunks[0]))
    return segs


def _steps_from_file(f: h5py.File) -> dict[str, _Column]:
    if "steps" not in f:
        return {}
    return {n: _column_from_ds(n, ds) for n, ds in f["steps"].items()}


def _complete_count(path: Path, f: h5py.File, segs: dict[str, _Segment], steps: dict) -> int:
    """Number of complete records (leading committed[k] == k, consistent with the rest)."""
    if "committed" not in f:
        return 0
    c = f["committed"][()]
    bad = np.nonzero(c != np.arange(c.shape[0]))[0]
    n = int(bad[0]) if bad.size else int(c.shape[0])
    lengths = [f[f"steps/{s}"].shape[0] for s in steps]
    lengths += [f[seg.index_path].shape[0] for seg in segs.values()]
    if lengths and min(lengths) < n:
        raise RunFileError(f"{path}: inconsistent run file (committed records without data)")
    return n


def _index_rows(f: h5py.File, seg: _Segment, n: int) -> np.ndarray:
    return f[seg.index_path][:n] if n else np.zeros((0, 2), dtype=np.int64)


def _next_row(seg: _Segment, index: np.ndarray) -> int:
    if index.shape[0] == 0:
        return 0
    first, count = (int(v) for v in index[-1])
    return first + seg.padded(max(count, 0))


# --------------------------------------------------------------------------- file building


def _write_root(
    f: h5py.File, *, config_text: str, config_hash: str, meta: dict, created: str | None = None
) -> None:
    meta_json = json.dumps(meta, default=_jsonable, sort_keys=True)
    f.attrs["format"] = FORMAT
    f.attrs["schema_version"] = SCHEMA_VERSION
    f.attrs["cdsim_version"] = str(meta.get("cdsim_version", __version__))
    f.attrs["config_hash"] = str(config_hash)
    f.attrs["created"] = created or datetime.datetime.now(datetime.timezone.utc).isoformat(
        timespec="seconds"
    )
    if meta.get("name") is not None:
        f.attrs["name"] = str(meta["name"])
    f.attrs["meta"] = meta_json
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
            kw = COMPRESSION if a.size >= 1024 else {}
            g.create_dataset(name, data=a, **kw)
        else:
            raise TypeError(f"static[{name!r}]: unsupported dtype {a.dtype}")


def _create_column_ds(f: h5py.File, path: str, col: _Column, chunk_rows: int) -> h5py.Dataset:
    ds = f.create_dataset(
        path,
        shape=(0, *col.trailing),
        maxshape=(None, *col.trailing),
        chunks=(chunk_rows, *col.trailing),
        dtype=col.dtype,
        fillvalue=_fill_value(col.dtype, col.is_str),
        **COMPRESSION,
    )
    _set_column_attrs(ds, col)
    return ds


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


def _copy_chunked(src: h5py.Dataset, dst: h5py.Dataset, rows: int, chunk_rows: int) -> None:
    """Copy rows [0, rows) chunk by chunk, raw (no decompression)."""
    dst.resize((rows, *dst.shape[1:]))
    zeros = (0,) * (len(dst.shape) - 1)
    for start in range(0, rows, chunk_rows):
        offs = (start, *zeros)
        try:
            mask, raw = src.id.read_direct_chunk(offs)
        except (OSError, KeyError, ValueError):
            continue  # never written: all fill value
        dst.id.write_direct_chunk(offs, raw, mask)


def _build_file(
    tmp: Path,
    *,
    root_from: h5py.File | None,
    root_kw: dict | None,
    static: dict | None,
    segs: dict[str, _Segment],
    steps: dict[str, _Column],
    n: int,
) -> None:
    """Write a complete file at tmp: root, static, the layout segs/steps, n records of root_from."""
    with h5py.File(tmp, "w", libver="latest", track_order=True) as f:
        if root_from is not None:
            for k, v in root_from.attrs.items():
                f.attrs[k] = v
            ds = f.create_dataset(
                "config", data=_read_config_text(root_from), dtype=h5py.string_dtype("utf-8")
            )
            ds.attrs["format"] = "yaml"
            if "static" in root_from:
                g = f.create_group("static", track_order=True)
                for name, sds in root_from["static"].items():
                    root_from.copy(sds, g, name=name)
        else:
            _write_root(f, **root_kw)
            _write_static(f, static or {})
        if segs or steps:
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
                if root_from is not None and n:
                    ds.resize((n,))
                    ds[:] = root_from[f"steps/{name}"][:n]
            for seg in segs.values():
                idx = _create_record_ds(f, seg.index_path, np.dtype(np.int64), (2,), -1)
                idx.attrs["columns"] = ["first_row", "row_count"]
                old_index = None
                if root_from is not None and seg.index_path in root_from and n:
                    old_index = root_from[seg.index_path][:n]
                if n:
                    idx.resize((n, 2))
                    if old_index is not None:
                        idx[:] = old_index
                    else:  # a new table: absent from the earlier records
                        idx[:] = np.array([0, -1], dtype=np.int64)
                rows = _next_row(seg, old_index) if old_index is not None else 0
                seg.next_row = rows
                for name, col in seg.columns.items():
                    path = seg.column_path(name)
                    ds = _create_column_ds(f, path, col, seg.chunk_rows)
                    if rows:
                        _copy_chunked(root_from[path], ds, rows, seg.chunk_rows)
            c = _create_record_ds(f, "committed", np.dtype(np.int64), (), -1)
            if n:
                c.resize((n,))
                c[:] = np.arange(n, dtype=np.int64)
    _fsync_file(tmp)  # the rename must never expose a half-written file


def _replace(tmp: Path, path: Path) -> None:
    os.replace(tmp, path)
    _fsync_dir(path.parent)


# --------------------------------------------------------------------------- writer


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


class RunWriter:
    """Appends records to a run file; see the module docstring for the guarantees.

    Use :meth:`create` or :meth:`resume`, then :meth:`append` once per record and
    :meth:`close` (or a ``with`` block).
    """

    def __init__(self, path: Path, *, fsync: bool = False) -> None:
        self.path = Path(path)
        self._fsync = fsync
        self._f: h5py.File | None = None
        self._segs: dict[str, _Segment] = {}
        self._steps: dict[str, _Column] = {}
        self._n = 0
        self._units: dict[str, str] = {}
        self._n_bodies = 0
        self._closed = False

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
        """
        path = Path(path)
        if path.is_dir():
            raise RunFileError(f"{path}: is a directory")
        if path.exists() and not force:
            raise RunFileError(f"{path}: run file exists (use --force to overwrite it)")
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_tmps(path)
        tmp = _tmp_path(path)
        root_kw = {"config_text": config_text, "config_hash": config_hash, "meta": dict(meta)}
        try:
            _build_file(tmp, root_from=None, root_kw=root_kw, static=static, segs={}, steps={}, n=0)
            _replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        w = cls(path, fsync=fsync)
        w._init_meta(meta, static)
        return w

    @classmethod
    def resume(
        cls, path: str | os.PathLike, *, config_hash: str, fsync: bool = False
    ) -> tuple[RunWriter, int]:
        """Reopen an existing (possibly killed) run file; returns (writer, n complete records).

        Refuses a file written with another config hash. Anything after the last
        complete record is dropped; the next append writes record n.
        """
        path = Path(path)
        f, clean = _open_read(path)
        _remove_stale_tmps(path)
        try:
            try:
                _check_root(path, f)
                stored = _attr_value(f.attrs.get("config_hash"))
                if stored != config_hash:
                    raise RunFileError(
                        f"{path}: config mismatch on resume: the run file was written with "
                        f"config hash {stored}, this config has {config_hash} (use --force "
                        "to start over)"
                    )
                meta = json.loads(_attr_value(f.attrs.get("meta", "{}")))
                static = _read_static(f)
                segs = _segments_from_file(f)
                steps = _steps_from_file(f)
                n = _complete_count(path, f, segs, steps)
                exact = clean
                for seg in segs.values():
                    seg.next_row = _next_row(seg, _index_rows(f, seg, n))
                    exact = exact and f[seg.index_path].shape[0] == n
                    exact = exact and all(
                        f[seg.column_path(c)].shape[0] == seg.next_row for c in seg.columns
                    )
                exact = exact and all(f[f"steps/{s}"].shape[0] == n for s in steps)
                exact = exact and ("committed" not in f or f["committed"].shape[0] == n)
            except (OSError, KeyError, ValueError) as exc:
                raise RunFileError(f"{path}: truncated or unreadable run file ({exc})") from exc
            w = cls(path, fsync=fsync)
            w._init_meta(meta, static)
            w._segs, w._steps, w._n = segs, steps, n
            if not exact:
                # keep exactly the complete records: rebuild beside, fsync, rename over
                tmp = _tmp_path(path)
                try:
                    _build_file(
                        tmp, root_from=f, root_kw=None, static=None, segs=segs, steps=steps, n=n
                    )
                    f.close()
                    _replace(tmp, path)
                finally:
                    tmp.unlink(missing_ok=True)
        finally:
            f.close()
        if steps:
            w._f = _open_swmr_write(path)
        return w, n

    def _init_meta(self, meta: dict, static: dict) -> None:
        units = meta.get("units")
        self._units = {str(k): str(v) for k, v in units.items()} if isinstance(units, dict) else {}
        for name in ("body_mass", "body_shape", "body_diameter", "body_radius"):
            if name in static:
                self._n_bodies = len(np.atleast_1d(np.asarray(static[name])))
                break

    def _unit(self, table: str, col: str) -> str | None:
        return self._units.get(f"{table}/{col}", self._units.get(col))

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
        relayout = not self._steps or bool(new_segs)
        for col, new in pending.values():
            col.names.extend(new)
            col.dirty = True
            if len(col.names) > col.capacity:
                col.capacity = 2 * len(col.names)
                relayout = True
            longest = max(len(s.encode("utf-8")) for s in new)
            if longest > col.itemsize:
                col.itemsize = 2 * longest
                relayout = True
        self._steps = steps_spec
        if relayout:
            self._relayout(segs)
        self._segs = segs
        assert self._f is not None
        f = self._f
        for col, _ in pending.values():
            if col.dirty:  # grown within capacity: same shape and type, rewritten in place
                path = self._column_path_of(col)
                f[path].attrs.modify("names", _names_array(col))
                col.dirty = False
        # 3. rows of the tables and state, then index rows, then the steps row
        k = self._n
        index_rows: dict[str, tuple[int, int]] = {}
        for key, seg in self._segs.items():
            data = encoded.get(key)
            if data is None:
                index_rows[key] = (seg.next_row, -1)
                continue
            nrows = len(next(iter(data.values())))
            start = seg.next_row
            end = start + seg.padded(nrows)
            for name, col in seg.columns.items():
                ds = f[seg.column_path(name)]
                ds.resize((end, *col.trailing))
                if nrows:
                    ds[start : start + nrows] = data[name]
            index_rows[key] = (start, nrows)
            seg.next_row = end
        for key, row in index_rows.items():
            idx = f[self._segs[key].index_path]
            idx.resize((k + 1, 2))
            idx[k] = row
        for name, value in step_codes.items():
            ds = f[f"steps/{name}"]
            ds.resize((k + 1,))
            ds[k] = value
        f.flush()
        # 4. commit: written only once everything else is in the file
        c = f["committed"]
        c.resize((k + 1,))
        c[k] = k
        f.flush()
        if self._fsync:
            os.fsync(f.id.get_vfd_handle())
        self._n = k + 1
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
            new = pending.setdefault(id(col), (col, []))[1]
            for v in dict.fromkeys(values):
                if v not in codes:
                    if v not in new:
                        new.append(v)
            if not new:
                pending.pop(id(col))
            else:
                base = len(col.names)
                codes.update({s: base + i for i, s in enumerate(new)})
                if base + len(new) > np.iinfo(CODE_DTYPE).max:
                    raise ValueError(f"{what}: too many distinct strings")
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
        if self._f is not None:
            self._f.close()
            self._f = None
        src, _ = _open_read(self.path)
        tmp = _tmp_path(self.path)
        try:
            _build_file(
                tmp,
                root_from=src,
                root_kw=None,
                static=None,
                segs=segs,
                steps=self._steps,
                n=self._n,
            )
            src.close()
            _replace(tmp, self.path)
        finally:
            src.close()
            tmp.unlink(missing_ok=True)
        for seg in segs.values():
            for col in seg.columns.values():
                col.dirty = False
        for col in self._steps.values():
            col.dirty = False
        self._f = _open_swmr_write(self.path)

    # -- closing --------------------------------------------------------------------

    def close(self) -> None:
        """Close the file (every appended record is already in it)."""
        if self._f is not None:
            try:
                self._f.flush()
                if self._fsync:
                    os.fsync(self._f.id.get_vfd_handle())
            finally:
                self._f.close()
                self._f = None
        self._closed = True

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- reader


class Run:
    """A run file opened for reading: steps table, per-record tables and state."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        f, _ = _open_read(self.path)
        self._f = f
        try:
            _check_root(self.path, f)
            self.attrs: dict[str, Any] = {k: _attr_value(v) for k, v in f.attrs.items()}
            self.meta: dict[str, Any] = json.loads(self.attrs.get("meta", "{}"))
            self.config_text: str = _read_config_text(f)
            self.static: dict[str, np.ndarray] = _read_static(f)
            self._segs = _segments_from_file(f)
            self._steps_cols = _steps_from_file(f)
            self._n = _complete_count(self.path, f, self._segs, self._steps_cols)
            self._index = {k: _index_rows(f, s, self._n) for k, s in self._segs.items()}
            for key, seg in self._segs.items():
                idx = self._index[key]
                if idx.shape[0]:
                    end = int((idx[:, 0] + np.maximum(idx[:, 1], 0)).max())
                    for name in seg.columns:
                        if f[seg.column_path(name)].shape[0] < end:
                            raise RunFileError(
                                f"{self.path}: truncated run file ({seg.key}/{name} is short)"
                            )
            self.steps: pd.DataFrame = self._read_steps()
        except RunFileError:
            f.close()
            raise
        except (OSError, KeyError, ValueError, TypeError) as exc:
            f.close()
            raise RunFileError(f"{self.path}: truncated or unreadable run file ({exc})") from exc
        self._config: dict | None = None

    @property
    def config(self) -> dict:
        if self._config is None:
            self._config = yaml.safe_load(self.config_text) if self.config_text else {}
        return self._config

    def __len__(self) -> int:
        return self._n

    def _decode(self, col: _Column, raw: np.ndarray) -> np.ndarray:
        if not col.is_str:
            return raw
        table = np.asarray(col.names + [""], dtype=object)  # code -1 (fill) -> ""
        return table[np.where(raw < 0, len(col.names), raw)]

    def _read_steps(self) -> pd.DataFrame:
        data = {}
        for name, col in self._steps_cols.items():
            data[name] = self._decode(col, self._f[f"steps/{name}"][: self._n])
        return pd.DataFrame(data)

    def _record(self, k: int) -> int:
        k = int(k)
        if k < 0:
            k += self._n
        if not 0 <= k < self._n:
            raise IndexError(f"record {k} out of range (the run file has {self._n} records)")
        return k

    def _read_segment(self, key: str, k: int) -> dict[str, np.ndarray] | None:
        seg = self._segs.get(key)
        if seg is None:
            return None
        first, count = (int(v) for v in self._index[key][k])
        if count < 0:
            return None
        out = {}
        try:
            for name, col in seg.columns.items():
                raw = self._f[seg.column_path(name)][first : first + count]
                out[name] = self._decode(col, raw)
        except OSError as exc:
            raise RunFileError(f"{self.path}: unreadable record {k} of {key} ({exc})") from exc
        return out

    def _table(self, t: str, k: int) -> pd.DataFrame:
        k = self._record(k)
        data = self._read_segment(t, k)
        if data is None:
            seg = self._segs.get(t)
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
        for key in self._segs:
            if key.startswith("state/"):
                data = self._read_segment(key, k)
                if data is not None:
                    name = key.split("/", 1)[1]
                    a = data[name]
                    out[name] = np.asarray(a.tolist(), dtype=str) if a.dtype == object else a
        return out

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}, records={self._n})"


def read_run(path: str | os.PathLike) -> Run:
    """Open a run file for reading (also one being written or left by a killed writer)."""
    return Run(path)

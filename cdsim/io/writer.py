"""Appending records to a run file: :class:`RunWriter` (create, resume, append, close).

Contract: a record appended by :meth:`RunWriter.append` survives a SIGKILL once
the call returns (its journal entry is the commit point, see
:mod:`cdsim.io.journal`); an append that is refused (bad input) changes nothing.
One writer at a time: it holds the file's lock from create or resume to close.

- Datasets are created only in a temporary file, never in the live one: at
  the first append (and when a table or state key first appears, or a string
  column's name table outgrows its attribute), the complete records are
  copied (raw chunks, no recompression) into a fresh file beside the run
  file (:mod:`cdsim.io.build`), which is fsynced and renamed over it
  (atomic), and a new journal is written for it.
- :meth:`RunWriter.resume` rebuilds a killed run file the same way, keeping
  exactly the journal's complete records; a cleanly closed file is reused.
  The rebuild needs about the file's size free beside it until the rename
  (:func:`resume_space_needed`); with less (free space, or the file size
  limit) it refuses before writing anything (:class:`DiskFullError`).
- :meth:`RunWriter.close` closes the HDF5 file cleanly, then deletes the
  journal (a clean file is authoritative; a stale journal beside it is
  ignored).
- Which journal counts, and who removes a stale one, is
  :mod:`cdsim.io.journal`'s contract: :meth:`RunWriter.create` removes one of
  no file (or of the file it replaces) before its new file takes the name;
  :meth:`RunWriter.settle` leaves a complete run's file as :meth:`close`
  would, after a writer killed after its last record or while closing.
- Durability is against the process being killed (data are in the operating
  system once ``append`` returns); against a power loss pass ``fsync=True``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cdsim.io.build import build_file
from cdsim.io.errors import (
    DiskFullError,
    RunFileError,
    free_space,
    is_space_error,
    resume_space_needed,
    space_message,
)
from cdsim.io.journal import (
    HAVE_LOCKS,
    LockHeld,
    acquire_lock,
    clear_stale_lock,
    entries_from_clean,
    fsync_dir,
    fsync_file,
    journal_frame,
    journal_header,
    journal_path,
    lock_path,
    release_lock,
    remove_stale_tmps,
    tmp_path_of,
)
from cdsim.io.layout import (
    CHUNK_CACHE_BYTES,
    CODE_DTYPE,
    MIN_CONTACT_CHUNK,
    MIN_STATE_CHUNK,
    TABLES,
    Column,
    Segment,
    as_str_list,
    attr_value,
    chunk_rows,
    encode_chunk,
    fill_value,
    infer_step_column,
    is_string_array,
    names_array,
    new_column,
)
from cdsim.io.reader import H5Source, Source, open_source, read_static

# --------------------------------------------------------------------------- helpers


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


def _remove(path: Path) -> bool:
    """Remove the file at path; whether there was one."""
    try:
        path.unlink()
    except FileNotFoundError:
        return False
    return True


def _is_clean(src: Source) -> bool:
    """Whether src is a cleanly closed file whose datasets hold exactly its records."""
    return isinstance(src, H5Source) and src.f.mode == "r" and src.exact() and not src.f.swmr_mode


def _resume_error(path: Path, exc: Exception) -> RunFileError | DiskFullError:
    """The error of a resume or settle that ``exc`` (OSError, KeyError, ValueError) stopped."""
    if isinstance(exc, OSError) and is_space_error(exc):  # the file is as it was
        return DiskFullError(
            f"{path}: resuming failed for lack of room: {exc.strerror} (errno "
            f"{exc.errno}); the file keeps its complete records; "
            + space_message("a resume", resume_space_needed(path), path.parent)
        )
    return RunFileError(f"{path}: truncated or unreadable run file ({exc})")


# --------------------------------------------------------------------------- writer


class RunWriter:
    """Appends records to a run file; see the module docstring for the guarantees.

    Use :meth:`create` or :meth:`resume`, then :meth:`append` once per record and
    :meth:`close` (or a ``with`` block).
    """

    def __init__(self, path: Path, *, fsync: bool = False) -> None:
        self.path = Path(path)
        self._journal = journal_path(self.path)
        self._fsync = fsync
        self._f: h5py.File | None = None
        self._jfd: int | None = None
        self._segs: dict[str, Segment] = {}
        self._steps: dict[str, Column] = {}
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
        tmp = tmp_path_of(path)
        root_kw = {"config_text": config_text, "config_hash": config_hash, "meta": dict(meta)}
        try:
            w._lock()  # refuse to clobber a run that is being written
            remove_stale_tmps(path)
            try:
                build_file(tmp, src=None, root_kw=root_kw, static=static, segs={}, steps={})
            except OSError as exc:
                if not is_space_error(exc):
                    raise
                need = int(getattr(exc, "wanted", 0))
                raise DiskFullError(
                    f"{path}: cannot create the run file: {exc.strerror} (errno {exc.errno}), "
                    "the disk is full or a file size limit is reached: "
                    + space_message("the run file without records", need, path.parent)
                    + ", and its records need more; nothing was written"
                ) from exc
            # A journal at this name is not the new file's: it is of no file, or of the
            # file being replaced. It goes first, so that the new file never sits beside it.
            if _remove(w._journal):
                fsync_dir(path.parent)
            os.replace(tmp, path)
            fsync_dir(path.parent)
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
            remove_stale_tmps(path)
            src = open_source(path)
            try:
                stored = attr_value(src.f.attrs.get("config_hash"))
                if stored != config_hash:
                    raise RunFileError(
                        f"{path}: config mismatch on resume: the run file was written with "
                        f"config hash {stored}, this config has {config_hash} (use --force "
                        "to start over)"
                    )
                meta = json.loads(attr_value(src.f.attrs.get("meta", "{}")))
                w._init_meta(meta, read_static(src.f))
                w._segs, w._steps, w._n = src.segs, src.steps, src.n
                if not _is_clean(src):
                    w._rebuild(src)
            finally:
                src.close()
            if w._steps:
                w._start_session()  # its journal replaces a stale one
            else:
                w._journal.unlink(missing_ok=True)  # stale: the file is clean
        except (OSError, KeyError, ValueError) as exc:
            w._unlock()
            raise _resume_error(path, exc) from exc
        except BaseException:
            w._unlock()
            raise
        return w, w._n

    @classmethod
    def settle(cls, path: str | os.PathLike) -> bool:
        """Leave a run file that gets no more records as :meth:`close` leaves one.

        For a complete run (its resume appends nothing, so it opens no writer). A
        writer killed after its last append leaves its file open beside its journal,
        which lists the complete records; one killed while closing leaves a clean
        file beside a journal that no longer counts; either leaves its lock file.
        Here, with the lock held: a file left open is rebuilt from its journal into a
        clean file, as :meth:`resume` does (the same records, bit for bit, and the
        same room needed, else :class:`DiskFullError` and the file unchanged); then
        the journal and the lock file are removed. A file with no journal beside it
        is not opened, only a dead writer's lock file removed
        (:func:`cdsim.io.journal.clear_stale_lock`). Returns whether the file was
        rebuilt. Raises :class:`RunFileError` when a live writer holds it.
        """
        path = Path(path)
        w = cls(path)
        if not w._journal.exists():
            clear_stale_lock(path)
            return False
        w._lock()
        rebuilt = False
        try:
            remove_stale_tmps(path)
            src = open_source(path)
            try:
                if not _is_clean(src):
                    w._segs, w._steps = src.segs, src.steps
                    w._rebuild(src)
                    rebuilt = True
            finally:
                src.close()
            w._journal.unlink(missing_ok=True)  # stale now: the file is clean
            fsync_dir(path.parent)
        except (OSError, KeyError, ValueError) as exc:
            raise _resume_error(path, exc) from exc
        finally:
            w._unlock()
        return rebuilt

    def _rebuild(self, src: Source) -> None:
        """Replace the file by a clean copy of src's complete records (``self._segs``).

        Refuses (:class:`DiskFullError`, the file unchanged) when the copy does not fit.
        """
        path = self.path
        need = resume_space_needed(path)
        free, limit = free_space(path.parent)
        if need > free or (limit is not None and need > limit):
            raise DiskFullError(
                f"{path}: resuming copies its {src.n} complete records into a "
                "fresh file beside it: "
                + space_message("the copy", need, path.parent)
                + ": free some space (or raise the limit), then resume again; "
                "the file is unchanged"
            )
        tmp = tmp_path_of(path)
        try:
            build_file(tmp, src=src, root_kw=None, static=None, segs=self._segs, steps=self._steps)
            src.close()
            os.replace(tmp, path)
            fsync_dir(path.parent)
        finally:
            tmp.unlink(missing_ok=True)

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

    def _lock(self) -> None:
        """Take the writer's exclusive lock (a hidden lock file beside the run file)."""
        if not HAVE_LOCKS:
            raise RunFileError(
                f"{self.path}: writing a run file needs POSIX file locks (fcntl), which this "
                "platform lacks (reading, analysis, figures and export work)"
            )
        try:
            fd = acquire_lock(lock_path(self.path))
        except LockHeld as exc:
            raise RunFileError(f"{self.path}: being written by another process") from exc.__cause__
        self._lock_fd: int | None = fd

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
            release_lock(lock_path(self.path), fd)
            self._lock_fd = None

    def _start_session(self) -> None:
        """The file at self.path is clean and complete: journal it, then open it for SWMR."""
        with h5py.File(self.path, "r") as f:
            generation = attr_value(f.attrs["generation"])
            entries = entries_from_clean(f, self._segs, self._steps, self._n)
        header = journal_header(generation, self._segs, self._steps, os.stat(self.path).st_size)
        tmp = tmp_path_of(self._journal)
        try:
            with open(tmp, "wb") as fh:
                fh.write(journal_frame(header))
                for e in entries:
                    fh.write(journal_frame(e))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self._journal)
            fsync_dir(self.path.parent)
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
            name: infer_step_column(name, v, self._unit("steps", name))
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
        pending: dict[int, tuple[Column, list[str]]] = {}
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
            f[path].attrs.modify("names", names_array(col))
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
                        fill_value(col.dtype, col.is_str),
                        dtype=col.dtype,
                    )
                    block[:nrows] = data[name]
                    lst = []
                    for row in range(0, end - start, seg.chunk_rows):
                        raw = encode_chunk(block[row : row + seg.chunk_rows])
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
        frame = memoryview(journal_frame(entry))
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

    def _column_path_of(self, col: Column) -> str:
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
        self, col: Column, a: np.ndarray, what: str, pending: dict[int, tuple[Column, list[str]]]
    ) -> np.ndarray:
        """Array as stored: numeric cast (same kind only) or string codes (new names pending)."""
        if col.is_str:
            if a.size and not is_string_array(a):
                raise TypeError(f"{what}: expected strings, got dtype {a.dtype}")
            values = as_str_list(a)
            codes = col.code_of()
            new = [v for v in dict.fromkeys(values) if v not in codes]
            if new:
                if len(col.names) + len(new) > np.iinfo(CODE_DTYPE).max:
                    raise ValueError(f"{what}: too many distinct strings")
                pending[id(col)] = (col, new)
                codes.update({s: len(col.names) + i for i, s in enumerate(new)})
            return np.fromiter((codes[v] for v in values), dtype=CODE_DTYPE, count=len(values))
        if is_string_array(a) and a.size:
            raise TypeError(f"{what}: strings given for a numeric column ({col.dtype})")
        if a.size and not np.can_cast(a.dtype, col.dtype, "same_kind"):
            raise TypeError(f"{what}: dtype {a.dtype} cannot be stored as {col.dtype}")
        if tuple(a.shape[1:]) != col.trailing:
            raise ValueError(f"{what}: shape {a.shape} is not (rows, *{col.trailing})")
        return a.astype(col.dtype, copy=False)

    def _new_segment(self, key: str, cols: dict[str, np.ndarray]) -> Segment:
        table = key.split("/")[0]
        columns = {
            name: new_column(name, a, self._unit(table, name), f"{key}[{name!r}]")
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
        return Segment(key, columns, chunk_rows(n0, floor, row_bytes))

    def _relayout(self, segs: dict[str, Segment]) -> None:
        """Rebuild the file with the layout ``segs`` (complete records only), reopen it."""
        self._end_session()  # the file is now cleanly closed
        src = open_source(self.path)
        tmp = tmp_path_of(self.path)
        try:
            build_file(tmp, src=src, root_kw=None, static=None, segs=segs, steps=self._steps)
            src.close()
            os.replace(tmp, self.path)
            fsync_dir(self.path.parent)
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
                fsync_file(self.path)
            self._journal.unlink(missing_ok=True)  # the closed file is complete on its own
        finally:
            self._unlock()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

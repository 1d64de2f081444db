"""A sweep directory's manifest: one row per member (``DIR/manifest.csv``).

Contract: columns MANIFEST_COLUMNS, one row per member id (sorted); written whole and
atomically by :func:`write_manifest` (:mod:`cdsim.sweep` after each member ends), read by
:func:`read_manifest` (the sweep on a rerun, :mod:`cdsim.analysis.ensemble`), which
refuses (:class:`ManifestError`, one line naming the file, the line and what is wrong)
a manifest that does not parse: not UTF-8 text, a header that is not MANIFEST_COLUMNS,
a member id that is not ``s<setting>-r<replica>``, a status not in STATUSES, numbers
that are not numbers, a setting that is not a JSON mapping, or a ``run_file`` or
``config`` other than the member's own ``members/<id>.h5`` and ``members/<id>.yaml``
(a manifest cannot send a reader to another file). Tests: tests/test_hostile_sweep.py.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from pathlib import Path

from cdsim.io.files import atomic_write_text

MANIFEST_COLUMNS = (
    "member",
    "setting",
    "replica",
    "seed",
    "status",
    "attempts",
    "run_seconds",
    "cpu_seconds",
    "run_file",
    "config",
    "error",
)
STATUSES = ("pending", "complete", "failed", "invalid")
MEMBER_ID = re.compile(r"s\d{3,}-r\d{2,}")
MAX_MANIFEST_BYTES = 1 << 30  # 100000 members of a few hundred bytes fit many times


class ManifestError(ValueError):
    """A manifest.csv that does not parse (the message names the file and the line)."""


def _check_row(path: Path, line: int, row: dict) -> None:
    def bad(what: str) -> ManifestError:
        return ManifestError(
            f"{path}: line {line}: {what}; the manifest is damaged (a sweep rewrites it: "
            "remove it and run the sweep again, its complete members are kept)"
        )

    mid = row["member"]
    if not isinstance(mid, str) or not MEMBER_ID.fullmatch(mid):
        raise bad(f"member {mid!r} is not a member id such as s000-r00")
    if row["status"] not in STATUSES:
        raise bad(f"status {row['status']!r} is not one of {', '.join(STATUSES)}")
    for key in ("replica", "seed", "attempts"):
        if not (row[key] or "").isdigit():
            raise bad(f"{key} {row[key]!r} is not an integer >= 0")
    for key in ("run_seconds", "cpu_seconds"):
        if row[key]:
            try:
                ok = math.isfinite(float(row[key])) and float(row[key]) >= 0
            except ValueError:
                ok = False
            if not ok:
                raise bad(f"{key} {row[key]!r} is not a number of seconds")
    try:
        setting = json.loads(row["setting"])
    except (TypeError, ValueError):
        setting = None
    if not isinstance(setting, dict):
        raise bad(f"setting {row['setting']!r} is not a JSON mapping")
    for key, want in (("run_file", f"members/{mid}.h5"), ("config", f"members/{mid}.yaml")):
        if row[key] != want:
            raise bad(f"{key} {row[key]!r} is not the member's own {want}")


def read_manifest(outdir: str | os.PathLike) -> list[dict]:
    """Rows of ``DIR/manifest.csv`` (empty if there is none); ManifestError if damaged."""
    path = Path(outdir) / "manifest.csv"
    if not path.exists():
        return []
    try:
        if path.stat().st_size > MAX_MANIFEST_BYTES:
            raise ManifestError(f"{path}: larger than {MAX_MANIFEST_BYTES >> 20} MB: not a "
                                "manifest")  # fmt: skip
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ManifestError(
            f"{path}: not UTF-8 text: the manifest is damaged (remove it and run the sweep "
            "again, its complete members are kept)"
        ) from None
    except IsADirectoryError:
        raise ManifestError(f"{path}: is a directory, not a manifest") from None
    if "\x00" in text:
        raise ManifestError(f"{path}: holds NUL bytes: the manifest is damaged (remove it and "
                            "run the sweep again, its complete members are kept)")  # fmt: skip
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = tuple(reader.fieldnames or ())
        if header != MANIFEST_COLUMNS:
            raise ManifestError(
                f"{path}: line 1: its header is {','.join(header)[:120]!r}, not "
                f"{','.join(MANIFEST_COLUMNS)}: the manifest is damaged (remove it and run the "
                "sweep again, its complete members are kept)"
            )
        rows = []
        for row in reader:
            if None in row or any(v is None for v in row.values()):
                raise ManifestError(
                    f"{path}: line {reader.line_num}: {len(row)} fields where the header has "
                    f"{len(MANIFEST_COLUMNS)}: the manifest is damaged (remove it and run the "
                    "sweep again, its complete members are kept)"
                )
            _check_row(path, reader.line_num, row)
            rows.append(row)
    except csv.Error as exc:
        raise ManifestError(f"{path}: not a CSV table ({exc}): the manifest is damaged") from None
    ids = [r["member"] for r in rows]
    if len(set(ids)) != len(ids):
        dup = next(m for m in ids if ids.count(m) > 1)
        raise ManifestError(f"{path}: member {dup} has two rows: the manifest is damaged")
    return rows


def write_manifest(outdir: Path, rows: dict[str, dict]) -> None:
    """Write ``DIR/manifest.csv`` atomically, one row per member, sorted by member id."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(MANIFEST_COLUMNS))
    w.writeheader()
    for mid in sorted(rows):
        w.writerow({k: rows[mid].get(k, "") for k in MANIFEST_COLUMNS})
    atomic_write_text(outdir / "manifest.csv", buf.getvalue())

"""A sweep directory's manifest: one row per member (``DIR/manifest.csv``).

Contract: columns MANIFEST_COLUMNS, one row per member id (sorted); written whole and
atomically by :func:`write_manifest` (:mod:`cdsim.sweep` after each member ends), read by
:func:`read_manifest` (the sweep on a rerun, :mod:`cdsim.analysis.ensemble`).
"""

from __future__ import annotations

import csv
import io
import os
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


def read_manifest(outdir: str | os.PathLike) -> list[dict]:
    """Rows of ``DIR/manifest.csv`` (empty if there is none)."""
    path = Path(outdir) / "manifest.csv"
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def write_manifest(outdir: Path, rows: dict[str, dict]) -> None:
    """Write ``DIR/manifest.csv`` atomically, one row per member, sorted by member id."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(MANIFEST_COLUMNS))
    w.writeheader()
    for mid in sorted(rows):
        w.writerow({k: rows[mid].get(k, "") for k in MANIFEST_COLUMNS})
    atomic_write_text(outdir / "manifest.csv", buf.getvalue())

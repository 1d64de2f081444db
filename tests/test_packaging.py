"""Packaging: the installed metadata (SPDX license, the Python range and its classifiers)
and a run file read where fcntl does not exist (Windows)."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_metadata_license_and_python_range() -> None:
    md = importlib.metadata.metadata("cdsim")
    assert md["License-Expression"] == "MIT"
    assert md.get_all("License-File") == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    spec = md["Requires-Python"]
    lo = re.search(r">=\s*3\.(\d+)", spec)
    hi = re.search(r"<\s*3\.(\d+)", spec)
    assert lo and hi, spec
    declared = [int(c.rsplit(".", 1)[1]) for c in md.get_all("Classifier")
                if re.fullmatch(r"Programming Language :: Python :: 3\.\d+", c)]  # fmt: skip
    assert declared == list(range(int(lo.group(1)), int(hi.group(1))))
    # ruff keeps the code to the oldest declared version's syntax
    text = (ROOT / "pyproject.toml").read_text()
    assert f'target-version = "py3{lo.group(1)}"' in text
    assert sys.version_info[:2] in [(3, m) for m in declared]  # this suite runs in the range


def test_a_run_file_reads_without_fcntl(tmp_path: Path) -> None:
    """Without fcntl (Windows) read_run works and a writer says what it lacks."""
    from cdsim.io import RunWriter

    path = tmp_path / "r.h5"
    with RunWriter.create(path, config_text="name: x\n", config_hash="h", meta={},
                          static={}) as w:  # fmt: skip
        w.append({"step": 1, "time": 0.1, "stage": "s"}, None, None, None, None)
    code = textwrap.dedent(
        f"""
        import sys
        sys.modules["fcntl"] = None  # what "import fcntl" meets on Windows: ImportError
        from cdsim import read_run
        from cdsim.io import RunFileError, RunWriter
        with read_run({str(path)!r}) as r:
            print(len(r), float(r.steps["time"][0]))
        try:
            RunWriter.create({str(tmp_path / "new.h5")!r}, config_text="", config_hash="h",
                             meta={{}}, static={{}})
        except RunFileError as e:
            print(e)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "1 0.1"
    want = "needs POSIX file locks (fcntl), which this platform lacks (reading, analysis,"
    assert want in lines[1] and lines[1].endswith("figures and export work)")
    assert not (tmp_path / "new.h5").exists()

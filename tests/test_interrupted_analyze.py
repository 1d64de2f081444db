"""`cdsim analyze` stopped by SIGINT at its end: exit 130, one `interrupted` line last, no
traceback, nothing half-written (the outputs whole, or none), and the same command again
completes. SIGINT is raised in this process, so the handler the command line installs
(cdsim.cli) is the one that runs, at a chosen moment: inside a weakref callback (where
Python cannot propagate the KeyboardInterrupt: cdsim.signals.route_swallowed), while the
closing summary is made, or once the outputs are in place.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
import weakref
from pathlib import Path

import pytest
from click.testing import CliRunner

from cdsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = ["columns.md", "curves.csv", "force_pdf.csv", "polar.csv", "summary.csv"]


@pytest.fixture(scope="module")
def column(tmp_path_factory) -> Path:
    """The run of configs/examples/column.yaml (4 grains on a floor, 41 records)."""
    from cdsim.config import load_config
    from cdsim.run import run_config

    d = tmp_path_factory.mktemp("column")
    run_config(load_config(ROOT / "configs" / "examples" / "column.yaml"), d / "c.h5", quiet=True)
    return d / "c.h5"


def _analyze(d: Path, *extra: str) -> tuple[int, str]:
    res = CliRunner().invoke(main, ["analyze", str(d / "c.h5"), "-o", str(d / "o"), *extra],
                             catch_exceptions=False)  # fmt: skip
    return res.exit_code, res.stderr


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def _rerun_completes(d: Path) -> None:
    rc, err = _analyze(d, "--force")
    assert rc == 0, err
    assert _names(d / "o") == OUTPUTS


def test_a_sigint_in_a_weakref_callback_still_stops_analyze(column, tmp_path, monkeypatch):
    """The handler raises inside a weakref callback (as when a dead entry leaves a
    WeakValueDictionary at the end of the analysis): Python would print the
    KeyboardInterrupt with a traceback and let the command run on; it is delivered again
    once out of the callback and stops the command there."""
    import cdsim.analysis as analysis

    shutil.copy(column, tmp_path / "c.h5")
    real = analysis.analyze_run

    class Dropped:
        pass

    def callback(ref) -> None:  # noqa: ANN001
        signal.raise_signal(signal.SIGINT)
        for _ in range(1000):  # the handler runs here, inside the callback
            pass

    def analyze_run(run, out, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        written = real(run, out, *a, **k)
        obj = Dropped()
        ref = weakref.ref(obj, callback)
        del obj  # the callback runs now
        assert ref() is None
        time.sleep(1.0)  # the signal again, 50 ms later: out of the callback
        return written

    monkeypatch.setattr(analysis, "analyze_run", analyze_run)
    hook = sys.unraisablehook  # pytest's collects what Python would print: print it here
    sys.unraisablehook = sys.__unraisablehook__
    try:
        rc, err = _analyze(tmp_path)
    finally:
        sys.unraisablehook = hook
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert rc == 130, err
    assert err.strip().splitlines()[-1] == (
        "interrupted (SIGINT): nothing was written; run the same command again"
    )
    assert _names(tmp_path) == ["c.h5"]  # no output, no staging directory
    monkeypatch.undo()
    _rerun_completes(tmp_path)


@pytest.mark.parametrize("stage", ["summary", "after the outputs are in place"])
def test_a_sigint_at_the_end_of_analyze_is_one_line_and_leaves_whole_outputs(
    column, tmp_path, monkeypatch, stage
):
    import cdsim.cli as cli
    import cdsim.io.summary as summary

    shutil.copy(column, tmp_path / "c.h5")
    if stage == "summary":
        real = summary.summary_lines

        def summary_lines(*a, **k):  # noqa: ANN002, ANN003, ANN202
            lines = real(*a, **k)
            signal.raise_signal(signal.SIGINT)
            return lines

        monkeypatch.setattr(summary, "summary_lines", summary_lines)
    else:
        real = cli._Staged.commit

        def commit(self) -> None:  # noqa: ANN001
            real(self)
            os.kill(os.getpid(), signal.SIGINT)

        monkeypatch.setattr(cli._Staged, "commit", commit)
    rc, err = _analyze(tmp_path)
    assert rc == 130 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    if stage == "summary":
        assert last == "interrupted (SIGINT): nothing was written; run the same command again"
        assert _names(tmp_path) == ["c.h5"]
    else:
        assert last == f"interrupted (SIGINT): the outputs in {tmp_path / 'o'} are complete"
        assert _names(tmp_path) == ["c.h5", "o"] and _names(tmp_path / "o") == OUTPUTS
    monkeypatch.undo()
    _rerun_completes(tmp_path)

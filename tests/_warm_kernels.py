"""Compile the engine's kernels into numba's cache before the suite's workers start.

On a clean checkout numba's cache (cdsim's __pycache__ folders) is empty, and every
process that meets a kernel first compiles it: the two pytest workers and each ``cdsim``
subprocess a test starts before a cache entry exists, at the same time, for the same
kernels (BENCHMARKS.md, "The test suite", measures what that costs; CDSIM_TEST_NO_WARMUP=1
skips the warm-up). tests/conftest.py runs
this script twice, in parallel, before the workers start: part ``one`` runs a pentagon and
a disk config through both box stages (the one-part sweep, every collision kernel, the
projection, the writer), part ``two`` the two-part sweeps (solver.threads: 2, on one
thread and on two). Afterwards every process loads the kernels from the cache. What
numba caches does not depend on which process compiled it (tests/test_determinism.py:
a fresh compilation and a cached one give the same bits).

    python tests/_warm_kernels.py one|two
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))

import numba  # noqa: E402
from scenes import BOX, DELETE, dense_disk_box, scene  # noqa: E402

from cdsim.config import load_config  # noqa: E402
from cdsim.engine import simulate  # noqa: E402
from cdsim.run import run_config  # noqa: E402


def part_one(directory: Path) -> None:
    """A pentagon and a disk config, compaction then shear (one part)."""
    short = {"stages.compaction.max_duration": 0.05, "stages.compaction.until": DELETE,
             "stages.shear.until": {"eq": 0.0005}, "output.every": 10}  # fmt: skip
    texts = {
        "pentagons": scene(BOX, {**short, "sample.shape": "polygon", "sample.sides": 5}),
        "disks": scene(BOX, short),
    }
    for name, text in texts.items():
        path = directory / f"{name}.yaml"
        path.write_text(text)
        run_config(load_config(path), directory / f"{name}.h5", quiet=True)


def part_two() -> None:
    """The two-part sweep (solver.threads: 2) on one thread (solver.nlgs), then on two
    (solver.nlgs_threads), in :func:`scenes.dense_disk_box` (enough points for two parts).
    In this order the second reuses what the first compiled: the other order took about
    twice as long (``python tests/_warm_kernels.py two`` from an empty cache)."""
    numba.set_num_threads(1)
    model, data = dense_disk_box(side=20)  # its first steps on one thread
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    for _ in range(3):
        simulate.step(model, data)


if __name__ == "__main__":
    part = sys.argv[1] if len(sys.argv) > 1 else ""
    if part == "one":
        with tempfile.TemporaryDirectory() as d:
            part_one(Path(d))
    elif part == "two":
        part_two()
    else:
        sys.exit(f"usage: python {Path(__file__).name} one|two (got {part!r})")

"""Results independent of how the kernels were compiled (cdsim.engine.jit).

The same config and seed must give the same bits whether numba compiles the kernels
afresh (a new machine, a new cdsim version, an emptied cache) or loads them from its
cache. Under fast-math flags the two differed (a 100-pentagon compaction from record
14 on); cdsim.engine.jit names the flags that make them agree.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
from scenes import BOX, DELETE, STUDY_SIZES, scene

# 100 pentagons (and as many disks) in the first 0.3 s of a compaction
POLYGONS = scene(BOX, {
    "name": "determinism-pentagons", "seed": 1, "sample.shape": "polygon", "sample.sides": 5,
    "sample.count": 100, "sample.size_classes": STUDY_SIZES,
    "solver.tolerance": 1.666e-4, "solver.gap_recovery_slop": 1.0e-4, "stages.shear": DELETE,
    "stages.compaction.until": DELETE, "stages.compaction.max_duration": 0.3,
    "stages.compaction.strain_rate": 0.676, "stages.compaction.stress_control_from": 0.1,
    "output.every": 10,
})  # fmt: skip
DISKS = scene(POLYGONS, {"name": "determinism-disks", "sample.shape": "disk",
                         "sample.sides": DELETE})  # fmt: skip

# one process runs both configs, so both kernel families are compiled (or loaded) by it
SCRIPT = """
import sys
from cdsim.config import load_config
from cdsim.run import run_config
for cfg, out in zip(sys.argv[1::2], sys.argv[2::2]):
    run_config(load_config(cfg), out, quiet=True)
"""


def _datasets(path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(
            lambda name, obj: (
                out.__setitem__(name, np.asarray(obj[()]))
                if isinstance(obj, h5py.Dataset)
                else None
            )
        )
    return out


def _run(tmp: Path, cache: Path, tag: str) -> list[Path]:
    outs = [tmp / f"pentagons-{tag}.h5", tmp / f"disks-{tag}.h5"]
    args = [str(tmp / "pentagons.yaml"), str(outs[0]), str(tmp / "disks.yaml"), str(outs[1])]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    subprocess.run([sys.executable, "-c", SCRIPT, *args], env=env, cwd=tmp, check=True, timeout=300)
    return outs


def test_a_fresh_compilation_and_a_cached_one_give_the_same_bits(tmp_path):
    """Run 1 compiles every kernel into an empty cache; run 2 loads them all from it."""
    (tmp_path / "pentagons.yaml").write_text(POLYGONS)
    (tmp_path / "disks.yaml").write_text(DISKS)
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    fresh = _run(tmp_path, cache, "fresh")
    assert any(cache.rglob("*.nbi")), "the first run left no cache: the test would not test"
    warm = _run(tmp_path, cache, "warm")
    for a, b in zip(fresh, warm):
        da, db = _datasets(a), _datasets(b)
        assert sorted(da) == sorted(db)
        assert len(da["bodies/x"]) > 100 * 20  # records of the whole compaction
        for name in da:
            x, y = da[name], db[name]
            same = x.shape == y.shape and (
                np.array_equal(x, y, equal_nan=True)
                if x.dtype.kind == "f"
                else np.array_equal(x, y)
            )
            assert same, f"{a.name}: {name} differs between a fresh and a cached compilation"

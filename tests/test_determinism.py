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

POLYGONS = """\
name: determinism-pentagons
seed: 1
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: polygon
  sides: 5
  count: 100
  size_classes:
    - {diameter: 0.025, fraction: 0.50}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 2000, gap_recovery_time: 0.05,
         gap_recovery_slop: 1.0e-4}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 0.3
    strain_rate: 0.676
    stress_control_from: 0.1
output: {every: 10}
"""
DISKS = POLYGONS.replace("determinism-pentagons", "determinism-disks").replace(
    "shape: polygon\n  sides: 5", "shape: disk"
)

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

"""The README's command blocks run, in order, on tiny scenes in place of the configs they
name (configs/pentagons.yaml, configs/disks.yaml, configs/small/disks.yaml become 20-grain
samples of the same protocol, compaction then shear): every command exits 0 without a
traceback and writes what its comment says. The sweep example is the repository's own
configs/sweeps/example.yaml, and the README's copy of it is that file.

Blocks that are not run, and why: the set-up block (``make demo``, ``make test``: the
suite is what ``make test`` runs, and CI runs ``make demo``) and ``cluster.py`` (it needs
dask-jobqueue and a SLURM cluster). The ``python`` block reading a run file runs with
``k = 0``; the YAML fragment of ``initial:`` is checked against the schema's keys.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import yaml
from scenes import BOX, LOOSE_EQUILIBRIUM, scene

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent
TIMEOUT = 300


def _tiny(name: str, shape: str) -> str:
    """20 grains (disks or pentagons) compacted, then sheared to eq = 0.01."""
    polygons = {"sample.sides": 5} if shape == "polygon" else {}
    return scene(BOX, {
        "name": name, "seed": 1, "sample.shape": shape, **polygons, "sample.count": 20,
        "solver.tolerance": 1.0e-3, "solver.max_iterations": 5000,
        "stages.compaction.until": {**LOOSE_EQUILIBRIUM, "checks": 2},
        "stages.shear.velocity": 0.002, "stages.shear.until": {"eq": 0.01}, "output.every": 10,
    })  # fmt: skip


SKIPPED = ("make demo", "# cluster.py")  # the first line of each block not run


def blocks() -> list[tuple[str, str]]:
    """(language, text) of every fenced block of the README, in order."""
    text = README.read_text(encoding="utf-8")
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text,
                                                          re.S | re.M)]  # fmt: skip


def _tree(tmp: Path) -> Path:
    """A project directory whose configs are tiny, with the real sweep example."""
    d = tmp / "project"
    (d / "configs/small").mkdir(parents=True)
    (d / "configs/sweeps").mkdir()
    (d / "configs/pentagons.yaml").write_text(_tiny("S1-tiny", "polygon"))
    (d / "configs/disks.yaml").write_text(_tiny("S2-tiny", "disk"))
    (d / "configs/small/disks.yaml").write_text(_tiny("S2-small-tiny", "disk"))
    shutil.copy(ROOT / "configs/sweeps/example.yaml", d / "configs/sweeps/example.yaml")
    return d


def test_the_readme_sweep_example_is_the_repository_file():
    yaml_blocks = [b for lang, b in blocks() if lang == "yaml" and "base:" in b]
    (block,) = yaml_blocks
    first, rest = block.split("\n", 1)
    assert first == "# configs/sweeps/example.yaml"
    text = (ROOT / "configs/sweeps/example.yaml").read_text()
    assert yaml.safe_load(rest) == yaml.safe_load(text)
    from cdsim.sweep import load_sweep

    assert len(load_sweep(ROOT / "configs/sweeps/example.yaml").members) == 6


def test_the_readme_initial_fragment_uses_the_schema_keys():
    from cdsim.config import INITIAL_KEYS

    (block,) = [b for lang, b in blocks() if lang == "yaml" and b.startswith("initial:")]
    assert set(yaml.safe_load(block)["initial"]) <= set(INITIAL_KEYS)


def test_every_readme_command_block_runs(tmp_path):
    d = _tree(tmp_path)
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    ran, skipped = 0, []
    for lang, block in blocks():
        if lang not in ("bash", "python"):
            continue
        if block.startswith(SKIPPED):
            skipped.append(next(k for k in SKIPPED if block.startswith(k)))
            continue
        if lang == "python":
            code = block.replace('"runs/disks.h5"', repr(str(d / "runs/disks.h5")))
            exec(compile(code, "README.md", "exec"), {"k": 0})  # noqa: S102
            ran += 1
            continue
        for line in block.splitlines():
            args = shlex.split(line, comments=True)
            if not args:
                continue
            p = subprocess.run(args, cwd=d, env=env, capture_output=True, text=True,
                               timeout=TIMEOUT)  # fmt: skip
            assert p.returncode == 0, (line, p.stderr[-2000:])
            assert "Traceback" not in p.stderr, (line, p.stderr[-2000:])
            ran += 1
    assert sorted(skipped) == sorted(SKIPPED)
    assert ran >= 13
    # what the comments say the commands write
    for path in (
        "runs/pentagons.h5", "runs/disks.h5", "runs/pentagons-analysis/curves.csv",
        "figures/fig2_q_over_p.png", "runs/pentagons-figures/fig2_q_over_p.pdf",
        "runs/pentagons-vtk/grains.pvd", "runs/pentagons-shear.gif",
        "runs/sweeps/example/manifest.csv", "runs/sweeps/example/ensemble.csv",
        "runs/sweeps/example-eq0.1/ensemble.csv",
    ):  # fmt: skip
        assert (d / path).is_file(), path
    import pandas as pd

    man = pd.read_csv(d / "runs/sweeps/example/manifest.csv")
    assert len(man) == 6 and set(man["status"]) == {"complete"}

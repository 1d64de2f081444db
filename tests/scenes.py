"""The tests' scenes, each written once: small scenes built with the engine's Python API,
and config scenes (YAML text) from configs/examples/ or this module, with dotted-key
overrides (a sweep's ``set:``, :func:`cdsim.config.apply_overrides`) and deletions."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from specs import specs

from cdsim.config import apply_overrides, key_parts, list_index, load_config, load_yaml
from cdsim.engine.model import WALL_FORCE, make_data, make_model
from cdsim.engine.shapes import SHAPE_DISK, SHAPE_POLYGON
from cdsim.engine.simulate import step
from cdsim.run import run_config
from scripts.stress.scenes import square_lattice

EXAMPLES = Path(__file__).resolve().parents[1] / "configs" / "examples"

# A generated sample of 40 disks compacted, then sheared to eq = 0.005: a whole run of both
# box stages in a few seconds (the tests of runs, resumes, starts from a record, sweeps).
BOX = """\
name: tiny-box
seed: 5
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 40
  size_classes:
    - {diameter: 0.025, fraction: 0.6}
    - {diameter: 0.03, fraction: 0.4}
solver: {dt: 1.0e-3, tolerance: 1.0e-4, max_iterations: 2000, gap_recovery_time: 0.05}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 2.0
    until: {kinetic_energy: 1.0e-5, stress_error: 0.02, checks: 2, check_every: 10}
  - name: shear
    kind: biaxial
    confining_stress: 1.0e4
    velocity: 0.01
    until: {eq: 0.005}
output: {every: 5}
"""


# The size classes of the study's samples (configs/small/*.yaml): diameters d, 1.5 d, 2 d.
STUDY_SIZES = [
    {"diameter": 0.025, "fraction": 0.5},
    {"diameter": 0.0375, "fraction": 0.34},
    {"diameter": 0.05, "fraction": 0.16},
]

# Two equilibrium tests of a compaction (an isotropic stage's until:): one a few tens of
# grains meet within a few hundred steps, and one only a packing well at rest meets.
LOOSE_EQUILIBRIUM = {"kinetic_energy": 1.0e-4, "stress_error": 0.05, "checks": 1,
                     "check_every": 10}  # fmt: skip
TIGHT_EQUILIBRIUM = {"kinetic_energy": 1.0e-7, "stress_error": 0.005, "checks": 5,
                     "check_every": 20}  # fmt: skip

DELETE = object()  # an override's value that deletes the key (a config without it)


def scene(base: str, overrides: dict[str, Any] | None = None) -> str:
    """YAML text of a config scene (``base``: YAML text, or the name of a file of
    configs/examples/) with dotted-key overrides (``{"output.every": 2}``; the value
    DELETE deletes the key)."""
    if "\n" not in base:
        base = (EXAMPLES / f"{base}.yaml").read_text()
    if not overrides:
        return base
    return yaml.safe_dump(edited(load_yaml(base), overrides), sort_keys=False)


def edited(data: Mapping, overrides: dict[str, Any]) -> dict:
    """A copy of the config mapping ``data`` with each dotted key of ``overrides`` set in
    turn (as :func:`cdsim.config.apply_overrides` sets it), or deleted where its value is
    DELETE (in a list a segment is an index, or for ``stages`` a stage's name)."""
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        if value is not DELETE:
            out = apply_overrides(out, {key: copy.deepcopy(value)})
            continue
        *path, last = key_parts(key)
        node: Any = out
        for part in path:
            node = node[list_index(node, part, key) if isinstance(node, list) else part]
        del node[list_index(node, last, key) if isinstance(node, list) else last]
    return out


def run_scene(text: str, directory: Path, name: str = "tiny", out: Path | None = None) -> Path:
    """Run the config ``text``, written as directory/<name>.yaml, quietly into ``out``
    (default directory/<name>.h5); the run file's path."""
    cfg = directory / f"{name}.yaml"
    cfg.write_text(text)
    return run_config(load_config(cfg), out or directory / f"{name}.h5", quiet=True)


def on_wall(diameter, y, *, x=None, sides=None, angle=None, wall="floor", normal=(0.0, 1.0),
            gravity=(0.0, -9.81), mu=0.4, **keys):  # fmt: skip
    """Grains over one fixed wall through the origin (a floor, or a slope under tilted
    gravity): disks, or regular polygons where ``sides`` > 0; positions (x default 0) and
    angles (default 0); friction ``mu`` between grains and with the wall; ``keys``: more
    keywords of :func:`specs` (solver settings, or a friction of their own)."""
    n = len(diameter)
    sides = np.zeros(n, dtype=int) if sides is None else np.asarray(sides)
    model = make_model(
        shape=np.where(sides > 0, SHAPE_POLYGON, SHAPE_DISK),
        sides=sides,
        diameter=diameter,
        density=2600.0,
        wall_name=(wall,),
        wall_normal=[normal],
        **specs(**{"gravity": gravity, "grain_grain": mu, "grain_wall": mu, **keys}),
    )
    x = np.zeros(n) if x is None else x
    return model, make_data(model, x=x, y=y, angle=angle, wall_point=[[0.0, 0.0]])


def disk_column(n=10, d=0.025, mu=0.4, dt=1e-3, tol=1e-6, relaxation=1.0):
    """n equal disks stacked on a floor at y = 0 under gravity."""
    y = d / 2 + d * np.arange(n)
    return on_wall(np.full(n, d), y, mu=mu, dt=dt, tolerance=tol, relaxation=relaxation)


def disk_box(n=200, seed=0, mu=0.4, dt=1e-3, speed=0.5, ratio=2.0, tol=1e-5, box=None):
    """Random polydisperse disks with random velocities in a closed fixed box, no gravity."""
    rng = np.random.default_rng(seed)
    dmin = 0.02
    pitch = dmin * ratio * 1.05
    x, y, side = square_lattice(n, pitch)
    L = side * pitch if box is None else box
    diam = rng.uniform(dmin, dmin * ratio, n)
    walls = ("bottom", "top", "left", "right")
    normals = [[0, 1], [0, -1], [1, 0], [-1, 0]]
    points = [[0, 0], [0, L], [0, 0], [L, 0]]
    model = make_model(
        shape=np.zeros(n),
        sides=np.zeros(n),
        diameter=diam,
        density=2600.0,
        wall_name=walls,
        wall_normal=normals,
        **specs(dt=dt, grain_grain=mu, grain_wall=mu, tolerance=tol),
    )
    v = rng.normal(size=(n, 2)) * speed
    data = make_data(model, x=x, y=y, vx=v[:, 0], vy=v[:, 1], omega=rng.normal(size=n) * 5,
                     wall_point=points)  # fmt: skip
    return model, data


def dense_disk_box(side=30, seed=4, top_force=0.0):
    """side x side disks on a square lattice, nearly touching, in a box, with random velocities.

    top_force > 0: the top and right walls are driven by that force (N) instead of fixed
    (the right one then touches both parts, the top one part 1 only).
    """
    rng = np.random.default_rng(seed)
    n = side * side
    pitch = 0.02
    gx, gy = np.meshgrid(np.arange(side), np.arange(side))
    length = side * pitch
    model = make_model(
        shape=np.zeros(n),
        sides=np.zeros(n),
        diameter=pitch * rng.uniform(0.985, 1.0, n),
        density=2600.0,
        wall_name=("bottom", "top", "left", "right"),
        wall_normal=[[0, 1], [0, -1], [1, 0], [-1, 0]],
        wall_mode=[0, WALL_FORCE if top_force else 0, 0, WALL_FORCE if top_force else 0],
        wall_mass=[0, 5.0, 0, 5.0],
        **specs(grain_grain=0.4, grain_wall=0.4, tolerance=1e-6, threads=2),
    )
    data = make_data(
        model, x=(gx.ravel() + 0.5) * pitch, y=(gy.ravel() + 0.5) * pitch,
        vx=rng.normal(size=n) * 0.05, vy=rng.normal(size=n) * 0.05,
        wall_point=[[0, 0], [0, length], [0, 0], [length, 0]],
        wall_force=[0, top_force, 0, top_force],
    )  # fmt: skip
    for _ in range(5):
        step(model, data)
    return model, data


def piston_box(n=100, seed=1, force=50.0, wall_mass=10.0, dt=1e-3):
    """Disks in a box whose top wall is pushed down by a constant force."""
    rng = np.random.default_rng(seed)
    pitch = 0.03
    x, y, side = square_lattice(n, pitch)
    L = side * pitch
    diam = rng.uniform(0.02, 0.028, n)
    model = make_model(
        shape=np.zeros(n),
        sides=np.zeros(n),
        diameter=diam,
        density=2600.0,
        wall_name=("bottom", "top", "left", "right"),
        wall_normal=[[0, 1], [0, -1], [1, 0], [-1, 0]],
        wall_mode=[0, WALL_FORCE, 0, 0],
        wall_mass=[0, wall_mass, 0, 0],
        **specs(dt=dt, grain_grain=0.4, grain_wall=0.0, tolerance=1e-5),
    )
    data = make_data(model, x=x, y=y, wall_point=[[0, 0], [0, L + 0.01], [0, 0], [L, 0]],
                     wall_force=[0, force, 0, 0])  # fmt: skip
    return model, data

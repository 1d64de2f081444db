"""Runs that start from a record of another run (the config's ``initial:`` key).

One compaction can feed many shears (another confining stress, friction, loading
rate or time step) and a sweep can shear one packing many times. The start is the
record's complete engine state (what ``--resume`` restores: positions, angles,
velocities and spins of the grains, the walls' positions, velocities and forces,
and the contact impulses with their keys, so the first solve is warm-started as in
the run itself) together with the source run's grains (shape, sides, diameter) and
wall masses. The clock (time and step number) continues from the record, so a
compaction run then a shear run started from its last record write, bit for bit,
the shear records of one run doing both (tests/test_initial.py).

Only runs of a generated box sample (walls left, right, bottom, top) can be started
from. ``perturb: EPS`` moves every grain by EPS times its diameter in a direction
drawn uniformly (numpy's default_rng seeded by the config's ``seed``): twins of one
start, for ensembles of one packing. The new config's density, friction and solver
apply from the first step on.

The run file of such a run records where it started in ``meta["initial"]``: the
source path, the sha256 of its bytes (:func:`file_sha256`, computed once when the run
begins, not on a resume or a check), its config hash, the record index, its step, time
and stage, and the perturbation.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdsim.config import Config, ConfigError, parse_text

BOX_WALL_NAMES = ("left", "right", "bottom", "top")


@dataclass
class InitialStart:
    """What a run started from another run's record needs (shapes (N,) unless said)."""

    body_shape: np.ndarray  # int8 codes (cdsim.engine.shapes)
    body_sides: np.ndarray
    body_diameter: np.ndarray  # m
    state: dict[str, np.ndarray]  # the record's engine state (cdsim.protocol.scene.engine_state)
    wall_mass: np.ndarray  # (4,) kg, the masses box stages give their force-driven walls
    mean_diameter: float  # m, by number
    loose_solid_fraction: float  # of the source run's generated sample
    provenance: dict  # for the run file's meta["initial"] (cdsim.run adds the sha256)


def file_sha256(path: Path, chunk: int = 1 << 22) -> str:
    """sha256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _record_index(run, record: int | str) -> int:  # noqa: ANN001
    n = len(run)
    if n == 0:
        raise ConfigError("initial.run", f"{run.path}: the run file has no records yet")
    if record == "last":
        return n - 1
    if isinstance(record, int):
        k = record + n if record < 0 else record
        if not 0 <= k < n:
            raise ConfigError(
                "initial.record", f"record {record} out of range: the run file has {n} records"
            )
        return k
    stages = run.steps["stage"].to_numpy().astype(str)
    hits = np.flatnonzero(stages == record)
    if hits.size == 0:
        names = ", ".join(dict.fromkeys(stages)) or "none"
        raise ConfigError(
            "initial.record",
            f"no stage {record!r} in {run.path}; allowed: last, an integer or one of its "
            f"stages ({names})",
        )
    return int(hits[-1])


def _source_wall_mass(run) -> np.ndarray:  # noqa: ANN001
    """The wall masses the source run's box stages used."""
    if "wall_mass" in run.meta:
        return np.asarray(run.meta["wall_mass"], float)
    # a run file written before meta held them: the source config's generated box
    from cdsim.protocol.generate import box_wall_mass, config_sample

    source = parse_text(run.config_text)
    return box_wall_mass(source, config_sample(source))


def load_initial(config: Config) -> InitialStart:
    """Read the record of ``config.initial``; raises ConfigError naming the key at fault."""
    from cdsim.io import RunFileError, read_run

    spec = config.initial
    path = config.initial_path
    if spec is None or path is None:
        raise ValueError("the config has no initial key")
    if not path.is_file():
        raise ConfigError("initial.run", f"no such run file: {path}")
    try:
        with read_run(path) as run:
            k = _record_index(run, spec.record)
            names = tuple(run.static["wall_name"].astype(str).tolist())
            if names != BOX_WALL_NAMES:
                raise ConfigError(
                    "initial.run",
                    f"{path}: its walls ({', '.join(names) or 'none'}) are not a generated box "
                    f"({', '.join(BOX_WALL_NAMES)}); only a run of a generated sample can be "
                    "started from",
                )
            state = run.state(k)
            if "body_x" not in state:
                raise ConfigError("initial.record", f"{path}: record {k} holds no engine state")
            row = run.steps.iloc[k]
            wall_mass = (
                np.full(4, spec.wall_mass) if spec.wall_mass is not None else _source_wall_mass(run)
            )
            start = InitialStart(
                body_shape=np.asarray(run.static["body_shape"]),
                body_sides=np.asarray(run.static["body_sides"]),
                body_diameter=np.asarray(run.static["body_diameter"], float),
                state=state,
                wall_mass=wall_mass,
                mean_diameter=float(np.mean(run.static["body_diameter"])),
                loose_solid_fraction=float(run.meta.get("loose_solid_fraction", float("nan"))),
                provenance={
                    "run": str(spec.run),
                    "config_hash": run.attrs.get("config_hash", ""),
                    "record": k,
                    "step": int(row["step"]),
                    "time": float(row["time"]),
                    "stage": str(row["stage"]),
                    "perturb": spec.perturb,
                },
            )
    except RunFileError as exc:
        raise ConfigError("initial.run", str(exc)) from None
    if spec.perturb > 0.0:
        perturb_positions(start.state, start.body_diameter, spec.perturb, config.seed)
    return start


def perturb_positions(state: dict, diameter: np.ndarray, eps: float, seed: int) -> None:
    """Move grain i by eps * diameter[i] along a uniformly drawn direction (in place)."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * np.pi, diameter.size)
    state["body_x"] = state["body_x"] + eps * diameter * np.cos(angle)
    state["body_y"] = state["body_y"] + eps * diameter * np.sin(angle)

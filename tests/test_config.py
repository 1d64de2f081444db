"""Tests of cdsim.config: the config format, its defaults and its error messages."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

import pytest
from scenes import BOX, DELETE, STUDY_SIZES, edited, scene

from cdsim.config import (
    DEFAULT_CHECK_EVERY,
    DEFAULT_CHECKS,
    DEFAULT_KINETIC_ENERGY,
    DEFAULT_STRESS_ERROR,
    BiaxialUntil,
    BodySpec,
    Config,
    ConfigError,
    Drive,
    FreeStage,
    IsotropicUntil,
    OutputSpec,
    SizeClass,
    SolverSpec,
    WallSpec,
    config_hash,
    load_config,
    load_yaml,
    parse_config,
    parse_text,
)

ROOT = Path(__file__).resolve().parents[1]

# The example of docs/contract.md ("Scenes with explicit bodies (core)"), verbatim.
CONTRACT_EXAMPLE = """\
name: disk-column                 # free text
seed: 1                           # optional, default 0
gravity: [0.0, -9.81]             # m/s^2, default [0, 0]
density: 2600.0                   # kg/m^3
friction: {grain_grain: 0.4, grain_wall: 0.0}
walls:                            # infinite straight lines; grains stay on the side the normal points to
  - {name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}      # fixed unless it has a drive
bodies:
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0125]}
  - {shape: polygon, sides: 5, diameter: 0.025, position: [0.1, 0.0101127], angle: 0.3141592654, velocity: [0.0, 0.0], omega: 0.0}
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 10000, theta: 0.5}
stages:
  - {name: settle, kind: free, duration: 0.5}                 # seconds of simulated time
output: {every: 10}               # record every 10th step, and always the last step of each stage
"""  # noqa: E501

# A generated sample of pentagons with only the keys a sample scene needs, the rest at
# their defaults: tests/scenes.py's BOX with the study's size classes, minimal stages.
SAMPLE_EXAMPLE = scene(BOX, {
    "name": "small-pentagons", "seed": 3, "sample.shape": "polygon", "sample.sides": 5,
    "sample.count": 400, "sample.size_classes": STUDY_SIZES, "solver": {"dt": 1.0e-3},
    "stages": [{"name": "compact", "kind": "isotropic", "confining_stress": 1.0e4},
               {"name": "shear", "kind": "biaxial", "confining_stress": 1.0e4,
                "until": {"eq": 0.4}}],
    "output": DELETE,
})  # fmt: skip

BASES = {"bodies": load_yaml(CONTRACT_EXAMPLE), "sample": load_yaml(SAMPLE_EXAMPLE)}


def _mutated(base: str, key_path: str, value: Any) -> dict:
    """A copy of BASES[base] with ``key_path`` (a.b[1].c) set to value, or deleted (DELETE)."""
    return edited(BASES[base], {key_path: value})


def _error(data: Any) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    return info.value


# --- valid configs -----------------------------------------------------------------
def test_contract_example_parses() -> None:
    config = parse_text(CONTRACT_EXAMPLE)
    assert config.name == "disk-column"
    assert config.seed == 1
    assert config.gravity == (0.0, -9.81)
    assert config.density == 2600.0
    assert (config.friction.grain_grain, config.friction.grain_wall) == (0.4, 0.0)
    assert config.walls == (WallSpec("floor", (0.0, 0.0), (0.0, 1.0)),)
    assert config.bodies == (
        BodySpec("disk", 0.025, (0.0, 0.0125)),
        BodySpec("polygon", 0.025, (0.1, 0.0101127), 5, 0.3141592654, (0.0, 0.0), 0.0),
    )
    assert config.sample is None and not config.generated
    assert config.solver == SolverSpec(1.0e-3, 1.666e-4, 10000, 0.5)
    assert config.stages[0].name == "settle" and config.stages[0].duration == 0.5
    assert config.output.every == 10
    assert config.text == CONTRACT_EXAMPLE


def test_contract_example_matches_contract_file() -> None:
    contract = ROOT / "docs" / "contract.md"
    blocks = re.findall(r"```yaml\n(.*?)```", contract.read_text(), flags=re.S)
    assert blocks and blocks[0] == CONTRACT_EXAMPLE


def test_load_config_keeps_text_and_source(tmp_path: Path) -> None:
    file = tmp_path / "my-scene.yaml"
    file.write_text(CONTRACT_EXAMPLE)
    config = load_config(file)
    assert config.text == CONTRACT_EXAMPLE
    assert config.source == str(file)
    assert config.stem == "my-scene"


def test_example_configs_parse() -> None:
    sweeps = ROOT / "configs" / "sweeps"  # sweep files there, their base configs in bases/
    files = sorted(f for f in (ROOT / "configs").rglob("*.yaml") if f.parent != sweeps)
    assert ROOT / "configs" / "examples" / "disk-column.yaml" in files
    for file in files:
        config = load_config(file)
        assert config.stages, file


def test_the_sweep_files_and_all_their_members_are_valid() -> None:
    from cdsim.sweep import load_sweep

    files = sorted((ROOT / "configs" / "sweeps").glob("*.yaml"))
    assert files
    for file in files:
        sweep = load_sweep(file)
        assert sweep.members and not sweep.invalid, (file, sweep.invalid[:1])


def test_disk_column_example() -> None:
    config = load_config(ROOT / "configs" / "examples" / "disk-column.yaml")
    assert len(config.bodies) == 10
    assert {b.diameter for b in config.bodies} == {0.025}
    assert config.gravity == (0.0, -9.81)
    assert [(s.kind, s.duration) for s in config.stages] == [("free", 0.5)]


def test_defaults_bodies_scene() -> None:
    data = {
        "name": "minimal",
        "density": 2600,
        "friction": {"grain_grain": 0.4, "grain_wall": 0},
        "bodies": [{"shape": "disk", "diameter": 0.01, "position": [0, 0]}],
        "solver": {"dt": 0.001},
        "stages": [{"name": "s", "kind": "free", "duration": 1}],
    }
    config = parse_config(data)
    assert config.seed == 0
    assert config.gravity == (0.0, 0.0)
    assert config.walls == ()
    assert config.bodies == (BodySpec("disk", 0.01, (0.0, 0.0), 0, 0.0, (0.0, 0.0), 0.0),)
    assert config.solver == SolverSpec(0.001, 1.666e-4, 10000, 0.5, "quad", None, None)
    assert config.output == OutputSpec(10, True, True, True)
    assert config.stages[0].every is None and isinstance(config.stages[0], FreeStage)
    # ints are accepted where floats are expected, and become floats
    assert type(config.density) is float and type(config.friction.grain_wall) is float
    assert type(config.stages[0].duration) is float
    # without text, a YAML dump of the data stands in for it, and parses the same
    assert config_hash(parse_text(config.text)) == config_hash(config)
    assert config.stem == "minimal"


def test_defaults_generated_sample() -> None:
    config = parse_config(BASES["sample"])
    sample = config.sample
    assert config.generated and config.bodies is None and config.walls == ()
    assert (sample.shape, sample.sides, sample.count) == ("polygon", 5, 400)
    assert sample.size_classes == (
        SizeClass(0.025, 0.5),
        SizeClass(0.0375, 0.34),
        SizeClass(0.05, 0.16),
    )
    assert (sample.aspect_ratio, sample.packing_fraction) == (2.0, None)
    assert sample.wall_mass is None and sample.angle is None  # auto, random
    compact, shear = config.stages
    assert compact.max_duration == 20.0
    assert compact.until == IsotropicUntil(
        kinetic_energy=DEFAULT_KINETIC_ENERGY,
        stress_error=DEFAULT_STRESS_ERROR,
        checks=DEFAULT_CHECKS,
        check_every=DEFAULT_CHECK_EVERY,
    )
    assert (DEFAULT_KINETIC_ENERGY, DEFAULT_STRESS_ERROR, DEFAULT_CHECKS) == (1e-6, 0.01, 10)
    assert DEFAULT_CHECK_EVERY == 50
    assert (shear.velocity, shear.max_duration, shear.until) == (0.01, None, BiaxialUntil(eq=0.4))


def test_explicit_values_generated_sample() -> None:
    data = _mutated("sample", "sample.wall_mass", 12.5)
    data["sample"].update(angle=0.1, aspect_ratio=1.5, packing_fraction=0.25)
    data["stages"][0].update(
        max_duration=5, every=3, until={"kinetic_energy": 1e-5, "checks": 2, "check_every": 7}
    )
    data["stages"][1].update(velocity=0.02, max_duration=30.0, until={"e1": 0.2})
    data["stages"].append(
        {"name": "hold", "kind": "biaxial", "confining_stress": 1, "until": {"duration": 2}}
    )
    config = parse_config(data)
    assert (config.sample.wall_mass, config.sample.angle) == (12.5, 0.1)
    assert config.sample.packing_fraction == 0.25
    compact, shear, hold = config.stages
    assert compact.until == IsotropicUntil(
        kinetic_energy=1e-5, stress_error=0.01, checks=2, check_every=7
    )
    assert (compact.every, compact.max_duration) == (3, 5.0)
    assert shear.until == BiaxialUntil(e1=0.2) and shear.max_duration == 30.0
    assert hold.until == BiaxialUntil(duration=2.0)
    data["sample"].update(wall_mass="auto", angle="random")
    assert parse_config(data).sample.wall_mass is None


def test_walls_normalised_and_drives() -> None:
    data = _mutated("bodies", "walls", [])
    data["walls"] = [
        {"name": "floor", "point": [0, 0], "normal": [0, 2]},
        {"name": "slope", "point": [0, -1], "normal": [3, 4], "drive": {"velocity": [0, 1]}},
        {"name": "piston", "point": [0, 1], "normal": [0, -1], "drive": {"force": 5}, "mass": 2},
    ]
    floor, slope, piston = parse_config(data).walls
    assert floor.normal == (0.0, 1.0) and floor.drive is None and floor.mass is None
    assert slope.normal == pytest.approx((0.6, 0.8)) and slope.drive == Drive(velocity=(0.0, 1.0))
    assert piston.drive == Drive(force=5.0) and piston.mass == 2.0


def test_null_means_default_only_for_optional_keys() -> None:
    data = _mutated("bodies", "solver.alert", None)
    data["solver"]["verlet_skin"] = None
    data["walls"][0]["drive"] = None
    solver = parse_config(data).solver
    assert solver.alert is None and solver.verlet_skin is None
    error = _error(_mutated("bodies", "solver.tolerance", None))
    assert error.path == "solver.tolerance" and "must be a number > 0, got null" in error.message


def test_overlapping_bodies_are_legal() -> None:
    data = _mutated("bodies", "bodies[1].position", [0.005, 0.0125])
    assert len(parse_config(data).bodies) == 2


def test_frozen_tuples_and_hash(tmp_path: Path) -> None:
    config = parse_config(BASES["bodies"], CONTRACT_EXAMPLE)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.seed = 2  # type: ignore[misc]
    assert isinstance(config.bodies, tuple) and isinstance(config.bodies[0].position, tuple)
    digest = config_hash(config)
    assert re.fullmatch(r"[0-9a-f]{64}", digest)
    # comments and file name do not matter; values do
    other = tmp_path / "renamed.yaml"
    other.write_text("# another comment\n" + CONTRACT_EXAMPLE)
    assert config_hash(load_config(other)) == digest
    assert config_hash(parse_config(_mutated("bodies", "seed", 2))) != digest
    # two threads sweep in another order (two parts): other numbers, another hash
    two = parse_config(_mutated("bodies", "solver.threads", 2))
    assert two.solver.threads == 2 and config.solver.threads == 1
    assert config.solver.gap_recovery_time == 0.0
    rec = parse_config(_mutated("bodies", "solver.gap_recovery_time", 0.5))
    assert rec.solver.gap_recovery_time == 0.5
    assert config_hash(rec) != digest
    wide = parse_config(_mutated("bodies", "solver.parallel_tolerance", 0.02))
    assert wide.solver.parallel_tolerance == 0.02 and config_hash(wide) != digest
    # an option added later, at its neutral value, is left out of the hash: the canonical
    # JSON of the config without it (what a run file written before it existed holds)
    assert config.solver.gap_recovery == "position"
    velocity = parse_config(_mutated("bodies", "solver.gap_recovery", "velocity"))
    assert velocity.solver.gap_recovery == "velocity" and config_hash(velocity) != digest
    canon = dataclasses.asdict(config)
    del canon["text"], canon["source"], canon["initial"]  # initial: None, added later
    del canon["solver"]["gap_recovery_time"], canon["solver"]["gap_recovery"]
    del canon["solver"]["gap_recovery_slop"], canon["solver"]["parallel_tolerance"]
    del canon["solver"]["warm_start"], canon["solver"]["open_gap_term"]
    del canon["solver"]["edge_edge_points"], canon["solver"]["method"]
    # a stage as every run file's hash has seen it: all stage keys, None where its kind
    # has none (relaxation_time at its default), stress_control_from left out at None
    canon["stages"] = [
        {"name": st.name, "kind": "free", "duration": st.duration, "confining_stress": None,
         "velocity": None, "max_duration": None, "until": None, "every": st.every,
         "strain_rate": None, "relaxation_time": 0.01}
        for st in config.stages
    ]  # fmt: skip
    blob = json.dumps(canon, sort_keys=True, separators=(",", ":"), allow_nan=False)
    assert hashlib.sha256(blob.encode()).hexdigest() == digest
    sample = parse_config(BASES["sample"])
    assert sample.stages[0].relaxation_time == 0.01
    off = parse_config(_mutated("sample", "stages[0].relaxation_time", 0))
    assert off.stages[0].relaxation_time == 0.0
    # the stage key added later: absent and at 0.9 (what every older run file did) hash
    # alike; another fraction is another config
    assert sample.stages[0].stress_control_from == 0.9
    assert not hasattr(sample.stages[1], "stress_control_from")  # the biaxial stage has none
    same = parse_config(_mutated("sample", "stages[0].stress_control_from", 0.9))
    early = parse_config(_mutated("sample", "stages[0].stress_control_from", 0.1))
    assert early.stages[0].stress_control_from == 0.1
    assert config_hash(same) == config_hash(sample) != config_hash(early)
    assert config_hash(two) != digest
    # the scatter benchmark's switches: at their defaults (given or not) the hash of a
    # config without them, any other value another config
    for key, neutral, other in (("warm_start", True, False), ("open_gap_term", True, False),
                                ("edge_edge_points", 2, 1)):  # fmt: skip
        given = parse_config(_mutated("bodies", f"solver.{key}", neutral))
        changed = parse_config(_mutated("bodies", f"solver.{key}", other))
        assert getattr(config.solver, key) == neutral and getattr(changed.solver, key) == other
        assert config_hash(given) == digest != config_hash(changed)
    slop = parse_config(_mutated("bodies", "solver.gap_recovery_slop", 1e-4))
    assert config.solver.gap_recovery_slop == 0.0 and slop.solver.gap_recovery_slop == 1e-4
    assert config_hash(slop) != digest


def test_a_slop_needs_the_position_projection() -> None:
    """solver.gap_recovery_slop acts on the projection only: with the velocity bias it is
    refused, naming the key and the method."""
    data = _mutated("sample", "solver.gap_recovery_slop", 1e-4)
    data["solver"]["gap_recovery"] = "velocity"
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert "solver.gap_recovery_slop" in str(err.value)
    assert "position only" in str(err.value) and "velocity" in str(err.value)
    data["solver"]["gap_recovery"] = "position"
    assert parse_config(data).solver.gap_recovery_slop == 1e-4


def test_float_without_dot_and_yaml_quirks(tmp_path: Path) -> None:
    file = tmp_path / "c.yaml"
    file.write_text(CONTRACT_EXAMPLE.replace("dt: 1.0e-3", "dt: 1e-3").replace("2600.0", "26e2"))
    config = load_config(file)
    assert config.solver.dt == 1e-3 and config.density == 2600.0


def test_config_error_str() -> None:
    error = ConfigError("stages[1].confining_stress", "must be a number > 0, got -1.0")
    assert str(error) == "stages[1].confining_stress: must be a number > 0, got -1.0"
    assert (error.path, error.message) == ("stages[1].confining_stress", error.message)
    assert str(ConfigError("", "empty file")) == "empty file"


# --- exact messages ----------------------------------------------------------------
def test_exact_messages() -> None:
    error = _error(_mutated("bodies", "walls[0].nromal", [0, 1]))
    assert str(error) == (
        "walls[0].nromal: unknown key; allowed keys: name, point, normal, drive, mass"
    )
    error = _error(_mutated("sample", "stages[1].confining_stress", -1.0))
    assert str(error) == "stages[1].confining_stress: must be a number > 0, got -1.0"
    error = _error(_mutated("bodies", "gravity", [0, -9.81, 0]))
    assert (
        str(error) == "gravity: must be a list of 2 numbers [x, y], got [0, -9.81, 0] (a list of 3)"
    )


# --- bad inputs: (base, key path to change, new value, error path, message parts) --------
BAD = [
    # unknown keys, at the top, nested and in lists
    ("bodies", "colour", "red", "colour", ["unknown key", "allowed keys: name, seed, gravity"]),
    ("bodies", "friction.static", 0.5, "friction.static", ["allowed keys: grain_grain, grain_wa"]),
    ("bodies", "bodies[1].spin", 1.0, "bodies[1].spin", ["allowed keys: shape, diameter, posit"]),
    ("bodies", "solver.omega", 1.0, "solver.omega", ["allowed keys: dt, tolerance"]),
    ("bodies", "output.forces", True, "output.forces", ["allowed keys: every, contacts"]),
    ("bodies", "walls[0].drive", {"velocity": [0, 0], "spin": 1}, "walls[0].drive.spin",
     ["allowed keys: velocity, force"]),
    ("bodies", "stages[0].confining_stress", 1.0, "stages[0].confining_stress",
     ["unknown key for kind: free", "allowed keys: name, kind, duration, every"]),
    ("sample", "sample.size_classes[1].weight", 1, "sample.size_classes[1].weight",
     ["allowed keys: diameter, fraction"]),
    ("sample", "sample.box", 1, "sample.box", ["allowed keys: shape, sides, count, size_classes"]),
    ("sample", "stages[0].velocity", 0.01, "stages[0].velocity",
     ["unknown key for kind: isotropic",
      "max_duration, strain_rate, relaxation_time, stress_control_from, until, every"]),
    ("sample", "stages[0].until", {"eq": 0.4}, "stages[0].until.eq",
     ["allowed keys: kinetic_energy, stress_error, checks, check_every"]),
    ("sample", "stages[1].until", {"ep": 0.4}, "stages[1].until.ep",
     ["allowed keys: eq, e1, duration"]),
    # missing required keys
    ("bodies", "name", DELETE, "name", ["missing required key", "a non-empty string"]),
    ("bodies", "density", DELETE, "density", ["missing required key", "a number > 0"]),
    ("bodies", "friction", DELETE, "friction", ["missing", "keys grain_grain, grain_wall"]),
    ("bodies", "friction.grain_wall", DELETE, "friction.grain_wall", ["missing", "number >= 0"]),
    ("bodies", "solver", DELETE, "solver", ["missing required key", "dt"]),
    ("bodies", "solver.dt", DELETE, "solver.dt", ["missing required key", "a number > 0"]),
    ("bodies", "stages", DELETE, "stages", ["missing required key", "non-empty list"]),
    ("bodies", "walls[0].name", DELETE, "walls[0].name", ["missing", "non-empty string"]),
    ("bodies", "walls[0].normal", DELETE, "walls[0].normal", ["missing", "list of 2 numbers"]),
    ("bodies", "bodies[0].shape", DELETE, "bodies[0].shape", ["missing", "one of disk, polygon"]),
    ("bodies", "bodies[0].diameter", DELETE, "bodies[0].diameter", ["missing", "number > 0"]),
    ("bodies", "bodies[0].position", DELETE, "bodies[0].position", ["missing", "2 numbers"]),
    ("bodies", "bodies[1].sides", DELETE, "bodies[1].sides", ["missing", "integer in [3, 32]"]),
    ("bodies", "stages[0].kind", DELETE, "stages[0].kind",
     ["missing", "one of free, isotropic, biaxial"]),
    ("bodies", "stages[0].name", DELETE, "stages[0].name", ["missing", "non-empty string"]),
    ("bodies", "stages[0].duration", DELETE, "stages[0].duration", ["missing", "number > 0"]),
    ("bodies", "bodies", DELETE, "", ["exactly one of bodies", "or initial"]),
    ("sample", "sample.count", DELETE, "sample.count", ["missing", "integer >= 1"]),
    ("sample", "sample.shape", DELETE, "sample.shape", ["missing", "one of disk, polygon"]),
    ("sample", "sample.size_classes", DELETE, "sample.size_classes", ["missing", "diameter"]),
    ("sample", "sample.size_classes[0].fraction", DELETE, "sample.size_classes[0].fraction",
     ["missing", "in (0, 1]"]),
    ("sample", "stages[0].confining_stress", DELETE, "stages[0].confining_stress",
     ["missing", "number > 0"]),
    ("sample", "stages[1].until", DELETE, "stages[1].until", ["missing", "exactly one of eq"]),
    # wrong types
    ("bodies", "density", "heavy", "density", ["must be a number > 0, got 'heavy' (a string)"]),
    ("bodies", "density", True, "density", ["must be a number > 0, got true (a boolean)"]),
    ("bodies", "density", math.inf, "density", ["must be a number > 0, got inf"]),
    ("bodies", "density", [2600], "density", ["must be a number > 0"]),
    ("bodies", "name", 12, "name", ["must be a non-empty string, got 12"]),
    ("bodies", "name", "", "name", ["must be a non-empty string"]),
    ("bodies", "seed", 1.5, "seed", ["must be an integer >= 0, got 1.5"]),
    ("bodies", "seed", True, "seed", ["must be an integer >= 0"]),
    ("bodies", "seed", -1, "seed", ["must be an integer >= 0, got -1"]),
    ("bodies", "gravity", "down", "gravity", ["list of 2 numbers [x, y]"]),
    ("bodies", "bodies[0].position", [0.0, "a"], "bodies[0].position", ["list of 2 numbers"]),
    ("bodies", "bodies[0].velocity", [True, 0], "bodies[0].velocity", ["list of 2 numbers"]),
    ("bodies", "walls[0].point", [0.0], "walls[0].point", ["list of 2 numbers", "a list of 1"]),
    ("bodies", "bodies[1].angle", "pi", "bodies[1].angle", ["must be a number"]),
    ("bodies", "bodies[0].omega", None, "bodies[0].omega", ["must be a number, got null"]),
    ("bodies", "friction", 0.4, "friction", ["must be a mapping with keys grain_grain"]),
    ("bodies", "solver", [1e-3], "solver", ["must be a mapping with keys dt"]),
    ("bodies", "output", 10, "output", ["must be a mapping with keys every"]),
    ("bodies", "walls", {"name": "floor"}, "walls", ["must be a list of walls"]),
    ("bodies", "walls[0]", "floor", "walls[0]", ["must be a mapping with keys name, point"]),
    ("bodies", "bodies", [], "bodies", ["must be a non-empty list of bodies"]),
    ("bodies", "stages", [], "stages", ["must be a non-empty list of stages"]),
    ("bodies", "stages[0]", "settle", "stages[0]", ["must be a mapping"]),
    ("bodies", "stages[0].kind", "shear", "stages[0].kind",
     ["must be one of free, isotropic, biaxial, got 'shear'"]),
    ("bodies", "solver.max_iterations", 10.5, "solver.max_iterations", ["an integer >= 1"]),
    ("bodies", "solver.max_iterations", 0, "solver.max_iterations", ["an integer >= 1, got 0"]),
    ("bodies", "solver.theta", 0.3, "solver.theta", ["must be a number in [0.5, 1], got 0.3"]),
    ("bodies", "solver.theta", 1.5, "solver.theta", ["in [0.5, 1]"]),
    ("bodies", "solver.norm", "l2", "solver.norm", ["must be one of quad, max, natural, got 'l2'"]),
    ("bodies", "solver.alert", 0, "solver.alert", ["must be a number > 0"]),
    ("bodies", "solver.verlet_skin", -0.1, "solver.verlet_skin", ["must be a number >= 0"]),
    ("bodies", "output.contacts", "yes", "output.contacts", ["must be true or false"]),
    ("bodies", "output.bodies", 1, "output.bodies", ["must be true or false, got 1"]),
    ("bodies", "output.every", 0, "output.every", ["must be an integer >= 1, got 0"]),
    ("bodies", "stages[0].every", 0, "stages[0].every", ["must be an integer >= 1"]),
    # zero or negative sizes, counts, densities, dt, tolerance, friction
    ("bodies", "density", 0, "density", ["must be a number > 0, got 0"]),
    ("bodies", "density", -2600.0, "density", ["must be a number > 0, got -2600.0"]),
    ("bodies", "bodies[0].diameter", 0.0, "bodies[0].diameter", ["must be a number > 0"]),
    ("bodies", "bodies[1].diameter", -0.025, "bodies[1].diameter", ["must be a number > 0"]),
    ("bodies", "solver.dt", 0, "solver.dt", ["must be a number > 0, got 0"]),
    ("bodies", "solver.dt", -1e-3, "solver.dt", ["must be a number > 0, got -0.001"]),
    ("bodies", "solver.tolerance", 0.0, "solver.tolerance", ["must be a number > 0"]),
    ("bodies", "stages[0].duration", 0, "stages[0].duration", ["must be a number > 0"]),
    ("bodies", "friction.grain_grain", -0.1, "friction.grain_grain",
     ["must be a number >= 0, got -0.1"]),
    ("bodies", "friction.grain_wall", -1, "friction.grain_wall", ["must be a number >= 0"]),
    ("sample", "sample.count", 0, "sample.count", ["must be an integer >= 1, got 0"]),
    ("sample", "sample.count", 100.0, "sample.count", ["must be an integer >= 1"]),
    ("sample", "sample.size_classes[0].diameter", -0.025, "sample.size_classes[0].diameter",
     ["must be a number > 0"]),
    ("sample", "sample.size_classes[0].fraction", 0, "sample.size_classes[0].fraction",
     ["must be a number in (0, 1]"]),
    ("sample", "sample.size_classes[0].fraction", 1.5, "sample.size_classes[0].fraction",
     ["in (0, 1]"]),
    ("sample", "sample.size_classes", [], "sample.size_classes", ["non-empty list"]),
    ("sample", "sample.aspect_ratio", 0, "sample.aspect_ratio", ["must be a number > 0"]),
    ("sample", "sample.wall_mass", "heavy", "sample.wall_mass", ["auto or a number > 0"]),
    ("sample", "sample.wall_mass", -1.0, "sample.wall_mass", ["auto or a number > 0"]),
    ("sample", "sample.angle", "sideways", "sample.angle", ["random or a number"]),
    ("sample", "stages[0].max_duration", 0, "stages[0].max_duration", ["number > 0"]),
    ("sample", "stages[0].until", {"checks": 0}, "stages[0].until.checks", ["integer >= 1"]),
    ("sample", "stages[0].until", {"kinetic_energy": -1}, "stages[0].until.kinetic_energy",
     ["number > 0"]),
    ("sample", "stages[0].until", 5, "stages[0].until", ["must be a mapping with keys kinetic"]),
    ("sample", "stages[1].velocity", 0, "stages[1].velocity", ["must be a number > 0"]),
    ("sample", "stages[1].until", {"eq": 0}, "stages[1].until.eq", ["must be a number > 0"]),
    # shapes
    ("bodies", "bodies[1].sides", 2, "bodies[1].sides", ["must be an integer in [3, 32], got 2"]),
    ("bodies", "bodies[1].sides", 33, "bodies[1].sides", ["integer in [3, 32]"]),
    ("bodies", "bodies[1].sides", 5.0, "bodies[1].sides", ["integer in [3, 32]"]),
    ("bodies", "bodies[0].sides", 4, "bodies[0].sides",
     ["not allowed with shape: disk", "only used with shape: polygon"]),
    ("bodies", "bodies[0].shape", "square", "bodies[0].shape",
     ["must be one of disk, polygon, got 'square'"]),
    ("sample", "sample.sides", 2, "sample.sides", ["integer in [3, 32]"]),
    ("sample", "sample.shape", "disk", "sample.sides", ["not allowed with shape: disk"]),
    # walls
    ("bodies", "walls[0].normal", [0, 0], "walls[0].normal", ["must be a non-zero vector"]),
    ("bodies", "walls[0].normal", [0.0, 0.0, 1.0], "walls[0].normal", ["list of 2 numbers"]),
    ("bodies", "walls[0].drive", {"force": 10.0}, "walls[0].mass",
     ["missing required key", "needs mass", "number > 0"]),
    ("bodies", "walls[0].drive", {"velocity": [0, 0], "force": 1.0}, "walls[0].drive",
     ["exactly one of velocity: [vx, vy] (m/s) or force: F (N), got velocity, force"]),
    ("bodies", "walls[0].drive", {}, "walls[0].drive", ["exactly one of velocity", "neither"]),
    ("bodies", "walls[0].drive", "fixed", "walls[0].drive", ["must be a mapping"]),
    ("bodies", "walls[0].drive", {"velocity": [0, 1, 2]}, "walls[0].drive.velocity",
     ["list of 2 numbers"]),
    ("bodies", "walls[0].drive", {"force": "up"}, "walls[0].drive.force", ["must be a number"]),
    ("bodies", "walls[0].mass", 10.0, "walls[0].mass",
     ["mass is only used with drive: {force: ...}"]),
    ("bodies", "walls[0]", {"name": "floor", "point": [0, 0], "normal": [0, 1],
                            "drive": {"force": 1.0}, "mass": 0}, "walls[0].mass",
     ["must be a number > 0, got 0"]),
    ("bodies", "walls", [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                         {"name": "floor", "point": [0, 1], "normal": [0, -1]}],
     "walls[1].name", ["duplicate wall name 'floor' (also walls[0])", "must be unique"]),
    # bodies overlapping a wall
    ("bodies", "bodies[0].position", [0.0, 0.01], "bodies[0]",
     ["disk overlaps wall 'floor' (walls[0])", "side the wall's normal points to"]),
    ("bodies", "bodies[1].position", [0.1, 0.009], "bodies[1]", ["polygon overlaps wall 'floor'"]),
    ("bodies", "bodies[1].angle", -math.pi / 2, "bodies[1]", ["polygon overlaps wall 'floor'"]),
    ("bodies", "walls[0].normal", [0, -1], "bodies[0]", ["overlaps wall 'floor'"]),
    ("sample", "solver.threads", 3, "solver.threads", ["must be an integer", "got 3"]),
    ("sample", "solver.threads", 0, "solver.threads", ["must be an integer", "got 0"]),
    ("sample", "solver.gap_recovery_time", -0.1, "solver.gap_recovery_time",
     ["must be a number >= 0", "got -0.1"]),
    ("sample", "solver.gap_recovery", "impulse", "solver.gap_recovery",
     ["position", "velocity", "'impulse'"]),
    ("sample", "solver.gap_recovery_slop", -1e-4, "solver.gap_recovery_slop",
     ["must be a number >= 0", "got -0.0001"]),
    ("sample", "solver.warm_start", 1, "solver.warm_start", ["true or false", "got 1"]),
    ("sample", "solver.open_gap_term", "no", "solver.open_gap_term", ["true or false"]),
    ("sample", "solver.edge_edge_points", 3, "solver.edge_edge_points",
     ["must be an integer", "got 3"]),
    ("sample", "solver.parallel_tolerance", 0, "solver.parallel_tolerance",
     ["must be a number in (0, 0.1]", "got 0"]),
    ("sample", "solver.parallel_tolerance", 0.2, "solver.parallel_tolerance",
     ["must be a number in (0, 0.1]", "got 0.2"]),
    ("sample", "stages[0].relaxation_time", -1, "stages[0].relaxation_time",
     ["must be a number >= 0", "got -1"]),
    ("sample", "stages[0].relaxation_time", "fast", "stages[0].relaxation_time",
     ["must be a number >= 0", "got 'fast'"]),
    ("sample", "stages[0].stress_control_from", 0, "stages[0].stress_control_from",
     ["must be a number in (0, 1]", "got 0"]),
    ("sample", "stages[0].stress_control_from", 1.5, "stages[0].stress_control_from",
     ["must be a number in (0, 1]", "got 1.5"]),
    # generated samples
    ("sample", "sample.size_classes[2].fraction", 0.06, "sample.size_classes",
     ["fractions (by number) must sum to 1 within 1e-06, got 0.9"]),
    ("sample", "sample.packing_fraction", 0.9, "sample.packing_fraction",
     ["sample cannot fit its box", "allowed (0, 0.7]"]),
    ("sample", "sample.packing_fraction", 0.5, "sample.packing_fraction",
     ["sample cannot fit its box", "densest loose packing", "allowed (0, 0.2"]),
    ("sample", "sample.packing_fraction", 0, "sample.packing_fraction",
     ["must be a number in (0, 0.7], got 0"]),
    ("sample", "sample.packing_fraction", "loose", "sample.packing_fraction", ["in (0, 0.7]"]),
    ("sample", "walls", [{"name": "floor", "point": [0, 0], "normal": [0, 1]}], "walls",
     ["not allowed with sample", "left, right, bottom, top", "only allowed with bodies"]),
    ("sample", "bodies", [{"shape": "disk", "diameter": 0.1, "position": [0, 0]}], "sample",
     ["not allowed together with bodies", "exactly one of bodies"]),
    ("sample", "sample", [1, 2], "sample", ["must be a mapping with keys shape, sides, count"]),
    # stages
    ("sample", "stages[1].name", "compact", "stages[1].name",
     ["duplicate stage name 'compact' (also stages[0])", "must be unique"]),
    ("bodies", "stages[0]", {"name": "c", "kind": "isotropic", "confining_stress": 1e4},
     "stages[0].kind", ["isotropic stage needs a generated sample", "allowed kind is: free"]),
    ("bodies", "stages[0]", {"name": "b", "kind": "biaxial", "confining_stress": 1e4,
                             "until": {"eq": 0.4}},
     "stages[0].kind", ["biaxial stage needs a generated sample"]),
    ("sample", "stages[1].until", {"eq": 0.4, "e1": 0.2}, "stages[1].until",
     ["must have exactly one of eq", "e1", "duration", "got eq, e1"]),
    ("sample", "stages[1].until", {}, "stages[1].until", ["exactly one of eq", "none of them"]),
]  # fmt: skip


@pytest.mark.parametrize(
    ("base", "key_path", "value", "path", "parts"),
    BAD,
    # DELETE's repr holds its address: an id must be the same in every process (xdist)
    ids=[f"{b[0]}:{b[1]}={'DELETE' if b[2] is DELETE else repr(b[2])}"[:80] for b in BAD],
)
def test_bad_input(base: str, key_path: str, value: Any, path: str, parts: list[str]) -> None:
    error = _error(_mutated(base, key_path, value))
    assert error.path == path, str(error)
    for part in parts:
        assert part in error.message, str(error)
    assert str(error) == (f"{path}: {error.message}" if path else error.message)


# --- bad files ---------------------------------------------------------------------
def _file_error(tmp_path: Path, content: bytes | str | None, name: str = "c.yaml") -> ConfigError:
    file = tmp_path / name
    if isinstance(content, str):
        file.write_text(content)
    elif isinstance(content, bytes):
        file.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_config(file)
    assert info.value.path == ""
    return info.value


def test_malformed_yaml_names_the_line(tmp_path: Path) -> None:
    lines = CONTRACT_EXAMPLE.splitlines()
    lines.insert(6, "density: 2600.0: kg/m^3")  # becomes line 7
    error = _file_error(tmp_path, "\n".join(lines) + "\n")
    assert error.message.startswith("line 7: invalid YAML: mapping values are not allowed here")


def test_duplicate_yaml_key_names_the_line(tmp_path: Path) -> None:
    error = _file_error(tmp_path, CONTRACT_EXAMPLE + "seed: 2\n")
    assert error.message == "line 15: invalid YAML: duplicate key 'seed' (column 1)"


@pytest.mark.parametrize(
    ("content", "parts"),
    [
        (None, ["no such config file", "c.yaml"]),
        ("", ["empty file", "a config is a YAML mapping"]),
        ("  \n\n", ["empty file"]),
        ("# only a comment\n", ["empty config", "YAML mapping"]),
        ("hello\n", ["a config must be a YAML mapping", "got 'hello' (a string)"]),
        ("42\n", ["a config must be a YAML mapping", "got 42"]),
        ("- a\n- b\n", ["a config must be a YAML mapping", "(a list of 2)"]),
        (bytes(range(256)) * 4, ["not a text file", "NUL", "YAML text file"]),
        (b"\x89PNG\r\n\x1a\n\xff\xfe", ["not a text file", "not UTF-8"]),
        ("name: a\x07b\n", ["not a YAML text file", "unacceptable character #x0007"]),
        ("name: [unclosed\n", ["invalid YAML"]),
        ("---\nname: a\n---\nname: b\n", ["line 3: invalid YAML", "single document"]),
    ],
    ids=[
        "missing",
        "empty",
        "blank",
        "comment-only",
        "scalar",
        "number",
        "list",
        "binary",
        "not-utf8",
        "control-char",
        "unclosed",
        "two-documents",
    ],
)
def test_bad_file(tmp_path: Path, content: bytes | str | None, parts: list[str]) -> None:
    error = _file_error(tmp_path, content)
    for part in parts:
        assert part in error.message, error.message


def test_directory_is_not_a_config(tmp_path: Path) -> None:
    error = _file_error(tmp_path, None, name="")
    assert "is a directory" in error.message


def test_parse_config_rejects_non_mapping() -> None:
    error = _error(["name", "x"])
    assert error.path == "" and "must be a YAML mapping" in error.message


def test_config_type_annotations_are_tuples() -> None:
    fields = {f.name: f for f in dataclasses.fields(Config)}
    assert "tuple" in str(fields["walls"].type) and "tuple" in str(fields["stages"].type)

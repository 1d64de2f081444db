"""Parsing: a loaded config mapping -> a validated, frozen :class:`~cdsim.config.Config`.

Contract: :func:`parse_config` checks every key of every section (the schema table of
:mod:`cdsim.config`) and the runnability (:mod:`cdsim.config.runnable`), raising the
first problem as a ConfigError; :func:`parse_text` parses YAML text, :func:`load_config`
a file (refusing what is not UTF-8 text).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from cdsim.engine.codes import GAP_RECOVERY_METHODS, METHOD_NAMES, NORM_NAMES, SHAPE_NAMES

from . import schema
from .checks import (
    ANY_NUMBER,
    BOOL,
    COUNT,
    DENSITY,
    NON_NEGATIVE,
    PACKING_FRACTION,
    PERTURB,
    POSITIVE,
    SAMPLE_ANGLE,
    SAMPLE_COUNT,
    SIDES,
    SPEED,
    STRESS,
    STRING,
    VECTOR,
    VELOCITY,
    WALL_MASS,
    Check,
    Reject,
    Section,
    choice_check,
    describe,
    fmt_number,
    integer_check,
    items_of,
    join_path,
    number_check,
    section_of,
)
from .loader import load_yaml, plain
from .runnable import check_runnable, densest_lattice_fraction
from .schema import Config, ConfigError


# --- sections ----------------------------------------------------------------------
def _parse_friction(top: Section) -> schema.Friction:
    s = section_of(top, "friction", schema.FRICTION_KEYS, required=True)
    return schema.Friction(
        grain_grain=s.get("grain_grain", NON_NEGATIVE),
        grain_wall=s.get("grain_wall", NON_NEGATIVE),
    )


def _parse_drive(value: Any, path: str) -> schema.Drive:
    s = Section(value, path, schema.DRIVE_KEYS)
    given = [key for key in schema.DRIVE_KEYS if s.given(key)]
    if len(given) != 1:
        raise ConfigError(
            path,
            "must have exactly one of velocity: [vx, vy] (m/s) or force: F (N), "
            f"got {', '.join(given) if given else 'neither'}",
        )
    if given[0] == "velocity":
        return schema.Drive(velocity=s.get("velocity", VELOCITY))
    return schema.Drive(force=s.get("force", ANY_NUMBER))


def _parse_walls(value: Any) -> tuple[schema.WallSpec, ...]:
    walls: list[schema.WallSpec] = []
    names: dict[str, int] = {}
    for i, item in enumerate(items_of(value, "walls", "walls (mappings)", nonempty=False)):
        path = f"walls[{i}]"
        s = Section(item, path, schema.WALL_KEYS)
        name = s.get("name", STRING)
        if name in names:
            raise ConfigError(
                s.at("name"),
                f"duplicate wall name {name!r} (also walls[{names[name]}]); "
                "wall names must be unique",
            )
        names[name] = i
        point = s.get("point", VECTOR)
        nx, ny = s.get("normal", VECTOR)
        length = math.hypot(nx, ny)
        if length == 0.0 or not math.isfinite(length):
            raise ConfigError(s.at("normal"), f"must be a non-zero vector [nx, ny], got {[nx, ny]}")
        drive = _parse_drive(s.data["drive"], s.at("drive")) if s.given("drive") else None
        mass = None
        if drive is not None and drive.force is not None:
            if not s.given("mass"):
                raise ConfigError(
                    s.at("mass"),
                    "missing required key: a wall with drive: {force: ...} needs mass, "
                    "a number > 0 (kg)",
                )
            mass = s.get("mass", POSITIVE)
        elif "mass" in s.data:
            raise ConfigError(
                s.at("mass"),
                "mass is only used with drive: {force: ...}; remove it, or give the wall "
                "a force drive",
            )
        walls.append(schema.WallSpec(name, point, (nx / length, ny / length), drive, mass))
    return tuple(walls)


def _parse_sides(s: Section, shape: str) -> int:
    if shape == "polygon":
        return s.get("sides", SIDES)
    if "sides" in s.data:
        raise ConfigError(
            s.at("sides"), "not allowed with shape: disk; sides is only used with shape: polygon"
        )
    return 0


def _wall_distance(body: schema.BodySpec, wall: schema.WallSpec) -> float:
    """Signed distance of the body's farthest point past the wall line (< 0: overlap)."""
    (x, y), (px, py), (nx, ny) = body.position, wall.point, wall.normal
    radius = 0.5 * body.diameter
    if body.shape == "disk":
        return (x - px) * nx + (y - py) * ny - radius
    step = 2.0 * math.pi / body.sides
    return min(
        (x + radius * math.cos(body.angle + step * k) - px) * nx
        + (y + radius * math.sin(body.angle + step * k) - py) * ny
        for k in range(body.sides)
    )


def _parse_bodies(value: Any, walls: tuple[schema.WallSpec, ...]) -> tuple[schema.BodySpec, ...]:
    bodies: list[schema.BodySpec] = []
    for i, item in enumerate(items_of(value, "bodies", "bodies (mappings)")):
        path = f"bodies[{i}]"
        s = Section(item, path, schema.BODY_KEYS)
        shape = s.get("shape", choice_check(SHAPE_NAMES))
        body = schema.BodySpec(
            shape=shape,
            sides=_parse_sides(s, shape),
            diameter=s.get("diameter", POSITIVE),
            position=s.get("position", VECTOR),
            angle=s.get("angle", ANY_NUMBER, schema.DEFAULT_BODY_ANGLE),
            velocity=s.get("velocity", VELOCITY, schema.DEFAULT_BODY_VELOCITY),
            omega=s.get("omega", ANY_NUMBER, schema.DEFAULT_BODY_OMEGA),
        )
        for w, wall in enumerate(walls):
            distance = _wall_distance(body, wall)
            if distance < -schema.WALL_OVERLAP_TOLERANCE * body.diameter:
                raise ConfigError(
                    path,
                    f"{shape} overlaps wall {wall.name!r} (walls[{w}]) by {-distance:.3g} m; "
                    "a body must lie entirely on the side the wall's normal points to",
                )
        bodies.append(body)
    return tuple(bodies)


def _parse_sample(value: Any) -> schema.SampleSpec:
    s = Section(value, "sample", schema.SAMPLE_KEYS)
    shape = s.get("shape", choice_check(SHAPE_NAMES))
    sides = _parse_sides(s, shape)
    count = s.get("count", SAMPLE_COUNT)
    if "size_classes" not in s.data:
        raise ConfigError(
            s.at("size_classes"),
            "missing required key; expected a non-empty list of {diameter: d, fraction: f}",
        )
    classes = []
    what = "size classes {diameter: d, fraction: f}"
    for k, item in enumerate(items_of(s.data["size_classes"], s.at("size_classes"), what)):
        c = Section(item, f"sample.size_classes[{k}]", schema.SIZE_CLASS_KEYS)
        classes.append(
            schema.SizeClass(
                diameter=c.get("diameter", POSITIVE),
                fraction=c.get("fraction", number_check(0.0, 1.0, lo_open=True)),
            )
        )
    total = math.fsum(c.fraction for c in classes)
    if abs(total - 1.0) > schema.FRACTION_SUM_TOLERANCE:
        raise ConfigError(
            s.at("size_classes"),
            f"fractions (by number) must sum to 1 within {schema.FRACTION_SUM_TOLERANCE:g}, "
            f"got {total:.9g}",
        )
    packing = s.get("packing_fraction", PACKING_FRACTION, schema.DEFAULT_PACKING_FRACTION)
    if packing is not None:
        densest = densest_lattice_fraction(shape, sides, classes)
        if packing > densest:
            raise ConfigError(
                s.at("packing_fraction"),
                f"sample cannot fit its box: packing_fraction {fmt_number(packing)} is above "
                f"{densest:.4f}, the densest loose packing the generator places for these "
                f"size classes (square lattice of pitch 1.02 x the largest diameter); "
                f"allowed (0, {densest:.4f}]",
            )
    return schema.SampleSpec(
        shape=shape,
        sides=sides,
        count=count,
        size_classes=tuple(classes),
        aspect_ratio=s.get("aspect_ratio", POSITIVE, schema.DEFAULT_ASPECT_RATIO),
        packing_fraction=packing,
        wall_mass=s.get("wall_mass", WALL_MASS, None),
        angle=s.get("angle", SAMPLE_ANGLE, None),
    )


def _convert_record(value: Any) -> int | str:
    if isinstance(value, bool):
        raise Reject()
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value:
        return value
    raise Reject()


_RECORD = Check("last, an integer record index or a stage name", _convert_record)


def _parse_initial(value: Any) -> schema.InitialSpec:
    s = Section(value, "initial", schema.INITIAL_KEYS)
    return schema.InitialSpec(
        run=s.get("run", STRING),
        record=s.get("record", _RECORD, "last"),
        perturb=s.get("perturb", PERTURB, 0.0),
        wall_mass=s.get("wall_mass", WALL_MASS, None),
        at_rest=s.get("at_rest", BOOL, False),
    )


def _parse_solver(top: Section) -> schema.SolverSpec:
    s = section_of(top, "solver", schema.SOLVER_KEYS, required=True)
    spec = schema.SolverSpec(
        dt=s.get("dt", POSITIVE),
        tolerance=s.get("tolerance", POSITIVE, schema.DEFAULT_TOLERANCE),
        max_iterations=s.get("max_iterations", COUNT, schema.DEFAULT_MAX_ITERATIONS),
        theta=s.get("theta", number_check(0.5, 1.0), schema.DEFAULT_THETA),
        norm=s.get("norm", choice_check(NORM_NAMES), schema.DEFAULT_NORM),
        alert=s.get("alert", POSITIVE, None),
        verlet_skin=s.get("verlet_skin", NON_NEGATIVE, None),
        parallel_tolerance=s.get(
            "parallel_tolerance",
            number_check(0.0, 0.1, lo_open=True),
            schema.DEFAULT_PARALLEL_TOLERANCE,
        ),  # fmt: skip
        relaxation=s.get(
            "relaxation",
            number_check(0.0, 2.0, lo_open=True, hi_open=True),
            schema.DEFAULT_RELAXATION,
        ),  # fmt: skip
        gap_recovery_time=s.get(
            "gap_recovery_time", NON_NEGATIVE, schema.DEFAULT_GAP_RECOVERY_TIME
        ),
        gap_recovery=s.get(
            "gap_recovery", choice_check(GAP_RECOVERY_METHODS), schema.DEFAULT_GAP_RECOVERY
        ),
        gap_recovery_slop=s.get(
            "gap_recovery_slop", NON_NEGATIVE, schema.DEFAULT_GAP_RECOVERY_SLOP
        ),
        threads=s.get("threads", integer_check(1, 2), schema.DEFAULT_THREADS),
        method=s.get("method", choice_check(METHOD_NAMES), schema.DEFAULT_METHOD),
        warm_start=s.get("warm_start", BOOL, schema.DEFAULT_WARM_START),
        open_gap_term=s.get("open_gap_term", BOOL, schema.DEFAULT_OPEN_GAP_TERM),
        edge_edge_points=s.get(
            "edge_edge_points", integer_check(1, 2), schema.DEFAULT_EDGE_EDGE_POINTS
        ),
    )
    if spec.gap_recovery_slop > 0.0 and spec.gap_recovery != "position":
        raise ConfigError(
            s.at("gap_recovery_slop"),
            f"applies to gap_recovery: position only, got gap_recovery: {spec.gap_recovery}",
        )
    return spec


def _parse_isotropic_until(s: Section) -> schema.IsotropicUntil:
    u = Section(
        s.data["until"] if s.given("until") else {}, s.at("until"), schema.ISOTROPIC_UNTIL_KEYS
    )
    return schema.IsotropicUntil(
        kinetic_energy=u.get("kinetic_energy", POSITIVE, schema.DEFAULT_KINETIC_ENERGY),
        stress_error=u.get("stress_error", POSITIVE, schema.DEFAULT_STRESS_ERROR),
        checks=u.get("checks", COUNT, schema.DEFAULT_CHECKS),
        check_every=u.get("check_every", COUNT, schema.DEFAULT_CHECK_EVERY),
    )


def _parse_biaxial_until(s: Section) -> schema.BiaxialUntil:
    path = s.at("until")
    allowed = "exactly one of eq (shear strain > 0), e1 (axial strain > 0) or duration (s > 0)"
    if "until" not in s.data:
        raise ConfigError(path, f"missing required key; expected a mapping with {allowed}")
    u = Section(s.data["until"], path, schema.BIAXIAL_UNTIL_KEYS)
    given = [key for key in schema.BIAXIAL_UNTIL_KEYS if u.given(key)]
    if len(given) != 1:
        raise ConfigError(
            path, f"must have {allowed}, got {', '.join(given) if given else 'none of them'}"
        )
    return schema.BiaxialUntil(**{given[0]: u.get(given[0], POSITIVE)})


def _parse_stage(item: Any, path: str, generated: bool) -> schema.StageSpec:
    if not isinstance(item, Mapping):
        raise ConfigError(
            path, f"must be a mapping with keys name, kind, ..., got {describe(item)}"
        )
    if "kind" not in item:
        raise ConfigError(
            join_path(path, "kind"),
            f"missing required key; expected one of {', '.join(schema.STAGE_KINDS)}",
        )
    kind = choice_check(schema.STAGE_KINDS)(item["kind"], join_path(path, "kind"))
    if kind != "free" and not generated:
        raise ConfigError(
            join_path(path, "kind"),
            f"a {kind} stage needs a generated sample (sample:) or a start from one's record "
            "(initial:); with explicit bodies the "
            "allowed kind is: free",
        )
    s = Section(item, path, schema.STAGE_KEYS[kind], context=f" for kind: {kind}")
    name = s.get("name", STRING)
    every = s.get("every", COUNT, None)
    if kind == "free":
        return schema.FreeStage(name, duration=s.get("duration", POSITIVE), every=every)
    if kind == "isotropic":
        return schema.IsotropicStage(
            name,
            confining_stress=s.get("confining_stress", STRESS),
            max_duration=s.get("max_duration", POSITIVE, schema.DEFAULT_ISOTROPIC_MAX_DURATION),
            strain_rate=s.get("strain_rate", POSITIVE, None),
            relaxation_time=s.get("relaxation_time", NON_NEGATIVE, schema.DEFAULT_RELAXATION_TIME),
            stress_control_from=s.get(
                "stress_control_from",
                number_check(0.0, 1.0, lo_open=True),
                schema.DEFAULT_STRESS_CONTROL_FROM,
            ),
            until=_parse_isotropic_until(s),
            every=every,
        )
    return schema.BiaxialStage(
        name,
        confining_stress=s.get("confining_stress", STRESS),
        velocity=s.get("velocity", SPEED, schema.DEFAULT_BIAXIAL_VELOCITY),
        max_duration=s.get("max_duration", POSITIVE, None),
        until=_parse_biaxial_until(s),
        every=every,
    )


def _parse_stages(top: Section, generated: bool) -> tuple[schema.StageSpec, ...]:
    if "stages" not in top.data:
        raise ConfigError(
            "stages", "missing required key; expected a non-empty list of stages {name, kind, ...}"
        )
    stages: list[schema.StageSpec] = []
    names: dict[str, int] = {}
    for i, item in enumerate(items_of(top.data["stages"], "stages", "stages {name, kind, ...}")):
        stage = _parse_stage(item, f"stages[{i}]", generated)
        if stage.name in names:
            raise ConfigError(
                f"stages[{i}].name",
                f"duplicate stage name {stage.name!r} (also stages[{names[stage.name]}]); "
                "stage names must be unique",
            )
        names[stage.name] = i
        stages.append(stage)
    return tuple(stages)


def _parse_output(top: Section) -> schema.OutputSpec:
    s = section_of(top, "output", schema.OUTPUT_KEYS, required=False)
    return schema.OutputSpec(
        every=s.get("every", COUNT, schema.DEFAULT_OUTPUT_EVERY),
        contacts=s.get("contacts", BOOL, True),
        bodies=s.get("bodies", BOOL, True),
        walls=s.get("walls", BOOL, True),
    )


# --- public API ----------------------------------------------------------------------
def parse_config(data: Any, text: str = "", *, source: str = "") -> Config:
    """Validate a loaded config mapping completely and return it parsed.

    ``text`` is kept as ``Config.text`` (the config as given); when empty, a YAML
    dump of ``data`` stands in for it. ``source`` is the file it came from.
    Raises :class:`ConfigError` on the first problem.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(
            "",
            f"a config must be a YAML mapping (key: value lines with keys such as "
            f"{', '.join(schema.TOP_KEYS)}), got {describe(data)}",
        )
    top = Section(data, "", schema.TOP_KEYS)
    name = top.get("name", STRING)
    seed = top.get("seed", integer_check(0), schema.DEFAULT_SEED)
    gravity = top.get("gravity", VECTOR, schema.DEFAULT_GRAVITY)
    density = top.get("density", DENSITY)
    friction = _parse_friction(top)

    has_bodies, has_sample, has_initial = "bodies" in data, "sample" in data, "initial" in data
    one_of = (
        "give exactly one of bodies (explicit bodies), sample (a generated sample) or "
        "initial (a record of another run)"
    )
    if has_bodies + has_sample + has_initial > 1:
        second = "initial" if has_initial else "sample"
        first = "sample" if second == "initial" and has_sample else "bodies"
        raise ConfigError(second, f"not allowed together with {first}; {one_of}")
    if not (has_bodies or has_sample or has_initial):
        raise ConfigError("", f"missing bodies, sample or initial; {one_of}")
    initial = _parse_initial(data["initial"]) if has_initial else None
    if has_initial and "walls" in data:
        raise ConfigError(
            "walls", "not allowed with initial: the walls are those of the run started from"
        )
    walls: tuple[schema.WallSpec, ...] = ()
    bodies: tuple[schema.BodySpec, ...] | None = None
    sample: schema.SampleSpec | None = None
    if has_initial:
        pass
    elif has_sample:
        if "walls" in data:
            raise ConfigError(
                "walls",
                "not allowed with sample: a generated sample makes its own four walls "
                f"({', '.join(schema.BOX_WALLS)}); walls are only allowed with bodies",
            )
        sample = _parse_sample(data["sample"])
    else:
        walls = _parse_walls(data["walls"]) if "walls" in data else ()
        bodies = _parse_bodies(data["bodies"], walls)

    solver = _parse_solver(top)
    stages = _parse_stages(top, generated=has_sample or has_initial)
    output = _parse_output(top)
    check_runnable(density, bodies, sample, solver, stages)
    if not text:
        text = yaml.safe_dump(plain(data), sort_keys=False)
    return Config(
        name=name,
        seed=seed,
        gravity=gravity,
        density=density,
        friction=friction,
        walls=walls,
        bodies=bodies,
        sample=sample,
        solver=solver,
        stages=stages,
        output=output,
        text=text,
        source=source,
        initial=initial,
    )


def parse_text(text: str, source: str = "") -> Config:
    """Validate and parse config text (kept as ``Config.text``); raises :class:`ConfigError`."""
    needs = "a config is a YAML mapping with at least name, density, friction, bodies or sample, "
    needs += "solver and stages"
    if not text.strip():
        raise ConfigError("", f"empty file; {needs}")
    data = load_yaml(text)
    if data is None:
        raise ConfigError("", f"empty config (only comments); {needs}")
    return parse_config(data, text, source=source)


def load_config(path: str | os.PathLike[str]) -> Config:
    """Read, validate and parse a config file; raises :class:`ConfigError`."""
    file = Path(path)
    try:
        raw = file.read_bytes()
    except FileNotFoundError:
        raise ConfigError("", f"no such config file: {file}") from None
    except IsADirectoryError:
        raise ConfigError("", f"{file} is a directory, not a config file") from None
    except OSError as error:
        raise ConfigError(
            "", f"cannot read config file {file}: {error.strerror or error}"
        ) from None
    if b"\x00" in raw:
        raise ConfigError(
            "", "not a text file (it contains NUL bytes); a config is a YAML text file"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(
            "",
            f"not a text file (byte {error.start} is not UTF-8); a config is a YAML text file",
        ) from None
    return parse_text(text, source=str(path))

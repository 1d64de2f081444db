"""Config files: YAML -> frozen dataclasses, parsed and validated once, completely.

A config is read by :func:`load_config` (a file), :func:`parse_text` (its text)
or :func:`parse_config` (an already loaded mapping); :func:`load_yaml` is the
YAML reader they share. Every key is checked before anything runs; the first
problem raises :class:`ConfigError`, whose ``path`` names the key
(``stages[1].confining_stress``, ``""`` for the file as a whole) and whose
message says what is wrong and what is allowed. A key that is not known is an
error. Booleans are not numbers; integers are accepted where floats are
expected; a vector is a list of 2 numbers; numbers must be finite. An explicit
``null`` means "not given" only for keys whose default is "none" (``alert``,
``verlet_skin``, ``drive``, ``every`` ...); elsewhere it is an error. Besides
standard YAML 1.1, floats without a dot (``1e-3``) are read as floats, and a
key repeated in one mapping is an error. Units are SI.

Schema (R: required; otherwise the default; ``-``: optional, none)::

    key                          type / allowed                          default
    name                         non-empty string                        R
    seed                         integer >= 0                            0
    gravity                      [gx, gy] m/s^2                          [0, 0]
    density                      number in (0, 1e6], kg/m^3              R
    friction                     mapping                                 R
      grain_grain, grain_wall    number >= 0 (Coulomb coefficients)      R
    bodies | sample | initial    exactly one of the three                R
    walls                        list, only with bodies                  []
      name                       non-empty string, unique                R
      point                      [x, y] m                                R
      normal                     [nx, ny] non-zero, stored normalised    R
      drive                      {velocity: [vx, vy] m/s} | {force: F N} -
      mass                       number > 0, kg; required iff force drive -
    bodies                       non-empty list
      shape                      disk | polygon                          R
      diameter                   number > 0, m (circumscribed circle)    R
      position                   [x, y] m                                R
      sides                      integer in [3, 32]; polygons only       R (polygon)
      angle                      rad                                     0
      velocity                   [vx, vy] m/s, each within 1e4           [0, 0]
      omega                      rad/s                                   0
    sample                       mapping (generated sample; its four walls
                                 are named left, right, bottom, top)
      shape, sides               as for bodies                           R
      count                      integer >= 1                            R
      size_classes               non-empty list of {diameter > 0 m,      R
                                 fraction in (0, 1] by number}, sum 1 +- 1e-6
      aspect_ratio               number > 0, box h/l                     2.0
      packing_fraction           (0, max], solid fraction of the loose   densest
                                 generated packing (sizes the box); max is
                                 mean grain area / (1.02 d_max)^2 (the
                                 generator's densest square lattice)
      wall_mass                  auto | number > 0, kg                   auto
      angle                      random | number, rad (polygons)         random
    initial                      mapping: start from a record of another
                                 run file (its grains, walls, velocities
                                 and contact impulses; cdsim.protocol.initial)
      run                        path of a run file of a generated box   R
                                 sample (relative: to the config's folder)
      record                     last | integer (record index, < 0 from  last
                                 the end) | a stage name (its last record)
      perturb                    number in [0, 0.1]: each grain moved   0
                                 by this x its diameter in a random
                                 direction (seeded by seed): twins
      wall_mass                  auto | number > 0, kg: auto keeps the   auto
                                 source run's wall masses
      at_rest                    true | false: start with the grains'    false
                                 and walls' velocities and the contact
                                 impulses at zero (no warm start at the
                                 first step), the positions unchanged
    solver                       mapping                                 R
      dt                         number > 0, s                           R
      tolerance                  number > 0                              1.666e-4
      max_iterations             integer >= 1                            10000
      theta                      number in [0.5, 1]                      0.5
      norm                       quad | max: a sweep's relative change   quad
                                 of the impulses; natural: the
                                 natural-map residual of the step
      alert                      number > 0, m                           - (engine picks)
      verlet_skin                number >= 0, m                          - (engine picks)
      parallel_tolerance         number in (0, 0.1], rad: two polygon    1.0e-3
                                 faces closer to anti-parallel touch
                                 edge to edge (two points)
      relaxation                 number in (0, 2), NLGS relaxation        1.0
                                 (LMGC90's RELAX; 1 = plain NLGS)
      gap_recovery_time          number >= 0, s: each step removes       0 (off)
                                 dt / this of every penetration left
                                 by the solve; 0: never pushed apart
                                 (Moreau's u_n >= 0)
      gap_recovery               position | velocity: how T acts;        position
                                 position: bodies moved apart after
                                 the step, velocities and forces kept
                                 (cdsim.engine.projection); velocity: the bias
                                 -g / (theta T) in the contact law
      gap_recovery_slop          number >= 0, m: with position, a        0
                                 penetration shallower than this is
                                 left alone, a deeper one loses dt / T
                                 of its excess (Box2D's linear slop)
      threads                    1 | 2: 2 cuts the bodies in two parts   1
                                 swept by two threads at once (another
                                 sweep order than 1, so other numbers;
                                 the same with one core or two)
      method                     nlgs | nncg: the solve's algorithm;     nlgs
                                 nncg (nonlinear conjugate gradient
                                 over the NLGS sweeps) on one thread
      warm_start                 true | false: each solve starts from    true
                                 the previous step's impulses matched by
                                 contact key; false: from zero impulses
      open_gap_term              true | false: a point with an open      true
                                 predicted gap g_m > 0 enters the law as
                                 u_n + g_m / (theta h) >= 0; false:
                                 Moreau's law alone (no impulse at an
                                 open point, u_n >= 0 where g_m <= 0)
      edge_edge_points           2 | 1: points of an edge-to-edge        2
                                 polygon pair: its overlap's two ends,
                                 or one at the overlap's centre (the
                                 centre's gap; it carries no moment)
    stages                       non-empty list; each has name (unique, R),
                                 kind (R) and every (integer >= 1, overrides
                                 output.every for the stage; -)
      kind: free                 duration: number > 0, s                 R
      kind: isotropic            confining_stress: (0, 1e12] Pa          R
        (sample or initial)           max_duration: number > 0, s             20.0
                                 strain_rate: number > 0, 1/s, rate of   auto
                                   the homothetic first phase (auto:
                                   walls at most 2 % of d_min per step)
                                 relaxation_time: number >= 0, s: in     0.01
                                   the homothetic phase the grains'
                                   velocities relax toward the box's
                                   homothetic field with this time
                                   constant (0: off, walls alone)
                                 stress_control_from: number in (0, 1]:  0.9
                                   phase 1 (stress control) begins once
                                   both moving walls carry this x
                                   confining_stress (and half the grains
                                   touch two bodies or walls with load)
                                 until: mapping, all keys optional       (defaults)
                                   kinetic_energy: > 0, kinetic energy   1e-6
                                     / (confining_stress x box area)
                                   stress_error: > 0, relative gap of    0.01
                                     each wall stress to confining_stress
                                     (the mean since the last check)
                                   checks: integer >= 1, consecutive     10
                                     checks the criteria must hold
                                   check_every: integer >= 1, steps      50
      kind: biaxial              confining_stress: (0, 1e12] Pa          R
        (sample or initial)          velocity: (0, 1e4] m/s (top wall        0.01
                                   moves down)
                                 until: exactly one of eq, e1 (strains   R
                                   > 0) or duration (s > 0)
                                 max_duration: number > 0, s             -
    output                       mapping                                 (defaults)
      every                      integer >= 1, record every n-th step    10
      contacts, bodies, walls    true | false                            true

Parsed values: tuples instead of lists; ``BodySpec.sides`` is 0 for disks;
``SampleSpec.wall_mass`` None means auto, ``SampleSpec.angle`` None means
random; ``Config.walls`` is empty for a generated sample (the generator makes
its walls); a stage is a :class:`FreeStage`, :class:`IsotropicStage` (always with a
complete :class:`IsotropicUntil`) or :class:`BiaxialStage` (a :class:`BiaxialUntil` with
exactly one end), each with its kind's keys only (``kind`` a class attribute).
:func:`config_hash` fingerprints the parsed config (not its text, comments or
file name), so ``--resume`` can refuse a run file made from another config; stages
enter it in the one canonical form every run file has been hashed with.
The dataclasses' field defaults are the schema's defaults, the one place they live.

The package by job: :mod:`~cdsim.config.schema` (defaults, limits, the dataclasses),
:mod:`~cdsim.config.checks` (value checks), :mod:`~cdsim.config.parse` (sections ->
Config), :mod:`~cdsim.config.runnable` (what cannot run), :mod:`~cdsim.config.loader`
(YAML), :mod:`~cdsim.config.overrides` (dotted keys), :mod:`~cdsim.config.hash`; this
module re-exports their public API.
"""

from __future__ import annotations

from .hash import (
    NEUTRAL_ADDITIONS,
    NEUTRAL_STAGE_ADDITIONS,
    config_hash,
)
from .loader import (
    load_yaml,
)
from .overrides import (
    apply_overrides,
    key_parts,
    list_index,
    set_key,
    with_overrides,
)
from .parse import (
    load_config,
    parse_config,
    parse_text,
)
from .schema import (
    BIAXIAL_UNTIL_KEYS,
    BODY_KEYS,
    BOX_WALLS,
    DEFAULT_ASPECT_RATIO,
    DEFAULT_BIAXIAL_VELOCITY,
    DEFAULT_BODY_ANGLE,
    DEFAULT_BODY_OMEGA,
    DEFAULT_BODY_VELOCITY,
    DEFAULT_CHECK_EVERY,
    DEFAULT_CHECKS,
    DEFAULT_EDGE_EDGE_POINTS,
    DEFAULT_GAP_RECOVERY,
    DEFAULT_GAP_RECOVERY_SLOP,
    DEFAULT_GAP_RECOVERY_TIME,
    DEFAULT_GRAVITY,
    DEFAULT_ISOTROPIC_MAX_DURATION,
    DEFAULT_KINETIC_ENERGY,
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_METHOD,
    DEFAULT_NORM,
    DEFAULT_OPEN_GAP_TERM,
    DEFAULT_OUTPUT_EVERY,
    DEFAULT_PACKING_FRACTION,
    DEFAULT_PARALLEL_TOLERANCE,
    DEFAULT_RELAXATION,
    DEFAULT_RELAXATION_TIME,
    DEFAULT_SEED,
    DEFAULT_STRESS_CONTROL_FROM,
    DEFAULT_STRESS_ERROR,
    DEFAULT_THETA,
    DEFAULT_THREADS,
    DEFAULT_TOLERANCE,
    DEFAULT_WARM_START,
    DRIVE_KEYS,
    FRACTION_SUM_TOLERANCE,
    FRICTION_KEYS,
    INITIAL_KEYS,
    INT64_MAX,
    ISOTROPIC_UNTIL_KEYS,
    MAX_DENSITY,
    MAX_PACKING_FRACTION,
    MAX_PERTURB,
    MAX_SAMPLE_COUNT,
    MAX_SIDES,
    MAX_SPEED,
    MAX_STAGE_STEPS,
    MAX_STRESS,
    MAX_YAML_DEPTH,
    MAX_YAML_INT_DIGITS,
    MAX_YAML_VALUES,
    MIN_SIDES,
    OUTPUT_KEYS,
    PREVIEW_CHARS,
    SAMPLE_KEYS,
    SIZE_CLASS_KEYS,
    SOLVER_KEYS,
    STAGE_CLASSES,
    STAGE_KEYS,
    STAGE_KINDS,
    TOP_KEYS,
    WALL_KEYS,
    WALL_OVERLAP_TOLERANCE,
    BiaxialStage,
    BiaxialUntil,
    BodySpec,
    Config,
    ConfigError,
    Drive,
    FreeStage,
    Friction,
    InitialSpec,
    IsotropicStage,
    IsotropicUntil,
    OutputSpec,
    SampleSpec,
    SizeClass,
    SolverSpec,
    StageSpec,
    Vector,
    WallSpec,
)

__all__ = [
    "BIAXIAL_UNTIL_KEYS",
    "BODY_KEYS",
    "BOX_WALLS",
    "BiaxialStage",
    "BiaxialUntil",
    "BodySpec",
    "Config",
    "ConfigError",
    "DEFAULT_ASPECT_RATIO",
    "DEFAULT_BIAXIAL_VELOCITY",
    "DEFAULT_BODY_ANGLE",
    "DEFAULT_BODY_OMEGA",
    "DEFAULT_BODY_VELOCITY",
    "DEFAULT_CHECKS",
    "DEFAULT_CHECK_EVERY",
    "DEFAULT_EDGE_EDGE_POINTS",
    "DEFAULT_GAP_RECOVERY",
    "DEFAULT_GAP_RECOVERY_SLOP",
    "DEFAULT_GAP_RECOVERY_TIME",
    "DEFAULT_GRAVITY",
    "DEFAULT_ISOTROPIC_MAX_DURATION",
    "DEFAULT_KINETIC_ENERGY",
    "DEFAULT_MAX_ITERATIONS",
    "DEFAULT_METHOD",
    "DEFAULT_NORM",
    "DEFAULT_OPEN_GAP_TERM",
    "DEFAULT_OUTPUT_EVERY",
    "DEFAULT_PACKING_FRACTION",
    "DEFAULT_PARALLEL_TOLERANCE",
    "DEFAULT_RELAXATION",
    "DEFAULT_RELAXATION_TIME",
    "DEFAULT_SEED",
    "DEFAULT_STRESS_CONTROL_FROM",
    "DEFAULT_STRESS_ERROR",
    "DEFAULT_THETA",
    "DEFAULT_THREADS",
    "DEFAULT_TOLERANCE",
    "DEFAULT_WARM_START",
    "DRIVE_KEYS",
    "Drive",
    "FRACTION_SUM_TOLERANCE",
    "FRICTION_KEYS",
    "FreeStage",
    "Friction",
    "INITIAL_KEYS",
    "INT64_MAX",
    "ISOTROPIC_UNTIL_KEYS",
    "InitialSpec",
    "IsotropicStage",
    "IsotropicUntil",
    "MAX_DENSITY",
    "MAX_PACKING_FRACTION",
    "MAX_PERTURB",
    "MAX_SAMPLE_COUNT",
    "MAX_SIDES",
    "MAX_SPEED",
    "MAX_STAGE_STEPS",
    "MAX_STRESS",
    "MAX_YAML_DEPTH",
    "MAX_YAML_INT_DIGITS",
    "MAX_YAML_VALUES",
    "MIN_SIDES",
    "NEUTRAL_ADDITIONS",
    "NEUTRAL_STAGE_ADDITIONS",
    "OUTPUT_KEYS",
    "OutputSpec",
    "PREVIEW_CHARS",
    "SAMPLE_KEYS",
    "SIZE_CLASS_KEYS",
    "SOLVER_KEYS",
    "STAGE_CLASSES",
    "STAGE_KEYS",
    "STAGE_KINDS",
    "SampleSpec",
    "SizeClass",
    "SolverSpec",
    "StageSpec",
    "TOP_KEYS",
    "Vector",
    "WALL_KEYS",
    "WALL_OVERLAP_TOLERANCE",
    "WallSpec",
    "apply_overrides",
    "config_hash",
    "key_parts",
    "list_index",
    "load_config",
    "load_yaml",
    "parse_config",
    "parse_text",
    "set_key",
    "with_overrides",
]

"""Stage drivers: free motion, isotropic compaction and biaxial compression.

Contract: a stage advances (Model, Data) step by step with :func:`cdsim.engine.simulate.step`
and decides when it ends; :func:`run_stage` calls ``on_record(progress)`` on every
``every``-th step of the stage and on its last step, where ``progress`` is a
:class:`Progress` with the monitored quantities. Stage progress (steps done,
consecutive equilibrium checks, the strain reference) lives in
:class:`StageState`, which is saved with each record so a run resumes exactly.

Box samples have four walls, in this order: left (normal +x), right (-x),
bottom (+y), top (-y).

- isotropic: the left and bottom walls are fixed, the right and top walls move,
  in two phases. Phase 0 (homothetic): the right and top walls move in at
  velocities strain_rate x (box width, height), each slowed by the factor
  clip(1 - s_w/sigma0, 0.02, 1) as its own stress s_w grows, so the box keeps its
  aspect ratio while the loose packing densifies (force-driven walls from a
  loose lattice compact the shorter direction much faster: h/l went from 2 to
  2.6). Auto strain_rate: the faster wall moves at most 2 % of the smallest
  diameter per step. In this phase the grains' velocities relax toward the
  homothetic field with time constant ``relaxation_time``
  (:func:`relax_to_homothetic`). When both stresses reach
  ``stress_control_from`` x sigma0 (the config's default 0.9) and the packing
  is jammed (at least JAMMED_SHARE of the grains touch two or more bodies or
  walls through force-carrying contacts, :func:`jammed_share`: an impact of the
  walls on the loose lattice can lift their stresses but loads no network),
  phase 1 (stress control): the right and top walls carry forces sigma0 x
  (current side length) along their normals, updated every step; in
  equilibrium the fixed walls react sigma0.
  Equilibrium (documented criterion), tested every ``check_every`` steps of
  phase 1 and required on ``checks`` consecutive tests: kinetic energy of the
  non-rattler grains (those with at least two force-carrying contacts: a rattler
  in zero gravity keeps flying in its cage) / (sigma0 x box area) <
  ``kinetic_energy`` and every wall's normal reaction within ``stress_error``
  (relative) of sigma0 x its length. The stage stops there or at
  ``max_duration`` (then a warning).
- biaxial: the bottom is fixed, the top moves down at ``velocity``, the
  lateral walls carry sigma0 x current height; strains e1 = -ln(h/h0),
  e2 = -ln(l/l0), eq = e1 - e2 are measured from the stage's start; the stage
  stops when the chosen strain (or duration) is reached. The inertia number
  I = (v/h) <d> sqrt(rho/p) (GDR MiDi form, <d> the mean diameter by number,
  p the mean wall stress) is monitored; a warning is issued when I > 1e-3.
- free: the walls keep their configured drives for ``duration`` seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from cdsim.config import IsotropicStage, StageSpec
from cdsim.engine.model import (
    WALL_FIXED,
    WALL_FORCE,
    WALL_VELOCITY,
    Data,
    Model,
    wall_inverse_mass,
    wall_velocity_modes,
)
from cdsim.engine.simulate import kinetic_energy, step

LEFT, RIGHT, BOTTOM, TOP = 0, 1, 2, 3
BOX_NORMALS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
QUASI_STATIC_LIMIT = 1e-3
JAMMED_SHARE = 0.5  # isotropic: ... and this share of the grains has >= 2 loaded partners


@dataclass
class StageState:
    """Progress of the current stage (saved with every record)."""

    index: int = 0  # stage index in the config
    steps: int = 0  # steps done in this stage
    start_time: float = 0.0  # s
    ok_checks: int = 0  # consecutive equilibrium checks passed
    h0: float = 0.0  # m, box height at the stage start (strain reference)
    l0: float = 0.0  # m, box width at the stage start
    done: bool = False
    phase: int = 0  # isotropic: 0 homothetic (velocity), 1 stress control
    reason: str = ""
    # isotropic phase 1: wall loads (N/m, as wall_loads) summed over the steps since the
    # last equilibrium check, and how many steps that is (the check tests their mean)
    load_sum: np.ndarray = field(default_factory=lambda: np.zeros(4))
    load_steps: int = 0


@dataclass
class Progress:
    """Monitored quantities of the step just taken."""

    stage: str
    kind: str
    step: int
    time: float
    stage_time: float
    iterations: int
    residual: float
    converged: bool
    n_contacts: int
    kinetic_energy: float
    width: float
    height: float
    e1: float
    e2: float
    eq: float
    sxx_walls: float
    syy_walls: float
    q_over_p_walls: float
    inertia_number: float
    last: bool
    reason: str = ""
    warnings: list[str] = field(default_factory=list)


def box_dimensions(data: Data) -> tuple[float, float]:
    """(width, height) of the box from the wall positions."""
    return (
        float(data.wall_px[RIGHT] - data.wall_px[LEFT]),
        float(data.wall_py[TOP] - data.wall_py[BOTTOM]),
    )


def wall_stresses(data: Data, width: float, height: float) -> tuple[float, float]:
    """(sigma_xx, sigma_yy) from the wall reactions (N/m, compression positive)."""
    r = data.wall_reaction
    sxx = 0.5 * (r[LEFT, 0] - r[RIGHT, 0]) / height
    syy = 0.5 * (r[BOTTOM, 1] - r[TOP, 1]) / width
    return float(sxx), float(syy)


def with_wall_drives(model: Model, modes, masses) -> Model:
    """The same model with other wall drive modes and masses (a stage's walls)."""
    modes = np.asarray(modes, np.int8)
    return replace(model, wall_mode=modes, wall_inv_mass=wall_inverse_mass(modes, masses))


def stage_model(model: Model, kind: str, wall_mass: np.ndarray, phase: int = 1) -> Model:
    """Wall drives of a box stage.

    isotropic phase 0: right and top at imposed velocity; phase 1: right and
    top force-driven; biaxial: left and right force-driven, top at imposed
    velocity. The left (isotropic only) and bottom walls are fixed.
    """
    if kind == "isotropic" and phase == 0:
        modes = [WALL_FIXED, WALL_VELOCITY, WALL_FIXED, WALL_VELOCITY]
    elif kind == "isotropic":
        modes = [WALL_FIXED, WALL_FORCE, WALL_FIXED, WALL_FORCE]
    elif kind == "biaxial":
        modes = [WALL_FORCE, WALL_FORCE, WALL_FIXED, WALL_VELOCITY]
    else:
        return model
    return with_wall_drives(model, modes, wall_mass)


def auto_strain_rate(model: Model, width: float, height: float) -> float:
    """Homothetic compaction rate (1/s): the faster wall moves 2 % of d_min per step."""
    dmin = 2.0 * float(model.body_radius.min())
    return 0.02 * dmin / model.dt / max(width, height)


def relax_to_homothetic(data: Data, width: float, height: float, keep: float) -> None:
    """Grain velocities relaxed toward the box's homothetic field (isotropic phase 0).

    The field of a box whose left and bottom walls are fixed and whose right and
    top walls move at vR, vT: v_aff = (vR (x - x_left) / l, vT (y - y_bottom) / h).
    Each step v <- v_aff + keep (v - v_aff) and omega <- keep omega, with
    keep = exp(-dt / tau): a drag of time constant tau toward the mean flow of a
    homothetically shrinking box. Without it the moving walls heat the loose
    lattice into a granular gas (at full size S1 reached 1.9e3 J, grains as fast
    as the walls) that takes 400-2000 sweeps a step to compact; with it the gas
    stays cold and the packing jams under the walls' push (BENCHMARKS.md,
    "Isotropic compaction"). Only phase 0 is
    relaxed: the stress-controlled phase 1, where equilibrium is judged, has the
    undamped dynamics.
    """
    vr = data.wall_vx[RIGHT]
    vt = data.wall_vy[TOP]
    ax = vr * (data.body_x - data.wall_px[LEFT]) / width
    ay = vt * (data.body_y - data.wall_py[BOTTOM]) / height
    data.body_vx[:] = ax + keep * (data.body_vx - ax)
    data.body_vy[:] = ay + keep * (data.body_vy - ay)
    data.body_omega[:] *= keep


def wall_loads(data: Data, width: float, height: float) -> tuple[float, float, float, float]:
    """Normal load per length (N/m, compression positive) of the left, right, bottom, top walls."""
    r = data.wall_reaction
    return (r[LEFT, 0] / height, -r[RIGHT, 0] / height, r[BOTTOM, 1] / width, -r[TOP, 1] / width)


def active_kinetic_energy(model: Model, data: Data) -> float:
    """Kinetic energy (J) of the grains with at least two force-carrying contacts."""
    c = data.contacts
    nc = c.count
    loaded = data.contact_rn[:nc] > 0.0
    i = c.i[:nc][loaded]
    j = c.j[:nc][loaded]
    count = np.bincount(i, minlength=model.n_bodies) + np.bincount(
        j[j >= 0], minlength=model.n_bodies
    )
    m = count >= 2
    v2 = data.body_vx[m] ** 2 + data.body_vy[m] ** 2
    return float(
        0.5 * np.sum(model.body_mass[m] * v2 + model.body_inertia[m] * data.body_omega[m] ** 2)
    )


def jammed_share(model: Model, data: Data) -> float:
    """Share of the grains touching at least two bodies or walls through loaded contacts.

    A contact point is loaded when its normal impulse is positive; a grain's
    partners are the distinct bodies and walls it has a loaded point with, so
    the two points of an edge-to-edge contact (or any other points of one
    polygon pair) count once. Rattlers and the grains of a loose lattice have
    fewer than two partners; a jammed packing has most grains above (about 0.8
    at the end of S1's and S2's compactions).
    """
    c = data.contacts
    nc = c.count
    n = model.n_bodies
    if n == 0:
        return 0.0
    loaded = data.contact_rn[:nc] > 0.0
    i = c.i[:nc][loaded].astype(np.int64)
    j = c.j[:nc][loaded].astype(np.int64)
    body = j >= 0  # a pair of grains unordered: (min, max), whichever is i in the rows
    a = np.where(body, np.minimum(i, j), i)
    b = np.where(body, np.maximum(i, j), j) + model.n_walls  # wall -1 - w -> n_walls - 1 - w
    key = np.unique(a * (n + model.n_walls) + b)  # each (grain, partner) once
    a, b = key // (n + model.n_walls), key % (n + model.n_walls) - model.n_walls
    count = np.bincount(a, minlength=n) + np.bincount(b[b >= 0], minlength=n)
    return float(np.count_nonzero(count >= 2)) / n


def set_box_forces(model: Model, data: Data, sigma0: float) -> None:
    """Imposed forces sigma0 x current side length on the force-driven box walls."""
    width, height = box_dimensions(data)
    data.wall_force[LEFT] = sigma0 * height
    data.wall_force[RIGHT] = sigma0 * height
    data.wall_force[BOTTOM] = sigma0 * width
    data.wall_force[TOP] = sigma0 * width


def start_stage(model: Model, data: Data, kind: str, state: StageState, velocity: float) -> None:
    """Initialise the walls and the strain reference at the start of a stage."""
    state.start_time = data.time
    if model.n_walls == 4:
        state.l0, state.h0 = box_dimensions(data)
    if model.n_walls:
        wall_velocity_modes(model.wall_mode, model.wall_nx, model.wall_ny, data.wall_vx,
                            data.wall_vy, True)  # fmt: skip
    if kind == "biaxial":
        data.wall_vx[TOP] = 0.0
        data.wall_vy[TOP] = -velocity
    state.phase = 0 if kind == "isotropic" else 1


def phase0_drive(base: Model, spec: StageSpec, state: StageState) -> tuple[float, float]:
    """(rate, keep) of an isotropic stage's phase 0 for :func:`drive_box`: the walls'
    strain rate (1/s; the config's, or :func:`auto_strain_rate`) and the share of the
    grains' non-homothetic velocity kept a step (exp(-dt / relaxation_time); 1: none).
    (0, 1) for the other kinds."""
    if not isinstance(spec, IsotropicStage):
        return 0.0, 1.0
    rate = spec.strain_rate or auto_strain_rate(base, state.l0, state.h0)
    keep = math.exp(-base.dt / spec.relaxation_time) if spec.relaxation_time > 0.0 else 1.0
    return rate, keep


def drive_box(
    model: Model, base: Model, data: Data, spec: StageSpec, state: StageState,
    wall_mass: np.ndarray | None, rate: float, keep: float,
) -> Model:  # fmt: skip
    """A box stage's drive before a step; returns the model of the step.

    The force-driven walls get the confining stress (:func:`set_box_forces`). In an
    isotropic stage's phase 0 the right and top walls close in at ``rate`` (1/s), slowed
    as their stress nears the confining one, the grains relaxed toward the homothetic
    field by ``keep`` a step; once both walls carry stress_control_from x the confining
    stress and JAMMED_SHARE of the grains are jammed, phase 1 begins: the walls at rest,
    then stress-controlled (:func:`stage_model` of ``base`` with phase 1).
    """
    set_box_forces(model, data, spec.confining_stress)
    if spec.kind != "isotropic" or state.phase != 0:
        return model
    width, height = box_dimensions(data)
    r = data.wall_reaction
    s_right = -r[RIGHT, 0] / height / spec.confining_stress
    s_top = -r[TOP, 1] / width / spec.confining_stress
    if (
        s_right >= spec.stress_control_from
        and s_top >= spec.stress_control_from
        and jammed_share(model, data) >= JAMMED_SHARE
    ):
        state.phase = 1
        data.wall_vx[RIGHT] = data.wall_vy[TOP] = 0.0
        return stage_model(base, spec.kind, wall_mass, 1)
    data.wall_vx[RIGHT] = -rate * width * min(1.0, max(0.02, 1.0 - s_right))
    data.wall_vy[TOP] = -rate * height * min(1.0, max(0.02, 1.0 - s_top))
    if keep < 1.0:
        relax_to_homothetic(data, width, height, keep)
    return model


def run_stage(
    model: Model,
    data: Data,
    spec: StageSpec,
    *,
    state: StageState,
    every: int,
    on_record: Callable[[Progress, StageState], None],
    mean_diameter: float,
    wall_mass: np.ndarray | None = None,
    stop_requested: Callable[[], bool] = lambda: False,
) -> StageState:
    """Run one stage to its end, or until stop_requested() is true at the end of a step.

    ``spec`` is the config's stage (:class:`cdsim.config.FreeStage`,
    :class:`~cdsim.config.IsotropicStage` or :class:`~cdsim.config.BiaxialStage`); its
    kind decides the drive and the end. ``model`` is the scene's base model; box stages
    derive their wall drives from it (:func:`stage_model`) with the force-driven walls'
    masses ``wall_mass``. ``mean_diameter`` (m, by number) enters the inertia number.
    """
    kind, name, max_duration = spec.kind, spec.name, spec.max_duration
    box = kind in ("isotropic", "biaxial")
    base = model
    if box:
        model = stage_model(base, kind, wall_mass, state.phase)
    h = model.dt
    warned = False
    warnings: list[str] = []  # issued since the last record, reported with the next one
    rate, keep = phase0_drive(base, spec, state)
    while not state.done:
        if box:
            model = drive_box(model, base, data, spec, state, wall_mass, rate, keep)
        step(model, data)
        state.steps += 1
        stage_time = data.time - state.start_time
        width, height = box_dimensions(data) if model.n_walls == 4 else (1.0, 1.0)
        sxx = syy = qp = e1 = e2 = 0.0
        inertia = float("nan")
        if box:
            sxx, syy = wall_stresses(data, width, height)
            p = 0.5 * (sxx + syy)
            qp = abs(syy - sxx) / (sxx + syy) if p > 0 else 0.0
            e1 = -math.log(height / state.h0)
            e2 = -math.log(width / state.l0)
        eps = 1e-12 * max(1.0, stage_time)
        if kind == "free":
            if stage_time >= spec.duration - 0.5 * h:
                state.done, state.reason = True, "duration reached"
        elif kind == "isotropic" and state.phase == 1:
            state.load_sum += wall_loads(data, width, height)
            state.load_steps += 1
            if state.steps % spec.until.check_every == 0:
                ke = active_kinetic_energy(model, data) / (spec.confining_stress * width * height)
                loads = state.load_sum / state.load_steps  # the mean since the last check
                state.load_sum[:] = 0.0
                state.load_steps = 0
                err = max(abs(s / spec.confining_stress - 1.0) for s in loads)
                if ke < spec.until.kinetic_energy and err < spec.until.stress_error:
                    state.ok_checks += 1
                else:
                    state.ok_checks = 0
                if state.ok_checks >= spec.until.checks:
                    state.done, state.reason = True, "equilibrium reached"
        elif kind == "biaxial":
            p = 0.5 * (sxx + syy)
            if p > 0:
                rate = spec.velocity / height
                inertia = rate * mean_diameter * math.sqrt(model.density / p)
                if inertia > QUASI_STATIC_LIMIT and not warned:
                    warnings.append(
                        f"inertia number {inertia:.2e} exceeds {QUASI_STATIC_LIMIT:g}:"
                        " not quasi-static"
                    )
                    warned = True
            eq, until = e1 - e2, spec.until
            if until.eq is not None and eq >= until.eq - eps:
                state.done, state.reason = True, f"eq = {eq:.4f} reached"
            elif until.e1 is not None and e1 >= until.e1 - eps:
                state.done, state.reason = True, f"e1 = {e1:.4f} reached"
            elif until.duration is not None and stage_time >= until.duration - 0.5 * h:
                state.done, state.reason = True, "duration reached"
        if not state.done and max_duration is not None and stage_time >= max_duration - 0.5 * h:
            state.done = True
            state.reason = "max_duration reached"
            if kind == "isotropic":
                warnings.append(
                    f"stage {name!r}: equilibrium not reached within max_duration"
                    f" = {max_duration:g} s"
                )
        if state.done or state.steps % every == 0:
            prog = Progress(
                stage=name, kind=kind, step=data.step, time=data.time, stage_time=stage_time,
                iterations=data.iterations, residual=data.residual, converged=data.converged,
                n_contacts=data.contacts.count, kinetic_energy=kinetic_energy(model, data),
                width=width, height=height, e1=e1, e2=e2, eq=e1 - e2, sxx_walls=sxx,
                syy_walls=syy, q_over_p_walls=qp, inertia_number=inertia, last=state.done,
                reason=state.reason, warnings=warnings,
            )  # fmt: skip
            on_record(prog, state)
            warnings = []
        if stop_requested() and not state.done:
            break
    return state

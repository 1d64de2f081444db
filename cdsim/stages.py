"""Stage drivers: free motion, isotropic compaction and biaxial compression.

Contract: a stage advances (Model, Data) step by step with :func:`cdsim.simulate.step`
and decides when it ends; :func:`run_stage` calls ``on_record(progress)`` on every
``every``-th step of the stage and on its last step, where ``progress`` is a
:class:`Progress` with the monitored quantities. Stage progress (steps done,
consecutive equilibrium checks, the strain reference) lives in
:class:`StageState`, which is saved with each record so a run resumes exactly.

Box samples have four walls, in this order: left (normal +x), right (-x),
bottom (+y), top (-y).

- isotropic: the left and bottom walls are fixed; right and top carry the
  confining stress sigma0 as forces sigma0 x (current side length) along their
  normals, updated every step (one moving wall per direction keeps the
  compaction close to homothetic; in equilibrium the fixed walls react
  sigma0). Equilibrium (documented criterion), tested every ``check_every``
  steps and required on ``checks`` consecutive tests:
  kinetic energy / (sigma0 x box area) < ``kinetic_energy`` and every wall's
  normal reaction within ``stress_error`` (relative) of sigma0 x its length.
  The stage stops there or at ``max_duration`` (then a warning).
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
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .model import WALL_FIXED, WALL_FORCE, WALL_VELOCITY, Data, Model
from .simulate import kinetic_energy, step

LEFT, RIGHT, BOTTOM, TOP = 0, 1, 2, 3
BOX_WALLS = ("left", "right", "bottom", "top")
BOX_NORMALS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
QUASI_STATIC_LIMIT = 1e-3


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
    reason: str = ""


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
    masses = np.asarray(masses, float)
    inv = np.where((modes == WALL_FORCE) & (masses > 0), 1.0 / np.where(masses > 0, masses, 1), 0.0)
    return replace(model, wall_mode=modes, wall_inv_mass=inv)


def stage_model(model: Model, kind: str, wall_mass: np.ndarray) -> Model:
    """Wall drives of a box stage: isotropic (R, T force), biaxial (L, R force; T velocity)."""
    if kind == "isotropic":
        modes = [WALL_FIXED, WALL_FORCE, WALL_FIXED, WALL_FORCE]
    elif kind == "biaxial":
        modes = [WALL_FORCE, WALL_FORCE, WALL_FIXED, WALL_VELOCITY]
    else:
        return model
    return with_wall_drives(model, modes, wall_mass)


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
    for w in range(model.n_walls):
        if model.wall_mode[w] == WALL_FIXED:
            data.wall_vx[w] = 0.0
            data.wall_vy[w] = 0.0
        elif model.wall_mode[w] == WALL_FORCE:
            s = data.wall_vx[w] * model.wall_nx[w] + data.wall_vy[w] * model.wall_ny[w]
            data.wall_vx[w] = s * model.wall_nx[w]
            data.wall_vy[w] = s * model.wall_ny[w]
    if kind == "biaxial":
        data.wall_vx[TOP] = 0.0
        data.wall_vy[TOP] = -velocity


def run_stage(
    model: Model,
    data: Data,
    *,
    name: str,
    kind: str,
    state: StageState,
    every: int,
    on_record: Callable[[Progress, StageState], None],
    duration: float | None = None,
    confining_stress: float = 0.0,
    velocity: float = 0.0,
    max_duration: float | None = None,
    until_eq: float | None = None,
    until_e1: float | None = None,
    kinetic_tol: float = 1e-6,
    stress_tol: float = 0.01,
    checks: int = 10,
    check_every: int = 50,
    mean_diameter: float = 1.0,
    stop_requested: Callable[[], bool] = lambda: False,
) -> StageState:
    """Run one stage to its end, or until stop_requested() is true at the end of a step."""
    box = kind in ("isotropic", "biaxial")
    h = model.dt
    warned = False
    while not state.done:
        if box:
            set_box_forces(model, data, confining_stress)
        step(model, data)
        state.steps += 1
        stage_time = data.time - state.start_time
        width, height = box_dimensions(data) if model.n_walls == 4 else (1.0, 1.0)
        sxx = syy = qp = e1 = e2 = 0.0
        inertia = float("nan")
        warnings: list[str] = []
        if box:
            sxx, syy = wall_stresses(data, width, height)
            p = 0.5 * (sxx + syy)
            qp = abs(syy - sxx) / (sxx + syy) if p > 0 else 0.0
            e1 = -math.log(height / state.h0)
            e2 = -math.log(width / state.l0)
        eps = 1e-12 * max(1.0, stage_time)
        if kind == "free":
            if stage_time >= duration - 0.5 * h:
                state.done, state.reason = True, "duration reached"
        elif kind == "isotropic":
            if state.steps % check_every == 0:
                ke = kinetic_energy(model, data) / (confining_stress * width * height)
                r = data.wall_reaction
                loads = (
                    r[LEFT, 0] / height,
                    -r[RIGHT, 0] / height,
                    r[BOTTOM, 1] / width,
                    -r[TOP, 1] / width,
                )
                err = max(abs(s / confining_stress - 1.0) for s in loads)
                if ke < kinetic_tol and err < stress_tol:
                    state.ok_checks += 1
                else:
                    state.ok_checks = 0
                if state.ok_checks >= checks:
                    state.done, state.reason = True, "equilibrium reached"
        elif kind == "biaxial":
            p = 0.5 * (sxx + syy)
            if p > 0:
                rate = velocity / height
                inertia = rate * mean_diameter * math.sqrt(model.density / p)
                if inertia > QUASI_STATIC_LIMIT and not warned:
                    warnings.append(
                        f"inertia number {inertia:.2e} exceeds {QUASI_STATIC_LIMIT:g}:"
                        " not quasi-static"
                    )
                    warned = True
            eq = e1 - e2
            if until_eq is not None and eq >= until_eq - eps:
                state.done, state.reason = True, f"eq = {eq:.4f} reached"
            elif until_e1 is not None and e1 >= until_e1 - eps:
                state.done, state.reason = True, f"e1 = {e1:.4f} reached"
            elif duration is not None and stage_time >= duration - 0.5 * h:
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
        if stop_requested() and not state.done:
            break
    return state


def now() -> float:
    """Wall-clock seconds (for progress estimates only)."""
    return _time.perf_counter()

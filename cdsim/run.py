"""A whole run: config -> scene -> stages -> run file, resumable.

Contract: :func:`run_config` builds the scene of a validated
:class:`cdsim.config.Config` (explicit bodies and walls, or a generated box
sample with four walls left, right, bottom, top), runs its stages in order,
each continuing from the last state of the previous one, and appends a record
to the HDF5 run file on every ``every``-th step of a stage and on its last
step. Each record holds the step row, the tables the config's ``output`` asks
for (contacts, bodies, walls) and the full engine state, so that ``resume``
continues from the last complete record and reproduces bit for bit what an
uninterrupted run writes. A SIGINT (Ctrl-C), SIGTERM or SIGHUP (what a batch
scheduler sends before it kills a job) stops at the end of the current step
and raises :class:`RunInterrupted`; the file then holds every record written
so far (a signal during start-up stops before the first step). A failed write
(disk full, file size limit, I/O error) raises :class:`RunWriteError`; the
file keeps its complete records (see there). A step whose state is no longer
finite, a grain past a wall, or a collapsed box raise :class:`RunFailed`
before the record is written: the file keeps the records before it.

The jobs around the loop live in their modules: the stage loop in
:mod:`cdsim.protocol.driver`, a record's tables in :mod:`cdsim.protocol.records`, the
guards in :mod:`cdsim.protocol.guards`, the signals in :mod:`cdsim.signals`, the
terminal reporter in :mod:`cdsim.reporting`; this module opens, resumes and writes the
run file and joins them.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import signal
import sys
from collections.abc import Callable
from pathlib import Path

from cdsim.config import Config, config_hash
from cdsim.engine.shapes import body_area
from cdsim.protocol.driver import StageRun, run_stages
from cdsim.protocol.guards import (
    RunFailed,
    blow_up,
    box_is_sound,
    collapse,
    state_is_finite,
    through_walls,
)
from cdsim.protocol.records import (
    INERTIA_FORM,
    UNITS,
    StepChecks,
    body_table,
    contact_table,
    resolved_config,
    step_row,
    wall_table,
)
from cdsim.protocol.scene import Scene, build_scene, counters_of, engine_state, restore_state
from cdsim.protocol.stages import Progress, StageState
from cdsim.reporting import Reporter
from cdsim.signals import Interrupt, RunInterrupted

from . import __version__

COMPILE_SECONDS = 60  # a first run's compilation, scripts/bench/first_run.py (README.md)
# s: a first step still running then is compiling the kernels, and the run says so; one
# that loads them from numba's cache ends well before (scripts/bench/first_run.py: a
# whole warm run of a tiny sample 6.6 s, a cold one 78 s; README.md, "First run")
COMPILE_NOTICE_AFTER = 10.0
COMPILE_NOTICE = f"compiling kernels (first run only, about {COMPILE_SECONDS} s)"

__all__ = [
    "COMPILE_SECONDS", "RunFailed", "RunInterrupted", "RunWriteError", "Scene", "StepChecks",
    "body_table", "build_scene", "contact_table", "engine_state", "resolved_config",
    "restore_state", "run_complete", "run_config", "state_is_finite", "step_row", "wall_table",
]  # fmt: skip


class RunWriteError(Exception):
    """Writing a record failed (disk full, file size limit, I/O error).

    The record being written is not committed: the file keeps exactly its
    complete records, as after a SIGKILL, and ``--resume`` continues it once
    there is room. The writer is left unclosed on purpose: after a failed
    write HDF5 cannot close the file safely (it may crash, or write more into
    it), so a process that gets this error should exit without closing it
    (the command line calls ``os._exit``).
    """


def _write_failure(out: Path, k: int, exc: BaseException) -> RunWriteError:
    """A one-line RunWriteError from an h5py/OS error (their messages span lines)."""
    from cdsim.io import is_space_error, resume_space_needed

    text = " ".join(str(exc).split())
    m = re.search(r"errno = (\d+)", text)
    errno_ = getattr(exc, "errno", None) or (int(m.group(1)) if m else None)
    why = f"{os.strerror(errno_)} (errno {errno_})" if errno_ else text[:200]
    if not is_space_error(exc):
        return RunWriteError(
            f"{out}: writing record {k} failed: {why}; the file keeps its {k} complete records "
            "(continue with --resume once the cause is fixed)"
        )
    need = resume_space_needed(out)
    return RunWriteError(
        f"{out}: writing record {k} failed: {why}: the disk is full or the file size limit "
        f"is reached; the file keeps its {k} complete records; a resume copies them into a "
        f"fresh file beside it and needs about {need / 1e6:.1f} MB free, then room for the "
        "records still to come (free some space, then continue with --resume)"
    )


def run_complete(config: Config, out: str | Path) -> bool:
    """Whether ``out`` is a run of ``config`` whose last stage is done: a ``--resume``
    of it has nothing to do and writes nothing."""
    from cdsim.io import read_run

    with read_run(out) as run:
        if run.attrs.get("config_hash") != config_hash(config) or len(run) == 0:
            return False
        st = run.state(len(run) - 1)
    if "counters" not in st:
        return False
    c = counters_of(st)
    return bool(c["done"]) and c["stage_index"] == len(config.stages) - 1


def run_config(
    config: Config,
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    quiet: bool = False,
    stop_after: Callable[[Progress], bool] | None = None,
) -> Path:
    """Run every stage of config into the run file `out`; returns its path.

    Raises :class:`RunInterrupted` after a SIGINT, SIGTERM or SIGHUP (or when
    ``stop_after`` returns True for a record) and :class:`RunWriteError` when a
    write fails; either way the file keeps every complete record and
    ``resume=True`` continues it bit for bit. Raises :class:`RunFailed` when the
    simulation cannot go on (the file keeps the records before). The signal
    handlers are in place from the start: a signal while the scene is built or
    the file is set up stops before the first step.
    """
    with Interrupt() as intr:
        return _run_config(config, Path(out), resume, force, quiet, stop_after, intr)


def _run_config(
    config: Config,
    out: Path,
    resume: bool,
    force: bool,
    quiet: bool,
    stop_after: Callable[[Progress], bool] | None,
    intr: Interrupt,
) -> Path:
    from cdsim.io import RunFileError, RunWriter, read_run

    def stopped_before(what: str) -> RunInterrupted:
        return RunInterrupted(f"interrupted ({intr.name}) {what}", out, data.step, intr.signum)

    scene = build_scene(config)
    model, data = scene.model, scene.data
    chash = config_hash(config)
    rep = Reporter(quiet)
    stage_state = StageState()
    with_checks = True  # StepChecks' columns (not in a file written before they existed)
    with_natural = True  # its natural-map columns (idem)
    resume_hint = f"cdsim run {config.source or 'CONFIG.yaml'} -o {out} --resume"
    if intr.flag:
        raise stopped_before(
            f"before the run started: {out} is unchanged (continue with: {resume_hint})"
            if resume
            else "before the run started: nothing was written"
        )
    if resume:
        if not out.exists():
            raise FileNotFoundError(f"{out}: no run file to resume")
        # Read the resume point before the writer opens the file: HDF5 refuses to open
        # a file a second time in one process while the writer holds it.
        with read_run(out) as run:
            same = run.attrs.get("config_hash") == chash
            n = len(run)
            st = run.state(n - 1) if same and n else None
            with_checks = n == 0 or "interval_steps" in run.steps.columns
            with_natural = n == 0 or "natural_residual" in run.steps.columns
        if st is not None:
            stage_state = restore_state(data, st)
        if same and stage_state.done and stage_state.index == len(config.stages) - 1:
            # its writer may have been killed after its last record or while closing:
            # then the file is closed as it would have (a file with nothing beside it
            # is not even opened)
            if RunWriter.settle(out):
                rep.say(f"{out}: run already complete; closed it (its writer had not)")
            else:
                rep.say(f"{out}: run already complete; nothing written")
            return out
        writer, n_written = RunWriter.resume(out, config_hash=chash)  # refuses another config
        if n_written != n:
            writer.close()
            raise RunFileError(f"{out}: the run file changed while resuming (another writer?)")
        if n:
            rep.say(f"resuming {out} after record {n - 1} (step {data.step})")
    else:
        static = {
            "body_shape": model.body_shape, "body_sides": model.body_sides,
            "body_diameter": 2 * model.body_radius, "body_mass": model.body_mass,
            "body_inertia": model.body_inertia, "wall_name": list(model.wall_name),
        }  # fmt: skip
        meta = {
            "cdsim_version": __version__, "name": config.name, "units": UNITS,
            "stages": [s.name for s in config.stages],
            "stage_kinds": [s.kind for s in config.stages],
            "inertia_number": INERTIA_FORM, "loose_solid_fraction": scene.loose_solid_fraction,
            "mean_diameter": scene.mean_diameter, "n_bodies": model.n_bodies,
            "wall_mass": [float(m) for m in scene.wall_mass],
            "grain_area": float(sum(body_area(int(a), int(b), float(r)) for a, b, r in zip(
                model.body_shape, model.body_sides, model.body_radius))),
            "resolved_config": resolved_config(config),
        }  # fmt: skip
        if scene.initial is not None:  # the source's bytes hashed once, when the run begins
            from cdsim.protocol.initial import file_sha256

            meta["initial"] = {**scene.initial, "sha256": file_sha256(config.initial_path)}
        writer = RunWriter.create(out, config_text=config.text, config_hash=chash, meta=meta,
                                  static=static, force=force)  # fmt: skip
    outp = config.output
    checks = StepChecks(natural=with_natural)
    failed: list[BaseException] = []
    # numba compiles the kernels in the first step when its cache has none for this
    # machine and this cdsim: a first step still running after COMPILE_NOTICE_AFTER
    notice = rep.later(COMPILE_NOTICE_AFTER, COMPILE_NOTICE)
    with intr:  # the writer is closed before the handlers go
        try:
            if intr.flag:  # while the file was being set up
                raise stopped_before(
                    f"before the first step; the {len(writer)} records written so far are in "
                    f"{out}. Continue with: {resume_hint}"
                )
            current: list[StageRun] = []  # the stage being run (for a failure's message)

            def on_stage(r: StageRun) -> None:
                current[:] = [r]
                n = len(config.stages)
                rep.say(f"stage {r.index + 1}/{n}: {r.spec.name} ({r.spec.kind})")

            def on_record(r: StageRun, p: Progress) -> None:
                m = r.model
                if not state_is_finite(m, data) or not math.isfinite(p.kinetic_energy):
                    raise blow_up(m, data, len(writer), str(out))
                gone = through_walls(m, data, len(writer), str(out))
                if gone is not None:
                    raise gone
                checks.see(data)
                record = (
                    step_row(p, r.state.index, checks.row(p) if with_checks else None),
                    contact_table(m, data) if outp.contacts else None,
                    body_table(m, data) if outp.bodies else None,
                    wall_table(m, data) if outp.walls else None,
                    engine_state(data, r.state),
                )
                # A failed write makes h5py print a traceback for each object it drops;
                # the RunWriteError's one line replaces them.
                held = io.StringIO()
                try:
                    with contextlib.redirect_stderr(held):
                        writer.append(*record)
                except (OSError, RuntimeError) as exc:  # h5py raises both for I/O errors
                    failed.append(exc)
                    writer.abandon()  # as a kill would leave it: no lock left behind
                    raise _write_failure(out, len(writer), exc) from exc
                sys.stderr.write(held.getvalue())
                checks.reset()
                for w in p.warnings:
                    rep.say(f"warning: {w}")
                rep.progress(p, r.spec, force=p.last)
                if p.last:
                    rep.say(f"stage {r.spec.name}: {p.reason} at t = {p.time:.4f} s")
                if stop_after is not None and stop_after(p):
                    intr.flag = True

            def on_step(r: StageRun) -> bool:  # after every step: the finite guard
                notice.cancel()  # the first step is done: no compile notice after it
                checks.see(data)
                if not state_is_finite(r.model, data):
                    raise blow_up(r.model, data, len(writer), str(out))
                return intr.flag

            try:
                stage_state = run_stages(
                    config, scene, state=stage_state, on_stage=on_stage, on_step=on_step,
                    on_record=on_record,
                )  # fmt: skip
            except (ValueError, ZeroDivisionError, OverflowError) as exc:
                # the stage's strains (logs of the box's sides) fail on a lost box
                if not current:
                    raise
                r = current[0]
                if r.box and not box_is_sound(data):
                    raise collapse(r.model, data, r.index, r.spec.kind, len(writer),
                                    str(out)) from exc  # fmt: skip
                if not state_is_finite(r.model, data):
                    raise blow_up(r.model, data, len(writer), str(out)) from exc
                raise
            last = len(config.stages) - 1
            if intr.flag and not (stage_state.done and stage_state.index == last):
                raise RunInterrupted(
                    f"interrupted at step {data.step} ({intr.name}); the {len(writer)} "
                    f"records written so far are in {out}. Continue with: {resume_hint}",
                    out, data.step, intr.signum or signal.SIGINT,
                )  # fmt: skip
        finally:
            notice.cancel()
            rep.close()
            if not failed:  # after a failed write HDF5 cannot close the file (RunWriteError)
                writer.close()
    return out

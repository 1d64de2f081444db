"""The command line: parses and delegates, no physics.

Exit status (contract; README.md's table lists every case): 0 success; 2 bad
usage or an invalid config (message on stderr naming the key path, what is
wrong and what is allowed; nothing is written), or a run file that cannot be
used (not one, too new, truncated or damaged, made from another config, exists
without --force, being written by another process, no records yet, records
that are not finite); 1 a failure while running (one line on stderr): a full
disk (the run file keeps its complete records and ``--resume`` continues it),
a simulation that blew up or a box that collapsed (the file keeps the records
before). 130, 143, 129 (128 + the signal, the shell convention): ``cdsim run``
stopped by SIGINT (Ctrl-C), SIGTERM or SIGHUP; it stops at the end of the
current step, the file holds every record written so far, and the message on
stderr gives the ``--resume`` command that continues it (to the same result,
bit for bit).
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

_STOP = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]


def _quit_starting(signum, frame) -> None:  # noqa: ANN001
    """A signal while the program starts (imports): nothing has been done yet."""
    os.write(2, f"interrupted ({signal.Signals(signum).name}) while starting: nothing was done\n"
             .encode())  # fmt: skip
    os._exit(128 + signum)


if Path(sys.argv[0]).name == "cdsim":  # the installed command, not an import (tests)
    for _sig in _STOP:  # until main() runs: no traceback from a Ctrl-C during the imports
        if signal.getsignal(_sig) in (signal.default_int_handler, signal.SIG_DFL):
            signal.signal(_sig, _quit_starting)

import click  # noqa: E402

from . import __version__  # noqa: E402


def _load(config_path: str):  # noqa: ANN202
    from cdsim.config import ConfigError, load_config

    try:
        return load_config(config_path)
    except ConfigError as e:
        click.echo(f"error: {config_path}: {e}", err=True)
        sys.exit(2)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="cdsim")
def main() -> None:
    """cdsim: 2D Contact Dynamics (Moreau-Jean, NLGS) for granular media."""
    for sig in _STOP:  # the usual handlers again (cdsim run installs its own)
        if signal.getsignal(sig) is _quit_starting:
            signal.signal(
                sig, signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL
            )


@main.command()
@click.argument("config", type=click.Path(dir_okay=False))
def check(config: str) -> None:
    """Validate CONFIG.yaml without running it."""
    cfg = _load(config)
    if cfg.initial is not None:
        from cdsim.config import ConfigError
        from cdsim.protocol.initial import load_initial

        try:
            start = load_initial(cfg).provenance
        except ConfigError as e:
            click.echo(f"error: {config}: {e}", err=True)
            sys.exit(2)
        kind = f"start from record {start['record']} of {cfg.initial.run}"
    elif cfg.sample is not None:
        kind = "generated sample"
    else:
        kind = f"{len(cfg.bodies)} bodies"
    click.echo(f"{config}: valid ({kind}, {len(cfg.stages)} stages)")


@main.command()
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="Run file to write (default runs/<config stem>.h5).")  # fmt: skip
@click.option("--resume", is_flag=True, help="Continue an interrupted run from its last record.")
@click.option("--force", is_flag=True, help="Overwrite an existing run file.")
@click.option("--quiet", is_flag=True,
              help="No progress; errors and the summary's warnings still print.")  # fmt: skip
@click.option("--strict", is_flag=True, help="Exit 1 when the run ends with any warning.")
def run(config: str, out: str | None, resume: bool, force: bool, quiet: bool,
        strict: bool) -> None:  # fmt: skip
    """Run every stage of CONFIG.yaml into one HDF5 run file.

    Ctrl-C (SIGINT), SIGTERM or SIGHUP stop at the end of the current step (exit status
    130, 143, 129); --resume continues.
    """
    for sig in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
        if sig is not None:  # until the run installs its own: stop, and say so
            signal.signal(sig, _stop_now)
    try:
        _run(config, out, resume, force, quiet, strict)
    except KeyboardInterrupt as e:  # RunInterrupted (says where and how to resume), or earlier
        signum = getattr(e, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        if e.args and str(e):
            text = str(e)
        elif _RUN["ended"]:  # after run_config returned: the file is complete
            text = f"interrupted ({name}) after the run ended: the run file is complete"
        else:
            text = f"interrupted ({name}) before the run started: " + (
                "the run file is unchanged" if resume else "nothing was written"
            )
        click.echo(text, err=True)
        sys.exit(128 + signum)


_RUN = {"ended": False}  # run_config has returned: a later signal finds the file complete


class _StopSignal(KeyboardInterrupt):
    """SIGTERM or SIGHUP before the run's own handlers are in place."""

    def __init__(self, signum: int) -> None:
        super().__init__()
        self.signum = signum


def _stop_now(signum, frame) -> None:  # noqa: ANN001
    raise _StopSignal(signum)


def _run(config: str, out: str | None, resume: bool, force: bool, quiet: bool,
         strict: bool = False) -> None:  # fmt: skip
    cfg = _load(config)
    if resume and force:
        click.echo("error: --resume and --force exclude each other", err=True)
        sys.exit(2)
    if out and out.endswith(("/", os.sep)):
        click.echo(f"error: -o {out}: names a directory; give the run file's name, e.g. "
                   f"{out}{Path(config).stem}.h5", err=True)  # fmt: skip
        sys.exit(2)
    path = Path(out) if out else Path("runs") / f"{Path(config).stem}.h5"
    if path.exists() and not (resume or force):
        click.echo(f"error: {path} exists; use --force to overwrite or --resume to continue",
                   err=True)  # fmt: skip
        sys.exit(2)
    if resume and not path.exists():
        click.echo(f"error: {path}: no run file to resume", err=True)
        sys.exit(2)
    from cdsim.config import ConfigError
    from cdsim.io import DiskFullError, RunFileError

    from .run import RunFailed, RunWriteError, run_complete, run_config

    try:
        complete = resume and run_complete(cfg, path)  # then nothing is written
        run_config(cfg, path, resume=resume, force=force, quiet=quiet)
        _RUN["ended"] = True
    except RunWriteError as e:
        # HDF5 cannot close a file whose writes failed (it may crash or write more): leave
        # it as a SIGKILL would, with its complete records, and exit at once.
        click.echo(f"error: {e}", err=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(1)
    except RunFileError as e:  # the run file cannot be used: the same status from every path
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    except (DiskFullError, RunFailed) as e:  # no room (nothing half-done), or the physics
        click.echo(f"error: {e}", err=True)
        sys.exit(1)
    except ConfigError as e:  # found when the run starts, e.g. the run file of initial:
        click.echo(f"error: {config}: {e}", err=True)
        sys.exit(2)
    except Exception as e:  # a failure while running: say what and where, exit 1
        click.echo(f"error: run failed: {type(e).__name__}: {' '.join(str(e).split())}", err=True)
        sys.exit(1)
    if not quiet and not complete:
        click.echo(f"wrote {path}")
    _summary(path, quiet, strict)


def _summary(path: Path, quiet: bool, strict: bool) -> None:
    """The closing summary of a run file on stderr (warnings even when quiet); with
    ``strict``, exit 1 when there is any warning."""
    from cdsim.io import RunFileError, read_run
    from cdsim.io.summary import print_summary

    try:
        with read_run(path) as r:
            warnings = print_summary(r, sys.stderr, quiet=quiet)
    except (RunFileError, OSError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    if strict and warnings:
        n = len(warnings)
        click.echo(f"error: --strict: {n} warning{'s' if n != 1 else ''} (exit status 1)",
                   err=True)  # fmt: skip
        sys.exit(1)


def _remove_empty(dirs: list[Path]) -> None:
    """Remove the directories a failed command made (innermost first) while they are empty."""
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            return


@main.command()
@click.argument("runfile", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default <run stem>-analysis/ beside RUNFILE).")  # fmt: skip
@click.option("--force", is_flag=True, help="Write into an output directory that is not empty.")
def analyze(runfile: str, out: str | None, force: bool) -> None:
    """Reduce RUN.h5 to CSV tables (curves.csv, polar.csv, force_pdf.csv, ...).

    Refuses an output directory that holds files unless --force.
    """
    from cdsim.analysis import analyze_run
    from cdsim.io import RunFileError, read_run
    from cdsim.io.summary import summary_lines

    path = Path(runfile)
    outdir = Path(out) if out else path.with_name(f"{path.stem}-analysis")
    if not force and outdir.is_dir() and any(outdir.iterdir()):
        click.echo(f"error: {outdir} exists and is not empty; use --force to overwrite",
                   err=True)  # fmt: skip
        sys.exit(2)
    made = [d for d in (outdir, *outdir.parents) if not d.exists()]
    try:
        with read_run(path) as r:
            written = analyze_run(r, outdir)
            summary = summary_lines(r)  # the closing summary of cdsim run, again
    except (RunFileError, FileNotFoundError, OSError) as e:
        _remove_empty(made)  # what a failed analysis made, so nothing is left half-done
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    for p in written.values() if isinstance(written, dict) else written:
        click.echo(f"wrote {p}")
    for line in summary:
        click.echo(line, err=True)


@main.command()
@click.argument("runfiles", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default: <run stem>-figures/ beside a single run file, "
                   "figures/ beside the first of several).")  # fmt: skip
@click.option("--format", "fmt", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="File format of the figures.")  # fmt: skip
@click.option("--dpi", type=click.FloatRange(min=10, max=2400), default=150.0,
              show_default=True, help="Resolution (raster formats and raster parts).")  # fmt: skip
@click.option("--x", "xaxis", type=click.Choice(["eq", "e1"]), default="eq", show_default=True,
              help="Strain axis of figures 2, 4, 5, 7: eq = e1 - e2, or e1.")  # fmt: skip
@click.option("--force", is_flag=True, help="Overwrite existing figure files.")
def figures(runfiles: tuple[str, ...], out: str | None, fmt: str, dpi: float, xaxis: str,
            force: bool) -> None:  # fmt: skip
    """Draw the study's seven figures from one or more run files (overlaid)."""
    from cdsim.analysis.figures import FiguresError, figure_paths, make_figures
    from cdsim.io import RunFileError, read_run, usable_run

    first = Path(runfiles[0])
    if out is not None:
        outdir = Path(out)
    elif len(runfiles) == 1:
        outdir = first.with_name(f"{first.stem}-figures")
    else:
        outdir = first.with_name("figures")
    existing = [p for p in figure_paths(outdir, fmt) if p.exists()]
    if existing and not force:
        click.echo(f"error: {existing[0]} exists; use --force to overwrite", err=True)
        sys.exit(2)
    try:
        runs = [usable_run(read_run(p)) for p in runfiles]
    except (RunFileError, FileNotFoundError, OSError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    labels = [Path(p).stem for p in runfiles]
    try:
        paths = make_figures(runs, outdir, labels=labels, fmt=fmt, dpi=dpi, x=xaxis, force=True)
    except FiguresError as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    for p in paths:
        click.echo(f"wrote {p}")


@main.command()
@click.argument("runfile", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default <run stem>-vtk/ beside the run file).")  # fmt: skip
@click.option("--records", default=None, metavar="SPEC",
              help="Records: all (default), indices and slices, e.g. 0,-1 or ::10.")  # fmt: skip
@click.option("--disk-segments", type=click.IntRange(min=3), default=None,
              help="Vertices of a disk's outline polygon (default 32).")  # fmt: skip
@click.option("--force", is_flag=True, help="Overwrite existing VTK files.")
def export(runfile: str, out: str | None, records: str | None, disk_segments: int | None,
           force: bool) -> None:  # fmt: skip
    """Write RUN.h5 as VTK files for ParaView: grains, contacts and walls per record (.vtu)
    and one time series of each (.pvd)."""
    from cdsim.analysis.vtk import DISK_SEGMENTS, ExportError, export_run, parse_records
    from cdsim.io import RunFileError, read_run

    path = Path(runfile)
    outdir = Path(out) if out else path.with_name(f"{path.stem}-vtk")
    try:
        with read_run(path) as r:
            result = export_run(r, outdir, parse_records(records, len(r)),
                                disk_segments=disk_segments or DISK_SEGMENTS,
                                force=force)  # fmt: skip
    except (RunFileError, ExportError, FileNotFoundError, OSError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    n = len(result.records)
    for kind, p in result.series.items():
        click.echo(f"wrote {p} ({n} records of {kind})")


@main.command()
@click.argument("sweepfile", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Sweep directory (default runs/sweeps/<sweep name>).")  # fmt: skip
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="A running Dask scheduler (default: a LocalCluster, one worker per core).",
)
@click.option("--workers", type=click.IntRange(1), default=None,
              help="LocalCluster workers (default: one per core).")  # fmt: skip
@click.option("--skip-invalid", is_flag=True,
              help="Mark members whose config is invalid and run the others.")  # fmt: skip
@click.option(
    "--analyze",
    "analyze_after",
    is_flag=True,
    help="Then analyse the members and write the ensemble tables and figures.",
)
@click.option("--eq-from", type=float, default=None,
              help="Residual state: biaxial records with eq >= this (default 0.25).")  # fmt: skip
def sweep(sweepfile: str, out: str | None, scheduler: str | None, workers: int | None,
          skip_invalid: bool, analyze_after: bool, eq_from: float | None) -> None:  # fmt: skip
    """Run the members of SWEEPFILE (a base config and what varies) on Dask.

    Run it again to skip the complete members and resume the others. Exit status 0
    when every member is complete, 1 when some failed, 2 for an invalid sweep file or
    member (nothing is run), 130 on Ctrl-C (members resume at the next run).
    """
    from .sweep import SweepError, load_sweep, run_sweep

    try:
        sw = load_sweep(sweepfile)
    except SweepError as e:
        click.echo(f"error: {sweepfile}: {e}", err=True)
        sys.exit(2)
    outdir = Path(out) if out else Path("runs") / "sweeps" / sw.name
    try:
        rows = run_sweep(
            sw, outdir, scheduler=scheduler, workers=workers, skip_invalid=skip_invalid,
            say=lambda t: click.echo(t, err=True),
        )  # fmt: skip
    except SweepError as e:
        click.echo(f"error: {sweepfile}: {e}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo(f"interrupted; run the same command again to continue {outdir}", err=True)
        sys.exit(130)
    counts: dict[str, int] = {}
    for r in rows.values():
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    click.echo(
        f"{outdir}/manifest.csv: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    )
    if analyze_after:
        _ensemble(outdir, eq_from)
    if counts.get("failed") or counts.get("pending"):
        sys.exit(1)


@main.command()
@click.argument("sweepdir", type=click.Path(file_okay=False, exists=True))
@click.option("--eq-from", type=float, default=None,
              help="Residual state: biaxial records with eq >= this (default 0.25).")  # fmt: skip
def ensemble(sweepdir: str, eq_from: float | None) -> None:
    """Analyse a sweep's complete members: ensemble tables and figures in SWEEPDIR."""
    _ensemble(Path(sweepdir), eq_from)


def _ensemble(outdir: Path, eq_from: float | None) -> None:
    from cdsim.analysis.ensemble import RESIDUAL_EQ_FROM, EnsembleError, analyze_sweep

    try:
        written = analyze_sweep(outdir, eq_from=RESIDUAL_EQ_FROM if eq_from is None else eq_from,
                                say=lambda t: click.echo(t, err=True))  # fmt: skip
    except EnsembleError as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    for p in written:
        click.echo(f"wrote {p}")


@main.command()
@click.argument("runfile", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="A .gif or .mp4 (default <run stem>-<stage>.gif beside RUNFILE).")  # fmt: skip
@click.option("--stage", default=None, help="Stage to show (default the last biaxial one).")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Every n-th record of the stage (and its last).")  # fmt: skip
@click.option("--fps", type=click.FloatRange(min=0.1, max=120), default=10.0,
              show_default=True, help="Frames per second.")  # fmt: skip
@click.option("--dpi", type=click.FloatRange(min=10, max=600), default=100.0,
              show_default=True, help="Resolution.")  # fmt: skip
@click.option("--force", is_flag=True, help="Overwrite an existing movie file.")
def movie(runfile: str, out: str | None, stage: str | None, every: int, fps: float, dpi: float,
          force: bool) -> None:  # fmt: skip
    """Animate the force network of RUN.h5 over a stage (GIF, or MP4 with ffmpeg)."""
    from cdsim.analysis.movie import MovieError, make_movie, movie_records
    from cdsim.io import RunFileError, read_run

    path = Path(runfile)
    try:
        with read_run(path) as r:
            name, _ = movie_records(r, stage, every)
            target = Path(out) if out else path.with_name(f"{path.stem}-{name}.gif")
            written = make_movie(r, target, stage=name, every=every, fps=fps, dpi=dpi,
                                 force=force)  # fmt: skip
    except (RunFileError, MovieError, FileNotFoundError, OSError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    click.echo(f"wrote {written}")


if __name__ == "__main__":
    main()

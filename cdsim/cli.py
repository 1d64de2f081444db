"""The command line: parses and delegates, no physics.

Every command follows one contract (README.md's table lists every case): an error is
one line on stderr beginning ``error:`` (click's usage errors too), outputs are
written whole or not at all (a command's output files are written into a hidden
directory beside the target and moved into it at the end: an interrupted or failed
command leaves nothing, :class:`_Staged`), and the exit statuses are those of
``cdsim run``. Exit status: 0 success; 2 bad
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
bit for bit). The other commands stopped by a signal exit with the same statuses,
after saying what is left and what to run next (tests/test_hostile_sweep.py).
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

_STOP = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]


def _quit_starting(signum, frame) -> None:  # noqa: ANN001
    """A signal while the program starts (imports): nothing has been done yet."""
    os.write(2, f"interrupted ({signal.Signals(signum).name}) while starting: nothing was done\n"
             .encode())  # fmt: skip
    os._exit(128 + signum)


def _is_command() -> bool:
    """The installed command itself: not an import (tests), nor a process it spawned (Dask's
    workers re-import the command's main module)."""
    if Path(sys.argv[0]).name != "cdsim":
        return False
    from multiprocessing.process import parent_process

    return parent_process() is None


_COMMAND = _is_command()
if _COMMAND:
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


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


NOTHING = "nothing was written"
_LEFT = {"text": NOTHING}  # what an interrupted command leaves (each command updates it)


class _Group(click.Group):
    """click's group, with one-line usage errors and signals turned into exit statuses.

    A usage error (a wrong option, a missing argument, a path that does not exist) is
    ``error: cdsim CMD: <what> (see cdsim CMD --help)``, exit status 2; SIGTERM and SIGHUP
    raise a KeyboardInterrupt (as SIGINT does) while a command runs, so every command
    stops through the same path and exits 128 + the signal.
    """

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,  # noqa: ANN001, ANN201
             **extra):  # fmt: skip
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        from .signals import route_swallowed

        old = {}
        _STOPPED.clear()
        _STOPPED["signum"] = 0
        _STOPPED["live"] = True
        for sig in _STOP:  # each a KeyboardInterrupt that remembers its signal
            with contextlib.suppress(ValueError):  # not the main thread
                old[sig] = signal.signal(sig, _stop_now)
        # one raised where Python only prints it (a weakref callback): the signal again
        unroute = route_swallowed(KeyboardInterrupt, _swallowed)
        try:
            code = self._run_main(args, prog_name, complete_var, **extra)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        finally:
            _STOPPED["live"] = False
            unroute()
            if _COMMAND:  # the command has ended (its outputs are whole, or none): a signal
                for sig in old:  # now must not kill it by the default action while Python
                    signal.signal(sig, signal.SIG_IGN)  # finalizes, without a word
            else:
                for sig, handler in old.items():
                    with contextlib.suppress(ValueError, TypeError):
                        signal.signal(sig, handler)
        if _COMMAND:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(OSError, ValueError):
                    stream.flush()
            os._exit(code)  # every output is closed: nothing is left for the finalization
        sys.exit(code)

    def _run_main(self, args, prog_name, complete_var, **extra) -> int:  # noqa: ANN001, ANN003
        try:
            rc = super().main(args, prog_name, complete_var, False, **extra)
            if _STOPPED["signum"]:  # raised where Python swallows it (a __del__): the command
                signum = _STOPPED["signum"]  # went on to its end
                _say(f"interrupted ({signal.Signals(signum).name}) as the command ended: "
                     f"{_LEFT['text']}")  # fmt: skip
                return 128 + signum
        except click.exceptions.Abort as e:  # a KeyboardInterrupt outside a command's guard
            signum = getattr(e.__cause__, "signum", signal.SIGINT)
            _say(f"interrupted ({signal.Signals(signum).name}): {_LEFT['text']}")
            return 128 + signum
        except click.ClickException as e:
            if type(e).__name__ == "NoArgsIsHelpError":  # plain `cdsim`: the help, as click does
                e.show()
                return e.exit_code
            ctx = getattr(e, "ctx", None)
            where = f"{ctx.command_path}: " if ctx is not None else ""
            hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
            if not isinstance(e, click.UsageError):
                hint = ""
            _say(f"error: {where}{_one_line(e.format_message())}{hint}")
            return e.exit_code
        return rc if isinstance(rc, int) else 0


def _say(text: str) -> None:
    with contextlib.suppress(OSError, ValueError):  # stderr closed: the status still tells
        click.echo(text, err=True)


def _guarded(fn: Callable) -> Callable:
    """A command's body with the contract's answers to a signal and to a failed write.

    KeyboardInterrupt (SIGINT, or SIGTERM, SIGHUP through :class:`_Group`): one line
    naming the signal and what is left (``_LEFT``), exit 128 + the signal. An OSError
    that means no room: exit 1; any other OSError (a read-only or missing place): exit
    2; both say that nothing was written (the outputs are staged, :class:`_Staged`).
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        _LEFT.update(text="nothing was written", where="")
        try:
            return fn(*args, **kwargs)
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", signal.SIGINT)
            if e.args and str(e):
                _say(str(e))
            else:
                again = "; run the same command again" if _LEFT["text"] == NOTHING else ""
                _say(f"interrupted ({signal.Signals(signum).name}): {_LEFT['text']}{again}")
            sys.exit(128 + signum)
        except OSError as e:
            _os_error(e)

    return wrapper


def _os_error(e: OSError, what: str = "") -> None:
    from cdsim.io import is_space_error

    where = f"{e.filename}: " if getattr(e, "filename", None) else _LEFT.get("where", "")
    why = e.strerror or _one_line(str(e))
    if is_space_error(e):
        _say(f"error: {what}{where}{why}: no room (the disk is full, or a quota or the file "
             f"size limit is reached); {_LEFT['text']}; free some space, then run the same "
             "command again")  # fmt: skip
        sys.exit(1)
    _say(f"error: {what}{where}{why}; {_LEFT['text']}")
    sys.exit(2)


class _Staged:
    """Output files written into a hidden directory beside ``outdir``, moved in at the end.

    ``with _Staged(outdir) as stage:`` the command writes into ``tmp``; :meth:`commit`
    moves every file into ``outdir`` (signals held off meanwhile: os.replace on one
    file system, no copy, no room needed), so an interrupted or failed command leaves
    neither a partial set of outputs nor the directories it made. ``path(p)`` maps a
    staged path to its final one.
    """

    def __init__(self, outdir: Path) -> None:
        self.outdir = Path(outdir)
        self.made = [d for d in (self.outdir, *self.outdir.parents) if not d.exists()]
        self.tmp: Path | None = None
        self.done = False
        self.prefix = f".{self.outdir.name}.partial-{os.getpid()}-"  # this process's own

    def __enter__(self) -> _Staged:
        if self.outdir.exists() and not self.outdir.is_dir():
            _say(f"error: {self.outdir} exists and is not a directory; nothing was written")
            sys.exit(2)
        try:
            self.outdir.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=self.prefix, dir=self.outdir.parent))
        except OSError as e:
            self.__exit__()
            _os_error(e, "cannot write here: ")
        except BaseException:  # a signal before the with block begins: __exit__ is not called
            self.__exit__()
            raise
        return self

    def path(self, p: str | os.PathLike) -> Path:
        p = Path(p)
        return self.outdir / p.relative_to(self.tmp) if self.tmp in p.parents else p

    def commit(self) -> None:
        held = [s for s in _STOP if hasattr(signal, "pthread_sigmask")]
        if held:
            signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            self.outdir.mkdir(parents=True, exist_ok=True)
            for f in sorted(self.tmp.iterdir()):
                os.replace(f, self.outdir / f.name)
            self.tmp.rmdir()
            self.done = True
            _LEFT["text"] = f"the outputs in {self.outdir} are complete"
        finally:
            if held:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, held)

    def __exit__(self, *exc) -> None:
        if self.done:
            return
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        elif self.outdir.parent.is_dir():  # made, but stopped before it was named
            for d in self.outdir.parent.glob(self.prefix + "*"):
                shutil.rmtree(d, ignore_errors=True)
        _remove_empty([d for d in self.made if d.exists()])


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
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
@_guarded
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
        for w in start.get("warnings", []):
            click.echo(f"warning: {w}", err=True)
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
@_guarded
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


_STOPPED = {"signum": 0}


def _stop_now(signum, frame) -> None:  # noqa: ANN001
    """SIGINT, SIGTERM, SIGHUP: a KeyboardInterrupt carrying the signal (remembered, in
    case Python swallows it: one raised inside a ``__del__`` is only printed). A second
    SIGTERM or SIGHUP while the command cleans up after the first is ignored (SIGKILL
    still ends it); every Ctrl-C raises."""
    if _in_finalizer(frame):  # Python would only print it: the same signal again, later
        _again(signum)
        return
    if _STOPPED["signum"] and signum != signal.SIGINT and _STOPPED.pop("again", 0) != signum:
        return
    _STOPPED["signum"] = _STOPPED["signum"] or signum
    raise _StopSignal(signum)


def _again(signum: int) -> None:
    """Deliver signum again in 50 ms (out of the finalizer it landed in), while the command
    runs; remembered meanwhile, so that a command ending first says it was interrupted."""
    import threading

    _STOPPED["signum"] = _STOPPED["signum"] or signum
    _STOPPED["again"] = signum
    again = threading.Timer(0.05, _resend, (signum,))
    again.daemon = True
    again.start()


def _resend(signum: int) -> None:
    if _STOPPED.get("live"):  # not after the command has ended (nor to another's handler)
        os.kill(os.getpid(), signum)


def _swallowed(exc: BaseException) -> None:
    """A KeyboardInterrupt Python swallowed (raised in a weakref callback, say): unprinted,
    its signal is delivered again (:func:`cdsim.signals.route_swallowed`)."""
    _again(getattr(exc, "signum", signal.SIGINT))


def _in_finalizer(frame, depth: int = 64) -> bool:  # noqa: ANN001
    """Whether the interrupted code runs inside a ``__del__`` (where an exception is lost)."""
    while frame is not None and depth > 0:
        if frame.f_code.co_name == "__del__":
            return True
        frame, depth = frame.f_back, depth - 1
    return False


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
        if resume and cfg.initial is not None:  # the source of initial: is still the same
            from cdsim.io import read_run
            from cdsim.protocol.initial import check_source_unchanged

            with read_run(path) as r:
                recorded = r.meta.get("initial")
            check_source_unchanged(cfg, recorded)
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

    try:
        with read_run(path) as r:
            warnings = _print_summary(r, quiet)
    except (RunFileError, OSError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    if strict and warnings:
        n = len(warnings)
        click.echo(f"error: --strict: {n} warning{'s' if n != 1 else ''} (exit status 1)",
                   err=True)  # fmt: skip
        sys.exit(1)


def _warnings(r) -> list:  # noqa: ANN001
    """The run's summary warnings, and those of where it started (``initial:``)."""
    from cdsim.io.summary import RunWarning, run_warnings

    start = r.meta.get("initial") or {}
    extra = [RunWarning("initial", "", str(w)) for w in start.get("warnings", [])]
    return extra + run_warnings(r)


def _print_summary(r, quiet: bool) -> list:  # noqa: ANN001
    from cdsim.io.summary import summary_lines

    warnings = _warnings(r)
    if warnings or not quiet:
        for line in summary_lines(r, warnings):
            click.echo(line, err=True)
    return warnings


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
@_guarded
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
    with _Staged(outdir) as stage:
        try:
            with read_run(path) as r:
                written = analyze_run(r, stage.tmp)
                summary = summary_lines(r, _warnings(r))  # the closing summary of cdsim run
        except (RunFileError, FileNotFoundError) as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        stage.commit()
    for p in written.values() if isinstance(written, dict) else written:
        click.echo(f"wrote {stage.path(p)}")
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
@_guarded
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
    except (RunFileError, FileNotFoundError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    labels = [Path(p).stem for p in runfiles]
    with _Staged(outdir) as stage:
        try:
            paths = make_figures(runs, stage.tmp, labels=labels, fmt=fmt, dpi=dpi, x=xaxis,
                                 force=True)  # fmt: skip
        except (FiguresError, RunFileError) as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        stage.commit()
    for p in paths:
        click.echo(f"wrote {stage.path(p)}")


@main.command()
@click.argument("runfile", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default <run stem>-vtk/ beside the run file).")  # fmt: skip
@click.option("--records", default=None, metavar="SPEC",
              help="Records: all (default), indices and slices, e.g. 0,-1 or ::10.")  # fmt: skip
@click.option("--disk-segments", type=click.IntRange(min=3, max=256), default=None,
              help="Vertices of a disk's outline polygon, 3 to 256 (default 32).")  # fmt: skip
@click.option("--force", is_flag=True, help="Overwrite existing VTK files.")
@_guarded
def export(runfile: str, out: str | None, records: str | None, disk_segments: int | None,
           force: bool) -> None:  # fmt: skip
    """Write RUN.h5 as VTK files for ParaView: grains, contacts and walls per record (.vtu)
    and one time series of each (.pvd)."""
    from cdsim.analysis.vtk import (
        DISK_SEGMENTS,
        ExportError,
        ExportNoRoom,
        export_run,
        export_targets,
        parse_records,
    )
    from cdsim.io import RunFileError, read_run

    path = Path(runfile)
    outdir = Path(out) if out else path.with_name(f"{path.stem}-vtk")
    try:
        with read_run(path) as r:
            recs = parse_records(records, len(r))
            if not force:
                for p in export_targets(outdir, recs):
                    if p.exists():
                        raise ExportError(f"{p} exists; use --force to overwrite")
            with _Staged(outdir) as stage:
                result = export_run(r, stage.tmp, recs, force=True, room_in=outdir.parent,
                                    disk_segments=disk_segments or DISK_SEGMENTS)  # fmt: skip
                stage.commit()
    except ExportNoRoom as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(1)
    except (RunFileError, ExportError, FileNotFoundError) as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    n = len(result.records)
    for kind, p in result.series.items():
        click.echo(f"wrote {stage.path(p)} ({n} records of {kind})")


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
@click.option("--workers", type=click.IntRange(1, 1024), default=None,
              help="LocalCluster workers (default: one per core).")  # fmt: skip
@click.option("--skip-invalid", is_flag=True,
              help="Mark members whose config is invalid and run the others.")  # fmt: skip
@click.option(
    "--analyze",
    "analyze_after",
    is_flag=True,
    help="Then analyse the complete members and write the ensemble tables and figures.",
)
@click.option("--eq-from", type=click.FloatRange(min=0.0, max=10.0), default=None,
              help="Residual state: biaxial records with eq >= this (default 0.25).")  # fmt: skip
@_guarded
def sweep(sweepfile: str, out: str | None, scheduler: str | None, workers: int | None,
          skip_invalid: bool, analyze_after: bool, eq_from: float | None) -> None:  # fmt: skip
    """Run the members of SWEEPFILE (a base config and what varies) on Dask.

    Run it again to skip the complete members and resume the others. Exit status 0
    when every member is complete; 1 when a member failed (or did not run); 2 for an
    invalid sweep file or member (nothing is run), or, with --skip-invalid, when the
    members that are not complete are invalid;
    130, 143, 129 when stopped by SIGINT, SIGTERM, SIGHUP (members resume at the next
    run). One sweep runs in a directory at a time.
    """
    from .sweep import SweepError, load_sweep, run_sweep

    try:
        sw = load_sweep(sweepfile)
    except SweepError as e:
        click.echo(f"error: {sweepfile}: {e}", err=True)
        sys.exit(2)
    outdir = Path(out) if out else Path("runs") / "sweeps" / sw.name
    again = f"cdsim sweep {sweepfile} -o {outdir}"
    _LEFT["text"] = (
        f"the complete members are kept ({outdir}/manifest.csv); continue with: {again} "
        "(complete members are skipped, the others resume)"
    )
    kept = _LEFT["text"]
    _LEFT["text"] = "nothing was written"  # until the manifest is there
    _LEFT["where"] = f"{outdir}: "
    try:
        rows = run_sweep(
            sw, outdir, scheduler=scheduler, workers=workers, skip_invalid=skip_invalid,
            say=lambda t: click.echo(t, err=True), ready=lambda: _LEFT.update(text=kept),
        )  # fmt: skip
    except SweepError as e:
        click.echo(f"error: {sweepfile}: {e}", err=True)
        sys.exit(2)
    counts: dict[str, int] = {}
    for r in rows.values():
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    click.echo(
        f"{outdir}/manifest.csv: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    )
    if analyze_after:
        if counts.get("complete"):
            _ensemble(outdir, None, eq_from, force=True, strict=False)
        else:
            click.echo(f"{outdir}: no complete member: nothing to analyse", err=True)
    bad = [r for r in rows.values() if r["status"] != "complete"]
    if bad:
        first = bad[0]
        detail = f": {first['error']}" if first.get("error") else ""
        more = f" (and {len(bad) - 1} more: see {outdir}/manifest.csv)" if len(bad) > 1 else ""
        click.echo(
            f"error: {len(bad)} of {len(rows)} members not complete: {first['member']} "
            f"{first['setting']} {first['status']}{detail}{more}; fix the cause, then "
            f"continue with: {again}",
            err=True,
        )
        sys.exit(1 if counts.get("failed") or counts.get("pending") else 2)


@main.command()
@click.argument("sweepdir", type=click.Path(file_okay=False, exists=True))
@click.option("-o", "--out", type=click.Path(file_okay=False), default=None,
              help="Output directory (default SWEEPDIR).")  # fmt: skip
@click.option("--force", is_flag=True, help="Overwrite the files of an earlier ensemble.")
@click.option("--strict", is_flag=True,
              help="Exit 1 when the ensemble ends with any warning.")  # fmt: skip
@click.option("--eq-from", type=click.FloatRange(min=0.0, max=10.0), default=None,
              help="Residual state: biaxial records with eq >= this (default 0.25).")  # fmt: skip
@_guarded
def ensemble(sweepdir: str, out: str | None, force: bool, strict: bool,
             eq_from: float | None) -> None:  # fmt: skip
    """Analyse a sweep's complete members: ensemble tables and figures (in SWEEPDIR, or -o).

    Refuses to overwrite the files of an earlier ensemble unless --force; with --strict
    exits 1 after writing when there is a warning (a setting none of whose members
    reaches the residual window, members at a stage's cap, members not complete).
    """
    _ensemble(Path(sweepdir), Path(out) if out else None, eq_from, force=force, strict=strict)


def _ensemble(sweepdir: Path, out: Path | None, eq_from: float | None, *, force: bool,
              strict: bool) -> None:  # fmt: skip
    from cdsim.analysis.ensemble import (
        RESIDUAL_EQ_FROM,
        EnsembleError,
        analyze_sweep,
        ensemble_paths,
    )

    outdir = out if out is not None else sweepdir
    existing = [p for p in ensemble_paths(outdir) if p.exists()]
    if existing and not force:
        click.echo(f"error: {existing[0]} exists (an earlier ensemble); use --force to "
                   "overwrite, or -o for another directory", err=True)  # fmt: skip
        sys.exit(2)
    warnings: list[str] = []
    with _Staged(outdir) as stage:
        try:
            written = analyze_sweep(
                sweepdir, eq_from=RESIDUAL_EQ_FROM if eq_from is None else eq_from,
                say=lambda t: click.echo(t, err=True), dest=stage.tmp, warnings=warnings,
            )  # fmt: skip
        except EnsembleError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        stage.commit()
    for p in written:
        click.echo(f"wrote {stage.path(p)}")
    for w in warnings:
        click.echo(f"warning: {w}", err=True)
    if strict and warnings:
        n = len(warnings)
        click.echo(f"error: --strict: {n} warning{'s' if n != 1 else ''} (exit status 1)",
                   err=True)  # fmt: skip
        sys.exit(1)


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
@_guarded
def movie(runfile: str, out: str | None, stage: str | None, every: int, fps: float, dpi: float,
          force: bool) -> None:  # fmt: skip
    """Animate the force network of RUN.h5 over a stage (GIF, or MP4 with ffmpeg)."""
    from cdsim.analysis.movie import MovieError, make_movie, movie_records
    from cdsim.io import RunFileError, read_run

    path = Path(runfile)
    made: list[Path] = []
    try:
        with read_run(path) as r:
            name, _ = movie_records(r, stage, every)
            target = Path(out) if out else path.with_name(f"{path.stem}-{name}.gif")
            made = [d for d in target.parents if not d.exists()]
            written = make_movie(r, target, stage=name, every=every, fps=fps, dpi=dpi,
                                 force=force)  # fmt: skip
            _LEFT["text"] = f"{written} is complete"
    except (RunFileError, MovieError) as e:
        _remove_empty(made)
        click.echo(f"error: {e}", err=True)
        sys.exit(2)
    except BaseException:
        _remove_empty(made)  # the movie file is written whole or not at all (atomic)
        raise
    click.echo(f"wrote {written}")


if __name__ == "__main__":
    main()

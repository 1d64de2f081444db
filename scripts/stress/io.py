"""Hostile files and places for `cdsim`: what each case exits with, says, and keeps.

Every case runs the installed `cdsim` command in a subprocess, in a fresh temporary
directory, on a small explicit scene (4 grains on a floor, 200 steps, a record every 5
steps: 40 records) whose uninterrupted run is the reference:

- full disks, as a file size limit (``ulimit -f``: RLIMIT_FSIZE set in the child,
  SIGXFSZ ignored so that writes fail with EFBIG): at creation, in the middle of a
  run, and for a resume with too little room, with none, and with the room its
  message names;
- kills and signals in the middle of a run (SIGKILL, SIGINT, SIGTERM, SIGHUP), then
  a resume;
- torn and damaged files: a killed run's file cut in half beside a journal cut to 100
  bytes (a half-finished copy), the same with the whole journal, without its journal,
  half of a closed file, an empty file, a text file;
- a run file without records (figures), a run file being written by another process
  (its lock held), an output naming a directory, a state that blows up;
- the other commands (``new_surfaces``): sweeps, ensembles, starts from another run
  (``initial:``), export, movie, figures and analyze under unbounded inputs, damaged
  manifests, places that cannot be written, full disks, busy directories and sources,
  replaced sources, signals in the middle; on a 16-disk compaction (the source) and two
  shears started from it.

"data kept" compares what is left with the reference, record by record (steps,
contacts, bodies and walls tables, floats by their bytes), and says whether the file
changed; for the other commands, what the case left in its directory. A case "held"
when it exits with the status the README's table gives it, without a traceback, with
one ``error:`` line (or the ``interrupted`` line of a signal) last, and kept what it
should (nothing DIFFERENT, CHANGED or left over). Prints a table of the counts per
command, then every case, and writes both to bench-results/stress_io.md.

    python -m scripts.stress.io          # a few minutes here (make stress-io)
"""

from __future__ import annotations

import datetime
import fcntl
import hashlib
import os
import platform
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scripts import ROOT

CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 120  # s: bound on any one command

EXAMPLES = ROOT / "configs" / "examples"
SCENE = (EXAMPLES / "column.yaml").read_text()  # 4 grains on a floor, 200 steps, 41 records
BLOW_UP = SCENE.replace(
    "bodies:",
    "  - {name: lid, point: [0.0, 0.3], normal: [0.0, -1.0], drive: {force: 1.0e300}, "
    "mass: 1.0e-300}\nbodies:",
)


def _limit(limit: int | None):  # noqa: ANN202
    def set_limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return set_limit


LAST_STDERR = {"text": ""}  # the whole stderr of the last command (tracebacks, error lines)


def cdsim(*args: str, cwd: Path, limit: int | None = None) -> tuple[int, str, float]:
    """(exit status, stderr's last line, seconds) of one command."""
    t0 = time.monotonic()
    proc = subprocess.run(
        [str(CDSIM), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        preexec_fn=_limit(limit),
    )
    LAST_STDERR["text"] = proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return proc.returncode, lines[-1] if lines else "", time.monotonic() - t0


def verdict(rc: int, expect: int, msg: str, data: str, stderr: str) -> str:
    """'held', or what failed: the status, a traceback, the message, what was kept."""
    why = []
    if rc != expect:
        why.append(f"exit {rc}, not {expect}")
    if "Traceback" in stderr:
        why.append("a traceback")
    if expect not in (0, -9):
        head = "interrupted" if expect >= 128 else "error: "
        if not msg.startswith(head):
            why.append(f"last line is not {head!r}")
        if sum(ln.startswith("error: ") for ln in stderr.splitlines()) > 1:
            why.append("several error lines")
    for bad in ("DIFFERENT", "FAILED", "CHANGED", "left:", "MISSING"):
        if bad in data:
            why.append(f"data: {bad}")
    return "held" if not why else "FAILED: " + "; ".join(why)


def start(cwd: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(CDSIM), *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def records(path: Path) -> int:
    """Complete records of a run file, also one being written (-1: none readable yet);
    tests/test_reliability.py polls a live run with it too."""
    from cdsim import read_run
    from cdsim.io import RunFileError

    try:
        with read_run(path) as run:
            return len(run)
    except RunFileError:
        return -1


def prefix_of_reference(path: Path, ref: Path) -> tuple[int, bool]:
    """(records in path, whether each is the reference's record, bit for bit)."""
    from cdsim import read_run

    with read_run(path) as run, read_run(ref) as rr:
        n = len(run)
        same = n <= len(rr)
        if n and same:
            for col in rr.steps.columns:
                a, b = run.steps[col].to_numpy(), rr.steps[col].to_numpy()[:n]
                same &= (
                    a.tolist() == b.tolist() if a.dtype == object else a.tobytes() == b.tobytes()
                )
        for k in range(n if same else 0):
            for t in ("contacts", "bodies", "walls"):
                ta, tb = getattr(run, t)(k), getattr(rr, t)(k)
                for col in tb.columns:
                    a, b = ta[col].to_numpy(), tb[col].to_numpy()
                    ok = (
                        a.tolist() == b.tolist()
                        if a.dtype == object
                        else a.tobytes() == b.tobytes()
                    )
                    same &= ok
        return n, same


def digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.read_bytes() if p.exists() else b"-")
    return h.hexdigest()


def debris(d: Path, keep: set[str]) -> str:
    extra = sorted(p.name for p in d.iterdir() if p.name not in keep)
    return "nothing left beside it" if not extra else "left: " + ", ".join(extra)


def kept(path: Path, ref: Path, total: int) -> str:
    n, same = prefix_of_reference(path, ref)
    return (
        f"{n} of {total} records, {'the reference' + chr(39) + 's bits' if same else 'DIFFERENT'}"
    )


def resumed(cfg: Path, d: Path, out: str, ref: Path, total: int, limit: int | None = None) -> str:
    rc, msg, _ = cdsim("run", str(cfg), "-o", out, "--resume", "--quiet", cwd=d, limit=limit)
    if rc != 0:
        return f"resume FAILED ({rc}: {msg})"
    n, same = prefix_of_reference(d / out, ref)
    return f"resume: exit 0, {n} records, {'identical' if same and n == total else 'DIFFERENT'}"


def killed_file(d: Path, cfg: Path, ref: Path, name: str, limit: int) -> Path:
    """A run file left open, with records: its writer stopped by a file size limit."""
    rc, msg, _ = cdsim("run", str(cfg), "-o", name, "--quiet", cwd=d, limit=limit)
    assert rc == 1, msg
    return d / name


PREP = (EXAMPLES / "sweep-prep.yaml").read_text()
SHEAR = (EXAMPLES / "sweep-shear.yaml").read_text()
GRID = "base: shear.yaml\ngrid:\n  gravity: [[0.0, 0.0], [0.0, -1.0]]\n"
HEADER = "member,setting,replica,seed,status,attempts,run_seconds,cpu_seconds,run_file,config,error"


def tree(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def leftover(d: Path, before: set[str]) -> str:
    """What a case left in its directory beyond ``before`` ('left: ...' if anything)."""
    extra = sorted(tree(d) - before)
    return "nothing left" if not extra else "left: " + ", ".join(extra[:6])


def signal_when(d: Path, args: list[str], ready, sig: int) -> tuple[int, str, str]:  # noqa: ANN001
    """Start cdsim, send sig once ready() is true (or it ended): (status, last line, stderr)."""
    proc = start(d, *args)
    end = time.monotonic() + TIMEOUT
    while not ready() and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.01)
    reached = proc.poll() is None
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=TIMEOUT)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else ""
    return proc.returncode, last if reached else f"(ended before the signal) {last}", err


def partial(d: Path) -> bool:
    """A command's hidden staging directory is there (it is writing its outputs)."""
    return any(".partial-" in p.name for p in d.iterdir())


def clear_partial(d: Path) -> None:
    """Remove staging directories a failed case left (reported already), so that the next
    case starts clean."""
    for p in d.iterdir():
        if ".partial-" in p.name:
            shutil.rmtree(p, ignore_errors=True)


def new_surfaces(work: Path, ref: Path, add) -> None:  # noqa: ANN001
    """sweep, ensemble, initial:, export, movie, figures and analyze (module docstring)."""
    from cdsim.config import load_config
    from cdsim.run import run_config

    base = work / "surfaces"
    base.mkdir()
    (base / "prep.yaml").write_text(PREP)
    (base / "shear.yaml").write_text(SHEAR)
    run_config(load_config(base / "prep.yaml"), base / "prep.h5", quiet=True)
    sweep_ok = base / "swept"  # a complete sweep (2 members), analysed: the reference
    sweep_ok.mkdir()
    for f in ("prep.h5", "shear.yaml"):
        shutil.copy(base / f, sweep_ok / f)
    (sweep_ok / "grid.yaml").write_text(GRID)
    rc, msg, _ = cdsim(
        "sweep",
        "grid.yaml",
        "-o",
        "out",
        "--workers",
        "2",
        "--analyze",
        "--eq-from",
        "0",
        cwd=sweep_ok,
    )
    add(
        "a grid over a list-valued key (gravity), then --analyze",
        rc,
        msg or "(none)",
        "ensemble.csv written" if (sweep_ok / "out/ensemble.csv").exists() else "MISSING",
        command="sweep",
        expect=0,
    )

    def place(name: str, files=("prep.h5", "shear.yaml"), grid: str = GRID) -> Path:  # noqa: ANN001
        d = base / re.sub(r"\W+", "-", name).strip("-")
        d.mkdir()
        for f in files:
            shutil.copy(base / f, d / f)
        (d / "grid.yaml").write_text(grid)
        return d

    # --- sweep: unbounded and unusable inputs (nothing may be written) ------------------
    for label, text in (
        ("replicas: 1000000000", "base: shear.yaml\nreplicas: 1000000000\n"),
        (
            "a grid of 10^8 combinations",
            "base: shear.yaml\ngrid:\n"
            + "".join(
                f"  {k}: {list(range(1, 11))}\n"
                for k in (
                    "solver.tolerance",
                    "solver.theta",
                    "solver.relaxation",
                    "solver.max_iterations",
                    "solver.alert",
                    "stages[0].velocity",
                    "stages[0].confining_stress",
                    "density",
                )
            ),
        ),
        ("a setting of seed", "base: shear.yaml\nsettings: [{seed: 3}]\n"),
        ("replicas.perturb: 1e300", "base: shear.yaml\nreplicas: {count: 2, perturb: 1.0e300}\n"),
        ("initial.run missing", "base: missing.yaml\n"),
    ):
        d = place(label, grid=text)
        if "missing" in label:
            (d / "missing.yaml").write_text(SHEAR.replace("prep.h5", "nowhere.h5"))
        before = tree(d)
        rc, msg, sec = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
        add(
            label,
            rc,
            msg,
            f"refused in {sec:.1f} s; " + leftover(d, before),
            command="sweep",
            expect=2,
        )
    d = place("binary base")
    (d / "shear.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    before = tree(d)
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
    add("a base: that is binary", rc, msg, leftover(d, before), command="sweep", expect=2)
    d = place("record out of range")
    (d / "shear.yaml").write_text(SHEAR.replace("{run: prep.h5}", "{run: prep.h5, record: 999}"))
    before = tree(d)
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", "--skip-invalid", cwd=d)
    man = (d / "out/manifest.csv").read_text() if (d / "out/manifest.csv").exists() else ""
    add(
        "members whose initial.record is out of range (--skip-invalid)",
        rc,
        msg,
        f"manifest: {man.count('invalid')} invalid",
        command="sweep",
        expect=2,
    )
    d = place("scheduler")
    before = tree(d)
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", "--scheduler", "nowhere", cwd=d)
    add(
        "--scheduler pointing at nothing",
        rc,
        msg,
        "member configs kept for the rerun",
        command="sweep",
        expect=2,
    )
    d = place("read-only place")
    before = tree(d)
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "/sys/cdsim-stress/out", cwd=d)
    add(
        "-o a place without permission (/sys)",
        rc,
        msg,
        leftover(d, before),
        command="sweep",
        expect=2,
    )
    d = place("full disk")
    before = tree(d)
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d, limit=256)
    add(
        "a full disk (ulimit -f 256 bytes)", rc, msg, leftover(d, before), command="sweep", expect=1
    )
    d = place("busy directory")
    (d / "out").mkdir()
    fd = os.open(d / "out/.sweep.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        before = tree(d)
        rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
    finally:
        os.close(fd)
    add(
        "a second sweep on a directory in use",
        rc,
        msg,
        leftover(d, before),
        command="sweep",
        expect=2,
    )
    for label, body in (
        ("binary", b"\x89PNG\r\n\x1a\n\x00\x00"),
        (
            "without its header",
            b"s000-r00,{},0,5,complete,1,1,1,members/s000-r00.h5,members/s000-r00.yaml,\n",
        ),
        (
            "with a redirected run_file",
            (
                HEADER + "\ns000-r00,{},0,5,complete,1,1,1,../../etc/x.h5,members/s000-r00.yaml,\n"
            ).encode(),
        ),
    ):
        d = place(f"manifest {label}")
        (d / "out").mkdir()
        (d / "out/manifest.csv").write_bytes(body)
        before = tree(d)
        rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
        add(f"a manifest {label}", rc, msg, leftover(d, before), command="sweep", expect=2)
        rc, msg, _ = cdsim("ensemble", "out", cwd=d)
        add(f"a manifest {label}", rc, msg, leftover(d, before), command="ensemble", expect=2)

    # --- sweep: signals, reruns, sources -------------------------------------------------
    d = place("sigterm")
    rc, msg, err = signal_when(
        d,
        ["sweep", "grid.yaml", "-o", "out", "--workers", "1"],
        lambda: (d / "out/manifest.csv").exists(),
        signal.SIGTERM,
    )
    lock = "lock left" if (d / "out/.sweep.lock").exists() else "no lock left"
    rc2, _, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
    rerun = f"rerun: exit {rc2}" + ("" if rc2 == 0 else " FAILED")
    add("SIGTERM mid-sweep, then the same command", rc, msg, f"{lock}; {rerun}",
        command="sweep", expect=143, stderr=err)  # fmt: skip
    d = place(
        "sigint validation",
        grid="base: base.yaml\nsettings:\n"
        + "".join(f"  - {{solver.tolerance: {1e-4 + k * 1e-9:.9e}}}\n" for k in range(3000)),
    )
    (d / "base.yaml").write_text(PREP)
    before = tree(d)
    t0 = time.monotonic()
    rc, msg, err = signal_when(
        d, ["sweep", "grid.yaml", "-o", "out"], lambda: time.monotonic() - t0 > 3.0, signal.SIGINT
    )
    add(
        "Ctrl-C while 3000 members are validated",
        rc,
        msg,
        leftover(d, before),
        command="sweep",
        expect=130,
        stderr=err,
    )
    d = base / "rerun"
    shutil.copytree(sweep_ok, d)
    cpu = (d / "out/manifest.csv").read_text()
    for label, text, held, changed in (
        ("a rerun of a complete sweep", cpu, "manifest (CPU times) unchanged",
         "manifest CHANGED"),
        ("a rerun after the manifest lost the members' status",
         cpu.replace(",complete,", ",pending,"), "CPU times kept", "manifest CHANGED (CPU times)"),
    ):  # fmt: skip
        if text != cpu:
            (d / "out/manifest.csv").write_text(text)
        rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
        same = (d / "out/manifest.csv").read_text() == cpu
        add(label, rc, msg, held if same else changed, command="sweep", expect=0)
    d = base / "replaced"
    shutil.copytree(sweep_ok, d)
    run_config(load_config(base / "prep.yaml"), d / "other.h5", quiet=True)
    os.replace(d / "other.h5", d / "prep.h5")
    rc, msg, _ = cdsim("sweep", "grid.yaml", "-o", "out", cwd=d)
    add(
        "the initial: source replaced after members ran",
        rc,
        msg,
        "members unchanged",
        command="sweep",
        expect=2,
    )
    m = "out/members/s000-r00"
    rc, msg, _ = cdsim("run", f"{m}.yaml", "-o", f"{m}.h5", "--resume", cwd=d)
    add(
        "resume of a member whose source was replaced",
        rc,
        msg,
        "run file unchanged",
        command="initial",
        expect=2,
    )

    # --- ensemble ------------------------------------------------------------------------
    d = base / "ensemble"
    shutil.copytree(sweep_ok, d)
    before = tree(d)
    rc, msg, _ = cdsim("ensemble", "out", cwd=d)
    add(
        "an earlier ensemble there, no --force",
        rc,
        msg,
        leftover(d, before),
        command="ensemble",
        expect=2,
    )
    rc, msg, _ = cdsim("ensemble", "out", "-o", "/sys/cdsim-stress/e", cwd=d)
    add(
        "-o a place without permission (/sys)",
        rc,
        msg,
        leftover(d, before),
        command="ensemble",
        expect=2,
    )
    rc, msg, _ = cdsim("ensemble", "out", "-o", "late", "--eq-from", "5", "--strict", cwd=d)
    warned = LAST_STDERR["text"].count("none of its members have a biaxial record")
    add(
        "no member reaches the residual window, --strict",
        rc,
        msg,
        f"{warned} settings warned of" + ("" if warned == 2 else " MISSING"),
        command="ensemble",
        expect=1,
    )
    before = tree(d)
    rc, msg, _ = cdsim("ensemble", "out", "-o", "e", cwd=d, limit=2048)
    add("a full disk (ulimit -f 2 kB)", rc, msg, leftover(d, before), command="ensemble", expect=1)
    t0 = time.monotonic()
    rc, msg, err = signal_when(
        d, ["ensemble", "out", "-o", "sig"], lambda: partial(d), signal.SIGTERM
    )
    add(
        "SIGTERM while the ensemble is written",
        rc,
        msg,
        leftover(d, before),
        command="ensemble",
        expect=143,
        stderr=err,
    )

    # --- initial: ------------------------------------------------------------------------
    for key, value in (("initial.perturb", "1.0e300"), ("density", "1.0e308")):
        d = place(f"initial {key}", files=("prep.h5",))
        text = (
            SHEAR.replace("initial: {run: prep.h5}", f"initial: {{run: prep.h5, perturb: {value}}}")
            if key == "initial.perturb"
            else SHEAR.replace("density: 2600.0", f"density: {value}")
        )
        (d / "c.yaml").write_text(text)
        before = tree(d)
        rc, msg, _ = cdsim("run", "c.yaml", "-o", "x.h5", cwd=d)
        add(f"{key}: {value}", rc, msg, leftover(d, before), command="initial", expect=2)
    d = place("being written", files=("prep.h5", "shear.yaml"))
    fd = os.open(d / ".prep.h5.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        rc, msg, _ = cdsim("check", "shear.yaml", cwd=d)
    finally:
        os.close(fd)
    add("a source still being written", rc, msg, "-", command="initial", expect=2)
    d = place("at cap", files=("prep.h5", "shear.yaml"))
    rc, msg, _ = cdsim("run", "shear.yaml", "-o", "x.h5", "--quiet", "--strict", cwd=d)
    said = "warning: initial: record" in LAST_STDERR["text"]
    add(
        "a start from a compaction stopped at its max_duration, --strict",
        rc,
        msg,
        "summary warns of it" if said else "warning MISSING",
        command="initial",
        expect=1,
    )

    # --- export, movie, figures, analyze ---------------------------------------------------
    d = place("outputs", files=("prep.h5",))
    shutil.copy(ref, d / "ref.h5")
    before = tree(d)
    for command, extra in (
        ("export", []),
        ("figures", []),
        ("analyze", []),
        ("movie", ["--stage", "settle"]),
    ):
        out = "o.gif" if command == "movie" else "o"
        rc, msg, _ = cdsim(command, "ref.h5", "-o", out, *extra, cwd=d, limit=4096)
        add("a full disk (ulimit -f 4 kB)", rc, msg, leftover(d, before), command=command, expect=1)
        rc, msg, _ = cdsim(
            command,
            "ref.h5",
            "-o",
            "/sys/cdsim-stress/o" + (".gif" if command == "movie" else ""),
            *extra,
            cwd=d,
        )
        add(
            "-o a place without permission (/sys)",
            rc,
            msg,
            leftover(d, before),
            command=command,
            expect=2,
        )
        for sig in (signal.SIGINT, signal.SIGTERM):
            target = d / out
            rc, msg, err = signal_when(
                d,
                [command, "ref.h5", "-o", out, *extra],
                (lambda: partial(d))
                if command != "movie"
                else (lambda: any(p.name.startswith(".o.gif.") for p in d.iterdir())),
                sig,
            )
            done = target.exists()
            if done:  # the outputs were in place when the signal came: they must be whole
                shutil.rmtree(target) if target.is_dir() else target.unlink()
            if msg.startswith("(ended before") or (done and rc == 0):
                continue  # the command had ended when the signal came: not a case
            note = ""
            if done:
                note = "; the outputs were complete" + (
                    "" if "complete" in msg else ", the message does not say so: MISSING"
                )
            left = leftover(d, before)
            clear_partial(d)
            add(
                f"{signal.Signals(sig).name} while it writes",
                rc,
                msg,
                left + note,
                command=command,
                expect=128 + sig,
                stderr=err,
            )
    rc, msg, _ = cdsim("export", "ref.h5", "--disk-segments", "1000000000", cwd=d)
    add("--disk-segments 1000000000", rc, msg, leftover(d, before), command="export", expect=2)
    rc, msg, _ = cdsim("export", "ref.h5", "--records", "0,99999", cwd=d)
    add("--records beyond the run", rc, msg, leftover(d, before), command="export", expect=2)
    rc, msg, _ = cdsim("movie", "ref.h5", "--stage", "nope", cwd=d)
    add("--stage that does not exist", rc, msg, leftover(d, before), command="movie", expect=2)
    rc, msg, _ = cdsim("figures", "ref.h5", "--dpi", "1e9", cwd=d)
    add("--dpi 1e9", rc, msg, leftover(d, before), command="figures", expect=2)
    rc, msg, _ = cdsim("analyze", "ref.h5", "--bogus", cwd=d)
    add("an unknown option", rc, msg, leftover(d, before), command="analyze", expect=2)


def main() -> None:
    rows: list[tuple[str, str, str, str]] = []
    work = Path(tempfile.mkdtemp(prefix="stress-io-"))
    try:
        cfg = work / "scene.yaml"
        cfg.write_text(SCENE)
        rc, msg, seconds = cdsim("run", str(cfg), "-o", "ref.h5", "--quiet", cwd=work)
        assert rc == 0, msg
        ref = work / "ref.h5"
        total = records(ref)
        size = ref.stat().st_size

        def case(name: str) -> Path:
            d = work / re.sub(r"\W+", "-", name).strip("-")
            d.mkdir()
            shutil.copy(cfg, d / "scene.yaml")
            return d

        def add(
            name: str,
            rc,
            msg: str,
            data: str,
            command: str = "run",  # noqa: ANN001
            expect: int | None = None,
            stderr: str | None = None,
        ) -> None:
            stderr = LAST_STDERR["text"] if stderr is None else stderr
            first = int(str(rc).split(",")[0])
            held = verdict(first, first if expect is None else expect, msg, data, stderr)
            msg = msg.replace(str(work), "").replace("|", "/")
            data = data.replace(str(work), "").replace("|", "/")
            rows.append((command, name, str(rc), msg, data, held))
            print(f"{command}: {name}: exit {rc}: {held}", file=sys.stderr, flush=True)

        # full disks
        d = case("full disk at creation")
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", cwd=d, limit=4096)
        add("full disk at creation (ulimit -f 4 kB)", rc, msg, debris(d, {"scene.yaml"}), expect=1)

        d = case("full disk mid-run")
        limit = int(size * 0.9)
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", "--quiet", cwd=d, limit=limit)
        err = LAST_STDERR["text"]
        data = (
            kept(d / "x.h5", ref, total) + "; " + debris(d, {"scene.yaml", "x.h5", "x.h5.journal"})
        )
        add(
            f"full disk mid-run (limit {limit // 1000} kB)",
            rc,
            msg,
            data + "; " + resumed(cfg, d, "x.h5", ref, total),
            expect=1,
            stderr=err,
        )

        for label, part in (("too little room", 0.5), ("no room at all", 0.0)):
            d = case(f"resume {label}")
            x = killed_file(d, d / "scene.yaml", ref, "x.h5", int(size * 0.9))
            before = digest(x, x.with_name("x.h5.journal"))
            lim = int(x.stat().st_size * part)
            rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", "--resume", cwd=d, limit=lim)
            same = (
                "file unchanged"
                if digest(x, x.with_name("x.h5.journal")) == before
                else "FILE CHANGED"
            )
            add(
                f"resume with {label} (limit {lim // 1000} kB)",
                rc,
                msg,
                f"{same}; {kept(x, ref, total)}; "
                + debris(d, {"scene.yaml", "x.h5", "x.h5.journal"}),
                expect=1,
            )

        from cdsim.io import resume_space_needed

        d = case("resume with the room named")
        x = killed_file(d, d / "scene.yaml", ref, "x.h5", int(size * 0.9))
        need = resume_space_needed(x)
        rc, msg, _ = cdsim(
            "run", "scene.yaml", "-o", "x.h5", "--resume", "--quiet", cwd=d, limit=need
        )
        n, same = prefix_of_reference(x, ref)
        add(
            f"resume with the room it names (limit {need // 1000} kB)",
            rc,
            msg or "(none)",
            f"{n} of {total} records, {'identical' if same and n == total else 'DIFFERENT'}; "
            + debris(d, {"scene.yaml", "x.h5"}),
            expect=0,
        )

        # kills and signals
        for sig in (signal.SIGKILL, signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            name = signal.Signals(sig).name
            d = case(f"{name} mid-run")
            proc = start(d, "run", "scene.yaml", "-o", "x.h5")
            end = time.monotonic() + TIMEOUT
            while records(d / "x.h5") < total // 3 and proc.poll() is None:
                if time.monotonic() > end:
                    raise SystemExit(f"{name}: no records in time")
                time.sleep(0.02)
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=TIMEOUT)
            lines = [ln for ln in err.strip().splitlines() if ln.strip()]
            msg = "(killed: no message)" if sig == signal.SIGKILL else (lines[-1] if lines else "")
            data = kept(d / "x.h5", ref, total) + "; " + resumed(cfg, d, "x.h5", ref, total)
            add(
                f"{name} mid-run",
                proc.returncode,
                msg,
                data,
                expect=-9 if sig == signal.SIGKILL else 128 + sig,
                stderr=err,
            )

        # torn and damaged files
        d = case("torn files")
        x = killed_file(d, d / "scene.yaml", ref, "x.h5", int(size * 0.9))
        raw, jraw = x.read_bytes(), x.with_name("x.h5.journal").read_bytes()
        torn = {
            "killed file cut in half, journal cut to 100 bytes": (raw[: len(raw) // 2], jraw[:100]),
            "killed file cut in half, whole journal": (raw[: len(raw) // 2], jraw),
            "killed file without its journal": (raw, None),
        }
        for label, (body, journal) in torn.items():
            t = d / "t.h5"
            t.write_bytes(body)
            j = d / "t.h5.journal"
            j.unlink(missing_ok=True)
            if journal is not None:
                j.write_bytes(journal)
            before = digest(t, j)
            rc, msg, sec = cdsim("analyze", "t.h5", "-o", "an", cwd=d)
            err = LAST_STDERR["text"]
            rc2, msg2, sec2 = cdsim("run", "scene.yaml", "-o", "t.h5", "--resume", cwd=d)
            if verdict(rc2, 2, msg2, "", LAST_STDERR["text"]) != "held":  # judged apart
                err += "\nerror: run --resume: " + verdict(rc2, 2, msg2, "", LAST_STDERR["text"])
            same = digest(t, j) == before and not (d / "an").exists()
            add(
                f"{label}: analyze, run --resume",
                rc if rc == rc2 else f"{rc}, {rc2}",
                msg,
                f"refused in {max(sec, sec2):.1f} s; "
                + ("unchanged, no output" if same else "CHANGED"),
                command="analyze, run",
                expect=2,
                stderr=err,
            )
        for label, body in (
            ("closed file cut in half", ref.read_bytes()[: size // 2]),
            ("empty file", b""),
            ("text file", b"step,time\n1,0.001\n"),
        ):
            t = d / "c.h5"
            t.write_bytes(body)
            rc, msg, _ = cdsim("analyze", "c.h5", "-o", "an", cwd=d)
            same = t.read_bytes() == body and not (d / "an").exists()
            add(
                f"{label}: analyze",
                rc,
                msg,
                "unchanged, no output" if same else "CHANGED",
                command="analyze",
                expect=2,
            )

        # other files and places
        d = case("no records")
        import cdsim.run as run_module
        from cdsim.config import load_config

        real = run_module.run_stages

        def interrupted(*a, **k) -> None:  # noqa: ANN002, ANN003
            raise KeyboardInterrupt

        run_module.run_stages = interrupted
        try:
            run_module.run_config(load_config(d / "scene.yaml"), d / "e.h5", quiet=True)
        except KeyboardInterrupt:
            pass
        finally:
            run_module.run_stages = real
        rc, msg, _ = cdsim("figures", "e.h5", "-o", "figs", cwd=d)
        add(
            "run file without records: figures",
            rc,
            msg,
            f"{records(d / 'e.h5')} records; " + debris(d, {"scene.yaml", "e.h5"}),
            command="figures",
            expect=2,
        )

        d = case("being written")
        x = killed_file(d, d / "scene.yaml", ref, "x.h5", int(size * 0.9))
        before = digest(x)
        fd = os.open(d / ".x.h5.lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            for extra in ("--force", "--resume"):
                rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", extra, cwd=d)
                add(
                    f"being written by another process: run {extra}",
                    rc,
                    msg,
                    "file unchanged" if digest(x) == before else "FILE CHANGED",
                    expect=2,
                )
        finally:
            os.close(fd)

        d = case("output names a directory")
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "newdir/", cwd=d)
        add("-o newdir/", rc, msg, debris(d, {"scene.yaml"}), expect=2)

        d = case("blow up")
        (d / "scene.yaml").write_text(BLOW_UP)
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", "--quiet", cwd=d)
        add(
            "a state that blows up (force 1e300 N on 1e-300 kg)",
            rc,
            msg,
            f"{records(d / 'x.h5')} records (finite); " + debris(d, {"scene.yaml", "x.h5"}),
            expect=1,
        )
        new_surfaces(work, ref, add)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    head = (
        f"cdsim {commit}, {platform.node()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC"
    )
    counts: dict[str, list[int]] = {}
    for command, *_, held in rows:
        c = counts.setdefault(command, [0, 0, 0])
        c[0] += 1
        c[1 if held == "held" else 2] += 1
    lines = [head, "", "| command | cases tried | held | failed |", "|---|---|---|---|"]
    lines += [f"| {k} | {a} | {b} | {c} |" for k, (a, b, c) in counts.items()]
    total = [sum(c[i] for c in counts.values()) for i in range(3)]
    lines += [f"| all | {total[0]} | {total[1]} | {total[2]} |", ""]
    lines += [
        "| command | case | exit | message | data kept | claim |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} | {e} | {f} |" for a, b, c, d, e, f in rows]
    text = "\n".join(lines) + "\n"
    out = ROOT / "bench-results"
    out.mkdir(exist_ok=True)
    (out / "stress_io.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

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
  (its lock held), an output naming a directory, a state that blows up.

"data kept" compares what is left with the reference, record by record (steps,
contacts, bodies and walls tables, floats by their bytes), and says whether the file
changed. Prints a Markdown table and writes it to bench-results/stress_io.md.

    python scripts/stress_io.py          # about a minute here (make stress-io)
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

ROOT = Path(__file__).resolve().parents[1]
CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 120  # s: bound on any one command

SCENE = """\
name: stress-io
seed: 1
gravity: [0.0, -9.81]
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
walls:
  - {name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}
bodies:
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0125]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0375]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0625]}
  - {shape: polygon, sides: 5, diameter: 0.025, position: [0.1, 0.0101127], angle: 0.3141592654}
solver: {dt: 1.0e-3}
stages:
  - {name: settle, kind: free, duration: 0.2}
output: {every: 5}
"""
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
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return proc.returncode, lines[-1] if lines else "", time.monotonic() - t0


def start(cwd: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(CDSIM), *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def records(path: Path) -> int:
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

        def add(name: str, rc: int, msg: str, data: str) -> None:
            msg = msg.replace(str(work), "").replace("|", "/")
            rows.append((name, str(rc), msg, data))
            print(f"{name}: exit {rc}", file=sys.stderr, flush=True)

        # full disks
        d = case("full disk at creation")
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", cwd=d, limit=4096)
        add("full disk at creation (ulimit -f 4 kB)", rc, msg, debris(d, {"scene.yaml"}))

        d = case("full disk mid-run")
        limit = int(size * 0.9)
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", "--quiet", cwd=d, limit=limit)
        data = (
            kept(d / "x.h5", ref, total) + "; " + debris(d, {"scene.yaml", "x.h5", "x.h5.journal"})
        )
        add(
            f"full disk mid-run (limit {limit // 1000} kB)",
            rc,
            msg,
            data + "; " + resumed(cfg, d, "x.h5", ref, total),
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
            add(f"{name} mid-run", proc.returncode, msg, data)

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
            rc2, _, sec2 = cdsim("run", "scene.yaml", "-o", "t.h5", "--resume", cwd=d)
            same = digest(t, j) == before and not (d / "an").exists()
            add(
                f"{label}: analyze, run --resume",
                rc if rc == rc2 else f"{rc}, {rc2}",
                msg,
                f"refused in {max(sec, sec2):.1f} s; "
                + ("unchanged, no output" if same else "CHANGED"),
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
            add(f"{label}: analyze", rc, msg, "unchanged, no output" if same else "CHANGED")

        # other files and places
        d = case("no records")
        import cdsim.run as run_module
        from cdsim.config import load_config

        real = run_module.run_stage

        def interrupted(*a, **k) -> None:  # noqa: ANN002, ANN003
            raise KeyboardInterrupt

        run_module.run_stage = interrupted
        try:
            run_module.run_config(load_config(d / "scene.yaml"), d / "e.h5", quiet=True)
        except KeyboardInterrupt:
            pass
        finally:
            run_module.run_stage = real
        rc, msg, _ = cdsim("figures", "e.h5", "-o", "figs", cwd=d)
        add(
            "run file without records: figures",
            rc,
            msg,
            f"{records(d / 'e.h5')} records; " + debris(d, {"scene.yaml", "e.h5"}),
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
                )
        finally:
            os.close(fd)

        d = case("output names a directory")
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "newdir/", cwd=d)
        add("-o newdir/", rc, msg, debris(d, {"scene.yaml"}))

        d = case("blow up")
        (d / "scene.yaml").write_text(BLOW_UP)
        rc, msg, _ = cdsim("run", "scene.yaml", "-o", "x.h5", "--quiet", cwd=d)
        add(
            "a state that blows up (force 1e300 N on 1e-300 kg)",
            rc,
            msg,
            f"{records(d / 'x.h5')} records (finite); " + debris(d, {"scene.yaml", "x.h5"}),
        )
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
    lines = [head, "", "| case | exit | message | data kept |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {e} |" for a, b, c, e in rows]
    text = "\n".join(lines) + "\n"
    out = ROOT / "bench-results"
    out.mkdir(exist_ok=True)
    (out / "stress_io.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

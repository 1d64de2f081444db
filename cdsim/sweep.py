"""Parameter sweeps and ensembles: many ordinary runs of one base config, on Dask.

A sweep file names a base config and what varies::

    base: ../configs/small/pentagons.yaml   # R; relative to the sweep file
    name: dt-study                          # default: the sweep file's stem
    set: {stages.shear.until.eq: 0.3}       # values every member takes (before its setting)
    grid:                                   # every combination (a cartesian product) ...
      solver.dt: [5.0e-4, 1.0e-3, 2.0e-3]
      friction.grain_grain: [0.2, 0.4]
    # settings:                             # ... or an explicit list (not both)
    #   - {solver.dt: 5.0e-4}
    #   - {solver.dt: 1.0e-3, solver.tolerance: 1.0e-3}
    replicas: 3                             # members per setting: seeds seed, seed+1, ...
    # replicas: {count: 8, seeds: [1, 2, 3, 4, 5, 6, 7, 8], perturb: 1.0e-8}

Keys are config keys in dotted form: ``solver.dt``, ``sample.sides``,
``stages.shear.velocity`` (a stage by its name) or ``stages[1].velocity`` (by its
index). ``perturb`` (only with a base that has ``initial:``) sets
``initial.perturb``, so that the replicas are seeded twins of one start. In a
string value ``{replica}`` and ``{seed}`` are replaced by the member's replica
index and seed: ``initial.run: ../prep/members/s000-r{replica:02d}.h5`` shears
replica r from the packing that replica r of another sweep compacted.

Member ``s<setting>-r<replica>`` (``s002-r01``) is an ordinary run: its config
(the base with the setting's values, ``seed`` and ``name`` set) is written to
``DIR/members/<id>.yaml`` and its run file to ``DIR/members/<id>.h5``; the whole
config is embedded in the run file as for any run. ``DIR/manifest.csv`` lists
member, setting (JSON), seed, status (pending, complete, failed, invalid),
attempts, run and CPU seconds, and the last error line; ``DIR/sweep.json`` the
sweep as parsed. Every member config is validated before anything runs: a bad
key or value is named with its member (:class:`SweepError`, exit status 2);
with ``skip_invalid`` such members are marked invalid and the others run.

Members run on Dask distributed (:func:`run_sweep`): a ``LocalCluster`` of one
single-threaded worker process per core by default, or any running scheduler
(``scheduler="tcp://host:8786"``: a dask-jobqueue SLURM cluster, a ``dask
scheduler`` with ``dask worker`` processes), the member files on a directory all
workers share. A worker runs ``python -m cdsim.cli run`` for its member (numba
single-threaded), with ``--resume`` when the member's run file exists, and if the
process fails (any exit but 0, 2 or 130), once more with ``--resume``; one
member failing never stops the others. Running the same sweep again skips the
complete members and resumes the others bit for bit (tests/test_sweep.py).

What a sweep refuses or reports (tests/test_hostile_sweep.py): more than
MAX_MEMBERS members, counted before any member is built; a setting or ``set``
that gives ``seed`` or ``name`` (the sweep sets each member's: seeds by
``replicas``); a second sweep in a directory another one is running in (a lock,
``DIR/.sweep.lock``, held while the sweep runs); a manifest that does not parse
(:func:`cdsim.io.manifest.read_manifest`); a member whose ``initial:`` source is
missing, being written, or lacks the record (invalid, before anything runs), or
whose source changed since the sweep first saw it: the sha256 of every source is
kept in ``sweep.json`` (``initial_sha256``) and checked on every run of the sweep
and by the worker before each member starts (a resume checks it against its run
file's own record: :func:`cdsim.protocol.initial.check_source_unchanged`). A
member whose run file is already complete is not run again: its CPU time stays
the one measured when it ran (``cpu_seconds`` and ``run_seconds`` add up the
attempts of every run of the sweep that ran it).
"""

from __future__ import annotations

import copy
import itertools
import json
import logging
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cdsim.config import (
    DEFAULT_SEED,
    INT64_MAX,
    MAX_PERTURB,
    ConfigError,
    key_parts,
    load_yaml,
    parse_config,
    set_key,
)
from cdsim.io.files import atomic_write_text
from cdsim.io.journal import journal_path
from cdsim.io.manifest import ManifestError, read_manifest, write_manifest

SWEEP_KEYS = ("base", "name", "set", "grid", "settings", "replicas")
REPLICA_KEYS = ("count", "seeds", "perturb")
MAX_MEMBERS = 10_000  # validating a member's config takes about 3 ms: 30 s at the bound
SWEEP_SET_KEYS = ("seed", "name")  # set by the sweep for each member: not in set/grid/settings
# exit statuses of `cdsim run` a retry cannot change: 2 an invalid config or unusable
# run file, 130 interrupted (the sweep itself was stopped)
NOT_RETRIED = (2, 130)


class SweepError(Exception):
    """An invalid sweep file or member config: ``path`` names the key ("" the file)."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


@dataclass(frozen=True)
class Member:
    """One run of a sweep."""

    id: str
    setting: int  # index into Sweep.settings
    replica: int
    seed: int
    values: dict  # dotted key -> value of the setting
    config: dict | None  # the member's config mapping (None when invalid)
    error: str = ""  # why the member's config is invalid


@dataclass
class Sweep:
    """A parsed sweep file."""

    name: str
    base: Path  # the base config file
    base_config: dict  # its YAML mapping
    keys: tuple[str, ...]  # the keys that vary
    settings: tuple[dict, ...]  # dotted key -> value, one per setting
    seeds: tuple[int, ...]  # one per replica
    perturb: float | None
    source: Path
    fixed: dict = field(default_factory=dict)  # dotted key -> value, every member
    members: list[Member] = field(default_factory=list)

    @property
    def invalid(self) -> list[Member]:
        return [m for m in self.members if m.config is None]


# --- parsing -----------------------------------------------------------------------
def _plain_number_list(value: Any, path: str) -> list:
    if not isinstance(value, list) or not value:
        raise SweepError(path, f"must be a non-empty list of values, got {_preview(value)}")
    return value


def _preview(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file and every member's config; raises SweepError."""
    src = Path(path)
    try:
        text = src.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError("", f"cannot read sweep file {src}: {exc}") from None
    try:
        data = load_yaml(text)
    except ConfigError as exc:
        raise SweepError("", exc.message) from None
    if not isinstance(data, Mapping):
        raise SweepError("", f"a sweep file is a mapping with keys {', '.join(SWEEP_KEYS)}")
    for key in data:
        if key not in SWEEP_KEYS:
            raise SweepError(str(key), f"unknown key; allowed keys: {', '.join(SWEEP_KEYS)}")
    if not isinstance(data.get("base"), str) or not data["base"]:
        raise SweepError("base", "missing required key; expected the path of a config file")
    base = Path(data["base"])
    if not base.is_absolute():
        base = src.parent / base
    try:
        base_config = load_yaml(base.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SweepError("base", f"cannot read config file {base}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise SweepError("base", f"{base}: not a config (not UTF-8 text: byte {exc.start} "
                         "is not)") from None  # fmt: skip
    except ConfigError as exc:
        raise SweepError("base", f"{base}: {exc}") from None
    if not isinstance(base_config, dict):
        raise SweepError("base", f"{base}: not a config mapping")
    name = data.get("name", src.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.+-]+", name):
        raise SweepError(
            "name", f"must be a name of letters, digits and _.+-, got {_preview(name)}"
        )

    fixed = data.get("set", {})
    if not isinstance(fixed, Mapping):
        raise SweepError("set", "must be a mapping of dotted config keys to values")
    fixed = {str(k): v for k, v in fixed.items()}
    for k in fixed:
        try:
            key_parts(k)
        except ValueError as exc:
            raise SweepError(f"set.{k}", str(exc)) from None
        _not_sweep_set(k, f"set.{k}")
    if "grid" in data and "settings" in data:
        raise SweepError("settings", "not allowed together with grid; give one of the two")
    if "grid" in data:
        grid = data["grid"]
        if not isinstance(grid, Mapping) or not grid:
            raise SweepError("grid", "must be a mapping of dotted config keys to lists of values")
        keys = tuple(str(k) for k in grid)
        values = [_plain_number_list(grid[k], f"grid.{k}") for k in keys]
        n_grid = math.prod(len(v) for v in values)
        if n_grid > MAX_MEMBERS:
            sizes = " x ".join(str(len(v)) for v in values)
            raise SweepError("grid", f"{sizes} = {n_grid} combinations: at most {MAX_MEMBERS} "
                             "members a sweep (split it into several sweeps)")  # fmt: skip
        settings = tuple(dict(zip(keys, combo)) for combo in itertools.product(*values))
    elif "settings" in data:
        items = data["settings"]
        if not isinstance(items, list) or not items:
            raise SweepError("settings", "must be a non-empty list of mappings key: value")
        if len(items) > MAX_MEMBERS:
            raise SweepError("settings", f"{len(items)} settings: at most {MAX_MEMBERS} members "
                             "a sweep (split it into several sweeps)")  # fmt: skip
        for i, item in enumerate(items):
            if not isinstance(item, Mapping):
                raise SweepError(f"settings[{i}]", f"must be a mapping, got {_preview(item)}")
        settings = tuple({str(k): v for k, v in item.items()} for item in items)
        keys = tuple(dict.fromkeys(k for s in settings for k in s))
    else:
        keys, settings = (), ({},)
    for k in keys:
        where = f"grid.{k}" if "grid" in data else "settings"
        try:
            key_parts(k)
        except ValueError as exc:
            raise SweepError(where, str(exc)) from None
        _not_sweep_set(k, where if "grid" in data else f"settings: {k}")

    reps = data.get("replicas", 1)
    perturb = None
    seed0 = base_config.get("seed", DEFAULT_SEED)
    seed0 = seed0 if isinstance(seed0, int) and not isinstance(seed0, bool) else DEFAULT_SEED
    if isinstance(reps, Mapping):
        for key in reps:
            if key not in REPLICA_KEYS:
                raise SweepError(
                    f"replicas.{key}", f"unknown key; allowed keys: {', '.join(REPLICA_KEYS)}"
                )
        count = reps.get("count")
        seeds = reps.get("seeds")
        if seeds is not None:
            if (
                not isinstance(seeds, list)
                or not seeds
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
            ):
                raise SweepError("replicas.seeds", "must be a non-empty list of integers >= 0")
            if count is not None and count != len(seeds):
                raise SweepError("replicas.count", f"is {count} but seeds lists {len(seeds)}")
            count = len(seeds)
        if "perturb" in reps:
            perturb = reps["perturb"]
            if (
                isinstance(perturb, bool)
                or not isinstance(perturb, (int, float))
                or not (math.isfinite(perturb) and 0 < perturb <= MAX_PERTURB)
            ):
                raise SweepError(
                    "replicas.perturb",
                    f"must be a number in (0, {MAX_PERTURB:g}] (x grain diameter: twins of one "
                    f"start), got {_preview(perturb)}",
                )
            if "initial" not in base_config:
                raise SweepError(
                    "replicas.perturb",
                    "needs a base config with initial: (twins perturb one saved start)",
                )
    else:
        count, seeds = reps, None
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SweepError("replicas", f"must be an integer >= 1 or a mapping, got {_preview(count)}")
    if len(settings) * count > MAX_MEMBERS:  # before a seed or a member is built
        raise SweepError(
            "replicas", f"{len(settings)} settings x {count} replicas = {len(settings) * count} "
            f"members: at most {MAX_MEMBERS} a sweep (split it into several sweeps)",
        )  # fmt: skip
    seeds = tuple(seeds) if seeds is not None else tuple(seed0 + r for r in range(count))
    if max(seeds) > INT64_MAX:
        raise SweepError("replicas", f"seeds up to {max(seeds)}: at most {INT64_MAX}")
    sweep = Sweep(name, base, base_config, keys, settings, seeds, perturb, src, fixed)
    sweep.members = _members(sweep)
    return sweep


def _not_sweep_set(key: str, where: str) -> None:
    if key in SWEEP_SET_KEYS:
        how = (
            "seed, seed+1, ... of the base, or replicas: {seeds: [...]}"
            if key == "seed"
            else "<the base's name>-<member id>"
        )
        raise SweepError(
            where, f"{key} is set by the sweep for each member ({how}); it cannot be set here"
        )


def _members(sweep: Sweep) -> list[Member]:
    base_name = str(sweep.base_config.get("name", sweep.name))
    out = []
    for si, values in enumerate(sweep.settings):
        for r, seed in enumerate(sweep.seeds):
            mid = f"s{si:03d}-r{r:02d}"
            cfg = copy.deepcopy(sweep.base_config)
            error = ""
            try:
                for key, value in [*sweep.fixed.items(), *values.items()]:
                    if isinstance(value, str) and "{" in value:
                        try:
                            value = value.format(replica=r, seed=seed)
                        except (KeyError, IndexError, ValueError) as exc:
                            raise ConfigError(key, f"bad placeholder in {value!r}: {exc}; "
                                              "allowed: {replica}, {seed}") from None  # fmt: skip
                    try:
                        set_key(cfg, key, value)
                    except ValueError as exc:
                        raise ConfigError(key, str(exc)) from None
                cfg["seed"] = seed
                cfg["name"] = f"{base_name}-{mid}"
                if sweep.perturb is not None:
                    set_key(cfg, "initial.perturb", sweep.perturb)
                parse_config(cfg)
            except ConfigError as exc:
                error = str(exc)
            out.append(Member(mid, si, r, seed, dict(values), None if error else cfg, error))
    return out


# --- files -------------------------------------------------------------------------
def _member_config_text(sweep: Sweep, member: Member, members_dir: Path) -> str:
    cfg = copy.deepcopy(member.config)
    init = cfg.get("initial")
    if isinstance(init, dict) and isinstance(init.get("run"), str):
        # a relative path is taken from the config's folder: rebase it on members/
        src = Path(init["run"])
        if not src.is_absolute():
            src = sweep.base.parent / src
        init["run"] = os.path.relpath(src.resolve(), members_dir.resolve())
    head = (
        f"# member {member.id} of sweep {sweep.name}: {json.dumps(member.values)}, "
        f"seed {member.seed}\n"
    )
    return head + yaml.safe_dump(cfg, sort_keys=False)


def _source_of(sweep: Sweep, member: Member) -> tuple[Path, int | str] | None:
    """(the resolved run file, the record) a member's ``initial:`` starts from, or None."""
    init = (member.config or {}).get("initial")
    if not isinstance(init, dict) or not isinstance(init.get("run"), str):
        return None
    src = Path(init["run"])
    if not src.is_absolute():
        src = sweep.base.parent / src
    return src.resolve(), init.get("record", "last")


def check_sources(sweep: Sweep) -> None:
    """Mark invalid (in place) the members whose ``initial:`` source cannot be started
    from: missing, being written, not a run file, without the record
    (:func:`cdsim.protocol.initial.probe_source`; each source and record probed once)."""
    from cdsim.protocol.initial import probe_source

    seen: dict[tuple[Path, int | str], str | None] = {}
    for i, m in enumerate(sweep.members):
        src = _source_of(sweep, m)
        if src is None:
            continue
        if src not in seen:
            seen[src] = probe_source(*src)
        if seen[src]:
            sweep.members[i] = Member(m.id, m.setting, m.replica, m.seed, m.values, None,
                                      seen[src])  # fmt: skip


def _refuse_invalid(sweep: Sweep) -> None:
    m = sweep.invalid[0]
    more = f" (and {len(sweep.invalid) - 1} more)" if len(sweep.invalid) > 1 else ""
    raise SweepError(f"member {m.id} {json.dumps(m.values)}", f"{m.error}{more}")


def _read_info(out: Path) -> dict:
    path = out / "sweep.json"
    if not path.exists():
        return {}
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError):
        info = None
    if not isinstance(info, dict):
        raise SweepError("", f"{path}: damaged (not the JSON mapping a sweep writes); remove it "
                         "and run the sweep again (its complete members are kept)")  # fmt: skip
    return info


def source_hashes(sweep: Sweep, out: Path, rows: dict) -> dict[str, str]:
    """sha256 of every ``initial:`` source, by its path relative to ``out``; SweepError when
    one differs from the sha256 ``sweep.json`` recorded and a member already ran from it."""
    from cdsim.protocol.initial import file_sha256

    recorded = _read_info(out).get("initial_sha256") or {}
    users: dict[str, list[str]] = {}
    for m in sweep.members:
        src = _source_of(sweep, m)
        if src is not None:
            users.setdefault(os.path.relpath(src[0], out.resolve()), []).append(m.id)
    hashes = {}
    for rel, ids in users.items():
        path = (out / rel).resolve()
        if not path.is_file():
            continue  # its members are invalid (check_sources)
        sha = file_sha256(path)
        ran = [i for i in ids if (out / "members" / f"{i}.h5").exists()]
        if ran and recorded.get(rel) not in (None, sha):
            raise SweepError(
                f"member {ran[0]}",
                f"initial.run {path} changed since members started from it (sha256 "
                f"{sha[:12]}..., the sweep recorded {str(recorded[rel])[:12]}...); restore it, "
                "or run the sweep into another directory (-o) to start every member again",
            )
        hashes[rel] = sha
    return hashes


def prepare(sweep: Sweep, outdir: str | os.PathLike, skip_invalid: bool = False) -> dict:
    """Write the sweep directory's member configs, sweep.json and manifest; returns rows.

    Raises SweepError naming the first invalid member unless ``skip_invalid``.
    Rows of a manifest already there keep their status, attempts and times.
    """
    if sweep.invalid and not skip_invalid:
        _refuse_invalid(sweep)
    out = Path(outdir)
    members_dir = out / "members"
    try:
        old = {r["member"]: r for r in read_manifest(out)}
    except ManifestError as exc:
        raise SweepError("", str(exc)) from None
    members_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    for m in sweep.members:
        cfg_path = members_dir / f"{m.id}.yaml"
        run_path = members_dir / f"{m.id}.h5"
        row = {
            "member": m.id, "setting": json.dumps(m.values, sort_keys=True),
            "replica": m.replica, "seed": m.seed, "status": "pending", "attempts": 0,
            "run_seconds": "", "cpu_seconds": "", "run_file": f"members/{m.id}.h5",
            "config": f"members/{m.id}.yaml", "error": "",
        }  # fmt: skip
        if m.config is None:
            row.update(status="invalid", error=m.error)
        else:
            text = _member_config_text(sweep, m, members_dir)
            if not cfg_path.exists() or cfg_path.read_text(encoding="utf-8") != text:
                if cfg_path.exists() and (run_path.exists() or journal_path(run_path).exists()):
                    raise SweepError(
                        f"member {m.id}",
                        f"its config differs from the one its run file {run_path} was made "
                        "from (the sweep file or its base changed); run the changed sweep "
                        "into another directory (-o), or remove that member's .h5 to rerun it",
                    )
                atomic_write_text(cfg_path, text)
            prev = old.get(m.id)
            if prev and prev.get("setting") == row["setting"] and run_path.exists():
                # what earlier runs of the sweep spent on it is kept (and added to)
                row.update({k: prev[k] for k in ("attempts", "run_seconds", "cpu_seconds")})
                if prev.get("status") == "complete":
                    row["status"] = "complete"
        rows[m.id] = row
    hashes = source_hashes(sweep, out, rows)
    info = {
        "name": sweep.name, "base": os.path.relpath(sweep.base.resolve(), out.resolve()),
        "keys": list(sweep.keys), "set": sweep.fixed, "settings": list(sweep.settings),
        "seeds": list(sweep.seeds),
        "perturb": sweep.perturb, "members": len(sweep.members), "initial_sha256": hashes,
    }  # fmt: skip
    atomic_write_text(out / "sweep.json", json.dumps(info, indent=1, default=str) + "\n")
    write_manifest(out, rows)
    return rows


# --- one member (runs on a Dask worker) --------------------------------------------
def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """The member process gets SIGKILL when its worker dies (Linux), as a killed run:
    its file keeps its complete records and the next sweep resumes it."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _complete_already(config: str, run_file: str) -> bool:
    """Whether the member's run file is a complete run of its config (a resume would
    do nothing): read from the file, no process started. A complete file that a writer
    killed after its last record left open, or beside its journal, is settled as the
    resume of a complete run settles it (:meth:`cdsim.io.RunWriter.settle`)."""
    if not Path(run_file).exists():
        return False
    try:
        from cdsim.config import load_config
        from cdsim.io import RunWriter
        from cdsim.run import run_complete

        if not run_complete(load_config(config), run_file):
            return False
        RunWriter.settle(run_file)
        return True
    except Exception:  # unreadable, another config, a live writer: `cdsim run` says why
        return False


def run_member(config: str, run_file: str, attempts: int = 2,
               sources: dict[str, str] | None = None) -> dict:  # fmt: skip
    """Run (or resume) one member's config into its run file; the task a worker runs.

    Up to ``attempts`` processes: the first resumes the run file if it exists, a
    second (after a failure other than exit 2 or 130) resumes what the first wrote.
    ``sources``: the sha256 its ``initial:`` source must have (path -> hex), checked
    before each process starts (a differing source: status invalid, nothing run). A run
    file that is already complete is not run again (``noop``: no time is added).
    Returns {status, attempts, run_seconds, cpu_seconds, returncode, error, noop}.
    """
    import resource

    if _complete_already(config, run_file):
        return {"status": "complete", "attempts": 0, "returncode": 0, "error": "",
                "run_seconds": 0.0, "cpu_seconds": 0.0, "noop": True}  # fmt: skip
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    rc, err, n = 1, "", 0
    while n < attempts:
        changed = _changed_source(sources)
        if changed:
            rc, err = 2, changed
            break
        n += 1
        cmd = [sys.executable, "-m", "cdsim.cli", "run", config, "-o", run_file, "--quiet"]
        if Path(run_file).exists():
            cmd.append("--resume")
        kw = {"preexec_fn": _die_with_parent} if sys.platform.startswith("linux") else {}
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, **kw)
        rc = proc.returncode
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        err = lines[-1] if lines else (f"killed by signal {-rc}" if rc < 0 else f"exit {rc}")
        if rc == 0 or rc in NOT_RETRIED:
            break
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if rc == 0:
        status, err = "complete", ""
    elif rc == 2:
        status = "invalid"
    elif rc == 130:
        status = "pending"
    else:
        status = "failed"
    return {
        "status": status, "attempts": n, "returncode": rc, "error": err[:500], "noop": False,
        "run_seconds": round(time.perf_counter() - t0, 3),
        "cpu_seconds": round((cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime), 3),
    }  # fmt: skip


def _changed_source(sources: dict[str, str] | None) -> str:
    """The error line of an ``initial:`` source whose sha256 is not the expected one."""
    from cdsim.protocol.initial import file_sha256

    for path, sha in (sources or {}).items():
        try:
            now = file_sha256(Path(path))
        except OSError as exc:
            return f"error: initial.run: {path}: {exc.strerror}"
        if now != sha:
            return (f"error: initial.run: {path} changed since the sweep started (sha256 "
                    f"{now[:12]}..., expected {sha[:12]}...); nothing was run")  # fmt: skip
    return ""


def _add_times(row: dict, res: dict) -> None:
    """A member's row after a task: the status and error, the attempts and times added to
    what earlier runs of the sweep spent on it (a no-op task adds nothing)."""
    row.update(status=res["status"], error=res.get("error", ""))
    if res.get("noop"):
        return
    for key in ("attempts", "run_seconds", "cpu_seconds"):
        try:
            before = float(row.get(key) or 0)
        except ValueError:
            before = 0.0
        total = before + float(res.get(key) or 0)
        row[key] = int(total) if key == "attempts" else round(total, 3)


# --- the sweep -----------------------------------------------------------------------


def _client(scheduler: str | None, workers: int | None):  # noqa: ANN202
    """A Dask client: of the scheduler at ``scheduler``, or of a new LocalCluster."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout=30), None
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # the workers inherit it
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
        silence_logs=logging.ERROR,
        # no dashboard; the scheduler's own HTTP server (health checks) on a free port, not
        # on 8787, which another cluster may hold ("Port 8787 is already in use" warnings)
        scheduler_kwargs={"dashboard_address": ":0"},
    )  # fmt: skip
    return Client(cluster), cluster


class SweepInterrupted(KeyboardInterrupt):
    """A signal (``signum``) stopped the sweep; the complete members are in the manifest."""

    def __init__(self, signum: int) -> None:
        super().__init__()
        self.signum = signum


def _start_client(scheduler: str | None, workers: int | None):  # noqa: ANN202
    """:func:`_client`, with SIGINT, SIGTERM and SIGHUP held until the cluster is up (a
    cluster stopped half-way through its start cannot be closed cleanly); a signal that
    came meanwhile closes it and raises SweepInterrupted."""
    stop = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]
    got: list[int] = []
    old = {}
    try:
        for sig in stop:
            old[sig] = signal.signal(sig, lambda signum, frame: got.append(signum))
    except ValueError:  # not the main thread: no handlers to hold
        pass
    try:
        client, cluster = _client(scheduler, workers)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if got:
        client.close()
        if cluster is not None:
            cluster.close()
        raise SweepInterrupted(got[0])
    return client, cluster


def run_sweep(
    sweep: Sweep,
    outdir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    skip_invalid: bool = False,
    say: Callable[[str], None] = print,
    ready: Callable[[], None] | None = None,
) -> dict[str, dict]:
    """Run every member that is not complete; returns the manifest rows by member.

    Complete members (manifest and run file) are skipped; the others are submitted
    to the Dask cluster, and the manifest is rewritten as each one ends. ``ready`` is
    called once the manifest is written (from then on a stopped sweep is resumable).
    """
    from cdsim.io.journal import LockHeld, acquire_lock, release_lock

    out = Path(outdir)
    check_sources(sweep)
    if sweep.invalid and not skip_invalid:
        _refuse_invalid(sweep)  # before anything is written
    made = [d for d in (out, *out.parents) if not d.exists()]
    out.mkdir(parents=True, exist_ok=True)
    lock = out / ".sweep.lock"
    try:
        fd = acquire_lock(lock)
    except LockHeld:
        raise SweepError(
            "", f"{out}: another sweep is running in this directory (its lock {lock} is held); "
            "wait for it to end, or give another directory with -o",
        ) from None  # fmt: skip
    fresh = out in made  # this sweep made the directory: a failure before the manifest
    try:  # exists removes it (nothing half-done)
        return _run_sweep(sweep, out, scheduler, workers, skip_invalid, say, ready)
    except BaseException:
        if fresh and not (out / "manifest.csv").exists():
            import shutil

            release_lock(lock, fd)
            fd = None
            shutil.rmtree(out, ignore_errors=True)
            for d in made[1:]:
                try:
                    d.rmdir()
                except OSError:
                    break
        raise
    finally:
        if fd is not None:
            release_lock(lock, fd)


def _run_sweep(sweep: Sweep, out: Path, scheduler: str | None, workers: int | None,
               skip_invalid: bool, say: Callable[[str], None],
               ready: Callable[[], None] | None = None) -> dict[str, dict]:  # fmt: skip
    from dask.distributed import as_completed

    from .reporting import fmt_seconds

    rows = prepare(sweep, out, skip_invalid=skip_invalid)
    if ready is not None:  # the manifest is written: what a stop leaves is resumable
        ready()
    hashes = _read_info(out).get("initial_sha256") or {}
    sources = {str((out / rel).resolve()): sha for rel, sha in hashes.items()}
    # replica-major: every setting gets its first replica before any gets a second, so a
    # sweep stopped part way has balanced ensembles (Dask runs tasks in submission order)
    todo = sorted(
        (m for m in sweep.members if rows[m.id]["status"] not in ("complete", "invalid")),
        key=lambda m: (m.replica, m.setting),
    )
    done_before = sum(r["status"] == "complete" for r in rows.values())
    say(
        f"sweep {sweep.name}: {len(sweep.members)} members ({len(sweep.settings)} settings x "
        f"{len(sweep.seeds)} replicas), {done_before} complete, {len(todo)} to run, "
        f"{len(sweep.invalid)} invalid -> {out}"
    )
    if not todo:
        return rows
    try:
        client, cluster = _start_client(scheduler, workers)
    except (OSError, ValueError, TypeError) as exc:  # no scheduler there, or no address
        if not scheduler:
            raise
        raise SweepError(
            "", f"--scheduler {scheduler}: cannot connect: {exc} (give the address a running "
            "Dask scheduler prints, tcp://HOST:PORT)",
        ) from None  # fmt: skip
    members_dir = out / "members"
    try:
        futures = {}
        for m in todo:
            src = _source_of(sweep, m)
            mine = {str(src[0]): sources[str(src[0])]} if src and str(src[0]) in sources else {}
            f = client.submit(
                run_member, str((members_dir / f"{m.id}.yaml").resolve()),
                str((members_dir / f"{m.id}.h5").resolve()), key=f"cdsim-{sweep.name}-{m.id}",
                pure=False, sources=mine,
            )  # fmt: skip
            futures[f] = m
        t0 = time.perf_counter()
        for k, f in enumerate(as_completed(futures), 1):
            m = futures[f]
            try:
                res = f.result()
            except Exception as exc:  # the worker died or could not run the task
                res = {"status": "failed", "attempts": 1, "error": f"{type(exc).__name__}: {exc}"}
            _add_times(rows[m.id], res)
            write_manifest(out, rows)
            elapsed = time.perf_counter() - t0
            eta = elapsed / k * (len(todo) - k)
            note = f" ({res.get('error', '')})" if res["status"] != "complete" else ""
            say(
                f"[{k}/{len(todo)}] {m.id} {json.dumps(m.values)} {res['status']} in "
                f"{res.get('run_seconds', 0)} s, attempt {res.get('attempts', 1)}{note}; "
                f"eta {fmt_seconds(eta)}"
            )
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return rows

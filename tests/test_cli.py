"""The command line end to end: bad input is refused before any work, run files are guarded.

Every invalid config exits with status 2 and a message on stderr naming the key
path, what is wrong and what is allowed, and writes nothing: the -o file (and
its directory, and the default runs/ directory) is not created, and an
existing file is left byte for byte as it was, even with --force. Run files
that cannot be used (not one, truncated, too new, from another config) are
refused with status 2 and no output.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner
from scenes import BOX, DELETE, scene

from cdsim import read_run
from cdsim.cli import main
from cdsim.io import SCHEMA_VERSION, RunFileError

ROOT = Path(__file__).resolve().parents[1]
CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 60  # s, for any one subprocess

# A small explicit scene (the contract's example, a shorter stage): runs in a fraction of a second.
BODIES = """\
name: disk-column
seed: 1
gravity: [0.0, -9.81]
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
walls:
  - {name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}
bodies:
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0125]}
  - {shape: polygon, sides: 5, diameter: 0.025, position: [0.1, 0.0101127], angle: 0.3141592654}
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 10000, theta: 0.5}
stages:
  - {name: settle, kind: free, duration: 0.02}
output: {every: 5}
"""


def _digest(path: Path) -> tuple[str, int]:
    return hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_mtime_ns


def _cdsim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CDSIM), *args], cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT
    )


# (id, config file content (text or bytes, None: no file), key path, fragments of the message):
# BODIES or the generated sample BOX with one key set or deleted, and files that are no config
BAD_CONFIGS = [
    ("unknown-key", scene(BODIES, {"colour": "red"}), "colour",
     ["unknown key", "allowed"]),
    ("unknown-nested-key", scene(BODIES, {"solver.dtt": 1e-3}), "solver.dtt",
     ["unknown key", "dt"]),
    ("missing-required", scene(BODIES, {"density": DELETE}), "density",
     ["missing required key", "> 0"]),
    ("missing-nested", scene(BOX, {"friction.grain_wall": DELETE}),
     "friction.grain_wall", ["missing required key"]),
    ("wrong-type", scene(BODIES, {"density": "heavy"}), "density",
     ["must be a number > 0", "'heavy'"]),
    ("wrong-type-int", scene(BOX, {"output": {"every": 2.5}}), "output.every",
     ["must be an integer >= 1"]),
    ("negative-size", scene(BODIES, {"bodies[1].diameter": -0.025}), "bodies[1].diameter",
     ["must be a number > 0", "-0.025"]),
    ("zero-count", scene(BOX, {"sample.count": 0}), "sample.count",
     ["must be an integer >= 1", "got 0"]),
    ("negative-density", scene(BOX, {"density": -2600.0}), "density",
     ["must be a number > 0", "-2600"]),
    ("zero-dt", scene(BODIES, {"solver.dt": 0}), "solver.dt",
     ["must be a number > 0", "got 0"]),
    ("negative-tolerance", scene(BOX, {"solver": {"dt": 1e-3, "tolerance": -1e-4}}),
     "solver.tolerance", ["must be a number > 0"]),
    ("negative-friction", scene(BODIES, {"friction.grain_grain": -0.1}),
     "friction.grain_grain", ["must be a number >= 0", "-0.1"]),
    ("negative-stress", scene(BOX, {"stages[1].confining_stress": -1.0e4}),
     "stages[1].confining_stress", ["must be a number > 0"]),
    ("fractions-sum", scene(BOX, {"sample.size_classes[1].fraction": 0.3}),
     "sample.size_classes", ["must sum to 1", "0.9"]),
    ("polygon-2-sides", scene(BODIES, {"bodies[1].sides": 2}), "bodies[1].sides",
     ["integer in [3, 32]", "got 2"]),
    ("zero-wall-normal", scene(BODIES, {"walls[0].normal": [0, 0]}), "walls[0].normal",
     ["non-zero vector"]),
    ("body-overlaps-wall", scene(BODIES, {"bodies[0].position": [0.0, 0.01]}), "bodies[0]",
     ["overlaps wall 'floor'", "side the wall's normal points to"]),
    ("sample-cannot-fit", scene(BOX, {"sample.packing_fraction": 0.69}),
     "sample.packing_fraction", ["sample cannot fit its box", "allowed (0, "]),
    ("malformed-yaml", BODIES.replace("density: 2600.0", "density: 2600.0: kg/m3"), "line ",
     ["invalid YAML"]),
    ("empty-file", "", "", ["empty file", "name, density, friction"]),
    ("only-comments", "# nothing here\n", "", ["empty config", "name, density"]),
    ("not-a-mapping", "- just\n- a list\n", "", ["must be a YAML mapping", "(a list of 2)"]),
    ("binary", bytes(range(256)) * 4, "", ["not a text file", "YAML text file"]),
    ("not-utf8", b"name: caf\xe9\n", "", ["not a text file", "UTF-8"]),
    ("missing-file", None, "", ["no such config file"]),
]  # fmt: skip


@pytest.fixture
def existing(tmp_path: Path) -> Path:
    """A file at the -o path before the command: it must come out untouched."""
    path = tmp_path / "existing.h5"
    path.write_bytes(b"not touched\x00" * 100)
    return path


def _write_config(tmp_path: Path, content: str | bytes | None) -> Path:
    cfg = tmp_path / "bad.yaml"
    if isinstance(content, bytes):
        cfg.write_bytes(content)
    elif content is not None:
        cfg.write_text(content)
    return cfg


def _assert_message(message: str, key_path: str, fragments: list[str]) -> None:
    assert message.startswith("error: ") and "\n" not in message, message
    if key_path == "line ":  # a YAML syntax error names its line (here the 4th)
        assert re.search(r"\bline 4\b", message), message
    elif key_path:
        assert f" {key_path}: " in message, message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    "content, key_path, fragments", [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS]
)
def test_bad_config_exits_2_names_the_key_and_writes_nothing(
    tmp_path, monkeypatch, existing, content, key_path, fragments
):
    cfg = _write_config(tmp_path, content)
    before = _digest(existing)
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    messages = []
    for args in (
        ["run", cfg.name],  # default output runs/bad.h5
        ["run", cfg.name, "-o", "new/out.h5"],
        ["run", cfg.name, "-o", existing.name, "--force"],  # an existing file, even with --force
        ["run", cfg.name, "-o", existing.name, "--resume"],
        ["check", cfg.name],
    ):
        res = runner.invoke(main, args)
        assert res.exit_code == 2, (args, res.output)
        assert res.stdout == "" and "Traceback" not in res.stderr
        messages.append(res.stderr.strip())
    assert len(set(messages)) == 1, messages  # the same message whatever the command
    _assert_message(messages[0], key_path, fragments)
    assert _digest(existing) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["existing.h5"] + (["bad.yaml"] if content is not None else [])
    )


@pytest.mark.parametrize(
    "case", ["unknown-key", "body-overlaps-wall", "malformed-yaml", "binary", "missing-file"]
)
def test_bad_config_through_the_real_entry_point(tmp_path, case):
    """The same in a fresh process of the installed cdsim command (exit status from the OS)."""
    _, content, key_path, fragments = next(c for c in BAD_CONFIGS if c[0] == case)
    cfg = _write_config(tmp_path, content)
    res = _cdsim("run", cfg.name, "-o", "new/out.h5", cwd=tmp_path)
    assert res.returncode == 2 and res.stdout == "", res.stderr
    _assert_message(res.stderr.strip(), key_path, fragments)
    assert not (tmp_path / "new").exists() and not (tmp_path / "runs").exists()


def test_shipped_configs_are_valid():
    configs = sorted((ROOT / "configs").glob("*.yaml")) + sorted(
        (ROOT / "configs" / "small").glob("*.yaml")
    )
    assert len(configs) >= 5
    runner = CliRunner()
    for cfg in configs:
        res = runner.invoke(main, ["check", str(cfg)])
        assert res.exit_code == 0, (cfg, res.output)
        assert "valid" in res.stdout


def test_help_of_every_command(tmp_path):
    res = _cdsim("--help", cwd=tmp_path)
    assert res.returncode == 0
    commands = sorted(main.commands)
    assert {"run", "analyze", "check", "figures"} <= set(commands)
    for name in commands:
        assert name in res.stdout
        sub = _cdsim(name, "--help", cwd=tmp_path)
        assert sub.returncode == 0, sub.stderr
        assert sub.stdout.startswith(f"Usage: cdsim {name}")
    assert list(tmp_path.iterdir()) == []


def test_unknown_command_and_option_exit_2(tmp_path):
    assert _cdsim("frobnicate", cwd=tmp_path).returncode == 2
    cfg = tmp_path / "ok.yaml"
    cfg.write_text(BODIES)
    res = _cdsim("run", cfg.name, "--fast", cwd=tmp_path)
    assert res.returncode == 2 and "--fast" in res.stderr
    res = _cdsim("run", cfg.name, "--resume", "--force", cwd=tmp_path)
    assert res.returncode == 2 and "exclude" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.yaml"]


# --------------------------------------------------------------------------- run files


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> tuple[Path, Path]:
    """(config, run file) of the small explicit scene, made with the command line."""
    d = tmp_path_factory.mktemp("good")
    cfg = d / "column.yaml"
    cfg.write_text(BODIES)
    out = d / "column.h5"
    res = CliRunner().invoke(main, ["run", str(cfg), "-o", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    with read_run(out) as run:
        assert len(run) >= 2
    return cfg, out


def _not_a_run_file(tmp_path: Path, good: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.h5"
    if kind == "text":
        path.write_text("step,time\n1,0.001\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "plain-hdf5":
        with h5py.File(path, "w") as f:
            f["x"] = [1.0, 2.0]
            f.attrs["format"] = "something-else"
    elif kind == "truncated":
        data = good.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "newer-schema":
        shutil.copyfile(good, path)
        with h5py.File(path, "r+") as f:
            f.attrs["schema_version"] = SCHEMA_VERSION + 1
    elif kind == "directory":
        path.mkdir()
    return path


BAD_RUN_FILES = {
    "text": "not an HDF5 file",
    "empty": "not an HDF5 file",
    "plain-hdf5": "not a cdsim run file",
    "truncated": "truncated",
    "newer-schema": f"schema version {SCHEMA_VERSION + 1} is newer",
    "directory": "directory",
    "missing": "no such run file",
}


@pytest.mark.parametrize("kind", list(BAD_RUN_FILES))
def test_unusable_run_file_is_refused_without_output(tmp_path, good_run, kind):
    path = (
        tmp_path / "missing.h5"
        if kind == "missing"
        else _not_a_run_file(tmp_path, good_run[1], kind)
    )
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(RunFileError) as info:
        read_run(path)
    assert str(path) in str(info.value) and BAD_RUN_FILES[kind] in str(info.value)
    runner = CliRunner()
    for args in (
        ["analyze", str(path)],
        ["analyze", str(path), "-o", str(tmp_path / "out")],
        ["figures", str(path), "-o", str(tmp_path / "figs")],
    ):
        res = runner.invoke(main, args)
        assert res.exit_code == 2, (args, res.output)
        # (a directory is refused by click's own argument check: "Error: ... is a directory")
        assert res.stderr.lower().count("error: ") == 1, res.stderr
        assert BAD_RUN_FILES[kind] in res.stderr
        assert res.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output directory


def test_run_file_is_never_overwritten_without_force(tmp_path, good_run):
    cfg, good = good_run
    out = tmp_path / "run.h5"
    shutil.copyfile(good, out)
    before = _digest(out)
    runner = CliRunner()
    res = runner.invoke(main, ["run", str(cfg), "-o", str(out)])
    assert res.exit_code == 2 and "--force" in res.stderr and "--resume" in res.stderr
    assert _digest(out) == before
    # a file that is not a run file is not overwritten either
    other = tmp_path / "notes.h5"
    other.write_text("my notes\n")
    res = runner.invoke(main, ["run", str(cfg), "-o", str(other)])
    assert res.exit_code == 2 and other.read_text() == "my notes\n"
    # --force replaces it with a fresh run of the config
    res = runner.invoke(main, ["run", str(cfg), "-o", str(other), "--force", "--quiet"])
    assert res.exit_code == 0, res.output
    with read_run(other) as run, read_run(good) as ref:
        assert run.config == ref.config and len(run) == len(ref)
        assert run.steps.equals(ref.steps)


def test_resume_refuses_another_config_and_unusable_files(tmp_path, good_run):
    cfg, good = good_run
    out = tmp_path / "run.h5"
    shutil.copyfile(good, out)
    before = _digest(out)
    other = tmp_path / "other.yaml"
    other.write_text(BODIES.replace("duration: 0.02", "duration: 0.03"))
    runner = CliRunner()
    res = runner.invoke(main, ["run", str(other), "-o", str(out), "--resume"])
    assert res.exit_code == 2, res.output
    assert "config mismatch" in res.stderr and res.stderr.count("\n") == 1
    assert _digest(out) == before
    # resuming what is not there, or not a run file, changes nothing either
    res = runner.invoke(main, ["run", str(cfg), "-o", str(tmp_path / "none.h5"), "--resume"])
    assert res.exit_code == 2 and "no run file to resume" in res.stderr
    text = _not_a_run_file(tmp_path, good, "text")
    res = runner.invoke(main, ["run", str(cfg), "-o", str(text), "--resume"])
    assert res.exit_code == 2 and "not an HDF5 file" in res.stderr
    assert text.read_text() == "step,time\n1,0.001\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.yaml", "run.h5", "text.h5"]
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())


def test_analyze_of_a_good_run_writes_curves(tmp_path, good_run):
    _, good = good_run
    res = CliRunner().invoke(main, ["analyze", str(good), "-o", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "a" / "curves.csv").is_file()


def test_environment_has_the_entry_point():
    assert CDSIM.is_file() and os.access(CDSIM, os.X_OK)

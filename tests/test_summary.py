"""Run summaries (cdsim.io.summary): each warning stored in the run file, printed at the end of
`cdsim run` even with --quiet and by `cdsim analyze`, fatal with --strict; the per-step
columns behind them; and the run's feedback (progress bar, compile notice, --resume of a
complete run)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scenes import BOX, LOOSE_EQUILIBRIUM, run_scene, scene

from cdsim import read_run
from cdsim.cli import main
from cdsim.config import load_config
from cdsim.io.summary import PENETRATION_LIMIT, QUASI_STATIC_LIMIT, summary_lines
from cdsim.reporting import Reporter
from cdsim.run import run_config

# two disks thrown at the floor at 5 m/s: an impact leaves about (1 - theta) h u of
# penetration (README, "The time step"): 5e-3 m, 0.4 radii
IMPACT = """\
name: impact
density: 2600.0
friction: {grain_grain: 0.3, grain_wall: 0.3}
walls:
  - {name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}
bodies:
  - {shape: disk, diameter: 0.025, position: [0.0, 0.02], velocity: [0.0, -5.0]}
  - {shape: disk, diameter: 0.025, position: [0.05, 0.03], velocity: [0.0, -5.0]}
solver: {dt: 2.0e-3, tolerance: 1.0e-6, max_iterations: 1000}
stages:
  - {name: fall, kind: free, duration: 0.02}
output: {every: 1}
"""
FALL = """\
name: fall
density: 2600.0
gravity: [0.0, -9.81]
friction: {grain_grain: 0.3, grain_wall: 0.3}
bodies:
  - {shape: disk, diameter: 0.025, position: [0.0, 1.0]}
solver: {dt: 1.0e-3}
stages:
  - {name: fall, kind: free, duration: 0.02}
output: {every: 5}
"""


def _config(tmp: Path, text: str, name: str = "c") -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(text)
    return p


def _sample(name: str, stages: list, tol: float = 1e-4, maxit: int = 500, every: int = 10) -> str:
    """30 disks in a box through ``stages`` (:func:`_compact`, :func:`_shear`)."""
    solver = {"dt": 1.0e-3, "tolerance": tol, "max_iterations": maxit}
    return scene(BOX, {"name": name, "seed": 2, "sample.count": 30, "solver": solver,
                       "stages": stages, "output.every": every})  # fmt: skip


def _compact(duration: float) -> dict:
    """A compaction stopped by a loose equilibrium test, or at ``duration``."""
    return {"name": "compaction", "kind": "isotropic", "confining_stress": 1.0e4,
            "max_duration": duration, "until": LOOSE_EQUILIBRIUM}  # fmt: skip


def _shear(velocity: float) -> dict:
    """10 steps of biaxial compression at ``velocity``."""
    return {"name": "shear", "kind": "biaxial", "confining_stress": 1.0e4, "velocity": velocity,
            "until": {"duration": 0.01}}  # fmt: skip


def _run(tmp: Path, text: str, *args: str) -> tuple[subprocess.CompletedProcess, Path]:
    """`cdsim run` of a config in a subprocess (stdout, stderr and status as a user sees)."""
    cfg = _config(tmp, text)
    out = tmp / "run.h5"
    cdsim = Path(sys.executable).with_name("cdsim")
    res = subprocess.run([str(cdsim), "run", str(cfg), "-o", str(out), "--force", *args],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    return res, out


def _kinds(path: Path) -> list[str]:
    with read_run(path) as r:
        return [w.kind for w in r.warnings]


def test_max_duration_warns_even_quiet_and_fails_strict(tmp_path: Path) -> None:
    text = _sample("short", [_compact(0.05)], tol=1e-3, maxit=5000)
    res, out = _run(tmp_path, text, "--quiet")
    assert res.returncode == 0 and res.stdout == ""
    assert _kinds(out) == ["max_duration"]
    assert res.stderr.splitlines() == [
        f"summary of {out}: 1 warning",
        "  warning: stage 'compaction' (isotropic) ended at max_duration = 0.05 s without "
        "reaching equilibrium",
    ]
    with read_run(out) as r:
        assert r.steps["end_reason"].iloc[-1] == "max_duration reached"
        assert set(r.steps["end_reason"].iloc[:-1]) == {""}
    strict, _ = _run(tmp_path, text, "--quiet", "--strict")
    assert strict.returncode == 1
    assert strict.stderr.splitlines()[-1] == "error: --strict: 1 warning (exit status 1)"


def test_unconverged_steps_are_counted_step_by_step(tmp_path: Path) -> None:
    stages = [_compact(0.06)]
    one = run_scene(_sample("u1", stages, 1e-12, 2, 1), tmp_path, "u1")
    five = run_scene(_sample("u5", stages, 1e-12, 2, 5), tmp_path, "u5")
    with read_run(one) as a, read_run(five) as b:
        s1, s5 = a.steps, b.steps
        # a record a step: each record's own NLGS flag is its count
        assert (s1["interval_steps"] == 1).all()
        np.testing.assert_array_equal(s1["unconverged_steps"], 1 - s1["converged"])
        assert s1["unconverged_steps"].sum() > 0
        # a record every 5 steps sums the same steps (the trajectory is the same)
        assert s5["interval_steps"].sum() == s1["interval_steps"].sum() == s1["step"].iloc[-1]
        ends = np.searchsorted(s1["step"].to_numpy(), s5["step"].to_numpy())
        starts = np.r_[0, ends[:-1] + 1]
        sums = [s1["unconverged_steps"].iloc[i : j + 1].sum() for i, j in zip(starts, ends)]
        np.testing.assert_array_equal(s5["unconverged_steps"], sums)
        # the natural-map residual: a record a step holds its step's; every 5 steps the
        # largest of the five, and the record's own step's is the one-a-step run's
        np.testing.assert_array_equal(s1["natural_residual"], s1["max_natural_residual"])
        assert (s1["natural_residual"] > 0).any()
        np.testing.assert_array_equal(s5["natural_residual"], s1["natural_residual"].iloc[ends])
        highest = [s1["natural_residual"].iloc[i : j + 1].max() for i, j in zip(starts, ends)]
        np.testing.assert_array_equal(s5["max_natural_residual"], highest)
        # the cap read from the run's resolved config (every key, defaults filled in)
        assert b.resolved_config["solver"]["max_iterations"] == 2
        assert b.resolved_config["solver"]["method"] == "nlgs"  # a default, filled in
        text = [str(w) for w in b.warnings if w.kind == "unconverged"]
        total, bad = int(s5["interval_steps"].sum()), int(s5["unconverged_steps"].sum())
        assert bad / total >= 0.01  # so the share prints with one decimal
        assert text == [
            f"stage 'compaction' (isotropic): {bad} of {total} steps "
            f"({100 * bad / total:.1f} %) stopped at max_iterations = 2 without converging"
        ]


def test_inertia_above_the_quasi_static_limit(tmp_path: Path) -> None:
    from cdsim.protocol import stages

    assert QUASI_STATIC_LIMIT == stages.QUASI_STATIC_LIMIT
    fast = _sample("fast", [_compact(0.05), _shear(1.0)], tol=1e-3, maxit=5000)
    out = run_scene(fast, tmp_path, "fast")
    slow = _sample("slow", [_compact(0.05), _shear(1e-4)], tol=1e-3, maxit=5000)
    ref = run_scene(slow, tmp_path, "slow")
    with read_run(out) as r:
        w = [w for w in r.warnings if w.kind == "inertia"]
        inertia = r.steps["inertia_number"].to_numpy()
    assert len(w) == 1 and w[0].stage == "shear"
    assert str(w[0]).startswith(f"stage 'shear' (biaxial): inertia number up to "
                                f"{np.nanmax(inertia):.2e} at eq = ")  # fmt: skip
    assert "inertia" not in _kinds(ref)


def test_deep_penetration_warns_and_is_the_contact_tables_deepest(tmp_path: Path) -> None:
    out = run_scene(IMPACT, tmp_path, "i")
    with read_run(out) as r:
        pen = r.steps["max_penetration"].to_numpy()
        for k in range(len(r)):  # a record a step: the column is its own table's deepest
            gap = r.contacts(k)["gap"].to_numpy()
            assert pen[k] == (max(0.0, -gap.min()) if gap.size else 0.0)
        radius = r.meta["mean_diameter"] / 2
        (w,) = r.warnings
    assert pen.max() > PENETRATION_LIMIT * radius and w.kind == "penetration"
    k = int(np.argmax(pen))
    assert str(w) == (f"stage 'fall' (free): deepest penetration {pen[k]:.3g} m = "
                      f"{pen[k] / radius:.3g} mean radii (at step {k + 1}), above "
                      f"{PENETRATION_LIMIT:g}")  # fmt: skip


def test_a_clean_run_says_so_but_not_when_quiet(tmp_path: Path) -> None:
    res, out = _run(tmp_path, FALL)
    assert res.returncode == 0
    assert res.stdout == f"wrote {out}\n"
    assert res.stderr.splitlines()[-1] == (
        f"summary of {out}: no warnings (4 records, 20 steps, all converged, deepest "
        "penetration 0 mean radii)"
    )
    quiet, _ = _run(tmp_path, FALL, "--quiet", "--strict")
    assert quiet.returncode == 0 and quiet.stdout == quiet.stderr == ""


def test_analyze_prints_the_run_summary(tmp_path: Path) -> None:
    res, out = _run(tmp_path, IMPACT)
    run_summary = res.stderr.splitlines()[-2:]
    assert run_summary[0] == f"summary of {out}: 1 warning"
    an = CliRunner().invoke(main, ["analyze", str(out), "-o", str(tmp_path / "a")])
    assert an.exit_code == 0, an.output
    assert an.stderr.splitlines() == run_summary


def test_a_run_file_without_the_columns(tmp_path: Path) -> None:
    """Files written before the per-step columns: the records' flags, and a note."""
    from cdsim.io import RunWriter

    path = tmp_path / "old.h5"
    with RunWriter.create(path, config_text="solver: {max_iterations: 7}\n", config_hash="h",
                          meta={"mean_diameter": 0.02}, static={}) as w:  # fmt: skip
        for k, conv in enumerate([1, 0, 0, 1]):
            row = {"step": k, "time": 0.1 * k, "stage": "s", "stage_kind": "free",
                   "converged": conv}  # fmt: skip
            w.append(row, None, None, None, None)
    with read_run(path) as r:
        assert summary_lines(r) == [
            f"summary of {path}: 1 warning",
            "  warning: stage 's' (free): 2 of 4 records stopped at max_iterations = 7 without "
            "converging (the steps between records are not known in this run file)",
            "  note: this run file predates the per-step checks (unconverged steps between "
            "records, penetrations): only its records were checked",
        ]


def test_resume_of_a_complete_run_writes_nothing(tmp_path: Path) -> None:
    res, out = _run(tmp_path, FALL)
    assert res.returncode == 0
    before = (out.read_bytes(), out.stat().st_mtime_ns)
    cdsim = Path(sys.executable).with_name("cdsim")
    again = subprocess.run([str(cdsim), "run", str(tmp_path / "c.yaml"), "-o", str(out),
                            "--resume"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0
    assert again.stdout == ""  # no "wrote"
    assert again.stderr.splitlines()[0] == f"{out}: run already complete; nothing written"
    assert (out.read_bytes(), out.stat().st_mtime_ns) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml", "run.h5"]


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_on_a_terminal_and_lines_in_a_pipe(tmp_path: Path) -> None:
    cfg = load_config(_config(tmp_path, FALL))
    for stream, bar in ((_Terminal(), True), (io.StringIO(), False)):
        rep = Reporter(quiet=False, stream=stream, interval=0.0)
        from cdsim import run as run_mod

        orig = run_mod.Reporter
        run_mod.Reporter = lambda quiet, _s=stream, _r=rep: _r
        try:
            run_config(cfg, tmp_path / f"p{bar}.h5", force=True)
        finally:
            run_mod.Reporter = orig
        text = stream.getvalue()
        assert ("fall: 100%|" in text) is bar
        assert ("[fall] step 20 t 0.0200 s" in text) is not bar
        assert "stage 1/1: fall (free)" in text  # the other lines print in both


def test_a_timer_says_its_text_unless_cancelled_first() -> None:
    stream = io.StringIO()
    rep = Reporter(quiet=False, stream=stream)
    rep.later(0.01, "late").join(5.0)
    rep.later(5.0, "never").cancel()
    assert stream.getvalue() == "late\n"
    quiet = Reporter(quiet=True, stream=stream).later(0.0, "quiet")
    quiet.cancel()
    assert not quiet.is_alive() and stream.getvalue() == "late\n"


@pytest.mark.parametrize("quiet", [False, True])
def test_compile_notice_only_when_the_first_step_is_slow(tmp_path: Path, monkeypatch,
                                                         quiet: bool) -> None:  # fmt: skip
    """The notice comes when the first step (numba compiling) outlasts
    COMPILE_NOTICE_AFTER: a first step made slow says it, a quick one does not."""
    import time

    from cdsim import run as run_mod

    cfg = load_config(_config(tmp_path, FALL))
    real = run_mod.run_stages

    def slow_first_step(*args, on_step, **kw):  # noqa: ANN002, ANN003, ANN202
        first = [True]

        def step(r):  # noqa: ANN001, ANN202
            if first[0]:
                time.sleep(0.5)
                first[0] = False
            return on_step(r)

        return real(*args, on_step=step, **kw)

    monkeypatch.setattr(run_mod, "run_stages", slow_first_step)
    for after in (0.05, 60.0):
        monkeypatch.setattr(run_mod, "COMPILE_NOTICE_AFTER", after)
        stream = io.StringIO()
        monkeypatch.setattr(run_mod, "Reporter",
                            lambda q, _s=stream: Reporter(q, stream=_s))  # fmt: skip
        run_config(cfg, tmp_path / "n.h5", force=True, quiet=quiet)
        notice = f"compiling kernels (first run only, about {run_mod.COMPILE_SECONDS} s)"
        assert (notice in stream.getvalue()) is (after < 0.5 and not quiet)


def test_thresholds_and_shares_on_a_steps_table() -> None:
    """run_warnings on hand-written steps rows: each limit is strict, small shares keep
    two digits."""
    from types import SimpleNamespace

    import pandas as pd

    from cdsim.io.summary import run_warnings

    def run(unconverged: int, pen: float, inertia: float) -> SimpleNamespace:
        steps = pd.DataFrame({
            "step": [1000, 2000], "time": [1.0, 2.0], "stage": ["shear", "shear"],
            "stage_kind": ["biaxial", "biaxial"], "eq": [0.1, 0.2],
            "inertia_number": [inertia / 2, inertia], "interval_steps": [1000, 1000],
            "unconverged_steps": [unconverged, 0], "max_penetration": [0.0, pen],
            "end_reason": ["", "eq = 0.2000 reached"],
        })  # fmt: skip
        return SimpleNamespace(steps=steps, config={"solver": {"max_iterations": 50}},
                               meta={"mean_diameter": 0.02}, path="r.h5")  # fmt: skip

    radius = 0.01
    assert run_warnings(run(0, PENETRATION_LIMIT * radius, QUASI_STATIC_LIMIT)) == []
    found = run_warnings(run(1, 1.01 * PENETRATION_LIMIT * radius, 1.01 * QUASI_STATIC_LIMIT))
    assert [w.kind for w in found] == ["unconverged", "inertia", "penetration"]
    assert str(found[0]) == ("stage 'shear' (biaxial): 1 of 2000 steps (0.05 %) stopped at "
                             "max_iterations = 50 without converging")  # fmt: skip
    assert "at eq = 0.2, above the quasi-static limit 0.001" in str(found[1])
    # the cap comes from the resolved config before the config's text; a file with
    # neither (written before the resolved config, the cap left at its default) says so
    resolved = run(1, 0.0, 0.0)
    resolved.resolved_config = {"solver": {"max_iterations": 7}}
    assert "stopped at max_iterations = 7 without" in str(run_warnings(resolved)[0])
    bare = run(1, 0.0, 0.0)
    bare.config = {}
    assert "stopped at max_iterations (the default) without" in str(run_warnings(bare)[0])
    assert "0.0505 mean radii (at step 2000), above 0.05" in str(found[2])

"""Hostile configs: refused by `cdsim check` (exit 2, one line naming the key and the bound).

Each case passed `cdsim check` before, or made it hang or crash: a few hundred bytes of
nested YAML aliases (a "billion laughs") ran past a minute and gigabytes, 1000 nested
lists raised RecursionError, an integer literal of 5000 digits a ValueError; integers
beyond 64 bits, a sample of two billion grains, NUL characters or lone surrogates in a
name, a time step of 1e-300 s, a time step longer than its stage, a gap recovery time
shorter than the time step, and grains whose mass overflows all passed and then failed
(or ran forever) at run time.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from scenes import BOX, scene

from cdsim.config import (
    INT64_MAX,
    MAX_SAMPLE_COUNT,
    MAX_STAGE_STEPS,
    MAX_YAML_DEPTH,
    MAX_YAML_VALUES,
    ConfigError,
    parse_text,
)

CDSIM = Path(sys.executable).with_name("cdsim")
TIMEOUT = 30  # s: each of these is refused in well under a second

BODIES = scene("column", {"stages.settle.duration": 0.02})


def _check(tmp_path: Path, text: str | bytes) -> tuple[int, str, float]:
    """`cdsim check` of the text in a subprocess (bounded by TIMEOUT): rc, stderr, seconds."""
    cfg = tmp_path / "hostile.yaml"
    cfg.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
    t0 = time.monotonic()
    proc = subprocess.run(
        [str(CDSIM), "check", str(cfg)], capture_output=True, text=True, timeout=TIMEOUT,
        cwd=tmp_path,
    )  # fmt: skip
    return proc.returncode, proc.stderr, time.monotonic() - t0


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def _refused(text: str, key: str) -> str:
    with pytest.raises(ConfigError) as info:
        parse_text(text)
    assert info.value.path == key, str(info.value)
    assert "\n" not in str(info.value)
    return info.value.message


# --------------------------------------------------------------------------- YAML bounds

LAUGHS = "".join(
    f"&{a} [{','.join([f'*{p}'] * 9) if p.strip() else ','.join(['lol'] * 9)}],"
    for p, a in zip(" abcdefgh", "abcdefghi")
)


def test_billion_laughs_is_refused_in_a_moment(tmp_path):
    text = f"name: [{LAUGHS}*i]\ndensity: 1.0\n"  # 9^9 = 387 million strings once expanded
    assert len(text.encode()) < 400
    rc, err, seconds = _check(tmp_path, text)
    line = _one_error_line(err)
    assert rc == 2 and seconds < TIMEOUT
    assert "aliases" in line and f"more than {MAX_YAML_VALUES} values" in line and "line 1" in line


def test_aliases_within_the_bound_still_work():
    """A modest reuse of an anchor (a stage's until shared by two stages) is fine."""
    text = BOX.replace("until: {eq: 0.005}", "until: &u {eq: 0.005}").replace(
        "output:", "  - {name: more, kind: biaxial, confining_stress: 1.0e4, until: *u}\noutput:"
    )
    assert [s.until.eq for s in parse_text(text).stages[1:]] == [0.005, 0.005]


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path):
    depth = 1000
    rc, err, _ = _check(tmp_path, f"name: x\ndensity: {'[' * depth}{']' * depth}\n")
    line = _one_error_line(err)
    assert rc == 2 and f"nested deeper than {MAX_YAML_DEPTH} levels" in line and "line 2" in line
    # at the bound itself a nested value is an ordinary (wrong-type) error
    ok = "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1)
    assert _refused(f"name: x\ndensity: {ok}\n", "density").startswith("must be a number > 0")


def test_integer_literal_of_5000_digits_is_refused(tmp_path):
    rc, err, _ = _check(tmp_path, f"name: x\ndensity: {'9' * 5000}\n")
    line = _one_error_line(err)
    assert rc == 2 and "an integer of 5000 digits" in line


def test_error_previews_are_bounded():
    """A big wrong value (a list of 20000 numbers, a 100 kB key) gives a short message."""
    big = "[" + ",".join(["1"] * 20_000) + "]"
    message = _refused(f"{BODIES}".replace("name: column", f"name: {big}"), "name")
    assert len(message) < 200 and "(a list of 20000)" in message
    key = "k" * 100_000
    with pytest.raises(ConfigError) as info:
        parse_text(BODIES + f"? {key}\n: 1\n")  # (a simple key has at most 1024)
    assert len(str(info.value)) < 400 and "unknown key" in str(info.value)


# --------------------------------------------------------------------------- integers


@pytest.mark.parametrize(
    "key, value",
    [("solver.max_iterations", 2**64), ("seed", 2**63), ("output", {"every": 10**30})],
)
def test_integers_beyond_64_bits_are_refused(key, value):
    text = scene(BODIES, {key: value})
    message = _refused(text, "output.every" if key == "output" else key)
    assert str(INT64_MAX) in message and "64-bit" in message


def test_sample_counts_beyond_the_bound_are_refused():
    for count in (2_000_000_000, 2**70):
        message = _refused(scene(BOX, {"sample.count": count}), "sample.count")
        assert f"at most {MAX_SAMPLE_COUNT}" in message or "64-bit" in message
    assert parse_text(scene(BOX, {"sample.count": MAX_SAMPLE_COUNT})).sample.count == (
        MAX_SAMPLE_COUNT
    )


# --------------------------------------------------------------------------- strings


@pytest.mark.parametrize("name, what", [("a\x00b", "NUL"), ("a\ud800b", "lone surrogate")])
def test_nul_and_lone_surrogates_in_names_are_refused_before_anything_is_made(tmp_path, name, what):
    text = BODIES.replace("name: column", f'name: "{name.encode("unicode_escape").decode()}"')
    assert _refused(text, "name").count(what) == 1
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    proc = subprocess.run(
        [str(CDSIM), "run", str(cfg)], capture_output=True, text=True, timeout=TIMEOUT,
        cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2 and what in _one_error_line(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]  # no runs/ directory
    # stage and wall names are checked the same way
    stage = BODIES.replace("name: settle", 'name: "s\\0"')
    assert "NUL" in _refused(stage, "stages[0].name")


# --------------------------------------------------------------------------- time steps


def test_a_time_step_of_1e_300_is_refused_with_its_step_count(tmp_path):
    rc, err, _ = _check(tmp_path, scene(BODIES, {"solver": {"dt": 1e-300}}))
    line = _one_error_line(err)
    assert rc == 2 and " solver.dt: " in line
    assert "stage 'settle'" in line and "2e+298 steps" in line and f"{MAX_STAGE_STEPS:.0e}" in line


def test_a_biaxial_strain_target_is_bounded_through_the_box_height():
    """No duration: the steps are estimated from the strain, the loose box and the velocity."""
    text = scene(BOX, {"solver": {"dt": 1e-12}, "stages[0].max_duration": 1e-3})
    message = _refused(text, "solver.dt")
    assert "stage 'shear'" in message and "strain 0.005" in message
    # the same with a time step that makes fewer steps passes
    assert parse_text(scene(BOX, {"solver": {"dt": 1e-4}})).solver.dt == 1e-4


@pytest.mark.parametrize(
    "base, path", [(BODIES, "stages[0].duration"), (BOX, "stages[0].max_duration")]
)
def test_a_stage_shorter_than_one_step_is_refused(base, path):
    message = _refused(scene(base, {path: 5e-4}), path)
    assert "shorter than one time step" in message and "solver.dt = 0.001" in message


def test_a_gap_recovery_time_shorter_than_the_step_is_refused():
    text = scene(BOX, {"solver": {"dt": 1e-3, "gap_recovery_time": 1e-4}})
    message = _refused(text, "solver.gap_recovery_time")
    assert "must be 0 (off) or >= solver.dt = 0.001 s" in message
    for ok in (0.0, 1e-3, 0.05):
        parse_text(scene(BOX, {"solver": {"dt": 1e-3, "gap_recovery_time": ok}}))


@pytest.mark.parametrize(
    "changes, path",
    [
        ({"bodies[0].diameter": 1e200, "bodies[0].position": [0.0, 1e200]}, "bodies[0].diameter"),
        ({"density": 1e6, "bodies[0].diameter": 1e160, "bodies[0].position": [0, 1e160]},
         "bodies[0].diameter"),
        ({"bodies[0].diameter": 1e-170, "bodies[0].position": [0.0, 1.0]}, "bodies[0].diameter"),
    ],
)  # fmt: skip
def test_grains_whose_mass_overflows_or_underflows_are_refused(changes, path):
    message = _refused(scene(BODIES, changes), path)
    assert "finite and > 0" in message and "SI units" in message


def test_sample_grains_whose_mass_overflows_are_refused():
    text = scene(
        BOX, {"density": 1e6, "sample.size_classes": [{"diameter": 1e160, "fraction": 1.0}]}
    )
    assert "finite and > 0" in _refused(text, "sample.size_classes[0].diameter")

"""The documented defaults are the schema's: the config module's schema table and the
README's config table say, for every key they give a default of, the dataclass
field's default (the one place a default lives). A test that can fail: change a
field's default and the copies are caught."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

import cdsim.config as cfg

README = Path(__file__).resolve().parent.parent / "README.md"
SECTIONS = {  # the classes whose fields are documented keys, by section
    "solver": cfg.SolverSpec,
    "isotropic": cfg.IsotropicStage,
    "isotropic until": cfg.IsotropicUntil,
    "biaxial": cfg.BiaxialStage,
    "output": cfg.OutputSpec,
    "sample": cfg.SampleSpec,
    "initial": cfg.InitialSpec,
}
# the sections whose keys have a schema-table row of their own, named at its start (the
# stage kinds' rows share names across kinds; output's three flags share one row)
TABLE_SECTIONS = ("solver", "isotropic until", "sample", "initial")


def _defaults(sections=tuple(SECTIONS)) -> list[tuple[str, str, object]]:  # noqa: B008
    out = []
    for section, cls in ((k, SECTIONS[k]) for k in sections):
        for f in dataclasses.fields(cls):
            value = f.default
            if isinstance(value, (bool, int, float, str)) and value is not dataclasses.MISSING:
                out.append((section, f.name, value))
    return out


def _same(text: str, value: object) -> bool:
    text = text.split()[0].strip("`,;()") if text.split() else ""
    if isinstance(value, bool):
        return text == str(value).lower()
    if isinstance(value, (int, float)):
        try:
            return float(text) == float(value)
        except ValueError:
            return False
    return text == value


def _docstring_rows() -> dict[str, list[str]]:
    """key -> the last column (the default) of each schema-table row naming the key."""
    rows: dict[str, list[str]] = {}
    for line in (cfg.__doc__ or "").splitlines():
        m = re.match(r"^\s{4,}([a-z_]+):?\s.*?\S\s{2,}(\S.*?)\s*$", line)
        if m:
            rows.setdefault(m.group(1), []).append(m.group(2))
    return rows


@pytest.mark.parametrize(("section", "key", "value"), _defaults(TABLE_SECTIONS))
def test_the_schema_table_gives_the_fields_defaults(section, key, value):
    rows = _docstring_rows().get(key)
    assert rows, f"{section}.{key} has no row in the schema table of cdsim/config/"
    assert any(_same(r, value) for r in rows), (section, key, value, rows)


def test_the_readme_config_table_gives_the_fields_defaults():
    """Every `key` (default) the README's config table writes matches the field."""
    table = "\n".join(
        line for line in README.read_text(encoding="utf-8").splitlines()
        if line.startswith("| `solver`") or line.startswith("| `stages`")
    )  # fmt: skip
    checked = 0
    for section, key, value in _defaults():
        for m in re.finditer(rf"`{key}` \(([^),;: ]+)", table):
            if re.match(r"^[-+0-9.e]+$", m.group(1)) or re.match(r"^`[a-z]+`$", m.group(1)):
                assert _same(m.group(1), value), (section, key, value, m.group(1))
                checked += 1
    assert checked >= 8  # tolerance, max_iterations, theta, relaxation, gap_recovery_*...


def test_the_check_catches_a_wrong_default():
    assert not _same("1.666e-4", 1e-4) and _same("1.666e-4", 1.666e-4)
    assert _same("`position`", "position") and not _same("quad", "max")

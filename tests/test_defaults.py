"""One home for every default: a schema default written as a literal elsewhere in cdsim/ or
scripts/ fails.

The schema (cdsim/config/schema.py: the ``DEFAULT_*`` constants and the dataclasses' field
defaults) is the one place a default is written; io and analysis read a run's values from
its stored resolved config (``meta.resolved_config``), the rest import the constant. The
scan reads the AST of every other module of cdsim/ and flags a number equal to a default:

- in a place that names the default's key: ``key=<n>`` (a keyword argument or a
  parameter's default), ``{"key": <n>}``, ``.get("key", <n>)``, ``getattr(x, "key", <n>)``,
  or an assignment to a name containing the key (``MAX_ITERATIONS_DEFAULT = 10000``; keys
  of five letters or more);
- anywhere, for a value no other quantity shares by chance: one with two or more
  significant digits (``1.666e-4``), as a number or written in a string that is not a
  docstring (a YAML template's ``tolerance: 1.666e-4``; docstrings and comments may quote
  the value).

Round numbers (0.01, 0.9, 1e-3 ...) stand for other quantities too (a line width, a
threshold), so alone they are not flagged: only where the code names the key.
"""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from cdsim.config import schema

REPO = Path(__file__).resolve().parent.parent
ROOT = REPO / "cdsim"
SCHEMA = ROOT / "config" / "schema.py"
SCANNED = [p for d in (ROOT, REPO / "scripts") for p in sorted(d.rglob("*.py")) if p != SCHEMA]


def schema_defaults() -> dict[str, float]:
    """key -> numeric default: the DEFAULT_* constants (DEFAULT_MAX_ITERATIONS ->
    max_iterations) and the dataclasses' numeric field defaults (bools left out)."""
    out: dict[str, float] = {}

    def add(key: str, value: object) -> None:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.setdefault(key, float(value))

    for name, value in vars(schema).items():
        if name.startswith("DEFAULT_"):
            add(name.removeprefix("DEFAULT_").lower(), value)
    for cls in vars(schema).values():
        if isinstance(cls, type) and dataclasses.is_dataclass(cls):
            for f in dataclasses.fields(cls):
                if f.default is not dataclasses.MISSING:
                    add(f.name, f.default)
    return out


def distinctive(value: float) -> bool:
    """Two or more significant digits (1.666e-4, not 1e-4, 0.9 or 10000)."""
    return len(f"{value:.6e}".split("e")[0].replace(".", "").rstrip("0")) >= 2


def _number(node: ast.AST | None) -> float | None:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        n = _number(node.operand)
        return None if n is None else -n
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    return None


def spellings(value: float) -> set[str]:
    """How a number may be written in a text: 1.666e-4, 1.666e-04, 0.0001666, 1.666E-4."""
    out = {repr(value), f"{value:g}", f"{value:.12g}", np.format_float_positional(value)}
    mantissa, exponent = f"{value:e}".split("e")
    mantissa = mantissa.rstrip("0").rstrip(".")
    out |= {f"{mantissa}e{int(exponent)}", f"{mantissa}e{exponent}"}
    return out | {t.upper() for t in out}


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the string constants that are docstrings (a module's, class's or function's)."""
    out = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            value = body[0].value
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                out.add(id(value))
    return out


def _in_text(text: str, spelled: set[str]) -> bool:
    """One of the spellings stands in the text as a number of its own (not 1.666e-45)."""
    return any(re.search(rf"(?<![\w.]){re.escape(t)}(?![\w.])", text) for t in spelled)


def copies(source: str, defaults: dict[str, float]) -> list[tuple[int, str, float]]:
    """(line, key, value) of each default of ``defaults`` the source writes as a literal."""
    found = []
    keys = sorted(defaults, key=len, reverse=True)
    written = {k: spellings(v) for k, v in defaults.items() if distinctive(v)}

    def named(key: str | None, node: ast.AST | None, part: bool = False) -> None:
        """``part``: the key may be part of the name (a constant's name)."""
        value = _number(node)
        if key is None or value is None:
            return
        key = key.lower()
        for k in keys:
            if (k == key or (part and len(k) > 4 and k in key)) and defaults[k] == value:
                found.append((node.lineno, k, value))
                return

    tree = ast.parse(source)
    docstrings = _docstrings(tree)
    for node in ast.walk(tree):
        text = node.value if isinstance(node, ast.Constant) else None
        if isinstance(text, str) and id(node) not in docstrings:
            for k, spelled in written.items():
                if _in_text(text, spelled):
                    found.append((node.lineno, k, defaults[k]))
                    break
        if isinstance(node, ast.keyword):
            named(node.arg, node.value)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            a = node.args
            pos = a.posonlyargs + a.args
            for arg, default in zip(pos[len(pos) - len(a.defaults) :], a.defaults):
                named(arg.arg, default)
            for arg, default in zip(a.kwonlyargs, a.kw_defaults):
                named(arg.arg, default)
        elif isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and isinstance(k.value, str):
                    named(k.value, v)
        elif isinstance(node, ast.Call) and len(node.args) >= 2:
            f = node.func
            getter = (isinstance(f, ast.Attribute) and f.attr == "get") or (
                isinstance(f, ast.Name) and f.id == "getattr"
            )
            k = node.args[-2] if getter else None
            if getter and isinstance(k, ast.Constant) and isinstance(k.value, str):
                named(k.value, node.args[-1])
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Name):
                    named(t.id, node.value, part=True)
        value = _number(node)
        if value is not None and isinstance(node, ast.Constant):
            for k in keys:
                if defaults[k] == value and distinctive(value):
                    found.append((node.lineno, k, value))
                    break
    return sorted(set(found))


def test_the_scan_knows_the_schema_defaults():
    d = schema_defaults()
    assert d["tolerance"] == 1.666e-4 and d["max_iterations"] == 10000 and d["seed"] == 0
    assert distinctive(d["tolerance"]) and not distinctive(0.9) and not distinctive(1e4)


@pytest.mark.parametrize(
    "source",
    [
        "MAX_ITERATIONS_DEFAULT = 10000\n",
        "def f(tolerance=1.666e-4): ...\n",
        "x = 3.0 * 1.666e-4\n",
        "def f(cfg):\n    return cfg.get('seed', 0)\n",
        "run(theta=0.5)\n",
        "ROW = {'max_iterations': 10000}\n",
        "getattr(spec, 'stress_control_from', 0.9)\n",
        'TEXT = """\nsolver: {dt: 1.0e-3, tolerance: 1.666e-4}\n"""\n',
        "ARGS = ['--tol', '0.0001666']\n",
    ],
)
def test_the_scan_catches_a_copied_default(source):
    """The scan can fail: each way of writing a default outside the schema is caught."""
    assert copies(source, schema_defaults()), source


def test_the_scan_leaves_other_quantities_alone():
    source = "LINE = {'lw': 0.9}\nLIMIT = 1e-3\nn = 10000\nthreshold(x, 0.01)\ncfg.get('seed', 3)\n"
    assert copies(source, schema_defaults()) == []


def test_the_scan_leaves_docstrings_and_other_numbers_in_strings_alone():
    source = (
        '"""A benchmark at the default tolerance 1.666e-4."""\n'
        "def f():\n"
        '    """At 1.666e-4."""\n'
        "    return 'tolerance: 5.0e-5, dt: 1.6660e-3, x1.666e-45'\n"
    )
    assert copies(source, schema_defaults()) == []


@pytest.mark.parametrize("path", SCANNED, ids=lambda p: str(p.relative_to(REPO)))
def test_no_schema_default_is_written_outside_the_schema(path):
    found = copies(path.read_text(encoding="utf-8"), schema_defaults())
    where = [f"{path.relative_to(REPO)}:{line}: {value:g} (the default of {key})"
             for line, key, value in found]  # fmt: skip
    assert not where, "import it from cdsim.config, or read the run's resolved config:\n" + (
        "\n".join(where)
    )


def test_vtk_reads_the_friction_of_the_resolved_config():
    """The export's friction: the stored resolved config first, the config's text for a
    file written before it, a clear error when neither gives it (no 0.0 fallback)."""
    from types import SimpleNamespace

    from cdsim.analysis.vtk import ExportError, friction_of

    resolved = {"friction": {"grain_grain": 0.4, "grain_wall": 0.1}}
    text = {"friction": {"grain_grain": 0.3, "grain_wall": 0.2}}
    assert friction_of(SimpleNamespace(resolved_config=resolved, config=text)) == (0.4, 0.1)
    assert friction_of(SimpleNamespace(resolved_config=None, config=text)) == (0.3, 0.2)
    with pytest.raises(ExportError, match="gives no friction"):
        friction_of(SimpleNamespace(resolved_config=None, config={"density": 2600.0}))

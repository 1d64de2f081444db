"""Run summaries: what went wrong in a run, from its run file (``cdsim run``, ``cdsim analyze``).

Contract: :func:`run_warnings` reads a run through :func:`cdsim.read_run`'s
interface (the steps table, the config; never the engine) and returns one
:class:`RunWarning` per problem, stage by stage:

``max_duration``
    the stage stopped at its ``max_duration`` (steps column ``end_reason`` of
    its last record is ``"max_duration reached"``): an isotropic compaction not
    in equilibrium, a biaxial stage short of its strain.
``unconverged``
    steps of the stage whose NLGS stopped at ``max_iterations`` without
    meeting its tolerance (steps column ``unconverged_steps``: such steps
    since the previous record; ``interval_steps``: all steps since it).
``inertia``
    a biaxial stage whose inertia number I (steps column ``inertia_number``)
    exceeds ``QUASI_STATIC_LIMIT`` at a record: not quasi-static.
``penetration``
    a stage whose deepest penetration (steps column ``max_penetration``: the
    largest -gap of any contact over the steps since the previous record)
    exceeds ``PENETRATION_LIMIT`` mean radii.

The columns are written by :mod:`cdsim.run` with every record, so a killed or
resumed run keeps them (they are part of the record, as crash-safe as the
rest). A run file written before they existed yields what its columns allow:
the records' own ``converged`` flags instead of every step's, and no
penetration check (said in :func:`summary_lines`). ``Run.warnings`` of
:func:`cdsim.read_run` is :func:`run_warnings`. Tests: tests/test_summary.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

QUASI_STATIC_LIMIT = 1e-3  # as cdsim.protocol.stages.QUASI_STATIC_LIMIT (tests/test_summary.py)
# Deepest penetration, in mean radii, above which a run warns: the settings BENCHMARKS.md's
# "Run time against error" rejected let penetrations grow to 0.05-0.17 <R>, those the configs
# keep stay near 0.03 (0.0307 there; `make quick`: disks 0.030, pentagons 0.043, README.md).
PENETRATION_LIMIT = 0.05
NEW_COLUMNS = ("interval_steps", "unconverged_steps", "max_penetration", "end_reason")


@dataclass(frozen=True)
class RunWarning:
    """One problem of a run: its kind (module docstring), stage and one-line message."""

    kind: str
    stage: str
    message: str

    def __str__(self) -> str:
        return self.message


def _stages(run: Any) -> list[tuple[str, str, np.ndarray]]:
    """(stage name, kind, record indices) in run order."""
    steps = run.steps
    if len(steps) == 0 or "stage" not in steps:
        return []
    names = steps["stage"].to_numpy().astype(str)
    kinds = (
        steps["stage_kind"].to_numpy().astype(str)
        if "stage_kind" in steps
        else np.full(len(names), "")
    )
    out: list[tuple[str, str, np.ndarray]] = []
    start = 0
    for k in range(1, len(names) + 1):
        if k == len(names) or names[k] != names[start]:
            out.append((str(names[start]), str(kinds[start]), np.arange(start, k)))
            start = k
    return out


def _stage_config(run: Any, name: str) -> dict:
    for s in (getattr(run, "config", None) or {}).get("stages") or []:
        if isinstance(s, dict) and s.get("name") == name:
            return s
    return {}


def mean_radius(run: Any) -> float:
    """<R> of the run: meta["mean_diameter"] / 2, else from the static body diameters."""
    meta = getattr(run, "meta", None) or {}
    if meta.get("mean_diameter"):
        return 0.5 * float(meta["mean_diameter"])
    static = getattr(run, "static", None) or {}
    d = static.get("body_diameter")
    return 0.5 * float(np.mean(d)) if d is not None and len(d) else float("nan")


def run_warnings(
    run: Any,
    *,
    penetration_limit: float = PENETRATION_LIMIT,
    inertia_limit: float = QUASI_STATIC_LIMIT,
) -> list[RunWarning]:
    """The warnings of a run (module docstring), in stage order."""
    steps = run.steps
    max_it = _max_iterations(run)
    radius = mean_radius(run)
    out: list[RunWarning] = []
    for name, kind, rows in _stages(run):
        st = steps.iloc[rows]
        spec = _stage_config(run, name)
        label = f"stage {name!r}" + (f" ({kind})" if kind else "")
        found: list[tuple[str, str]] = []
        if "end_reason" in st and str(st["end_reason"].iloc[-1]) == "max_duration reached":
            goal = {
                "isotropic": " without reaching equilibrium",
                "biaxial": " before its target strain",
            }.get(kind, "")
            dur = spec.get("max_duration")
            at = f" = {dur:g} s" if isinstance(dur, (int, float)) else ""
            found.append(("max_duration", f"{label} ended at max_duration{at}{goal}"))
        if "unconverged_steps" in st and "interval_steps" in st:
            bad = int(st["unconverged_steps"].sum())
            total = int(st["interval_steps"].sum())
            if bad:
                pct = 100 * bad / max(total, 1)
                share = f"{pct:.1f} %" if pct >= 1 else f"{pct:.2g} %"  # a few steps: 0.015 %
                found.append(
                    (
                        "unconverged",
                        f"{label}: {bad} of {total} steps ({share}) "
                        f"stopped at {max_it} without converging",
                    )
                )
        elif "converged" in st:
            bad = int((st["converged"].to_numpy() == 0).sum())
            if bad:
                found.append(
                    (
                        "unconverged",
                        f"{label}: {bad} of {len(st)} records stopped at "
                        f"{max_it} without converging (the steps "
                        "between records are not known in this run file)",
                    )
                )
        if kind == "biaxial" and "inertia_number" in st:
            inertia = st["inertia_number"].to_numpy(dtype=float)
            if np.isfinite(inertia).any() and np.nanmax(inertia) > inertia_limit:
                k = int(np.nanargmax(inertia))
                where = f" at eq = {float(st['eq'].iloc[k]):.3g}" if "eq" in st else ""
                found.append(
                    (
                        "inertia",
                        f"{label}: inertia number up to {inertia[k]:.2e}"
                        f"{where}, above the quasi-static limit {inertia_limit:g}",
                    )
                )
        if "max_penetration" in st and np.isfinite(radius) and radius > 0:
            pen = st["max_penetration"].to_numpy(dtype=float)
            if pen.size and np.nanmax(pen) > penetration_limit * radius:
                k = int(np.nanargmax(pen))
                found.append(
                    (
                        "penetration",
                        f"{label}: deepest penetration {pen[k]:.3g} m = "
                        f"{pen[k] / radius:.3g} mean radii (at step "
                        f"{int(st['step'].iloc[k])}), above {penetration_limit:g}",
                    )
                )
        out += [RunWarning(kind_, name, text) for kind_, text in found]
    return out


def _max_iterations(run: Any) -> str:
    """ "max_iterations = N" with the run's N: from its resolved config (every key with its
    default, cdsim.run), else from its config's text; a file written before the resolved
    config whose config left the cap at its default gets "max_iterations (the default)"
    (io does not copy the schema's defaults)."""
    resolved = getattr(run, "resolved_config", None)
    if isinstance(resolved, dict) and "max_iterations" in (resolved.get("solver") or {}):
        return f"max_iterations = {int(resolved['solver']['max_iterations'])}"
    cfg = getattr(run, "config", None) or {}
    given = (cfg.get("solver") or {}).get("max_iterations")
    return f"max_iterations = {int(given)}" if given is not None else "max_iterations (the default)"


def summary_lines(run: Any, warnings: list[RunWarning] | None = None) -> list[str]:
    """The closing summary of a run: a head line, then one line per warning."""
    if warnings is None:
        warnings = run_warnings(run)
    path = getattr(run, "path", None) or "the run"
    steps = run.steps
    lines: list[str] = []
    if warnings:
        n = len(warnings)
        lines.append(f"summary of {path}: {n} warning{'s' if n != 1 else ''}")
        lines += [f"  warning: {w}" for w in warnings]
    else:
        facts = [f"{len(steps)} records"]
        if "interval_steps" in steps:
            facts.append(f"{int(steps['interval_steps'].sum())} steps, all converged")
        radius = mean_radius(run)
        if "max_penetration" in steps and len(steps) and radius > 0:
            facts.append(
                f"deepest penetration {steps['max_penetration'].max() / radius:.3g} mean radii"
            )
        lines.append(f"summary of {path}: no warnings ({', '.join(facts)})")
    if len(steps) and "interval_steps" not in steps:
        lines.append(
            "  note: this run file predates the per-step checks (unconverged steps "
            "between records, penetrations): only its records were checked"
        )
    return lines


def print_summary(run: Any, stream: TextIO, *, quiet: bool = False) -> list[RunWarning]:
    """Print :func:`summary_lines` on ``stream``; with ``quiet`` only when there are
    warnings (quiet silences progress, not failures). Returns the warnings."""
    warnings = run_warnings(run)
    if warnings or not quiet:
        for line in summary_lines(run, warnings):
            print(line, file=stream, flush=True)
    return warnings

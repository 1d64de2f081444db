"""Overrides: a config's dotted keys set, then parsed again by the schema.

Contract: :func:`key_parts` splits a dotted key (``stages[1].until.eq``, stages also
by name), :func:`set_key` sets one in a config mapping, :func:`apply_overrides` sets
several in a copy, and :func:`with_overrides` gives the overridden, re-validated Config
(the one route for a variant of a config: sweeps' ``set:`` and scripts' solver variants).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

import yaml

from .loader import load_yaml, plain
from .parse import parse_config
from .schema import Config, ConfigError

# --- overrides: dotted keys ------------------------------------------------------------
_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[-?\d+\])*)$")


def key_parts(key: str) -> list[str | int]:
    """``stages[1].until.eq`` -> ['stages', 1, 'until', 'eq']; stage names stay strings."""
    out: list[str | int] = []
    for piece in key.split("."):
        m = _PART.match(piece)
        if piece.isdigit():
            out.append(int(piece))
            continue
        if not m:
            raise ValueError(f"{key!r} is not a dotted key (such as solver.dt or stages[1].eq)")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(-?\d+)\]", m.group(2)))
    return out


def set_key(config: dict, key: str, value: Any) -> None:
    """Set a dotted key in a config mapping (in place); missing mappings are created.

    In a list, a segment is an index, or for ``stages`` a stage's name. Raises
    ValueError naming what is missing.
    """
    parts = key_parts(key)
    node: Any = config
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(str(p) for p in parts[:depth]) or "the config"
        if isinstance(node, list):
            part = list_index(node, part, where)
        elif isinstance(node, dict):
            if isinstance(part, int):
                raise ValueError(f"{where} is a mapping, not a list: no index {part}")
            if not last and part not in node:
                node[part] = {}
        else:
            raise ValueError(f"{where} is a value, not a mapping or list")
        if last:
            node[part] = value
        else:
            node = node[part]


def list_index(node: list, part: str | int, where: str) -> int:
    """The index in the config list ``node`` (at ``where``) of a key segment: an index, or
    an item's name (a stage's). Raises ValueError naming what is missing."""
    if isinstance(part, str):
        hits = [i for i, item in enumerate(node) if isinstance(item, Mapping)
                and item.get("name") == part]  # fmt: skip
        if not hits:
            names = [str(item.get("name")) for item in node if isinstance(item, Mapping)]
            raise ValueError(f"{where} has no item named {part!r} ({', '.join(names)})")
        part = hits[0]
    if not -len(node) <= part < len(node):
        raise ValueError(f"{where} has {len(node)} items, no index {part}")
    return part


def apply_overrides(data: Mapping, overrides: Mapping[str, Any]) -> dict:
    """A copy of the config mapping ``data`` with each dotted key of ``overrides`` set.

    Keys are as in a sweep's ``set:`` (:func:`set_key`): ``solver.dt``,
    ``stages.shear.until`` (a stage by its name), ``stages[1].velocity``. The
    values are not checked here (:func:`parse_config` checks the result); a key
    that does not fit the mapping raises :class:`ConfigError` naming it.
    """
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        try:
            set_key(out, key, value)
        except ValueError as exc:
            raise ConfigError(key, str(exc)) from None
    return out


def with_overrides(config: Config, overrides: Mapping[str, Any]) -> Config:
    """The config with dotted keys overridden, parsed and checked again by the schema.

    The one route for a variant of a config (a solver setting, a stage's end, a
    record interval): ``with_overrides(cfg, {"solver.dt": 5e-4, "stages.shear.until":
    {"eq": 0.1}})``. The overrides apply to the config's mapping (``Config.text``)
    as a sweep's ``set:`` does (:func:`apply_overrides`); every key and value is
    checked as in a config file (:class:`ConfigError` names the key), defaults are
    filled in again, and the result's ``text`` is the YAML of the overridden
    mapping (``source`` kept: a relative ``initial.run`` resolves as before).
    No overrides: the config itself.
    """
    if not overrides:
        return config
    data = load_yaml(config.text)
    if not isinstance(data, Mapping):
        raise ConfigError("", "the config's text is not a mapping: nothing to override")
    data = apply_overrides(data, overrides)
    text = yaml.safe_dump(plain(data), sort_keys=False)
    return parse_config(data, text, source=config.source)

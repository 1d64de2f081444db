"""A run held in memory: :class:`TableRun`, for tests and scripts.

Contract
--------
:class:`TableRun` has the interface the analysis reads a run through, that of
the object :func:`cdsim.read_run` returns (:mod:`cdsim.analysis.run_curves`):
``steps`` (DataFrame, one row per record), ``contacts(k)``, ``bodies(k)``,
``walls(k)`` (DataFrames of record ``k``, columns as in ``docs/contract.md``)
and ``config`` (dict). It only holds the tables it is given: no file, no check
of their columns.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd


class TableRun:
    """A run held in memory, with the interface of :func:`cdsim.read_run`'s object.

    ``steps``: DataFrame, one row per record; ``contacts``, ``bodies``,
    ``walls``: lists of DataFrames (one per record, or a single DataFrame used
    for every record); ``config``: dict (``density``, ``stages``, ``name``).
    """

    def __init__(
        self,
        steps: pd.DataFrame,
        contacts: Sequence[pd.DataFrame] | pd.DataFrame,
        bodies: Sequence[pd.DataFrame] | pd.DataFrame,
        walls: Sequence[pd.DataFrame] | pd.DataFrame,
        config: dict | None = None,
    ) -> None:
        self.steps = steps.reset_index(drop=True)
        n = len(self.steps)
        self._tables = {}
        for name, tab in (("contacts", contacts), ("bodies", bodies), ("walls", walls)):
            tabs = [tab] * n if isinstance(tab, pd.DataFrame) else list(tab)
            if len(tabs) != n:
                raise ValueError(f"{name}: {len(tabs)} tables for {n} records")
            self._tables[name] = tabs
        self.config = dict(config or {})

    def contacts(self, k: int) -> pd.DataFrame:
        """Contact table of record k."""
        return self._tables["contacts"][k]

    def bodies(self, k: int) -> pd.DataFrame:
        """Body table of record k."""
        return self._tables["bodies"][k]

    def walls(self, k: int) -> pd.DataFrame:
        """Wall table of record k."""
        return self._tables["walls"][k]

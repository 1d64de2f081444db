"""The solver, friction and gravity of a test scene, as make_model takes them.

A test scene's own choices are the time step (1 ms), the friction (0.4 between grains,
0 with walls) and no gravity, unless a test says otherwise; every other solver setting
is the config schema's default (:class:`cdsim.config.SolverSpec`), the one place the
engine's parameters have defaults.
"""

from __future__ import annotations

from typing import Any

from cdsim.config import Friction, SolverSpec


def specs(
    *,
    dt: float = 1e-3,
    grain_grain: float = 0.4,
    grain_wall: float = 0.0,
    gravity: tuple[float, float] = (0.0, 0.0),
    **solver: Any,
) -> dict[str, Any]:
    """``solver=``, ``friction=`` and ``gravity=`` keywords of :func:`make_model`; the
    friction keywords are the config's ``friction.grain_grain`` and ``grain_wall``."""
    return {
        "solver": SolverSpec(dt=dt, **solver),
        "friction": Friction(grain_grain=grain_grain, grain_wall=grain_wall),
        "gravity": gravity,
    }

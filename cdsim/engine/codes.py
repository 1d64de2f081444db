"""The engine's words and their codes: the one list of each, which the config schema checks against.

Contract: a word's code is its index in its tuple (``SHAPE_NAMES[SHAPE_POLYGON] ==
"polygon"``). Plain constants, no numba, so :mod:`cdsim.config` can import them
without compiling anything.
"""

from __future__ import annotations

SHAPE_DISK = 0
SHAPE_POLYGON = 1
SHAPE_NAMES = ("disk", "polygon")  # body_shape codes

NORM_QUAD = 0
NORM_MAX = 1
NORM_NATURAL = 2
# solver.norm: the convergence norm. quad and max measure a sweep's change of the impulses
# (cdsim.engine.solver); natural is the natural-map residual of the step's problem
# (cdsim.engine.solver.residual), evaluated after every sweep
NORM_NAMES = ("quad", "max", "natural")

GAP_RECOVERY_METHODS = ("position", "velocity")  # solver.gap_recovery: how T acts

METHOD_NLGS = 0
METHOD_NNCG = 1
# solver.method: the algorithm of a step's solve (cdsim.engine.solver.sweeps._until_converged)
METHOD_NAMES = ("nlgs", "nncg")

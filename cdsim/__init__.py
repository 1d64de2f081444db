"""cdsim: 2D Contact Dynamics (Moreau-Jean, NLGS) for granular media.

Public entry points: :func:`read_run` (run files), :mod:`cdsim.config`
(configs), :mod:`cdsim.engine.model` and :mod:`cdsim.engine.simulate` (the engine's Python API).
"""

__version__ = "0.1.0"


def read_run(path):  # noqa: ANN001, ANN201 - thin re-export, documented in cdsim.io.reader
    """Open a run file; see :func:`cdsim.io.read_run`."""
    from cdsim.io import read_run as _read_run

    return _read_run(path)


__all__ = ["__version__", "read_run"]

"""Run files (HDF5, crash-safe appends, resume, reading) and run summaries.

The run file is split by job:

- :mod:`cdsim.io.layout`: the file format (this is the contract: root
  attributes, datasets, records, string codes, chunking), the column and
  segment specs, the chunk codec;
- :mod:`cdsim.io.journal`: crash safety: the journal (the commit log beside a
  file being written), fsync helpers, temporaries, the writer's lock;
- :mod:`cdsim.io.errors`: :class:`RunFileError`, :class:`DiskFullError` and
  the free-space checks;
- :mod:`cdsim.io.reader`: :func:`read_run` (:class:`Run`), also of a file being
  written or left by a killed writer; :func:`first_non_finite`, :func:`usable_run`;
- :mod:`cdsim.io.build`: building a complete file (new, or a copy of another's
  complete records);
- :mod:`cdsim.io.writer`: :class:`RunWriter` (create, resume, append, close).

:mod:`cdsim.io.summary` turns a run's steps table into its warnings. This
package re-exports the run file's public API below.
"""

from cdsim.io.errors import (
    SPACE_ERRNOS,
    DiskFullError,
    RunFileError,
    free_space,
    is_space_error,
    resume_space_needed,
)
from cdsim.io.journal import clear_stale_lock
from cdsim.io.layout import FORMAT, SCHEMA_VERSION
from cdsim.io.reader import (
    BODY_STATE_COLUMNS,
    NAN_BY_DESIGN,
    Run,
    first_non_finite,
    read_run,
    usable_run,
)
from cdsim.io.writer import RunWriter

__all__ = [
    "BODY_STATE_COLUMNS",
    "FORMAT",
    "NAN_BY_DESIGN",
    "SCHEMA_VERSION",
    "SPACE_ERRNOS",
    "DiskFullError",
    "Run",
    "RunFileError",
    "RunWriter",
    "clear_stale_lock",
    "first_non_finite",
    "free_space",
    "is_space_error",
    "read_run",
    "resume_space_needed",
    "usable_run",
]

"""Small files written whole: atomically, with the mode a plain open() gives.

Contract: :func:`atomic_write` never leaves a half-written file at ``path``: a reader
sees the old file or the new one (tests/test_outputs.py).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call write(tmp) on a temporary file beside ``path`` then os.replace it into place.

    The file gets the mode a plain ``open()`` would give it (0o666 less the umask;
    mkstemp's own is 0o600): tests/test_outputs.py.
    """
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        umask = os.umask(0o022)  # read it: os.umask sets and returns the old value
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write` of a UTF-8 text."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))

"""Signals: SIGINT, SIGTERM and SIGHUP stop a run at the end of a step.

Contract: inside ``with Interrupt() as intr`` the three signals (those the platform has)
set ``intr.flag`` instead of killing the process; the run checks the flag after each
step and raises :class:`RunInterrupted`, whose exit status is the shell's 128 + signum.
:func:`route_swallowed` keeps the KeyboardInterrupt a handler raises where Python cannot
propagate it (a finalizer, a weakref callback) from being printed and lost.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path


class RunInterrupted(KeyboardInterrupt):
    """A signal stopped the run at the end of a step; every record so far is in the file.

    ``str()`` says where it stopped and how to continue (``--resume``);
    ``signum`` is the signal (SIGINT, SIGTERM, SIGHUP), ``exit_status`` the
    shell's convention for it, 128 + signum (130, 143, 129).
    """

    def __init__(self, message: str, path: Path, step: int, signum: int = signal.SIGINT) -> None:
        super().__init__(message)
        self.path = path
        self.step = step
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


STOP_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Interrupt:
    """SIGINT, SIGTERM, SIGHUP -> stop at the end of the current step.

    Re-entrant: a ``with`` on an instance already entered shares its flag and
    leaves the handlers to the outermost one. ``signum`` is the first signal.
    """

    def __init__(self) -> None:
        self.flag = False
        self.signum = 0
        self._old: dict[int, object] = {}
        self._depth = 0

    def __enter__(self) -> Interrupt:
        self._depth += 1
        if self._depth == 1:
            for sig in STOP_SIGNALS:
                try:
                    self._old[sig] = signal.signal(sig, self._handle)
                except ValueError:  # not the main thread
                    break
        return self

    def _handle(self, signum, frame) -> None:  # noqa: ANN001
        if not self.flag:
            self.signum = signum
        self.flag = True

    @property
    def name(self) -> str:
        return signal.Signals(self.signum or signal.SIGINT).name

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0:
            for sig, old in self._old.items():
                signal.signal(sig, old)
            self._old.clear()


def route_swallowed(
    kind: type[BaseException], callback: Callable[[BaseException], None]
) -> Callable[[], None]:
    """Hand ``callback`` every exception of type ``kind`` that Python swallows, unprinted.

    Python cannot propagate an exception out of a finalizer (``__del__``), a weakref
    callback (``WeakValueDictionary``'s removal of a dead entry, for one) or a garbage
    collector callback: it prints "Exception ignored in ..." and a traceback through
    :data:`sys.unraisablehook` and goes on. A signal handler that raises (a
    KeyboardInterrupt) while such code runs loses its exception that way, and the
    command it was meant to stop runs on. Until the returned function is called, such an
    exception of ``kind`` goes to ``callback`` (which can deliver the signal again, once
    out of there) instead of being printed; every other one goes to the hook that was in
    place, which the returned function puts back.
    """
    previous = sys.unraisablehook

    def hook(unraisable) -> None:  # noqa: ANN001
        if isinstance(unraisable.exc_value, kind):
            callback(unraisable.exc_value)
        else:
            previous(unraisable)

    sys.unraisablehook = hook

    def restore() -> None:
        if sys.unraisablehook is hook:
            sys.unraisablehook = previous

    return restore

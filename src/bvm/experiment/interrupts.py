"""Stopping a run cleanly on SIGINT (Ctrl-C) and SIGTERM (``kill``, ``timeout``, systemd, containers).

While a :class:`SignalGuard` is active (in the main thread), the first SIGINT or SIGTERM raises
:class:`RunInterrupted` (a ``KeyboardInterrupt``) where the program is, so the perception loop
stops after its current step exactly as on Ctrl-C. Inside :meth:`SignalGuard.deferred` (while
the results are written) a signal is only noted: the writing finishes, and every file is
written atomically anyway (:mod:`bvm.persistence`), so not even ``kill -9`` leaves half a file.
The process then exits with ``128 + signal number`` (130 for SIGINT, 143 for SIGTERM).

>>> guard = SignalGuard()
>>> guard.exit_code, guard.signal_name
(0, None)
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType, TracebackType

__all__ = ["RunInterrupted", "SignalGuard", "HANDLED_SIGNALS"]

#: The signals that stop a run cleanly.
HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Exit status of a process stopped by signal ``n`` (the shell's convention).
_SIGNAL_EXIT_BASE = 128


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by a signal; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalGuard:
    """Context manager turning SIGINT/SIGTERM into :class:`RunInterrupted` (module docstring).

    Re-entering an active guard is a no-op, so a demo and each of its runs can share one.
    Outside the main thread (where Python cannot install handlers) it only tracks
    ``KeyboardInterrupt`` via :meth:`note`.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._deferring = 0
        self._depth = 0
        self._previous: dict[int, object] = {}

    # ------------------------------------------------------------------ state
    @property
    def signal_name(self) -> str | None:
        """``"SIGINT"`` / ``"SIGTERM"`` once one arrived, else None."""
        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """``128 + signum`` after a signal (130 SIGINT, 143 SIGTERM), else 0."""
        return 0 if self.signum is None else _SIGNAL_EXIT_BASE + self.signum

    def note(self, exc: BaseException) -> None:
        """Record an interrupt that arrived as an exception (a plain KeyboardInterrupt is SIGINT)."""
        if self.signum is None:
            self.signum = exc.signum if isinstance(exc, RunInterrupted) else int(signal.SIGINT)

    # --------------------------------------------------------------- handlers
    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum = signum
        if self._deferring:
            print(f"bvm: {signal.Signals(signum).name} received while saving; the results are being "
                  "completed, then bvm stops", file=sys.stderr, flush=True)
            return
        raise RunInterrupted(signum)

    def __enter__(self) -> "SignalGuard":
        self._depth += 1
        if self._depth == 1 and threading.current_thread() is threading.main_thread():
            for sig in HANDLED_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._depth -= 1
        if self._depth == 0:
            for sig, handler in self._previous.items():
                signal.signal(sig, handler)  # type: ignore[arg-type]
            self._previous.clear()

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Signals arriving inside are noted, not raised (while results are written)."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1

"""Ctrl-C and the other terminating signals while the engine runs: a stop at the next block.

While :meth:`rig.engine.Engine.run` runs in the main thread, :class:`SignalGuard` installs a
handler for every signal that would end the process (:data:`TERMINATING_SIGNALS`, each one
still at its default) that asks the engine to stop at the next block (a clean stop, not an
exception in the middle of a driver transaction); a second one raises ``KeyboardInterrupt`` at
once; any that arrive while the safe state is being reached, a test aborted or the run closed
are only noted (a burst changes nothing).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["TERMINATING_SIGNALS", "SignalGuard", "signal_reason"]

#: Every catchable signal whose default action ends the process: while :meth:`Engine.run`
#: runs, each one (if nobody else handles it) asks for a stop through the safe state.
#: SIGKILL cannot be caught, and SIGPIPE/SIGXFSZ are ignored by Python itself; the drive's
#: watchdog covers a process that dies without a chance to act (docs/protocols.md).
TERMINATING_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in (
        "SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGALRM", "SIGUSR1", "SIGUSR2", "SIGXCPU",
        "SIGVTALRM", "SIGPROF", "SIGPWR", "SIGIO", "SIGSTKFLT")
    if hasattr(signal, name))


def signal_reason(signum: int | None) -> str:
    """``interrupted (Ctrl-C)`` for SIGINT, else ``interrupted (SIGTERM)`` and so on."""
    if signum is None or signum == signal.SIGINT:
        return "interrupted (Ctrl-C)"
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    return f"interrupted ({name})"


class SignalGuard:
    """The stop flags a signal sets, and the handlers that set them.

    ``stop_requested`` is what the engine polls at every block; ``quiet`` (the safe state is
    being reached, a test aborted, the run closed) turns a signal into a mere note, taken up by
    :meth:`take_pending` once the safe state is reached; ``signum`` is the first signal seen.
    Without :meth:`installed` (another thread, or ``handle_sigint=False``) only
    :meth:`request_stop` sets the flag.
    """

    def __init__(self) -> None:
        self.stop_requested = False
        self.signum: int | None = None
        self.in_safe_state = False
        self.aborting = False
        self._pending = False

    @property
    def quiet(self) -> bool:
        """Whether a signal now is only noted (the engine is already on its way to safety)."""
        return self.in_safe_state or self.aborting

    def request_stop(self) -> None:
        """Ask for a stop at the next block (what the first signal does)."""
        self.stop_requested = True

    def take_pending(self) -> None:
        """After a safe state: a signal noted meanwhile becomes a stop request."""
        if self._pending:
            self._pending = False
            self.stop_requested = True

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        if self.quiet:
            # already on the way to the safe state: a burst of signals changes nothing
            self._pending = True
            return
        if self.stop_requested:
            raise KeyboardInterrupt
        self.stop_requested = True

    @contextlib.contextmanager
    def installed(self, enabled: bool = True) -> Iterator[None]:
        """The handlers on for the duration (in the main thread only), the old ones after."""
        if not enabled or threading.current_thread() is not threading.main_thread():
            yield
            return
        old: dict[signal.Signals, Any] = {}
        for sig in TERMINATING_SIGNALS:
            current = signal.getsignal(sig)
            if current in (signal.SIG_DFL, signal.default_int_handler):
                old[sig] = signal.signal(sig, self._handler)
        try:
            yield
        finally:
            for sig, previous in old.items():
                signal.signal(sig, previous)

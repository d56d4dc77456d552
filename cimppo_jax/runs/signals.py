"""Ctrl-C and SIGTERM for the run loop: a stop that never cuts a checkpoint short."""

from __future__ import annotations

import contextlib
import signal
import threading


class Signals:
    """Ctrl-C and SIGTERM as ``KeyboardInterrupt``, held back while a checkpoint is written.

    A signal that arrives inside :meth:`held` is raised when the block ends, so a save is
    never cut short (which would leave an orbax temporary directory and no checkpoint).
    After :meth:`quiet`, signals are only recorded: the loop is already stopping. Every
    signal is also recorded, and :meth:`check` raises one not yet handled: an exception
    raised inside a garbage-collector callback (JAX has one) is printed and dropped, and
    the stop must not be dropped with it.
    """

    def __init__(self):
        self._pending = self._depth = 0
        self._quiet = False
        self._previous = {}

    def _handler(self, signum, frame):
        self._pending = signum
        if self._depth or self._quiet:
            return
        raise KeyboardInterrupt(f"signal {signum}")

    def check(self):
        """Raises the ``KeyboardInterrupt`` of a signal recorded and not yet handled."""
        if self._pending and not self._depth and not self._quiet:
            signum, self._pending = self._pending, 0
            raise KeyboardInterrupt(f"signal {signum}")

    def install(self):
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers can only be set from the main thread
        # SIGINT only where Python's default handler is in place (not where it is ignored,
        # e.g. a background job, or owned by someone else).
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._handler)
        self._previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._handler)

    def uninstall(self):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    @contextlib.contextmanager
    def held(self):
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if not self._depth and self._pending and not self._quiet:
            signum, self._pending = self._pending, 0
            raise KeyboardInterrupt(f"signal {signum}")

    def quiet(self):
        self._quiet = True

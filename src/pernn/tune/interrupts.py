"""SIGTERM and Ctrl-C in a tuning process, raised only where a running trial can be failed.

Optuna fails a trial cleanly when its objective raises ``KeyboardInterrupt``. Outside the
objective, in Optuna's own bookkeeping, it cannot: an interrupt between ``study.ask()``
creating the trial and the objective recording the worker's pid, or while ``tell`` writes the
result, leaves the trial RUNNING with nothing that marks it as this worker's, so no sweep on
this machine fails it (only the heartbeat grace period would, much later).

So a tuning process handles the signals with :data:`INTERRUPTS`: inside :meth:`Interrupts.deferred`
(around ``study.optimize``) a signal is held back; inside :meth:`Interrupts.allowed` (the
objective's body) and outside both it raises ``KeyboardInterrupt`` at once. A signal held back
is raised at the start of the next allowed block (the objective, which Optuna then fails) or
when the deferred block ends.

A process that has not stopped :data:`STUCK_DUMP_S` after a handled signal prints every
thread's stack to stderr (``faulthandler``), shortly before the coordinator kills a worker that
is still there (``pernn.tune.study``, :data:`STOP_GRACE_S` after its SIGTERM), so a worker that
did not stop in time says where it was. Leaving :meth:`Interrupts.installed` cancels the dump.
"""

from __future__ import annotations

import contextlib
import faulthandler
import signal
from collections.abc import Iterator

SIGNALS = (signal.SIGTERM, signal.SIGINT)
STOP_GRACE_S = 20.0  # the coordinator SIGKILLs a worker this long after its SIGTERM
STUCK_DUMP_S = STOP_GRACE_S - 5.0  # ... and a stuck one has printed its stacks by then


class Interrupts:
    """Where a handled signal becomes ``KeyboardInterrupt`` (see the module docstring)."""

    def __init__(self, stuck_dump_s: float = STUCK_DUMP_S) -> None:
        self.deferring = False
        self.pending: int | None = None
        self.stuck_dump_s = stuck_dump_s

    def handler(self, signum: int, frame: object) -> None:
        if self.stuck_dump_s > 0:
            faulthandler.dump_traceback_later(self.stuck_dump_s, exit=False)
        if self.deferring:
            self.pending = signum
            return
        raise KeyboardInterrupt(f"signal {signum}")

    def _raise_pending(self) -> None:
        if self.pending is not None:
            signum, self.pending = self.pending, None
            raise KeyboardInterrupt(f"signal {signum}")

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold signals back for the block (raised when it ends, or in an allowed block)."""
        before = self.deferring
        self.deferring = True
        try:
            yield
        finally:
            self.deferring = before
        if not before:
            self._raise_pending()

    @contextlib.contextmanager
    def allowed(self) -> Iterator[None]:
        """Signals raise at once in the block, including one held back before it."""
        before = self.deferring
        self.deferring = False
        try:
            self._raise_pending()
            yield
        finally:
            self.deferring = before

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        """Handle SIGTERM and SIGINT with :meth:`handler` for the block (main thread only;
        elsewhere the block runs with the handlers it has)."""
        try:
            previous = {s: signal.signal(s, self.handler) for s in SIGNALS}
        except ValueError:  # not the main thread
            yield
            return
        try:
            yield
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            self.deferring, self.pending = False, None
            faulthandler.cancel_dump_traceback_later()


INTERRUPTS = Interrupts()

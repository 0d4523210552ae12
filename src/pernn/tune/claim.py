"""One worker at a time between counting a study's trials and creating the next one.

A worker starts a trial only while ``finished + running < budget``. Counting and creating are
two storage operations, so two workers that count at the same moment both see room for the
last trial and the study ends with one trial too many (seen in CI: 7 finished trials for a
budget of 6 with two workers on PostgreSQL). :class:`TrialClaim` closes that window with a lock
that every worker of the study shares through what they already share:

- **PostgreSQL**: a session-level advisory lock (``pg_advisory_lock``) keyed by the study name,
  held on its own connection; the server drops it when the holder's connection dies;
- **MySQL**: ``GET_LOCK`` with the same key, likewise per connection;
- **SQLite** (one machine by construction): an exclusive ``flock`` on a file per study in
  ``<database>.claims/`` beside the database file; the kernel drops it when the holder dies.

The lock is taken before the count (polled, so a signal stops a waiting worker at once) and
given back as soon as the new trial exists in the storage: Optuna creates the trial
(``study.ask``) and then calls the objective, whose first act is :meth:`TrialClaim.release`;
a ``with`` block releases it on any other way out. Other storage back ends are not locked (the
window stays open); a warning says so.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

log = logging.getLogger(__name__)

WAIT_WARNING_S = 60.0  # a claim is held for one count and one insert: a long wait is news


def lock_key(study_name: str) -> int:
    """A signed 64-bit key for ``study_name`` (PostgreSQL advisory locks take a bigint)."""
    digest = hashlib.blake2b(f"pernn.tune.claim:{study_name}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big", signed=True)


class TrialClaim:
    """The study-wide lock around "count the trials, create one" (see the module docstring)."""

    def __init__(
        self, storage: optuna.storages.RDBStorage, study_name: str, poll_s: float = 0.02
    ) -> None:
        self.study_name = study_name
        self.poll_s = poll_s
        self.engine: Any = storage.engine
        self.dialect: str = self.engine.dialect.name
        self.key = lock_key(study_name)
        self._conn: Any = None
        self._file: Any = None
        self.held = False
        if self.dialect not in ("postgresql", "mysql", "sqlite"):
            log.warning(
                "%s: no trial claim lock for a %s storage; two workers may run one trial "
                "more than the budget",
                study_name,
                self.dialect,
            )

    def _lock_path(self) -> Path | None:
        database = self.engine.url.database
        if not database or database == ":memory:":
            return None  # an in-memory database is one process's: nothing to share
        return Path(f"{database}.claims") / f"{self.key & (2**64 - 1):016x}.lock"

    def _try(self) -> bool:
        from sqlalchemy import text

        if self.dialect == "sqlite":
            if self._file is None:
                return True  # an in-memory database
            try:
                fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False
            return True
        if self.dialect == "postgresql":
            got = self._conn.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": self.key})
        else:
            got = self._conn.execute(text("SELECT GET_LOCK(:k, 0)"), {"k": str(self.key)})
        ok = bool(got.scalar())
        self._conn.commit()
        return ok

    def acquire(self) -> None:
        """Wait for the lock. Polls (every ``poll_s``) rather than blocking in the database
        or the kernel, so a signal stops a waiting worker at once."""
        if self.held:
            raise RuntimeError(f"{self.study_name}: trial claim acquired twice")
        if self.dialect not in ("postgresql", "mysql", "sqlite"):
            self.held = True
            return
        try:
            if self.dialect == "sqlite":
                path = self._lock_path()
                if path is not None:
                    path.parent.mkdir(exist_ok=True)
                self._file = path.open("a") if path is not None else None
            else:
                self._conn = self.engine.connect()
            start = time.monotonic()
            warned = False
            while not self._try():
                if not warned and time.monotonic() - start > WAIT_WARNING_S:
                    log.warning(
                        "%s: waited %.0f s for the trial claim another worker holds",
                        self.study_name,
                        WAIT_WARNING_S,
                    )
                    warned = True
                time.sleep(self.poll_s)
        except BaseException:
            self._close()
            raise
        self.held = True

    def _close(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            file.close()  # closing the file drops its flock
        if self._conn is not None:
            conn, self._conn = self._conn, None
            conn.close()  # the server drops the locks of a session that ends

    def release(self) -> None:
        """Give the lock back (a no-op when it is not held, so every way out may call it)."""
        if not self.held:
            return
        self.held = False
        from sqlalchemy import text

        try:
            if self._file is not None:
                fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
            if self._conn is not None:
                if self.dialect == "postgresql":
                    self._conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": self.key})
                else:
                    self._conn.execute(text("SELECT RELEASE_LOCK(:k)"), {"k": str(self.key)})
                self._conn.commit()
        finally:
            self._close()

    @contextlib.contextmanager
    def held_for(self) -> Iterator[TrialClaim]:
        """Acquire for the block; released when the block ends unless released inside it."""
        self.acquire()
        try:
            yield self
        finally:
            self.release()

"""A throwaway PostgreSQL server on 127.0.0.1 for tests and benchmarks of shared studies.

``initdb`` into a fresh temporary directory (as the ``postgres`` user when run as root:
initdb refuses root), ``pg_ctl start`` listening on 127.0.0.1 only (its unix socket inside the
directory), one database per name. :meth:`TempPostgres.stop` (also on errors, via ``with``)
does a fast shutdown, kills the server's process group if it lingers, and removes the
directory. PostgreSQL 15 starts in well under a second.

    with TempPostgres(databases=("optuna", "mlflow")) as pg:
        pg.url("optuna")   # postgresql+psycopg2://postgres@127.0.0.1:<port>/optuna
"""

from __future__ import annotations

import contextlib
import logging
import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

log = logging.getLogger(__name__)

BIN_DIRS = (Path("/usr/lib/postgresql/15/bin"), Path("/usr/lib/postgresql/16/bin"))


def find_bin_dir() -> Path | None:
    """The first PostgreSQL bin directory with ``initdb`` (``$PERNN_PG_BIN`` first)."""
    env = os.environ.get("PERNN_PG_BIN")
    for d in ([Path(env)] if env else []) + list(BIN_DIRS):
        if (d / "initdb").exists() and (d / "pg_ctl").exists():
            return d
    return None


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class TempPostgres:
    def __init__(
        self,
        databases: Sequence[str] = ("optuna", "mlflow"),
        bin_dir: Path | None = None,
        port: int | None = None,
    ) -> None:
        found = bin_dir or find_bin_dir()
        if found is None:
            raise FileNotFoundError(
                "PostgreSQL server binaries not found (apt-get install postgresql; or set "
                "$PERNN_PG_BIN)"
            )
        self.bin_dir = found
        self.databases = tuple(databases)
        self.port = port or free_port()
        self.root: Path | None = None
        self.pid: int | None = None

    # --- helpers ------------------------------------------------------------------------
    def _as_server_user(self, cmd: list[str]) -> list[str]:
        if os.geteuid() != 0:
            return cmd
        return ["runuser", "-u", "postgres", "--", *cmd]

    def _run(self, cmd: list[str], timeout: float = 60.0) -> None:
        res = subprocess.run(
            self._as_server_user(cmd), capture_output=True, text=True, timeout=timeout
        )
        if res.returncode != 0:
            raise RuntimeError(f"{cmd[0]} failed ({res.returncode}): {res.stderr or res.stdout}")

    @property
    def data_dir(self) -> Path:
        assert self.root is not None
        return self.root / "data"

    def url(self, database: str) -> str:
        return f"postgresql+psycopg2://postgres@127.0.0.1:{self.port}/{database}"

    # --- life cycle ---------------------------------------------------------------------
    def start(self) -> TempPostgres:
        t0 = time.perf_counter()
        self.root = Path(tempfile.mkdtemp(prefix="pernn-pg-"))
        if os.geteuid() == 0:
            pw = pwd.getpwnam("postgres")
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
        self._run(
            [
                str(self.bin_dir / "initdb"),
                "-D",
                str(self.data_dir),
                "-A",
                "trust",
                "-U",
                "postgres",
                "--no-sync",
                "-E",
                "UTF8",
            ]
        )
        opts = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} -c fsync=off"
        self._run(
            [
                str(self.bin_dir / "pg_ctl"),
                "-D",
                str(self.data_dir),
                "-l",
                str(self.root / "server.log"),
                "-o",
                opts,
                "-w",
                "start",
            ]
        )
        self.pid = int((self.data_dir / "postmaster.pid").read_text().split()[0])
        for db in self.databases:
            self.create_database(db)
        log.info(
            "PostgreSQL on 127.0.0.1:%d (pid %d) in %.1f s",
            self.port,
            self.pid,
            time.perf_counter() - t0,
        )
        return self

    def create_database(self, name: str) -> str:
        """Create database ``name``; return its SQLAlchemy URL."""
        import psycopg2

        conn = psycopg2.connect(
            host="127.0.0.1", port=self.port, user="postgres", dbname="postgres"
        )
        try:
            conn.autocommit = True
            with conn.cursor() as cur:
                cur.execute(f'CREATE DATABASE "{name}"')
        finally:
            conn.close()
        return self.url(name)

    def alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        return True

    def stop(self) -> None:
        """Fast shutdown (SIGINT to the postmaster), then SIGKILL its group if still there."""
        if self.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGINT)
            end = time.monotonic() + 15
            while self.alive() and time.monotonic() < end:
                time.sleep(0.05)
            if self.alive():
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.pid, signal.SIGKILL)  # pg_ctl starts it in its own session
            self.pid = None
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None

    def __enter__(self) -> TempPostgres:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

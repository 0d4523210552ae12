"""``pernn ui``: the MLflow UI on the project's tracking store, on 127.0.0.1 only by default.

It runs ``mlflow ui --workers 1`` (the default four workers take about 20 s to start on two
cores) with MLflow's job runner off, in its own process group, and stops that whole group
when it ends (Ctrl-C, SIGTERM): ``mlflow ui`` forks a server and workers that would otherwise
keep serving as orphans.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Annotated

import typer

from pernn.config import PROJECT_ROOT, from_dict, load_params
from pernn.stage import stage
from pernn.tracking import TrackingConfig, resolve_uri

log = logging.getLogger(__name__)


def ui_command(uri: str, host: str, port: int) -> list[str]:
    mlflow = Path(sys.executable).with_name("mlflow")
    exe = [str(mlflow)] if mlflow.exists() else [sys.executable, "-m", "mlflow"]
    return [
        *exe,
        "ui",
        "--backend-store-uri",
        uri,
        "--host",
        host,
        "--port",
        str(port),
        "--workers",
        "1",
    ]


def stop_group(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> None:
    """SIGTERM the server's process group, SIGKILL it if it does not exit in time."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=timeout)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


@stage
def ui(
    port: Annotated[int, typer.Option(help="port on the host")] = 5000,
    host: Annotated[
        str, typer.Option(help="interface to bind; 127.0.0.1 = this machine only")
    ] = "127.0.0.1",
    uri: Annotated[
        str | None,
        typer.Option(help="tracking store (default: tracking.uri, or $MLFLOW_TRACKING_URI)"),
    ] = None,
) -> None:
    """Serve the MLflow UI for the tracking store (http://127.0.0.1:5000); Ctrl-C stops it."""
    params = load_params()
    cfg = from_dict(TrackingConfig, params.get("tracking") or {}, where="tracking")
    store = uri or resolve_uri(cfg.uri)
    if host not in ("127.0.0.1", "localhost", "::1"):
        log.warning("serving on %s: reachable from other machines, without authentication", host)
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    env.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    proc = subprocess.Popen(
        ui_command(store, host, port), cwd=PROJECT_ROOT, env=env, start_new_session=True
    )
    log.info("MLflow UI on http://%s:%d for %s (process group %d)", host, port, store, proc.pid)

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        code = proc.wait()
        if code != 0:
            raise SystemExit(code)
    except KeyboardInterrupt:
        log.info("stopping the MLflow UI")
    finally:
        signal.signal(signal.SIGTERM, previous)
        stop_group(proc)

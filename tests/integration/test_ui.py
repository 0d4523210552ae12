"""`pernn ui` serves the tracking store on 127.0.0.1 only and leaves no process behind."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from pernn.tune.postgres import free_port

pytestmark = pytest.mark.slow


def _processes() -> dict[int, tuple[int, bytes]]:
    """pid -> (process group, command line) of every process."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        out[int(d.name)] = (int(stat.rpartition(")")[2].split()[2]), cmd)
    return out


def _listening(port: int) -> set[str]:
    """Local addresses listening on ``port`` (IPv4)."""
    addrs = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        ip_hex, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            ip = ".".join(str(int(ip_hex[i : i + 2], 16)) for i in (6, 4, 2, 0))
            addrs.add(ip)
    return addrs


def test_pernn_ui_serves_on_loopback_and_stops_its_process_group(tmp_path):
    port = free_port()
    env = {
        **os.environ,
        "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "pernn.cli", "ui", "--port", str(port)],
        env=env,
        start_new_session=True,
    )
    group = None
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("the MLflow UI did not answer on /health")
        assert _listening(port) == {"127.0.0.1"}
        servers = [
            g for pid, (g, cmd) in _processes().items() if b"mlflow" in cmd and pid != proc.pid
        ]
        assert servers, "no mlflow process found"
        group = servers[0]
        assert group != os.getpgid(proc.pid)  # the server has its own process group
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0
        time.sleep(0.5)
        assert [p for p, (g, _) in _processes().items() if g == group] == []
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if group is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(group, signal.SIGKILL)

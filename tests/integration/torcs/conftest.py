"""Shared fixtures of the real-TORCS tests: the installed simulator, and a check after every
test that no simulator process outlived it."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from pernn.config import PROJECT_ROOT
from pernn.errors import SimulatorError
from pernn.torcs.bridge import RUNS_ENV
from pernn.torcs.config import TorcsConfig, load_torcs_config
from pernn.torcs.install import check_installed


@pytest.fixture(scope="session", autouse=True)
def session_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """This test session's own folder for run folders (``PERNN_TORCS_RUNS``): a pipeline
    running beside the tests keeps its simulators and run folders untouched."""
    runs = tmp_path_factory.mktemp("torcs-runs")
    old = os.environ.get(RUNS_ENV)
    os.environ[RUNS_ENV] = str(runs)
    yield runs
    if old is None:
        os.environ.pop(RUNS_ENV, None)
    else:
        os.environ[RUNS_ENV] = old


@pytest.fixture(scope="session")
def torcs_cfg() -> TorcsConfig:
    cfg = load_torcs_config(PROJECT_ROOT / "params.yaml")
    try:
        check_installed(cfg)
    except SimulatorError as exc:
        pytest.fail(
            f"{exc}\n(the torcs tests need `make torcs`; deselect them with -m 'not torcs')"
        )
    return cfg


def torcs_processes(local_dir: Path) -> list[tuple[int, str]]:
    """torcs-bin processes whose command line names ``local_dir`` (pass this session's runs
    folder to see only the tests' simulators), or unreaped children of this process."""
    found = []
    me = os.getpid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
        ours = "torcs-bin" in cmdline and str(local_dir) in cmdline
        zombie_child = comm.startswith("torcs-bin") and ppid == me
        if ours or zombie_child:
            found.append((int(entry.name), cmdline or comm))
    return found


def wait_gone(local_dir: Path, timeout: float = 3.0) -> list[tuple[int, str]]:
    deadline = time.monotonic() + timeout
    left = torcs_processes(local_dir)
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = torcs_processes(local_dir)
    return left


@pytest.fixture(autouse=True)
def no_orphans(torcs_cfg: TorcsConfig, session_runs: Path):
    """After every TORCS test: no simulator process of this session may be left behind (and
    the run folders kept for failed episodes are tidied away)."""
    runs = session_runs
    before = set(runs.iterdir()) if runs.exists() else set()
    yield
    left = wait_gone(runs)
    for path in (set(runs.iterdir()) if runs.exists() else set()) - before:
        shutil.rmtree(path, ignore_errors=True)
    assert not left, f"simulator processes left behind: {left}"


@pytest.fixture
def simulators(session_runs: Path):
    """``simulators(wait=0)``: this session's running simulators (pid, command line), after
    waiting up to ``wait`` seconds for them to go."""

    def listing(wait: float = 0.0) -> list[tuple[int, str]]:
        return wait_gone(session_runs, wait) if wait else torcs_processes(session_runs)

    return listing

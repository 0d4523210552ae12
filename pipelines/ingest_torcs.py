"""ingest_torcs: raw TORCS driving logs (SCR-style CSVs, ours or, through a column map in
params, other groups'; bridge logs) -> one canonical table."""

from __future__ import annotations

from pathlib import Path

import typer

from pernn.stage import stage
from pernn.steering.stages import run_ingest


@stage
def main(out: Path, report: Path) -> None:
    """OUT: the canonical parquet; REPORT: file and row counts (JSON metric)."""
    run_ingest(None, out, report)


if __name__ == "__main__":
    typer.run(main)

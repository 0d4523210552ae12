"""clean_torcs: drop the race-start transient, off-track, stuck/reversing and damaged ticks."""

from __future__ import annotations

from pathlib import Path

import typer

from pernn.stage import stage
from pernn.steering.stages import run_clean


@stage
def main(inp: Path, out: Path, report: Path) -> None:
    run_clean(None, inp, out, report)


if __name__ == "__main__":
    typer.run(main)

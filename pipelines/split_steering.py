"""split_steering: splits by track, heuristic Phase I labels, masks, scenario categories."""

from __future__ import annotations

from pathlib import Path

import typer

from pernn.stage import stage
from pernn.steering.stages import run_split


@stage
def main(inp: Path, out_dir: Path, report: Path) -> None:
    """OUT_DIR gets train/val/test.parquet; REPORT the tracks, counts and alpha (JSON)."""
    run_split(None, inp, out_dir, report)


if __name__ == "__main__":
    typer.run(main)

"""gaps_nee: place the artificial gaps (day, week, month, quarter) in the NEE test period."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.stages import run_gaps
from pernn.stage import stage


@stage
def main(out: Annotated[Path, typer.Argument(help="gap table (parquet)")]) -> None:
    run_gaps(None, out)


if __name__ == "__main__":
    typer.run(main)

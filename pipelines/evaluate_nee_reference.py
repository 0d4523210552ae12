"""evaluate_nee_reference: persistence, MDS and the partitioning's Reco on the same gaps."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.stages import run_reference
from pernn.stage import stage


@stage
def main(
    gaps: Annotated[Path, typer.Option(help="gap table from gaps_nee")],
    out: Annotated[Path, typer.Option(help="folder for the gap fills")],
    metrics: Annotated[Path, typer.Option(help="metrics (JSON)")],
) -> None:
    run_reference(None, gaps, out, metrics)


if __name__ == "__main__":
    typer.run(main)

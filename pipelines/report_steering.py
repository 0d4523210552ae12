"""report_steering: reports/steering.md (Table 2 beside the paper's, per track, figures)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage
from pernn.steering.stages import run_report


@stage
def main(
    metrics: Annotated[Path, typer.Option(help="root of the steering metrics (train/, eval/)")],
    results: Annotated[Path, typer.Option(help="root of the live results")],
    models: Annotated[Path, typer.Option(help="root of the trained models")],
    split: Annotated[Path, typer.Option(help="the split report")],
    out: Annotated[Path, typer.Option(help="the Markdown report")],
    figures: Annotated[Path, typer.Option(help="folder for tables and figures")],
    summary: Annotated[Path, typer.Option(help="headline metrics (JSON)")],
) -> None:
    run_report(None, metrics, results, models, split, out, figures, summary)


if __name__ == "__main__":
    typer.run(main)

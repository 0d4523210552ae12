"""report_nee: reports/nee.md (Table 3 beside the paper's, gap-filling tables, figures)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.scoring_stages import run_report
from pernn.stage import stage


@stage
def main(
    metrics: Annotated[Path, typer.Option(help="root of the NEE metric files (metrics/nee)")],
    results: Annotated[Path, typer.Option(help="root of predictions and gap fills (results/nee)")],
    models: Annotated[Path, typer.Option(help="root of the trained models (models/nee)")],
    gaps: Annotated[Path, typer.Option(help="gap table from gaps_nee")],
    out: Annotated[Path, typer.Option(help="the Markdown report")],
    figures: Annotated[Path, typer.Option(help="folder for tables and figures")],
    summary: Annotated[Path, typer.Option(help="headline metrics (JSON)")],
    sites: Annotated[
        Path | None, typer.Option(help="root of the further sites' studies (results/nee_sites)")
    ] = None,
) -> None:
    run_report(None, metrics, results, models, gaps, out, figures, summary, sites)


if __name__ == "__main__":
    typer.run(main)

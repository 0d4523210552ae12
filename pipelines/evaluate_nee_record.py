"""evaluate_nee_record: every gap filled by the whole-record model of its fold, every seed."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.record import run_evaluate_record
from pernn.stage import stage


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params nee_record.models")],
    models: Annotated[Path, typer.Option(help="its folder (models/nee_record/<model>)")],
    train_metrics: Annotated[Path, typer.Option(help="its training summaries (JSON)")],
    gaps: Annotated[Path, typer.Option(help="gap table from gaps_nee")],
    out: Annotated[Path, typer.Option(help="folder for the gap fills")],
    metrics: Annotated[Path, typer.Option(help="evaluation metrics (JSON)")],
) -> None:
    run_evaluate_record(None, model, models, train_metrics, gaps, out, metrics)


if __name__ == "__main__":
    typer.run(main)

"""evaluate_nee: one-step test metrics and real gap-filling for every seed of one model."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.stages import run_evaluate
from pernn.stage import stage


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params nee_models")],
    models: Annotated[Path, typer.Option(help="the model's folder (models/nee/<model>)")],
    train_metrics: Annotated[Path, typer.Option(help="its training summaries (JSON)")],
    gaps: Annotated[Path, typer.Option(help="gap table from gaps_nee")],
    out: Annotated[Path, typer.Option(help="folder for predictions and gap fills")],
    metrics: Annotated[Path, typer.Option(help="evaluation metrics (JSON)")],
) -> None:
    run_evaluate(None, model, models, train_metrics, gaps, out, metrics)


if __name__ == "__main__":
    typer.run(main)

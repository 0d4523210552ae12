"""evaluate_steering: test MAE and live driving in real TORCS (a model's seeds, or the expert)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage
from pernn.steering.stages import EXPERT, run_evaluate, run_evaluate_expert


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of steering_models, or 'expert'")],
    split: Annotated[Path, typer.Option(help="the split report (test tracks, alpha)")],
    out: Annotated[Path, typer.Option(help="results folder: episodes, traces, predictions")],
    metrics: Annotated[Path, typer.Option(help="evaluation summary (JSON, a DVC metric)")],
    models: Annotated[Path | None, typer.Option(help="the model folder (not for expert)")] = None,
    data: Annotated[Path | None, typer.Option(help="folder with test.parquet")] = None,
    train_metrics: Annotated[Path | None, typer.Option(help="the training summary")] = None,
) -> None:
    if model == EXPERT:
        run_evaluate_expert(None, split, out, metrics)
    else:
        if models is None or data is None or train_metrics is None:
            raise typer.BadParameter("a model needs --models, --data and --train-metrics")
        run_evaluate(None, model, models, data, split, train_metrics, out, metrics)


if __name__ == "__main__":
    typer.run(main)

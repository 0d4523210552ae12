"""train_steering: train one steering model for every seed (phased trainer, MLflow); the
tuned configuration applies when ``train_steering.use_tuned`` and the tune stage found one."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage
from pernn.steering.stages import run_train


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params steering_models")],
    data: Annotated[Path, typer.Option(help="folder with train/val.parquet (split_steering)")],
    split: Annotated[Path, typer.Option(help="the split report (training-set tracks)")],
    out: Annotated[Path, typer.Option(help="model folder: seed_<k>/ model.pt, policy.npz")],
    metrics: Annotated[Path, typer.Option(help="training summaries (JSON, a DVC metric)")],
    curves: Annotated[Path, typer.Option(help="learning curves, one CSV per seed (dvc plots)")],
    tuned: Annotated[
        Path | None, typer.Option(help="the tune stage's best configuration (tuned file)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="the model's resolved configuration (configure stage)")
    ] = None,
) -> None:
    run_train(None, model, None, data, split, out, metrics, curves, tuned, config)


if __name__ == "__main__":
    typer.run(main)

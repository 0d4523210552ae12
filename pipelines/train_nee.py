"""train_nee: train one NEE model (network or tree) for every seed, with MLflow tracking;
the tuned configuration applies when ``train_nee.use_tuned`` and the tune stage found one."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.stages import run_train
from pernn.stage import stage


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params nee_models")],
    out: Annotated[Path, typer.Option(help="model folder: seed_<k>/ model file + history.csv")],
    metrics: Annotated[Path, typer.Option(help="training summaries (JSON, a DVC metric)")],
    tuned: Annotated[
        Path | None, typer.Option(help="the tune stage's best configuration (tuned file)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="the model's resolved configuration (configure stage)")
    ] = None,
) -> None:
    run_train(None, model, None, out, metrics, tuned, config)


if __name__ == "__main__":
    typer.run(main)

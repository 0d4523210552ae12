"""train_nee: train one NEE model (network or tree) for every seed, with MLflow tracking."""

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
) -> None:
    run_train(None, model, None, out, metrics)


if __name__ == "__main__":
    typer.run(main)

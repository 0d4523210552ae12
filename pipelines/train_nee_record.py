"""train_nee_record: one model per fold of gaps and seed, on the whole record outside the fold's
gaps (pernn.nee.record), at the temporal model's tuned configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.record import run_train_record
from pernn.stage import stage


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params nee_record.models")],
    gaps: Annotated[
        Path, typer.Option(help="gap table from gaps_nee (the folds are cut from it)")
    ],
    out: Annotated[Path, typer.Option(help="model folder: fold_<j>/seed_<k>/")],
    metrics: Annotated[Path, typer.Option(help="fold design and training summaries (JSON)")],
    tuned: Annotated[
        Path | None, typer.Option(help="the tune stage's best configuration (tuned file)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="the model's resolved configuration (configure stage)")
    ] = None,
) -> None:
    run_train_record(None, model, gaps, out, metrics, tuned, config)


if __name__ == "__main__":
    typer.run(main)

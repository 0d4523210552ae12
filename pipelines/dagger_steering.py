"""dagger_steering: DAgger rounds for one steering model (on-policy data with the hosted
expert's labels on the model's training tracks, aggregated, retrained each round)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage
from pernn.steering.dagger_stage import run_dagger


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of steering_models")],
    data: Annotated[Path, typer.Option(help="folder with train/val.parquet (split_steering)")],
    split: Annotated[Path, typer.Option(help="the split report (training-set tracks)")],
    out: Annotated[Path, typer.Option(help="model folder: seed_<k>/ final policy, rounds/")],
    rounds_data: Annotated[Path, typer.Option(help="folder of each round's visited ticks")],
    metrics: Annotated[Path, typer.Option(help="per-seed, per-round summary (JSON)")],
    config: Annotated[
        Path | None, typer.Option(help="the model's resolved configuration (configure stage)")
    ] = None,
) -> None:
    run_dagger(None, model, data, split, out, rounds_data, metrics, config)


if __name__ == "__main__":
    typer.run(main)

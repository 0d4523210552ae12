"""score_nee: every gap filler on the same points, per placement and seed; fill variants chosen
on the validation gaps."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.scoring_stages import run_score
from pernn.stage import stage


@stage
def main(
    results: Annotated[Path, typer.Option(help="folder of the evaluation stages' gap fills")],
    train_metrics: Annotated[Path, typer.Option(help="folder of the training summaries")],
    scores: Annotated[Path, typer.Option(help="long score table (CSV)")],
    metrics: Annotated[Path, typer.Option(help="summary and variant choices (JSON)")],
    record_results: Annotated[
        Path | None,
        typer.Option(help="folder of the whole-record models' gap fills (nee_record.models)"),
    ] = None,
) -> None:
    run_score(None, results, train_metrics, scores, metrics, record_results)


if __name__ == "__main__":
    typer.run(main)

"""tune_nee: one Optuna study per model on the validation split; its best configuration goes to
the tuned file that train_nee reads (docs/tuning.md). Budget 0 (quick profile): a no-op."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_params
from pernn.stage import stage
from pernn.tune.casestudy import load_case_study
from pernn.tune.study import tune


@stage
def main(
    model: Annotated[str, typer.Option(help="an entry of params nee_models")],
    out: Annotated[Path, typer.Option(help="the tuned file (YAML) train_nee reads")],
    metrics: Annotated[Path, typer.Option(help="study summary (JSON, a DVC metric)")],
) -> None:
    tune(load_case_study("nee", load_params()), model, out, metrics)


if __name__ == "__main__":
    typer.run(main)

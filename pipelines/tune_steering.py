"""tune_steering: one Optuna study per steering model on the validation tracks; its best
configuration goes to the tuned file that train_steering reads (docs/tuning.md). Budget 0
(quick profile): a no-op."""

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
    model: Annotated[str, typer.Option(help="an entry of params steering_models")],
    out: Annotated[Path, typer.Option(help="the tuned file (YAML) train_steering reads")],
    metrics: Annotated[Path, typer.Option(help="study summary (JSON, a DVC metric)")],
) -> None:
    tune(load_case_study("steering", load_params()), model, out, metrics)


if __name__ == "__main__":
    typer.run(main)

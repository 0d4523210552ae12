"""clean_torcs: drop the race-start transient, off-track, stuck/reversing and damaged ticks
(only from a table whose validation passed: VALIDATION is validate_torcs' outcome)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage
from pernn.steering.clean import require_validated
from pernn.steering.stages import run_clean

VALIDATION = Path("metrics/steering/data/validation.json")  # a dependency in dvc.yaml


@stage
def main(
    inp: Path,
    out: Path,
    report: Path,
    validation: Annotated[Path, typer.Option(help="validate_torcs' JSON outcome")] = VALIDATION,
) -> None:
    require_validated(inp, validation)
    run_clean(None, inp, out, report)


if __name__ == "__main__":
    typer.run(main)

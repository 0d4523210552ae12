"""report_partition: the daytime partitioning of every fetched site against its references
(reports/partitioning.md; src/pernn/flux/partition_report.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_params
from pernn.flux.partition_report import run_report
from pernn.stage import stage


@stage
def main(
    day_report: Annotated[
        list[Path], typer.Option(help="partition_day_flux's report of a site (one per site)")
    ],
    references: Annotated[Path, typer.Option(help="folder of references/flux/<site>/")],
    out: Annotated[Path, typer.Option(help="the Markdown report")],
) -> None:
    run_report(load_params(), day_report, references, out)


if __name__ == "__main__":
    typer.run(main)

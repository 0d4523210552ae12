"""fullday_nee: the night study's gaps filled at every half hour by MDS, by the daytime physics
alone (Lasslop et al. 2010, refitted without the gaps' NEE) and by full-day networks, scored on
equal points."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_params
from pernn.nee.fullday import run_fullday
from pernn.stage import stage


@stage
def main(
    clean: Annotated[Path, typer.Option(help="clean half-hourly table (clean_flux output)")],
    gaps: Annotated[Path, typer.Option(help="gap placements (gaps_nee output)")],
    scores: Annotated[Path, typer.Option(help="long score table (CSV)")],
    metrics: Annotated[Path, typer.Option(help="summary per length, period and filler (JSON)")],
    report: Annotated[Path, typer.Option(help="the full-day gap tables (Markdown)")],
    models: Annotated[
        Path | None, typer.Option(help="trained networks' folder (needed with nee_fullday.train)")
    ] = None,
) -> None:
    run_fullday(load_params(), clean, gaps, scores, metrics, report, models)


if __name__ == "__main__":
    typer.run(main)

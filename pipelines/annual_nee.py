"""annual_nee: annual NEE, GPP and Reco of the test years, gap-filled by MDS, the daytime
partitioning and the full-day networks, with their uncertainty (src/pernn/nee/annual.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_params
from pernn.nee.annual import run_annual
from pernn.stage import stage


@stage
def main(
    clean: Annotated[Path, typer.Option(help="clean half-hourly table (clean_flux output)")],
    out: Annotated[Path, typer.Option(help="long table: year, filler, seed, sums (CSV)")],
    metrics: Annotated[Path, typer.Option(help="sums per year and filler (JSON)")],
    report: Annotated[Path, typer.Option(help="the annual tables (Markdown)")],
    models: Annotated[
        Path | None, typer.Option(help="fullday_nee's networks (needed with nee_fullday.train)")
    ] = None,
) -> None:
    run_annual(load_params(), clean, models, out, metrics, report)


if __name__ == "__main__":
    typer.run(main)

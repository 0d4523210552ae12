"""partition_day_flux: clean half-hourly table -> GPP_DT, Reco_DT (REddyProc daytime method)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_section
from pernn.flux.daytime import DaytimeConfig, run_partition_daytime
from pernn.stage import stage


@stage
def main(
    inp: Annotated[Path, typer.Option("--in", help="clean table (clean_flux output)")],
    out: Annotated[Path, typer.Option(help="GPP_DT / Reco_DT per half hour (parquet)")],
    report: Annotated[Path, typer.Option(help="JSON report: per year windows, medians, sums")],
    windows: Annotated[Path, typer.Option(help="per-window parameters (CSV)")],
) -> None:
    cfg = load_section("partition_day_flux", DaytimeConfig)
    run_partition_daytime(inp, out, windows, report, cfg)


if __name__ == "__main__":
    typer.run(main)

"""partition_flux: clean half-hourly table -> Reco, GPP, E0, rb (REddyProc nighttime method)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_section
from pernn.flux.partition import run_partition
from pernn.flux.partition_config import PartitionConfig
from pernn.stage import stage


@stage
def main(
    inp: Annotated[Path, typer.Option("--in", help="clean table (clean_flux output)")],
    out: Annotated[Path, typer.Option(help="partitioned table (parquet)")],
    report: Annotated[Path, typer.Option(help="JSON report: per year E0, rb, Reco, windows")],
    windows: Annotated[Path, typer.Option(help="per-window table (CSV)")],
) -> None:
    cfg = load_section("partition_flux", PartitionConfig)
    run_partition(inp, out, report, windows, cfg)


if __name__ == "__main__":
    typer.run(main)

"""clean_flux: regular grid, QC / radiation / range / spike / u* filters; counts in a report."""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import CleanConfig, site_config
from pernn.stage import stage


@stage
def main(site: str, inp: Path, out: Path, report: Path) -> None:
    stages.clean(site_config(site), load_section("clean_flux", CleanConfig), inp, out, report)


if __name__ == "__main__":
    typer.run(main)

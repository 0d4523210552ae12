"""ingest_flux: raw tower file -> the canonical flux table (pernn.flux.readers, docs/flux.md)."""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import IngestConfig, site_config
from pernn.stage import stage


@stage
def main(site: str, raw: Path, out: Path) -> None:
    stages.ingest(site, site_config(site), load_section("ingest_flux", IngestConfig), raw, out)


if __name__ == "__main__":
    typer.run(main)

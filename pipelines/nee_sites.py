"""nee_sites: the NEE gap-filling study on every further site of params ``nee_sites`` (gaps in the
site's own split, its models over its seeds, the references, whole-record models, equal-points
scores), into the site's folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.nee.sites import run_sites
from pernn.stage import stage


@stage
def main(
    site: Annotated[str, typer.Argument(help="an entry of params nee_sites")],
    out: Annotated[Path, typer.Argument(help="the site's folder (models, fills, metrics)")],
    summary: Annotated[Path, typer.Argument(help="per site: settings and test-gap MAE (JSON)")],
) -> None:
    run_sites(None, site, out, summary)


if __name__ == "__main__":
    typer.run(main)

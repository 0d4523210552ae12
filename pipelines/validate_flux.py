"""validate_flux: Great Expectations on the ingested table; JSON metric + Markdown summary.

A failed critical expectation exits 1 with one line naming the file, column, rows and examples.
"""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import ValidateConfig, site_config
from pernn.stage import stage


@stage
def main(site: str, inp: Path, report_json: Path, report_md: Path) -> None:
    cfg = load_section("validate_flux", ValidateConfig)
    stages.validate(site, site_config(site), cfg, inp, report_json, report_md)


if __name__ == "__main__":
    typer.run(main)

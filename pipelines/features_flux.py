"""features_flux: calendar features (hour / day-of-year sin-cos, month, season) per interval."""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import FeaturesConfig
from pernn.stage import stage


@stage
def main(inp: Path, out: Path) -> None:
    stages.features(load_section("features_flux", FeaturesConfig), inp, out)


if __name__ == "__main__":
    typer.run(main)

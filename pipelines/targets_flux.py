"""targets_flux: NEE_{t+1}, dNEE/dt and dTa/dt per hour, only between consecutive intervals."""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import TargetsConfig
from pernn.stage import stage


@stage
def main(inp: Path, out: Path) -> None:
    stages.targets(load_section("targets_flux", TargetsConfig), inp, out)


if __name__ == "__main__":
    typer.run(main)

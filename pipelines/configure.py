"""configure_<case>: write each model's resolved configuration (entry, train keys, phases,
seeds, drivers) to ``params/resolved/<case>/<model>.yaml``. The model's stages depend on its
file, not on whole params sections: editing one model reruns that model only."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from pernn.config import get_section, load_params
from pernn.nee import config as nee_config
from pernn.stage import stage
from pernn.steering import config as steering_config
from pernn.train.runs import write_resolved

CASES: dict[str, Any] = {"nee": nee_config.resolved, "steering": steering_config.resolved}


@stage
def main(
    case: Annotated[str, typer.Argument(help="nee or steering")],
    out: Annotated[Path, typer.Argument(help="folder of <model>.yaml files")],
) -> None:
    params = load_params()
    resolve = CASES[case]
    models = get_section(params, f"train_{case}.models")
    write_resolved({m: resolve(params, m) for m in models}, out, f"configure_{case}")


if __name__ == "__main__":
    typer.run(main)

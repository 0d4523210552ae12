"""split_flux: chronological train/val/test, the model subset, scalers fitted on train rows.

Writes model_table.parquet (every row, with split and in_model_subset), {train,val,test}.parquet
(the model subset of each split) and scalers.json into OUT_DIR, and a JSON report.
"""

from pathlib import Path

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import SplitConfig, site_config
from pernn.stage import stage


@stage
def main(site: str, inp: Path, out_dir: Path, report: Path) -> None:
    cfg = load_section("split_flux", SplitConfig)
    stages.split(
        site_config(site),
        cfg,
        inp,
        out_dir / "model_table.parquet",
        out_dir,
        out_dir / "scalers.json",
        report,
    )


if __name__ == "__main__":
    typer.run(main)

"""validate_torcs: Great Expectations on the canonical driving table; critical failures stop."""

from __future__ import annotations

from pathlib import Path

import typer

from pernn.stage import stage
from pernn.steering.stages import run_validate


@stage
def main(inp: Path, report_json: Path, report_md: Path) -> None:
    run_validate(None, inp, report_json, report_md)


if __name__ == "__main__":
    typer.run(main)

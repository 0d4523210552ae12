"""collect_torcs: expert demonstrations in real TORCS, D1 (empty road) and D2 (traffic), every
track; SCR-style CSV logs plus a manifest, and the expert's record as metrics."""

import signal
import sys
from pathlib import Path

import typer

from pernn import io
from pernn.stage import stage
from pernn.torcs import collect
from pernn.torcs.config import load_collect_config, load_torcs_config


@stage
def main(out_dir: Path, report: Path) -> None:
    # SIGTERM -> SystemExit, so that simulators and temporary folders are cleaned up
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    manifest = collect.collect(load_collect_config(), load_torcs_config(), out_dir)
    io.write_json(collect.summary(manifest, manifest.attrs.get("wall_s")), report)


if __name__ == "__main__":
    typer.run(main)

"""Rows per second of each flux data stage on the real US-Tw3 file (95,088 half-hours).

    .venv/bin/python benchmarks/flux_stages.py [--repeat 3]

Runs the same file-level functions as the DVC stages (read input, compute, write output
atomically) in one process, in a temporary folder, and prints the best of ``--repeat`` runs per
stage. Process start-up and imports are not in the per-stage figures (``import
great_expectations`` alone is about 3 s, paid once by the validate_flux stage); the last line
times the stage scripts as DVC runs them, one process each. The raw file is taken from
data/raw/flux/US-Tw3/ or .cache/flux/US-Tw3/, and fetched into .cache/ when neither has it.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from tabulate import tabulate

from pernn.config import PROJECT_ROOT, load_section
from pernn.flux import stages
from pernn.flux.config import (
    CleanConfig,
    FeaturesConfig,
    IngestConfig,
    SplitConfig,
    TargetsConfig,
    ValidateConfig,
    site_config,
)
from pernn.flux.fetch import copy_if_needed, fetch_site

SITE = "US-Tw3"


def raw_file() -> Path:
    cfg = site_config(SITE)
    for folder in (PROJECT_ROOT / "data/raw/flux", PROJECT_ROOT / ".cache/flux"):
        if (folder / SITE / cfg.file).exists():
            return fetch_site(SITE, cfg, folder / SITE / cfg.file).path  # checks the sha256
    return fetch_site(SITE, cfg, PROJECT_ROOT / ".cache/flux" / SITE / cfg.file).path


def best_of(repeat: int, fn: Callable[[], object]) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def partition_step(p: stages.SitePaths) -> Callable[[], object] | None:
    """The partitioning stage, if its module is there (it is built separately)."""
    if importlib.util.find_spec("pernn.flux.partition") is None:
        return None
    from pernn.flux.partition import run_partition
    from pernn.flux.partition_config import PartitionConfig

    cfg = load_section("partition_flux", PartitionConfig)
    return lambda: run_partition(
        p.clean, p.partitioned, p.reports / "partition.json", p.reports / "windows.csv", cfg
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    site = site_config(SITE)
    with tempfile.TemporaryDirectory(prefix="pernn-bench-") as tmp:
        p = stages.SitePaths(SITE, site.file, Path(tmp))
        copy_if_needed(raw_file(), p.raw)
        import great_expectations  # noqa: F401  (import cost outside the timings)

        steps: list[tuple[str, Callable[[], object] | None]] = [
            (
                "ingest_flux",
                lambda: stages.ingest(
                    SITE, site, load_section("ingest_flux", IngestConfig), p.raw, p.ingested
                ),
            ),
            (
                "validate_flux",
                lambda: stages.validate(
                    SITE,
                    site,
                    load_section("validate_flux", ValidateConfig),
                    p.ingested,
                    p.validation_json,
                    p.validation_md,
                ),
            ),
            (
                "clean_flux",
                lambda: stages.clean(
                    site,
                    load_section("clean_flux", CleanConfig),
                    p.ingested,
                    p.clean,
                    p.clean_report,
                ),
            ),
            ("partition_flux", partition_step(p)),
            (
                "targets_flux",
                lambda: stages.targets(
                    load_section("targets_flux", TargetsConfig), p.partitioned, p.targets
                ),
            ),
            (
                "features_flux",
                lambda: stages.features(
                    load_section("features_flux", FeaturesConfig), p.targets, p.features
                ),
            ),
            (
                "split_flux",
                lambda: stages.split(
                    site,
                    load_section("split_flux", SplitConfig),
                    p.features,
                    p.model_table,
                    p.processed,
                    p.scalers,
                    p.split_report,
                ),
            ),
        ]
        rows = 95088
        table, total = [], 0.0
        for name, fn in steps:
            if fn is None:
                table.append([name, "-", "not built", "-"])
                continue
            sec = best_of(args.repeat, fn)
            total += sec
            table.append([name, rows, f"{sec:.3f}", f"{rows / sec:,.0f}"])
        table.append(["all (in process)", rows, f"{total:.2f}", f"{rows / total:,.0f}"])
        t0 = time.perf_counter()
        for script, argv in script_calls(p):
            subprocess.run(
                [sys.executable, str(PROJECT_ROOT / "pipelines" / script), *argv],
                cwd=PROJECT_ROOT,
                check=True,
                capture_output=True,
            )
        wall = time.perf_counter() - t0
        table.append(["all (stage scripts)", rows, f"{wall:.2f}", f"{rows / wall:,.0f}"])
    print(tabulate(table, headers=["stage", "rows", "seconds", "rows/s"], disable_numparse=True))


def script_calls(p: stages.SitePaths) -> list[tuple[str, list[str]]]:
    """The stage scripts with dvc.yaml's arguments (on the temporary folder)."""
    s = [
        str(x)
        for x in (
            p.raw,
            p.ingested,
            p.validation_json,
            p.validation_md,
            p.clean,
            p.clean_report,
            p.partitioned,
            p.targets,
            p.features,
        )
    ]
    raw, ing, vj, vm, cl, cr, part, tg, ft = s
    calls = [
        ("ingest_flux.py", [SITE, raw, ing]),
        ("validate_flux.py", [SITE, ing, vj, vm]),
        ("clean_flux.py", [SITE, ing, cl, cr]),
    ]
    if (PROJECT_ROOT / "pipelines/partition_flux.py").exists():
        calls.append(
            (
                "partition_flux.py",
                [
                    "--in",
                    cl,
                    "--out",
                    part,
                    "--report",
                    str(p.reports / "partition.json"),
                    "--windows",
                    str(p.reports / "windows.csv"),
                ],
            )
        )
    return [
        *calls,
        ("targets_flux.py", [part, tg]),
        ("features_flux.py", [tg, ft]),
        ("split_flux.py", [SITE, ft, str(p.processed), str(p.split_report)]),
    ]


if __name__ == "__main__":
    main()

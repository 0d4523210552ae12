"""``pernn flux ...``: each flux data stage by hand, with the paths dvc.yaml uses by default.

Every command calls the same function in :mod:`pernn.flux.stages` as its DVC stage script, so
``pernn flux clean US-Tw3`` does exactly what ``dvc repro clean_flux@US-Tw3`` does (without
DVC's bookkeeping). Settings come from params.yaml (``$PERNN_PARAMS`` to use another file).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import load_section
from pernn.flux import stages
from pernn.flux.config import (
    CleanConfig,
    FeaturesConfig,
    FetchConfig,
    IngestConfig,
    SplitConfig,
    TargetsConfig,
    ValidateConfig,
    site_config,
    site_ids,
)
from pernn.flux.partition import run_partition
from pernn.flux.partition_config import PartitionConfig
from pernn.stage import stage

app = typer.Typer(help="Flux-tower data stages (docs/flux.md).", no_args_is_help=True)

Site = Annotated[str, typer.Argument(help="site id, a key of flux_sites in params.yaml")]
Opt = Annotated[Path | None, typer.Option(help="override the default path")]
Root = Annotated[Path, typer.Option(help="folder holding data/ and reports/")]


def _paths(site: str, root: Path) -> stages.SitePaths:
    return stages.SitePaths(site, site_config(site).file, root)


@app.command("sites")
@stage
def sites() -> None:
    """List the sites in params.yaml."""
    for s in site_ids():
        typer.echo(s)


@app.command("fetch")
@stage
def fetch(site: Site, out: Opt = None, root: Root = Path()) -> None:
    """Download (or copy) the site's raw file and check its sha256."""
    p = _paths(site, root)
    res = stages.fetch(
        site, site_config(site), out or p.raw, load_section("fetch_flux", FetchConfig)
    )
    typer.echo(f"{res.status}: {res.path} (sha256 {res.sha256})")


@app.command("ingest")
@stage
def ingest(site: Site, raw: Opt = None, out: Opt = None, root: Root = Path()) -> None:
    """Read the raw file into the canonical table."""
    p = _paths(site, root)
    cfg = load_section("ingest_flux", IngestConfig)
    df = stages.ingest(site, site_config(site), cfg, raw or p.raw, out or p.ingested)
    typer.echo(f"{len(df)} rows -> {out or p.ingested}")


@app.command("validate")
@stage
def validate(site: Site, inp: Opt = None, root: Root = Path()) -> None:
    """Great Expectations on the ingested table; exits 1 on a critical failure."""
    p = _paths(site, root)
    cfg = load_section("validate_flux", ValidateConfig)
    rep = stages.validate(
        site, site_config(site), cfg, inp or p.ingested, p.validation_json, p.validation_md
    )
    typer.echo(f"passed ({rep['n_warnings']} warnings): {p.validation_md}")


@app.command("clean")
@stage
def clean(site: Site, root: Root = Path()) -> None:
    """Regular grid and the QC, radiation, range, spike and u* rules."""
    p = _paths(site, root)
    cfg = load_section("clean_flux", CleanConfig)
    stages.clean(site_config(site), cfg, p.ingested, p.clean, p.clean_report)
    typer.echo(f"{p.clean} ({p.clean_report})")


@app.command("partition")
@stage
def partition(site: Site, inp: Opt = None, root: Root = Path()) -> None:
    """Nighttime partitioning (REddyProc): E0, rb, Reco, GPP (docs/partitioning.md)."""
    p = _paths(site, root)
    report, windows = p.reports / "partition.json", p.processed / "partition_windows.csv"
    cfg = load_section("partition_flux", PartitionConfig)
    res = run_partition(inp or p.clean, p.partitioned, report, windows, cfg)
    for name, block in res.summary["blocks"].items():
        typer.echo(f"{name}: E0 {block['e0_k']:.2f} K ({block['e0_source']})")
    typer.echo(f"{p.partitioned} ({report})")


@app.command("targets")
@stage
def targets(site: Site, inp: Opt = None, root: Root = Path()) -> None:
    """Finite-difference targets from the partitioned table."""
    p = _paths(site, root)
    stages.targets(load_section("targets_flux", TargetsConfig), inp or p.partitioned, p.targets)
    typer.echo(str(p.targets))


@app.command("features")
@stage
def features(site: Site, root: Root = Path()) -> None:
    """Calendar features."""
    p = _paths(site, root)
    stages.features(load_section("features_flux", FeaturesConfig), p.targets, p.features)
    typer.echo(str(p.features))


@app.command("split")
@stage
def split(site: Site, root: Root = Path()) -> None:
    """Train / val / test split, model subset and scalers."""
    p = _paths(site, root)
    cfg = load_section("split_flux", SplitConfig)
    rep = stages.split(
        site_config(site), cfg, p.features, p.model_table, p.processed, p.scalers, p.split_report
    )
    counts = ", ".join(f"{k} {rep[k]['subset_rows']}" for k in ("train", "val", "test"))
    typer.echo(f"model subset rows: {counts}")

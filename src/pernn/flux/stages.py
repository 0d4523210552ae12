"""File-level entry points of the flux data stages: read inputs, call the pure functions, write
outputs (atomically, through :mod:`pernn.io`). The DVC scripts in ``pipelines/`` and the
``pernn flux`` command call these, so both do exactly the same thing.

Default paths per site (``SitePaths``) are the ones in dvc.yaml.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io, schema
from pernn.checks import write_outcome
from pernn.flux import clean as clean_mod
from pernn.flux import features as features_mod
from pernn.flux import split as split_mod
from pernn.flux import targets as targets_mod
from pernn.flux.config import (
    CleanConfig,
    FeaturesConfig,
    FetchConfig,
    IngestConfig,
    SiteConfig,
    SplitConfig,
    TargetsConfig,
    ValidateConfig,
)
from pernn.flux.fetch import FetchResult, fetch_site
from pernn.flux.readers import read_flux_file, site_meta_from_attrs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SitePaths:
    """Where each stage reads and writes for one site (relative to ``root``)."""

    site: str
    file: str
    root: Path = Path()

    @property
    def raw(self) -> Path:
        return self.root / "data/raw/flux" / self.site / self.file

    @property
    def interim(self) -> Path:
        return self.root / "data/interim/flux" / self.site

    @property
    def processed(self) -> Path:
        return self.root / "data/processed/flux" / self.site

    @property
    def reports(self) -> Path:
        return self.root / "reports/flux" / self.site

    @property
    def ingested(self) -> Path:
        return self.interim / "ingested.parquet"

    @property
    def validation_json(self) -> Path:
        return self.reports / "validation.json"

    @property
    def validation_md(self) -> Path:
        return self.reports / "validation.md"

    @property
    def clean(self) -> Path:
        return self.interim / "clean.parquet"

    @property
    def clean_report(self) -> Path:
        return self.reports / "clean.json"

    @property
    def partitioned(self) -> Path:
        return self.processed / "partitioned.parquet"  # written by partition_flux

    @property
    def targets(self) -> Path:
        return self.processed / "targets.parquet"

    @property
    def features(self) -> Path:
        return self.processed / "features.parquet"

    @property
    def model_table(self) -> Path:
        return self.processed / "model_table.parquet"

    @property
    def split_dir(self) -> Path:
        return self.processed

    @property
    def scalers(self) -> Path:
        return self.processed / "scalers.json"

    @property
    def split_report(self) -> Path:
        return self.reports / "split.json"


def _source(df: pd.DataFrame, path: Path) -> str:
    raw = df.attrs.get(schema.SOURCE_ATTR)
    return f"{raw} (via {path})" if raw and Path(raw) != path else str(path)


def fetch(
    site_id: str, site: SiteConfig, out: Path, cfg: FetchConfig | None = None
) -> FetchResult:
    return fetch_site(site_id, site, out, cfg)


def ingest(
    site_id: str, site: SiteConfig, cfg: IngestConfig, raw: Path, out: Path
) -> pd.DataFrame:
    df = read_flux_file(raw, site_id, site, cfg)
    io.write_parquet(df, out)
    return df


def validate(
    site_id: str,
    site: SiteConfig,
    cfg: ValidateConfig,
    inp: Path,
    report_json: Path,
    report_md: Path,
) -> dict[str, Any]:
    """Validate; always write the report; raise on a critical failure (after writing it)."""
    from pernn.flux import validate as validate_mod  # imports great_expectations (3 s)

    df = io.read_parquet(inp)
    source = _source(df, inp)
    report = validate_mod.validate_table(
        df, site_id, site.meta.utc_offset_hours, site.step_minutes, cfg, source
    )
    return write_outcome(report, validate_mod.report_markdown(report), report_json, report_md)


def clean(site: SiteConfig, cfg: CleanConfig, inp: Path, out: Path, report: Path) -> pd.DataFrame:
    df = io.read_parquet(inp)
    table, counts = clean_mod.clean_table(df, cfg, site.step_minutes, _source(df, inp))
    io.write_parquet(table, out)
    io.write_json(counts, report)
    return table


def targets(cfg: TargetsConfig, inp: Path, out: Path) -> pd.DataFrame:
    df = io.read_parquet(inp)
    table = targets_mod.add_targets(df, cfg)
    log.info(
        "%s: %d of %d rows have a valid target", inp, table[schema.TARGET_VALID].sum(), len(table)
    )
    io.write_parquet(table, out, stable_floats=True)
    return table


def features(cfg: FeaturesConfig, inp: Path, out: Path) -> pd.DataFrame:
    df = io.read_parquet(inp)
    meta = site_meta_from_attrs(df.attrs, inp)
    table = features_mod.add_time_features(df, meta.latitude, cfg)
    io.write_parquet(table, out, stable_floats=True)
    return table


def split(
    site: SiteConfig,
    cfg: SplitConfig,
    inp: Path,
    model_table: Path,
    out_dir: Path,
    scalers: Path,
    report: Path,
) -> dict[str, Any]:
    df = io.read_parquet(inp)
    table, parts, scaler_map, summary = split_mod.split_tables(df, site.split, cfg, str(inp))
    io.write_parquet(table, model_table, stable_floats=True)
    for name, part in parts.items():
        io.write_parquet(part, out_dir / f"{name}.parquet", stable_floats=True)
    io.write_json(scaler_map, scalers, float_digits=12)
    io.write_json(summary, report)
    log.info(
        "%s: subset rows train %d, val %d, test %d",
        inp,
        summary["train"]["subset_rows"],
        summary["val"]["subset_rows"],
        summary["test"]["subset_rows"],
    )
    return summary

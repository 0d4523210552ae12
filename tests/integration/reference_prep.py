"""The real US-Tw3 file prepared as the REddyProc references were (partitioning and MDS parity):
fetched into .cache/ and read and cleaned by the project's own code, NEE = FC with
FC_SSITC_TEST == 2 missing, Rg = SW_IN with negatives set to 0, no despiking, no range filter."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from pernn import schema
from pernn.config import PROJECT_ROOT
from pernn.flux import clean as clean_mod
from pernn.flux.config import CleanConfig, IngestConfig, site_config
from pernn.flux.fetch import fetch_site
from pernn.flux.readers import read_flux_file

SITE_ID = "US-Tw3"
CACHE = PROJECT_ROOT / ".cache" / "flux" / SITE_ID


def prepared_us_tw3() -> tuple[pd.DataFrame, Path]:
    """The cleaned table and the raw file it came from."""
    site = site_config(SITE_ID)
    raw = CACHE / site.file
    fetch_site(SITE_ID, site, raw)
    table = read_flux_file(raw, SITE_ID, site, IngestConfig())
    reference = CleanConfig(
        qc_drop={schema.NEE_QC: (2,)},
        negative_rg_to_zero=True,
        range_filter=False,
    )
    clean, _ = clean_mod.clean_table(table, reference, site.step_minutes, raw)
    return clean, raw

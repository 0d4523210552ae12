"""Benchmark: nighttime partitioning of US-Tw3 (95k half hours, 6 years). Target: < 10 s.

Fetches the real file into .cache/ (the project's fetch code), reads and cleans it as the parity
reference was prepared, then times ``partition_nee`` (best of 3) and prints rows/s and seconds.
Run: ``.venv/bin/python benchmarks/partition_flux.py``.
"""

from __future__ import annotations

import time

from pernn import schema
from pernn.config import PROJECT_ROOT, load_section
from pernn.flux.clean import clean_table
from pernn.flux.config import CleanConfig, IngestConfig, site_config
from pernn.flux.fetch import fetch_site
from pernn.flux.partition import partition_nee
from pernn.flux.partition_config import PartitionConfig
from pernn.flux.readers import read_flux_file, site_meta_from_attrs

SITE_ID = "US-Tw3"
REPEATS = 3


def main() -> None:
    site_cfg = site_config(SITE_ID)
    raw = PROJECT_ROOT / ".cache" / "flux" / SITE_ID / site_cfg.file
    fetch_site(SITE_ID, site_cfg, raw)
    table = read_flux_file(raw, SITE_ID, site_cfg, IngestConfig())
    reference = CleanConfig(
        qc_drop={schema.NEE_QC: (2,)}, negative_rg_to_zero=True, range_filter=False
    )
    clean, _ = clean_table(table, reference, site_cfg.step_minutes, raw)
    site = site_meta_from_attrs(clean.attrs, raw)
    cfg = load_section("partition_flux", PartitionConfig)
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        result = partition_nee(clean, site, cfg, raw)
        times.append(time.perf_counter() - t0)
    best = min(times)
    n_windows = result.windows["kind"].value_counts().to_dict()
    n_blocks = len(result.summary["blocks"])
    print(f"partition_flux {SITE_ID}: {len(clean):,} rows, {n_blocks} blocks (years)")
    print(f"  windows: {n_windows.get('e0', 0)} E0, {n_windows.get('rb', 0)} rb")
    print(f"  best of {REPEATS}: {best:.3f} s  ({len(clean) / best:,.0f} rows/s); target < 10 s")
    print(f"  all runs: {', '.join(f'{t:.3f}' for t in times)} s")


if __name__ == "__main__":
    main()

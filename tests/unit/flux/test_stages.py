"""The file-level stage functions, the stage scripts' error behaviour and the CLI."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from flux_helpers import US_META, US_SLICE, site, with_partition_stub
from typer.testing import CliRunner

from pernn import io, schema
from pernn.config import PROJECT_ROOT
from pernn.errors import DataError
from pernn.flux import stages
from pernn.flux.config import (
    CleanConfig,
    FeaturesConfig,
    IngestConfig,
    SplitConfig,
    TargetsConfig,
    ValidateConfig,
)
from pernn.flux.readers import read_flux_file, read_site_meta


def test_stage_functions_chain_on_the_real_slice(tmp_path):
    cfg = site()
    p = stages.SitePaths("US-Tw3", US_SLICE.name, tmp_path)
    p.raw.parent.mkdir(parents=True)
    shutil.copy(US_SLICE, p.raw)
    stages.ingest("US-Tw3", cfg, IngestConfig(), p.raw, p.ingested)
    rep = stages.validate(
        "US-Tw3", cfg, ValidateConfig(), p.ingested, p.validation_json, p.validation_md
    )
    assert rep["success"] and json.loads(p.validation_json.read_text())["n_warnings"] == 1
    assert "# Validation of US-Tw3: PASSED" in p.validation_md.read_text()
    stages.clean(cfg, CleanConfig(), p.ingested, p.clean, p.clean_report)
    assert json.loads(p.clean_report.read_text())["range"][schema.VPD] == 5
    io.write_parquet(with_partition_stub(io.read_parquet(p.clean)), p.partitioned)
    stages.targets(TargetsConfig(), p.partitioned, p.targets)
    stages.features(FeaturesConfig(), p.targets, p.features)
    summary = stages.split(
        cfg, SplitConfig(), p.features, p.model_table, p.processed, p.scalers, p.split_report
    )
    model = io.read_parquet(p.model_table)
    assert len(model) == 672 and set(model[schema.SPLIT]) == {"test"}  # Feb-Mar 2017
    test = io.read_parquet(p.processed / "test.parquet")
    assert len(test) == summary["test"]["subset_rows"] == model[schema.IN_MODEL_SUBSET].sum() > 0
    assert len(io.read_parquet(p.processed / "train.parquet")) == 0
    scalers = json.loads(p.scalers.read_text())  # no train rows in this slice: all null
    assert scalers[schema.TA] == {"mean": None, "std": None}
    assert {v["mean"] for v in scalers.values()} == {None}
    assert read_site_meta(p.model_table).latitude == US_META["latitude"]
    assert test[schema.TIMESTAMP_START].dt.tz == model[schema.TIMESTAMP_START].dt.tz


def test_failed_validation_writes_the_report_then_raises(tmp_path):
    df = read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())
    df = pd.concat([df, df.iloc[[3]]], ignore_index=True)  # a duplicated interval at the end
    io.write_parquet(df, tmp_path / "in.parquet")
    with pytest.raises(DataError) as err:
        stages.validate(
            "US-Tw3",
            site(),
            ValidateConfig(),
            tmp_path / "in.parquet",
            tmp_path / "v.json",
            tmp_path / "v.md",
        )
    msg = str(err.value)
    assert msg.startswith(f"{US_SLICE} (via {tmp_path / 'in.parquet'}): column timestamp_start:")
    assert "time.unique failed" in msg and "e.g. 2017-02-20 01:30" in msg
    assert json.loads((tmp_path / "v.json").read_text())["success"] is False
    assert "FAILED" in (tmp_path / "v.md").read_text()


def write_params(tmp_path, **sites):
    params = yaml.safe_load((PROJECT_ROOT / "params.yaml").read_text())
    params["flux_sites"] = sites
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))


def us_site_entry(**extra):
    entry = {
        "format": "ameriflux_base",
        "file": US_SLICE.name,
        "source": {"path": str(US_SLICE)},
        "meta": US_META,
        "split": {"by": "dates", "val_start": "2016-01-01", "test_start": "2017-01-01"},
    }
    return {**entry, **extra}


def run_script(tmp_path, name, *args):
    script = PROJECT_ROOT / "pipelines" / name
    return subprocess.run(
        [sys.executable, str(script), *map(str, args)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )


def test_stage_script_bad_input_is_one_line_and_no_output(tmp_path):
    write_params(tmp_path, **{"US-Tw3": us_site_entry(format="europe_fluxdata")})
    out = tmp_path / "data" / "ingested.parquet"
    proc = run_script(tmp_path, "ingest_flux.py", "US-Tw3", US_SLICE, out)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert errors == [
        f"error: {US_SLICE}: not in the europe_fluxdata format: it has "
        "TIMESTAMP_START (an AmeriFlux BASE file?); expected format: "
        "ameriflux_base for files with TIMESTAMP_START and TIMESTAMP_END"
    ]
    assert not out.exists()


def test_stage_script_config_error_names_the_key(tmp_path):
    write_params(tmp_path, **{"US-Tw3": us_site_entry(colums={})})
    proc = run_script(tmp_path, "ingest_flux.py", "US-Tw3", US_SLICE, tmp_path / "x.parquet")
    assert proc.returncode == 1
    assert "flux_sites.US-Tw3: unknown key(s) ['colums']" in proc.stderr


def test_cli_fetch_and_ingest_use_the_default_paths(tmp_path, monkeypatch):
    from pernn.cli import app

    write_params(tmp_path, **{"US-Tw3": us_site_entry()})
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PERNN_PARAMS", str(tmp_path / "params.yaml"))
    runner = CliRunner()
    res = runner.invoke(app, ["flux", "fetch", "US-Tw3"])
    assert res.exit_code == 0, res.output
    assert "copied: data/raw/flux/US-Tw3/" in res.output
    res = runner.invoke(app, ["flux", "ingest", "US-Tw3"])
    assert res.exit_code == 0, res.output
    assert Path("data/interim/flux/US-Tw3/ingested.parquet").exists()
    res = runner.invoke(app, ["flux", "sites"])
    assert res.output.split() == ["US-Tw3"]

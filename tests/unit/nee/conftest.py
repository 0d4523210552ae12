import copy
import sys
from pathlib import Path

import pytest

from pernn import schema
from pernn.config import load_params
from pernn.nee import synthetic


@pytest.fixture(scope="module")
def clean():
    """The real US-Tw3 fortnight (tests/fixtures), read and cleaned as clean_flux does: the
    full-day studies' table."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flux"))
    from flux_helpers import US_SLICE, site

    from pernn.flux import clean as cl
    from pernn.flux.config import CleanConfig, IngestConfig
    from pernn.flux.readers import read_flux_file

    raw = read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())
    table, _ = cl.clean_table(raw, CleanConfig(), 30, US_SLICE)
    return table


def small_fullday_params(clean, store: Path, models: list[str], seeds: list[int]) -> dict:
    """The real params.yaml for stage fullday_nee on the fortnight ``clean``: the split moved
    inside it (train 7 days, validation 3, test the rest), ``models`` for ``seeds`` with tiny
    trunks and forests, two epochs, one-day simulated gaps, MLflow in ``store``."""
    import pandas as pd

    params = copy.deepcopy(load_params())
    params["tracking"] = {"uri": f"sqlite:///{store / 'mlflow.db'}", "enabled": True}
    first = clean[schema.TIMESTAMP_START].iloc[0].normalize()
    params["flux_sites"]["US-Tw3"]["split"].update(
        train_start=None,
        val_start=str((first + pd.Timedelta(days=7)).date()),
        test_start=str((first + pd.Timedelta(days=10)).date()),
        test_end=None,
    )
    section = params["nee_fullday"]
    section["train"].update(models=list(models), seeds=list(seeds), max_epochs=2)
    for entry in section["nets"].values():
        entry["net"]["encoder"]["hidden"] = [8]
    for entry in section["trees"].values():
        entry["params"] = {"n_estimators": 20}
    # the gap-conditioned networks' simulated gaps: one-day gaps fit in the short splits
    params["nee_gaps"].update(lengths_days={"1d": 1}, counts={"1d": 2})
    section["gap_training"] = {"replicates": 1, "seed": 3}
    return params


@pytest.fixture(scope="session")
def processed_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("processed")
    synthetic.write_processed(root, site="SYN", days=200, seed=3)
    return root


def make_small_params(processed_root):
    """The real params.yaml, made tiny: synthetic site, few epochs, one seed, small forests."""
    params = copy.deepcopy(load_params())
    params["nee_data"] = {
        "site": "SYN",
        "processed_dir": str(processed_root),
        "features": list(synthetic.FEATURES),
        # stands in for meteorology only: the synthetic table has no EC fluxes to leave out
        "feature_sets": {"met": [schema.TA, schema.VPD, schema.HOUR_SIN, schema.HOUR_COS]},
    }
    t = params["train_nee"]
    t["models"] = [
        *("pernn", "pernn_noskip", "penn", "penn_noskip", "pinn", "fcnn", "rf", "xgb"),
        *("rf_drivers", "pernn_met", "rf_drivers_met"),
    ]
    t["seeds"] = [0]
    t["log_model"] = False
    for phases in t["schedules"].values():
        for ph in phases:
            ph["epochs"] = 3
    for name in ("rf", "xgb"):
        params["nee_models"][name]["params"]["n_estimators"] = 20
    params["nee_gaps"] = {
        "lengths_days": {"1d": 1, "1w": 7},
        "counts": {"1d": 4, "1w": 2},
        "replicates": 2,
        "splits": ["val", "test"],
        "seed": 1,
        "min_observed_fraction": 0.3,
    }
    params["tracking"] = {"uri": "sqlite:///unused.db", "enabled": False}
    return params


@pytest.fixture
def small_params(processed_root):
    return make_small_params(processed_root)

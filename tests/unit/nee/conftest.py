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

"""Full-day gap-filling (pernn.nee.fullday) on the real US-Tw3 fortnight: MDS and the daytime
physics alone fill every half hour of a gap without its NEE, scored on the same points."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
from pernn.errors import ConfigError, DataError
from pernn.flux.daytime import DaytimeConfig
from pernn.nee import fullday as fd
from tests.unit.nee.conftest import small_fullday_params


def _gaps(table: pd.DataFrame, days=(5, 8), length_days=1.0) -> pd.DataFrame:
    ts = table[schema.TIMESTAMP_START]
    first = ts.iloc[0].normalize()
    rows = []
    for rep, d in enumerate(days):
        start = first + pd.Timedelta(days=d)
        end = start + pd.Timedelta(days=length_days)  # gaps_nee: the first row after the gap
        rows.append(
            {
                "gap_id": f"test-r{rep}-1d-00",
                "split": "test",
                "replicate": rep,
                "label": "1d",
                "length_days": length_days,
                "start": start,
                "end": end,
                "n_scored": 0,
            }
        )
    return pd.DataFrame(rows)


def test_gap_rows_are_those_of_the_night_study(clean):
    """A gap is [start, end) as gaps_nee writes it: 48 half hours a day, the rows the night
    study (pernn.nee.gaps.index_gaps) fills."""
    from pernn.nee import gaps as night

    gaps = _gaps(clean)
    table = clean.assign(**{schema.IS_NIGHT: False})
    ours = fd.index_gaps(clean, gaps, ["test"])
    theirs = night.index_gaps(table, gaps)
    assert [(g.a, g.b) for g in ours] == [(g.a, g.b) for g in theirs]
    assert all(g.b - g.a == 48 for g in ours)


def test_fills_see_no_nee_inside_their_gap_and_every_filler_is_scored_on_the_same_points(clean):
    gaps = _gaps(clean)
    scores = fd.evaluate_fullday(clean, gaps, fd.FullDayConfig(), DaytimeConfig())
    assert set(scores["filler"]) == {"mds", "lasslop"}
    assert set(scores["period"]) == {"day", "night", "all", "hybrid"}
    for _, grp in scores.groupby(["replicate", "period"]):
        assert grp["n_scored"].nunique() == 1  # the same points for both fillers
        assert (grp["n_scored"] > 0).all()
        assert grp["coverage"].between(0, 1).all()
    day = scores[scores["period"] == "day"]
    night = scores[scores["period"] == "night"]
    both = scores[scores["period"] == "all"]
    assert (
        both["n_scored"].to_numpy() == day["n_scored"].to_numpy() + night["n_scored"].to_numpy()
    ).all()
    # hybrid (nee_fullday.night_filler: mds): the points of 'all'; MDS's row is its 'all' row
    hybrid = scores[scores["period"] == "hybrid"]
    assert (hybrid["n_scored"].to_numpy() == both["n_scored"].to_numpy()).all()
    pd.testing.assert_frame_equal(
        hybrid[hybrid["filler"] == "mds"].drop(columns="period").reset_index(drop=True),
        both[both["filler"] == "mds"].drop(columns="period").reset_index(drop=True),
    )
    assert np.isfinite(scores["mae"]).all()
    # a fill never sees the NEE it fills: a different NEE inside the gaps changes no fill
    indexed = fd.index_gaps(clean, gaps, ["test"])
    drivers = fd.prepared_drivers(clean)
    poisoned = clean.copy()
    for g in indexed:
        poisoned.iloc[g.a : g.b, poisoned.columns.get_loc(schema.NEE)] += 50.0
    poisoned_drivers = fd.prepared_drivers(poisoned)
    for fill in (
        lambda t, d: fd.fill_mds(t, indexed, fd.MDSConfig()),
        lambda t, d: fd.fill_lasslop(t, d, indexed, DaytimeConfig()),
    ):
        a, b = fill(clean, drivers), fill(poisoned, poisoned_drivers)
        inside = np.isfinite(a)
        assert inside.sum() > 0
        np.testing.assert_array_equal(a, b)
    # nor do the gap-conditioned networks' inputs (the refit's parameters and distances)
    ctx = fd.lasslop_context(clean, drivers, indexed, DaytimeConfig())
    ctx_p = fd.lasslop_context(poisoned, poisoned_drivers, indexed, DaytimeConfig())
    for name in ctx.params:
        np.testing.assert_array_equal(ctx.params[name], ctx_p.params[name])
    np.testing.assert_array_equal(ctx.distance_days, ctx_p.distance_days)
    rows = np.concatenate([np.arange(g.a, g.b) for g in indexed])
    assert np.isfinite(ctx.params["alpha"][rows]).all()
    assert np.isfinite(ctx.distance_days[rows]).all()  # (a 4-day window around a 1-day gap
    # still has three days of data: it may be good and centred inside the gap)
    # and the scores do see it: the observed values moved, the errors grew
    worse = fd.evaluate_fullday(poisoned, gaps, fd.FullDayConfig(), DaytimeConfig())
    assert (worse["mae"].to_numpy() > scores["mae"].to_numpy() + 40).all()


def test_equal_points_drop_a_point_for_every_filler_and_coverage_shows_it():
    observed = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    day = np.array([True, True, True, False, False, False])
    fills = {
        "a": np.array([1.5, 2.5, 0.0, 4.5, 5.5, 6.5]),
        "b": np.array([np.nan, 2.0, 0.0, 4.0, 5.0, 9.0]),
    }
    gap = fd.Gap("g", "test", 0, "1d", 0, 6)
    rows = {(r["filler"], r["period"]): r for r in fd.score_placement(observed, day, fills, [gap])}
    assert rows[("a", "day")]["n_scored"] == rows[("b", "day")]["n_scored"] == 1  # row 1 only
    assert rows[("a", "day")]["mae"] == pytest.approx(0.5)
    assert rows[("b", "day")]["mae"] == pytest.approx(0.0)
    assert rows[("a", "day")]["coverage"] == 1.0 and rows[("b", "day")]["coverage"] == 0.5
    assert rows[("b", "night")]["mae"] == pytest.approx(1.0)  # (0 + 0 + 3) / 3
    assert rows[("a", "all")]["n_scored"] == 4 and rows[("a", "all")]["n_measured"] == 5


def test_hybrid_takes_each_filler_by_day_and_the_night_filler_at_night():
    observed = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    day = np.array([True, True, True, False, False, False])
    fills = {
        "a": np.array([1.5, 2.5, 0.0, 4.5, 5.5, 6.5]),
        "b": np.array([np.nan, 2.0, 0.0, 4.0, 5.0, 9.0]),
    }
    gap = fd.Gap("g", "test", 0, "1d", 0, 6)
    rows = {
        (r["filler"], r["period"]): r
        for r in fd.score_placement(observed, day, fills, [gap], night_filler="a")
    }
    # the common points: rows 1, 3, 4, 5; b by day (row 1: error 0), a at night (0.5 each)
    assert rows[("b", "hybrid")]["n_scored"] == 4
    assert rows[("b", "hybrid")]["mae"] == pytest.approx((0 + 0.5 + 0.5 + 0.5) / 4)
    assert rows[("b", "hybrid")]["coverage"] == pytest.approx(4 / 5)  # row 0 b gives nothing
    for key in ("mae", "rmse", "bias", "r2", "n_scored"):
        assert rows[("a", "hybrid")][key] == rows[("a", "all")][key]
    without = fd.score_placement(observed, day, fills, [gap])
    assert {r["period"] for r in without} == {"day", "night", "all"}
    with pytest.raises(ConfigError, match="night filler 'c'"):
        fd.score_placement(observed, day, fills, [gap], night_filler="c")
    with pytest.raises(ConfigError, match="night_filler is 'knn'"):
        fd.FullDayConfig(night_filler="knn")


def test_bad_gaps_and_config_are_refused_with_what_was_expected(clean):
    gaps = _gaps(clean)
    with pytest.raises(DataError, match="missing columns"):
        fd.index_gaps(clean, gaps.drop(columns=["label"]), ["test"])
    with pytest.raises(DataError, match="no gaps of splits"):
        fd.index_gaps(clean, gaps, ["val"])
    off_grid = gaps.assign(start=gaps["start"] + pd.Timedelta(minutes=10))
    with pytest.raises(DataError, match="test-r0-1d-00 starts at"):
        fd.index_gaps(clean, off_grid, ["test"])
    with pytest.raises(ConfigError, match="nee_fullday.fillers"):
        fd.FullDayConfig(fillers=("mds", "xgb"))


def test_the_stage_writes_scores_summary_and_report(clean, tmp_path):
    """Without networks (nee_fullday.train null) the stage needs no models folder; with them
    configured it refuses to run without one."""
    import copy

    from pernn.config import load_params

    inp = io.write_parquet(clean, tmp_path / "clean.parquet")
    gaps = io.write_parquet(_gaps(clean, days=(4,)), tmp_path / "gaps.parquet")
    out = [tmp_path / "scores.csv", tmp_path / "fullday.json", tmp_path / "fullday.md"]
    with pytest.raises(ConfigError, match="needs --models"):
        fd.run_fullday(load_params(), inp, gaps, *out)
    assert not any(p.exists() for p in out)
    params = copy.deepcopy(load_params())
    params["nee_fullday"]["train"] = None
    fd.run_fullday(params, inp, gaps, *out)
    scores = pd.read_csv(out[0])
    assert len(scores) == 2 * 4  # fillers x periods (day, night, all, hybrid), one placement
    summary = io.read_json(out[1])
    assert summary["site"] == "US-Tw3" and len(summary["summary"]) == 8
    text = out[2].read_text()
    assert "| mds |" in text and "| lasslop |" in text and "## test gaps, night" in text
    assert "## test gaps, all half hours: each filler by day, mds at night" in text


def test_full_day_networks_train_on_the_split_and_fill_the_test_gaps(clean, tmp_path):
    """The stage with networks on the fortnight (split moved inside it: train, validation and
    test days): PERNN with the lasslop block and an FCNN, Phase I on the windowed parameters,
    MLflow runs per seed, saved models that load, scores on the same points as MDS."""

    import mlflow
    import yaml

    from pernn.nn.checkpoint import load_model

    models = ["pernn_day", "pinn_day", "fcnn_day", "xgb_day", "pernn_gap", "xgb_gap"]
    params = small_fullday_params(clean, tmp_path, models, seeds=[0])
    inp = io.write_parquet(clean, tmp_path / "clean.parquet")
    gaps = io.write_parquet(_gaps(clean, days=(11,)), tmp_path / "gaps.parquet")
    out = [tmp_path / "scores.csv", tmp_path / "fullday.json", tmp_path / "fullday.md"]
    result = fd.run_fullday(params, inp, gaps, *out, models_root=tmp_path / "models")
    scores = pd.read_csv(out[0])
    assert set(scores["filler"]) == {"mds", "lasslop", *models}
    for _, grp in scores.groupby("period"):
        assert grp["n_scored"].nunique() == 1
    assert set(result["networks"]) == set(models)
    # the tree rivals: same rows (the gap one on the simulated gaps), saved, in the report
    from pernn.baselines.trees import TreeRegressor
    from pernn.nee.fullday_gap import GAP_INPUTS, PRIORS

    tree = TreeRegressor.load(tmp_path / "models" / "xgb_gap" / "seed_0" / "model.joblib")
    assert tree.model.n_features_in_ == len(GAP_INPUTS)
    nets = result["networks"]
    assert nets["xgb_gap"]["0"]["n_rows"] == nets["pernn_gap"]["0"]["n_rows"]
    assert nets["xgb_day"]["0"]["n_rows"] == nets["pernn_day"]["0"]["n_rows"]
    assert "| xgb_gap | gap | – (trees) |" in out[2].read_text()
    model, info = load_model(tmp_path / "models" / "pernn_day" / "seed_0" / "model.pt")
    assert info["meta"]["study"] == "fullday" and model.physics is not None
    assert type(model.physics).__name__ == "LasslopNEE"
    # a static network scales the training site's median parameters, saved with it
    from pernn.nee.fullday_model import SITE_PRIORS

    assert model.heads["light"].priors == tuple(SITE_PRIORS.values())
    assert set(info["meta"]["priors"]) == set(SITE_PRIORS.values())
    assert all(v > 0 for v in info["meta"]["priors"].values())
    _, fcnn_info = load_model(tmp_path / "models" / "fcnn_day" / "seed_0" / "model.pt")
    assert fcnn_info["meta"]["priors"] == {}  # no head: no priors
    pinn, _ = load_model(tmp_path / "models" / "pinn_day" / "seed_0" / "model.pt")
    assert pinn.physics_mode == "loss_only" and pinn.direct is not None  # physics in the loss
    # the gap-conditioned PERNN: drivers + the refit outside the gap, relative heads
    gap_model, _ = load_model(tmp_path / "models" / "pernn_gap" / "seed_0" / "model.pt")
    assert gap_model.normalizers["x"].mean.numel() == len(GAP_INPUTS)
    assert gap_model.heads["light"].priors == PRIORS  # every parameter relative to its prior
    gap_rows = result["networks"]["pernn_gap"]["0"]["n_rows"]
    assert 0 < gap_rows["train"] <= 2 * 48 and 0 < gap_rows["val"] <= 2 * 48
    client = mlflow.MlflowClient(tracking_uri=params["tracking"]["uri"])
    exp = client.get_experiment_by_name("nee")
    runs = client.search_runs([exp.experiment_id], "tags.study = 'fullday'")
    assert {r.data.tags.get("model") for r in runs} >= {"pernn_day", "fcnn_day"}
    assert "| pernn_day |" in out[2].read_text()
    assert yaml.safe_load(yaml.safe_dump(result["config"]))  # plain data


def test_the_physics_priors_interpolate_the_neighbouring_windows_as_the_fill_does():
    """interpolated_window: between two fitted windows' mean records the parameters move
    linearly (the weights the partitioning gives their predictions); before the first and after
    the last window that window alone; distance to the nearer window in days."""
    from pernn.nee.fullday_model import LABELS, interpolated_window

    ts = pd.date_range("2016-01-01", periods=10 * 48, freq="30min")
    table = pd.DataFrame({schema.TIMESTAMP_START: ts})
    base = {"block": "2016", "fit_set": "vpd", "converged": True, "status": "ok"}
    windows = pd.DataFrame(
        [
            {**base, "row_mean": 96.0, **dict.fromkeys(LABELS.values(), 1.0)},
            {**base, "row_mean": 288.0, **dict.fromkeys(LABELS.values(), 3.0)},
            {**base, "row_mean": 400.0, "converged": False} | dict.fromkeys(LABELS.values(), 99.0),
        ]
    )
    params, days = interpolated_window(table, windows)
    assert params["alpha"][0] == 1.0 and params["alpha"][96] == 1.0
    assert params["alpha"][192] == pytest.approx(2.0)  # halfway
    assert params["e0"][479] == 3.0  # after the last fitted window (the unconverged ignored)
    assert days[192] == pytest.approx(2.0) and days[96] == 0.0


def _static_data(labels_train: dict, labels_val: dict, n: int = 6):
    """FullDayData of ``n`` training and ``n`` validation rows with the given Phase I labels."""
    import torch

    from pernn.nee import fullday_model as fm

    def col(train_v, val_v):
        v = np.r_[np.full(n, train_v, dtype=np.float32), np.full(n, val_v, dtype=np.float32)]
        return torch.as_tensor(v).reshape(-1, 1)

    g = torch.Generator().manual_seed(0)
    tensors = {
        "x": torch.rand(2 * n, len(fm.INPUTS), generator=g),
        "rg": col(500.0, 500.0),
        "vpd": col(15.0, 15.0),
        "ta_k": col(293.15, 293.15),
        fm.OUTPUT: col(-5.0, -5.0),
        **{k: col(labels_train[k], labels_val[k]) for k in fm.LABELS},
    }
    split = np.array(["train"] * n + ["val"] * n, dtype=object)
    return fm.FullDayData(tensors, split)


def test_a_static_network_starts_at_the_training_sites_median_parameters():
    """site_priors: the median of the training rows' labels only (the validation year is not
    read); a static PERNN's relative heads start exactly there (softplus in physical units died
    in training, docs/nee.md), and a non-positive median is refused naming the label."""
    import torch

    from pernn.config import from_dict, get_section, load_params
    from pernn.nee import fullday_model as fm
    from pernn.nn.registry import build_model

    train = {"alpha": 0.04, "beta0": 25.0, "k": 0.03, "rb": 2.5, "e0": 140.0}
    val = {"alpha": 9.0, "beta0": 900.0, "k": 9.0, "rb": 90.0, "e0": 900.0}
    data = _static_data(train, val)
    data.tensors["k"][0] = float("nan")  # an unlabelled row does not count
    # rows without measured NEE count: 4 of the 6 training rows, with another alpha
    data.tensors[fm.OUTPUT][:4] = float("nan")
    data.tensors["alpha"][:4] = 0.06
    train = {**train, "alpha": 0.06}
    priors = fm.site_priors(data)
    assert priors == pytest.approx({fm.SITE_PRIORS[k]: v for k, v in train.items()}, rel=1e-6)
    params = load_params()
    full = from_dict(fd.FullDayConfig, dict(get_section(params, "nee_fullday")), where="x")
    entry = full.nets["pernn_day"]
    assert entry.net.heads["light"].transform == "relative"
    problem = fm.problem_spec(data.rows("train"), data.context)
    model = build_model(entry.net, problem, params["physics"]).eval()
    with torch.no_grad():
        out = model(fm.with_priors(data.rows("val"), priors))
    for name, key in fm.SITE_PRIORS.items():
        assert torch.allclose(out[name], torch.full_like(out[name], priors[key]))
    with pytest.raises(KeyError):  # the head reads its priors from the batch
        model(data.rows("val"))
    bad = _static_data({**train, "k": 0.0}, val)
    with pytest.raises(DataError, match="k_hpa"):
        fm.site_priors(bad)


def test_saved_static_networks_load_with_their_priors_and_old_ones_without(tmp_path):
    """load_networks: a relative static network's saved priors come back and predict as in
    training; a network saved before the priors (softplus heads, no meta priors) and one
    without heads (FCNN) load without; bad saved priors are an error naming the file."""
    import dataclasses

    import torch

    from pernn.config import from_dict, get_section, load_params
    from pernn.nee import fullday_model as fm
    from pernn.nee.annual import filler_outputs, load_networks
    from pernn.nn.checkpoint import save_model
    from pernn.nn.registry import build_model

    train = {"alpha": 0.04, "beta0": 25.0, "k": 0.03, "rb": 2.5, "e0": 140.0}
    data = _static_data(train, train)
    params = load_params()
    full = from_dict(fd.FullDayConfig, dict(get_section(params, "nee_fullday")), where="x")
    old_head = dataclasses.replace(
        full.nets["pernn_day"].net.heads["light"], transform="softplus", priors={}
    )
    nets = {
        "pernn_day": (full.nets["pernn_day"].net, fm.site_priors(data), data.context),
        "fcnn_day": (full.nets["fcnn_day"].net, {}, data.context),
        "penn_day": (
            dataclasses.replace(full.nets["penn_day"].net, heads={"light": old_head}),
            {},
            fm.CONTEXT,
        ),
    }
    assert fm.reads_site_priors(nets["pernn_day"][0]) and not fm.reads_site_priors(
        nets["fcnn_day"][0]
    )
    expected = {}
    for name, (net, priors, context) in nets.items():
        problem = fm.problem_spec(data.rows("train"), context)
        torch.manual_seed(0)
        model = build_model(net, problem, params["physics"]).eval()
        with torch.no_grad():
            expected[name] = model(fm.with_priors(data.tensors, priors))["nee"].numpy().ravel()
        meta = {"name": name, "seed": 0, "study": "fullday"}
        if name != "penn_day":  # saved before the priors: no key at all
            meta["priors"] = priors
        save_model(
            model,
            tmp_path / name / "seed_0" / "model.pt",
            net,
            problem,
            params["physics"],
            meta=meta,
        )
    loaded = load_networks(tmp_path, list(nets), dict.fromkeys(nets, "drivers"))
    rows = np.arange(len(data.split), dtype=np.int64)
    for net in loaded:
        assert dict(net.priors) == pytest.approx(nets[net.name][1])
        fill, _, _ = filler_outputs(net, data, None, rows)
        np.testing.assert_allclose(fill, expected[net.name], rtol=1e-6)
    f = tmp_path / "pernn_day" / "seed_0" / "model.pt"
    payload = torch.load(f, weights_only=True)
    for bad in ({"alpha_site": -1.0}, {"alpha_site": float("nan")}, "0.04"):
        payload["meta"]["priors"] = bad
        torch.save(payload, f)
        with pytest.raises(DataError, match="priors"):
            load_networks(tmp_path, ["pernn_day"], {"pernn_day": "drivers"})

"""The NEE stages after evaluation, as library functions: ``score_nee`` (every filler on the
same points, variants chosen on validation gaps) and ``report_nee`` (called by
``pipelines/score_nee.py``, ``pipelines/report_nee.py`` and ``pernn nee score|report``).

Kept apart from :mod:`pernn.nee.stages` (training and evaluation): the training stages depend on
that module, so editing the scoring or the report reruns neither training nor evaluation."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io
from pernn.config import from_dict, load_params
from pernn.errors import DataError
from pernn.nee import config as nc
from pernn.nee import scoring
from pernn.nee.data import read_model_table
from pernn.nee.record import SUFFIX, filler, load_config
from pernn.nee.stages import data_version, tracker_for
from pernn.tracking import Run, git_commit

log = logging.getLogger(__name__)


def gap_fills(
    models: Sequence[str],
    results_root: Path,
    record_models: Sequence[str] = (),
    record_root: Path | None = None,
) -> dict[scoring.FillerKey, pd.DataFrame]:
    """Every fill table of ``models`` (all seeds, all modes), of the whole-record models
    (``record_root/<model>``, as filler ``<model>_record``) and of the references, keyed by
    filler and seed: the input of :func:`run_score`."""
    fills: dict[scoring.FillerKey, pd.DataFrame] = {}
    sources = [(m, results_root / m) for m in models]
    if record_root is not None:
        sources += [(filler(m), record_root / m) for m in record_models]
    for name, folder in sources:
        paths = sorted(folder.glob("gapfill_*_seed_*.parquet"))
        if not paths and name.endswith(SUFFIX):
            raise DataError(
                folder,
                "no gap fills of the whole-record model",
                expected=f"the output of evaluate_nee_record@{name.removesuffix(SUFFIX)}",
            )
        for path in paths:
            mode, _, seed = path.stem.removeprefix("gapfill_").rpartition("_seed_")
            key = name if mode == "rollout" else f"{name}:{mode}"
            fills[scoring.FillerKey(key, int(seed))] = io.read_parquet(path)
    for path in sorted((results_root / "reference").glob("gapfill_*.parquet")):
        fills[scoring.FillerKey(path.stem.removeprefix("gapfill_"))] = io.read_parquet(path)
    return fills


def record_models(params: Mapping[str, Any]) -> tuple[str, ...]:
    """``nee_record.models`` (none without the section)."""
    if "nee_record" not in params:
        return ()
    return load_config(params).models  # checked against nee_models as the record stages do


def run_score(
    params: Mapping[str, Any] | None,
    results_root: Path,
    train_metrics_root: Path,
    out_scores: Path,
    metrics_path: Path,
    record_root: Path | None = None,
) -> dict[str, Any]:
    """Score every filler on the same points, per placement and seed; choose each model's fill
    variant on the validation gaps (stage ``score_nee``). With ``record_root`` the whole-record
    models of ``nee_record.models`` are scored too, as ``<model>_record``. Writes the long score
    table (CSV) and the summary with the choices (JSON)."""
    params = params or load_params()
    train_cfg: nc.TrainNeeConfig = nc.load("train_nee", nc.TrainNeeConfig, params)
    cfg: nc.EvaluateNeeConfig = nc.load("evaluate_nee", nc.EvaluateNeeConfig, params)
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    whole = record_models(params) if record_root is not None else ()
    fills = gap_fills(train_cfg.models, results_root, whole, record_root)
    # models that need a driver measured with NEE cannot fill a real gap: not in the common set
    entries = nc.load_models(params)
    hidden = set(cfg.hidden_in_gaps)
    blind = {
        m
        for m in (*train_cfg.models, *whole)
        if hidden & set(data_cfg.resolve(getattr(entries[m], "features", None)))
    }
    blind |= {filler(m) for m in blind}
    outside = {"partition_reco"} | {k.filler for k in fills if k.base in blind}
    scores = scoring.score(fills, fallback=cfg.fallback, not_in_common=outside)
    summary = scoring.summarise(scores)
    choices = scoring.choose_variants(summary, [*train_cfg.models, *map(filler, whole)])
    chosen = scoring.chosen_rows(summary, choices)
    io.write_csv(scores, out_scores, index=False)
    result = {
        "fallback": cfg.fallback,
        "choices": choices,
        "summary": _records(summary),
        "chosen": _records(chosen),
    }
    io.write_json(result, metrics_path)
    tracker = tracker_for(params)
    if tracker.enabled:
        _log_scores(train_cfg.models, scores, chosen, choices, train_metrics_root)
    return result


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [
        {k: (None if isinstance(v, float) and v != v else v) for k, v in rec.items()}
        for rec in frame.to_dict(orient="records")
    ]


def _log_scores(
    models: Sequence[str],
    scores: pd.DataFrame,
    chosen: pd.DataFrame,
    choices: Mapping[str, Mapping[str, str]],
    train_metrics_root: Path,
) -> None:
    """Equal-points test scores (fallback view) of each model's chosen variant: per seed on the
    seed's training run (mean over placements) and on the model's parent run (with the sd over
    placements): ``gap_<len>/mae``, ``gap_<len>/r2``, ``gap_<len>/coverage``."""
    test = scores[(scores["split"] == "test") & (scores["view"] == "fallback")]
    for m in models:
        path = train_metrics_root / f"{m}.json"
        if not path.exists():
            continue
        trained = io.read_json(path)["seeds"]
        per_label = choices.get(m, {})
        for seed, info in trained.items():
            run_id = info.get("run_id")
            rows = test[test["seed"] == int(seed)]
            values = {}
            for label, variant in per_label.items():
                sel = rows[(rows["filler"] == variant) & (rows["label"] == label)]
                if not sel.empty:
                    for k in ("mae", "r2", "coverage"):
                        values[f"gap_{label}/{k}"] = float(sel[k].mean())
            if run_id and values:
                Run(run_id).log_metrics(values)
        parents = {s.get("parent_run_id") for s in trained.values()} - {None}
        part = chosen[(chosen["filler"] == f"{m}:chosen") & (chosen["view"] == "fallback")]
        summary = {
            f"gap_{r.label}/{k}": float(getattr(r, k))
            for r in part.itertuples(index=False)
            for k in ("mae", "mae_sd", "r2", "coverage")
        }
        if len(parents) == 1 and summary:
            Run(parents.pop()).log_metrics(summary)


def run_report(
    params: Mapping[str, Any] | None,
    metrics_root: Path,
    results_root: Path,
    models_root: Path,
    gaps_path: Path,
    out_md: Path,
    out_dir: Path,
    summary_path: Path,
    sites_root: Path | None = None,
) -> str:
    """``reports/nee.md`` with tables (Markdown, CSV, LaTeX) and figures (stage ``report_nee``);
    with ``sites_root``, a section per site of ``nee_sites`` from ``sites_root/<site>``."""
    from pernn.nee import report
    from pernn.nee.sites import load_sites, site_inputs

    params = params or load_params()
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    train_cfg: nc.TrainNeeConfig = nc.load("train_nee", nc.TrainNeeConfig, params)
    ev_cfg: nc.EvaluateNeeConfig = nc.load("evaluate_nee", nc.EvaluateNeeConfig, params)
    cfg = from_dict(report.ReportNeeConfig, params.get("report_nee", {}), where="report_nee")
    inp = report.load_inputs(train_cfg.models, metrics_root, gaps_path)
    table = read_model_table(data_cfg)
    test = table.loc[table["split"] == "test", "timestamp_start"]
    context = {
        "site": data_cfg.site,
        "test_period": f"{test.min():%Y-%m-%d} to {test.max():%Y-%m-%d}" if len(test) else "–",
        "data_version": data_version(data_cfg),
        "git_commit": git_commit(),
        "calibration_days": ev_cfg.calibration_days,  # the gap paragraph's "the week"
    }
    sites = []
    if sites_root is not None:
        for site, site_cfg in load_sites(params).items():
            sites.append(site_inputs(params, site, site_cfg, sites_root / site))
    figs = report.figures(inp, cfg, results_root, models_root, gaps_path, out_dir)
    text = report.write_report(inp, cfg, figs, out_md, out_dir, context, sites)
    io.write_json(report.summary_metrics(inp), summary_path)
    return text

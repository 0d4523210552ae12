"""The NEE gap-filling study on further sites (stage ``nee_sites``, params ``nee_sites``).

The main site (``nee_data.site``) runs the whole chain of stages (Table 3, tuning, every model).
Every other site named in ``nee_sites`` runs the gap-filling part of the same chain, with the
same library functions in the same order: gaps inside the site's own test (and validation)
split, the site's models trained over its seeds, every reference filler, the whole-record
models, and the equal-points scoring with variants chosen on the validation gaps. What differs
is configuration only (the site, its models, seeds and gap counts), applied to a copy of
params.yaml: :func:`site_params`.

A site's models train at the params.yaml configuration (``train_nee.use_tuned`` is off in its
copy of params, no tuned file is read) and the report says so (column ``config``: ``default``);
a main-site tuned file would be refused, not applied, as tuned files record the site and data
version they were tuned on (:mod:`pernn.overrides`).

Layout of a site's folder (the stage's output, ``results/nee_sites/<site>``, written atomically):
``gaps.parquet``, ``models/<model>/``, ``record/<model>/``, ``results/<model>/``,
``results/reference/``, ``results_record/<model>/``, ``scores.csv`` and ``metrics/`` laid out as
``metrics/nee`` of the main chain (``train/``, ``eval/``, ``reference.json``, ``gaps.json``,
``record/train/``), so that the report reads either with the same code."""

from __future__ import annotations

import copy
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pernn import io, schema
from pernn.config import from_dict, load_params, to_dict
from pernn.errors import ConfigError, DataError
from pernn.nee import config as nc
from pernn.nee import record, scoring_stages, stages
from pernn.nee.data import read_model_table
from pernn.tracking import Run

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SiteStudyConfig:
    """One entry of ``nee_sites``: what the gap-filling study runs on that site."""

    models: tuple[str, ...]  # entries of nee_models (trained over `seeds`)
    seeds: tuple[int, ...] = (0, 1, 2)
    record_models: tuple[str, ...] = ()  # also trained on the whole record outside the gaps
    # overrides of nee_gaps (e.g. fewer gaps per placement where the test split is short)
    gaps: dict[str, Any] = field(default_factory=dict)
    description: str = ""


def load_sites(params: Mapping[str, Any]) -> dict[str, SiteStudyConfig]:
    """``nee_sites``: every further site, checked against ``flux_sites``, ``nee_models`` and
    the main site (which runs the whole chain, not this study)."""
    raw = params.get("nee_sites") or {}
    if not isinstance(raw, Mapping):
        raise ConfigError("params.yaml: nee_sites must map a site to its study settings")
    main = str(params.get("nee_data", {}).get("site", ""))
    known = set(params.get("flux_sites", {}))
    models = nc.load_models(params)
    out = {}
    for site, entry in raw.items():
        where = f"nee_sites.{site}"
        if site not in known:
            raise ConfigError(f"params.yaml: {where}: no such site in flux_sites {sorted(known)}")
        if site == main:
            raise ConfigError(
                f"params.yaml: {where}: {site} is nee_data.site, which runs the whole NEE chain; "
                "list further sites here"
            )
        cfg = from_dict(SiteStudyConfig, entry, where=where)
        site_params(params, str(site), cfg)  # its gap settings, merged, are checked here
        unknown = [m for m in (*cfg.models, *cfg.record_models) if m not in models]
        if unknown:
            raise ConfigError(f"params.yaml: {where}: models {unknown} are not in nee_models")
        missing = [m for m in cfg.record_models if m not in cfg.models]
        if missing:
            raise ConfigError(
                f"params.yaml: {where}.record_models {missing} must be in its models too (the "
                "report sets each whole-record filler beside its temporal self)"
            )
        if not cfg.models or not cfg.seeds:
            raise ConfigError(f"params.yaml: {where}: models and seeds must not be empty")
        out[str(site)] = cfg
    return out


def site_params(params: Mapping[str, Any], site: str, cfg: SiteStudyConfig) -> dict[str, Any]:
    """A copy of ``params`` for the study on ``site``: its data, its models and seeds, the
    params.yaml configuration (no tuned file), its gap counts; everything else as the main
    chain runs it (drivers, gap lengths and rules, fill variants, fallback, calibration)."""
    p = copy.deepcopy(dict(params))
    p["nee_data"] = {**p["nee_data"], "site": site}
    p["train_nee"] = {
        **p["train_nee"],
        "models": list(cfg.models),
        "seeds": list(cfg.seeds),
        "use_tuned": False,
    }
    where = f"params.yaml: nee_sites.{site}.gaps"
    unknown = set(cfg.gaps) - set(p.get("nee_gaps", {}))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}")
    merged = dict(p["nee_gaps"])
    for key, value in copy.deepcopy(cfg.gaps).items():
        # a mapping (counts, lengths_days) overrides the labels it names, keeps the others
        base = merged.get(key)
        if isinstance(base, dict) and isinstance(value, dict):
            value = {**base, **value}
        merged[key] = value
    p["nee_gaps"] = merged
    try:
        gaps_cfg: nc.GapsConfig = nc.load("nee_gaps", nc.GapsConfig, p)
    except ConfigError as e:
        raise ConfigError(f"{where} (merged into nee_gaps): {e}") from e
    bad = {
        k: v
        for k, v in gaps_cfg.counts.items()
        if k not in gaps_cfg.lengths_days or not isinstance(v, int) or v < 0
    }
    if bad:
        raise ConfigError(
            f"{where}: counts {bad}: expected a count >= 0 for a label of nee_gaps.lengths_days "
            f"{sorted(gaps_cfg.lengths_days)}"
        )
    if cfg.record_models:
        p["nee_record"] = {**p["nee_record"], "models": list(cfg.record_models)}
    else:
        p.pop("nee_record", None)
    return p


def _tag_site(trained: Mapping[str, Any], site: str) -> None:
    """Tag a study's MLflow runs (each seed's and their parents) with the site."""
    runs = [s.get("run_id") for s in trained.values()]
    runs += [s.get("parent_run_id") for s in trained.values()]
    for run_id in dict.fromkeys(r for r in runs if r):
        Run(run_id).set_tags({"site": site, "study": "nee_sites"})


def run_site(params: Mapping[str, Any], site: str, cfg: SiteStudyConfig, root: Path) -> None:
    """The gap-filling study of one site into ``root`` (see the module docstring)."""
    p = site_params(params, site, cfg)
    metrics = root / "metrics"
    gaps = root / "gaps.parquet"
    stages.run_gaps(p, gaps)
    tracker = stages.tracker_for(p)
    for m in cfg.models:
        train_json = metrics / "train" / f"{m}.json"
        trained = stages.run_train(p, m, None, root / "models" / m, train_json)
        if tracker.enabled:  # tagged as soon as they exist (a later failure leaves them tagged)
            _tag_site(trained["seeds"], site)
        stages.run_evaluate(
            p, m, root / "models" / m, train_json, gaps, root / "results" / m,
            metrics / "eval" / f"{m}.json",
        )  # fmt: skip
    stages.run_reference(p, gaps, root / "results" / "reference", metrics / "reference.json")
    for m in cfg.record_models:
        train_json = metrics / "record" / "train" / f"{m}.json"
        trained = record.run_train_record(p, m, gaps, root / "record" / m, train_json)
        if tracker.enabled:
            for fold in trained["folds"].values():
                _tag_site(fold["seeds"], site)
        record.run_evaluate_record(
            p, m, root / "record" / m, train_json, gaps, root / "results_record" / m,
            metrics / "record" / "eval" / f"{m}.json",
        )  # fmt: skip
    scoring_stages.run_score(
        p,
        root / "results",
        metrics / "train",
        root / "scores.csv",
        metrics / "gaps.json",
        record_root=root / "results_record" if cfg.record_models else None,
    )


def run_sites(
    params: Mapping[str, Any] | None, site: str, out_dir: Path, summary_path: Path
) -> dict[str, Any]:
    """Stage ``nee_sites@<site>``: the study of ``site`` (an entry of ``nee_sites``) into
    ``out_dir`` (written atomically: a failed run leaves the previous outputs), and a summary
    (JSON, a DVC metric): the settings and each filler's test-gap MAE on equal points."""
    params = params or load_params()
    sites = load_sites(params)
    if site not in sites:
        raise ConfigError(f"params.yaml: nee_sites has no {site!r}; have {sorted(sites)}")
    cfg = sites[site]
    log.info("nee_sites@%s: %s over seeds %s", site, ", ".join(cfg.models), list(cfg.seeds))
    with io.atomic_dir(out_dir) as tmp:
        run_site(params, site, cfg, tmp)
        io.write_json(study_context(site_params(params, site, cfg), site, cfg), tmp / "study.json")
        scores = io.read_json(tmp / "metrics" / "gaps.json")
        refs = list(io.read_json(tmp / "metrics" / "reference.json"))
    summary = {"site": site, "settings": to_dict(cfg), "test_gap_mae": _headline(scores, refs)}
    io.write_json(summary, summary_path)
    return summary


def _headline(scores: Mapping[str, Any], references: Sequence[str]) -> dict[str, float | None]:
    """``<filler>/<len>``: test-gap MAE on equal points (fallback view) of each model's chosen
    variant and of each reference filler."""
    out: dict[str, float | None] = {}
    for r in scores.get("chosen", []):
        if r.get("view") == "fallback":
            out[f"{str(r['filler']).partition(':')[0]}/{r['label']}"] = r.get("mae")
    for r in scores.get("summary", []):
        if r.get("split") == "test" and r.get("view") == "fallback" and r["filler"] in references:
            out[f"{r['filler']}/{r['label']}"] = r.get("mae")
    return dict(sorted(out.items()))


def site_inputs(
    params: Mapping[str, Any], site: str, cfg: SiteStudyConfig, root: Path
) -> tuple[Any, dict[str, Any]]:
    """What the report needs of a site's study in ``root`` (the output of ``nee_sites@<site>``):
    its :class:`pernn.nee.report.Inputs` and the context of its section (``study.json``)."""
    from pernn.nee import report

    study = root / "study.json"
    if not study.exists():
        raise DataError(
            root,
            f"no study of site {site} here",
            expected=f"the output of `dvc repro nee_sites@{site}`",
        )
    context = dict(io.read_json(study))
    ran = dict(context.get("settings") or {})
    now = json.loads(json.dumps(to_dict(cfg)))
    differ = sorted(k for k in {*ran, *now} if ran.get(k) != now.get(k))
    if differ:
        raise DataError(
            study,
            "the study ran other settings than params.yaml lists: "
            + "; ".join(f"{k}: ran {ran.get(k)!r}, params {now.get(k)!r}" for k in differ),
            expected=f"the output of `dvc repro nee_sites@{site}` for the current params",
        )
    inp = report.load_inputs(cfg.models, root / "metrics", root / "gaps.parquet")
    gaps = io.read_parquet(root / "gaps.parquet")
    test = gaps[gaps["split"] == "test"]
    # a short test split holds few distinct gaps of a length: placements may repeat them
    context["distinct_test_gaps"] = {
        str(k): int(v) for k, v in test.groupby("label")["start"].nunique().items()
    }
    return inp, context


def study_context(p: Mapping[str, Any], site: str, cfg: SiteStudyConfig) -> dict[str, Any]:
    """The facts a site's report section states: test period and months, data version."""
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, p)
    table = read_model_table(data_cfg)
    test = table.loc[table[schema.SPLIT] == "test", schema.TIMESTAMP_START]
    months = sorted({f"{t:%Y-%m}" for t in test})
    period = f"{test.min():%Y-%m-%d} to {test.max():%Y-%m-%d}" if len(test) else "–"
    return {
        "site": site,
        "description": cfg.description,
        "settings": to_dict(cfg),
        "test_period": period + (f" (months {', '.join(months)})" if len(months) <= 4 else ""),
        "data_version": stages.data_version(data_cfg),
    }

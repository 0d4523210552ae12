"""Gap-filling models trained on the whole record outside the gaps, as gap-filling tools work.

The temporal split (train 2013-2015, validation 2016, test 2017-2018 on US-Tw3) stays for the
paper's Table 3. A gap-filler, though, may learn from every measured half-hour of the site except
the gap it fills: MDS looks up similar conditions anywhere within weeks of the gap, and the site
drifts (mean night NEE on US-Tw3 falls from 6.2 in 2013 to 4.0 µmol m-2 s-1 in 2018), so a model
that has seen only the first years fills later gaps at an old level.

**Design** (cost bounded by ``folds`` x ``seeds`` trainings per model, not one per gap):

- The artificial gaps (all placements and lengths, validation and test) are cut into ``folds``
  equal time blocks over their span, by each gap's midpoint (:func:`assign_folds`).
- Fold ``j``'s model learns from the usable rows of all three split files (the whole record),
  except every row whose NEE_t or NEE_t+1 lies inside one of fold ``j``'s gaps
  (``timestamp`` in ``[start - 30 min, end)``). Gaps of the same fold from other placements
  overlap, so in effect fold ``j`` leaves its block out: a blocked cross-validation of the gaps
  (each gap is filled by a model that never saw it, nor, mostly, its block).
- The partitioning's labels (rb per window, E0) near a fold gap were fitted on nights inside it:
  within ``label_margin_days`` of a fold gap they are hidden (NaN, no Phase I or auxiliary
  loss there). The yearly E0 label elsewhere in the gap's year still saw the gap's nights among
  a year of them; that weak dependence is stated, not removed.
- Early stopping and the learning-rate schedule watch ``holdout_fraction`` of the remaining
  nights (whole nights, noon to noon, a seeded draw the same for every model and seed of a fold).
- The model's configuration is the tuned one of the temporal model (``train_nee@<model>``'s
  tuned file): tuning stays on the temporal validation split.
- Filling: each gap is filled by its fold's model exactly as :func:`pernn.nee.evaluate.
  gap_fill` fills with the temporal model (same modes; the anchor starts from the fold's training
  mean); the fills of all folds are put back in the gap table's order, so ``score_nee`` scores
  ``<model>_record`` on the same points as every other filler and chooses its variant on the
  validation gaps.

Outputs: ``models/nee_record/<model>/fold_<j>/seed_<k>/`` (as train_nee writes a seed),
``results/nee_record/<model>/gapfill_<mode>_seed_<k>.parquet`` (the score_nee input) and the
metrics JSON of both stages (fold design, rows, timings).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import io, schema
from pernn.config import load_params, to_dict
from pernn.errors import ConfigError, DataError
from pernn.nee import config as nc
from pernn.nee import evaluate as ev
from pernn.nee import gaps as gapfill
from pernn.nee.data import SPLITS, NeeSplit, read_model_table, read_split, to_split
from pernn.nee.stages import seed_params
from pernn.nee.train import group_config, model_tags, train_seed
from pernn.train import runs

log = logging.getLogger(__name__)

SUFFIX = "_record"  # filler name of a whole-record model: ``<model>_record``
LABEL_COLUMNS = (schema.E0, schema.RB)  # fitted by the partitioning on nights around a row


@dataclass(frozen=True)
class RecordConfig:
    """Section ``nee_record`` (see the module docstring)."""

    models: tuple[str, ...] = ()  # entries of nee_models (and of train_nee.models)
    folds: int = 5
    seeds: tuple[int, ...] = (0, 1, 2)
    holdout_fraction: float = 0.2  # of the training nights, for early stopping
    holdout_seed: int = 0
    label_margin_days: float = 6.0  # partitioning labels hidden this close to a fold gap

    def __post_init__(self) -> None:
        if self.folds < 2:
            raise ConfigError(
                f"params.yaml: nee_record.folds must be at least 2, got {self.folds}"
            )
        if not 0.0 < self.holdout_fraction < 1.0:
            raise ConfigError(
                "params.yaml: nee_record.holdout_fraction must be in (0, 1), got "
                f"{self.holdout_fraction}"
            )
        if not self.seeds:
            raise ConfigError("params.yaml: nee_record.seeds is empty")


def filler(model: str) -> str:
    return f"{model}{SUFFIX}"


def assign_folds(gaps: pd.DataFrame, folds: int) -> NDArray[np.int64]:
    """Fold of each gap (row order of ``gaps``): ``folds`` equal time blocks over the span of all
    gaps, by the gap's midpoint."""
    if gaps.empty:
        raise DataError("gaps.parquet", "no gaps", expected="the gaps_nee output")
    start = gaps["start"].to_numpy("datetime64[ns]").astype(np.int64)
    end = gaps["end"].to_numpy("datetime64[ns]").astype(np.int64)
    mid = (start + end) // 2
    lo, hi = int(start.min()), int(end.max())
    edges = np.linspace(lo, hi, folds + 1)
    return np.clip(np.searchsorted(edges, mid, side="right") - 1, 0, folds - 1).astype(np.int64)


@dataclass
class FoldData:
    """One fold's training rows (``train``: fitted on, ``val``: the held-out nights that early
    stopping watches) and what was left out."""

    fold: int
    train: NeeSplit
    val: NeeSplit
    n_gaps: int
    excluded_rows: int
    masked_label_rows: int
    span: tuple[str, str]  # the fold's block: first gap start .. last gap end

    def describe(self) -> dict[str, Any]:
        return {
            "fold": self.fold,
            "gaps": self.n_gaps,
            "block": list(self.span),
            "train_rows": len(self.train),
            "holdout_rows": len(self.val),
            "excluded_rows": self.excluded_rows,
            "labels_hidden_rows": self.masked_label_rows,
        }


def whole_record(data_cfg: nc.NeeDataConfig, features: tuple[str, ...]) -> pd.DataFrame:
    """Every row of the three split files, in time order (the record the folds are cut from)."""
    frames = [read_split(data_cfg, s, features) for s in SPLITS]
    record = pd.concat(frames, ignore_index=True).sort_values(schema.TIMESTAMP_START)
    ts = record[schema.TIMESTAMP_START]
    if ts.duplicated().any():
        dup = ts[ts.duplicated()].iloc[0]
        raise DataError(
            data_cfg.processed_dir / data_cfg.site,
            f"timestamp {dup} is in more than one split file",
            expected="train, val and test splits that do not overlap",
        )
    return record.reset_index(drop=True)


def _in_intervals(
    ts: NDArray[np.int64], starts: NDArray[np.int64], ends: NDArray[np.int64]
) -> NDArray[np.bool_]:
    """Rows of sorted ``ts`` inside any ``[start, end)``."""
    mark = np.zeros(ts.size + 1, dtype=np.int64)
    np.add.at(mark, np.searchsorted(ts, starts, side="left"), 1)
    np.add.at(mark, np.searchsorted(ts, ends, side="left"), -1)
    return np.cumsum(mark)[:-1] > 0


def fold_data(
    record: pd.DataFrame,
    gaps: pd.DataFrame,
    fold: int,
    features: tuple[str, ...],
    cfg: RecordConfig,
    where: str | Path = "the whole record",
) -> FoldData:
    """Fold ``fold``'s training and held-out rows: the record without the rows of its gaps,
    labels hidden near them, ``holdout_fraction`` of the nights held out."""
    ts = record[schema.TIMESTAMP_START].to_numpy("datetime64[ns]").astype(np.int64)
    starts = gaps["start"].to_numpy("datetime64[ns]").astype(np.int64)
    ends = gaps["end"].to_numpy("datetime64[ns]").astype(np.int64)
    step = np.int64(pd.Timedelta(minutes=schema.STEP_MINUTES).value)
    margin = np.int64(pd.Timedelta(days=cfg.label_margin_days).value)
    inside = _in_intervals(ts, starts - step, ends)  # NEE_t or NEE_t+1 inside a gap
    near = _in_intervals(ts, starts - margin, ends + margin) & ~inside
    kept = record.loc[~inside].copy()
    near_kept = near[~inside]
    for col in LABEL_COLUMNS:
        kept.loc[near_kept, col] = np.nan
    # whole nights (noon to noon, local standard time) held out for early stopping
    night = (kept[schema.TIMESTAMP_START] - pd.Timedelta(hours=12)).dt.floor("D")
    nights = np.sort(night.unique())
    if nights.size < 2:
        raise DataError(
            where,
            f"fold {fold}: no usable training rows left outside its {len(gaps)} gaps "
            f"({nights.size} night(s))",
            expected="fewer folds (nee_record.folds) or shorter gaps",
        )
    rng = np.random.default_rng([cfg.holdout_seed, fold])
    n_hold = max(1, round(cfg.holdout_fraction * nights.size))
    held = set(rng.choice(nights, size=n_hold, replace=False).tolist())
    is_held = night.isin(held).to_numpy()
    train = to_split(kept.loc[~is_held], features)
    val = to_split(kept.loc[is_held], features)
    for name, part in (("training", train), ("held-out", val)):
        if len(part) == 0:
            raise DataError(
                where,
                f"fold {fold}: no usable {name} rows left outside its {len(gaps)} gaps",
                expected="fewer folds (nee_record.folds) or shorter gaps",
            )
    span = (
        f"{gaps['start'].min():%Y-%m-%d}" if len(gaps) else "–",
        f"{gaps['end'].max():%Y-%m-%d}" if len(gaps) else "–",
    )
    return FoldData(fold, train, val, len(gaps), int(inside.sum()), int(near_kept.sum()), span)


def load_config(params: Mapping[str, Any], model: str | None = None) -> RecordConfig:
    """Section ``nee_record``, its models checked (and ``model`` among them)."""
    cfg: RecordConfig = nc.load("nee_record", RecordConfig, params)
    models = nc.load_models(params)
    unknown = [m for m in cfg.models if m not in models]
    if unknown:
        raise ConfigError(
            f"params.yaml: nee_record.models {unknown} are not entries of nee_models; "
            f"have {sorted(models)}"
        )
    if model is not None and model not in cfg.models:
        raise ConfigError(
            f"params.yaml: {model!r} is not in nee_record.models {list(cfg.models)}: "
            "add it there to train or evaluate its whole-record gap-filler"
        )
    return cfg


def recorded(cfg: RecordConfig) -> dict[str, Any]:
    """The design a stage ran with (its metrics; without the model list: adding a model adds
    its stages and changes no other)."""
    return {k: v for k, v in to_dict(cfg).items() if k != "models"}


def run_train_record(
    params: Mapping[str, Any] | None,
    model: str,
    gaps_path: Path,
    out_dir: Path,
    metrics_path: Path,
    tuned_path: Path | None = None,
    resolved_path: Path | None = None,
) -> dict[str, Any]:
    """Stage ``train_nee_record@<model>``: one model per fold and seed, on the whole record
    outside the fold's gaps (module docstring), at the temporal model's tuned configuration."""
    from pernn.nee.stages import run_context, seed_workers, tracker_for, tuned_configuration

    params = params or load_params()
    cfg = load_config(params, model)
    if resolved_path is not None:
        runs.check_resolved(resolved_path, nc.resolved(params, model))
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    entry, train_cfg, config_info = tuned_configuration(params, model, tuned_path)
    features = data_cfg.resolve(entry.features)
    record = whole_record(data_cfg, features)
    gaps = io.read_parquet(gaps_path)
    fold_of = assign_folds(gaps, cfg.folds)
    physics = nc.model_physics(params, entry)
    tracker = tracker_for(params)
    base_ctx = run_context(data_cfg, config_info, f"train_nee_record@{model}")
    name = filler(model)
    folds: dict[str, Any] = {}
    with io.atomic_dir(out_dir) as root:
        for j in range(cfg.folds):
            fd = fold_data(record, gaps[fold_of == j], j, features, cfg, data_cfg.site)
            tags = {**base_ctx.extra_tags, "training": "whole_record", "fold": str(j)}
            ctx = dataclasses.replace(base_ctx, extra_tags=tags)
            splits = {"train": fd.train, "val": fd.val}

            params_for_seed = seed_params(
                entry,
                data_cfg,
                features,
                train_cfg,
                physics,
                nee_record={**recorded(cfg), "fold": fd.fold},
            )

            train = functools.partial(
                train_seed, model, entry, splits, train_cfg, physics, tracker=tracker
            )
            summaries = runs.train_seeds(
                f"{name}-fold{j}",
                list(cfg.seeds),
                root / f"fold_{j}",
                train,
                tracker,
                ctx,
                {**model_tags(model, entry), "model": name},
                {**group_config(entry, train_cfg), "nee_record": recorded(cfg), "fold": j},
                params_for_seed,
                {"train": len(fd.train), "val": len(fd.val)},
                seed_workers(entry, train_cfg),
            )
            folds[str(j)] = {
                **fd.describe(),
                "nee_mean": float(fd.train.tensors["nee_next"].mean()),
                "seeds": summaries,
            }
            log.info(
                "%s fold %d: %d gaps (%s to %s), %d training rows, %d held out, %d left out",
                name,
                j,
                fd.n_gaps,
                *fd.span,
                len(fd.train),
                len(fd.val),
                fd.excluded_rows,
            )
    result = {
        "model": model,
        "filler": name,
        "config": config_info,
        "features": entry.features or "paper",
        "record": recorded(cfg),
        "record_rows": len(record),
        "folds": folds,
    }
    io.write_json(result, metrics_path)
    return result


def trained_record_seeds(
    cfg: RecordConfig, trained: Mapping[str, Any], model_dir: Path
) -> tuple[list[int], list[int]]:
    """The configured seeds trained in every fold, and the others (none trained: an error)."""
    folds = trained.get("folds", {})
    if sorted(folds, key=int) != [str(j) for j in range(cfg.folds)]:
        raise DataError(
            model_dir,
            f"trained with folds {sorted(folds, key=int)}, nee_record.folds is {cfg.folds}",
            expected="the output of train_nee_record for the same nee_record params",
        )
    have = [
        s
        for s in cfg.seeds
        if all(
            str(s) in folds[str(j)]["seeds"] and (model_dir / f"fold_{j}" / f"seed_{s}").is_dir()
            for j in range(cfg.folds)
        )
    ]
    missing = [s for s in cfg.seeds if s not in have]
    if not have:
        raise DataError(
            model_dir,
            f"none of the seeds {list(cfg.seeds)} was trained in every fold",
            expected="the output of train_nee_record for the same nee_record.seeds",
        )
    return have, missing


def in_gap_order(frames: Sequence[pd.DataFrame], gap_ids: Sequence[str]) -> pd.DataFrame:
    """Fold fill tables put back in the order of the gap table (within a gap the order each
    fill table has): the layout every other filler's table has."""
    frame = pd.concat(frames, ignore_index=True)
    position = {g: i for i, g in enumerate(gap_ids)}
    key = frame["gap_id"].map(position)
    if key.isna().any():
        raise DataError(
            "gap fills", f"gap {frame.loc[key.isna(), 'gap_id'].iloc[0]} is not in the gap table"
        )
    order = np.argsort(key.to_numpy(np.int64), kind="stable")
    return frame.iloc[order].reset_index(drop=True)


def run_evaluate_record(
    params: Mapping[str, Any] | None,
    model: str,
    model_dir: Path,
    train_metrics: Path,
    gaps_path: Path,
    out_dir: Path,
    metrics_path: Path,
) -> dict[str, Any]:
    """Stage ``evaluate_nee_record@<model>``: every gap filled by its fold's model, every seed,
    every fill mode of the model; scored by ``score_nee`` as ``<model>_record``."""
    params = params or load_params()
    cfg = load_config(params, model)
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    ev_cfg: nc.EvaluateNeeConfig = nc.load("evaluate_nee", nc.EvaluateNeeConfig, params)
    entry = nc.load_models(params)[model]
    features = data_cfg.resolve(entry.features)
    table = read_model_table(data_cfg)
    gaps_df = io.read_parquet(gaps_path)
    gaps = gapfill.index_gaps(table, gaps_df)
    fold_of = assign_folds(gaps_df, cfg.folds)
    trained = io.read_json(train_metrics)
    folds = trained.get("folds", {})
    seeds, missing = trained_record_seeds(cfg, trained, model_dir)
    if missing:
        log.warning(
            "%s: seeds %s are configured (nee_record.seeds) but not trained in every fold of "
            "%s: evaluating seeds %s only (rerun train_nee_record@%s)",
            model,
            missing,
            model_dir,
            seeds,
            model,
        )
    for j in range(cfg.folds):
        n = int((fold_of == j).sum())
        if int(folds[str(j)]["gaps"]) != n:
            raise DataError(
                train_metrics,
                f"fold {j} was trained leaving out {folds[str(j)]['gaps']} gaps, the gap table "
                f"puts {n} in it",
                expected="train_nee_record rerun on the same gaps.parquet",
            )
    gap_ids = [g.gap_id for g in gaps]
    per_seed: dict[str, dict[str, float]] = {}
    with io.atomic_dir(out_dir) as tmp:
        for seed in seeds:
            parts: dict[str, list[pd.DataFrame]] = {}
            for j in range(cfg.folds):
                sub = [g for g, f in zip(gaps, fold_of, strict=True) if f == j]
                if not sub:
                    continue
                predictor = ev.load_predictor(
                    model, entry, model_dir / f"fold_{j}" / f"seed_{seed}"
                )
                nee_mean = float(folds[str(j)]["nee_mean"])
                for mode, frame in ev.gap_fill(
                    predictor, table, sub, features, nee_mean, ev_cfg
                ).items():
                    parts.setdefault(mode, []).append(frame)
            own: dict[str, float] = {}
            for mode, frames in parts.items():
                frame = in_gap_order(frames, gap_ids)
                io.write_parquet(frame, tmp / f"gapfill_{mode}_seed_{seed}.parquet")
                own[f"gap_{mode}/coverage"] = float(frame["predicted"].notna().mean())
            per_seed[str(seed)] = own
            log.info(
                "%s seed %d: %d gaps filled by %d fold models",
                filler(model),
                seed,
                len(gaps),
                cfg.folds,
            )
    result = {
        "model": model,
        "filler": filler(model),
        "seeds": per_seed,
        "missing_seeds": missing,
        "folds": {str(j): int((fold_of == j).sum()) for j in range(cfg.folds)},
    }
    io.write_json(result, metrics_path)
    return result

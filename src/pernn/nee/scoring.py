"""Gap-filling scores on equal footing: every filler on the same points, placements replicated,
fill variants chosen on validation gaps.

Every filler's fill table (:func:`pernn.nee.gaps.fill_gaps` and the reference fillers) lists
the same scored points in the same order: the observed night half-hours inside each artificial
gap. A filler may leave some of them without a prediction (a driver it needs is missing), so
scores come in two views, both on points that are the same for every filler:

- ``fallback``: where a filler has no prediction of its own, the declared fallback filler's value
  stands in (MDS by default, the standard tool), and the combination is scored on every point the
  fallback fills. ``coverage`` is the share of those points the filler predicted itself.
- ``common``: only the points that every filler in the comparison predicts itself (the
  intersection); ``n`` says how many. Fillers left out of the comparison (``not_in_common``:
  the partitioning reference, models whose drivers fail with NEE in a gap) are scored there
  only where they cover all of those points (NaN otherwise).

Scores are computed per placement (``replicate``) and seed, then summarised per gap length as the
mean over placements of the seed-mean, with the sd over placements (``sd``) and over seeds
(``sd_seeds``). A model with several fill variants (roll-out, driver-only Reco, calibrated Reco)
gets the variant with the lowest validation-gap MAE (``fallback`` view) per gap length; that
choice is frozen and scored on the test gaps (``<model>:chosen``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pernn import metrics
from pernn.errors import DataError

VIEWS = ("fallback", "common")
METRICS = ("mae", "rmse", "bias", "r2")
NO_SEED = -1  # the seed of a deterministic reference filler
KEY_COLUMNS = ("gap_id", "timestamp")


@dataclass(frozen=True)
class FillerKey:
    filler: str  # "<model>" (roll-out), "<model>:<mode>" or a reference name
    seed: int = NO_SEED

    @property
    def base(self) -> str:
        return self.filler.partition(":")[0]


def _check_aligned(fills: Mapping[FillerKey, pd.DataFrame]) -> pd.DataFrame:
    """The first table's point columns; every other table must list the same points."""
    if not fills:
        raise ValueError("no gap fills to score")
    first_key, first = next(iter(fills.items()))
    for key, frame in fills.items():
        if len(frame) != len(first) or any(
            not np.array_equal(frame[c].to_numpy(), first[c].to_numpy()) for c in KEY_COLUMNS
        ):
            raise DataError(
                f"gap fills of {key.filler} (seed {key.seed})",
                f"scored points differ from those of {first_key.filler}: "
                f"{len(frame)} vs {len(first)} rows",
                expected="every filler filled on the same gaps table (rerun evaluate_nee)",
            )
    return first[["gap_id", "split", "replicate", "label", "timestamp", "observed"]]


def _group_metrics(y: np.ndarray, p: np.ndarray) -> dict[str, float]:
    return {
        "mae": metrics.mae(y, p),
        "rmse": metrics.rmse(y, p),
        "bias": metrics.bias(y, p),
        "r2": metrics.r2(y, p),
    }


def score(
    fills: Mapping[FillerKey, pd.DataFrame],
    fallback: str = "mds",
    not_in_common: Iterable[str] = ("partition_reco",),
) -> pd.DataFrame:
    """Long table of scores: one row per filler, seed, split, placement, gap length and view,
    with ``n`` (points scored), ``n_points`` (points in the group) and ``coverage``."""
    points = _check_aligned(fills)
    fb_keys = [k for k in fills if k.filler == fallback]
    if not fb_keys:
        raise ValueError(f"the fallback filler {fallback!r} is not among the fills")
    fb = fills[fb_keys[0]]["predicted"].to_numpy(np.float64)
    y = points["observed"].to_numpy(np.float64)
    excluded = set(not_in_common)
    common = np.ones(len(points), dtype=bool)
    for key, frame in fills.items():
        if key.filler not in excluded:
            common &= np.isfinite(frame["predicted"].to_numpy(np.float64))
    groups = points.groupby(["split", "replicate", "label"], sort=True).indices
    records = []
    for key, frame in fills.items():
        own = frame["predicted"].to_numpy(np.float64)
        has_own = np.isfinite(own)
        combined = np.where(has_own, own, fb)
        for (split, rep, label), idx in groups.items():
            on_fb = idx[np.isfinite(fb[idx])]
            on_common = idx[common[idx]]
            for view, sel, pred in (
                ("fallback", on_fb, combined),
                ("common", on_common, own),
            ):
                rec: dict[str, object] = {
                    "filler": key.filler,
                    "seed": key.seed,
                    "split": split,
                    "replicate": int(rep),
                    "label": label,
                    "view": view,
                    "n": int(sel.size),
                    "n_points": int(idx.size),
                    "coverage": float(has_own[idx].mean()) if idx.size else float("nan"),
                }
                if sel.size and np.isfinite(pred[sel]).all():
                    rec.update(_group_metrics(y[sel], pred[sel]))
                else:
                    rec.update({m: float("nan") for m in METRICS})
                records.append(rec)
    return pd.DataFrame.from_records(records)


def _stats(values: np.ndarray) -> tuple[float, float]:
    return metrics.mean_sd(values)


def summarise(scores: pd.DataFrame) -> pd.DataFrame:
    """Per filler, split, view and gap length: each metric's mean over placements of the
    seed-mean (``<m>``), its sd over placements (``<m>_sd``) and over seeds (``<m>_sd_seeds``,
    the sd of the placement-mean across seeds; NaN for a deterministic reference), plus the
    points scored per placement (``n``), the placements and seeds counted, and ``coverage``."""
    rows = []
    keys = ["filler", "split", "view", "label"]
    for (filler, split, view, label), part in scores.groupby(keys, sort=False):
        rec: dict[str, object] = {
            "filler": filler,
            "split": split,
            "view": view,
            "label": label,
            "n": float(part.groupby("replicate")["n"].first().mean()),
            "n_points": float(part.groupby("replicate")["n_points"].first().mean()),
            "replicates": int(part["replicate"].nunique()),
            "seeds": int(part["seed"].nunique()),
            "coverage": float(part["coverage"].mean()),
        }
        for m in METRICS:
            by_rep = part.groupby("replicate")[m].mean().to_numpy()
            rec[m], rec[f"{m}_sd"] = _stats(by_rep)
            if m == "mae":  # for paired comparisons placement by placement
                rec["mae_by_replicate"] = [float(v) for v in by_rep]
            by_seed = part.groupby("seed")[m].mean().to_numpy()
            rec[f"{m}_sd_seeds"] = _stats(by_seed)[1] if by_seed.size > 1 else float("nan")
        rows.append(rec)
    return pd.DataFrame.from_records(rows)


def variants(fillers: Iterable[str]) -> dict[str, list[str]]:
    """Model -> its fill variants among ``fillers`` (``pernn``, ``pernn:reco``, ...)."""
    out: dict[str, list[str]] = {}
    for f in fillers:
        out.setdefault(f.partition(":")[0], []).append(f)
    return out


def choose_variants(
    summary: pd.DataFrame, models: Iterable[str], metric: str = "mae", split: str = "val"
) -> dict[str, dict[str, str]]:
    """Model -> gap length -> the variant with the lowest ``metric`` on ``split`` gaps (view
    ``fallback``). Test gaps play no part in the choice."""
    val = summary[(summary["split"] == split) & (summary["view"] == "fallback")]
    if val.empty:
        raise DataError(
            "gaps.parquet",
            f"no {split} gaps were scored: fill variants cannot be chosen without test data",
            expected=f"nee_gaps.splits to include {split!r}",
        )
    wanted = set(models)
    out: dict[str, dict[str, str]] = {}
    for model, names in variants(val["filler"].unique()).items():
        if model not in wanted:
            continue
        part = val[val["filler"].isin(names)]
        for label, g in part.groupby("label", sort=False):
            g = g[np.isfinite(g[metric].to_numpy(np.float64))]
            if not g.empty:
                best = g.sort_values([metric, "filler"]).iloc[0]["filler"]
                out.setdefault(model, {})[str(label)] = str(best)
    return out


def chosen_rows(
    summary: pd.DataFrame, choices: Mapping[str, Mapping[str, str]], split: str = "test"
) -> pd.DataFrame:
    """The ``split`` rows of each model's chosen variant per gap length, as filler
    ``<model>:chosen`` with the variant in column ``variant``."""
    parts = []
    for model, per_label in choices.items():
        for label, variant in per_label.items():
            sel = summary[
                (summary["filler"] == variant)
                & (summary["split"] == split)
                & (summary["label"] == label)
            ].copy()
            sel["variant"] = variant
            sel["filler"] = f"{model}:chosen"
            parts.append(sel)
    return pd.concat(parts, ignore_index=True) if parts else summary.iloc[0:0]

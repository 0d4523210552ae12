"""Full-day networks for NEE: the learning block predicts the light-response parameters, the
``lasslop`` physics block turns them into NEE (PERNN: plus a residual), or a plain network
predicts NEE (FCNN); trained with the core framework (:mod:`pernn.nn.registry`,
:mod:`pernn.train.loop`).

Data, per half hour of the site's temporal split (train before ``val_start``, validation until
``test_start``; the test years are never seen):

- inputs: the drivers every half hour has once they are gap-filled as REddyProc does (MDS on
  Rg, Tair, VPD per year: the drivers MDS itself uses), potential radiation and the time
  encodings (hour and day of year, sine and cosine);
- physics context: ``rg`` (filled Rg, W m-2), ``vpd`` (filled VPD, hPa), ``ta_k`` (filled Tair
  in kelvin);
- targets: the measured NEE (after the cleaning's QC and u* filter) and, for Phase I, the daytime
  partitioning's windowed parameters (``alpha``, ``beta0``, ``k``, ``rb``, ``e0``) of the window
  whose centre is nearest (within ``label_max_days``; farther rows have no labels and do not
  count in those terms). The partitioning runs per calendar year, so a training year's labels
  depend on that year's data only.

Configuration: ``nee_fullday.nets`` (one entry per network: ``net`` as the night models',
``schedule``) and ``nee_fullday.train`` (the core :class:`~pernn.train.runs.TrainSettings`:
which nets, seeds, phases), so PERNN, PENN and FCNN variants are configuration.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch
from numpy.typing import NDArray

from pernn import schema
from pernn.errors import ConfigError, DataError
from pernn.flux import daytime
from pernn.flux.config import SplitDatesConfig
from pernn.flux.features import add_time_features
from pernn.flux.readers import site_meta_from_attrs
from pernn.flux.solar import potential_radiation_for_intervals
from pernn.flux.split import assign_split
from pernn.nn.pernn import PhysicsEncodedNet
from pernn.nn.registry import NeuralModelConfig, ProblemSpec, Stats
from pernn.train import runs
from pernn.train.loop import predict
from pernn.train.runs import TrainSettings

log = logging.getLogger(__name__)

OUTPUT = "nee"
POTRAD = "potential_radiation_w_m2"
INPUTS = (
    schema.SW_IN,
    schema.TA,
    schema.VPD,
    POTRAD,
    schema.HOUR_SIN,
    schema.HOUR_COS,
    schema.DOY_SIN,
    schema.DOY_COS,
)
CONTEXT = ("rg", "vpd", "ta_k")
# label -> column of the daytime partitioning's window table
LABELS = {
    "alpha": "alpha",
    "beta0": "beta0_umol_m2_s",
    "k": "k_hpa",
    "rb": "rb_umol_m2_s",
    "e0": "e0_k",
}
# A static network's relative head scales the training site's typical light response: each
# parameter's median over the training rows' Phase I labels, a constant batch key saved with the
# model (meta ``priors``). A softplus head in physical units died in training (docs/nee.md).
SITE_PRIORS = {name: f"{name}_site" for name in LABELS}
STATIC_CONTEXT = (*CONTEXT, *SITE_PRIORS.values())


@dataclass(frozen=True)
class FullDayNet:
    """One entry of ``nee_fullday.nets``."""

    net: NeuralModelConfig
    schedule: str
    description: str = ""
    # drivers: a static model of the drivers (trained on every row of the training years);
    # gap: gap-conditioned (pernn.nee.fullday_gap), the drivers plus the daytime physics
    # refitted outside the gap, trained on simulated gaps in the training years
    inputs: Literal["drivers", "gap"] = "drivers"


def nearest_window(
    table: pd.DataFrame, windows: pd.DataFrame
) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """Per row of ``table`` (the partitioned table, on its blocks' record grid), the parameters
    of the nearest good window (status ok, the main VPD fit set) of the row's block and the
    distance to that window's centre in days (NaN in a block without a good window)."""
    ts = table[schema.TIMESTAMP_START]
    years = ts.dt.year.to_numpy()
    step = pd.Timedelta(minutes=schema.STEP_MINUTES)
    out = {name: np.full(len(table), np.nan) for name in LABELS}
    distance = np.full(len(table), np.nan)
    good = windows[(windows["status"] == daytime.OK) & (windows["fit_set"] == daytime.FIT_VPD)]
    for year in np.unique(years):
        rows = np.flatnonzero(years == year)
        w = good[good["block"].astype(str) == str(year)]
        if w.empty:
            continue
        first = ts.iloc[rows[0]]
        midnight = first.normalize()
        pos = ((ts.iloc[rows] - midnight) / step).to_numpy(dtype=np.float64)
        centres = w["row_centre"].to_numpy(dtype=np.float64)
        nearest = np.abs(pos[:, None] - centres[None, :]).argmin(axis=1)
        distance[rows] = np.abs(pos - centres[nearest])
        for name, col in LABELS.items():
            out[name][rows] = w[col].to_numpy(dtype=np.float64)[nearest]
    return out, distance / (pd.Timedelta(days=1) / step)


def interpolated_window(
    table: pd.DataFrame, windows: pd.DataFrame
) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """Per row of ``table``, the parameters of the two neighbouring fitted windows (converged,
    a fallback's parameters included, the main VPD fit set) weighted by the row's distance to
    each window's mean valid record, as the partitioning weights their predictions
    (``_interpolate``; before the first and after the last window that window alone), and the
    distance in days to the nearer of the two (NaN in a block without a good window). The
    parameters a gap's physics alone effectively uses."""
    ts = table[schema.TIMESTAMP_START]
    years = ts.dt.year.to_numpy()
    step = pd.Timedelta(minutes=schema.STEP_MINUTES)
    out = {name: np.full(len(table), np.nan) for name in LABELS}
    distance = np.full(len(table), np.nan)
    good = windows[
        windows["converged"].astype(bool)
        & (windows["fit_set"] == daytime.FIT_VPD)
        & windows["row_mean"].notna()
    ]
    for year in np.unique(years):
        rows = np.flatnonzero(years == year)
        w = good[good["block"].astype(str) == str(year)].drop_duplicates("row_mean")
        if w.empty:
            continue
        w = w.sort_values("row_mean", kind="stable")
        midnight = ts.iloc[rows[0]].normalize()
        pos = ((ts.iloc[rows] - midnight) / step).to_numpy(dtype=np.float64)
        anchor = w["row_mean"].to_numpy(dtype=np.float64)
        after = np.clip(np.searchsorted(anchor, pos, side="left"), 0, anchor.size - 1)
        before = np.clip(np.searchsorted(anchor, pos, side="right") - 1, 0, anchor.size - 1)
        span = anchor[after] - anchor[before]
        w_after = np.where(span > 0, (pos - anchor[before]) / np.where(span > 0, span, 1.0), 0.5)
        for name, col in LABELS.items():
            v = w[col].to_numpy(dtype=np.float64)
            out[name][rows] = (1.0 - w_after) * v[before] + w_after * v[after]
        distance[rows] = np.minimum(np.abs(pos - anchor[before]), np.abs(pos - anchor[after]))
    return out, distance / (pd.Timedelta(days=1) / step)


def window_labels(
    table: pd.DataFrame, windows: pd.DataFrame, max_days: float
) -> dict[str, NDArray[np.float64]]:
    """The Phase I labels: :func:`nearest_window`'s parameters where that window's centre is
    within ``max_days`` of the row (NaN farther)."""
    params, distance = nearest_window(table, windows)
    far = ~(distance <= max_days)
    for v in params.values():
        v[far] = np.nan
    return params


@dataclass
class FullDayData:
    """Model tensors (every row of the table, or the rows of simulated gaps), each row's split,
    and the raw batch keys the model may read besides ``x`` (physics and head priors)."""

    tensors: dict[str, torch.Tensor]
    split: NDArray[np.object_]
    context: tuple[str, ...] = STATIC_CONTEXT

    def rows(self, name: str, targets: bool = True) -> dict[str, torch.Tensor]:
        mask = self.split == name
        if targets:
            mask &= np.isfinite(self.tensors[OUTPUT].numpy().ravel())
        idx = torch.as_tensor(np.flatnonzero(mask))
        return {k: v[idx] for k, v in self.tensors.items()}


def build_data(
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    split_cfg: SplitDatesConfig,
    labels: Mapping[str, NDArray[np.float64]],
    use_solar_time: bool = True,
) -> FullDayData:
    """Tensors for every row of ``clean`` (``drivers``: the same rows, drivers gap-filled)."""
    site = site_meta_from_attrs(clean.attrs, "<clean table>")
    timed = add_time_features(drivers, site.latitude)
    potrad = potential_radiation_for_intervals(
        clean[schema.TIMESTAMP_START],
        clean[schema.TIMESTAMP_END],
        site.latitude,
        site.longitude,
        site.utc_offset_hours,
        use_solar_time,
    )
    timed[POTRAD] = np.asarray(potrad, dtype=np.float64)
    x = timed[list(INPUTS)].to_numpy(np.float64)
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        missing = INPUTS[int(np.flatnonzero(~np.isfinite(x[i]))[0])]
        raise DataError(
            "<clean table, drivers filled>",
            f"{int(bad.sum())} rows have a driver missing after MDS filling (first: row {i}, "
            f"{clean[schema.TIMESTAMP_START].iloc[i]})",
            column=missing,
            expected="Rg, Tair and VPD with enough observations for MDS in every year",
        )

    def col(v: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(-1, 1)

    tensors = {
        "x": torch.as_tensor(x.astype(np.float32)),
        "rg": col(timed[schema.SW_IN]),
        "vpd": col(timed[schema.VPD]),
        "ta_k": col(timed[schema.TA].to_numpy() + schema.ZERO_CELSIUS_K),
        OUTPUT: col(clean[schema.NEE]),
        **{name: col(v) for name, v in labels.items()},
    }
    return FullDayData(tensors, assign_split(clean, split_cfg))


def site_priors(data: FullDayData) -> dict[str, float]:
    """The static networks' priors (:data:`SITE_PRIORS`): each light-response parameter's
    median over the Phase I labels of the training rows (every training row, measured NEE or
    not; the validation and test years are not read). A parameter whose median is not positive
    is refused: a relative head could never move it."""
    train = data.rows("train", targets=False)
    out: dict[str, float] = {}
    for name, key in SITE_PRIORS.items():
        v = train[name].numpy().astype(np.float64).ravel()
        v = v[np.isfinite(v)]
        median = float(np.median(v)) if v.size else math.nan
        if not median > 0:
            raise DataError(
                "<full-day training rows>",
                f"the Phase I label {name!r} has median {median} over {v.size} labelled rows",
                column=LABELS[name],
                expected="a positive median of the daytime partitioning's window parameter "
                "(the prior a static network's relative head scales)",
            )
        out[key] = median
    return out


def reads_site_priors(net: NeuralModelConfig) -> bool:
    """Whether a head of ``net`` scales a site prior (a relative static network)."""
    keys = set(SITE_PRIORS.values())
    return any(keys & set(hc.priors.values()) for hc in net.heads.values())


def checked_priors(priors: Any, where: str) -> dict[str, float]:
    """A saved ``priors`` mapping (key -> value), each a finite positive number, or a
    :class:`~pernn.errors.DataError` naming ``where`` and the key."""
    if not isinstance(priors, Mapping):
        raise DataError(
            where, f"meta 'priors' is {type(priors).__name__}", expected="a mapping key -> value"
        )
    out: dict[str, float] = {}
    for key, value in priors.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not (math.isfinite(v) and v > 0):
            raise DataError(
                where,
                f"meta 'priors' has {key}: {value!r}",
                expected="a finite positive parameter value (the training site's median)",
            )
        out[str(key)] = v
    return out


def with_priors(
    batch: Mapping[str, torch.Tensor], priors: Mapping[str, float]
) -> dict[str, torch.Tensor]:
    """``batch`` with each prior as a constant column (a static network's head reads them)."""
    n = len(batch["x"])
    return {
        **batch,
        **{k: torch.full((n, 1), float(v), dtype=torch.float32) for k, v in priors.items()},
    }


def missing_priors(model: Any, priors: Mapping[str, float]) -> list[str]:
    """The site priors a head of ``model`` reads that ``priors`` does not give."""
    heads = getattr(model, "heads", None)
    read = {k for h in (heads.values() if heads is not None else ()) for k in h.priors}
    return [k for k in SITE_PRIORS.values() if k in read and k not in priors]


def _stats(t: torch.Tensor) -> Stats:
    v = t.numpy().astype(np.float64)
    if v.ndim == 1:
        v = v[:, None]
    mean, std = [], []
    for j in range(v.shape[1]):
        c = v[np.isfinite(v[:, j]), j]
        if c.size == 0:
            raise DataError("<full-day training rows>", "a target has no finite value")
        mean.append(float(c.mean()))
        std.append(float(c.std()) if c.size > 1 and c.std() > 0 else 1.0)
    return Stats(tuple(mean), tuple(std))


def problem_spec(
    train: Mapping[str, torch.Tensor], context: tuple[str, ...] = CONTEXT
) -> ProblemSpec:
    return ProblemSpec(
        inputs={"x": _stats(train["x"])},
        variables={k: _stats(train[k]) for k in (OUTPUT, *LABELS)},
        output=OUTPUT,
        context=context,
    )


@dataclass
class TrainedDayNet:
    name: str
    seed: int
    model: PhysicsEncodedNet
    problem: ProblemSpec
    history: list[dict[str, Any]]
    val_mae: float
    priors: dict[str, float] = field(default_factory=dict)  # static networks: SITE_PRIORS


def train_net(
    name: str,
    entry: FullDayNet,
    data: FullDayData,
    settings: TrainSettings,
    physics: Mapping[str, Mapping[str, Any]],
    seed: int,
) -> TrainedDayNet:
    """Build and train one network through the phases of its schedule (the core trainer;
    model selection on the validation rows)."""
    priors = (
        site_priors(data) if entry.inputs == "drivers" and reads_site_priors(entry.net) else {}
    )
    train = with_priors(data.rows("train"), priors)
    val = with_priors(data.rows("val"), priors)
    if len(train[OUTPUT]) == 0 or len(val[OUTPUT]) == 0:
        raise DataError(
            "<full-day table>",
            f"no measured NEE in the train ({len(train[OUTPUT])}) or validation "
            f"({len(val[OUTPUT])}) rows",
            column=schema.NEE,
        )
    problem = problem_spec(train, data.context)
    target_std = {k: s.std[0] for k, s in problem.variables.items()}
    if entry.schedule not in settings.schedules:
        raise ConfigError(
            f"params.yaml: nee_fullday.nets.{name} uses schedule {entry.schedule!r}; "
            f"nee_fullday.train.schedules has {sorted(settings.schedules)}"
        )
    trained = runs.fit_network(
        name,
        entry.net,
        problem,
        physics,
        settings,
        entry.schedule,
        train,
        val,
        target_std,
        seed,
        OUTPUT,
    )
    out = predict(trained.model, val)
    y = val[OUTPUT].numpy().ravel()
    mae = float(np.abs(out[OUTPUT].numpy().ravel() - y).mean())
    log.info(
        "full-day %s seed %d: validation NEE MAE %.3f (%d train, %d validation rows)",
        name,
        seed,
        mae,
        len(train[OUTPUT]),
        len(val[OUTPUT]),
    )
    return TrainedDayNet(name, seed, trained.model, problem, trained.result.history, mae, priors)


def predict_all(net: TrainedDayNet, data: FullDayData) -> NDArray[np.float64]:
    """The network's NEE at every row (static: from that row's drivers only)."""
    out = predict(net.model, with_priors(data.tensors, net.priors))
    return out[OUTPUT].numpy().ravel().astype(np.float64)


def train_all(
    nets: Mapping[str, FullDayNet],
    data: FullDayData,
    settings: TrainSettings,
    physics: Mapping[str, Mapping[str, Any]],
) -> list[TrainedDayNet]:
    """Every network of ``settings.models``, each seed of ``settings.seeds``."""
    unknown = [m for m in settings.models if m not in nets]
    if unknown:
        raise ConfigError(
            f"params.yaml: nee_fullday.train.models {unknown} are not in nee_fullday.nets "
            f"({sorted(nets)})"
        )
    return [
        train_net(name, nets[name], data, settings, physics, seed)
        for name in settings.models
        for seed in settings.seeds
    ]

"""Full-day gap-filling on equal footing: MDS against the daytime physics alone.

The night study (:mod:`pernn.nee.gaps`) scores night half-hours only. Here the same gap
placements (``gaps_nee``'s table: every length, every seeded placement) are filled at **every**
half hour, day and night, by

- ``mds``: marginal distribution sampling on the measured drivers
  (:func:`pernn.baselines.mds.mds_fill_points`, the night study's MDS), with the NEE of every
  gap of the placement hidden (no gap's NEE is a donor);
- ``lasslop``: the physics alone, the model the daytime partitioning fits
  (``NEE = Reco - GPP``, Lasslop et al. 2010, :mod:`pernn.flux.daytime`) with its windowed
  parameters fitted **with the gap's NEE hidden**: for each (placement, length) the gaps' NEE
  (and so their NEE uncertainty from MDS) is removed and the calendar years they touch are
  partitioned again; the prediction is ``RECO_DT - GPP_DT`` at the gap's half hours. Windows
  inside a long gap have no data and take REddyProc's fallbacks (the previous good window's
  parameters, interpolation between fitted windows), which is what a user of the daytime method
  gets in a real gap.

Scored points: every half hour inside a gap whose NEE was measured (after the cleaning's QC and
u* filter), split into day (``Rg > 4`` W m-2 and potential radiation > 0, the partitioning's
rule) and night. Every filler is scored on the same points: the points where every filler has a
value; each filler's coverage of all measured points is reported beside it. Statistics per
placement, then mean ± sd over the placements.

This is the baseline a full-day physics-encoded model (the ``lasslop`` physics block) has to
beat; nothing here is trained, so nothing is chosen and validation gaps are not needed
(``splits`` says which gaps are scored, the test gaps by default).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import io, schema
from pernn.baselines.mds import MDSConfig, mds_fill_points
from pernn.config import from_dict, to_dict
from pernn.errors import ConfigError, DataError
from pernn.flux import daytime
from pernn.flux.readers import site_meta_from_attrs
from pernn.flux.solar import potential_radiation_for_intervals
from pernn.nee.fullday_model import FullDayData, FullDayNet, TrainedDayNet
from pernn.nee.fullday_trees import FullDayTree, TrainedTree
from pernn.train.runs import TrainSettings

log = logging.getLogger(__name__)

FILLERS = ("mds", "lasslop")
PERIODS = ("day", "night", "all")
# every filler by day, the night filler (nee_fullday.night_filler) at night, on all half hours
HYBRID = "hybrid"


@dataclass(frozen=True)
class GapTrainingConfig:
    """Section ``nee_fullday.gap_training``: the simulated placements (lengths and counts of
    ``nee_gaps``) per training split."""

    replicates: int = 2
    seed: int = 1000  # not gaps_nee's seed: other placements than the scored ones

    def __post_init__(self) -> None:
        if self.replicates < 1:
            raise ConfigError(
                f"params.yaml: nee_fullday.gap_training.replicates is {self.replicates}; "
                "expected at least 1"
            )


@dataclass(frozen=True)
class FullDayConfig:
    """Section ``nee_fullday`` of params.yaml."""

    splits: tuple[str, ...] = ("test",)  # which of gaps_nee's gaps are filled and scored
    fillers: tuple[str, ...] = FILLERS
    mds: dict[str, Any] = field(default_factory=dict)  # MDSConfig overrides (as evaluate_nee)
    label_max_days: float = 4.0  # Phase I labels: the nearest good window within this
    nets: dict[str, FullDayNet] = field(default_factory=dict)  # network entries
    trees: dict[str, FullDayTree] = field(default_factory=dict)  # tree rivals (same rows)
    train: TrainSettings | None = None  # which nets train, seeds, phases (None: no networks)
    gap_training: GapTrainingConfig = field(
        default_factory=GapTrainingConfig
    )  # simulated gaps (inputs: gap nets)
    # the hybrid tables: each filler by day and this one at night (None: no hybrid tables)
    night_filler: str | None = "mds"

    def __post_init__(self) -> None:
        unknown = [f for f in self.fillers if f not in FILLERS]
        if unknown or not self.fillers:
            raise ConfigError(
                f"params.yaml: nee_fullday.fillers {list(self.fillers)}: expected some of "
                f"{list(FILLERS)}"
            )
        if self.night_filler is not None and self.night_filler not in self.fillers:
            raise ConfigError(
                f"params.yaml: nee_fullday.night_filler is {self.night_filler!r}; expected one "
                f"of nee_fullday.fillers {list(self.fillers)} or null"
            )
        if not self.splits:
            raise ConfigError("params.yaml: nee_fullday.splits is empty; expected e.g. [test]")
        if self.train is not None and "val" in self.splits:
            raise ConfigError(
                "params.yaml: nee_fullday.splits has val, but the networks stop early on the "
                "validation year: score their gaps only when nee_fullday.train is null"
            )

    @property
    def networks(self) -> tuple[str, ...]:
        """The learned fillers that train (``train.models``: networks and trees)."""
        return tuple(self.train.models) if self.train is not None else ()

    def inputs_of(self, name: str) -> str:
        """``drivers`` or ``gap`` for a network or tree entry."""
        entry = self.nets.get(name) or self.trees.get(name)
        if entry is None:
            raise ConfigError(
                f"params.yaml: nee_fullday.train.models has {name!r}, in neither "
                f"nee_fullday.nets ({sorted(self.nets)}) nor nee_fullday.trees "
                f"({sorted(self.trees)})"
            )
        return entry.inputs

    @property
    def gap_networks(self) -> tuple[str, ...]:
        """The learned fillers of :attr:`networks` with ``inputs: gap``."""
        return tuple(n for n in self.networks if self.inputs_of(n) == "gap")


def prepared_drivers(clean: pd.DataFrame) -> pd.DataFrame:
    """Rg, Tair and VPD gap-filled by MDS per calendar year, as the daytime partitioning gets
    them (:func:`pernn.flux.daytime.fill_drivers`; the NEE uncertainty depends on which NEE is
    hidden, so each filler computes its own)."""
    return daytime.fill_drivers(clean)


def day_flags(table: pd.DataFrame, drivers: pd.DataFrame, cfg: daytime.DaytimeConfig) -> Any:
    """True for daytime half hours: filled Rg above ``rg_day_min`` (4 W m-2) and potential
    radiation > 0, the daytime partitioning's rule."""
    site = site_meta_from_attrs(table.attrs, "<clean table>")
    ts = table[schema.TIMESTAMP_START]
    potrad = potential_radiation_for_intervals(
        ts,
        table[schema.TIMESTAMP_END],
        site.latitude,
        site.longitude,
        site.utc_offset_hours,
        cfg.use_solar_time,
    )
    rg = drivers[schema.SW_IN].to_numpy(np.float64)
    return (rg > cfg.rg_day_min) & (np.asarray(potrad) > 0)


@dataclass(frozen=True)
class Gap:
    gap_id: str
    split: str
    replicate: int
    label: str
    a: int  # first row of the gap in the clean table
    b: int  # one past the last


def index_gaps(table: pd.DataFrame, gaps: pd.DataFrame, splits: Sequence[str]) -> list[Gap]:
    """The gaps of ``splits`` as row ranges of the clean table (which must hold them)."""
    need = {"gap_id", "split", "replicate", "label", "start", "end"}
    missing = sorted(need - set(gaps.columns))
    if missing:
        raise DataError("gaps table", f"missing columns {missing}", expected=str(sorted(need)))
    ts = table[schema.TIMESTAMP_START]
    if not ts.is_monotonic_increasing or ts.duplicated().any():
        raise DataError("clean table", "timestamps not strictly increasing", column=ts.name)
    chosen = gaps[gaps["split"].isin(splits)]
    if chosen.empty:
        raise DataError(
            "gaps table",
            f"no gaps of splits {list(splits)}",
            column="split",
            expected=f"some of {sorted(gaps['split'].unique())}",
        )
    out = []
    for row in chosen.itertuples(index=False):
        a = int(ts.searchsorted(row.start))
        b = int(ts.searchsorted(row.end))  # end: the start of the first row after the gap
        if a >= len(ts) or ts.iloc[a] != row.start:
            raise DataError(
                "gaps table",
                f"gap {row.gap_id} starts at {row.start}, not a row of the clean table",
                column="start",
            )
        out.append(Gap(str(row.gap_id), str(row.split), int(row.replicate), str(row.label), a, b))
    return out


def _hidden(table: pd.DataFrame, gaps: Sequence[Gap]) -> pd.DataFrame:
    out = table.copy()
    col = out.columns.get_loc(schema.NEE)
    for g in gaps:
        out.iloc[g.a : g.b, col] = np.nan
    return out


@dataclass
class LasslopContext:
    """The daytime partitioning refitted with a placement's gaps hidden, at every row of the
    table: ``nee`` (RECO_DT - GPP_DT at the gaps' rows, NaN elsewhere) and, for the
    gap-conditioned networks, the parameters of the neighbouring good windows interpolated as
    the partitioning interpolates their predictions, with the distance in days to the nearer
    window (:func:`~pernn.nee.fullday_model.interpolated_window`; rows of the touched years,
    NaN elsewhere)."""

    nee: NDArray[np.float64]
    params: dict[str, NDArray[np.float64]]
    distance_days: NDArray[np.float64]


def lasslop_context(
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    gaps: Sequence[Gap],
    cfg: daytime.DaytimeConfig,
) -> LasslopContext:
    """Partition the calendar years ``gaps`` touch with their NEE hidden, prepared as the
    ``partition_day_flux`` stage prepares it (filled drivers ``drivers``; the NEE uncertainty
    from the measured NEE of ``clean`` with the gaps hidden)."""
    from pernn.nee.fullday_model import interpolated_window

    hidden = _hidden(drivers, gaps)
    years_all = hidden[schema.TIMESTAMP_START].dt.year.to_numpy()
    touched = sorted({int(y) for g in gaps for y in np.unique(years_all[g.a : g.b])})
    rows = np.flatnonzero(np.isin(years_all, touched))
    part = hidden.iloc[rows].reset_index(drop=True)
    part.attrs = dict(drivers.attrs)
    measured = _hidden(clean, gaps).iloc[rows].reset_index(drop=True)
    part[daytime.NEE_SD] = daytime.nee_uncertainty(measured)
    site = site_meta_from_attrs(drivers.attrs, "<clean table>")
    result = daytime.partition_daytime(part, site, cfg, source="<clean table, gaps hidden>")
    nee = result.table[daytime.RECO_DT].to_numpy() - result.table[daytime.GPP_DT].to_numpy()
    out = np.full(len(drivers), np.nan)
    out[rows] = nee
    mask = np.zeros(len(drivers), dtype=bool)
    for g in gaps:
        mask[g.a : g.b] = True
    out[~mask] = np.nan
    near, dist = interpolated_window(result.table, result.windows)
    params = {}
    for name, v in near.items():
        params[name] = np.full(len(drivers), np.nan)
        params[name][rows] = v
    distance = np.full(len(drivers), np.nan)
    distance[rows] = dist
    return LasslopContext(out, params, distance)


def fill_lasslop(
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    gaps: Sequence[Gap],
    cfg: daytime.DaytimeConfig,
) -> NDArray[np.float64]:
    """``RECO_DT - GPP_DT`` at every row of ``gaps`` (NaN elsewhere), from a daytime
    partitioning of the calendar years the gaps touch with their NEE hidden
    (:func:`lasslop_context`)."""
    return lasslop_context(clean, drivers, gaps, cfg).nee


def fill_mds(clean: pd.DataFrame, gaps: Sequence[Gap], cfg: MDSConfig) -> NDArray[np.float64]:
    """MDS at every row of each gap, with the NEE of all ``gaps`` hidden (a placement's gaps are
    missing together, as for :func:`fill_lasslop`; measured drivers)."""
    hidden = _hidden(clean, gaps)
    out = np.full(len(clean), np.nan)
    for g in gaps:
        targets = np.arange(g.a, g.b, dtype=np.int64)
        values, _ = mds_fill_points(hidden, targets, (g.a, g.b), cfg)
        out[g.a : g.b] = values
    return out


def _metrics(y: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, float]:
    if y.size == 0:
        return {"mae": np.nan, "rmse": np.nan, "bias": np.nan, "r2": np.nan}
    err = p - y
    ss = float(((y - y.mean()) ** 2).sum())
    return {
        "mae": float(np.abs(err).mean()),
        "rmse": float(np.sqrt((err**2).mean())),
        "bias": float(err.mean()),
        "r2": float(1 - (err**2).sum() / ss) if ss > 0 else np.nan,
    }


def score_placement(
    observed: NDArray[np.float64],
    day: NDArray[np.bool_],
    fills: Mapping[str, NDArray[np.float64]],
    gaps: Sequence[Gap],
    night_filler: str | None = None,
) -> list[dict[str, Any]]:
    """One row per (filler, period): metrics on the points every filler covers, and each
    filler's coverage of the measured points. With ``night_filler`` (a key of ``fills``), also
    period ``hybrid``: every filler by day and ``night_filler`` at night, on the same points as
    ``all`` (the filler's day rows and the night filler's night rows of those points)."""
    rows = np.concatenate([np.arange(g.a, g.b) for g in gaps])
    y = observed[rows]
    measured = np.isfinite(y)
    common = measured.copy()
    for p in fills.values():
        common &= np.isfinite(p[rows])
    is_day = day[rows]
    periods: tuple[str, ...] = PERIODS
    if night_filler is not None:
        if night_filler not in fills:
            raise ConfigError(
                f"night filler {night_filler!r} is not among the fills {sorted(fills)}"
            )
        periods = (*PERIODS, HYBRID)
    out = []
    for period in periods:
        if period in ("all", HYBRID):
            sel = np.ones(len(rows), bool)
        else:
            sel = is_day == (period == "day")
        for name, p in fills.items():
            pv = p[rows]
            if period == HYBRID:
                assert night_filler is not None
                pv = np.where(is_day, pv, fills[night_filler][rows])
            n_measured = int((measured & sel).sum())
            covered = int((measured & sel & np.isfinite(pv)).sum())
            m = common & sel
            out.append(
                {
                    "filler": name,
                    "period": period,
                    "n_measured": n_measured,
                    "coverage": covered / n_measured if n_measured else np.nan,
                    "n_scored": int(m.sum()),
                    **_metrics(y[m], pv[m]),
                }
            )
    return out


def evaluate_fullday(
    clean: pd.DataFrame,
    gaps_table: pd.DataFrame,
    cfg: FullDayConfig,
    day_cfg: daytime.DaytimeConfig,
    networks: Mapping[str, NDArray[np.float64]] | None = None,
    drivers: pd.DataFrame | None = None,
    trained: TrainedNetworks | None = None,
) -> pd.DataFrame:
    """Fill and score every (split, length, placement): the long score table. ``networks``:
    static networks' NEE at every row (key ``<name>@<seed>``: a gap's fill is their prediction
    from its drivers); ``trained``: the gap-conditioned networks, which fill each placement
    from its own refit of the daytime physics."""
    if schema.NEE not in clean.columns:
        raise DataError("clean table", "no NEE column", column=schema.NEE)
    gaps = index_gaps(clean, gaps_table, cfg.splits)
    drivers = prepared_drivers(clean) if drivers is None else drivers
    day = day_flags(clean, drivers, day_cfg)
    observed = clean[schema.NEE].to_numpy(np.float64)
    mds_cfg = from_dict(MDSConfig, dict(cfg.mds), where="params.yaml:nee_fullday.mds")
    groups: dict[tuple[str, str, int], list[Gap]] = {}
    for g in gaps:
        groups.setdefault((g.split, g.label, g.replicate), []).append(g)
    rows: list[dict[str, Any]] = []
    for i, ((split, label, rep), members) in enumerate(sorted(groups.items())):
        t0 = time.monotonic()
        fills: dict[str, NDArray[np.float64]] = {}
        if "mds" in cfg.fillers:
            fills["mds"] = fill_mds(clean, members, mds_cfg)
        gap_nets = trained.gap if trained is not None else []
        if "lasslop" in cfg.fillers or gap_nets:
            ctx = lasslop_context(clean, drivers, members, day_cfg)
            if "lasslop" in cfg.fillers:
                fills["lasslop"] = ctx.nee
            if gap_nets:
                from pernn.nee.fullday_gap import predict_gaps

                assert trained is not None and trained.data is not None
                for net in gap_nets:
                    fills[f"{net.name}@{net.seed}"] = predict_gaps(net, trained.data, ctx, members)
        mask = np.zeros(len(clean), dtype=bool)
        for g in members:
            mask[g.a : g.b] = True
        for key, pred in (networks or {}).items():
            fills[key] = np.where(mask, pred, np.nan)
        for r in score_placement(observed, day, fills, members, cfg.night_filler):
            name, _, seed = r["filler"].partition("@")
            r = {**r, "filler": name, "seed": int(seed) if seed else -1}
            rows.append({"split": split, "label": label, "replicate": rep, **r})
        log.info(
            "full day %s %s placement %d: %d gaps filled in %.0f s (%d/%d)",
            split,
            label,
            rep,
            len(members),
            time.monotonic() - t0,
            i + 1,
            len(groups),
        )
    return pd.DataFrame(rows)


def summarise(scores: pd.DataFrame) -> pd.DataFrame:
    """Mean and sd over placements (and a network's seeds) per (split, length, period,
    filler); ``n_scored`` counts each point once (summed over one seed's placements)."""
    keys = ["split", "label", "period", "filler"]
    one_seed = scores[scores["seed"] == scores.groupby("filler")["seed"].transform("min")]
    n = one_seed.groupby(keys, sort=False)["n_scored"].sum()
    g = scores.groupby(keys, sort=False)
    out = g.agg(
        placements=("replicate", "nunique"),
        seeds=("seed", "nunique"),
        coverage=("coverage", "mean"),
        mae=("mae", "mean"),
        mae_sd=("mae", "std"),
        rmse=("rmse", "mean"),
        bias=("bias", "mean"),
        r2=("r2", "mean"),
    )
    out.insert(2, "n_scored", n.reindex(out.index))
    return out.reset_index()


LENGTH_ORDER = ("1d", "1w", "1m", "1q")


def report_markdown(summary: pd.DataFrame, meta: Mapping[str, Any]) -> str:
    """The full-day gap tables: MAE mean ± sd over placements, coverage, scored points."""
    lines = [
        "# Full-day NEE gap-filling: MDS, the daytime physics alone and full-day networks",
        "",
        f"Generated by `dvc repro fullday_nee` at commit {meta['commit']}; site "
        f"{meta['site']}; gaps: `gaps_nee`'s {', '.join(meta['splits'])} placements. "
        "See src/pernn/nee/fullday.py for the method.",
        "",
        "Every filler is scored on the same points (measured NEE inside the gaps where every "
        "filler has a value); coverage is each filler's share of the measured points. "
        "MAE in µmol m-2 s-1, mean ± sd over placements. `lasslop` is the daytime "
        "partitioning's model (Lasslop et al. 2010) refitted with the gaps' NEE hidden.",
        "",
    ]
    trained = meta.get("trained") or {}
    if trained:
        lines += [
            "## Full-day networks",
            "",
            "Trained on the site's temporal split (train years, early stopping on the validation "
            "year; the test years are never seen). `drivers`: static networks of the MDS-filled "
            "Rg, Tair, VPD, potential radiation and time encodings, trained on every half hour of "
            "the training years. `gap`: gap-conditioned networks (src/pernn/nee/fullday_gap.py), "
            "the same drivers plus the daytime physics refitted outside the gap (the nearest "
            "window's parameters, its distance, the physics' NEE), trained on simulated gaps in "
            "the training years. Validation NEE MAE per seed (on the network's own validation "
            "rows: every half hour, or the simulated validation gaps).",
            "",
            "| network | inputs | parameters | training rows | validation MAE per seed |",
            "|---|---|---|---|---|",
        ]
        inputs = meta.get("inputs") or {}
        for name, seeds in trained.items():
            first = next(iter(seeds.values()))
            maes = ", ".join(f"{v['val']['nee_mae']:.3f}" for v in seeds.values())
            n_rows = first.get("n_rows", {}).get("train")
            rows_txt = f"{n_rows:,}" if isinstance(n_rows, int) else "–"
            n_par = int(first["parameters"]["total"])
            par_txt = f"{n_par:,}" if n_par else "– (trees)"
            lines.append(
                f"| {name} | {inputs.get(name, 'drivers')} | {par_txt} | {rows_txt} | {maes} |"
            )
        if meta.get("gap_physics_val_mae") is not None:
            lines += [
                "",
                "On the simulated validation gaps the physics alone (lasslop) has NEE MAE "
                f"{meta['gap_physics_val_mae']:.3f}: the gap-conditioned networks' yardstick.",
            ]
        lines += [""]
    for split in meta["splits"]:
        part = summary[summary["split"] == split]
        labels = [lab for lab in LENGTH_ORDER if lab in set(part["label"])]
        present = set(part["period"])
        for period in [p for p in (*PERIODS, HYBRID) if p in present]:
            if period == HYBRID:
                night = meta.get("night_filler") or "the night filler"
                lines += [
                    f"## {split} gaps, all half hours: each filler by day, {night} at night",
                    "",
                    f"The points of the `all` table; every row takes its filler's values by day "
                    f"and {night}'s at night (so the {night} row is its `all` row). A filler's "
                    "daytime strength with the standard night filler: no choice is made here, "
                    "every filler is shown.",
                    "",
                ]
            else:
                lines += [f"## {split} gaps, {period}", ""]
            head = "| filler | " + " | ".join(labels) + " |"
            lines += [head, "|" + "---|" * (len(labels) + 1)]
            for filler in meta["fillers"]:
                cells = []
                for lab in labels:
                    r = part[
                        (part["label"] == lab)
                        & (part["period"] == period)
                        & (part["filler"] == filler)
                    ]
                    if r.empty:
                        cells.append("–")
                        continue
                    x = r.iloc[0]
                    cells.append(
                        f"{x['mae']:.3f} ± {x['mae_sd']:.3f} "
                        f"(cov {100 * x['coverage']:.0f} %, n {int(x['n_scored'])})"
                    )
                lines.append(f"| {filler} | " + " | ".join(cells) + " |")
            lines += [""]
            winners = []
            for lab in labels:
                r = part[(part["label"] == lab) & (part["period"] == period)]
                if len(r) == len(meta["fillers"]) and r["mae"].notna().all():
                    best = r.loc[r["mae"].idxmin()]
                    winners.append(f"{lab}: {best['filler']}")
            if winners:
                lines += ["Lowest MAE: " + "; ".join(winners) + ".", ""]
            for net in trained:
                verdicts = []
                for rival in ("lasslop", "mds"):
                    wins: list[str] = []
                    losses: list[str] = []
                    for lab in labels:
                        sel = (part["label"] == lab) & (part["period"] == period)
                        m = part[sel].set_index("filler")["mae"]
                        if net in m and rival in m:
                            (wins if m[net] < m[rival] else losses).append(lab)
                    if wins or losses:
                        verdicts.append(
                            f"against {rival} it wins at {', '.join(wins) or 'no length'} and "
                            f"loses at {', '.join(losses) or 'no length'}"
                        )
                if verdicts:
                    lines += [f"{net}: " + "; ".join(verdicts) + " (mean MAE).", ""]
    return "\n".join(lines)


def full_day_data(
    params: Mapping[str, Any],
    cfg: FullDayConfig,
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    day_cfg: daytime.DaytimeConfig,
) -> tuple[daytime.DaytimeResult, FullDayData]:
    """The daytime partitioning of the whole record with its data (per calendar year, so a
    training year's labels depend on that year alone) and the networks' tensors at every row:
    drivers, the site's temporal split, Phase I labels from the nearest window."""
    from pernn.config import get_section
    from pernn.flux.config import SplitDatesConfig
    from pernn.nee import fullday_model as fm

    site = site_meta_from_attrs(clean.attrs, "<clean table>")
    split_cfg: SplitDatesConfig = from_dict(
        SplitDatesConfig,
        dict(get_section(params, f"flux_sites.{site.site_id}.split")),
        where=f"params.yaml:flux_sites.{site.site_id}.split",
    )
    prepared = drivers.copy()
    prepared[daytime.NEE_SD] = daytime.nee_uncertainty(clean)
    part = daytime.partition_daytime(prepared, site, day_cfg, source="<clean table>")
    labels = fm.window_labels(part.table, part.windows, cfg.label_max_days)
    return part, fm.build_data(clean, drivers, split_cfg, labels, day_cfg.use_solar_time)


@dataclass
class TrainedNetworks:
    """What :func:`train_networks` returns: the static networks' NEE at every row
    (``<name>@<seed>``), the gap-conditioned networks (they fill per placement), the all-row
    tensors they predict from, and the per-seed summaries per network."""

    static: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    gap: list[TrainedDayNet | TrainedTree] = field(default_factory=list)
    data: FullDayData | None = None
    summaries: dict[str, Any] = field(default_factory=dict)
    # the physics alone on the gap-conditioned networks' validation rows (their yardstick)
    gap_physics_val_mae: float | None = None


def train_networks(
    params: Mapping[str, Any],
    cfg: FullDayConfig,
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    day_cfg: daytime.DaytimeConfig,
    models_root: Path,
    data_version: str,
) -> TrainedNetworks:
    """Train every network of ``nee_fullday.train.models`` for each seed (MLflow: a parent run
    per network, a nested run per seed; models under ``models_root/<name>/seed_<k>/``); the
    gap-conditioned ones on the simulated gaps of the train and validation years
    (:mod:`pernn.nee.fullday_gap`)."""
    import os

    from pernn.config import get_section
    from pernn.nee import fullday_model as fm
    from pernn.nee.stages import EXPERIMENT, tracker_for
    from pernn.nn.checkpoint import save_model
    from pernn.nn.registry import parameter_table
    from pernn.tracking import Run, git_commit
    from pernn.train import runs

    if cfg.train is None or not cfg.networks:
        return TrainedNetworks()
    site = site_meta_from_attrs(clean.attrs, "<clean table>")
    _, data = full_day_data(params, cfg, clean, drivers, day_cfg)
    gap_data = _gap_data(params, cfg, clean, drivers, day_cfg, data) if cfg.gap_networks else None
    physics = dict(get_section(params, "physics")) if "physics" in params else {}
    tracker = tracker_for(params)
    ctx = runs.RunContext(
        case_study=EXPERIMENT,
        data_version=data_version,
        git_commit=git_commit(),
        dvc_stage=os.environ.get("PERNN_DVC_STAGE", "fullday_nee"),
        extra_tags={"study": "fullday"},
        dataset={"name": f"{site.site_id} full day", "source": "clean", "digest": data_version},
    )
    settings = cfg.train
    result = TrainedNetworks(data=data)
    if gap_data is not None:
        from pernn.nee.fullday_gap import physics_alone_mae

        result.gap_physics_val_mae = physics_alone_mae(gap_data)
        log.info(
            "simulated validation gaps: the physics alone's NEE MAE %.3f (%d rows)",
            result.gap_physics_val_mae,
            len(gap_data.rows("val")[fm.OUTPUT]),
        )
    for name in settings.models:
        rows = gap_data if cfg.inputs_of(name) == "gap" and gap_data is not None else data
        if name in cfg.trees:
            result.summaries[name] = _train_trees(
                name,
                cfg.trees[name],
                rows,
                data,
                settings.seeds,
                models_root,
                tracker,
                ctx,
                result,
            )
            continue
        entry = cfg.nets[name]

        def train(
            seed: int, out: Path, run: Run, name: str = name, entry: Any = entry, rows: Any = rows
        ) -> Any:
            net = fm.train_net(name, entry, rows, settings, physics, seed)
            run.log_history(net.history)
            save_model(
                net.model,
                out / "model.pt",
                entry.net,
                net.problem,
                physics,
                meta={"name": name, "seed": seed, "study": "fullday", "priors": net.priors},
            )
            io.write_csv(pd.DataFrame(net.history), out / "history.csv", index=False)
            if entry.inputs == "gap":
                result.gap.append(net)
            else:
                result.static[f"{name}@{seed}"] = fm.predict_all(net, data)
            return {
                "model": name,
                "seed": seed,
                "parameters": parameter_table(net.model),
                "val": {"nee_mae": net.val_mae},
            }

        def params_for_seed(seed: int, entry: Any = entry) -> dict[str, Any]:
            from pernn.config import flatten

            return flatten(
                {
                    "net": to_dict(entry),
                    "train": settings.loggable(),
                    "seed": seed,
                    "label_max_days": cfg.label_max_days,
                }
            )

        result.summaries[name] = runs.train_seeds(
            name,
            list(settings.seeds),
            models_root / name,
            train,
            tracker,
            ctx,
            {**runs.network_tags(name, entry.net), "study": "fullday"},
            {"entry": to_dict(entry), "train": to_dict(settings.train_config(entry.schedule))},
            params_for_seed,
            {"train": len(rows.rows("train")[fm.OUTPUT]), "val": len(rows.rows("val")[fm.OUTPUT])},
        )
    return result


def _train_trees(
    name: str,
    entry: FullDayTree,
    rows: FullDayData,
    data: FullDayData,
    seeds: Sequence[int],
    models_root: Path,
    tracker: Any,
    ctx: Any,
    result: TrainedNetworks,
) -> dict[str, Any]:
    """A tree rival per seed, on the rows of its inputs (MLflow and folders as the networks)."""
    from pernn.config import flatten
    from pernn.nee import fullday_model as fm
    from pernn.nee import fullday_trees as ft
    from pernn.tracking import Run
    from pernn.train import runs

    def train(seed: int, out: Path, run: Run) -> dict[str, Any]:
        tree = ft.fit_tree(name, entry, rows, seed)
        ft.save_tree(tree, out)
        if entry.inputs == "gap":
            result.gap.append(tree)
        else:
            x = data.tensors["x"].numpy().astype(np.float64)
            result.static[f"{name}@{seed}"] = ft.predict_x(tree, x)
        return {
            "model": name,
            "seed": seed,
            "parameters": {"total": 0},  # as the NEE study's trees
            "best_iteration": tree.model.best_iteration,
            "val": {"nee_mae": tree.val_mae},
        }

    tags = {
        "model": name,
        "family": entry.kind,
        "physics": "none",
        "physics_mode": "none",
        "residual": "no",
        "inputs": entry.inputs,
        "study": "fullday",
    }
    return runs.train_seeds(
        name,
        list(seeds),
        models_root / name,
        train,
        tracker,
        ctx,
        tags,
        {"entry": to_dict(entry)},
        lambda seed: flatten({"tree": to_dict(entry), "seed": seed}),
        {"train": len(rows.rows("train")[fm.OUTPUT]), "val": len(rows.rows("val")[fm.OUTPUT])},
    )


def _gap_data(
    params: Mapping[str, Any],
    cfg: FullDayConfig,
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    day_cfg: daytime.DaytimeConfig,
    data: FullDayData,
) -> FullDayData:
    """The gap-conditioned networks' rows: simulated placements of ``nee_gaps``' lengths and
    counts in the train and validation years, each refitted with its gaps hidden."""
    from pernn.config import get_section
    from pernn.nee import fullday_gap as fg
    from pernn.nee.config import GapsConfig

    gaps_cfg: GapsConfig = from_dict(
        GapsConfig, dict(get_section(params, "nee_gaps")), where="params.yaml:nee_gaps"
    )
    day = day_flags(clean, drivers, day_cfg)
    placements = {
        which: fg.simulated_placements(clean, data.split, day, gaps_cfg, which, cfg.gap_training)
        for which in fg.SPLITS
    }
    return fg.build_gap_data(clean, drivers, data, day_cfg, placements)


def run_fullday(
    params: Mapping[str, Any],
    clean_path: Path,
    gaps_path: Path,
    scores_out: Path,
    metrics_out: Path,
    report_out: Path,
    models_root: Path | None = None,
) -> dict[str, Any]:
    """Stage ``fullday_nee``: train the networks (if any), fill, score, write the score table
    (CSV), the summary (JSON) and the report (Markdown), each atomically."""
    from pernn.config import get_section
    from pernn.tracking import file_digest

    cfg: FullDayConfig = from_dict(
        FullDayConfig, dict(get_section(params, "nee_fullday")), where="params.yaml:nee_fullday"
    )
    day_cfg: daytime.DaytimeConfig = from_dict(
        daytime.DaytimeConfig,
        dict(get_section(params, "partition_day_flux")),
        where="params.yaml:partition_day_flux",
    )
    if cfg.networks and models_root is None:
        raise ConfigError("nee_fullday.train.models are set: the stage needs --models")
    clean = io.read_parquet(clean_path)
    gaps_table = io.read_parquet(gaps_path)
    index_gaps(clean, gaps_table, cfg.splits)  # bad gaps fail before any training
    t0 = time.monotonic()
    drivers = prepared_drivers(clean)
    # the models folder appears only with the other outputs (a failed run leaves no part of it)
    models = io.atomic_dir(models_root) if models_root is not None else contextlib.nullcontext()
    with models as root:
        trained = train_networks(
            params, cfg, clean, drivers, day_cfg, Path(root or "."), file_digest(clean_path)
        )
        t_train = time.monotonic() - t0
        scores = evaluate_fullday(
            clean, gaps_table, cfg, day_cfg, trained.static, drivers, trained
        )
        summary = summarise(scores)
        result = _write_outputs(
            cfg,
            clean,
            clean_path,
            scores,
            summary,
            trained.summaries,
            trained.gap_physics_val_mae,
            t0,
            t_train,
            scores_out,
            metrics_out,
            report_out,
        )
    return result


def _write_outputs(
    cfg: FullDayConfig,
    clean: pd.DataFrame,
    clean_path: Path,
    scores: pd.DataFrame,
    summary: pd.DataFrame,
    trained: Mapping[str, Any],
    gap_physics_val_mae: float | None,
    t0: float,
    t_train: float,
    scores_out: Path,
    metrics_out: Path,
    report_out: Path,
) -> dict[str, Any]:
    from pernn.tracking import git_commit

    site = site_meta_from_attrs(clean.attrs, clean_path)
    meta = {
        "commit": git_commit(),
        "site": site.site_id,
        "splits": list(cfg.splits),
        "fillers": [*cfg.fillers, *cfg.networks],
        "trained": trained,
        "inputs": {name: cfg.inputs_of(name) for name in cfg.networks},
        "gap_physics_val_mae": gap_physics_val_mae,
        "night_filler": cfg.night_filler,
    }
    io.write_csv(scores, scores_out, index=False, stable_floats=True)
    result = {
        "config": to_dict(cfg),
        "site": site.site_id,
        "seconds": time.monotonic() - t0,
        "train_seconds": t_train,
        "gap_physics_val_mae": gap_physics_val_mae,
        "networks": {
            name: {
                s: {
                    "inputs": cfg.inputs_of(name),
                    "val_nee_mae": v["val"]["nee_mae"],
                    "parameters": v["parameters"]["total"],
                    "n_rows": v["n_rows"],
                }
                for s, v in seeds.items()
            }
            for name, seeds in trained.items()
        },
        "summary": summary.to_dict(orient="records"),
    }
    io.write_json(result, metrics_out, float_digits=6)
    io.write_text(report_markdown(summary, meta) + "\n", report_out)
    return result

"""Annual NEE, GPP and Reco of the full-day gap-fillers with their uncertainty (stage
``annual_nee``, reports/annual.md; issue 14 item 4).

For every calendar year of the site's test split (the full-day networks never trained on it),
from the year's first measured NEE to its end (as the daytime partitioning's annual sums and
REddyProc's): the measured half hours are kept and every missing one (the site's real gaps and
the QC/u* rejections) is filled by each filler, then summed (g C m-2; µmol m-2 s-1 x 1800 s x
12.011e-6 g C per µmol):

- ``mds``: REddyProc-style MDS of the year alone (``sMDSGapFill(FillAll = TRUE)``); its random
  uncertainty as REddyProc's ``aggUncertainty`` (the donors' sd ``NEE_fsd`` over the measured
  half hours, the effective number of observations of the autocorrelated residuals:
  :func:`pernn.nee.gapfill.random_sum_sd`). MDS gives NEE only.
- ``lasslop``: the daytime partitioning of the record (Lasslop et al. 2010; the standard
  daytime method): gaps filled with ``RECO_DT - GPP_DT``; GPP and Reco its GPP_DT and RECO_DT
  sums. No uncertainty (REddyProc's bootstrap of the window fits is not implemented here).
- each network and tree of ``nee_fullday.train.models`` (``models/nee_fullday/<name>/seed_<k>/``),
  per seed and as the mean ± sd over its seeds (the spread of training randomness only: a
  lower bound of the model's uncertainty). Gap-conditioned networks read the partitioning of
  the record as they read the refit in a test gap (at a real gap its NEE is missing anyway).
  Networks with the ``lasslop`` block also give GPP and Reco: the block's two terms with the
  network's parameters at every half hour (a residual block's correction is in NEE only).

There is no truth for the sums (the gaps are real): reports/fullday.md scores the fillers on
artificial gaps; this table shows what each filler's choice does to the annual budget.
"""

from __future__ import annotations

import logging
import math
import pickle
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from numpy.typing import NDArray

from pernn import io, schema
from pernn.config import from_dict
from pernn.errors import ConfigError, DataError
from pernn.flux import daytime
from pernn.flux.daytime import C_G_PER_UMOL

log = logging.getLogger(__name__)

STEP_S = schema.STEP_MINUTES * 60.0
FLUXES = ("nee_f", "gpp", "reco")
NO_SEED = "-"  # the seed column of a filler without seeds (MDS, the partitioning)
SHOWN = (NO_SEED, "mean")  # the rows of the report


@dataclass(frozen=True)
class AnnualConfig:
    """Section ``nee_annual`` of params.yaml."""

    splits: tuple[str, ...] = ("test",)  # a year is summed if all its rows lie in these splits

    def __post_init__(self) -> None:
        unknown = [s for s in self.splits if s not in ("train", "val", "test")]
        if unknown or not self.splits:
            raise ConfigError(
                f"params.yaml: nee_annual.splits is {list(self.splits)}; expected some of "
                "train, val, test"
            )


def year_rows(
    clean: pd.DataFrame, split: NDArray[np.object_], splits: Sequence[str]
) -> dict[int, NDArray[np.int64]]:
    """Per calendar year whose rows all lie in ``splits``: its rows from the first measured
    NEE on (a year without any measured NEE is left out)."""
    years = clean[schema.TIMESTAMP_START].dt.year.to_numpy()
    nee = clean[schema.NEE].to_numpy(np.float64)
    out = {}
    for year in np.unique(years):
        rows = np.flatnonzero(years == year)
        if not np.isin(split[rows], list(splits)).all():
            continue
        measured = rows[np.isfinite(nee[rows])]
        if measured.size == 0:
            log.warning("%d: no measured NEE, no annual sum", year)
            continue
        out[int(year)] = rows[rows >= measured[0]]
    return out


def _gc(v: NDArray[np.float64]) -> float:
    ok = np.isfinite(v)
    return float(v[ok].sum() * STEP_S * C_G_PER_UMOL) if ok.any() else math.nan


def _record(
    year: int,
    filler: str,
    seed: str,
    nee: NDArray[np.float64],
    fill: NDArray[np.float64],
    gpp: NDArray[np.float64] | None = None,
    reco: NDArray[np.float64] | None = None,
    nee_sd: float = math.nan,
    method: str = "",
) -> dict[str, Any]:
    """One filler's sums over one year's rows (``nee``: measured, NaN in gaps; ``fill``: the
    filler's NEE at the same rows)."""
    gap = ~np.isfinite(nee)
    nee_f = np.where(gap, fill, nee)
    return {
        "year": year,
        "filler": filler,
        "seed": seed,
        "nee_f_gc": _gc(nee_f),
        "nee_f_sd_gc": nee_sd,
        "gpp_gc": _gc(gpp) if gpp is not None else math.nan,
        "gpp_sd_gc": math.nan,
        "reco_gc": _gc(reco) if reco is not None else math.nan,
        "reco_sd_gc": math.nan,
        "uncertainty": method,
        "half_hours": int(nee.size),
        "measured": int((~gap).sum()),
        "unfilled": int((gap & ~np.isfinite(fill)).sum()),
    }


def mds_sums(clean: pd.DataFrame, year: int, rows: NDArray[np.int64], mds: Any) -> dict[str, Any]:
    """MDS of the calendar year alone, summed over ``rows``, with its random uncertainty."""
    from pernn.baselines.mds import mds_fill_all
    from pernn.nee.gapfill import random_sum_sd

    years = clean[schema.TIMESTAMP_START].dt.year.to_numpy()
    cal = np.flatnonzero(years == year)
    every = mds_fill_all(clean.iloc[cal].reset_index(drop=True), mds)
    at = rows - cal[0]
    nee = clean[schema.NEE].to_numpy(np.float64)[rows]
    sd, n_eff = random_sum_sd(nee, every.nee_fall[at], every.nee_fsd[at], STEP_S)
    return _record(
        year,
        "mds",
        NO_SEED,
        nee,
        every.nee_fall[at],
        nee_sd=sd,
        method=f"random (REddyProc aggUncertainty, n_eff {n_eff:,.0f})",
    )


@dataclass
class LoadedNet:
    name: str
    seed: int
    inputs: str
    model: Any  # PhysicsEncodedNet
    # a static network's site priors (pernn.nee.fullday_model.SITE_PRIORS), saved with it
    priors: Mapping[str, float] = field(default_factory=dict)


def load_networks(
    models_root: Path, names: Sequence[str], inputs: Mapping[str, str]
) -> list[LoadedNet]:
    """Every ``models_root/<name>/seed_<k>/model.pt`` (a network) or ``model.joblib`` (a tree)
    of ``names`` (a filler without a saved seed is an error naming the folder)."""
    from pernn.baselines.trees import TreeRegressor
    from pernn.nee import fullday_model as fm
    from pernn.nn.checkpoint import load_model

    out = []
    for name in names:
        folder = Path(models_root) / name
        files = sorted(
            [*folder.glob("seed_*/model.pt"), *folder.glob("seed_*/model.joblib")],
            key=lambda p: int(p.parent.name.removeprefix("seed_")),
        )
        if not files:
            raise DataError(
                folder,
                "no trained seed",
                expected=f"{name}/seed_<k>/model.pt or model.joblib (stage fullday_nee)",
            )
        for f in files:
            saved: Any = {}
            model: Any
            try:
                if f.suffix == ".joblib":
                    model = TreeRegressor.load(f)
                else:
                    model, info = load_model(f)
                    saved = info["meta"].get("priors", {})
            except (
                OSError,
                ValueError,
                RuntimeError,
                KeyError,
                EOFError,
                pickle.UnpicklingError,
            ) as exc:
                raise DataError(f, f"not a loadable model: {exc}") from None
            priors = fm.checked_priors(saved, str(f))
            missing = fm.missing_priors(model, priors)
            if missing:
                raise DataError(
                    f,
                    f"the network reads the site priors {missing}, which its file does not hold",
                    expected="meta 'priors' as stage fullday_nee saves them",
                )
            seed = int(f.parent.name.removeprefix("seed_"))
            out.append(LoadedNet(name, seed, inputs[name], model, priors))
    return out


def _components(
    model: Any, pred: Mapping[str, NDArray[np.float64]], data: Any, rows: NDArray[np.int64]
) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """GPP and Reco of a network with the ``lasslop`` block at ``rows`` (None without it)."""
    from pernn.nn.physics import LasslopNEE

    block = getattr(model, "physics", None)
    if not isinstance(block, LasslopNEE) or not all(k in pred for k in ("alpha", "rb")):
        return None, None
    idx = torch.as_tensor(rows)

    def t(key: str) -> torch.Tensor:
        return torch.as_tensor(pred[key])

    env = {k: data.tensors[k][idx].to(torch.float64).ravel() for k in ("rg", "vpd", "ta_k")}
    with torch.inference_mode():
        gpp = block.gpp(t("alpha"), t("beta0"), t("k"), env["rg"], env["vpd"])
        reco = block.reco(t("rb"), t("e0"), env["ta_k"])
    return gpp.numpy().astype(np.float64), reco.numpy().astype(np.float64)


def filler_outputs(
    net: LoadedNet, data: Any, ctx: Any, rows: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """One network's or tree's NEE at ``rows`` of ``data`` (the full-day tensors; NaN where it
    gives none) and, for a network with the ``lasslop`` block, its GPP and Reco there (else
    None). Gap-conditioned ones read the partitioning ``ctx`` (a
    :class:`~pernn.nee.fullday.LasslopContext`) as they read a test gap's refit."""
    from pernn.baselines.trees import TreeRegressor
    from pernn.nee import fullday_gap as fg
    from pernn.nee import fullday_model as fm
    from pernn.nee.fullday_trees import predict_x
    from pernn.train.loop import predict

    if net.inputs == "gap":
        pred = fg.predict_rows(net.model, data, ctx, rows)
    elif isinstance(net.model, TreeRegressor):
        x = data.tensors["x"][torch.as_tensor(rows)].numpy().astype(np.float64)
        pred = {fm.OUTPUT: predict_x(net.model, x)}
    else:
        idx = torch.as_tensor(rows)
        batch = fm.with_priors({k: data.tensors[k][idx] for k in ("x", *fm.CONTEXT)}, net.priors)
        pred = {
            k: v.numpy().ravel().astype(np.float64)
            for k, v in predict(net.model, batch).items()
            if v.ndim == 2 and v.shape[1] == 1
        }
    fill = pred.get(fm.OUTPUT, np.full(rows.size, np.nan))
    gpp, reco = _components(net.model, pred, data, rows)
    return fill, gpp, reco


def network_sums(
    nets: Sequence[LoadedNet],
    data: Any,
    ctx: Any,
    year: int,
    rows: NDArray[np.int64],
    nee: NDArray[np.float64],
) -> list[dict[str, Any]]:
    """Per network and seed, then the mean ± sd over each network's seeds."""
    per: dict[str, list[dict[str, Any]]] = {}
    for net in nets:
        fill, gpp, reco = filler_outputs(net, data, ctx, rows)
        per.setdefault(net.name, []).append(
            _record(year, net.name, str(net.seed), nee, fill, gpp, reco)
        )
    out = []
    for recs in per.values():
        out += recs
        mean = dict(recs[0], seed="mean", uncertainty=f"sd over {len(recs)} seeds")
        for flux in FLUXES:
            v = np.array([r[f"{flux}_gc"] for r in recs], dtype=np.float64)
            mean[f"{flux}_gc"] = float(v.mean()) if np.isfinite(v).all() else math.nan
            mean[f"{flux}_sd_gc"] = float(v.std(ddof=1)) if len(v) > 1 else math.nan
        mean["unfilled"] = max(r["unfilled"] for r in recs)
        out.append(mean)
    return out


@dataclass
class AnnualInputs:
    """What the sums need: the configuration, the partitioning of the record (GPP_DT,
    RECO_DT, the gap-conditioned networks' context), the networks' tensors and the networks."""

    cfg: AnnualConfig
    mds: Any  # MDSConfig
    data: Any  # FullDayData
    ctx: Any  # LasslopContext of the record
    gpp_dt: NDArray[np.float64]
    reco_dt: NDArray[np.float64]
    nets: list[LoadedNet]


def prepare(
    params: Mapping[str, Any], clean: pd.DataFrame, models_root: Path | None
) -> AnnualInputs:
    from pernn.baselines.mds import MDSConfig
    from pernn.config import get_section
    from pernn.nee import fullday as fd
    from pernn.nee import fullday_model as fm

    cfg = from_dict(
        AnnualConfig, dict(params.get("nee_annual") or {}), where="params.yaml:nee_annual"
    )
    full: fd.FullDayConfig = from_dict(
        fd.FullDayConfig, dict(get_section(params, "nee_fullday")), where="params.yaml:nee_fullday"
    )
    day_cfg: daytime.DaytimeConfig = from_dict(
        daytime.DaytimeConfig,
        dict(get_section(params, "partition_day_flux")),
        where="params.yaml:partition_day_flux",
    )
    mds = from_dict(MDSConfig, dict(full.mds), where="params.yaml:nee_fullday.mds")
    if full.networks and models_root is None:
        raise ConfigError("nee_fullday.train.models are set: the stage needs --models")
    nets = (
        load_networks(models_root, full.networks, {n: full.inputs_of(n) for n in full.networks})
        if models_root is not None and full.networks
        else []
    )
    drivers = fd.prepared_drivers(clean)
    part, data = fd.full_day_data(params, full, clean, drivers, day_cfg)
    if len(part.table) != len(clean):
        raise DataError("<daytime partitioning>", f"{len(part.table)} rows for {len(clean)}")
    gpp_dt = part.table[daytime.GPP_DT].to_numpy(np.float64)
    reco_dt = part.table[daytime.RECO_DT].to_numpy(np.float64)
    near, distance = fm.interpolated_window(part.table, part.windows)
    ctx = fd.LasslopContext(reco_dt - gpp_dt, near, distance)
    return AnnualInputs(cfg, mds, data, ctx, gpp_dt, reco_dt, nets)


def annual_table(
    params: Mapping[str, Any], clean: pd.DataFrame, models_root: Path | None
) -> pd.DataFrame:
    """The long table: one row per (year, filler, seed), the networks' means as seed
    ``mean``."""
    inp = prepare(params, clean, models_root)
    years = year_rows(clean, inp.data.split, inp.cfg.splits)
    if not years:
        raise DataError(
            "<clean table>",
            f"no calendar year lies wholly in the splits {list(inp.cfg.splits)}",
            expected="nee_annual.splits covering at least one whole year",
        )
    nee_all = clean[schema.NEE].to_numpy(np.float64)
    dt_nee = inp.reco_dt - inp.gpp_dt
    out: list[dict[str, Any]] = []
    for year, rows in years.items():
        t0 = time.monotonic()
        nee = nee_all[rows]
        out.append(mds_sums(clean, year, rows, inp.mds))
        out.append(
            _record(
                year, "lasslop", NO_SEED, nee, dt_nee[rows], inp.gpp_dt[rows], inp.reco_dt[rows]
            )
        )
        out += network_sums(inp.nets, inp.data, inp.ctx, year, rows, nee)
        log.info(
            "%d: %d half hours, %d measured, summed in %.1f s",
            year,
            rows.size,
            int(np.isfinite(nee).sum()),
            time.monotonic() - t0,
        )
    return pd.DataFrame(out)


def _pm(v: float, sd: float, digits: int = 0) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:,.{digits}f}" + (f" ± {sd:,.{digits}f}" if math.isfinite(sd) else "")


def report_markdown(table: pd.DataFrame, meta: Mapping[str, Any]) -> str:
    lines = [
        "# Annual NEE, GPP and Reco of the full-day gap-fillers",
        "",
        f"Generated by `dvc repro annual_nee` at commit {meta['commit']}; site {meta['site']}; "
        f"years wholly in the {', '.join(meta['splits'])} split (the full-day networks never "
        "trained on them), each from its first measured NEE. Measured half hours are kept, "
        "every missing one is filled by the filler; g C m-2. Uncertainty: MDS, its random "
        "error as REddyProc's aggUncertainty (donor sd, effective number of observations); "
        "networks, the sd of the sum over their seeds (training randomness only, a lower "
        "bound); the daytime partitioning (`lasslop`), none here. GPP and Reco: the "
        "partitioning's GPP_DT and RECO_DT, and for the networks with the `lasslop` block its "
        "two terms with the network's parameters (a residual block's correction is in NEE "
        "only). There is no truth for these sums (real gaps): the gap tables of "
        "reports/fullday.md score the fillers; this shows what a filler's choice does to the "
        "budget. Δ MDS: the filler's NEE_f sum minus MDS's.",
        "",
    ]
    shown = table[table["seed"].isin(SHOWN)]
    for year, part in shown.groupby("year", sort=True):
        mds = part[part["filler"] == "mds"]["nee_f_gc"]
        base = float(mds.iloc[0]) if len(mds) else math.nan
        first = part.iloc[0]
        lines += [
            f"## {year}",
            "",
            f"{first['half_hours']:,} half hours, {first['measured']:,} with measured NEE "
            f"({100 * first['measured'] / first['half_hours']:.0f} %).",
            "",
            "| filler | NEE_f | Δ MDS | GPP | Reco | unfilled half hours |",
            "|---|---|---|---|---|---|",
        ]
        for _, r in part.iterrows():
            delta = r["nee_f_gc"] - base
            shown_delta = (
                "–" if r["filler"] == "mds" or not math.isfinite(delta) else f"{delta:+,.0f}"
            )
            lines.append(
                f"| {r['filler']} | {_pm(r['nee_f_gc'], r['nee_f_sd_gc'])} | {shown_delta} | "
                f"{_pm(r['gpp_gc'], r['gpp_sd_gc'])} | {_pm(r['reco_gc'], r['reco_sd_gc'])} | "
                f"{r['unfilled']:,} |"
            )
        lines.append("")
    return "\n".join(lines)


def run_annual(
    params: Mapping[str, Any],
    clean_path: Path,
    models_root: Path | None,
    table_out: Path,
    metrics_out: Path,
    report_out: Path,
) -> dict[str, Any]:
    """Stage ``annual_nee``: the long table (CSV), a summary (JSON) and the report
    (Markdown), each written atomically after everything was computed."""
    from pernn.flux.readers import site_meta_from_attrs
    from pernn.tracking import git_commit

    t0 = time.monotonic()
    clean = io.read_parquet(clean_path)
    if schema.NEE not in clean.columns:
        raise DataError(clean_path, "no NEE column", column=schema.NEE)
    table = annual_table(params, clean, models_root)
    cfg = from_dict(
        AnnualConfig, dict(params.get("nee_annual") or {}), where="params.yaml:nee_annual"
    )
    site = site_meta_from_attrs(clean.attrs, str(clean_path))
    meta = {"commit": git_commit(), "site": site.site_id, "splits": list(cfg.splits)}
    summary: dict[str, Any] = {"site": site.site_id, "seconds": time.monotonic() - t0, "years": {}}
    for _, r in table[table["seed"].isin(SHOWN)].iterrows():
        summary["years"].setdefault(str(r["year"]), {})[r["filler"]] = {
            k: (None if not math.isfinite(float(r[k])) else float(r[k]))
            for k in ("nee_f_gc", "nee_f_sd_gc", "gpp_gc", "gpp_sd_gc", "reco_gc", "reco_sd_gc")
        }
    text = report_markdown(table, meta)
    io.write_csv(table, table_out, index=False, stable_floats=True)
    io.write_json(summary, metrics_out)
    io.write_text(text, report_out)
    return summary

"""``pernn gapfill``: gap-filled NEE for every half hour of a flux user's own file, split into
Reco and GPP (night-time and daytime methods), with annual sums (docs/gapfill.md).

Every step is the project's library code, composed in REddyProc's order:

1. read the file in any format the ingest reads (:func:`pernn.flux.readers.read_flux_file`;
   plain, ``.gz`` or ``.zip``), validate it (:mod:`pernn.flux.validate`, critical checks stop
   the run) and clean it (:mod:`pernn.flux.clean`: regular grid, QC flags, ...);
2. per calendar year (a stub year shorter than one E0 window goes with its neighbour, as in
   the night-time partitioning): the drivers Tair, VPD and Rg gap-filled by MDS, each from its
   own donors (REddyProc ``sMDSGapFill(FillAll = FALSE)``: Tair and VPD by Rg-only look-up
   tables and the mean diurnal course, Rg by the mean diurnal course), then NEE by MDS with
   ``FillAll = TRUE`` (:func:`pernn.baselines.mds.mds_fill_all`: ``NEE_f``, ``NEE_fsd``);
   the look-up tables of NEE use the original drivers, as REddyProc does;
3. night-time partitioning (:func:`pernn.flux.partition.partition_nee`: E0 and rb fitted on
   measured NEE and Tair), with Reco evaluated at the gap-filled Tair so every half hour has
   one (``RECO_NT``; ``GPP_NT = RECO_NT - NEE_f``, REddyProc's ``GPP_f``);
4. daytime partitioning (:func:`pernn.flux.daytime.partition_daytime`, Lasslop et al. 2010) on
   the filled drivers with ``NEE_fsd`` as the NEE uncertainty (``RECO_DT``, ``GPP_DT``);
5. optionally a trained night-time network's own Lloyd-Taylor respiration (``RECO_PERNN``,
   the mean over its seeds; :mod:`pernn.nee.predictors`) at night, where it was trained (by
   day its radiation and hour inputs lie outside its training data), compared with the
   measured night NEE and the partitionings' Reco in the summary (:func:`night_check`);
6. optionally a trained full-day network (:mod:`pernn.nee.gapfill_day`): its NEE at every
   half hour (``NEE_PERNN``), NEE with the measured half hours kept and the rest filled by it
   (``NEE_PERNN_f``; MDS's ``NEE_f`` where it gives none), and with the ``lasslop`` block its
   GPP and Reco (``GPP_PERNN_DT``, ``RECO_PERNN_DT``).

Quality flags follow REddyProc: ``0`` measured; MDS ``1``-``3`` by method and window (look-up
table on Rg, Tair and VPD: 1 up to ±7 days, 2 up to ±28, else 3; on Rg only: 1 up to ±7, 2 up
to ±14, else 3; mean diurnal course: 1 the same day, 2 up to ±2 days, else 3).

Annual sums are ``sum(x * step * 12.011e-6)`` in g C m-2 over the half hours of a year; the
random uncertainty of the NEE sum is REddyProc's (vignette ``aggUncertainty``): the MDS
``NEE_fsd`` of the measured half hours, aggregated with the effective number of observations
of the autocorrelated model-data residuals (:func:`random_sum_sd`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pickle
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import io, progress, schema
from pernn.baselines.mds import MDSConfig, mds_fill_all, mds_fill_missing
from pernn.checks import raise_on_critical
from pernn.config import PROJECT_ROOT, from_dict, get_section, load_params
from pernn.errors import ConfigError, DataError
from pernn.flux import clean as clean_mod
from pernn.flux import lloyd_taylor as lt
from pernn.flux import readers
from pernn.flux.config import (
    CleanConfig,
    FeaturesConfig,
    GenericCsvOptions,
    IngestConfig,
    ReaderFormat,
    SiteConfig,
    SiteMetaConfig,
    SourceConfig,
    SplitDatesConfig,
    ValidateConfig,
)
from pernn.flux.daytime import C_G_PER_UMOL, GPP_DT, NEE_SD, RECO_DT, DaytimeConfig
from pernn.flux.daytime import partition_daytime as daytime_partition
from pernn.flux.features import add_time_features
from pernn.flux.partition import _year_groups, partition_nee
from pernn.flux.partition_config import PartitionConfig
from pernn.nee.gapfill_day import DayFill, DayModel, day_model_fill, seed_sum_sd

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
FORMATS: tuple[str, ...] = get_args(ReaderFormat)
DRIVERS = {"TA": schema.TA, "VPD": schema.VPD, "SW_IN": schema.SW_IN}  # output name -> column
DEFAULT_MODEL = Path("models/nee/pernn_met")  # the night-time PERNN on meteorology only
MISSING = -9999  # the FLUXNET missing code, written for every missing value
STAMP = "%Y%m%d%H%M"  # TIMESTAMP_START / TIMESTAMP_END, local standard time
DEFAULT_COLUMNS: dict[str, readers.Candidates] = {
    "ameriflux_base": readers.AMERIFLUX_COLUMNS,
    "europe_fluxdata": readers.EUROPE_FLUXDATA_COLUMNS,
    "fluxnet2015": readers.FLUXNET2015_COLUMNS,
    "reddyproc": readers.REDDYPROC_COLUMNS,
    "generic_csv": {},
}
REQUIRED_SITE_KEYS = {
    "site_id": "--site-id",
    "format": "--format",
    "latitude": "--lat",
    "longitude": "--lon",
    "utc_offset_hours": "--utc-offset",
}


# --------------------------------------------------------------------------------------------
# site metadata and settings


@dataclass(frozen=True)
class SiteSpec:
    """A user's file described: the keys of the small site YAML (``--meta``), each of the
    first five also a command-line flag. ``columns``, ``units``, ``tau_sign`` and
    ``reader_options`` are those of a ``flux_sites`` entry (docs/flux.md)."""

    site_id: str
    format: ReaderFormat
    latitude: float  # degrees north
    longitude: float  # degrees east
    utc_offset_hours: float  # local standard time = UTC + offset (no daylight saving)
    elevation_m: float | None = None
    step_minutes: int = schema.STEP_MINUTES
    columns: dict[str, str] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    tau_sign: int = 1
    reader_options: GenericCsvOptions | None = None

    def __post_init__(self) -> None:
        bounds = {
            "latitude": (self.latitude, -90.0, 90.0),
            "longitude": (self.longitude, -180.0, 180.0),
            "utc_offset_hours": (self.utc_offset_hours, -12.0, 14.0),
        }
        for key, (value, lo, hi) in bounds.items():
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConfigError(f"site {key} is {value}; expected {lo:g} .. {hi:g}")
        if self.step_minutes != schema.STEP_MINUTES:
            raise ConfigError(
                f"site step_minutes is {self.step_minutes}; only half-hourly files (30) can be "
                "gap-filled (the MDS windows count half hours, as REddyProc's)"
            )

    def site_config(self, path: Path) -> SiteConfig:
        """The ``flux_sites``-style entry the readers take (source: the file itself)."""
        return SiteConfig(
            format=self.format,
            file=path.name,
            source=SourceConfig(path=path),
            meta=SiteMetaConfig(
                self.latitude, self.longitude, self.utc_offset_hours, self.elevation_m
            ),
            split=SplitDatesConfig(by="none"),
            step_minutes=self.step_minutes,
            columns=dict(self.columns),
            units=dict(self.units),
            tau_sign=self.tau_sign,
            reader_options=self.reader_options,
        )

    def meta(self) -> schema.SiteMeta:
        return schema.SiteMeta(
            self.site_id, self.latitude, self.longitude, self.utc_offset_hours, self.elevation_m
        )


def sniff_file_format(path: Path) -> str | None:
    """The format a file's header says (:func:`pernn.flux.readers.sniff_format` on each of its
    first 50 lines, split at commas, tabs, semicolons or blanks); None when none fits."""
    lines = readers.read_text(path).split("\n", 50)[:50]
    for line in lines:
        for sep in (",", "\t", ";", None):
            fields = [f.strip().strip('"') for f in line.split(sep)]
            fmt = readers.sniff_format(fields)
            if fmt is not None:
                return fmt
    return None


def load_site(meta_yaml: Path | None = None, sniff: Path | None = None, **flags: Any) -> SiteSpec:
    """The site of a run: the YAML's keys (if given), each overridden by a flag that is not
    None; without a format, the one ``sniff``'s header says. A missing key or an unknown
    format is a :class:`ConfigError` saying which flag or YAML key supplies it."""
    data: dict[str, Any] = {}
    where = "gapfill site"
    if meta_yaml is not None:
        where = str(meta_yaml)
        try:
            import yaml

            loaded = yaml.safe_load(Path(meta_yaml).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{meta_yaml}: site file not found") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{meta_yaml}: not valid YAML: {exc}") from None
        if not isinstance(loaded, dict):
            raise ConfigError(f"{meta_yaml}: expected a mapping of site keys")
        data.update(loaded)
    data.update({k: v for k, v in flags.items() if v is not None})
    if data.get("format") is None and sniff is not None:
        data["format"] = sniff_file_format(sniff)
        if data["format"] is not None:
            log.info("%s: format %s (from its header)", sniff.name, data["format"])
    missing = [k for k in REQUIRED_SITE_KEYS if data.get(k) is None]
    if missing:
        how = ", ".join(f"{k} ({REQUIRED_SITE_KEYS[k]} or {k}: in --meta)" for k in missing)
        raise ConfigError(f"site metadata missing: {how}")
    if data["format"] not in FORMATS:
        raise ConfigError(
            f"unknown format {data['format']!r}; expected one of {', '.join(FORMATS)}"
        )
    return from_dict(SiteSpec, data, where=where)


@dataclass(frozen=True)
class GapfillSettings:
    """What each step runs with: the flux stages' params.yaml sections (:meth:`from_params`),
    with VPD required too (MDS and the daytime method need it). ``daytime`` False skips the
    daytime partitioning (the slowest step: about 0.6 s per 1000 half hours)."""

    ingest: IngestConfig = field(default_factory=IngestConfig)
    validate: ValidateConfig = field(default_factory=ValidateConfig)
    clean: CleanConfig = field(default_factory=CleanConfig)
    partition: PartitionConfig = field(default_factory=PartitionConfig)
    daytime_cfg: DaytimeConfig = field(default_factory=DaytimeConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    mds: MDSConfig = field(default_factory=MDSConfig)
    daytime: bool = True
    anchor_iterations: int = 5  # fixed-point steps of a network's Reco (evaluate_nee)

    def __post_init__(self) -> None:
        for name in ("ingest", "validate"):
            cfg = getattr(self, name)
            if schema.VPD not in cfg.required_columns:
                required = (*cfg.required_columns, schema.VPD)
                object.__setattr__(self, name, dataclasses.replace(cfg, required_columns=required))

    @classmethod
    def from_params(cls, params: Mapping[str, Any] | None = None, **kw: Any) -> GapfillSettings:
        """The sections ``ingest_flux``, ``validate_flux``, ``clean_flux``, ``partition_flux``,
        ``partition_day_flux``, ``features_flux`` and ``evaluate_nee.anchor_iterations``."""
        params = params if params is not None else load_params()

        def section(name: str, cls_: type[Any]) -> Any:
            return from_dict(cls_, get_section(params, name) or {}, where=name)

        evaluate = params.get("evaluate_nee") or {}
        return cls(
            ingest=section("ingest_flux", IngestConfig),
            validate=section("validate_flux", ValidateConfig),
            clean=section("clean_flux", CleanConfig),
            partition=section("partition_flux", PartitionConfig),
            daytime_cfg=section("partition_day_flux", DaytimeConfig),
            features=section("features_flux", FeaturesConfig),
            anchor_iterations=int(evaluate.get("anchor_iterations", 5)),
            **kw,
        )


# --------------------------------------------------------------------------------------------
# the network's Reco


@dataclass(frozen=True)
class RecoModel:
    """A trained night-time network with E0 and rb heads, every seed found: its drivers
    (``nee_data`` feature set of its ``nee_models`` entry) and the training mean of NEE_t
    (the start of the Reco fixed point)."""

    name: str
    path: Path
    predictors: tuple[Any, ...]
    features: tuple[str, ...]
    nee_mean: float
    site: str = ""  # where it was trained (nee_data.site)


def load_reco_model(path: Path, params: Mapping[str, Any] | None = None) -> RecoModel:
    """``models/nee/<name>`` (every ``seed_<k>/model.pt``) or one ``.../seed_<k>``; its
    drivers come from params.yaml (``nee_models.<name>.features``). A model that cannot give
    a respiration estimate, or whose drivers params.yaml does not describe, is an error."""
    from pernn.nee import config as nc
    from pernn.nee.predictors import NeuralPredictor
    from pernn.nn.checkpoint import load_model

    path = Path(path)
    if (path / "model.pt").is_file():
        files, name = [path / "model.pt"], path.parent.name
    else:
        files, name = sorted(path.glob("seed_*/model.pt")), path.name
    if not files:
        raise DataError(
            path, "no trained model here", expected="models/nee/<model>/seed_<k>/model.pt"
        )
    params = params if params is not None else load_params()
    entries = nc.load_models(params)
    entry = entries.get(name)
    if not isinstance(entry, nc.NeuralEntry):
        raise ConfigError(
            f"{path}: model {name!r} is not a network entry of params.yaml nee_models "
            f"(networks: {sorted(k for k, e in entries.items() if isinstance(e, nc.NeuralEntry))})"
        )
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    features = data_cfg.resolve(entry.features)
    predictors = []
    nee_mean = math.nan
    for f in files:
        try:
            model, info = load_model(f)
        except (ValueError, RuntimeError, OSError, pickle.UnpicklingError) as exc:
            raise DataError(f, f"not a loadable pernn model: {exc}") from None
        pred = NeuralPredictor(name, model)
        if not pred.has_reco:
            raise ConfigError(
                f"{f}: model {name!r} has no E0/rb heads with Lloyd-Taylor physics, so no "
                "respiration estimate; pass a physics-encoded model (e.g. models/nee/pernn_met)"
            )
        problem = info["problem"]
        if problem.inputs["x"].dim != len(features):
            raise ConfigError(
                f"{f}: trained on {problem.inputs['x'].dim} drivers, but params.yaml lists "
                f"{len(features)} for {name!r} ({list(features)})"
            )
        nee_mean = float(problem.inputs["nee_t"].mean[0])
        predictors.append(pred)
    return RecoModel(name, path, tuple(predictors), tuple(features), nee_mean, data_cfg.site)


def missing_model_drivers(table: pd.DataFrame, model: RecoModel) -> list[str]:
    """The model's drivers that the file lacks (absent, or present but never measured);
    calendar features are computed, never missing."""
    computed = {schema.HOUR_SIN, schema.HOUR_COS, schema.DOY_SIN, schema.DOY_COS}
    return [
        f
        for f in model.features
        if f not in computed and (f not in table.columns or table[f].notna().sum() == 0)
    ]


def model_driver_error(path: Path, site: SiteSpec, model: RecoModel, missing: list[str]) -> str:
    """What to tell the user when the file lacks some of the model's drivers."""
    cands = {**DEFAULT_COLUMNS[site.format], **{k: (v,) for k, v in site.columns.items()}}
    named = [f"{c} ({' or '.join(cands.get(c, ())) or 'no default column'})" for c in missing]
    return (
        f"model {model.name} ({model.path}) needs drivers the file does not have: "
        f"{', '.join(named)}; map them with columns: in --meta, or run with --no-model"
    )


def network_reco(
    model: RecoModel,
    drivers: pd.DataFrame,
    ta_k: FloatArray,
    iterations: int,
    where: NDArray[np.bool_] | None = None,
) -> FloatArray:
    """The mean over the model's seeds of its own Lloyd-Taylor Reco at the rows ``where``
    (default all) that have all its drivers, NaN elsewhere: the fixed point of
    ``NEE = Reco(x, NEE)`` as the gap-filling evaluation computes it
    (:func:`pernn.nee.gaps._network_reco`)."""
    from pernn.nee.gaps import _network_reco

    x = drivers[list(model.features)].to_numpy(np.float64, na_value=np.nan)
    usable = np.isfinite(x).all(axis=1) & np.isfinite(ta_k)
    if where is not None:
        usable &= where
    rows = np.flatnonzero(usable)
    out = np.full(len(drivers), np.nan)
    if rows.size:
        each = [
            _network_reco(p, x, ta_k, rows, model.nee_mean, iterations) for p in model.predictors
        ]
        out[rows] = np.mean(each, axis=0)
    return out


# --------------------------------------------------------------------------------------------
# quality flags and annual sums


def quality_flags(source: NDArray[np.object_]) -> pd.Series:
    """REddyProc's ``_fqc`` from the MDS attempt (``observed``, ``lut3±7d``, ``lut1±14d``,
    ``mdc±2d``, ``none``): 0 measured, 1-3 by method and full window length (see the module
    docstring); <NA> where nothing was filled.

    >>> quality_flags(np.array(["observed", "lut3±7d", "lut3±28d", "lut1±14d", "mdc±0d",
    ...                         "mdc±7d", "none"], dtype=object)).tolist()
    [0, 1, 2, 2, 1, 3, <NA>]
    """
    flags: dict[str, int | None] = {"observed": 0, "none": None}

    def flag(how: str) -> int | None:
        if how in flags:
            return flags[how]
        kind, days = how[:-1].split("±")
        d = int(days)
        if kind == "lut3":
            return 1 if 2 * d <= 14 else 2 if 2 * d <= 56 else 3
        if kind == "lut1":
            return 1 if 2 * d <= 14 else 2 if 2 * d <= 28 else 3
        if kind == "mdc":
            return 1 if 2 * d + 1 <= 1 else 2 if 2 * d + 1 <= 5 else 3
        raise ValueError(f"unknown MDS attempt {how!r}")

    values = {how: flag(how) for how in set(source.tolist())}
    out = pd.array([values[s] for s in source.tolist()], dtype=schema.QC_DTYPE)
    return pd.Series(out)


def acf_na(x: FloatArray, max_lag: int) -> FloatArray:
    """R's ``acf(x, na.action = na.pass)`` for lags 0..``max_lag``: the series less its mean
    (of the finite values), per lag the sum of the products of the pairs both present divided
    by their number plus the lag, relative to lag 0 (clipped to [-1, 1])."""
    finite = np.isfinite(x)
    if finite.sum() < 2:
        return np.ones(1)
    z = np.where(finite, x - x[finite].mean(), 0.0)
    m = finite.astype(np.float64)
    n = len(x)
    size = 1 << int(2 * n - 1).bit_length()
    fz, fm = np.fft.rfft(z, size), np.fft.rfft(m, size)
    sums = np.fft.irfft(fz * np.conj(fz), size)[: max_lag + 1]
    pairs = np.rint(np.fft.irfft(fm * np.conj(fm), size)[: max_lag + 1])
    lags = np.arange(max_lag + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = np.where(pairs > 0, sums / (pairs + lags), np.nan)
    return np.asarray(np.clip(cov / cov[0], -1.0, 1.0), dtype=np.float64)


def effective_obs(resid: FloatArray) -> float:
    """Effective number of observations of an autocorrelated series with gaps (R package
    lognorm 0.1.10, ``computeEffectiveNumObs(computeEffectiveAutoCorr(x), exact.na = TRUE)``,
    after Zieba & Ramza 2011): the autocorrelations before the first one <= 0 (R's default
    ``lag.max = 10 log10 n``, all lags if none is), and ``nf / (1 + 2 / nf * sum_k c_k r_k)``
    with ``nf`` the present values and ``c_k`` the present pairs at lag ``k``.

    >>> round(effective_obs(np.random.default_rng(0).normal(size=2000)))
    2000
    """
    finite = np.flatnonzero(np.isfinite(resid))
    if finite.size < 2:
        return float(finite.size)
    x = resid[finite[0] : finite[-1] + 1]  # leading and trailing gaps trimmed
    n = len(x)
    lag_max = min(n - 1, math.floor(10 * math.log10(n)))
    r = acf_na(x, lag_max)
    if not (r[1:] <= 0).any():
        r = acf_na(x, n - 1)
    nonpos = np.flatnonzero(np.append(r, -1.0) <= 0)
    eff = r[: max(1, int(nonpos[0]))]
    if eff.size <= 1:
        return float(np.isfinite(x).sum())
    present = np.isfinite(x).astype(np.float64)
    k = np.arange(1, eff.size)
    pairs = np.array([float(present[:-j] @ present[j:]) for j in k])
    nf = float(present.sum())
    return float(nf / (1.0 + 2.0 / nf * float(pairs @ eff[1:])))


def random_sum_sd(
    nee: FloatArray, nee_fall: FloatArray, nee_fsd: FloatArray, step_s: float
) -> tuple[float, float]:
    """Random uncertainty (one sd, g C m-2) of the NEE sum over the given half hours, as
    REddyProc's ``aggUncertainty`` vignette: the mean's variance is the mean of ``NEE_fsd^2``
    over the measured half hours divided by ``n_eff - 1``, ``n_eff`` from the residuals
    ``NEE - NEE_fall`` of the measured half hours (:func:`effective_obs`); the sum's sd is
    the number of half hours times that. Returns (sd, n_eff)."""
    measured = np.isfinite(nee) & np.isfinite(nee_fsd)
    resid = np.where(measured, nee - nee_fall, np.nan)
    n_eff = effective_obs(resid)
    if not n_eff > 1:
        return math.nan, n_eff
    sd_mean = math.sqrt(float(np.mean(nee_fsd[measured] ** 2)) / (n_eff - 1.0))
    return sd_mean * len(nee) * step_s * C_G_PER_UMOL, n_eff


def _date(stamp: Any, fmt: str = "%Y-%m-%d") -> str:
    """A ``YYYYMMDDHHMM`` stamp as a date (``fmt``)."""
    return f"{pd.to_datetime(str(stamp), format=STAMP):{fmt}}"


SUM_COLUMNS = (
    "NEE_f", "RECO_NT", "GPP_NT", "RECO_DT", "GPP_DT", "NEE_PERNN_f", "RECO_PERNN_DT",
    "GPP_PERNN_DT",
)  # fmt: skip


def annual_sums(
    out: pd.DataFrame,
    step_minutes: int,
    nee_fall: FloatArray,
    day_seeds: FloatArray | None = None,
) -> pd.DataFrame:
    """One row per year (block) of ``out`` (the output table with its ``YEAR`` column): the
    half hours, the measured share of NEE, the shares of each NEE_fqc class, the sum of each
    flux (g C m-2; a flux missing at some half hours is summed over the others and the
    count is given) and the NEE sum's random sd (:func:`random_sum_sd`). ``nee_fall``: the
    MDS estimate at every row (REddyProc's ``NEE_fall``); ``day_seeds``: a full-day
    network's NEE per seed (seeds x rows), whose spread is the sd of the NEE_PERNN_f sum."""
    step_s = step_minutes * 60.0
    rows = []
    for year, part in out.groupby("YEAR", sort=True):
        idx = part.index.to_numpy()
        nee = part["NEE_orig"].to_numpy(np.float64, na_value=np.nan)
        qc = part["NEE_fqc"]
        rec: dict[str, Any] = {
            "year": str(year),
            "first": _date(part["TIMESTAMP_START"].iloc[0]),
            "last": _date(part["TIMESTAMP_END"].iloc[-1]),
            "half_hours": len(part),
            "measured": float(np.isfinite(nee).mean()),
        }
        for k in (1, 2, 3):
            rec[f"qc{k}"] = float((qc == k).sum() / len(part))
        for col in SUM_COLUMNS:
            if col not in part.columns:
                continue
            v = part[col].to_numpy(np.float64, na_value=np.nan)
            ok = np.isfinite(v)
            rec[f"{col}_gC"] = float(v[ok].sum() * step_s * C_G_PER_UMOL) if ok.any() else math.nan
            rec[f"{col}_missing"] = int((~ok).sum())
        sd, n_eff = random_sum_sd(
            nee,
            nee_fall[idx],
            part["NEE_fsd"].to_numpy(np.float64, na_value=np.nan),
            step_s,
        )
        rec["NEE_f_sd_gC"] = sd
        rec["n_eff"] = n_eff
        if day_seeds is not None:
            rec["NEE_PERNN_f_sd_gC"] = seed_sum_sd(
                nee, day_seeds[:, idx], part["NEE_f"].to_numpy(np.float64), step_s
            )
        rows.append(rec)
    return pd.DataFrame(rows)


NIGHT_COLUMNS = ("RECO_NT", "RECO_DT", "RECO_PERNN", "RECO_PERNN_DT")


def night_check(out: pd.DataFrame) -> pd.DataFrame:
    """Per year, on the night half hours with a measured NEE (where NEE is respiration): their
    number, the mean measured NEE and, for each respiration estimate, its mean and its mean
    absolute difference from the measurement (µmol m-2 s-1)."""
    rows = []
    night = (out["NIGHT"] == 1) & out["NEE_orig"].notna()
    for year, part in out[night].groupby("YEAR", sort=True):
        rec: dict[str, Any] = {"year": str(year), "n": len(part)}
        nee = part["NEE_orig"].to_numpy(np.float64)
        rec["NEE"] = float(nee.mean())
        for col in NIGHT_COLUMNS:
            if col in part.columns:
                v = part[col].to_numpy(np.float64, na_value=np.nan)
                ok = np.isfinite(v)
                rec[col] = float(v[ok].mean()) if ok.any() else math.nan
                rec[f"{col}_mae"] = float(np.abs(v[ok] - nee[ok]).mean()) if ok.any() else math.nan
        rows.append(rec)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# progress


class Steps:
    """Progress of a run step by step: a bar on a terminal, else one log line per step with
    its duration (``$PERNN_PROGRESS``: auto, bar, log, off; see :mod:`pernn.progress`)."""

    def __init__(self, total: int, label: str = "gapfill", mode: str | None = None) -> None:
        self.mode = progress.resolve_mode(mode)
        self.total, self.label, self.done = total, label, 0
        self._bar: Any = None
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="step", dynamic_ncols=True)

    @contextmanager
    def step(self, what: str) -> Iterator[None]:
        t0 = time.monotonic()
        if self._bar is not None:
            self._bar.set_postfix_str(what, refresh=True)
        yield
        self.done += 1
        if self._bar is not None:
            self._bar.update(1)
        elif self.mode == "log":
            log.info(
                "%s: %d/%d %s (%.1f s)", self.label, self.done, self.total, what,
                time.monotonic() - t0,
            )  # fmt: skip

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


# --------------------------------------------------------------------------------------------
# the run


@dataclass(frozen=True)
class GapfillResult:
    """``table``: the output, one row per half hour (FLUXNET-style names, local standard
    time); ``annual``: :func:`annual_sums`; ``info``: what the summary reports."""

    table: pd.DataFrame
    annual: pd.DataFrame
    info: dict[str, Any]


def year_blocks(ts: pd.Series, step_minutes: int, cfg: PartitionConfig) -> list[tuple[str, Any]]:
    """Rows per calendar year of local standard time; a first or last year shorter than one E0
    window goes with its neighbour, exactly as in the night-time partitioning."""
    spd = round(24 * 60 / step_minutes)
    return _year_groups(ts.dt.year.to_numpy(), spd, 2 * cfg.e0_window_half_days + 1)


def mds_year(part: pd.DataFrame, cfg: MDSConfig) -> dict[str, NDArray[Any]]:
    """MDS of one year's rows: each driver from its own observations (``<column>``, and its
    attempt per row as ``<column>:how``), then NEE with every row filled (``nee_fall``,
    ``nee_fsd``, ``nee_umol_m2_s:how``: ``observed`` where measured, else the attempt)."""
    part = part.reset_index(drop=True)
    out: dict[str, NDArray[Any]] = {}
    for col in DRIVERS.values():
        values, how = mds_fill_missing(part.assign(**{schema.NEE: part[col]}), cfg)
        out[col], out[f"{col}:how"] = values, how
    every = mds_fill_all(part, cfg)
    measured = part[schema.NEE].notna().to_numpy()
    out["nee_fall"], out["nee_fsd"] = every.nee_fall, every.nee_fsd
    out[f"{schema.NEE}:how"] = np.where(measured, "observed", every.source).astype(object)
    return out


def _stamp(ts: pd.Series) -> pd.Series:
    return ts.dt.strftime("%Y%m%d%H%M").astype("int64")


def run_gapfill(
    path: Path,
    site: SiteSpec,
    settings: GapfillSettings | None = None,
    model: RecoModel | None = None,
    model_required: bool = True,
    progress_mode: str | None = None,
    day_model: DayModel | None = None,
    day_model_required: bool = True,
) -> GapfillResult:
    """Read, validate, clean, gap-fill and partition ``path`` (the module docstring); pure
    apart from reading the file (nothing is written). ``model``: a network whose Reco becomes
    ``RECO_PERNN``; when the file lacks its drivers that is an error, or (``model_required``
    False, the default model) a warning and no column. ``day_model``: a full-day network
    whose NEE becomes ``NEE_PERNN`` and ``NEE_PERNN_f``; a gap-conditioned one needs the
    daytime partitioning (without it: an error, or a warning and no column when not
    ``day_model_required``)."""
    settings = settings or GapfillSettings.from_params()
    path = Path(path)
    source = str(path)
    sc = site.site_config(path)
    meta = site.meta()
    t_start = time.monotonic()
    info: dict[str, Any] = {"file": source, "site": dataclasses.asdict(site)}
    if day_model is not None and day_model.inputs == "gap" and not settings.daytime:
        why = (
            f"full-day model {day_model.name} ({day_model.path}) reads the file's daytime "
            "partitioning, which --no-daytime skips"
        )
        if day_model_required:
            raise ConfigError(f"{why}; run with --daytime or --no-day-model")
        log.warning("%s; no NEE_PERNN column", why)
        info["day_model_skipped"] = why
        day_model = None
    steps = Steps(9, mode=progress_mode)
    try:
        with steps.step("read"):
            raw = readers.read_flux_file(path, site.site_id, sc, settings.ingest)
        if model is not None:
            missing = missing_model_drivers(raw, model)
            if missing and model_required:
                raise DataError(path, model_driver_error(path, site, model, missing))
            if missing:
                log.warning(
                    "%s; no RECO_PERNN column", model_driver_error(path, site, model, missing)
                )
                info["model_skipped"] = model_driver_error(path, site, model, missing)
                model = None
        with steps.step("validate"):
            from pernn.flux import validate as validate_mod  # imports great_expectations (3 s)

            report = validate_mod.validate_table(
                raw, site.site_id, site.utc_offset_hours, site.step_minutes, settings.validate,
                source,
            )  # fmt: skip
            raise_on_critical(report)
            info["validation"] = {
                "checks": len(report.checks),
                "warnings": [f"{c.id} ({c.unexpected_count} rows)" for c in report.warnings],
            }
        with steps.step("clean"):
            clean, counts = clean_mod.clean_table(raw, settings.clean, site.step_minutes, source)
            info["clean"] = counts
        with steps.step("night-time partitioning"):
            nt = partition_nee(clean, meta, settings.partition, source)
            info["night"] = nt.summary["blocks"]
        ts = clean[schema.TIMESTAMP_START]
        blocks = year_blocks(ts, site.step_minutes, settings.partition)
        n = len(clean)
        mds = {k: np.full(n, np.nan) for k in (*DRIVERS.values(), "nee_fall", "nee_fsd")}
        how = {k: np.full(n, "none", dtype=object) for k in (*DRIVERS.values(), schema.NEE)}
        year_of_row = np.empty(n, dtype=object)
        with steps.step(f"MDS of Tair, VPD, Rg and NEE ({len(blocks)} year(s))"):
            for name, rows in blocks:
                year_of_row[rows] = name
                year = mds_year(clean.iloc[rows], settings.mds)
                for key in mds:
                    mds[key][rows] = year[key]
                for key in how:
                    how[key][rows] = year[f"{key}:how"]
        nee_obs = clean[schema.NEE].to_numpy(np.float64, na_value=np.nan)
        nee_f = np.where(np.isfinite(nee_obs), nee_obs, mds["nee_fall"])
        filled = {c: mds[c] for c in DRIVERS.values()}
        drivers = clean.copy()
        for col in DRIVERS.values():
            drivers[col] = filled[col]
        ta_k = filled[schema.TA] + schema.ZERO_CELSIUS_K
        reco_nt = lt.respiration(
            nt.table[schema.RB].to_numpy(np.float64, na_value=np.nan),
            nt.table[schema.E0].to_numpy(np.float64, na_value=np.nan),
            ta_k,
            settings.partition.tref_k,
            settings.partition.t0_k,
        )
        gpp_dt = reco_dt = None
        near: dict[str, FloatArray] = {}
        distance = np.full(n, np.nan)
        with steps.step("daytime partitioning" if settings.daytime else "daytime (skipped)"):
            if settings.daytime:
                from pernn.nee.fullday_model import interpolated_window

                inp = drivers.copy()
                inp[NEE_SD] = mds["nee_fsd"]
                dt_cfg = settings.daytime_cfg
                gpp_dt, reco_dt = np.full(n, np.nan), np.full(n, np.nan)
                parts = blocks if dt_cfg.scope == "year" else [("record", np.arange(n))]
                windows = {}
                for _, rows in parts:
                    res = daytime_partition(
                        inp.iloc[rows].reset_index(drop=True), meta, dt_cfg, source
                    )
                    gpp_dt[rows] = res.table[GPP_DT].to_numpy()
                    reco_dt[rows] = res.table[RECO_DT].to_numpy()
                    windows.update(res.summary["blocks"])
                    # the windows' parameters at each half hour (what a gap-conditioned
                    # full-day network reads)
                    block_near, block_distance = interpolated_window(res.table, res.windows)
                    for key, v in block_near.items():
                        near.setdefault(key, np.full(n, np.nan))[rows] = v
                    distance[rows] = block_distance
                info["daytime"] = windows
        reco_pernn = None
        with steps.step(f"{model.name} Reco" if model is not None else "night-time model (none)"):
            if model is not None:
                feats = add_time_features(drivers, site.latitude, settings.features)
                # a night-time model: by day its drivers (radiation, hour) are outside what it
                # was trained on, so it is evaluated at night only
                night = nt.table[schema.IS_NIGHT].to_numpy(dtype=bool)
                reco_pernn = network_reco(model, feats, ta_k, settings.anchor_iterations, night)
                info["model"] = {
                    "name": model.name,
                    "path": str(model.path),
                    "seeds": len(model.predictors),
                    "features": list(model.features),
                    "coverage": float(np.isfinite(reco_pernn).mean()),
                    "trained_on": model.site,
                }
        day: DayFill | None = None
        with steps.step(
            f"{day_model.name} NEE" if day_model is not None else "full-day model (none)"
        ):
            if day_model is not None:
                day = day_model_fill(
                    day_model,
                    clean,
                    drivers,
                    None if reco_dt is None or gpp_dt is None else reco_dt - gpp_dt,
                    (near, distance) if settings.daytime else None,
                    settings.daytime_cfg.use_solar_time,
                )
                day_nee = day.nee_mean
                missing_nee = ~np.isfinite(nee_obs)
                info["day_model"] = {
                    "name": day_model.name,
                    "path": str(day_model.path),
                    "inputs": day_model.inputs,
                    "description": day_model.description,
                    "seeds": len(day_model.seeds),
                    "coverage": float(np.isfinite(day_nee).mean()),
                    "mds_fallback": int((missing_nee & ~np.isfinite(day_nee)).sum()),
                    "filled": int((missing_nee & np.isfinite(day_nee)).sum()),
                    "trained_on": day_model.site,
                    "components": day.gpp is not None,
                }
        with steps.step("tables"):
            out = pd.DataFrame(
                {
                    "TIMESTAMP_START": _stamp(ts),
                    "TIMESTAMP_END": _stamp(clean[schema.TIMESTAMP_END]),
                    "YEAR": year_of_row,
                    "NEE_orig": clean[schema.NEE].to_numpy(np.float64, na_value=np.nan),
                    "NEE_f": nee_f,
                    "NEE_fqc": quality_flags(how[schema.NEE]).to_numpy(),
                    "NEE_fsd": mds["nee_fsd"],
                    "NIGHT": nt.table[schema.IS_NIGHT].to_numpy(dtype=bool).astype(np.int8),
                    "RECO_NT": reco_nt,
                    "GPP_NT": reco_nt - nee_f,
                }
            )
            if gpp_dt is not None and reco_dt is not None:
                out["RECO_DT"], out["GPP_DT"] = reco_dt, gpp_dt
            if reco_pernn is not None:
                out["RECO_PERNN"] = reco_pernn
            if day is not None:
                day_nee = day.nee_mean
                out["NEE_PERNN"] = day_nee
                out["NEE_PERNN_f"] = np.where(
                    np.isfinite(nee_obs), nee_obs, np.where(np.isfinite(day_nee), day_nee, nee_f)
                )
                if day.gpp is not None and day.reco is not None:
                    out["RECO_PERNN_DT"], out["GPP_PERNN_DT"] = day.reco, day.gpp
            for name, col in DRIVERS.items():
                out[f"{name}_f"] = filled[col]
                out[f"{name}_fqc"] = quality_flags(how[col]).to_numpy()
            annual = annual_sums(
                out, site.step_minutes, mds["nee_fall"], None if day is None else day.nee
            )
            info["long_gaps"] = long_gaps(clean[schema.NEE], ts, site.step_minutes)
            info["drivers_measured"] = {
                name: float(clean[col].notna().mean()) for name, col in DRIVERS.items()
            }
            info["seconds"] = time.monotonic() - t_start
    finally:
        steps.close()
    return GapfillResult(out, annual, info)


def long_gaps(
    nee: pd.Series, ts: pd.Series, step_minutes: int, days: float = 60.0
) -> list[tuple[pd.Timestamp, pd.Timestamp, float]]:
    """Runs of missing NEE longer than ``days`` as (first start, last start, days): REddyProc
    leaves them unfilled; MDS here fills them, flagged 3, from the mean diurnal course up to
    ±210 days away."""
    miss = nee.isna().to_numpy()
    if not miss.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], miss.astype(np.int8), [0]))))
    limit = days * 24 * 60 / step_minutes
    return [
        (ts.iloc[a], ts.iloc[b - 1], (b - a) * step_minutes / 1440)
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if b - a > limit
    ]


# --------------------------------------------------------------------------------------------
# outputs: the CSV, the figures and the summary


def csv_table(result: GapfillResult) -> pd.DataFrame:
    """The CSV's columns (``YEAR``, a block label, is left out)."""
    return result.table.drop(columns=["YEAR"])


def _grid(table: pd.DataFrame, column: str, step_minutes: int) -> dict[str, NDArray[Any]]:
    """``column`` per year as an array [time of day, day of year] (NaN where absent)."""
    start = pd.to_datetime(table["TIMESTAMP_START"].astype(str), format="%Y%m%d%H%M")
    slots = 24 * 60 // step_minutes
    slot = ((start.dt.hour * 60 + start.dt.minute) // step_minutes).to_numpy()
    doy = start.dt.day_of_year.to_numpy() - 1
    values = table[column].to_numpy(np.float64, na_value=np.nan)
    out: dict[str, NDArray[Any]] = {}
    for year in sorted(set(start.dt.year.tolist())):
        m = (start.dt.year == year).to_numpy()
        grid = np.full((slots, 366), np.nan)
        grid[slot[m], doy[m]] = values[m]
        out[str(year)] = grid
    return out


def fingerprint_figure(result: GapfillResult, step_minutes: int, path: Path) -> Path:
    """NEE_f by day of year (x) and time of day (y), one panel per calendar year."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pernn.report import save_figure

    grids = _grid(result.table, "NEE_f", step_minutes)
    lim = float(np.nanpercentile(np.abs(result.table["NEE_f"].to_numpy(np.float64)), 99.5))
    ncol = min(3, len(grids))
    nrow = math.ceil(len(grids) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 3.2 * nrow), squeeze=False)
    for ax, (year, grid) in zip(axes.flat, grids.items(), strict=False):
        image = ax.imshow(
            grid, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim,
            extent=(0.5, 366.5, 0.0, 24.0), interpolation="nearest",
        )  # fmt: skip
        ax.set_title(year)
        ax.set_xlabel("day of year")
        ax.set_ylabel("time of day (h, LST)")
        ax.set_yticks([0, 6, 12, 18, 24])
        fig.colorbar(image, ax=ax, label="NEE_f (µmol m-2 s-1)")
    for ax in list(axes.flat)[len(grids) :]:
        ax.set_visible(False)
    fig.suptitle("NEE_f fingerprint (blue: uptake, red: release)")
    return save_figure(fig, path)


def diurnal_figure(result: GapfillResult, step_minutes: int, path: Path) -> Path:
    """Mean diurnal course per calendar month (all years): NEE_f, RECO_NT and -GPP_NT, and
    the mean of the measured NEE where there is some."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pernn.report import save_figure

    t = result.table
    start = pd.to_datetime(t["TIMESTAMP_START"].astype(str), format="%Y%m%d%H%M")
    hour = (start.dt.hour + start.dt.minute / 60.0 + step_minutes / 120.0).to_numpy()
    frame = pd.DataFrame(
        {
            "month": start.dt.month.to_numpy(),
            "hour": hour,
            "NEE_f": t["NEE_f"],
            "RECO_NT": t["RECO_NT"],
            "-GPP_NT": -t["GPP_NT"],
            "measured NEE": t["NEE_orig"],
        }
    )
    mean = frame.groupby(["month", "hour"]).mean()
    fig, axes = plt.subplots(3, 4, figsize=(13, 8), sharex=True, sharey=True)
    names = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"]
    styles = {"NEE_f": "k-", "RECO_NT": "r-", "-GPP_NT": "g-", "measured NEE": "k."}
    for month, ax in enumerate(axes.flat, start=1):
        ax.set_title(names[month - 1])
        ax.axhline(0.0, color="0.7", lw=0.8)
        if month not in mean.index.get_level_values(0):
            continue
        m = mean.loc[month]
        for col, style in styles.items():
            ax.plot(m.index, m[col], style, lw=1.2, ms=2.5, label=col)
        ax.set_xticks([0, 6, 12, 18, 24])
    for ax in axes[-1]:
        ax.set_xlabel("time of day (h, LST)")
    for ax in axes[:, 0]:
        ax.set_ylabel("µmol m-2 s-1")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if not handles:
        for ax in axes.flat:
            handles, labels = ax.get_legend_handles_labels()
            if handles:
                break
    fig.legend(handles, labels, loc="upper right", ncol=4, frameon=False)
    fig.suptitle("Mean diurnal course per month")
    return save_figure(fig, path)


def _num(value: float, digits: int = 0) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def summary_parts(result: GapfillResult, out_csv: Path) -> list[str]:
    """The Markdown summary before its figures: input, annual sums with the method, coverage
    and gap-filling quality, partitioning and model notes."""
    info, annual = result.info, result.annual
    site = info["site"]
    t = result.table
    first = _date(t["TIMESTAMP_START"].iloc[0], "%Y-%m-%d %H:%M")
    last = _date(t["TIMESTAMP_END"].iloc[-1], "%Y-%m-%d %H:%M")
    parts = [
        f"# Gap filling and partitioning of {site['site_id']}\n",
        f"- input: `{info['file']}` ({site['format']}), {len(result.table)} half hours, "
        f"{first} .. {last} (local standard time, UTC{site['utc_offset_hours']:+g} h)",
        f"- site: latitude {site['latitude']}, longitude {site['longitude']}",
        f"- output: `{out_csv.name}` (missing values: {MISSING}); run time "
        f"{info['seconds']:.1f} s",
        f"- validation: {info['validation']['checks']} checks passed; warnings: "
        + (", ".join(info["validation"]["warnings"]) or "none"),
    ]
    cols = [c for c in SUM_COLUMNS if f"{c}_gC" in annual.columns]
    head = ["year", "half hours", "NEE_f", *cols[1:]]
    lines = [
        "\n## Annual sums (g C m-2 yr-1)\n",
        "| " + " | ".join(head) + " |",
        "| " + " | ".join("---" for _ in head) + " |",
    ]
    for _, r in annual.iterrows():
        cells = [
            r["year"],
            str(r["half_hours"]),
            f"{_num(r['NEE_f_gC'])} ± {_num(r['NEE_f_sd_gC'], 1)}",
        ]
        for c in cols[1:]:
            miss = f" ({r[f'{c}_missing']} half hours missing)" if r[f"{c}_missing"] else ""
            sd = r.get(f"{c}_sd_gC")
            spread = f" ± {_num(sd, 1)}" if sd is not None and math.isfinite(sd) else ""
            cells.append(_num(r[f"{c}_gC"]) + spread + miss)
        lines.append("| " + " | ".join(cells) + " |")
    partial = [
        f"{r['year']} ({r['first']} .. {r['last']})"
        for _, r in annual.iterrows()
        if r["half_hours"] < 365 * 24 * 60 // site["step_minutes"]
    ]
    gaps = info["long_gaps"]
    long_years = sorted({str(y) for a, b, _ in gaps for y in range(a.year, b.year + 1)})
    lines += [
        "",
        "Sums: µmol CO2 m-2 s-1 × "
        f"{site['step_minutes'] * 60} s × 12.011e-6 g C µmol-1, summed over the half hours of "
        "each year (local standard time; positive NEE = source). "
        + (f"Partial years (not annual totals): {', '.join(partial)}. " if partial else "")
        + (
            f"Years with an NEE gap longer than 60 days (see below): {', '.join(long_years)}. "
            if long_years
            else ""
        )
        + "± is one standard deviation of the random error of the NEE_f sum, REddyProc's "
        "method (vignette *aggUncertainty*): the MDS standard deviation NEE_fsd of the "
        "measured half hours, mean of its squares divided by (n_eff - 1), n_eff the effective "
        "number of independent observations of the autocorrelated residuals NEE - NEE_fall "
        "(Zieba & Ramza 2011), times the number of half hours. It leaves out the u* threshold "
        "and systematic errors."
        + (
            " NEE_PERNN_f: the measured half hours kept, the rest filled by the full-day "
            "network (below); its ± is the sd of the sum over the network's seeds (training "
            "randomness only, a lower bound)."
            if "NEE_PERNN_f" in cols
            else ""
        ),
    ]
    parts += lines
    qc_head = ["year", "NEE measured", "NEE_fqc 1", "NEE_fqc 2", "NEE_fqc 3", "n_eff"]
    qlines = [
        "\n## Coverage and gap-filling quality\n",
        "| " + " | ".join(qc_head) + " |",
        "| " + " | ".join("---" for _ in qc_head) + " |",
    ]
    for _, r in annual.iterrows():
        qlines.append(
            f"| {r['year']} | {r['measured']:.1%} | {r['qc1']:.1%} | {r['qc2']:.1%} | "
            f"{r['qc3']:.1%} | {_num(r['n_eff'])} |"
        )
    measured = ", ".join(f"{k} {v:.1%}" for k, v in info["drivers_measured"].items())
    qlines += [
        "",
        "NEE measured: the share of half hours with an NEE that passed the cleaning (QC flags, "
        "ranges; docs/flux.md), the rest is gap-filled by MDS (REddyProc's "
        "`sMDSGapFill`, each year alone). NEE_fqc: 1 most reliable, 2 medium, 3 least "
        f"reliable (REddyProc's classes). Drivers measured: {measured}; their gaps are filled "
        "by MDS first (TA_fqc, VPD_fqc, SW_IN_fqc).",
    ]
    if gaps:
        qlines.append(
            "Gaps in NEE longer than 60 days (REddyProc leaves them unfilled; here they are "
            "filled from the mean diurnal course and flagged 3): "
            + ", ".join(
                f"{a:%Y-%m-%d %H:%M} .. {b:%Y-%m-%d %H:%M} ({d:.0f} days)" for a, b, d in gaps
            )
            + "."
        )
    parts += qlines
    night = info["night"]
    plines = ["\n## Partitioning\n"]
    plines.append(
        "Night-time (Reichstein et al. 2005, REddyProc's `sMRFluxPartition`; "
        "docs/partitioning.md): E0 per year "
        + ", ".join(f"{y} {b['e0_k']:.1f} K ({b['e0_source']})" for y, b in night.items())
        + "; RECO_NT at the gap-filled air temperature, GPP_NT = RECO_NT - NEE_f."
    )
    if "daytime" in info:
        fitted = ", ".join(
            f"{y}: {b.get('n_windows_fitted', 0)} of {b.get('n_windows', 0)} windows"
            for y, b in info["daytime"].items()
        )
        plines.append(
            "Daytime (Lasslop et al. 2010, REddyProc's `sGLFluxPartition`) on the gap-filled "
            f"drivers with NEE_fsd as the NEE uncertainty; light-response fits: {fitted}."
        )
    else:
        plines.append("Daytime partitioning: skipped (--no-daytime).")
    parts += plines
    mlines = ["\n## Night-time respiration against the measurements\n"]
    check = night_check(result.table)
    cols = [c for c in NIGHT_COLUMNS if c in check.columns]
    head = ["year", "night half hours measured", "NEE", *(f"{c} (MAE)" for c in cols)]
    mlines += [
        "| " + " | ".join(head) + " |",
        "| " + " | ".join("---" for _ in head) + " |",
    ]
    for _, r in check.iterrows():
        cells = [r["year"], str(r["n"]), _num(r["NEE"], 2)]
        cells += [f"{_num(r[c], 2)} ({_num(r[f'{c}_mae'], 2)})" for c in cols]
        mlines.append("| " + " | ".join(cells) + " |")
    mlines.append(
        "\nMeans over the night half hours (night-time rule) with a measured NEE, which is "
        "respiration there, µmol m-2 s-1; MAE: mean absolute difference from the measurement."
    )
    if "model" in info:
        m = info["model"]
        mlines.append(
            f"RECO_PERNN: the respiration of `{m['path']}` ({m['seeds']} seed(s), their mean), "
            "its own Lloyd-Taylor Reco from its E0 and rb heads (the fixed point of "
            "NEE = Reco(x, NEE), as in the gap-filling evaluation, docs/nee.md), at the night "
            f"half hours with all its drivers ({m['coverage']:.1%} of all half hours): "
            f"{', '.join(m['features'])}, TA, VPD and SW_IN gap-filled. It was trained on the "
            f"night-time half hours of {m['trained_on']} (params.yaml nee_data); by day its "
            "radiation and hour inputs lie outside its training data, so no value is given "
            "there, and at another site it is a transfer."
        )
    elif "model_skipped" in info:
        mlines.append(f"No RECO_PERNN column: {info['model_skipped']}.")
    else:
        mlines.append("No network given and none trained (models/nee/pernn_met): no RECO_PERNN.")
    parts += mlines
    parts += day_model_lines(info)
    return parts


def day_model_lines(info: Mapping[str, Any]) -> list[str]:
    """The summary's section on the full-day network (or why there is none)."""
    lines = ["\n## Full-day network\n"]
    if "day_model" not in info:
        why = info.get("day_model_skipped") or (
            "no full-day network given and none trained (models/nee_fullday/penn_gap)"
        )
        return [*lines, f"No NEE_PERNN column: {why}."]
    m = info["day_model"]
    reads = (
        "the gap-filled drivers and the file's own daytime partitioning (its windows' "
        "parameters interpolated to the half hour, the distance to the nearer window, its NEE)"
        if m["inputs"] == "gap"
        else "the gap-filled drivers, potential radiation and the time of day and year only"
    )
    lines.append(
        f"NEE_PERNN: `{m['path']}` ({m['name']}: {m['description'] or 'stage fullday_nee'}; "
        f"{m['seeds']} seed(s), their mean), reading {reads}; it gives a value at "
        f"{m['coverage']:.1%} of all half hours. NEE_PERNN_f keeps the measured NEE and fills "
        f"{m['filled']} half hours with it"
        + (
            f" and {m['mds_fallback']} with MDS's NEE_f where it gives none"
            if m["mds_fallback"]
            else ""
        )
        + ". "
        + (
            "GPP_PERNN_DT and RECO_PERNN_DT: the two terms of its light-response block "
            "(Lasslop et al. 2010) with the network's parameters at each half hour. "
            if m["components"]
            else ""
        )
        + f"It was trained on {m['trained_on']} (params.yaml nee_data.site); reports/fullday.md "
        "scores it against MDS and the daytime partitioning on artificial gaps there. At "
        "another site it is a transfer"
        + (
            ", which starts from that site's own light response"
            if m["inputs"] == "gap"
            else " of the training site's light response"
        )
        + "."
    )
    return lines


def write_outputs(result: GapfillResult, out_csv: Path, step_minutes: int) -> dict[str, Path]:
    """The CSV, two figures and the Markdown summary beside it (``<out>.md``,
    ``<out>_fingerprint.png``, ``<out>_diurnal.png``), each written atomically; the CSV
    last but one and the summary last, so a summary always describes a complete CSV."""
    from pernn.report import write_markdown

    out_csv = Path(out_csv)
    stem = out_csv.with_suffix("")
    figures = {
        "NEE_f fingerprint": fingerprint_figure(
            result, step_minutes, stem.with_name(stem.name + "_fingerprint.png")
        ),
        "mean diurnal course per month": diurnal_figure(
            result, step_minutes, stem.with_name(stem.name + "_diurnal.png")
        ),
    }
    io.write_csv(csv_table(result), out_csv, index=False, na_rep=str(MISSING), float_format="%.7g")
    md = out_csv.with_suffix(".md")
    write_markdown(summary_parts(result, out_csv), figures, md)
    return {"csv": out_csv, "summary": md, **figures}


def default_model(explicit: Path | None, use_model: bool) -> tuple[Path | None, bool]:
    """Which model to use and whether it is required: the one given (required), else the
    default night-time PERNN if it was trained (optional), else none."""
    if not use_model:
        return None, False
    if explicit is not None:
        return explicit, True
    for base in (Path.cwd(), PROJECT_ROOT):
        if any((base / DEFAULT_MODEL).glob("seed_*/model.pt")):
            return base / DEFAULT_MODEL, False
    return None, False

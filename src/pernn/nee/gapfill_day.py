"""A trained full-day network in ``pernn gapfill``: its NEE at every half hour of a user's file
and, with the ``lasslop`` block, its GPP and Reco (docs/gapfill.md).

The networks of stage ``fullday_nee`` (``models/nee_fullday/<name>/seed_<k>/``, configured by
params.yaml ``nee_fullday``) fill the file as they fill the annual sums (:mod:`pernn.nee.annual`):

- static networks and trees (``inputs: drivers``) read the gap-filled drivers (Rg, Tair, VPD),
  potential radiation and the time encodings;
- gap-conditioned networks (``inputs: gap``) read, besides, the file's own daytime
  partitioning: the parameters of its neighbouring good windows interpolated to the half hour,
  the distance to the nearer one and the partitioning's NEE. In a real gap that partitioning
  was fitted without the gap's NEE, as the refit is in a test gap of reports/fullday.md, so the
  network starts from the site's own light response: this is what transfers to a site it was
  not trained on. A static network learned the training site's light response and does not.

Each seed predicts; the columns hold the mean over seeds, and the annual sum of NEE filled with
the network has the seeds' spread as its uncertainty (training randomness only).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import schema
from pernn.config import PROJECT_ROOT, from_dict, get_section, load_params
from pernn.errors import ConfigError, DataError
from pernn.flux.config import SplitDatesConfig

FloatArray = NDArray[np.float64]
DEFAULT_DAY_MODEL = Path("models/nee_fullday/penn_gap")  # see docs/gapfill.md for the choice


@dataclass(frozen=True)
class DayModel:
    """The seeds of one full-day network or tree, with the inputs it reads."""

    name: str
    path: Path
    inputs: str  # drivers | gap
    seeds: tuple[Any, ...]  # pernn.nee.annual.LoadedNet
    site: str  # where it was trained (nee_data.site)
    description: str = ""

    @property
    def has_components(self) -> bool:
        """Whether it gives GPP and Reco (a network with the ``lasslop`` block)."""
        from pernn.nn.physics import LasslopNEE

        return all(isinstance(getattr(s.model, "physics", None), LasslopNEE) for s in self.seeds)


def load_day_model(path: Path, params: Mapping[str, Any] | None = None) -> DayModel:
    """``models/nee_fullday/<name>`` (every ``seed_<k>``) or one ``.../seed_<k>``; ``<name>``
    must be a network or tree of params.yaml ``nee_fullday``, which says what it reads."""
    from pernn.nee.annual import load_networks
    from pernn.nee.fullday import FullDayConfig

    path = Path(path)
    seed = path.name if path.name.startswith("seed_") else None
    folder = path.parent if seed else path
    name = folder.name
    params = params if params is not None else load_params()
    full: FullDayConfig = from_dict(
        FullDayConfig, dict(get_section(params, "nee_fullday")), where="params.yaml:nee_fullday"
    )
    known = [*full.nets, *full.trees]
    if name not in known:
        raise ConfigError(
            f"{path}: {name!r} is not a full-day network or tree of params.yaml nee_fullday "
            f"(nets and trees: {known})"
        )
    seeds = load_networks(folder.parent, [name], {name: full.inputs_of(name)})
    if seed is not None:
        seeds = [s for s in seeds if f"seed_{s.seed}" == seed]
        if not seeds:
            raise DataError(path, "no model.pt or model.joblib in this seed folder")
    entry = full.nets.get(name) or full.trees.get(name)
    site = str((params.get("nee_data") or {}).get("site", ""))
    return DayModel(
        name, path, full.inputs_of(name), tuple(seeds), site, getattr(entry, "description", "")
    )


def default_day_model(explicit: Path | None, use: bool) -> tuple[Path | None, bool]:
    """The model given (required), else :data:`DEFAULT_DAY_MODEL` if it was trained
    (optional), else none."""
    if not use:
        return None, False
    if explicit is not None:
        return explicit, True
    for base in (Path.cwd(), PROJECT_ROOT):
        folder = base / DEFAULT_DAY_MODEL
        if any(folder.glob("seed_*/model.pt")) or any(folder.glob("seed_*/model.joblib")):
            return folder, False
    return None, False


@dataclass
class DayFill:
    """The network's outputs at every row: per seed (``nee``: seeds x rows) and their mean;
    NaN where it gives none (no good partitioning window near a row, for a gap-conditioned
    one)."""

    nee: FloatArray  # (seeds, rows)
    gpp: FloatArray | None  # mean over seeds (rows,)
    reco: FloatArray | None

    @property
    def nee_mean(self) -> FloatArray:
        out = np.full(self.nee.shape[1], np.nan)
        ok = np.isfinite(self.nee).all(axis=0)
        out[ok] = self.nee[:, ok].mean(axis=0)
        return out


def day_model_fill(
    model: DayModel,
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    nee_dt: FloatArray | None,
    windows: tuple[dict[str, FloatArray], FloatArray] | None,
    use_solar_time: bool,
) -> DayFill:
    """``model`` at every row of ``clean`` (its site in ``attrs``; ``drivers``: the same rows
    with Rg, Tair and VPD gap-filled). ``nee_dt`` (RECO_DT - GPP_DT) and ``windows`` (the
    interpolated window parameters and the distance to the nearer window,
    :func:`~pernn.nee.fullday_model.interpolated_window`) are the file's daytime partitioning,
    which a gap-conditioned network needs. Rows with a driver still missing get NaN."""
    from pernn.nee import fullday_model as fm
    from pernn.nee.annual import filler_outputs
    from pernn.nee.fullday import LasslopContext

    if model.inputs == "gap" and (nee_dt is None or windows is None):
        raise ConfigError(
            f"{model.path}: {model.name} reads the daytime partitioning of the file; run with "
            "--daytime, or pass a static full-day model (inputs: drivers)"
        )
    n = len(clean)
    cols = [schema.SW_IN, schema.TA, schema.VPD]
    ok = np.isfinite(drivers[cols].to_numpy(np.float64, na_value=np.nan)).all(axis=1)
    rows = np.flatnonzero(ok)
    nee = np.full((len(model.seeds), n), np.nan)
    gpp_s = np.full((len(model.seeds), n), np.nan)
    reco_s = np.full((len(model.seeds), n), np.nan)
    if rows.size == 0:
        raise DataError(
            "<gap-filled drivers>",
            f"no half hour has Rg, Tair and VPD after MDS filling, so {model.name} cannot run",
        )
    sub = clean.iloc[rows].reset_index(drop=True)
    sub.attrs = dict(clean.attrs)
    data = fm.build_data(
        sub,
        drivers.iloc[rows].reset_index(drop=True),
        SplitDatesConfig(by="none"),
        {},
        use_solar_time,
    )
    if nee_dt is not None and windows is not None:
        near, distance = windows
        ctx = LasslopContext(
            np.asarray(nee_dt, np.float64)[rows],
            {k: np.asarray(v, np.float64)[rows] for k, v in near.items()},
            np.asarray(distance, np.float64)[rows],
        )
    else:
        ctx = None
    local = np.arange(rows.size, dtype=np.int64)
    components = model.has_components
    for i, seed in enumerate(model.seeds):
        fill, gpp, reco = filler_outputs(seed, data, ctx, local)
        nee[i, rows] = fill
        if components and gpp is not None and reco is not None:
            gpp_s[i, rows], reco_s[i, rows] = gpp, reco
    if not components:
        return DayFill(nee, None, None)
    return DayFill(nee, _mean(gpp_s), _mean(reco_s))


def _mean(per_seed: FloatArray) -> FloatArray:
    out = np.full(per_seed.shape[1], np.nan)
    ok = np.isfinite(per_seed).all(axis=0)
    out[ok] = per_seed[:, ok].mean(axis=0)
    return out


def seed_sum_sd(
    nee_obs: FloatArray, per_seed: FloatArray, fallback: FloatArray, step_s: float
) -> float:
    """The sd over seeds of the sum (g C m-2) of NEE with the measured half hours kept and the
    rest filled by each seed (``fallback`` where a seed has none): NaN with one seed."""
    from pernn.flux.daytime import C_G_PER_UMOL

    if per_seed.shape[0] < 2:
        return float("nan")
    measured = np.isfinite(nee_obs)
    sums = []
    for fill in per_seed:
        v = np.where(measured, nee_obs, np.where(np.isfinite(fill), fill, fallback))
        sums.append(float(np.nansum(v) * step_s * C_G_PER_UMOL))
    return float(np.std(sums, ddof=1))

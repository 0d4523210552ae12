"""``reports/steering.md``: our Table 2 beside the paper's, the per-track breakdown, figures
and findings computed from the numbers (nothing hand-typed but the paper's published values,
:mod:`pernn.steering.paper`)."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import itertools

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from pernn import io
from pernn.report import (
    Column,
    Table,
    config_label,
    configuration_frame,
    configuration_table,
    fmt,
    paper_source,
    save_figure,
    write_markdown,
)
from pernn.steering import metrics as dm
from pernn.steering import paper
from pernn.steering.config import ReportSteeringConfig

log = logging.getLogger(__name__)

EXPERT = "expert"
DISPLAY = {
    "fcnn_small": "FCNN-small",
    "fcnn_medium": "FCNN-medium",
    "fcnn_large": "FCNN-large",
    "pinn": "PINN",
    "pernn": "PERNN",
    "penn": "PENN",
}
SCENARIOS = ("empty", "traffic")
ABOUT_AS_FAR = 0.9  # "about as far": at least this fraction of the other model's mean distance
FAR_LESS = 0.5  # "far less jerk": below this fraction of each FCNN's
SHORT_EPISODE_M = 1000.0  # the findings count the episodes that end before this distance


def name(key: str, cfg: ReportSteeringConfig, inp: Inputs | None = None) -> str:
    """Display name; the expert's row names the driver the expert's evaluation ran
    (``eval/expert.json`` ``expert``, in ``inp``) unless ``report_steering.display`` names it."""
    if key in cfg.display:
        return cfg.display[key]
    if key == EXPERT:
        return expert_label(inp.expert if inp is not None else "")
    return DISPLAY.get(key, key)


def expert_label(expert: str) -> str:
    """``Expert (berniw 3)†`` (``†``: not ranked)."""
    return f"Expert ({expert or '–'})†"


@dataclass
class Inputs:
    models: list[str]
    summaries: dict[str, dict[str, dict[str, float]]]  # model -> metric -> {mean, sd, n}
    per_seed: dict[str, dict[str, dict[str, float]]]  # model -> seed -> metric -> value
    parameters: dict[str, int]
    n_tracks: dict[str, int]
    episodes: pd.DataFrame  # every live episode of every driver
    split: dict[str, Any]
    car: dict[str, Any]
    live_speed: dict[str, dict[str, float]]
    test_mae_per_track: dict[str, dict[str, dict[str, float]]]
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> train "config"
    expert: str = ""  # the expert driver, e.g. "berniw 3" (eval/expert.json)
    train_tracks: dict[str, tuple[str, ...]] = field(default_factory=dict)  # model -> its tracks

    def config_label(self, model: str) -> str:
        """``tuned`` when the model was trained at its tuned configuration, else ``default``."""
        return config_label(self.configs.get(model))


def load_inputs(
    models: Sequence[str],
    metrics_root: Path,
    results_root: Path,
    split_report: Path,
    train: str = "train",
    evaluation: str = "eval",
    model_results: Path | None = None,
) -> Inputs:
    """Every model's training and evaluation summaries and live episodes, and the expert's.
    ``train`` / ``evaluation`` name the metrics folders and ``model_results`` the models'
    results (the DAgger policies: ``dagger``, ``eval_dagger``, ``results/steering_dagger``);
    the expert is always ``eval/expert.json`` and ``results_root/expert``."""
    summaries, per_seed, params, n_tracks, speed, per_track = {}, {}, {}, {}, {}, {}
    configs: dict[str, dict[str, Any]] = {}
    train_tracks: dict[str, tuple[str, ...]] = {}
    car: dict[str, Any] = {}
    expert = ""
    frames = []
    for m in [*models, EXPERT]:
        ev = io.read_json(metrics_root / ("eval" if m == EXPERT else evaluation) / f"{m}.json")
        summaries[m] = ev["summary"]
        per_seed[m] = ev["seeds"]
        speed[m] = ev.get("live_speed", {})
        per_track[m] = ev.get("test_mae_per_track", {})
        where = results_root if m == EXPERT or model_results is None else model_results
        frames.append(pd.read_csv(where / m / "episodes.csv"))
        if m == EXPERT:
            expert = str(ev.get("expert") or "")
        else:
            tr = io.read_json(metrics_root / train / f"{m}.json")
            first = str(min(int(s) for s in tr["seeds"]))
            params[m] = int(tr["seeds"][first]["parameters"]["total"])
            n_tracks[m] = int(tr["n_tracks"])
            train_tracks[m] = tuple(tr.get("tracks") or ())
            car = tr.get("car", car)
            configs[m] = dict(tr.get("config") or {"tuned": False})
    return Inputs(
        list(models),
        summaries,
        per_seed,
        params,
        n_tracks,
        pd.concat(frames, ignore_index=True),
        io.read_json(split_report),
        car,
        speed,
        per_track,
        configs,
        expert,
        train_tracks,
    )


def config_labels(inp: Inputs, cfg: ReportSteeringConfig) -> dict[str, str]:
    """Display row name -> ``tuned`` / ``default`` (``–`` for the expert)."""
    return {
        **{name(m, cfg): inp.config_label(m) for m in inp.models},
        name(EXPERT, cfg, inp): "–",
    }


def _stat(inp: Inputs, model: str, key: str) -> tuple[float, float]:
    s = inp.summaries.get(model, {}).get(key)
    if not s:
        return math.nan, math.nan
    mean, sd = s.get("mean"), s.get("sd")
    return (
        float(mean) if mean is not None else math.nan,
        float(sd) if sd is not None else math.nan,
    )


def _km(stats: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Distances in km (readable with the shared 3-digit formatter)."""
    out = {k: dict(v) for k, v in stats.items()}
    for k, v in list(out.items()):
        if k.endswith("distance_m"):
            out[k.replace("distance_m", "distance_km")] = {
                "mean": (v.get("mean") or math.nan) / 1000.0,
                "sd": (v.get("sd") or math.nan) / 1000.0,
            }
    return out


def authors_jerk_by_seed(episodes_traces: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The authors' signed jerk per driver: per seed over its empty-road episodes
    concatenated, then mean/sd over seeds."""
    out: dict[str, dict[str, float]] = {}
    empty = episodes_traces[episodes_traces["scenario"] == "empty"]
    for driver, g in empty.groupby("driver"):
        vals = []
        for _, gs in g.groupby("seed"):
            vals.append(dm.authors_jerk([e["steer"].to_numpy() for _, e in gs.groupby("track")]))
        arr = np.asarray(vals, dtype=float)
        out[str(driver)] = {
            "mean": float(arr.mean()),
            "sd": float(arr.std(ddof=1)) if arr.size > 1 else math.nan,
        }
    return out


def table2(inp: Inputs, cfg: ReportSteeringConfig, authors_jerk: Mapping[str, Any]) -> Table:
    """Our Table 2 (empty road) beside the paper's."""
    km = {m: v / 1000.0 for m, v in paper.column("distance_m").items()}
    cols = [
        Column("test/mae", "Test MAE", paper.column("mae")),
        Column("empty/distance_km", "Distance (km)", km, lower_is_better=False),
        Column("empty/jerk_rad_s3", "Jerk (rad/s³)", paper.column("jerk")),
        Column("empty/authors_jerk", "Jerk, authors' def.", ranked=False),  # signed mean
        Column("empty/entropy", "Steering entropy"),
        Column("empty/laps", "Laps", lower_is_better=False),
    ]
    rows: list[tuple[str, Mapping[str, Mapping[str, float]]]] = []
    for m in [*inp.models, EXPERT]:
        stats = _km(inp.summaries[m])
        if m in authors_jerk:
            stats["empty/authors_jerk"] = authors_jerk[m]
        rows.append((name(m, cfg, inp), stats))
    for c in cols:
        c.paper = {name(k, cfg): v for k, v in c.paper.items()}
    caption = (
        "Ours: mean ± sd over seeds; each seed's value is its mean over the test tracks. "
        f"`paper`: {paper_source(paper.TABLE)}: {paper.ROWS}. Test MAE on the normalised "
        f"steering command (× {_lock(inp.car)} for rad, the car's steer lock). Jerk: mean "
        "|Δ³δ|/Δt³ of the applied steering angle per episode; the paper's jerk is the authors' "
        f"signed mean with Δt = {dm.AUTHORS_JERK_DT_S:g} s (next column, same definition on our "
        "episodes). † not ranked."
    )
    return Table(
        cols,
        rows,
        not_ranked={name(EXPERT, cfg, inp)},
        caption=caption,
        config=config_labels(inp, cfg),
    )


def _number(value: Any) -> str:
    """A configured number as written (``1.0`` -> ``1``), ``–`` when the context lacks it."""
    return "–" if value is None else f"{float(value):g}"


def _lock(car: Mapping[str, Any]) -> str:
    """The car's steer lock in rad, to 4 significant digits (``0.3665``), or ``–``."""
    lock = car.get("steer_lock_rad")
    return "–" if lock is None else f"{float(lock):.4g}"


def traffic_table(inp: Inputs, cfg: ReportSteeringConfig) -> Table:
    cols = [
        Column("traffic/distance_km", "Distance (km)", lower_is_better=False),
        Column("traffic/jerk_rad_s3", "Jerk (rad/s³)"),
        Column("traffic/entropy", "Steering entropy"),
        Column("traffic/laps", "Laps", lower_is_better=False),
        Column("traffic/on_policy_mae", "On-policy MAE"),
        Column("test/mae_d2", "Test MAE (D2 rows)"),
    ]
    rows = [(name(m, cfg, inp), _km(inp.summaries[m])) for m in [*inp.models, EXPERT]]
    return Table(cols, rows, not_ranked={name(EXPERT, cfg, inp)}, config=config_labels(inp, cfg))


def parameter_table(inp: Inputs, cfg: ReportSteeringConfig) -> str:
    lines = [
        "| model | parameters (ours) | parameters (paper) | training tracks (ours) | (paper) |",
        "|---|---|---|---|---|",
    ]
    for m in inp.models:
        pp = paper.PARAMETERS.get(m)
        pt = paper.TRAIN_TRACKS.get(m)
        lines.append(
            f"| {name(m, cfg)} | {inp.parameters[m]:,} | {'–' if pp is None else f'{pp:,}'} | "
            f"{inp.n_tracks[m]} | {'–' if pt is None else pt} |"
        )
    lines.append(
        "\n`paper`: the parameter counts and training-set sizes as the PERNN paper states them "
        "(`pernn.steering.paper`)."
    )
    return "\n".join(lines) + "\n"


def per_track_frame(inp: Inputs, scenario: str, metric: str = "distance_m") -> pd.DataFrame:
    """Tracks x drivers: the mean over seeds of ``metric``."""
    e = inp.episodes[inp.episodes["scenario"] == scenario]
    table = e.pivot_table(index="track", columns="driver", values=metric, aggfunc="mean")
    order = [m for m in [*inp.models, EXPERT] if m in table.columns]
    return table[order]


def per_track_markdown(
    frame: pd.DataFrame, cfg: ReportSteeringConfig, scale: float, inp: Inputs | None = None
) -> str:
    head = ["track", *(name(c, cfg, inp) for c in frame.columns)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for track, row in frame.iterrows():
        lines.append(
            f"| {track} | " + " | ".join(fmt(float(v) * scale) for v in row.to_numpy()) + " |"
        )
    means = frame.mean(axis=0)
    lines.append("| **mean** | " + " | ".join(fmt(float(v) * scale) for v in means) + " |")
    return "\n".join(lines) + "\n"


# --- findings --------------------------------------------------------------------------------
def _paired(inp: Inputs, a: str, b: str, scenario: str = "empty") -> tuple[float, int, float]:
    """(mean per-track difference a - b in m, tracks where a drove farther, Wilcoxon p) over
    the per-track means (same tracks, same traffic)."""
    f = per_track_frame(inp, scenario)
    if a not in f or b not in f:
        return math.nan, 0, math.nan
    d = (f[a] - f[b]).dropna().to_numpy()
    if d.size == 0:
        return math.nan, 0, math.nan
    from scipy.stats import wilcoxon

    p = float(wilcoxon(d).pvalue) if np.any(d != 0) and d.size >= 5 else math.nan
    return float(d.mean()), int((d > 0).sum()), p


def _seed_ratios(inp: Inputs, a: str, b: str, key: str) -> list[float]:
    """``key`` of ``a`` over ``key`` of ``b`` seed by seed (seed k against seed k: the same
    test tracks and traffic), in seed order."""
    sa, sb = inp.per_seed.get(a, {}), inp.per_seed.get(b, {})
    out = []
    for seed in sorted(set(sa) & set(sb), key=lambda k: int(k)):
        va, vb = sa[seed].get(key), sb[seed].get(key)
        if va is not None and vb is not None and vb > 0:
            out.append(float(va) / float(vb))
    return out


def _across_seeds(ratios: Sequence[float], holds: Callable[[float], bool]) -> str:
    """How a ratio claim moves across seeds: the per-seed values and how many satisfy it."""
    if len(ratios) < 2:
        return ""
    return (
        f" Across seeds (seed k against seed k): {', '.join(f'{r:.2f}' for r in ratios)}; "
        f"it holds for {sum(holds(r) for r in ratios)} of {len(ratios)} seed pairs."
    )


def findings(inp: Inputs, cfg: ReportSteeringConfig) -> list[str]:
    """Statements computed from the numbers, including where PERNN loses."""
    out: list[str] = []
    models = inp.models
    dist = {m: _stat(inp, m, "empty/distance_m")[0] for m in [*models, EXPERT]}
    jerk = {m: _stat(inp, m, "empty/jerk_rad_s3")[0] for m in models}
    mae = {m: _stat(inp, m, "test/mae")[0] for m in models}
    ranked = sorted(models, key=lambda m: -dist[m])
    out.append(
        "Distance before leaving the track (empty road, mean over test tracks and seeds), "
        "farthest first: "
        + ", ".join(f"{name(m, cfg)} {dist[m]:.0f} m" for m in ranked)
        + f"; the expert through the same harness {dist[EXPERT]:.0f} m."
    )
    out.append(
        "Test MAE, best first: "
        + ", ".join(f"{name(m, cfg)} {fmt(mae[m])}" for m in sorted(models, key=lambda m: mae[m]))
        + "."
    )
    if "pernn" in models and "fcnn_large" in models:
        ratio = dist["pernn"] / dist["fcnn_large"] if dist["fcnn_large"] > 0 else math.nan
        diff, wins, p = _paired(inp, "pernn", "fcnn_large")
        n = len(per_track_frame(inp, "empty"))
        holds = ratio >= ABOUT_AS_FAR
        pd_, pl_ = paper.TABLE2["pernn"]["distance_m"], paper.TABLE2["fcnn_large"]["distance_m"]
        out.append(
            f"Claim 'PERNN ({inp.parameters['pernn']:,} parameters, {inp.n_tracks['pernn']} "
            f"tracks) drives about as far as FCNN-large ({inp.parameters['fcnn_large']:,}, "
            f"{inp.n_tracks['fcnn_large']} tracks)': {'holds' if holds else 'does not hold'} "
            f"here as a ratio (PERNN/FCNN-large distance = {ratio:.2f}; 'about as far' = at least "
            f"{ABOUT_AS_FAR:.0%}); PERNN drove farther on {wins} of {n} test tracks, mean "
            f"per-track difference {diff:+.0f} m, Wilcoxon signed-rank p = {fmt(p)}. In absolute "
            f"terms neither drives far: {dist['pernn']:.0f} and {dist['fcnn_large']:.0f} m "
            f"against the paper's {pd_:.0f} and {pl_:.0f} m ({paper.TABLE}) and the expert's "
            f"{dist[EXPERT]:.0f} m through the same harness."
            + _across_seeds(
                _seed_ratios(inp, "pernn", "fcnn_large", "empty/distance_m"),
                lambda r: r >= ABOUT_AS_FAR,
            )
        )
    physics = [m for m in ("pinn", "penn", "pernn") if m in models]
    fcnn_all = [m for m in models if m.startswith("fcnn")]
    if physics and fcnn_all:
        dp = float(np.mean([dist[m] for m in physics]))
        df = float(np.mean([dist[m] for m in fcnn_all]))
        best_fcnn = max(fcnn_all, key=lambda m: dist[m])
        beaten = [m for m in physics if dist[m] > dist[best_fcnn]]
        out.append(
            f"Physics-informed models ({', '.join(name(m, cfg) for m in physics)}, "
            f"{_tracks(inp, physics)}) drove {dp:.0f} m on average, the FCNNs {df:.0f} m; "
            f"{len(beaten)} of {len(physics)} beat the best FCNN ({name(best_fcnn, cfg)}, "
            f"{dist[best_fcnn]:.0f} m)."
        )
    if "pernn" in models:
        fcnns = [m for m in models if m.startswith("fcnn")]
        lower = [m for m in fcnns if jerk["pernn"] < jerk[m]]
        rel = ", ".join(f"{name(m, cfg)} {jerk['pernn'] / jerk[m]:.2f}" for m in fcnns)
        verdict = (
            "holds"
            if len(lower) == len(fcnns) and all(jerk["pernn"] < FAR_LESS * jerk[m] for m in fcnns)
            else "does not hold"
        )
        out.append(
            f"Claim 'PERNN steers with far less jerk than the FCNNs' (taken as less than "
            f"{FAR_LESS:.0%} of each FCNN's): {verdict}: PERNN's jerk is {fmt(jerk['pernn'])} "
            "rad/s³, ratio to "
            f"{rel}; lower than {len(lower)} of {len(fcnns)} FCNNs."
            + "".join(
                f" Per seed against {name(m, cfg)}: " + ", ".join(f"{r:.2f}" for r in rs) + "."
                for m in fcnns
                if len(rs := _seed_ratios(inp, "pernn", m, "empty/jerk_rad_s3")) >= 2
            )
        )
        best = ranked[0]
        out.append(
            f"PERNN ranks {ranked.index('pernn') + 1} of {len(models)} by distance"
            + ("" if best == "pernn" else f" (best: {name(best, cfg)})")
            + f" and {sorted(models, key=lambda m: mae[m]).index('pernn') + 1} of "
            f"{len(models)} by test MAE."
        )
        for other in ("penn", "pinn", "fcnn_small"):
            if other in models:
                diff, wins, p = _paired(inp, "pernn", other)
                out.append(
                    f"PERNN vs {name(other, cfg)} ({_same_tracks(inp, 'pernn', other)}): distance "
                    f"{dist['pernn']:.0f} vs {dist[other]:.0f} m (farther on {wins} tracks, "
                    f"p = {fmt(p)}), test MAE {fmt(mae['pernn'])} vs {fmt(mae[other])}."
                )
    fcnn_sizes = [m for m in ("fcnn_small", "fcnn_medium", "fcnn_large") if m in models]
    if len(fcnn_sizes) >= 2:
        maes = [mae[m] for m in fcnn_sizes]
        dists = [dist[m] for m in fcnn_sizes]
        mono = all(a > b for a, b in itertools.pairwise(maes))
        mono_d = all(a < b for a, b in itertools.pairwise(dists))
        out.append(
            f"FCNN data-size study ({', '.join(str(inp.n_tracks[m]) for m in fcnn_sizes)} "
            f"tracks): test MAE {'falls' if mono else 'does not fall monotonically'} "
            f"({', '.join(fmt(v) for v in maes)}); distance "
            f"{'grows' if mono_d else 'does not grow monotonically'} "
            f"({', '.join(f'{v:.0f}' for v in dists)} m)."
        )
    if len(models) >= 3:
        from scipy.stats import spearmanr

        rho = float(spearmanr([mae[m] for m in models], [dist[m] for m in models]).statistic)
        if rho > 0.3:
            verdict = "the models with the lower test MAE drove less far"
        elif rho < -0.3:
            verdict = "the models with the lower test MAE drove farther"
        else:
            verdict = "test MAE says little about live distance"
        out.append(
            f"Offline accuracy and driving: Spearman correlation of test MAE with live distance "
            f"over the {len(models)} models = {rho:+.2f}: {verdict}."
        )
    left = inp.episodes[(inp.episodes["driver"] != EXPERT)]
    share = float(left["left_track"].mean()) if len(left) else math.nan
    short = float((left["distance_m"] < SHORT_EPISODE_M).mean()) if len(left) else math.nan
    out.append(
        f"Of {len(left)} live model episodes, {share:.0%} ended by leaving the track and "
        f"{short:.0%} before {SHORT_EPISODE_M / 1000:g} km; the expert left the track in "
        f"{_stat(inp, EXPERT, 'empty/left_track')[0]:.0%} of its empty-road episodes."
    )
    mae_on = {m: _stat(inp, m, "empty/on_policy_mae")[0] for m in models}
    out.append(
        "Compounding error: on the states the models visit, their steering differs from the "
        "expert's by "
        + ", ".join(f"{name(m, cfg)} {fmt(mae_on[m])}" for m in models)
        + " (mean absolute command), against a test MAE of "
        + f"{fmt(min(mae.values()))}–{fmt(max(mae.values()))} on the expert's own states."
    )
    cats = inp.split.get("categories", {})
    n_test = inp.split.get("rows", {}).get("test", 0)
    counts = ", ".join(f"{c} {cats.get(c, 0)}" for c in ("A", "B", "C"))
    out.append(
        f"Scenario categories on the {n_test:,} cleaned test rows: {counts} rows (the paper's "
        "1-based O8..O10 lie to the car's left, so opponents rarely qualify)."
    )
    speed_train = inp.split.get("train_mean_speed_kmh")
    speed_live = _stat(inp, EXPERT, "empty/mean_speed_kmh")[0]
    if speed_train:
        slower = "below" if speed_live < speed_train else "at or above"
        expert = inp.expert or "the expert"
        out.append(
            f"Speed: the shared controller drives at {speed_live:.0f} km/h on average (expert "
            f"steering), the demonstrations at {speed_train:.0f} km/h ({expert} at its own "
            f"pace), so every model steers at speeds {slower} its training data's mean."
        )
    return out


def _tracks(inp: Inputs, models: Sequence[str]) -> str:
    """The models' training-set sizes: ``6 tracks`` when they share one, else ``6/14 tracks``."""
    sizes = sorted({inp.n_tracks[m] for m in models if m in inp.n_tracks})
    return f"{'/'.join(str(n) for n in sizes) or '–'} tracks"


def _same_tracks(inp: Inputs, a: str, b: str) -> str:
    """``both trained on the same 6 tracks``, or ``trained on 6 vs 14 tracks``."""
    ta, tb = inp.train_tracks.get(a), inp.train_tracks.get(b)
    if ta and tb and set(ta) == set(tb):
        return f"both trained on the same {len(ta)} tracks"
    return f"trained on {inp.n_tracks.get(a, '–')} vs {inp.n_tracks.get(b, '–')} tracks"


# --- figures ---------------------------------------------------------------------------------
def _scatter(
    inp: Inputs,
    cfg: ReportSteeringConfig,
    x_of: Mapping[str, float],
    key: str,
    paper_x: Mapping[str, float],
    paper_y: Mapping[str, float],
    xlabel: str,
    ylabel: str,
    path: Path,
    logx: bool = False,
    scale: float = 1.0,
) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, m in enumerate(inp.models):
        mean, sd = _stat(inp, m, key)
        color = f"C{i}"
        ax.errorbar(
            x_of[m],
            mean * scale,
            yerr=sd * scale if math.isfinite(sd) else None,
            fmt="o",
            color=color,
            capsize=3,
            label=f"{name(m, cfg)} (ours)",
        )
        if m in paper_y and m in paper_x:
            ax.plot(paper_x[m], paper_y[m] * scale, "x", color=color, ms=8)
    ax.plot([], [], "kx", label=f"paper ({paper.TABLE})")
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def _intermediates(
    results_root: Path, models: Sequence[str], cfg: ReportSteeringConfig, out_dir: Path
) -> tuple[Path | None, pd.DataFrame]:
    frames = []
    for m in models:
        f = results_root / m / "intermediates.parquet"
        if f.exists():
            frames.append(io.read_parquet(f).assign(model=m))
    if not frames:
        return None, pd.DataFrame()
    df = pd.concat(frames, ignore_index=True)
    df["category"] = df["scenario_category"].replace("", "other")
    cats = ["A", "B", "C", "other"]
    fig, axes = plt.subplots(2, len(frames) + 1, figsize=(4 * (len(frames) + 1), 6.5))
    panels = [(m, df[df["model"] == m], "theta_pred", "lookahead_pred") for m in df.model.unique()]
    panels.append(
        (
            "heuristic labels",
            df[df["model"] == df["model"].iloc[0]],
            "theta_label",
            "lookahead_label",
        )
    )
    for j, (title, part, th, la) in enumerate(panels):
        for cat in cats:
            sub = part[part["category"] == cat]
            if len(sub) == 0:
                continue
            axes[0, j].hist(
                np.degrees(sub[th]),
                bins=60,
                range=(-90, 90),
                density=True,
                histtype="step",
                label=f"{cat} (n={len(sub)})",
            )
            axes[1, j].hist(
                sub[la], bins=60, range=(0, 200), density=True, histtype="step", label=cat
            )
        axes[0, j].set_title(name(title, cfg) if title in DISPLAY else title)
        axes[0, j].set_xlabel("heading θ (deg, + right)")
        axes[1, j].set_xlabel("look-ahead l (m)")
        axes[0, j].legend(fontsize=7)
    fig.suptitle("Intermediate variables on held-out test rows by the paper's scenario category")
    path = save_figure(fig, out_dir / "intermediate_variables.png")
    summary = (
        df.groupby(["model", "category"])
        .agg(
            n=("theta_pred", "size"),
            theta_deg_mean=("theta_pred", lambda s: float(np.degrees(s).mean())),
            theta_deg_sd=("theta_pred", lambda s: float(np.degrees(s).std())),
            lookahead_m_mean=("lookahead_pred", "mean"),
            lookahead_m_sd=("lookahead_pred", "std"),
            label_theta_deg_mean=("theta_label", lambda s: float(np.degrees(s).mean())),
            label_lookahead_m_mean=("lookahead_label", "mean"),
        )
        .reset_index()
    )
    return path, summary


def figures(
    inp: Inputs,
    cfg: ReportSteeringConfig,
    results_root: Path,
    models_root: Path,
    out_dir: Path,
) -> dict[str, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    params = {m: float(inp.parameters[m]) for m in inp.models}
    tracks = {m: float(inp.n_tracks[m]) for m in inp.models}
    p_params = {m: float(v) for m, v in paper.PARAMETERS.items()}
    p_tracks = {m: float(v) for m, v in paper.TRAIN_TRACKS.items()}
    p_mae, p_dist = paper.column("mae"), paper.column("distance_m")
    specs = [
        (
            "mae_vs_parameters",
            params,
            "test/mae",
            p_params,
            p_mae,
            "parameters",
            "test MAE",
            True,
            1.0,
        ),
        (
            "mae_vs_tracks",
            tracks,
            "test/mae",
            p_tracks,
            p_mae,
            "training tracks",
            "test MAE",
            False,
            1.0,
        ),
        (
            "distance_vs_parameters",
            params,
            "empty/distance_m",
            p_params,
            p_dist,
            "parameters",
            "distance before leaving the track (m)",
            True,
            1.0,
        ),
        (
            "distance_vs_tracks",
            tracks,
            "empty/distance_m",
            p_tracks,
            p_dist,
            "training tracks",
            "distance before leaving the track (m)",
            False,
            1.0,
        ),
    ]
    for key, xs, metric, px, py, xl, yl, logx, scale in specs:
        paths[key] = _scatter(
            inp, cfg, xs, metric, px, py, xl, yl, out_dir / f"{key}.png", logx, scale
        )
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, m in enumerate([*inp.models, EXPERT]):
        d, dsd = _stat(inp, m, "empty/distance_m")
        j, jsd = _stat(inp, m, "empty/jerk_rad_s3")
        ax.errorbar(
            j,
            d,
            xerr=jsd if math.isfinite(jsd) else None,
            yerr=dsd if math.isfinite(dsd) else None,
            fmt="o",
            color=f"C{i}",
            capsize=3,
            label=name(m, cfg, inp),
        )
    ax.set_xlabel("steering jerk (rad/s³)")
    ax.set_ylabel("distance before leaving the track (m)")
    ax.legend(fontsize=7)
    paths["distance_vs_jerk"] = save_figure(fig, out_dir / "distance_vs_jerk.png")
    inter, summary = _intermediates(results_root, cfg.intermediate_models, cfg, out_dir)
    if inter is not None:
        paths["intermediate_variables"] = inter
        io.write_csv(summary, out_dir / "intermediate_variables.csv", index=False)
    trace = _trace_figure(inp, cfg, results_root, out_dir)
    if trace is not None:
        paths["steering_traces"] = trace
    paths["learning_curves"] = _learning_curves(inp, cfg, models_root, out_dir)
    return paths


def _trace_figure(
    inp: Inputs, cfg: ReportSteeringConfig, results_root: Path, out_dir: Path
) -> Path | None:
    fig, ax = plt.subplots(figsize=(10, 3.8))
    drawn = 0
    for i, m in enumerate([*inp.models, EXPERT]):
        f = results_root / m / "traces.parquet"
        if not f.exists():
            continue
        t = io.read_parquet(
            f, columns=["driver", "seed", "track", "scenario", "dist_raced", "steer", "time_s"]
        )
        seed = -1 if m == EXPERT else cfg.trace_seed
        part = t[(t.track == cfg.trace_track) & (t.scenario == "empty") & (t.seed == seed)]
        part = part[part.time_s >= 0]
        if len(part):
            ax.plot(part.dist_raced, part.steer, lw=0.8, color=f"C{i}", label=name(m, cfg, inp))
            drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("distance raced (m)")
    ax.set_ylabel("applied steering command")
    ax.set_title(
        f"Steering on {cfg.trace_track} (empty road, seed {cfg.trace_seed}) until "
        "leaving the track"
    )
    ax.legend(fontsize=7, ncol=4)
    return save_figure(fig, out_dir / "steering_traces.png")


def _learning_curves(
    inp: Inputs, cfg: ReportSteeringConfig, models_root: Path, out_dir: Path
) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, m in enumerate(inp.models):
        h = models_root / m / f"seed_{cfg.trace_seed}" / "history.csv"
        if h.exists():
            df = pd.read_csv(h)
            if "val/steer_mae" in df:
                ax.plot(df["global_epoch"], df["val/steer_mae"], color=f"C{i}", label=name(m, cfg))
    ax.set_xlabel("epoch (all phases)")
    ax.set_ylabel("validation MAE of the steering command")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    return save_figure(fig, out_dir / "learning_curves.png")


# --- the report ------------------------------------------------------------------------------
def load_traces(results_root: Path, drivers: Sequence[str]) -> pd.DataFrame:
    """The live steering traces (driver, seed, track, scenario, steer) of every driver."""
    frames = []
    for m in drivers:
        f = results_root / m / "traces.parquet"
        if f.exists():
            frames.append(
                io.read_parquet(f, columns=["driver", "seed", "track", "scenario", "steer"])
            )
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def write_report(
    inp: Inputs,
    cfg: ReportSteeringConfig,
    figs: Mapping[str, Path],
    out_md: Path,
    tables_dir: Path,
    context: Mapping[str, Any],
    traces: pd.DataFrame | None = None,
    dagger: tuple[Inputs, Mapping[str, Mapping[str, Any]], pd.DataFrame | None] | None = None,
) -> str:
    """``dagger``: the DAgger policies' inputs, their per-round metrics and traces (adds the
    DAgger section)."""
    authors = authors_jerk_by_seed(traces) if traces is not None and len(traces) else {}
    t2 = table2(inp, cfg, authors)
    tt = traffic_table(inp, cfg)
    t2.write(tables_dir / "table2")
    tt.write(tables_dir / "traffic")
    empty_tracks = per_track_frame(inp, "empty")
    traffic_tracks = per_track_frame(inp, "traffic")
    io.write_csv(empty_tracks, tables_dir / "per_track_distance_empty.csv")
    io.write_csv(traffic_tracks, tables_dir / "per_track_distance_traffic.csv")
    io.write_csv(inp.episodes, tables_dir / "episodes.csv", index=False)
    mae_tracks = pd.DataFrame(
        {
            name(m, cfg): pd.DataFrame(inp.test_mae_per_track.get(m, {})).mean(axis=1)
            for m in inp.models
        }
    )
    io.write_csv(mae_tracks, tables_dir / "per_track_test_mae.csv")
    configs = configuration_frame(
        {m: inp.configs.get(m, {}) for m in inp.models}, lambda m: name(m, cfg)
    )
    io.write_csv(configs, tables_dir / "configurations.csv", index=False)
    n_tuned = sum(inp.config_label(m) == "tuned" for m in inp.models)
    seeds = sorted({int(s) for m in inp.models for s in inp.per_seed[m]})
    split = inp.split
    car = inp.car
    speed = {m: v.get("ticks_per_s", math.nan) for m, v in inp.live_speed.items()}
    parts = [
        "# TORCS steering: physics-encoded networks vs FCNNs, driving live on unseen tracks\n",
        f"Seeds {seeds} (mean ± sd over seeds), commit "
        f"{context.get('git_commit')}. Generated by `dvc repro report_steering`. "
        f"Configurations: {n_tuned} of {len(inp.models)} models at their tuned configuration "
        "(column `config`; see Configurations below).\n",
        "## Set-up\n",
        f"- Test tracks ({len(split['tracks']['test'])}, never trained or validated on): "
        f"{', '.join(split['tracks']['test'])}. Validation: "
        f"{', '.join(split['tracks']['val'])}. Training sets: "
        + "; ".join(f"{k} = {v['n_tracks']} tracks" for k, v in split["train_sets"].items())
        + ".",
        f"- Inputs: {split['n_features']} features (the authors' set); scalers fitted on each "
        f"model's training rows. Training rows: every {context.get('stride')}th tick; the "
        f"steering loss on {context.get('phase2_data')} rows.",
        f"- Pure pursuit with the wheelbase of {car.get('car')}: {car.get('wheelbase_m')} m "
        f"({car.get('source')}), steer lock {fmt(car.get('steer_lock_rad'))} rad.",
        f"- Live: every seed of every model drives every test track once on an empty road and "
        f"once in traffic ({', '.join(SCENARIOS)}), up to {context.get('max_distance_m'):.0f} m "
        f"or {context.get('max_time_s'):.0f} s of race time, ending at the first tick with "
        f"|trackPos| > {_number(context.get('offtrack_trackpos'))}. One shared speed "
        f"controller and gear logic for every driver ({context.get('controller')}); the "
        f"expert's ({inp.expert or '–'}) steering through the same harness is the upper "
        "reference.",
        f"- Steering entropy: Nakayama's, α = {fmt(split.get('entropy_alpha_cmd'))} (command "
        "units) from the expert's clean demonstrations on the training tracks.\n",
        "## Table 2 (empty road)\n",
        t2.markdown(),
        "\n## Traffic\n",
        tt.markdown(),
        "\n## Configurations\n",
        "`tuned`: trained over the seeds at the best configuration of its own Optuna study "
        "(validation tracks only, `docs/tuning.md`); `default`: the configuration in "
        "params.yaml (no study ran: `tune_steering.n_trials: 0`, or "
        "`train_steering.use_tuned: false`). `val default` / `val best` are the study's "
        "validation objective (`tune_steering.metric`, one trial seed) for the params.yaml "
        "configuration (trial 0) and for the best trial. A tuned FCNN's layer sizes come from "
        "the study, so its name (small, medium, large) then names its training set only.\n",
        configuration_table(configs),
        "\n## Parameters\n",
        parameter_table(inp, cfg),
        "\n## Findings (computed from the numbers above)\n",
        "\n".join(f"- {f}" for f in findings(inp, cfg)) + "\n",
        "\n## Per-track distance before leaving the track (km, mean over seeds)\n",
        "Empty road:\n",
        per_track_markdown(empty_tracks, cfg, 1e-3, inp),
        "\nTraffic:\n",
        per_track_markdown(traffic_tracks, cfg, 1e-3, inp),
        "\n## Live evaluation throughput (ticks/s, whole stage incl. simulator start-up)\n",
        ", ".join(f"{name(m, cfg, inp)} {v:.0f}" for m, v in speed.items()) + "\n",
    ]
    if dagger is not None:
        dg, rounds, dg_traces = dagger
        dg_authors = (
            authors_jerk_by_seed(dg_traces) if dg_traces is not None and len(dg_traces) else {}
        )
        parts += dagger_parts(inp, dg, rounds, cfg, context, tables_dir, dg_authors)
    return write_markdown(parts, figs, out_md)


# --- DAgger ----------------------------------------------------------------------------------
def clean_lap_fraction(inp: Inputs, model: str, scenario: str) -> float:
    """Share of a driver's (track, seed) episodes that completed at least one lap before
    leaving the track."""
    e = inp.episodes[(inp.episodes["driver"] == model) & (inp.episodes["scenario"] == scenario)]
    return float((e["laps"] >= 1).mean()) if len(e) else math.nan


def _ms(inp: Inputs, model: str, key: str, scale: float = 1.0, digits: int = 0) -> str:
    mean, sd = _stat(inp, model, key)
    if not math.isfinite(mean):
        return "–"
    sd_text = f" ± {sd * scale:.{digits}f}" if math.isfinite(sd) else ""
    return f"{mean * scale:.{digits}f}{sd_text}"


def bc_vs_dagger_table(bc: Inputs, dg: Inputs, cfg: ReportSteeringConfig) -> str:
    """Per model: behaviour cloning and DAgger on the same test tracks, seeds and harness."""
    head = (
        "| model | training | distance empty (m) | distance traffic (m) | laps empty | "
        "clean lap empty | clean lap traffic | on-policy MAE empty | mean speed (km/h) |"
    )
    lines = [head, "|" + "---|" * 9]
    for label, inp, models in (("BC", bc, bc.models), ("DAgger", dg, dg.models)):
        for m in models:
            lines.append(
                f"| {name(m, cfg, inp)} | {label} | {_ms(inp, m, 'empty/distance_m')} | "
                f"{_ms(inp, m, 'traffic/distance_m')} | {_ms(inp, m, 'empty/laps', digits=2)} | "
                f"{clean_lap_fraction(inp, m, 'empty'):.0%} | "
                f"{clean_lap_fraction(inp, m, 'traffic'):.0%} | "
                f"{_ms(inp, m, 'empty/on_policy_mae', digits=3)} | "
                f"{_ms(inp, m, 'empty/mean_speed_kmh')} |"
            )
    e = EXPERT
    lines.append(
        f"| {name(e, cfg, bc)} | expert | {_ms(bc, e, 'empty/distance_m')} | "
        f"{_ms(bc, e, 'traffic/distance_m')} | {_ms(bc, e, 'empty/laps', digits=2)} | "
        f"{clean_lap_fraction(bc, e, 'empty'):.0%} | {clean_lap_fraction(bc, e, 'traffic'):.0%} "
        f"| – | {_ms(bc, e, 'empty/mean_speed_kmh')} |"
    )
    return "\n".join(lines) + "\n"


def _every(stride: Any) -> str:
    """``every tick``, ``every 2nd tick``, ``every 10th tick``."""
    if stride is None:
        return "every –th tick"
    k = int(stride)
    if k == 1:
        return "every tick"
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"every {k}{suffix} tick"


def _share(value: float) -> str:
    return f"{value:.0%}" if math.isfinite(value) else "–"


def _count(value: float) -> str:
    return f"{value:.0f}" if math.isfinite(value) else "–"


def rounds_table(
    rounds: Mapping[str, Mapping[str, Any]], models: Sequence[str], cfg: ReportSteeringConfig
) -> str:
    """Per model and round, mean over seeds on the model's training tracks: the policy that
    drove (round r drives round r-1's policy; the last line drives the final policy), its
    on-policy MAE against the expert, the distance it drove on its own (to the expert's first
    takeover, or to the end of the episode), the share of ticks the expert had taken over, the
    ticks collected and the training rows; then the validation MAE of the policy trained in
    that round."""
    lines = [
        "| model | round | beta | policy driving | on-policy MAE empty | on-policy MAE traffic | "
        "policy distance empty (m) | policy distance traffic (m) | expert took over | ticks | "
        "training rows | val MAE |",
        "|" + "---|" * 12,
    ]

    def own(i: Mapping[str, Any], scen: str) -> Any:
        v = i.get(scen) or {}
        return v.get("policy_distance_m_mean", v.get("distance_m_mean"))

    def share(i: Mapping[str, Any]) -> float:
        parts = [i.get(k) or {} for k in ("empty", "traffic")]
        ticks = sum(float(p.get("ticks", 0)) for p in parts)
        taken = sum(float(p.get("ticks", 0)) * float(p.get("takeover_fraction", 0)) for p in parts)
        return taken / ticks if ticks else math.nan

    for m in models:
        seeds = (rounds.get(m) or {}).get("seeds") or {}
        by_round: dict[int, list[Mapping[str, Any]]] = {}
        for s in seeds.values():
            for r in s.get("rounds", []):
                by_round.setdefault(int(r["round"]), []).append(r)
        for r, items in sorted(by_round.items()):

            def mean(get: Any, items: list[Mapping[str, Any]] = items) -> float:
                vals = [float(v) for v in (get(i) for i in items) if v is not None]
                vals = [v for v in vals if math.isfinite(v)]
                return float(np.mean(vals)) if vals else math.nan

            driving = (
                "expert" if r == 0 else ("final" if items[0].get("final") else f"round {r - 1}")
            )
            lines.append(
                f"| {name(m, cfg)} | {r} | {items[0].get('beta', math.nan):g} | {driving} | "
                f"{fmt(mean(lambda i: (i.get('empty') or {}).get('policy_mae')))} | "
                f"{fmt(mean(lambda i: (i.get('traffic') or {}).get('policy_mae')))} | "
                f"{mean(lambda i: own(i, 'empty')):.0f} | "
                f"{mean(lambda i: own(i, 'traffic')):.0f} | "
                f"{_share(mean(share)) if r else '–'} | "
                f"{mean(lambda i: i.get('ticks')):.0f} | "
                f"{_count(mean(lambda i: i.get('train_rows')))} | "
                f"{fmt(mean(lambda i: (i.get('val') or {}).get('steer_mae')))} |"
            )
    return "\n".join(lines) + "\n"


def _takeover_text(d: Mapping[str, Any]) -> str:
    t = d.get("takeover")
    if not t:
        return "No takeover: an episode ends where the policy first leaves the track."
    return (
        "SafeDAgger-style takeover: from the first tick with |trackPos| > "
        f"{t['enter_trackpos']:g} (or |angle| > {t['enter_angle_rad']:g} rad) the expert "
        f"steers until |trackPos| < {t['exit_trackpos']:g} and |angle| < "
        f"{t['exit_angle_rad']:g} rad, then the policy again; every tick keeps the expert's "
        "label, so a round covers whole tracks, not only the stretch before the first mistake."
    )


def _validation_text(d: Mapping[str, Any]) -> str:
    if d.get("validation") == "harness":
        return (
            "Each round's model is selected (early stopping, best epoch) on the expert alone "
            "through the live harness on the validation tracks (at the harness's speeds; "
            "never training data)."
        )
    return (
        "Each round's model is selected (early stopping, best epoch) on the racing-pace "
        "demonstrations of the validation tracks."
    )


def dagger_goal(
    bc: Inputs,
    dg: Inputs,
    rounds: Mapping[str, Mapping[str, Any]],
    cfg: ReportSteeringConfig,
) -> list[str]:
    """Where DAgger got against the goal (a DAgger PERNN at >= 90% of the expert's distance,
    with a clean lap on most test tracks), model by model against behaviour cloning, and
    which round each seed's returned policy came from."""
    out: list[str] = []
    for scen in ("empty", "traffic"):
        expert = _stat(bc, EXPERT, f"{scen}/distance_m")[0]
        parts = []
        for m in dg.models:
            d_dg, d_bc = (
                _stat(dg, m, f"{scen}/distance_m")[0],
                _stat(bc, m, f"{scen}/distance_m")[0],
            )
            share = d_dg / expert if expert > 0 else math.nan
            gain = d_dg / d_bc if d_bc > 0 else math.nan
            parts.append(f"{name(m, cfg, dg)} {share:.0%} ({gain:.1f}× its BC distance)")
        out.append(
            f"Distance as a share of the expert's ({'empty road' if scen == 'empty' else scen}, "
            f"{expert:.0f} m): " + ", ".join(parts) + "."
        )
    e = dg.episodes
    for m in dg.models:
        if m != "pernn":
            continue
        mine = e[(e["driver"] == m) & (e["scenario"] == "empty")]
        if not len(mine):
            continue
        per_track = mine.groupby("track")["laps"].apply(lambda x: float((x >= 1).mean()))
        most = int((per_track > 0.5).sum())
        any_ = int((per_track > 0).sum())
        out.append(
            f"Goal 'a DAgger PERNN drives at least 90% of the expert's distance and finishes a "
            f"clean lap on most test tracks' (empty road): "
            f"{_stat(dg, m, 'empty/distance_m')[0] / _stat(bc, EXPERT, 'empty/distance_m')[0]:.0%}"
            f" of the expert's distance; a clean lap with most seeds on {most} of "
            f"{len(per_track)} test tracks, with at least one seed on {any_}."
        )
    missing = [m for m in bc.models if m not in dg.models]
    if missing:
        out.append(
            "No DAgger in this run for "
            + ", ".join(name(m, cfg, bc) for m in missing)
            + " (not in `dagger_steering.models`; the paper profile runs every model): the "
            "DAgger tables compare the others, and a claim against a missing model is not "
            "judged on DAgger."
        )
    chosen = {
        m: [s.get("selected_round") for s in ((rounds.get(m) or {}).get("seeds") or {}).values()]
        for m in dg.models
    }
    if any(v and v[0] is not None for v in chosen.values()):
        out.append(
            "Returned policy per seed (the round that drove farthest on the validation "
            "tracks): "
            + ", ".join(
                f"{name(m, cfg, dg)} rounds {', '.join(str(r) for r in v)}"
                for m, v in chosen.items()
                if v
            )
            + "."
        )
    return out


def dagger_parts(
    bc: Inputs,
    dg: Inputs,
    rounds: Mapping[str, Mapping[str, Any]],
    cfg: ReportSteeringConfig,
    context: Mapping[str, Any],
    tables_dir: Path,
    authors: Mapping[str, Any],
) -> list[str]:
    """The DAgger section: BC vs DAgger, Table 2 and its findings on the DAgger policies, and
    the per-round evidence (on-policy MAE on the training tracks)."""
    d = context.get("dagger") or {}
    t2 = table2(dg, cfg, authors)
    t2.write(tables_dir / "table2_dagger")
    beta = ", ".join(f"{b:g}" for b in d.get("beta", []))
    return [
        "\n## DAgger: on-policy data with the hosted expert\n",
        f"Each seed of each model runs {d.get('rounds')} rounds (β per round: {beta}) on its "
        "own training tracks only (never a validation or test track): round 0 drives the "
        "expert alone through the live harness (the shared speed controller), round r ≥ 1 "
        "drives round r−1's policy mixed with the expert by β (applied = β·expert + (1−β)·"
        "policy); every visited tick is labelled with the hosted expert's command at that "
        f"tick, {_every(d.get('stride'))} goes into the aggregate "
        f"({'with' if d.get('demonstrations') else 'without'} the racing-pace "
        "demonstrations), and the model is retrained on it (its phases as configured). "
        f"Per round at most {d.get('max_ticks_per_round')} ticks, episodes up to "
        f"{_number(d.get('max_distance_m'))} m. {_takeover_text(d)} {_validation_text(d)} "
        "The DAgger policies are then driven on the same test tracks, seeds and traffic as "
        "behaviour cloning (BC), with no takeover.\n",
        bc_vs_dagger_table(bc, dg, cfg),
        "\n`clean lap`: share of (track, seed) episodes that completed a lap before leaving "
        "the track. Mean ± sd over seeds.\n",
        "\n".join(f"- {f}" for f in dagger_goal(bc, dg, rounds, cfg)) + "\n",
        "\n### Per round, on the training tracks\n",
        rounds_table(rounds, dg.models, cfg),
        "\n### Table 2 with the DAgger policies (empty road)\n",
        t2.markdown(),
        "\n### Findings on the DAgger policies (computed from the numbers above)\n",
        "\n".join(f"- {f}" for f in findings(dg, cfg)) + "\n",
    ]


def summary_metrics(inp: Inputs) -> dict[str, float]:
    out: dict[str, float] = {}
    for m in [*inp.models, EXPERT]:
        for k in (
            "test/mae",
            "empty/distance_m",
            "empty/jerk_rad_s3",
            "empty/entropy",
            "traffic/distance_m",
        ):
            mean, _ = _stat(inp, m, k)
            if math.isfinite(mean):
                out[f"{m}/{k}"] = mean
    return out

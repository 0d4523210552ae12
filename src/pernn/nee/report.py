"""``reports/nee.md``: our Table 3 beside the paper's, the gap-length table, figures, findings.

Everything here is computed from the evaluation stages' metric files and prediction tables;
nothing is typed in except the paper's published numbers (:mod:`pernn.nee.paper`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from pernn import io
from pernn.metrics import AUTHORS_MMD_GAMMA
from pernn.nee import paper
from pernn.nee.record import SUFFIX as RECORD_SUFFIX
from pernn.report import (
    Column,
    Table,
    config_label,
    configuration_table,
    fmt,
    fmt_mean_sd,
    paper_source,
    save_figure,
    write_markdown,
)
from pernn.report import configuration_frame as report_configuration_frame

log = logging.getLogger(__name__)

DISPLAY = {
    "pernn": "PERNN",
    "pernn_noskip": "PERNN-NoSkip",
    "penn": "PENN",
    "penn_noskip": "PENN-NoSkip",
    "pinn": "PINN",
    "fcnn": "FCNN",
    "rf": "RF",
    "xgb": "XGB",
    "rf_drivers": "RF (drivers only)",
    "xgb_drivers": "XGB (drivers only)",
    "pernn_met": "PERNN-met",
    "pernn_noskip_met": "PERNN-NoSkip-met",
    "pinn_met": "PINN-met",
    "fcnn_met": "FCNN-met",
    "rf_drivers_met": "RF-met",
    "xgb_drivers_met": "XGB-met",
    "persistence": "Persistence",
    "mds": "MDS",
    "lloyd_taylor": "Physics alone (Lloyd-Taylor)",
    "lloyd_taylor_cal": "Calibration alone (Lloyd-Taylor)",
    "partition_reco": "Partitioning Reco†",
}
MODE_NAMES = {"": "roll-out", "reco": "Reco, driver-only", "reco_cal": "Reco, calibrated"}
REFERENCE_ORDER = ("mds", "lloyd_taylor", "lloyd_taylor_cal", "persistence", "partition_reco")


@dataclass(frozen=True)
class ReportNeeConfig:
    trace_models: tuple[str, ...] = ("pernn", "penn", "pinn", "fcnn", "rf_drivers")
    trace_references: tuple[str, ...] = ("mds", "persistence")
    trace_seed: int = 0
    display: dict[str, str] = field(default_factory=dict)
    gap_model: str = "pernn"  # the physics-encoded model the gap-filling findings judge
    feature_set_names: dict[str, str] = field(default_factory=dict)  # set -> words


def name(key: str, cfg: ReportNeeConfig) -> str:
    """Display name of a model, a reference or a fill variant (``pernn:reco_cal``); a model's
    chosen variant (``pernn:chosen``) is shown by the model's name alone."""
    base, _, mode = key.partition(":")
    if base.endswith(RECORD_SUFFIX) and base not in cfg.display and base not in DISPLAY:
        return name(base.removesuffix(RECORD_SUFFIX) + (":" + mode if mode else ""), cfg) + (
            " (whole record)"
        )
    label = cfg.display.get(base, DISPLAY.get(base, base))
    suffix = {"reco": " (Reco, driver-only)", "reco_cal": " (Reco, calibrated)"}
    return label + suffix.get(mode, "")


def variant_name(key: str) -> str:
    """``pernn`` -> ``roll-out``, ``pernn:reco_cal`` -> ``Reco, calibrated``."""
    return MODE_NAMES.get(key.partition(":")[2], key.partition(":")[2])


@dataclass
class Inputs:
    summaries: dict[str, dict[str, dict[str, float]]]  # model -> metric -> {mean, sd, n}
    reference: dict[str, dict[str, float]]  # reference -> metric -> value
    parameters: dict[str, int]
    gap_labels: list[str]
    seeds: list[int]
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> train "config"
    features: dict[str, str] = field(default_factory=dict)  # model -> its driver set's name
    scores: dict[str, Any] = field(default_factory=dict)  # score_nee's summary and choices
    gap_counts: dict[str, dict[str, int]] = field(default_factory=dict)  # split -> label -> n
    # model -> train_nee_record's metrics (fold design), for the models scored as whole-record
    record: dict[str, dict[str, Any]] = field(default_factory=dict)

    def config_label(self, model: str) -> str:
        """``tuned`` when the model was trained at its tuned configuration, else ``default``."""
        return config_label(self.configs.get(model))


def load_inputs(models: Sequence[str], metrics_root: Path, gaps_path: Path) -> Inputs:
    """Read ``metrics_root/eval/<model>.json``, ``metrics_root/train/<model>.json`` and
    ``metrics_root/reference.json`` (the training and evaluation stages' outputs)."""
    summaries, parameters, seeds, configs, features = {}, {}, set(), {}, {}
    for m in models:
        ev = io.read_json(metrics_root / "eval" / f"{m}.json")
        summaries[m] = ev["summary"]
        seeds |= {int(s) for s in ev["seeds"]}
        trained = io.read_json(metrics_root / "train" / f"{m}.json")
        train = trained["seeds"]
        first = str(min(int(s) for s in train))
        parameters[m] = int(train[first]["parameters"]["total"])
        configs[m] = dict(trained.get("config") or {"tuned": False})
        features[m] = str(trained.get("features", "paper"))
    gaps = io.read_parquet(gaps_path)
    labels = list(dict.fromkeys(gaps.sort_values("length_days")["label"]))
    counts = {
        str(split): {str(k): int(v) for k, v in part["label"].value_counts().items()}
        for split, part in gaps.groupby("split")
    }
    reference = io.read_json(metrics_root / "reference.json")
    scores = io.read_json(metrics_root / "gaps.json")
    record = {}  # the whole-record fillers score_nee scored: their fold design
    for key in scores.get("choices", {}):
        if key.endswith(RECORD_SUFFIX) and key not in summaries:
            base = key.removesuffix(RECORD_SUFFIX)
            record[base] = io.read_json(metrics_root / "record" / "train" / f"{base}.json")
            features[key] = features.get(base, str(record[base].get("features", "paper")))
    return Inputs(
        summaries,
        reference,
        parameters,
        labels,
        sorted(seeds),
        configs,
        features,
        scores,
        counts,
        record,
    )


FEATURE_SET_NAMES = {
    "paper": "the paper's drivers (meteorology and the eddy-covariance fluxes H, LE, τ, u*, "
    "which are hidden inside a gap as NEE is: these models mostly cannot fill)",
    "met": "meteorology only (drivers that exist when NEE does not)",
}


def feature_sets(inp: Inputs) -> list[str]:
    """The driver sets the models use, the paper's last (gap-filling sets first)."""
    return sorted(set(inp.features.values()), key=lambda n: (n == "paper", n))


def feature_set_name(fs: str, cfg: ReportNeeConfig) -> str:
    return cfg.feature_set_names.get(fs, FEATURE_SET_NAMES.get(fs, f"feature set {fs!r}"))


def models_with(inp: Inputs, feature_set: str) -> list[str]:
    return [m for m in inp.summaries if inp.features.get(m, "paper") == feature_set]


def config_labels(inp: Inputs, cfg: ReportNeeConfig) -> dict[str, str]:
    """Display row name -> ``tuned`` / ``default`` (``–`` for references), for every row
    a table may have (fill modes included)."""
    out = {}
    for m in inp.summaries:
        out[name(m, cfg)] = inp.config_label(m)
        if m in inp.record:
            out[name(m + RECORD_SUFFIX, cfg)] = inp.config_label(m)
    for r in ("persistence", *inp.reference):
        out[name(r, cfg)] = "–"
    return out


def _single(values: Mapping[str, float]) -> dict[str, dict[str, float]]:
    return {k: {"mean": v, "sd": math.nan} for k, v in values.items()}


def table3(inp: Inputs, cfg: ReportNeeConfig, authors_metrics: bool = True) -> Table:
    """One-step test metrics (the paper's Table 3). With ``authors_metrics`` the MMD and KL
    columns use the authors' definitions so the paper's numbers are comparable."""
    ref = paper.table3()
    mmd_key, kl_key = (
        ("test/mmd_authors", "test/kl_authors") if authors_metrics else ("test/mmd", "test/kl")
    )
    cols = [
        Column(mmd_key, "MMD", ref["mmd"]),
        Column("test/wasserstein", "Wasserstein", ref["wasserstein"]),
        Column(kl_key, "KL", ref["kl"]),
        Column("test/mae", "MAE", ref["mae"]),
        Column("test/r2", "R²", ref["r2"], lower_is_better=False),
    ]
    rows: list[tuple[str, Mapping[str, Mapping[str, float]]]] = []
    for m in models_with(inp, "paper"):  # the paper's drivers: comparable with its Table 3
        rows.append((m, inp.summaries[m]))
    if "persistence" in inp.reference:
        rows.append(("persistence", _single(inp.reference["persistence"])))
    caption = f"{paper_caption(inp)}."
    if not authors_metrics:
        caption = (
            f"{paper_caption(inp, full=False)}. The paper's MMD and KL are the authors' "
            "definitions, so their Δ here compares two definitions."
        )
    table = Table(cols, rows, caption=caption, config=config_labels(inp, cfg))
    table.rows = [(name(n, cfg), s) for n, s in rows]
    for c in cols:  # paper values keyed by display name
        c.paper = {name(k, cfg): v for k, v in c.paper.items()}
    return table


def table3_intermediates(inp: Inputs, cfg: ReportNeeConfig) -> Table:
    ref = paper.table3()
    cols = [
        Column("test/e0_mae", "E0 MAE (K)", ref["e0_mae"]),
        Column("test/rb_mae", "rb MAE", ref["rb_mae"]),
        Column("test/dta_dt_mae", "dT/dt MAE (K/h)", ref["dta_dt_mae"]),
        Column("test/dnee_dt_mae", "dNEE/dt MAE (/h)", ref["dnee_dt_mae"]),
        Column("test/e0_r2", "E0 R²", lower_is_better=False),
        Column("test/rb_r2", "rb R²", lower_is_better=False),
    ]
    rows = [
        (name(m, cfg), inp.summaries[m])
        for m in models_with(inp, "paper")
        if "test/e0_mae" in inp.summaries[m]
    ]
    for c in cols:
        c.paper = {name(k, cfg): v for k, v in c.paper.items()}
    caption = (
        f"{paper_caption(inp, full=False)}. The paper's derivative MAEs were per minute; "
        f"shown ×{paper.MINUTES_PER_HOUR:g} (per hour)."
    )
    return Table(cols, rows, caption=caption, config=config_labels(inp, cfg))


def paper_caption(inp: Inputs, full: bool = True) -> str:
    """Where a table's ``paper`` columns come from and what they are, beside what ours are
    (``full``: with what the paper's rows are; else a pointer to the first table)."""
    n = len(inp.seeds)
    rows = f": {paper.ROWS}" if full else " (single runs: see the note under Table 3)"
    return (
        f"Ours: mean ± sd over {n} seed{'s' if n != 1 else ''}. `paper`: "
        f"{paper_source(paper.TABLE)}, on the paper's own site{rows}"
    )


def score_frame(inp: Inputs, part: str = "summary") -> pd.DataFrame:
    """score_nee's summary (or ``chosen``) records as a frame."""
    return pd.DataFrame.from_records(inp.scores.get(part, []))


def _gap_stats(rows: pd.DataFrame) -> dict[str, dict[str, float]]:
    """``{"<len>/<metric>": {"mean", "sd"}}`` of one filler's summary rows (one split, view)."""
    out: dict[str, dict[str, float]] = {}
    for r in rows.to_dict(orient="records"):
        label = r["label"]
        for m in ("mae", "rmse", "bias", "r2"):
            out[f"{label}/{m}"] = {"mean": _num(r.get(m)), "sd": _num(r.get(f"{m}_sd"))}
            out[f"{label}/{m}_sd_seeds"] = {"mean": _num(r.get(f"{m}_sd_seeds")), "sd": math.nan}
        out[f"{label}/coverage"] = {"mean": 100.0 * _num(r.get("coverage")), "sd": math.nan}
        out[f"{label}/n"] = {"mean": _num(r.get("n")), "sd": math.nan}
    return out


def _num(v: Any) -> float:
    return float(v) if v is not None else math.nan


def gap_rows(
    inp: Inputs,
    cfg: ReportNeeConfig,
    view: str,
    split: str = "test",
    models: Sequence[str] | None = None,
) -> list[tuple[str, dict[str, dict[str, float]]]]:
    """One row per model (its chosen variant; ``models``, default all) and per reference."""
    chosen = score_frame(inp, "chosen")
    summary = score_frame(inp)
    rows = []
    for m in inp.summaries if models is None else models:
        if chosen.empty:
            break
        for key in (m, m + RECORD_SUFFIX) if m in inp.record else (m,):
            sel = chosen[(chosen["filler"] == f"{key}:chosen") & (chosen["view"] == view)]
            if not sel.empty:
                rows.append((name(key, cfg), _gap_stats(sel)))
    present = set(summary["filler"]) if not summary.empty else set()
    for r in (*REFERENCE_ORDER, *sorted(set(inp.reference) - set(REFERENCE_ORDER))):
        if r in present:
            sel = summary[
                (summary["filler"] == r) & (summary["split"] == split) & (summary["view"] == view)
            ]
            rows.append((name(r, cfg), _gap_stats(sel)))
    return rows


def gap_table(
    inp: Inputs,
    cfg: ReportNeeConfig,
    view: str = "fallback",
    metric: str = "mae",
    models: Sequence[str] | None = None,
) -> Table:
    """Test-gap scores on equal points, one column per gap length (and its coverage)."""
    cols = []
    for label in inp.gap_labels:
        cols.append(
            Column(
                f"{label}/{metric}", f"{label} {metric.upper()}", lower_is_better=metric != "r2"
            )
        )
        if view == "fallback":
            cols.append(Column(f"{label}/coverage", f"{label} own %", ranked=False))
    return Table(
        cols, gap_rows(inp, cfg, view, models=models), not_ranked={name("partition_reco", cfg)}
    )


def variants_table(inp: Inputs, cfg: ReportNeeConfig, split: str) -> Table:
    """Every fill variant of every model on ``split`` gaps (fallback view), with coverage."""
    summary = score_frame(inp)
    cols = []
    for label in inp.gap_labels:  # not ranked: a variant table is evidence, not a contest
        cols.append(Column(f"{label}/mae", f"{label} MAE", ranked=False))
        cols.append(Column(f"{label}/coverage", f"{label} own %", ranked=False))
    rows = []
    if not summary.empty:
        part = summary[(summary["split"] == split) & (summary["view"] == "fallback")]
        for m in inp.summaries:
            for key in sorted(k for k in part["filler"].unique() if k.partition(":")[0] == m):
                rows.append(
                    (
                        f"{name(m, cfg)} [{variant_name(key)}]",
                        _gap_stats(part[part["filler"] == key]),
                    )
                )
    return Table(cols, rows)


def choices_markdown(inp: Inputs, cfg: ReportNeeConfig) -> str:
    """Each model's fill variant per gap length, chosen on the validation gaps."""
    choices: Mapping[str, Mapping[str, str]] = inp.scores.get("choices", {})
    head = ["model", *inp.gap_labels]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in inp.summaries:
        for key in (m, m + RECORD_SUFFIX) if m in inp.record else (m,):
            per = choices.get(key, {})
            lines.append(
                "| "
                + " | ".join(
                    [
                        name(key, cfg),
                        *(variant_name(per[lb]) if lb in per else "–" for lb in inp.gap_labels),
                    ]
                )
                + " |"
            )
    return "\n".join(lines) + "\n"


def points_line(inp: Inputs, view: str) -> str:
    """Points scored per placement and gap length in ``view`` (the same for every row)."""
    summary = score_frame(inp)
    if summary.empty:
        return ""
    part = summary[(summary["split"] == "test") & (summary["view"] == view)]
    per = part.groupby("label")["n"].first().to_dict()
    total = part.groupby("label")["n_points"].first().to_dict()
    gaps = inp.gap_counts.get("test", {})
    reps = part.groupby("label")["replicates"].first().to_dict()

    def count(v: Any) -> str:
        return f"{round(float(v)):,}" if v is not None and math.isfinite(float(v)) else "–"

    bits = [
        f"{lb}: {int(reps.get(lb, 0))} placements, {gaps.get(lb, 0)} gaps, "
        f"{count(per.get(lb))} of {count(total.get(lb))} points per placement"
        for lb in inp.gap_labels
    ]
    return "Scored points: " + "; ".join(bits) + "."


def configuration_frame(inp: Inputs, cfg: ReportNeeConfig) -> pd.DataFrame:
    """Per model: the configuration trained and its study (:func:`pernn.report.
    configuration_frame`)."""
    configs = {m: inp.configs.get(m, {}) for m in inp.summaries}
    return report_configuration_frame(configs, lambda m: name(m, cfg))


def parameter_table(inp: Inputs, cfg: ReportNeeConfig) -> str:
    lines = ["| model | parameters |", "|---|---|"]
    for m, n in inp.parameters.items():
        lines.append(f"| {name(m, cfg)} | {n:,} |" if n else f"| {name(m, cfg)} | (trees) |")
    return "\n".join(lines) + "\n"


def findings(inp: Inputs, cfg: ReportNeeConfig) -> list[str]:
    """Plain statements computed from the numbers, including where PERNN loses."""
    out = []
    # one step ahead: the paper's driver set only (the rows Table 3 scores every model on)
    mae = {
        m: inp.summaries[m]["test/mae"]["mean"]
        for m in models_with(inp, "paper")
        if "test/mae" in inp.summaries[m]
    }
    if "persistence" in inp.reference:
        mae["persistence"] = inp.reference["persistence"]["test/mae"]
    ranked = sorted(mae, key=lambda m: mae[m])
    out.append(
        "One-step test MAE, best to worst: "
        + ", ".join(f"{name(m, cfg)} {fmt(mae[m])}" for m in ranked)
        + "."
    )
    if "pernn" in mae and "persistence" in mae:
        verdict = "beats" if mae["pernn"] < mae["persistence"] else "does not beat"
        out.append(
            f"PERNN {verdict} persistence (NEE_t+1 = NEE_t) one step ahead: "
            f"{fmt(mae['pernn'])} vs {fmt(mae['persistence'])} µmol m-2 s-1 MAE; the one-step "
            "task is close to persistence because NEE_t is an input."
        )
    out += gap_findings(inp, cfg)
    if cfg.gap_model in inp.record:
        out += gap_findings(inp, cfg, cfg.gap_model + RECORD_SUFFIX, best=False)
    return out


def _paired(a: Sequence[float], b: Sequence[float]) -> str:
    """``k of n placements`` where ``a`` has the lower MAE."""
    pairs = [(x, y) for x, y in zip(a, b, strict=False) if math.isfinite(x) and math.isfinite(y)]
    wins = sum(x < y for x, y in pairs)
    return f"lower in {wins} of {len(pairs)} placements"


def gap_findings(
    inp: Inputs, cfg: ReportNeeConfig, model: str | None = None, best: bool = True
) -> list[str]:
    """Per gap length (test gaps, fallback view): the best filler (``best``), and whether
    ``model`` (default ``report_nee.gap_model``; its chosen variant) beats the physics alone,
    the calibration alone, MDS and the best tree on the same drivers (for a whole-record model:
    also its temporal-split self and the best whole-record tree)."""
    model = model or cfg.gap_model
    summary, chosen = score_frame(inp), score_frame(inp, "chosen")
    if summary.empty or chosen.empty:
        return []
    same = models_with(inp, inp.features.get(model, "paper"))
    trees_same = [m for m in same if not inp.parameters.get(m)]
    temporal = model.removesuffix(RECORD_SUFFIX) if model.endswith(RECORD_SUFFIX) else None
    if temporal is not None:
        trees_same += [t + RECORD_SUFFIX for t in trees_same if t in inp.record]
    test = summary[(summary["split"] == "test") & (summary["view"] == "fallback")]
    picked = chosen[chosen["view"] == "fallback"]
    out = []
    for label in inp.gap_labels:
        rows: dict[str, dict[str, Any]] = {}
        for r in picked[picked["label"] == label].to_dict(orient="records"):
            rows[str(r["filler"]).partition(":")[0]] = r
        for r in test[test["label"] == label].to_dict(orient="records"):
            if r["filler"] in inp.reference:
                rows[str(r["filler"])] = r
        # the best filler among those that predict at least half of the points themselves
        cands = {
            k: _num(r["mae"])
            for k, r in rows.items()
            if k != "partition_reco" and _num(r.get("coverage")) >= 0.5
        }
        cands = {k: v for k, v in cands.items() if math.isfinite(v)}
        if not cands:
            continue
        top = min(cands, key=lambda k: cands[k])
        own = 100 * _num(rows[top].get("coverage"))
        text = (
            f"Gap {label}: best filler {name(top, cfg)} (MAE {fmt(cands[top])}, "
            f"{fmt(own)} % own predictions)"
            if best
            else f"Gap {label}, trained on the whole record outside the gaps"
        )
        if model in rows:
            me = rows[model]
            variant = variant_name(str(me.get("variant", model)))
            mae = fmt(_num(me["mae"]))
            own_me = fmt(100 * _num(me.get("coverage")))
            text += (
                f". {name(model, cfg)} ({variant}, chosen on validation gaps) {mae} "
                f"({own_me} % own)"
            )
            rivals: list[str] = [
                r for r in ("lloyd_taylor", "lloyd_taylor_cal", "mds") if r in rows
            ]
            if temporal is not None and temporal in rows:
                rivals.append(temporal)
            trees = [t for t in trees_same if t in rows]
            if trees:
                rivals.append(min(trees, key=lambda t: _num(rows[t]["mae"])))
            for r in rivals:
                verdict = "beats" if _num(me["mae"]) < _num(rows[r]["mae"]) else "does not beat"
                text += (
                    f"; {verdict} {name(r, cfg)} {fmt(_num(rows[r]['mae']))} "
                    f"({_paired(me['mae_by_replicate'], rows[r]['mae_by_replicate'])})"
                )
        out.append(text + ".")
    return out


def _trace_figure(
    label: str,
    fills: Mapping[str, pd.DataFrame],
    gap_id: str,
    cfg: ReportNeeConfig,
    path: Path,
) -> pd.DataFrame:
    fig, ax = plt.subplots(figsize=(12, 3.8))
    trace = None
    for key, frame in fills.items():
        part = frame[frame["gap_id"] == gap_id].sort_values("timestamp")
        if trace is None:
            trace = part[["timestamp", "observed"]].copy()
            ax.plot(part["timestamp"], part["observed"], ".", color="k", ms=3, label="observed")
        trace[name(key, cfg)] = part["predicted"].to_numpy()
        ax.plot(part["timestamp"], part["predicted"], ".", ms=2, label=name(key, cfg))
    if trace is not None:  # a numeric x for `dvc plots` (hours since the first scored point)
        t = pd.to_datetime(trace["timestamp"])
        trace.insert(1, "hours", (t - t.min()).dt.total_seconds() / 3600.0)
    ax.set_title(f"Gap-filling, {label} gap {gap_id} (night half-hours, no NEE seen inside)")
    ax.set_ylabel("NEE (µmol m-2 s-1)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), markerscale=3)
    fig.autofmt_xdate()
    save_figure(fig, path)
    assert trace is not None
    return trace


def figures(
    inp: Inputs,
    cfg: ReportNeeConfig,
    results_root: Path,
    models_root: Path,
    gaps_path: Path,
    out_dir: Path,
) -> dict[str, Path]:
    gaps = io.read_parquet(gaps_path)
    seed = cfg.trace_seed if cfg.trace_seed in inp.seeds else inp.seeds[0]
    paths: dict[str, Path] = {}
    fills: dict[str, pd.DataFrame] = {}
    for m in cfg.trace_models:
        f = results_root / m / f"gapfill_rollout_seed_{seed}.parquet"
        if f.exists():
            fills[m] = io.read_parquet(f)
        for mode in ("reco", "reco_cal"):
            r = results_root / m / f"gapfill_{mode}_seed_{seed}.parquet"
            if m == cfg.gap_model and r.exists():
                fills[f"{m}:{mode}"] = io.read_parquet(r)
    for ref in cfg.trace_references:
        f = results_root / "reference" / f"gapfill_{ref}.parquet"
        if f.exists():
            fills[ref] = io.read_parquet(f)
    for label in inp.gap_labels:
        part = gaps[(gaps["label"] == label) & (gaps["split"] == "test")]
        if part.empty:
            continue
        gap_id = str(part.sort_values(["n_scored", "gap_id"]).iloc[-1]["gap_id"])
        p = out_dir / f"gap_{label}.png"
        trace = _trace_figure(label, fills, gap_id, cfg, p)
        io.write_csv(trace, out_dir / f"trace_{label}.csv", index=False)
        paths[f"gap_{label}"] = p
    paths["learning_curves"] = _learning_curves(inp, models_root, seed, out_dir)
    phys = _physics_figure(results_root, seed, out_dir, cfg.gap_model, name(cfg.gap_model, cfg))
    if phys is not None:
        paths["physics"] = phys
    return paths


def _learning_curves(inp: Inputs, models_root: Path, seed: int, out_dir: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for m, n in inp.parameters.items():
        h = models_root / m / f"seed_{seed}" / "history.csv"
        if n and h.exists():
            df = pd.read_csv(h)
            if "val/nee_next_mae" in df:
                ax.plot(df["global_epoch"], df["val/nee_next_mae"], label=DISPLAY.get(m, m))
    ax.set_xlabel("epoch (both phases)")
    ax.set_ylabel("validation MAE of NEE_t+1")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return save_figure(fig, out_dir / "learning_curves.png")


def _physics_figure(
    results_root: Path, seed: int, out_dir: Path, model: str = "pernn", label: str = "PERNN"
) -> Path | None:
    """A physics-encoded model's driver-only respiration (Lloyd-Taylor with its own E0 and rb)
    against observed night NEE: daily means over the test gaps."""
    f = results_root / model / f"gapfill_reco_seed_{seed}.parquet"
    ref = results_root / "reference" / "gapfill_partition_reco.parquet"
    if not f.exists():
        return None
    df = io.read_parquet(f)
    df = df[df["split"] == "test"]
    daily = df.set_index("timestamp")[["observed", "predicted"]].resample("1D").mean().dropna()
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.plot(daily.index, daily["observed"], "k.", ms=4, label="observed night NEE (daily mean)")
    ax.plot(daily.index, daily["predicted"], "-", label=f"{label} physics: Reco(T; Ê0, r̂b)")
    if ref.exists():
        rdf = io.read_parquet(ref)
        r = rdf[rdf["split"] == "test"].set_index("timestamp")["predicted"].resample("1D").mean()
        ax.plot(r.index, r, "-", alpha=0.6, label="partitioning Reco (REddyProc-style)")
    ax.set_ylabel("µmol m-2 s-1")
    ax.set_title("Physics model vs observations (points inside the artificial gaps)")
    ax.legend(fontsize=8)
    fig.autofmt_xdate()
    return save_figure(fig, out_dir / "physics_vs_observed.png")


def gap_mae_sections(inp: Inputs, cfg: ReportNeeConfig, tables_dir: Path) -> list[str]:
    """The main gap table (test gaps, MAE, fallback view), one per driver set, the references
    in each; files ``gaps_mae_<set>.{md,csv,tex}`` (and ``gaps_mae`` for the first set)."""
    parts = []
    for k, fs in enumerate(feature_sets(inp)):
        table = gap_table(inp, cfg, "fallback", "mae", models=models_with(inp, fs))
        table.write(tables_dir / f"gaps_mae_{fs}")
        if k == 0:
            table.write(tables_dir / "gaps_mae")
        words = feature_set_name(fs, cfg)
        parts += [
            f"### Test gaps, MAE (µmol m-2 s-1), fallback view: models on {words}\n",
            table.markdown(),
            "\n" + points_line(inp, "fallback") + "\n",
        ]
    return parts


def record_paragraph(inp: Inputs, cfg: ReportNeeConfig) -> str:
    """What the "(whole record)" rows are: the fold design, from train_nee_record's metrics."""
    if not inp.record:
        return ""
    first = next(iter(inp.record.values()))
    design = first.get("record", {})
    folds = first.get("folds", {})
    rows = [int(f["train_rows"]) for f in folds.values()]
    held = [int(f["holdout_rows"]) for f in folds.values()]
    names = ", ".join(name(m, cfg) for m in inp.record)
    return (
        f'\nRows "(whole record)": {names} trained again on the whole record outside the '
        f"gaps, as gap-filling tools learn (the temporal rows above learned from the training "
        f"years only). The gaps are cut into {len(folds)} time blocks by their midpoint; each "
        "gap is filled by the model of its block, which learned from every row of all three "
        "splits except those of its block's gaps (partitioning labels hidden within "
        f"{fmt(float(design.get('label_margin_days', math.nan)))} days of them), "
        f"{min(rows, default=0):,}–{max(rows, default=0):,} training rows per fold, early "
        f"stopping on {min(held, default=0):,}–{max(held, default=0):,} held-out rows (whole "
        f"nights), {len(design.get('seeds', []))} seeds per fold, "
        f"{_record_config(inp.record)}; fill variants chosen on the validation gaps as for "
        "every model "
        "(docs/nee.md).\n"
    )


def _tuned(record_metrics: Mapping[str, Any]) -> bool:
    return bool((record_metrics.get("config") or {}).get("tuned", False))


def _record_config(record: Mapping[str, Mapping[str, Any]]) -> str:
    """Which configuration the whole-record models trained at (the temporal model's)."""
    tuned = [m for m, r in record.items() if _tuned(r)]
    if len(tuned) == len(record):
        return "the temporal model's tuned configuration"
    if not tuned:
        return "the temporal model's params.yaml configuration"
    return f"the temporal model's configuration (tuned: {', '.join(tuned)}; others params.yaml)"


def site_section(
    inp: Inputs, cfg: ReportNeeConfig, tables_dir: Path, context: Mapping[str, Any]
) -> list[str]:
    """The gap-filling section of a further site (stage ``nee_sites@<site>``): its test gaps on
    equal points per driver set, the whole-record rows, the variants chosen on its validation
    gaps and the findings; tables in ``tables_dir`` (``gaps_mae_<set>.{md,csv,tex}``)."""
    site = context.get("site")
    names = ", ".join(name(m, cfg) for m in inp.summaries)
    n_tuned = sum(inp.config_label(m) == "tuned" for m in inp.summaries)
    config = (
        "the params.yaml configuration (tuned files are keyed by site and data version: the "
        "main site's are not applied here)"
        if n_tuned == 0
        else f"a tuned configuration for {n_tuned} of {len(inp.summaries)} models, the others "
        "the params.yaml configuration"
    )
    gaps = inp.gap_counts.get("test", {})
    distinct = context.get("distinct_test_gaps", {})
    placed = ", ".join(
        f"{gaps.get(lb, 0)} {lb}"
        + (
            f" ({distinct[lb]} distinct)"
            if distinct.get(lb, gaps.get(lb, 0)) < gaps.get(lb, 0)
            else ""
        )
        for lb in inp.gap_labels
    )
    return [
        f"\n## Site {site}: real gap-filling\n",
        f"{context.get('description') or site}. Test period {context.get('test_period')}, "
        f"data version {context.get('data_version')}. Generated by `dvc repro "
        f"nee_sites@{site}` (then `report_nee`): the gap-filling part of the chain above on "
        f"this site, with the same fillers, rules and scoring. Models {names}, "
        f"{len(inp.seeds)} seeds each, at {config}. Test gaps over all "
        f"placements: {placed} (each gap inside one split of the site's own split rule; a "
        "length that no test stretch holds is not placed; where few positions fit, placements "
        "repeat gaps and the sd over placements understates the spread). Variants chosen on "
        "this site's validation gaps.\n",
        *gap_mae_sections(inp, cfg, tables_dir),
        record_paragraph(inp, cfg),
        f"\n### {site}: fill variants chosen on the validation gaps\n",
        choices_markdown(inp, cfg),
        f"\n### {site}: findings (computed from the tables above)\n",
        "\n".join(f"- {f}" for f in site_findings(inp, cfg)) + "\n",
    ]


def site_findings(inp: Inputs, cfg: ReportNeeConfig) -> list[str]:
    """:func:`gap_findings` of ``report_nee.gap_model`` (and of its whole-record self)."""
    out = gap_findings(inp, cfg)
    if cfg.gap_model in inp.record:
        out += gap_findings(inp, cfg, cfg.gap_model + RECORD_SUFFIX, best=False)
    return out


def days_span(days: float | None) -> str:
    """``evaluate_nee.calibration_days`` in words: 7 -> ``the week``, 10 -> ``the 10 days``."""
    if days is None:
        return "the – days"
    return "the week" if float(days) == 7.0 else f"the {float(days):g} days"


def write_report(
    inp: Inputs,
    cfg: ReportNeeConfig,
    figs: Mapping[str, Path],
    out_md: Path,
    tables_dir: Path,
    context: Mapping[str, Any],
    sites: Sequence[tuple[Inputs, Mapping[str, Any]]] = (),
) -> str:
    """``reports/nee.md``: the main site's tables, then a gap-filling section per further
    site (``sites``: its inputs and context, :func:`pernn.nee.sites.site_inputs`)."""
    t3 = table3(inp, cfg, authors_metrics=True)
    t3_ours = table3(inp, cfg, authors_metrics=False)
    t3i = table3_intermediates(inp, cfg)
    gc = gap_table(inp, cfg, "common", "mae")
    gr = gap_table(inp, cfg, "fallback", "r2")
    gv = variants_table(inp, cfg, "test")
    gvv = variants_table(inp, cfg, "val")
    t3.write(tables_dir / "table3")
    t3_ours.write(tables_dir / "table3_corrected_metrics")
    t3i.write(tables_dir / "table3_intermediates")
    gc.write(tables_dir / "gaps_mae_common")
    gr.write(tables_dir / "gaps_r2")
    gv.write(tables_dir / "gaps_variants_test")
    gvv.write(tables_dir / "gaps_variants_val")
    configs = configuration_frame(inp, cfg)
    io.write_csv(configs, tables_dir / "configurations.csv", index=False)
    n_tuned = sum(inp.config_label(m) == "tuned" for m in inp.summaries)
    n = len(inp.seeds)
    span = days_span(context.get("calibration_days"))
    parts = [
        "# Night-time NEE: physics-encoded networks vs ablations and baselines\n",
        f"Site {context.get('site')}, test period {context.get('test_period')}, "
        f"{n} seeds per model (mean ± sd over seeds), data version {context.get('data_version')}, "
        f"commit {context.get('git_commit')}. Generated by `dvc repro report_nee`. "
        f"Configurations: {n_tuned} of {len(inp.summaries)} models at their tuned configuration "
        "(column `config`; see Configurations below)."
        + (
            " Further sites, gap-filling only: "
            + ", ".join(str(c.get("site")) for _, c in sites)
            + " (sections at the end).\n"
            if sites
            else "\n"
        ),
        "## Table 3: one-step prediction of NEE_t+1 on the test split\n",
        f"Same metric definitions as the paper (MMD with γ = {AUTHORS_MMD_GAMMA:g} on raw "
        "values, KL over the observations' range with out-of-range predictions dropped); "
        f"Δ = ours − paper. The paper's site ({paper.SITE}) is not available; ours is "
        f"{context.get('site')}, so the Δ columns compare magnitudes, not a replication on the "
        "same data. Best value in bold.\n",
        t3.markdown(),
        "\nThe same with our corrected definitions (MMD on standardised values with a bandwidth "
        "of one observed sd; KL with smoothed histograms over both samples' range):\n",
        t3_ours.markdown(),
        "\n### Intermediate variables (test split, against the partitioning labels)\n",
        t3i.markdown(),
        "\n## Real gap-filling (no observed NEE inside the gap)\n",
        "Artificial gaps of each length, in "
        f"{max((int(v) for v in score_frame(inp).get('replicates', pd.Series([0]))), default=0)} "
        "seeded placements, each gap wholly inside the validation or the test split; scored on "
        "the observed night half-hours inside them, **every filler on the same points**. Where a "
        "filler cannot predict (a driver it needs is missing), the fallback filler "
        f"({name(str(inp.scores.get('fallback', 'mds')), cfg)}) stands in and the combination is "
        "scored; `own %` is the share of the points the filler predicted itself. One table per "
        "driver set: the gap-filling models use meteorology only; the paper's set includes "
        "eddy-covariance fluxes, which are missing inside a gap as NEE is. A table "
        "scores only the points every filler predicts itself. Values are the mean over "
        "placements (of the mean over seeds) ± the sd over placements. Each network's fill "
        "variant (roll-out of the one-step model; its Lloyd-Taylor Reco alone, 'driver-only'; "
        f"or that Reco rescaled by observed/modelled night NEE over {span} before and after the "
        "gap, 'calibrated') is chosen per gap length on the **validation** gaps, then scored on "
        "the test gaps. Rivals without a network: the physics alone (Lloyd-Taylor with the yearly "
        f"E0 and rb fitted on the observed nights of {span} before and {span} after the gap, "
        "interpolated across it) and the calibration alone (the networks' calibration step "
        "applied to Lloyd-Taylor with the yearly E0 and the training mean rb). † the "
        "partitioning was fitted on all data, gaps included: a reference, not a gap-filler.\n",
        *gap_mae_sections(inp, cfg, tables_dir),
        record_paragraph(inp, cfg),
        "\n### Test gaps, MAE on the points every filler predicts itself\n",
        gc.markdown(),
        "\n" + points_line(inp, "common") + "\n",
        "\n### Test gaps, R², fallback view\n",
        gr.markdown(),
        "\n### Fill variants chosen on the validation gaps\n",
        choices_markdown(inp, cfg),
        "\nValidation-gap MAE of every variant (the basis of the choice):\n",
        gvv.markdown(),
        "\nTest-gap MAE of every variant (shown for transparency; not used to choose):\n",
        gv.markdown(),
        "\n## Configurations\n",
        "`tuned`: trained over the seeds at the best configuration of its own Optuna study "
        "(validation split only, `docs/tuning.md`); `default`: the configuration in params.yaml "
        "(no study ran: `tune_nee.n_trials: 0`, or "
        "`train_nee.use_tuned: false`). `val default` / `val best` are the study's validation "
        "objective (`tune_nee.metric`, one trial seed) for the params.yaml configuration "
        "(trial 0) and for the best trial; best trial 0 means the study kept the params.yaml "
        "configuration. The objective is the one-step validation MAE: it does not score "
        "gap-filling, so a tuned model may fill gaps worse than its default.\n",
        configuration_table(configs),
        "\n## Parameters\n",
        parameter_table(inp, cfg),
        "\n## Findings (computed from the tables above)\n",
        "\n".join(f"- {f}" for f in findings(inp, cfg)) + "\n",
    ]
    if not sites:
        return write_markdown(parts, figs, out_md)
    # the main site's figures close its part; the further sites' sections follow them
    parts += [
        "\n## Figures\n",
        *(f"![{k}]({p.relative_to(out_md.parent)})\n" for k, p in figs.items()),
    ]
    for site_inp, site_context in sites:
        site_dir = tables_dir / str(site_context.get("site"))
        parts += site_section(site_inp, cfg, site_dir, site_context)
    text = "\n".join(parts)
    io.write_text(text, out_md)
    return text


def summary_metrics(inp: Inputs) -> dict[str, float]:
    """A few headline numbers for ``dvc metrics show``: one-step test MAE and R² per model,
    and the test-gap MAE (fallback view) of each model's chosen variant and each reference."""
    out = {}
    for m, s in inp.summaries.items():
        for k in ("test/mae", "test/r2"):
            if k in s:
                out[f"{m}/{k}"] = s[k]["mean"]
    chosen, summary = score_frame(inp, "chosen"), score_frame(inp)
    if not chosen.empty:
        for r in chosen[chosen["view"] == "fallback"].to_dict(orient="records"):
            out[f"{str(r['filler']).partition(':')[0]}/gap_{r['label']}/mae"] = _num(r["mae"])
    if not summary.empty:
        test = summary[(summary["split"] == "test") & (summary["view"] == "fallback")]
        for r in test[test["filler"].isin(list(inp.reference))].to_dict(orient="records"):
            out[f"{r['filler']}/gap_{r['label']}/mae"] = _num(r["mae"])
    return out


__all__ = ["ReportNeeConfig", "fmt_mean_sd"]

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
from pernn.nee import paper
from pernn.report import Column, Table, config_label, configuration_table, fmt, fmt_mean_sd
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
    "persistence": "Persistence",
    "mds": "MDS",
    "partition_reco": "Partitioning Reco†",
}


@dataclass(frozen=True)
class ReportNeeConfig:
    trace_models: tuple[str, ...] = ("pernn", "penn", "pinn", "fcnn", "rf_drivers")
    trace_references: tuple[str, ...] = ("mds", "persistence")
    trace_seed: int = 0
    display: dict[str, str] = field(default_factory=dict)


def name(key: str, cfg: ReportNeeConfig) -> str:
    base, _, mode = key.partition(":")
    label = cfg.display.get(base, DISPLAY.get(base, base))
    suffix = {"reco": " (Reco, driver-only)", "reco_cal": " (Reco, calibrated)"}
    return label + suffix.get(mode, "")


@dataclass
class Inputs:
    summaries: dict[str, dict[str, dict[str, float]]]  # model -> metric -> {mean, sd, n}
    reference: dict[str, dict[str, float]]  # reference -> metric -> value
    parameters: dict[str, int]
    gap_labels: list[str]
    seeds: list[int]
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> train "config"

    def config_label(self, model: str) -> str:
        """``tuned`` when the model was trained at its tuned configuration, else ``default``."""
        return config_label(self.configs.get(model))


def load_inputs(models: Sequence[str], metrics_root: Path, gaps_path: Path) -> Inputs:
    """Read ``metrics_root/eval/<model>.json``, ``metrics_root/train/<model>.json`` and
    ``metrics_root/reference.json`` (the training and evaluation stages' outputs)."""
    summaries, parameters, seeds, configs = {}, {}, set(), {}
    for m in models:
        ev = io.read_json(metrics_root / "eval" / f"{m}.json")
        summaries[m] = ev["summary"]
        seeds |= {int(s) for s in ev["seeds"]}
        trained = io.read_json(metrics_root / "train" / f"{m}.json")
        train = trained["seeds"]
        first = str(min(int(s) for s in train))
        parameters[m] = int(train[first]["parameters"]["total"])
        configs[m] = dict(trained.get("config") or {"tuned": False})
    gaps = io.read_parquet(gaps_path)
    labels = list(dict.fromkeys(gaps.sort_values("length_days")["label"]))
    reference = io.read_json(metrics_root / "reference.json")
    return Inputs(summaries, reference, parameters, labels, sorted(seeds), configs)


def config_labels(inp: Inputs, cfg: ReportNeeConfig) -> dict[str, str]:
    """Display row name -> ``tuned`` / ``default`` (``–`` for references), for every row
    a table may have (fill modes included)."""
    out = {}
    for m in inp.summaries:
        for key in (m, *(f"{m}:{mode}" for mode in FILL_MODES)):
            out[name(key, cfg)] = inp.config_label(m)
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
    for m, stats in inp.summaries.items():
        rows.append((m, stats))
    if "persistence" in inp.reference:
        rows.append(("persistence", _single(inp.reference["persistence"])))
    table = Table(cols, rows, config=config_labels(inp, cfg))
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
    rows = [(name(m, cfg), s) for m, s in inp.summaries.items() if "test/e0_mae" in s]
    for c in cols:
        c.paper = {name(k, cfg): v for k, v in c.paper.items()}
    return Table(cols, rows, config=config_labels(inp, cfg))


FILL_MODES = ("reco", "reco_cal")


def mode_stats(
    stats: Mapping[str, Mapping[str, float]], mode: str
) -> dict[str, Mapping[str, float]]:
    """The ``gap_<mode>_<len>/...`` metrics of one fill mode, renamed ``gap_<len>/...``."""
    prefix = f"gap_{mode}_"
    others = [f"gap_{m}_" for m in FILL_MODES if m != mode and m.startswith(mode)]
    return {
        "gap_" + k[len(prefix) :]: v
        for k, v in stats.items()
        if k.startswith(prefix) and not any(k.startswith(o) for o in others)
    }


def gap_table(inp: Inputs, cfg: ReportNeeConfig, metric: str = "mae") -> Table:
    """Real gap-filling: one column per gap length."""
    cols = [
        Column(
            f"gap_{label}/{metric}", f"{label} {metric.upper()}", lower_is_better=metric != "r2"
        )
        for label in inp.gap_labels
    ]
    rows: list[tuple[str, Mapping[str, Mapping[str, float]]]] = []
    for m, stats in inp.summaries.items():
        rows.append((name(m, cfg), stats))
        for mode in FILL_MODES:
            sub = mode_stats(stats, mode)
            if sub:
                rows.append((name(f"{m}:{mode}", cfg), sub))
    for ref_name, values in inp.reference.items():
        rows.append((name(ref_name, cfg), _single(values)))
    return Table(
        cols, rows, not_ranked={name("partition_reco", cfg)}, config=config_labels(inp, cfg)
    )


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
    mae = {m: s["test/mae"]["mean"] for m, s in inp.summaries.items() if "test/mae" in s}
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
    for label in inp.gap_labels:
        key = f"gap_{label}/mae"
        cands = {m: s[key]["mean"] for m, s in inp.summaries.items() if key in s}
        for m, s in inp.summaries.items():
            for mode in FILL_MODES:
                k2 = f"gap_{mode}_{label}/mae"
                if k2 in s:
                    cands[f"{m}:{mode}"] = s[k2]["mean"]
        for r, v in inp.reference.items():
            if key in v and r != "partition_reco":
                cands[r] = v[key]
        if not cands:
            continue
        best = min(cands, key=lambda m: cands[m])
        text = f"Gap {label}: best filler {name(best, cfg)} (MAE {fmt(cands[best])})"
        for m in ("pernn", "pernn:reco", "pernn:reco_cal", "mds", "persistence"):
            if m in cands and m != best:
                text += f"; {name(m, cfg)} {fmt(cands[m])}"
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
    fig.tight_layout()
    with io.atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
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
        for mode in FILL_MODES:
            r = results_root / m / f"gapfill_{mode}_seed_{seed}.parquet"
            if m == "pernn" and r.exists():
                fills[f"pernn:{mode}"] = io.read_parquet(r)
    for ref in cfg.trace_references:
        f = results_root / "reference" / f"gapfill_{ref}.parquet"
        if f.exists():
            fills[ref] = io.read_parquet(f)
    for label in inp.gap_labels:
        part = gaps[gaps["label"] == label]
        gap_id = str(part.sort_values("n_scored").iloc[-1]["gap_id"])
        p = out_dir / f"gap_{label}.png"
        trace = _trace_figure(label, fills, gap_id, cfg, p)
        io.write_csv(trace, out_dir / f"trace_{label}.csv", index=False)
        paths[f"gap_{label}"] = p
    paths["learning_curves"] = _learning_curves(inp, models_root, seed, out_dir)
    phys = _physics_figure(results_root, seed, out_dir)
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
    fig.tight_layout()
    path = out_dir / "learning_curves.png"
    with io.atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _physics_figure(results_root: Path, seed: int, out_dir: Path) -> Path | None:
    """PERNN's driver-only respiration (Lloyd-Taylor with its own E0 and rb) against observed
    night NEE: daily means over the test period."""
    f = results_root / "pernn" / f"gapfill_reco_seed_{seed}.parquet"
    ref = results_root / "reference" / "gapfill_partition_reco.parquet"
    if not f.exists():
        return None
    df = io.read_parquet(f)
    daily = df.set_index("timestamp")[["observed", "predicted"]].resample("1D").mean().dropna()
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.plot(daily.index, daily["observed"], "k.", ms=4, label="observed night NEE (daily mean)")
    ax.plot(daily.index, daily["predicted"], "-", label="PERNN physics: Reco(T; Ê0, r̂b)")
    if ref.exists():
        r = io.read_parquet(ref).set_index("timestamp")["predicted"].resample("1D").mean()
        ax.plot(r.index, r, "-", alpha=0.6, label="partitioning Reco (REddyProc-style)")
    ax.set_ylabel("µmol m-2 s-1")
    ax.set_title("Physics model vs observations (points inside the artificial gaps)")
    ax.legend(fontsize=8)
    fig.autofmt_xdate()
    fig.tight_layout()
    path = out_dir / "physics_vs_observed.png"
    with io.atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def write_report(
    inp: Inputs,
    cfg: ReportNeeConfig,
    figs: Mapping[str, Path],
    out_md: Path,
    tables_dir: Path,
    context: Mapping[str, Any],
) -> str:
    t3 = table3(inp, cfg, authors_metrics=True)
    t3_ours = table3(inp, cfg, authors_metrics=False)
    t3i = table3_intermediates(inp, cfg)
    gt = gap_table(inp, cfg, "mae")
    gr = gap_table(inp, cfg, "r2")
    t3.write(tables_dir / "table3")
    t3_ours.write(tables_dir / "table3_corrected_metrics")
    t3i.write(tables_dir / "table3_intermediates")
    gt.write(tables_dir / "gaps_mae")
    gr.write(tables_dir / "gaps_r2")
    configs = configuration_frame(inp, cfg)
    io.write_csv(configs, tables_dir / "configurations.csv", index=False)
    n_tuned = sum(inp.config_label(m) == "tuned" for m in inp.summaries)
    rel = {k: p.relative_to(out_md.parent) for k, p in figs.items()}
    n = len(inp.seeds)
    parts = [
        "# Night-time NEE: physics-encoded networks vs ablations and baselines\n",
        f"Site {context.get('site')}, test period {context.get('test_period')}, "
        f"{n} seeds per model (mean ± sd over seeds), data version {context.get('data_version')}, "
        f"commit {context.get('git_commit')}. Generated by `dvc repro report_nee`. "
        f"Configurations: {n_tuned} of {len(inp.summaries)} models at their tuned configuration "
        "(column `config`; see Configurations below).\n",
        "## Table 3: one-step prediction of NEE_t+1 on the test split\n",
        "Same metric definitions as the paper (MMD with γ = 1 on raw values, KL over the "
        "observations' range with out-of-range predictions dropped); Δ = ours − paper. "
        "The paper's site (a UK fen, 2012–2019) is not available; ours is "
        f"{context.get('site')}, so the Δ columns compare magnitudes, not a replication on the "
        "same data. Best value in bold.\n",
        t3.markdown(),
        "\nThe same with our corrected definitions (MMD on standardised values with a bandwidth "
        "of one observed sd; KL with smoothed histograms over both samples' range):\n",
        t3_ours.markdown(),
        "\n### Intermediate variables (test split, against the partitioning labels)\n",
        "Paper derivative MAEs were per minute and are shown ×60 (per hour).\n",
        t3i.markdown(),
        "\n## Real gap-filling (no observed NEE inside the gap)\n",
        "Artificial gaps in the test period, scored on the observed night half-hours inside them. "
        "Networks roll the one-step model forward from the last observation before the gap "
        "(anchored on their own Lloyd-Taylor Reco at each night's start); '(Reco, driver-only)' "
        "rows use that respiration estimate at every half-hour, '(Reco, calibrated)' rescales it "
        "by observed/modelled night NEE over the week before and after the gap. † the "
        "partitioning was fitted on all data, gaps included: a reference, not a gap-filler.\n",
        "MAE (µmol m-2 s-1):\n",
        gt.markdown(),
        "\nR²:\n",
        gr.markdown(),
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
        "\n## Figures\n",
    ]
    for k, p in rel.items():
        parts.append(f"![{k}]({p})\n")
    text = "\n".join(parts)
    io.write_text(text, out_md)
    return text


def summary_metrics(inp: Inputs) -> dict[str, float]:
    """A few headline numbers for ``dvc metrics show``."""
    out = {}
    for m, s in inp.summaries.items():
        for k in ("test/mae", "test/r2"):
            if k in s:
                out[f"{m}/{k}"] = s[k]["mean"]
        for label in inp.gap_labels:
            k = f"gap_{label}/mae"
            if k in s:
                out[f"{m}/{k}"] = s[k]["mean"]
    for r, v in inp.reference.items():
        for k, val in v.items():
            if k.endswith("/mae"):
                out[f"{r}/{k}"] = val
    return out


__all__ = ["ReportNeeConfig", "fmt_mean_sd"]

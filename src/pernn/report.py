"""Report tables shared by the case studies: ours (mean ± sd over seeds) beside the paper's.

A :class:`Table` holds rows of cells; it renders to Markdown (for ``reports/*.md``), CSV (raw
numbers: one column per statistic) and LaTeX (booktabs). :func:`configuration_frame` lists
which configuration (tuned or default) each model was trained at. :func:`save_figure` and
:func:`write_markdown` are how every report writes its figures and its Markdown.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from pernn import io

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# the paper this project rebuilds: "<this> for Digital Twin Models" (README)
PAPER_SHORT_TITLE = "Physics Encoded Blocks in Residual Neural Network Architectures"


def paper_source(table: str) -> str:
    """How a report names where the paper's values come from: the table of the paper the project
    reimplements, by a short form of its title (``paper_source("Table 3")``)."""
    return f"{table} of the PERNN paper (*{PAPER_SHORT_TITLE}…*), as published"


def fmt(value: float | None, digits: int = 3) -> str:
    """Significant-digit formatting that keeps small metrics readable (3.1e-05, 0.0521, 871)."""
    if value is None or not math.isfinite(value):
        return "–"
    if value == 0:
        return "0"
    mag = abs(value)
    if mag >= 1000 or mag < 1e-3:
        return f"{value:.{digits - 1}e}"
    decimals = max(0, digits - 1 - math.floor(math.log10(mag)))
    return f"{value:.{decimals}f}"


def fmt_mean_sd(mean: float | None, sd: float | None, digits: int = 3) -> str:
    """``mean ± sd`` with the digits the spread supports: the sd to two significant digits and
    the mean to the same decimal place (``0.0631, 0.015`` -> ``0.063 ± 0.015``; ``867, 1400``
    -> ``900 ± 1400``). Without an sd (one seed, a deterministic reference) the mean gets
    ``digits`` significant digits.

    >>> fmt_mean_sd(0.0631, 0.015), fmt_mean_sd(0.5700, 0.0025), fmt_mean_sd(867.0, 1400.0)
    ('0.063 ± 0.015', '0.5700 ± 0.0025', '900 ± 1400')
    """
    if mean is None or not math.isfinite(mean):
        return "–"
    if sd is None or not math.isfinite(sd) or sd <= 0:
        return fmt(mean, digits)
    decimals = 1 - math.floor(math.log10(sd))  # the second significant digit of the sd
    if decimals > 8:  # an sd far below anything shown: the mean alone, and the sd as is
        return f"{fmt(mean, digits)} ± {sd:.1e}"
    if decimals >= 0:
        return f"{mean:.{decimals}f} ± {sd:.{decimals}f}"
    q = 10.0 ** (-decimals)
    return f"{round(mean / q) * q:.0f} ± {round(sd / q) * q:.0f}"


@dataclass
class Column:
    key: str  # metric key in the per-row statistics
    title: str
    paper: Mapping[str, float] = field(default_factory=dict)  # row name -> the paper's value
    lower_is_better: bool = True
    ranked: bool = True  # False: no best value (e.g. a signed mean, where lower means nothing)


@dataclass
class Table:
    """Rows are (name, {metric: {"mean": .., "sd": ..}})."""

    columns: list[Column]
    rows: Sequence[tuple[str, Mapping[str, Mapping[str, float]]]]
    not_ranked: set[str] = field(default_factory=set)  # rows never bolded as best (references)
    caption: str = ""
    config: Mapping[str, str] = field(default_factory=dict)  # row -> e.g. "tuned" / "default"

    def _stat(self, stats: Mapping[str, Mapping[str, float]], key: str) -> tuple[float, float]:
        s = stats.get(key)
        if s is None:
            return math.nan, math.nan
        mean, sd = s.get("mean"), s.get("sd")
        return (
            float(mean) if mean is not None else math.nan,
            float(sd) if sd is not None else math.nan,
        )

    def frame(self) -> pd.DataFrame:
        """One row per model: ``<key>_mean``, ``<key>_sd``, ``<key>_paper``, ``<key>_diff``."""
        records = []
        for name, stats in self.rows:
            rec: dict[str, object] = {"model": name}
            if self.config:
                rec["config"] = self.config.get(name, "")
            for c in self.columns:
                mean, sd = self._stat(stats, c.key)
                rec[f"{c.key}_mean"], rec[f"{c.key}_sd"] = mean, sd
                if c.paper:
                    paper = c.paper.get(name, math.nan)
                    rec[f"{c.key}_paper"] = paper
                    rec[f"{c.key}_diff"] = mean - paper
            records.append(rec)
        return pd.DataFrame.from_records(records)

    def markdown(self) -> str:
        head = ["model", *(["config"] if self.config else [])]
        for c in self.columns:
            head.append(c.title)
            if c.paper:
                head += [f"{c.title} paper", "Δ"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        best = self._best()
        for name, stats in self.rows:
            cells = [name, *([self.config.get(name, "")] if self.config else [])]
            for c in self.columns:
                mean, sd = self._stat(stats, c.key)
                text = fmt_mean_sd(mean, sd)
                if best.get(c.key) == name:
                    text = f"**{text}**"
                cells.append(text)
                if c.paper:
                    paper = c.paper.get(name, math.nan)
                    cells += [fmt(paper), fmt(mean - paper) if math.isfinite(paper) else "–"]
            lines.append("| " + " | ".join(cells) + " |")
        out = "\n".join(lines)
        return f"{out}\n\n{self.caption}\n" if self.caption else out + "\n"

    def _best(self) -> dict[str, str]:
        best: dict[str, str] = {}
        for c in (c for c in self.columns if c.ranked):
            values = [
                (self._stat(s, c.key)[0], n) for n, s in self.rows if n not in self.not_ranked
            ]
            values = [(v, n) for v, n in values if math.isfinite(v)]
            if values:
                pick = min(values) if c.lower_is_better else max(values)
                if sum(v == pick[0] for v, _ in values) == 1:  # a tie for best: no bold
                    best[c.key] = pick[1]
        return best

    def latex(self) -> str:
        cols = ["model", *(["config"] if self.config else [])]
        for c in self.columns:
            cols.append(c.title)
            if c.paper:
                cols += [f"{c.title} (paper)", "Δ"]
        n_text = 2 if self.config else 1
        lines = [
            "\\begin{tabular}{" + "l" * n_text + "r" * (len(cols) - n_text) + "}",
            "\\toprule",
            " & ".join(_tex(c) for c in cols) + " \\\\",
            "\\midrule",
        ]
        for name, stats in self.rows:
            cells = [_tex(name), *([_tex(self.config.get(name, ""))] if self.config else [])]
            for c in self.columns:
                mean, sd = self._stat(stats, c.key)
                cells.append(_tex(fmt_mean_sd(mean, sd)).replace("±", "$\\pm$"))
                if c.paper:
                    paper = c.paper.get(name, math.nan)
                    diff = fmt(mean - paper) if math.isfinite(paper) else "–"
                    cells += [fmt(paper).replace("–", "--"), diff.replace("–", "--")]
            lines.append(" & ".join(cells) + " \\\\")
        lines += ["\\bottomrule", "\\end{tabular}"]
        return "\n".join(lines) + "\n"

    def write(self, stem: Path) -> list[Path]:
        """``stem.md``, ``stem.csv`` and ``stem.tex``."""
        paths = [
            io.write_text(self.markdown(), stem.with_suffix(".md")),
            io.write_csv(self.frame(), stem.with_suffix(".csv"), index=False),
            io.write_text(self.latex(), stem.with_suffix(".tex")),
        ]
        return paths


def _tex(text: str) -> str:
    return (
        text.replace("_", "\\_").replace("%", "\\%").replace("–", "--").replace("Δ", "$\\Delta$")
    )


def seeds_stats(per_seed: Sequence[Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Mean and sd over seeds for every key (same as the evaluate stage's summary)."""
    from pernn.metrics import mean_sd

    keys = sorted({k for m in per_seed for k in m})
    out = {}
    for k in keys:
        mean, sd = mean_sd([m[k] for m in per_seed if k in m])
        out[k] = {"mean": mean, "sd": sd}
    return out


def config_label(config: Mapping[str, Any] | None) -> str:
    """``tuned`` when a model was trained at its tuned configuration (the train stage's
    ``config`` block), else ``default``."""
    return "tuned" if (config or {}).get("tuned") else "default"


def configuration_frame(
    configs: Mapping[str, Mapping[str, Any]], display: Callable[[str], str]
) -> pd.DataFrame:
    """Per model (``configs``: model -> the train stage's ``config`` block): the configuration
    trained (tuned or default) and its study (trials, the validation objective of the default
    configuration and of the best trial, at the trial seed), and the tuned parameters."""
    rows = []
    for m, c in configs.items():
        params = c.get("params") or {}
        rows.append(
            {
                "model": display(m),
                "config": config_label(c),
                "study": c.get("study") or "–",
                "trials (complete/pruned/failed)": (
                    f"{c.get('n_complete', 0)}/{c.get('n_pruned', 0)}/{c.get('n_failed', 0)}"
                    if c.get("study")
                    else "–"
                ),
                "val default": c.get("default_value"),
                "val best": c.get("best_value"),
                "best trial": None if c.get("best_trial") is None else str(c["best_trial"]),
                "tuned parameters": ", ".join(f"{k}={_short(v)}" for k, v in params.items())
                if c.get("tuned")
                else (c.get("reason") or ""),
            }
        )
    return pd.DataFrame(rows)


def _short(v: Any) -> str:
    return fmt(v) if isinstance(v, float) else str(v)


def configuration_table(frame: pd.DataFrame) -> str:
    """:func:`configuration_frame` as Markdown."""
    head = list(frame.columns)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rec in frame.to_dict("records"):
        cells = [
            fmt(v) if isinstance(v, float) else ("–" if v is None else str(v))
            for v in rec.values()
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def save_figure(fig: Figure, path: Path) -> Path:
    """Lay ``fig`` out tightly, write it as a PNG (110 dpi, atomically) and close it."""
    import matplotlib.pyplot as plt  # the caller made the figure, so pyplot is loaded already

    fig.tight_layout()
    with io.atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def write_markdown(parts: Sequence[str], figures: Mapping[str, Path], out_md: Path) -> str:
    """Write a report: ``parts`` (each a paragraph, joined by newlines), then a ``## Figures``
    section linking each figure relative to the report's folder. Returns the text."""
    links = [f"![{k}]({p.relative_to(out_md.parent)})\n" for k, p in figures.items()]
    text = "\n".join([*parts, "\n## Figures\n", *links])
    io.write_text(text, out_md)
    return text

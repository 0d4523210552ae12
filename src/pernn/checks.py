"""Data checks for any case study: Great Expectations (1.x, ephemeral context, in memory).

A case study says what to expect of its table (a list of :class:`Spec`, each *critical* or a
*warning*); this module runs them (:func:`run_specs`), records one :class:`Check` per spec,
collects them in a :class:`ChecksReport` (the JSON metric and :func:`report_markdown`) and stops
the pipeline on a failed critical check with a :class:`~pernn.errors.DataError` naming the
file, column, how many rows and examples (:func:`raise_on_critical`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import pandas as pd

from pernn import io
from pernn.errors import DataError

Severity = Literal["critical", "warning"]
META_KEY = "pernn_check"  # the key of an expectation's ``meta`` that holds its spec id


@dataclass(frozen=True)
class Check:
    """The outcome of one expectation."""

    id: str
    expectation: str
    severity: Severity
    success: bool
    column: str | None = None
    description: str = ""
    unexpected_count: int | None = None
    unexpected_percent: float | None = None
    observed: str | None = None
    examples: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Spec:
    """One expectation to run; its ``meta`` carries ``id`` so results map back to specs."""

    id: str
    severity: Severity
    expectation: Any  # a great_expectations.expectations.Expectation
    description: str

    def __post_init__(self) -> None:
        self.expectation.meta = {META_KEY: self.id}


@dataclass(frozen=True)
class ChecksReport:
    """The outcome of a run of checks on one table (any case study's validation stage)."""

    source: str
    n_rows: int
    checks: list[Check]
    stats: dict[str, Any]
    stage: ClassVar[str] = "validate"  # named in the error a failed critical check raises

    @property
    def critical_failures(self) -> list[Check]:
        return [c for c in self.checks if c.severity == "critical" and not c.success]

    @property
    def warnings(self) -> list[Check]:
        return [c for c in self.checks if c.severity == "warning" and not c.success]

    @property
    def success(self) -> bool:
        return not self.critical_failures

    def _ident(self) -> dict[str, Any]:
        """Identifying fields that lead the JSON report (a subclass adds its own)."""
        return {}

    def to_dict(self) -> dict[str, Any]:
        """The JSON report (a DVC metric): summary numbers first, then every check by id."""
        return {
            **self._ident(),
            "source": self.source,
            "success": self.success,
            "n_rows": self.n_rows,
            "n_checks": len(self.checks),
            "n_critical_failed": len(self.critical_failures),
            "n_warnings": len(self.warnings),
            "stats": self.stats,
            "checks": {
                c.id: {k: v for k, v in asdict(c).items() if k != "id"} for c in self.checks
            },
        }


def range_specs(
    column: str,
    lo: float,
    hi: float,
    critical_share: float,
    unit: str = "",
    outside: Severity = "warning",
) -> list[Spec]:
    """The checks of a plausible range ``lo..hi``: more than ``critical_share`` of the values
    outside is critical (``range.<column>.critical``: a unit error, K for °C), any value outside
    is a warning (``range.<column>``). With ``outside="critical"`` any value outside is
    critical, in the one check ``range.<column>``."""
    import great_expectations.expectations as gxe

    bounds = f"{lo:g}..{hi:g}" + (f" {unit}" if unit else "")
    within = Spec(
        f"range.{column}",
        outside,
        gxe.ExpectColumnValuesToBeBetween(column=column, min_value=lo, max_value=hi),
        f"within {bounds}",
    )
    if outside == "critical":
        return [within]
    share = Spec(
        f"range.{column}.critical",
        "critical",
        gxe.ExpectColumnValuesToBeBetween(
            column=column, min_value=lo, max_value=hi, mostly=1.0 - critical_share
        ),
        f"at most {critical_share:.1%} outside {bounds} (else a unit error)",
    )
    return [share, within]


# --- running the expectations ---------------------------------------------------------------
def _examples(
    result: dict[str, Any], column: str | None, n: int, index_column: str | None
) -> list[str]:
    """Up to ``n`` failing values, each led by its row's ``index_column`` value where GE
    looked that up."""
    out = []
    for item in (result.get("partial_unexpected_index_list") or [])[:n]:
        if isinstance(item, dict):
            idx = item.get(index_column) if index_column else None
            label = idx.strftime("%Y-%m-%d %H:%M") if isinstance(idx, pd.Timestamp) else str(idx)
            value = item.get(column) if column else None
            out.append(f"{label}: {_fmt(value)}" if column and column != index_column else label)
    if not out:
        out = [_fmt(v) for v in (result.get("partial_unexpected_list") or [])[:n]]
    return out


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):g}"
    if isinstance(value, pd.Timestamp):
        return value.strftime("%Y-%m-%d %H:%M")
    return repr(value.item() if isinstance(value, np.generic) else value)


def _batch(frame: pd.DataFrame) -> Any:
    os.environ.setdefault("GX_ANALYTICS_ENABLED", "false")
    import great_expectations as gx
    from great_expectations.data_context.types.base import ProgressBarsConfig

    # GE pins this logger to INFO ("Created temporary directory ... for ephemeral docs site")
    logging.getLogger("great_expectations.data_context.types.base").setLevel(logging.WARNING)
    context = gx.get_context(mode="ephemeral")
    context.variables.progress_bars = ProgressBarsConfig(globally=False)
    return (
        context.data_sources.add_pandas("pandas")
        .add_dataframe_asset("table")
        .add_batch_definition_whole_dataframe("all")
        .get_batch(batch_parameters={"dataframe": frame})
    )


def _validate(batch: Any, specs: Sequence[Spec], result_format: Any) -> dict[str, Any]:
    """GE results of ``specs`` on ``batch``, by spec id."""
    import great_expectations as gx

    suite = gx.ExpectationSuite(name="checks", expectations=[s.expectation for s in specs])
    result = batch.validate(suite, result_format=result_format)
    return {str((r.expectation_config.meta or {}).get(META_KEY)): r for r in result.results}


def run_specs(
    frame: pd.DataFrame,
    specs: Sequence[Spec],
    n_examples: int,
    index_column: str | None = None,
) -> list[Check]:
    """Validate ``frame`` against every spec; one :class:`Check` per spec.

    One fast pass (GE's BASIC result format); then, where ``frame`` has an ``index_column``
    (e.g. the timestamp), the failed value checks again with that column's value of each
    example row (GE's index lookup is slow, so only where it is needed; missing values need no
    examples). Without one, the examples are the failing values alone."""
    batch = _batch(frame)
    results = _validate(batch, specs, "BASIC")
    failed = [
        s
        for s in specs
        if s.id in results
        and not results[s.id].success
        and "column" in results[s.id].expectation_config.kwargs
        and results[s.id].expectation_config.type != "expect_column_values_to_not_be_null"
    ]
    if failed and index_column is not None and index_column in frame.columns:
        fmt = {
            "result_format": "SUMMARY",
            "unexpected_index_column_names": [index_column],
            "partial_unexpected_count": n_examples,
        }
        results.update(_validate(batch, failed, fmt))
    checks: list[Check] = []
    for spec in specs:
        r = results.get(spec.id)
        if r is None:  # pragma: no cover - GE dropped an expectation
            continue
        res = dict(r.result or {})
        column = r.expectation_config.kwargs.get("column")
        exc = (r.exception_info or {}).get("exception_message") if r.exception_info else None
        observed = res.get("observed_value")
        checks.append(
            Check(
                id=spec.id,
                expectation=r.expectation_config.type,
                severity=spec.severity,
                success=bool(r.success),
                column=column,
                description=spec.description,
                unexpected_count=res.get("unexpected_count"),
                unexpected_percent=res.get("unexpected_percent"),
                observed=str(exc or observed) if (exc or observed is not None) else None,
                examples=[] if r.success else _examples(res, column, n_examples, index_column),
            )
        )
    return checks


# --- the outcome ----------------------------------------------------------------------------
def log_warnings(report: ChecksReport, logger: logging.Logger) -> None:
    """One log line per failed warning check (they do not stop the pipeline)."""
    for c in report.warnings:
        logger.warning(
            "%s: %s: %s (%s rows)", report.source, c.id, c.description, c.unexpected_count
        )


def raise_on_critical(report: ChecksReport, report_md: str | Path | None = None) -> None:
    """A :class:`DataError` for the first failed critical check (the others are counted)."""
    failed = report.critical_failures
    if not failed:
        return
    first = failed[0]
    tail = []
    if len(failed) > 1:
        tail.append(f"{len(failed) - 1} more critical check(s) failed")
    if report_md is not None:
        tail.append(f"see {report_md}")
    raise DataError(
        report.source,
        f"{report.stage}: {first.id} failed",
        column=first.column,
        n_rows=first.unexpected_count,
        examples=first.examples or ([first.observed] if first.observed else None),
        expected="; ".join([first.description, *tail]),
    )


def report_markdown(
    report: ChecksReport,
    subject: str,
    columns: Sequence[str],
    rows: Iterable[Sequence[str]],
    *,
    counts: Mapping[str, Any] | None = None,
    notes: Sequence[str] = (),
    pct_digits: int = 2,
) -> str:
    """A readable summary: verdict, source and size, failed checks with examples, then a table
    of column statistics (``columns``: its head, ``rows``: its cells).

    ``counts`` follow the row count on its line (``episodes: 304``), ``notes`` are further
    bullet points after the number of checks, and ``pct_digits`` is the number of decimals of
    the share of failing rows."""
    verdict = "PASSED" if report.success else "FAILED"
    size = {"rows": report.n_rows, **(counts or {})}
    lines = [
        f"# Validation of {subject}: {verdict}",
        "",
        f"- source: `{report.source}`",
        "- " + ", ".join(f"{k}: {v}" for k, v in size.items()),
        f"- checks: {len(report.checks)}, critical failures: {len(report.critical_failures)}, "
        f"warnings: {len(report.warnings)}",
        *(f"- {note}" for note in notes),
    ]
    for title, items in (
        ("Critical failures", report.critical_failures),
        ("Warnings", report.warnings),
    ):
        lines += ["", f"## {title}", ""]
        if not items:
            lines.append("none")
        for c in items:
            n = "" if c.unexpected_count is None else f", {c.unexpected_count} rows"
            pct = (
                ""
                if c.unexpected_percent is None
                else f" ({c.unexpected_percent:.{pct_digits}f} %)"
            )
            ex = f"; e.g. {', '.join(c.examples[:5])}" if c.examples else ""
            obs = f"; observed {c.observed}" if c.observed and not c.examples else ""
            lines.append(f"- `{c.id}`: expected {c.description}{n}{pct}{ex}{obs}")
    lines += [
        "",
        "## Columns",
        "",
        "| " + " | ".join(columns) + " |",
        "| " + " | ".join("---" for _ in columns) + " |",
        *("| " + " | ".join(cells) + " |" for cells in rows),
    ]
    return "\n".join(lines) + "\n"


def write_outcome(
    report: ChecksReport, markdown: str, report_json: Path, report_md: Path
) -> dict[str, Any]:
    """A validation stage's end: write the JSON metric and the Markdown summary, then raise on
    a failed critical check (after writing, so the reports are there to read)."""
    io.write_json(report.to_dict(), report_json)
    io.write_text(markdown, report_md)
    raise_on_critical(report, report_md)
    return report.to_dict()

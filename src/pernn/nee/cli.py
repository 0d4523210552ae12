"""``pernn nee ...``: the NEE stages by hand (same functions as the DVC stages)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage

app = typer.Typer(help="Night-time NEE case study: gaps, training, evaluation, report.")


@app.command()
@stage
def gaps(out: Path = Path("data/processed/nee/gaps.parquet")) -> None:
    """Place the artificial gaps in the test period."""
    from pernn.nee.stages import run_gaps

    run_gaps(None, out)


@app.command()
@stage
def train(
    model: Annotated[str, typer.Option(help="an entry of params nee_models")],
    seed: Annotated[
        list[int] | None, typer.Option(help="seeds (default: train_nee.seeds)")
    ] = None,
) -> None:
    """Train one model for each seed into models/nee/<model>/ (tracked in MLflow); applies
    params/tuned_nee/<model>.yaml when it holds a tuned configuration (train_nee.use_tuned)."""
    from pernn.nee.stages import run_train

    result = run_train(
        None,
        model,
        seed,
        Path("models/nee") / model,
        Path("metrics/nee/train") / f"{model}.json",
        Path("params/tuned_nee") / f"{model}.yaml",
    )
    for k, summary in result["seeds"].items():
        mae = summary["val"].get("nee_next_mae", float("nan"))
        typer.echo(f"{model} seed {k}: validation MAE {mae:.4f}")


@app.command()
@stage
def evaluate(model: Annotated[str, typer.Option(help="an entry of params nee_models")]) -> None:
    """One-step and gap-filling evaluation of every seed of a trained model."""
    from pernn.nee.stages import run_evaluate

    result = run_evaluate(
        None,
        model,
        Path("models/nee") / model,
        Path("metrics/nee/train") / f"{model}.json",
        Path("data/processed/nee/gaps.parquet"),
        Path("results/nee") / model,
        Path("metrics/nee/eval") / f"{model}.json",
    )
    s = result["summary"]
    typer.echo(f"{model}: test MAE {s['test/mae']['mean']:.4f} ± {s['test/mae']['sd']:.4f}")


@app.command("train-record")
@stage
def train_record(
    model: Annotated[str, typer.Option(help="an entry of nee_record.models")],
) -> None:
    """Train the whole-record gap-filler of a model: one per fold of gaps and seed
    (models/nee_record/<model>/, docs/nee.md)."""
    from pernn.nee.record import run_train_record

    result = run_train_record(
        None,
        model,
        Path("data/processed/nee/gaps.parquet"),
        Path("models/nee_record") / model,
        Path("metrics/nee/record/train") / f"{model}.json",
        Path("params/tuned_nee") / f"{model}.yaml",
    )
    for j, fold in result["folds"].items():
        typer.echo(
            f"{model} fold {j}: {fold['gaps']} gaps, {fold['train_rows']} training rows, "
            f"{fold['holdout_rows']} held out"
        )


@app.command("evaluate-record")
@stage
def evaluate_record(
    model: Annotated[str, typer.Option(help="an entry of nee_record.models")],
) -> None:
    """Fill every gap with the whole-record model of its fold, every seed."""
    from pernn.nee.record import run_evaluate_record

    result = run_evaluate_record(
        None,
        model,
        Path("models/nee_record") / model,
        Path("metrics/nee/record/train") / f"{model}.json",
        Path("data/processed/nee/gaps.parquet"),
        Path("results/nee_record") / model,
        Path("metrics/nee/record/eval") / f"{model}.json",
    )
    typer.echo(
        f"{model}: seeds {sorted(result['seeds'])} filled {sum(result['folds'].values())} gaps"
    )


@app.command()
@stage
def score() -> None:
    """Score every gap filler on the same points; choose fill variants on validation gaps."""
    from pernn.nee.scoring_stages import run_score

    result = run_score(
        None,
        Path("results/nee"),
        Path("metrics/nee/train"),
        Path("results/nee_scores/scores.csv"),
        Path("metrics/nee/gaps.json"),
        Path("results/nee_record"),
    )
    for model, per_label in result["choices"].items():
        typer.echo(f"{model}: " + ", ".join(f"{k} {v}" for k, v in per_label.items()))


@app.command()
@stage
def report() -> None:
    """Write reports/nee.md from the evaluation outputs."""
    from pernn.nee.scoring_stages import run_report

    run_report(
        None,
        Path("metrics/nee"),
        Path("results/nee"),
        Path("models/nee"),
        Path("data/processed/nee/gaps.parquet"),
        Path("reports/nee.md"),
        Path("reports/nee"),
        Path("reports/nee_summary.json"),
        Path("results/nee_sites"),  # as stage report_nee: a section per site of nee_sites
    )
    typer.echo("wrote reports/nee.md")


@app.command()
@stage
def fullday() -> None:
    """Fill every half hour of the test gaps (MDS, the daytime physics, full-day networks)."""
    from pernn.config import get_section, load_params
    from pernn.nee.fullday import run_fullday

    params = load_params()
    site = get_section(params, "nee_data")["site"]
    result = run_fullday(
        params,
        Path("data/interim/flux") / site / "clean.parquet",
        Path("data/processed/nee/gaps.parquet"),
        Path("results/nee_fullday/scores.csv"),
        Path("metrics/nee/fullday.json"),
        Path("reports/fullday.md"),
        Path("models/nee_fullday"),
    )
    typer.echo(f"{result['site']}: wrote reports/fullday.md")

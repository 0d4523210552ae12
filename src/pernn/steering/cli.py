"""``pernn steering ...``: the steering stages by hand (the same functions as the DVC stages,
with the same default paths)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.stage import stage

app = typer.Typer(help="TORCS steering case study: data, training, live evaluation, report.")

INGESTED = Path("data/interim/torcs/ingested.parquet")
CLEAN = Path("data/interim/torcs/clean.parquet")
PROCESSED = Path("data/processed/steering")
METRICS = Path("metrics/steering")
SPLIT = METRICS / "data" / "split.json"
VALIDATION = METRICS / "data" / "validation.json"


@app.command()
@stage
def ingest() -> None:
    """Raw logs (params ingest_torcs.sources) -> data/interim/torcs/ingested.parquet."""
    from pernn.steering.stages import run_ingest

    r = run_ingest(None, INGESTED, METRICS / "data" / "ingest.json")
    typer.echo(f"ingested {r['files']} files, {r['rows']} rows on {r['tracks']} tracks")


@app.command()
@stage
def validate() -> None:
    """Great Expectations checks of the ingested table (critical failures stop)."""
    from pernn.steering.stages import run_validate

    r = run_validate(None, INGESTED, VALIDATION, VALIDATION.with_suffix(".md"))
    typer.echo(f"validation passed: {r['n_checks']} checks, {r['n_warnings']} warnings")


@app.command()
@stage
def clean() -> None:
    """Drop start transients, off-track, stuck/reversing and damaged ticks (only from a table
    that passed `pernn steering validate`)."""
    from pernn.steering.clean import require_validated
    from pernn.steering.stages import run_clean

    require_validated(INGESTED, VALIDATION)
    r = run_clean(None, INGESTED, CLEAN, METRICS / "data" / "clean.json")
    typer.echo(f"kept {r['rows_out']} of {r['rows_in']} rows")


@app.command()
@stage
def split() -> None:
    """Splits by track, heuristic labels and masks -> data/processed/steering/."""
    from pernn.steering.stages import run_split

    r = run_split(None, CLEAN, PROCESSED, SPLIT)
    typer.echo(f"rows per split: {r['rows']}")


@app.command()
@stage
def train(
    model: Annotated[str, typer.Option(help="an entry of params steering_models")],
    seed: Annotated[
        list[int] | None, typer.Option(help="seeds (default: train_steering.seeds)")
    ] = None,
) -> None:
    """Train one model for each seed into models/steering/<model>/ (tracked in MLflow);
    applies params/tuned_steering/<model>.yaml when it holds a tuned configuration
    (train_steering.use_tuned)."""
    from pernn.steering.stages import run_train

    result = run_train(
        None,
        model,
        seed,
        PROCESSED,
        SPLIT,
        Path("models/steering") / model,
        METRICS / "train" / f"{model}.json",
        METRICS / "curves" / model,
        Path("params/tuned_steering") / f"{model}.yaml",
    )
    for k, s in result["seeds"].items():
        mae = s["val"].get("steer_mae", float("nan"))
        typer.echo(f"{model} seed {k}: {s['parameters']['total']} parameters, val MAE {mae:.4f}")


@app.command()
@stage
def dagger(
    model: Annotated[str, typer.Option(help="an entry of params steering_models")],
) -> None:
    """DAgger rounds for one model (params dagger_steering) into models/steering_dagger/<model>/:
    on-policy data on its training tracks, labelled by the hosted expert, retrained per round."""
    from pernn.steering.dagger_stage import run_dagger

    result = run_dagger(
        None,
        model,
        PROCESSED,
        SPLIT,
        Path("models/steering_dagger") / model,
        Path("data/interim/steering_dagger") / model,
        METRICS / "dagger" / f"{model}.json",
    )
    for k, s in result["seeds"].items():
        for r in s["rounds"]:
            mae = (r.get("empty") or {}).get("policy_mae", float("nan"))
            typer.echo(f"{model} seed {k} round {r['round']}: on-policy MAE (empty) {mae:.3f}")


@app.command()
@stage
def evaluate(
    model: Annotated[str, typer.Option(help="an entry of steering_models, or 'expert'")],
) -> None:
    """Test MAE and live driving on every test track (empty road and traffic)."""
    from pernn.steering.stages import EXPERT, run_evaluate, run_evaluate_expert

    out, metrics = Path("results/steering") / model, METRICS / "eval" / f"{model}.json"
    if model == EXPERT:
        result = run_evaluate_expert(None, SPLIT, out, metrics)
    else:
        result = run_evaluate(
            None,
            model,
            Path("models/steering") / model,
            PROCESSED,
            SPLIT,
            METRICS / "train" / f"{model}.json",
            out,
            metrics,
        )
    s = result["summary"]
    d = s.get("empty/distance_m", {})
    typer.echo(f"{model}: empty-road distance {d.get('mean', float('nan')):.0f} m (mean)")


@app.command()
@stage
def drive(
    model: Annotated[str, typer.Option(help="a trained model, or 'expert'")],
    track: Annotated[str, typer.Option(help="a TORCS track")],
    seed: Annotated[int, typer.Option(help="the model seed")] = 0,
    scenario: Annotated[str, typer.Option(help="a key of evaluate_steering.scenarios")] = "empty",
    protocol: Annotated[
        str, typer.Option(help="binary (the bridge) or scr (as an SCR client)")
    ] = "binary",
) -> None:
    """One live episode with the shared controller; prints its metrics."""
    from pernn.steering.stages import drive_one

    row = drive_one(None, model, seed, track, scenario, protocol=protocol)
    typer.echo(
        f"{model} seed {seed} on {track} ({scenario}): {row['status']} after "
        f"{row['distance_m']:.0f} m, {row['laps']:.0f} laps, jerk {row['jerk_rad_s3']:.3g} "
        f"rad/s3, entropy {row['entropy']:.3f}"
    )


@app.command()
@stage
def report() -> None:
    """Write reports/steering.md from the evaluation outputs."""
    from pernn.steering.stages import run_report

    run_report(
        None,
        METRICS,
        Path("results/steering"),
        Path("models/steering"),
        SPLIT,
        Path("reports/steering.md"),
        Path("reports/steering"),
        Path("reports/steering_summary.json"),
    )
    typer.echo("wrote reports/steering.md")

"""``pernn tune``: run, inspect and repair tuning studies (docs/tuning.md).

    pernn tune --model pernn                       # one study, settings from params.yaml
    pernn tune --model pernn --workers 2 \\
        --storage postgresql+psycopg2://postgres@127.0.0.1:5432/optuna
    pernn tune show --model pernn                  # the study's trials
    pernn tune sweep --model pernn                 # fail lost trials, make MLflow agree
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pernn.stage import stage

if TYPE_CHECKING:
    from pernn.tune.casestudy import CaseStudy

app = typer.Typer(
    help="Run or resume one Optuna study per model (without a command), or inspect / repair "
    "studies (docs/tuning.md)."
)

Models = Annotated[
    list[str] | None, typer.Option("--model", help="model(s) to tune; default: all")
]
Case = Annotated[str, typer.Option(help="case study (registry name)")]
Storage = Annotated[
    str | None,
    typer.Option(help="Optuna storage URL (default: tune.storage or $PERNN_OPTUNA_STORAGE)"),
]


def _case(case_study: str) -> CaseStudy:
    from pernn.config import load_params
    from pernn.tune.casestudy import load_case_study

    return load_case_study(case_study, load_params())


@app.callback(invoke_without_command=True)
@stage
def run(
    ctx: typer.Context,
    model: Models = None,
    case_study: Case = "nee",
    workers: Annotated[
        int | None, typer.Option(help="worker processes on this machine (default: tune.workers)")
    ] = None,
    storage: Storage = None,
    n_trials: Annotated[
        int | None, typer.Option(help="finished trials wanted (default: tune_<case>.n_trials)")
    ] = None,
    out_dir: Annotated[
        Path | None, typer.Option(help="tuned files go here (default: params/tuned_<case>)")
    ] = None,
    metrics_dir: Annotated[
        Path | None,
        typer.Option(help="study summaries go here (default: metrics/<case>/tune)"),
    ] = None,
) -> None:
    """Run (or resume) one study per model and write its best configuration."""
    if ctx.invoked_subcommand is not None:
        return
    from pernn.tune.study import tune

    case = _case(case_study)
    out_dir = out_dir or Path(f"params/tuned_{case.name}")
    metrics_dir = metrics_dir or Path(f"metrics/{case.name}/tune")
    for m in model or case.models():
        tuned = tune(
            case,
            m,
            out_dir / f"{m}.yaml",
            metrics_dir / f"{m}.json",
            storage=storage,
            workers=workers,
            n_trials=n_trials,
        )
        if tuned.tuned:
            typer.echo(
                f"{m}: best {tuned.metric} {tuned.best_value:.5g} (trial {tuned.best_trial}; "
                f"default {tuned.default_value}) -> {out_dir / f'{m}.yaml'}"
            )
        else:
            typer.echo(f"{m}: not tuned ({tuned.reason})")


@app.command()
@stage
def show(model: Models = None, case_study: Case = "nee", storage: Storage = None) -> None:
    """Print each study's trials (state, value, parameters)."""
    import optuna
    from tabulate import tabulate

    from pernn.tune.config import load_execution_config, resolve_storage
    from pernn.tune.study import trials_table

    case = _case(case_study)
    url = resolve_storage(storage, load_execution_config(case.params))
    for m in model or case.models():
        name = case.study_name(m)
        try:
            study = optuna.load_study(study_name=name, storage=url)
        except KeyError:
            typer.echo(f"{m}: no study {name} yet")
            continue
        typer.echo(f"== {name}")
        typer.echo(tabulate(trials_table(study), headers="keys", floatfmt=".4g"))


@app.command()
@stage
def sweep(model: Models = None, case_study: Case = "nee", storage: Storage = None) -> None:
    """Fail lost trials (dead workers here, stale heartbeats anywhere) and reconcile MLflow."""
    from pernn.tune.config import load_execution_config, resolve_storage
    from pernn.tune.study import open_study
    from pernn.tune.worker import counts
    from pernn.tune.worker import sweep as sweep_study

    case = _case(case_study)
    cfg = load_execution_config(case.params)
    url = resolve_storage(storage, cfg)
    for m in model or case.models():
        study, runs, lost = open_study(case, m, url, cfg)
        n = sweep_study(study, lost)
        fixed = runs.reconcile(study)
        typer.echo(
            f"{study.study_name}: failed {n} lost trial(s); MLflow {fixed}; {dict(counts(study))}"
        )

"""The ``pernn`` command. Each subcommand calls the same library function as its DVC stage."""

from __future__ import annotations

import typer

from pernn.errors import PernnError
from pernn.flux.cli import app as flux_app
from pernn.nee.cli import app as nee_app
from pernn.nee.gapfill_cli import gapfill
from pernn.steering.cli import app as steering_app
from pernn.torcs.cli import app as torcs_app
from pernn.tune.cli import app as tune_app
from pernn.ui import ui

app = typer.Typer(
    help="Physics-encoded residual networks: flux NEE gap-filling and TORCS steering.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@app.callback()
def main() -> None:
    """pernn: run any pipeline step by hand; `dvc repro` runs them in order."""


@app.command()
def numerics() -> None:
    """The pinned numerical set-up in effect (CPU code paths, thread counts; pernn.numerics)."""
    import json

    from pernn.numerics import describe

    typer.echo(json.dumps(describe(), indent=2))


@app.command()
def version() -> None:
    """Print the package version."""
    from pernn import __version__

    typer.echo(__version__)


config_app = typer.Typer(help="What the stages run with.", no_args_is_help=True)


@config_app.command("show")
def config_show(
    stage: str = typer.Argument(..., help="a DVC stage, e.g. train_nee@pernn or report_nee"),
) -> None:
    """Print the params a stage runs with (its params deps in dvc.yaml, resolved from
    params.yaml) and, for a training stage, the tuned overrides it applies."""
    from pathlib import Path

    import yaml
    from dvc.repo import Repo

    from pernn.config import load_params
    from pernn.overrides import read_tuned

    stages = {st.addressing: st for st in Repo(".").index.stages}
    if stage not in stages:
        near = sorted(s for s in stages if s.split("@")[0] == stage.split("@")[0])
        typer.echo(f"error: no stage {stage!r} in dvc.yaml (e.g. {near or sorted(stages)[:8]})")
        raise typer.Exit(1)
    params = load_params()
    out: dict[str, object] = {}
    for dep in stages[stage].deps:
        for key in getattr(dep, "params", None) or []:
            node: object = params
            for part in key.split("."):
                node = node[part] if isinstance(node, dict) and part in node else "<missing>"
            out[key] = node
    typer.echo(f"# {stage}: params it depends on (params.yaml)")
    typer.echo(yaml.safe_dump(out, sort_keys=False, width=99).rstrip())
    for dep in stages[stage].deps:
        path = str(dep.def_path)
        if path.startswith("params/resolved/") and Path(path).exists():
            typer.echo(f"# {path}: the model's resolved configuration (a dependency)")
            lines = Path(path).read_text(encoding="utf-8").splitlines()
            typer.echo("\n".join(ln for ln in lines if not ln.startswith("#")))
        if path.startswith("params/tuned_") and path.endswith(".yaml") and Path(path).exists():
            tuned = read_tuned(path)
            typer.echo(f"# {path}: tuned={str(tuned.tuned).lower()} {tuned.reason}".rstrip())
            if tuned.tuned and tuned.overrides:
                applies = "applied" if _uses_tuned(params, stage) else "not applied"
                typer.echo(f"# overrides ({applies}, use_tuned):")
                typer.echo(yaml.safe_dump(tuned.overrides, sort_keys=False).rstrip())


def _uses_tuned(params: dict[str, object], stage: str) -> bool:
    section = params.get(stage.split("@")[0])
    return bool(section.get("use_tuned", True)) if isinstance(section, dict) else False


@config_app.command("profile")
def config_profile(name: str = typer.Argument("paper", help="a file in profiles/")) -> None:
    """Print the ``dvc exp run`` arguments of a profile (checked against params.yaml)."""
    import shlex

    from pernn.config import load_profile, profile_args

    try:
        args = profile_args(load_profile(name))
    except PernnError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(" ".join(shlex.quote(a) for a in args))


app.add_typer(config_app, name="config")
app.add_typer(nee_app, name="nee")
app.add_typer(flux_app, name="flux")
app.add_typer(torcs_app, name="torcs")
app.add_typer(steering_app, name="steering")
app.add_typer(tune_app, name="tune")
app.command()(ui)
app.command()(gapfill)

if __name__ == "__main__":
    app()

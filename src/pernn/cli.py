"""The ``pernn`` command. Each subcommand calls the same library function as its DVC stage."""

from __future__ import annotations

import typer

from pernn.flux.cli import app as flux_app
from pernn.nee.cli import app as nee_app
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
def version() -> None:
    """Print the package version."""
    from pernn import __version__

    typer.echo(__version__)


app.add_typer(nee_app, name="nee")
app.add_typer(flux_app, name="flux")
app.add_typer(torcs_app, name="torcs")
app.add_typer(steering_app, name="steering")
app.add_typer(tune_app, name="tune")
app.command()(ui)

if __name__ == "__main__":
    app()

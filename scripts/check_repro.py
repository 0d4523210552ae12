"""Compare this working tree's metric files and report tables with a commit's (default HEAD).

After ``make repro`` on a fresh clone: ``.venv/bin/python scripts/check_repro.py`` prints every
value that differs beyond the tolerance (``--rtol``, ``--atol``), one line each, then a summary;
it exits 1 if any file differs or is missing, 0 otherwise. Run-specific values (wall times,
throughput, MLflow run ids, commits) are not compared (``pernn.repro.VOLATILE``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.config import PROJECT_ROOT
from pernn.repro import DEFAULT_GLOBS, check


def main(
    ref: Annotated[str, typer.Option(help="the commit to compare with")] = "HEAD",
    rtol: Annotated[float, typer.Option(help="relative tolerance for numbers")] = 1e-9,
    atol: Annotated[float, typer.Option(help="absolute tolerance for numbers")] = 1e-12,
    glob: Annotated[list[str] | None, typer.Option(help="files to compare (repeatable)")] = None,
    repo: Annotated[Path, typer.Option(help="the checkout")] = PROJECT_ROOT,
) -> None:
    results = check(repo, ref, rtol, atol, glob or DEFAULT_GLOBS)
    counts: dict[str, int] = {}
    for r in results:
        counts[r.status] = counts.get(r.status, 0) + 1
        if r.status in ("missing", "new"):
            typer.echo(f"{r.path}: {r.status}")
        for d in r.differences:
            typer.echo(str(d))
    summary = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in sorted(counts.items()))
    typer.echo(
        f"{len(results)} files compared with {ref} (rtol {rtol:g}, atol {atol:g}): {summary}"
    )
    if counts.get("differs") or counts.get("missing"):
        raise typer.Exit(1)


if __name__ == "__main__":
    typer.run(main)

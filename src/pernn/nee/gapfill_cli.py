"""``pernn gapfill FILE``: gap-filled NEE and its partitioning for a flux user's own file
(docs/gapfill.md); a thin layer over :mod:`pernn.nee.gapfill`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pernn.errors import DataError
from pernn.nee import gapfill as gf
from pernn.nee import gapfill_day as gfd
from pernn.stage import stage

FORMATS = ", ".join(gf.FORMATS)


@stage
def gapfill(
    file: Annotated[
        Path, typer.Argument(help="half-hourly flux file (plain, .gz or .zip)", show_default=False)
    ],
    format: Annotated[
        str | None, typer.Option("--format", "-f", help=f"{FORMATS} (default: from the header)")
    ] = None,
    site_id: Annotated[str | None, typer.Option(help="site id, e.g. US-Tw3")] = None,
    lat: Annotated[float | None, typer.Option(help="latitude, degrees north")] = None,
    lon: Annotated[float | None, typer.Option(help="longitude, degrees east")] = None,
    utc_offset: Annotated[
        float | None, typer.Option(help="hours of local standard time ahead of UTC, e.g. -8")
    ] = None,
    meta: Annotated[
        Path | None,
        typer.Option(
            help="site YAML: site_id, format, latitude, longitude, utc_offset_hours, "
            "(columns, units, reader_options, step_minutes); flags override it"
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="output CSV (default <site>_gapfilled.csv); the summary is <out>.md"),
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option(
            help="a trained network, models/nee/<name> (default: models/nee/pernn_met if trained)"
        ),
    ] = None,
    use_model: Annotated[
        bool, typer.Option("--use-model/--no-model", help="add the network's RECO_PERNN")
    ] = True,
    daytime: Annotated[
        bool, typer.Option("--daytime/--no-daytime", help="daytime partitioning (the slow step)")
    ] = True,
    day_model: Annotated[
        Path | None,
        typer.Option(
            help="a trained full-day network, models/nee_fullday/<name> "
            "(default: models/nee_fullday/penn_gap if trained)"
        ),
    ] = None,
    use_day_model: Annotated[
        bool,
        typer.Option(
            "--use-day-model/--no-day-model", help="add the full-day network's NEE_PERNN(_f)"
        ),
    ] = True,
) -> None:
    """Gap-fill NEE (MDS) and partition it (night-time and daytime) for every half hour of
    FILE; write a FLUXNET-style CSV and a Markdown summary with annual sums and figures.
    Settings: params.yaml's flux sections ($PERNN_PARAMS for another file)."""
    site = gf.load_site(
        meta,
        file,
        site_id=site_id,
        format=format,
        latitude=lat,
        longitude=lon,
        utc_offset_hours=utc_offset,
    )
    out = out or Path(f"{site.site_id}_gapfilled.csv")
    if out.resolve() == file.resolve():
        raise DataError(out, "the output would overwrite the input file", expected="another --out")
    settings = gf.GapfillSettings.from_params(daytime=daytime)
    model_path, required = gf.default_model(model, use_model)
    reco_model = gf.load_reco_model(model_path) if model_path is not None else None
    day_path, day_required = gfd.default_day_model(day_model, use_day_model)
    day = gfd.load_day_model(day_path) if day_path is not None else None
    result = gf.run_gapfill(
        file,
        site,
        settings,
        reco_model,
        model_required=required,
        day_model=day,
        day_model_required=day_required,
    )
    try:
        written = gf.write_outputs(result, out, site.step_minutes)
    except OSError as exc:
        raise DataError(out, f"cannot write the outputs: {exc}") from None
    for _, r in result.annual.iterrows():
        typer.echo(
            f"{r['year']}: NEE_f {gf._num(r['NEE_f_gC'])} ± {gf._num(r['NEE_f_sd_gC'], 1)} "
            f"g C m-2 ({r['half_hours']} half hours, {r['measured']:.1%} measured)"
            + (
                f"; NEE_PERNN_f {gf._num(r['NEE_PERNN_f_gC'])} ± "
                f"{gf._num(r['NEE_PERNN_f_sd_gC'], 1)}"
                if "NEE_PERNN_f_gC" in r
                else ""
            )
        )
    typer.echo(f"wrote {written['csv']} and {written['summary']}")

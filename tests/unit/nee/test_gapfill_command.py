"""``pernn gapfill`` (:mod:`pernn.nee.gapfill`) on two months of the project's real files, in
every format the ingest reads, compressed and not, and on bad input.

The cuts: US-Tw3 2016-05-01 .. 2016-06-30 (AmeriFlux BASE, and the REddyProc, generic CSV
and FLUXNET2015 files made from it, ``tests/flux_files.py``) and FR-Hes 2016-05-01 ..
2016-06-30 (europe-fluxdata). Each check recomputes what it asserts from the file itself, not
from the code under test.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from pernn import schema
from pernn.cli import app
from pernn.config import load_params
from pernn.errors import ConfigError, DataError
from pernn.flux.daytime import C_G_PER_UMOL
from pernn.flux.features import add_time_features
from pernn.flux.partition import partition_nee
from pernn.nee import gapfill as gf
from pernn.nee.config import NeeDataConfig, NeuralEntry, load, load_models
from pernn.nee.predictors import NeuralPredictor
from pernn.nn.checkpoint import load_model, save_model
from pernn.nn.registry import IntegratorSpec, ProblemSpec, Stats, build_model
from tests import flux_files as ff

FIRST, LAST = "201605010000", "201606302330"
TW3_META = {**ff.US_TW3}
HALF_HOUR_G = 1800 * 12.011e-6


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("gapfill_files")
    amf = ff.cut_lines(
        ff.real_raw("US-Tw3"), d / "AMF_US-Tw3_BASE_HH_5-5.csv", "TIMESTAMP_START", FIRST, LAST
    )
    frame = ff.ameriflux_frame(amf)
    generic, generic_meta = ff.write_generic(frame, d / "tw3_export.csv")
    return {
        "ameriflux_base": amf,
        "reddyproc": ff.write_reddyproc(frame, d / "US-Tw3_reddyproc.txt"),
        "generic_csv": generic,
        "generic_meta": generic_meta,
        "fluxnet2015": ff.write_fluxnet2015(frame, d / "FLX_US-Tw3_FLUXNET2015_FULLSET_HH.csv"),
        "europe_fluxdata": ff.cut_lines(
            ff.real_raw("FR-Hes"),
            d / "FR-Hes_europe-fluxdata_2016.txt",
            "TIMESTAMP_END",
            "201605010030",
            "201607010000",
        ),
        "gz": ff.gzip_copy(amf, d / "AMF_US-Tw3_BASE_HH_5-5.csv.gz"),
        "zip": ff.zip_as_ameriflux(amf, d / "AMF_US-Tw3_BASE-BADM_5-5.zip"),
        "zip2": ff.zip_as_ameriflux(amf, d / "two.zip", extra_csv=True),
    }


@pytest.fixture(scope="module")
def settings() -> gf.GapfillSettings:
    return gf.GapfillSettings.from_params(daytime=False)


def site(fmt: str, **kw: object) -> gf.SiteSpec:
    meta = ff.FR_HES if fmt == "europe_fluxdata" else TW3_META
    return gf.load_site(None, format=fmt, **{**meta, **kw})


def run(path: Path, spec: gf.SiteSpec, settings: gf.GapfillSettings, **kw: object):
    return gf.run_gapfill(path, spec, settings, progress_mode="off", **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def amf_full(files: dict[str, Path]) -> gf.GapfillResult:
    """The AmeriFlux cut with every step, daytime partitioning included."""
    return run(files["ameriflux_base"], site("ameriflux_base"), gf.GapfillSettings.from_params())


@pytest.fixture(scope="module")
def amf(files: dict[str, Path], settings: gf.GapfillSettings) -> gf.GapfillResult:
    return run(files["ameriflux_base"], site("ameriflux_base"), settings)


# --- the outputs --------------------------------------------------------------------------


def test_every_half_hour_has_nee_f_equal_to_the_observation_where_measured(
    files: dict[str, Path], amf_full: gf.GapfillResult
) -> None:
    raw = ff.ameriflux_frame(files["ameriflux_base"])
    t = amf_full.table
    assert len(t) == 61 * 48 == len(raw)
    assert (t["TIMESTAMP_START"].to_numpy() == raw["TIMESTAMP_START"].to_numpy()).all()
    obs = ff.expected_nee(raw).to_numpy()
    measured = np.isfinite(obs)
    assert 0.2 < measured.mean() < 0.8  # a real gap-filling job
    assert np.isfinite(t["NEE_f"]).all()
    np.testing.assert_array_equal(t["NEE_f"].to_numpy()[measured], obs[measured])
    qc = t["NEE_fqc"].to_numpy(dtype=float, na_value=np.nan)
    assert (qc[measured] == 0).all()
    assert set(np.unique(qc[~measured])) <= {1.0, 2.0, 3.0}
    assert (qc[~measured] == 1).mean() > 0.5
    assert np.isfinite(t["NEE_fsd"]).all() and (t["NEE_fsd"] >= 0).all()


def test_drivers_are_filled_and_flagged_as_reddyproc(
    files: dict[str, Path], amf_full: gf.GapfillResult
) -> None:
    raw = ff.ameriflux_frame(files["ameriflux_base"])
    t = amf_full.table
    for name, col in (("TA", "TA"), ("SW_IN", "SW_IN"), ("VPD", "VPD_PI")):
        measured = raw[col].to_numpy()
        if col == "SW_IN":
            measured = np.where(measured < 0, 0.0, measured)  # clean_flux: negative Rg -> 0
        if col == "VPD_PI":
            measured = np.where(measured < 0, np.nan, measured)  # clean_flux: range filter
        ok = np.isfinite(measured)
        assert (~ok).sum() > 0, f"{col} has no gap in the cut: the test would prove nothing"
        assert np.isfinite(t[f"{name}_f"]).all(), name
        np.testing.assert_array_equal(t[f"{name}_f"].to_numpy()[ok], measured[ok])
        qc = t[f"{name}_fqc"].to_numpy(dtype=float, na_value=np.nan)
        assert (qc[ok] == 0).all() and set(np.unique(qc[~ok])) <= {1.0, 2.0, 3.0}


def test_partitioned_fluxes_are_consistent_and_cover_every_half_hour(
    amf_full: gf.GapfillResult,
) -> None:
    t = amf_full.table
    for col in ("RECO_NT", "GPP_NT", "RECO_DT", "GPP_DT"):
        assert np.isfinite(t[col]).all(), col
    np.testing.assert_allclose(t["GPP_NT"], t["RECO_NT"] - t["NEE_f"], rtol=0, atol=1e-12)
    # night-time Reco is Lloyd-Taylor of the filled air temperature with the partitioning's
    # E0 and rb: recomputed here from the partitioning of the same clean table
    assert (t["RECO_NT"] > 0).all() and (t["RECO_DT"] >= 0).all()
    night = t["NIGHT"] == 1
    assert 0.3 < night.mean() < 0.45  # May-June nights at 38 N
    # by day the alfalfa takes up carbon: daytime GPP clearly positive, NEE negative on average
    assert t.loc[~night, "GPP_DT"].mean() > 5 and t.loc[~night, "NEE_f"].mean() < -3


def test_reco_nt_is_lloyd_taylor_at_the_filled_temperature(
    files: dict[str, Path], amf_full: gf.GapfillResult
) -> None:
    from pernn.flux import clean as clean_mod
    from pernn.flux.readers import read_flux_file

    s = gf.GapfillSettings.from_params()
    spec = site("ameriflux_base")
    path = files["ameriflux_base"]
    table = read_flux_file(path, spec.site_id, spec.site_config(path), s.ingest)
    clean, _ = clean_mod.clean_table(table, s.clean, 30, "x")
    part = partition_nee(clean, spec.meta(), s.partition).table
    t = amf_full.table
    ta = t["TA_f"].to_numpy() + 273.15
    e0, rb = part[schema.E0].to_numpy(), part[schema.RB].to_numpy()
    expected = rb * np.exp(e0 * (1 / (288.15 - 227.13) - 1 / (ta - 227.13)))
    np.testing.assert_allclose(t["RECO_NT"], expected, rtol=1e-12)
    has_ta = clean[schema.TA].notna().to_numpy()
    assert (~has_ta).any()  # rows without measured Tair get a Reco too (the point)
    np.testing.assert_allclose(
        t["RECO_NT"].to_numpy()[has_ta], part[schema.RECO].to_numpy()[has_ta], rtol=1e-12
    )


def test_annual_sums_recomputed_from_the_written_csv(
    amf_full: gf.GapfillResult, tmp_path: Path
) -> None:
    written = gf.write_outputs(amf_full, tmp_path / "tw3.csv", 30)
    csv = pd.read_csv(written["csv"], na_values=[-9999])
    assert list(csv.columns[:6]) == [
        "TIMESTAMP_START", "TIMESTAMP_END", "NEE_orig", "NEE_f", "NEE_fqc", "NEE_fsd",
    ]  # fmt: skip
    row = amf_full.annual.iloc[0]
    assert row["year"] == "2016" and row["half_hours"] == len(csv)
    for col in ("NEE_f", "RECO_NT", "GPP_NT", "RECO_DT", "GPP_DT"):
        assert math.isclose(row[f"{col}_gC"], csv[col].sum() * HALF_HOUR_G, rel_tol=1e-6), col
    assert row["NEE_f_sd_gC"] > 0
    assert row["measured"] == pytest.approx(csv["NEE_orig"].notna().mean())
    md = written["summary"].read_text()
    assert f"{row['NEE_f_gC']:.0f} ± {row['NEE_f_sd_gC']:.1f}" in md
    assert "Partial years (not annual totals): 2016" in md
    for fig in ("tw3_fingerprint.png", "tw3_diurnal.png"):
        assert (tmp_path / fig).stat().st_size > 10_000 and f"]({fig})" in md


# --- every format, compressed files --------------------------------------------------------


@pytest.mark.parametrize("fmt", ["reddyproc", "generic_csv", "fluxnet2015"])
def test_every_format_of_the_same_data_gives_the_same_nee_f(
    fmt: str, files: dict[str, Path], amf: gf.GapfillResult, settings: gf.GapfillSettings
) -> None:
    spec = gf.load_site(files["generic_meta"]) if fmt == "generic_csv" else site(fmt)
    res = run(files[fmt], spec, settings)
    cols = ["TIMESTAMP_START", "NEE_orig", "NEE_f", "NEE_fqc", "RECO_NT", "TA_f", "VPD_f"]
    pd.testing.assert_frame_equal(res.table[cols], amf.table[cols])


def test_europe_fluxdata_file(files: dict[str, Path], settings: gf.GapfillSettings) -> None:
    res = run(files["europe_fluxdata"], site("europe_fluxdata"), settings)
    raw = pd.read_csv(files["europe_fluxdata"], na_values=[-9999])
    obs = raw["FC_1_1_1"].where(raw["FC_SSITC_TEST_1_1_1"] != 2).to_numpy()
    t = res.table
    assert len(t) == len(raw) == 61 * 48
    assert t["TIMESTAMP_END"].iloc[0] == 201605010030  # end stamps: start = end - 30 min
    assert np.isfinite(t["NEE_f"]).all() and np.isfinite(t["RECO_NT"]).all()
    ok = np.isfinite(obs)
    np.testing.assert_array_equal(t["NEE_f"].to_numpy()[ok], obs[ok])
    assert (t["NEE_fqc"].to_numpy()[ok] == 0).all() and (t["NEE_fqc"].to_numpy()[~ok] > 0).all()


@pytest.mark.parametrize("kind", ["gz", "zip"])
def test_compressed_files_read_as_the_plain_file(
    kind: str, files: dict[str, Path], amf: gf.GapfillResult, settings: gf.GapfillSettings
) -> None:
    res = run(files[kind], site("ameriflux_base"), settings)
    pd.testing.assert_frame_equal(res.table, amf.table)


def test_a_zip_with_two_data_files_names_its_members(
    files: dict[str, Path], settings: gf.GapfillSettings
) -> None:
    with pytest.raises(DataError, match="2 members that could be the ameriflux_base") as e:
        run(files["zip2"], site("ameriflux_base"), settings)
    assert "AMF_US-Tw3_BASE_HH_4-1.csv" in str(e.value) and "README_AmeriFlux_BASE.txt" in str(
        e.value
    )


def test_a_truncated_gzip_file_is_an_error(files: dict[str, Path], tmp_path: Path) -> None:
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(files["gz"].read_bytes()[:5000])
    with pytest.raises(DataError, match="truncated gzip file"):
        run(cut, site("ameriflux_base"), gf.GapfillSettings())


# --- bad input, through the command line -----------------------------------------------------


def cli(*args: str) -> tuple[int, str]:
    """``pernn gapfill ARGS``: exit code and stderr. The log handler the command installs
    writes to the runner's stream, which closes afterwards: it is taken off again."""
    root = logging.getLogger()
    handlers = list(root.handlers)
    try:
        result = CliRunner().invoke(app, ["gapfill", *args])
    finally:
        root.handlers = handlers
    return result.exit_code, result.stderr


def tw3_flags(out: Path) -> list[str]:
    return [
        "--site-id", "US-Tw3", "--lat", "38.1159", "--lon", "-121.6467", "--utc-offset", "-8",
        "--out", str(out), "--no-model", "--no-daytime", "--no-day-model",
    ]  # fmt: skip


def edited(src: Path, dst: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    lines = src.read_text().splitlines(keepends=True)
    dst.write_text("".join(edit(lines)))
    return dst


def drop_column(lines: list[str], name: str) -> list[str]:
    head = next(i for i, ln in enumerate(lines) if ln.startswith("TIMESTAMP"))
    pos = lines[head].rstrip("\r\n").split(",").index(name)
    out = lines[:head]
    for ln in lines[head:]:
        end = ln[len(ln.rstrip("\r\n")) :]
        cells = ln.rstrip("\r\n").split(",")
        out.append(",".join(cells[:pos] + cells[pos + 1 :]) + end)
    return out


def text_in_column(lines: list[str], name: str) -> list[str]:
    head = next(i for i, ln in enumerate(lines) if ln.startswith("TIMESTAMP"))
    pos = lines[head].rstrip("\r\n").split(",").index(name)
    out = list(lines)
    for i in (head + 11, head + 12):
        cells = out[i].rstrip("\r\n").split(",")
        cells[pos] = "warm"
        out[i] = ",".join(cells) + out[i][len(out[i].rstrip("\r\n")) :]
    return out


BAD_INPUTS = {
    "unknown format": (
        lambda f, d: (f["ameriflux_base"], ["-f", "ameriflux"]),
        "unknown format 'ameriflux'; expected one of ameriflux_base, europe_fluxdata, "
        "fluxnet2015, reddyproc, generic_csv",
    ),
    "missing required column": (
        lambda f, d: (
            edited(f["ameriflux_base"], d / "novpd.csv", lambda ls: drop_column(ls, "VPD_PI")),
            ["-f", "ameriflux_base"],
        ),
        "novpd.csv: column VPD_PI or VPD or VPD_PI_1_1_1: missing required column VPD_PI or "
        "VPD or VPD_PI_1_1_1 (for vpd_hpa)",
    ),
    "a column of text": (
        lambda f, d: (
            edited(f["ameriflux_base"], d / "text.csv", lambda ls: text_in_column(ls, "TA")),
            ["-f", "ameriflux_base"],
        ),
        "text.csv: column TA: cells that are not numbers (2 rows, e.g. "
        "2016-05-01 05:00: 'warm', 2016-05-01 05:30: 'warm')",
    ),
    "truncated file": (
        lambda f, d: (
            edited(f["ameriflux_base"], d / "cut.csv", lambda ls: [*ls[:900], ls[900][:40]]),
            ["-f", "ameriflux_base"],
        ),
        "cut.csv: line 901 has 4 fields, the header has 50: a truncated file? (it is the last "
        "line, with no line end)",
    ),
    "lat/lon missing": (
        lambda f, d: (f["ameriflux_base"], ["-f", "ameriflux_base", "--lat", "nan"]),
        "site latitude is nan; expected -90 .. 90",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_one_line_exit_1_and_no_output(
    case: str, files: dict[str, Path], tmp_path: Path
) -> None:
    make, message = BAD_INPUTS[case]
    path, extra = make(files, tmp_path)
    out = tmp_path / "out.csv"
    code, err = cli(str(path), *tw3_flags(out), *extra)
    assert code == 1, err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert message in lines[0], lines[0]
    assert not list(tmp_path.glob("out*")), "a failed run wrote output"


def test_missing_site_metadata_names_the_flags(files: dict[str, Path], tmp_path: Path) -> None:
    code, err = cli(str(files["ameriflux_base"]), "-f", "ameriflux_base", "--site-id", "X")
    assert code == 1
    assert (
        "error: site metadata missing: latitude (--lat or latitude: in --meta), longitude "
        "(--lon or longitude: in --meta), utc_offset_hours (--utc-offset or utc_offset_hours: "
        "in --meta)" in err
    )


def test_the_format_is_read_from_the_header_when_not_given(files: dict[str, Path]) -> None:
    for fmt in ("ameriflux_base", "reddyproc", "fluxnet2015", "europe_fluxdata"):
        assert gf.sniff_file_format(files[fmt]) == fmt, fmt
    assert gf.sniff_file_format(files["gz"]) == "ameriflux_base"  # compressed too
    assert gf.sniff_file_format(files["generic_csv"]) is None  # a mapped CSV needs its map
    spec = gf.load_site(None, files["europe_fluxdata"], **ff.FR_HES)
    assert spec.format == "europe_fluxdata"
    with pytest.raises(ConfigError, match=r"format \(--format or format: in --meta\)"):
        gf.load_site(None, files["generic_csv"], **TW3_META)


def test_a_failed_run_leaves_the_previous_output_alone(
    files: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "US-Tw3_gapfilled.csv"
    out.write_text("previous\n")
    cut = edited(files["ameriflux_base"], tmp_path / "cut.csv", lambda ls: [*ls[:900], "2016"])
    code, _ = cli(str(cut), *tw3_flags(out), "-f", "ameriflux_base")
    assert code == 1 and out.read_text() == "previous\n"
    assert {p.name for p in tmp_path.iterdir()} == {"US-Tw3_gapfilled.csv", "cut.csv"}


def test_the_command_writes_csv_summary_and_figures(
    files: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "res" / "tw3.csv"
    code, err = cli(str(files["zip"]), *tw3_flags(out), "-f", "ameriflux_base")
    assert code == 0, err
    names = {p.name for p in out.parent.iterdir()}
    assert names == {"tw3.csv", "tw3.md", "tw3_fingerprint.png", "tw3_diurnal.png"}
    csv = pd.read_csv(out, na_values=[-9999])
    assert csv["NEE_f"].notna().all() and "RECO_DT" not in csv.columns  # --no-daytime


# --- the site file ---------------------------------------------------------------------------


def test_site_yaml_and_flags(tmp_path: Path) -> None:
    meta = tmp_path / "site.yaml"
    meta.write_text("site_id: X-Abc\nformat: reddyproc\nlatitude: 50\nlongitude: 10\n")
    spec = gf.load_site(meta, utc_offset_hours=1, latitude=51.5)
    assert (spec.site_id, spec.format, spec.latitude, spec.utc_offset_hours) == (
        "X-Abc", "reddyproc", 51.5, 1.0,
    )  # fmt: skip
    meta.write_text("site_id: X\nformat: reddyproc\nlatitude: 50\nlongitude: 10\nlat: 3\n")
    with pytest.raises(ConfigError, match="lat"):
        gf.load_site(meta, utc_offset_hours=1)


# --- a full-day network's NEE ---------------------------------------------------------------

# plausible input scales (the saved statistics normalise the inputs as training would)
DAY_STATS = {
    schema.SW_IN: (200.0, 300.0), schema.TA: (15.0, 8.0), schema.VPD: (10.0, 8.0),
    "potential_radiation_w_m2": (300.0, 400.0), schema.HOUR_SIN: (0.0, 0.7),
    schema.HOUR_COS: (0.0, 0.7), schema.DOY_SIN: (0.0, 0.7), schema.DOY_COS: (0.0, 0.7),
    "alpha_local": (0.05, 0.03), "beta0_local": (20.0, 10.0), "k_local": (0.05, 0.05),
    "rb_local": (3.0, 2.0), "e0_local": (150.0, 50.0), "nee_lasslop": (-3.0, 8.0),
    "window_distance_days": (1.0, 1.0),
}  # fmt: skip


SITE_PRIOR_VALUES = {"alpha": 0.05, "beta0": 20.0, "k": 0.05, "rb": 3.0, "e0": 150.0}


def tiny_day_model(root: Path, name: str, seeds: int = 2, nudge: float = 0.0) -> Path:
    """Real networks of the ``nee_fullday.nets.<name>`` entry (untrained: random trunks),
    saved as stage fullday_nee saves them. A relative head starts as its priors (the
    physics outside the gap); ``nudge`` moves seed 1's parameters off them, so seeds differ."""
    from pernn.config import from_dict, get_section
    from pernn.nee import fullday_gap as fg
    from pernn.nee import fullday_model as fm
    from pernn.nee.fullday import FullDayConfig

    params = load_params()
    full = from_dict(FullDayConfig, dict(get_section(params, "nee_fullday")), where="x")
    entry = full.nets[name]
    inputs = fg.GAP_INPUTS if entry.inputs == "gap" else fm.INPUTS
    problem = ProblemSpec(
        inputs={
            "x": Stats(
                tuple(DAY_STATS[k][0] for k in inputs), tuple(DAY_STATS[k][1] for k in inputs)
            )
        },
        variables={k: Stats((1.0,), (1.0,)) for k in ("nee", *fm.LABELS)},
        output="nee",
        context=fg.CONTEXT if entry.inputs == "gap" else fm.STATIC_CONTEXT,
    )
    # a static network's site priors, saved in its meta as the stage saves them
    static = entry.inputs != "gap"
    priors = {fm.SITE_PRIORS[k]: v for k, v in SITE_PRIOR_VALUES.items()} if static else {}
    folder = root / name
    for seed in range(seeds):
        torch.manual_seed(seed)
        net = build_model(entry.net, problem, params["physics"])
        if seed == 1 and nudge:
            last = [m for m in net.heads["light"].block.modules() if isinstance(m, nn.Linear)]
            with torch.no_grad():
                last[-1].bias.fill_(nudge)
        net.eval()
        save_model(
            net, folder / f"seed_{seed}" / "model.pt", entry.net, problem, params["physics"],
            meta={"name": name, "seed": seed, "study": "fullday", "priors": priors},
        )  # fmt: skip
    return folder


def test_a_gap_conditioned_network_fills_every_gap_from_the_files_own_partitioning(
    files: dict[str, Path], amf_full: gf.GapfillResult, tmp_path: Path
) -> None:
    from pernn.nee import gapfill_day as gfd

    model = gfd.load_day_model(tiny_day_model(tmp_path, "penn_gap", nudge=0.1))
    assert model.inputs == "gap" and len(model.seeds) == 2 and model.has_components
    res = run(
        files["ameriflux_base"], site("ameriflux_base"), gf.GapfillSettings.from_params(),
        day_model=model,
    )  # fmt: skip
    t = res.table
    new = ["NEE_PERNN", "NEE_PERNN_f", "RECO_PERNN_DT", "GPP_PERNN_DT"]
    pd.testing.assert_frame_equal(t.drop(columns=new), amf_full.table)  # nothing else changes
    obs = t["NEE_orig"].to_numpy()
    net = t["NEE_PERNN"].to_numpy()
    measured, has = np.isfinite(obs), np.isfinite(net)
    # the file's partitioning has windows all over the two months: the network gives a value
    # wherever the drivers are filled, and NEE_PERNN_f keeps every measurement
    assert has.mean() > 0.99 and np.isfinite(t["NEE_PERNN_f"]).all()
    np.testing.assert_array_equal(t["NEE_PERNN_f"].to_numpy()[measured], obs[measured])
    gap = ~measured & has
    np.testing.assert_array_equal(t["NEE_PERNN_f"].to_numpy()[gap], net[gap])
    fallback = ~measured & ~has
    np.testing.assert_array_equal(
        t["NEE_PERNN_f"].to_numpy()[fallback], t["NEE_f"].to_numpy()[fallback]
    )
    # PENN: NEE is the light-response block's two terms, no residual
    np.testing.assert_allclose(net, t["RECO_PERNN_DT"] - t["GPP_PERNN_DT"], atol=1e-4)
    assert (t["RECO_PERNN_DT"].to_numpy()[has] > 0).all()
    # seed 0 is the physics outside the gap (relative factors start at 1): close to the
    # partitioning's own NEE, which blends the neighbouring windows' predictions where the
    # network blends their parameters
    seed0 = gfd.load_day_model(tmp_path / "penn_gap" / "seed_0")
    alone = gfd.day_model_fill(
        seed0, *_clean_and_drivers(files, t), _dt_context(files, t), True
    ).nee_mean
    dt = (t["RECO_DT"] - t["GPP_DT"]).to_numpy()
    ok = np.isfinite(alone)
    assert np.corrcoef(alone[ok], dt[ok])[0, 1] > 0.98
    assert np.median(np.abs(alone[ok] - dt[ok])) < 0.1 * np.median(np.abs(dt[ok]))
    # annual sums: recomputed from the written CSV; the seeds' spread is the uncertainty
    written = gf.write_outputs(res, tmp_path / "tw3.csv", 30)
    csv = pd.read_csv(written["csv"], na_values=[-9999])
    row = res.annual.iloc[0]
    for col in ("NEE_PERNN_f", "RECO_PERNN_DT", "GPP_PERNN_DT"):
        assert math.isclose(row[f"{col}_gC"], csv[col].sum() * HALF_HOUR_G, rel_tol=1e-6), col
    assert row["NEE_PERNN_f_sd_gC"] > 0
    md = written["summary"].read_text()
    assert "## Full-day network" in md and "penn_gap" in md
    assert f"{row['NEE_PERNN_f_gC']:.0f} ± {row['NEE_PERNN_f_sd_gC']:.1f}" in md


def _clean_and_drivers(files: dict[str, Path], t: pd.DataFrame) -> tuple[pd.DataFrame, ...]:
    """The cut's clean table and its drivers as gapfill filled them (its output columns)."""
    from pernn.flux import clean as clean_mod
    from pernn.flux.readers import read_flux_file

    s = gf.GapfillSettings.from_params()
    spec = site("ameriflux_base")
    path = files["ameriflux_base"]
    table = read_flux_file(path, spec.site_id, spec.site_config(path), s.ingest)
    clean, _ = clean_mod.clean_table(table, s.clean, 30, "x")
    drivers = clean.copy()
    for name, col in gf.DRIVERS.items():
        drivers[col] = t[f"{name}_f"].to_numpy()
    return clean, drivers, (t["RECO_DT"] - t["GPP_DT"]).to_numpy()


def _dt_context(
    files: dict[str, Path], t: pd.DataFrame
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The cut's daytime windows at each half hour, partitioned as gapfill partitions it."""
    from pernn.flux import daytime
    from pernn.nee.fullday_model import interpolated_window

    _, drivers, _ = _clean_and_drivers(files, t)
    drivers[daytime.NEE_SD] = t["NEE_fsd"].to_numpy()
    spec = site("ameriflux_base")
    res = daytime.partition_daytime(
        drivers, spec.meta(), gf.GapfillSettings.from_params().daytime_cfg, "x"
    )
    return interpolated_window(res.table, res.windows)


def test_a_static_full_day_network_needs_no_daytime_partitioning(
    files: dict[str, Path], amf: gf.GapfillResult, settings: gf.GapfillSettings, tmp_path: Path
) -> None:
    from pernn.nee import gapfill_day as gfd

    model = gfd.load_day_model(tiny_day_model(tmp_path, "pernn_day", seeds=1))
    res = run(files["ameriflux_base"], site("ameriflux_base"), settings, day_model=model)
    t = res.table
    assert np.isfinite(t["NEE_PERNN"]).all() and np.isfinite(t["NEE_PERNN_f"]).all()
    assert "NEE_PERNN_f_sd_gC" in res.annual and np.isnan(res.annual["NEE_PERNN_f_sd_gC"]).all()
    pd.testing.assert_frame_equal(
        t.drop(columns=["NEE_PERNN", "NEE_PERNN_f", "RECO_PERNN_DT", "GPP_PERNN_DT"]), amf.table
    )


def test_a_full_day_network_that_cannot_run_is_a_clear_error(
    files: dict[str, Path], settings: gf.GapfillSettings, tmp_path: Path
) -> None:
    from pernn.nee import gapfill_day as gfd

    gap = gfd.load_day_model(tiny_day_model(tmp_path, "penn_gap", seeds=1))
    spec = site("ameriflux_base")
    with pytest.raises(ConfigError, match="--daytime"):  # settings: --no-daytime
        run(files["ameriflux_base"], spec, settings, day_model=gap)
    res = run(files["ameriflux_base"], spec, settings, day_model=gap, day_model_required=False)
    assert "NEE_PERNN" not in res.table and "daytime" in res.info["day_model_skipped"]
    (tmp_path / "mystery").mkdir()
    with pytest.raises(ConfigError, match="not a full-day network or tree"):
        gfd.load_day_model(tmp_path / "mystery")
    (tmp_path / "fcnn_gap").mkdir()
    with pytest.raises(DataError, match="no trained seed"):
        gfd.load_day_model(tmp_path / "fcnn_gap")
    bad = tmp_path / "penn_day" / "seed_0"
    bad.mkdir(parents=True)
    (bad / "model.pt").write_text("not a model")
    with pytest.raises(DataError, match="not a loadable model"):
        gfd.load_day_model(tmp_path / "penn_day")
    # a static network that reads the site priors, saved without them
    folder = tiny_day_model(tmp_path / "nopriors", "pernn_day", seeds=1)
    f = folder / "seed_0" / "model.pt"
    payload = torch.load(f, weights_only=True)
    del payload["meta"]["priors"]
    torch.save(payload, f)
    with pytest.raises(DataError, match="site priors"):
        gfd.load_day_model(folder)


def test_the_command_adds_the_full_day_networks_columns(
    files: dict[str, Path], tmp_path: Path
) -> None:
    folder = tiny_day_model(tmp_path, "pernn_day", seeds=1)
    out = tmp_path / "res" / "tw3.csv"
    flags = [f for f in tw3_flags(out) if f != "--no-day-model"]
    code, err = cli(str(files["ameriflux_base"]), *flags, "--day-model", str(folder))
    assert code == 0, err
    csv = pd.read_csv(out, na_values=[-9999])
    assert csv["NEE_PERNN_f"].notna().all()
    assert "NEE_PERNN: `" in out.with_suffix(".md").read_text()


# --- the network's Reco ----------------------------------------------------------------------


def tiny_model(root: Path, frame: pd.DataFrame, seeds: int = 2) -> Path:
    """A real PERNN of the ``pernn_met`` entry (untrained: random weights), saved as training
    saves it, with input statistics from the data."""
    params = load_params()
    entry = load_models(params)["pernn_met"]
    assert isinstance(entry, NeuralEntry)
    feats = load("nee_data", NeeDataConfig, params).resolve("met")
    x = add_time_features(frame, 48.0)[list(feats)].to_numpy(np.float64)
    problem = ProblemSpec(
        inputs={
            "x": Stats(
                tuple(float(v) for v in np.nanmean(x, 0)),
                tuple(float(v) + 1e-3 for v in np.nanstd(x, 0)),
            ),
            "nee_t": Stats((4.0,), (3.0,)),
        },
        variables={
            k: Stats((1.0,), (1.0,)) for k in ("nee_next", "dnee_dt", "dta_dt", "e0", "rb")
        },
        output="nee_next",
        integrator=IntegratorSpec(state="nee_t", dt=0.5),
        context=("ta_k", "nee_t"),
    )
    model_dir = root / "pernn_met"
    for seed in range(seeds):
        torch.manual_seed(seed)
        net = build_model(entry.net, problem, params["physics"])
        save_model(
            net, model_dir / f"seed_{seed}" / "model.pt", entry.net, problem, params["physics"]
        )
    return model_dir


def test_network_reco_is_the_models_own_fixed_point_at_night(
    files: dict[str, Path], settings: gf.GapfillSettings, tmp_path: Path
) -> None:
    spec = site("europe_fluxdata")
    path = files["europe_fluxdata"]
    plain = run(path, spec, settings)
    from pernn.flux import clean as clean_mod
    from pernn.flux.readers import read_flux_file

    table = read_flux_file(path, spec.site_id, spec.site_config(path), settings.ingest)
    clean, _ = clean_mod.clean_table(table, settings.clean, 30, "x")
    model_dir = tiny_model(tmp_path, clean)
    model = gf.load_reco_model(model_dir)
    assert model.features[0] == schema.TA and len(model.predictors) == 2
    res = run(path, spec, settings, model=model)
    t = res.table
    # everything else unchanged by the extra column
    pd.testing.assert_frame_equal(t.drop(columns="RECO_PERNN"), plain.table)
    # independently: each seed's own Reco(T; E0, rb) iterated 5 times from the training mean
    drivers = clean.copy()
    for name, col in gf.DRIVERS.items():
        drivers[col] = t[f"{name}_f"].to_numpy()
    x = add_time_features(drivers, spec.latitude)[list(model.features)].to_numpy(np.float64)
    night = (t["NIGHT"] == 1).to_numpy() & np.isfinite(x).all(axis=1)
    ta_k = t["TA_f"].to_numpy()[night] + 273.15
    each = []
    for f in sorted(model_dir.glob("seed_*/model.pt")):
        pred = NeuralPredictor("pernn_met", load_model(f)[0])
        guess = np.full(night.sum(), 4.0)
        for _ in range(5):
            guess = pred.reco(x[night], guess, ta_k)
        each.append(guess)
    np.testing.assert_allclose(t["RECO_PERNN"].to_numpy()[night], np.mean(each, 0), rtol=1e-6)
    assert np.isnan(t["RECO_PERNN"].to_numpy()[~night]).all()  # by day: none
    assert "RECO_PERNN" in gf.night_check(t).columns


def test_a_model_whose_drivers_the_file_lacks_is_a_clear_error(
    files: dict[str, Path], settings: gf.GapfillSettings, tmp_path: Path
) -> None:
    spec = site("europe_fluxdata")
    path = files["europe_fluxdata"]
    from pernn.flux import clean as clean_mod
    from pernn.flux.readers import read_flux_file

    clean, _ = clean_mod.clean_table(
        read_flux_file(path, spec.site_id, spec.site_config(path), settings.ingest),
        settings.clean,
        30,
        "x",
    )
    model = gf.load_reco_model(tiny_model(tmp_path, clean, seeds=1))
    with pytest.raises(DataError) as e:  # the REddyProc file has no pressure, no 2nd soil probe
        run(files["reddyproc"], site("reddyproc"), settings, model=model)
    msg = str(e.value)
    assert (
        "needs drivers the file does not have: pa_kpa (no default column), ts1_degc (Tsoil)" in msg
    )
    assert "ts2_degc (no default column)" in msg and "--no-model" in msg
    # the default model (not asked for): a warning and no column, the run goes on
    res = run(files["reddyproc"], site("reddyproc"), settings, model=model, model_required=False)
    assert "RECO_PERNN" not in res.table.columns and "pa_kpa" in res.info["model_skipped"]


def test_a_model_without_respiration_heads_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no trained model here"):
        gf.load_reco_model(tmp_path / "nothing")
    (tmp_path / "rf" / "seed_0").mkdir(parents=True)
    (tmp_path / "rf" / "seed_0" / "model.pt").write_bytes(b"x")
    with pytest.raises(ConfigError, match="'rf' is not a network entry"):
        gf.load_reco_model(tmp_path / "rf")


# --- the pieces ------------------------------------------------------------------------------


def test_quality_flags_follow_reddyproc_windows() -> None:
    how = np.array(
        ["observed", "lut3±7d", "lut3±14d", "lut3±28d", "lut3±35d", "lut1±7d", "lut1±14d",
         "lut1±21d", "mdc±0d", "mdc±1d", "mdc±2d", "mdc±7d", "none"],
        dtype=object,
    )  # fmt: skip
    assert gf.quality_flags(how).tolist() == [0, 1, 2, 2, 3, 1, 2, 3, 1, 2, 2, 3, pd.NA]


def r_acf(x: np.ndarray, max_lag: int) -> np.ndarray:
    """R's acf(na.action = na.pass), written out loop by loop."""
    z = x - np.nanmean(x)
    out = []
    for k in range(max_lag + 1):
        a, b = z[: len(z) - k], z[k:]
        ok = np.isfinite(a) & np.isfinite(b)
        out.append((a[ok] * b[ok]).sum() / (ok.sum() + k))
    return np.array(out) / out[0]


def test_acf_with_gaps_is_rs() -> None:
    rng = np.random.default_rng(3)
    x = np.convolve(rng.normal(size=600), np.ones(4), mode="same")
    x[rng.random(600) < 0.3] = np.nan
    np.testing.assert_allclose(gf.acf_na(x, 40), r_acf(x, 40), rtol=1e-10, atol=1e-12)


def test_effective_observations_of_an_ar1_series() -> None:
    """AR(1) with coefficient phi: n_eff ~ n (1 - phi) / (1 + phi) (Bayley & Hammersley)."""
    rng = np.random.default_rng(7)
    n, phi = 40_000, 0.6
    e = rng.normal(size=n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    expected = n * (1 - phi) / (1 + phi)
    assert gf.effective_obs(x) == pytest.approx(expected, rel=0.08)
    # half the values missing at random: a pair at lag k survives with probability 1/4, so
    # n_eff = (n / 2) / (1 + sum_k phi^k) = (n / 2) (1 - phi)
    x[rng.random(n) < 0.5] = np.nan
    assert gf.effective_obs(x) == pytest.approx(n / 2 * (1 - phi), rel=0.08)
    white = rng.normal(size=5000)
    assert gf.effective_obs(white) == pytest.approx(5000, rel=0.05)


def test_random_sum_sd_for_independent_residuals() -> None:
    """With white-noise residuals n_eff ~ n, so the sd of the sum is about
    sqrt(mean(fsd^2) / (n - 1)) * N * 1800 s * 12.011e-6."""
    rng = np.random.default_rng(1)
    n = 4000
    fall = rng.normal(size=n)
    nee = fall + rng.normal(size=n)
    nee[::3] = np.nan  # a third gap-filled: they add no information
    fsd = np.full(n, 2.0)
    sd, n_eff = gf.random_sum_sd(nee, fall, fsd, 1800.0)
    measured = np.isfinite(nee).sum()
    assert n_eff == pytest.approx(measured, rel=0.1)
    assert sd == pytest.approx(2.0 / math.sqrt(n_eff - 1) * n * 1800 * C_G_PER_UMOL, rel=1e-12)


def test_progress_logs_one_line_per_step(
    files: dict[str, Path], settings: gf.GapfillSettings, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level("INFO", logger="pernn.nee.gapfill")
    gf.run_gapfill(files["reddyproc"], site("reddyproc"), settings, progress_mode="log")
    steps = [r.getMessage() for r in caplog.records if r.getMessage().startswith("gapfill: ")]
    assert len(steps) == 9 and steps[0].startswith("gapfill: 1/9 read (")
    assert steps[4].startswith("gapfill: 5/9 MDS of Tair, VPD, Rg and NEE (1 year(s))")
    assert steps[7].startswith("gapfill: 8/9 full-day model (none)")

"""The SCR-style CSV reader on bad files: each is refused with one line naming the file (and the
line where there is one), never a traceback from the decoder or an all-NaN row; and the
tolerated variants (CRLF, trailing commas, blank lines, any column set) read right."""

from __future__ import annotations

import numpy as np
import pytest

from pernn.config import PROJECT_ROOT
from pernn.errors import DataError
from pernn.stage import stage
from pernn.torcs import scr

REAL = PROJECT_ROOT / "tests" / "fixtures" / "torcs" / "D1" / "g-track-1" / "episode-000.csv"


def real_lines() -> list[str]:
    return REAL.read_text().splitlines()  # the authors' header + 120 real ticks


def test_random_bytes_are_one_clear_error_line(tmp_path, capsys):
    path = tmp_path / "episode-000.csv"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(DataError, match=r"episode-000.csv: not a text file \(") as exc:
        scr.read_csv(path)
    assert "\n" not in str(exc.value)

    @stage
    def main() -> None:
        scr.read_csv(path)

    with pytest.raises(SystemExit) as stop:
        main()
    assert stop.value.code == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: not a text file") and err.count("\n") == 1


def test_latin1_text_is_not_utf8(tmp_path):
    path = tmp_path / "x.csv"
    path.write_bytes(scr.HEADER.encode() + b"\n1,2\xe9\n")
    with pytest.raises(DataError, match=r"byte 0xe9 at offset \d+ is not UTF-8"):
        scr.read_raw(path)


def test_empty_and_blank_files_are_reported_as_empty(tmp_path):
    (tmp_path / "empty.csv").write_bytes(b"")
    with pytest.raises(DataError, match=r"empty.csv: empty file \(0 bytes\)"):
        scr.read_csv(tmp_path / "empty.csv")
    (tmp_path / "blank.csv").write_text("\n  \n\n")
    with pytest.raises(DataError, match=r"blank.csv: empty file \(blank lines only\)"):
        scr.read_csv(tmp_path / "blank.csv")


def test_a_header_only_file_has_no_data_rows(tmp_path):
    path = tmp_path / "head.csv"
    path.write_text(scr.HEADER + "\n")
    with pytest.raises(DataError, match=r"head.csv: no data rows \(only a header\)"):
        scr.read_csv(path)


def test_a_last_row_cut_mid_line_names_the_file_and_line(tmp_path):
    lines = real_lines()
    path = tmp_path / "killed.csv"
    cut = lines[60][: len(lines[60]) // 2]  # the simulator died while writing row 60
    path.write_text("\n".join([*lines[:60], cut]))  # no line end after the cut
    n = len(cut.split(","))
    with pytest.raises(DataError) as exc:
        scr.read_csv(path)
    assert str(exc.value).startswith(
        f"{path}: line 61 is cut short: {n} of 79 fields and no line end "
        "(the log of a killed simulator?); expected complete rows"
    )


def test_a_short_row_inside_the_file_is_ragged(tmp_path):
    lines = real_lines()
    lines[10] = ",".join(lines[10].split(",")[:40])
    lines[20] = lines[20] + ",1"
    path = tmp_path / "ragged.csv"
    path.write_text("\n".join(lines) + "\n")
    msg = (
        r"ragged.csv: line 11 has 40 fields, the first data row \(line 2\) has 79: a truncated "
        r"or ragged file\? \(2 rows, e.g. line 11: 40 fields, line 21: 80 fields\)"
    )
    with pytest.raises(DataError, match=msg):
        scr.read_csv(path)


def test_cells_that_are_not_numbers_name_column_and_line(tmp_path):
    lines = real_lines()
    fields = lines[5].split(",")
    fields[78] = "left"
    lines[5] = ",".join(fields)
    path = tmp_path / "text.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        DataError,
        match=r"text.csv: column 'Steering': cells that are not numbers \(1 row, e.g. line 6: "
        r"'left'\)",
    ):
        scr.read_csv(path)


def test_crlf_trailing_commas_and_blank_lines_read_as_the_original(tmp_path):
    lines = real_lines()
    want = scr.read_csv(REAL).to_numpy()
    path = tmp_path / "windows.csv"
    body = [line + "," for line in lines[1:]]
    body.insert(30, "")
    path.write_bytes(("\r\n".join([lines[0] + ",", *body]) + "\r\n").encode())
    raw = scr.read_raw(path)
    assert raw.header == scr.COLUMNS and raw.n_fields == 79
    np.testing.assert_array_equal(raw.values.to_numpy(), want)
    assert len(raw.values) == 120


def test_any_column_set_reads_by_position_with_its_header(tmp_path):
    path = tmp_path / "course.csv"
    path.write_text("steering,speed,pos\n0.1,120.5,-0.25\n-0.2,121,0.5\n")
    raw = scr.read_raw(path)
    assert raw.header == ["steering", "speed", "pos"] and raw.n_fields == 3
    np.testing.assert_array_equal(raw.values.to_numpy(), [[0.1, 120.5, -0.25], [-0.2, 121, 0.5]])
    assert list(scr.read_raw(path, usecols=[0, 2]).values.columns) == [0, 2]
    with pytest.raises(DataError, match="course.csv: rows have 3 fields; expected 79"):
        scr.read_csv(path)

"""The shared report writers: figures as 110-dpi PNGs (closed after saving), and the Markdown
with its figure links relative to the report's folder."""

from __future__ import annotations

import struct

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from pernn.report import save_figure, write_markdown


def test_save_figure_writes_a_110_dpi_png_and_closes_the_figure(tmp_path):
    fig, ax = plt.subplots(figsize=(2, 1))
    ax.plot([0, 1], [1, 0])
    path = save_figure(fig, tmp_path / "figs" / "line.png")
    assert path == tmp_path / "figs" / "line.png"
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", data[16:24]) == (220, 110)  # 2 x 1 inch at 110 dpi
    assert not plt.fignum_exists(fig.number)
    assert [p.name for p in path.parent.iterdir()] == ["line.png"]  # no temporary file left


def test_write_markdown_ends_with_the_figures_relative_to_the_report(tmp_path):
    out = tmp_path / "reports" / "case.md"
    figs = {"a": tmp_path / "reports" / "case" / "a.png", "b": tmp_path / "reports" / "b.png"}
    text = write_markdown(["# Title\n", "Some text.\n"], figs, out)
    assert text == ("# Title\n\nSome text.\n\n\n## Figures\n\n![a](case/a.png)\n\n![b](b.png)\n")
    assert out.read_text() == text
    assert write_markdown(["# T\n"], {}, out) == "# T\n\n\n## Figures\n"

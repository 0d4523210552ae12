"""The shared report table: best value in bold, never on a tie or for reference rows."""

from pernn.report import Column, Table


def _rows(**values: float):
    return [(name, {"mae": {"mean": v, "sd": 0.0}}) for name, v in values.items()]


def test_the_single_best_row_is_bold_and_references_are_never_ranked():
    table = Table([Column("mae", "MAE")], _rows(a=0.5, b=0.3, ref=0.1), not_ranked={"ref"})
    md = table.markdown()
    bold = [line for line in md.splitlines() if "**" in line]
    assert len(bold) == 1 and bold[0].startswith("| b |")


def test_a_tie_for_best_is_not_bold():
    md = Table([Column("laps", "Laps", lower_is_better=False)], _rows(a=0, b=0, c=0)).markdown()
    assert "**" not in md
    md = Table([Column("laps", "Laps", lower_is_better=False)], _rows(a=1, b=1, c=0)).markdown()
    assert "**" not in md


def test_an_unranked_column_has_no_best():
    md = Table([Column("jerk", "Jerk", ranked=False)], _rows(a=-0.1, b=0.2)).markdown()
    assert "**" not in md

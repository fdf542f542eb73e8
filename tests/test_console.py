"""Result tables printed into a log file or a pipe keep every number whole."""

from __future__ import annotations

from rich.table import Table

from untwine.console import LOG_WIDTH, table_console


def test_a_table_printed_into_a_pipe_is_not_cut(capsys) -> None:  # noqa: ANN001
    console = table_console()  # pytest's captured stdout is not a terminal
    assert not console.is_terminal and console.width == LOG_WIDTH
    table = Table(title="emptying: table 5.1")
    heads = ["policy", "harness", "objects", "success %", "successes", "lift", "circle"]
    for head in [*heads, "swing", "regrasp", "completion", "dragged out", "MPPH"]:
        table.add_column(head, justify="right")
    table.add_row("ours_g", "harness_120", "8", "75.0 (80.0)", "6/8 (16/20)", *["12"] * 7)
    console.print(table)
    out = capsys.readouterr().out
    assert "harness_120" in out and "6/8 (16/20)" in out and "75.0 (80.0)" in out
    assert "…" not in out

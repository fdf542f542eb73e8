"""Progress display for long work (benchmarks, collection, training), one look for all.

Like :mod:`untwine.errors` and :mod:`untwine.files` this module sits at the
bottom of the package: it imports nothing else of untwine.
"""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def progress_bar(
    *extra: str | ProgressColumn,
    console: Console | None = None,
    remaining: bool = False,
    disable: bool = False,
) -> Progress:
    """A progress bar: description, bar, done/total, elapsed (or remaining) time, ``extra``.

    ``extra`` columns may name task fields, e.g. ``"{task.fields[samples]} samples"``.
    """
    clock: Any = TimeRemainingColumn() if remaining else TimeElapsedColumn()
    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        clock,
        *extra,
        console=console,
        disable=disable,
    )


LOG_WIDTH = 200
"""Characters a result table may take where the output is not a terminal (a log file, a
pipe): Rich's default there is 80, which wraps a wide table until its numbers are cut."""


def table_console() -> Console:
    """A console for result tables on stdout: the terminal's own width on a terminal,
    :data:`LOG_WIDTH` in a log file or a pipe."""
    console = Console()
    return console if console.is_terminal else Console(width=LOG_WIDTH)

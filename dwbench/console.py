"""The one console for what dwbench draws beside its results (progress bars), and the one progress-bar factory.

Results (summary lines, tables, JSON) go to stdout through ``click.echo``; bars go to stderr, so that
``dwbench run ... > result.txt`` or a pipe into ``jq`` reads only the results. Every long command takes
``--quiet``, which is ``progress_bar(enabled=False)``: the same object, drawing nothing.
"""

from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def console():
    """The stderr :class:`rich.console.Console` every bar draws on."""
    from rich.console import Console

    return Console(stderr=True, highlight=False)


@lru_cache(maxsize=1)
def results_console():
    """The stdout :class:`rich.console.Console` for results drawn with rich (store summaries, timelines)."""
    from rich.console import Console

    return Console(highlight=False)


def progress_bar(enabled: bool = True, unit: str = "", *, extra=(), transient: bool = False):
    """A :class:`rich.progress.Progress` with dwbench's columns: description, bar, ``done/total unit``,
    ``extra`` columns (e.g. a loss or a rate), elapsed time and ETA; drawing nothing when not ``enabled``.

    Use it as a context manager (``with progress_bar(...) as bar: task = bar.add_task(name, total=n)``).
    ``transient``: remove the bar when done (for commands that print a summary line after it).
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}[/]"), BarColumn(bar_width=24),
                    TextColumn("{task.completed}/{task.total}" + (f" {unit}" if unit else "")), *extra,
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console(),
                    disable=not enabled, transient=transient)

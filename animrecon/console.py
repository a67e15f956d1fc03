"""The shared rich consoles: results to stdout, progress and notes to stderr."""

from __future__ import annotations

import os
import sys

from rich.console import Console

# piped output (a log, `| less`) gets 120 columns rather than rich's 80, unless COLUMNS says
_width = None if sys.stdout.isatty() or "COLUMNS" in os.environ else 120
out = Console(soft_wrap=True, width=_width)
err = Console(stderr=True, soft_wrap=True)


def set_quiet(quiet: bool) -> None:
    """``--quiet``: silence notes and progress (results and errors still print)."""
    err.quiet = quiet


def note(message: str) -> None:
    err.print(message, highlight=False)


def wrote(message: str, *details: str) -> None:
    """Say what a stage wrote (``message`` follows "wrote"; ``details``, lines below it): inside
    a stage, once its outputs are in place, so a stage that fails at its commit never claims
    to have written anything."""
    from animrecon.io.artifact import on_commit

    def say() -> None:
        note(f"[green]wrote[/] {message}")
        for line in details:
            note(f"  {line}")

    on_commit(say)


def warn(message: str) -> None:
    """Something the user must know: the result may be wrong or incomplete (shown with --quiet too)."""
    from rich.markup import escape

    Console(stderr=True, soft_wrap=True).print(f"[bold yellow]warning:[/] {escape(message)}", highlight=False)


def progress(**kwargs):
    """A rich progress bar on stderr (hidden with --quiet)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeRemainingColumn(), console=err, transient=True, **kwargs)

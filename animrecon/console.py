"""The shared rich consoles: results to stdout, progress and notes to stderr."""

from __future__ import annotations

from rich.console import Console

out = Console(soft_wrap=True)
err = Console(stderr=True, soft_wrap=True)


def set_quiet(quiet: bool) -> None:
    """``--quiet``: silence notes and progress (results and errors still print)."""
    err.quiet = quiet


def note(message: str) -> None:
    err.print(message, highlight=False)


def progress(**kwargs):
    """A rich progress bar on stderr (hidden with --quiet)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeRemainingColumn(), console=err, transient=True, **kwargs)

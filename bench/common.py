"""What the bench scripts share (they run as `python bench/NAME.py`, so this sits beside them)."""

from __future__ import annotations

import time


def cli(*args) -> float:
    """Run animrecon in-process (quiet, stdout swallowed); seconds taken. Exits on failure.

    With ``-p FOLDER`` it runs inside FOLDER, as a user who has cd-ed into the project does:
    the paths on the command line are relative to the working directory."""
    import contextlib
    import io
    import os

    from animrecon.cli import main

    args = [str(a) for a in args]
    here = args[args.index("-p") + 1] if "-p" in args else os.getcwd()
    t, before = time.perf_counter(), os.getcwd()
    try:
        os.chdir(here)
        with contextlib.redirect_stdout(io.StringIO()):
            code = main(["--quiet", *args])
    finally:
        os.chdir(before)
    if code != 0:
        raise SystemExit(f"animrecon {' '.join(map(str, args))}: exit {code}")
    return time.perf_counter() - t

"""What the bench scripts share (they run as `python bench/NAME.py`, so this sits beside them)."""

from __future__ import annotations

import time


def cli(*args) -> float:
    """Run animrecon in-process (quiet, stdout swallowed); seconds taken. Exits on failure."""
    import contextlib
    import io

    from animrecon.cli import main

    t = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["--quiet", *map(str, args)])
    if code != 0:
        raise SystemExit(f"animrecon {' '.join(map(str, args))}: exit {code}")
    return time.perf_counter() - t

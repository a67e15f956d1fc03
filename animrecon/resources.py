"""The machine's resources, checked before a stage allocates: a request that cannot fit
fails with a one-line error instead of a MemoryError traceback half-way."""

from __future__ import annotations

import os

from animrecon.errors import AnimreconError


def available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux MemAvailable; else free pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 62  # unknown: do not refuse


def check_memory(nbytes: float, what: str) -> None:
    """Refuse work that needs more than the memory available; ``what`` says what asked for it."""
    free = available_memory()
    if nbytes > free:
        raise AnimreconError(f"{what} needs about {nbytes / 2**30:,.1f} GiB of memory, and "
                             f"{free / 2**30:,.1f} GiB are available")

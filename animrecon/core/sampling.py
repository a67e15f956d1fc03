"""Choosing frames."""

from __future__ import annotations

import numpy as np


def evenly_spaced(count: int, n: int) -> np.ndarray:
    """Up to ``n`` indices spread evenly over ``0 .. count - 1``, first and last included,
    sorted and without repeats."""
    return np.unique(np.linspace(0, count - 1, min(count, n)).round().astype(int))

"""Choosing frames."""

from __future__ import annotations

import numpy as np


def evenly_spaced(count: int, n: int) -> np.ndarray:
    """Up to ``n`` indices spread evenly over ``0 .. count - 1``, first and last included,
    sorted and without repeats."""
    return np.unique(np.linspace(0, count - 1, min(count, n)).round().astype(int))


def spread_points(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of at most ``n`` of ``points`` (P, 3) spread evenly over the space they take:
    one per cell of the coarsest-but-fine-enough grid (a voxel grid whose cell size is found
    by bisection so that about ``n`` cells are occupied), sorted. All of them when ``n`` is 0
    or at least P."""
    P = len(points)
    if n <= 0 or n >= P:
        return np.arange(P)
    lo = points.min(0)
    span = float(np.ptp(points, axis=0).max()) or 1.0

    def cells(size: float) -> np.ndarray:
        keys = np.floor((points - lo) / size).astype(np.int64)
        return np.unique(keys, axis=0, return_index=True)[1]

    small, large = span / (4 * n), span  # n or more cells occupied at `small`, one at `large`
    best = cells(large)
    for _ in range(30):
        mid = np.sqrt(small * large)
        found = cells(mid)
        if len(found) > n:
            small = mid
        else:
            large, best = mid, found
        if large / small < 1.02:
            break
    return np.sort(best)


def frame_batches(numbers, order, batch: int, max_gap: int) -> list[list[int]]:
    """The frame indices of ``order`` (each one next to the one before it, e.g. a range up or
    down) in batches of up to ``batch``, a batch never joining two frames whose recorded
    ``numbers`` lie more than ``max_gap`` apart."""
    out: list[list[int]] = []
    for t in order:
        if out and len(out[-1]) < max(1, batch) and abs(int(numbers[t]) - int(numbers[out[-1][-1]])) <= max_gap:
            out[-1].append(t)
        else:
            out.append([t])
    return out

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


def parse_range(spec: str, lo: int, hi: int) -> tuple[int, int]:
    """``START:STOP`` (STOP excluded; either side may be left open: ``lo`` and ``hi``) as two
    ints; ValueError for anything else or an empty range."""
    parts = [s.strip() for s in str(spec).split(":")]
    if len(parts) != 2:
        raise ValueError(f"{spec!r}: expected START:STOP (frame numbers, STOP excluded), e.g. 10:50")
    try:
        a, b = int(parts[0]) if parts[0] else lo, int(parts[1]) if parts[1] else hi
    except ValueError:
        raise ValueError(f"{spec!r}: expected START:STOP (frame numbers, STOP excluded), e.g. 10:50") from None
    if a >= b:
        raise ValueError(f"{spec!r}: START must be below STOP")
    return a, b


def rows_in(numbers, start: int, stop: int) -> tuple[int, int]:
    """The rows [i, j) of the increasing frame ``numbers`` with start <= number < stop;
    ValueError when none is."""
    numbers = np.asarray(numbers, np.int64)
    i, j = int(np.searchsorted(numbers, start, "left")), int(np.searchsorted(numbers, stop, "left"))
    if i >= j:
        raise ValueError(f"no frame in {start}:{stop} (the frames are {int(numbers[0])} to {int(numbers[-1])})"
                         if len(numbers) else "there are no frames")
    return i, j


def chunk_ranges(numbers, size: int, overlap: int) -> list[tuple[int, int]]:
    """Frame-number ranges [start, stop) that split the increasing frame ``numbers`` into
    chunks of ``size`` rows, each widened by ``overlap`` rows on both sides (the warm-up of the
    one after, the run-out of the one before): consecutive chunks share ``2 * overlap`` rows,
    and :func:`owned_rows` cuts each share at its middle. One range when ``size`` covers all."""
    numbers = np.asarray(numbers, np.int64)
    T = len(numbers)
    if size < 1 or overlap < 0:
        raise ValueError(f"chunks of {size} frames with {overlap} overlap: size must be at least 1, overlap at least 0")
    stops = list(range(size, T, size)) + [T]
    if len(stops) > 1 and stops[-1] - stops[-2] < max(1, size // 2):  # no sliver at the end
        stops.pop(-2)
    out, a = [], 0
    for b in stops:
        lo, hi = max(0, a - overlap), min(T, b + overlap)
        out.append((int(numbers[lo]), int(numbers[hi - 1]) + 1))
        a = b
    return out


def owned_rows(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """For row spans [a, b) of consecutive chunks (sorted, each overlapping or touching the
    next), the rows each one owns: every share cut at its middle, so that the owned spans
    tile a_0 .. b_last with no row twice. ValueError for a gap or a span inside another."""
    owned = []
    for k, (a, b) in enumerate(spans):
        lo = a if k == 0 else owned[-1][1]
        hi = b
        if k + 1 < len(spans):
            na, nb = spans[k + 1]
            if na > b:
                raise ValueError(f"rows {b} to {na} are in no chunk")
            if na <= a or nb <= b:
                raise ValueError(f"chunk {k + 1} (rows {na}:{nb}) does not follow chunk {k} (rows {a}:{b})")
            hi = (na + b + 1) // 2
        owned.append((lo, max(lo, hi)))
    return owned


def rows_with_references(T: int, references, block: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """The rows a fit of rows ``block`` [i, j) of a T-frame recording needs when some of its
    work is done on the recording's ``references`` rows (a shape fitted on frames spread over
    the whole recording, a reference frame): (the rows, sorted; where the references are in
    them; where the block is in them, [p, q))."""
    i, j = block
    refs = np.asarray(sorted(set(int(r) for r in references)), np.int64)
    if refs.size and (refs.min() < 0 or refs.max() >= T):
        raise ValueError(f"reference rows {refs.tolist()} outside 0..{T - 1}")
    rows = np.union1d(refs, np.arange(i, j))
    return rows, np.searchsorted(rows, refs), (int(np.searchsorted(rows, i)), int(np.searchsorted(rows, j)))


def part_rows(numbers, references, frame_range: tuple[int, int] | None):
    """:func:`rows_with_references` for the frame numbers ``frame_range`` (START, STOP) of the
    increasing frame ``numbers`` (None: every row); ValueError when the range holds none."""
    T = len(numbers)
    return rows_with_references(T, references, (0, T) if frame_range is None else rows_in(numbers, *frame_range))

"""Per-frame image features for the monocular fit's feature network (4D-Animal's per-frame
input): one row per frame from any image backbone (DINO, ResNet, ...), computed elsewhere.

An NPZ or HDF5 file holds ``features`` (T, D) (or ``feats`` / ``embeddings``) and, optionally,
``frames`` (T,): the frame number of each row (without it, the rows are frames 0 .. T-1). Read
with ``allow_pickle=False``: an object array is refused, never unpickled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.arrays import read_arrays

FEATURE_KEYS = ("features", "feats", "embeddings")


def read_features(path: Path, numbers: np.ndarray) -> np.ndarray:
    """The features (len(numbers), D) of the frames ``numbers``, in that order."""
    arrays = read_arrays(path)
    key = next((k for k in FEATURE_KEYS if k in arrays), None)
    if key is None:
        raise AnimreconError(f"{path}: no features (expected one of {', '.join(FEATURE_KEYS)}; "
                             f"the file has {', '.join(arrays) or 'nothing'})")
    f = np.asarray(arrays[key])
    if f.ndim != 2 or not np.issubdtype(f.dtype, np.number):
        raise AnimreconError(f"{path}: {key} has shape {f.shape} ({f.dtype}); expected numbers (frames, dims)")
    bad = ~np.isfinite(f).all(1)
    if bad.any():
        raise AnimreconError(f"{path}: {key} has NaN or infinite values in {int(bad.sum())} of {len(f)} rows")
    frames = np.asarray(arrays.get("frames", np.arange(len(f))))
    if frames.shape != (len(f),) or not np.issubdtype(frames.dtype, np.integer):
        raise AnimreconError(f"{path}: frames has shape {frames.shape} ({frames.dtype}); expected {len(f)} integer "
                             f"frame numbers, one per row of {key}")
    row = {int(n): i for i, n in enumerate(frames)}
    missing = [int(n) for n in numbers if int(n) not in row]
    if missing:
        some = ", ".join(map(str, missing[:5])) + (" ..." if len(missing) > 5 else "")
        raise AnimreconError(f"{path}: no features for {len(missing)} of the {len(numbers)} frames fitted ({some}); "
                             f"the file has frames {int(frames.min())} to {int(frames.max())}" if len(frames) else
                             f"{path}: {key} has no rows")
    return f[[row[int(n)] for n in numbers]].astype(np.float64)

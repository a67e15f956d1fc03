"""Motion-capture formats of 3D keypoints: C3D (Vicon, Visual3D, Mokka, OpenSim, ezc3d) and
anipose's ``pose-3d/*.csv``.

C3D: one point per keypoint (POINT:LABELS), float storage, POINT:RATE the recording's frame
rate, POINT:UNITS the artifact's units, the first frame the first recorded frame number + 1
(C3D counts from 1). Recorded frames with gaps become a uniform run of frames whose missing
ones, like missing keypoints, are invalid (residual -1, coordinates 0, as C3D marks them). The
residual of a valid point is the reprojection error in pixels where the artifact has one (C3D
leaves its unit to the writer; it holds one byte times POINT:SCALE, so 0.1 px steps, clipped at
25.5 px), else 0; the camera mask is 0 (unknown). Coordinates are floats (POINT:SCALE < 0).

anipose CSV: anipose's ``triangulate`` layout: per keypoint ``<kp>_x, _y, _z, _error, _ncams,
_score``, then ``M_00 .. M_22`` (the axes anipose rotated into; identity here: the
calibration's world as it is) and ``center_0 .. 2`` (zero), and ``fnum`` (the recorded frame
numbers). Where a keypoint was not triangulated, every one of its columns is empty (NaN), as
anipose writes it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from animrecon.io.artifact import atomic_path

RESIDUAL_STEP = 0.1  # a C3D residual is one byte times |POINT:SCALE|: 0.1 px steps up to 25.5 px (clipped there)
RESIDUAL_MAX = 255 * RESIDUAL_STEP


def write_c3d(path: Path, points: np.ndarray, names: list[str], fps: float, units: str,
              frames: np.ndarray | None = None, residuals: np.ndarray | None = None) -> int:
    """Write points (T, K, 3) (NaN: missing) at frame numbers ``frames`` (default 0 .. T-1) with
    residuals (T, K) (default 0). Returns the number of C3D frames (gaps filled)."""
    import c3d

    T, K, _ = points.shape
    frames = np.arange(T) if frames is None else np.asarray(frames, np.int64)
    first = int(frames[0])
    n = int(frames[-1]) - first + 1
    data = np.zeros((n, K, 5), np.float32)
    data[:, :, 3] = -1
    rows = frames - first
    ok = np.isfinite(points).all(-1)
    res = np.zeros((T, K)) if residuals is None else np.clip(np.where(np.isfinite(residuals), residuals, 0), 0, RESIDUAL_MAX)
    block = np.concatenate([np.where(ok[..., None], points, 0), np.where(ok, res, -1)[..., None], np.zeros((T, K, 1))], -1)
    data[rows] = block
    writer = c3d.Writer(point_rate=float(fps), analog_rate=0.0, point_scale=-RESIDUAL_STEP, point_units=f"{units:<4}"[:4])
    writer.set_point_labels([n[:30] for n in names])
    writer.set_start_frame(first + 1)
    writer.add_frames([(data[t], np.zeros((0, 0), np.float32)) for t in range(n)])
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as h, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "No analog data")  # a keypoint file has none
        writer.write(h)
    return n


ANIPOSE_FIELDS = ("x", "y", "z", "error", "ncams", "score")


def anipose_columns(names: list[str]) -> list[str]:
    """The column names anipose's triangulate writes, in its order."""
    cols = [f"{n}_{f}" for n in names for f in ANIPOSE_FIELDS]
    return cols + [f"M_{i}{j}" for i in range(3) for j in range(3)] + [f"center_{i}" for i in range(3)] + ["fnum"]


def write_anipose_csv(path: Path, points: np.ndarray, names: list[str], frames: np.ndarray | None = None,
                      error: np.ndarray | None = None, ncams: np.ndarray | None = None,
                      score: np.ndarray | None = None) -> None:
    """points (T, K, 3) NaN where missing; error, ncams, score (T, K) or None (NaN columns)."""
    import pandas as pd

    T, K, _ = points.shape
    ok = np.isfinite(points).all(-1)
    nan = np.full((T, K), np.nan)
    per = {"x": points[..., 0], "y": points[..., 1], "z": points[..., 2], "error": error, "ncams": ncams, "score": score}
    table = {}
    for k, name in enumerate(names):
        for f in ANIPOSE_FIELDS:
            values = nan if per[f] is None else np.asarray(per[f], np.float64)
            table[f"{name}_{f}"] = np.where(ok[:, k], values[:, k], np.nan)
    M = np.eye(3)
    for i in range(3):
        for j in range(3):
            table[f"M_{i}{j}"] = np.full(T, M[i, j])
    for i in range(3):
        table[f"center_{i}"] = np.zeros(T)
    table["fnum"] = np.arange(T) if frames is None else np.asarray(frames, np.int64)
    with atomic_path(Path(path)) as tmp:
        pd.DataFrame(table, columns=anipose_columns(names)).to_csv(tmp, index=False)

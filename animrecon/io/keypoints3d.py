"""Scan keypoints: one set of named 3D points, from a keypoints artifact or a CSV.

CSV layout: a header ``name,x,y,z`` (optionally ``,confidence``), one row per keypoint, in
the scan's world frame and units; an empty coordinate is a keypoint not found.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact

ARTIFACTS = ("animrecon.keypoints3d", "animrecon.points3d", "animrecon.pose", "animrecon.fit")


def read_scan_keypoints(path: Path, frame: int = 0) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, positions (L, 3) NaN where missing, confidence (L,))."""
    path = Path(path)
    if not path.exists():
        raise AnimreconError(f"{path}: file not found (scan keypoints: `animrecon scan-keypoints`, or a CSV "
                             "name,x,y,z)")
    if path.suffix.lower() != ".csv":
        art = read_artifact(path, ARTIFACTS)
        kp = art["keypoints"]
        if not 0 <= frame < len(kp):
            raise AnimreconError(f"{path}: dataset 'keypoints' has {len(kp)} frames, not frame {frame}")
        conf = art["confidence"][frame] if "confidence" in art else np.isfinite(kp[frame]).all(-1).astype(float)
        return art.names("keypoint_names"), kp[frame].astype(np.float64), np.nan_to_num(conf.astype(np.float64))
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    header = [c.strip().lower() for c in rows[0]] if rows else []
    if header[:4] != ["name", "x", "y", "z"]:
        raise AnimreconError(f"{path}: expected the header name,x,y,z[,confidence], got {','.join(header)!r}")
    names, xyz, conf = [], [], []
    for r, row in enumerate(rows[1:], 2):
        if len(row) < 4:
            raise AnimreconError(f"{path}: row {r}: expected name,x,y,z")
        try:
            p = [float(c) if c.strip() else np.nan for c in row[1:4]]
            c = float(row[4]) if len(row) > 4 and row[4].strip() else 1.0
        except ValueError:
            raise AnimreconError(f"{path}: row {r}: coordinates must be numbers, got {row[1:4]}") from None
        names.append(row[0].strip())
        xyz.append(p)
        conf.append(c if np.isfinite(p).all() else 0.0)
    return names, np.array(xyz, dtype=np.float64).reshape(-1, 3), np.array(conf)

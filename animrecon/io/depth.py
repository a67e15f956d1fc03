"""Depth views: 16-bit PNG depth images with their intrinsics and poses, as depth cameras
(Kinect, RealSense, Azure Kinect) record them.

A depth folder holds one file per view (``left.png``; or a point cloud ``left.ply`` in the
camera frame) and ``camera_to_world.json`` (``{"camera_to_world": {view: 4x4}}``). PNG views
also need ``intrinsics.json``: ``{"depth_scale": 0.001, "K": {view: 3x3}}`` (metres per
depth unit: 0.001 for millimetres; pinhole, no distortion); a pixel value 0 is no return.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError


def read_json(path: Path, what: str) -> dict:
    if not path.exists():
        raise AnimreconError(f"{path}: not found ({what})")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise AnimreconError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise AnimreconError(f"{path}: expected a JSON object ({what})")
    return data


def matrix(data: dict, key: str, view: str, shape: tuple[int, int], source: Path) -> np.ndarray:
    """``data[key][view]`` as a finite matrix of ``shape``."""
    table = data.get(key)
    if not isinstance(table, dict) or view not in table:
        raise AnimreconError(f"{source}: {key} has no view '{view}'")
    try:
        M = np.asarray(table[view], dtype=float)
    except (TypeError, ValueError):
        M = np.zeros(0)
    if M.shape != shape or not np.isfinite(M).all():
        raise AnimreconError(f"{source}: {key}.{view}: expected a finite {shape[0]}x{shape[1]} matrix")
    return M


def depth_units(folder: Path) -> str:
    """The length unit a depth folder records (``units`` in camera_to_world.json; metres if absent)."""
    units = read_json(folder / "camera_to_world.json", "the 4x4 camera-to-world transform of each view").get("units", "m")
    return str(units)


def camera_to_world(folder: Path, view: str) -> np.ndarray:
    path = folder / "camera_to_world.json"
    return matrix(read_json(path, "the 4x4 camera-to-world transform of each view"), "camera_to_world", view,
                  (4, 4), path)


def read_depth_png(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) in world units, 0 = no return; K (3, 3)) of a PNG view."""
    import cv2

    intr_path = path.parent / "intrinsics.json"
    intr = read_json(intr_path, "depth_scale and the 3x3 K of each PNG view")
    K = matrix(intr, "K", path.stem, (3, 3), intr_path)
    scale = intr.get("depth_scale", 0.001)
    if not isinstance(scale, (int, float)) or scale <= 0:
        raise AnimreconError(f"{intr_path}: depth_scale: expected a positive number, got {scale!r}")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise AnimreconError(f"{path}: not a single-channel depth PNG")
    return img.astype(np.float64) * scale, K


def backproject(u: np.ndarray, v: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) of pixels (u, v) (M,) at depths (M,) (pinhole, no distortion)."""
    return np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], 1)


def depth_to_points(z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) of a depth image's valid pixels."""
    v, u = np.nonzero(z > 0)
    return backproject(u, v, z[v, u], K)


def depth_at(z: np.ndarray, uv: np.ndarray, radius: int = 2, near: float = 0.03) -> np.ndarray:
    """Robust depth (M,) at pixels uv (M, 2) of a depth image: the median of the valid pixels
    within ``radius`` that lie within ``near`` of the window's nearest tenth (a keypoint on the
    animal's edge must not take the floor's depth behind it); NaN where none is valid."""
    H, W = z.shape
    out = np.full(len(uv), np.nan)
    for i, (u, v) in enumerate(np.round(uv).astype(int)):
        if not (0 <= u < W and 0 <= v < H):
            continue
        win = z[max(0, v - radius):v + radius + 1, max(0, u - radius):u + radius + 1]
        d = win[win > 0]
        if len(d):
            front = np.quantile(d, 0.1)
            out[i] = float(np.median(d[d < front + near]))
    return out

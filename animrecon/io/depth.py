"""Depth views: 16-bit PNG depth images with their intrinsics and poses, as depth cameras
(Kinect, RealSense, Azure Kinect) record them.

A depth folder holds one file per view (``left.png``; or a point cloud ``left.ply`` in the
camera frame) and each view's pose (:func:`camera_to_world`: JSON, TOML, or plain-text 4x4
matrices, also relative to another view). PNG views also need ``intrinsics.json``:
``{"depth_scale": 0.001, "K": {view: 3x3}}`` (metres per depth unit: 0.001 for millimetres;
pinhole, no distortion); a pixel value 0 is no return. A view whose keypoints were detected
on the colour images adds its colour camera there (:func:`color_camera`).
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


def finite_matrix(value, shape: tuple[int, int], source: Path, where: str) -> np.ndarray:
    """``value`` as a finite matrix of ``shape``; an error naming ``source`` and ``where``."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        M = np.zeros(0)
    if M.shape != shape or not np.isfinite(M).all():
        raise AnimreconError(f"{source}: {where}: expected a finite {shape[0]}x{shape[1]} matrix")
    return M


def matrix(data: dict, key: str, view: str, shape: tuple[int, int], source: Path) -> np.ndarray:
    """``data[key][view]`` as a finite matrix of ``shape``."""
    table = data.get(key)
    if not isinstance(table, dict) or view not in table:
        raise AnimreconError(f"{source}: {key} has no view '{view}'")
    return finite_matrix(table[view], shape, source, f"{key}.{view}")


def depth_units(folder: Path) -> str:
    """The length unit a depth folder records (``units`` in camera_to_world.json or .toml;
    metres if absent, as for text matrices)."""
    if (folder / "camera_to_world.json").exists():
        return str(read_json(folder / "camera_to_world.json", POSES).get("units", "m"))
    if (folder / "camera_to_world.toml").exists():
        return str(_read_toml(folder / "camera_to_world.toml").get("units", "m"))
    return "m"


POSES = "the 4x4 camera-to-world transform of each view"


def _read_toml(path: Path) -> dict:
    from animrecon.io.calibration_toml import tomllib

    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise AnimreconError(f"{path}: not valid TOML ({exc})") from None


def rigid(M: np.ndarray, source: Path) -> np.ndarray:
    """A 4x4 (or 3x4) matrix as a 4x4 rigid transform; an error naming ``source`` when it is
    not one (a rotation that is not orthonormal: another unit, a scale, or not a pose)."""
    if M.shape == (3, 4):
        M = np.vstack([M, [0.0, 0.0, 0.0, 1.0]])
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise AnimreconError(f"{source}: expected a finite 4x4 (or 3x4) matrix, got shape {M.shape}")
    R = M[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise AnimreconError(f"{source}: the rotation part is not a rotation (det {np.linalg.det(R):.4g}, R R^T off "
                             f"the identity by {np.abs(R @ R.T - np.eye(3)).max():.2g}); expected a rigid 4x4 pose")
    if np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise AnimreconError(f"{source}: the last row is {M[3].tolist()}, expected [0, 0, 0, 1]")
    return M


def read_text_matrix(path: Path) -> np.ndarray:
    """A matrix in a plain-text file (spaces, tabs or commas; ``#`` comments), as SDK tools
    and calibration scripts write them."""
    try:
        rows = [line.split("#", 1)[0].replace(",", " ").split() for line in path.read_text().splitlines()]
        M = np.array([[float(v) for v in r] for r in rows if r])
    except (ValueError, UnicodeDecodeError):
        raise AnimreconError(f"{path}: expected rows of numbers (a 4x4 matrix)") from None
    return rigid(M, path)


def camera_to_world(folder: Path, view: str, _seen: tuple[str, ...] = ()) -> np.ndarray:
    """The 4x4 camera-to-world transform of ``view``, from the first of:

    - ``camera_to_world.json``: ``{"units": "m", "camera_to_world": {view: 4x4}}``;
    - ``camera_to_world.toml``: ``units = "m"`` and ``[view] matrix = [[...], ...]``;
    - ``VIEW.txt``: a plain-text 4x4 camera-to-world matrix;
    - ``VIEW_to_OTHER.txt``: camera to another view's camera frame (Kinect rigs often give
      side-to-top transforms), composed with OTHER's pose; a view that others are given
      relative to and that has no pose of its own is the world (identity).
    """
    if (folder / "camera_to_world.json").exists():
        path = folder / "camera_to_world.json"
        return rigid(matrix(read_json(path, POSES), "camera_to_world", view, (4, 4), path), path)
    if (folder / "camera_to_world.toml").exists():
        path = folder / "camera_to_world.toml"
        entry = _read_toml(path).get(view)
        if not isinstance(entry, dict) or "matrix" not in entry:
            raise AnimreconError(f"{path}: no [{view}] with a matrix (its 4x4 camera-to-world transform)")
        try:
            return rigid(np.asarray(entry["matrix"], dtype=float), path)
        except (TypeError, ValueError):
            raise AnimreconError(f"{path}: [{view}] matrix: expected a 4x4 list of numbers") from None
    own = folder / f"{view}.txt"
    if own.exists():
        return read_text_matrix(own)
    relative = sorted(folder.glob(f"{view}_to_*.txt"))
    if len(relative) > 1:
        raise AnimreconError(f"{folder}: {', '.join(p.name for p in relative)}: two poses for view '{view}'")
    if relative:
        other = relative[0].stem[len(view) + 4:]
        if other in _seen:
            raise AnimreconError(f"{relative[0]}: the views' relative poses go round in a circle ({' -> '.join(_seen)})")
        return camera_to_world(folder, other, _seen + (view,)) @ read_text_matrix(relative[0])
    if list(folder.glob(f"*_to_{view}.txt")):
        return np.eye(4)  # the reference the others are given in
    raise AnimreconError(f"{folder}: no pose for view '{view}' (give camera_to_world.json or .toml, {view}.txt with "
                         f"its 4x4 camera-to-world matrix, or {view}_to_OTHER.txt)")


def color_camera(folder: Path, view: str) -> dict | None:
    """A view's colour camera, when ``intrinsics.json`` has one: ``"color": {view: {"K": 3x3,
    "size": [W, H], "depth_to_color": 4x4}}`` (the colour camera's intrinsics and the rigid
    transform from the depth camera's frame to the colour camera's; Kinect v2's colour camera
    sits about 5 cm beside its depth camera). Keypoints detected on colour images are in its
    pixels."""
    path = folder / "intrinsics.json"
    color = read_json(path, "depth_scale and the 3x3 K of each PNG view").get("color")
    if not color or view not in color:
        return None
    entry = color[view]
    if not isinstance(entry, dict):
        raise AnimreconError(f"{path}: color.{view}: expected {{K, size, depth_to_color}}")
    K = finite_matrix(entry.get("K"), (3, 3), path, f"color.{view}.K")
    T = rigid(finite_matrix(entry.get("depth_to_color"), (4, 4), path, f"color.{view}.depth_to_color"), path)
    size = entry.get("size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise AnimreconError(f"{path}: color.{view}.size: expected [width, height] in pixels, got {size!r}")
    return {"K": K, "depth_to_color": T, "size": tuple(size)}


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


def nearest_surface(depths: np.ndarray, near: float) -> np.ndarray:
    """Which of a few depths (M,) lie within ``near`` of their nearest tenth: the surface in
    front (a keypoint on the animal's edge must not take the floor's depth behind it)."""
    return depths < np.quantile(depths, 0.1) + near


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
            out[i] = float(np.median(d[nearest_surface(d, near)]))
    return out


def view_cosines(points: np.ndarray, z: np.ndarray, K: np.ndarray, radius: float) -> np.ndarray:
    """How squarely a depth camera sees each of ``points`` (M, 3; its own frame, NaN rows
    allowed): |cos| of the angle between the viewing ray and the surface normal, the normal
    being the least-variance axis of the depth points within ``radius`` (world units). A
    keypoint seen at a grazing angle lifts badly (a pixel of detector error slides it along
    the surface by 1 / cos), so the views' estimates are weighted by cos^2. NaN where fewer
    than 5 depth points are near."""
    from scipy.spatial import cKDTree

    cloud = depth_to_points(z, K)
    out = np.full(len(points), np.nan)
    ok = np.isfinite(points).all(1)
    if not ok.any() or not len(cloud):
        return out
    tree = cKDTree(cloud)
    for i, hits in zip(np.flatnonzero(ok), tree.query_ball_point(points[ok], radius)):
        if len(hits) < 5:
            continue
        patch = cloud[hits] - cloud[hits].mean(0)
        normal = np.linalg.svd(patch, full_matrices=False)[2][-1]
        out[i] = abs(float(normal @ points[i])) / max(float(np.linalg.norm(points[i])), 1e-12)
    return out


def lift_color_pixels(uv: np.ndarray, z: np.ndarray, K: np.ndarray, color: dict, radius_px: float,
                      near: float) -> np.ndarray:
    """Depth-camera points (M, 3) under colour-image pixels uv (M, 2): every valid depth pixel is
    back-projected, moved into the colour camera (``depth_to_color``) and projected into its
    image; a pixel's point is the median of the depth points projected within ``radius_px``
    of it that lie within ``near`` of the nearest tenth (the animal, not the floor behind its
    edge). NaN where no depth point falls near."""
    from scipy.spatial import cKDTree

    pts = depth_to_points(z, K)
    T, Kc = color["depth_to_color"], color["K"]
    pc = pts @ T[:3, :3].T + T[:3, 3]
    front = pc[:, 2] > 1e-6
    pts, pc = pts[front], pc[front]
    proj = np.stack([Kc[0, 0] * pc[:, 0] / pc[:, 2] + Kc[0, 2], Kc[1, 1] * pc[:, 1] / pc[:, 2] + Kc[1, 2]], 1)
    tree = cKDTree(proj)
    out = np.full((len(uv), 3), np.nan)
    for i, hits in enumerate(tree.query_ball_point(uv, radius_px)):
        if not hits:
            continue
        keep = np.asarray(hits)[nearest_surface(pc[hits, 2], near)]
        out[i] = np.median(pts[keep], axis=0)
    return out


VIEW_SUFFIXES = (".ply", ".pcd", ".png")


def read_depth_views(folder: Path) -> tuple[dict, dict]:
    """View name -> open3d cloud (camera frame), and view name -> 4x4 camera-to-world; views
    are PLY/PCD clouds or PNG depth images (:mod:`animrecon.io.depth`)."""
    import open3d as o3d

    clouds = {}
    for f in sorted(p for p in folder.iterdir() if p.suffix.lower() in VIEW_SUFFIXES):
        if f.stem in clouds:
            raise AnimreconError(f"{f}: a second file for view '{f.stem}'; keep one per view")
        T = camera_to_world(folder, f.stem)
        if f.suffix.lower() == ".png":
            z, K = read_depth_png(f)
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(depth_to_points(z, K)))
        else:
            cloud = o3d.io.read_point_cloud(str(f))
        if len(cloud.points) == 0:
            raise AnimreconError(f"{f}: no points (not a readable depth view?)")
        if not np.isfinite(np.asarray(cloud.points)).all():
            cloud = cloud.remove_non_finite_points()
        clouds[f.stem] = (cloud, T)
    if not clouds:
        raise AnimreconError(f"{folder}: no depth views (PLY, PCD or PNG)")
    return {k: c for k, (c, _) in clouds.items()}, {k: T for k, (_, T) in clouds.items()}

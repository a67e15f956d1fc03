"""``animrecon scan-keypoints``: 2D keypoints on depth views lifted to 3D scan keypoints.

Reads one 2D keypoint file per depth view (DeepLabCut, SLEAP ...: any format of
``import-keypoints``; a file belongs to the view whose name begins its file name) and the
depth folder of PNG views (:mod:`animrecon.io.depth`). Each keypoint seen with at least
``min_likelihood`` takes the robust depth at its pixel (:func:`animrecon.io.depth.depth_at`),
is back-projected through the intrinsics and moved to the world by its view's pose. Keypoints
detected on a view's colour images (a Kinect's 1920x1080 colour camera beside its 512x424
depth camera) are lifted through the depth registered to that camera
(:func:`animrecon.io.depth.lift_color_pixels`) when ``intrinsics.json`` gives it; the views
that see a keypoint are combined by their median. Writes ``scan_keypoints.h5``
(``animrecon.keypoints3d``, one frame; NaN where no view saw the keypoint) for
``animrecon fit --points``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import write_artifact
from animrecon.io.depth import camera_to_world, color_camera, depth_units, read_depth_png
from animrecon.io.keypoints2d import KEYPOINT_FORMATS
from animrecon.project import Project, writes

DEFAULT_KEYPOINTS = Path("raw") / "dlc_depth"
DEFAULT_DEPTH = Path("raw") / "depth_png"


def keypoint_files(sources: list[Path]) -> list[Path]:
    files = []
    for s in sources:
        if not s.exists():
            raise AnimreconError(f"{s}: not found (2D keypoint files of the depth views)")
        files += sorted(p for p in s.iterdir() if p.is_file()) if s.is_dir() else [s]
    if not files:
        raise AnimreconError(f"{', '.join(map(str, sources))}: no 2D keypoint files")
    return files


def view_of(name: str, views: list[str]) -> str | None:
    """The depth view whose name begins ``name`` (the longest such), or None."""
    return max((v for v in views if name.startswith(v)), key=len, default=None)


def view_rows(files: list[Path], views: list[str], fmt: str, frame: int, folder: Path):
    """(file, view, xy (K, 2), confidence (K,), track) for each view a keypoint file holds:
    a file per view (its name begins with the view's: ``left.csv``, ``leftDLC_resnet50.h5``)
    at row ``frame``; or one file of single images, one row per view (DeepLabCut's
    ``analyze_images`` on the colour images: rows ``colour/left.png``, ``colour/right.png``)."""
    for f in files:
        view = view_of(f.name, views)
        track = KEYPOINT_FORMATS.load(f, fmt)
        by_image = {next((v for part in reversed(label.replace("\\", "/").split("/")) if (v := view_of(part, views))),
                         None): i for i, label in enumerate(track.labels)}
        by_image.pop(None, None)
        if view is None and by_image:
            for v, i in by_image.items():
                yield f, v, track.xy[i], track.confidence[i], track
            continue
        if view is None:
            raise AnimreconError(f"{f}: no depth view of {folder} ({', '.join(views)}) begins its name or the "
                                 f"names of its rows' images ({', '.join(track.labels[:3]) or 'none'})")
        if not 0 <= frame < len(track.xy):
            raise AnimreconError(f"{f}: has {len(track.xy)} frames; scan_keypoints.frame is {frame}")
        yield f, view, track.xy[frame], track.confidence[frame], track


def lift(uv: np.ndarray, z: np.ndarray, K: np.ndarray, T: np.ndarray, cfg, color: dict | None = None,
         source: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) of pixels uv (M, 2): of the depth image z, or, with the view's
    ``color`` camera, of its colour image (through the depth registered to it); NaN without
    depth. And how squarely the depth camera sees each (:func:`view_cosines`). Pixels outside
    the image they belong to are an error naming their range."""
    from animrecon.io.depth import backproject, depth_at, lift_color_pixels, view_cosines

    W, H = color["size"] if color else (z.shape[1], z.shape[0])
    outside = (uv[:, 0] < -0.5) | (uv[:, 0] > W - 0.5) | (uv[:, 1] < -0.5) | (uv[:, 1] > H - 0.5)
    if len(uv) and outside.mean() > 0.2:
        lo, hi = uv.min(0), uv.max(0)
        what = "colour image" if color else "depth image"
        hint = "" if color else ("; keypoints detected on the colour images need the view's colour camera in "
                                 "intrinsics.json (\"color\": {view: {K, size, depth_to_color}})")
        raise AnimreconError(f"{source}: {outside.sum()} of {len(uv)} keypoints lie outside the {W}x{H} {what} "
                             f"(x {lo[0]:.0f}..{hi[0]:.0f}, y {lo[1]:.0f}..{hi[1]:.0f}){hint}")
    if color:
        # a depth pixel covers about (colour focal / depth focal) colour pixels
        radius = cfg.window * max(color["K"][0, 0] / K[0, 0], 1.0)
        cam = lift_color_pixels(uv, z, K, color, radius, cfg.near)
    else:
        cam = backproject(uv[:, 0], uv[:, 1], depth_at(z, uv, cfg.window, cfg.near), K)
    return cam @ T[:3, :3].T + T[:3, 3], view_cosines(cam, z, K, cfg.near)


def combine_views(stack: np.ndarray, cos: np.ndarray, near: float, floor: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """One point (K, 3) per keypoint from the views' estimates ``stack`` (V, K, 3; NaN where a
    view has none) with how squarely each view sees it ``cos`` (V, K): the mean weighted by
    cos^2 (the inverse variance of a detector's error slid along the surface), cos at least
    ``floor``. With three or more views, an estimate further than ``near`` (and three times
    the median) from every other one is left out (a wrong depth). Also the views counted (K,)."""
    seen = np.isfinite(stack).all(-1)
    w = np.where(seen, np.maximum(cos, floor) ** 2, 0.0)
    kp = np.full(stack.shape[1:], np.nan)
    for k in np.flatnonzero(seen.any(0)):
        idx = np.flatnonzero(seen[:, k])
        if len(idx) >= 3:
            d = np.linalg.norm(stack[idx, k][:, None] - stack[idx, k][None], axis=-1)
            np.fill_diagonal(d, np.inf)
            nearest = d.min(1)
            idx = idx[nearest <= max(near, 3 * float(np.median(nearest)))]
        kp[k] = np.average(stack[idx, k], axis=0, weights=w[idx, k])
    return kp, seen.sum(0)


@writes
def run(project: Project, sources: list[Path] | None = None, depth: Path | None = None,
        out: Path = Path("scan_keypoints.h5"), fmt: str = "auto") -> Path | None:
    """Reads the 2D keypoint files ``sources`` of the depth views (a file per view, or one file
    of single images) and the ``depth`` folder (PNG views, intrinsics, poses, colour
    cameras); writes ``out`` (``animrecon.keypoints3d``, one frame). None when up to date."""
    cfg = project.config("scan_keypoints")
    folder = project.path(depth or DEFAULT_DEPTH)
    if not folder.is_dir():
        raise AnimreconError(f"{folder}: not found (a folder of PNG depth views with camera_to_world.json and "
                             "intrinsics.json)")
    views = sorted(p.stem for p in folder.glob("*.png"))
    if not views:
        raise AnimreconError(f"{folder}: no PNG depth views")
    files = keypoint_files([project.path(s) for s in (sources or [DEFAULT_KEYPOINTS])])
    out = project.path(out)
    inputs = {f"keypoints_{i}": f for i, f in enumerate(files)} | {f"depth_{v}": folder / f"{v}.png" for v in views}
    text = project.config_text(cfg)
    key = project.start_stage("scan-keypoints", text, inputs, [out], shown=out)
    if key is None:
        return None
    names: list[str] = []
    estimates: list[tuple[str, np.ndarray, np.ndarray]] = []  # (view, names index, world points)
    for f, view, xy, conf, track in view_rows(files, views, fmt, cfg.frame, folder):
        z, K = read_depth_png(folder / f"{view}.png")
        T = camera_to_world(folder, view)
        seen = (conf >= cfg.min_likelihood) & np.isfinite(xy).all(1)
        world, cos = np.full((len(xy), 3), np.nan), np.full(len(xy), np.nan)
        world[seen], cos[seen] = lift(xy[seen], z, K, T, cfg, color_camera(folder, view), f)
        for n in track.names:
            if n not in names:
                names.append(n)
        estimates.append((np.array([names.index(n) for n in track.names]), world, cos))
    stack = np.full((len(estimates), len(names), 3), np.nan)
    square = np.zeros((len(estimates), len(names)))
    for i, (idx, world, cos) in enumerate(estimates):
        stack[i, idx] = world
        square[i, idx] = np.nan_to_num(cos, nan=0.0)
    kp, count = combine_views(stack, square, cfg.near)
    conf = np.minimum(count / 2.0, 1.0)  # one view: half the confidence of two
    if (count > 0).sum() < 3:
        raise AnimreconError(f"{files[0].parent}: only {(count > 0).sum()} keypoints were seen with depth "
                             f"(likelihood >= {cfg.min_likelihood}); a scan needs at least 3")
    write_artifact(out, "animrecon.keypoints3d", {"keypoints": kp[None], "confidence": conf[None],
                                                   "keypoint_names": np.array(names, dtype=object)},
                   units=depth_units(folder), config=text, inputs=inputs, stage_key=key)
    missing = [n for n, c in zip(names, count) if c == 0]
    wrote(f"{out}: {int((count > 0).sum())} of {len(names)} keypoints lifted from {len(estimates)} views"
         + (f"; not seen: {', '.join(missing)}" if missing else ""))
    return out

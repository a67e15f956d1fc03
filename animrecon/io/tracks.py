"""Point tracks as the trackers write them: CoTracker, TAPIR / BootsTAP (NPZ, HDF5).

One file holds the tracks of one camera: positions and visibility of N points over T frames.

- **CoTracker** (``pred_tracks`` / ``pred_visibility`` as its predictor returns them, or saved
  as ``tracks`` / ``visibility``): positions (B=1, T, N, 2) or (T, N, 2), visibility (1, T, N)
  or (T, N), pixels of the video it ran on.
- **TAPIR / BootsTAP** (tapnet): ``tracks`` (N, T, 2) and ``occluded`` (N, T) (or ``visibles``
  (N, T)); pixels of the frames it ran on (its demo resizes them to 256 x 256: give that size).

The point and frame axes of a 3-D array are told apart by the key names (``occluded`` and
``visibles`` are tapnet's), else by which axis has the recording's frame count, else by
``layout`` ("NT" or "TN"). Coordinates are pixels, or ``normalized`` to 0..1 of the width and
height; with ``size`` (the tracker's frame size) they are scaled to the camera's image size.
Files are read with ``allow_pickle=False``: an object array is refused, never unpickled.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.arrays import read_arrays

POSITION_KEYS = ("pred_tracks", "tracks", "points", "coords")
VISIBLE_KEYS = ("pred_visibility", "visibility", "visibles", "visible")
OCCLUDED_KEYS = ("occluded", "occlusion")
TAPNET_KEYS = ("occluded", "occlusion", "visibles")


@dataclass
class Tracks:
    """N points over T frames: positions (N, T, 2) in the camera's pixels (NaN where unknown)
    and visibility (N, T) bool."""

    xy: np.ndarray
    visible: np.ndarray


def _pick(arrays: dict, keys: tuple[str, ...]) -> tuple[str, np.ndarray] | None:
    for k in keys:
        if k in arrays:
            return k, np.asarray(arrays[k])
    return None


def read_tracks(path: Path, image_size: tuple[int, int], *, frames: int | None = None, layout: str = "auto",
                coords: str = "px", size: tuple[int, int] | None = None) -> Tracks:
    """The tracks of ``path`` in the pixels of a camera whose images are ``image_size`` (W, H);
    ``frames``, the recording's frame count, tells the axes apart when the keys do not."""
    arrays = read_arrays(path)
    found = _pick(arrays, POSITION_KEYS)
    if found is None:
        raise AnimreconError(f"{path}: no point positions (expected one of {', '.join(POSITION_KEYS)}; "
                             f"the file has {', '.join(arrays) or 'nothing'})")
    pkey, xy = found
    vis_found, occ_found = _pick(arrays, VISIBLE_KEYS), _pick(arrays, OCCLUDED_KEYS)
    if xy.ndim == 4:
        if xy.shape[0] != 1:
            raise AnimreconError(f"{path}: {pkey} holds {xy.shape[0]} videos (shape {xy.shape}); give one video's tracks")
        xy, layout = xy[0], "TN"
    if xy.ndim != 3 or xy.shape[-1] != 2:
        raise AnimreconError(f"{path}: {pkey} has shape {xy.shape}; expected (N, T, 2), (T, N, 2) or (1, T, N, 2)")
    if not np.issubdtype(xy.dtype, np.number):
        raise AnimreconError(f"{path}: {pkey} is not numeric ({xy.dtype})")
    if vis_found is not None:
        vkey, vis = vis_found
        vis = vis[0] if vis.ndim == 3 and vis.shape[0] == 1 else vis
        vis = vis > 0.5 if np.issubdtype(vis.dtype, np.floating) else vis.astype(bool)
    elif occ_found is not None:
        vkey, occ = occ_found
        vis = ~(occ > 0.5 if np.issubdtype(occ.dtype, np.floating) else occ.astype(bool))
    else:
        vkey, vis = None, np.ones(xy.shape[:2], bool)
    if vis.shape != xy.shape[:2]:
        raise AnimreconError(f"{path}: {vkey} has shape {vis.shape}, but {pkey} is {xy.shape}: "
                             f"expected {xy.shape[:2]}")
    if layout == "auto":
        if pkey == "pred_tracks" or (vkey or "").startswith("pred_"):
            layout = "TN"
        elif any(k in arrays for k in TAPNET_KEYS):
            layout = "NT"
        elif frames is not None and (xy.shape[0] == frames) != (xy.shape[1] == frames):
            layout = "TN" if xy.shape[0] == frames else "NT"
        else:
            raise AnimreconError(f"{path}: {pkey} {xy.shape}: cannot tell points from frames; give --layout NT "
                                 "(points first, as tapnet writes) or TN (frames first, as CoTracker does)")
    if layout not in ("NT", "TN"):
        raise AnimreconError(f"{path}: layout {layout!r}: expected NT, TN or auto")
    if layout == "TN":
        xy, vis = xy.transpose(1, 0, 2), vis.T
    xy = xy.astype(np.float64)
    W, H = image_size
    if coords == "normalized":
        xy = xy * np.array([W, H], float)
    elif coords != "px":
        raise AnimreconError(f"{path}: coordinates {coords!r}: expected px or normalized")
    elif size is not None:
        xy = xy * np.array([W / size[0], H / size[1]], float)
    finite = np.isfinite(xy).all(-1)
    seen = finite & vis
    outside = seen & ((xy < -0.5) | (xy > np.array([W, H]) - 0.5)).any(-1)
    share = outside.sum() / max(int(seen.sum()), 1)
    if seen.sum() > 1 and np.abs(xy[seen]).max() <= 1.5 and min(W, H) > 16:
        raise AnimreconError(f"{path}: every point lies within 1.5 px of the {W}x{H} image's corner: normalised "
                             "coordinates? give --coords normalized")
    if share > 0.05:
        lo, hi = np.min(xy[seen], axis=0), np.max(xy[seen], axis=0)
        hint = " (normalised coordinates? give --coords normalized)" if hi.max() <= 1.5 else \
            " (did the tracker run on frames of another size? give --size WxH)"
        raise AnimreconError(f"{path}: {100 * share:.0f}% of the visible points lie outside the {W}x{H} image "
                             f"(x {lo[0]:.0f}..{hi[0]:.0f}, y {lo[1]:.0f}..{hi[1]:.0f}){hint}")
    return Tracks(np.where(finite[..., None], xy, np.nan), vis & finite)

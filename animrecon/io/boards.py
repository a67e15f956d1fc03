"""Camera intrinsics from a folder of calibration-board images or videos, one per camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.core.boards import BoardSpec, calibrate_intrinsics, detect
from animrecon.errors import AnimreconError
from animrecon.io.images import VIDEO_SUFFIXES, gray_frames


def board_intrinsics(folder: Path, spec: BoardSpec, cameras: list[str], max_frames: int = 0) -> dict:
    """K (C, 3, 3), dist (C, 5), image_size (C, 2), RMS (C,) px and board views used (C,) of
    each camera in ``cameras`` from its board images: ``folder/<cam>/`` or
    ``folder/<cam>.<video>`` (at most ``max_frames`` of them; 0: all)."""
    import cv2

    out = {"K": [], "dist": [], "image_size": [], "rms_px": [], "views": []}
    for cam in cameras:
        sources = [folder / cam] + [folder / f"{cam}{s}" for s in sorted(VIDEO_SUFFIXES)]
        source = next((s for s in sources if s.exists()), None)
        if source is None:
            raise AnimreconError(f"{folder}: no board images for {cam} (expected {cam}/ or {cam}.mp4)")
        views, size = [], None
        for img in gray_frames(source, max_frames):
            size = (img.shape[1], img.shape[0])
            try:
                det = detect(img, spec)
            except (ValueError, cv2.error) as exc:
                raise AnimreconError(f"{source}: board detection failed: {exc}") from None
            if det is not None:
                views.append(det)
        try:
            res = calibrate_intrinsics(views, size)
        except ValueError as exc:
            raise AnimreconError(f"{source}: {exc} (board {spec.kind} {spec.squares[0]}x{spec.squares[1]})") from None
        for k in out:
            out[k].append(size if k == "image_size" else res[k])
    return {k: np.asarray(v) for k, v in out.items()}

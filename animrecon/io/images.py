"""Frames from image folders or videos (OpenCV), with errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from animrecon.errors import AnimreconError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".mpg", ".mpeg"}


def gray_frames(path: Path, max_frames: int = 0) -> Iterator[np.ndarray]:
    """Grey frames of an image folder (natural order) or a video; at most ``max_frames``
    (0 = all), evenly spaced."""
    import cv2

    from animrecon.io.keypoints2d import natural_key

    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: natural_key(p.name))
        if not files:
            raise AnimreconError(f"{path}: no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
        if max_frames and len(files) > max_frames:
            files = [files[i] for i in np.linspace(0, len(files) - 1, max_frames).round().astype(int)]
        for f in files:
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise AnimreconError(f"{f}: cannot be read as an image")
            yield img
        return
    if path.suffix.lower() not in VIDEO_SUFFIXES or not path.exists():
        raise AnimreconError(f"{path}: expected a folder of images or a video ({', '.join(sorted(VIDEO_SUFFIXES))})")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise AnimreconError(f"{path}: OpenCV cannot open this video")
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    keep = set(np.linspace(0, n - 1, max_frames).round().astype(int)) if max_frames and n > max_frames else None
    i = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if keep is None or i in keep:
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        i += 1
    cap.release()
    if i == 0:
        raise AnimreconError(f"{path}: no frames could be decoded")

"""Images of a calibration board seen by a pinhole camera (no distortion), for tests."""

from __future__ import annotations

import cv2
import numpy as np

from animrecon.core.boards import BoardSpec
from animrecon.synth.rig import look_at


def flat_board(spec: BoardSpec, px_per_unit: float) -> np.ndarray:
    """The board as a flat grey image, ``px_per_unit`` pixels per unit of length."""
    w, h = (int(round(n * spec.square_length * px_per_unit)) for n in spec.squares)
    if spec.kind == "charuco":
        return spec.charuco().generateImage((w, h), marginSize=0, borderBits=1)
    img = np.full((h, w), 255, np.uint8)
    s = spec.square_length * px_per_unit
    for j in range(spec.squares[1]):
        for i in range(spec.squares[0]):
            if (i + j) % 2 == 0:
                img[int(round(j * s)):int(round((j + 1) * s)), int(round(i * s)):int(round((i + 1) * s))] = 0
    return img


def board_views(spec: BoardSpec, K: np.ndarray, size: tuple[int, int], n: int, rng: np.random.Generator,
                distance: float) -> list[np.ndarray]:
    """``n`` grey images of the board in random poses in front of the camera."""
    ppu = 8.0 / spec.square_length * 10  # 80 px per square on the flat image
    flat = flat_board(spec, ppu)
    bw, bh = spec.squares[0] * spec.square_length, spec.squares[1] * spec.square_length
    # flat-image pixel -> board coordinates (board origin at the top-left corner, for both kinds:
    # OpenCV's checkerboard corner 0 is the first inner corner, one square in)
    S = np.array([[1 / ppu, 0, 0], [0, 1 / ppu, 0], [0, 0, 1]])
    views = []
    for _ in range(n):
        centre = np.array([bw / 2, bh / 2, 0.0])
        eye = centre + distance * np.array([rng.uniform(-0.9, 0.9), rng.uniform(-0.9, 0.9), -1.0])  # tilted: perspective fixes f
        R, t = look_at(eye, centre + rng.uniform(-0.15, 0.15, 3) * bw, up=(0.0, -1.0, 0.0))
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ S
        img = cv2.warpPerspective(flat, H, size, flags=cv2.INTER_AREA, borderValue=200)
        views.append(img)
    return views

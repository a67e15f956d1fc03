"""The overlay video ``export`` writes: per camera the footage, the fitted mesh's outline (its
face buffer's edge), the keypoints and a frame counter; several cameras in a grid. Each view
is drawn at its size in the video (the cameras' intrinsics scaled to it), so lines stay one
or two pixels wide whatever the footage's size."""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np
import torch

OUTLINE, POINTS = (255, 40, 30), (255, 225, 0)
MAX_ENLARGE = 4.0  # small footage (a 128x96 synth scene) is enlarged up to this much


def layout(n: int, size: tuple[int, int], max_width: int) -> tuple[int, int, tuple[int, int]]:
    """(columns, rows, (w, h) of each view) of a grid of n views of footage ``size`` (W, H),
    at most ``max_width`` wide and the video's sides even."""
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    s = min(MAX_ENLARGE, max_width / (cols * size[0]))
    return cols, rows, (2 * max(1, int(size[0] * s / 2)), 2 * max(1, int(size[1] * s / 2)))


def _draw(image: np.ndarray, mask: np.ndarray | None, points: np.ndarray | None, label: str) -> np.ndarray:
    import cv2

    out = np.ascontiguousarray(image)
    h = out.shape[0]
    line, radius = max(1, round(h / 250)), max(1, round(h / 200))
    if mask is not None and mask.any():
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, OUTLINE, line, cv2.LINE_AA)
    for x, y in ([] if points is None else points[np.isfinite(points).all(1)]):
        cv2.circle(out, (int(round(x)), int(round(y))), radius, POINTS, -1, cv2.LINE_AA)
    font = max(0.45, h / 700)
    at = (6, 6 + round(25 * font))
    cv2.putText(out, label, at, cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), line + 2, cv2.LINE_AA)
    cv2.putText(out, label, at, cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 255), line, cv2.LINE_AA)
    return out


def overlay_frames(image: Callable[[int, int], np.ndarray | None], cameras: Callable[[int], object], names: list[str],
                   size: tuple[int, int], frames: np.ndarray, vertices: np.ndarray | None, faces: torch.Tensor | None,
                   keypoints: np.ndarray | None, max_width: int) -> Iterator[np.ndarray]:
    """The video's images, one per frame number in ``frames``: ``image(c, frame)`` the footage
    (H, W, 3) of ``size`` (None: grey), ``cameras(t)`` the :class:`~animrecon.core.cameras.Cameras`
    (C, at the footage's size) at row t, vertices (T, N, 3) and keypoints (T, K, 3) world (either None)."""
    import cv2

    from animrecon.render.mesh import render_mesh

    C = len(names)
    cols, rows, (w, h) = layout(C, size, max_width)
    for t, number in enumerate(frames):
        cams = cameras(t)
        cams = cams.cropped([(0, 0, *size)] * len(cams), (w, h))  # the views' size in the video
        masks = None
        if vertices is not None:
            with torch.no_grad():
                V = torch.as_tensor(vertices[t], dtype=torch.float64)
                masks = (render_mesh(V, faces, cams, sigma=1e-3, buffers=True).face_index >= 0).numpy()
        points = None if keypoints is None else cams.project(torch.as_tensor(keypoints[t], dtype=torch.float64)).numpy()
        canvas = np.zeros((rows * h, cols * w, 3), np.uint8)
        for c in range(C):
            img = image(c, number)
            img = np.full((h, w, 3), 90, np.uint8) if img is None else cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA
                                                                                  if w < size[0] else cv2.INTER_LINEAR)
            r, q = divmod(c, cols)
            canvas[r * h:(r + 1) * h, q * w:(q + 1) * w] = _draw(img, None if masks is None else masks[c],
                                                                 None if points is None else points[c],
                                                                 f"{names[c]}  frame {int(number)}")
        yield canvas

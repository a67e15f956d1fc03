"""What a keypoint detector reports: noisy 2D keypoints with confidences.

Visible keypoints get Gaussian pixel noise; a fraction become gross outliers (anywhere in the
image); a fraction of left/right pairs are swapped; invisible keypoints are guessed near the
truth with a large error. The confidence falls with the error, as a detector's does.
"""

from __future__ import annotations

import numpy as np


def mirror_index(names: list[str]) -> np.ndarray:
    """Index of each keypoint's left/right twin (itself for midline keypoints)."""
    index = {n: i for i, n in enumerate(names)}
    out = np.arange(len(names))
    for i, n in enumerate(names):
        if n[:1] in "LR":
            twin = ("R" if n[0] == "L" else "L") + n[1:]
            out[i] = index.get(twin, i)
    return out


def observe_keypoints(uv: np.ndarray, visible: np.ndarray, image_size: np.ndarray, twins: np.ndarray,
                      rng: np.random.Generator, sigma: float = 1.5, outlier_rate: float = 0.02,
                      swap_rate: float = 0.02) -> dict:
    """uv (C, T, K, 2) true pixels, visible (C, T, K), image_size (C, 2) -> dict with
    ``xy`` (C, T, K, 2), ``likelihood`` (C, T, K), ``outlier`` and ``swapped`` (C, T, K) flags."""
    C, T, K, _ = uv.shape
    xy = uv + sigma * rng.standard_normal(uv.shape)
    hidden = ~visible
    xy[hidden] = uv[hidden] + 6 * sigma * rng.standard_normal((hidden.sum(), 2))
    outlier = rng.random((C, T, K)) < outlier_rate
    size = image_size[:, None, None, :].astype(float)
    xy = np.where(outlier[..., None], rng.random((C, T, K, 2)) * size, xy)
    swap = (rng.random((C, T, K)) < swap_rate) & (twins != np.arange(K))[None, None]
    swap = swap | swap[..., twins]  # swap both members of a pair
    xy = np.where(swap[..., None], xy[:, :, twins], xy)
    err = np.linalg.norm(xy - uv, axis=-1)
    conf = np.exp(-0.5 * (err / (3 * sigma)) ** 2) * np.where(visible, rng.uniform(0.85, 1.0, err.shape),
                                                              rng.uniform(0.1, 0.4, err.shape))
    conf = np.where(outlier, rng.uniform(0.05, 0.6, err.shape), conf)
    xy = np.clip(xy, 0, size - 1)
    return {"xy": xy, "likelihood": np.clip(conf, 0, 1), "outlier": outlier, "swapped": swap}

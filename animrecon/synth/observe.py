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


def observe_correspondences(vertex: np.ndarray, mirror: np.ndarray, neighbours: np.ndarray, rng: np.random.Generator,
                            part_of: np.ndarray | None = None, wrong_rate: float = 0.15, mirror_rate: float = 0.05,
                            drop_rate: float = 0.1, part_swap_rate: float = 0.1, blur_rate: float = 0.05
                            ) -> tuple[np.ndarray, np.ndarray]:
    """What a CSE model reports for true vertex maps (T, H, W) (-1: background): a share of
    pixels dropped, a share given a nearby vertex (one of ``neighbours`` (N, k) of the true
    one), a share its left/right twin (``mirror`` (N,)), the usual CSE confusion; confidences
    lower for the wrong ones, though not all below 0.5. Errors that do not average out over a
    frame's pixels, as a CSE model's do not: with ``part_of`` (N,) each vertex's part, a share
    ``part_swap_rate`` of each frame's parts that have a twin part (mostly other vertices'
    twins) seen whole as their twin (a leg taken for the other side's), as confidently as the
    right ones; a share ``blur_rate`` of the frames unsure (motion blur): every confidence
    halved, none above 0.5. Returns (vertex int32, confidence
    float16)."""
    on = vertex >= 0
    u = rng.random(vertex.shape)
    v = np.where(on, vertex, 0)
    near = neighbours[v, rng.integers(0, neighbours.shape[1], vertex.shape)]
    out = np.where(u < wrong_rate, near, v)
    out = np.where((u >= wrong_rate) & (u < wrong_rate + mirror_rate), mirror[v], out)
    if part_of is not None and part_swap_rate > 0:
        P = int(part_of.max()) + 1
        paired = np.bincount(part_of, part_of[mirror] != part_of, P) > 0.5 * np.bincount(part_of, minlength=P)
        swapped = (rng.random((vertex.shape[0], P)) < part_swap_rate) & paired  # (T, parts): a part with a twin part
        whole = np.take_along_axis(swapped, part_of[v].reshape(len(v), -1), axis=1).reshape(v.shape) & on
        out = np.where(whole, mirror[out], out)
    drop = rng.random(vertex.shape) < drop_rate
    out = np.where(on & ~drop, out, -1).astype(np.int32)
    conf = np.where(u < wrong_rate + mirror_rate, rng.uniform(0.1, 0.8, vertex.shape), rng.uniform(0.5, 1.0, vertex.shape))
    blurred = rng.random(vertex.shape[0]) < blur_rate
    conf = np.where(blurred[:, None, None], 0.5 * conf, conf)
    return out, np.where(out >= 0, conf, 0).astype(np.float16)


def observe_tracks(uv: np.ndarray, visible: np.ndarray, rng: np.random.Generator, drift_px: float = 0.25,
                   noise_px: float = 0.5, slip_rate: float = 0.05, flip_rate: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """What a point tracker reports for true tracks uv (T, P, 2) and visibility (T, P): a
    random-walk drift (``drift_px`` a frame) and jitter, a share of tracks that slip 5-15 px
    onto another surface from some frame on, and a share of visibility flags wrong."""
    T, P, _ = uv.shape
    drift = np.cumsum(drift_px * rng.standard_normal((T, P, 2)), axis=0)
    xy = uv + drift + noise_px * rng.standard_normal(uv.shape)
    slips = rng.random(P) < slip_rate
    start = rng.integers(1, max(T, 2), P)
    offset = rng.uniform(5, 15, P)[:, None] * _unit(rng.standard_normal((P, 2)))
    xy = xy + (slips[None, :, None] & (np.arange(T)[:, None, None] >= start[None, :, None])) * offset[None]
    vis = visible ^ (rng.random((T, P)) < flip_rate)
    return xy, vis


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)

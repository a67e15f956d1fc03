"""Binary and label masks as arrays: clean-up and conversion of loaded stacks (no files).

``cfg`` is any object with the fields of ``segment_import`` in the config.
"""

from __future__ import annotations

import numpy as np


def clean(mask: np.ndarray, cfg) -> np.ndarray:
    """Clean-up of one binary mask (H, W) bool: ``cfg.open_px`` / ``cfg.close_px`` iterations of
    opening / closing, then ``cfg.fill_holes`` and ``cfg.largest_component``."""
    from scipy import ndimage

    if cfg.open_px > 0:
        mask = ndimage.binary_opening(mask, iterations=cfg.open_px)
    if cfg.close_px > 0:
        mask = ndimage.binary_closing(mask, iterations=cfg.close_px)
    if cfg.fill_holes:
        mask = ndimage.binary_fill_holes(mask)
    if cfg.largest_component and mask.any():
        lab, n = ndimage.label(mask)
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        mask = lab == sizes.argmax()
    return mask



def to_masks(stack: np.ndarray, cfg, table: np.ndarray | None) -> np.ndarray:
    """A loaded mask stack (T, H, W[, channels]) as binary (over ``cfg.threshold`` when not 0/1)
    or, with ``cfg.labels``, label uint8 mapped through ``table`` (256,); cleaned by :func:`clean`
    as ``cfg`` says."""
    if stack.ndim == 4:
        stack = stack.max(axis=-1)
    if cfg.labels:
        stack = np.clip(stack, 0, 255).astype(np.uint8)
        if table is not None:
            stack = table[stack]
    else:
        stack = (stack > cfg.threshold if stack.max() > 1 else stack > 0).astype(np.uint8)
    if any((cfg.largest_component, cfg.fill_holes, cfg.open_px, cfg.close_px)):
        inside = stack > 0
        cleaned = np.stack([clean(m, cfg) for m in inside])
        stack = np.where(cleaned & inside, stack, np.where(cleaned, stack.max(initial=1), 0)).astype(np.uint8)
    return stack


def mask_points(labels: np.ndarray, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of a binary or label mask (H, W) as points: (P, 2) float (x, y: column, row)
    and their labels (P,). With ``n``, at most ``n`` drawn without replacement uniformly over
    the foreground, so each part gets points in proportion to its area (4D-Animal's N_s)."""
    rows, cols = np.nonzero(labels)
    if n is not None and len(rows) > n:
        pick = np.sort(rng.choice(len(rows), size=n, replace=False))
        rows, cols = rows[pick], cols[pick]
    return np.stack([cols, rows], axis=1).astype(np.float64), labels[rows, cols]

"""fit's picture: the loss of each stage and frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.fitting.multiview import TERMS


def losses_png(path: Path, stage1: list[float], switch1: int, frames: list[dict], terms: np.ndarray,
               weights: dict) -> None:
    """Stage I's loss, every frame's Stage II loss (from where rendering begins) and the
    weighted terms per frame."""
    from animrecon.plots import _pyplot, _save

    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(stage1, lw=1)
    axes[0].axvline(switch1, color="gray", ls="--", lw=0.8)
    axes[0].set(title="Stage I (shape): total loss", xlabel="iteration (dashed: rendering on)", yscale="log")
    for r in frames:
        h = r["history"][r["switch"]:]
        axes[1].plot(h, lw=0.6, alpha=0.6)
    axes[1].set(title="Stage II: loss per frame, all terms", xlabel="iteration after the keypoint warm-up",
                yscale="log")
    for i, k in enumerate(TERMS):
        if weights[k] > 0 and np.isfinite(terms[:, i]).any() and (terms[:, i] > 0).any():
            axes[2].plot(weights[k] * terms[:, i], label=k, lw=1)
    axes[2].set(title="Stage II: weighted terms at the end", xlabel="frame", yscale="log")
    axes[2].legend(fontsize=7)
    _save(fig, path, "fit: loss curves")

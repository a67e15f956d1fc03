"""clean-cloud's picture: the views before and after, side and top."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def report_png(path: Path, before: np.ndarray, after: np.ndarray, steps: list) -> None:
    from animrecon.plots import _pyplot, _save, draw_points

    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
    for row, (pts, what) in enumerate(((before, "before (all views, world)"), (after, "after"))):
        lo, hi = np.percentile(pts[:, 2], [1, 99]) if len(pts) else (0, 1)
        for ax, (i, j, view) in zip(axes[row], ((0, 2, "side: x, z"), (0, 1, "top: x, y"))):
            draw_points(ax, pts[:, [i, j]], pts[:, 2], vmin=lo, vmax=hi, bins=300)
            ax.set_title(f"{what}, {view}: {len(pts):,} points", fontsize=9)
    half = (len(steps) + 1) // 2
    text = "\n".join("; ".join(f"{name} {n:,}" for name, n in part) for part in (steps[:half], steps[half:]))
    _save(fig, path, f"clean-cloud, points after each step:\n{text}",
          margins=dict(left=0.05, right=0.98, bottom=0.05, top=0.86, wspace=0.15, hspace=0.25))

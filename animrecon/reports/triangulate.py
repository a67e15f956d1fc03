"""triangulate-bpst's picture: each keypoint's trajectory and its reprojection errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def report_png(path: Path, points: np.ndarray, err: np.ndarray, names: list[str], units: str) -> None:
    from animrecon.plots import _pyplot, _save

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.5), gridspec_kw={"width_ratios": [1.3, 1]})
    seen = [e[np.isfinite(e)] for e in err.T]  # NaN / inf where a keypoint was not triangulated
    med = [np.median(e) if len(e) else np.nan for e in seen]
    p90 = [np.percentile(e, 90) if len(e) else np.nan for e in seen]
    x = np.arange(len(names))
    axes[0].bar(x, p90, color="tab:orange", label="90th percentile")
    axes[0].bar(x, med, color="tab:blue", label="median")
    axes[0].set_xticks(x, names, rotation=90, fontsize=6)
    axes[0].set_ylabel("reprojection error (px)")
    axes[0].legend(fontsize=8)
    speed = np.linalg.norm(np.diff(points, axis=0), axis=-1)
    pick = np.argsort(-np.nan_to_num(np.nanmean(speed, axis=0)))[:4]
    for i, k in enumerate(pick):  # one colour per keypoint, one line style per axis
        for d, style in zip(range(3), ("-", "--", ":")):
            axes[1].plot(points[:, k, d] - np.nanmean(points[:, k, d]), style, lw=0.8, color=f"C{i}",
                         label=names[k] if d == 0 else None)
    axes[1].set_xlabel("frame")
    axes[1].set_ylabel(f"position - mean ({units}); x solid, y dashed, z dotted")
    axes[1].legend(fontsize=7)
    axes[1].set_title("trajectories of the fastest keypoints", fontsize=9)
    _save(fig, path, "triangulate-bpst")

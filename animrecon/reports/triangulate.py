"""triangulate-bpst's picture: each keypoint's trajectory and its reprojection errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.core.quality import median_p90
from animrecon.core.triangulation import FILLED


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


def quality(points: torch.Tensor, flags: torch.Tensor, err: torch.Tensor, conf: torch.Tensor,
            inliers: torch.Tensor) -> dict:
    """What a triangulation did: points triangulated (2+ inlier views), filled by the priors,
    left NaN; the reprojection error (px) of every detection and of the inliers."""
    seen = (conf > 0) & torch.isfinite(err)
    every = err[seen].cpu().numpy()
    inl = err[seen & inliers].cpu().numpy()
    median, p90 = median_p90(every)
    return {"triangulated": int((flags == 0).sum()), "filled": int((flags == FILLED).sum()),
            "missing": int((~torch.isfinite(points).all(-1)).sum()), "detections": int(seen.sum()),
            "all_median_px": median, "all_p90_px": p90, "inlier_median_px": median_p90(inl)[0],
            "inlier_share": float(len(inl) / max(len(every), 1))}


def summary_lines(summary: dict, robust: dict, n: int) -> list[str]:
    """What :func:`quality` found and the robust settings used, as lines for the console."""
    return [f"points: {summary['triangulated']} triangulated from 2+ views, {summary['filled']} filled from fewer by "
            f"the temporal and segment terms, {summary['missing']} left NaN (of {n})",
            f"reprojection of all {summary['detections']} detections: median {summary['all_median_px']:.2f} px, "
            f"90% {summary['all_p90_px']:.2f} px; of the RANSAC inliers ({summary['inlier_share']:.0%}): median "
            f"{summary['inlier_median_px']:.2f} px",
            f"detection noise {robust['noise_px']:.2f} px (from {robust['noise_from']}); RANSAC threshold "
            f"{robust['ransac_threshold_px']:.2f} px, robust kernel {robust['threshold_px']:.2f} px, lambda_t "
            f"{robust['lambda_t']:.3g} ({robust['lambda_from']})"]

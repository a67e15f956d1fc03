"""calibrate's picture (the cameras' layout around the triangulated points), table and summary."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.core.cameras import camera_centers


def layout_png(path: Path, R: np.ndarray, t: np.ndarray, names: list[str], points: np.ndarray,
               errors: dict | None, units: str, title: str = "calibrate") -> None:
    """The cameras and points in 3D and, with ``errors``, each camera's reprojection errors."""
    from animrecon.plots import _pyplot, _save

    plt = _pyplot()
    fig = plt.figure(figsize=(12, 5) if errors is not None else (6.5, 5.5))
    ax = fig.add_subplot(1, 2 if errors is not None else 1, 1, projection="3d")
    centres = camera_centers(torch.as_tensor(R), torch.as_tensor(t)).numpy()
    pts = points[np.isfinite(points).all(1)]
    if len(pts):
        sel = pts[:: max(1, len(pts) // 3000)]
        ax.scatter(sel[:, 0], sel[:, 1], sel[:, 2], s=0.5, c="0.6")
    scale = np.linalg.norm(centres - centres.mean(0), axis=1).mean() * 0.25
    for name, c, Rc in zip(names, centres, R):
        ax.scatter(*c, c="tab:red", s=20)
        for axis, col in zip(Rc, ("r", "g", "b")):
            ax.plot(*np.stack([c, c + scale * axis]).T, c=col, lw=1)
        ax.text(*c, f" {name}", fontsize=8)
    allp = np.vstack([centres, pts]) if len(pts) else centres
    mid, half = (allp.max(0) + allp.min(0)) / 2, (allp.max(0) - allp.min(0)).max() / 2 * 1.1
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))  # equal scales, so view directions look right
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    ax.set_zlabel(f"z ({units})")
    ax.set_title("camera layout (axes: x red, y green, z = view blue) and points", fontsize=9)
    if errors is None:
        _save(fig, path, title)
        return
    ax2 = fig.add_subplot(1, 2, 2)
    x = np.arange(len(names))
    ax2.bar(x, [errors[n]["p90_px"] for n in names], color="tab:orange", label="90th percentile")
    ax2.bar(x, [errors[n]["median_px"] for n in names], color="tab:blue", label="median")
    ax2.set_xticks(x, names)
    ax2.set_ylabel("reprojection error of confident detections (px)")
    ax2.legend(fontsize=8)
    _save(fig, path, "calibrate")


def print_table(title: str, cam_err: dict) -> None:
    """Per camera: its detections, noise, reprojection errors, consistency and triangulation angle."""
    from rich.table import Table

    from animrecon.console import out as stdout

    table = Table(title=title)
    for col in ("camera", "detections", "noise px", "median px", "90% px", "consistent", "angle deg", "status"):
        table.add_column(col)
    for n, e in cam_err.items():
        if not e["registered"]:
            table.add_row(n, str(e["detections"]), "", "", "", "", "", f"not registered: {e['why_not']}")
            continue
        table.add_row(n, str(e["detections"]), f"{e['noise_px']:.2f}", f"{e['median_px']:.2f}", f"{e['p90_px']:.2f}",
                      f"{e['inlier_share']:.0%}", f"{e['angle_deg']:.1f}",
                      "ok" if e["consistent"] else "[bold red]INCONSISTENT[/]")
    stdout.print(table)


def summary_text(used: int, frames: int, max_frames: int, thresholds: dict, gate: dict) -> str:
    """One paragraph: how much of the recording was calibrated, the thresholds, and what the
    quality gate measured (``gate`` as :func:`stages.calibrate.check` returns it)."""
    text = (f"{used} of {frames} frames calibrated ({used / frames:.0%} of the recording, calibrate.max_frames = "
            f"{max_frames}); RANSAC threshold {thresholds['threshold_px']:.2f} px, bundle adjustment "
            f"{thresholds['ba_threshold_px']:.2f} px; the quality gate triangulated {gate['frames']} frames' "
            f"detections, noise from {gate['noise_from']}; ")
    return text + (f"limb lengths vary by {gate['segment_spread']:.0%} over the frames (median of {gate['segments']} "
                   f"segments, {gate['segments_from']})" if gate["segments"] else
                   "no segments to check limb lengths on (set triangulate.skeleton or triangulate.segments)")

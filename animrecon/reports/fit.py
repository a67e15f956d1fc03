"""fit's pictures and meshes: the loss of each stage and frame, the fitted outline over each
shown frame's masks and RGB, a PLY per frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.core.sampling import evenly_spaced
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
    _save(fig, path, "fit: loss curves", margins=dict(left=0.045, right=0.99, bottom=0.14, top=0.83, wspace=0.2))


def report(project, fitter, cam, vertices, shape, overlay: dict,
           shown: list[int], cfg, rendered: np.ndarray, out: Path, numbers: np.ndarray) -> list[Path]:
    """Meshes per frame and the overlay PNGs of frames ``shown`` (rows; ``overlay``: row -> the
    observed masks and RGB, from :func:`io.views.fit_views`), titled with the recorded frame
    ``numbers`` of the rows; the overlay paths."""
    from animrecon.io.mesh import write_mesh
    from animrecon.plots import outline_overlay_png

    faces = fitter.template.faces.cpu().numpy()
    colors = shape.colors.clamp(0, 1).cpu().numpy()
    if cfg.write_meshes:
        for t in range(len(vertices)):
            write_mesh(project.path("meshes") / out.stem / f"frame_{t:04d}.ply", vertices[t].numpy(), faces, colors)
    names = cam.names("names")
    written = []
    for t in shown:
        mt, it = overlay.get(t, (np.zeros_like(rendered[:, t]), None))
        p = project.path("reports") / f"{out.stem}_overlay_{t:04d}.png"
        outline_overlay_png(p, it, mt, names, rendered[:, t].astype(float), title=f"fit: frame {numbers[t]}")
        written.append(p)
    return written


DOUBTFUL_DRAWN = 3  # doubtful frames drawn as overlays (the warning says how many)


def monocular_report(project, template, vertices, shape, views: dict, rendered: np.ndarray, camera: str,
                     overlays: int, history: list[float], terms: np.ndarray, weights: dict, out: Path,
                     held: np.ndarray, doubtful: np.ndarray) -> list[Path]:
    """``fit --monocular``'s pictures: a PLY per frame under ``meshes/<out>/``, the fitted
    outline over the camera's frame and mask (``rendered`` (T, H, W) of that camera) for
    ``overlays`` frames evenly spaced over the ``held``-out frames (those the fit predicts;
    without any, over all) and the first :data:`DOUBTFUL_DRAWN` ``doubtful`` ones, the titles saying which, and the
    loss curves; the overlay paths."""
    from animrecon.fitting.monocular import MILESTONES, MONO_TERMS
    from animrecon.io.mesh import write_mesh
    from animrecon.plots import _pyplot, _save, outline_overlay_png

    faces = template.faces.cpu().numpy()
    colors = shape.colors.clamp(0, 1).cpu().numpy()
    for t in range(len(vertices)):
        write_mesh(project.path("meshes") / out.stem / f"frame_{t:04d}.ply", vertices[t].numpy(), faces, colors)
    pick = held if len(held) else np.arange(len(vertices))
    shown = sorted({*pick[evenly_spaced(len(pick), max(1, overlays))].tolist(), *doubtful[:DOUBTFUL_DRAWN].tolist()}) if overlays else []
    written = []
    for t in shown:
        p = project.path("reports") / f"{out.stem}_overlay_{t:04d}.png"
        rgb = None if views["full_rgb"] is None else views["full_rgb"][t][None]
        outline_overlay_png(p, rgb, views["full_masks"][t][None], [camera], rendered[t][None].astype(float),
                            title=f"fit --monocular: {'held-out ' if t in held else 'doubtful ' if t in doubtful else ''}frame {views['numbers'][t]}")
        written.append(p)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    axes[0].plot(history, lw=0.8)
    for m in MILESTONES:
        axes[0].axvline(m * max(len(history), 1), color="gray", ls="--", lw=0.6)
    axes[0].set(title="total loss per step (dashed: the schedule's milestones)", xlabel="step", yscale="log")
    top = 0.0
    for i, k in enumerate(MONO_TERMS):
        col = terms[:, i]
        if weights.get(k, 0) > 0 and np.isfinite(col).any() and (col[np.isfinite(col)] > 0).any():
            axes[1].plot(np.asarray(views["numbers"]), weights[k] * col, label=k, lw=1)
            top = max(top, float(np.nanmax(weights[k] * col)))
    axes[1].set(title="weighted terms of each frame at the end", xlabel="frame", yscale="log")
    if top > 0:  # a term at zero on some frames (smoothness at the first) would stretch the axis to 1e-30
        axes[1].set_ylim(bottom=top * 1e-8)
    axes[1].legend(fontsize=7)
    _save(fig, project.path("reports") / f"{out.stem}_losses.png", "fit --monocular: loss curves",
          margins=dict(left=0.06, right=0.99, bottom=0.14, top=0.83, wspace=0.2))
    return written

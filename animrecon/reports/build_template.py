"""build-template's pictures: the intensity histogram and threshold, the template's parts, weights and keypoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.models.template import Template
from animrecon.project import Project


def histogram_png(path: Path, smoothed: np.ndarray, level: float, method: str, max_level: float) -> None:
    from animrecon.plots import _pyplot, _save

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    sample = smoothed.ravel()[:: max(1, smoothed.size // 2_000_000)]
    ax.hist(sample, bins=256, log=True, color="0.4")
    ax.axvline(level, color="tab:red", label=f"threshold {level:.4g} ({method})")
    if max_level > 0:
        ax.axvline(max_level, color="tab:orange", ls="--", label=f"max level {max_level:.4g}")
    ax.set(xlabel="intensity (denoised)", ylabel="voxels")
    ax.legend(fontsize=8)
    _save(fig, path, "build-template: intensity histogram and the threshold")


def report_pngs(project: Project, template: Template, stem: str) -> list[Path]:
    from matplotlib import colormaps

    from animrecon.core.kinematics import tree_levels
    from animrecon.plots import _pyplot, _save, draw_mesh

    V = template.vertices.numpy()
    F = template.faces.numpy()
    J = template.rest_transforms[:, :3, 3].numpy()
    P = template.parents.numpy()
    plt = _pyplot()
    skel = project.path("reports") / f"{stem}_skeleton.png"
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, view in zip(axes, ("side", "top")):
        draw_mesh(ax, V, F, np.full((len(V), 3), 0.85), view, J, P)
        ax.set_title(view, fontsize=9)
    _save(fig, skel, f"build-template: {template.num_bones} bones over the mesh ({len(V)} vertices)")
    W = template.weights.to_dense().numpy()
    # the bone carrying the most vertices, a bone at mid-depth of the tree and a leaf
    levels = tree_levels(template.parents)
    d = max(1, (len(levels) - 1) // 2)
    moves = W.max(0) > 0.5  # bones that own some skin (helper bones own none)
    leaves = [b for b in range(len(P)) if b not in set(P[moves].tolist()) and moves[b]]
    mid = [b for b in (levels[d].tolist() if d < len(levels) else []) if moves[b]]
    show = [int(np.argmax((W > 0.5).sum(0)))]
    for pool in (mid, leaves, leaves[::-1]):
        pick = next((b for b in pool if b not in show), None)
        if pick is not None:
            show.append(pick)
    weights = project.path("reports") / f"{stem}_weights.png"
    fig, axes = plt.subplots(2, len(show), figsize=(4 * len(show), 6.4), squeeze=False)
    cmap = colormaps["viridis"]
    for row, view in enumerate(("side", "top")):
        for ax, b in zip(axes[row], show):
            draw_mesh(ax, V, F, cmap(W[:, b])[:, :3], view)
            ax.set_title(f"{template.bone_names[b]} ({view}): weight 0 (dark) .. 1 (yellow)", fontsize=8)
    _save(fig, weights, "build-template: heat-diffusion skinning weights")
    return [skel, weights]

"""build-ssm's picture: the shape model's modes and quality curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


def report_png(path: Path, q: dict, model, template, summary: dict) -> None:
    """Compactness, generalization and specificity against the number of components, and the
    first two modes of variation (mean -/+ 3 sd, side view)."""
    from animrecon.plots import _pyplot, _save, draw_mesh

    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    u = summary["units"]
    c = q["components"]
    axes[0, 0].plot(c, 100 * q["compactness"], "o-", ms=3)
    axes[0, 0].set_ylabel("cumulative variance explained (%)")
    axes[0, 0].set_title("compactness", fontsize=9)
    g = q["generalization"]
    axes[0, 1].errorbar(np.arange(1, len(g) + 1), g, yerr=q["generalization_sd"], fmt="o-", ms=3, capsize=2)
    axes[0, 1].set_ylabel(f"left-out shape: mean vertex error ({u})")
    axes[0, 1].set_title("generalization (leave one out)", fontsize=9)
    axes[0, 2].plot(c, q["specificity"], "o-", ms=3)
    axes[0, 2].set_ylabel(f"sample to nearest training shape ({u})")
    axes[0, 2].set_title("specificity", fontsize=9)
    for ax in axes[0]:
        ax.set_xlabel("components")
    faces = template.faces.numpy()
    for k, ax in enumerate(axes[1]):
        if k < 2 and model.num_components > k:
            z = np.zeros(model.num_components)
            for sign, color in ((-3, (0.35, 0.55, 0.85)), (3, (0.85, 0.45, 0.35))):
                z[k] = sign
                V, _ = model.shape(torch.as_tensor(z))
                draw_mesh(ax, V.numpy(), faces, np.tile(color, (len(V), 1)), "top" if k else "side")
            ax.set_title(f"mode {k + 1}: mean -3 sd (blue) / +3 sd (red)", fontsize=9)
        else:
            ax.axis("off")
            lines = [f"{summary['shapes']} shapes, {summary['components']} components, "
                     f"{100 * summary['explained']:.1f}% of the variance"]
            if summary.get("pose_prior_poses"):
                lines.append(f"pose prior: {summary['pose_prior_poses']} poses")
            if summary.get("ssdr_frames"):
                lines.append(f"SSDR: {summary['ssdr_frames']} posed meshes, RMSE {summary['ssdr_rmse']:.3g} {u}")
                if "ssdr_dominant_bone_agreement_with_template" in summary:
                    lines.append("dominant bone as the template's: "
                                 f"{100 * summary['ssdr_dominant_bone_agreement_with_template']:.1f}% of vertices")
            ax.text(0, 0.5, "\n".join(lines), fontsize=9, va="center")
    _save(fig, path, f"build-ssm: leave-one-out generalization {summary['generalization'] or float('nan'):.3g} {u} "
                     f"with {summary['generalization_components']} components")

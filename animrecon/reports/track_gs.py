"""track-gs' pictures: the reference fit, overlays per frame, the tracked angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.fitting.track import Views
from animrecon.render.splats import Splats, render_splats


def _render(s: Splats, v: Views):
    s = s.to(dtype=torch.float32)
    with torch.no_grad():
        return render_splats(s, v.cameras, v.background, extras=False)


def reference_png(path: Path, ref: Splats, v: Views) -> None:
    from animrecon.plots import _pyplot, _save

    r = _render(ref, v)
    plt = _pyplot()
    C = len(v.cameras)
    fig, axes = plt.subplots(3, C, figsize=(2.6 * C, 6.2), squeeze=False)
    for c in range(C):
        for row, (img, title) in enumerate(((v.images[c], "view (masked)"), (r.rgb[c], "splats"),
                                            ((r.rgb[c] - v.images[c]).abs().mean(-1), "|difference|"))):
            ax = axes[row, c]
            ax.imshow(img.clamp(0, 1).cpu().numpy(), cmap="magma" if row == 2 else None, vmin=0, vmax=0.5 if row == 2 else 1)
            ax.set_title(f"camera {c}: {title}", fontsize=8)
            ax.axis("off")
    _save(fig, path, f"track-gs reference: {len(ref.means)} splats, mean |difference| "
                     f"{float((r.rgb - v.images).abs().mean()):.4f}")


def overlay_png(path: Path, s: Splats, v: Views, t: int) -> None:
    from animrecon.plots import _pyplot, _save

    r = _render(s, v)
    plt = _pyplot()
    C = len(v.cameras)
    fig, axes = plt.subplots(1, C, figsize=(3 * C, 3), squeeze=False)
    for c in range(C):
        blend = 0.5 * v.images[c] + 0.5 * r.rgb[c]
        ax = axes[0, c]
        ax.imshow(blend.clamp(0, 1).cpu().numpy())
        ax.contour(r.alpha[c].cpu().numpy(), levels=[0.5], colors="tab:cyan", linewidths=0.7)
        ax.set_title(f"camera {c}", fontsize=8)
        ax.axis("off")
    _save(fig, path, f"track-gs frame {t}: the rigged splats (cyan outline) over the view")


def angles_png(path: Path, q_deg: np.ndarray, init_deg: np.ndarray, names: list[str], tracked: np.ndarray,
               angular: np.ndarray, ref: int, units: str) -> None:
    from animrecon.plots import _pyplot, _save

    plt = _pyplot()
    idx = np.flatnonzero(tracked)
    moving = idx[np.argsort(-np.ptp(q_deg[:, idx], axis=0))][:12]  # the 12 that move most
    cols = 4
    rows = max(1, int(np.ceil(len(moving) / cols)))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.3 * rows), squeeze=False)
    for ax, d in zip(axes.ravel(), moving):
        ax.plot(init_deg[:, d], color="grey", lw=1, label="initial pose")
        ax.plot(q_deg[:, d], color="tab:blue", lw=1.2, label="track-gs")
        ax.axvline(ref, color="tab:orange", lw=0.6, ls="--")
        ax.set_title(names[d], fontsize=8)
        ax.set_ylabel("deg" if angular[d] else units, fontsize=7)
    for ax in axes.ravel()[len(moving):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    _save(fig, path, "track-gs: the tracked coordinates that move most (dashed: the reference frame)")

"""fit --points' picture: the fitted mesh over the cloud, the pose-normalised mesh, the loss."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def report_png(path: Path, cloud: np.ndarray, vertices: np.ndarray, neutral: np.ndarray, faces: np.ndarray,
               history: list[float], switch: int, terms: dict) -> None:
    """The fitted mesh (grey) over the cloud (coloured by its distance to the mesh), side and
    top; the normalised mesh; the loss curve."""
    from scipy.spatial import cKDTree

    from animrecon.plots import _pyplot, _save, draw_mesh, draw_points

    plt = _pyplot()
    dist = cKDTree(vertices).query(cloud)[0]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    cap = float(np.quantile(dist, 0.95)) or 1e-3
    for ax, (i, j, view) in zip(axes[0], ((0, 2, "side"), (0, 1, "top"))):
        draw_mesh(ax, vertices, faces, None, view)
        sc = draw_points(ax, cloud[:, [i, j]], np.minimum(dist, cap), cmap="magma", vmin=0, vmax=cap, bins=160)
        ax.set_xlim(*ax.get_xlim())
        ax.set_title(f"fit (grey) under the cloud, {view}", fontsize=9)
    fig.colorbar(sc, ax=axes[0, 1], shrink=0.8, label="cloud to mesh")
    draw_mesh(axes[1, 0], neutral, faces, None, "side")
    axes[1, 0].set_title("pose-normalised (theta = 0), side: what measure reads", fontsize=9)
    ax = axes[1, 1]
    ax.semilogy(history, lw=1)
    ax.axvline(switch, color="grey", ls="--", lw=0.8)
    ax.text(switch, max(history), " + E_data: its kernel narrows\n (fit_points.sigma_start), so the\n energy rises as it does",
            fontsize=7, va="top")
    ax.set_xlabel("iteration")
    ax.set_ylabel("total energy")
    ax.set_title("loss: " + ", ".join(f"{k} {float(v):.2g}" for k, v in terms.items()), fontsize=8)
    _save(fig, path, f"fit --points: median cloud-to-mesh distance {np.median(dist):.4g}, 95% {cap:.4g}",
          margins=dict(left=0.03, right=0.97, bottom=0.07, top=0.92, wspace=0.2, hspace=0.2))

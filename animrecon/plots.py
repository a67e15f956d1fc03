"""Pictures for reports (matplotlib, headless): a person would rather look than read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.io.artifact import atomic_path

# view name -> (screen x axis, screen y axis, viewing direction), world axes as vectors
VIEWS = {
    "side": (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])),
    "front": (np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), np.array([-1.0, 0, 0])),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, title: str = "", margins: dict | None = None) -> Path:
    """Title, lay out, write the PNG atomically, close. ``margins`` (subplots_adjust's
    fractions) fix the layout of a figure made on every run of a fast stage: tight_layout
    draws the figure an extra time (half a second for a 2x2 grid)."""
    if title:  # wrapped to the figure's width (a one-camera figure is narrow): about 8 px a character at 10 pt
        import textwrap

        fig.suptitle(textwrap.fill(title, max(30, int(fig.get_figwidth() * 110 / 8))), fontsize=10)
    if margins:
        fig.subplots_adjust(**margins)
    else:
        fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    _pyplot().close(fig)
    return Path(path)


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, view: str,
              joints: np.ndarray | None = None, parents: np.ndarray | None = None, px: int = 480) -> None:
    """Orthographic, flat-shaded mesh on ``ax``, drawn as an image ``px`` pixels along its
    longer side (:func:`raster_faces`: a z-buffer, back faces culled; 10^4 polygons handed to
    matplotlib take it a second to draw); the skeleton on top when ``joints`` (B, 3) and
    ``parents`` (B,) are given."""
    from matplotlib.collections import LineCollection

    sx, sy, d = VIEWS[view]
    tri = vertices[faces]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-20
    front = n @ d < 0
    light = -d + 0.4 * sy + 0.2 * sx
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n[front] @ light, 0, 1)
    base = (np.full((len(faces), 3), 0.7) if colors is None else colors[faces].mean(1))[front]
    pts = np.stack([vertices @ sx, vertices @ sy], axis=-1)
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.05 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    image = raster_faces(pts[faces[front]], (vertices @ d)[faces[front]], np.clip(base * shade[:, None], 0, 1),
                         lo, hi, px)
    ax.imshow(image, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), interpolation="nearest", zorder=1)
    if joints is not None and parents is not None:
        j2 = np.stack([joints @ sx, joints @ sy], axis=-1)
        segs = [(j2[p], j2[b]) for b, p in enumerate(parents) if p >= 0]
        ax.add_collection(LineCollection(segs, colors="tab:blue", linewidths=0.8))
        ax.scatter(j2[:, 0], j2[:, 1], s=3, c="tab:red", zorder=3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def raster_faces(tri2d: np.ndarray, depth: np.ndarray, colors: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 px: int) -> np.ndarray:
    """An RGBA image (H, W, 4) of triangles tri2d (F, 3, 2) with per-corner ``depth`` (F, 3;
    larger is further) and flat ``colors`` (F, 3) over the box ``lo``..``hi`` at ``px`` pixels
    along its longer side (row 0 at ``lo[1]``); transparent where no face is. Each face is
    sampled on a barycentric grid at most a pixel apart and the nearest sample of each pixel
    wins (a z-buffer); a pixel missed between covered ones takes their mean."""
    cell = float((hi - lo).max()) / px
    W, H = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
    uv = ((tri2d - lo) / cell).astype(np.float32)  # pixel units
    edge = np.linalg.norm(uv - np.roll(uv, 1, axis=1), axis=-1).max(1)
    steps = np.clip(np.ceil(edge).astype(int), 1, 256)  # samples at most a pixel apart
    ix, iy, z, face = [], [], [], []
    for k in np.unique(steps):
        sel = np.flatnonzero(steps == k)
        i, j = np.divmod(np.arange((k + 1) ** 2), k + 1)
        keep = i + j <= k
        bary = (np.stack([i[keep], j[keep], k - i[keep] - j[keep]], 1) / k).astype(np.float32)  # (S, 3)
        t = uv[sel]
        ix.append((t[:, :, 0] @ bary.T).ravel())
        iy.append((t[:, :, 1] @ bary.T).ravel())
        z.append((depth[sel].astype(np.float32) @ bary.T).ravel())
        face.append(np.repeat(sel, len(bary)))
    ix = np.clip(np.concatenate(ix).astype(np.int32), 0, W - 1)
    iy = np.clip(np.concatenate(iy).astype(np.int32), 0, H - 1)
    z, face = np.concatenate(z), np.concatenate(face)
    pixel = iy * W + ix
    order = np.lexsort((z, pixel))  # by pixel, nearest first
    first = order[np.r_[True, pixel[order][1:] != pixel[order][:-1]]]
    image = np.zeros((H * W, 4))
    image[pixel[first], :3] = colors[face[first]]
    image[pixel[first], 3] = 1.0
    image = image.reshape(H, W, 4)
    # a pixel the samples of a sliver missed, between covered ones, takes its neighbours' mean
    pad = np.pad(image, ((1, 1), (1, 1), (0, 0)))
    near = pad[:-2, 1:-1] + pad[2:, 1:-1] + pad[1:-1, :-2] + pad[1:-1, 2:]
    hole = (image[..., 3] == 0) & (near[..., 3] >= 3)
    image[hole] = near[hole] / near[hole, 3:4]
    return image


def draw_points(ax, points2d: np.ndarray, values: np.ndarray, cmap: str = "viridis", vmin=None, vmax=None,
                bins: int = 500, zorder: float = 2):
    """Many points (P, 2) as an image: each of ``bins`` cells along the longer side takes the
    mean of its points' ``values``, empty cells are transparent. Drawing 100,000 points costs
    what one image does (a scatter of them takes seconds); returns the image for a colour bar."""
    lo, hi = points2d.min(0), points2d.max(0)
    cell = max(float((hi - lo).max()) / bins, 1e-12)
    shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
    ij = np.minimum(((points2d - lo) / cell).astype(int), shape - 1)
    flat = ij[:, 1] * shape[0] + ij[:, 0]
    count = np.bincount(flat, minlength=shape.prod())
    total = np.bincount(flat, weights=values, minlength=shape.prod())
    with np.errstate(invalid="ignore", divide="ignore"):
        img = np.where(count > 0, total / count, np.nan).reshape(shape[1], shape[0])
    return ax.imshow(img, origin="lower", extent=(lo[0], lo[0] + shape[0] * cell, lo[1], lo[1] + shape[1] * cell),
                     cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest", zorder=zorder, aspect="equal")


def mesh_frames_png(path: Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None,
                    joints: np.ndarray | None = None, parents: np.ndarray | None = None,
                    views=("side", "top"), max_frames: int = 4, title: str = "") -> Path:
    """A grid of up to ``max_frames`` evenly spaced frames (columns) x ``views`` (rows).

    vertices (T, N, 3), faces (F, 3), colors (N, 3) in 0..1, joints (T, B, 3)."""
    from animrecon.core.sampling import evenly_spaced

    plt = _pyplot()
    T = len(vertices)
    frames = evenly_spaced(T, max_frames)
    fig, axes = plt.subplots(len(views), len(frames), figsize=(3.2 * len(frames), 2.6 * len(views)),
                             squeeze=False)
    for c, t in enumerate(frames):
        for r, view in enumerate(views):
            ax = axes[r, c]
            draw_mesh(ax, vertices[t], faces, colors, view,
                      None if joints is None else joints[t], parents)
            if r == 0:
                ax.set_title(f"frame {t}", fontsize=9)
            if c == 0:
                ax.set_ylabel(view, fontsize=9)
    return _save(fig, path, title)


def view_grid(n: int, H: int, W: int, cols: int = 3):
    """A figure with one axis per camera view (up to ``cols`` across), axes turned off:
    (figure, the first ``n`` axes)."""
    plt = _pyplot()
    cols = min(n, cols)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * H / W * rows + 0.5), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    return fig, list(axes.flat)[:n]


def contact_sheet_png(path: Path, rgb: np.ndarray, mask: np.ndarray, keypoints: np.ndarray,
                      visible: np.ndarray, camera_names: list[str], title: str = "") -> Path:
    """Every view side by side: image, silhouette outline, keypoints (visible: dot, hidden:
    cross). rgb (C, H, W, 3) uint8, mask (C, H, W), keypoints (C, K, 2), visible (C, K)."""
    C, H, W = mask.shape
    fig, axes = view_grid(C, H, W)
    for c, ax in enumerate(axes):
        ax.imshow(rgb[c], interpolation="nearest")
        if mask[c].any():
            ax.contour(mask[c].astype(float), levels=[0.5], colors="tab:cyan", linewidths=0.8)
        v = visible[c]
        ax.scatter(keypoints[c, v, 0], keypoints[c, v, 1], s=9, c="lime", edgecolors="black", linewidths=0.3)
        ax.scatter(keypoints[c, ~v, 0], keypoints[c, ~v, 1], s=12, c="red", marker="x", linewidths=0.8)
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_title(f"{camera_names[c]}: {int(v.sum())}/{len(v)} keypoints visible", fontsize=9)
    return _save(fig, path, title)


def skeleton_sheet_png(path: Path, people: list[tuple[str, str, np.ndarray]], edges: list[tuple[int, int]],
                       camera_names: list[str], size: tuple[int, int], title: str = "") -> Path:
    """Every view as a blank image of ``size`` (W, H) with each person's keypoints and limbs:
    ``people`` = (label, colour, keypoints (C, K, 2), NaN where not detected)."""
    W, H = size
    fig, axes = view_grid(len(camera_names), H, W)
    for c, ax in enumerate(axes):
        ax.axis("on")
        ax.set_xticks([])
        ax.set_yticks([])
        for label, colour, kp in people:
            xy = kp[c]
            for a, b in edges:
                ax.plot(xy[[a, b], 0], xy[[a, b], 1], c=colour, lw=1.2)
            ok = np.isfinite(xy).all(-1)
            ax.scatter(xy[ok, 0], xy[ok, 1], s=7, c=colour, label=f"{label} ({int(ok.sum())}/{len(ok)})")
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="lower right")
        ax.set_title(camera_names[c], fontsize=9)
    return _save(fig, path, title)


def outline_overlay_png(path: Path, rgb: np.ndarray | None, masks: np.ndarray, cams: list[str],
                        rendered: np.ndarray | None = None, title: str = "") -> Path:
    """One view per camera: the frame (or the mask when there is no frame) with the mask's
    outline (cyan) and, when given, a rendered silhouette's outline (red) and its IoU with
    the mask. rgb (C, H, W, 3) uint8 or None, masks (C, H, W), rendered (C, H, W) in 0..1."""
    fig, axes = view_grid(len(cams), *masks.shape[-2:])
    for c, ax in enumerate(axes):
        m = masks[c] > 0
        ax.imshow(rgb[c] if rgb is not None else m, cmap=None if rgb is not None else "gray")
        if m.any():
            ax.contour(m.astype(float), levels=[0.5], colors="tab:cyan", linewidths=0.8)
        label = f"{cams[c]}: mask {100 * m.mean():.1f}% of the image"
        if rendered is not None and (rendered[c] > 0.5).any():
            ax.contour(rendered[c], levels=[0.5], colors="tab:red", linewidths=0.6)
            r = rendered[c] > 0.5
            label += f", IoU with the render {(m & r).sum() / max((m | r).sum(), 1):.3f}"
        ax.set_title(label, fontsize=8)
    return _save(fig, path, f"{title}; outlines: mask (cyan)" + (", rendered mesh (red)" if rendered is not None else ""))

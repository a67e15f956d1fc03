"""``animrecon segment-import``: masks and RGB frames per camera -> ``masks.h5`` / ``frames.h5``.

Sources are matched to cameras by ``segment_import.cam_regex``; a folder holding one
sub-folder (or file) per camera expands to them. Masks are checked against the cameras'
image size (``cameras.h5`` when present) and the keypoints' frame range (``keypoints2d.h5``
when present); optionally cleaned (largest component, hole filling, opening, closing); label
masks are mapped to template parts by ``segment_import.part_map``. Writes a PNG with each
camera's first frame and its mask outline (``reports/segment_import.png``).

SAM itself is not run here: make masks with SAM / HQ-SAM (prompted by the 2D keypoints, as
BioMTBee does) and import them in any of the formats above.

With ``--pose`` (a pose artifact, e.g. ``truth/pose.h5`` of a synth project or a fit) and
``--cameras``, the overlay also shows the rendered silhouette of that pose's mesh, so that
masks, frames and calibration can be checked against each other at a glance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.keypoints2d import by_camera, natural_key
from animrecon.io.masks import MASK_FORMATS
from animrecon.project import Project

DEFAULT_MASKS, DEFAULT_FRAMES = Path("raw") / "masks", Path("raw") / "frames"


def per_camera(sources: list[Path], regex: str, fmt: str) -> dict[str, Path]:
    """Camera -> source; a folder that is not itself a source expands to its entries."""
    entries: list[Path] = []
    for s in sources:
        if not s.exists():
            raise AnimreconError(f"{s}: not found")
        if s.is_dir():
            try:
                MASK_FORMATS.resolve(s, fmt)
            except AnimreconError:
                entries += sorted(s.iterdir(), key=lambda p: natural_key(p.name))
                continue
        entries.append(s)
    return by_camera(entries, regex, "segment_import.cam_regex")


def clean(mask: np.ndarray, cfg) -> np.ndarray:
    """Clean-up of one binary mask (H, W) bool."""
    from scipy import ndimage

    if cfg.open_px > 0:
        mask = ndimage.binary_opening(mask, iterations=cfg.open_px)
    if cfg.close_px > 0:
        mask = ndimage.binary_closing(mask, iterations=cfg.close_px)
    if cfg.fill_holes:
        mask = ndimage.binary_fill_holes(mask)
    if cfg.largest_component and mask.any():
        lab, n = ndimage.label(mask)
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        mask = lab == sizes.argmax()
    return mask


def part_lookup(cfg, template_path: Path, source: str) -> np.ndarray | None:
    """Label value -> template part index (256,), from ``part_map`` entries 'value:part'."""
    if not cfg.part_map:
        return None
    from animrecon.io.template import read_template

    parts = read_template(template_path).part_names
    table = np.zeros(256, np.uint8)
    for i, entry in enumerate(cfg.part_map):
        value, _, part = str(entry).partition(":")
        if not value.strip().isdigit() or part not in parts:
            raise AnimreconError(f"{source}: segment_import.part_map[{i}] = {entry!r}: expected 'value:part' with a "
                                 f"part of {template_path.name} ({', '.join(parts)})")
        table[int(value)] = parts.index(part)
    return table


def stack_cameras(loaded: dict[str, tuple[np.ndarray, np.ndarray]], what: str) -> tuple[np.ndarray, np.ndarray]:
    """(frame numbers (T,), stack (C, T, ...)) over the union of frames; missing ones are 0."""
    frames = np.array(sorted(set().union(*(set(f.tolist()) for f, _ in loaded.values()))))
    shapes = {cam: s.shape[1:] for cam, (_, s) in loaded.items()}
    if len(set(shapes.values())) > 1:
        raise AnimreconError(f"{what}: cameras differ in image size: "
                             + ", ".join(f"{c} {s[1]}x{s[0]}" for c, s in shapes.items()))
    first = next(iter(loaded.values()))[1]
    out = np.zeros((len(loaded), len(frames)) + first.shape[1:], first.dtype)
    pos = {f: i for i, f in enumerate(frames)}
    for c, (f, s) in enumerate(loaded.values()):
        out[c, [pos[x] for x in f.tolist()]] = s
        if len(f) < len(frames):
            note(f"[yellow]note:[/] {list(loaded)[c]}: {what} for {len(f)} of {len(frames)} frames (the rest are empty)")
    return frames, out


def check_against(project: Project, cams: list[str], frames: np.ndarray, size: tuple[int, int], source: str) -> None:
    """Image size against cameras.h5 and frame range against keypoints2d.h5, when present."""
    cam_path = project.path("cameras.h5")
    if cam_path.exists():
        art = read_artifact(cam_path, "animrecon.cameras")
        names = art.names("names")
        for cam in cams:
            if cam in names:
                W, H = (int(v) for v in art["image_size"][names.index(cam)])
                if (W, H) != size:
                    raise AnimreconError(f"{source}: {cam} images are {size[0]}x{size[1]}, but {cam_path.name} "
                                         f"says image_size {W}x{H}")
    kp_path = project.path("keypoints2d.h5")
    if kp_path.exists():
        T = read_artifact(kp_path, "animrecon.keypoints2d")["keypoints"].shape[1]
        if frames.min() < 0 or frames.max() >= T:
            raise AnimreconError(f"{source}: frames {frames.min()}..{frames.max()} lie outside the "
                                 f"{T} frames of {kp_path.name}")


def rendered_outlines(project: Project, pose: Path, cameras: Path, template: Path, cams: list[str],
                      frame: int, size: tuple[int, int]) -> np.ndarray:
    """The silhouettes (C, H, W) of ``pose``'s mesh at ``frame``, rendered in ``cams``."""
    import torch

    from animrecon.io.template import read_template
    from animrecon.render.mesh import soft_silhouette

    p = read_artifact(project.path(pose), ("animrecon.pose",))
    cam = read_artifact(project.path(cameras), "animrecon.cameras")
    faces = read_template(project.path(template)).faces
    names = cam.names("names")
    missing = [c for c in cams if c not in names]
    if missing:
        raise AnimreconError(f"{project.path(cameras)}: no camera {', '.join(missing)}")
    idx = [names.index(c) for c in cams]
    T = p["vertices"].shape[0]
    if not 0 <= frame < T:
        raise AnimreconError(f"{project.path(pose)}: no frame {frame} (it has {T})")
    f = lambda k: torch.as_tensor(cam[k][idx])  # noqa: E731
    V = torch.as_tensor(p["vertices"][frame])
    return soft_silhouette(V, faces, f("K"), f("dist"), f("R"), f("t"), size, sigma=0.05).numpy()


def overlay_png(path: Path, frames_rgb: np.ndarray | None, masks: np.ndarray, cams: list[str],
                rendered: np.ndarray | None = None) -> None:
    from animrecon.plots import _save, view_grid

    fig, axes = view_grid(len(cams), *masks.shape[-2:])
    for c, ax in enumerate(axes):
        ax.imshow(frames_rgb[c, 0] if frames_rgb is not None else masks[c, 0] > 0, cmap=None if frames_rgb is not None else "gray")
        if (masks[c, 0] > 0).any():
            ax.contour((masks[c, 0] > 0).astype(float), levels=[0.5], colors="tab:cyan", linewidths=0.8)
        title = f"{cams[c]}: mask {100 * (masks[c, 0] > 0).mean():.1f}% of the image"
        if rendered is not None and (rendered[c] > 0.5).any():
            ax.contour(rendered[c], levels=[0.5], colors="tab:red", linewidths=0.6)
            m, r = masks[c, 0] > 0, rendered[c] > 0.5
            title += f", IoU with the render {(m & r).sum() / max((m | r).sum(), 1):.3f}"
        ax.set_title(title, fontsize=8)
    _save(fig, path, "segment-import: first frame; outlines: mask (cyan)" + (", rendered mesh (red)" if rendered is not None else ""))


def run(project: Project, masks: list[Path] | None = None, frames: list[Path] | None = None,
        out: Path = Path("masks.h5"), frames_out: Path = Path("frames.h5"), fmt: str | None = None,
        template: Path = Path("template.h5"), pose: Path | None = None, cameras: Path = Path("cameras.h5")) -> Path | None:
    cfg = project.config("segment_import", format=fmt)
    mask_src = per_camera([project.path(m) for m in (masks or [DEFAULT_MASKS])], cfg.cam_regex, cfg.format)
    frame_dirs = frames if frames is not None else ([DEFAULT_FRAMES] if project.path(DEFAULT_FRAMES).exists() else [])
    frame_src = per_camera([project.path(f) for f in frame_dirs], cfg.cam_regex, "auto") if frame_dirs else {}
    out, frames_out = project.path(out), project.path(frames_out)
    inputs = {f"masks/{c}": p for c, p in mask_src.items()} | {f"frames/{c}": p for c, p in frame_src.items()}
    if cfg.part_map:
        inputs["template"] = project.path(template)
    text = project.config_text(cfg)
    key = project.start_stage("segment-import", text, inputs, [out] + ([frames_out] if frame_src else []))
    if key is None:
        return None
    table = part_lookup(cfg, project.path(template), str(project.config_file))
    loaded = {}
    for cam, src in mask_src.items():
        f, stack = MASK_FORMATS.load(src, cfg.format)
        if stack.ndim == 4:
            stack = stack.max(axis=-1)
        if cfg.labels:
            stack = np.clip(stack, 0, 255).astype(np.uint8)
            if table is not None:
                stack = table[stack]
        else:
            stack = (stack > cfg.threshold if stack.max() > 1 else stack > 0).astype(np.uint8)
        if any((cfg.largest_component, cfg.fill_holes, cfg.open_px, cfg.close_px)):
            inside = stack > 0
            cleaned = np.stack([clean(m, cfg) for m in inside])
            stack = np.where(cleaned & inside, stack, np.where(cleaned, stack.max(initial=1), 0)).astype(np.uint8)
        loaded[cam] = (np.asarray(f), stack)
    index, M = stack_cameras(loaded, "masks")
    cams = list(loaded)
    check_against(project, cams, index, (M.shape[-1], M.shape[-2]), str(next(iter(mask_src.values())).parent))
    H, W = M.shape[-2:]
    # the overlay's render first: a bad --pose or --cameras must fail before anything is written
    rendered = rendered_outlines(project, pose, cameras, template, cams, int(index[0]), (W, H)) if pose else None
    write_artifact(out, "animrecon.masks", {"masks": M, "camera_names": np.array(cams, dtype=object), "frames": index},
                   units="px", config=text, inputs=inputs, stage_key=key, chunks={"masks": (1, 1, H, W)})
    rgb = None
    if frame_src:
        missing = [c for c in cams if c not in frame_src]
        if missing:
            raise AnimreconError(f"{frame_dirs[0]}: no frames for {', '.join(missing)}")
        got = {c: MASK_FORMATS.load(frame_src[c], "auto", color=True) for c in cams}
        f_index, rgb = stack_cameras(got, "frames")
        if rgb.ndim != 5:
            raise AnimreconError(f"{frame_dirs[0]}: frames are not RGB images")
        if rgb.shape[2:4] != (H, W):
            raise AnimreconError(f"{frame_dirs[0]}: frames are {rgb.shape[3]}x{rgb.shape[2]}, masks {W}x{H}")
        write_artifact(frames_out, "animrecon.frames", {"frames": rgb, "camera_names": np.array(cams, dtype=object),
                       "frame_index": f_index}, units="px", config=text, inputs=inputs, stage_key=key,
                       chunks={"frames": (1, 1, H, W, 3)})
        rgb = rgb[:, np.searchsorted(f_index, index[:1])]
    overlay_png(project.path("reports") / "segment_import.png", rgb, M[:, :1], cams, rendered)
    note(f"[green]wrote[/] {out}" + (f", {frames_out}" if frame_src else "") + f": {len(cams)} cameras, "
         f"{len(index)} frames, {W}x{H}; reports/segment_import.png")
    return out

"""``animrecon segment-import``: masks and RGB frames per camera -> ``masks.h5`` / ``frames.h5``.

Sources are matched to cameras by ``segment_import.cam_regex``; a folder holding one
sub-folder (or file) per camera expands to them. Masks are checked against the cameras'
image size (``cameras.h5`` when present) and the keypoints' frame range (``keypoints2d.h5``
when present); optionally cleaned (largest component, hole filling, opening, closing); label
masks are mapped to template parts by ``segment_import.part_map``. Writes a PNG with each
camera's first frame and its mask outline (``reports/segment_import.png``).

Masks made elsewhere (SAM / HQ-SAM, Cutie, XMem, a labelling tool) are imported in any of the
formats above. With ``--sam CHECKPOINT`` and HQ-SAM (``segment_anything_hq``) or SAM
(``segment_anything``) installed locally with its weights (optional, never required), the masks
are made here instead: SAM prompted per view and frame by the confident 2D keypoints and their
bounding box, as BioMTBee does.

With ``--pose`` (a pose artifact, e.g. ``truth/pose.h5`` of a synth project or a fit) and
``--cameras``, the overlay also shows the rendered silhouette of that pose's mesh, so that
masks, frames and calibration can be checked against each other at a glance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note, warn, wrote
from animrecon.core.masks import to_masks
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.keypoints2d import by_camera, natural_key
from animrecon.io.masks import MASK_FORMATS, part_lookup, shared_categories
from animrecon.plots import outline_overlay_png
from animrecon.project import Project, writes
from animrecon.reports.segment_import import rendered_outlines
from animrecon.segmentation import load_sam, sam_backend, sam_masks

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


def check_against(project: Project, cams: list[str], frames: np.ndarray, size: tuple[int, int],
                  source: str) -> list[str]:
    """Image size against cameras.h5 and frame range against keypoints2d.h5, when present;
    the project's cameras (those of cameras.h5, else of keypoints2d.h5, else none)."""
    known_cams: list[str] = []
    cam_path = project.path("cameras.h5")
    if cam_path.exists():
        art = read_artifact(cam_path, "animrecon.cameras")
        names = known_cams = art.names("names")
        for cam in cams:
            if cam in names:
                W, H = (int(v) for v in art["image_size"][names.index(cam)])
                if (W, H) != size:
                    raise AnimreconError(f"{source}: {cam} images are {size[0]}x{size[1]}, but {cam_path.name} "
                                         f"says image_size {W}x{H}")
    kp_path = project.path("keypoints2d.h5")
    if kp_path.exists():
        kp = read_artifact(kp_path, "animrecon.keypoints2d")
        known = kp["frames"] if "frames" in kp else np.arange(kp["keypoints"].shape[1])
        if frames.min() < known.min() or frames.max() > known.max():
            raise AnimreconError(f"{source}: frames {frames.min()}..{frames.max()} lie outside the frames "
                                 f"{known.min()}..{known.max()} of {kp_path.name}")
        known_cams = known_cams or kp.names("camera_names")
    return known_cams


def warn_of_gaps(known: list[str], masks: dict[str, np.ndarray], source: str) -> None:
    """Say which of the project's cameras ``known`` got no masks, and which got only empty
    ones: fit and track-gs would see no animal there."""
    missing = [c for c in known if c not in masks]
    if missing:
        warn(f"{source}: no masks for camera {', '.join(missing)} (the project's cameras: {', '.join(known)}); "
             "fit and track-gs need a mask for every camera")
    for cam, m in masks.items():
        if not m.any():
            warn(f"{source}: every mask of camera {cam} is empty ({len(m)} frames): check the segmenter's output "
                 "for this camera")


def load_frames(frame_src: dict[str, Path], cams: list[str], where: str) -> tuple[np.ndarray, np.ndarray]:
    """(frame numbers (T,), RGB (C, T, H, W, 3) uint8) of ``cams``."""
    missing = [c for c in cams if c not in frame_src]
    if missing:
        raise AnimreconError(f"{where}: no frames for {', '.join(missing)}")
    f_index, rgb = stack_cameras({c: MASK_FORMATS.load(frame_src[c], "auto", color=True) for c in cams}, "frames")
    if rgb.ndim != 5:
        raise AnimreconError(f"{where}: frames are not RGB images")
    return f_index, rgb


def sources(project: Project, cfg, masks: list[Path] | None, frames: list[Path] | None, sam: Path | None):
    """(mask source per camera, the frame folders given, frame source per camera), the
    defaults (raw/masks, raw/frames) where none are given; one-line errors for what cannot go
    together or is missing."""
    if sam is not None and masks:
        raise AnimreconError("segment-import: give mask sources or --sam, not both")
    if sam is None and not masks and not project.path(DEFAULT_MASKS).exists():
        raise AnimreconError(f"{project.path(DEFAULT_MASKS)}: not found; give the masks your segmenter exported "
                             "(`animrecon segment-import MASKS`: a PNG/JPG folder per camera, COCO RLE JSON, NumPy/"
                             "HDF5 stacks or mask videos), or --sam CHECKPOINT with a local SAM / HQ-SAM install")
    mask_src = {} if sam else per_camera([project.path(m) for m in (masks or [DEFAULT_MASKS])], cfg.cam_regex, cfg.format)
    frame_dirs = frames if frames is not None else ([DEFAULT_FRAMES] if project.path(DEFAULT_FRAMES).exists() else [])
    frame_src = per_camera([project.path(f) for f in frame_dirs], cfg.cam_regex, "auto") if frame_dirs else {}
    if sam and not frame_src:
        raise AnimreconError(f"--sam: SAM segments the RGB frames, and {project.path(DEFAULT_FRAMES)} is not there "
                             "(give --frames)")
    return mask_src, frame_dirs, frame_src


@writes
def run(project: Project, masks: list[Path] | None = None, frames: list[Path] | None = None,
        out: Path = Path("masks.h5"), frames_out: Path = Path("frames.h5"), fmt: str | None = None,
        template: Path = Path("template.h5"), pose: Path | None = None, cameras: Path = Path("cameras.h5"),
        sam: Path | None = None, keypoints: Path = Path("keypoints2d.h5")) -> Path | None:
    """Reads the ``masks`` (or makes them with ``sam``) and the RGB ``frames`` per camera,
    checked against ``cameras`` and ``keypoints`` when present; writes ``out``
    (``animrecon.masks``), ``frames_out`` (``animrecon.frames``) and
    ``reports/segment_import.png`` (with ``pose``, its rendered silhouette too). None when up
    to date."""
    cfg = project.config("segment_import", format=fmt)
    mask_src, frame_dirs, frame_src = sources(project, cfg, masks, frames, sam)
    backend = sam_backend(project.path(sam), cfg.sam_model) if sam else None
    out, frames_out = project.path(out), project.path(frames_out)
    inputs = {f"masks/{c}": p for c, p in mask_src.items()} | {f"frames/{c}": p for c, p in frame_src.items()}
    if sam:
        from animrecon.stages.import_keypoints import ensure_keypoints

        inputs |= {"sam": project.path(sam), "keypoints": ensure_keypoints(project, keypoints)}
    if cfg.part_map or (cfg.labels and project.path(template).exists()):
        inputs["template"] = project.path(template)
    text = project.config_text(cfg)
    key = project.start_stage("segment-import", text, inputs, [out] + ([frames_out] if frame_src else []))
    if key is None:
        return None
    formats = {cam: MASK_FORMATS.resolve(src, cfg.format) for cam, src in mask_src.items()}
    table, said = part_lookup(cfg, project.path(template), str(project.config_file),
                              shared_categories(cfg, mask_src, formats))
    if said:
        note(said)
    where = str(project.path(frame_dirs[0])) if frame_dirs else ""
    rgb = f_index = None
    if sam:
        cams = list(frame_src)
        f_index, rgb = load_frames(frame_src, cams, where)
        predictor = load_sam(backend, project.path(sam), project.device())
        raw = sam_masks(predictor, rgb, f_index, read_artifact(inputs["keypoints"], "animrecon.keypoints2d"), cams,
                        cfg, str(inputs["keypoints"]))
        source = str(project.path(sam))
    else:
        raw = {cam: formats[cam].load(src, **({"min_score": cfg.min_score} if formats[cam].name == "coco-rle" else {}))
               for cam, src in mask_src.items()}
        source = str(next(iter(mask_src.values())).parent)
    loaded = {cam: (np.asarray(f), to_masks(stack, cfg, table)) for cam, (f, stack) in raw.items()}
    index, M = stack_cameras(loaded, "masks")
    cams = list(loaded)
    H, W = M.shape[-2:]
    known = check_against(project, cams, index, (W, H), source)
    warn_of_gaps([c for c in known if c in loaded or c not in frame_src], {c: m for c, (_, m) in loaded.items()},
                 source)  # (a camera with frames but no masks: said below)
    frame_cams = cams + [c for c in frame_src if c not in loaded]  # frames without masks are kept too
    if len(frame_cams) > len(cams):
        warn(f"{source}: no masks for camera {', '.join(frame_cams[len(cams):])}, which has frames in {where}: its "
             f"frames are kept in {frames_out.name}, but fit's mask term needs masks for every camera it fits")
    if frame_src and rgb is None:
        f_index, rgb = load_frames(frame_src, frame_cams, where)
    if rgb is not None and rgb.shape[2:4] != (H, W):
        raise AnimreconError(f"{where}: frames are {rgb.shape[3]}x{rgb.shape[2]}, masks {W}x{H}")
    # the overlay's render before any write: a bad --pose or --cameras must fail first
    rendered = rendered_outlines(project, pose, cameras, template, cams, int(index[0]), (W, H)) if pose else None
    write_artifact(out, "animrecon.masks", {"masks": M, "camera_names": np.array(cams, dtype=object), "frames": index},
                   units="px", config=text, inputs=inputs, stage_key=key, chunks={"masks": (1, 1, H, W)})
    if rgb is not None:
        write_artifact(frames_out, "animrecon.frames", {"frames": rgb, "camera_names": np.array(frame_cams, dtype=object),
                       "frame_index": f_index}, units="px", config=text, inputs=inputs, stage_key=key,
                       chunks={"frames": (1, 1, H, W, 3)})
        rgb = rgb[: len(cams), np.searchsorted(f_index, index[:1])]
    outline_overlay_png(project.path("reports") / "segment_import.png", rgb[:, 0] if rgb is not None else None,
                        M[:, 0], cams, rendered, title="segment-import: first frame")
    wrote(f"{out}" + (f", {frames_out}" if frame_src else "") + f": {len(cams)} cameras, "
         f"{len(index)} frames, {W}x{H}" + (" (SAM, prompted by the 2D keypoints)" if sam else "")
         + "; reports/segment_import.png")
    return out

"""What the image fitters compare against: masks, RGB frames and part labels per camera and
frame, read from segment-import's artifacts in the cameras' order and by frame number.

:func:`fit_views` serves ``fit`` (resized whole images; the renderer applies the lens
distortion; a frame without a mask gets weight 0); :func:`track_views` serves ``track-gs``
(undistorted, each view cropped around its mask, every frame required). Both read through
:func:`camera_stack`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.core.cameras import Cameras
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact


def by_frame(art_frames: np.ndarray, wanted) -> np.ndarray:
    """Column of each wanted frame number (an array, or T for 0 .. T-1) in an artifact's frame
    numbers, -1 where absent."""
    wanted = np.arange(wanted) if np.isscalar(wanted) else np.asarray(wanted)
    pos = {int(f): i for i, f in enumerate(art_frames)}
    return np.array([pos.get(int(t), -1) for t in wanted], dtype=np.int64)


def camera_stack(path: Path, schema: str, key: str, names: list[str], numbers: np.ndarray,
                 also: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Dataset ``key`` of the artifact at ``path`` for the cameras ``names`` (in that order) and
    the frame numbers ``numbers``: (C, T, ...) (frames it lacks: its first, flagged) and each
    frame's column (T,) (-1: absent). ``also``: more words for the missing-camera error."""
    art = read_artifact(path, schema)
    have = art.names("camera_names")
    missing = [c for c in names if c not in have]
    if missing:
        raise AnimreconError(f"{path}: camera_names has no {', '.join(missing)}{also}")
    col = by_frame(art["frame_index"] if schema == "animrecon.frames" else art["frames"], numbers)
    return art[key][[have.index(c) for c in names]][:, np.maximum(col, 0)], col


def resize_stack(stack: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Area-averaged resize of (..., H, W[, 3]) images to size (W, H), as float32 in 0..1."""
    import cv2

    lead = stack.shape[:2]
    flat = stack.reshape(-1, *stack.shape[2:]).astype(np.float32)
    if flat.max(initial=0) > 1:
        flat = flat / 255.0
    if flat.shape[1:3] == (size[1], size[0]):
        return flat.reshape(*lead, *flat.shape[1:])
    out = np.stack([cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in flat])
    return out.reshape(*lead, *out.shape[1:])


def crop_resized(image: np.ndarray, box: tuple[int, int, int, int], size: tuple[int, int], fill: float,
                 labels: bool = False) -> np.ndarray:
    """The pixels of ``box`` (x0, y0, w, h; it may leave the image, padded with ``fill``)
    resized to ``size`` (W, H): area-averaged when shrinking, bilinear when growing; nearest
    for ``labels``."""
    import cv2

    x0, y0, w, h = box
    H, W = image.shape[:2]
    pad = max(0, -x0, -y0, x0 + w - W, y0 + h - H)
    if pad:
        image = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=[fill] * 3)
    window = image[y0 + pad:y0 + pad + h, x0 + pad:x0 + pad + w]
    how = cv2.INTER_NEAREST if labels else cv2.INTER_AREA if w >= size[0] else cv2.INTER_LINEAR
    return cv2.resize(window, size, interpolation=how)


def fit_views(cam, masks_path: Path, frames_path: Path | None, numbers: np.ndarray, size: tuple[int, int],
              shown: list[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, tuple, dict]:
    """For ``fit``: masks (C, T, h, w), view weights (C, T), images (C, T, h, w, 3) from
    ``frames_path`` (None: none), the background colour, and for the overlay frames ``shown``:
    frame -> (full-size masks (C, H, W), RGB (C, H, W, 3) or None)."""
    names = cam.names("names")
    raw, col = camera_stack(masks_path, "animrecon.masks", "masks", names, numbers,
                            f" (the cameras of {cam.path.name}: {', '.join(names)})")
    W, H = (int(v) for v in cam["image_size"][0])
    if raw.shape[-2:] != (H, W):
        raise AnimreconError(f"{masks_path}: masks are {raw.shape[-1]}x{raw.shape[-2]}, "
                             f"{cam.path.name} says image_size {W}x{H}")
    raw = raw > 0
    masks = resize_stack(raw.astype(np.float32), size)
    weight = np.broadcast_to((col >= 0)[None], (len(names), len(numbers))).astype(np.float64)
    images, background = None, (1.0, 1.0, 1.0)
    overlay = {t: [raw[:, t] if col[t] >= 0 else np.zeros_like(raw[:, t]), None] for t in shown}
    if frames_path is not None:
        rgb, fcol = camera_stack(frames_path, "animrecon.frames", "frames", names, numbers)
        outside = rgb[~raw]
        if len(outside):
            background = tuple(float(v) for v in np.median(outside.reshape(-1, 3), 0) / 255.0)
        images = torch.as_tensor(resize_stack(rgb, size), dtype=torch.float64)
        weight = weight * (fcol >= 0)[None]
        for t in shown:
            overlay[t][1] = rgb[:, t] if fcol[t] >= 0 else None
    return torch.as_tensor(masks, dtype=torch.float64), torch.as_tensor(weight), images, background, overlay


def track_views(cameras: Cameras, masks_path: Path, frames_path: Path, size: tuple[int, int], frames: np.ndarray,
                crop: float = 0.0, parts_path: Path | None = None, num_parts: int = 0) -> tuple:
    """For ``track-gs``: undistorted views of ``frames`` at the render size (W, H): images
    (T, C, H, W, 3) masked onto white, masks (T, C, H, W), each frame's cameras of them (T
    :class:`Cameras`, undistorted and cropped), and with ``parts_path`` part labels
    (T, C, H, W) (else None). With ``crop`` > 0 each view is the box around its mask grown by
    that share (so the animal, not the room, fills the render, however far it walks), else
    the whole frame. Raises if a frame has no mask or image in some camera, or a label is not
    one of the ``num_parts`` parts."""
    import cv2

    from animrecon.core.cameras import crop_box

    names = cameras.names
    out = {}
    sources = [("masks", masks_path, "masks", "animrecon.masks"), ("frames", frames_path, "frames", "animrecon.frames")]
    if parts_path is not None:
        sources.append(("parts", parts_path, "masks", "animrecon.masks"))
    for what, path, key, schema in sources:
        out[what], col = camera_stack(path, schema, key, names, frames)  # (C, T, H, W[, 3])
        if (col < 0).any():
            raise AnimreconError(f"{path}: dataset '{key}' has no frame {int(frames[np.argmax(col < 0)])} "
                                 f"(track-gs needs {what} for every tracked frame)")
        if out[what].shape[2:4] != out["masks"].shape[2:4]:
            raise AnimreconError(f"{path}: dataset '{key}' is {out[what].shape[3]}x{out[what].shape[2]} px, "
                                 f"{masks_path.name} {out['masks'].shape[3]}x{out['masks'].shape[2]}")
        if what == "parts" and out[what].max(initial=0) >= num_parts:
            raise AnimreconError(f"{path}: dataset 'masks' has part label {int(out[what].max())}; the model has "
                                 f"{num_parts - 1} parts (segment-import's part_map names them)")
    C, T = out["masks"].shape[:2]
    ims = np.zeros((T, C, size[1], size[0], 3), np.float32)
    ms = np.zeros((T, C, size[1], size[0]), np.float32)
    boxes = np.zeros((T, C, 4), np.int64)
    labels = np.zeros((T, C, size[1], size[0]), np.int64) if parts_path is not None else None
    H, W = out["masks"].shape[2:4]
    wrong = [n for n, s in zip(names, cameras.image_size.tolist()) if tuple(s) != (W, H)]
    if wrong:
        raise AnimreconError(f"{masks_path}: masks are {W}x{H} px, the cameras' image_size of {', '.join(wrong)} is not")
    for c, (mx, my) in enumerate(cameras.undistort_maps()):  # cv2.undistort's own maps, once per camera
        for t in range(T):
            m = cv2.remap((out["masks"][c, t] > 0).astype(np.float32), mx, my, cv2.INTER_LINEAR)
            im = cv2.remap(out["frames"][c, t], mx, my, cv2.INTER_LINEAR).astype(np.float32) / 255.0
            box = crop_box(m > 0.5, size[0] / size[1], crop) if crop > 0 else None
            box = box or (0, 0, W, H)
            ms[t, c] = crop_resized(m, box, size, 0.0)
            ims[t, c] = crop_resized(im, box, size, 1.0)
            boxes[t, c] = box
            if labels is not None:
                lab = cv2.remap(out["parts"][c, t].astype(np.float32), mx, my, cv2.INTER_NEAREST)
                labels[t, c] = crop_resized(lab, box, size, 0.0, labels=True).round()
    ims = ims * ms[..., None] + (1 - ms[..., None])
    flat = cameras.undistorted()
    return torch.as_tensor(ims), torch.as_tensor(ms), [flat.cropped(b.tolist(), size) for b in boxes], \
        None if labels is None else torch.as_tensor(labels)


def _to_render(xy: np.ndarray, full: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """Pixels of the full image in the resized one (pixel centres at integers, as
    :func:`animrecon.core.cameras.crop_intrinsics` maps them)."""
    s = np.array([size[0] / full[0], size[1] / full[1]])
    return (xy + 0.5) * s - 0.5


def monocular_views(camera: str, full: tuple[int, int], masks_path: Path, frames_path: Path | None,
                    corr_path: Path | None, tracks_path: Path | None, size: tuple[int, int],
                    frame_limit: int | None = None, parts_path: Path | None = None, num_parts: int = 0,
                    only: np.ndarray | None = None) -> dict:
    """For ``fit --monocular``, one camera's cues at the render ``size`` (W, H), by the masks'
    frame numbers: ``numbers`` (T,), ``masks`` (T, h, w) in 0..1 and ``full_masks`` (T, H, W)
    bool, ``images`` (T, h, w, 3) in 0..1 and ``full_rgb`` (T, H, W, 3) uint8 or None, the
    ``background`` colour, ``corr`` (pixels (T, P, 2), vertices (T, P), confidences (T, P)) and
    ``tracks`` (positions (N, T, 2), visibility (N, T)) or None, and ``parts`` (T, h, w) uint8
    template part labels (segment-import's part_map; a frame without part masks takes the
    frame before's, as 4D-Animal does) or None; ``unposed``, how many frames ``only`` left out.
    A cue file whose frames share none with the masks is an error; frames it lacks have no cue
    there. ``only``: the frame numbers to keep (a moving camera's posed frames), then the first
    ``frame_limit`` of them."""
    art = read_artifact(masks_path, "animrecon.masks")
    numbers = np.asarray(art["frames"], np.int64)
    rows = np.arange(len(numbers)) if only is None else np.flatnonzero(np.isin(numbers, only))
    if len(rows) == 0:
        raise AnimreconError(f"{masks_path}: none of its frames has a pose of camera {camera} in the cameras")
    unposed = len(numbers) - len(rows)
    rows = rows[:frame_limit]
    numbers = numbers[rows]
    names = art.names("camera_names")
    if camera not in names:
        raise AnimreconError(f"{masks_path}: no masks of camera {camera} (it has {', '.join(names)})")
    full_masks = np.asarray(art["masks"][names.index(camera)])[rows] > 0
    W, H = full
    if full_masks.shape[-2:] != (H, W):
        raise AnimreconError(f"{masks_path}: masks are {full_masks.shape[-1]}x{full_masks.shape[-2]}, the camera's "
                             f"image_size {W}x{H}")
    out = {"numbers": numbers, "unposed": unposed, "full_masks": full_masks, "images": None, "full_rgb": None,
           "background": (1.0, 1.0, 1.0), "corr": None, "tracks": None,
           "masks": resize_stack(full_masks[None].astype(np.float32), size)[0], "parts": None}
    if parts_path is not None:
        import cv2

        lab, col = camera_stack(parts_path, "animrecon.masks", "masks", [camera], numbers)
        if (col < 0).all():
            raise AnimreconError(f"{parts_path}: no frames in common with {masks_path.name}")
        if lab.shape[-2:] != (H, W):
            raise AnimreconError(f"{parts_path}: part masks are {lab.shape[-1]}x{lab.shape[-2]}, the camera's {W}x{H}")
        if lab.max(initial=0) >= num_parts:
            raise AnimreconError(f"{parts_path}: part label {int(lab.max())}, but the template has {num_parts} parts "
                                 "(segment-import's part_map names them)")
        have = np.flatnonzero(col >= 0)
        src = np.array([have[have <= t].max() if (have <= t).any() else have.min() for t in range(len(numbers))])
        out["parts"] = np.stack([cv2.resize(lab[0, s].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
                                 for s in src])
    if frames_path is not None:
        rgb, col = camera_stack(frames_path, "animrecon.frames", "frames", [camera], numbers)
        if (col < 0).any():
            raise AnimreconError(f"{frames_path}: no frame {numbers[np.argmax(col < 0)]} of {camera} (masks.h5 has it)")
        rgb = rgb[0]
        outside = rgb[~full_masks]
        if len(outside):
            out["background"] = tuple(float(v) for v in np.median(outside.reshape(-1, 3), 0) / 255.0)
        out["full_rgb"], out["images"] = rgb, resize_stack(rgb[None], size)[0]
    for key, path, schema in (("corr", corr_path, "animrecon.correspondences"), ("tracks", tracks_path, "animrecon.tracks")):
        if path is None:
            continue
        cue = read_artifact(path, schema)
        if cue.names("camera_names") != [camera]:
            raise AnimreconError(f"{path}: made in camera {', '.join(cue.names('camera_names'))}, the fit is of {camera}")
        col = by_frame(cue["frames"], numbers)
        if (col < 0).all():
            raise AnimreconError(f"{path}: no frames in common with {masks_path.name} (frames {cue['frames'][0]}.."
                                 f"{cue['frames'][-1]} against {numbers[0]}..{numbers[-1]})")
        have = col >= 0
        if key == "corr":
            P = cue["vertex"].shape[1]
            xy, vid, conf = np.full((len(numbers), P, 2), np.nan), np.full((len(numbers), P), -1), np.zeros((len(numbers), P))
            xy[have], vid[have], conf[have] = (_to_render(cue["pixels"][col[have]], full, size), cue["vertex"][col[have]],
                                               cue["confidence"][col[have]])
            out["corr"] = (xy, vid, conf)
        else:
            N = cue["tracks"].shape[0]
            xy, vis = np.full((N, len(numbers), 2), np.nan), np.zeros((N, len(numbers)), bool)
            xy[:, have], vis[:, have] = _to_render(cue["tracks"][:, col[have]], full, size), cue["visible"][:, col[have]]
            out["tracks"] = (xy, vis)
    return out

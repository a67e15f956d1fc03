"""Masks made on the user's machine by a locally installed Segment Anything (HQ-SAM or SAM)
with the user's own weights, prompted by the animal's 2D keypoints (BioMTBee Sec. 3.2):
``segment-import --sam CHECKPOINT``. Nothing is downloaded; the checkpoint is read by the
SAM package's own loader."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError

SAM_PACKAGES = ("segment_anything_hq", "segment_anything")  # HQ-SAM first (BioMTBee's choice); same API


def keypoint_prompt(kp: np.ndarray, conf: np.ndarray, min_confidence: float, margin: float,
                    size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """A SAM prompt from one view's 2D keypoints (K, 2) and confidences (K,): the confident,
    finite keypoints as foreground points (N, 2), and their bounding box grown by ``margin``
    of its size on each side, clipped to the image (x0, y0, x1, y1). None with no keypoint."""
    ok = np.isfinite(kp).all(1) & (np.nan_to_num(conf) >= min_confidence)
    if not ok.any():
        return None
    pts = kp[ok].astype(np.float64)
    lo, hi = pts.min(0), pts.max(0)
    pad = margin * np.maximum(hi - lo, 1.0)
    W, H = size
    box = np.concatenate([np.maximum(lo - pad, 0), np.minimum(hi + pad, [W - 1, H - 1])])
    return pts, box


def sam_backend(checkpoint: Path, model: str) -> tuple[str, str]:
    """(package, model type) for ``--sam``, checked before any work: a locally installed HQ-SAM
    or SAM, an existing checkpoint, and a model type from the config or the file name."""
    import importlib
    import importlib.util

    name = next((n for n in SAM_PACKAGES if importlib.util.find_spec(n) is not None), None)
    if name is None:
        raise AnimreconError(f"--sam {checkpoint}: neither HQ-SAM (segment_anything_hq) nor SAM (segment_anything) "
                             "is installed; install one with its weights, or make masks with your segmenter and "
                             "import them: `animrecon segment-import MASKS` (PNG folders, COCO RLE JSON, NumPy/HDF5 "
                             "stacks, mask videos)")
    if not checkpoint.is_file():
        raise AnimreconError(f"--sam {checkpoint}: checkpoint not found")
    registry = importlib.import_module(name).sam_model_registry
    if model == "auto":
        model = next((m for m in ("vit_h", "vit_l", "vit_b", "vit_tiny") if m in checkpoint.name), "")
    if model not in registry:
        raise AnimreconError(f"--sam {checkpoint}: cannot tell the model from the file name; set segment_import."
                             f"sam_model to one of {', '.join(k for k in registry if k != 'default')}")
    return name, model


def load_sam(backend: tuple[str, str], checkpoint: Path, device):
    """A SamPredictor on ``device`` from :func:`sam_backend`'s package and model type."""
    import importlib

    sam = importlib.import_module(backend[0])
    net = sam.sam_model_registry[backend[1]](checkpoint=str(checkpoint))
    net.to(device=device)
    return sam.SamPredictor(net)


def sam_masks(predictor, rgb: np.ndarray, f_index: np.ndarray, kp_art, cams: list[str], cfg,
              source: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Masks per camera from SAM prompted by the 2D keypoints (BioMTBee Sec. 3.2): camera ->
    (frame numbers, (T, H, W) uint8). rgb (C, T, H, W, 3) uint8 of ``cams``; frames without a
    confident keypoint get an empty mask."""
    from animrecon.console import progress

    names = kp_art.names("camera_names")
    missing = [c for c in cams if c not in names]
    if missing:
        raise AnimreconError(f"{source}: no 2D keypoints for camera {', '.join(missing)}")
    kps, conf = kp_art["keypoints"], kp_art["confidence"]
    T = kps.shape[1]
    if f_index.max() >= T:
        raise AnimreconError(f"{source}: frames {f_index.min()}..{f_index.max()} lie outside the {T} frames "
                             "of keypoints2d.h5")
    H, W = rgb.shape[2:4]
    out = {}
    with progress() as bar:
        task = bar.add_task("SAM masks", total=len(cams) * len(f_index))
        for c, cam in enumerate(cams):
            ci = names.index(cam)
            stack = np.zeros((len(f_index), H, W), np.uint8)
            for i, t in enumerate(f_index.tolist()):
                prompt = keypoint_prompt(kps[ci, t], conf[ci, t], cfg.sam_min_confidence, cfg.sam_box_margin, (W, H))
                if prompt is not None:
                    predictor.set_image(np.ascontiguousarray(rgb[c, i]))
                    pts, box = prompt
                    m, scores, _ = predictor.predict(point_coords=pts, point_labels=np.ones(len(pts), int),
                                                     box=box, multimask_output=False)
                    stack[i] = np.asarray(m)[int(np.argmax(scores))] > 0
                bar.advance(task)
            out[cam] = (f_index, stack)
    return out

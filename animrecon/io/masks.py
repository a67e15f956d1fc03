"""Masks and frames per camera, in the forms segmenters and cameras export, through one registry.

Every loader returns ``(frame indices (T,), stack (T, H, W) or (T, H, W, 3))`` for one camera:

- ``image-folder``: PNG/JPG/TIFF files, frame index = the last number in the file name;
- ``coco-rle``: a COCO JSON (``images`` with ``file_name``, ``annotations`` with RLE or
  polygon ``segmentation``); the mask value is the annotation's ``category_id`` (1 when it has
  none); frame index from the image's file name;
- ``numpy``: ``.npy`` / ``.npz`` stack (T, H, W[, 3]);
- ``hdf5``: an ``.h5`` file with one (T, H, W[, 3]) dataset (or the one named by ``dataset``);
- ``video``: a mask or RGB video through OpenCV.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.images import IMAGE_SUFFIXES, VIDEO_SUFFIXES
from animrecon.io.registry import FormatRegistry

MASK_FORMATS = FormatRegistry("mask / frame")


def frame_number(name: str) -> int | None:
    """The last run of digits in a file name (``frame_0012.png`` -> 12)."""
    found = re.findall(r"\d+", Path(name).stem)
    return int(found[-1]) if found else None


def _images(path: Path) -> list[Path]:
    return sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: (frame_number(p.name) or 0, p.name))


@MASK_FORMATS.register("image-folder", "a folder of PNG/JPG/TIFF images, one per frame",
                       lambda p: p.is_dir() and bool(_images(p)))
def load_image_folder(path: Path, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    files = _images(path)
    frames, stack = [], []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED)
        if img is None:
            raise AnimreconError(f"{f}: cannot be read as an image")
        if color:
            img = img[..., ::-1]
        elif img.ndim == 3:  # a colour-coded label image: keep one channel
            img = img[..., 0] if (img[..., :1] == img[..., :3]).all() else img.max(axis=2)
        if stack and img.shape != stack[0].shape:
            raise AnimreconError(f"{f}: size {img.shape[1]}x{img.shape[0]} differs from "
                                 f"{files[0].name}'s {stack[0].shape[1]}x{stack[0].shape[0]}")
        n = frame_number(f.name)
        frames.append(len(frames) if n is None else n)
        stack.append(img)
    if len(set(frames)) != len(frames):
        raise AnimreconError(f"{path}: two images map to one frame number")
    return np.asarray(frames), np.stack(stack)


def _is_coco(path: Path) -> bool:
    if path.suffix.lower() != ".json" or not path.is_file():
        return False
    try:
        head = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(head, dict) and "annotations" in head and "images" in head


@MASK_FORMATS.register("coco-rle", "COCO JSON with RLE or polygon segmentations", _is_coco)
def load_coco(path: Path, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    from pycocotools import mask as rle

    data = json.loads(path.read_text())
    images = sorted(data["images"], key=lambda im: frame_number(im.get("file_name", "")) or im["id"])
    if not images:
        raise AnimreconError(f"{path}: no images")
    H, W = int(images[0]["height"]), int(images[0]["width"])
    index = {im["id"]: i for i, im in enumerate(images)}
    stack = np.zeros((len(images), H, W), np.uint8)
    for a in data["annotations"]:
        if a.get("image_id") not in index:
            raise AnimreconError(f"{path}: annotation {a.get('id')} refers to unknown image {a.get('image_id')}")
        seg = a.get("segmentation")
        try:
            if isinstance(seg, list):  # polygons
                m = rle.decode(rle.merge(rle.frPyObjects(seg, H, W)))
            elif isinstance(seg, dict) and isinstance(seg.get("counts"), list):  # uncompressed RLE
                m = rle.decode(rle.frPyObjects(seg, *seg["size"]))
            elif isinstance(seg, dict):
                m = rle.decode({"size": seg["size"], "counts": seg["counts"].encode() if isinstance(seg["counts"], str) else seg["counts"]})
            else:
                raise ValueError("no segmentation")
        except (ValueError, TypeError, KeyError) as exc:
            raise AnimreconError(f"{path}: annotation {a.get('id')}: bad segmentation ({exc})") from None
        stack[index[a["image_id"]]][m > 0] = int(a.get("category_id", 1) or 1)
    frames = [frame_number(im.get("file_name", "")) for im in images]
    frames = [i if f is None else f for i, f in enumerate(frames)]
    return np.asarray(frames), stack


@MASK_FORMATS.register("numpy", "a NumPy .npy / .npz stack (T, H, W[, 3])",
                       lambda p: p.is_file() and p.suffix.lower() in (".npy", ".npz"))
def load_numpy(path: Path, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    try:
        arr = np.load(path)
        if isinstance(arr, np.lib.npyio.NpzFile):
            arr = arr[arr.files[0]]
    except (OSError, ValueError) as exc:
        raise AnimreconError(f"{path}: cannot read ({exc})") from None
    return _check_stack(path, arr)


def _check_stack(path, arr):
    arr = np.asarray(arr)
    if arr.ndim not in (3, 4) or (arr.ndim == 4 and arr.shape[-1] != 3):
        raise AnimreconError(f"{path}: stack has shape {arr.shape}, expected (T, H, W) or (T, H, W, 3)")
    return np.arange(len(arr)), arr


@MASK_FORMATS.register("hdf5", "an HDF5 file holding a (T, H, W[, 3]) dataset",
                       lambda p: p.is_file() and p.suffix.lower() in (".h5", ".hdf5"))
def load_hdf5(path: Path, color: bool = False, dataset: str = "") -> tuple[np.ndarray, np.ndarray]:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            names = []
            f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) and o.ndim in (3, 4) else None)
            name = dataset or (names[0] if len(names) == 1 else "")
            if not name:
                raise AnimreconError(f"{path}: {len(names)} image stacks ({', '.join(names)}); name one with dataset")
            return _check_stack(f"{path}:{name}", f[name][()])
    except OSError as exc:
        raise AnimreconError(f"{path}: not a readable HDF5 file ({str(exc).splitlines()[0]})") from None


@MASK_FORMATS.register("video", "a video (mask or RGB) through OpenCV",
                       lambda p: p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
def load_video(path: Path, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise AnimreconError(f"{path}: OpenCV cannot open this video")
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img[..., ::-1] if color else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    if not frames:
        raise AnimreconError(f"{path}: no frames could be decoded")
    return np.arange(len(frames)), np.stack(frames)

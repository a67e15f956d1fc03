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

import functools
import json
import re
import zipfile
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
        head = _parsed_json(str(path), *_stamp(path))
    except (OSError, ValueError):
        return False
    return isinstance(head, dict) and "annotations" in head and "images" in head


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=2)
def _parsed_json(path: str, mtime_ns: int, size: int):
    """A JSON file parsed once for the format's detection, its categories and its masks (a
    COCO file of a long video's RLE masks is large); a changed file is parsed again. Callers
    only read the result."""
    return json.loads(Path(path).read_text())


def _read_coco(path: Path) -> dict:
    try:
        data = _parsed_json(str(path), *_stamp(path))
    except ValueError as exc:
        raise AnimreconError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise AnimreconError(f"{path}: not a COCO JSON object")
    return data


def coco_categories(path: Path) -> dict[str, int]:
    """A COCO JSON's category names -> their ids (the label values :func:`load_coco` paints)."""
    cats = _read_coco(path).get("categories") or []
    out = {}
    for i, c in enumerate(cats):
        if not isinstance(c, dict) or not isinstance(c.get("id"), int) or not isinstance(c.get("name"), str):
            raise AnimreconError(f"{path}: categories[{i}] needs an integer 'id' and a 'name'")
        if not 0 < c["id"] < 256:
            raise AnimreconError(f"{path}: category {c['name']!r} has id {c['id']}; label masks hold 1..255")
        out[c["name"]] = c["id"]
    return out


@MASK_FORMATS.register("coco-rle", "COCO JSON with RLE or polygon segmentations", _is_coco)
def load_coco(path: Path, color: bool = False, min_score: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Each image's annotations painted with their ``category_id`` (later ones on top); an
    annotation whose ``score`` (a segmenter's confidence, in COCO's results layout) is below
    ``min_score`` is left out."""
    data = _read_coco(path)
    images = data.get("images")
    if not isinstance(images, list) or not images:
        raise AnimreconError(f"{path}: no images")
    for i, im in enumerate(images):
        if not isinstance(im, dict) or not all(isinstance(im.get(k), int) and im[k] > 0 for k in ("height", "width")) \
                or "id" not in im:
            raise AnimreconError(f"{path}: images[{i}] needs an 'id' and positive integer 'height' and 'width'")
    images = sorted(images, key=lambda im: frame_number(str(im.get("file_name", ""))) or im["id"])
    H, W = images[0]["height"], images[0]["width"]
    odd = next((im for im in images if (im["height"], im["width"]) != (H, W)), None)
    if odd is not None:
        raise AnimreconError(f"{path}: image {odd['id']} is {odd['width']}x{odd['height']}, image "
                             f"{images[0]['id']} {W}x{H}; one camera's masks share one size")
    index = {im["id"]: i for i, im in enumerate(images)}
    stack = np.zeros((len(images), H, W), np.uint8)
    annotations = data.get("annotations")
    if not isinstance(annotations, list):
        raise AnimreconError(f"{path}: 'annotations' is not a list")
    for n, a in enumerate(annotations):
        name = f"annotation {a.get('id', n) if isinstance(a, dict) else n}"
        if not isinstance(a, dict) or a.get("image_id") not in index:
            raise AnimreconError(f"{path}: {name} refers to unknown image "
                                 f"{a.get('image_id') if isinstance(a, dict) else None}")
        score = a.get("score", 1.0)
        if not isinstance(score, (int, float)):
            raise AnimreconError(f"{path}: {name} has a score that is not a number")
        if score < min_score:
            continue
        m = _decode_segmentation(a.get("segmentation"), H, W, f"{path}: {name}")
        stack[index[a["image_id"]]][m > 0] = int(a.get("category_id", 1) or 1)
    frames = [frame_number(str(im.get("file_name", ""))) for im in images]
    frames = [i if f is None else f for i, f in enumerate(frames)]
    return np.asarray(frames), stack


def rle_runs(code: bytes) -> np.ndarray | None:
    """The run lengths (background first, column-major) of a compressed COCO RLE string
    (maskApi.c's rleFrString: 5-bit groups from chr(48), a continuation bit, a sign bit, each
    run after the second stored as a difference); None when the string is not well formed."""
    runs: list[int] = []
    p = 0
    while p < len(code):
        x = k = 0
        more = True
        while more:
            if p >= len(code) or not 48 <= code[p] <= 111:
                return None
            c = code[p] - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and c & 0x10:
                x |= -1 << (5 * k)
        if len(runs) > 2:
            x += runs[-2]
        runs.append(x)
    return np.asarray(runs, dtype=np.int64) if runs else None


def _decode_segmentation(seg, H: int, W: int, where: str) -> np.ndarray:
    """One COCO segmentation (polygons, uncompressed or compressed RLE) as an (H, W) mask; a
    malformed one is an AnimreconError naming ``where``."""
    from pycocotools import mask as rle

    if isinstance(seg, dict):
        size, counts = seg.get("size"), seg.get("counts")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) for v in size)):
            raise AnimreconError(f"{where}: RLE 'size' must be [height, width], got {size!r}")
        if tuple(size) != (H, W):
            raise AnimreconError(f"{where}: RLE size {size[1]}x{size[0]} differs from its image's {W}x{H}")
        if isinstance(counts, list):
            if not all(isinstance(c, int) and c >= 0 for c in counts) or sum(counts) != H * W:
                raise AnimreconError(f"{where}: uncompressed RLE 'counts' must be non-negative run lengths adding "
                                     f"up to {H * W} pixels")
            return rle.decode(rle.frPyObjects(seg, H, W))
        if not isinstance(counts, (str, bytes)):
            raise AnimreconError(f"{where}: RLE 'counts' must be a string or a list, got {type(counts).__name__}")
        runs = rle_runs(counts.encode() if isinstance(counts, str) else counts)
        if runs is None or (runs < 0).any() or runs.sum() != H * W:
            raise AnimreconError(f"{where}: compressed RLE 'counts' do not describe a {W}x{H} mask")
        # pycocotools decodes such strings without checking them (into uninitialised memory): decode the checked runs
        values = np.arange(len(runs)) % 2
        return np.repeat(values.astype(np.uint8), runs).reshape(W, H).T
    if isinstance(seg, list) and seg and all(isinstance(p, list) and len(p) >= 6 and len(p) % 2 == 0
                                             and all(isinstance(v, (int, float)) for v in p) for p in seg):
        return rle.decode(rle.merge(rle.frPyObjects(seg, H, W)))
    raise AnimreconError(f"{where}: 'segmentation' must be polygons [[x, y, ...], ...] or an RLE "
                         "{'size': [h, w], 'counts': ...}")


@MASK_FORMATS.register("numpy", "a NumPy .npy / .npz stack (T, H, W[, 3])",
                       lambda p: p.is_file() and p.suffix.lower() in (".npy", ".npz"))
def load_numpy(path: Path, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
    try:
        arr = np.load(path)
        if isinstance(arr, np.lib.npyio.NpzFile):
            arr = arr[arr.files[0]]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # EOFError: an empty or cut-off file
        raise AnimreconError(f"{path}: cannot read ({exc or 'it ends early'})") from None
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


def _key(name: str) -> str:
    return "".join(ch for ch in name.lower() if ch.isalnum())


def part_lookup(cfg, template_path: Path, source: str,
                categories: dict[str, int] | None = None) -> tuple[np.ndarray | None, str | None]:
    """Label value -> template part index (256,), from ``part_map`` entries 'value:part',
    the value a label or (COCO sources, ``categories``: name -> id) a category name; with no
    ``part_map``, COCO categories named as template parts (case and separators aside) map
    to them, and a line saying how. A None table: the labels are kept as they are."""
    if not cfg.part_map and not (categories and template_path.exists()):
        return None, None
    from animrecon.io.template import read_template

    parts = read_template(template_path).part_names
    table = np.zeros(256, np.uint8)
    by_name = {_key(n): i for n, i in (categories or {}).items()}
    if not cfg.part_map:
        named = {_key(p): j for j, p in enumerate(parts)}
        pairs = [(n, i, parts[named[_key(n)]]) for n, i in categories.items() if _key(n) in named]
        if not pairs:
            return None, None
        for _, i, part in pairs:
            table[i] = parts.index(part)
        left = [n for n in categories if _key(n) not in named]
        return table, (f"part masks by COCO category name: {', '.join(f'{n} -> {part}' for n, _, part in pairs)}"
                       + (f"; not parts of {template_path.name}, left out: {', '.join(left)}" if left else ""))
    for i, entry in enumerate(cfg.part_map):
        value, _, part = str(entry).rpartition(":")
        value = value.strip()
        label = int(value) if value.isdigit() else by_name.get(_key(value))
        if part not in parts or label is None or not 0 <= label < 256:
            what = f"no COCO category {value!r} ({', '.join(categories)})" if categories and not value.isdigit() \
                else f"a part of {template_path.name} ({', '.join(parts)})"
            raise AnimreconError(f"{source}: segment_import.part_map[{i}] = {entry!r}: expected 'value:part' (value a "
                                 f"label, or a COCO category's name) with {what}")
        table[label] = parts.index(part)
    return table, None


def shared_categories(cfg, mask_src: dict[str, Path], formats: dict) -> dict[str, int] | None:
    """The COCO categories (name -> id) of label masks from COCO sources, one set for every
    camera (an error names a file whose set differs); None for other sources."""
    coco = [src for cam, src in mask_src.items() if formats[cam].name == "coco-rle"]
    if not (coco and cfg.labels):
        return None
    categories = coco_categories(coco[0])
    for other in coco[1:]:
        if coco_categories(other) != categories:
            raise AnimreconError(f"{other}: its COCO categories differ from those of {coco[0]}")
    return categories

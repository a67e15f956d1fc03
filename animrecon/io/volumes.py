"""CT and other scan volumes, through one registry: every loader returns a :class:`Volume`.

Volumes are indexed ``[z, y, x]``; voxel ``[iz, iy, ix]`` has its centre at world
``origin + spacing * (ix, iy, iz)`` (x, y, z order for origin and spacing).

- ``tiff``: a multi-page TIFF or a folder of single-slice TIFFs (in natural order); spacing
  from ImageJ metadata (``spacing`` for z, the resolution tags for x and y) when present;
- ``dicom``: a folder of DICOM slices (pydicom), ordered by ImagePositionPatient, with
  PixelSpacing, the slice spacing, the first slice's position and RescaleSlope/Intercept;
- ``nrrd``: ``.nrrd`` / ``.nhdr`` (pynrrd) with ``space directions`` / ``spacings`` and
  ``space origin``;
- ``nifti``: ``.nii`` / ``.nii.gz`` (nibabel): voxel sizes and origin from the affine;
- ``npy``: a NumPy array (Z, Y, X).

A TIFF or NumPy file with a JSON file of the same stem beside it (as ``animrecon synth``
writes) takes ``voxel_size`` and ``origin_xyz`` from there; ``build_template.voxel_size``
overrides any file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.keypoints2d import natural_key
from animrecon.io.registry import FormatRegistry

VOLUME_FORMATS = FormatRegistry("volume")
TIFF_SUFFIXES = (".tif", ".tiff")


@dataclass
class Volume:
    data: np.ndarray          # (Z, Y, X)
    spacing: np.ndarray       # (3,) voxel size along x, y, z
    origin: np.ndarray        # (3,) world x, y, z of voxel [0, 0, 0]'s centre
    source: str = ""
    spacing_known: bool = True

    def check(self) -> "Volume":
        if self.data.ndim != 3:
            raise AnimreconError(f"{self.source}: expected a 3-D volume, got shape {self.data.shape}")
        if min(self.data.shape) < 2:
            raise AnimreconError(f"{self.source}: volume of shape {self.data.shape} is too thin")
        if not (np.isfinite(self.spacing).all() and (self.spacing > 0).all()):
            raise AnimreconError(f"{self.source}: voxel spacing {self.spacing.tolist()} must be positive")
        if self.data.dtype.kind == "f" and not np.isfinite(self.data).all():
            raise AnimreconError(f"{self.source}: the volume holds NaN or infinite values")
        return self


def _tiff_files(path: Path) -> list[Path]:
    return sorted((p for p in path.iterdir() if p.suffix.lower() in TIFF_SUFFIXES), key=lambda p: natural_key(p.name))


def _is_dicom(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return f.read(132)[128:132] == b"DICM"
    except OSError:
        return False


@VOLUME_FORMATS.register("tiff", "a multi-page TIFF, or a folder of TIFF slices",
                         lambda p: (p.is_file() and p.suffix.lower() in TIFF_SUFFIXES) or (p.is_dir() and bool(_tiff_files(p))))
def load_tiff(path: Path) -> Volume:
    import tifffile

    files = [path] if path.is_file() else _tiff_files(path)
    try:
        with tifffile.TiffFile(files[0]) as tif:
            meta = tif.imagej_metadata or {}
            page = tif.pages[0]
            res = [page.tags.get(t) for t in ("XResolution", "YResolution")]
        data = tifffile.imread(files[0]) if path.is_file() else np.stack([tifffile.imread(f) for f in files])
    except (tifffile.TiffFileError, ValueError) as exc:
        raise AnimreconError(f"{path}: not a readable TIFF ({exc})") from None
    if data.ndim == 4 and data.shape[-1] in (3, 4):
        data = data[..., :3].mean(-1)
    xy = []
    for tag in res:
        v = tag.value if tag is not None else None
        xy.append(v[1] / v[0] if v and v[0] else None)  # resolution is pixels per unit
    z = meta.get("spacing")
    known = z is not None and all(xy) and not (xy[0] == 1 and xy[1] == 1)
    spacing = np.array([xy[0], xy[1], z], float) if known else np.ones(3)
    vol = Volume(np.asarray(data), spacing, np.zeros(3), str(path), known)
    return _sidecar(path, vol) if path.is_file() else vol


@VOLUME_FORMATS.register("dicom", "a folder of DICOM slices", lambda p: p.is_dir() and any(_is_dicom(f) for f in list(p.iterdir())[:20]))
def load_dicom(path: Path) -> Volume:
    import pydicom

    slices = []
    for f in sorted(path.iterdir(), key=lambda p: natural_key(p.name)):
        if f.is_file() and _is_dicom(f):
            try:
                slices.append(pydicom.dcmread(f))
            except Exception as exc:  # pydicom raises many kinds
                raise AnimreconError(f"{f}: not a readable DICOM file ({exc})") from None
    if len(slices) < 2:
        raise AnimreconError(f"{path}: needs at least 2 DICOM slices, found {len(slices)}")
    pos = lambda s: np.array(getattr(s, "ImagePositionPatient", [0, 0, getattr(s, "InstanceNumber", 0)]), float)  # noqa: E731
    slices.sort(key=lambda s: pos(s)[2])
    shapes = {s.pixel_array.shape for s in slices}
    if len(shapes) > 1:
        raise AnimreconError(f"{path}: slices differ in size: {sorted(shapes)}")
    data = np.stack([s.pixel_array.astype(np.float32) * float(getattr(s, "RescaleSlope", 1))
                     + float(getattr(s, "RescaleIntercept", 0)) for s in slices])
    row, col = (float(v) for v in getattr(slices[0], "PixelSpacing", [1, 1]))
    dz = abs(pos(slices[1])[2] - pos(slices[0])[2]) or float(getattr(slices[0], "SliceThickness", 1) or 1)
    return Volume(data, np.array([col, row, dz]), pos(slices[0]), str(path))


@VOLUME_FORMATS.register("nrrd", "an NRRD volume (.nrrd, .nhdr)", lambda p: p.suffix.lower() in (".nrrd", ".nhdr"))
def load_nrrd(path: Path) -> Volume:
    import nrrd

    try:
        data, header = nrrd.read(str(path), index_order="C")  # (z, y, x)
    except Exception as exc:  # pynrrd raises NRRDError and others
        raise AnimreconError(f"{path}: not a readable NRRD file ({exc})") from None
    if "space directions" in header and header["space directions"] is not None:
        dirs = np.asarray(header["space directions"], float)
        dirs = dirs[np.isfinite(dirs).all(1)]
        spacing = np.linalg.norm(dirs, axis=1)
    else:
        spacing = np.asarray(header.get("spacings", [1, 1, 1]), float)
    origin = np.asarray(header.get("space origin", np.zeros(3)), float)
    return Volume(np.asarray(data), spacing[:3], origin[:3], str(path))


@VOLUME_FORMATS.register("nifti", "a NIfTI volume (.nii, .nii.gz)", lambda p: p.name.lower().endswith((".nii", ".nii.gz")))
def load_nifti(path: Path) -> Volume:
    import nibabel

    try:
        img = nibabel.load(str(path))
        data = np.asarray(img.dataobj)
    except Exception as exc:  # nibabel raises ImageFileError and others
        raise AnimreconError(f"{path}: not a readable NIfTI file ({exc})") from None
    if data.ndim == 4 and data.shape[-1] == 1:
        data = data[..., 0]
    spacing = np.asarray(img.header.get_zooms()[:3], float)
    return Volume(np.ascontiguousarray(data.transpose(2, 1, 0)), spacing, np.asarray(img.affine[:3, 3], float), str(path))


@VOLUME_FORMATS.register("npy", "a NumPy array (Z, Y, X), voxel size from a JSON beside it",
                         lambda p: p.suffix.lower() == ".npy")
def load_npy(path: Path) -> Volume:
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:  # EOFError: an empty or cut-off file
        raise AnimreconError(f"{path}: not a readable .npy file ({exc or 'it ends early'})") from None
    return _sidecar(path, Volume(data, np.ones(3), np.zeros(3), str(path), False))


def _sidecar(path: Path, vol: Volume) -> Volume:
    """``voxel_size`` and ``origin_xyz`` from a JSON file of the same stem, when there is one."""
    side = path.with_suffix(".json")
    if not side.exists():
        return vol
    try:
        info = json.loads(side.read_text())
    except json.JSONDecodeError as exc:
        raise AnimreconError(f"{side}: not valid JSON ({exc})") from None
    if "voxel_size" in info:
        v = np.asarray(info["voxel_size"], float)
        vol.spacing, vol.spacing_known = (np.full(3, float(v)) if v.ndim == 0 else v[:3]), True
    if "origin_xyz" in info:
        vol.origin = np.asarray(info["origin_xyz"], float)
    return vol


def read_volume(path: Path, fmt: str = "auto", voxel_size: float = 0.0) -> Volume:
    """A checked volume; ``voxel_size`` > 0 overrides the file's (isotropic)."""
    vol = VOLUME_FORMATS.load(path, fmt)
    if voxel_size > 0:
        vol.spacing, vol.spacing_known = np.full(3, float(voxel_size)), True
    if not vol.spacing_known:
        raise AnimreconError(f"{path}: the file does not record its voxel size; set build_template.voxel_size")
    return vol.check()

"""Known calibrations in the formats other tools write, and camera names matched across them.

Formats (:data:`CALIBRATION_FORMATS`), each loaded into the camera dict of
:mod:`animrecon.io.calibration_toml` (names, image_size, K, dist, R, t; world to camera):

- ``toml``: anipose / aniposelib and Pose2Sim ``calibration.toml`` / ``Calib*.toml`` (one
  ``[cam]`` section each, Rodrigues rotation; Pose2Sim's Qualisys and board conversions write
  the same layout). Neither records its length unit: Pose2Sim works in metres, anipose in the
  unit of the board's square length, so ``--units`` says it unless the file's metadata does;
- ``opencv``: OpenCV ``FileStorage`` YAML/XML (or plain YAML with ``{rows, cols, data}``
  matrices, as ROS writes them), one file per camera (camera = file stem): ``camera_matrix`` /
  ``K`` / ``cameraMatrix``, ``distortion_coefficients``
  / ``dist_coeffs`` / ``D``, ``image_width`` and ``image_height``, and the extrinsics as ``R`` or
  ``rvec`` with ``T`` / ``tvec`` (world to camera); a folder of such files is one calibration;
- ``npz``: moving cameras (a phone walking round the animal; structure from motion run on the
  video): one NPZ per camera with a pose per frame (:func:`load_moving`), written to
  ``cameras.h5``'s time axis (``frame_numbers``, ``frame_R``, ``frame_t``, ``frame_K``);
- ``colmap``: a COLMAP model (``sparse/0``: cameras, images), the same time axis
  (:func:`load_colmap`).

Nothing here unpickles: TOML, YAML (safe), OpenCV's own parser, NPZ without pickle, COLMAP's reader.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError, ShapeError
from animrecon.io.registry import FormatRegistry

CALIBRATION_FORMATS = FormatRegistry("calibration")
OPENCV_SUFFIXES = (".yml", ".yaml", ".xml")
UNITS = ("m", "cm", "mm")


def camera_key(name: str) -> str:
    """A camera name as compared across files: case, separators and leading zeros ignored
    (``cam01``, ``cam_01``, ``Cam 1`` and ``cam1`` are one camera)."""
    text = re.sub(r"[^0-9a-z]", "", str(name).lower())
    return re.sub(r"\d+", lambda m: str(int(m.group())), text)


def match_cameras(wanted: list[str], have: list[str], wanted_from: str, have_from: str) -> tuple[list[int], list[str]]:
    """Index into ``have`` of each of ``wanted``: exact names first, else the same
    :func:`camera_key`. Returns the indices and a line per non-exact match; a camera with no
    match, or with two, is an AnimreconError naming both files."""
    keys: dict[str, list[int]] = {}
    for i, h in enumerate(have):
        keys.setdefault(camera_key(h), []).append(i)
    out, said = [], []
    for w in wanted:
        if w in have:
            out.append(have.index(w))
            continue
        hits = keys.get(camera_key(w), [])
        if len(hits) != 1:
            what = "no camera" if not hits else f"{len(hits)} cameras ({', '.join(have[i] for i in hits)})"
            raise AnimreconError(f"{have_from}: {what} matches camera '{w}' of {wanted_from} (it has "
                                 f"{', '.join(have)})")
        out.append(hits[0])
        said.append(f"{w} = {have[hits[0]]}")
    return out, said


def _check(cams: dict, source: Path) -> dict:
    from animrecon.core.checks import check_cameras

    try:
        check_cameras(cams["names"], cams["image_size"], cams["K"], cams["dist"], cams["R"], cams["t"])
    except ShapeError as exc:
        raise AnimreconError(f"{source}: {exc}") from None
    return cams


@CALIBRATION_FORMATS.register("toml", "anipose / Pose2Sim calibration.toml", lambda p: p.suffix.lower() == ".toml")
def load_toml(path: Path) -> tuple[dict, str | None]:
    """The cameras and the unit the file's metadata names (None when it names none)."""
    from animrecon.io.calibration_toml import read_calibration_toml

    cams, meta = read_calibration_toml(path)
    unit = meta.get("units") if isinstance(meta, dict) else None
    return cams, (str(unit) if unit and unit != "baseline" else None)


def _opencv_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix.lower() in OPENCV_SUFFIXES)
    return [path] if path.suffix.lower() in OPENCV_SUFFIXES else []


def _read_opencv_file(path: Path) -> dict[str, np.ndarray]:
    """Every numeric entry of one file: OpenCV FileStorage (``%YAML`` or XML) through OpenCV,
    else plain YAML (``{rows, cols, data}`` matrices)."""
    head = path.read_bytes()[:64].lstrip()
    values: dict[str, np.ndarray] = {}
    if head.startswith(b"%YAML") or path.suffix.lower() == ".xml":
        import cv2

        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except cv2.error as exc:
            raise AnimreconError(f"{path}: OpenCV cannot parse it ({str(exc).strip().splitlines()[-1]})") from None
        if not fs.isOpened():
            raise AnimreconError(f"{path}: OpenCV cannot open it as a FileStorage YAML/XML file")
        root = fs.root()
        for key in root.keys():
            node = fs.getNode(key)
            if node.isMap() or node.isSeq() or node.isReal() or node.isInt():
                mat = node.mat() if not (node.isReal() or node.isInt()) else np.array(node.real())
                if mat is not None:
                    values[key] = np.asarray(mat, dtype=np.float64)
        fs.release()
        return values
    from animrecon.io.yamlfile import read_yaml

    data = read_yaml(path, "camera calibration")
    if not isinstance(data, dict):
        raise AnimreconError(f"{path}: expected a mapping of calibration entries")
    for key, v in data.items():
        if isinstance(v, dict) and "data" in v:
            try:
                values[key] = np.asarray(v["data"], dtype=np.float64).reshape(int(v.get("rows", 1)), int(v.get("cols", -1)))
            except (ValueError, TypeError) as exc:
                raise AnimreconError(f"{path}: entry '{key}' is not a rows x cols matrix ({exc})") from None
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            values[key] = np.asarray(float(v))
        elif isinstance(v, list):
            try:
                values[key] = np.asarray(v, dtype=np.float64)
            except (ValueError, TypeError):
                pass
    return values


def _pick(values: dict, names: tuple[str, ...], path: Path, what: str, size: int | None = None):
    for n in names:
        if n in values:
            arr = np.asarray(values[n], dtype=np.float64).ravel()
            if size is not None and arr.size != size:
                raise AnimreconError(f"{path}: entry '{n}' has {arr.size} values, expected {size} ({what})")
            return arr
    raise AnimreconError(f"{path}: no {what} (looked for {', '.join(names)})")


@CALIBRATION_FORMATS.register("opencv", "OpenCV / ROS YAML or XML, one file per camera (or a folder of them)",
                              lambda p: bool(_opencv_files(p)))
def load_opencv(path: Path) -> tuple[dict, str | None]:
    import cv2

    files = _opencv_files(path)
    if not files:
        raise AnimreconError(f"{path}: no OpenCV YAML/XML calibration files")
    cams = {"names": [], "image_size": [], "K": [], "dist": [], "R": [], "t": []}
    for f in files:
        v = _read_opencv_file(f)
        K = _pick(v, ("camera_matrix", "cameraMatrix", "K", "intrinsic_matrix", "M"), f, "camera matrix", 9).reshape(3, 3)
        d = _pick(v, ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "dist"), f, "distortion")
        dist = np.zeros(5)
        dist[: min(5, d.size)] = d[:5]
        size = np.array([_pick(v, ("image_width", "width"), f, "image width", 1)[0],
                         _pick(v, ("image_height", "height"), f, "image height", 1)[0]])
        if any(n in v for n in ("R", "rotation_matrix", "Rot")):
            R = _pick(v, ("R", "rotation_matrix", "Rot"), f, "rotation", None)
            R = cv2.Rodrigues(R)[0] if R.size == 3 else R.reshape(3, 3)
        else:
            R = cv2.Rodrigues(_pick(v, ("rvec", "rotation", "r"), f, "rotation (R or rvec)", 3))[0]
        t = _pick(v, ("T", "tvec", "translation", "t"), f, "translation (T or tvec)", 3)
        for key, value in zip(("names", "image_size", "K", "dist", "R", "t"), (f.stem, size, K, dist, R, t)):
            cams[key].append(value)
    return _check({k: (v if k == "names" else np.stack(v)) for k, v in cams.items()}, path), None


def _npz_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix.lower() == ".npz")
    return [path] if path.suffix.lower() == ".npz" else []


@CALIBRATION_FORMATS.register("npz", "moving cameras: one NPZ per camera (or a folder of them) with a pose per frame",
                              lambda p: bool(_npz_files(p)))
def load_moving(path: Path) -> tuple[dict, str | None]:
    """Moving cameras, one NPZ per camera (camera = file stem): ``R`` (T, 3, 3) or ``rvec``
    (T, 3) and ``t`` / ``tvec`` (T, 3) world to camera (OpenCV), ``K`` (3, 3) or (T, 3, 3),
    ``image_size`` (width, height), optional ``dist`` (up to 5), ``frames`` (T,) (default
    0 .. T-1) and ``units`` (a string). NaN in a frame's pose: no pose there."""
    import cv2

    from animrecon.io.arrays import read_arrays

    files = _npz_files(path)
    if not files:
        raise AnimreconError(f"{path}: no .npz camera files")
    per, units = {}, set()
    for f in files:
        a = read_arrays(f)
        if "R" in a:
            R = np.asarray(a["R"], np.float64)
        elif "rvec" in a:
            rv = np.asarray(a["rvec"], np.float64).reshape(-1, 3)
            R = np.stack([cv2.Rodrigues(r)[0] if np.isfinite(r).all() else np.full((3, 3), np.nan) for r in rv])
        else:
            raise AnimreconError(f"{f}: no rotation (R (T, 3, 3) or rvec (T, 3))")
        t = np.asarray(a.get("t", a.get("tvec", np.zeros((0, 3)))), np.float64)
        if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
            raise AnimreconError(f"{f}: R {R.shape} and t {t.shape}: expected (T, 3, 3) and (T, 3), one per frame")
        frames = np.asarray(a.get("frames", np.arange(len(R))))
        if frames.shape != (len(R),) or not np.issubdtype(frames.dtype, np.integer) or len(np.unique(frames)) != len(R):
            raise AnimreconError(f"{f}: frames {frames.shape} {frames.dtype}: expected {len(R)} distinct frame numbers")
        K = np.asarray(a.get("K", np.zeros(0)), np.float64)
        if K.shape not in ((3, 3), (len(R), 3, 3)):
            raise AnimreconError(f"{f}: K {K.shape}: expected (3, 3) or ({len(R)}, 3, 3)")
        size = np.asarray(a.get("image_size", np.zeros(0))).reshape(-1)
        if size.shape != (2,):
            raise AnimreconError(f"{f}: image_size: expected (width, height)")
        posed = np.isfinite(R).all((1, 2)) & np.isfinite(t).all(1)
        if not posed.any():
            raise AnimreconError(f"{f}: no frame has a pose (every R or t is NaN)")
        bad = posed & (np.abs(np.linalg.det(np.where(posed[:, None, None], R, np.eye(3))) - 1) > 1e-3)
        if bad.any():
            raise AnimreconError(f"{f}: R at frame {frames[np.argmax(bad)]} is not a rotation")
        dist = np.zeros(5)
        d = np.asarray(a.get("dist", np.zeros(0)), np.float64).reshape(-1)[:5]
        dist[:len(d)] = d
        if "units" in a:
            units.add(str(a["units"]))
        per[f.stem] = (frames.astype(np.int64), R, t, np.broadcast_to(K, (len(R), 3, 3)), size, dist, posed)
    if len(units) > 1:
        raise AnimreconError(f"{path}: the camera files give different units ({', '.join(sorted(units))})")
    return _moving(per, path), (units.pop() if units else None)


def _moving(per: dict, path: Path) -> dict:
    """The camera dict (one pose per camera: its first posed frame's) and the time axis
    (``frame_numbers``, ``frame_R``, ``frame_t``, ``frame_K``) of ``per``: camera -> (frame
    numbers (T,), R (T, 3, 3), t (T, 3), K (T, 3, 3), image_size (2,), dist (5,), posed (T,))."""
    numbers = np.unique(np.concatenate([v[0] for v in per.values()]))
    T, C = len(numbers), len(per)
    fR, ft, fK = np.full((T, C, 3, 3), np.nan), np.full((T, C, 3), np.nan), np.full((T, C, 3, 3), np.nan)
    cams = {"names": list(per), "image_size": [], "K": [], "dist": [], "R": [], "t": []}
    for c, (frames, R, t, K, size, dist, posed) in enumerate(per.values()):
        col = np.searchsorted(numbers, frames)
        fR[col, c], ft[col, c], fK[col, c] = R, t, K
        ft[col[~posed], c] = np.nan
        fR[col[~posed], c] = np.nan
        first = int(np.argmax(posed))
        for key, value in zip(("image_size", "K", "dist", "R", "t"), (size, K[first], dist, R[first], t[first])):
            cams[key].append(value)
    cams = _check({k: (v if k == "names" else np.stack(v)) for k, v in cams.items()}, path)
    return {**cams, "frame_numbers": numbers, "frame_R": fR, "frame_t": ft, "frame_K": fK}


def _colmap_model(path: Path) -> Path | None:
    """The folder of a COLMAP model (cameras + images, .bin or .txt) at ``path``, or in its
    ``sparse/0``, ``0`` or ``sparse`` (where COLMAP's mapper writes it)."""
    if not path.is_dir():
        return None
    for d in (path, path / "sparse" / "0", path / "0", path / "sparse"):
        if any((d / f"cameras{e}").is_file() and (d / f"images{e}").is_file() for e in (".bin", ".txt")):
            return d
    return None


# COLMAP camera models as OpenCV's K and dist (k1, k2, p1, p2, k3): the parameter names in order
COLMAP_MODELS = {"SIMPLE_PINHOLE": ("f", "cx", "cy"), "PINHOLE": ("fx", "fy", "cx", "cy"),
                 "SIMPLE_RADIAL": ("f", "cx", "cy", "k1"), "RADIAL": ("f", "cx", "cy", "k1", "k2"),
                 "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")}


@CALIBRATION_FORMATS.register("colmap", "a COLMAP model (cameras, images: .bin or .txt; structure from motion on a "
                              "video): a pose per frame", lambda p: _colmap_model(p) is not None)
def load_colmap(path: Path) -> tuple[dict, str | None]:
    """Moving cameras from a COLMAP model, read by pycolmap (COLMAP's own reader). An image
    ``cam2/frame_000123.png`` is frame 123 of camera ``cam2`` (the last number in its name;
    the folder it sits in names the camera, ``cam1`` when none). COLMAP puts the top-left
    pixel's centre at (0.5, 0.5), OpenCV at (0, 0): the principal point moves by half a
    pixel. Images without a pose are frames with none; the unit is whatever scaled the model
    (none for structure from motion alone)."""
    import pycolmap

    from animrecon.io.masks import frame_number

    model = _colmap_model(path)
    if model is None:
        raise AnimreconError(f"{path}: no COLMAP model (cameras.bin/.txt and images.bin/.txt) here or in sparse/0")
    try:
        rec = pycolmap.Reconstruction(str(model))
    except Exception as exc:  # pycolmap raises its own error types for a corrupt model
        raise AnimreconError(f"{model}: cannot read as a COLMAP model ({str(exc).splitlines()[0][:200]})") from None
    rows: dict[str, list] = {}
    for _, image in sorted(rec.images.items()):
        n = frame_number(image.name)
        if n is None:
            raise AnimreconError(f"{model}: image {image.name!r} has no frame number in its name")
        cam = rec.cameras[image.camera_id]
        where = f"{model}: camera {image.camera_id} ({image.name})"
        names = COLMAP_MODELS.get(cam.model.name)
        if names is None:
            raise AnimreconError(f"{where}: COLMAP model {cam.model.name}; readable are {', '.join(COLMAP_MODELS)} "
                                 "(undistort first: colmap image_undistorter writes PINHOLE)")
        p = dict(zip(names, np.asarray(cam.params, np.float64)))
        fx, fy = p.get("fx", p.get("f")), p.get("fy", p.get("f"))
        K = np.array([[fx, 0, p["cx"] - 0.5], [0, fy, p["cy"] - 0.5], [0, 0, 1]])
        dist = np.array([p.get("k1", 0.0), p.get("k2", 0.0), p.get("p1", 0.0), p.get("p2", 0.0), 0.0])
        R, t = np.full((3, 3), np.nan), np.full(3, np.nan)
        if image.has_pose:
            pose = image.cam_from_world
            pose = pose() if callable(pose) else pose  # a method from pycolmap 3.12, a property before
            R, t = np.asarray(pose.rotation.matrix(), np.float64), np.asarray(pose.translation, np.float64)
        rows.setdefault(Path(image.name).parent.name or "cam1", []).append(
            (n, R, t, K, (int(cam.width), int(cam.height)), dist, image.name))
    if not rows:
        raise AnimreconError(f"{model}: the COLMAP model has no images")
    per = {}
    for name, got in sorted(rows.items()):
        got.sort(key=lambda r: r[0])
        frames = np.array([r[0] for r in got], np.int64)
        dup = frames[1:][np.diff(frames) == 0]
        if len(dup):
            raise AnimreconError(f"{model}: camera {name} has two images of frame {dup[0]}")
        sizes, dists = {r[4] for r in got}, np.stack([r[5] for r in got])
        if len(sizes) > 1:
            raise AnimreconError(f"{model}: camera {name}'s images have sizes {sorted(sizes)}: one camera, one size")
        if np.ptp(dists, axis=0).max() > 1e-9:
            raise AnimreconError(f"{model}: camera {name}'s images have different distortion: reconstruct with one "
                                 "camera per video (colmap feature_extractor --ImageReader.single_camera 1) or "
                                 "undistort first (colmap image_undistorter)")
        R, t = np.stack([r[1] for r in got]), np.stack([r[2] for r in got])
        posed = np.isfinite(R).all((1, 2)) & np.isfinite(t).all(1)
        if not posed.any():
            raise AnimreconError(f"{model}: no image of camera {name} has a pose")
        per[name] = (frames, R, t, np.stack([r[3] for r in got]), np.array(sizes.pop()), dists[0], posed)
    return _moving(per, model), None


def read_calibration(path: Path, fmt: str = "auto", units: str | None = None) -> tuple[dict, str]:
    """A known calibration in any format above: (cameras, length unit). ``units`` overrides
    (or supplies) the unit; a file that names none needs it."""
    path = Path(path)
    cams, named = CALIBRATION_FORMATS.load(path, fmt)
    unit = units or named
    if not unit:
        raise AnimreconError(f"{path}: the file does not say its length unit; give it (import-calibration --units, "
                             "or project.units in animrecon.yaml): Pose2Sim writes metres (m), anipose the unit of "
                             "its board's square length (often mm), COLMAP that of what scaled the model (an "
                             "unscaled one has none: fit it with fit_monocular.fit_scale: true)")
    return cams, unit  # each loader checked its cameras (read_calibration_toml does for TOML)


def load_cameras(path: Path, units: str | None = None, moving: bool = False):
    """Cameras for a stage: a ``cameras.h5`` artifact, or a calibration file in a format above
    read as one (an :class:`~animrecon.io.artifact.Artifact` in memory). Moving cameras are an
    error unless ``moving``: a stage that takes one pose per camera would use the first frame's."""
    from animrecon.io.artifact import Artifact, check_dims, read_artifact
    from animrecon.io.schemas import SCHEMAS

    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        art = read_artifact(path, "animrecon.cameras")
    else:
        cams, unit = read_calibration(path, units=units)
        data = {"names": np.array(cams["names"], dtype=object), "image_size": np.asarray(cams["image_size"]),
                **{k: np.asarray(cams[k], dtype=np.float64) for k in ("K", "dist", "R", "t")},
                **{k: np.asarray(cams[k]) for k in ("frame_numbers", "frame_R", "frame_t", "frame_K") if k in cams}}
        schema = SCHEMAS["animrecon.cameras"]
        check_dims(schema, data, str(path))
        art = Artifact(path, schema, schema.version_str, {"units": unit, "method": f"imported from {path.name}",
                                                          "world": "given"}, data)
    if not moving and ("frame_R" in art or "frame_t" in art):
        raise AnimreconError(f"{path}: moving cameras (a pose per frame, frame_R / frame_t): this stage takes one "
                             "pose per camera; only `fit --monocular` follows a moving camera")
    return art



def assumed_camera(name: str, size: tuple[int, int], focal_px: float, units: str, source: Path):
    """A cameras artifact (in memory) for a video whose camera nobody calibrated: camera
    ``name`` at the world's origin looking down +z, the principal point at the image centre,
    no distortion, focal ``focal_px`` (0: 1.2 times the longer side of ``size`` (W, H),
    COLMAP's guess for an unknown lens)."""
    from animrecon.io.artifact import Artifact
    from animrecon.io.schemas import SCHEMAS

    W, H = size
    f = float(focal_px) or 1.2 * max(W, H)
    K = np.array([[[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]])
    schema = SCHEMAS["animrecon.cameras"]
    data = {"names": np.array([name], dtype=object), "image_size": np.array([[W, H]]), "K": K,
            "dist": np.zeros((1, 5)), "R": np.eye(3)[None], "t": np.zeros((1, 3))}
    return Artifact(source, schema, schema.version_str, {"units": units, "world": "the camera's",
                                                         "method": f"assumed: focal {f:.0f} px"}, data)


def cameras_of(art, dtype=None, device=None):
    """The :class:`~animrecon.core.cameras.Cameras` of a cameras artifact (:func:`load_cameras`),
    float64 unless ``dtype``, on ``device``."""
    import torch

    from animrecon.core.cameras import Cameras

    f = lambda k: torch.as_tensor(np.asarray(art[k]), dtype=dtype or torch.float64, device=device)  # noqa: E731
    return Cameras(f("K"), f("dist"), f("R"), f("t"), torch.as_tensor(np.asarray(art["image_size"]), dtype=torch.long),
                   list(art.names("names")))


def frame_poses(art, name: str):
    """Camera ``name`` of a cameras artifact with moving cameras (``frame_R``, ``frame_t`` and
    maybe ``frame_K`` by ``frame_numbers``): the frame numbers it has a pose at (T,) and a
    :class:`~animrecon.core.cameras.Cameras` of T entries, one per frame, all named ``name``;
    None when the artifact's cameras are static."""
    import torch

    from animrecon.core.cameras import Cameras

    if "frame_R" not in art and "frame_t" not in art:
        return None
    if not all(k in art for k in ("frame_R", "frame_t", "frame_numbers")):
        raise AnimreconError(f"{art.path}: moving cameras need frame_numbers, frame_R and frame_t together")
    c = art.names("names").index(name)
    numbers = np.asarray(art["frame_numbers"], np.int64)
    R, t = np.asarray(art["frame_R"][:, c], np.float64), np.asarray(art["frame_t"][:, c], np.float64)
    K = np.asarray(art["frame_K"][:, c], np.float64) if "frame_K" in art else np.repeat(art["K"][c][None], len(numbers), 0)
    ok = np.isfinite(R).all((1, 2)) & np.isfinite(t).all(1) & np.isfinite(K).all((1, 2))
    n = int(ok.sum())
    f64 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)  # noqa: E731
    return numbers[ok], Cameras(f64(K[ok]), f64(np.repeat(art["dist"][c][None], n, 0)), f64(R[ok]), f64(t[ok]),
                                torch.as_tensor(np.repeat(art["image_size"][c][None], n, 0), dtype=torch.long),
                                [name] * n)


def one_camera(camera: str | None, cameras: Path, masks: Path, what: str) -> tuple[str, tuple[int, int], dict]:
    """The camera ``what`` says (e.g. "the tracks were made in", "to fit"): its name
    (``camera``, else the only one of ``cameras``, else of ``masks``) and image size (W, H),
    and the files read."""
    from animrecon.io.artifact import read_artifact

    if cameras.exists():
        art, used = read_artifact(cameras, "animrecon.cameras"), {"cameras": cameras}
        known = {n: (int(w), int(h)) for n, (w, h) in zip(art.names("names"), art["image_size"])}
    elif masks.exists():
        art, used = read_artifact(masks, "animrecon.masks"), {"masks": masks}
        H, W = art["masks"].shape[-2:]
        known = {n: (int(W), int(H)) for n in art.names("camera_names")}
    else:
        raise AnimreconError(f"{cameras}: file not found (the camera's image size is needed: `animrecon calibrate` "
                             "or `import-calibration`; or masks.h5 from `animrecon segment-import`)")
    source = next(iter(used.values())).name
    if camera is None:
        if len(known) != 1:
            raise AnimreconError(f"{source}: {len(known)} cameras ({', '.join(known)}); say which one {what} "
                                 "with --camera")
        camera = next(iter(known))
    if camera not in known:
        raise AnimreconError(f"--camera {camera}: not a camera of {source} ({', '.join(known)})")
    return camera, known[camera], used


def intrinsics_for(cfg, cameras: list[str], path_of) -> tuple[dict, str, list[str]]:
    """K (C, 3, 3), dist (C, 5), image_size (C, 2) for ``cameras``, and where they came from: board
    images (:func:`io.boards.board_intrinsics`, the board from ``calibrate.board_*``), a
    calibration file, or a focal-length guess. ``cfg``: calibrate's config; ``path_of``: the
    project's path of a configured path (``Project.path``). Also returns what to tell the user.
    """
    if cfg.boards:
        folder = path_of(cfg.boards)
        if not folder.is_dir():
            raise AnimreconError(f"{folder}: calibrate.boards is not a folder")
        from animrecon.core.boards import BoardSpec
        from animrecon.io.boards import board_intrinsics

        if len(cfg.board_squares) != 2 or min(cfg.board_squares) < 2:
            raise AnimreconError(f"calibrate.board_squares: expected [across, down] of at least 2, got {cfg.board_squares}")
        spec = BoardSpec(cfg.board_kind, tuple(cfg.board_squares), cfg.board_square_length, cfg.board_marker_length,
                         cfg.board_dictionary)
        out = board_intrinsics(folder, spec, cameras, cfg.board_max_frames)
        said = [f"{cam}: intrinsics from {views} board views, RMS {rms:.3f} px"
                for cam, views, rms in zip(cameras, out["views"], out["rms_px"])]
        return out, f"{cfg.board_kind} board images in {folder}", said
    path = path_of(cfg.intrinsics) if cfg.intrinsics else None
    if path is not None and path.exists():
        cams, _ = read_calibration(path, "auto", "m")  # the unit does not matter to intrinsics
        idx, said = match_cameras(cameras, list(cams["names"]), "the keypoints", str(path))
        told = [f"cameras matched to {path.name}: {', '.join(said)}"] if said else []
        return {k: np.asarray(cams[k])[idx] for k in ("K", "dist", "image_size")}, str(path), told
    if cfg.focal_px > 0 and len(cfg.image_size) == 2:
        W, H = cfg.image_size
        K = np.array([[cfg.focal_px, 0, (W - 1) / 2], [0, cfg.focal_px, (H - 1) / 2], [0, 0, 1]])
        C = len(cameras)
        return {"K": np.tile(K, (C, 1, 1)), "dist": np.zeros((C, 5)), "image_size": np.tile([W, H], (C, 1))}, \
            f"focal-length guess {cfg.focal_px:g} px", []
    where = f"{path}: not found; " if path is not None else ""
    raise AnimreconError(f"{where}calibrate needs intrinsics: set calibrate.intrinsics to a calibration.toml, "
                         "or calibrate.focal_px and calibrate.image_size")


def camera_datasets(one, T: int) -> dict[str, np.ndarray]:
    """fit.h5's ``camera_K``, ``camera_R``, ``camera_t``: the fitted camera at each of the T
    frames (``one``: a static camera, or one per frame), in the images' full-size pixels."""
    each = one.at_frames(range(T))
    return {f"camera_{k}": getattr(each, k).detach().cpu().double().numpy() for k in ("K", "R", "t")}

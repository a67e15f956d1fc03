"""anipose / Pose2Sim ``calibration.toml``: one ``[camera]`` section per camera with ``name``,
``size`` (width, height), ``matrix`` (3x3), ``distortions`` (k1, k2, p1, p2, k3),
``rotation`` (Rodrigues vector, world to camera) and ``translation``; then ``[metadata]``."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from animrecon.core.checks import check_cameras
from animrecon.errors import AnimreconError, ShapeError
from animrecon.io.artifact import atomic_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _num(x: float) -> str:
    return repr(float(x))


def _list(values) -> str:
    return "[ " + ", ".join(_num(v) for v in values) + ",]"


def write_calibration_toml(path: Path, cams: dict, metadata: dict | None = None) -> Path:
    """cams: names (C), image_size (C, 2), K (C, 3, 3), dist (C, 5), R (C, 3, 3), t (C, 3)."""
    lines = []
    for name, size, K, dist, R, t in zip(cams["names"], cams["image_size"], cams["K"], cams["dist"],
                                         cams["R"], cams["t"]):
        rvec = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()
        lines += [f"[{name}]", f'name = "{name}"', f"size = [ {int(size[0])}, {int(size[1])},]",
                  "matrix = [ " + ", ".join(_list(row) for row in K) + ",]",
                  f"distortions = {_list(dist)}", f"rotation = {_list(rvec)}", f"translation = {_list(t)}",
                  "fisheye = false", ""]
    lines.append("[metadata]")
    for key, value in {"adjusted": False, "error": 0.0, **(metadata or {})}.items():
        v = str(value).lower() if isinstance(value, bool) else (f'"{value}"' if isinstance(value, str) else _num(value))
        lines.append(f"{key} = {v}")
    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return Path(path)


CAMERA_KEYS = {"name", "size", "matrix", "distortions", "rotation", "translation", "fisheye"}


def read_calibration_toml(path: Path) -> tuple[dict, dict]:
    """(cams dict as for :func:`write_calibration_toml`, metadata); sections that are not
    cameras are skipped; a malformed or incomplete camera names the file, section and key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise AnimreconError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise AnimreconError(f"{path}: not valid TOML ({exc})") from None
    cams = {"names": [], "image_size": [], "K": [], "dist": [], "R": [], "t": []}
    for section, v in data.items():
        if section == "metadata" or not isinstance(v, dict):
            continue
        where = f"{path}: [{section}]"
        if "matrix" not in v:
            present = sorted(set(v) & CAMERA_KEYS)
            if len(present) >= 2:  # a camera section missing its intrinsics, not another kind of section
                raise AnimreconError(f"{where}: missing key 'matrix' (the 3x3 intrinsics; the section has "
                                     f"{', '.join(present)})")
            continue
        try:
            K = np.asarray(v["matrix"], dtype=float).reshape(3, 3)
            dist = np.zeros(5)
            d = np.asarray(v.get("distortions", []), dtype=float).ravel()
            dist[: min(5, len(d))] = d[:5]
            rvec = np.asarray(v["rotation"], dtype=float).reshape(3)
            t = np.asarray(v["translation"], dtype=float).reshape(3)
            size = np.asarray(v["size"], dtype=float).reshape(2)
        except KeyError as exc:
            raise AnimreconError(f"{where}: missing key {exc}") from None
        except (ValueError, TypeError) as exc:
            raise AnimreconError(f"{where}: malformed value ({exc})") from None
        cams["names"].append(str(v.get("name", section)))
        cams["image_size"].append(size)
        cams["K"].append(K)
        cams["dist"].append(dist)
        cams["R"].append(cv2.Rodrigues(rvec)[0] if np.isfinite(rvec).all() else np.full((3, 3), np.nan))
        cams["t"].append(t)
    if not cams["names"]:
        raise AnimreconError(f"{path}: no camera sections (with a 'matrix' key) found")
    cams = {k: (v if k == "names" else np.stack(v)) for k, v in cams.items()}
    try:
        check_cameras(cams["names"], cams["image_size"], cams["K"], cams["dist"], cams["R"], cams["t"])
    except ShapeError as exc:
        raise AnimreconError(f"{path}: {exc}") from None
    return cams, data.get("metadata", {})

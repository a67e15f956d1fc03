"""``animrecon import-keypoints``: detector outputs per camera -> ``keypoints2d.h5`` (C, T, K, 2).

Files are matched to cameras by ``--cam-regex``; cameras come in natural order (cam2 before
cam10); keypoint names are reconciled across cameras (the union, NaN where a camera lacks
one); rows are placed by their frame numbers (a DeepLabCut index or labelled image name,
an OpenPose file name), NaN where a camera has no row for a frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note, warn, wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import write_artifact
from animrecon.io.keypoints2d import KEYPOINT_FORMATS, associate_people, by_camera, merge_cameras, natural_key
from animrecon.project import Project, writes

DEFAULT_SOURCE = Path("raw") / "dlc"
SUFFIXES = {".h5", ".hdf5", ".csv", ".json", ".slp"}


def expand_sources(sources: list[Path], fmt: str) -> tuple[list[Path], dict[Path, str]]:
    """Files (and OpenPose folders) to read, and the camera of those that came from a camera's
    own folder. A folder that is not an OpenPose folder expands to the keypoint files inside it;
    a sub-folder of it holding one keypoint file (a SLEAP or anipose session: ``back/``, ``mid/``,
    ``top/``) is that camera, named by the folder."""
    out: list[Path] = []
    folders: dict[Path, str] = {}
    openpose = KEYPOINT_FORMATS.formats["openpose-json"].detect
    for s in sources:
        if not s.exists():
            raise AnimreconError(f"{s}: not found")
        if not s.is_dir() or (fmt in ("auto", "openpose-json") and openpose(s)):
            out.append(s)
            continue
        inner = sorted((p for p in s.iterdir() if p.suffix.lower() in SUFFIXES or p.is_dir()),
                       key=lambda p: natural_key(p.name))
        for p in inner:
            if not p.is_dir() or openpose(p):
                out.append(p)
                continue
            files = [q for q in sorted(p.iterdir()) if q.is_file() and q.suffix.lower() in SUFFIXES]
            if len(files) > 1:
                raise AnimreconError(f"{p}: {len(files)} keypoint files ({', '.join(q.name for q in files[:3])}); "
                                     "a camera's folder should hold one, or name the files to import")
            if files:
                out.append(files[0])
                folders[files[0]] = p.name
        if not out:
            raise AnimreconError(f"{s}: no keypoint files (.h5, .csv, .json) inside")
    return out, folders


@writes
def run(project: Project, sources: list[Path] | None = None, out: Path = Path("keypoints2d.h5"), *,
        fmt: str | None = None, cam_regex: str | None = None, individual: str | None = None,
        skeleton: str | None = None) -> Path | None:
    """Reads the 2D keypoint files ``sources`` (DeepLabCut, SLEAP, OpenPose, anipose CSV), one
    camera each; writes ``out`` (``animrecon.keypoints2d``, rows by frame number). None when
    up to date."""
    cfg = project.config("import_keypoints", format=fmt, cam_regex=cam_regex, individual=individual, skeleton=skeleton)
    sources = [project.path(s) for s in (sources or [DEFAULT_SOURCE])]
    files, folders = expand_sources(sources, cfg.format)
    by_cam = by_camera(files, cfg.cam_regex, "--cam-regex", folders)
    out = project.path(out)
    text = project.config_text(cfg)
    inputs = {cam: f for cam, f in by_cam.items()}
    key = project.start_stage("import-keypoints", text, inputs, [out])
    if key is None:
        return None
    tracks = {}
    for cam, f in by_cam.items():
        tracks[cam] = KEYPOINT_FORMATS.load(f, cfg.format, individual=cfg.individual or None, skeleton=cfg.skeleton)
    tracks, chosen = associate_people(tracks)
    cams, names, frames, xy, conf, notes, warnings = merge_cameras(tracks)
    notes += chosen
    for n in notes:
        note(f"[yellow]note:[/] {n}")
    for w in warnings:
        warn(w)
    write_artifact(out, "animrecon.keypoints2d", {
        "keypoints": xy, "confidence": conf, "camera_names": np.array(cams, dtype=object),
        "keypoint_names": np.array(names, dtype=object), "frames": frames}, units="px", config=text, inputs=inputs,
        stage_key=key, compress=True, attrs={"fps": cfg.fps} if cfg.fps else None)
    seen = np.isfinite(xy).all(-1).mean()
    gaps = int((np.diff(frames) > 1).sum())
    if gaps:
        note(f"frames {frames[0]}..{frames[-1]}: {len(frames)} recorded with {gaps} gaps between them; "
             "temporal terms are not applied across a gap")
    wrote(f"{out}: {len(cams)} cameras ({', '.join(cams)}), {xy.shape[1]} frames, "
         f"{len(names)} keypoints, {100 * seen:.0f}% detected")
    return out


def ensure_keypoints(project: Project, path: Path) -> Path:
    """``path`` resolved in the project; the default ``keypoints2d.h5`` is imported from
    ``raw/dlc`` first when it is missing and that folder exists (an ``animrecon synth`` project)."""
    resolved = project.path(path)
    if resolved.exists():
        return resolved
    if Path(path) == Path("keypoints2d.h5") and project.path(DEFAULT_SOURCE).is_dir():
        note(f"{resolved.name} is missing: importing {DEFAULT_SOURCE}/ first")
        run(project, None, path)
        return resolved
    raise AnimreconError(f"{resolved}: file not found (make it with `animrecon import-keypoints FILES...`)")

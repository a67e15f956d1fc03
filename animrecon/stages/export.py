"""``animrecon export``: a result into the tools people already open (docs/export.md).

RESULT is a template, pose or fit (multi-view, point-cloud or monocular), a track (track-gs
on a template) or 3D keypoints (points3d / keypoints3d); ``--to FILE`` names the output and
its format, from the extension or ``--format``:

- ``.glb`` / ``.gltf``: the skinned mesh, its skeleton and the motion (:mod:`animrecon.io.gltf`);
- ``.c3d`` and anipose's ``pose-3d`` ``.csv`` of the 3D keypoints (:mod:`animrecon.io.mocap`);
- ``.mp4``: the footage (frames.h5) with the fitted mesh's outline, the keypoints and the frame
  number, one camera or a grid of them (:mod:`animrecon.reports.video`).

Times are the recorded frame numbers over the frame rate the result (or an input it was made
from) records, or ``--fps``. Everything is checked before anything is written, and the output
appears whole or not at all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.console import progress, wrote
from animrecon.errors import AnimreconError
from animrecon.io.results import Result, keypoint_quality, load_result, recorded_fps, rows_of, select_frames
from animrecon.project import Project, writes

FORMATS = {".glb": "glb", ".gltf": "gltf", ".c3d": "c3d", ".csv": "anipose-csv", ".mp4": "mp4"}


def _video(project: Project, r: Result, to: Path, fps: float, cfg, camera: str | None, cameras: Path, footage: Path) -> str:
    from animrecon.io.cameras import cameras_of, load_cameras
    from animrecon.io.video import footage as footage_of, mp4_writer
    from animrecon.reports.video import layout, overlay_frames

    monocular = r.art.schema.name == "animrecon.fit" and "camera_R" in r.art
    if monocular:
        cam_art = load_cameras(project.path(cameras), moving=True) if project.path(cameras).exists() else None
        name = camera or (cam_art.names("names")[0] if cam_art is not None else "cam1")
        names = [name]
    else:
        cam_art = load_cameras(project.path(cameras))
        have = cam_art.names("names")
        names = [camera or cfg.video_camera] if camera or cfg.video_camera else have
        missing = [n for n in names if n not in have]
        if missing:
            raise AnimreconError(f"--camera {missing[0]}: not a camera of {cameras} ({', '.join(have)})")
    image, size = footage_of(project.path(footage), names) if project.path(footage).exists() else (lambda c, f: None, None)
    if monocular:  # the camera it fitted, frame by frame; the lens's distortion and size from cameras.h5
        f64 = lambda k: torch.as_tensor(np.asarray(r.art[k]), dtype=torch.float64)  # noqa: E731
        keep = rows_of(r)
        K, R, t = f64("camera_K")[keep], f64("camera_R")[keep], f64("camera_t")[keep]
        own = cam_art is not None and name in cam_art.names("names")
        c = cam_art.names("names").index(name) if own else 0
        dist = torch.as_tensor(np.asarray(cam_art["dist"][c]), dtype=torch.float64)[None] if own else torch.zeros(1, 5, dtype=torch.float64)
        full = tuple(int(v) for v in cam_art["image_size"][c]) if own else (int(round(2 * K[0, 0, 2].item())) + 1,
                                                                            int(round(2 * K[0, 1, 2].item())) + 1)
        from animrecon.core.cameras import Cameras

        size = size or full

        def cams_at(i):
            cam = Cameras(K[i:i + 1], dist, R[i:i + 1], t[i:i + 1], torch.tensor([list(full)]), names)
            return cam if size == full else cam.cropped([(0, 0, *full)], size)
    else:
        cams = cameras_of(cam_art).select([cam_art.names("names").index(n) for n in names])
        size = size or cams.size
        if cams.size != size:  # footage imported at another size than calibrated
            cams = cams.cropped([(0, 0, *cams.size)] * len(cams), size)

        def cams_at(i):
            return cams
    cols, rows, (w, h) = layout(len(names), size, cfg.video_width)
    W, H = cols * w, rows * h
    faces = r.template.faces if r.template is not None else None
    with progress() as bar, mp4_writer(to, (W, H), fps) as write:
        task = bar.add_task(f"export {to.name}", total=len(r.frames))
        for frame in overlay_frames(image, cams_at, names, size, r.frames, r.vertices, faces, r.keypoints, cfg.video_width):
            write(frame)
            bar.advance(task)
    return f"{len(r.frames)} frames of {', '.join(names)}, {W}x{H} at {fps:g} fps" + ("" if image(0, r.frames[0]) is not None
                                                                                  else " (no footage: grey)")


def _gltf(r: Result, to: Path, fmt: str, fps: float | None, cfg, max_influences: int | None) -> str:
    from animrecon.io.gltf import Keypoints, Motion, write_gltf

    times = None if fps is None else (r.frames - (r.frames[0] if len(r.frames) else 0)) / fps
    motion = None if r.pose is None else Motion(times, **r.pose)
    kp = None if r.keypoints is None else Keypoints(r.names, times, r.keypoints)
    limit = max_influences if max_influences is not None else (cfg.max_influences or None)
    s = write_gltf(to, r.template, motion, kp, binary=fmt == "glb", up=cfg.up, units=r.art.units or "m",
                   max_influences=limit, colors=r.colors, name=r.art.path.stem)
    what = [] if r.template is None else [f"{r.template.num_vertices} vertices, {r.template.num_bones} bones, "
                                          f"{s['influences']} weights per vertex" + (f" ({s['pruned']} vertices pruned to "
                                                                                     f"{limit}, renormalised)" if s["pruned"] else "")]
    if len(r.frames):
        what.append(f"{len(r.frames)} frames at {fps:g} fps")
    if r.keypoints is not None:
        what.append(f"{len(r.names)} keypoints")
    return ", ".join(what) + f"; y-up metres (from {cfg.up}-up {r.art.units or 'm'})"


@writes
def run(project: Project, result: Path, to: Path, fmt: str | None = None, template: Path | None = None,
        frames: str | None = None, fps: float | None = None, camera: str | None = None, cameras: Path = Path("cameras.h5"),
        footage: Path = Path("frames.h5"), max_influences: int | None = None) -> Path | None:
    """Write ``to`` from ``result``; None when it is up to date."""
    from animrecon.io.mocap import write_anipose_csv, write_c3d

    cfg = project.config("export", **({"format": fmt} if fmt else {}))
    result, to = project.path(result), Path(to)
    fmt = FORMATS.get(to.suffix.lower()) if cfg.format == "auto" else cfg.format
    if fmt not in FORMATS.values():
        raise AnimreconError(f"{to}: unknown export format {cfg.format if cfg.format != 'auto' else to.suffix or 'without extension'}; "
                             f"give a file ending in {', '.join(FORMATS)} or --format {'/'.join(FORMATS.values())}")
    if max_influences is not None and max_influences < 1:
        raise AnimreconError(f"--max-influences {max_influences}: expected at least 1")
    project.require({"result": result})
    r = select_frames(load_result(result, project.path(template) if template else None), frames)
    kind = r.art.schema.name
    if fmt in ("c3d", "anipose-csv", "mp4") and r.keypoints is None:
        raise AnimreconError(f"{result}: a template has no motion or keypoints to write as {fmt}; export a fit, pose, "
                             "track or points3d, or the template as .glb / .gltf")
    rate = fps or recorded_fps(r.art) or cfg.fps or None
    if rate is None and len(r.frames) > 1 and fmt != "anipose-csv":  # anipose's CSV holds frame numbers only
        raise AnimreconError(f"{result}: no frame rate recorded in it or its inputs; give --fps (or export.fps)")
    inputs = {"result": result} | ({"template": project.path(template)} if template else {})
    if fmt == "mp4":
        inputs |= {k: project.path(p) for k, p in (("cameras", cameras), ("footage", footage)) if project.path(p).exists()}
    key = project.start_stage("export", project.config_text(cfg), inputs, [to], shown=to)
    if key is None:
        return None
    if fmt in ("glb", "gltf"):
        summary = _gltf(r, to, fmt, rate, cfg, max_influences)
    elif fmt == "c3d":
        q = keypoint_quality(r)
        n = write_c3d(to, r.keypoints, r.names, rate, r.art.units or "m", r.frames, q["error"])
        summary = f"{len(r.names)} points, {n} frames at {rate:g} fps from frame {int(r.frames[0]) + 1} ({kind})"
    elif fmt == "anipose-csv":
        write_anipose_csv(to, r.keypoints, r.names, r.frames, **keypoint_quality(r))
        summary = f"{len(r.names)} keypoints x {len(r.frames)} frames, anipose pose-3d columns"
    else:
        summary = _video(project, r, to, rate, cfg, camera, cameras, footage)
    wrote(f"{to}: {summary}")
    return to

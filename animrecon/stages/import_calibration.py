"""``animrecon import-calibration FILE``: a known calibration (anipose / Pose2Sim TOML, OpenCV
or ROS YAML/XML per camera, or moving cameras with a pose per frame: NPZ, a COLMAP model) as ``cameras.h5``,
in the file's own length unit.

Cameras are renamed to the names the 2D keypoints use (``keypoints2d.h5`` when present):
``cam01``, ``cam_01`` and ``cam1`` are one camera, and what was matched is said. A camera of
the keypoints that the calibration lacks is an error; cameras the keypoints do not use are
left out. A monocular project (masks, no keypoints) gets the masks' spelling of the cameras
they share, every camera kept (:func:`masks_names`). Also writes ``calibration.toml`` beside the output (anipose / Pose2Sim layout, the
unit in its metadata; not for moving cameras, which it cannot hold) and
``reports/calibration.png`` (the camera layout; a moving camera's path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note, wrote
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.calibration_toml import write_calibration_toml
from animrecon.io.cameras import UNITS, camera_key, match_cameras, read_calibration
from animrecon.project import Project, writes


def masks_names(masks: list[str], names: list[str]) -> tuple[list[str], list[str]]:
    """The calibration's camera ``names`` spelt as the ``masks`` spell them (:func:`camera_key`;
    a lone camera in each is the same camera), and a line per renaming. A camera the masks
    lack is kept: a monocular fit needs only the one it fits."""
    if len(masks) == len(names) == 1:
        return list(masks), ([f"{masks[0]} = {names[0]} (the only camera of each)"] if masks != names else [])
    spelt = {camera_key(m): m for m in masks}
    out = [n if n in masks else spelt.get(camera_key(n), n) for n in names]
    return out, [f"{o} = {n}" for o, n in zip(out, names) if o != n]


@writes
def run(project: Project, source: Path, out: Path = Path("cameras.h5"), fmt: str = "auto", units: str | None = None,
        keypoints: Path = Path("keypoints2d.h5")) -> Path | None:
    """Reads a calibration file ``source`` (anipose/Pose2Sim TOML, OpenCV YAML/XML) in
    ``units``, its cameras matched to those of ``keypoints`` when present; writes ``out``
    (``animrecon.cameras``) and ``calibration.toml``. None when up to date."""
    from animrecon.errors import AnimreconError

    source, out, kp_path = project.path(source), project.path(out), project.path(keypoints)
    role, kind = "keypoints", "animrecon.keypoints2d"
    if not kp_path.exists():  # a monocular project: match the cameras of its masks
        kp_path, role, kind = project.path("masks.h5"), "masks", "animrecon.masks"
    if units is not None and units not in UNITS:
        raise AnimreconError(f"--units: expected one of {', '.join(UNITS)}, got {units!r}")
    inputs = {"calibration": source} | ({role: kp_path} if kp_path.exists() else {})
    text = f"import_calibration:\n  format: {fmt}\n  units: {units}\n"
    key = project.start_stage("import-calibration", text, inputs, [out])
    if key is None:
        return None
    cams, unit = read_calibration(source, fmt, units)
    names = list(cams["names"])
    order = list(range(len(names)))
    if kp_path.exists() and role == "keypoints":
        wanted = read_artifact(kp_path, kind).names("camera_names")
        order, said = match_cameras(wanted, names, kp_path.name, str(source))
        if said:
            note(f"cameras matched to {kp_path.name}: {', '.join(said)}")
        left = [n for i, n in enumerate(names) if i not in order]
        if left:
            note(f"not in {kp_path.name}, left out: {', '.join(left)}")
        names = wanted
    elif kp_path.exists():  # the masks' spelling of each camera they share; one camera each is the same one
        names, said = masks_names(read_artifact(kp_path, kind).names("camera_names"), names)
        if said:
            note(f"cameras named as in {kp_path.name}: {', '.join(said)}")
    sel = {k: np.asarray(cams[k])[order] for k in ("image_size", "K", "dist", "R", "t")}
    moving = {k: np.asarray(cams[k])[:, order] for k in ("frame_R", "frame_t", "frame_K") if k in cams}
    if moving:
        moving["frame_numbers"] = np.asarray(cams["frame_numbers"])
    write_artifact(out, "animrecon.cameras", {**sel, **moving, "names": np.array(names, dtype=object)}, units=unit,
                   config=text, inputs=inputs, stage_key=key, attrs={"method": f"imported from {source.name}",
                                                               "world": "given"})
    toml = out.with_name("calibration.toml") if out.name == "cameras.h5" else out.with_suffix(".toml")
    if moving:  # a calibration.toml holds one pose per camera: it would say the camera stood still
        toml = None
    elif toml.resolve() != source.resolve():
        write_calibration_toml(toml, {"names": names, **sel}, {"units": unit, "method": f"imported from {source.name}"})
    from animrecon.reports.calibrate import layout_png

    R, t, shown = sel["R"], sel["t"], names
    if moving:  # the path of each camera: a pose every few frames
        T = len(moving["frame_numbers"])
        pick = [(f, c) for f in range(0, T, max(1, T // 12)) for c in range(len(names))
                if np.isfinite(moving["frame_R"][f, c]).all() and np.isfinite(moving["frame_t"][f, c]).all()]
        R, t = np.stack([moving["frame_R"][f, c] for f, c in pick]), np.stack([moving["frame_t"][f, c] for f, c in pick])
        shown = [f"{names[c]} @{moving['frame_numbers'][f]}" for f, c in pick]
    layout_png(project.path("reports") / "calibration.png", R, t, shown, np.zeros((0, 3)), None, unit,
               title=f"import-calibration: {source.name} ({unit})")
    if moving:
        posed = np.isfinite(moving["frame_t"]).all(-1).sum(0)
        what = ", ".join(f"{n} posed at {p} of {len(moving['frame_numbers'])} frames" for n, p in zip(names, posed))
        wrote(f"{out}: {len(names)} moving cameras ({what}) from {source.name}, units {unit}; reports/calibration.png")
    else:
        wrote(f"{out}: {len(names)} cameras ({', '.join(names)}) from {source.name}, units {unit}; "
              f"{toml.name}, reports/calibration.png")
    return out

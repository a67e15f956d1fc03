"""``animrecon import-calibration FILE``: a known calibration (anipose / Pose2Sim TOML, OpenCV
or ROS YAML/XML per camera, or moving cameras with a pose per frame as NPZ) as ``cameras.h5``,
in the file's own length unit.

Cameras are renamed to the names the 2D keypoints use (``keypoints2d.h5`` when present):
``cam01``, ``cam_01`` and ``cam1`` are one camera, and what was matched is said. A camera of
the keypoints that the calibration lacks is an error; cameras the keypoints do not use are
left out. Also writes ``calibration.toml`` beside the output (anipose / Pose2Sim layout, the
unit in its metadata; not for moving cameras, which it cannot hold) and
``reports/calibration.png`` (the camera layout; a moving camera's path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import note, wrote
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.calibration_toml import write_calibration_toml
from animrecon.io.cameras import UNITS, match_cameras, read_calibration
from animrecon.project import Project, writes


@writes
def run(project: Project, source: Path, out: Path = Path("cameras.h5"), fmt: str = "auto", units: str | None = None,
        keypoints: Path = Path("keypoints2d.h5")) -> Path | None:
    """Reads a calibration file ``source`` (anipose/Pose2Sim TOML, OpenCV YAML/XML) in
    ``units``, its cameras matched to those of ``keypoints`` when present; writes ``out``
    (``animrecon.cameras``) and ``calibration.toml``. None when up to date."""
    from animrecon.errors import AnimreconError

    source, out, kp_path = project.path(source), project.path(out), project.path(keypoints)
    if units is not None and units not in UNITS:
        raise AnimreconError(f"--units: expected one of {', '.join(UNITS)}, got {units!r}")
    inputs = {"calibration": source} | ({"keypoints": kp_path} if kp_path.exists() else {})
    text = f"import_calibration:\n  format: {fmt}\n  units: {units}\n"
    key = project.start_stage("import-calibration", text, inputs, [out])
    if key is None:
        return None
    cams, unit = read_calibration(source, fmt, units)
    names = list(cams["names"])
    order = list(range(len(names)))
    if kp_path.exists():
        wanted = read_artifact(kp_path, "animrecon.keypoints2d").names("camera_names")
        order, said = match_cameras(wanted, names, kp_path.name, str(source))
        if said:
            note(f"cameras matched to {kp_path.name}: {', '.join(said)}")
        left = [n for i, n in enumerate(names) if i not in order]
        if left:
            note(f"not in {kp_path.name}, left out: {', '.join(left)}")
        names = wanted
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

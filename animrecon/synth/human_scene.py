"""The human preset of ``animrecon synth``: a 4-camera 1088x1920 capture of a walking person
with a bystander, detections as rough as OpenPose's (:mod:`animrecon.synth.human`).

Layout written::

    DIR/raw/openpose/camXX_json/camXX_<frame>_keypoints.json   BODY_25B, every person detected
    DIR/raw/calibration.toml          the true cameras, Pose2Sim's naming (cam_01) and units (m)
    DIR/truth/cameras.h5              the cameras (metres)
    DIR/truth/keypoints3d.h5          the subject's BODY_25B keypoints (metres)
    DIR/truth/keypoints2d.h5          their true pixels, confidence 1 where inside the image
    DIR/reports/contact_sheet.png     frame 0 of each camera: the subject's and the bystander's detections
"""

from __future__ import annotations

import json

import numpy as np

from animrecon.console import progress
from animrecon.io.artifact import atomic_path, write_artifact
from animrecon.io.calibration_toml import write_calibration_toml
from animrecon.io.keypoints2d import OPENPOSE_BODY25B as NAMES
from animrecon.project import Project
from animrecon.synth.presets import Preset


def _people_json(people: list[np.ndarray]) -> str:
    """OpenPose's per-frame JSON: each person's x, y, c triples, 0, 0, 0 where not detected."""
    out = []
    for kp in people:
        flat = [round(float(v), 3) for row in np.nan_to_num(kp) for v in row]
        out.append({"person_id": [-1], "pose_keypoints_2d": flat, "face_keypoints_2d": [],
                    "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": []})
    return json.dumps({"version": 1.3, "people": out})


def synth_human(project: Project, cfg, preset: Preset, seed: int, key: str, text: str) -> dict:
    from animrecon.synth.human import camera_ring, detect, person, project_all
    from animrecon.synth.presets import created_stamp

    root, stamp = project.root, created_stamp()
    rng_motion, rng_other, rng_cams, rng_obs, rng_order = (np.random.default_rng(s) for s in
                                                           np.random.SeedSequence(seed).spawn(5))
    T, fps = preset.frames, preset.fps
    X = person(T, fps, rng_motion)
    angle = rng_other.uniform(0, 2 * np.pi)
    other = person(T, fps, rng_other, walk_radius=0.0, centre=2.2 * np.array([np.cos(angle), np.sin(angle)]),
                   bursts=2)
    cams = camera_ring(preset.cameras, rng_cams, size=preset.size)
    uv, inside = project_all(X, cams)
    uv_o, inside_o = project_all(other, cams)
    det = detect(uv, inside, uv_o, inside_o, fps, rng_obs)
    C = len(cams["names"])
    common = dict(units="m", config=text, stage_key=key, created=stamp)
    names = np.array(NAMES, dtype=object)
    truth = root / "truth"
    write_artifact(truth / "cameras.h5", "animrecon.cameras", {**cams, "names": np.array(cams["names"], dtype=object)},
                   **common)
    pose2sim = {**cams, "names": [f"cam_{i + 1:02d}" for i in range(C)]}
    write_calibration_toml(root / "raw" / "calibration.toml", pose2sim,
                           {"units": "m", "source": f"animrecon synth {preset.name} --seed {seed}"})
    write_artifact(truth / "keypoints3d.h5", "animrecon.keypoints3d", {"keypoints": X, "keypoint_names": names},
                   attrs={"fps": fps}, **common)
    write_artifact(truth / "keypoints2d.h5", "animrecon.keypoints2d", {
        "keypoints": uv, "confidence": inside.astype(np.float64), "camera_names": np.array(cams["names"], dtype=object),
        "keypoint_names": names}, units="px", config=text, stage_key=key, created=stamp)
    picked_other = np.zeros((C, T), dtype=bool)
    with progress() as bar:
        task = bar.add_task(f"writing OpenPose JSON for {C} cameras x {T} frames", total=C)
        for c, cam in enumerate(cams["names"]):
            folder = root / "raw" / "openpose" / f"{cam}_json"
            folder.mkdir(parents=True, exist_ok=True)
            for t in range(T):
                people = []
                if det["confidence"][c, t].any():
                    people.append(np.column_stack([det["xy"][c, t], det["confidence"][c, t]]))
                if det["conf_other"][c, t].any():
                    people.append(np.column_stack([det["xy_other"][c, t], det["conf_other"][c, t]]))
                    mean = [p[:, 2].mean() for p in people]
                    picked_other[c, t] = int(np.argmax(mean)) == len(people) - 1
                if len(people) > 1 and rng_order.random() < 0.5:  # OpenPose lists people in no fixed order
                    people = people[::-1]
                with atomic_path(folder / f"{cam}_{t:012d}_keypoints.json") as tmp:
                    tmp.write_text(_people_json(people))
            bar.advance(task)
    from animrecon.io.keypoints2d import layout_segments
    from animrecon.plots import skeleton_sheet_png

    limbs = [(NAMES.index(a), NAMES.index(b)) for a, b in layout_segments("body25b")]
    limbs += [(NAMES.index(a), NAMES.index(b)) for a, b in (("LShoulder", "RShoulder"), ("LHip", "RHip"),
                                                             ("LShoulder", "LHip"), ("RShoulder", "RHip"),
                                                             ("UpperNeck", "HeadTop"), ("Nose", "UpperNeck"))]
    skeleton_sheet_png(root / "reports" / "contact_sheet.png",
                       [("subject", "tab:green", det["xy"][:, 0]), ("bystander", "0.55", det["xy_other"][:, 0])],
                       limbs, cams["names"], preset.size,
                       title=f"animrecon synth {preset.name} --seed {seed}: frame 0 as the detector saw it")
    W, H = preset.size
    shank = float(np.median(np.linalg.norm(X[:, NAMES.index("RKnee")] - X[:, NAMES.index("RAnkle")], axis=1)))
    seen = det["confidence"] > 0
    return {"config": {"import_keypoints": {"skeleton": "body25b"}, "triangulate": {"skeleton": "body25b"},
                       "calibrate": {"scale_keypoints": ["RKnee", "RAnkle"], "scale_length": round(shank, 6),
                                     "units": "m"}},
            "units": "m", "fps": fps, "cameras": cams["names"], "frames": T, "image_size": [W, H],
            "keypoints": len(NAMES), "detected_fraction": float(seen.mean()),
            "noise_px": {cam: round(float(np.median(det["sigma_px"][c])), 2) for c, cam in enumerate(cams["names"])},
            "swapped": int(det["swapped"].sum()), "wrong_person_keypoints": int(det["wrong_person"].sum()),
            "bystander_most_confident_frames": int(picked_other.sum()), "lost_frames": int(det["lost"].sum()),
            "occluded": int(det["occluded"].sum())}

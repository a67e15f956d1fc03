"""The filmed scenes of ``animrecon synth``: an animal walking before a ring of cameras (still,
or flying round it), and what DeepLabCut, a segmenter, a CSE model and a point tracker would
give of it; the bee with a CT scan of it, or the PIG in a spotted coat (see
:mod:`animrecon.stages.synth` for the layout)."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from animrecon.console import progress
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, write_artifact
from animrecon.io.calibration_toml import write_calibration_toml
from animrecon.io.dlc import write_dlc_h5
from animrecon.io.template import write_template
from animrecon.models.template import PoseParams, Template
from animrecon.project import Project
from animrecon.synth.presets import DLC_SCORER, Preset, created_stamp


def write_png(path: Path, image: np.ndarray) -> None:
    """PNG via OpenCV (RGB in, 8 or 16 bit), atomically."""
    import cv2

    img = image[..., ::-1] if image.ndim == 3 else image
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
        if not ok:
            raise AnimreconError(f"{path}: PNG encoding failed")
        tmp.write_bytes(buf.tobytes())


def keypoint_tolerance(template: Template) -> np.ndarray:
    """(K,) how deep each keypoint sits inside the surface: its largest distance to the
    vertices it is made of (0 for a keypoint on one vertex)."""
    M = template.keypoint_map.coalesce()
    k, v = M.indices()
    kp = (M.to_dense() @ template.vertices).numpy()
    d = np.linalg.norm(template.vertices.numpy()[v.numpy()] - kp[k.numpy()], axis=1)
    out = np.zeros(len(kp))
    np.maximum.at(out, k.numpy(), d)
    return out


BODY_LENGTH = {"bee": ("head_front", "abdomen_tip"), "pig": ("jaw_end", "tail1")}  # what a biologist measures


def body_length(template: Template, params: PoseParams, pair: tuple[str, str]) -> dict:
    """``fit_monocular.scale_keypoints`` and ``scale_length``: the individual's length between
    the keypoints ``pair`` in the rest pose (its bone scales and size, the joints straight), as
    measured on the animal (the head's front to the abdomen's tip of a bee, snout to tail root
    of a pig)."""
    rest = PoseParams(theta=torch.zeros_like(params.theta[0]), beta=params.beta, scale=params.scale)
    kp = template(rest).keypoints.numpy()
    a, b = (template.keypoint_names.index(n) for n in pair)
    return {"scale_keypoints": list(pair), "scale_length": round(float(np.linalg.norm(kp[a] - kp[b])), 6)}


def on_the_floor(template: Template, params: PoseParams, motion, units: str) -> float:
    """Lift or lower each frame of the walk (``params`` and ``motion``'s translations, in place)
    so that its lowest vertex rests on a floor z = const, as a walking animal's stance feet
    do (its bob then follows its legs); the floor's height, the median lowest point before,
    rounded (to 0.01 mm or 0.1 mm in metres)."""
    low = template(params).vertices[..., 2].amin(-1).numpy()
    floor = round(float(np.median(low)), 2 if units == "mm" else 4)
    motion.translation[:, 2] += floor - low
    params.translation = torch.as_tensor(motion.translation, dtype=torch.float64)
    return floor


def _names(x) -> np.ndarray:
    return np.array(list(x), dtype=object)


class CueRecorder:
    """The dense cues a monocular fit uses, made from the renders as they come (``synth`` with a
    preset that has ``cues``): per camera the true vertex maps and, for 128 vertices seen in the
    first frame, their projections and visibility; :meth:`write` turns them into what a CSE
    model and a point tracker would report (:mod:`animrecon.synth.observe`), in
    ``raw/cse/CAM.npz`` (vertex + confidence maps) and ``raw/tracks/CAM.npz`` (CoTracker
    layout), with the truth in ``truth/tracks/CAM.npz``."""

    def __init__(self, C: int, T: int, rng: np.random.Generator, points: int = 128):
        self.rng, self.points = rng, points
        self.maps: list[list[np.ndarray]] = [[] for _ in range(C)]
        self.chosen: list[np.ndarray] | None = None
        self.uv, self.vis = np.zeros((C, T, points, 2)), np.zeros((C, T, points), bool)

    def add(self, t: int, views, V: np.ndarray, cams: dict) -> None:
        from animrecon.synth.render import keypoint_visibility

        if self.chosen is None:
            seen = [np.unique(m[m >= 0]) for m in views.vertex]
            self.chosen = [self.rng.choice(s, self.points, replace=len(s) < self.points) for s in seen]
        for c, m in enumerate(views.vertex):
            self.maps[c].append(m)
        ids = np.concatenate(self.chosen)
        uv, vis = keypoint_visibility(V[ids], cams, views.depth, np.zeros(len(ids)))
        P = self.points
        for c in range(len(self.chosen)):
            self.uv[c, t], self.vis[c, t] = uv[c, c * P:(c + 1) * P], vis[c, c * P:(c + 1) * P]

    def write(self, root: Path, names: list[str], template: Template) -> None:
        from scipy.spatial import cKDTree

        from animrecon.io.arrays import write_npz
        from animrecon.synth.observe import observe_correspondences, observe_tracks

        rest = template.vertices.numpy()
        neighbours = cKDTree(rest).query(rest, k=12)[1][:, 1:]
        mirror, part_of = template.mirror.numpy(), template.part_labels.numpy()
        for c, cam in enumerate(names):
            vertex, conf = observe_correspondences(np.stack(self.maps[c]), mirror, neighbours, self.rng, part_of)
            xy, vis = observe_tracks(self.uv[c], self.vis[c], self.rng)
            for path, arrays in ((root / "raw" / "cse" / f"{cam}.npz", {"vertex": vertex, "confidence": conf}),
                                 (root / "raw" / "tracks" / f"{cam}.npz",
                                  {"pred_tracks": xy[None].astype(np.float32), "pred_visibility": vis[None]}),
                                 (root / "truth" / "tracks" / f"{cam}.npz",
                                  {"vertex": self.chosen[c], "tracks": self.uv[c], "visible": self.vis[c]})):
                write_npz(path, arrays)


@dataclass
class Subject:
    """What a filmed scene films: the animal as filmed, the template the project gets (the
    PIG's: without the coat it is filmed in), its motion, the length unit, where the cameras
    look (None: at the animal, followed as it walks), and :func:`animrecon.synth.rig.ring_rig`'s
    distances."""

    filmed: Template
    template: Template
    motion: object  # animrecon.synth.motion.Motion
    units: str
    target: tuple[float, float, float] | None
    rig: dict


def subject(preset: Preset, cfg, rng_motion: np.random.Generator, rng_coat: np.random.Generator) -> Subject:
    from animrecon.synth.motion import bee_motion, pig_motion

    if preset.creature == "bee":
        from animrecon.synth.bee import build_bee

        bee = build_bee()
        return Subject(bee, bee, bee_motion(bee, preset.frames, preset.fps, rng_motion), "mm", (0.0, 0.0, -2.0), {})
    from animrecon.io.bundled import model_dir
    from animrecon.io.pig import load_pig
    from animrecon.synth.pig_scene import pig_coat

    pig = load_pig(model_dir(cfg.pig_model or "pig"))
    coated = replace(pig, vertex_colors=torch.as_tensor(pig_coat(pig, rng_coat)))
    # 2.5 m away, the pig (0.67 m) walking round a 0.15 m circle fills about half the frame's width
    return Subject(coated, pig, pig_motion(pig, preset.frames, preset.fps, rng_motion), "m", None,
                   {"distance": 2.5, "mm_per_px_full": 6.5e-4})


def synth_video(project: Project, cfg, preset: Preset, seed: int, key: str, text: str) -> dict:
    from animrecon.synth.ct import BUILD_ISO_LEVEL, BUILD_MAX_LEVEL, ISO_LEVEL, ct_scan
    from animrecon.synth.observe import mirror_index, observe_keypoints
    from animrecon.synth.render import RayRenderer, keypoint_visibility
    from animrecon.synth.rig import orbit, ring_rig

    root, stamp = project.root, created_stamp()
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]  # the first 5 as before
    rng_motion, rng_cams, rng_obs, rng_img, rng_ct, rng_cues = streams
    sub = subject(preset, cfg, rng_motion, rng_ct)  # a filmed PIG has no CT scan: its stream draws the coat
    template, motion, units = sub.template, sub.motion, sub.units
    write_template(root / "template.h5", template, config=text, stage_key=key, created=stamp)
    T = preset.frames
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    params = PoseParams(theta=f64(motion.theta), beta=f64(motion.beta), scale=f64(motion.scale),
                        rotation=f64(motion.rotation), translation=f64(motion.translation))
    floor = on_the_floor(template, params, motion, units)
    out = template(params)
    V, J, KP = out.vertices.numpy(), out.joints.numpy(), out.keypoints.numpy()
    target = V[0].mean(0) if sub.target is None else np.asarray(sub.target)
    cams = ring_rig(preset.cameras, preset.size, rng_cams, target=target, **sub.rig)
    C, (W, H) = len(cams["names"]), preset.size
    common = dict(units=units, config=text, stage_key=key, created=stamp)
    truth = root / "truth"
    moving = {}
    if preset.orbit:  # the rig flies round the animal: a pose per frame, as structure from motion would give
        fR, ft = orbit(cams, T, preset.orbit, target, V.mean(1) if sub.target is None else None)
        moving = {"frame_numbers": np.arange(T), "frame_R": fR, "frame_t": ft}
        from animrecon.io.arrays import write_npz

        for c, cam in enumerate(cams["names"]):
            write_npz(root / "raw" / "cameras" / f"{cam}.npz", {
                "R": fR[:, c], "t": ft[:, c], "K": cams["K"][c], "dist": cams["dist"][c],
                "image_size": cams["image_size"][c], "frames": np.arange(T), "units": np.array(units)})
    else:
        write_calibration_toml(root / "raw" / "calibration.toml", cams,
                               {"units": units, "source": f"animrecon synth {preset.name} --seed {seed}"})
    write_artifact(truth / "cameras.h5", "animrecon.cameras", {**cams, **moving, "names": _names(cams["names"])},
                   **common)
    at = lambda t: {**cams, "R": moving["frame_R"][t], "t": moving["frame_t"][t]} if moving else cams  # noqa: E731
    write_artifact(truth / "pose.h5", "animrecon.pose", {
        "theta": motion.theta, "beta": motion.beta, "scale": motion.scale, "rotation": motion.rotation,
        "translation": motion.translation, "vertices": V, "joints": J, "keypoints": KP,
        "bone_names": _names(template.bone_names), "keypoint_names": _names(template.keypoint_names)},
        compress=True, attrs={"fps": preset.fps}, **common)
    write_artifact(truth / "keypoints3d.h5", "animrecon.keypoints3d",
                   {"keypoints": KP, "keypoint_names": _names(template.keypoint_names)}, **common)

    parts = (template.faces.numpy(), sub.filmed.vertex_colors.numpy(), template.part_labels.numpy())
    renderer = None if moving else RayRenderer(cams, *parts)  # a moving rig's: made per frame, below
    tol = keypoint_tolerance(template) * float(motion.scale.max() * motion.beta.max())
    max_depth = float(np.linalg.norm(cams["t"], axis=1).max() * 1.2)
    depth_scale = 10.0 ** np.ceil(np.log10(max_depth / 60000.0))
    uv_all = np.zeros((C, T, len(tol), 2))
    vis_all = np.zeros((C, T, len(tol)), dtype=bool)
    first = None
    cues = CueRecorder(C, T, rng_cues) if preset.cues else None
    with progress() as bar:
        task = bar.add_task(f"rendering {C} views x {T} frames", total=T)
        for t in range(T):
            if moving:  # the rays of this frame's camera poses
                renderer = RayRenderer(at(t), *parts)
            views = renderer.render(V[t], rng_img, noise=cfg.image_noise)
            uv, vis = keypoint_visibility(KP[t], at(t), views.depth, tol)
            uv_all[:, t], vis_all[:, t] = uv, vis
            for c, cam in enumerate(cams["names"]):
                name = f"frame_{t:04d}.png"
                write_png(root / "raw" / "frames" / cam / name, views.rgb[c])
                write_png(root / "raw" / "masks" / cam / name, views.mask[c].astype(np.uint8) * 255)
                write_png(truth / "parts" / cam / name, views.parts[c])
                dep = np.nan_to_num(views.depth[c] / depth_scale, nan=0.0)
                write_png(truth / "depth" / cam / name, np.clip(np.round(dep), 0, 65535).astype(np.uint16))
            if t == 0:
                first = views
            if cues is not None:
                cues.add(t, views, V[t], at(t))
            bar.advance(task)
    write_artifact(truth / "keypoints2d.h5", "animrecon.keypoints2d", {
        "keypoints": uv_all, "confidence": vis_all.astype(np.float64), "camera_names": _names(cams["names"]),
        "keypoint_names": _names(template.keypoint_names)}, units="px", config=text, stage_key=key, created=stamp)
    obs = observe_keypoints(uv_all, vis_all, cams["image_size"], mirror_index(template.keypoint_names), rng_obs,
                            sigma=cfg.keypoint_sigma_px, outlier_rate=cfg.outlier_rate, swap_rate=cfg.swap_rate)
    for c, cam in enumerate(cams["names"]):
        write_dlc_h5(root / "raw" / "dlc" / f"{cam}{DLC_SCORER}.h5", obs["xy"][c], obs["likelihood"][c],
                     template.keypoint_names, DLC_SCORER)

    if cues is not None:
        cues.write(root, cams["names"], template)
    from animrecon.plots import contact_sheet_png

    contact_sheet_png(root / "reports" / "contact_sheet.png", first.rgb, first.mask, obs["xy"][:, 0], vis_all[:, 0],
                      cams["names"], title=f"animrecon synth {preset.name} --seed {seed}: frame 0 "
                      "(dots: visible detections, crosses: occluded; outline: silhouette)")
    # a length a user could measure on the specimen: the rigid keypoint pair seen together most often
    from animrecon.models.template import rigid_keypoint_segments

    names = template.keypoint_names
    both = [(int(((vis_all[:, :, a] & vis_all[:, :, b]).sum(0) >= 2).sum()), a, b)
            for a, b in rigid_keypoint_segments(template)]
    _, a, b = max(both)
    known = (names[a], names[b])
    length = float(np.linalg.norm(KP[0, a] - KP[0, b]))
    manifest = {"config": {"calibrate": {"scale_keypoints": list(known), "scale_length": round(length, 6), "units": units},
                           "fit_monocular": {**body_length(template, params, BODY_LENGTH[preset.creature]),
                                             "floor": [0.0, 0.0, 1.0, -floor]},
                           "import_keypoints": {"fps": preset.fps}},
                "units": units, "depth_scale": depth_scale, "fps": preset.fps, "cameras": cams["names"],
                "frames": T, "image_size": [W, H], "keypoints": len(template.keypoint_names),
                "moving_cameras": f"{preset.orbit:g} degrees a frame round the animal" if moving else "no",
                "visible_fraction": float(vis_all.mean()), "outliers": int(obs["outlier"].sum()),
                "swapped": int(obs["swapped"].sum()), "dlc_scorer": DLC_SCORER}
    if preset.ct_voxel > 0:
        import tifffile

        scan = ct_scan(template.vertices.numpy(), template.faces.numpy(), preset.ct_voxel, rng_ct)
        ct_dir = root / "raw" / "ct"
        ct_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(ct_dir / "scan.tif") as tmp:
            tifffile.imwrite(tmp, scan.volume, imagej=True, resolution=(1 / scan.voxel_size, 1 / scan.voxel_size),
                             metadata={"spacing": scan.voxel_size, "unit": "mm", "axes": "ZYX"})
        with atomic_path(ct_dir / "scan.npy") as tmp:
            with open(tmp, "wb") as f:
                np.save(f, scan.volume)
        info = {"voxel_size": scan.voxel_size, "units": "mm", "axes": "zyx", "origin_xyz": scan.origin.tolist(),
                "iso_level": ISO_LEVEL, "mounting_pin": scan.pin, "shape_zyx": list(scan.volume.shape)}
        with atomic_path(ct_dir / "scan.json") as tmp:
            tmp.write_text(json.dumps(info, indent=2) + "\n")
        manifest["ct"] = info
        manifest["config"]["build_template"] = {"iso_level": BUILD_ISO_LEVEL, "max_level": BUILD_MAX_LEVEL}
    return manifest

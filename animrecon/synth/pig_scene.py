"""The quadruped preset of ``animrecon synth``: the PIG model seen by three depth cameras,
ground-truth body measurements, and a shape / pose population of registered meshes.

Layout written::

    DIR/template.h5, template.ply          the PIG template (metres)
    DIR/raw/depth/{left,right,top}.ply     partial, noisy clouds in each camera's frame
    DIR/raw/depth/camera_to_world.json     ground-truth 4x4 camera-to-world transforms
    DIR/raw/depth_png/{view}.png           the same views as 16-bit depth images (millimetres),
    DIR/raw/depth_png/camera_to_world.json, intrinsics.json   with their poses and intrinsics
    DIR/raw/dlc_depth/{view}DLC_....h5     2D surface landmarks per depth view, DeepLabCut's layout
    DIR/raw/population/shapes/shape_XXX.ply, poses/pose_XXX.ply   registered meshes, one topology
    DIR/truth/depth_cameras.h5             the depth cameras (world to camera)
    DIR/truth/pose.h5                      the animal in the depth scene (with ``synth.ssm``, its
                                           shape is a draw from that shape model)
    DIR/truth/measurements.h5              nine measurements: the scene animal (subject: the
                                           folder's name), then each shape of the population
    DIR/truth/measurements.csv             the scene animal's, as a table of manual measurements
    DIR/truth/population_shape.h5, population_pose.h5
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon.console import note
from animrecon.core.cameras import project
from animrecon.core.measurements import measure_all, named_points
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, write_artifact
from animrecon.io.bundled import model_dir
from animrecon.io.depth import depth_to_points
from animrecon.io.dlc import write_dlc_h5
from animrecon.io.measurements import write_measurements_csv
from animrecon.io.mesh import write_mesh, write_point_cloud
from animrecon.io.pig import FILES, PIG_LANDMARKS, load_pig, pig_measurements
from animrecon.io.template import write_template
from animrecon.models.template import PoseParams, Template, sparse_from_dense
from animrecon.project import Project
from animrecon.synth.motion import individual_shape, squash_into_limits
from animrecon.synth.presets import Preset
from animrecon.synth.render import camera_rays, ray_array
from animrecon.synth.rig import depth_rig


def random_pose(template: Template, rng: np.random.Generator, sd: float = 0.15) -> np.ndarray:
    """A plausible standing/walking pose (B, 3): small joint rotations, root upright."""
    theta = sd * rng.standard_normal((template.num_bones, 3))
    theta[0] = 0
    return squash_into_limits(theta, template.joint_limits.numpy(), margin=0.5)


def pig_coat(template: Template, rng: np.random.Generator, spots: int = 24) -> np.ndarray:
    """A spotted coat for the PIG (N, 3) in 0..1, what the video presets film (the project's
    template keeps the model's one colour: the fit has to find the coat): pink skin, dark
    soft-edged spots, a darker snout tip, ear tips and hooves."""
    V = template.vertices.numpy()
    names, parts = template.part_names, template.part_labels.numpy()
    N = len(V)
    col = np.tile([0.88, 0.66, 0.60], (N, 1)) * (1 + 0.04 * rng.standard_normal((N, 1)))
    for c, r in zip(V[rng.choice(N, spots, replace=False)], rng.uniform(0.02, 0.05, spots)):
        a = np.exp(-(np.linalg.norm(V - c, axis=1) / r) ** 4)[:, None]
        col = col * (1 - a) + a * np.array([0.33, 0.22, 0.18])
    legs = np.isin(parts, [names.index(n) for n in names if n.endswith("_LEG")])
    col[legs & (V[:, 2] < V[:, 2].min() + 0.03)] = [0.22, 0.2, 0.19]  # hooves
    head = parts == names.index("HEAD")
    col[head & (V[:, 0] > V[head, 0].max() - 0.025)] = [0.72, 0.42, 0.42]  # the snout's tip
    ears = np.isin(parts, [names.index("L_EAR"), names.index("R_EAR")])
    col[ears] *= 0.85
    return np.clip(col, 0, 1)


def scene_meshes(floor_z: float, rng: np.random.Generator, k: float = 1.0):
    """Floor, passage walls and clutter boxes as open3d meshes (metres), ``k`` times the
    pig pen's size."""
    import open3d as o3d

    parts = []
    floor = o3d.geometry.TriangleMesh.create_box(3.0 * k, 2.0 * k, 0.02)
    floor.translate([-1.5 * k, -1.0 * k, floor_z - 0.02])
    parts.append(floor)
    for y in (-0.6, 0.58):  # passage walls, with gaps where the side cameras look through
        for x0, x1 in ((-1.5, -0.45), (0.45, 1.5)):
            wall = o3d.geometry.TriangleMesh.create_box((x1 - x0) * k, 0.02, 1.0 * k)
            wall.translate([x0 * k, y * k, floor_z])
            parts.append(wall)
    for _ in range(4):  # clutter
        size = rng.uniform(0.08, 0.25, 3) * k
        box = o3d.geometry.TriangleMesh.create_box(*size)
        box.translate([rng.uniform(-1.2, 1.0) * k, (rng.choice([-0.95, 0.7]) + rng.uniform(0, 0.1)) * k, floor_z])
        parts.append(box)
    return parts


# what makes the PIG a cow: per-bone scales by bone name (legs long, body long and deep, neck
# longer), and the overall size
CATTLE = {"size": 2.6, "bones": (("leg", 1.7), ("knee", 1.7), ("foot", 1.7), ("heel", 1.7), ("toe", 1.7),
                                  ("ball", 1.7), ("spine", 1.4), ("hip", 1.2), ("neck", 1.3))}
# a cattle DeepLabCut project's keypoint names and the PIG landmarks they are (None: none)
CATTLE_NAMES = {"nose": "nose", "poll": "poll", "withers_h": "withers", "back_mid": "mid_back", "hip_h": "tail_head",
                "shoulder_r": "R_shoulder", "shoulder_l": "L_shoulder", "hook_r": "R_hook", "hook_l": "L_hook",
                "pin_r": "R_pin", "pin_l": "L_pin", "hipjoint_r": "R_hip_joint", "hipjoint_l": "L_hip_joint",
                "hoof_rf": "R_front_hoof", "hoof_lf": "L_front_hoof", "hoof_rh": "R_hind_hoof",
                "hoof_lh": "L_hind_hoof", "girth_1": None}
# Kinect v2's colour camera: 1920x1080, about 5.2 cm beside the depth camera
KINECT_COLOR = {"size": (1920, 1080), "K": [[1060.0, 0.0, 959.5], [0.0, 1060.0, 539.5], [0.0, 0.0, 1.0]],
                "depth_to_color": [[1.0, 0.0, 0.0, -0.052], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]]}


def cattle_shape(template: Template, beta: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An individual's bone scales and size (:func:`individual_shape`) made a cow's."""
    beta = beta.copy()
    for i, name in enumerate(template.bone_names):
        factor = next((f for part, f in CATTLE["bones"] if part in name.lower()), 1.0)
        beta[i] *= factor
    return beta, scale * CATTLE["size"]


def color_views(points: np.ndarray, seen: np.ndarray, cams: dict, sigma_px: float,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """2D landmarks (C, 1, L, 2) on each depth camera's colour camera (:data:`KINECT_COLOR`)
    and likelihoods (C, 1, L): seen where the depth camera sees them (:func:`landmark_views`)."""
    K, T = np.asarray(KINECT_COLOR["K"]), np.asarray(KINECT_COLOR["depth_to_color"])
    W, H = KINECT_COLOR["size"]
    C, L = len(cams["names"]), len(points)
    xy, lik = np.zeros((C, 1, L, 2)), np.zeros((C, 1, L))
    for c, (R, t) in enumerate(zip(cams["R"], cams["t"])):
        pc = (points @ R.T + t) @ T[:3, :3].T + T[:3, 3]
        uv = np.stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]], 1)
        ok = seen[c] & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        xy[c, 0] = np.where(ok[:, None], uv + sigma_px * rng.standard_normal((L, 2)), rng.uniform([0, 0], [W, H], (L, 2)))
        lik[c, 0] = np.where(ok, rng.uniform(0.85, 1.0, L), rng.uniform(0.0, 0.1, L))
    return xy, lik


def write_text_poses(folder: Path, to_world: dict, reference: str = "top") -> None:
    """The views' poses as a Kinect rig's tools leave them: ``VIEW_to_top.txt`` (camera to the
    top camera's frame) for the side views, and ``top.txt`` (the top camera to the world)."""
    ref = np.asarray(to_world[reference])
    for name, T in to_world.items():
        M = ref if name == reference else np.linalg.inv(ref) @ np.asarray(T)
        target = folder / (f"{name}.txt" if name == reference else f"{name}_to_{reference}.txt")
        with atomic_path(target) as tmp:
            tmp.write_text("\n".join(" ".join(f"{v:.9f}" for v in row) for row in M) + "\n")


def depth_views(vertices: np.ndarray, faces: np.ndarray, cams: dict, floor_z: float, rng: np.random.Generator,
                k: float = 1.0):
    """Per camera: a noisy depth image (H, W) in metres along the optical axis (0: no
    return), with blob-shaped holes and outliers, and the noiseless one."""
    import open3d as o3d
    from scipy.ndimage import gaussian_filter

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    for m in scene_meshes(floor_z, rng, k):
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    noisy, clean = [], []
    for (origin, dirs), R in zip(camera_rays(cams), cams["R"]):
        t_hit = scene.cast_rays(o3d.core.Tensor(ray_array(origin, dirs)))["t_hit"].numpy()
        z = t_hit * (dirs @ R.T)[..., 2]
        ok = np.isfinite(z) & (z > 0.5) & (z < 4.5)  # Kinect v2 range
        z = np.where(ok, z, 0.0)
        clean.append(z.copy())
        z = z + (0.0015 + 0.0019 * (z - 0.4) ** 2) * rng.standard_normal(z.shape)
        holes = gaussian_filter(rng.standard_normal(z.shape), 6) > 0.12  # blob-shaped dropouts
        ok &= ~holes
        outlier = rng.random(z.shape) < 0.003
        z = np.where(outlier, rng.uniform(0.6, 4.0, z.shape), z)
        noisy.append(np.where(ok | outlier, z, 0.0))
    return noisy, clean


def landmark_views(points: np.ndarray, cams: dict, clean: list[np.ndarray], sigma_px: float,
                   rng: np.random.Generator, tolerance: float = 0.015) -> tuple[np.ndarray, np.ndarray]:
    """2D landmarks (C, 1, L, 2) as a detector reports them, and likelihoods (C, 1, L): a
    landmark is seen where the noiseless depth at its pixel is its own depth (not occluded)."""
    C, L = len(cams["names"]), len(points)
    xy, lik = np.zeros((C, 1, L, 2)), np.zeros((C, 1, L))
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    pixels = project(f64(points)[None], *(f64(cams[k]) for k in ("K", "dist", "R", "t"))).numpy()  # (C, L, 2)
    for c, (R, t, (W, H), uv) in enumerate(zip(cams["R"], cams["t"], cams["image_size"], pixels)):
        cam = points @ R.T + t
        px = np.round(uv).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H) & (cam[:, 2] > 0)
        zc = np.zeros(L)
        zc[inside] = clean[c][px[inside, 1], px[inside, 0]]
        seen = inside & (np.abs(zc - cam[:, 2]) < tolerance)
        xy[c, 0] = np.where(seen[:, None], uv + sigma_px * rng.standard_normal((L, 2)),
                            rng.uniform([0, 0], [W, H], (L, 2)))
        lik[c, 0] = np.where(seen, rng.uniform(0.85, 1.0, L), rng.uniform(0.0, 0.1, L))
    return xy, lik


def write_depth_pngs(folder: Path, images: list[np.ndarray], cams: dict, to_world: dict, kinect: bool = False) -> None:
    """16-bit PNG depth images (millimetres, 0 = no return) with their poses and intrinsics;
    ``kinect``: with each view's colour camera, and the poses as text matrices."""
    import cv2

    for name, z in zip(cams["names"], images):
        mm = np.clip(np.round(z * 1000), 0, 65535).astype(np.uint16)
        with atomic_path(folder / f"{name}.png") as tmp:
            ok, buf = cv2.imencode(".png", mm)
            tmp.write_bytes(buf.tobytes())
    intrinsics = {"units": "m", "depth_scale": 0.001,
                  "K": {n: K.tolist() for n, K in zip(cams["names"], cams["K"])}}
    if kinect:
        intrinsics["color"] = {n: {"K": KINECT_COLOR["K"], "size": list(KINECT_COLOR["size"]),
                                   "depth_to_color": KINECT_COLOR["depth_to_color"]} for n in cams["names"]}
        write_text_poses(folder, to_world)
    files = [("intrinsics.json", intrinsics)]
    if not kinect:
        files.append(("camera_to_world.json", {"units": "m", "camera_to_world": to_world}))
    for name, data in files:
        with atomic_path(folder / name) as tmp:
            tmp.write_text(json.dumps(data, indent=2) + "\n")


def synth_pig(project: Project, cfg, preset: Preset, seed: int, key: str, text: str) -> dict:
    from animrecon.synth.presets import DLC_SCORER, created_stamp

    model = model_dir(cfg.pig_model or "pig")
    if not all((model / f).exists() for f in FILES):
        raise AnimreconError(f"synth pig: synth.pig_model must be pig (the model shipped with animrecon) or name a "
                             f"PIG model folder (got {cfg.pig_model!r}, which lacks some of {', '.join(FILES)}); set it "
                             "in animrecon.yaml or pass --model DIR")
    root, stamp = project.root, created_stamp()
    rng_shape, rng_pose, rng_depth, rng_pop = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
    template = load_pig(model)
    write_template(root / "template.h5", template, config=text, stage_key=key, created=stamp, inputs={"model": model})
    common = dict(units="m", config=text, stage_key=key, created=stamp)
    specs = pig_measurements()
    landmarks = PIG_LANDMARKS
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731

    def pose(theta, beta, scale, rig=template):
        out = rig(PoseParams(theta=f64(theta), beta=f64(beta), scale=f64(scale)))
        return out.vertices.numpy(), out.joints.numpy(), out.keypoints.numpy()

    def measurements(beta, scale, rig=template):
        v, j, _ = pose(np.zeros((template.num_bones, 3)), beta, scale, rig)
        return measure_all(v, template.part_labels.numpy(), named_points(template.bone_names, j, landmarks, v), specs,
                           faces=template.faces.numpy())

    # the animal in the depth scene: its own shape (bone scales, or a draw from a shape
    # model), a walking pose, on the floor
    cattle = preset.species == "cattle"
    k = 2.0 if cattle else 1.0  # the pen, the rig and the passage: a cow's are twice a pig's
    shape_of = (lambda b, sz: cattle_shape(template, b, sz)) if cattle else (lambda b, sz: (b, sz))  # noqa: E731
    beta, scale = shape_of(*individual_shape(template, rng_shape, bone_sd=0.05, size_sd=0.08))
    rig, shaped = template, {}
    if cfg.ssm:
        from animrecon.io.ssm import read_ssm

        model = read_ssm(project.path(cfg.ssm), template)
        z = np.clip(rng_shape.standard_normal(model.num_components), -2.5, 2.5)
        Vr, Jr = model.shape(torch.as_tensor(z))
        weights = None if model.weights is None else sparse_from_dense(model.weights, torch.float64)
        rig = template.reshaped(Vr, Jr, weights)
        beta = np.ones_like(beta)
        shaped = {"rest_vertices": Vr.numpy(), "rest_joints": Jr.numpy()}
    theta = random_pose(template, rng_pose)
    V, J, KP = pose(theta, beta, scale, rig)
    lift = -V[:, 2].min()
    V, J, KP = V + [0, 0, lift], J + [0, 0, lift], KP + [0, 0, lift]
    write_artifact(root / "truth" / "pose.h5", "animrecon.pose", {
        "theta": theta[None], "beta": beta, "scale": scale, "rotation": np.zeros((1, 3)),
        "translation": np.array([[0.0, 0.0, lift]]), "vertices": V[None], "joints": J[None], "keypoints": KP[None],
        "bone_names": np.array(template.bone_names, dtype=object),
        "keypoint_names": np.array(template.keypoint_names, dtype=object), **shaped}, compress=True, **common)
    cams = depth_rig(target=np.array([0.1, 0.0, 0.2]) * k, distance=1.3 * k, height=2.2 * (1.6 if cattle else 1.0))
    write_artifact(root / "truth" / "depth_cameras.h5", "animrecon.cameras",
                   {**cams, "names": np.array(cams["names"], dtype=object)}, **common)
    images, clean = depth_views(V, template.faces.numpy(), cams, 0.0, rng_depth, k)
    clouds = [depth_to_points(z, K) for z, K in zip(images, cams["K"])]
    depth_dir = root / "raw" / "depth"
    to_world = {}
    for name, pts, R, t in zip(cams["names"], clouds, cams["R"], cams["t"]):
        if cattle:  # as the rig's recorder writes them
            import open3d as o3d

            with atomic_path(depth_dir / f"{name}.pcd") as tmp:
                o3d.io.write_point_cloud(str(tmp.with_suffix(".pcd")), o3d.geometry.PointCloud(
                    o3d.utility.Vector3dVector(pts)), write_ascii=False)
                tmp.with_suffix(".pcd").replace(tmp)
        else:
            write_point_cloud(depth_dir / f"{name}.ply", pts)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R.T, -R.T @ t
        to_world[name] = T.tolist()
    if cattle:
        write_text_poses(depth_dir, to_world)
    else:
        with atomic_path(depth_dir / "camera_to_world.json") as tmp:
            tmp.write_text(json.dumps({"units": "m", "camera_to_world": to_world}, indent=2) + "\n")
    write_depth_pngs(root / "raw" / "depth_png", images, cams, to_world, kinect=cattle)
    if cattle:  # a cattle DeepLabCut project's names, on the colour images
        girth = np.flatnonzero(template.part_labels.numpy() == template.part_names.index("MAIN_BODY"))
        wx = V[landmarks["withers"]].mean(0)[0]
        under = girth[np.abs(V[girth, 0] - wx) < 0.05 * k]
        where = {n: (V[landmarks[m]].mean(0) if m else V[under[np.argmin(V[under, 2])]]) for n, m in CATTLE_NAMES.items()}
        names = list(where)
        points = np.stack([where[n] for n in names])
        _, lik = landmark_views(points, cams, clean, cfg.keypoint_sigma_px, rng_depth, tolerance=0.015 * k)
        xy, lik = color_views(points, lik[:, 0] > 0.5, cams, 2.0 * cfg.keypoint_sigma_px, rng_depth)
        from animrecon.io.dlc import write_dlc_csv

        for c, name in enumerate(cams["names"]):
            write_dlc_csv(root / "raw" / "dlc_color" / f"{name}.csv", xy[c], lik[c], names, scorer=None)
    else:
        names = list(landmarks)
        xy, lik = landmark_views(np.stack([V[landmarks[n]].mean(0) for n in names]), cams, clean,
                                 cfg.keypoint_sigma_px, rng_depth)
        for c, name in enumerate(cams["names"]):
            write_dlc_h5(root / "raw" / "dlc_depth" / f"{name}{DLC_SCORER}.h5", xy[c], lik[c], names, DLC_SCORER)

    # population: N shapes in the rest pose, one individual in N poses
    N = max(preset.population, 2)
    faces = template.faces.numpy()
    pops = {}
    for kind in ("shape", "pose"):
        rows = []
        b0, s0 = individual_shape(template, rng_pop, bone_sd=0.05, size_sd=0.08)
        for i in range(N):
            b, s = shape_of(*individual_shape(template, rng_pop, bone_sd=0.05, size_sd=0.08)) if kind == "shape" \
                else shape_of(b0, s0)
            th = np.zeros((template.num_bones, 3)) if kind == "shape" else random_pose(template, rng_pop, sd=0.25)
            v = pose(th, b, s)[0]
            write_mesh(root / "raw" / "population" / f"{kind}s" / f"{kind}_{i:03d}.ply", v, faces)
            rows.append((f"{kind}_{i:03d}", v, th, b, s))
        names, vs, ths, bs, ss = zip(*rows)
        write_artifact(root / "truth" / f"population_{kind}.h5", "animrecon.meshes", {
            "vertices": np.stack(vs), "faces": faces, "names": np.array(names, dtype=object),
            "theta": np.stack(ths), "beta": np.stack(bs), "scale": np.stack(ss)}, compress=True, **common)
        pops[kind] = (names, bs, ss)
    subjects = [root.resolve().name] + list(pops["shape"][0])
    values = np.stack([measurements(beta, scale, rig)] + [measurements(b, s) for b, s in zip(*pops["shape"][1:])])
    write_artifact(root / "truth" / "measurements.h5", "animrecon.measurements", {
        "values": values, "names": np.array([s.name for s in specs], dtype=object),
        "subjects": np.array(subjects, dtype=object)}, **common)
    write_measurements_csv(root / "truth" / "measurements.csv", subjects[:1], [s.name for s in specs], values[:1])
    note(f"depth views: {', '.join(f'{n} {len(c)} points' for n, c in zip(cams['names'], clouds))}")
    # what a user sets once for their passage: the box between its walls, clutter outside it
    passage = [round(v * k, 3) for v in (-1.4, 1.4, -0.56, 0.56, -0.1, 1.2)]
    config = {"clean_cloud": {"crop": passage, "left": [0.0, 1.0, 0.0]}}  # the animal faces +x: its left is +y
    if cattle:  # and what a cattle project declares once: its keypoint names as the PIG's landmarks
        config["landmarks"] = {"map": CATTLE_NAMES}
    return {"config": config,
            "units": "m", "depth_cameras": cams["names"], "points": [len(c) for c in clouds],
            "population": N, "measurements": dict(zip([s.name for s in specs], values[0].tolist()))}

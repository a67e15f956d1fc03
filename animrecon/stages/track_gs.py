"""``animrecon track-gs``: joint angles from pixels, Gaussian splats rigged to the model (GHOST).

Reads the template, ``cameras.h5``, ``frames.h5`` and ``masks.h5`` (segment-import) and an
initial pose per frame (``--init``: a pose or fit artifact, e.g. ``fit.h5`` of the keypoint
fit): its pose at ``track_gs.ref_frame`` places the splats, and its other frames give the
coordinates that are not tracked. With ``--model`` an MJCF model (a file or a myo-sim name)
takes the template's place: ``--init`` is an OpenSim ``.mot`` of its joints and the splats
start on its visible geoms. Views are undistorted, compared at ``track_gs.render_px``
and masked onto a white background. See :mod:`animrecon.fitting.track`.

Writes ``track.h5`` (``animrecon.track``: coordinates per frame in radians and degrees,
losses, the reference splats and their rigging), ``track.mot`` (OpenSim motion, degrees),
``reports/track_reference.png`` (the reference splats against its views),
``reports/track_angles.png`` (trajectories of the tracked coordinates against the initial
pose's) and ``reports/track_overlay_XXXX.png``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from animrecon.config import settings_for
from animrecon.console import note, progress, wrote
from animrecon.core.sampling import evenly_spaced
from animrecon.errors import AnimreconError
from animrecon.fitting.track import TrackSettings, Views, fit_reference, track_frames
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.opensim import write_mot
from animrecon.io.template import read_template
from animrecon.models.gaussians import RiggedSplats, nearest_in_part, rig_weights, surface_splats
from animrecon.models.rig import TemplateRig
from animrecon.models.template import PoseParams
from animrecon.project import Project, writes
from animrecon.reports.track_gs import angles_png, overlay_png, reference_png
from animrecon.stages.fit import by_frame


def crop_resized(image: np.ndarray, box: tuple[int, int, int, int], size: tuple[int, int], fill: float,
                 labels: bool = False) -> np.ndarray:
    """The pixels of ``box`` (x0, y0, w, h; it may leave the image, padded with ``fill``)
    resized to ``size`` (W, H): area-averaged when shrinking, bilinear when growing; nearest
    for ``labels``."""
    import cv2

    x0, y0, w, h = box
    H, W = image.shape[:2]
    pad = max(0, -x0, -y0, x0 + w - W, y0 + h - H)
    if pad:
        image = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=[fill] * 3)
    window = image[y0 + pad:y0 + pad + h, x0 + pad:x0 + pad + w]
    how = cv2.INTER_NEAREST if labels else cv2.INTER_AREA if w >= size[0] else cv2.INTER_LINEAR
    return cv2.resize(window, size, interpolation=how)


def load_views(cam, masks_path: Path, frames_path: Path, size: tuple[int, int], frames: np.ndarray,
               crop: float = 0.0, parts_path: Path | None = None, num_parts: int = 0) -> tuple:
    """Undistorted views of ``frames`` at the render size (W, H): images (T, C, H, W, 3) masked
    onto white, masks (T, C, H, W), their intrinsics (T, C, 3, 3), and with ``parts_path``
    part labels (T, C, H, W) (else None). With ``crop`` > 0 each view is the box around its
    mask grown by that share (so the animal, not the room, fills the render, however far it
    walks), else the whole frame. Raises if a frame has no mask or image in some camera, or a
    label is not one of the ``num_parts`` parts."""
    import cv2

    from animrecon.core.cameras import crop_box, crop_intrinsics

    names = cam.names("names")
    out = {}
    sources = [("masks", masks_path, "masks", "animrecon.masks"), ("frames", frames_path, "frames", "animrecon.frames")]
    if parts_path is not None:
        sources.append(("parts", parts_path, "masks", "animrecon.masks"))
    for what, path, key, schema in sources:
        art = read_artifact(path, schema)
        have = art.names("camera_names")
        missing = [c for c in names if c not in have]
        if missing:
            raise AnimreconError(f"{path}: camera_names has no {', '.join(missing)}")
        index = art["frame_index"] if what == "frames" else art["frames"]
        col = by_frame(index, frames)
        if (col < 0).any():
            raise AnimreconError(f"{path}: dataset '{key}' has no frame {int(frames[np.argmax(col < 0)])} "
                                 f"(track-gs needs {what} for every tracked frame)")
        out[what] = art[key][[have.index(c) for c in names]][:, col]  # (C, T, H, W[, 3])
        if out[what].shape[2:4] != out["masks"].shape[2:4]:
            raise AnimreconError(f"{path}: dataset '{key}' is {out[what].shape[3]}x{out[what].shape[2]} px, "
                                 f"{masks_path.name} {out['masks'].shape[3]}x{out['masks'].shape[2]}")
        if what == "parts" and out[what].max(initial=0) >= num_parts:
            raise AnimreconError(f"{path}: dataset 'masks' has part label {int(out[what].max())}; the model has "
                                 f"{num_parts - 1} parts (segment-import's part_map names them)")
    C, T = out["masks"].shape[:2]
    ims = np.zeros((T, C, size[1], size[0], 3), np.float32)
    ms = np.zeros((T, C, size[1], size[0]), np.float32)
    Ks = np.zeros((T, C, 3, 3))
    labels = np.zeros((T, C, size[1], size[0]), np.int64) if parts_path is not None else None
    H, W = out["masks"].shape[2:4]
    for c in range(C):
        K, dist = cam["K"][c], cam["dist"][c]
        # cv2.undistort's own maps (fixed point, so the same pixels), made once per camera, not per image
        mx, my = cv2.initUndistortRectifyMap(K, dist, None, K, (W, H), cv2.CV_16SC2)
        for t in range(T):
            m = cv2.remap((out["masks"][c, t] > 0).astype(np.float32), mx, my, cv2.INTER_LINEAR)
            im = cv2.remap(out["frames"][c, t], mx, my, cv2.INTER_LINEAR).astype(np.float32) / 255.0
            box = crop_box(m > 0.5, size[0] / size[1], crop) if crop > 0 else None
            box = box or (0, 0, W, H)
            ms[t, c] = crop_resized(m, box, size, 0.0)
            ims[t, c] = crop_resized(im, box, size, 1.0)
            Ks[t, c] = crop_intrinsics(K, box, size)
            if labels is not None:
                lab = cv2.remap(out["parts"][c, t].astype(np.float32), mx, my, cv2.INTER_NEAREST)
                labels[t, c] = crop_resized(lab, box, size, 0.0, labels=True).round()
    ims = ims * ms[..., None] + (1 - ms[..., None])
    return torch.as_tensor(ims), torch.as_tensor(ms), torch.as_tensor(Ks), \
        None if labels is None else torch.as_tensor(labels)


def part_bones(vertex_parts: np.ndarray, vertex_weights: np.ndarray, parts: int) -> np.ndarray:
    """(P, B) bool: the bones that dominate some vertex of each part."""
    out = np.zeros((parts, vertex_weights.shape[1]), bool)
    out[vertex_parts, vertex_weights.argmax(1)] = True
    return out


def tracked_index(cfg_dofs: list[str], names: list[str], where: str) -> torch.Tensor:
    """The coordinates named in ``track_gs.dofs`` (names or shell patterns such as
    ``*_coxa_?``), in the model's order; every one when the list is empty."""
    if not cfg_dofs:
        return torch.arange(len(names))
    import fnmatch

    chosen = set()
    for entry in cfg_dofs:
        hits = [i for i, n in enumerate(names) if fnmatch.fnmatchcase(n, entry)]
        if not hits:
            raise AnimreconError(f"{where}: track_gs.dofs: '{entry}' is not a coordinate of the model "
                                 f"({', '.join(names[:8])} ...)")
        chosen.update(hits)
    return torch.tensor(sorted(chosen))


@dataclass
class Subject:
    """What track-gs tracks: a rig, its initial coordinates (T, D), its surface at the
    reference pose (world vertices, faces, colours, the part of each vertex (0: background)
    and the vertices' blend weights over the bones (N, B)), the number of parts, the unit of
    length, and the pose datasets to write for coordinates q."""

    rig: object
    q_init: torch.Tensor
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    vertex_parts: np.ndarray
    vertex_weights: np.ndarray
    parts: int
    units: str
    pose_data: Callable[[torch.Tensor], dict]
    fps: float | None = None  # the frame rate --init records, if it does
    frames: np.ndarray | None = None  # the frame numbers --init records, if it does (else 0 .. T-1)


def template_subject(template_path: Path, init_path: Path, frame_limit: int | None, ref: int, device) -> Subject:
    tmpl = read_template(template_path, dtype=torch.float64, device=device)
    pose = read_artifact(init_path, ("animrecon.pose", "animrecon.fit"))
    if pose.names("bone_names") != tmpl.bone_names:
        raise AnimreconError(f"{init_path}: bone_names differ from those of {template_path.name}")
    T = len(pose["theta"]) if frame_limit is None else min(frame_limit, len(pose["theta"]))
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64, device=device)  # noqa: E731
    beta = f64(pose["beta"]) if "beta" in pose else None
    scale = f64(pose["scale"]) if "scale" in pose else None
    rig = TemplateRig(tmpl, beta, scale)
    q_init = rig.coordinates(pose["theta"][:T], pose["rotation"][:T], pose["translation"][:T])  # (T, D)
    r = min(max(ref, 0), T - 1)
    V = tmpl(PoseParams(f64(pose["theta"][r]), beta, scale, f64(pose["rotation"][r]),
                        f64(pose["translation"][r]))).vertices.cpu().numpy()
    parts = tmpl.part_labels.cpu().numpy() if tmpl.part_labels is not None else np.ones(len(V), int)

    def pose_data(q):
        theta, rot, trans = (x.cpu().numpy() for x in rig.pose(q))
        return {"theta": theta, "rotation": rot, "translation": trans}

    colors = None if tmpl.vertex_colors is None else tmpl.vertex_colors.cpu().numpy()
    fps = pose.attrs.get("fps")
    return Subject(rig, q_init, V, tmpl.faces.cpu().numpy(), colors, parts,
                   tmpl.weights.to_dense().cpu().numpy(), len(tmpl.part_names) if tmpl.part_names else 2, tmpl.units,
                   pose_data, float(fps) if fps else None,
                   np.asarray(pose["frames"][:T], dtype=np.int64) if "frames" in pose else None)


def mjcf_subject(model: str, init_path: Path, frame_limit: int | None, ref: int, couple: dict, device) -> Subject:
    """An MJCF model (a file or a myo-sim name): coordinates from an OpenSim .mot of its joint
    names (joints it lacks: qpos0), splats on its visible geoms, one part per body."""
    from animrecon.io.mjcf import load_mjcf
    from animrecon.io.opensim import read_mot
    from animrecon.models.mjcf import HINGE
    from animrecon.models.rig import MJCFRig

    rig = MJCFRig(load_mjcf(model).select(None, couple or None))
    m = rig.model
    names, values, degrees = read_mot(init_path)
    T = len(values) if frame_limit is None else min(frame_limit, len(values))
    q0 = torch.as_tensor(m.qpos0[m.jnt_qposadr[m.tracked]], dtype=torch.float64)
    q_init = q0.expand(T, -1).clone()
    known = [n for n in rig.dof_names if n in names]
    if not known:
        raise AnimreconError(f"{init_path}: no column names a joint of {model} ({', '.join(rig.dof_names[:6])} ...)")
    for n in known:
        j = rig.dof_names.index(n)
        col = values[:T, names.index(n)]
        q_init[:, j] = torch.as_tensor(np.radians(col) if degrees and m.jnt_type[m.tracked[j]] == HINGE else col)
    q_init = q_init.to(device)
    r = min(max(ref, 0), T - 1)
    V, F, bone, colors = rig.surface(q_init[r])
    W = np.zeros((len(V), rig.num_bones))
    W[np.arange(len(V)), bone] = 1.0

    def pose_data(q):
        return {"qpos": m.expand(q).cpu().numpy()}

    return Subject(rig, q_init, V, F, colors, bone + 1, W, rig.num_bones + 1, "m", pose_data)


@writes
def run(project: Project, template: Path = Path("template.h5"), init: Path = Path("fit.h5"),
        cameras: Path = Path("cameras.h5"), masks: Path = Path("masks.h5"), frames: Path = Path("frames.h5"),
        out: Path = Path("track.h5"), frame_limit: int | None = None, parts: Path | None = None,
        model: str | None = None) -> Path | None:
    """Reads the ``template`` (or an MJCF ``model``), the initial pose ``init``, the
    ``cameras``, ``masks``, RGB ``frames`` and optionally part masks ``parts``; writes
    ``out`` (``animrecon.track``), an OpenSim ``.mot`` beside it and ``reports/track_*.png``.
    ``frame_limit`` tracks the first N frames. None when up to date."""
    cfg = project.config("track_gs")
    paths = {"init": project.path(init), "cameras": project.path(cameras),
             "masks": project.path(masks), "frames": project.path(frames)}
    if model is None:
        paths["template"] = project.path(template)
    elif model.lower().endswith(".xml"):
        paths["model"] = project.path(model)
    if parts is not None:
        paths["parts"] = project.path(parts)
    project.require(paths, {"init": "a pose per frame: `animrecon fit` (fit.h5), a pose artifact, or for --model an "
                                    "OpenSim .mot",
                            "masks": "make it with `animrecon segment-import`",
                            "frames": "make it with `animrecon segment-import`",
                            "cameras": "make it with `animrecon calibrate`",
                            "model": "an MJCF file, or a model named in myo-sim (myoarm ...)",
                            "parts": "part-label masks: `animrecon segment-import` with segment_import.part_map"})
    out = project.path(out)
    text = project.config_text(cfg) + f"# frames: {frame_limit}\n" + (f"# model: {model}\n" if model else "")
    key = project.start_stage("track-gs", text, paths, [out])
    if key is None:
        return None
    where = str(project.config_file)
    device = project.device()
    r0 = cfg.ref_frame
    if model is None:
        subject = template_subject(paths["template"], paths["init"], frame_limit, r0, device)
    else:
        subject = mjcf_subject(str(paths.get("model", model)), paths["init"], frame_limit, r0, cfg.couple, device)
    rig, q_init, P = subject.rig, subject.q_init, subject.parts
    T = len(q_init)
    if not 0 <= r0 < T:
        raise AnimreconError(f"{where}: track_gs.ref_frame {r0} is not one of the {T} frames")
    tracked = tracked_index(cfg.dofs, rig.dof_names, where).to(device)
    limits = torch.as_tensor(rig.limits(), device=device)
    cam = project.cameras(paths["cameras"])  # cameras.h5, or a calibration.toml / OpenCV file as it is
    W, H = (int(v) for v in cam["image_size"][0])
    size = (cfg.render_px, max(1, round(cfg.render_px * H / W))) if W >= H else \
        (max(1, round(cfg.render_px * W / H)), cfg.render_px)
    numbers = subject.frames if subject.frames is not None else np.arange(T)
    images, mks, Ks, labels = load_views(cam, paths["masks"], paths["frames"], size, numbers, cfg.crop,
                                         paths.get("parts"), P)
    white = torch.ones(3, device=device)
    dev = lambda x: torch.as_tensor(x).float().to(device)  # noqa: E731
    R, t_ = dev(cam["R"]), dev(cam["t"])
    views = [Views(dev(Ks[t]), R, t_, size, dev(images[t]), dev(mks[t]), white) for t in range(T)]
    if labels is not None:
        views[r0].parts = labels[r0].to(device)
    settings = settings_for(TrackSettings, cfg)
    V = subject.vertices
    body = float(np.linalg.norm(V.max(0) - V.min(0)))
    rng = np.random.default_rng(project.config("project").seed)
    init_splats, face = surface_splats(V, subject.faces, subject.colors, cfg.gaussians, rng)
    init_splats = init_splats.to(device=device, dtype=torch.float32)
    vertex_parts = subject.vertex_parts
    # each splat starts in the part of the face it was sampled on (where parts overlap, as
    # two capsules at a joint do, the nearest vertex may be the other part's)
    init_labels = torch.as_tensor(vertex_parts[subject.faces[face, 0]], device=device)
    q = q_init.clone()
    losses, iters, seconds = np.zeros(T), np.zeros(T, int), np.zeros(T)
    with progress() as bar:
        task = bar.add_task(f"reference fit: {cfg.gaussians} splats, frame {r0}", total=cfg.ref_iters)
        t0 = time.perf_counter()
        fitted = fit_reference(init_splats, views[r0], body, settings, init_labels, P, project.config("project").seed,
                               on_iter=lambda: bar.advance(task))
        ref_history, moved = fitted.history, fitted.relocated
        seconds[r0], losses[r0], iters[r0] = time.perf_counter() - t0, ref_history[-1], len(ref_history)
        # splats labelled background belong to no bone: dropped
        keep = fitted.labels > 0
        ref = fitted.splats.select(keep)
        part_of = fitted.labels[keep].cpu().numpy()
        ref64 = ref.to(dtype=torch.float64)
        means = ref64.means.cpu().numpy()
        if cfg.rigging == "template":  # the skinning weights of the nearest vertex of the splat's part
            W = subject.vertex_weights[nearest_in_part(means, part_of, V, vertex_parts)]
        else:
            heads, tails = rig.segments(q_init[r0], 0.02 * body)
            W = rig_weights(means, heads, tails, cfg.tau * body,
                            part_bones(vertex_parts, subject.vertex_weights, P)[part_of])
        rigged = RiggedSplats.from_dense(ref64, W, rig.frames(q_init[r0]), rig.rest_frames(), cfg.bones_per_splat)
        task = bar.add_task("tracking", total=T - 1)
        B = max(1, cfg.batch_frames)
        forward, backward = list(range(r0 + 1, T)), list(range(r0 - 1, -1, -1))  # away from the reference
        near = lambda a, b: abs(int(numbers[a]) - int(numbers[b])) <= cfg.max_gap_frames  # noqa: E731
        windows = []  # batches of frames, never across a gap in the recorded frame numbers
        for order in (forward, backward):
            for t in order:
                step = 1 if t > r0 else -1
                if windows and len(windows[-1]) < B and windows[-1][-1] == t - step and near(t, t - step):
                    windows[-1].append(t)
                else:
                    windows.append([t])
        restarts = 0
        for window in windows:
            step = 1 if window[0] > r0 else -1
            prev, before = window[0] - step, window[0] - 2 * step
            if near(window[0], prev):  # from the frame before, at constant velocity
                joined = cfg.extrapolate and (before - r0) * step >= 0 and near(prev, before)
                velocity = q[prev] - q[before] if joined else torch.zeros_like(q[prev])
                start = torch.stack([q[prev] + (k + 1) * velocity for k in range(len(window))])
                anchor = q[prev]
            else:  # after a gap: from --init's pose, tied to nothing before
                start, anchor = q_init[window].clone(), None
                restarts += 1
            t0 = time.perf_counter()
            q_w, hist = track_frames(rigged, rig, start, q_init[window].clone(), tracked, limits,
                                     [views[t] for t in window], body, settings, anchor=anchor)
            q[window] = q_w
            for t in window:
                seconds[t], losses[t], iters[t] = (time.perf_counter() - t0) / len(window), \
                    hist[-1] if hist else np.nan, len(hist)
            bar.advance(task, len(window))
        if restarts:
            note(f"{restarts} gaps in the frame numbers (over track_gs.max_gap_frames = {cfg.max_gap_frames}): "
                 "tracking started afresh from --init's pose after each")
    angular = rig.angular()
    qn = q.cpu().numpy()
    q_deg = np.where(angular, np.degrees(qn), qn)
    mask = np.zeros(len(rig.dof_names), bool)
    mask[tracked.cpu().numpy()] = True
    ref64 = ref64.to(device="cpu")
    common = dict(units=subject.units, config=text, inputs=paths, stage_key=key)
    write_artifact(out, "animrecon.track", {
        "q": qn, "q_deg": q_deg, "dof_names": np.array(rig.dof_names, dtype=object), "tracked": mask,
        "angular": angular, "frames": numbers, "loss": losses, "iterations": iters, "seconds": seconds,
        "reference_history": np.array(ref_history), **subject.pose_data(q),
        "bone_names": np.array(rig.bone_names, dtype=object),
        "splats/means": ref64.means.numpy(), "splats/quats": ref64.quats.numpy(), "splats/scales": ref64.scales.numpy(),
        "splats/opacities": ref64.opacities.numpy(), "splats/colors": ref64.colors.numpy(),
        "splats/bones": rigged.bones.cpu().numpy(), "splats/weights": rigged.weights.cpu().numpy(),
        "splats/parts": part_of,
    }, compress=True, attrs={"relocated": moved, "dropped": int((~keep).sum()), "reference_frame": r0, "rigging": cfg.rigging}, **common)
    mot = out.with_suffix(".mot")
    write_mot(mot, q_deg[:, mask], [n for n, m in zip(rig.dof_names, mask) if m], subject.fps or cfg.fps)
    reports = project.path("reports")
    reference_png(reports / "track_reference.png", ref, views[r0])
    angles_png(reports / "track_angles.png", q_deg, np.where(angular, np.degrees(q_init.cpu().numpy()), q_init.cpu().numpy()),
               rig.dof_names, mask, angular, r0, subject.units)
    shown = evenly_spaced(T, max(1, cfg.overlay_frames)).tolist()
    for t in shown:
        with torch.no_grad():
            s = rigged.posed(rig.frames(q[t]))
        overlay_png(reports / f"track_overlay_{t:04d}.png", s, views[t], t)
    track_s = seconds[[t for t in range(T) if t != r0]]
    wrote(f"{out}, {mot.name}: {T} frames, {int(mask.sum())} tracked coordinates; reference fit "
         f"{seconds[r0]:.1f} s ({moved} splats relocated), tracking "
         f"{np.median(track_s) if len(track_s) else 0:.2f} s per frame; reports/track_*.png")
    return out



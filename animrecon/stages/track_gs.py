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
from pathlib import Path

import numpy as np
import torch

from animrecon.config import settings_for
from animrecon.console import note, progress, wrote
from animrecon.core.sampling import evenly_spaced, part_rows
from animrecon.errors import AnimreconError
from animrecon.fitting.track import (
    Subject,
    TrackSettings,
    Views,
    fit_reference,
    frame_views,
    initial_splats,
    rig_reference,
    splat_datasets,
    track_sequence,
    tracked_index,
)
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.opensim import write_mot
from animrecon.io.parts import part_attrs, range_line
from animrecon.io.template import read_template
from animrecon.models.rig import TemplateRig
from animrecon.models.template import PoseParams
from animrecon.project import Project, writes
from animrecon.reports.track_gs import angles_png, overlay_png, reference_png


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


def report(reports: Path, ref, rigged, rig, views: list[Views], q: torch.Tensor, q_init: torch.Tensor,
           mask: np.ndarray, r0: int, units: str, overlay_frames: int) -> None:
    """The reference splats against their views, the angle trajectories and the overlays."""
    angular = rig.angular()
    deg = lambda x: np.where(angular, np.degrees(x.cpu().numpy()), x.cpu().numpy())  # noqa: E731
    reference_png(reports / "track_reference.png", ref, views[r0])
    angles_png(reports / "track_angles.png", deg(q), deg(q_init), rig.dof_names, mask, angular, r0, units)
    for t in evenly_spaced(len(q), max(1, overlay_frames)).tolist():
        with torch.no_grad():
            s = rigged.posed(rig.frames(q[t]))
        overlay_png(reports / f"track_overlay_{t:04d}.png", s, views[t], t)


def input_paths(project: Project, template: Path, init: Path, cameras: Path, masks: Path, frames: Path,
                parts: Path | None, model: str | None) -> dict[str, Path]:
    """The stage's input files (the template's, or an MJCF file's when ``model`` is one), each
    checked to exist, with where to get it said when not."""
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
    return paths


def reference_and_track(subject: Subject, views: list[Views], q_init, r0: int, numbers, tracked, limits, cfg, seed: int,
                        device) -> tuple:
    """The splats fitted to the reference frame ``r0`` and rigged, then every other frame
    tracked: (the fit, the rigged splats, which splats were kept, their parts, the Tracked
    result, the reference fit's seconds)."""
    settings = settings_for(TrackSettings, cfg)
    init_splats, init_labels, body = initial_splats(subject, cfg.gaussians, seed, device)
    with progress() as bar:
        task = bar.add_task(f"reference fit: {cfg.gaussians} splats, frame {r0}", total=cfg.ref_iters)
        t0 = time.perf_counter()
        fitted = fit_reference(init_splats, views[r0], body, settings, init_labels, subject.parts, seed,
                               on_iter=lambda: bar.advance(task))
        ref_seconds = time.perf_counter() - t0
        rigged, keep, part_of = rig_reference(fitted, subject.rig, q_init[r0], subject.vertices, subject.vertex_parts,
                                              subject.vertex_weights, subject.parts, body, cfg.rigging, cfg.tau * body,
                                              cfg.bones_per_splat)
        task = bar.add_task("tracking", total=len(q_init) - 1)
        result = track_sequence(rigged, subject.rig, q_init, tracked, limits, views, body, settings, r0, numbers,
                                on_window=lambda n: bar.advance(task, n))
    return fitted, rigged, keep, part_of, result, ref_seconds


@writes
def run(project: Project, template: Path = Path("template.h5"), init: Path = Path("fit.h5"),
        cameras: Path = Path("cameras.h5"), masks: Path = Path("masks.h5"), frames: Path = Path("frames.h5"),
        out: Path = Path("track.h5"), frame_limit: int | None = None, parts: Path | None = None,
        model: str | None = None, frame_range: tuple[int, int] | None = None) -> Path | None:
    """Reads the ``template`` (or an MJCF ``model``), the initial pose ``init``, the
    ``cameras``, ``masks``, RGB ``frames`` and optionally part masks ``parts``; writes
    ``out`` (``animrecon.track``), an OpenSim ``.mot`` beside it and ``reports/track_*.png``.
    ``frame_limit`` tracks the first N frames; ``frame_range`` (START, STOP) the frame numbers
    START <= f < STOP only (the splats still fitted at ``track_gs.ref_frame``), a part for
    ``animrecon merge``. None when up to date."""
    cfg = project.config("track_gs")
    paths = input_paths(project, template, init, cameras, masks, frames, parts, model)
    out = project.path(out)
    text = project.config_text(cfg) + f"# frames: {frame_limit}\n" + (f"# model: {model}\n" if model else "") + \
        range_line(frame_range)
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
    numbers = subject.frames if subject.frames is not None else np.arange(T)
    try:  # a part: its frames, and the reference frame wherever it is (each part tracks from its edge afresh)
        rows, (r0,), (p, q_) = part_rows(numbers, [r0], frame_range)
    except ValueError as exc:
        raise AnimreconError(f"{paths['init']}: --frame-range: {exc}") from None
    q_init, numbers, T = q_init[torch.as_tensor(rows)], numbers[rows], len(rows)
    views = frame_views(project.cameras(paths["cameras"]), paths, numbers, r0, P, cfg, device)
    fitted, rigged, keep, part_of, result, ref_seconds = reference_and_track(
        subject, views, q_init, r0, numbers, tracked, limits, cfg, project.config("project").seed, device)
    ref_history, moved = fitted.history, fitted.relocated
    ref = fitted.splats.select(keep)
    ref64 = ref.to(dtype=torch.float64)
    restarts = result.restarts
    seconds, losses, iters = result.seconds, result.losses, result.iterations
    seconds[r0], losses[r0], iters[r0] = ref_seconds, ref_history[-1], len(ref_history)
    own = slice(p, q_)  # the part's own frames (all of them for a whole run)
    q, q_init, numbers, seconds, losses, iters = (x[own] for x in (result.q, q_init, numbers, seconds, losses, iters))
    if restarts:
        note(f"{restarts} gaps in the frame numbers (over track_gs.max_gap_frames = {cfg.max_gap_frames}): "
             "tracking started afresh from --init's pose after each")
    angular = rig.angular()
    qn = q.cpu().numpy()
    q_deg = np.where(angular, np.degrees(qn), qn)
    mask = np.zeros(len(rig.dof_names), bool)
    mask[tracked.cpu().numpy()] = True
    common = dict(units=subject.units, config=text, inputs=paths, stage_key=key)
    write_artifact(out, "animrecon.track", {
        "q": qn, "q_deg": q_deg, "dof_names": np.array(rig.dof_names, dtype=object), "tracked": mask,
        "angular": angular, "frames": numbers, "loss": losses, "iterations": iters, "seconds": seconds,
        "reference_history": np.array(ref_history), **subject.pose_data(q),
        "bone_names": np.array(rig.bone_names, dtype=object), **splat_datasets(ref64, rigged, part_of),
    }, compress=True, attrs={"relocated": moved, "dropped": int((~keep).sum()), "reference_frame": int(rows[r0]), "rigging": cfg.rigging}
        | part_attrs("track-gs", frame_range) | ({"fps": float(subject.fps)} if subject.fps else {}), **common)
    mot = out.with_suffix(".mot")
    write_mot(mot, q_deg[:, mask], [n for n, m in zip(rig.dof_names, mask) if m], subject.fps or cfg.fps)
    if frame_range is None:  # a part draws no pictures: its neighbours would draw over them
        report(project.path("reports"), ref, rigged, rig, views, q, q_init, mask, r0, subject.units, cfg.overlay_frames)
    track_s = np.delete(seconds, r0 - p) if p <= r0 < q_ else seconds
    wrote(f"{out}, {mot.name}: {len(numbers)} frames, {int(mask.sum())} tracked coordinates; reference fit "
         f"{ref_seconds:.1f} s ({moved} splats relocated), tracking {np.median(track_s) if len(track_s) else 0:.2f} s "
         "per frame" + ("; reports/track_*.png" if frame_range is None else ""))
    return out



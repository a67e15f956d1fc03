"""``animrecon fit``: the template fitted to every frame of a multi-view recording.

Reads ``template.h5``, the 3D keypoints (``points3d.h5`` from triangulate-bpst, or any
keypoints3d artifact), ``cameras.h5``, ``masks.h5`` and ``frames.h5`` (from segment-import),
and fits BioMTBee's energy (:mod:`animrecon.fitting.multiview`) in two stages. Silhouettes and colours
are compared at ``fit.render_px`` (the longest side): masks and frames are area-averaged down
and the cameras' intrinsics scaled with them.

Writes ``fit.h5`` (all parameters, per-frame losses and terms, loss histories), the rendered
silhouettes of the fit at full resolution (``fit_masks.h5``, for ``evaluate``), one PLY per
frame under ``meshes/fit/``, overlay PNGs (``reports/fit_overlay_XXXX.png``: mesh outline over
each view) and the loss curves (``reports/fit_losses.png``).

A killed run resumes: Stage I's result and every finished frame are kept in
``.fit.h5.resume.h5`` beside the output (plain HDF5 arrays) (for the same inputs and config), and the next run
continues from the first unfinished frame. The file is removed once ``fit.h5`` is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.config import settings_for, switched_off
from animrecon.console import note, out as stdout, progress, wrote
from animrecon.core.sampling import evenly_spaced, part_rows
from animrecon.errors import AnimreconError
from animrecon.fitting.multiview import TERMS, FitData, FitSettings, MultiViewFit, Shape, pose_datasets
from animrecon.fitting.resume import load_resume, save_resume
from animrecon.io.artifact import on_commit, read_artifact, write_artifact
from animrecon.io.cameras import cameras_of
from animrecon.io.parts import part_attrs, range_line
from animrecon.io.template import read_template
from animrecon.io.views import fit_views
from animrecon.models.template import Poses
from animrecon.project import Project, writes
from animrecon.render.mesh import hard_silhouettes
from animrecon.reports.fit import losses_png, report

ABLATIONS = ("sym", "kine", "mask", "rgb", "temp", "rest")


def target_keypoints(art, template, filled_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets (T, K, 3) in the template's keypoint order and their weights (T, K)."""
    names = art.names("keypoint_names")
    unknown = [n for n in names if n not in template.keypoint_names]
    if unknown:
        raise AnimreconError(f"{art.path}: keypoint_names {', '.join(unknown[:3])}"
                             f"{' ...' if len(unknown) > 3 else ''} are not keypoints of the template "
                             f"({', '.join(template.keypoint_names[:3])}, ...)")
    kp = art["keypoints"].astype(np.float64)
    if np.isinf(kp).any():
        raise AnimreconError(f"{art.path}: dataset 'keypoints' holds infinite values")
    T, K = kp.shape[0], len(template.keypoint_names)
    target = np.full((T, K, 3), np.nan)
    weight = np.zeros((T, K))
    cols = [template.keypoint_names.index(n) for n in names]
    target[:, cols] = kp
    w = np.isfinite(kp).all(-1).astype(np.float64)
    if "flags" in art:
        w = np.where(art["flags"] & 1, filled_weight * w, w)
    if "confidence" in art:
        w = w * np.nan_to_num(art["confidence"])
    weight[:, cols] = w
    few = np.flatnonzero((weight > 0).sum(1) < 3)
    if len(few):
        raise AnimreconError(f"{art.path}: dataset 'keypoints': frame {few[0]} has {int((weight[few[0]] > 0).sum())} "
                             "finite keypoints (NaN elsewhere); the fit needs at least 3 per frame")
    return torch.as_tensor(target), torch.as_tensor(weight)


def settings_from(cfg, off: set[str]) -> FitSettings:
    """The config's settings, the ``--no-*`` ablations' terms weighted 0."""
    s = settings_for(FitSettings, cfg, TERMS)
    s.weights.update({k: 0.0 for k in off})
    return s


def prepare(project: Project, cfg, paths: dict, off: set[str], frames: Path, frame_limit: int | None,
            frame_range: tuple[int, int] | None = None) -> tuple:
    """The fitter with its data (the template, the keypoints' targets, the cameras at the
    render size, the masks and RGB unless switched ``off``), the cameras, and the plan: the
    frame numbers fitted, Stage I's rows of the data and the recording, the rows Stage II
    fits (``frame_range``: those frame numbers only; Stage I still on frames spread over the
    whole recording, so that every chunk of one recording fits one shape), the initial scale,
    and the observed views of the overlay frames (frame -> (masks, RGB)) and which those are."""
    use_views = not {"mask", "rgb"} <= off
    device = project.device()
    tmpl = read_template(paths["template"], dtype=torch.float64, device=device)
    kp_art = read_artifact(paths["keypoints"], ("animrecon.points3d", "animrecon.keypoints3d", "animrecon.pose",
                                                "animrecon.fit"))
    target, weight = target_keypoints(kp_art, tmpl, cfg.filled_weight)
    if frame_limit is not None:
        target, weight = target[:frame_limit], weight[:frame_limit]
    T = target.shape[0]
    numbers = np.asarray(kp_art["frames"], dtype=np.int64)[:T] if "frames" in kp_art else np.arange(T)
    s1_rows = evenly_spaced(T, max(1, cfg.stage1_frames))
    try:
        rows, s1, (p, q) = part_rows(numbers, s1_rows, frame_range)
    except ValueError as exc:
        raise AnimreconError(f"{paths['keypoints']}: --frame-range: {exc}") from None
    cam = project.cameras(paths["cameras"])  # cameras.h5, or a calibration.toml / OpenCV file as it is
    try:
        rc = cameras_of(cam).resized(cfg.render_px)  # the whole images, at the render size
    except ValueError as exc:
        raise AnimreconError(f"{paths['cameras']}: image_size: {exc}; fit needs one size") from None
    shown = evenly_spaced(q - p, max(1, cfg.overlay_frames)).tolist()
    if use_views:
        rgb = frames if "rgb" not in off else None
        if rgb is not None and not rgb.exists():
            note(f"[yellow]note:[/] {rgb} not found: fitting without the colour term")
            rgb = None
        mk, vw, images, background, overlay = fit_views(cam, paths["masks"], rgb, numbers[rows], rc.size,
                                                        [p + t for t in shown])
        overlay = {t - p: v for t, v in overlay.items()}
    else:
        mk = vw = images = None
        background, overlay = (1.0, 1.0, 1.0), {}
    dev = lambda x, dtype=torch.float32: None if x is None else x.to(device=device, dtype=dtype)  # noqa: E731
    data = FitData(dev(target[rows], torch.float64), dev(weight[rows], torch.float64), rc.to(device, torch.float32),
                   masks=dev(mk), images=dev(images), view_weight=dev(vw), background=background)
    fitter = MultiViewFit(tmpl, data, settings_from(cfg, off))
    scale = fitter.initial_scale(dev(target, torch.float64), dev(weight, torch.float64))  # over every frame
    plan = {"numbers": numbers[rows], "stage1": s1.tolist(), "stage1_rows": s1_rows.tolist(), "block": (p, q),
            "scale": scale}
    return fitter, cam, plan, overlay, shown


def frame_terms(rs: list[dict]) -> np.ndarray:
    """Each frame's final energy terms (T, len(TERMS)), NaN where a term was off."""
    return np.array([[r["terms"].get(k, np.nan) for k in TERMS] for r in rs])


def fit_datasets(fitter: MultiViewFit, shape: Shape, poses: Poses, posed, state: dict, s1_frames: list[int],
                 numbers: np.ndarray) -> dict:
    """The ``animrecon.fit`` datasets: the fitted shape and poses, their meshes, and each
    frame's loss, terms and Stage II history (``state``: Stage I's history, the frames' results)."""
    rs, tmpl = state["frames"], fitter.template
    T, J = len(rs), max(len(r["history"]) for r in rs)
    hist2 = np.full((T, max(J, 1)), np.nan)
    for t, r in enumerate(rs):
        hist2[t, :len(r["history"])] = r["history"]
    return {
        **pose_datasets(tmpl, shape, poses, fitter.free, posed), "loss": np.array([r["loss"] for r in rs]),
        "terms": frame_terms(rs),
        "term_names": np.array(TERMS, dtype=object), "weights": np.array([fitter.s.weights[k] for k in TERMS]),
        "stage1_frames": np.array(s1_frames), "stage1_history": np.array(state["stage1_history"] or [np.nan]),
        "stage2_history": hist2, "stage2_seconds": np.array([r["seconds"] for r in rs]), "frames": numbers,
    }


def input_paths(project: Project, template: Path, keypoints: Path, cameras: Path, masks: Path, frames: Path,
                off: set[str]) -> dict[str, Path]:
    """The fit's input files (no masks when both image terms are ``off``; RGB frames when
    present and the colour term is on), each checked to exist, with where to get it said."""
    paths = {"template": project.path(template), "keypoints": project.path(keypoints),
             "cameras": project.path(cameras)}
    if not {"mask", "rgb"} <= off:
        paths["masks"] = project.path(masks)
    if "rgb" not in off and project.path(frames).exists():
        paths["frames"] = project.path(frames)
    project.require(paths, {"masks": "make it with `animrecon segment-import`, or fit with --no-mask --no-rgb",
                            "keypoints": "make it with `animrecon triangulate-bpst`",
                            "cameras": "make it with `animrecon calibrate`"})
    return paths


@writes
def run(project: Project, template: Path = Path("template.h5"), keypoints: Path = Path("points3d.h5"),
        cameras: Path = Path("cameras.h5"), masks: Path = Path("masks.h5"), frames: Path = Path("frames.h5"),
        out: Path = Path("fit.h5"), off: tuple[str, ...] = (), frame_limit: int | None = None,
        frame_range: tuple[int, int] | None = None) -> Path | None:
    """Reads the ``template``, the 3D ``keypoints``, the ``cameras`` and (unless switched off by
    ``off`` / ``fit.ablate``) the ``masks`` and RGB ``frames``; writes ``out``
    (``animrecon.fit``), ``fit_masks.h5``, a PLY per frame, the overlay PNGs and the loss
    curves; resumes a killed run. ``frame_limit`` fits the first N frames; ``frame_range``
    (START, STOP) the frame numbers START <= f < STOP only, a part for ``animrecon merge``.
    None when up to date."""
    cfg = project.config("fit")
    off = switched_off(cfg, "fit", off, ABLATIONS, project.config_file)  # --no-* flags and fit.ablate
    paths = input_paths(project, template, keypoints, cameras, masks, frames, off)
    out = project.path(out)
    masks_out = out.with_name(f"{out.stem}_masks.h5")
    text = project.config_text(cfg) + f"# switched off: {sorted(off)}\n# frames: {frame_limit}\n" + range_line(frame_range)
    key = project.start_stage("fit", text, paths, [out, masks_out])
    if key is None:
        return None

    fitter, cam, plan, overlay, shown = prepare(project, cfg, paths, off, project.path(frames), frame_limit, frame_range)
    tmpl, device = fitter.template, fitter.data.keypoints.device
    (p, q), numbers = plan["block"], plan["numbers"][slice(*plan["block"])]
    full = tuple(int(v) for v in cam["image_size"][0])

    resume_path = out.with_name(f".{out.name}.resume.h5")
    state = load_resume(resume_path, key, device, tmpl.vertices.dtype) or {"key": key, "frames": []}
    if state["frames"]:
        note(f"resuming {out.name} from frame {len(state['frames'])} of {q - p} ({resume_path.name})")
    with progress() as bar:
        if "shape" not in state:
            scale, init = fitter.initial_poses(plan["scale"])
            shape = fitter.initial_shape(scale)
            sub = init.select(plan["stage1"])
            iters = cfg.stage1_kp_iters + cfg.stage1_iters
            task = bar.add_task(f"Stage I: shape on {len(plan['stage1'])} frames", total=iters)
            shape, s1 = fitter.stage1(plan["stage1"], shape, sub, on_iter=lambda: bar.advance(task))
            bar.update(task, completed=iters)
            state.update(shape=shape, stage1_history=s1.history, stage1_switch=s1.switch, init=init)
            save_resume(resume_path, state, tmpl.units)
        shape, init = state["shape"], state["init"]
        task = bar.add_task("Stage II: pose per frame", total=q - p, completed=len(state["frames"]))

        def saved(n: int) -> None:  # each batch kept, so a killed fit resumes after it
            save_resume(resume_path, state, tmpl.units)
            bar.advance(task, n)

        fitter.stage2_sequence(shape, init, plan["numbers"], state["frames"], saved, block=(p, q))

    rs = state["frames"]
    poses = Poses.cat([r["poses"] for r in rs])
    with torch.no_grad():
        posed = fitter.posed(shape, poses)
    vertices = posed.vertices.cpu()
    rendered = hard_silhouettes(vertices, fitter.template.faces.cpu(), cameras_of(cam))
    common = dict(units=tmpl.units, config=text, inputs=dict(paths), stage_key=key, attrs=part_attrs("fit", frame_range))
    write_artifact(masks_out, "animrecon.masks", {"masks": rendered, "camera_names": np.array(cam.names("names"), dtype=object),
                   "frames": numbers}, chunks={"masks": (1, 1, full[1], full[0])}, **{**common, "units": "px"})
    common["attrs"] = common["attrs"] | {"stage1_switch": int(state["stage1_switch"])}
    write_artifact(out, "animrecon.fit", fit_datasets(fitter, shape, poses, posed, state, plan["stage1_rows"], numbers),
                   compress=True, **common)
    on_commit(lambda: resume_path.unlink(missing_ok=True))  # once fit.h5 is in place
    written = report(project, fitter, cam, vertices, shape, overlay, shown, cfg, rendered, out, numbers)
    losses_png(project.path("reports") / f"{out.stem}_losses.png", state["stage1_history"], state["stage1_switch"], rs,
               frame_terms(rs), fitter.s.weights)
    wrote(f"{out}, {masks_out.name}: {len(numbers)} frames; "
         + (f"meshes in meshes/{out.stem}/, " if cfg.write_meshes else "") + f"reports/{out.stem}_losses.png")
    for p in written:
        stdout.print(f"overlay: {p}")
    return out

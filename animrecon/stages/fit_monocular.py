"""``animrecon fit --monocular``: the template fitted to one camera's dense cues (4D-Animal).

Reads ``template.h5``, ``cameras.h5`` (the camera ``--camera``, else the only one; static, or
moving: a pose per frame, the frames without one left out; without the file one camera is
assumed: :func:`animrecon.io.cameras.assumed_camera`, focal length ``fit_monocular.focal_px``),
that camera's ``masks.h5`` and, when present, ``frames.h5`` (colour), ``correspondences.h5``
(import-correspondences: L_pix and the start by PnP), ``tracks.h5`` (import-tracks: L_time) and
``parts.h5`` (part masks by segment-import with ``segment_import.part_map``: L_part, the
regions of ``fit_monocular.regions``), with ``--features`` per-frame image features for the
feature network (``fit_monocular.per_frame``: network; :mod:`animrecon.io.features`), and
fits :mod:`animrecon.fitting.monocular` at ``fit_monocular.render_px``.

Writes ``fit.h5`` (``animrecon.fit``, ``mode: monocular``, the camera, the frames PnP posed,
``doubtful_frames`` (warned of) and with ``fit_monocular.held_out`` ``held_out_frames``),
``fit_masks.h5`` (the fit's silhouettes in every camera of ``cameras.h5``: ``evaluate``
scores them against ``masks.h5``, so cameras the fit never saw are novel views),
``fit_frames.h5`` (the fit in colour in its camera at the render size: ``evaluate`` against
``frames.h5``, PSNR and SSIM), a PLY per frame under ``meshes/fit/``,
``reports/fit_overlay_XXXX.png`` and ``reports/fit_losses.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.config import settings_for, switched_off
from animrecon.console import note, out as stdout, progress, warn, wrote
from animrecon.core.masks import mask_points
from animrecon.errors import AnimreconError
from animrecon.fitting.monocular import MONO_TERMS, MonocularFit, MonoData, MonoSettings, doubtful_frames, part_regions, step_budget
from animrecon.fitting.multiview import pose_datasets
from animrecon.io.artifact import write_artifact
from animrecon.io.cameras import assumed_camera, camera_datasets, cameras_of, frame_poses, one_camera
from animrecon.io.template import read_template
from animrecon.io.views import by_frame, monocular_views
from animrecon.project import Project, writes
from animrecon.render.mesh import hard_silhouettes
from animrecon.reports.fit import DOUBTFUL_DRAWN, monocular_report

CUES = {"frames": "rgb", "correspondences": "pix", "tracks": "time", "parts": "part"}  # optional input -> its term


def input_paths(project: Project, template: Path, cameras: Path, masks: Path, optional: dict[str, Path],
                off: set[str]) -> dict[str, Path]:
    """The required inputs, checked to exist, and the optional cues that exist and feed a
    term that is on (a cue given by name that is missing is an error). Without the default
    ``cameras.h5`` the camera is assumed (no "cameras" in the result)."""
    paths = {"template": project.path(template), "cameras": project.path(cameras), "masks": project.path(masks)}
    if Path(cameras) == Path("cameras.h5") and not paths["cameras"].exists():
        del paths["cameras"]
    project.require(paths, {"template": "`animrecon import-template` or `build-template`",
                            "cameras": "one camera: `animrecon import-calibration`, or `calibrate`",
                            "masks": "make it with `animrecon segment-import`"})
    for role, (path, given) in optional.items():
        p = project.path(path)
        if CUES.get(role) in off:
            continue
        if p.exists():
            paths[role] = p
        elif given:
            raise AnimreconError(f"{p}: file not found (--{role})")
    return paths


def data_of(views: dict, cameras, cfg, seed: int, device, regions: np.ndarray | None = None,
            vertex_parts: np.ndarray | None = None) -> MonoData:
    """The fitter's data from :func:`animrecon.io.views.monocular_views`' arrays; ``regions``
    (P,) maps template parts to L_part's regions, ``vertex_parts`` (N,) are the template's."""
    rng = np.random.default_rng(seed)
    f32 = lambda x: None if x is None else torch.as_tensor(np.asarray(x), dtype=torch.float32, device=device)  # noqa: E731
    points = [f32(mask_points(m > 0.5, cfg.mask_points, rng)[0]) for m in views["masks"]]
    parts = vertex_region = None
    if views.get("parts") is not None and regions is not None:
        drawn = [mask_points(lab, cfg.part_points, rng) for lab in views["parts"]]
        parts = ([f32(xy) for xy, _ in drawn], [torch.as_tensor(regions[lab], device=device) for _, lab in drawn])
        vertex_region = torch.as_tensor(regions[vertex_parts], device=device)
    corr = None if views["corr"] is None else (f32(views["corr"][0]), torch.as_tensor(views["corr"][1], device=device),
                                               f32(views["corr"][2]))
    tracks = None if views["tracks"] is None else (f32(views["tracks"][0]),
                                                   torch.as_tensor(views["tracks"][1], device=device))
    return MonoData(cameras.to(device, torch.float32), f32(views["masks"]), points, f32(views["images"]), corr,
                    tracks, views["background"], parts, vertex_region)


def colour_renders(fitter: MonocularFit, shape, vertices: torch.Tensor, cameras, background) -> np.ndarray:
    """The fit in colour (T, h, w, 3) uint8 in the fitted camera at the render size (``cameras``:
    one, or one per frame), its colours lit as the fit lit them: what ``evaluate`` scores
    against ``frames.h5`` (PSNR, SSIM)."""
    from animrecon.render.mesh import hard_colours

    W, H = cameras.size
    out = np.zeros((len(vertices), H, W, 3), np.uint8)
    faces = fitter.template.faces.cpu()
    for t in range(len(vertices)):
        cam, V = cameras.at_frame(t), vertices[t].double()
        rgb = hard_colours(V, faces, fitter.lit(shape.colors.cpu(), V, cam, shape.light).double().clamp(0, 1), cam,
                           background)
        out[t] = (rgb[0].clamp(0, 1) * 255).round().byte().numpy()
    return out


def every_view(cam_art, every, vertices: torch.Tensor, faces: torch.Tensor, numbers: np.ndarray) -> np.ndarray:
    """The fit's silhouettes (C, T, H, W) in every camera of the cameras artifact: moving ones
    at each frame's pose (nothing where a camera has no pose at a frame)."""
    if frame_poses(cam_art, every.names[0]) is None:
        return hard_silhouettes(vertices, faces, every)
    W, H = every.size
    out = np.zeros((len(every), len(numbers), H, W), np.uint8)
    for c, name in enumerate(every.names):
        have, cams = frame_poses(cam_art, name)
        col = by_frame(have, numbers)
        keep = np.flatnonzero(col >= 0)
        if len(keep):
            out[c, keep] = hard_silhouettes(vertices[keep], faces, cams.select(col[keep].tolist()), moving=True)[0]
    return out


def cameras_for(project: Project, paths: dict, cameras: Path, name: str, full: tuple[int, int], focal_px: float,
                units: str, floor: list[float]):
    """The cameras artifact: ``paths["cameras"]`` read, or without it one camera assumed
    (:func:`animrecon.io.cameras.assumed_camera`), said aloud."""
    if "cameras" in paths:
        return project.cameras(paths["cameras"], moving=True)
    cam = assumed_camera(name, full, focal_px, units, project.path(cameras))
    how = "fit_monocular.focal_px" if focal_px else f"1.2 x {max(full)}, COLMAP's guess; fit_monocular.focal_px sets it"
    warn(f"no {cameras}: camera {name} assumed at the world's origin, focal {cam['K'][0, 0, 0]:.0f} px ({how}); "
         "the fit's depths follow from the template's size at that focal length" + (", and fit_monocular.floor, a plane in "
         "cameras.h5's world, is not used" if floor else ""))
    return cam


def fitter_for(project: Project, cfg, tmpl, views: dict, rc, paths: dict, weights: dict, device) -> MonocularFit:
    """The fitter of ``views`` in the render-size camera ``rc``, the config's regions and the
    correspondences' vertices checked against the template (one-line errors naming them)."""
    try:
        regions = part_regions(tmpl.part_names, cfg.regions)
    except ValueError as exc:
        raise AnimreconError(f"{project.config_file}: fit_monocular.regions: {exc}") from None
    if "correspondences" in paths and views["corr"][1].max() >= len(tmpl.vertices):
        raise AnimreconError(f"{paths['correspondences']}: vertex {int(views['corr'][1].max())}, but "
                             f"{paths['template'].name} has {len(tmpl.vertices)} vertices")
    seed = project.config("project").seed
    data = data_of(views, rc, cfg, seed, device, regions, tmpl.part_labels.cpu().numpy())
    per_frame = cfg.per_frame
    if "features" in paths:
        from animrecon.io.features import read_features

        data.features = torch.as_tensor(read_features(paths["features"], views["numbers"]), device=device)
        if per_frame != "network":
            note(f"{paths['features'].name}: the per-frame poses come from the feature network (fit_monocular.per_frame "
                 "network), as --features asks")
            per_frame = "network"
    try:
        steps = step_budget(cfg.iters, len(views["numbers"]), cfg.batch_frames)
        floor = cfg.floor if "cameras" in paths else []  # a plane in cameras.h5's world: none without it
        return MonocularFit(tmpl, data, settings_for(MonoSettings, cfg, weights=weights, per_frame=per_frame, iters=steps,
                                                     floor=floor), seed)
    except ValueError as exc:
        raise AnimreconError(f"{project.config_file}: fit_monocular.{exc}") from None


def doubtful(terms: np.ndarray, numbers: np.ndarray, out: Path, overlays: int) -> np.ndarray:
    """The frames that look wrong (:func:`doubtful_frames`), warned of loudly: a wrong pose that looks fitted is the worst outcome.
    One frame cannot tell a fit's crossed legs from a CSE model's swapped ones (each is the other's mirror image): the user looks."""
    bad, worse = doubtful_frames(terms)
    if len(bad):
        drawn = f"the first {DOUBTFUL_DRAWN} drawn in reports/{out.stem}_overlay_*.png" if overlays else "none drawn (fit_monocular.overlay_frames 0)"
        warn(f"frames {', '.join(map(str, numbers[bad][:8]))}{' ...' * (len(bad) > 8)} meet their correspondences {worse:.1f} times worse "
             f"than the median frame: a wrong pose (a crossed leg, the body turned) or wrong correspondences (a leg taken for its twin); "
             f"all {len(bad)} in {out.name}'s doubtful_frames, {drawn}")
    return bad


@writes
def run(project: Project, template: Path = Path("template.h5"), cameras: Path = Path("cameras.h5"),
        masks: Path = Path("masks.h5"), frames: Path = Path("frames.h5"),
        correspondences: Path | None = None, tracks: Path | None = None, out: Path = Path("fit.h5"),
        camera: str | None = None, off: tuple[str, ...] = (), frame_limit: int | None = None,
        parts: Path | None = None, features: Path | None = None) -> Path | None:
    """Reads the module doc's inputs (optional cues: the project's files of those names when present) and
    writes its outputs; ``off`` switches terms off; ``frame_limit`` fits the first N frames. None when up to date."""
    cfg = project.config("fit_monocular")
    off = switched_off(cfg, "fit_monocular", off, MONO_TERMS, project.config_file)
    optional = {"frames": (frames, False), "correspondences": (correspondences or Path("correspondences.h5"),
                correspondences is not None), "tracks": (tracks or Path("tracks.h5"), tracks is not None),
                "parts": (parts or Path("parts.h5"), parts is not None),
                **({"features": (features, True)} if features is not None else {})}
    paths = input_paths(project, template, cameras, masks, optional, off)
    name, full, _ = one_camera(camera, paths.get("cameras", project.path(cameras)), paths["masks"], "to fit")
    out = project.path(out)
    masks_out, frames_out = out.with_name(f"{out.stem}_masks.h5"), out.with_name(f"{out.stem}_frames.h5")
    text = project.config_text(cfg) + f"# monocular, camera {name}\n# switched off: {sorted(off)}\n# frames: {frame_limit}\n"
    key = project.start_stage("fit --monocular", text, paths, [out, masks_out, frames_out])
    if key is None:
        return None
    device = project.device()
    tmpl = read_template(paths["template"], dtype=torch.float64, device=device)
    cam = cameras_for(project, paths, cameras, name, full, cfg.focal_px, tmpl.units, cfg.floor)
    every = cameras_of(cam)
    moving = frame_poses(cam, name)
    size = every.select([every.names.index(name)]).resized(cfg.render_px).size
    views = monocular_views(name, full, paths["masks"], paths.get("frames"), paths.get("correspondences"),
                            paths.get("tracks"), size, frame_limit, paths.get("parts"), len(tmpl.part_names),
                            None if moving is None else moving[0])
    one = every.select([every.names.index(name)]) if moving is None else moving[1].select(by_frame(moving[0], views["numbers"]).tolist())
    rc = one.resized(cfg.render_px)
    if views["unposed"]:
        note(f"{views['unposed']} frames of {paths['masks'].name} have no pose of {name} in {paths['cameras'].name}: left out")
    weights = {k: (0.0 if k in off else float(getattr(cfg, f"w_{k}"))) for k in MONO_TERMS}
    fitter = fitter_for(project, cfg, tmpl, views, rc, paths, weights, device)
    poses, pnp = fitter.initial_poses()
    by = "the correspondences" if "correspondences" in paths else "the part masks' centroids" if "parts" in paths else None
    if by and not pnp.all():
        note(f"PnP posed {int(pnp.sum())} of {len(pnp)} frames from {by}; the others start from the nearest posed "
             "frame" if pnp.any() else f"PnP posed no frame from {by}: each starts centred on its mask")
    with progress() as bar:
        task = bar.add_task(f"monocular fit: {len(pnp)} frames of {name}", total=fitter.s.iters)
        poses, shape, history = fitter.fit(poses, fitter.initial_shape(), on_iter=lambda: bar.advance(task))
        bar.update(task, completed=fitter.s.iters)
    losses, terms = fitter.frame_terms(poses, shape)
    effective = fitter.final_weights()
    posed = fitter.posed(shape, poses)
    vertices = posed.vertices.cpu()
    numbers = views["numbers"]
    bad = doubtful(terms, numbers, out, cfg.overlay_frames)
    rendered = every_view(cam, every, vertices, tmpl.faces.cpu(), numbers)
    common = dict(units=tmpl.units, config=text, inputs=paths, stage_key=key)
    held = {"held_out_frames": numbers[fitter.held].tolist()} if len(fitter.held) else {}
    write_artifact(masks_out, "animrecon.masks", {"masks": rendered, "camera_names": np.array(every.names, dtype=object),
                   "frames": numbers}, chunks={"masks": (1, 1, full[1], full[0])}, attrs=held, **{**common, "units": "px"})
    write_artifact(frames_out, "animrecon.frames", {"frames": colour_renders(fitter, shape, vertices, rc.to(
                   dtype=torch.float64), views["background"])[None], "camera_names": np.array([name], dtype=object),
                   "frame_index": numbers}, attrs=held, **{**common, "units": "px"})
    write_artifact(out, "animrecon.fit", {
        **pose_datasets(tmpl, shape, poses, fitter.free, posed), "loss": losses, "terms": terms,
        "term_names": np.array(MONO_TERMS, dtype=object), "weights": np.array([effective[k] for k in MONO_TERMS]),
        "history": np.array(history), "frames": numbers, **camera_datasets(one, len(numbers))}, compress=True,
        attrs={"mode": "monocular", "camera": name, "pnp_frames": int(pnp.sum()), "schedule": cfg.schedule,
               "light": cfg.light, "per_frame": fitter.s.per_frame, "doubtful_frames": numbers[bad].tolist(), **held},
        **common)
    written = monocular_report(project, tmpl, vertices, shape, views, rendered[every.names.index(name)], name, cfg.overlay_frames,
                               history, terms, effective, out, held=fitter.held, doubtful=bad)
    wrote(f"{out}, {masks_out.name}: {len(numbers)} frames of {name} (monocular, {cfg.schedule} schedule, "
          f"{len(history)} steps); meshes in meshes/{out.stem}/, reports/{out.stem}_losses.png")
    for p in written:
        stdout.print(f"overlay: {p}")
    return out

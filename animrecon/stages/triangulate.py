"""``animrecon triangulate-bpst``: 3D keypoints from 2D keypoints and calibrated cameras.

RANSAC-DLT per point initialises BPST (:mod:`animrecon.core.triangulation`), which refines all
frames jointly with robust reprojection, temporal smoothness and segment lengths shared
across frames, in overlapping chunks of frames. Writes ``points3d.h5``, ``points3d.trc``
(OpenSim) and ``reports/triangulation.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.console import note, progress, warn, wrote
from animrecon.core import triangulation as tri
from animrecon.core.checks import check_baseline
from animrecon.core.sampling import rows_in
from animrecon.errors import AnimreconError, ShapeError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.cameras import cameras_of, match_cameras
from animrecon.io.opensim import write_trc
from animrecon.io.parts import part_attrs, range_line
from animrecon.project import Project, writes
from animrecon.reports.triangulate import quality, report_png, summary_lines


def skeleton_file_segments(project: Project, path: Path, rigid: list, index: dict[str, int]) -> tuple[list, str]:
    """The edges of a DeepLabCut / SLEAP skeleton that the user declared rigid
    (``triangulate.rigid``: pairs, or ``[all]``), as keypoint index pairs."""
    from animrecon.io.keypoints2d import skeleton_edges

    edges = skeleton_edges(path)
    shown = ", ".join(f"{a}-{b}" for a, b in edges[:4]) + (" ..." if len(edges) > 4 else "")
    if not rigid:
        raise AnimreconError(f"{project.config_file}: triangulate.rigid: {path.name}'s {len(edges)} edges ({shown}) "
                             "are not all rigid (a tail, an ear, a spine bends); list those that keep their length, "
                             "[[a, b], ...], or [all]")
    if rigid == ["all"]:
        chosen = edges
    else:
        known = {frozenset(e) for e in edges}
        chosen = []
        for i, pair in enumerate(rigid):
            if not isinstance(pair, list) or len(pair) != 2 or frozenset(pair) not in known:
                raise AnimreconError(f"{project.config_file}: triangulate.rigid[{i}]: {pair!r} is not an edge of "
                                     f"{path.name} ({shown})")
            chosen.append(tuple(pair))
    missing = sorted({n for e in chosen for n in e if n not in index})
    if missing:
        raise AnimreconError(f"{path}: skeleton keypoints {', '.join(missing[:4])} are not in the 2D keypoints "
                             f"({', '.join(list(index)[:4])} ...)")
    return [(index[a], index[b]) for a, b in chosen], f"{len(chosen)} rigid edges of {path.name}"


def resolve_segments(project: Project, spec: list, names: list[str], template_path: Path,
                     skeleton: str = "", rigid: list = ()) -> tuple[list, str]:
    """Segments as keypoint index pairs: from the config (``[[a, b], ...]`` names), else a
    built-in layout's limbs (``triangulate.skeleton``) or the edges of a DeepLabCut
    ``config.yaml`` / SLEAP analysis ``.h5`` skeleton declared rigid (``triangulate.rigid``),
    else the template's rigid keypoint pairs, else none."""
    index = {n: i for i, n in enumerate(names)}
    from animrecon.io.keypoints2d import LAYOUTS

    if not spec and skeleton and skeleton not in LAYOUTS:
        return skeleton_file_segments(project, project.path(skeleton), rigid, index)
    if not spec and skeleton:
        from animrecon.io.keypoints2d import layout_segments

        pairs = [[a, b] for a, b in layout_segments(skeleton) if a in index and b in index]
        if not pairs:
            raise AnimreconError(f"{project.config_file}: triangulate.skeleton {skeleton}: none of its limbs are "
                                 f"keypoints of the file ({', '.join(names[:4])} ...)")
        return [(index[a], index[b]) for a, b in pairs], f"the {skeleton} layout's limbs"
    if spec:
        pairs = []
        for i, pair in enumerate(spec):
            if len(pair) != 2 or any(p not in index for p in pair):
                raise AnimreconError(f"{project.config_file}: triangulate.segments[{i}]: {pair!r} does not name "
                                     f"two known keypoints")
            pairs.append((index[pair[0]], index[pair[1]]))
        return pairs, "config"
    if template_path.exists():
        from animrecon.io.template import read_template
        from animrecon.models.template import rigid_keypoint_segments

        t = read_template(template_path, dtype=torch.float64)
        tn = t.keypoint_names
        pairs = [(index[tn[a]], index[tn[b]]) for a, b in rigid_keypoint_segments(t)
                 if tn[a] in index and tn[b] in index]
        return pairs, f"{template_path.name} (rigid keypoint pairs)"
    return [], "none"


def robust_settings(Rt, focal, xn, cf, cfg, frames: np.ndarray, image_size: np.ndarray):
    """RANSAC-DLT and the settings BPST runs with: the thresholds and lambda_t as configured,
    or ("auto") from the data: the detection noise from the residuals of a first RANSAC pass at a
    loose threshold (0.5% of the image diagonal, at least 5 px), RANSAC again at four times the
    noise until threshold and noise agree, the robust kernel at twice the noise, and lambda_t by cross-validation
    (:func:`core.triangulation.choose_temporal_weight`). Returns (X0, inliers, settings)."""
    auto = lambda v: isinstance(v, str)  # noqa: E731
    ransac = max(5.0, 0.005 * float(np.linalg.norm(np.asarray(image_size, float), axis=-1).max())) \
        if auto(cfg.ransac_threshold_px) else float(cfg.ransac_threshold_px)
    # the noise of the inliers at a threshold, the threshold at four times the noise, until they
    # agree: a first threshold below the true noise truncates the residuals and underestimates it
    for _ in range(4):
        X0, inliers = tri.ransac_dlt(Rt, focal, xn, cf, threshold=ransac)
        err = tri.reprojection_errors(Rt, focal, torch.nan_to_num(X0), xn)
        noise = tri.noise_from_residuals(err, inliers)
        if np.isnan(noise) or not auto(cfg.ransac_threshold_px) or abs(4.0 * noise - ransac) < 0.1 * ransac:
            break
        ransac = max(4.0 * noise, 1.0)
    fallback = np.isnan(noise)
    noise = 1.0 if fallback else noise
    kernel = max(2.0 * noise, 0.5) if auto(cfg.threshold_px) else float(cfg.threshold_px)
    if auto(cfg.lambda_t):
        lam, scores = tri.choose_temporal_weight(Rt, focal, xn, cf * inliers.to(cf.dtype), X0, noise, frames,
                                                 kernel=cfg.kernel, threshold=kernel, lambda_s=0.0,
                                                 order=cfg.temporal_order, max_iter=cfg.max_iter,
                                                 max_gap=cfg.max_gap_frames)
        source = "cross-validated" if scores else "too few detections to cross-validate: off"
    else:
        lam, source = cfg.lambda_t, "as configured"
    return X0, inliers, {"noise_px": float(noise), "ransac_threshold_px": float(ransac), "threshold_px": float(kernel),
                         "lambda_t": float(lam), "lambda_from": source,
                         "noise_from": "a guess: too few views to measure it" if fallback else "the RANSAC inliers' residuals"}


def keypoint_cameras(project: Project, cam_path: Path, kp) -> tuple:
    """The cameras of ``cam_path`` matched to the cameras of the keypoints ``kp`` by name, in
    the keypoints' order (:class:`Cameras`), and their length unit; an error for fewer than
    two cameras or a degenerate baseline."""
    cams = project.cameras(cam_path)
    kp_cams = kp.names("camera_names")
    order, said = match_cameras(kp_cams, cams.names("names"), kp.path.name, str(cam_path))
    if said:
        note(f"cameras matched: {', '.join(said)}")
    if len(kp_cams) < 2:
        raise AnimreconError(f"{kp.path}: {len(kp_cams)} camera; triangulation needs at least 2")
    try:
        check_baseline(kp_cams, cams["R"][order], cams["t"][order])
    except ShapeError as exc:
        raise AnimreconError(f"{cam_path}: {exc}") from None
    return cameras_of(cams).select(order), cams.units or "m"


def frame_rows(kp, T: int, frame_range: tuple[int, int] | None) -> tuple[np.ndarray, tuple[int, int]]:
    """The keypoints' frame numbers (checked to increase) and the rows [i, j) to triangulate."""
    frames = np.asarray(kp["frames"], dtype=np.int64) if "frames" in kp else np.arange(T)
    if (np.diff(frames) <= 0).any():
        raise AnimreconError(f"{kp.path}: dataset 'frames' must increase strictly")
    try:
        return frames, (0, T) if frame_range is None else rows_in(frames, *frame_range)
    except ValueError as exc:
        raise AnimreconError(f"{kp.path}: --frame-range: {exc}") from None


@writes
def run(project: Project, keypoints: Path = Path("keypoints2d.h5"), cameras: Path = Path("cameras.h5"),
        out: Path = Path("points3d.h5"), template: Path = Path("template.h5"),
        frame_range: tuple[int, int] | None = None) -> Path | None:
    """Reads the 2D ``keypoints`` and the ``cameras`` (and the ``template`` for segments when
    none are configured); writes ``out`` (``animrecon.points3d``), ``points3d.trc`` and
    ``reports/triangulation.png``; ``frame_range`` (START, STOP): the frame numbers START <= f <
    STOP only, a part for ``animrecon merge`` (its picture ``reports/<out>_triangulation.png``).
    None when up to date."""
    from animrecon.stages.import_keypoints import ensure_keypoints

    cfg = project.config("triangulate")
    kp_path = ensure_keypoints(project, keypoints)
    cam_path, out, template_path = project.path(cameras), project.path(out), project.path(template)
    inputs = {"keypoints": kp_path, "cameras": cam_path}
    if not cfg.segments and not cfg.skeleton and template_path.exists():
        inputs["template"] = template_path
    text = project.config_text(cfg) + range_line(frame_range)
    key = project.start_stage("triangulate-bpst", text, inputs, [out])
    if key is None:
        return None
    kp = read_artifact(kp_path, "animrecon.keypoints2d")
    device = project.device()
    f64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64, device=device)  # noqa: E731
    cams, units = keypoint_cameras(project, cam_path, kp)
    K, dist, R, t = (getattr(cams.to(device), k) for k in ("K", "dist", "R", "t"))
    xy, conf = f64(kp["keypoints"]), f64(kp["confidence"])
    conf = torch.where(conf >= cfg.min_confidence, conf, torch.zeros_like(conf))
    names = kp.names("keypoint_names")
    C, T, Kp, _ = xy.shape
    frames, (i, j) = frame_rows(kp, T, frame_range)
    xy, conf, frames, T = xy[:, i:j], conf[:, i:j], frames[i:j], j - i
    joined = tri.smooth_windows(frames, 1, cfg.max_gap_frames)
    if cfg.lambda_t != 0 and not joined.all():
        note(f"{int((~joined).sum())} of {T - 1} frame steps are gaps longer than triangulate.max_gap_frames = "
             f"{cfg.max_gap_frames} (frames {frames[0]}..{frames[-1]}): the temporal term is off across them")
    Rt = torch.cat([R, t[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    xn = tri.normalized_observations(xy, K, dist).permute(1, 2, 0, 3)  # (T, K, C, 2)
    cf = conf.permute(1, 2, 0)
    X0, inliers, robust = robust_settings(Rt, focal, xn, cf, cfg, frames, image_size=cams.image_size.numpy())
    segs, seg_source = resolve_segments(project, cfg.segments, names, template_path, cfg.skeleton, cfg.rigid)
    S = torch.as_tensor(segs, dtype=torch.long, device=device).reshape(-1, 2)
    lengths = torch.nanmedian(tri.segment_lengths(X0, S), dim=0).values if len(S) else None
    w = cf * inliers.to(cf.dtype)  # BPST sees the RANSAC inliers; the robust kernel guards the rest
    windows = tri.chunks(T, cfg.chunk_frames, cfg.chunk_overlap)
    with progress() as bar:
        task = bar.add_task(f"BPST: {T} frames x {Kp} keypoints x {C} views", total=len(windows))
        points = tri.bpst_chunked(Rt, focal, xn, w, X0, S, lengths, windows, cfg.chunk_overlap,
                                  on_chunk=lambda: bar.advance(task), kernel=cfg.kernel,
                                  threshold=robust["threshold_px"], lambda_t=robust["lambda_t"], lambda_s=cfg.lambda_s,
                                  order=cfg.temporal_order, max_iter=cfg.max_iter, frames=frames,
                                  max_gap=cfg.max_gap_frames)
    err = tri.reprojection_errors(Rt, focal, torch.nan_to_num(points), xn)  # (T, K, C)
    err_in = torch.where(inliers, err, torch.nan)
    reproj = torch.nanmedian(err_in, dim=-1).values
    views = inliers.sum(-1)
    flags = (views < 2).to(torch.uint8) * tri.FILLED + (~torch.isfinite(points).all(-1)).to(torch.uint8) * tri.NEVER_SEEN
    P = points.cpu().numpy()
    summary = quality(points, flags, err, cf, inliers)
    write_artifact(out, "animrecon.points3d", {
        "keypoints": P, "reprojection_error": reproj.cpu().numpy(), "views": views.cpu().numpy().astype(np.int32),
        "flags": flags.cpu().numpy(), "keypoint_names": np.array(names, dtype=object), "frames": frames,
        "segments": S.cpu().numpy(), "segment_lengths": (lengths if lengths is not None else torch.zeros(0)).cpu().numpy()},
        units=units, config=text, inputs=inputs, stage_key=key, compress=True,
        attrs={"segments_from": seg_source, "robust": robust, "summary": summary} | part_attrs("triangulate-bpst",
                                                                                               frame_range) | ({"fps": float(kp.attrs["fps"])}
                                                                                    if kp.attrs.get("fps") else {}))
    fps = float(kp.attrs.get("fps", cfg.fps))
    write_trc(out.with_suffix(".trc"), P, names, fps, units, frames)
    per_detection = err_in.cpu().numpy().reshape(T, Kp, C).transpose(0, 2, 1).reshape(-1, Kp)
    png = "triangulation.png" if frame_range is None else f"{out.stem}_triangulation.png"
    report_png(project.path("reports") / png, P, per_detection, names, units)
    wrote(f"{out}, {out.with_suffix('.trc').name}, reports/{png}: {T} frames, {Kp} keypoints, "
          f"{len(S)} shared segments ({seg_source})", *summary_lines(summary, robust, T * Kp))
    if summary["missing"] > 0.2 * T * Kp:
        warn(f"{out.name}: {summary['missing']} of {T * Kp} points ({summary['missing'] / (T * Kp):.0%}) are NaN: "
             "keypoints seen in fewer than 2 cameras, or cameras that disagree")
    return out

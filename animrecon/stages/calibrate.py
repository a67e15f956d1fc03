"""``animrecon calibrate``: camera extrinsics from the animal's own 2D keypoints.

Intrinsics come from an anipose/Pose2Sim ``calibration.toml`` (``calibrate.intrinsics``) or
from a focal-length guess (``calibrate.focal_px`` and ``calibrate.image_size``). Extrinsics come
from confident keypoint detections alone (:mod:`animrecon.core.sfm`): the best-connected pair,
RANSAC-PnP for the others, robust bundle adjustment; or, with ``--init``, an existing
calibration refined by bundle adjustment. A known distance between two keypoints
(``calibrate.scale_keypoints``, ``calibrate.scale_length``) makes the result metric.

Writes ``cameras.h5``, ``calibration.toml``, ``reports/calibration.json`` and
``reports/calibration.png`` (camera layout and per-camera reprojection errors).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon.console import note, out as stdout, warn, wrote
from animrecon.core import sfm
from animrecon.core.cameras import undistort_points
from animrecon.core.quality import detection_noise
from animrecon.core.sampling import evenly_spaced
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact, write_artifact
from animrecon.io.calibration_toml import read_calibration_toml, write_calibration_toml
from animrecon.project import Project, writes
from animrecon.reports.calibrate import layout_png


def board_intrinsics(folder: Path, cfg, cameras: list[str]) -> dict:
    """Intrinsics of each camera from its board images: ``folder/<cam>/`` or ``folder/<cam>.<video>``."""
    from animrecon.core.boards import BoardSpec, calibrate_intrinsics, detect
    from animrecon.io.images import VIDEO_SUFFIXES, gray_frames

    if len(cfg.board_squares) != 2 or min(cfg.board_squares) < 2:
        raise AnimreconError(f"calibrate.board_squares: expected [across, down] of at least 2, got {cfg.board_squares}")
    spec = BoardSpec(cfg.board_kind, tuple(cfg.board_squares), cfg.board_square_length, cfg.board_marker_length,
                     cfg.board_dictionary)
    out = {"K": [], "dist": [], "image_size": [], "rms_px": []}
    for cam in cameras:
        sources = [folder / cam] + [folder / f"{cam}{s}" for s in sorted(VIDEO_SUFFIXES)]
        source = next((s for s in sources if s.exists()), None)
        if source is None:
            raise AnimreconError(f"{folder}: no board images for {cam} (expected {cam}/ or {cam}.mp4)")
        views, size = [], None
        for img in gray_frames(source, cfg.board_max_frames):
            size = (img.shape[1], img.shape[0])
            try:
                det = detect(img, spec)
            except (ValueError, cv2_error()) as exc:
                raise AnimreconError(f"{source}: board detection failed: {exc}") from None
            if det is not None:
                views.append(det)
        try:
            res = calibrate_intrinsics(views, size)
        except ValueError as exc:
            raise AnimreconError(f"{source}: {exc} (board {spec.kind} {spec.squares[0]}x{spec.squares[1]})") from None
        note(f"{cam}: intrinsics from {res['views']} board views, RMS {res['rms_px']:.3f} px")
        out["K"].append(res["K"])
        out["dist"].append(res["dist"])
        out["image_size"].append(size)
        out["rms_px"].append(res["rms_px"])
    return {k: np.asarray(v) for k, v in out.items()}


def cv2_error():
    import cv2

    return cv2.error


def intrinsics_for(project: Project, cfg, cameras: list[str]) -> tuple[dict, str]:
    """K (C, 3, 3), dist (C, 5), image_size (C, 2) for ``cameras``, and where they came from."""
    if cfg.boards:
        folder = project.path(cfg.boards)
        if not folder.is_dir():
            raise AnimreconError(f"{folder}: calibrate.boards is not a folder")
        return board_intrinsics(folder, cfg, cameras), f"{cfg.board_kind} board images in {folder}"
    path = project.path(cfg.intrinsics) if cfg.intrinsics else None
    if path is not None and path.exists():
        from animrecon.io.cameras import match_cameras, read_calibration

        cams, _ = read_calibration(path, "auto", "m")  # the unit does not matter to intrinsics
        idx, said = match_cameras(cameras, list(cams["names"]), "the keypoints", str(path))
        if said:
            note(f"cameras matched to {path.name}: {', '.join(said)}")
        return {k: np.asarray(cams[k])[idx] for k in ("K", "dist", "image_size")}, str(path)
    if cfg.focal_px > 0 and len(cfg.image_size) == 2:
        W, H = cfg.image_size
        K = np.array([[cfg.focal_px, 0, (W - 1) / 2], [0, cfg.focal_px, (H - 1) / 2], [0, 0, 1]])
        C = len(cameras)
        return {"K": np.tile(K, (C, 1, 1)), "dist": np.zeros((C, 5)), "image_size": np.tile([W, H], (C, 1))}, \
            f"focal-length guess {cfg.focal_px:g} px"
    where = f"{path}: not found; " if path is not None else ""
    raise AnimreconError(f"{where}calibrate needs intrinsics: set calibrate.intrinsics to a calibration.toml, "
                         "or calibrate.focal_px and calibrate.image_size")


def observations(xy: np.ndarray, conf: np.ndarray, K: np.ndarray, dist: np.ndarray, frames: np.ndarray,
                 min_conf: float) -> np.ndarray:
    """Rows (camera, point id = t * K + k, x, y) of confident detections, undistorted and
    normalised; only ``frames``."""
    C, T, Kp, _ = xy.shape
    rows = []
    for c in range(C):
        sub = xy[c, frames].reshape(-1, 2)
        ok = np.isfinite(sub).all(1) & (conf[c, frames].reshape(-1) >= min_conf)
        pid = (frames[:, None] * Kp + np.arange(Kp)[None]).reshape(-1)
        xn = undistort_points(torch.as_tensor(sub[ok]), torch.as_tensor(K[c]), torch.as_tensor(dist[c])).numpy()
        rows.append(np.column_stack([np.full(ok.sum(), c), pid[ok], xn]))
    return np.vstack(rows)


def sfm_thresholds(noise_px: np.ndarray, cfg) -> dict:
    """The RANSAC and bundle-adjustment thresholds (px): as configured, or ("auto") twice the
    median detection noise of the cameras ``noise_px`` (C,) (their tracks' jitter,
    :func:`core.quality.detection_noise`; NaN where unknown), at least 1 and 2 px: a 1080p
    detector's 10 px noise is not the synthetic bee's 1.5 px."""
    noise = float(np.nanmedian(noise_px)) if np.isfinite(noise_px).any() else 1.0
    pick = lambda v, least: max(2.0 * noise, least) if isinstance(v, str) else float(v)  # noqa: E731
    return {"threshold_px": pick(cfg.threshold_px, 1.0), "ba_threshold_px": pick(cfg.ba_threshold_px, 2.0),
            "noise_px": noise}


def quality_gate(xy: np.ndarray, conf: np.ndarray, noise_px: np.ndarray, intr: dict, reg: list[int], R: dict,
                 t: dict, cfg, segments: list[tuple[int, int]] = ()) -> dict:
    """Every confident detection (of up to ``gate_frames`` frames) triangulated with the
    calibrated cameras and reprojected (:mod:`animrecon.core.quality`): per registered camera
    its noise (px, from its tracks' jitter), the median and 90th percentile of all its
    detections' errors, the share within ``gate_noise_factor`` noise levels, the triangulation
    angle, and whether it is consistent (median within that bound, half its detections in it).
    ``noise_px`` (C,): each camera's noise from :func:`core.quality.detection_noise`. With
    rigid keypoint pairs ``segments``, also the median of their lengths' spread over frames
    (:func:`core.quality.segment_spread`; NaN without)."""
    from animrecon.core.quality import camera_consistency, segment_spread
    from animrecon.core.triangulation import RAYLEIGH_MEDIAN, normalized_observations

    C, T = xy.shape[:2]
    noise = np.array(noise_px, dtype=np.float64)
    noise_from = "each camera's track jitter"
    if np.isnan(noise[reg]).all():
        noise[:] = np.nan
        noise_from = "the residuals (no three consecutive frames to measure track jitter on)"
    else:
        noise = np.where(np.isnan(noise), np.nanmedian(noise[reg]), noise)
    keep = evenly_spaced(T, cfg.gate_frames)
    f64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    K, dist = f64(intr["K"][reg]), f64(intr["dist"][reg])
    Rt = torch.cat([f64(np.stack([R[c] for c in reg])), f64(np.stack([t[c] for c in reg]))[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    pix = f64(xy[reg][:, keep])
    cf = f64(conf[reg][:, keep])
    cf = torch.where((cf >= cfg.min_confidence) & torch.isfinite(pix).all(-1), cf.clamp(min=1e-3), torch.zeros_like(cf))
    xn = normalized_observations(pix, K, dist).permute(1, 2, 0, 3).reshape(-1, len(reg), 2)
    cf = cf.permute(1, 2, 0).reshape(-1, len(reg))
    if np.isnan(noise).all():  # a first pass at a loose threshold, noise from its residuals
        first, _ = camera_consistency(Rt, focal, xn, cf, 8.0, np.full(len(reg), 8.0))
        noise[:] = np.nan_to_num(np.nanmedian(first["median_px"]) / RAYLEIGH_MEDIAN, nan=1.0)
    bound = np.maximum(cfg.gate_noise_factor * noise[reg], 1.0)
    res, X = camera_consistency(Rt, focal, xn, cf, float(np.median(bound)), bound)
    cams = {}
    for i, c in enumerate(reg):
        ok = bool(res["median_px"][i] <= bound[i] and res["inlier_share"][i] >= 0.5)
        cams[c] = {"noise_px": float(noise[c]), "inlier_px": float(bound[i]), "consistent": ok,
                   **{k: float(v[i]) for k, v in res.items()}}
    spread = segment_spread(X.reshape(len(keep), xy.shape[2], 3), segments) if segments else np.zeros(0)
    return {"cameras": cams, "frames": len(keep), "noise_from": noise_from,
            "segment_spread": float(np.nanmedian(spread)) if np.isfinite(spread).any() else float("nan")}


@writes
def run(project: Project, keypoints: Path = Path("keypoints2d.h5"), out: Path = Path("cameras.h5"),
        init: Path | None = None, intrinsics: Path | None = None) -> Path | None:
    """Reads the 2D ``keypoints`` and the intrinsics (``intrinsics`` / ``calibrate.intrinsics``,
    or board images; ``init`` to refine a calibration); writes ``out``
    (``animrecon.cameras``), ``calibration.toml`` beside it and ``reports/calibration.json``
    / ``.png``; fails (or warns) when the quality gate does. None when up to date."""
    from rich.table import Table

    from animrecon.stages.import_keypoints import ensure_keypoints

    cfg = project.config("calibrate", intrinsics=None if intrinsics is None else str(intrinsics),
                         init=None if init is None else str(init))
    kp_path, out = ensure_keypoints(project, keypoints), project.path(out)
    inputs = {"keypoints": kp_path}
    for role in ("intrinsics", "init", "boards"):
        value = getattr(cfg, role)
        if value and project.path(value).exists():
            inputs[role] = project.path(value)
        elif value and role == "init":
            raise AnimreconError(f"{project.path(value)}: file not found (--init)")
    text = project.config_text(cfg)
    key = project.start_stage("calibrate", text, inputs, [out])
    if key is None:
        return None
    kp = read_artifact(kp_path, "animrecon.keypoints2d")
    names, kp_names = kp.names("camera_names"), kp.names("keypoint_names")
    xy, conf = kp["keypoints"], kp["confidence"]
    C, T, Kp, _ = xy.shape
    if C < 2:
        raise AnimreconError(f"{kp_path}: {C} camera; calibration needs at least 2")
    intr, intr_source = intrinsics_for(project, cfg, names)
    focal = (intr["K"][:, 0, 0] + intr["K"][:, 1, 1]) / 2
    frames = evenly_spaced(T, cfg.max_frames)
    obs = observations(xy, conf, intr["K"], intr["dist"], frames, cfg.min_confidence)
    counts = np.bincount(obs[:, 0].astype(int), minlength=C)
    failed: dict[int, str] = {c: f"only {counts[c]} confident detections (need {cfg.min_matches})"
                              for c in range(C) if counts[c] < cfg.min_matches}
    usable = obs[~np.isin(obs[:, 0], list(failed))]
    noise = detection_noise(xy, conf, kp["frames"] if "frames" in kp else None, cfg.min_confidence)
    thresholds = sfm_thresholds(noise, cfg)
    if cfg.init:
        from animrecon.io.cameras import match_cameras

        given, _ = read_calibration_toml(inputs["init"])
        idx, said = match_cameras(names, list(given["names"]), kp_path.name, str(inputs["init"]))
        if said:
            note(f"cameras matched to {inputs['init'].name}: {', '.join(said)}")
        Rs = {c: given["R"][i] for c, i in enumerate(idx) if c not in failed}
        ts = {c: given["t"][i] for c, i in enumerate(idx) if c not in failed}
        reg = sorted(Rs)
        if len(reg) < 2:
            raise AnimreconError(f"{kp_path}: fewer than 2 cameras have enough confident detections to refine")
        gauge = (reg[0], max(reg[1:], key=lambda c: np.linalg.norm(ts[c] - ts[reg[0]])))
        sol = sfm.bundle_adjust(Rs, ts, sfm.triangulate(Rs, ts, usable, T * Kp), usable, focal, gauge,
                                kernel=cfg.kernel, threshold_px=thresholds["ba_threshold_px"],
                                iterations=cfg.ba_iterations, refine_focal=cfg.refine_focal)
        how = f"refined from {inputs['init'].name}"
    else:
        try:
            sol = sfm.multistart(
                usable, C, T * Kp, focal, threshold_px=thresholds["threshold_px"], min_matches=cfg.min_matches,
                starts=cfg.starts, kernel=cfg.kernel, ba_threshold_px=thresholds["ba_threshold_px"],
                ba_iterations=cfg.ba_iterations, refine_focal=cfg.refine_focal,
                seed=project.config("project").seed)
        except ValueError as exc:
            raise AnimreconError(f"{kp_path}: cannot calibrate: {exc}") from None
        failed.update(sol.failed)
        gauge = sol.pair
        how = (f"from keypoints (initial pair {names[gauge[0]]}-{names[gauge[1]]}, best of "
               f"{len(sol.tried)} starts)")
    R, t, X, err, new_focal = sol.R, sol.t, sol.points, sol.errors, sol.focal
    for c, why in sorted(failed.items()):
        note(f"[yellow]warning:[/] {names[c]} cannot be registered: {why}")
    if len(R) < 2:
        raise AnimreconError(f"{kp_path}: fewer than 2 cameras could be calibrated")
    reg = sorted(R)
    if cfg.refine_focal:  # the observations were normalised with the old focal lengths: rescale them
        ratio = focal / new_focal
        intr["K"] = intr["K"].copy()
        intr["K"][:, 0, 0] *= new_focal / focal
        intr["K"][:, 1, 1] *= new_focal / focal
        usable = usable.copy()
        usable[:, 2:4] *= ratio[usable[:, 0].astype(int), None]
        focal = new_focal
    units = "baseline"
    if cfg.scale_keypoints:
        if len(cfg.scale_keypoints) != 2 or any(k not in kp_names for k in cfg.scale_keypoints) or cfg.scale_length <= 0:
            raise AnimreconError(f"{project.config_file}: calibrate.scale_keypoints must name two keypoints of "
                                 f"{kp_path.name} and calibrate.scale_length be positive")
        a, b = (kp_names.index(k) for k in cfg.scale_keypoints)
        allf = np.arange(T)
        rows = observations(xy[:, :, [a, b]], conf[:, :, [a, b]], intr["K"], intr["dist"], allf, cfg.min_confidence)
        Xab = sfm.triangulate({c: R[c] for c in reg}, {c: t[c] for c in reg}, rows[np.isin(rows[:, 0], reg)], 2 * T)
        d = np.linalg.norm(Xab[0::2] - Xab[1::2], axis=1)
        measured = float(np.nanmedian(d))
        if not np.isfinite(measured) or measured <= 0:
            raise AnimreconError(f"{kp_path}: keypoints {cfg.scale_keypoints} are never triangulated together; "
                                 "cannot set the scale")
        s = cfg.scale_length / measured
        t = {c: t[c] * s for c in reg}
        X = X * s
        units = cfg.units
    from animrecon.stages.triangulate import resolve_segments

    tcfg = project.config("triangulate")
    segments, seg_source = resolve_segments(project, tcfg.segments, kp_names, project.path("template.h5"),
                                            tcfg.skeleton, tcfg.rigid)
    gate = quality_gate(xy, conf, noise, intr, reg, R, t, cfg, segments)
    cam_err = {}
    for c in range(C):
        m = usable[:, 0] == c
        e = err[m] if c in R else np.array([])
        e = e[np.isfinite(e)]
        g = gate["cameras"].get(c, {})
        cam_err[names[c]] = {"registered": c in R, "detections": int(counts[c]),
                             "ba_median_px": float(np.median(e)) if len(e) else float("nan"),
                             "why_not": failed.get(c, ""), **g}
    used = len(frames) / T
    bad = [names[c] for c in reg if not gate["cameras"][c]["consistent"]]
    summary = (f"{len(frames)} of {T} frames calibrated ({used:.0%} of the recording, calibrate.max_frames = "
               f"{cfg.max_frames}); RANSAC threshold {thresholds['threshold_px']:.2f} px, bundle adjustment "
               f"{thresholds['ba_threshold_px']:.2f} px; the quality gate triangulated {gate['frames']} frames' "
               f"detections, noise from {gate['noise_from']}")
    if bad:
        why = "; ".join(f"{n}: median {cam_err[n]['median_px']:.1f} px, {cam_err[n]['inlier_share']:.0%} within "
                        f"{cam_err[n]['inlier_px']:.1f} px" for n in bad)
        message = (f"the calibration is not consistent with the detections of {', '.join(bad)} ({why}): these "
                   "poses disagree with the other cameras' (or all do); start from a known calibration (--init or "
                   "calibrate.init), give more frames or cameras, or set calibrate.quality_gate: warn to keep it")
        if cfg.quality_gate == "fail":
            raise AnimreconError(f"{kp_path}: {message}")
        warn(message)
    spread = gate["segment_spread"]
    if segments:
        summary += (f"; limb lengths vary by {spread:.0%} over the frames (median of {len(segments)} segments, "
                    f"{seg_source})")
    else:
        summary += "; no segments to check limb lengths on (set triangulate.skeleton or triangulate.segments)"
    if spread > cfg.max_segment_spread:
        message = (f"triangulated with this calibration, the lengths of {len(segments)} rigid segments ({seg_source}) "
                   f"vary by {spread:.0%} over the frames (calibrate.max_segment_spread {cfg.max_segment_spread:.0%}), "
                   "where a body's stay fixed: the poses are wrong, or the cameras do not all see the same animal "
                   "(a bystander taken for it in some); check the keypoints per camera, or start from a known "
                   "calibration (--init)")
        if cfg.quality_gate == "fail":
            raise AnimreconError(f"{kp_path}: {message}")
        warn(message)
    sel = [names[c] for c in reg]
    Rm, tm = np.stack([R[c] for c in reg]), np.stack([t[c] for c in reg])
    cams = {"names": sel, "image_size": intr["image_size"][reg], "K": intr["K"][reg], "dist": intr["dist"][reg],
            "R": Rm, "t": tm}
    write_artifact(out, "animrecon.cameras", {**cams, "names": np.array(sel, dtype=object)}, units=units,
                   config=text, inputs=inputs, stage_key=key,
                   attrs={"method": how, "world": "given" if cfg.init else "keypoints"})
    toml = out.with_name("calibration.toml") if out.name == "cameras.h5" else out.with_suffix(".toml")
    write_calibration_toml(toml, cams, {"units": units, "method": how})
    reports = project.path("reports")
    with atomic_path(reports / "calibration.json") as tmp:
        tmp.write_text(json.dumps({"method": how, "intrinsics": intr_source, "units": units, "summary": summary,
                                   "segment_spread": spread, "segments_from": seg_source if segments else "",
                                   "frames_used": len(frames), "frames": T, "cameras": cam_err}, indent=2) + "\n")
    layout_png(reports / "calibration.png", Rm, tm, sel, X, cam_err, units)
    table = Table(title=f"calibrate: {how}; intrinsics from {intr_source}")
    for col in ("camera", "detections", "noise px", "median px", "90% px", "consistent", "angle deg", "status"):
        table.add_column(col)
    for n, e in cam_err.items():
        if not e["registered"]:
            table.add_row(n, str(e["detections"]), "", "", "", "", "", f"not registered: {e['why_not']}")
            continue
        table.add_row(n, str(e["detections"]), f"{e['noise_px']:.2f}", f"{e['median_px']:.2f}", f"{e['p90_px']:.2f}",
                      f"{e['inlier_share']:.0%}", f"{e['angle_deg']:.1f}",
                      "ok" if e["consistent"] else "[bold red]INCONSISTENT[/]")
    stdout.print(table)
    note(summary)
    wrote(f"{out}, {toml.name}, reports/calibration.json, "
         f"reports/calibration.png ({len(reg)} of {C} cameras, units: {units})")
    return out

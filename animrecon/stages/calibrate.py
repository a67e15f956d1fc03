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

from animrecon.console import note, warn, wrote
from animrecon.core import sfm
from animrecon.core.quality import calibration_gate, detection_noise
from animrecon.core.sampling import evenly_spaced
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact, write_artifact
from animrecon.io.calibration_toml import read_calibration_toml, write_calibration_toml
from animrecon.io.cameras import intrinsics_for
from animrecon.project import Project, writes
from animrecon.reports.calibrate import layout_png, print_table, summary_text


def solve(project: Project, cfg, inputs: dict, kp_path: Path, names: list[str], usable: np.ndarray,
          failed: dict[int, str], n_points: int, focal: np.ndarray, thresholds: dict) -> tuple[sfm.Calibration, str]:
    """The cameras' poses from the confident observations ``usable``: the ``--init`` calibration
    refined, or structure from motion from keypoints alone; and how they were made."""
    adjust = {"kernel": cfg.kernel, "iterations": cfg.ba_iterations, "refine_focal": cfg.refine_focal}
    if cfg.init:
        from animrecon.io.cameras import match_cameras

        given, _ = read_calibration_toml(inputs["init"])
        idx, said = match_cameras(names, list(given["names"]), kp_path.name, str(inputs["init"]))
        if said:
            note(f"cameras matched to {inputs['init'].name}: {', '.join(said)}")
        keep = [(c, i) for c, i in enumerate(idx) if c not in failed]
        try:
            sol = sfm.refine({c: given["R"][i] for c, i in keep}, {c: given["t"][i] for c, i in keep}, usable,
                             n_points, focal, threshold_px=thresholds["ba_threshold_px"], **adjust)
        except ValueError as exc:
            raise AnimreconError(f"{kp_path}: {exc}") from None
        return sol, f"refined from {inputs['init'].name}"
    try:
        sol = sfm.multistart(usable, len(names), n_points, focal, threshold_px=thresholds["threshold_px"],
                             min_matches=cfg.min_matches, starts=cfg.starts,
                             ba_threshold_px=thresholds["ba_threshold_px"], ba_iterations=cfg.ba_iterations,
                             kernel=cfg.kernel, refine_focal=cfg.refine_focal, seed=project.config("project").seed)
    except ValueError as exc:
        raise AnimreconError(f"{kp_path}: cannot calibrate: {exc}") from None
    a, b = sol.pair
    return sol, f"from keypoints (initial pair {names[a]}-{names[b]}, best of {len(sol.tried)} starts)"


def handed(project: Project, cfg, sol: sfm.Calibration, how: str, kp, kp_path: Path, usable: np.ndarray,
           focal: np.ndarray, thresholds: dict) -> tuple[sfm.Calibration, str]:
    """The solution with the animal's left on its left: checked against the template's keypoints
    (template.h5 in the project, when there), and replaced by its depth-reversed twin when it is
    the mirror image (:func:`core.sfm.right_handed`); fails (or warns) when the twin is no better."""
    path = project.path("template.h5")
    if cfg.init or not path.exists():
        return sol, how
    import torch

    from animrecon.io.template import read_template

    tmpl, names = read_template(path, dtype=torch.float64), kp.names("keypoint_names")
    rest = (tmpl.keypoint_map.to_dense() @ tmpl.vertices).numpy()
    ref = np.array([rest[tmpl.keypoint_names.index(n)] if n in tmpl.keypoint_names else [np.nan] * 3 for n in names])
    sol, verdict = sfm.right_handed(sol, usable, focal, ref, len(names), threshold_px=thresholds["ba_threshold_px"],
                                    kernel=cfg.kernel, iterations=cfg.ba_iterations)
    if verdict == "reversed":
        note("[yellow]note:[/] the first solution was the animal's mirror image (left and right swapped against "
             f"{path.name}: the views are too distant and narrow to tell near from far); took its depth-reversed twin")
        return sol, how + ", depth-reversed"
    if verdict == "mirrored":
        message = (f"the calibrated keypoints are the mirror image of {path.name}'s (left and right swapped), and the "
                   "depth-reversed solution fits no better: check the keypoints' left/right names, or start from a "
                   "known calibration (--init)")
        if cfg.quality_gate == "fail":
            raise AnimreconError(f"{kp_path}: {message}")
        warn(message)
    return sol, how


def scale_pair(project: Project, cfg, kp_names: list[str], kp_path: Path) -> tuple[int, int] | None:
    """The indices of ``calibrate.scale_keypoints`` in the keypoints (None when unset)."""
    if not cfg.scale_keypoints:
        return None
    if len(cfg.scale_keypoints) != 2 or any(k not in kp_names for k in cfg.scale_keypoints) or cfg.scale_length <= 0:
        raise AnimreconError(f"{project.config_file}: calibrate.scale_keypoints must name two keypoints of "
                             f"{kp_path.name} and calibrate.scale_length be positive")
    a, b = (kp_names.index(k) for k in cfg.scale_keypoints)
    return a, b


def metric_scale(project: Project, cfg, sol: sfm.Calibration, kp, kp_path: Path, intr: dict) -> tuple[sfm.Calibration, str]:
    """The calibration in ``calibrate.units`` when two keypoints' distance is known
    (``calibrate.scale_keypoints``, ``scale_length``: the median over the frames both are
    triangulated in); else as it is, in baselines."""
    pair = scale_pair(project, cfg, kp.names("keypoint_names"), kp_path)
    if pair is None:
        return sol, "baseline"
    (a, b), xy, conf = pair, kp["keypoints"], kp["confidence"]
    T, reg = xy.shape[1], sorted(sol.R)
    rows = sfm.observations(xy[:, :, [a, b]], conf[:, :, [a, b]], intr["K"], intr["dist"], np.arange(T), cfg.min_confidence)
    Xab = sfm.triangulate(sol.R, sol.t, rows[np.isin(rows[:, 0], reg)], 2 * T)
    measured = float(np.nanmedian(np.linalg.norm(Xab[0::2] - Xab[1::2], axis=1)))
    if not np.isfinite(measured) or measured <= 0:
        raise AnimreconError(f"{kp_path}: keypoints {cfg.scale_keypoints} are never triangulated together; "
                             "cannot set the scale")
    return sfm.scaled(sol, cfg.scale_length / measured), cfg.units


def check(project: Project, cfg, sol: sfm.Calibration, kp, kp_path: Path, intr: dict, noise: np.ndarray,
          usable: np.ndarray, counts: np.ndarray, failed: dict[int, str]) -> tuple[dict, dict]:
    """The quality gate (:func:`core.quality.calibration_gate`) and the limb-length check run on the result:
    per camera its figures (name -> dict), and the gate's summary (``segment_spread``,
    ``segments_from``, ``segments``); fails, or warns with ``calibrate.quality_gate: warn``."""
    from animrecon.stages.triangulate import resolve_segments

    names, kp_names = kp.names("camera_names"), kp.names("keypoint_names")
    reg = sorted(sol.R)
    tcfg = project.config("triangulate")
    segments, seg_source = resolve_segments(project, tcfg.segments, kp_names, project.path("template.h5"),
                                            tcfg.skeleton, tcfg.rigid)
    gate = calibration_gate(kp["keypoints"], kp["confidence"], noise, intr["K"], intr["dist"], reg, sol.R, sol.t,
                            frames=cfg.gate_frames, min_confidence=cfg.min_confidence,
                            noise_factor=cfg.gate_noise_factor, segments=segments)
    cam_err = {}
    for c, name in enumerate(names):
        e = sol.errors[usable[:, 0] == c] if c in sol.R else np.array([])
        e = e[np.isfinite(e)]
        cam_err[name] = {"registered": c in sol.R, "detections": int(counts[c]),
                         "ba_median_px": float(np.median(e)) if len(e) else float("nan"),
                         "why_not": failed.get(c, ""), **gate["cameras"].get(c, {})}

    def fail_or_warn(message: str) -> None:
        if cfg.quality_gate == "fail":
            raise AnimreconError(f"{kp_path}: {message}")
        warn(message)

    bad = [names[c] for c in reg if not gate["cameras"][c]["consistent"]]
    if bad:
        why = "; ".join(f"{n}: median {cam_err[n]['median_px']:.1f} px, {cam_err[n]['inlier_share']:.0%} within "
                        f"{cam_err[n]['inlier_px']:.1f} px" for n in bad)
        fail_or_warn(f"the calibration is not consistent with the detections of {', '.join(bad)} ({why}): these "
                     "poses disagree with the other cameras' (or all do); start from a known calibration (--init or "
                     "calibrate.init), give more frames or cameras, or set calibrate.quality_gate: warn to keep it")
    spread = gate["segment_spread"]
    if spread > cfg.max_segment_spread:
        fail_or_warn(f"triangulated with this calibration, the lengths of {len(segments)} rigid segments ({seg_source}) "
                     f"vary by {spread:.0%} over the frames (calibrate.max_segment_spread {cfg.max_segment_spread:.0%}), "
                     "where a body's stay fixed: the poses are wrong, or the cameras do not all see the same animal "
                     "(a bystander taken for it in some); check the keypoints per camera, or start from a known "
                     "calibration (--init)")
    return cam_err, {"frames": gate["frames"], "noise_from": gate["noise_from"], "segment_spread": spread,
                     "segments": len(segments), "segments_from": seg_source if segments else ""}


@writes
def run(project: Project, keypoints: Path = Path("keypoints2d.h5"), out: Path = Path("cameras.h5"),
        init: Path | None = None, intrinsics: Path | None = None) -> Path | None:
    """Reads the 2D ``keypoints`` and the intrinsics (``intrinsics`` / ``calibrate.intrinsics``,
    or board images; ``init`` to refine a calibration); writes ``out``
    (``animrecon.cameras``), ``calibration.toml`` beside it and ``reports/calibration.json``
    / ``.png``; fails (or warns) when the quality gate does. None when up to date."""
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
    if project.path("template.h5").exists():  # its limbs' lengths and its handedness check the result
        inputs["template"] = project.path("template.h5")
    text = project.config_text(cfg)
    key = project.start_stage("calibrate", text, inputs, [out])
    if key is None:
        return None
    kp = read_artifact(kp_path, "animrecon.keypoints2d")
    names = kp.names("camera_names")
    xy, conf = kp["keypoints"], kp["confidence"]
    C, T, Kp, _ = xy.shape
    if C < 2:
        raise AnimreconError(f"{kp_path}: {C} camera; calibration needs at least 2")
    scale_pair(project, cfg, kp.names("keypoint_names"), kp_path)  # a typo fails before the solve
    intr, intr_source, told = intrinsics_for(cfg, names, project.path)
    for line in told:
        note(line)
    focal = (intr["K"][:, 0, 0] + intr["K"][:, 1, 1]) / 2
    frames = evenly_spaced(T, cfg.max_frames)
    obs = sfm.observations(xy, conf, intr["K"], intr["dist"], frames, cfg.min_confidence)
    counts = np.bincount(obs[:, 0].astype(int), minlength=C)
    failed: dict[int, str] = {c: f"only {counts[c]} confident detections (need {cfg.min_matches})"
                              for c in range(C) if counts[c] < cfg.min_matches}
    usable = obs[~np.isin(obs[:, 0], list(failed))]
    noise = detection_noise(xy, conf, kp["frames"] if "frames" in kp else None, cfg.min_confidence)
    thresholds = sfm.thresholds(noise, cfg.threshold_px, cfg.ba_threshold_px)
    sol, how = solve(project, cfg, inputs, kp_path, names, usable, failed, T * Kp, focal, thresholds)
    sol, how = handed(project, cfg, sol, how, kp, kp_path, usable, focal, thresholds)
    failed.update(sol.failed)
    for c, why in sorted(failed.items()):
        note(f"[yellow]warning:[/] {names[c]} cannot be registered: {why}")
    if len(sol.R) < 2:
        raise AnimreconError(f"{kp_path}: fewer than 2 cameras could be calibrated")
    if cfg.refine_focal:  # the observations were normalised with the old focal lengths: rescale them
        intr["K"], usable = sfm.with_focal(intr["K"], usable, focal, sol.focal)
    sol, units = metric_scale(project, cfg, sol, kp, kp_path, intr)
    cam_err, gate = check(project, cfg, sol, kp, kp_path, intr, noise, usable, counts, failed)
    summary = summary_text(len(frames), T, cfg.max_frames, thresholds, gate)
    reg = sorted(sol.R)
    sel = [names[c] for c in reg]
    Rm, tm = np.stack([sol.R[c] for c in reg]), np.stack([sol.t[c] for c in reg])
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
                                   "segment_spread": gate["segment_spread"], "segments_from": gate["segments_from"],
                                   "frames_used": len(frames), "frames": T, "cameras": cam_err}, indent=2) + "\n")
    layout_png(reports / "calibration.png", Rm, tm, sel, sol.points, cam_err, units)
    print_table(f"calibrate: {how}; intrinsics from {intr_source}", cam_err)
    note(summary)
    wrote(f"{out}, {toml.name}, reports/calibration.json, "
         f"reports/calibration.png ({len(reg)} of {C} cameras, units: {units})")
    return out

"""Scores of a result against a reference, by the kind of artifact (the metrics ``animrecon
evaluate`` reports): 3D keypoints and poses, joint angles, cameras, masks, tracked
coordinates, body measurements. Each takes the two artifacts (or files) as read and returns a
JSON-able dict; what a stage does with them is :mod:`animrecon.stages.evaluate`'s business."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from animrecon.console import note
from animrecon.core import metrics as M
from animrecon.errors import AnimreconError
from animrecon.io.artifact import Artifact, read_header


def matched_keypoints(pred: Artifact, gt: Artifact) -> tuple[list[str], np.ndarray, np.ndarray]:
    names_p, names_g = pred.names("keypoint_names"), gt.names("keypoint_names")
    shared = [n for n in names_g if n in set(names_p)]
    if not shared:
        raise AnimreconError(f"{pred.path}: no keypoint names in common with {gt.path}")
    kp, kg = pred["keypoints"], gt["keypoints"]
    if kp.shape[0] > kg.shape[0]:
        raise AnimreconError(f"{pred.path}: dataset 'keypoints' has {kp.shape[0]} frames, "
                             f"{gt.path} has {kg.shape[0]}")
    if kp.shape[0] < kg.shape[0]:  # e.g. `fit --max-frames`: the first frames of the recording
        note(f"{pred.path.name}: {kp.shape[0]} frames, scored against the first {kp.shape[0]} of {gt.path.name}")
        kg = kg[:kp.shape[0]]
    ip = [names_p.index(n) for n in shared]
    ig = [names_g.index(n) for n in shared]
    return shared, kp[:, ip], kg[:, ig]


def world_frame(art: Artifact) -> str:
    """How the prediction's world frame was fixed: ``keypoints`` when its cameras (its own, or
    those its ``cameras`` input records, followed back a few steps) were calibrated from
    keypoints alone (an arbitrary frame), ``given`` when they came from a calibration file,
    ``unknown`` when the record does not say."""
    attrs, inputs, here = art.attrs, art.inputs, art.path.parent
    for _ in range(4):
        if attrs.get("world"):
            return str(attrs["world"])
        if str(attrs.get("method", "")).startswith("from keypoints"):  # cameras.h5 written before `world`
            return "keypoints"
        recorded = inputs.get("cameras", {}).get("path")
        path = next((c for c in ([Path(recorded), here / Path(recorded).name] if recorded else []) if c.is_file()), None)
        if path is None:
            break
        if path.suffix.lower() == ".toml":  # a calibration file read as it is
            return "given"
        try:
            _, _, attrs = read_header(path)
        except (AnimreconError, OSError):
            break
        inputs, here = json.loads(attrs.get("inputs") or "{}"), path.parent
    return "unknown"


def point_metrics(pred: Artifact, gt: Artifact, threshold: float) -> dict:
    names, kp, kg = matched_keypoints(pred, gt)
    per_kp = M.keypoint_errors(kp, kg)
    aligned = M.sequence_align(kp, kg)
    world = world_frame(pred)
    headline = ({"alignment": "one similarity for the sequence", "mpjpe": M.mpjpe(aligned, kg),
                 "pck": M.pck(aligned, kg, threshold)} if world == "keypoints" else
                {"alignment": "none (raw world frame)", "mpjpe": M.mpjpe(kp, kg), "pck": M.pck(kp, kg, threshold)})
    return {
        "world": world,
        "headline": headline,
        "keypoints_matched": len(names),
        "mpjpe": M.mpjpe(kp, kg), "pa_mpjpe": M.pa_mpjpe(kp, kg),
        "pck": {"threshold": threshold, "value": M.pck(kp, kg, threshold)},
        "sequence_aligned": {"mpjpe": M.mpjpe(aligned, kg), "pck": M.pck(aligned, kg, threshold)},
        "per_keypoint_mpjpe": {n: M.nanmean(per_kp[:, i]) for i, n in enumerate(names)},
    }


def angle_metrics(pred: Artifact, gt: Artifact, template, margins_deg: list[float]) -> dict:
    bones = pred.names("bone_names")
    if bones != gt.names("bone_names"):
        raise AnimreconError(f"{pred.path}: bone names differ from those of {gt.path}")
    if pred["theta"].shape[1:] != gt["theta"].shape[1:]:
        raise AnimreconError(f"{pred.path}: dataset 'theta' has shape {pred['theta'].shape}, "
                             f"{gt.path} has {gt['theta'].shape}")
    mine, theirs = _paired_rows(pred, gt)
    r = M.pearson(pred["theta"][mine], gt["theta"][theirs])  # (B, 3)
    per_joint = {b: M.nanmean(r[i]) for i, b in enumerate(bones)}
    result = {"pearson_mean": M.nanmean(r), "per_joint_pearson": per_joint}
    if template is not None:
        if template.bone_names != bones:
            raise AnimreconError(f"template bone names differ from those of {pred.path}")
        rates = M.joint_violation_rates(pred["theta"], template.joint_limits, np.deg2rad(margins_deg))
        result["violation_rate"] = {f"{m:g}deg": {"mean": float(rates[i].mean()),
                                                  "per_joint": dict(zip(bones, rates[i].tolist()))}
                                    for i, m in enumerate(margins_deg)}
        result["bilateral"] = M.bilateral_discrepancy(pred["joints"], template.bone_pairs, template.parents)
    if "joints" in pred and "joints" in gt and pred["joints"].shape[1:] == gt["joints"].shape[1:]:
        pj, gj = pred["joints"][mine], gt["joints"][theirs]
        # the template's joints after one similarity for the sequence, and their jitter (4D-Animal's)
        result["joints"] = {"mpjpe_sequence_aligned": M.mpjpe(M.sequence_align(pj, gj), gj),
                            "acceleration_error": M.acceleration_error(pj, gj)}
    return result


def _paired_rows(pred: Artifact, gt: Artifact) -> tuple[np.ndarray, np.ndarray]:
    """(the prediction's rows, the truth's rows) of the frames both have: by frame number
    where both record them, by the prediction's frame numbers as truth rows when only it
    does, else the first T of each. An error when they share no frame."""
    T, G = len(pred["theta"]), len(gt["theta"])
    if "frames" in pred and "frames" in gt:
        pos = {int(f): i for i, f in enumerate(gt["frames"])}
        pairs = [(i, pos[int(f)]) for i, f in enumerate(pred["frames"]) if int(f) in pos]
    elif "frames" in pred:
        pairs = [(i, int(f)) for i, f in enumerate(pred["frames"]) if 0 <= int(f) < G]
    elif T <= G:
        pairs = [(i, i) for i in range(T)]
    else:
        raise AnimreconError(f"{pred.path}: {T} frames, {gt.path} has {G} (and neither records frame numbers)")
    if len(pairs) < 2:
        raise AnimreconError(f"{pred.path}: {len(pairs)} of its {T} frames are in {gt.path} (need 2 to compare poses)")
    mine, theirs = (np.array(c, np.int64) for c in zip(*pairs))
    return mine, theirs


def camera_metrics(pred: Artifact, gt: Artifact, n_points: int, points=None) -> dict:
    names_p, names_g = pred.names("names"), gt.names("names")
    if sorted(names_p) != sorted(names_g):
        raise AnimreconError(f"{pred.path}: cameras {names_p} differ from {gt.path}'s {names_g}")
    order = [names_p.index(n) for n in names_g]
    p = {k: pred[k][order] for k in ("K", "dist", "R", "t")}
    g = {k: gt[k] for k in ("K", "dist", "R", "t")}
    res = M.camera_errors(p, g, points=points, n_points=n_points)
    res["cameras"] = names_g
    return res


def _shared(pred: Artifact, gt: Artifact, frames_key: str) -> tuple[list[str], list[int]]:
    """The cameras (by name) and frames (by number) two per-camera image artifacts share."""
    cams = [c for c in gt.names("camera_names") if c in pred.names("camera_names")]
    fp = set(pred[frames_key].tolist())
    frames = [f for f in gt[frames_key].tolist() if f in fp]
    if not cams or not frames:
        raise AnimreconError(f"{pred.path}: no {'cameras' if not cams else 'frames'} in common with {gt.path}")
    return cams, frames


def _take(art: Artifact, key: str, frames_key: str, cams: list[str], frames: list[int]) -> np.ndarray:
    names, fr = art.names("camera_names"), art[frames_key].tolist()
    return np.asarray(art[key])[[names.index(c) for c in cams]][:, [fr.index(f) for f in frames]]


def _split(pred: Artifact, frames: list[int], score) -> dict:
    """``score(rows)`` over all ``frames``, and, when the prediction held frames out of its
    fit (attribute ``held_out_frames``), over those and over the fitted ones apart."""
    out = {**score(list(range(len(frames))))}
    held = set(int(f) for f in pred.json_attr("held_out_frames", []))
    if held:
        rows = [i for i, f in enumerate(frames) if f in held]
        out["held_out"] = {**score(rows), "frames": len(rows)} if rows else {"frames": 0}
        rest = [i for i, f in enumerate(frames) if f not in held]
        out["fitted"] = {**score(rest), "frames": len(rest)} if rest else {"frames": 0}
    return out


def mask_metrics(pred: Artifact, gt: Artifact) -> dict:
    """Mask IoU over the cameras (by name) and frames (by number) the two artifacts share;
    held-out and fitted frames apart too (:func:`_split`)."""
    cams, frames = _shared(pred, gt, "frames")
    if pred["masks"].shape[-2:] != gt["masks"].shape[-2:]:
        raise AnimreconError(f"{pred.path}: masks are {pred['masks'].shape[-1]}x{pred['masks'].shape[-2]}, "
                             f"{gt.path}'s {gt['masks'].shape[-1]}x{gt['masks'].shape[-2]}")
    p, g = _take(pred, "masks", "frames", cams, frames), _take(gt, "masks", "frames", cams, frames)
    res = _split(pred, frames, lambda rows: M.mask_iou(p[:, rows], g[:, rows]))
    return {**res, "cameras": cams, "frames": len(frames)}


def frame_metrics(pred: Artifact, gt: Artifact) -> dict:
    """PSNR and SSIM of rendered against recorded frames over the cameras and frames they
    share, the recorded ones resized to the rendered size (area averaging); held-out and fitted
    frames apart too (:func:`_split`)."""
    import cv2

    cams, frames = _shared(pred, gt, "frame_index")
    p = _take(pred, "frames", "frame_index", cams, frames).astype(np.float64) / 255
    g = _take(gt, "frames", "frame_index", cams, frames)
    h, w = p.shape[2:4]
    if g.shape[2:4] != (h, w):
        g = np.stack([[cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in cam] for cam in g])
    g = g.astype(np.float64) / 255

    def score(rows):
        s = M.image_scores(p[:, rows], g[:, rows])
        return {"psnr": s["psnr"], "ssim": s["ssim"]}

    return {**_split(pred, frames, score), "cameras": cams, "frames": len(frames), "size": [w, h]}


def coordinates_of(art: Artifact) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, values (T, D) in radians / world units, angular (D,)) of a track artifact, or of
    a pose's root rotation, translation and theta components as a template rig names them."""
    if art.schema.name == "animrecon.track":
        return art.names("dof_names"), art["q"], art["angular"].astype(bool)
    from animrecon.models.rig import template_angular, template_coordinate_names

    names = template_coordinate_names(art.names("bone_names"))
    T = len(art["theta"])
    values = np.concatenate([art["rotation"], art["translation"], art["theta"].reshape(T, -1)], 1)
    return names, values, template_angular(names)


def track_metrics(pred: Artifact, gt: Artifact | Path) -> dict:
    """Per-coordinate RMSE and Pearson r over the coordinates the prediction tracked, against
    a pose or track artifact or an OpenSim ``.mot`` (e.g. inverse kinematics; its angles are
    those the prediction has as angles)."""
    names_p, vp, ang = coordinates_of(pred)
    if isinstance(gt, Path):
        from animrecon.io.opensim import read_mot

        names_g, vg, degrees = read_mot(gt)
        gt_path = gt
    else:
        names_g, vg, _ = coordinates_of(gt)
        degrees, gt_path = False, gt.path
    tracked = pred["tracked"].astype(bool) if "tracked" in pred else np.ones(len(names_p), bool)
    shared = [n for i, n in enumerate(names_p) if tracked[i] and n in set(names_g)]
    if not shared:
        raise AnimreconError(f"{pred.path}: no tracked coordinate is named in {gt_path}")
    T = min(len(vp), len(vg))
    ip, ig = [names_p.index(n) for n in shared], [names_g.index(n) for n in shared]
    angular = ang[ip]
    a, b = vp[:T, ip], vg[:T, ig] * np.where(angular & degrees, np.pi / 180, 1.0)
    scale = np.where(angular, 180 / np.pi, 1.0)
    rmse = np.sqrt(np.mean(((a - b) * scale) ** 2, axis=0))
    r = M.pearson(a, b).numpy()
    per = {n: {"rmse": float(rmse[i]), "pearson": float(r[i]), "unit": "deg" if angular[i] else "world"}
           for i, n in enumerate(shared)}
    moving = angular & (np.ptp(b, axis=0) > np.deg2rad(1))  # correlation means little for still joints
    return {"coordinates": len(shared), "frames": T, "per_coordinate": per,
            "rmse_deg_mean": float(rmse[angular].mean()) if angular.any() else None,
            "rmse_deg_median": float(np.median(rmse[angular])) if angular.any() else None,
            "pearson_mean_moving": float(np.nanmean(r[moving])) if moving.any() else None,
            "moving": int(moving.sum())}


def measurement_metrics(pred_path: Path, gt_path: Path) -> dict:
    """MAE and MAPE per measurement (and overall) over the subjects and measurements that the
    prediction and the truth both name."""
    from animrecon.io.measurements import read_measurements

    sp, np_, vp = read_measurements(pred_path)
    sg, ng, vg = read_measurements(gt_path)
    subjects = [s for s in sp if s in set(sg)]
    names = [n for n in np_ if n in set(ng)]
    if not subjects:
        raise AnimreconError(f"{pred_path}: no subject in common with {gt_path} ({', '.join(sp[:3])} vs "
                             f"{', '.join(sg[:3])}); name them alike (measure --subject)")
    if not names:
        raise AnimreconError(f"{pred_path}: no measurement names in common with {gt_path}")
    take = lambda v, s_all, n_all: v[np.ix_([s_all.index(s) for s in subjects], [n_all.index(n) for n in names])]  # noqa: E731
    p, g = take(vp, sp, np_), take(vg, sg, ng)
    errs = M.measurement_errors(p, g)
    per = {n: {"mae": errs["mae"][i], "mape": errs["mape"][i]} for i, n in enumerate(names)}
    return {"subjects": subjects, "per_measurement": per, "mape_mean": float(np.nanmean(errs["mape"])),
            "mae_mean": float(np.nanmean(errs["mae"])), "values": {"pred": p.tolist(), "gt": g.tolist()}}

"""``animrecon evaluate``: score a predicted artifact against ground truth.

Which metrics are computed follows from the two artifacts' schemas:

- pose or keypoints3d vs pose or keypoints3d: MPJPE, PA-MPJPE, 3D-PCK (keypoints matched by
  name). Each figure says its alignment: none (the raw world frame), one similarity for the
  whole sequence, or one per frame (PA). The headline follows how the prediction was made:
  when its cameras were calibrated from keypoints alone, its world frame is arbitrary (where,
  which way and, without ``calibrate.scale_keypoints``, how big), so the sequence-aligned
  figures lead and the raw ones are labelled as such. Pose vs pose also joint-angle violation
  rates (needs the template's limits), Pearson correlation of joint-angle trajectories,
  bilateral segment-length discrepancy, and the template joints' sequence-aligned MPJPE and
  acceleration error (jitter);
- masks vs masks: multi-view mask IoU (and on a fit's held-out frames apart);
- frames vs frames (a fit's colour renders against the recording): PSNR and SSIM (held-out
  frames apart too);
- measurements vs measurements (artifacts, or a CSV of manual measurements; see
  :mod:`animrecon.io.measurements`): MAE and MAPE per measurement over the subjects both name,
  and a bar chart ``reports/<pred>_mape.png``;
- cameras vs cameras: rotation, centre and reprojection errors after similarity alignment;
- cameras vs keypoints2d (no ground truth needed): leave-one-camera-out reprojection, each
  camera's detections predicted from the other cameras by plain DLT and by BPST with the
  triangulate-bpst settings, so real recordings can be scored;
- track vs pose (truth) or track vs track (two methods, GHOST Table 1): per-coordinate RMSE
  (degrees for angles) and Pearson correlation of the trajectories, over the coordinates the
  prediction tracked (named alike; a pose's theta gives ``BONE_x/y/z``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon import evaluation as E
from animrecon.console import note, out as stdout, wrote
from animrecon.core import metrics as M
from animrecon.errors import AnimreconError
from animrecon.io.artifact import Artifact, atomic_path, read_artifact
from animrecon.io.template import read_template
from animrecon.project import Project, writes
from animrecon.reports.evaluate import mape_png, summary_rows

POSE_SCHEMAS = ("animrecon.pose", "animrecon.fit")  # posed templates: joint angles too
POINT_SCHEMAS = POSE_SCHEMAS + ("animrecon.keypoints3d", "animrecon.points3d")
SCHEMAS = POINT_SCHEMAS + ("animrecon.cameras", "animrecon.masks", "animrecon.measurements", "animrecon.track",
                           "animrecon.keypoints2d", "animrecon.frames")


def _find_template(project: Project, pred: Artifact, template: Path | None):
    path = project.path(template) if template is not None else pred.input_path("template")
    return None if path is None else read_template(path, dtype=torch.float64)


def evaluate(project: Project, pred_path: Path, gt_path: Path, template: Path | None = None, *,
             pck_threshold: float | None = None) -> dict:
    """All metrics that apply to the two artifacts, as a JSON-able dict."""
    cfg = project.config("evaluate", pck_threshold=pck_threshold)
    if Path(pred_path).suffix.lower() == ".csv" or Path(gt_path).suffix.lower() == ".csv":
        res = E.measurement_metrics(project.path(pred_path), project.path(gt_path))
        h5 = [project.path(x) for x in (pred_path, gt_path) if Path(x).suffix.lower() != ".csv"]
        units = read_artifact(h5[0], "animrecon.measurements").units if h5 else ""
        return {"pred": str(project.path(pred_path)), "gt": str(project.path(gt_path)), "units": units,
                "measurements": res}
    pred = read_artifact(project.path(pred_path), SCHEMAS)
    if Path(gt_path).suffix.lower() == ".mot":
        if pred.schema.name != "animrecon.track":
            raise AnimreconError(f"{pred.path}: a .mot compares with a track artifact (track-gs), not {pred.schema.name}")
        return {"pred": str(pred.path), "gt": str(project.path(gt_path)), "units": pred.units,
                "track": E.track_metrics(pred, project.path(gt_path))}
    gt = read_artifact(project.path(gt_path), SCHEMAS)
    ps, gs = pred.schema.name, gt.schema.name
    if pred.units and gt.units and pred.units != gt.units and ps != "animrecon.cameras" and gs != "animrecon.keypoints2d":
        raise AnimreconError(f"{pred.path}: units '{pred.units}' differ from {gt.path}'s '{gt.units}'")
    result: dict = {"pred": str(pred.path), "gt": str(gt.path), "units": gt.units}
    if ps in POINT_SCHEMAS and gs in POINT_SCHEMAS:
        result["keypoints"] = E.point_metrics(pred, gt, cfg.pck_threshold)
        if ps in POSE_SCHEMAS and gs in POSE_SCHEMAS:
            result["joint_angles"] = E.angle_metrics(pred, gt, _find_template(project, pred, template),
                                                   cfg.violation_deg)
    elif ps == gs == "animrecon.masks":
        result["masks"] = E.mask_metrics(pred, gt)
    elif ps == gs == "animrecon.frames":
        result["frames"] = E.frame_metrics(pred, gt)
    elif ps == gs == "animrecon.measurements":
        result["measurements"] = E.measurement_metrics(pred.path, gt.path)
    elif ps == "animrecon.track" and gs in POSE_SCHEMAS + ("animrecon.track",):
        result["track"] = E.track_metrics(pred, gt)
    elif ps == gs == "animrecon.cameras":
        result["cameras"] = E.camera_metrics(pred, gt, cfg.reprojection_points)
    elif ps == "animrecon.cameras" and gs == "animrecon.keypoints2d":
        result["leave_one_camera_out"] = loo_metrics(project, pred, gt)
    else:
        raise AnimreconError(f"{pred.path}: cannot compare a {ps} artifact with {gt.path} ({gs})")
    return result


def loo_metrics(project: Project, cams: Artifact, kp: Artifact) -> dict:
    """Leave-one-camera-out reprojection (:func:`core.metrics.leave_one_camera_out`) of plain
    DLT and of BPST (the project's triangulate settings, thresholds and lambda_t from the data
    when "auto"), per camera: median and 90th percentile (px)."""
    from animrecon.core import triangulation as tri
    from animrecon.core.quality import median_p90
    from animrecon.io.cameras import match_cameras
    from animrecon.stages.triangulate import robust_settings

    kp_cams = kp.names("camera_names")
    if len(kp_cams) < 3:
        raise AnimreconError(f"{kp.path}: {len(kp_cams)} cameras; leaving one out needs at least 3")
    order, _ = match_cameras(kp_cams, cams.names("names"), kp.path.name, str(cams.path))
    cfg = project.config("triangulate")
    f64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    K, dist, R, t = (f64(cams[k][order]) for k in ("K", "dist", "R", "t"))
    Rt = torch.cat([R, t[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    xn = tri.normalized_observations(f64(kp["keypoints"]), K, dist).permute(1, 2, 0, 3)
    conf = f64(kp["confidence"]).permute(1, 2, 0)
    conf = torch.where((conf >= cfg.min_confidence) & torch.isfinite(xn).all(-1), conf, torch.zeros_like(conf))
    frames = np.asarray(kp["frames"]) if "frames" in kp else np.arange(xn.shape[0])
    size = cams["image_size"][order]

    def dlt(keep, Rt_, f_, x_, c_):
        return tri.dlt(Rt_, x_, (c_ > 0).to(x_.dtype))

    def bpst(keep, Rt_, f_, x_, c_):
        X0, inl, robust = robust_settings(Rt_, f_, x_, c_, cfg, frames, size[keep])
        return tri.bpst(Rt_, f_, x_, c_ * inl.to(c_.dtype), X0, kernel=cfg.kernel, threshold=robust["threshold_px"],
                        lambda_t=robust["lambda_t"], order=cfg.temporal_order, max_iter=cfg.max_iter, frames=frames,
                        max_gap=cfg.max_gap_frames).points

    out = {}
    for name, method in (("dlt", dlt), ("bpst", bpst)):
        errs = M.leave_one_camera_out(Rt, focal, xn, conf, method)
        per_camera = {c: dict(zip(("median_px", "p90_px"), median_p90(e)), detections=len(e))
                      for c, e in zip(kp_cams, errs)}
        median, p90 = median_p90(np.concatenate(errs))
        out[name] = {"per_camera": per_camera, "median_px": median, "p90_px": p90}
    return out


# (prediction, ground truth) pairs evaluated when no artifacts are named: an `animrecon synth`
# project after calibrate, triangulate-bpst, segment-import and fit (whose rendered silhouettes
# are compared with the imported masks)
DEFAULT_PAIRS = ((Path("cameras.h5"), Path("truth/cameras.h5")),
                 (Path("points3d.h5"), Path("truth/keypoints3d.h5")),
                 (Path("fit.h5"), Path("truth/pose.h5")),
                 (Path("fit_masks.h5"), Path("masks.h5")),
                 (Path("fit_frames.h5"), Path("frames.h5")),
                 (Path("measurements.h5"), Path("truth/measurements.h5")))


@writes
def run(project: Project, pred: Path | None = None, gt: Path | None = None, out: Path | None = None,
        template: Path | None = None, pck_threshold: float | None = None) -> dict:
    """Evaluate, write ``out`` (default reports/metrics.json) and print a table. Without
    ``pred`` and ``gt``, every default pair present in the project is evaluated."""
    from rich.table import Table

    if (pred is None) != (gt is None):
        raise AnimreconError("evaluate: give both PRED and GT, or neither (then the project's default pairs)")
    pairs = [(pred, gt)] if pred is not None else [(p, g) for p, g in DEFAULT_PAIRS
                                                   if project.path(p).exists() and project.path(g).exists()]
    if not pairs:
        raise AnimreconError(f"{project.root}: nothing to evaluate: none of "
                             + ", ".join(f"{p} with {g}" for p, g in DEFAULT_PAIRS) + " exist")
    results = []
    for p, g in pairs:
        result = evaluate(project, p, g, template, pck_threshold=pck_threshold)
        table = Table(title=f"{p} vs {g}")
        table.add_column("metric")
        table.add_column("value", justify="right")
        table.add_column("unit")
        for row in summary_rows(result):
            table.add_row(*row)
        stdout.print(table)
        if "measurements" in result:
            png = project.path("reports") / f"{Path(p).stem}_mape.png"
            mape_png(png, result["measurements"], result.get("units") or "")
            note(f"chart: {png}")
        results.append(result)
    final = results[0] if len(results) == 1 else {"pairs": results}
    out = project.path(out or Path("reports") / "metrics.json")
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(final, indent=2, allow_nan=True) + "\n")
    wrote(f"{out}")
    return final

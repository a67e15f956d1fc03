"""Evaluation metrics against ground truth.

Missing values (NaN) are left out of every mean. Distances are in the data's units.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from animrecon.core.cameras import camera_centers, project
from animrecon.core.checks import check_shape
from animrecon.core.procrustes import umeyama
from animrecon.core.rotations import rotation_angle_between
from animrecon.errors import ShapeError


def _t(x, dtype=torch.float64) -> torch.Tensor:
    return torch.as_tensor(x, dtype=dtype)


def keypoint_errors(pred, gt) -> torch.Tensor:
    """Per-keypoint Euclidean errors (..., K); NaN where either side is missing."""
    pred, gt = _t(pred), _t(gt)
    if pred.shape != gt.shape:
        raise ShapeError(f"keypoints: predicted shape {tuple(pred.shape)} differs from ground truth {tuple(gt.shape)}")
    return (pred - gt).norm(dim=-1)


def nanmean(x: torch.Tensor) -> float:
    x = x[torch.isfinite(x)]
    return float(x.mean()) if x.numel() else math.nan


def mpjpe(pred, gt) -> float:
    """Mean per-joint position error over frames and keypoints: (T, K, 3), (T, K, 3)."""
    return nanmean(keypoint_errors(pred, gt))


def procrustes_align(pred, gt) -> torch.Tensor:
    """Align each frame of pred (T, K, 3) to gt by a similarity (scale, rotation,
    translation); frames with fewer than 3 shared keypoints become NaN."""
    pred, gt = _t(pred), _t(gt)
    check_shape("pred", pred, "T K 3")
    out = torch.full_like(pred, math.nan)
    valid = (torch.isfinite(pred).all(-1) & torch.isfinite(gt).all(-1)).sum(-1) >= 3
    if valid.any():
        sim = umeyama(pred[valid], gt[valid])
        out[valid] = sim.apply(torch.nan_to_num(pred[valid])) + 0 * pred[valid]  # keep NaNs
    return out


def sequence_align(pred, gt) -> torch.Tensor:
    """pred (T, K, 3) moved by the one similarity (over all frames) that best fits gt: for
    results in another world frame, e.g. from a self-calibrated rig."""
    pred, gt = _t(pred), _t(gt)
    sim = umeyama(pred.reshape(-1, 3), gt.reshape(-1, 3))
    return sim.apply(torch.nan_to_num(pred.reshape(-1, 3))).reshape(pred.shape) + 0 * pred


def pa_mpjpe(pred, gt) -> float:
    """MPJPE after per-frame similarity Procrustes alignment: (T, K, 3), (T, K, 3)."""
    return mpjpe(procrustes_align(pred, gt), gt)


def pck(pred, gt, threshold: float) -> float:
    """3D-PCK: fraction of valid keypoints within ``threshold`` of the truth."""
    err = keypoint_errors(pred, gt)
    err = err[torch.isfinite(err)]
    return float((err < threshold).to(torch.float64).mean()) if err.numel() else math.nan


def mask_iou(pred, gt) -> dict:
    """Multi-view mask IoU: pred, gt (C, T, H, W), nonzero = inside.

    ``iou``: per frame, intersections over unions pooled across the C views
    (sum_c |P n G| / sum_c |P u G|), averaged over frames whose union is not empty;
    ``per_view``: the IoU of each view pooled over frames.
    """
    p, g = torch.as_tensor(pred) != 0, torch.as_tensor(gt) != 0
    if p.shape != g.shape:
        raise ShapeError(f"masks: predicted shape {tuple(p.shape)} differs from ground truth {tuple(g.shape)}")
    inter = (p & g).flatten(2).sum(-1).to(torch.float64)  # (C, T)
    union = (p | g).flatten(2).sum(-1).to(torch.float64)
    frame_union = union.sum(0)
    ok = frame_union > 0
    iou = float((inter.sum(0)[ok] / frame_union[ok]).mean()) if ok.any() else math.nan
    view_union = union.sum(1)
    per_view = torch.where(view_union > 0, inter.sum(1) / view_union.clamp(min=1), torch.nan)
    return {"iou": iou, "per_view": per_view.tolist()}


def joint_violation_rates(theta, limits, margins_rad) -> torch.Tensor:
    """Fraction of frames in which each joint leaves its limits by more than each margin.

    theta (T, B, 3) axis-angle, limits (B, 3, 2) (lower, upper), margins (M,) radians
    -> rates (M, B). A frame violates joint b when any component of theta_b is below
    ``lower - margin`` or above ``upper + margin``.
    """
    th, lim = _t(theta), _t(limits)
    B = check_shape("theta", th, "T B 3")["B"]
    check_shape("limits", lim, f"{B} 3 2")
    m = _t(margins_rad).reshape(-1, 1, 1, 1)
    out = (th < lim[..., 0] - m) | (th > lim[..., 1] + m)  # (M, T, B, 3)
    return out.any(-1).to(torch.float64).mean(1)


def bilateral_discrepancy(joints, pairs, parents) -> dict:
    """Left/right segment-length discrepancy.

    joints (T, B, 3); pairs (P, 2) bone indices (left, right); parents (B,). The segment of
    bone b runs from its parent's joint to its own. Returns mean absolute difference
    (units) and mean relative difference (|l - r| / mean(l, r)) over frames and pairs.
    """
    J = _t(joints)
    pairs = torch.as_tensor(pairs, dtype=torch.long).reshape(-1, 2)
    parents = torch.as_tensor(parents, dtype=torch.long)
    pairs = pairs[(parents[pairs] >= 0).all(-1)]
    if not len(pairs):
        return {"abs": math.nan, "rel": math.nan}
    seg = (J - J[:, parents.clamp(min=0)]).norm(dim=-1)  # (T, B)
    left, right = seg[:, pairs[:, 0]], seg[:, pairs[:, 1]]
    diff = (left - right).abs()
    mean = (left + right) / 2
    return {"abs": nanmean(diff), "rel": nanmean(diff / mean.clamp(min=1e-12))}


def measurement_errors(pred, gt) -> dict:
    """MAE and MAPE (percent) per measurement: pred, gt (A, M) -> {"mae": (M,), "mape": (M,)}."""
    p, g = _t(pred), _t(gt)
    if p.shape != g.shape:
        raise ShapeError(f"measurements: predicted shape {tuple(p.shape)} differs from ground truth {tuple(g.shape)}")
    err = (p - g).abs()
    ok = torch.isfinite(err)
    n = ok.sum(0).to(torch.float64)
    mae = torch.where(ok, err, 0).sum(0) / n
    rel = torch.where(ok & (g != 0), err / g.abs(), 0)
    mape = 100 * rel.sum(0) / (ok & (g != 0)).sum(0)
    return {"mae": mae.tolist(), "mape": mape.tolist()}


def pearson(pred, gt) -> torch.Tensor:
    """Pearson correlation over time (axis 0) of each series: (T, ...) -> (...);
    NaN where a series is constant or has fewer than 3 shared finite samples."""
    p, g = _t(pred), _t(gt)
    ok = torch.isfinite(p) & torch.isfinite(g)
    n = ok.sum(0)
    p0, g0 = torch.where(ok, p, 0), torch.where(ok, g, 0)
    pm, gm = p0.sum(0) / n.clamp(min=1), g0.sum(0) / n.clamp(min=1)
    dp, dg = torch.where(ok, p - pm, 0), torch.where(ok, g - gm, 0)
    cov = (dp * dg).sum(0)
    sp, sg = (dp * dp).sum(0).sqrt(), (dg * dg).sum(0).sqrt()
    r = cov / (sp * sg)
    bad = (n < 3) | (sp < 1e-12) | (sg < 1e-12)
    return torch.where(bad, torch.nan, r)


def _alignment_points(R: torch.Tensor, t: torch.Tensor, centres_only: bool) -> torch.Tensor:
    """Camera centres (C, 3); unless ``centres_only``, also points one scene length along
    each camera's x and z axes (3C, 3), which fix the similarity for 2 or collinear cameras."""
    c = camera_centers(R, t)
    if centres_only:
        return c
    length = (c - c.mean(0)).norm(dim=-1).mean().clamp(min=1e-12)
    return torch.cat([c, c + length * R[:, 0], c + length * R[:, 2]])


def _collinear(points: torch.Tensor, rel_tol: float = 1e-3) -> bool:
    s = torch.linalg.svdvals(points - points.mean(0))
    return len(points) < 3 or bool(s[1] <= rel_tol * s[0])


def scene_points(R: torch.Tensor, t: torch.Tensor, n: int, seed: int = 0) -> torch.Tensor:
    """``n`` points in a ball around the point nearest all optical axes: (n, 3).

    Radius: a tenth of the mean camera distance to that point.
    """
    c = camera_centers(R, t)
    d = R[:, 2]  # viewing directions in world
    P = torch.eye(3, dtype=R.dtype) - d[:, :, None] * d[:, None, :]
    centre = torch.linalg.lstsq(P.sum(0), (P @ c[..., None]).sum(0)).solution[:, 0]
    radius = 0.1 * (c - centre).norm(dim=-1).mean()
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(n, 3, generator=g, dtype=R.dtype)
    u = u / u.norm(dim=-1, keepdim=True) * torch.rand(n, 1, generator=g, dtype=R.dtype) ** (1 / 3)
    return centre + radius * u


def camera_errors(pred: dict, gt: dict, points: torch.Tensor | None = None, n_points: int = 512) -> dict:
    """Compare cameras after a similarity alignment of ``pred``'s world to ``gt``'s.

    pred, gt: dicts with K (C, 3, 3), dist (C, 5), R (C, 3, 3), t (C, 3) (same camera
    order). The similarity is fitted to the camera centres (Umeyama); for two or collinear
    cameras, points along each camera's axes are added so that it is determined. ``points`` (N, 3) in gt's world, else sampled in front of the
    cameras. Returns rotation error (deg), centre error (gt units) and reprojection error
    (px, of the points seen by both) per camera, and their means.
    """
    p = {k: _t(v) for k, v in pred.items()}
    g = {k: _t(v) for k, v in gt.items()}
    C = check_shape("gt R", g["R"], "C 3 3")["C"]
    check_shape("pred R", p["R"], f"{C} 3 3")
    if C < 2:
        raise ShapeError("camera_errors: needs at least 2 cameras to align the two worlds")
    centres_only = not _collinear(camera_centers(g["R"], g["t"]))
    sim = umeyama(_alignment_points(p["R"], p["t"], centres_only), _alignment_points(g["R"], g["t"], centres_only))
    # x_cam = R X + t with X = Q^T (X' - u) / s, scaled by s:  R' = R Q^T,  t' = s t - R' u
    R_al = p["R"] @ sim.R.T
    t_al = sim.scale * p["t"] - (R_al @ sim.t[:, None])[..., 0]
    rot_deg = torch.rad2deg(rotation_angle_between(R_al, g["R"]))
    centre_err = (camera_centers(R_al, t_al) - camera_centers(g["R"], g["t"])).norm(dim=-1)
    X = scene_points(g["R"], g["t"], n_points) if points is None else _t(points)
    X = X[torch.isfinite(X).all(-1)]
    uv_g = project(X, g["K"][:, None], g["dist"][:, None], g["R"][:, None], g["t"][:, None])
    uv_p = project(X, p["K"][:, None], p["dist"][:, None], R_al[:, None], t_al[:, None])
    depth = (X @ g["R"].transpose(-1, -2) + g["t"][:, None])[..., 2]
    err = torch.where(depth > 0, (uv_g - uv_p).norm(dim=-1), torch.nan)  # (C, N)
    reproj = torch.tensor([nanmean(e) for e in err], dtype=torch.float64)
    return {
        "rotation_deg": rot_deg.tolist(), "center_error": centre_err.tolist(),
        "reprojection_px": reproj.tolist(),
        "mean_rotation_deg": float(rot_deg.mean()), "mean_center_error": float(centre_err.mean()),
        "mean_reprojection_px": nanmean(reproj), "alignment_scale": float(sim.scale),
    }


def leave_one_camera_out(Rt: torch.Tensor, focal: torch.Tensor, xy: torch.Tensor, conf: torch.Tensor,
                         triangulate) -> list[np.ndarray]:
    """Each camera's detections predicted by the others: for camera c, ``triangulate(keep, Rt,
    focal, xy, conf)`` runs on the other cameras only (``keep`` their indices, Rt (C-1, 3, 4),
    xy (..., C-1, 2) normalised, conf (..., C-1)) and the points it returns (..., 3) are
    projected into c. Needs no ground
    truth, so it scores calibration and triangulation on real data. Returns, per camera, the
    pixel errors (N_c,) of its confident detections of points the others triangulated."""
    from animrecon.core.triangulation import reprojection_errors

    C = Rt.shape[0]
    out = []
    for c in range(C):
        keep = [i for i in range(C) if i != c]
        X = triangulate(keep, Rt[keep], focal[keep], xy[..., keep, :], conf[..., keep])
        e = reprojection_errors(Rt[c:c + 1], focal[c:c + 1], torch.nan_to_num(X), xy[..., c:c + 1, :])[..., 0]
        seen = torch.isfinite(xy[..., c, :]).all(-1) & (conf[..., c] > 0) & torch.isfinite(X).all(-1)
        out.append(e[seen].cpu().numpy())
    return out


# --- held-out frames of a monocular fit (4D-Animal's protocol)


def held_out_blocks(n_frames: int, train: int = 15, test: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices split into contiguous blocks of ``train`` fitted frames followed by
    ``test`` held-out ones, repeated over the sequence: (train indices, held-out indices).
    Held-out frames after the last fitted one are fitted: a held-out frame lies between fitted
    ones, so scoring it tests what a fit predicts between frames it saw, not an extrapolation
    past the end (from the truth poses of a walking PIG, the last 5 of 40 frames held at frame
    34's pose score IoU 0.61-0.87)."""
    if train < 1 or test < 0:
        raise ValueError(f"train {train} and test {test}: expected train >= 1, test >= 0")
    held = (np.arange(n_frames) % (train + test)) >= train
    fitted = np.flatnonzero(~held)
    held[fitted[-1] + 1:] = False
    return np.flatnonzero(~held), np.flatnonzero(held)


def image_scores(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """PSNR (dB; inf for identical images) and SSIM (scikit-image's) of rendered against
    observed RGB images (..., H, W, 3) in 0..1, per image and their means; with ``mask``
    (..., H, W), PSNR over the mask's pixels only (SSIM stays whole-image: its windows need
    the neighbourhood)."""
    from skimage.metrics import structural_similarity

    pred, gt = np.asarray(pred, np.float64).reshape(-1, *pred.shape[-3:]), np.asarray(gt, np.float64).reshape(-1, *gt.shape[-3:])
    masks = np.ones(pred.shape[:3], bool) if mask is None else np.asarray(mask, bool).reshape(-1, *mask.shape[-2:])
    psnr, ssim = [], []
    for i in range(len(pred)):
        mse = float(((pred[i] - gt[i])[masks[i]] ** 2).mean()) if masks[i].any() else math.nan
        psnr.append(math.nan if math.isnan(mse) else math.inf if mse == 0 else 10 * math.log10(1.0 / mse))
        ssim.append(float(structural_similarity(gt[i], pred[i], channel_axis=-1, data_range=1.0)))
    return {"psnr": float(np.nanmean(psnr)), "ssim": float(np.mean(ssim)), "psnr_per_image": psnr, "ssim_per_image": ssim}


def acceleration_error(pred, gt) -> float:
    """Temporal jitter: the mean distance between predicted and true joint accelerations
    (second differences over consecutive frames) of sequences (T, J, 3); NaN joints left out."""
    p, g = _t(pred), _t(gt)
    if p.shape != g.shape or p.ndim != 3:
        raise ShapeError(f"acceleration_error: shapes {tuple(p.shape)} and {tuple(g.shape)}; expected equal (T, J, 3)")
    if len(p) < 3:
        return math.nan
    acc = lambda x: x[2:] - 2 * x[1:-1] + x[:-2]  # noqa: E731
    return nanmean(torch.linalg.vector_norm(acc(p) - acc(g), dim=-1))

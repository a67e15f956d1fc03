"""How far a calibration can be trusted, from the detections alone.

Two estimates that do not depend on the calibration being right:

- **detection noise** per camera: the jitter of each 2D track, from second differences over
  consecutive frames (``x_{t+1} - 2 x_t + x_{t-1}`` has variance ``6 sigma^2`` for white
  noise; real motion only adds to it, so this bounds the noise from above). Robust: the
  median absolute value, scaled as for a Gaussian.
- **consistency** per camera: every confident detection triangulated with the calibrated
  cameras (RANSAC-DLT over camera pairs, then its inliers), and its reprojection error in
  each camera: the median, 90th percentile and the share within a few noise levels, over *all*
  detections (not the inliers of the fit), and how wide the triangulation angles are.

A camera whose detections reproject far beyond its noise is not consistent with the others:
its pose (or every pose) is wrong, whatever the optimiser's cost says.

- **segment spread**: a body's limbs keep their length, so the lengths of rigid keypoint
  pairs triangulated with a right calibration vary only by the noise; with wrong poses (or
  a bystander taken for the subject in some cameras) they vary by their own size, even where
  every camera's reprojection looks plausible.
"""

from __future__ import annotations

import numpy as np
import torch

MAD_TO_SIGMA = 1.4826


def median_p90(errors: np.ndarray) -> tuple[float, float]:
    """The median and 90th percentile of pixel errors (N,); NaN for none."""
    if not len(errors):
        return float("nan"), float("nan")
    return float(np.median(errors)), float(np.percentile(errors, 90))


def detection_noise(xy: np.ndarray, conf: np.ndarray, frames: np.ndarray | None = None,
                    min_conf: float = 0.0, min_samples: int = 30) -> np.ndarray:
    """Per-camera noise (C,) in pixels of 2D tracks xy (C, T, K, 2) with confidences (C, T, K),
    from second differences over consecutive frame numbers ``frames`` (T,) (default 0..T-1);
    NaN for a camera with fewer than ``min_samples`` such triples."""
    C, T = xy.shape[:2]
    frames = np.arange(T) if frames is None else np.asarray(frames)
    ok_t = np.flatnonzero((frames[2:] - frames[1:-1] == 1) & (frames[1:-1] - frames[:-2] == 1)) + 1
    out = np.full(C, np.nan)
    if not len(ok_t):
        return out
    good = np.isfinite(xy).all(-1) & (np.nan_to_num(conf) >= max(min_conf, 1e-9))
    for c in range(C):
        d2 = xy[c, ok_t + 1] - 2 * xy[c, ok_t] + xy[c, ok_t - 1]  # (n, K, 2)
        valid = good[c, ok_t + 1] & good[c, ok_t] & good[c, ok_t - 1]
        vals = np.abs(d2[valid]).ravel()
        if len(vals) >= min_samples:
            out[c] = MAD_TO_SIGMA * np.median(vals) / np.sqrt(6.0)
    return out


def camera_consistency(Rt: torch.Tensor, focal: torch.Tensor, xn: torch.Tensor, conf: torch.Tensor,
                       threshold_px: float, inlier_px: np.ndarray) -> dict[str, np.ndarray]:
    """Per-camera reprojection of every detection with the calibrated cameras.

    Rt (C, 3, 4) normalised projections, focal (C,) px; xn (P, C, 2) normalised, undistorted
    observations of P points (NaN: not seen); conf (P, C) (0: not used); ``threshold_px`` the
    RANSAC inlier threshold; ``inlier_px`` (C,) the error under which a detection counts as
    consistent. Returns arrays (C,): checked (detections reprojected), median_px, p90_px, inlier_share, angle_deg
    (median of each point's widest angle between this camera's ray and another inlier ray);
    and the triangulated points (P, 3), NaN where fewer than two cameras agree.
    """
    from animrecon.core.cameras import camera_centers
    from animrecon.core.triangulation import ransac_dlt, reprojection_errors

    C = Rt.shape[0]
    X, inliers = ransac_dlt(Rt, focal, xn, conf, threshold=threshold_px)
    err = reprojection_errors(Rt, focal, torch.nan_to_num(X), xn)  # (P, C), NaN where unseen
    seen = torch.isfinite(xn).all(-1) & (conf > 0) & torch.isfinite(X).all(-1, keepdim=True)
    centres = camera_centers(Rt[:, :, :3], Rt[:, :, 3])  # (C, 3)
    rays = torch.nn.functional.normalize(torch.nan_to_num(X)[:, None] - centres, dim=-1)  # (P, C, 3)
    cosines = torch.einsum("pci,pdi->pcd", rays, rays)
    pair = inliers[:, :, None] & inliers[:, None, :] & ~torch.eye(C, dtype=torch.bool, device=X.device)
    widest = torch.where(pair, torch.arccos(cosines.clamp(-1, 1)), torch.zeros_like(cosines)).amax(-1)  # (P, C)
    out = {k: np.full(C, np.nan) for k in ("checked", "median_px", "p90_px", "inlier_share", "angle_deg")}
    for c in range(C):
        e = err[seen[:, c], c].cpu().numpy()
        e = np.where(np.isfinite(e), e, 1e9)  # behind the camera: as bad as it gets
        out["checked"][c] = len(e)
        out["median_px"][c], out["p90_px"][c] = median_p90(e)
        if len(e):
            out["inlier_share"][c] = float((e < inlier_px[c]).mean())
        a = widest[inliers[:, c] & seen[:, c], c]
        if len(a):
            out["angle_deg"][c] = float(np.degrees(float(a.median())))
    return out, X.cpu().numpy()


def segment_spread(X: np.ndarray, segments: list[tuple[int, int]], min_frames: int = 10) -> np.ndarray:
    """(S,) how much each rigid segment's length varies over frames of points X (T, K, 3):
    the robust coefficient of variation (1.4826 MAD / median); NaN for a segment triangulated
    in fewer than ``min_frames`` frames."""
    out = np.full(len(segments), np.nan)
    for i, (a, b) in enumerate(segments):
        d = np.linalg.norm(X[:, a] - X[:, b], axis=-1)
        d = d[np.isfinite(d)]
        if len(d) >= min_frames and np.median(d) > 0:
            m = np.median(d)
            out[i] = MAD_TO_SIGMA * np.median(np.abs(d - m)) / m
    return out


def calibration_gate(xy: np.ndarray, conf: np.ndarray, noise_px: np.ndarray, K: np.ndarray, dist: np.ndarray,
                     reg: list[int], R: dict, t: dict, *, frames: int, min_confidence: float, noise_factor: float,
                     segments: list[tuple[int, int]] = ()) -> dict:
    """Every confident detection (of up to ``frames`` evenly spaced frames) triangulated with
    the calibrated cameras (``K``, ``dist`` of all C; ``R``, ``t`` of the registered ``reg``)
    and reprojected: per registered camera
    its noise (px, from its tracks' jitter), the median and 90th percentile of all its
    detections' errors, the share within ``noise_factor`` noise levels, the triangulation
    angle, and whether it is consistent (median within that bound, half its detections in it).
    ``noise_px`` (C,): each camera's noise from :func:`detection_noise`. With
    rigid keypoint pairs ``segments``, also the median of their lengths' spread over frames
    (:func:`segment_spread`; NaN without)."""
    from animrecon.core.sampling import evenly_spaced
    from animrecon.core.triangulation import RAYLEIGH_MEDIAN, normalized_observations

    C, T = xy.shape[:2]
    noise = np.array(noise_px, dtype=np.float64)
    noise_from = "each camera's track jitter"
    if np.isnan(noise[reg]).all():
        noise[:] = np.nan
        noise_from = "the residuals (no three consecutive frames to measure track jitter on)"
    else:
        noise = np.where(np.isnan(noise), np.nanmedian(noise[reg]), noise)
    keep = evenly_spaced(T, frames)
    f64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    K, dist = f64(K[reg]), f64(dist[reg])
    Rt = torch.cat([f64(np.stack([R[c] for c in reg])), f64(np.stack([t[c] for c in reg]))[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    pix = f64(xy[reg][:, keep])
    cf = f64(conf[reg][:, keep])
    cf = torch.where((cf >= min_confidence) & torch.isfinite(pix).all(-1), cf.clamp(min=1e-3), torch.zeros_like(cf))
    xn = normalized_observations(pix, K, dist).permute(1, 2, 0, 3).reshape(-1, len(reg), 2)
    cf = cf.permute(1, 2, 0).reshape(-1, len(reg))
    if np.isnan(noise).all():  # a first pass at a loose threshold, noise from its residuals
        first, _ = camera_consistency(Rt, focal, xn, cf, 8.0, np.full(len(reg), 8.0))
        noise[:] = np.nan_to_num(np.nanmedian(first["median_px"]) / RAYLEIGH_MEDIAN, nan=1.0)
    bound = np.maximum(noise_factor * noise[reg], 1.0)
    res, X = camera_consistency(Rt, focal, xn, cf, float(np.median(bound)), bound)
    cams = {}
    for i, c in enumerate(reg):
        ok = bool(res["median_px"][i] <= bound[i] and res["inlier_share"][i] >= 0.5)
        cams[c] = {"noise_px": float(noise[c]), "inlier_px": float(bound[i]), "consistent": ok,
                   **{k: float(v[i]) for k, v in res.items()}}
    spread = segment_spread(X.reshape(len(keep), xy.shape[2], 3), segments) if segments else np.zeros(0)
    return {"cameras": cams, "frames": len(keep), "noise_from": noise_from,
            "segment_spread": float(np.nanmedian(spread)) if np.isfinite(spread).any() else float("nan")}


def handedness(X: np.ndarray, reference: np.ndarray, min_points: int = 6) -> tuple[float, float]:
    """How well triangulated keypoints X (T, K, 3) (NaN where missing) match a model's
    keypoints ``reference`` (K, 3) by a similarity, and by a similarity after a reflection:
    the medians over frames (those with ``min_points`` keypoints) of the mean residual over the
    points' mean distance from their centre, (proper, mirrored). A reconstruction whose left
    and right are swapped (the depth-reversed twin of :func:`animrecon.core.sfm.depth_reversed`)
    fits mirrored far better than proper; a pose unlike the model's raises both alike."""
    from animrecon.core.procrustes import umeyama

    ok = np.isfinite(X).all(-1) & np.isfinite(reference).all(-1)
    rows = ok.sum(1) >= min_points
    if not rows.any():
        return float("nan"), float("nan")
    y = torch.as_tensor(np.where(ok[rows, :, None], X[rows], np.nan), dtype=torch.float64)
    out = []
    for flip in (1.0, -1.0):
        x = torch.as_tensor(reference * np.array([1.0, 1.0, flip]), dtype=torch.float64).expand_as(y)
        fit = umeyama(x, y)
        r = (fit.apply(torch.nan_to_num(x)) - y).norm(dim=-1)
        spread = (y - torch.nanmean(y, dim=-2, keepdim=True)).norm(dim=-1)
        out.append(float(torch.median(torch.nanmean(r, -1) / torch.nanmean(spread, -1))))
    return out[0], out[1]

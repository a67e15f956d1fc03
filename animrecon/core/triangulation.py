"""Multi-view triangulation: DLT, RANSAC-DLT, robust (IRLS) DLT, and BPST.

Observations are undistorted first (:func:`animrecon.core.cameras.undistort_points`), so every
camera is a pinhole ``[R | t]`` in normalised coordinates; reprojection errors are reported in
pixels (normalised error times the focal length).

BPST (BioMTBee Sec. 3.2) optimises all frames jointly:

    L = sum_ctk w_ctk rho(|pi_c(X_tk) - x_ctk|) + lambda_t sum_tk |D^n X_tk|^2
        + lambda_s sum_t,(a,b) (|X_ta - X_tb| - l_ab)^2

with ``rho`` a robust kernel (huber, cauchy, soft_l1 or l2) of scale ``threshold`` pixels,
``w`` the detector confidences, ``D^n`` the n-th temporal difference and ``l_ab`` segment
lengths shared by all frames. The temporal and segment terms are measured in pixels too (world
units times the median focal length over depth), so their weights are scale-free.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.checks import check_shape

FILLED, NEVER_SEEN = 1, 2  # points3d flag bits: fewer than 2 inlier views (filled by the priors); never seen
RAYLEIGH_MEDIAN = float(np.sqrt(2 * np.log(2)))  # the median length of a 2D error of sigma 1 per axis


def normalized_observations(xy: torch.Tensor, K: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """Undistorted normalised coordinates of pixel observations xy (C, ..., 2)."""
    from animrecon.core.cameras import undistort_points

    C = xy.shape[0]
    flat = xy.reshape(C, -1, 2)
    out = undistort_points(flat, K, dist)
    return out.reshape(xy.shape)


def dlt(Rt: torch.Tensor, xy: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Weighted linear triangulation.

    Rt (C, 3, 4) normalised projection matrices; xy (..., C, 2) normalised observations;
    w (..., C) weights (0 drops a view). Returns X (..., 3); NaN where fewer than 2 views
    have weight. Solves the inhomogeneous DLT (X_h = [X; 1]) through its 3x3 normal
    equations, which is exact for finite points and much faster than an SVD per point.
    """
    xy = torch.nan_to_num(xy)
    rows_x = xy[..., 0:1] * Rt[:, 2] - Rt[:, 0]  # (..., C, 4)
    rows_y = xy[..., 1:2] * Rt[:, 2] - Rt[:, 1]
    A = torch.cat([rows_x, rows_y], dim=-2)
    ww = torch.cat([w, w], dim=-1)[..., None]
    M, b = A[..., :3], -A[..., 3:]
    MtW = (M * ww).transpose(-1, -2)
    lhs, rhs = MtW @ M, MtW @ b
    enough = (w > 0).sum(-1) >= 2
    eye = torch.eye(3, dtype=xy.dtype, device=xy.device)
    lhs = torch.where(enough[..., None, None], lhs, eye)  # keep the solve well posed
    X = torch.linalg.solve(lhs, rhs)[..., 0]
    return torch.where(enough[..., None], X, torch.nan)


def project_normalized(Rt: torch.Tensor, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """X (..., 3) -> normalised image points (..., C, 2) and depths (..., C)."""
    Xc = torch.einsum("cij,...j->...ci", Rt[:, :, :3], X) + Rt[:, :, 3]
    z = Xc[..., 2]
    return Xc[..., :2] / z[..., None].clamp(min=1e-9), z


def reprojection_errors(Rt, focal, X, xy) -> torch.Tensor:
    """Pixel errors (..., C) of X (..., 3) against normalised observations xy (..., C, 2);
    NaN where unobserved, inf behind a camera."""
    uv, z = project_normalized(Rt, X)
    err = (uv - xy).norm(dim=-1) * focal
    return torch.where(z > 0, err, torch.inf)


def robust_weights(err: torch.Tensor, threshold: float, kernel: str) -> torch.Tensor:
    """IRLS weights w(r) = rho'(r) / r for residuals ``err`` (pixels)."""
    r = err / threshold
    if kernel == "l2":
        return torch.ones_like(r)
    if kernel == "huber":
        return torch.where(r <= 1, torch.ones_like(r), 1 / r.clamp(min=1e-12))
    if kernel == "cauchy":
        return 1 / (1 + r * r)
    if kernel == "soft_l1":
        return 1 / torch.sqrt(1 + r * r)
    raise ValueError(f"unknown robust kernel {kernel!r}")


def robust_loss(err: torch.Tensor, threshold: float, kernel: str) -> torch.Tensor:
    """rho(r) in squared pixels, with rho(r) ~ r^2 for small r."""
    s2 = threshold * threshold
    r2 = (err / threshold) ** 2
    if kernel == "l2":
        return err * err
    if kernel == "huber":
        r = r2.sqrt()
        return s2 * torch.where(r <= 1, r2, 2 * r - 1)
    if kernel == "cauchy":
        return s2 * torch.log1p(r2)
    if kernel == "soft_l1":
        return 2 * s2 * (torch.sqrt(1 + r2) - 1)
    raise ValueError(f"unknown robust kernel {kernel!r}")


def robust_dlt(Rt, focal, xy, conf, threshold: float = 3.0, kernel: str = "cauchy", iterations: int = 8,
               init: torch.Tensor | None = None) -> torch.Tensor:
    """Confidence-weighted, iteratively reweighted DLT: (..., C, 2), (..., C) -> (..., 3).

    The kernel's scale is annealed from 16 thresholds down to ``threshold`` over the
    iterations (graduated non-convexity), so gross outliers in the first fit do not trap it.
    """
    seen = torch.isfinite(xy).all(-1) & (conf > 0)
    base = torch.where(seen, conf, torch.zeros_like(conf))
    X = dlt(Rt, xy, base) if init is None else init
    scales = np.geomspace(16 * threshold, threshold, max(iterations, 1))
    for scale in scales:
        err = reprojection_errors(Rt, focal, torch.nan_to_num(X), xy)
        w = base * robust_weights(torch.nan_to_num(err, nan=0.0, posinf=1e6), float(scale), kernel)
        X = dlt(Rt, xy, w)
    return X


def ransac_dlt(Rt, focal, xy, conf, threshold: float = 5.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-point RANSAC over camera pairs, with a confidence-weighted DLT as the final fit.

    A point whose all-view weighted DLT already reprojects within ``threshold`` in every view
    is kept as it is; for the others every camera pair seeds a DLT, and the pair with the most
    inliers (then the lowest error) decides the inlier views. Returns X (..., 3) and the
    inlier mask (..., C).
    """
    C = Rt.shape[0]
    seen = torch.isfinite(xy).all(-1) & (conf > 0)
    w = torch.where(seen, conf.clamp(min=1e-3), torch.zeros_like(conf))
    X = dlt(Rt, xy, w)
    err = reprojection_errors(Rt, focal, torch.nan_to_num(X), xy)
    inliers = seen & (err < threshold)
    clean = (inliers == seen).all(-1) & torch.isfinite(X).all(-1)
    todo = ~clean
    if todo.any():
        xs, cs, ss = xy[todo], conf[todo], seen[todo]
        best_score = torch.full(xs.shape[:1], -torch.inf, dtype=xy.dtype)
        best_inl = torch.zeros_like(ss)
        for a, b in itertools.combinations(range(C), 2):
            wp = torch.zeros_like(cs)
            wp[:, a], wp[:, b] = ss[:, a].to(cs.dtype), ss[:, b].to(cs.dtype)
            Xp = dlt(Rt, xs, wp)
            e = reprojection_errors(Rt, focal, torch.nan_to_num(Xp), xs)
            inl = ss & (e < threshold) & torch.isfinite(Xp).all(-1, keepdim=True)
            score = inl.sum(-1).to(xy.dtype) - torch.where(inl, e, 0).sum(-1) / (threshold * C * 10)
            better = score > best_score
            best_score = torch.where(better, score, best_score)
            best_inl = torch.where(better[:, None], inl, best_inl)
        X = X.clone()
        X[todo] = dlt(Rt, xs, best_inl.to(cs.dtype) * cs.clamp(min=1e-3))
        inliers = inliers.clone()
        inliers[todo] = best_inl
    return X, inliers


def segment_lengths(X: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """|X_a - X_b| (T, S) for segments (S, 2) of keypoint indices."""
    return (X[:, segments[:, 0]] - X[:, segments[:, 1]]).norm(dim=-1)


def temporal_difference(X: torch.Tensor, order: int) -> torch.Tensor:
    """The ``order``-th forward difference along axis 0."""
    for _ in range(order):
        X = X[1:] - X[:-1]
    return X


def smooth_windows(frames: np.ndarray, order: int, max_gap: int = 1) -> np.ndarray:
    """Which rows of :func:`temporal_difference` (T - order,) may be penalised, for rows at
    frame numbers ``frames`` (T,): those whose ``order + 1`` frames are evenly spaced by at most
    ``max_gap`` frames. Across a longer gap (labelled frames 27, 72, 168, ..., or a dropout)
    the poses are unrelated, and smoothing them together would pull each towards the others."""
    steps = np.diff(np.asarray(frames, dtype=np.int64))
    n = len(frames) - order
    if n <= 0:
        return np.zeros(0, bool)
    windows = np.lib.stride_tricks.sliding_window_view(steps, order) if order else np.zeros((n, 0), np.int64)
    return (windows <= max_gap).all(1) & (windows == windows[:, :1]).all(1) & (windows > 0).all(1)


def noise_from_residuals(err: torch.Tensor, inliers: torch.Tensor) -> float:
    """Detection noise sigma (px per axis) from the reprojection errors (..., C) of points
    triangulated from their inlier views: a 2D error of sigma per axis has its median length at
    sigma sqrt(2 ln 2), shrunk by the fit to sqrt(1 - 3 / (2 n)) for n views."""
    n = inliers.sum(-1, keepdim=True).expand_as(inliers)
    ok = inliers & torch.isfinite(err) & (n >= 3)
    if not ok.any():
        return float("nan")

    shrink = torch.sqrt(1 - 1.5 / n[ok].to(err.dtype))
    return float(torch.median(err[ok] / shrink)) / RAYLEIGH_MEDIAN


def choose_temporal_weight(Rt: torch.Tensor, focal: torch.Tensor, xy: torch.Tensor, conf: torch.Tensor,
                           init: torch.Tensor, noise_px: float, frames: np.ndarray | None = None,
                           max_frames: int = 200, holdout: float = 0.15, seed: int = 0,
                           **bpst_args) -> tuple[float, dict[float, float]]:
    """lambda_t by cross-validation on the data: a share ``holdout`` of the weighted detections
    of (up to) ``max_frames`` rows in the middle of the recording is held out, BPST runs on the
    rest, and the weight whose points best predict the held-out detections wins (robust loss at
    twice the noise). Decades from 0 and 0.001 up to 10 first (stopping once the loss has
    risen twice past its minimum), then half-decades around the best, then the vertex of a
    parabola in log lambda. Fast motion gets a light temporal term
    and slow motion a heavy one, whatever the frame rate or units. Returns (lambda, {candidate:
    held-out loss}); (0, {}) when too little can be held out. Other arguments as for :func:`bpst`."""
    T = init.shape[0]
    a = max(0, (T - max_frames) // 2)
    b = min(T, a + max_frames)
    xs, cs, X0 = xy[a:b], conf[a:b], init[a:b]
    fr = None if frames is None else np.asarray(frames)[a:b]
    g = torch.Generator().manual_seed(seed)
    views = (cs > 0).sum(-1, keepdim=True)
    hold = (torch.rand(cs.shape, generator=g, dtype=cs.dtype) < holdout).to(cs.device) & (cs > 0) & (views >= 3)
    if hold.sum() < 20:
        return 0.0, {}
    kept = torch.where(hold, torch.zeros_like(cs), cs)
    scale = max(2.0 * noise_px, 0.5) if np.isfinite(noise_px) else 2.0
    scores: dict[float, float] = {}
    start = {"X": X0}

    def score(lam: float) -> float:
        if lam not in scores:  # each run starts where the last ended: neighbouring weights, similar points
            P = bpst(Rt, focal, xs, kept, start["X"], lambda_t=lam, frames=fr, **bpst_args).points
            start["X"] = torch.where(torch.isfinite(P), P, X0)
            e = torch.nan_to_num(reprojection_errors(Rt, focal, torch.nan_to_num(P), xs)[hold], nan=1e6, posinf=1e6)
            scores[lam] = float(torch.log1p((e / scale) ** 2).mean())
        return scores[lam]

    for i, lam in enumerate([0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0]):
        score(lam)
        tried = list(scores.values())
        if i >= 2 and tried[-1] > tried[-2] > min(tried):  # past the minimum: heavier weights only fit worse
            break
    best = min(scores, key=scores.get)
    if best == 0.0:
        return 0.0, scores
    for lam in (best / np.sqrt(10), best * np.sqrt(10)):
        score(float(lam))
    logs = sorted(v for v in scores if v > 0)
    i = logs.index(min(logs, key=scores.get))
    best = logs[i]
    if 0 < i < len(logs) - 1:
        x = np.log(logs[i - 1:i + 2])
        c2, c1, _ = np.polyfit(x, [scores[v] for v in logs[i - 1:i + 2]], 2)
        if c2 > 0:
            best = float(np.exp(np.clip(-c1 / (2 * c2), x[0], x[2])))
    return best, scores


@dataclass
class BPSTResult:
    points: torch.Tensor          # (T, K, 3)
    lengths: torch.Tensor         # (S,)
    filled: torch.Tensor          # (T, K) bool: fewer than 2 views, filled by the priors
    iterations: int
    loss: float


def interpolate_missing(X: torch.Tensor, frames: np.ndarray | None = None) -> torch.Tensor:
    """Fill NaN frames of each keypoint trajectory (T, K, 3) linearly in frame number
    (``frames`` (T,), default 0 .. T-1), held at the ends."""
    out = X.clone()
    T = X.shape[0]
    t = np.arange(T) if frames is None else np.asarray(frames, dtype=np.float64)
    Xn = X.detach().cpu().numpy()
    for k in range(X.shape[1]):
        ok = np.isfinite(Xn[:, k]).all(-1)
        if ok.sum() == 0 or ok.all():
            continue
        for d in range(3):
            out[:, k, d] = torch.as_tensor(np.interp(t, t[ok], Xn[ok, k, d]), dtype=X.dtype)
    return out


def bpst(Rt: torch.Tensor, focal: torch.Tensor, xy: torch.Tensor, conf: torch.Tensor, init: torch.Tensor,
         segments: torch.Tensor | None = None, lengths: torch.Tensor | None = None, *,
         kernel: str = "cauchy", threshold: float = 3.0, lambda_t: float | torch.Tensor = 1.0, lambda_s: float = 1.0,
         order: int = 2, max_iter: int = 200, tol: float = 1e-9, frames: np.ndarray | None = None,
         max_gap: int = 1) -> BPSTResult:
    """Jointly optimise all frames (see the module doc).

    Rt (C, 3, 4), focal (C,); xy (T, K, C, 2) normalised observations (NaN = missing);
    conf (T, K, C); init (T, K, 3) (NaN = unknown: interpolated in time); segments (S, 2)
    and their lengths (S,) (None: estimated as the median over ``init``); ``frames`` (T,) the
    rows' frame numbers (None: consecutive): the temporal term joins only rows evenly spaced by
    at most ``max_gap`` frames (:func:`smooth_windows`); ``lambda_t`` one weight or one per
    keypoint (K,); :func:`choose_temporal_weight` picks it from the data. Runs L-BFGS.
    """
    T, K = check_shape("init", init, "T K 3").values()
    smooth = torch.as_tensor(smooth_windows(np.arange(T) if frames is None else frames, order, max_gap),
                             device=init.device)
    seen = torch.isfinite(xy).all(-1) & (conf > 0)
    w = torch.where(seen, conf, torch.zeros_like(conf))
    obs = torch.nan_to_num(xy)
    filled = seen.sum(-1) < 2
    X0 = interpolate_missing(init, frames)
    known = torch.isfinite(X0).all(-1)
    X0 = torch.nan_to_num(X0)
    # pixels per world unit: the temporal and segment residuals are expressed in pixels
    depth = project_normalized(Rt, X0[known])[1]
    ppu = float(focal.median() / depth.median()) if known.any() else 1.0
    if segments is not None and len(segments):
        segments = segments.to(torch.long)
        if lengths is None:
            lengths = torch.nanmedian(segment_lengths(torch.where(known[..., None], X0, torch.nan), segments), dim=0).values
        ok_seg = torch.isfinite(lengths)
        segments, lengths = segments[ok_seg], lengths[ok_seg]
    lam = torch.as_tensor(lambda_t, dtype=X0.dtype, device=X0.device).expand(K)  # a weight per keypoint
    use_t = bool((lam > 0).any()) and T > order and bool(smooth.any())
    X = X0.clone().requires_grad_(True)
    opt = torch.optim.LBFGS([X], lr=1.0, max_iter=max_iter, tolerance_grad=tol, tolerance_change=tol,
                            history_size=20, line_search_fn="strong_wolfe")
    norm = float(w.sum().clamp(min=1))
    state = {"n": 0, "loss": 0.0}

    def closure():
        opt.zero_grad()
        uv, z = project_normalized(Rt, X)
        err = ((uv - obs).norm(dim=-1) + 1e-12) * focal
        loss = (w * robust_loss(err, threshold, kernel)).sum()
        if use_t:
            d2 = (ppu * temporal_difference(X, order)[smooth]).square().sum(-1)  # (W, K)
            loss = loss + (lam * d2).sum()
        if segments is not None and lambda_s > 0 and len(segments):
            d = segment_lengths(X, segments) - lengths
            loss = loss + lambda_s * (ppu * d).square().sum()
        loss = loss / norm
        loss.backward()
        state["n"] += 1
        state["loss"] = float(loss.detach())
        return loss

    opt.step(closure)
    out = X.detach()
    out = torch.where(known[..., None], out, torch.nan)  # keypoints never seen stay unknown
    return BPSTResult(out, lengths if lengths is not None else torch.zeros(0), filled, state["n"], state["loss"])


def chunks(T: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """Overlapping [start, stop) windows covering 0..T."""
    if T <= size:
        return [(0, T)]
    out, start = [], 0
    while start < T:
        stop = min(T, start + size)
        out.append((start, stop))
        if stop == T:
            break
        start = stop - overlap
    return out


def bpst_chunked(Rt: torch.Tensor, focal: torch.Tensor, xy: torch.Tensor, conf: torch.Tensor, init: torch.Tensor,
                 segments: torch.Tensor, lengths: torch.Tensor | None, windows: list[tuple[int, int]], overlap: int,
                 on_chunk=None, *, frames: np.ndarray, **options) -> torch.Tensor:
    """:func:`bpst` over a long recording in the overlapping frame ``windows`` of
    :func:`chunks` (``options``: its keyword arguments), the overlaps split at their middle;
    the points (T, K, 3). ``on_chunk()`` after each window."""
    points = torch.full_like(init, torch.nan)
    for i, (a, b) in enumerate(windows):
        res = bpst(Rt, focal, xy[a:b], conf[a:b], init[a:b], segments, lengths, frames=frames[a:b], **options)
        start = a if i == 0 else a + overlap // 2
        points[start:b] = res.points[start - a:]
        if on_chunk is not None:
            on_chunk()
    return points

"""Camera extrinsics from keypoint correspondences alone (incremental structure from motion).

Every confident detection of keypoint k in frame t is one observation of the 3D point (t, k),
so an animal moving through the volume over many frames is its own calibration object.
Steps (BioMTBee Sec. 3.2): the best-connected camera pair by the essential matrix (RANSAC,
OpenCV), the other cameras by RANSAC-PnP against the points triangulated so far, then a global
bundle adjustment with a robust loss (scipy's sparse least squares) with a fixed gauge: the
first camera of the initial pair is the world frame and the pair's baseline stays 1.

Observations are undistorted normalised coordinates; errors are reported in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from animrecon.core.triangulation import dlt as _dlt_torch


@dataclass
class SfMResult:
    R: dict[int, np.ndarray]             # camera index -> (3, 3)
    t: dict[int, np.ndarray]             # camera index -> (3,)
    points: np.ndarray                   # (P, 3) of the observations' point ids
    failed: dict[int, str] = field(default_factory=dict)   # camera -> why it was not registered
    pair: tuple[int, int] = (0, 1)


@dataclass
class Adjusted:
    """A bundle adjustment's result: poses by camera index, the points, each observation's
    reprojection error (px; NaN where not used) and the focal lengths (refined or as given)."""

    R: dict[int, np.ndarray]
    t: dict[int, np.ndarray]
    points: np.ndarray           # (P, 3)
    errors: np.ndarray           # (O,)
    focal: np.ndarray            # (C,)


@dataclass
class Calibration(Adjusted):
    """:func:`multistart`'s result: the adjusted solution, its initial pair (the gauge), the
    cameras it could not register (index -> why) and every start tried ((pair, cost))."""

    pair: tuple[int, int] = (0, 1)
    failed: dict[int, str] = field(default_factory=dict)
    tried: list = field(default_factory=list)


def observations(xy: np.ndarray, conf: np.ndarray, K: np.ndarray, dist: np.ndarray, frames: np.ndarray,
                 min_conf: float) -> np.ndarray:
    """Rows (camera, point id = t * K + k, x, y) of confident detections, undistorted and
    normalised; only ``frames``."""
    import torch

    from animrecon.core import cameras

    C, T, Kp, _ = xy.shape
    rows = []
    for c in range(C):
        sub = xy[c, frames].reshape(-1, 2)
        ok = np.isfinite(sub).all(1) & (conf[c, frames].reshape(-1) >= min_conf)
        pid = (frames[:, None] * Kp + np.arange(Kp)[None]).reshape(-1)
        xn = cameras.undistort_points(torch.as_tensor(sub[ok]), torch.as_tensor(K[c]), torch.as_tensor(dist[c])).numpy()
        rows.append(np.column_stack([np.full(ok.sum(), c), pid[ok], xn]))
    return np.vstack(rows)


def thresholds(noise_px: np.ndarray, threshold_px: float | str, ba_threshold_px: float | str) -> dict:
    """The RANSAC and bundle-adjustment thresholds (px): as given, or ("auto") twice the
    median detection noise of the cameras ``noise_px`` (C,) (their tracks' jitter,
    :func:`core.quality.detection_noise`; NaN where unknown), at least 1 and 2 px: a 1080p
    detector's 10 px noise is not the synthetic bee's 1.5 px."""
    noise = float(np.nanmedian(noise_px)) if np.isfinite(noise_px).any() else 1.0
    pick = lambda v, least: max(2.0 * noise, least) if isinstance(v, str) else float(v)  # noqa: E731
    return {"threshold_px": pick(threshold_px, 1.0), "ba_threshold_px": pick(ba_threshold_px, 2.0),
            "noise_px": noise}


def triangulate(Rs: dict, ts: dict, obs: np.ndarray, n_points: int, min_views: int = 2) -> np.ndarray:
    """DLT of every point seen by at least ``min_views`` registered cameras.

    obs: (N, 4) rows (camera, point, x, y) in normalised coordinates. Returns (n_points, 3),
    NaN where not triangulable."""
    import torch

    cams = sorted(Rs)
    index = {c: i for i, c in enumerate(cams)}
    xy = np.full((n_points, len(cams), 2), np.nan)
    w = np.zeros((n_points, len(cams)))
    for c in cams:
        rows = obs[obs[:, 0] == c]
        p = rows[:, 1].astype(int)
        xy[p, index[c]] = rows[:, 2:4]
        w[p, index[c]] = 1.0
    Rt = torch.as_tensor(np.stack([np.hstack([Rs[c], ts[c][:, None]]) for c in cams]))
    X = _dlt_torch(Rt, torch.as_tensor(xy), torch.as_tensor(w)).numpy()
    X[w.sum(1) < min_views] = np.nan
    return X


def reprojection_px(R, t, X, xy, focal) -> np.ndarray:
    """Pixel errors of points X (N, 3) against normalised observations xy (N, 2)."""
    Xc = X @ R.T + t
    uv = Xc[:, :2] / Xc[:, 2:3]
    err = np.linalg.norm(uv - xy, axis=1) * focal
    return np.where(Xc[:, 2] > 0, err, np.inf)


def _camera(focal: float):
    """A pycolmap pinhole camera for undistorted pixels ``normalised * focal`` (centred)."""
    import pycolmap

    return pycolmap.Camera(model="SIMPLE_PINHOLE", width=2, height=2, params=[float(focal), 0.0, 0.0])


def pair_counts(obs: np.ndarray, n_cams: int) -> dict[tuple[int, int], int]:
    """Shared observations of every camera pair."""
    sets = [set(obs[obs[:, 0] == c, 1].astype(int)) for c in range(n_cams)]
    return {(a, b): len(sets[a] & sets[b]) for a in range(n_cams) for b in range(a + 1, n_cams)}


def initial_pair(obs: np.ndarray, n_cams: int, focal: np.ndarray, threshold_px: float,
                 candidates: list[tuple[int, int]] | None = None, seed: int = 0):
    """The first of ``candidates`` (default: pairs by shared observations) whose relative pose
    can be estimated (pycolmap's LO-RANSAC, then a non-linear refinement over the inliers)."""
    import pycolmap

    sets = [set(obs[obs[:, 0] == c, 1].astype(int)) for c in range(n_cams)]
    counts = pair_counts(obs, n_cams)
    order = candidates or [p for p, _ in sorted(counts.items(), key=lambda kv: -kv[1])]
    for a, b in order:
        n = counts[(a, b)]
        if n < 8:
            break
        shared = np.array(sorted(sets[a] & sets[b]))
        xa, xb = _lookup(obs, a, shared) * focal[a], _lookup(obs, b, shared) * focal[b]
        ca, cb = _camera(focal[a]), _camera(focal[b])
        opts = pycolmap.RANSACOptions()
        opts.max_error = threshold_px
        opts.random_seed = seed  # reproducible runs
        est = pycolmap.estimate_relative_pose(ca, xa, cb, xb, opts)
        if est is None or est["num_inliers"] < 8:
            continue
        pose = est["cam2_from_cam1"]
        mask = np.asarray(est["inlier_mask"], dtype=bool).reshape(-1, 1)
        refined = pycolmap.refine_relative_pose(pose, ca, xa, cb, xb, mask)
        pose = refined if isinstance(refined, pycolmap.Rigid3d) else pose
        t = np.asarray(pose.translation, dtype=float)
        return (a, b), np.asarray(pose.rotation.matrix()), t / np.linalg.norm(t), int(est["num_inliers"]), n
    return None


def _lookup(obs: np.ndarray, cam: int, points: np.ndarray) -> np.ndarray:
    rows = obs[obs[:, 0] == cam]
    order = {int(p): i for i, p in enumerate(rows[:, 1].astype(int))}
    return rows[[order[int(p)] for p in points], 2:4].astype(np.float64)


def incremental(obs: np.ndarray, n_cams: int, n_points: int, focal: np.ndarray, threshold_px: float = 4.0,
                min_matches: int = 12, pair: tuple[int, int] | None = None, seed: int = 0) -> SfMResult:
    """Initial pair (``pair`` or the best connected), then every other camera by RANSAC-PnP,
    most 2D-3D matches first."""
    import pycolmap

    init = initial_pair(obs, n_cams, focal, threshold_px, None if pair is None else [pair], seed=seed)
    if init is None:
        raise ValueError("no camera pair shares 8 or more confident keypoint detections")
    (a, b), R, t, _, _ = init
    Rs, ts = {a: np.eye(3), b: R}, {a: np.zeros(3), b: t}
    X = triangulate(Rs, ts, obs, n_points)
    failed: dict[int, str] = {}
    todo = [c for c in range(n_cams) if c not in Rs]
    while todo:
        best = None
        for c in todo:
            rows = obs[obs[:, 0] == c]
            p = rows[:, 1].astype(int)
            ok = np.isfinite(X[p]).all(1)
            if best is None or ok.sum() > best[1]:
                best = (c, int(ok.sum()), rows[ok])
        c, n, rows = best
        if n < min_matches:
            for c2 in todo:
                rows2 = obs[obs[:, 0] == c2]
                n2 = int(np.isfinite(X[rows2[:, 1].astype(int)]).all(1).sum())
                failed[c2] = (f"only {n2} confident detections of points the calibrated cameras see "
                              f"(need {min_matches}): too little overlap")
            break
        P3 = X[rows[:, 1].astype(int)]
        est_opts = pycolmap.AbsolutePoseEstimationOptions()
        est_opts.ransac.max_error = threshold_px
        est_opts.ransac.random_seed = seed
        est = pycolmap.estimate_and_refine_absolute_pose(rows[:, 2:4] * focal[c], P3, _camera(focal[c]), est_opts)
        n_in = 0 if est is None else int(est["num_inliers"])
        if n_in < min_matches // 2:
            failed[c] = f"RANSAC-PnP found {n_in} inliers among {n} matches"
            todo.remove(c)
            continue
        pose = est["cam_from_world"]
        rvec, tvec = cv2.Rodrigues(np.asarray(pose.rotation.matrix()))[0], np.asarray(pose.translation)
        Rs[c], ts[c] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        todo.remove(c)
        X = triangulate(Rs, ts, obs, n_points)
    return SfMResult(Rs, ts, X, failed, (a, b))


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def bundle_adjust(Rs: dict, ts: dict, X: np.ndarray, obs: np.ndarray, focal: np.ndarray, gauge: tuple[int, int],
                  kernel: str = "cauchy", threshold_px: float = 2.0, iterations: int = 30, tol: float = 1e-10,
                  refine_focal: bool = False) -> Adjusted:
    """Levenberg-Marquardt bundle adjustment with a Schur complement on the points and robust
    (IRLS) weights.

    Camera ``gauge[0]`` is the world frame (fixed) and the largest translation coordinate of
    camera ``gauge[1]`` is fixed (the scale). Rotations are updated on the left,
    ``R <- exp([w]x) R``. With ``refine_focal`` each camera's focal length is refined too (the
    observations stay the pixels they were: ``focal * normalised``), with a prior that costs as
    much as a 1-px error on every observation of the camera for a 10% change: with a narrow
    field of view, focal length and depth are nearly interchangeable. Returns the refined
    cameras and points, the per-observation pixel errors (NaN where the point is unknown) and
    the focal lengths (:class:`Adjusted`)."""
    import torch

    from animrecon.core.triangulation import robust_loss, robust_weights

    cams = sorted(Rs)
    slot = {c: i for i, c in enumerate(cams)}
    mask_c = _free_parameters(len(cams), slot[gauge[0]], slot[gauge[1]], ts[gauge[1]], refine_focal)
    keep = np.isin(obs[:, 0], cams) & np.isfinite(X[obs[:, 1].astype(int)]).all(1)
    o = obs[keep]
    cam = o[:, 0].astype(int)
    pts, p_of = np.unique(o[:, 1].astype(int), return_inverse=True)
    P = X[pts].copy()
    R = {c: Rs[c].copy() for c in cams}
    t = {c: ts[c].astype(float).copy() for c in cams}
    fc = {c: float(focal[c]) for c in cams}
    uv_obs = o[:, 2:4] * focal[cam][:, None]  # the observed (ideal) pixels, fixed

    at = np.array([slot[c] for c in cam], np.int64)  # each observation's camera, as a row of cams
    def residual(R, t, fc, P):
        Rc, tc = np.stack([R[c] for c in cams])[at], np.stack([t[c] for c in cams])[at]
        f = np.array([fc[c] for c in cams])[at]
        xc = np.einsum("nij,nj->ni", Rc, P[p_of]) + tc
        z = xc[:, 2]
        proj = xc[:, :2] / z[:, None]
        return proj * f[:, None] - uv_obs, xc, z, proj, f, Rc, tc

    f0 = dict(fc)
    prior = {c: (np.sum(cam == c) / (0.1 * f0[c]) ** 2 if refine_focal else 0.0) for c in cams}

    def cost(r, z, fc):
        e = np.where(z > 0, np.linalg.norm(r, axis=1), 1e6)
        te = torch.as_tensor(e)
        penalty = sum(prior[c] * (fc[c] - f0[c]) ** 2 for c in cams)
        return (float(robust_loss(te, threshold_px, kernel).sum()) + penalty,
                robust_weights(te, threshold_px, kernel).numpy())

    r, xc, z, proj, f, Rc, tc = residual(R, t, fc, P)
    E, w = cost(r, z, fc)
    lam = 1e-3
    for _ in range(iterations):
        H = _normal_equations(r, xc, z, proj, f, Rc, tc, w, cam, p_of, len(pts), cams, slot, prior, fc, f0)
        done = False
        while True:
            dcm, dp = _damped_step(*H, lam, mask_c)
            R2, t2, f2 = _stepped(R, t, fc, dcm, slot)
            P2 = P + dp
            out2 = residual(R2, t2, f2, P2)
            E2, w2 = cost(out2[0], out2[2], f2)
            if E2 < E:
                done = (E - E2) < tol * max(E, 1e-12)
                R, t, fc, P, E, w = R2, t2, f2, P2, E2, w2
                r, xc, z, proj, f, Rc, tc = out2
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
            if lam > 1e8:
                done = True
                break
        if done:
            break
    Xout = X.copy()
    Xout[pts] = P
    errors = np.full(len(obs), np.nan)
    errors[np.nonzero(keep)[0]] = np.where(z > 0, np.linalg.norm(r, axis=1), np.inf)
    refined = np.array([fc.get(c, focal[c]) for c in range(len(focal))]) if refine_focal else np.asarray(focal)
    return Adjusted(R, t, Xout, errors, refined)


def _stepped(R: dict, t: dict, fc: dict, dcm: np.ndarray, slot: dict) -> tuple[dict, dict, dict]:
    """Each camera's rotation (updated on the left), translation and focal length moved by its
    row of the step ``dcm`` (C, 7)."""
    return ({c: cv2.Rodrigues(dcm[i, :3])[0] @ R[c] for c, i in slot.items()},
            {c: t[c] + dcm[i, 3:6] for c, i in slot.items()}, {c: fc[c] + dcm[i, 6] for c, i in slot.items()})


def _free_parameters(n_cams: int, world: int, scale: int, t_scale: np.ndarray, refine_focal: bool) -> np.ndarray:
    """Which of each camera's 7 parameters (rotation, translation, focal) bundle adjustment
    moves (C, 7) bool: none of the world camera's pose, not the largest translation
    coordinate of the scale camera, the focal lengths only when refined."""
    free = np.ones((n_cams, 7), dtype=bool)
    free[world, :6] = False
    free[scale, 3 + int(np.argmax(np.abs(t_scale)))] = False
    free[:, 6] = refine_focal
    return free


def _normal_equations(r, xc, z, proj, f, Rc, tc, w, cam, p_of, n_pts, cams, slot, prior, fc, f0):
    """The robustly weighted Gauss-Newton system of :func:`bundle_adjust`: camera block Hcc
    (C, 7, C, 7), point blocks Hpp (P, 3, 3), their coupling Hcp (C, P, 7, 3) and the
    gradients gc (C, 7), gp (P, 3); the focal prior on the cameras' 7th parameter."""
    nf, D = len(cams), 7
    inv = 1 / z
    dpi = np.zeros((len(r), 2, 3))
    dpi[:, 0, 0] = dpi[:, 1, 1] = inv
    dpi[:, 0, 2] = -xc[:, 0] * inv * inv
    dpi[:, 1, 2] = -xc[:, 1] * inv * inv
    dpi *= f[:, None, None]
    Jc = np.concatenate([dpi @ -_skew(xc - tc), dpi, proj[:, :, None]], axis=2)  # (N, 2, 7)
    Jp = dpi @ Rc  # (N, 2, 3)
    W = w[:, None, None]
    Hpp = np.zeros((n_pts, 3, 3))
    np.add.at(Hpp, p_of, np.einsum("nki,nkj->nij", Jp * W, Jp))
    gp = np.zeros((n_pts, 3))
    np.add.at(gp, p_of, np.einsum("nki,nk->ni", Jp * W, r))
    Hcc = np.zeros((nf, D, nf, D))
    gc = np.zeros((nf, D))
    Hcp = np.zeros((nf, n_pts, D, 3))
    for c in cams:
        m = cam == c
        i = slot[c]
        Hcc[i, :, i] = np.einsum("nki,nkj->ij", Jc[m] * W[m], Jc[m])
        gc[i] = np.einsum("nki,nk->i", Jc[m] * W[m], r[m])
        Hcc[i, 6, i, 6] += prior[c]  # the focal prior (robust_loss is 2x a half-square: same scale)
        gc[i, 6] += prior[c] * (fc[c] - f0[c])
        np.add.at(Hcp[i], p_of[m], np.einsum("nki,nkj->nij", Jc[m] * W[m], Jp[m]))
    return Hcc, Hpp, Hcp, gc, gp


def _damped_step(Hcc, Hpp, Hcp, gc, gp, lam: float, mask_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Levenberg-Marquardt step at damping ``lam``: the cameras' update (C, 7) from the
    Schur complement (the parameters ``mask_c`` leaves out stay fixed), then the points' (P, 3)."""
    nf, D = gc.shape
    Hpp_inv = np.linalg.inv(Hpp + lam * np.einsum("nii->ni", Hpp)[:, :, None] * np.eye(3) + 1e-12 * np.eye(3))
    BHinv = np.einsum("anij,njk->anik", Hcp, Hpp_inv, optimize=True)  # (C, P, D, 3)
    S = (Hcc - np.einsum("anik,bnjk->aibj", BHinv, Hcp, optimize=True)).reshape(D * nf, D * nf)
    S[np.diag_indices_from(S)] += lam * np.diag(Hcc.reshape(D * nf, D * nf))
    rhs = (gc - np.einsum("anik,nk->ai", BHinv, gp, optimize=True)).reshape(-1)
    sel = mask_c.reshape(-1)
    dc = np.zeros(D * nf)
    dc[sel] = -np.linalg.solve(S[np.ix_(sel, sel)], rhs[sel])
    dcm = dc.reshape(nf, D)
    dp = -np.einsum("nij,nj->ni", Hpp_inv, gp + np.einsum("anij,ai->nj", Hcp, dcm, optimize=True))
    return dcm, dp


def robust_cost(errors: np.ndarray, threshold_px: float, kernel: str) -> float:
    """Mean robust loss of finite pixel errors: compares solutions of one problem."""
    import torch

    from animrecon.core.triangulation import robust_loss

    e = errors[np.isfinite(errors)]
    return float(robust_loss(torch.as_tensor(e), threshold_px, kernel).mean()) if len(e) else float("inf")


def multistart(obs: np.ndarray, n_cams: int, n_points: int, focal: np.ndarray, *, threshold_px: float,
               min_matches: int, starts: int, kernel: str, ba_threshold_px: float, ba_iterations: int,
               refine_focal: bool = False, seed: int = 0):
    """Incremental SfM from each of the ``starts`` best-connected initial pairs, each followed by
    a short bundle adjustment; the solution of lowest robust cost gets the full adjustment.

    With a narrow field of view the relative pose of one pair can fall into the bas-relief or
    Necker ambiguity; other pairs usually do not, and the multi-view cost tells them apart.
    Returns a :class:`Calibration`.
    """
    counts = pair_counts(obs, n_cams)
    pairs = [p for p, n in sorted(counts.items(), key=lambda kv: -kv[1]) if n >= 8][:max(1, starts)]
    best, tried = None, []
    for pair in pairs:
        try:
            res = incremental(obs, n_cams, n_points, focal, threshold_px=threshold_px, min_matches=min_matches,
                              pair=pair, seed=seed)
        except ValueError:
            continue
        if len(res.R) < 2:
            continue
        short = bundle_adjust(res.R, res.t, res.points, obs, focal, res.pair, kernel=kernel,
                              threshold_px=ba_threshold_px, iterations=min(10, ba_iterations))
        cost = robust_cost(short.errors, ba_threshold_px, kernel) + 1e3 * len(res.failed)  # prefer registering all
        tried.append((res.pair, cost))
        if best is None or cost < best[0]:
            best = (cost, short, res)
    if best is None:
        raise ValueError("no camera pair shares 8 or more confident keypoint detections with a usable relative pose")
    _, short, res = best
    out = bundle_adjust(short.R, short.t, short.points, obs, focal, res.pair, kernel=kernel,
                        threshold_px=ba_threshold_px, iterations=ba_iterations, refine_focal=refine_focal)
    return Calibration(out.R, out.t, out.points, out.errors, out.focal, res.pair, res.failed, tried)


def refine(Rs: dict, ts: dict, obs: np.ndarray, n_points: int, focal: np.ndarray, **adjust) -> Calibration:
    """A known calibration (``Rs``, ``ts`` by camera index) refined by :func:`bundle_adjust`
    (``adjust``: its keyword arguments) on points triangulated from ``obs``: its first camera
    stays the world frame and the one farthest from it keeps the scale."""
    reg = sorted(Rs)
    if len(reg) < 2:
        raise ValueError("fewer than 2 cameras have enough confident detections to refine")
    gauge = (reg[0], max(reg[1:], key=lambda c: np.linalg.norm(ts[c] - ts[reg[0]])))
    out = bundle_adjust(Rs, ts, triangulate(Rs, ts, obs, n_points), obs, focal, gauge, **adjust)
    return Calibration(out.R, out.t, out.points, out.errors, out.focal, gauge)


def with_focal(K: np.ndarray, obs: np.ndarray, focal: np.ndarray, new_focal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intrinsics (C, 3, 3) and normalised observations rescaled from the focal lengths
    ``focal`` (C,) they were made with to the refined ``new_focal``: the pixels stay."""
    K = K.copy()
    K[:, 0, 0] *= new_focal / focal
    K[:, 1, 1] *= new_focal / focal
    obs = obs.copy()
    obs[:, 2:4] *= (focal / new_focal)[obs[:, 0].astype(int), None]
    return K, obs


def scaled(cal: Calibration, s: float) -> Calibration:
    """The calibration ``cal`` with its world scaled by ``s`` (camera centres and points; the
    rotations and the errors stay)."""
    return replace(cal, t={c: v * s for c, v in cal.t.items()}, points=cal.points * s)


def focal_guess(image_size: tuple[int, int]) -> float:
    """A focal length (px) for a camera nobody calibrated: 1.2 times the longer image side
    (COLMAP's prior; about a 45-degree field of view across the longer side)."""
    return 1.2 * float(max(image_size))


def pose_from_correspondences(pixels: np.ndarray, points: np.ndarray, K: np.ndarray, threshold_px: float = 4.0,
                              min_inliers: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """A camera's pose (R, t: world to camera) from 2D-3D correspondences, pixels (P, 2) of
    undistorted images to points (P, 3) (e.g. template vertices a CSE map names, or the
    centroids of the template's parts against those of the part masks), by RANSAC-PnP and
    refinement (pycolmap) with the intrinsics ``K``; the inlier mask (P,). None when fewer
    than ``min_inliers`` agree."""
    import pycolmap

    ok = np.isfinite(pixels).all(1) & np.isfinite(points).all(1)
    if ok.sum() < max(4, min_inliers):
        return None
    xy = (pixels[ok] - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])  # normalised, then in units of one focal
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    opts = pycolmap.AbsolutePoseEstimationOptions()
    opts.ransac.max_error = threshold_px
    opts.ransac.random_seed = seed
    est = pycolmap.estimate_and_refine_absolute_pose(xy * f, points[ok].astype(np.float64), _camera(f), opts)
    if est is None or int(est["num_inliers"]) < min_inliers:
        return None
    pose = est["cam_from_world"]
    inliers = np.zeros(len(pixels), bool)
    inliers[np.flatnonzero(ok)] = np.asarray(est["inlier_mask"], bool)
    return np.asarray(pose.rotation.matrix()), np.asarray(pose.translation).ravel(), inliers


def depth_reversed(cal: Adjusted, ref: int) -> tuple[dict, dict, np.ndarray]:
    """The Necker twin of a calibration: (R, t, points) of the scene reflected through the plane
    through its points' median perpendicular to camera ``ref``'s axis, every camera turned to
    see it as before: ``R' = F R D``, ``t' = R c + t - R' c`` (F flips a camera's depth axis,
    ``D = R_ref^T F R_ref``, so camera ``ref`` is unchanged). Each camera sees the twin's points
    where it saw the originals, exactly under orthographic projection and up to the scene's depth
    over its distance under perspective: the ambiguity of distant, narrow views, which bundle
    adjustment cannot resolve and which mirrors the animal (its left and right swap)."""
    F = np.diag([1.0, 1.0, -1.0])
    D = cal.R[ref].T @ F @ cal.R[ref]
    ok = np.isfinite(cal.points).all(1)
    c = np.median(cal.points[ok], 0)
    R = {k: F @ r @ D for k, r in cal.R.items()}
    t = {k: cal.R[k] @ c + cal.t[k] - R[k] @ c for k in cal.R}
    return R, t, (cal.points - c) @ D.T + c


def right_handed(cal: Calibration, obs: np.ndarray, focal: np.ndarray, reference: np.ndarray, n_kp: int, *,
                 threshold_px: float, kernel: str, iterations: int, margin: float = 1.3) -> tuple[Calibration, str]:
    """The calibration, or its depth-reversed twin (:func:`depth_reversed`, bundle-adjusted)
    when its keypoints are the mirror image of the model's ``reference`` (K, 3) and the twin's
    are not, at a cost at most half again the original's (under weak perspective the two cost
    alike). Point ids are ``t * n_kp + k`` (:func:`observations`). Returns it and the verdict:
    "" (not mirrored, or not telling: :func:`~animrecon.core.quality.handedness` within
    ``margin``), "reversed" (the twin taken) or "mirrored" (the twin is no better: left wrong)."""
    from animrecon.core.quality import handedness

    proper, mirrored = handedness(cal.points.reshape(-1, n_kp, 3), reference)
    if not mirrored * margin < proper:
        return cal, ""
    R, t, X = depth_reversed(cal, cal.pair[0])
    twin = bundle_adjust(R, t, X, obs, focal, cal.pair, kernel=kernel, threshold_px=threshold_px, iterations=iterations)
    proper2, mirrored2 = handedness(twin.points.reshape(-1, n_kp, 3), reference)
    cost, cost2 = robust_cost(cal.errors, threshold_px, kernel), robust_cost(twin.errors, threshold_px, kernel)
    if proper2 * margin < mirrored2 and cost2 <= 1.5 * cost:
        return Calibration(twin.R, twin.t, twin.points, twin.errors, twin.focal, cal.pair, cal.failed, cal.tried), "reversed"
    return cal, "mirrored"

"""Triangulation accuracy and speed on a synthetic bee (BioMTBee-like rig).

6 views at 1000x800, 41 keypoints, 2,000 frames at 200 FPS; 1 px noise, 5% gross outliers,
2% left/right swaps, occlusion from an exact depth test; ground-truth cameras. Compares plain
per-frame DLT, the oracle (DLT of the inlier detections only, known from the truth), a
confidence-weighted robust (IRLS, Cauchy) DLT, RANSAC-DLT, and BPST (RANSAC-DLT + joint
optimisation). Prints MPJPE (mm), the std of rigid segment lengths across frames (mm) and
times (median of --repeats runs).

Then an independent fast-motion case (not the bee): a 41-point chain whose joints swing at
2-12 Hz, filmed at 200 FPS by the same 6 views with 1 px noise and 2% outliers. BPST's default
(thresholds from the measured noise, lambda_t cross-validated on held-out detections) against
every fixed lambda_t of a sweep, and its time over 2,000 frames.

    python bench/bench_triangulate.py [--frames 2000] [--repeats 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def make_data(frames: int, seed: int):
    from animrecon.core.cameras import project
    from animrecon.models.template import PoseParams, rigid_keypoint_segments
    from animrecon.synth.bee import build_bee
    from animrecon.synth.motion import bee_motion
    from animrecon.synth.observe import mirror_index, observe_keypoints
    from animrecon.synth.render import keypoint_visibility_exact
    from animrecon.synth.rig import ring_rig
    from animrecon.synth.video_scene import keypoint_tolerance

    rng = np.random.default_rng(seed)
    t = build_bee()
    m = bee_motion(t, frames, 200.0, rng)
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    out = t(PoseParams(theta=f64(m.theta), beta=f64(m.beta), scale=f64(m.scale), rotation=f64(m.rotation),
                       translation=f64(m.translation)))
    V, KP = out.vertices.numpy(), out.keypoints.numpy()
    cams = ring_rig(6, (1000, 800), rng, target=(0.0, 0.0, -2.0))
    tol = keypoint_tolerance(t) * float(m.scale.max() * m.beta.max())
    vis = np.stack([keypoint_visibility_exact(V[i], t.faces.numpy(), KP[i], cams, tol) for i in range(frames)], 1)
    K, dist, R, tt = (f64(cams[k]) for k in ("K", "dist", "R", "t"))
    uv = project(f64(KP)[None], K[:, None], dist[:, None], R[:, None], tt[:, None]).numpy()
    obs = observe_keypoints(uv, vis, cams["image_size"], mirror_index(t.keypoint_names), rng, sigma=1.0,
                            outlier_rate=0.05, swap_rate=0.02)
    segs = torch.tensor(rigid_keypoint_segments(t))
    return cams, KP, obs, vis, segs


def main() -> None:
    from animrecon.core import triangulation as tri

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    cams, KP, obs, vis, S = make_data(args.frames, args.seed)
    print(f"synthetic bee: {args.frames} frames x 6 views x 41 keypoints, {100 * vis.mean():.0f}% visible, "
          f"{int(obs['outlier'].sum())} outliers, {int(obs['swapped'].sum())} swapped "
          f"(made in {time.perf_counter() - t0:.0f} s); torch {torch.__version__}, {torch.get_num_threads()} threads")
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    K, dist, R, t = (f64(cams[k]) for k in ("K", "dist", "R", "t"))
    Rt = torch.cat([R, t[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    xy, conf = f64(obs["xy"]), f64(obs["likelihood"])
    gt = f64(KP)
    inlier = f64(vis & ~obs["outlier"] & ~obs["swapped"]).permute(1, 2, 0)

    def mpjpe(X):
        return float((X - gt).norm(dim=-1).nanmean())

    def seg_std(X):  # per segment over the frames where it is known, then the mean
        L = tri.segment_lengths(X, S).numpy()
        return float(np.nanmean(np.nanstd(L, axis=0)))

    def timed(fn):
        times, out = [], None
        for _ in range(args.repeats):
            t1 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t1)
        return out, statistics.median(times)

    def prep():
        return tri.normalized_observations(xy, K, dist).permute(1, 2, 0, 3), conf.permute(1, 2, 0)

    (xn, cf), t_prep = timed(prep)
    rows = []
    X, dt = timed(lambda: tri.dlt(Rt, xn, torch.isfinite(xn).all(-1).to(xn.dtype)))
    rows.append(("plain DLT (all detections)", X, dt))
    X, dt = timed(lambda: tri.dlt(Rt, xn, inlier))
    rows.append(("oracle DLT (true inliers only)", X, dt))
    X, dt = timed(lambda: tri.robust_dlt(Rt, focal, xn, cf))
    rows.append(("robust DLT (confidence, IRLS Cauchy)", X, dt))
    (X0, inl), dt_r = timed(lambda: tri.ransac_dlt(Rt, focal, xn, cf))
    rows.append(("RANSAC-DLT", X0, dt_r))

    def run_bpst():
        X0, inl = tri.ransac_dlt(Rt, focal, xn, cf)
        lengths = torch.nanmedian(tri.segment_lengths(X0, S), dim=0).values
        return tri.bpst(Rt, focal, xn, cf * inl.to(cf.dtype), X0, S, lengths, max_iter=50).points

    X, dt = timed(run_bpst)
    rows.append(("BPST (RANSAC-DLT + joint optimisation)", X, dt))
    print(f"undistortion of all observations: {t_prep:.2f} s (shared by every method)")
    print(f"{'method':<42} {'MPJPE mm':>9} {'segment std mm':>15} {'time s':>7}")
    for name, X, dt in rows:
        print(f"{name:<42} {mpjpe(X):>9.4f} {seg_std(X):>15.4f} {dt:>7.2f}")
    print(f"ground truth segment std: {seg_std(gt):.2e} mm ({len(S)} rigid segments)")
    fast_motion(args)
    return rows


def make_chain(frames: int, seed: int, fps: float = 200.0):
    """A 41-point kinematic chain (three limbs off a trunk, 10 mm links) whose joints swing
    at 2-12 Hz: fast motion with rigid links, in front of the bee's 6-camera rig."""
    from animrecon.synth.rig import ring_rig

    rng = np.random.default_rng(seed)
    K = 41
    parent = np.array([-1] + [max(0, i - 1) if i % 10 else 0 for i in range(1, K)])
    rest = rng.normal(0, 1, (K, 3))
    rest /= np.linalg.norm(rest, axis=1, keepdims=True)
    t = np.arange(frames) / fps
    freq = rng.uniform(2, 12, (K, 3))
    phase = rng.uniform(0, 2 * np.pi, (K, 3))
    amp = rng.uniform(0.2, 0.8, (K, 3))
    angles = amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])  # (T, K, 3)
    import cv2

    X = np.zeros((frames, K, 3))
    for f in range(frames):
        Rw = [np.eye(3)] * K
        for k in range(1, K):
            Rk = Rw[parent[k]] @ cv2.Rodrigues(angles[f, k])[0]
            Rw[k] = Rk
            X[f, k] = X[f, parent[k]] + 10.0 * Rk @ rest[k]
    X += np.array([0.0, 0.0, -2.0]) + 5.0 * np.sin(2 * np.pi * 0.5 * t)[:, None, None]
    cams = ring_rig(6, (1000, 800), rng, target=(0.0, 0.0, -2.0))
    return cams, X, parent, rng


def fast_motion(args) -> None:
    from animrecon.config import TriangulateConfig
    from animrecon.core import triangulation as tri
    from animrecon.core.cameras import project
    from animrecon.stages.triangulate import robust_settings

    cams, X, parent, rng = make_chain(args.frames, args.seed + 1)
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    K, dist, R, t = (f64(cams[k]) for k in ("K", "dist", "R", "t"))
    uv = project(f64(X)[None], K[:, None], dist[:, None], R[:, None], t[:, None]).numpy()
    xy = uv + rng.normal(0, 1.0, uv.shape)
    bad = rng.random(uv.shape[:-1]) < 0.02
    xy[bad] += rng.uniform(-80, 80, (int(bad.sum()), 2))
    Rt = torch.cat([R, t[..., None]], -1)
    focal = (K[:, 0, 0] + K[:, 1, 1]) / 2
    xn = tri.normalized_observations(f64(xy), K, dist).permute(1, 2, 0, 3)
    cf = torch.ones(xn.shape[:-1], dtype=torch.float64)
    S = torch.tensor([[parent[k], k] for k in range(1, len(parent))])
    gt = f64(X)
    frames = np.arange(args.frames)
    err = lambda P: float((P - gt).norm(dim=-1).nanmean())  # noqa: E731
    speed = np.linalg.norm(np.diff(X, axis=0), axis=-1).mean() * 200
    print(f"\nfast motion: {args.frames} frames x 6 views x 41 points of a chain swinging at 2-12 Hz "
          f"(mean speed {speed:.0f} mm/s at 200 FPS), 1 px noise, 2% outliers")

    def default():
        X0, inl, robust = robust_settings(Rt, focal, xn, cf, TriangulateConfig(), frames, cams["image_size"])
        lengths = torch.nanmedian(tri.segment_lengths(X0, S), dim=0).values
        out = tri.bpst(Rt, focal, xn, cf * inl.to(cf.dtype), X0, S, lengths, threshold=robust["threshold_px"],
                       lambda_t=robust["lambda_t"], max_iter=50, frames=frames)
        return out.points, X0, inl, robust

    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        P, X0, inl, robust = default()
        times.append(time.perf_counter() - t0)
    w = cf * inl.to(cf.dtype)
    lengths = torch.nanmedian(tri.segment_lengths(X0, S), dim=0).values
    sweep = {}
    for lam in (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0):
        sweep[lam] = err(tri.bpst(Rt, focal, xn, w, X0, S, lengths, threshold=robust["threshold_px"], lambda_t=lam,
                                  max_iter=50, frames=frames).points)
    best = min(sweep, key=sweep.get)
    print(f"noise measured {robust['noise_px']:.2f} px (true 1.00); RANSAC {robust['ransac_threshold_px']:.2f} px, "
          f"kernel {robust['threshold_px']:.2f} px; lambda_t cross-validated {robust['lambda_t']:.3g}")
    print("fixed lambda_t sweep, MPJPE mm: " + ", ".join(f"{k:g}: {v:.4f}" for k, v in sweep.items()))
    print(f"RANSAC-DLT {err(X0):.4f} mm; BPST default {err(P):.4f} mm; best fixed ({best:g}) {sweep[best]:.4f} mm: "
          f"default / best = {err(P) / sweep[best]:.3f} (target < 1.10); the old default lambda_t 1: {sweep[1.0]:.4f} mm")
    print(f"time of the default (RANSAC until its threshold fits the noise, cross-validation, BPST) on {args.frames} x 6 x 41: median "
          f"{statistics.median(times):.1f} s of {args.repeats} runs (target < 5 s)")


if __name__ == "__main__":
    main()

"""Triangulation accuracy and speed on a synthetic bee (BioMTBee-like rig).

6 views at 1000x800, 41 keypoints, 2,000 frames at 200 FPS; 1 px noise, 5% gross outliers,
2% left/right swaps, occlusion from an exact depth test; ground-truth cameras. Compares plain
per-frame DLT, the oracle (DLT of the inlier detections only, known from the truth), a
confidence-weighted robust (IRLS, Cauchy) DLT, RANSAC-DLT, and BPST (RANSAC-DLT + joint
optimisation). Prints MPJPE (mm), the std of rigid segment lengths across frames (mm) and
times (median of --repeats runs).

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
    from animrecon.stages.synth import keypoint_tolerance
    from animrecon.synth.bee import build_bee
    from animrecon.synth.motion import bee_motion
    from animrecon.synth.observe import mirror_index, observe_keypoints
    from animrecon.synth.render import keypoint_visibility_exact
    from animrecon.synth.rig import ring_rig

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
    return rows


if __name__ == "__main__":
    main()

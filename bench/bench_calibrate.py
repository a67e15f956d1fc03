"""Calibration from keypoints alone on a synthetic bee (the triangulation bench's data).

6 views at 1000x800, 41 keypoints, 2,000 frames at 200 FPS, 1 px noise, 5% gross outliers,
2% left/right swaps, occlusion; true intrinsics, unknown extrinsics. Runs what
``animrecon calibrate`` runs (300 evenly spaced frames, multi-start SfM, bundle adjustment,
scale from a known keypoint distance) and prints, after a similarity alignment to the truth,
rotation and camera-centre errors, the median reprojection error against the noise, the
scale error and the time (median of --repeats runs).

    python bench/bench_calibrate.py [--frames 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> None:
    from bench_triangulate import make_data

    from animrecon.config import CalibrateConfig
    from animrecon.core import sfm
    from animrecon.core.metrics import camera_errors
    from animrecon.core.quality import calibration_gate, detection_noise

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cams, KP, obs, vis, S = make_data(args.frames, args.seed)
    cfg = CalibrateConfig()
    C, T, K = 6, args.frames, KP.shape[1]
    focal = (cams["K"][:, 0, 0] + cams["K"][:, 1, 1]) / 2
    # the known length: the rigid pair seen together most often (as synth writes into animrecon.yaml)
    both = [(int(((vis[:, :, a] & vis[:, :, b]).sum(0) >= 2).sum()), int(a), int(b)) for a, b in S.tolist()]
    _, a, b = max(both)
    true_length = float(np.linalg.norm(KP[0, a] - KP[0, b]))

    noise = detection_noise(obs["xy"], obs["likelihood"], None, cfg.min_confidence)
    th = sfm.thresholds(noise, cfg.threshold_px, cfg.ba_threshold_px)

    def calibrate():
        frames = np.unique(np.linspace(0, T - 1, min(T, cfg.max_frames)).round().astype(int))
        o = sfm.observations(obs["xy"], obs["likelihood"], cams["K"], cams["dist"], frames, cfg.min_confidence)
        sol = sfm.multistart(
            o, C, T * K, focal, threshold_px=th["threshold_px"], min_matches=cfg.min_matches, starts=cfg.starts,
            kernel=cfg.kernel, ba_threshold_px=th["ba_threshold_px"], ba_iterations=cfg.ba_iterations)
        R, t, err, failed, tried = sol.R, sol.t, sol.errors, sol.failed, sol.tried
        rows = sfm.observations(obs["xy"][:, :, [a, b]], obs["likelihood"][:, :, [a, b]], cams["K"], cams["dist"],
                            np.arange(T), cfg.min_confidence)
        Xab = sfm.triangulate(R, t, rows, 2 * T)
        s = true_length / float(np.nanmedian(np.linalg.norm(Xab[0::2] - Xab[1::2], axis=1)))
        return {c: R[c] for c in range(C)}, {c: t[c] * s for c in range(C)}, err, failed, tried

    times, result = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        result = calibrate()
        times.append(time.perf_counter() - t0)
    R, t, err, failed, tried = result
    pred = {"K": cams["K"], "dist": cams["dist"], "R": np.stack([R[c] for c in range(C)]),
            "t": np.stack([t[c] for c in range(C)])}
    e = camera_errors(pred, {k: cams[k] for k in ("K", "dist", "R", "t")})
    distance = float(np.linalg.norm(-np.einsum("cji,cj->ci", cams["R"], cams["t"]), axis=1).mean())
    inl = err[np.isfinite(err) & (err < 3 * th["ba_threshold_px"])]
    # the median of |noise| for 1 px Gaussian noise per axis is sqrt(2 ln 2) = 1.177 px
    print(f"calibration from keypoints: {T} frames ({cfg.max_frames} used), 6 views, 1 px noise; "
          f"{len(tried)} starts, failed cameras: {failed or 'none'}; thresholds from the measured noise "
          f"{th['noise_px']:.2f} px: RANSAC {th['threshold_px']:.2f} px, bundle adjustment {th['ba_threshold_px']:.2f} px")
    print(f"rotation error: mean {e['mean_rotation_deg']:.4f} deg, max {max(e['rotation_deg']):.4f} deg")
    print(f"camera-centre error: mean {e['mean_center_error']:.4f} mm = {100 * e['mean_center_error'] / distance:.4f}% "
          f"of the {distance:.0f} mm working distance, max {100 * max(e['center_error']) / distance:.4f}%")
    print(f"median reprojection error of inlier detections: {np.median(inl):.3f} px "
          f"(|noise| median 1.177 px: ratio {np.median(inl) / 1.177:.3f})")
    print(f"reprojection error of scene points through the estimated vs the true cameras: "
          f"{e['mean_reprojection_px']:.3f} px")
    print(f"scale error with the known length ({true_length:.3f} mm): {100 * abs(e['alignment_scale'] - 1):.3f}%")
    print(f"time: median {statistics.median(times):.1f} s of {args.repeats} runs")
    # the quality gate calibrate ends with: the estimate passes it; one camera turned 2 degrees fails it
    for label, turn in (("as estimated", 0.0), ("camera 3 turned 2 deg", 2.0)):
        Rg, tg = dict(R), dict(t)
        if turn:
            import cv2

            Q = cv2.Rodrigues(np.array([0.0, np.deg2rad(turn), 0.0]))[0]
            Rg[2], tg[2] = Q @ Rg[2], Q @ tg[2]
        t0 = time.perf_counter()
        gate = calibration_gate(obs["xy"], obs["likelihood"], noise, cams["K"], cams["dist"], list(range(C)), Rg, tg,
                                frames=cfg.gate_frames, min_confidence=cfg.min_confidence,
                                noise_factor=cfg.gate_noise_factor)
        g = gate["cameras"]
        print(f"quality gate, {label}: {time.perf_counter() - t0:.1f} s for {gate['frames']} frames; noise "
              + ", ".join(f"{g[c]['noise_px']:.2f}" for c in range(C)) + " px (true 1.00); median "
              + ", ".join(f"{g[c]['median_px']:.2f}" for c in range(C)) + " px; inconsistent: "
              + (", ".join(f"camera {c + 1}" for c in range(C) if not g[c]["consistent"]) or "none"))


if __name__ == "__main__":
    main()

"""The keypoint pipeline under real-recording conditions: ``animrecon synth human``.

4 portrait cameras at 1088x1920, 3-5 m away; a walking person with fast kicks and punches and
a bystander; OpenPose BODY_25B detections with heavy-tailed 5-20 px noise, limb swaps, long
occlusions and wrong-person keypoints. For each seed, the commands a user runs, with no
setting made by hand:

1. ``import-keypoints raw/openpose`` (the same person kept in every camera);
2. ``calibrate`` from the keypoints alone: rotation and centre error against the truth after a
   similarity, or the one-line reason it failed;
3. ``evaluate truth/cameras.h5 keypoints2d.h5``: leave-one-camera-out reprojection (triangulate
   from the other cameras, project into the one left out) of plain DLT and of BPST's defaults;
4. ``triangulate-bpst --cameras truth/cameras.h5`` and its MPJPE against the true 3D keypoints.

Prints a line per seed and the medians over seeds.

    python bench/bench_human.py [--seeds 0 1 2] [--frames 600]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


def run_seed(root: Path, seed: int, frames: int) -> dict:
    from animrecon.cli import main

    out = root / f"human{seed}"
    def ok(*args) -> bool:  # inside the project, as a user runs it; its tables are not the bench's output
        before = os.getcwd()
        try:
            os.chdir(out)
            with contextlib.redirect_stdout(io.StringIO()):
                return main(["-q", "-p", str(out), *map(str, args)]) == 0
        finally:
            os.chdir(before)

    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["-q", "synth", "human", "--out", str(out), "--seed", str(seed), "--frames", str(frames)]) == 0
    row = {"seed": seed}
    assert ok("import-keypoints", "raw/openpose")
    t0 = time.perf_counter()
    if ok("calibrate"):
        row["calibrate_s"] = time.perf_counter() - t0
        assert ok("evaluate", "cameras.h5", "truth/cameras.h5", "--out", "reports/cameras_vs_truth.json")
        cam = json.loads((out / "reports" / "cameras_vs_truth.json").read_text())["cameras"]
        row["rotation_deg"], row["centre_m"] = cam["mean_rotation_deg"], cam["mean_center_error"]
    else:
        row["calibrate"] = "failed"
    assert ok("evaluate", "truth/cameras.h5", "keypoints2d.h5", "--out", "reports/loo.json")
    loo = json.loads((out / "reports" / "loo.json").read_text())["leave_one_camera_out"]
    row["loo_dlt_px"], row["loo_bpst_px"] = loo["dlt"]["median_px"], loo["bpst"]["median_px"]
    row["loo_dlt_p90"], row["loo_bpst_p90"] = loo["dlt"]["p90_px"], loo["bpst"]["p90_px"]
    t0 = time.perf_counter()
    assert ok("triangulate-bpst", "--cameras", "truth/cameras.h5", "--out", "points_truecams.h5")
    row["triangulate_s"] = time.perf_counter() - t0
    assert ok("evaluate", "points_truecams.h5", "truth/keypoints3d.h5", "--out", "reports/points.json")
    pts = json.loads((out / "reports" / "points.json").read_text())["keypoints"]
    row["mpjpe_mm"] = 1000 * pts["mpjpe"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=600)
    args = ap.parse_args()
    print(f"synth human: 4 cameras at 1088x1920, {args.frames} frames at 60 FPS, seeds {args.seeds}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            r = run_seed(Path(tmp), seed, args.frames)
            rows.append(r)
            cal = (f"rotation {r['rotation_deg']:.3f} deg, centre {1000 * r['centre_m']:.0f} mm "
                   f"({r['calibrate_s']:.1f} s)") if "rotation_deg" in r else "FAILED (one-line reason)"
            print(f"seed {seed}: calibrate from keypoints: {cal}; leave-one-camera-out median (p90) px: "
                  f"DLT {r['loo_dlt_px']:.2f} ({r['loo_dlt_p90']:.1f}), BPST {r['loo_bpst_px']:.2f} "
                  f"({r['loo_bpst_p90']:.1f}); BPST with the true cameras: MPJPE {r['mpjpe_mm']:.1f} mm "
                  f"({r['triangulate_s']:.1f} s)")
    med = lambda k: statistics.median(r[k] for r in rows if k in r)  # noqa: E731
    done = [r for r in rows if "rotation_deg" in r]
    print(f"median over {len(rows)} seeds: calibration {len(done)} of {len(rows)} converged, rotation "
          f"{med('rotation_deg') if done else float('nan'):.3f} deg (target < 1, or a one-line failure); "
          f"leave-one-camera-out DLT {med('loo_dlt_px'):.2f} px vs BPST {med('loo_bpst_px'):.2f} px "
          f"(BPST / DLT = {med('loo_bpst_px') / med('loo_dlt_px'):.2f}, target < 1); MPJPE {med('mpjpe_mm'):.1f} mm")


if __name__ == "__main__":
    main()

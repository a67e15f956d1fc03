"""animrecon fit on `animrecon synth small`: accuracy, the ablations, and Stage II speed.

1. The demo pipeline (synth small -> segment-import -> calibrate -> triangulate-bpst), then
   the fit with all terms and with each of --no-kine, --no-mask, --no-sym, --no-rest and
   --no-rest --no-kine: mesh-keypoint
   MPJPE against the BPST input's (both after one similarity for the sequence: the calibrated
   world is the first camera's), mean mask IoU, joint-limit violations (any, and > 10 degrees) and the
   bilateral length discrepancy, the joint angles' RMSE against the truth. Targets: MPJPE below BPST's, IoU >= 0.90, violations < 2%,
   discrepancy < 2%; and the paper's ablation directions (no E_kine: violations rise; no
   E_mask: IoU falls; no E_sym: discrepancy rises; and E_rest's: without it the angles' error
   rises). With E_rest the angles keep inside their limits without E_kine on this recording:
   E_kine's direction shows without E_rest.
2. Stage II seconds per frame (median over frames) at 6 views x 128x128 and at bee-dbs size
   (6 views x 1000x800), with the true cameras and keypoints (speed only).

    python bench/bench_fit.py [--frames 30] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from common import cli  # bench/common.py, beside this script


def run(*args) -> None:
    cli(*args)  # inside the -p project: the paths below are the project's files


def metrics(project: Path, fit: str) -> dict:
    run("-p", project, "evaluate", fit, "truth/pose.h5", "-o", "reports/m_fit.json")
    m = json.loads((project / "reports" / "m_fit.json").read_text())
    run("-p", project, "evaluate", fit.replace(".h5", "_masks.h5"), "masks.h5", "-o", "reports/m_mask.json")
    iou = json.loads((project / "reports" / "m_mask.json").read_text())["masks"]["iou"]
    a = m["joint_angles"]
    from animrecon.core.metrics import joint_violation_rates
    from animrecon.io.artifact import read_artifact
    from animrecon.io.template import read_template

    f = read_artifact(project / fit, "animrecon.fit")
    rates = joint_violation_rates(f["theta"], read_template(project / "template.h5").joint_limits, np.deg2rad([0, 10]))
    seconds = f["stage2_seconds"]
    free = read_template(project / "template.h5").free_axes.numpy().astype(bool)
    truth = read_artifact(project / "truth" / "pose.h5")["theta"]
    angles = float(np.degrees(np.sqrt(np.mean((f["theta"][:, free] - truth[:, free]) ** 2))))
    return {"mpjpe": m["keypoints"]["sequence_aligned"]["mpjpe"], "iou": iou,
            "viol0": 100 * float(rates[0].mean()), "viol10": 100 * float(rates[1].mean()),
            "bilateral": 100 * a["bilateral"]["rel"], "angles": angles,
            "s_per_frame": float(statistics.median(seconds))}


def speed(work: Path, name: str, size: str) -> float:
    p = work / name
    run("synth", "small", "--out", p, "--cameras", 6, "--size", size, "--frames", 4, "--seed", 1)
    shutil.copy(p / "truth" / "cameras.h5", p / "cameras.h5")
    run("-p", p, "segment-import")
    run("-p", p, "fit", "--keypoints", "truth/keypoints3d.h5")
    import h5py

    with h5py.File(p / "fit.h5") as f:
        return float(statistics.median(f["stage2_seconds"][()]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=None, help="fit only the first N frames (default: all 30)")
    ap.add_argument("--work", type=Path, default=None, help="folder for the projects (default: a temporary one)")
    ap.add_argument("--no-speed", action="store_true", help="skip the two Stage II speed runs (6 views, 128 and 1000 px)")
    args = ap.parse_args()
    import torch

    work = args.work or Path(tempfile.mkdtemp(prefix="bench_fit_"))
    p = work / "small"
    t0 = time.perf_counter()
    if not (p / "points3d.h5").exists():
        run("synth", "small", "--out", p, "--seed", 0)
        run("-p", p, "segment-import")
        run("-p", p, "calibrate")
        run("-p", p, "triangulate-bpst")
    limit = ["--max-frames", args.frames] if args.frames else []
    run("-p", p, "evaluate", "points3d.h5", "truth/keypoints3d.h5", "-o", "reports/m_bpst.json")
    bpst = json.loads((p / "reports" / "m_bpst.json").read_text())["keypoints"]["sequence_aligned"]["mpjpe"]
    print(f"fit on synth small (4 views, 320x240, {args.frames or 30} frames), torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads; BPST input MPJPE {bpst:.3f} mm")
    print(f"{'run':<12} {'MPJPE mm':>9} {'mask IoU':>9} {'viol>0°':>9} {'viol>10°':>9} {'bilat. %':>9} {'angles °':>9} "
          f"{'s/frame':>8}")
    rows = {}
    for name, flags in (("full", []), ("no-kine", ["--no-kine"]), ("no-mask", ["--no-mask"]), ("no-sym", ["--no-sym"]),
                        ("no-rest", ["--no-rest"]), ("no-rest-kine", ["--no-rest", "--no-kine"])):
        out = f"fit_{name}.h5"
        run("-p", p, "fit", "-o", out, *flags, *limit)
        r = rows[name] = metrics(p, out)
        print(f"{name:<12} {r['mpjpe']:>9.3f} {r['iou']:>9.3f} {r['viol0']:>8.2f}% {r['viol10']:>8.2f}% {r['bilateral']:>8.2f}% "
              f"{r['angles']:>9.2f} {r['s_per_frame']:>8.2f}", flush=True)
    f = rows["full"]
    checks = [("MPJPE below the BPST input's", f["mpjpe"] < bpst), ("mask IoU >= 0.90", f["iou"] >= 0.90),
              ("violations > 10 deg under 2%", f["viol10"] < 2), ("bilateral discrepancy under 2%", f["bilateral"] < 2),
              ("no E_kine: violations rise (any violation)", rows["no-kine"]["viol0"] > f["viol0"]),
              ("no E_kine: violations > 10 deg rise", rows["no-kine"]["viol10"] > f["viol10"]),
              ("no E_mask: IoU falls", rows["no-mask"]["iou"] < f["iou"]),
              ("no E_sym: discrepancy rises", rows["no-sym"]["bilateral"] > f["bilateral"]),
              ("no E_rest: joint-angle error against the truth rises", rows["no-rest"]["angles"] > f["angles"]),
              ("no E_rest, no E_kine: violations rise over no E_rest", rows["no-rest-kine"]["viol0"] > rows["no-rest"]["viol0"])]
    for text, ok in checks:
        print(f"  {'ok  ' if ok else 'MISS'} {text}")
    if not args.no_speed:
        print(f"Stage II seconds per frame (median): 6 views x 128x128 {speed(work, 's128', '128x128'):.2f} s; "
              f"6 views x 1000x800 (bee-dbs size) {speed(work, 'sdbs', '1000x800'):.2f} s")
    print(f"total {time.perf_counter() - t0:.0f} s; projects in {work}")


if __name__ == "__main__":
    main()

"""Livestock body measurement (cattle SSM pipeline) on synthetic depth data, with ground truth.

1. Animals: `animrecon synth pig` with several seeds (each its own individual, bone scales and
   size, and walking pose, seen by three depth cameras), each through clean-cloud (PNG views)
   -> scan-keypoints -> fit --points -> measure. MAPE per measurement against the truth,
   pose-normalised and raw (the paper's Tables 1-2: with and without pose normalisation;
   target < 3% each, normalised), and seconds of fit + measure per animal (target < 10 s).
2. The same animals fitted with a shape model (build-ssm on a synthetic population of
   ``--population`` individuals, 23 components): MAPE per measurement, and the model's
   leave-one-out generalization with 23 components.
3. SSDR (py-dem-bones) on the PIG posed in 30 random poses: the share of vertices whose
   dominant bone is the published weights' (target >= 90%) and the vertex RMSE; also with the
   bone motions from poses off by 1 degree of noise (as fitted poses would be).

    python bench/bench_livestock.py [--animals 6] [--population 40] [--work DIR] [--pig DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from common import cli  # noqa: E402  (bench/common.py, beside this script)

from animrecon.io.bundled import model_dir


def mape(pred_path: Path, truth_csv: Path) -> tuple[list[str], np.ndarray]:
    from animrecon.io.measurements import read_measurements

    s, names, v = read_measurements(pred_path)
    st, nt, vt = read_measurements(truth_csv)
    assert s == st and names == nt, (s, st)
    return names, 100 * np.abs(v[0] / vt[0] - 1)


def animals(work: Path, pig: Path, n: int, ssm: Path | None) -> dict:
    rows = {"normalised": [], "raw": [], "ssm": []}
    seconds = []
    for i in range(n):
        p = work / f"animal{i:02d}"
        cli("synth", "pig", "--out", p, "--model", pig, "--seed", 100 + i)
        cli("-p", p, "clean-cloud", p / "raw" / "depth_png")  # paths on the command line are the shell's
        cli("-p", p, "scan-keypoints")
        t = cli("-p", p, "fit", "--points", p / "cloud.ply") + cli("-p", p, "measure", p / "fit.h5")
        seconds.append(t)
        names, m = mape(p / "measurements.h5", p / "truth" / "measurements.csv")
        rows["normalised"].append(m)
        rows["raw"].append(mape(p / "measurements_raw.h5", p / "truth" / "measurements.csv")[1])
        if ssm is not None:
            cli("-p", p, "fit", "--points", p / "cloud.ply", "--ssm", ssm, "-o", p / "fit_ssm.h5")
            cli("-p", p, "measure", p / "fit_ssm.h5", "-o", p / "m_ssm.h5")
            rows["ssm"].append(mape(p / "m_ssm.h5", p / "truth" / "measurements.csv")[1])
        print(f"  animal {i}: fit + measure {t:.1f} s, mean MAPE {m.mean():.2f}%", flush=True)
    return {"names": names, "seconds": seconds, **{k: np.array(v) for k, v in rows.items()}}


def population(work: Path, pig: Path, n: int) -> tuple[Path, dict]:
    p = work / "population"
    cli("synth", "pig", "--out", p, "--model", pig, "--seed", 7, "--population", n)
    t = cli("-p", p, "build-ssm", p / "raw" / "population" / "shapes", "--poses", p / "truth" / "population_pose.h5")
    report = json.loads((p / "reports" / "build_ssm.json").read_text())
    report["seconds"] = t
    return p / "ssm.h5", report


def ssdr(pig: Path, poses: int = 30, noise_deg: float = 1.0) -> list[tuple[str, float, float, float]]:
    from animrecon.io.pig import load_pig
    from animrecon.models.ssm import bone_motion, ssdr_weights
    from animrecon.synth.pig_scene import random_pose

    T = load_pig(pig)
    rng = np.random.default_rng(0)
    thetas = [random_pose(T, rng, sd=0.25) for _ in range(poses)]
    W0 = T.weights.to_dense().numpy()
    out = []
    for label, noise in (("exact bone motions", 0.0), (f"poses off by {noise_deg:g} deg", noise_deg)):
        posed, motions = [], []
        for th in thetas:
            rest, v, _ = bone_motion(T, th)
            off = th + np.deg2rad(noise) * rng.standard_normal(th.shape) * (T.parents.numpy() >= 0)[:, None]
            motions.append(bone_motion(T, off)[2])
            posed.append(v)
        t = time.perf_counter()
        W, rmse = ssdr_weights(rest[None], np.stack(posed), np.zeros(poses, int), np.stack(motions), T.faces.numpy())
        out.append((label, float((W.argmax(1) == W0.argmax(1)).mean()), rmse, time.perf_counter() - t))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--animals", type=int, default=6)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--pig", type=Path, default=model_dir("pig"))
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_livestock_"))
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    print(f"bench_livestock: {args.animals} animals, population {args.population}, work {work}")

    ssm, report = population(work, args.pig, args.population)
    res = animals(work, args.pig, args.animals, ssm)
    names = res["names"]
    print(f"\n1-2. MAPE (%) per measurement over {args.animals} synthetic animals (median of the animals' "
          "errors in brackets)")
    print(f"| measurement | normalised | raw pose | normalised, SSM ({report['components']} comp.) |")
    print("|---|---|---|---|")
    for j, n in enumerate(names):
        cells = [f"{res[k][:, j].mean():.2f} ({np.median(res[k][:, j]):.2f})" for k in ("normalised", "raw", "ssm")]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print("| **mean** | " + " | ".join(f"{res[k].mean():.2f}" for k in ("normalised", "raw", "ssm")) + " |")
    worst = res["normalised"].mean(0).max()
    print(f"\nworst measurement, normalised: {worst:.2f}% (target < 3%)")
    print(f"fit --points + measure: median {np.median(res['seconds']):.1f} s per animal "
          f"(min {min(res['seconds']):.1f}, max {max(res['seconds']):.1f}; target < 10 s)")
    print(f"\nSSM of {report['shapes']} synthetic individuals: {report['components']} components, "
          f"{100 * report['explained']:.1f}% of the variance; leave-one-out generalization "
          f"{1000 * report['generalization']:.2f} mm with {report['generalization_components']} components; "
          f"build-ssm {report['seconds']:.1f} s")
    print("\n3. SSDR on the PIG in 30 random poses (py-dem-bones, bone motions held fixed)")
    print("| bone motions | dominant bone as published | RMSE (mm) | seconds |")
    print("|---|---|---|---|")
    for label, agree, rmse, secs in ssdr(args.pig):
        print(f"| {label} | {100 * agree:.1f}% | {1000 * rmse:.3f} | {secs:.1f} |")


if __name__ == "__main__":
    main()

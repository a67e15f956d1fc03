"""Cattle from a Kinect v2 rig, with the PIG as the only quadruped template: ``synth cattle``.

Each animal is the PIG re-proportioned to a cow (long legs, long deep body, 2.6 times the
size), filmed by three Kinect v2 cameras as the rig leaves it: 512x424 depth PNGs, DeepLabCut
keypoints on the 1920x1080 colour images under a cattle project's names (a CSV without its
scorer row), side-to-top poses as plain-text matrices. The chain runs from those raw files:

    clean-cloud raw/depth_png; scan-keypoints raw/dlc_color --depth raw/depth_png;
    fit --points cloud.ply; measure; evaluate measurements.h5 truth/measurements.csv

First with the PIG, then with a template adapted to cattle (``adapt-template``) from the
free-shape fits (``fit_points.shape_sd: 0.5``, ``iters: 400``, at twice the default points and
vertices, ``refresh: 5``: the template is made once) of --adapt other animals. Prints, per
measurement, the MAPE with either template (median over the --seeds animals), the flags
measure raised, and the chain's time per animal (in-process, imports excluded).

    python bench/bench_cattle.py [--pig DIR] [--seeds 0 10] [--adapt 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from animrecon.io.bundled import model_dir


def cli(*args) -> None:
    from animrecon.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(["-q", *map(str, args)])
    if code != 0:
        raise SystemExit(f"animrecon {' '.join(map(str, args))}: exit {code}")


def set_config(folder: Path, section: str, **values) -> None:
    path = folder / "animrecon.yaml"
    cfg = yaml.safe_load(path.read_text()) or {}
    cfg.setdefault(section, {}).update(values)
    path.write_text(yaml.safe_dump(cfg))


PREP: list[float] = []  # seconds of clean-cloud + scan-keypoints per animal


def chain(folder: Path, template: Path, tag: str) -> tuple[dict, float, list[str]]:
    """MAPE per measurement (%), seconds of fit + measure, flagged measurements of one animal
    and template (clean-cloud and scan-keypoints first, once per animal: :data:`PREP`)."""
    if not (folder / "cloud.ply").exists():  # once per animal, whatever the template
        t0 = time.perf_counter()
        cli("-p", folder, "clean-cloud", folder / "raw" / "depth_png")
        cli("-p", folder, "scan-keypoints", folder / "raw" / "dlc_color", "--depth", folder / "raw" / "depth_png")
        PREP.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    cli("-p", folder, "fit", template, "--points", folder / "cloud.ply", "-o", folder / f"fit_{tag}.h5")
    cli("-p", folder, "measure", folder / f"fit_{tag}.h5", "--template", template, "-o", folder / f"m_{tag}.h5")
    seconds = time.perf_counter() - t0
    cli("-p", folder, "evaluate", folder / f"m_{tag}.h5", folder / "truth" / "measurements.csv",
        "-o", folder / f"e_{tag}.json")
    per = json.loads((folder / f"e_{tag}.json").read_text())["measurements"]["per_measurement"]
    flagged = json.loads((folder / "reports" / f"m_{tag}.json").read_text())["flagged"]
    return {k: v["mape"] for k, v in per.items()}, seconds, flagged


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pig", type=Path, default=model_dir("pig"), help="the PIG model folder")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 10], help="animals measured")
    ap.add_argument("--adapt", type=int, default=3, help="other animals the cattle template is adapted from")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        fits = []
        for seed in range(100, 100 + args.adapt):
            folder = root / f"scan{seed}"
            cli("synth", "cattle", "--out", folder, "--seed", seed, "--model", args.pig)
            set_config(folder, "fit_points", shape_sd=0.5, iters=400, max_points=20000, max_vertices=4000, refresh=5)
            chain(folder, folder / "template.h5", "free")
            fits.append(folder / "fit_free.h5")
        adapted = root / "cattle_template.h5"
        cli("-p", root / "scan100", "adapt-template", *fits, "--template", root / "scan100" / "template.h5",
            "-o", adapted)
        print(f"adapted template from {args.adapt} free-shape fits in {time.perf_counter() - t0:.0f} s")
        results = {"PIG": [], "adapted": []}
        times, flags = {"PIG": [], "adapted": []}, {"PIG": [], "adapted": []}
        for seed in args.seeds:
            folder = root / f"cow{seed}"
            cli("synth", "cattle", "--out", folder, "--seed", seed, "--model", args.pig)
            for name, template in (("PIG", folder / "template.h5"), ("adapted", adapted)):
                mape, seconds, flagged = chain(folder, template, name)
                results[name].append(mape)
                times[name].append(seconds)
                flags[name].append(flagged)
    names = list(results["PIG"][0])
    med = {k: {n: statistics.median(r[n] for r in results[k]) for n in names} for k in results}
    print(f"{len(args.seeds)} animals (seeds {args.seeds}); MAPE %, median over animals:")
    print(f"{'measurement':<22}{'PIG':>8}{'adapted':>9}")
    for n in names:
        print(f"{n:<22}{med['PIG'][n]:>8.2f}{med['adapted'][n]:>9.2f}")
    mean = {k: statistics.mean(med[k].values()) for k in med}
    print(f"{'mean':<22}{mean['PIG']:>8.2f}{mean['adapted']:>9.2f}  (adapted / PIG = {mean['adapted'] / mean['PIG']:.2f}, "
          "target <= 0.5)")
    for k in ("PIG", "adapted"):
        worst = max(med[k], key=med[k].get)
        print(f"{k}: worst {worst} {med[k][worst]:.2f}% (target < 5 on every one); flagged by measure: "
              f"{sorted({f for fl in flags[k] for f in fl}) or 'none'}; fit + measure median "
              f"{statistics.median(times[k]):.1f} s per animal")
    print(f"clean-cloud + scan-keypoints: median {statistics.median(PREP):.1f} s per animal; the whole chain from the "
          f"raw files: {statistics.median(PREP) + statistics.median(times['adapted']):.1f} s (target < 10 s)")


if __name__ == "__main__":
    main()

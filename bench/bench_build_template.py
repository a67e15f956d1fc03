"""animrecon build-template: accuracy on the synth CT and on the PIG mesh, and speed at 512^3.

1. `animrecon synth small`'s CT (0.1 mm voxels) with the true skeleton spec (export-skeleton
   of the true template): mean distance of the built surface to the true one, in voxels
   (target < 1.5), both ways; then both templates posed with the same random joint angles
   (10 poses, 15 degrees): mean distance of the built posed vertices to the true posed
   surface, as a share of the body length (target < 3%).
2. The PIG mesh with its own joints as the spec: heat-diffusion weights against the PIG's
   published weights, mean absolute difference and the share of vertices whose dominant bone
   matches.
3. A 512^3 volume (the synth bee scaled up) to a finished template: seconds and peak memory
   (targets < 120 s, < 8 GB).

    python bench/bench_build_template.py [--work DIR] [--pig DIR]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import cli  # noqa: E402  (bench/common.py, beside this script)

from animrecon.io.bundled import model_dir


def posed_distance(built, truth, n: int = 10, deg: float = 15.0) -> float:
    import torch

    from animrecon.models.surface import closest_points
    from animrecon.models.template import PoseParams

    g = torch.Generator().manual_seed(0)
    theta = torch.randn(n, truth.num_bones, 3, generator=g, dtype=torch.float64) * np.deg2rad(deg)
    theta = theta * (~truth.locked_axes)
    theta[:, truth.parents < 0] = 0
    out = []
    for t in range(n):
        pb = built(PoseParams(theta=theta[t])).vertices.numpy()
        pt = truth(PoseParams(theta=theta[t])).vertices.numpy()
        out.append(closest_points(pt, truth.faces.numpy(), pb)[1].mean())
    return float(np.mean(out))


def synth_ct(work: Path) -> None:
    import torch

    from animrecon.io.template import read_template
    from animrecon.models.surface import closest_points

    p = work / "small"
    if not (p / "synth.json").exists():
        cli("synth", "small", "--out", p, "--seed", 0)
    cli("-p", p, "export-skeleton", "template.h5", "-o", "skeleton.yaml")
    t0 = time.perf_counter()  # with the project's own config (synth sets the CT's levels)
    cli("-p", p, "--force", "build-template", "raw/ct/scan.tif", "-s", "skeleton.yaml", "-o", "built.h5")
    secs = time.perf_counter() - t0
    built = read_template(p / "built.h5", dtype=torch.float64)
    truth = read_template(p / "template.h5", dtype=torch.float64)
    voxel = json.loads((p / "raw" / "ct" / "scan.json").read_text())["voxel_size"]
    bv, tv = built.vertices.numpy(), truth.vertices.numpy()
    to_truth = closest_points(tv, truth.faces.numpy(), bv)[1].mean() / voxel
    to_built = closest_points(bv, built.faces.numpy(), tv)[1].mean() / voxel
    body = float(np.linalg.norm(np.ptp(tv, 0)))
    posed = posed_distance(built, truth) / body
    print(f"synth CT ({voxel} mm voxels): {len(bv)} vertices, {len(built.faces)} faces in {secs:.1f} s; built -> true "
          f"surface {to_truth:.2f} voxels (target < 1.5), true -> built {to_built:.2f} voxels; posed (10 x 15 deg): "
          f"{100 * posed:.2f}% of the body length (target < 3%)")


def pig(work: Path, pig_dir: Path) -> None:
    import torch

    from animrecon.io.template import read_template

    p = work / "pig"
    p.mkdir(parents=True, exist_ok=True)
    cli("-p", p, "import-template", pig_dir, "--format", "pig-txt", "-o", "pig.h5")
    cli("-p", p, "export-skeleton", "pig.h5", "-o", "skeleton.yaml")
    cfg = p / "bt.yaml"
    cfg.write_text("build_template:\n  fill_holes: true\n")
    t0 = time.perf_counter()
    cli("-p", p, "--config", cfg, "--force", "build-template", "pig.ply", "--from-mesh", "-s", "skeleton.yaml", "-o", "built.h5")
    secs = time.perf_counter() - t0
    a = read_template(p / "pig.h5", dtype=torch.float64)
    b = read_template(p / "built.h5", dtype=torch.float64)
    # the built mesh is the cleaned PIG mesh: match its vertices to the PIG's by position
    from scipy.spatial import cKDTree

    _, idx = cKDTree(a.vertices.numpy()).query(b.vertices.numpy())
    Wa, Wb = a.weights.to_dense().numpy()[idx], b.weights.to_dense().numpy()
    mad = np.abs(Wa - Wb).sum(1).mean() / 2
    match = (Wa.argmax(1) == Wb.argmax(1)).mean()
    P = a.parents.numpy()
    da, db = Wa.argmax(1), Wb.argmax(1)
    near = ((da == db) | (P[da] == db) | (P[db] == da)).mean()
    print(f"PIG mesh ({len(Wb)} vertices, {a.num_bones} bones) in {secs:.1f} s: weights vs the published ones: "
          f"mean absolute difference {mad:.3f} (half the L1 distance per vertex, 0..1), dominant bone matches "
          f"for {100 * match:.1f}% of vertices ({100 * near:.1f}% the same bone or its parent or child)")


def big_worker(work: Path) -> dict:
    from scipy import ndimage

    from animrecon.synth.bee import build_bee
    from animrecon.synth.ct import occupancy

    t = build_bee()
    V, F = t.vertices.numpy(), t.faces.numpy()
    lo, hi = V.min(0) - 0.5, V.max(0) + 0.5
    voxel = float((hi - lo).max() / 511)
    occ = occupancy(V, F, lo, voxel, (512, 512, 512))
    vol = ndimage.gaussian_filter(occ.astype(np.float32) * 1000, 1.0)
    vol += np.random.default_rng(0).normal(0, 30, vol.shape).astype(np.float32)
    p = work / "big"
    p.mkdir(parents=True, exist_ok=True)
    np.save(p / "scan.npy", vol)
    (p / "scan.json").write_text(json.dumps({"voxel_size": voxel, "origin_xyz": lo.tolist()}))
    import yaml

    from animrecon.io.skeleton import spec_from_template

    (p / "skeleton.yaml").write_text(yaml.safe_dump(spec_from_template(t)))
    (p / "bt.yaml").write_text("build_template:\n  bone_tolerance: 0.1\n  keypoint_max_distance: 0.1\n")
    del vol, occ
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2
    t0 = time.perf_counter()
    cli("-p", p, "--config", p / "bt.yaml", "--force", "build-template", "scan.npy", "-s", "skeleton.yaml", "-o", "built.h5")
    return {"seconds": time.perf_counter() - t0, "peak_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2,
            "before_gib": base}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--pig", type=Path, default=model_dir("pig"))
    ap.add_argument("--big", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_bt_"))
    if args.big:
        print(json.dumps(big_worker(work)))
        return
    synth_ct(work)
    pig(work, args.pig)
    r = subprocess.run([sys.executable, __file__, "--big", "--work", str(work)], capture_output=True, text=True, check=True)
    big = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"512^3 volume -> template: {big['seconds']:.1f} s (target < 120 s), peak memory {big['peak_gib']:.2f} GiB "
          f"(target < 8; {big['before_gib']:.2f} GiB already held by making the volume)")


if __name__ == "__main__":
    main()

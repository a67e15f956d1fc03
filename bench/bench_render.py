"""Forward + backward of the soft silhouette renderer (pure torch, CPU by default).

6 views around the synthetic bee (5,112 faces) and the PIG model (22,446 faces), at 128x128
and 256x256, sigma = 1 px^2. Prints the median time of --repeats runs and the peak memory the
render adds (each case in its own process).

    python bench/bench_render.py [--repeats 5] [--device cpu|cuda] [--pig DIR]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def worker(args) -> dict:
    import numpy as np
    import torch

    from animrecon.render.mesh import soft_silhouette
    from animrecon.synth.rig import ring_rig

    if args.mesh == "bee":
        from animrecon.synth.bee import build_bee

        t = build_bee()
        target, distance = (0.0, 0.0, -2.0), 250.0
    else:
        from animrecon.io.pig import load_pig

        t = load_pig(args.pig)
        target, distance = (0.12, 0.0, -0.07), 1.6
    dev = torch.device(args.device)
    cams = ring_rig(6, (args.size, args.size), np.random.default_rng(0), target=target, distance=distance,
                    mm_per_px_full=0.035 * (distance / 250.0))
    f = lambda k: torch.as_tensor(cams[k], dtype=torch.float32, device=dev)  # noqa: E731
    V = t.vertices.to(device=dev, dtype=torch.float32).requires_grad_()
    F = t.faces.to(dev)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)

    def step():
        s = soft_silhouette(V, F, f("K"), f("dist"), f("R"), f("t"), (args.size, args.size), sigma=1.0)
        s.sum().backward()
        V.grad = None
        return s

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    s = step()  # warm-up
    times = []
    for _ in range(args.repeats):
        sync()
        t0 = time.perf_counter()
        step()
        sync()
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base
    return {"mesh": args.mesh, "faces": int(F.shape[0]), "size": args.size, "seconds": statistics.median(times),
            "peak_mib": peak, "coverage": float((s > 0.5).float().mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--pig", type=Path, default=REPO.parent / "shared" / "data" / "pig_model")
    ap.add_argument("--mesh", help=argparse.SUPPRESS)
    ap.add_argument("--size", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mesh:
        print(json.dumps(worker(args)))
        return
    import torch

    print(f"soft silhouette, 6 views, sigma 1 px^2, forward + backward, {args.device}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, median of {args.repeats}")
    print(f"{'mesh':<5} {'faces':>6} {'size':>8} {'seconds':>8} {'peak MiB':>9} {'coverage':>9}")
    for mesh in ("bee", "pig"):
        for size in (128, 256):
            cmd = [sys.executable, __file__, "--mesh", mesh, "--size", str(size), "--repeats", str(args.repeats),
                   "--device", args.device, "--pig", str(args.pig)]
            r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
            print(f"{r['mesh']:<5} {r['faces']:>6} {size:>4}x{size:<3} {r['seconds']:>8.3f} {r['peak_mib']:>9.0f} "
                  f"{100 * r['coverage']:>8.1f}%")


if __name__ == "__main__":
    main()

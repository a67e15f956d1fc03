"""Forward + backward of the soft silhouette renderer (pure torch, CPU by default), with DEODR
(C++, edge-overdraw gradients) as the CPU speed anchor on the same mesh and views.

6 views around the synthetic bee at its default resolution (5,112 faces) and at the size of
BioMTBee's CT template (``build_bee(42, 12)``: 4,074 vertices, 8,112 faces), and the PIG model
(22,446 faces), at 128x128 and 256x256, sigma = 1 px^2. Prints the median time of --repeats
runs and the peak memory each adds (each case in its own process). DEODR is timed when it is
installed (``pip install .[bench]``); its silhouette is a different, antialiased one, so only
the time is compared.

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

from animrecon.io.bundled import model_dir

MESHES = {"bee": (24, 8), "bee-8k": (42, 12), "pig": None}


def scene(args):
    import numpy as np

    from animrecon.synth.rig import ring_rig

    if args.mesh == "pig":
        from animrecon.io.pig import load_pig

        t = load_pig(args.pig)
        target, distance = (0.12, 0.0, -0.07), 1.6
    else:
        from animrecon.synth.bee import build_bee

        t = build_bee(*MESHES[args.mesh])
        target, distance = (0.0, 0.0, -2.0), 250.0
    cams = ring_rig(6, (args.size, args.size), np.random.default_rng(0), target=target, distance=distance,
                    mm_per_px_full=0.035 * (distance / 250.0))
    return t, cams


def timed(step, repeats: int, sync=lambda: None) -> tuple[float, float]:
    """Median seconds of `repeats` calls after a warm-up, and the peak memory (MiB) they added."""
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    step()
    times = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        step()
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base


def worker_torch(args) -> dict:
    import torch

    from animrecon.core.cameras import Cameras
    from animrecon.render.mesh import soft_silhouette

    t, cams = scene(args)
    dev = torch.device(args.device)
    f = lambda k: torch.as_tensor(cams[k], dtype=torch.float32, device=dev)  # noqa: E731
    views = Cameras(f("K"), f("dist"), f("R"), f("t"), torch.tensor([[args.size, args.size]] * len(cams["K"])),
                    [str(n) for n in cams["names"]])
    V = t.vertices.to(device=dev, dtype=torch.float32).requires_grad_()
    F = t.faces.to(dev)
    cover = []

    def step():
        s = soft_silhouette(V, F, views, sigma=1.0)
        s.sum().backward()
        V.grad = None
        cover.append(float((s > 0.5).float().mean()))

    seconds, peak = timed(step, args.repeats, torch.cuda.synchronize if dev.type == "cuda" else (lambda: None))
    return {"faces": int(F.shape[0]), "seconds": seconds, "peak_mib": peak, "coverage": cover[-1]}


def worker_deodr(args) -> dict:
    import numpy as np
    from deodr.differentiable_renderer import Camera, Scene3D
    from deodr.triangulated_mesh import ColoredTriMesh

    t, cams = scene(args)
    V = t.vertices.double().numpy()
    mesh = ColoredTriMesh(t.faces.numpy().astype(np.int32), V, colors=np.ones((len(V), 1)))
    sc = Scene3D(sigma=1.0)
    sc.set_light(None, 1.0)
    sc.set_background_color(np.zeros(1))
    sc.set_mesh(mesh)
    views = [Camera(np.hstack([cams["R"][i], cams["t"][i][:, None]]).astype(float), cams["K"][i].astype(float),
                    args.size, args.size, distortion=cams["dist"][i][:5].astype(float)) for i in range(len(cams["K"]))]
    cover = []

    def step():
        grad = np.zeros_like(V)
        for cam in views:
            image = sc.render(cam)
            sc.clear_gradients()
            sc.render_backward(np.ones_like(image))
            grad += mesh._vertices_b
        cover.append(float((image > 0.5).mean()))

    seconds, peak = timed(step, args.repeats)
    return {"faces": int(t.faces.shape[0]), "seconds": seconds, "peak_mib": peak, "coverage": cover[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--pig", type=Path, default=model_dir("pig"))
    ap.add_argument("--mesh", help=argparse.SUPPRESS)
    ap.add_argument("--size", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--backend", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mesh:
        print(json.dumps(worker_deodr(args) if args.backend == "deodr" else worker_torch(args)))
        return
    import importlib.util

    import torch

    has_deodr = importlib.util.find_spec("deodr") is not None
    print(f"soft silhouette, 6 views, sigma 1 px^2, forward + backward, {args.device}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, median of {args.repeats}")
    if not has_deodr:
        print("(DEODR is not installed: `pip install deodr` to time the C++ anchor beside it)")
    print(f"{'mesh':<7} {'faces':>6} {'size':>8} {'seconds':>8} {'peak MiB':>9} {'coverage':>9}"
          + (f" {'DEODR s':>8} {'ratio':>6}" if has_deodr else ""))

    def run(mesh, size, backend):
        cmd = [sys.executable, __file__, "--mesh", mesh, "--size", str(size), "--repeats", str(args.repeats),
               "--device", args.device, "--pig", str(args.pig), "--backend", backend]
        return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])

    for mesh in MESHES:
        for size in (128, 256):
            r = run(mesh, size, "torch")
            line = (f"{mesh:<7} {r['faces']:>6} {size:>4}x{size:<3} {r['seconds']:>8.3f} {r['peak_mib']:>9.0f} "
                    f"{100 * r['coverage']:>8.1f}%")
            if has_deodr:
                d = run(mesh, size, "deodr")
                line += f" {d['seconds']:>8.3f} {r['seconds'] / d['seconds']:>5.1f}x"
            print(line, flush=True)


if __name__ == "__main__":
    main()

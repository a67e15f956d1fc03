"""Batched forward kinematics + LBS of the PIG model (11,239 vertices, 62 bones) on CPU.

Prints poses/s (median of repeated runs) and peak memory for 1, 64 and 1,024 poses, for a
forward pass and for forward + backward. Each batch size runs in its own process so that
its peak resident memory is its own.

    python bench/bench_lbs.py [--pig DIR] [--device cpu|cuda] [--dtype float32|float64] [--repeats N]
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

BATCHES = (1, 64, 1024)


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def worker(args) -> dict:
    import torch

    from animrecon.io.pig import load_pig

    device = torch.device(args.device)
    dtype = getattr(torch, args.dtype)
    template = load_pig(args.pig).to(device=device, dtype=dtype)
    g = torch.Generator().manual_seed(0)
    params = template.rest_params(args.batch)
    params.theta = (0.4 * torch.randn(args.batch, template.num_bones, 3, generator=g, dtype=dtype)).to(device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    base = peak_mib()  # the template and parameters, before any pose is computed
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        template(params)  # warm-up
    times = []
    for _ in range(args.repeats):
        sync()
        t0 = time.perf_counter()
        with torch.no_grad():
            template(params)
        sync()
        times.append(time.perf_counter() - t0)
    fwd_peak = (torch.cuda.max_memory_allocated() / 2**20) if device.type == "cuda" else peak_mib() - base
    params.theta.requires_grad_()
    back = []
    for _ in range(max(1, args.repeats // 2)):
        sync()
        t0 = time.perf_counter()
        out = template(params)
        out.vertices.square().sum().backward()
        sync()
        back.append(time.perf_counter() - t0)
        params.theta.grad = None
    bwd_peak = (torch.cuda.max_memory_allocated() / 2**20) if device.type == "cuda" else peak_mib() - base
    return {"batch": args.batch, "forward_s": statistics.median(times),
            "forward_backward_s": statistics.median(back), "forward_peak_mib": fwd_peak,
            "backward_peak_mib": bwd_peak, "process_peak_mib": peak_mib()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pig", type=Path, default=model_dir("pig"))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--batch", type=int, help=argparse.SUPPRESS)  # worker mode
    args = ap.parse_args()
    if args.batch:
        print(json.dumps(worker(args)))
        return
    import torch

    print(f"FK + LBS, PIG model (11239 vertices, 62 bones), {args.device}, {args.dtype}, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats}")
    print("peak MiB: memory added by the poses over the loaded template (CPU: resident set; CUDA: allocated)")
    print(f"{'poses':>6} {'forward poses/s':>16} {'fwd+bwd poses/s':>16} {'fwd peak MiB':>13} "
          f"{'fwd+bwd peak MiB':>17} {'process peak MiB':>17}")
    for b in BATCHES:
        cmd = [sys.executable, __file__, "--pig", str(args.pig), "--device", args.device, "--dtype",
               args.dtype, "--repeats", str(args.repeats), "--batch", str(b)]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
        print(f"{b:>6} {b / r['forward_s']:>16.1f} {b / r['forward_backward_s']:>16.1f} "
              f"{r['forward_peak_mib']:>13.0f} {r['backward_peak_mib']:>17.0f} {r['process_peak_mib']:>17.0f}")


if __name__ == "__main__":
    main()

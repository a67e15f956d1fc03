"""animrecon batch against running the same chain folder by folder: the speed-up, and what
each task costs beyond its stages (Dask + the subprocess).

Livestock animals (``synth pig``, one per seed), the chain of examples/livestock:
clean-cloud, scan-keypoints, fit --points, measure. Sequential: each stage as its own
``animrecon`` process, one folder after the other, with the machine's threads (what a user's
shell loop gets) and with one thread; batch: ``animrecon batch --workers W --threads 1``.
Per-task overhead: what each task's process took beyond its stages (its start, the CLI), and
the workers' idle time between the first task's start and the last one's end, per task (Dask's
scheduling, and the last tasks' imbalance); the cluster's start-up apart; and the start of one
stage process (``animrecon inspect`` of a small file: Python, animrecon's CLI, the reader).

    python bench/bench_batch.py [--animals 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHAIN = ["clean-cloud raw/depth_png", "scan-keypoints raw/dlc_depth --depth raw/depth_png",
         "fit --points cloud.ply --keypoints scan_keypoints.h5", "measure fit.h5"]


def sequential(folders: list[Path], threads: int | None) -> float:
    env = dict(os.environ)
    if threads:
        env |= {k: str(threads) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    t0 = time.perf_counter()
    for f in folders:
        for stage in CHAIN:
            subprocess.run([sys.executable, "-m", "animrecon", "-q", *stage.split()], cwd=f, env=env, check=True,
                           capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--animals", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--work", type=Path, default=None, help="folder to work in (default: a temporary one)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_batch_"))
    made = work / "made"
    if not made.exists():
        for seed in range(args.animals):
            subprocess.run([sys.executable, "-m", "animrecon", "-q", "synth", "pig", "--out", str(made / f"pig{seed}"),
                            "--seed", str(seed)], check=True)
    cached = work / "sequential.json"  # --work again: the sequential runs are not repeated
    runs = json.loads(cached.read_text()) if cached.exists() else {}
    for name, threads in (("sequential, default threads", None), ("sequential, 1 thread", 1)):
        if name not in runs:
            dst = work / name.replace(", ", "_").replace(" ", "_")
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(made, dst)
            runs[name] = sequential(sorted(dst.iterdir()), threads)
        print(f"{name}: {runs[name]:.1f} s", flush=True)
    cached.write_text(json.dumps(runs))
    dst = work / "batch"
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(made, dst)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "animrecon", "batch", "pig*", "--stages", ",".join(CHAIN), "--workers",
                    str(args.workers), "--threads", "1", "--report", "report.html"], cwd=dst, check=True, capture_output=True)
    runs["batch"] = time.perf_counter() - t0
    record = json.loads((dst / "batch.json").read_text())
    stage_s = sum(s["seconds"] for r in record["results"] for s in r["stages"])
    task_s = sum(r["seconds"] for r in record["results"])
    n = len(record["results"])
    process = (task_s - stage_s) / n  # the chain process: its start, animrecon's CLI, the marks
    spread = max(r["started"] + r["seconds"] for r in record["results"]) - min(r["started"] for r in record["results"])
    dask = (spread * args.workers - task_s) / n  # scheduling and idle workers between the first start and last end
    probe = dst / "pig0" / "fit.h5"
    starts = []
    for _ in range(5):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "animrecon", "-q", "inspect", str(probe)], check=True, capture_output=True)
        starts.append(time.perf_counter() - t)
    print(f"batch ({args.workers} workers x 1 thread): {runs['batch']:.1f} s; the stage processes took {stage_s:.1f} s")
    for name in ("sequential, default threads", "sequential, 1 thread"):
        print(f"speed-up over {name}: {runs[name] / runs['batch']:.2f}x (target >= 1.7x)")
    print(f"per-task overhead: {process + dask:.2f} s (target < 2 s): the task's process {process:.2f} s, Dask "
          f"{dask:.2f} s (workers' idle time between the first task's start and the last one's end, per task); "
          f"starting the cluster and the batch's own imports: {runs['batch'] - spread:.1f} s in all")
    print(f"start of one stage process (animrecon inspect, median of 5): {statistics.median(starts):.2f} s")
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()

"""Start-up cost: what a user pays at every step of a Makefile before a stage does any work.

Times, in fresh processes (median of --repeats runs): ``animrecon --help``; importing each
stage module (what its command loads before it starts); and a small ``triangulate-bpst``
(tiny synth project, true cameras) end to end, split into import time and the rest.

    python bench/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = ("import_keypoints", "import_calibration", "calibrate", "triangulate", "segment_import", "fit",
          "track_gs", "build_template", "build_ssm", "clean_cloud", "measure", "evaluate", "pose", "synth")


def seconds(cmd: list[str], repeats: int, cwd: Path | None = None) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    py = sys.executable
    base = seconds([py, "-c", "pass"], args.repeats)
    print(f"python itself: {base:.2f} s")
    print(f"animrecon --help: {seconds([py, '-m', 'animrecon', '--help'], args.repeats):.2f} s (target < 1 s)")
    print("import of each stage module (what its command loads before working):")
    for stage in STAGES:
        t = seconds([py, "-c", f"import animrecon.stages.{stage}"], args.repeats)
        print(f"  {stage:<20} {t:6.2f} s")
    tmp = Path(tempfile.mkdtemp())
    try:
        project = tmp / "tiny"
        subprocess.run([py, "-m", "animrecon", "-q", "synth", "tiny", "--out", str(project)], check=True)
        shutil.copy(project / "truth" / "cameras.h5", project / "cameras.h5")
        subprocess.run([py, "-m", "animrecon", "-q", "-p", str(project), "import-keypoints"], check=True)
        run = [py, "-m", "animrecon", "-q", "-p", str(project), "--force", "triangulate-bpst"]
        total = seconds(run, args.repeats)
        loaded = seconds([py, "-c", "import animrecon.cli, animrecon.stages.triangulate, animrecon.core.rotations, "
                          "roma, matplotlib.pyplot"], args.repeats)
        print(f"triangulate-bpst on tiny (3 views, 10 frames): {total:.2f} s in all, of which about {loaded:.2f} s "
              f"imports (torch, roma, matplotlib) and {total - loaded:.2f} s work (target < 5 s in all)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

"""One long recording's fit in chunks against the single run: the joint angles, the seams, the time.

A bee recording (``synth small``, its true cameras, the silhouettes imported, BPST's 3D keypoints)
is fitted twice: ``animrecon fit`` in one process (the single run), and ``animrecon batch
--chunk-frames N --stages fit`` with 2 workers, which fits overlapping parts side by side
(each from the keypoint-only warm-up, Stage I on the same frames of the whole recording) and
merges them. Figures:

* the RMSE (degrees) of the chunked joint angles (theta on the free axes) against the single
  run's, over every frame and over the frames beside the seams (target < 0.5 degrees);
* the jump at each seam (the RMS change of the angles from the last frame one part owns to the
  first the next owns) against the single run's own frame-to-frame change there, and its
  largest and 95th-percentile change over the recording (target: no seam above the largest);
* wall times of both.

    python bench/bench_chunks.py [--frames 48] [--chunks 4] [--overlap 6] [--render-px 96] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import cli  # bench/common.py, beside this script


def angles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frames, joint angles (T, D) in degrees on the template's free axes)."""
    from animrecon.io.artifact import read_artifact
    from animrecon.io.template import read_template

    f = read_artifact(path, "animrecon.fit")
    free = read_template(path.parent / "template.h5").free_axes.numpy().astype(bool)
    return np.asarray(f["frames"]), np.degrees(f["theta"][:, free])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--chunks", type=int, default=4)
    ap.add_argument("--overlap", type=int, default=6)
    ap.add_argument("--render-px", type=int, default=96)
    ap.add_argument("--rest", type=float, default=None, help="fit.w_rest (default: the config's)")
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="bench_chunks_"))
    single, chunked = work / "single", work / "chunked"
    if not (single / "points3d.h5").exists():
        shutil.rmtree(single, ignore_errors=True)
        cli("synth", "small", "--out", single, "--frames", a.frames, "--size", "160x120", "--seed", 3)
        shutil.copy(single / "truth" / "cameras.h5", single / "cameras.h5")
        cli("-p", single, "segment-import")
        cli("-p", single, "triangulate-bpst")
    config = single / "animrecon.yaml"
    text = config.read_text().split("\n# bench_chunks\n")[0]
    config.write_text(text + f"\n# bench_chunks\nfit:\n  render_px: {a.render_px}\n  write_meshes: false\n"
                      + (f"  w_rest: {a.rest}\n" if a.rest is not None else ""))
    shutil.rmtree(chunked, ignore_errors=True)
    shutil.copytree(single, chunked, ignore=shutil.ignore_patterns("fit*.h5", ".fit*", "*.stage.json", "parts"))
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()  # one thread, as each part has: the same Stage I to the last bit
    subprocess.run([sys.executable, "-m", "animrecon", "-q", "-p", str(single), "--force", "fit"], check=True, env=env)
    t_single = time.perf_counter() - t0
    size = -(-a.frames // a.chunks)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "animrecon", "batch", str(chunked), "--stages", "fit", "--workers", "2",
                    "--chunk-frames", str(size), "--chunk-overlap", str(a.overlap), "--report", str(work / "r.html"),
                    "--out", str(work / "batch.json")], check=True, env=env, stdout=subprocess.DEVNULL)
    t_chunked = time.perf_counter() - t0

    frames, ref = angles(single / "fit.h5")
    frames_c, got = angles(chunked / "fit.h5")
    assert (frames == frames_c).all(), "the merged fit holds other frames"
    from animrecon.io.artifact import read_artifact

    parts = json.loads(read_artifact(chunked / "fit.h5").attrs["parts"])
    seams = [int(np.searchsorted(frames, p["owned"][0])) for p in parts[1:]]
    rmse = float(np.sqrt(np.mean((got - ref) ** 2)))
    near = sorted({t for s in seams for t in range(max(0, s - 3), min(len(frames), s + 3))})
    rmse_near = float(np.sqrt(np.mean((got[near] - ref[near]) ** 2)))
    step = lambda x: np.sqrt(np.mean(np.diff(x, axis=0) ** 2, axis=1))  # noqa: E731  RMS change per frame step
    own, mine = step(ref), step(got)
    print(f"bench_chunks: {a.frames} frames (synth small 160x120, 4 views, fit.render_px {a.render_px}), "
          f"{len(parts)} parts of {size} frames + {a.overlap} overlap each side, 2 workers")
    print(f"  joint angles, chunked vs single run: RMSE {rmse:.3f} deg over all frames, {rmse_near:.3f} deg "
          f"within 3 frames of a seam (target < 0.5)")
    print(f"  single run's own frame-to-frame change: median {np.median(own):.3f}, 95% {np.percentile(own, 95):.3f}, "
          f"largest {own.max():.3f} deg")
    for s in seams:
        print(f"  seam at frame {frames[s]}: chunked jump {mine[s - 1]:.3f} deg, single run there {own[s - 1]:.3f} deg")
    worst = max(mine[s - 1] for s in seams) if seams else 0.0
    print(f"  largest seam jump {worst:.3f} deg vs the single run's largest change {own.max():.3f} deg: "
          f"{'below' if worst <= own.max() else 'ABOVE'}")
    from animrecon.io.template import read_template

    free = read_template(single / "template.h5").free_axes.numpy().astype(bool)
    truth = np.degrees(read_artifact(single / "truth" / "pose.h5")["theta"][:, free])
    print(f"  against the truth (synth): joint-angle RMSE single run {np.sqrt(np.mean((ref - truth) ** 2)):.2f} deg, "
          f"chunked {np.sqrt(np.mean((got - truth) ** 2)):.2f} deg")
    print(f"  wall time: single run {t_single:.1f} s (one thread), chunked batch {t_chunked:.1f} s (2 workers x 1 thread)")


if __name__ == "__main__":
    main()

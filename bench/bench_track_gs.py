"""track-gs (GHOST): the 2DGS rasterizer's speed, and tracking accuracy on the synthetic bee.

1. Rasterizer: forward + backward of random splats (1k, 10k) into 4 and 6 views at 128x128,
   colour and alpha only (what tracking uses) and with depth, normals and distortion; median of
   5 runs; target < 1 s for 10k splats x 4 views.
2. Tracking: `animrecon synth small --fps 400` (the walking bee, 320x240, legs striped so that
   turns about their long axis show), segment-import, then track-gs from the true pose of
   frame 0 (the reference; the untracked coordinates follow the truth too) tracking the
   bee's major DoF (``MAJOR``: root, head, abdomen, the coxae's three axes, the
   trochanter and tibia hinges, the antennae's scape and pedicel; the distal tarsi, under a
   pixel wide, are left to the pose given); ``--all`` tracks every free coordinate. Joint
   angle RMSE (degrees) and Pearson r against the truth, seconds per frame; with ``--views``
   several camera counts (GHOST Fig. 4: 1, 2, 4, 8) from their own synth runs.
3. Against a keypoint-only pipeline on the same data (BPST from the noisy 2D keypoints with the
   true cameras, then `fit --no-mask --no-rgb`): RMSE of the leg bones' rotation about their
   long axis (the coxae's x axes) and of all tracked leg angles, track-gs vs fit; and
   track-gs started from that fit instead of the truth (what a user runs).
4. An MJCF model (the slow test tests/stages/test_track_gs_mjcf.py's scene, run as it runs):
   the three-joint arm rendered by the ray caster at known angles, track-gs --model from an
   OpenSim .mot 5 degrees off, and evaluate against the truth as a .mot; the test's bounds
   (every angle after frame 0 within 3.5 degrees, RMSE under 3) beside the figures.

    python bench/bench_track_gs.py [--frames 12] [--views 4] [--all] [--work DIR] [--only mjcf]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from common import cli  # noqa: E402  (bench/common.py, beside this script)


def rasterizer() -> None:
    import roma

    from animrecon.core.cameras import Cameras
    from animrecon.render.splats import Splats, render_splats

    print("1. 2DGS rasterizer, forward + backward, 128x128, float32 (median of 5)")
    print("| splats | views | colour + alpha (s) | + depth, normals, distortion (s) | pairs |")
    print("|---|---|---|---|---|")
    for G in (1000, 10000):
        for C in (4, 6):
            g = torch.Generator().manual_seed(0)
            params = [torch.randn(G, 3, generator=g) * 0.3, torch.randn(G, 4, generator=g),
                      torch.rand(G, 2, generator=g) * 0.03 + 0.005, torch.rand(G, generator=g) * 0.8 + 0.1,
                      torch.rand(G, 3, generator=g)]
            K = torch.tensor([[150.0, 0, 63.5], [0, 150.0, 63.5], [0, 0, 1]]).expand(C, 3, 3)
            R = roma.rotvec_to_rotmat(torch.stack([torch.tensor([0.0, a, 0.0]) for a in torch.linspace(0, 2.5, C)]))
            t = torch.tensor([0.0, 0.0, 2.5]).expand(C, 3)
            cams = Cameras(K, torch.zeros(C, 5), R, t, torch.tensor([[128, 128]] * C), [f"cam{i}" for i in range(C)])
            row = []
            for extras in (False, True):
                times = []
                for _ in range(5):
                    ps = [p.clone().requires_grad_() for p in params]
                    t0 = time.perf_counter()
                    out = render_splats(Splats(*ps), cams, extras=extras)
                    loss = out.rgb.sum() + out.alpha.sum()
                    if extras:
                        loss = loss + out.depth.sum() + out.normal.sum() + out.distortion.sum()
                    loss.backward()
                    times.append(time.perf_counter() - t0)
                row.append(float(np.median(times)))
            print(f"| {G:,} | {C} | {row[0]:.3f} | {row[1]:.3f} | {out.pairs:,} |")


MAJOR = ["root_*", "head_?", "abdomen*", "*_coxa_?", "*_trochanter_y", "*_tibia_y", "*_scape_?", "*_flagellum1_?"]
SETTINGS = {"gaussians": 4000, "ref_iters": 200, "render_px": 128, "crop": 0.15, "lr": 0.012, "w_anchor": 0.002}


def tracking(work: Path, frames: int, views: list[int], every: bool) -> None:
    which = "every free coordinate" if every else "the major DoF"
    print(f"\n2. track-gs on synth small --fps 400, {frames} frames, {which} tracked, reference = frame 0's true pose")
    print("| views | angles | RMSE mean (deg) | RMSE median (deg) | Pearson r (moving > 1 deg) | r (moving > 5 deg) "
          "| s / frame | reference fit (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for C in views:
        p = work / f"bee_{C}views"
        cli("synth", "small", "--out", p, "--cameras", C, "--seed", 3, "--fps", 400, "--frames", max(frames, 24))
        cli("-p", p, "segment-import")
        cfg = yaml.safe_load((p / "animrecon.yaml").read_text()) or {}
        cfg["track_gs"] = SETTINGS | ({} if every else {"dofs": MAJOR})
        (p / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
        cli("-p", p, "track-gs", "--init", "truth/pose.h5", "--cameras", "truth/cameras.h5", "--max-frames", frames)
        cli("-p", p, "evaluate", "track.h5", "truth/pose.h5", "-o", "reports/track_metrics.json")
        m = json.loads((p / "reports" / "track_metrics.json").read_text())["track"]
        from animrecon.io.artifact import read_artifact

        tr = read_artifact(p / "track.h5", "animrecon.track")
        secs = np.delete(tr["seconds"], tr.attrs.get("reference_frame", 0))
        gt = read_artifact(p / "truth" / "pose.h5", "animrecon.pose")
        from animrecon.evaluation import coordinates_of

        names_g, vg, _ = coordinates_of(gt)
        big = [c["pearson"] for n, c in m["per_coordinate"].items()
               if c["unit"] == "deg" and np.ptp(vg[:frames, names_g.index(n)]) > np.deg2rad(5)]
        print(f"| {C} | {m['coordinates'] - 3} | {m['rmse_deg_mean']:.2f} | {m['rmse_deg_median']:.2f} | "
              f"{m['pearson_mean_moving']:.2f} | {np.nanmean(big):.2f} ({len(big)}) | {np.median(secs):.1f} | "
              f"{tr['seconds'][0]:.1f} |", flush=True)


LEG = ("coxa", "femur", "trochanter", "tibia", "basitarsus", "tarsus")


def group_rmse(pred: Path, truth: Path, frames: int, names: list[str]) -> dict:
    """RMSE (deg) of the leg bones' long-axis (x) angles and of all their angles, over the
    coordinates ``names`` (the free ones both methods have)."""
    from animrecon.evaluation import coordinates_of
    from animrecon.io.artifact import read_artifact

    names_p, vp, _ = coordinates_of(read_artifact(pred))
    names_g, vg, _ = coordinates_of(read_artifact(truth))
    out = {}
    for label, keep in (("long axis", lambda n: n.endswith("_x")), ("all", lambda n: True)):
        sel = [n for n in names if any(n.split("_")[1:2] == [b] for b in LEG) and keep(n)]
        a = vp[:frames, [names_p.index(n) for n in sel]]
        b = vg[:frames, [names_g.index(n) for n in sel]]
        moving = np.ptp(b, axis=0) > 1e-6
        err = np.degrees(np.sqrt(np.mean((a - b) ** 2, axis=0)))
        out[label] = (float(err.mean()), int(len(sel)), int(moving.sum()))
    return out


def versus_keypoints(p: Path, frames: int) -> None:
    import shutil

    shutil.copy(p / "truth" / "cameras.h5", p / "cameras.h5")
    cli("-p", p, "import-keypoints")
    cli("-p", p, "triangulate-bpst")
    cli("-p", p, "fit", "--no-mask", "--no-rgb", "--max-frames", frames)
    print(f"\n3. leg angles of the 4-view run ({frames} frames): track-gs vs the keypoint-only pipeline (BPST + fit)")
    print("| method | long-axis (coxa x) RMSE (deg) | tracked leg angles RMSE (deg) |")
    print("|---|---|---|")
    from animrecon.io.artifact import read_artifact

    track = read_artifact(p / "track.h5", "animrecon.track")
    names = [n for n, t in zip(track.names("dof_names"), track["tracked"]) if t]  # the free coordinates
    # the realistic pipeline: the reference pose (and the untracked DoF) from the keypoint fit
    cli("-p", p, "track-gs", "--init", "fit.h5", "--cameras", "truth/cameras.h5", "--max-frames", frames,
        "-o", "track_from_fit.h5")
    for label, art in (("track-gs (reference = truth)", p / "track.h5"),
                       ("track-gs (reference and untracked DoF = the fit)", p / "track_from_fit.h5"),
                       ("BPST + fit --no-mask --no-rgb", p / "fit.h5")):
        g = group_rmse(art, p / "truth" / "pose.h5", frames, names)
        print(f"| {label} | {g['long axis'][0]:.2f} ({g['long axis'][1]} angles) | {g['all'][0]:.2f} ({g['all'][1]}) |")


def mjcf_arm(work: Path) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: the test's scene
    from animrecon.io.artifact import read_artifact
    from animrecon.io.opensim import write_mot
    from tests.stages.test_track_gs_mjcf import ARM, arm_scene, truth_q

    root = arm_scene(work / "arm")
    seconds = cli("-p", root, "track-gs", "--model", ARM, "--init", "init.mot")
    q = read_artifact(root / "track.h5", "animrecon.track")["q"]
    err = np.degrees(np.abs(q[1:] - truth_q()[1:]))
    write_mot(root / "truth.mot", np.degrees(truth_q()), ["shoulder", "elbow", "pronation"], 100.0)
    cli("-p", root, "evaluate", "track.h5", "truth.mot", "-o", root / "m.json")
    rmse = json.loads((root / "m.json").read_text())["track"]["rmse_deg_mean"]
    print(f"\n4. MJCF arm ({len(q)} frames, 4 views at 160x120, from a .mot 5 degrees off)")
    print("| worst angle error after frame 0 (deg) | per coordinate (shoulder, elbow, pronation) | "
          "evaluate RMSE mean (deg) | track-gs (s) |")
    print("|---|---|---|---|")
    print(f"| {err.max():.2f} (test: < 3.5) | {', '.join(f'{e:.2f}' for e in err.max(0))} | {rmse:.2f} (test: < 3) | "
          f"{seconds:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--views", type=int, nargs="+", default=[4])
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--all", action="store_true", help="track every free coordinate, not the major DoF")
    ap.add_argument("--skip-tracking", action="store_true")
    ap.add_argument("--only", choices=["mjcf"], default=None, help="run only part 4 (the MJCF arm)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_track_gs_"))
    work.mkdir(parents=True, exist_ok=True)
    if args.only != "mjcf":
        rasterizer()
        if not args.skip_tracking:
            tracking(work, args.frames, args.views, args.all)
            if 4 in args.views:
                versus_keypoints(work / "bee_4views", args.frames)
    mjcf_arm(work)


if __name__ == "__main__":
    main()

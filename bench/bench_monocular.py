"""fit --monocular (4D-Animal) on `animrecon synth pig-fly-around` (or the bee's `fly-around`,
or `small`, the multi-view bee: one camera fitted (cam1 unless --camera), the other cameras novel views the fit never saw):
the held-out protocol, the ablations and the speed.

The PIG walking in a spotted coat its template lacks (or the bee), seen by cam1 of a rig that
flies round it (a pose per frame, imported from raw/cameras/), with synth's cues: masks, RGB,
part masks (truth/parts, as a part segmenter's labels), CSE-like correspondences and point tracks with their noise. 4D-Animal's protocol
(fit_monocular.held_out [15, 5]): the fit never reads the cues of the held-out frames. For each
run, on cam1's held-out frames: mask IoU (mean, and the worst frame's), PSNR and SSIM of the
colour render; over all frames: the template joints' MPJPE after one similarity for the
sequence, as a share of the body length, and the acceleration error (jitter); the fit's
seconds. Runs: staged (the default), one-step, --no-part, --no-time, --no-pix, paper-pix (L_pix
falling to the paper's 0.01 of its weight, fit_monocular.pix_final 0.002), no-floor (synth's
floor, fit_monocular.floor, not given), fit-scale (the size fitted, not synth's measured
length: with the floor the depth is known, the outline gives the size), fit-shape (the size
and the per-bone proportions fitted: the bee's legs stand its body at their own length), network
(fit_monocular.per_frame: network, the frame network on the frame index's encoding alone: synth
has no image backbone to give it features), no-smooth and no-smooth-no-time (the paper's
energy, which has no smoothness prior: L_time is then the only tie between frames, with and
without it) and no-pix-no-part (neither correspondences nor part masks: the start and the
turn of the body are the part masks' when correspondences are missing). The paper's ablation
directions: without L_part the worst frame's IoU drops, without L_time the jitter rises,
without L_pix the joints' error rises, one-step does worse than staged; each is checked
where both of its runs ran (no-smooth-no-time against no-smooth and no-pix-no-part against
no-pix too). Targets (the issue's, for the PIG fly-around at 128 px): held-out IoU >= 0.90,
PSNR >= 24 dB, MPJPE <= 3% of the body length, 200 frames in under 15 minutes on 2 cores
(the median of 3: --runs staged --repeat 3, nothing else running).

    python bench/bench_monocular.py [--preset pig-fly-around] [--frames 200] [--iters 0]
                                    [--orbit DEG] [--runs staged one-step ...] [--work DIR] [--repeat 3]
                                    [--camera cam1] [--render-px 0]

--camera: the camera fitted (the others are the novel views); --render-px: every run's
fit_monocular.render_px (the bee's legs are a pixel wide at 128 px: `--preset small --camera
cam4 --render-px 320 --runs fit-shape` fits it from above at its full 320 px); --repeat N: each
run fitted N times, the fit's seed (project.seed) 0 to N - 1, every figure the median of the N.

--orbit: the rig flies round this many degrees a frame (synth --orbit; the preset's 1.8 for the
PIG): the paper shows its ablations on fast camera motion.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from common import cli  # bench/common.py, beside this script

SIZE_FITTED = ["--set", "fit_monocular.scale_keypoints=[]", "--set", "fit_monocular.scale_length=0", "--set", "fit_monocular.fit_scale=true"]
RUNS = {"staged": ([], []), "one-step": (["--set", "fit_monocular.schedule=one-step"], []),  # (global, fit's options)
        "no-part": ([], ["--no-part"]), "no-time": ([], ["--no-time"]), "no-pix": ([], ["--no-pix"]),
        "network": (["--set", "fit_monocular.per_frame=network"], []),  # the frame network, its encoding alone
        "paper-pix": (["--set", "fit_monocular.pix_final=0.002"], []),  # L_pix falling to the paper's 0.01 (of 5)
        "no-floor": (["--set", "fit_monocular.floor=[]"], []),  # neither L_floor nor the start on the floor
        "fit-scale": (SIZE_FITTED, []),  # the size from the outline at the floor's depth
        "fit-shape": (SIZE_FITTED + ["--set", "fit_monocular.fit_proportions=true"], []),  # and the proportions
        # the paper's energy has no smoothness prior: L_time alone ties the frames together
        "no-smooth": (["--set", "fit_monocular.ablate=[temp,root]"], []),
        "no-smooth-no-time": (["--set", "fit_monocular.ablate=[temp,root]"], ["--no-time"]),
        # without correspondences the start is from the part masks' centroids, and L_part is what turns the body
        "no-pix-no-part": ([], ["--no-pix", "--no-part"])}
ABLATIONS = [("staged", "no-part", "worst", "without L_part the worst frame's IoU drops"),
             ("staged", "no-time", "jitter", "without L_time the jitter rises"),
             ("staged", "no-pix", "mpjpe", "without L_pix the joints' error rises"),
             ("staged", "one-step", "iou", "one-step does worse than staged (held-out IoU)"),
             ("no-smooth", "no-smooth-no-time", "jitter", "without L_time the jitter rises"),
             ("no-pix", "no-pix-no-part", "worst", "without L_part the worst frame's IoU drops")]
PARTS = {  # synth's part labels (truth/parts: the template's part indices) as a part segmenter names them
    "fly-around": ["1:head", "2:thorax", "3:abdomen", "4:antennae", "5:legs"],
    "small": ["1:head", "2:thorax", "3:abdomen", "4:antennae", "5:legs"],  # the multi-view bee: novel views
    "pig-fly-around": ["1:MAIN_BODY", "2:HEAD", "3:HEAD", "4:HEAD", "5:L_F_LEG", "6:R_F_LEG", "7:L_B_LEG",
                       "8:R_B_LEG", "9:TAIL"],  # the ears with the head
}


def prepare(p: Path, preset: str, frames: int, seed: int, orbit: float | None, camera: str) -> None:
    cli("synth", preset, "--out", p, "--frames", frames, "--seed", seed, *(["--orbit", orbit] if orbit is not None else []))
    moving = (p / "raw" / "cameras").is_dir()  # a fly-around: a pose per frame; else the static rig
    cli("-p", p, "import-calibration", "raw/cameras" if moving else "raw/calibration.toml")
    cli("-p", p, "segment-import")
    cfg = yaml.safe_load((p / "animrecon.yaml").read_text()) or {}
    cfg["segment_import"] = {**cfg.get("segment_import", {}), "labels": True, "part_map": PARTS[preset]}
    (p / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    cli("-p", p, "segment-import", "truth/parts", "--out", "parts.h5", "--frames-out", "parts_frames.h5")
    cfg["segment_import"] = {k: v for k, v in cfg["segment_import"].items() if k not in ("labels", "part_map")}
    cfg["fit_monocular"] = {**cfg.get("fit_monocular", {}), "held_out": [15, 5]}
    (p / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    cli("-p", p, "import-correspondences", f"raw/cse/{camera}.npz", "--camera", camera)
    cli("-p", p, "import-tracks", f"raw/tracks/{camera}.npz", "--camera", camera)


def scores(p: Path, name: str, seconds: float, camera: str) -> dict:
    from animrecon.io.artifact import read_artifact

    out = f"fit_{name}"
    cli("-p", p, "evaluate", f"{out}_masks.h5", "masks.h5", "-o", f"reports/{out}_m.json")
    cli("-p", p, "evaluate", f"{out}_frames.h5", "frames.h5", "-o", f"reports/{out}_f.json")
    cli("-p", p, "evaluate", f"{out}.h5", "truth/pose.h5", "-o", f"reports/{out}_p.json")
    m = json.loads((p / "reports" / f"{out}_m.json").read_text())["masks"]
    f = json.loads((p / "reports" / f"{out}_f.json").read_text())["frames"]
    j = json.loads((p / "reports" / f"{out}_p.json").read_text())["joint_angles"]["joints"]
    c = m["cameras"].index(camera)
    fit = read_artifact(p / f"{out}_masks.h5", "animrecon.masks")
    truth = read_artifact(p / "masks.h5", "animrecon.masks")
    held = fit.json_attr("held_out_frames", [])
    rows_f = [fit["frames"].tolist().index(x) for x in held]
    rows_t = [truth["frames"].tolist().index(x) for x in held]
    a, b = fit["masks"][fit.names("camera_names").index(camera)][rows_f] > 0, truth["masks"][c][rows_t] > 0
    per_frame = (a & b).sum((1, 2)) / np.maximum((a | b).sum((1, 2)), 1)
    tmpl = read_artifact(p / "template.h5", "animrecon.template")["vertices"]
    body = float(np.linalg.norm(np.ptp(tmpl, axis=0)))
    return {"iou": m["held_out"]["per_view"][c], "worst": float(per_frame.min()), "psnr": f["held_out"]["psnr"],
            "ssim": f["held_out"]["ssim"], "mpjpe": 100 * j["mpjpe_sequence_aligned"] / body,
            "jitter": j["acceleration_error"], "novel": [v for i, v in enumerate(m["per_view"]) if i != c],
            "seconds": seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=list(PARTS), default="pig-fly-around")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--iters", type=int, default=0, help="the fit's steps (0: fit_monocular's own budget, 32 windows a frame)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--orbit", type=float, default=None, help="degrees a frame the camera flies round (default: the preset's)")
    ap.add_argument("--render-px", type=int, default=0, help="fit_monocular.render_px for every run (0: the config's, 128)")
    ap.add_argument("--camera", default="cam1", help="the camera fitted (synth's cam1..camN); the others are novel views")
    ap.add_argument("--runs", nargs="+", choices=list(RUNS), default=list(RUNS))
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=1, help="fit each run this many times, the fit's seed (project.seed) 0, 1, ...: "
                    "every figure the median of the fits'")
    args = ap.parse_args()
    import torch

    t0 = time.perf_counter()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_monocular_"))
    orbit = "" if args.orbit is None else f"_orbit{args.orbit:g}"
    cam = args.camera
    # a project per scene and camera fitted: --work reused is the same data
    p = work / f"{args.preset}_{args.frames}{orbit}_seed{args.seed}{'' if cam == 'cam1' else '_' + cam}"
    if not (p / "tracks.h5").exists():
        prepare(p, args.preset, args.frames, args.seed, args.orbit, cam)
    print(f"fit --monocular on synth {args.preset}{orbit}: {cam}, {args.frames} frames, {args.iters or 'default'} steps, held out [15, 5]; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads; projects in {work}")
    print(f"| run | held-out IoU ({cam}) | worst frame | PSNR (dB) | SSIM | MPJPE (% body) | jitter (units/frame^2) | "
          "other cameras' IoU | fit (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = {}
    render = ["--set", f"fit_monocular.render_px={args.render_px}"] if args.render_px else []
    for name in args.runs:
        before, after = RUNS[name]
        # --force: the stage key holds the config and inputs, not the code, so a reused --work would
        # report the fit an older animrecon wrote
        fits = []
        for k in range(max(1, args.repeat)):  # each repeat its own seed (project.seed: the fit's draws)
            seconds = cli("-p", p, "--force", "--set", f"fit_monocular.iters={args.iters}", "--set", f"project.seed={k}",
                          *render, *before, "fit", "--monocular", "--camera", cam, "-o", f"fit_{name}.h5", *after)
            one = scores(p, name, seconds, cam)
            fits.append(one)
            if args.repeat > 1:
                print(f"  {name}, seed {k}: held-out IoU {one['iou']:.3f}, MPJPE {one['mpjpe']:.2f}%, other cameras "
                      f"{', '.join(f'{v:.3f}' for v in one['novel'])}, {seconds:.0f} s", flush=True)
        r = rows[name] = {key: np.median([x[key] for x in fits], 0).tolist() for key in fits[0]}  # novel: per camera
        each = " (median of " + ", ".join(f"{x['seconds']:.0f}" for x in fits) + ")" if len(fits) > 1 else ""
        print(f"| {name} | {r['iou']:.3f} | {r['worst']:.3f} | {r['psnr']:.2f} | {r['ssim']:.3f} | {r['mpjpe']:.2f} | "
              f"{r['jitter']:.4f} | {', '.join(f'{v:.3f}' for v in r['novel'])} | {r['seconds']:.0f}{each} |", flush=True)
    s = rows.get("staged")
    checks = []
    if args.preset == "small":  # the novel-view target for the multi-view bee
        checks = [(f"the other cameras' IoU >= 0.80 ({name})", min(rows[name]["novel"]) >= 0.80)
                  for name in ("staged", "fit-scale", "fit-shape") if name in rows]
    elif s is not None:
        checks = [("held-out IoU >= 0.90", s["iou"] >= 0.90), ("held-out PSNR >= 24 dB", s["psnr"] >= 24),
                  ("MPJPE <= 3% of the body length", s["mpjpe"] <= 3)]
        if args.frames == 200 and args.preset == "pig-fly-around":  # a step's cost does not grow with the frames, the outputs' does
            checks.append(("200 frames under 15 minutes" + (f" (median of {args.repeat})" if args.repeat > 1 else ""), s["seconds"] < 900))
    for base, ablated, key, text in ABLATIONS:  # the paper's directions, each where both runs ran
        if base in rows and ablated in rows:
            worse = rows[ablated][key] > rows[base][key] if key in ("jitter", "mpjpe") else rows[ablated][key] < rows[base][key]
            checks.append((f"{ablated} against {base}: {text}", worse))
    for text, ok in checks:
        print(f"  {'ok  ' if ok else 'MISS'} {text}")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

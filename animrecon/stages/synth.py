"""``animrecon synth PRESET --out DIR``: a project folder of synthetic inputs with ground truth.

Layout written (filmed presets: the bee's; ``pig-fly-around`` the same without the CT, in metres)::

    DIR/template.h5, template.ply     the creature (canonical rest pose)
    DIR/raw/calibration.toml          cameras, anipose/Pose2Sim layout
    DIR/raw/dlc/<cam>DLC_....h5       noisy 2D keypoints, DeepLabCut's own layout
    DIR/raw/frames/<cam>/frame_XXXX.png   RGB frames
    DIR/raw/masks/<cam>/frame_XXXX.png    binary silhouettes (0/255), as a SAM export
    DIR/raw/ct/scan.tif, scan.npy, scan.json   the CT volume (TIFF stack, NumPy, voxel size)
    DIR/truth/cameras.h5, pose.h5, keypoints3d.h5, keypoints2d.h5
    DIR/truth/parts/<cam>/frame_XXXX.png  part-label images (template part index, 0 = background)
    DIR/truth/depth/<cam>/frame_XXXX.png  16-bit depth, ``depth_scale`` units per count (synth.json)
    DIR/raw/cameras/<cam>.npz         a pose per frame, for presets whose rig flies round the animal
    DIR/raw/cse/<cam>.npz, raw/tracks/<cam>.npz   CSE-like vertex maps and point tracks, with their noise
    DIR/reports/contact_sheet.png     every view at frame 0 with keypoints and silhouettes
    DIR/synth.json                    preset, seed, sizes, scales and counts

Everything is a function of the preset and the seed: two runs give byte-identical files
(artifacts carry a fixed creation time, SOURCE_DATE_EPOCH or 1970-01-01).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from animrecon.console import wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path
from animrecon.io.bundled import model_dir
from animrecon.project import CONFIG_NAME, Project, init_project
from animrecon.synth.presets import PRESETS


def run(out: Path, preset_name: str, *, seed: int = 0, frames: int | None = None, cameras: int | None = None,
        size: tuple[int, int] | None = None, force: bool = False, config: Path | None = None,
        settings: dict[str, dict] | None = None,
        model: Path | None = None, population: int | None = None, fps: float | None = None,
        orbit: float | None = None) -> Path | None:
    """Write the synthetic project folder ``out`` for ``preset_name``; None when up to date."""
    if preset_name not in PRESETS:
        import difflib

        close = difflib.get_close_matches(preset_name, PRESETS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise AnimreconError(f"unknown preset '{preset_name}'{hint}; see `animrecon synth --list`")
    if orbit is not None and not PRESETS[preset_name].filmed:
        raise AnimreconError(f"--orbit: preset '{preset_name}' is not filmed (the bee presets and pig-fly-around are)")
    preset = PRESETS[preset_name].with_overrides(cameras=cameras, frames=frames, size=size,
                                                        population=population, fps=fps, orbit=orbit)
    if (preset.filmed or preset.creature == "human") and (preset.cameras < 1 or preset.frames < 1 or min(preset.size) < 8):
        raise AnimreconError("--cameras and --frames must be at least 1 and --size at least 8x8")
    if not preset.fps > 0:
        raise AnimreconError(f"--fps must be positive, got {preset.fps}")
    out = Path(out)
    fresh = not (out / CONFIG_NAME).exists()
    if fresh:
        init_project(out)
    project = Project(out, config, force=force, settings=settings)  # --set SECTION.KEY=VALUE too
    with project.writing():  # the lock, and every file in place at once or none
        overrides = {"pig_model": str(Path(model).resolve())} if model is not None else {}
        cfg = project.config("synth", **overrides)
        text = project.config_text(cfg) + f"preset: {json.dumps(asdict(preset))}\nseed: {seed}\n"
        inputs = {"model": model_dir(cfg.pig_model or "pig")} if preset.creature == "pig" else {}
        if preset.creature == "pig" and cfg.ssm:
            inputs["ssm"] = project.path(cfg.ssm)
        manifest_path = out / "synth.json"
        primary = out / "truth" / ("pose.h5" if preset.filmed else
                                   {"human": "keypoints3d.h5"}.get(preset.creature, "measurements.h5"))
        key = project.start_stage("synth", text, inputs, [primary, manifest_path], shown=out)
        if key is None:
            return None
        if preset.filmed:
            from animrecon.synth.video_scene import synth_video

            manifest = synth_video(project, cfg, preset, seed, key, text)
        elif preset.creature == "human":
            from animrecon.synth.human_scene import synth_human

            manifest = synth_human(project, cfg, preset, seed, key, text)
        else:
            from animrecon.synth.pig_scene import synth_pig

            manifest = synth_pig(project, cfg, preset, seed, key, text)
        values = manifest.pop("config", None)
        if fresh and values:  # a project synth made: record what a user would know (a measured length)
            init_project(out, force=True, values=values)
        manifest = {"preset": preset.name, "seed": seed, "animrecon_synth": asdict(preset), **manifest}
        with atomic_path(manifest_path) as tmp:
            tmp.write_text(json.dumps(manifest, indent=2) + "\n")
        wrote(f"{out}/ ({preset.name}, seed {seed})")
        return out

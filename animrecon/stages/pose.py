"""``animrecon pose``: pose a template with keyframed (and optionally random) joint angles.

The angles file (YAML) names bones and gives axis-angle rotations in degrees::

    keyframes:                 # one entry per keyframe; bones not named stay at rest
      - {}
      - {neck1: [0, -25, 0], RF_leg: [0, 30, 0]}
    rotation: [0, 0, 30]       # optional global rotation phi (degrees, axis-angle)
    translation: [0, 0, 0]     # optional global translation gamma (project units)
    scale: [1, 1, 1]           # optional global scale along the model's axes

With ``pose.frames`` larger than the number of keyframes, the keyframes are spread evenly
over the frames and interpolated linearly in between.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.console import progress, wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import write_artifact
from animrecon.io.mesh import write_mesh
from animrecon.io.template import read_template
from animrecon.io.yamlfile import read_yaml
from animrecon.models.template import PoseParams, Template
from animrecon.plots import mesh_frames_png
from animrecon.project import Project, writes
from animrecon.resources import check_memory

ANGLE_KEYS = {"keyframes", "rotation", "translation", "scale"}


def _vector(value, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if isinstance(value, (list, tuple)) else None
    if arr is None or arr.shape != (3,) or not np.isfinite(arr).all():
        raise AnimreconError(f"{where}: expected a list of 3 finite numbers, got {value!r}")
    return arr


def read_angles(path: Path, template: Template) -> dict:
    """Parse an angles file into keyframe theta (F, B, 3) radians and global parameters."""
    data = read_yaml(path, "angles file")
    if not data:
        raise AnimreconError(f"{path}: the angles file is empty (expected 'keyframes: [{{bone: [x, y, z]}}, ...]')")
    if not isinstance(data, dict):
        raise AnimreconError(f"{path}: expected a mapping with 'keyframes'")
    unknown = set(data) - ANGLE_KEYS
    if unknown:
        raise AnimreconError(f"{path}: unknown key '{sorted(unknown)[0]}' (expected {', '.join(sorted(ANGLE_KEYS))})")
    frames = data.get("keyframes") or [{}]
    if not isinstance(frames, list):
        raise AnimreconError(f"{path}: keyframes: expected a list of {{bone: [x, y, z]}} mappings")
    index = {n: i for i, n in enumerate(template.bone_names)}
    theta = np.zeros((len(frames), template.num_bones, 3))
    for f, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise AnimreconError(f"{path}: keyframes[{f}]: expected a mapping of bone names to angles")
        for bone, angles in frame.items():
            if bone not in index:
                import difflib

                close = difflib.get_close_matches(str(bone), index, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise AnimreconError(f"{path}: keyframes[{f}]: unknown bone '{bone}'{hint}")
            theta[f, index[bone]] = np.deg2rad(_vector(angles, f"{path}: keyframes[{f}].{bone}"))
    glob = {k: _vector(data[k], f"{path}: {k}") for k in ("rotation", "translation", "scale") if k in data}
    if "rotation" in glob:
        glob["rotation"] = np.deg2rad(glob["rotation"])
    return {"theta": theta, **glob}


def interpolate_keyframes(keys: np.ndarray, frames: int) -> np.ndarray:
    """Spread keyframes (F, ...) evenly over ``frames`` and interpolate linearly."""
    F = len(keys)
    if frames <= F:
        return keys[:max(frames, 1)] if frames < F else keys
    s = np.linspace(0, F - 1, frames)
    lo = np.floor(s).astype(int)
    hi = np.minimum(lo + 1, F - 1)
    w = (s - lo).reshape(-1, *([1] * (keys.ndim - 1)))
    return (1 - w) * keys[lo] + w * keys[hi]


@writes
def run(project: Project, template_path: Path, angles: Path | None, out: Path, *,
        frames: int | None = None, random_deg: float | None = None, seed: int | None = None) -> Path | None:
    """Pose the template; write ``out`` (animrecon.pose) and meshes/<stem>/frame_XXXX.ply."""
    cfg = project.config("pose", frames=frames, random_deg=random_deg)
    pcfg = project.config("project", seed=seed)
    template_path, out = project.path(template_path), project.path(out)
    inputs = {"template": template_path}
    if angles is not None:
        inputs["angles"] = project.path(angles)
    text = project.config_text(pcfg, cfg)
    key = project.start_stage("pose", text, inputs, [out])
    if key is None:
        return None
    mesh_dir = project.path("meshes") / out.stem
    device = project.device()
    template = read_template(template_path, dtype=torch.float64, device=device)
    # vertices, joints and keypoints per frame, with the bone transforms and LBS's temporaries
    per_frame = 8 * (4 * 3 * template.vertices.shape[0] + 40 * template.num_bones + 3 * len(template.keypoint_names))
    check_memory(per_frame * float(cfg.frames), f"pose.frames = {cfg.frames}")
    spec = read_angles(inputs["angles"], template) if angles is not None else {"theta": np.zeros((1, template.num_bones, 3))}
    theta = interpolate_keyframes(spec["theta"], cfg.frames)
    T = len(theta)
    if cfg.random_deg > 0:
        rng = np.random.default_rng(pcfg.seed)
        theta = theta + np.deg2rad(cfg.random_deg) * rng.standard_normal(theta.shape)
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64, device=device)  # noqa: E731
    params = PoseParams(
        theta=f64(theta), beta=torch.ones(template.num_bones, 3, dtype=torch.float64, device=device),
        scale=f64(spec.get("scale", np.ones(3))),
        rotation=f64(np.tile(spec.get("rotation", np.zeros(3)), (T, 1))),
        translation=f64(np.tile(spec.get("translation", np.zeros(3)), (T, 1))),
    )
    output = template(params)
    write_artifact(out, "animrecon.pose", {
        "theta": params.theta, "beta": params.beta, "scale": params.scale, "rotation": params.rotation,
        "translation": params.translation, "vertices": output.vertices, "joints": output.joints,
        "keypoints": output.keypoints, "bone_names": np.array(template.bone_names, dtype=object),
        "keypoint_names": np.array(template.keypoint_names, dtype=object),
    }, units=template.units, config=text, inputs=inputs, stage_key=key, compress=True)
    if cfg.write_meshes:
        faces = template.faces.cpu().numpy()
        colors = template.vertex_colors.cpu().numpy()
        with progress() as bar:
            task = bar.add_task("writing meshes", total=T)
            for t in range(T):
                write_mesh(mesh_dir / f"frame_{t:04d}.ply", output.vertices[t].cpu().numpy(), faces, colors)
                bar.advance(task)
    picture = project.path("reports") / f"{out.stem}.png"
    mesh_frames_png(picture, output.vertices.cpu().numpy(), template.faces.cpu().numpy(),
                    template.vertex_colors.cpu().numpy(), output.joints.cpu().numpy(),
                    template.parents.cpu().numpy(), title=f"{out.name}: {T} frames")
    wrote(f"{out}: {T} frames of {template.num_bones} bones"
         + (f", meshes in {mesh_dir}/" if cfg.write_meshes else "") + f", picture {picture}")
    return out

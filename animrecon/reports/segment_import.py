"""segment-import's picture: the template posed by a pose artifact, rendered into the cameras
whose masks were imported, so its outline can be laid over the masks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact
from animrecon.project import Project


def rendered_outlines(project: Project, pose: Path, cameras: Path, template: Path, cams: list[str],
                      frame: int, size: tuple[int, int]) -> np.ndarray:
    """The silhouettes (C, H, W) of ``pose``'s mesh at ``frame``, rendered in ``cams``."""
    import torch

    from animrecon.io.cameras import cameras_of
    from animrecon.io.template import read_template
    from animrecon.render.mesh import soft_silhouette

    p = read_artifact(project.path(pose), ("animrecon.pose",))
    cam = read_artifact(project.path(cameras), "animrecon.cameras")
    faces = read_template(project.path(template)).faces
    names = cam.names("names")
    missing = [c for c in cams if c not in names]
    if missing:
        raise AnimreconError(f"{project.path(cameras)}: no camera {', '.join(missing)}")
    idx = [names.index(c) for c in cams]
    T = p["vertices"].shape[0]
    if not 0 <= frame < T:
        raise AnimreconError(f"{project.path(pose)}: no frame {frame} (it has {T})")
    views = replace(cameras_of(cam).select(idx), image_size=torch.tensor([list(size)] * len(idx)))  # the masks' size
    V = torch.as_tensor(p["vertices"][frame])
    return soft_silhouette(V, faces, views, sigma=0.05).numpy()

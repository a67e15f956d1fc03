"""Template artifacts: ``template.h5`` (schema animrecon.template) plus ``template.ply``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.errors import ArtifactError, ShapeError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.mesh import write_mesh
from animrecon.models.template import Template, sparse_from_coo


def template_to_arrays(t: Template) -> dict[str, np.ndarray]:
    """The template as the datasets of schema animrecon.template."""
    W = t.weights.coalesce()
    M = t.keypoint_map.coalesce()
    n = lambda x: x.detach().cpu().numpy()  # noqa: E731
    return {
        "vertices": n(t.vertices).astype(np.float64), "faces": n(t.faces).astype(np.int64),
        "bone_names": np.array(t.bone_names, dtype=object), "parents": n(t.parents).astype(np.int64),
        "rest_transforms": n(t.rest_transforms).astype(np.float64),
        "skin/vertex": n(W.indices()[0]), "skin/bone": n(W.indices()[1]),
        "skin/weight": n(W.values()).astype(np.float64),
        "keypoint_names": np.array(t.keypoint_names, dtype=object),
        "keypoint_map/keypoint": n(M.indices()[0]), "keypoint_map/vertex": n(M.indices()[1]),
        "keypoint_map/weight": n(M.values()).astype(np.float64),
        "joint_limits": n(t.joint_limits).astype(np.float64), "locked_axes": n(t.locked_axes).astype(bool),
        "bone_pairs": n(t.bone_pairs).astype(np.int64).reshape(-1, 2), "mirror": n(t.mirror).astype(np.int64),
        "part_labels": n(t.part_labels).astype(np.int64), "part_names": np.array(t.part_names, dtype=object),
        "vertex_colors": n(t.vertex_colors).astype(np.float64),
    }


def write_template(path: Path, template: Template, *, config: str = "", inputs=None,
                   stage_key: str = "", ply: bool = True, created: str | None = None) -> Path:
    """Write ``path`` (.h5) and, beside it, the rest mesh as ``<stem>.ply``."""
    path = Path(path)
    write_artifact(path, "animrecon.template", template_to_arrays(template), units=template.units,
                   config=config, inputs=inputs, stage_key=stage_key, created=created)
    if ply:
        write_mesh(path.with_suffix(".ply"), template.vertices.detach().cpu().numpy(),
                   template.faces.cpu().numpy(), template.vertex_colors.detach().cpu().numpy())
    return path


def read_template(path: Path, dtype=torch.float32, device=None) -> Template:
    """Read a template artifact into a :class:`Template`."""
    art = read_artifact(path, "animrecon.template")
    d = art.data
    N, B, K = len(d["vertices"]), len(d["parents"]), len(d["keypoint_names"])
    for name, idx, hi in (("skin/vertex", d["skin/vertex"], N), ("skin/bone", d["skin/bone"], B),
                          ("keypoint_map/keypoint", d["keypoint_map/keypoint"], K),
                          ("keypoint_map/vertex", d["keypoint_map/vertex"], N)):
        if idx.size and (idx.min() < 0 or idx.max() >= hi):
            raise ArtifactError(f"{path}: dataset '{name}' has indices outside [0, {hi})")
    for name in ("vertices", "rest_transforms", "skin/weight", "keypoint_map/weight", "joint_limits"):
        if not np.isfinite(d[name]).all():
            raise ArtifactError(f"{path}: dataset '{name}' holds NaN or infinite values")
    f = lambda k: torch.as_tensor(d[k], dtype=dtype, device=device)  # noqa: E731
    i = lambda k: torch.as_tensor(d[k], dtype=torch.long, device=device)  # noqa: E731
    try:
        return Template(
            vertices=f("vertices"), faces=i("faces"), bone_names=art.names("bone_names"),
            parents=i("parents"), rest_transforms=f("rest_transforms"),
            weights=sparse_from_coo(d["skin/vertex"], d["skin/bone"], d["skin/weight"], (N, B), dtype).to(device),
            keypoint_names=art.names("keypoint_names"),
            keypoint_map=sparse_from_coo(d["keypoint_map/keypoint"], d["keypoint_map/vertex"],
                                         d["keypoint_map/weight"], (K, N), dtype).to(device),
            joint_limits=f("joint_limits"), locked_axes=torch.as_tensor(d["locked_axes"], dtype=torch.bool, device=device),
            bone_pairs=i("bone_pairs"), mirror=i("mirror"), part_labels=i("part_labels"),
            part_names=art.names("part_names"), vertex_colors=f("vertex_colors"), units=art.units or "m",
        )
    except ShapeError as exc:
        raise ArtifactError(f"{path}: {exc}") from None


def individual(template, art):
    """The template reshaped to the fitted individual when the artifact carries its rest mesh
    (``rest_vertices``, ``rest_joints``: a shape-model fit), else the template itself."""
    if "rest_vertices" not in art:
        return template
    like = dict(dtype=template.vertices.dtype, device=template.vertices.device)
    return template.reshaped(torch.as_tensor(art["rest_vertices"], **like), torch.as_tensor(art["rest_joints"], **like))

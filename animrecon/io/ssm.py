"""``ssm.h5`` (schema ``animrecon.ssm``) to and from :class:`animrecon.models.ssm.ShapeModel`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.models.ssm import ShapeModel


def write_ssm(path: Path, model: ShapeModel, faces: np.ndarray, bone_names: list[str], explained: np.ndarray,
              quality: dict, training_names: list[str], **common) -> Path:
    data = {"mean": model.mean, "components": model.components, "variances": model.variances,
            "explained": explained, "joint_mean": model.joint_mean, "joint_components": model.joint_components,
            "faces": faces, "bone_names": np.array(bone_names, dtype=object),
            "training_names": np.array(training_names, dtype=object)}
    Q = len(quality["components"])
    gen = np.full(Q, np.nan)
    gen[:len(quality["generalization"])] = quality["generalization"]
    data |= {"quality/components": quality["components"], "quality/compactness": quality["compactness"],
             "quality/generalization": gen, "quality/specificity": quality["specificity"]}
    if model.weights is not None:
        data["weights"] = model.weights.astype(np.float32)
    if model.pose_mean is not None:
        data |= {"pose_mean": model.pose_mean, "pose_cov": model.pose_cov}
    return write_artifact(path, "animrecon.ssm", data, compress=True, **common)


def read_ssm(path: Path, template=None) -> ShapeModel:
    """The shape model of ``path``; with ``template``, checked to share its topology and bones."""
    art = read_artifact(path, "animrecon.ssm")
    if template is not None:
        if art["mean"].shape[0] != template.num_vertices or not np.array_equal(art["faces"], template.faces.cpu().numpy()):
            raise AnimreconError(f"{path}: dataset 'mean' has {art['mean'].shape[0]} vertices (or other faces); the "
                                 f"template has {template.num_vertices}: a shape model fits only its own template")
        if art.names("bone_names") != list(template.bone_names):
            raise AnimreconError(f"{path}: bone_names differ from the template's")
    get = lambda k: art[k].astype(np.float64) if k in art else None  # noqa: E731
    return ShapeModel(get("mean"), get("components"), get("variances"), get("joint_mean"), get("joint_components"),
                      get("weights"), get("pose_mean"), get("pose_cov"))

"""``animrecon build-ssm``: a statistical shape model of a template from registered meshes.

Reads the template and registered meshes of many individuals in its standard pose (PLY/OBJ,
the template's vertices in its order, e.g. ``raw/population/shapes/``), and optionally
fitted poses (``--poses``: pose, fit or meshes artifacts holding theta). Builds
(:mod:`animrecon.models.ssm`):

1. generalized Procrustes alignment, then PCA with ``build_ssm.components`` components (or
   the fewest explaining ``build_ssm.variance``); the shape prior is N(0, I) in the whitened
   coefficients;
2. the pose prior: mean and covariance of every given theta;
3. SSDR skinning weights (py-dem-bones), when a poses artifact also holds its meshes
   (``vertices``): one individual in many poses, or several (one artifact each: Dem Bones'
   multi-subject mode), the bones moved by the template's hierarchy;
4. model quality: compactness, leave-one-out generalization, specificity.

Writes ``ssm.h5`` (``animrecon.ssm``, for ``fit --points --ssm``), ``reports/build_ssm.png``
(the three curves; the first modes of variation) and ``reports/build_ssm.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon.console import wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact
from animrecon.io.mesh import read_mesh
from animrecon.io.template import read_template
from animrecon.models import ssm as S
from animrecon.project import Project, writes
from animrecon.reports.build_ssm import report_png

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")
PER_POSE_NDIM = {"beta": 2, "scale": 1, "rotation": 1, "translation": 1}


def mesh_files(sources: list[Path]) -> list[Path]:
    files = []
    for s in sources:
        if not s.exists():
            raise AnimreconError(f"{s}: not found (registered meshes: files or folders)")
        files += sorted(p for p in s.iterdir() if p.suffix.lower() in MESH_SUFFIXES) if s.is_dir() else [s]
    return files


def read_shapes(files: list[Path], template) -> np.ndarray:
    """(M, N, 3) vertices of meshes that share the template's topology."""
    N = template.num_vertices
    faces = template.faces.cpu().numpy()
    shapes = []
    for f in files:
        m = read_mesh(f)
        if len(m.vertices) != N or not np.array_equal(np.asarray(m.faces), faces):
            raise AnimreconError(f"{f}: {len(m.vertices)} vertices and {len(m.faces)} faces; a registered mesh has "
                                 f"the template's {N} and {len(faces)}, in its order")
        v = np.asarray(m.vertices, np.float64)
        if not np.isfinite(v).all():
            raise AnimreconError(f"{f}: vertices hold NaN or infinite values")
        shapes.append(v)
    return np.stack(shapes)


def read_poses(paths: list[Path], template) -> list:
    """Each poses artifact's (theta (T, B, 3), the artifact)."""
    out = []
    for p in paths:
        art = read_artifact(p, ("animrecon.pose", "animrecon.fit", "animrecon.meshes"))
        if "bone_names" in art and art.names("bone_names") != list(template.bone_names):
            raise AnimreconError(f"{p}: bone_names differ from the template's")
        theta = art["theta"]
        if theta.ndim != 3 or theta.shape[1:] != (template.num_bones, 3) or not np.isfinite(theta).all():
            raise AnimreconError(f"{p}: dataset 'theta' has shape {theta.shape} (or non-finite values); expected "
                                 f"(T, {template.num_bones}, 3)")
        out.append((theta, art))
    return out


def pose_value(art, key: str, t: int):
    """``art[key]`` of pose t: per pose (one more axis than a single pose's) or shared; None if absent."""
    if key not in art:
        return None
    return art[key][t] if art[key].ndim == PER_POSE_NDIM[key] + 1 else art[key]


def ssdr(template, poses: list, cfg) -> tuple[np.ndarray, float, int]:
    """SSDR weights from the poses artifacts that hold meshes; (weights, RMSE, frames)."""
    rest, posed, subject, motions = [], [], [], []
    for s, (theta, art) in enumerate(a for a in poses if "vertices" in a[1]):
        V = art["vertices"]
        if V.shape[1:] != (template.num_vertices, 3):
            raise AnimreconError(f"{art.path}: dataset 'vertices' has shape {V.shape}; SSDR needs the template's "
                                 f"{template.num_vertices} vertices")
        for t in range(len(theta)):
            u, _, m = S.bone_motion(template, theta[t], *(pose_value(art, k, t) for k in PER_POSE_NDIM))
            if t == 0:
                rest.append(u)
            posed.append(V[t])
            subject.append(s)
            motions.append(m)
    if not posed:
        return None, float("nan"), 0
    W, rmse = S.ssdr_weights(np.stack(rest), np.stack(posed), np.array(subject), np.stack(motions),
                             template.faces.cpu().numpy(), cfg.ssdr_nnz, cfg.ssdr_smooth, cfg.ssdr_iters)
    return W, rmse, len(posed)


@writes
def run(project: Project, sources: list[Path], template: Path = Path("template.h5"),
        poses: list[Path] | None = None, out: Path = Path("ssm.h5")) -> Path | None:
    """Reads the registered meshes ``sources`` (one topology with ``template``) and optionally
    fitted ``poses``; writes the shape model ``out`` (``animrecon.ssm``) and
    ``reports/build_ssm.png``. None when up to date."""
    cfg = project.config("build_ssm")
    template_path = project.path(template)
    project.require({"template": template_path})
    files = mesh_files([project.path(s) for s in sources])
    if len(files) < 3:
        raise AnimreconError(f"{', '.join(map(str, sources))}: {len(files)} registered meshes; a shape model needs "
                             "at least 3")
    pose_paths = [project.path(p) for p in poses or []]
    project.require({f"poses_{i}": p for i, p in enumerate(pose_paths)})
    out = project.path(out)
    inputs = {"template": template_path} | {f"mesh_{i}": f for i, f in enumerate(files)} \
        | {f"poses_{i}": p for i, p in enumerate(pose_paths)}
    text = project.config_text(cfg)
    key = project.start_stage("build-ssm", text, inputs, [out])
    if key is None:
        return None
    tmpl = read_template(template_path, dtype=torch.float64)
    shapes = read_shapes(files, tmpl)
    pose_data = read_poses(pose_paths, tmpl)
    aligned = S.gpa(shapes, tmpl.vertices.numpy(), scale=cfg.gpa_scale)
    mean, comps, lam, share = S.pca(aligned, cfg.components, cfg.variance)
    R = S.joint_regressor(tmpl)
    joint_mean = S.regress_joints(tmpl, R, mean)
    joint_comps = np.einsum("bn,cnk->cbk", R, comps)
    quality = S.quality(aligned, max(len(lam), 1), cfg.quality_samples, project.config("project").seed)
    pose_mean = pose_cov = None
    if pose_data:
        free = tmpl.free_axes.cpu().numpy()
        pose_mean, pose_cov = S.pose_prior(np.concatenate([t for t, _ in pose_data]), free, cfg.pose_ridge)
    W, rmse, frames = ssdr(tmpl, pose_data, cfg) if cfg.ssdr else (None, float("nan"), 0)
    model = S.ShapeModel(mean, comps, lam, joint_mean, joint_comps, W, pose_mean, pose_cov)
    from animrecon.io.ssm import write_ssm

    write_ssm(out, model, tmpl.faces.numpy(), tmpl.bone_names, share, quality, [f.stem for f in files],
              units=tmpl.units, config=text, inputs=inputs, stage_key=key,
              attrs={"ssdr_rmse": rmse, "ssdr_frames": frames})
    C = len(lam)
    summary = {"ssm": str(out), "shapes": len(files), "components": C, "explained": float(share.sum()),
               "generalization": float(quality["generalization"][-1]) if len(quality["generalization"]) else None,
               "generalization_components": len(quality["generalization"]),
               "specificity": float(quality["specificity"][-1]) if C else None,
               "pose_prior_poses": int(sum(len(t) for t, _ in pose_data)), "ssdr_frames": frames,
               "ssdr_rmse": rmse, "units": tmpl.units, "stage_key": key}
    if W is not None:
        W0 = tmpl.weights.to_dense().numpy()
        summary["ssdr_dominant_bone_agreement_with_template"] = float((W.argmax(1) == W0.argmax(1)).mean())
    reports = project.path("reports")
    with atomic_path(reports / "build_ssm.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    report_png(reports / "build_ssm.png", quality, model, tmpl, summary)
    wrote(f"{out}: {C} components of {len(files)} shapes ({100 * share.sum():.1f}% of the variance)"
         + (f", pose prior of {summary['pose_prior_poses']} poses" if pose_data else "")
         + (f", SSDR weights from {frames} posed meshes (RMSE {rmse:.3g} {tmpl.units})" if W is not None else "")
         + "; reports/build_ssm.png, reports/build_ssm.json")
    return out



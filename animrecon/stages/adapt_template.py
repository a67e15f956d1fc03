"""``animrecon adapt-template FIT...``: a template re-proportioned to another species from scans.

The PIG is the only quadruped template there is; a cow is not a big pig (its legs are twice as
long for its body). Fit the template to a few scans of the new species with a loose shape
prior (``fit --points`` with ``fit_points.shape_sd: 0.5``: per-bone scales free to go far;
``iters: 400``, as they have far to go),
then this stage averages the fitted individuals' rest meshes (theta = 0, each one's bone
scales and size, in the model frame) and joints into a new template: the same rig, skinning,
parts, keypoints and landmark vertices, with the new species' proportions. Fits of new animals
against it start from (and are held, by the usual shape prior, near) those proportions.

Writes the template (``template_adapted.h5`` and its PLY) and ``reports/NAME.json`` with each
bone's mean scale relative to the source template.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon.console import note, wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact
from animrecon.io.template import read_template, write_template
from animrecon.models.template import PoseParams
from animrecon.project import Project, writes


def rest_shape(template, art) -> tuple[torch.Tensor, torch.Tensor]:
    """The fitted individual's rest mesh (N, 3) and joints (B, 3): theta = 0 with its bone
    scales and size, no global rotation or translation."""
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    out = template(PoseParams(theta=torch.zeros(template.num_bones, 3, dtype=torch.float64),
                              beta=f64(art["beta"]), scale=f64(art["scale"])))
    return out.vertices, out.joints


@writes
def run(project: Project, fits: list[Path], template: Path = Path("template.h5"),
        out: Path = Path("template_adapted.h5")) -> Path | None:
    """Reads the free-shape ``fits`` (fit --points) and the ``template`` they were made with;
    writes the re-proportioned template ``out`` (+ PLY) and ``reports/<out>.json``. None when
    up to date."""
    if not fits:
        raise AnimreconError("adapt-template: give at least one fit (fit.h5 of `animrecon fit --points`)")
    paths = {f"fit_{i}": project.path(f) for i, f in enumerate(fits)} | {"template": project.path(template)}
    project.require(paths, {"template": "the template the fits were made with"})
    out = project.path(out)
    key = project.start_stage("adapt-template", f"adapt_template:\n  fits: {len(fits)}\n", paths, [out])
    if key is None:
        return None
    source = read_template(paths["template"], dtype=torch.float64)
    meshes, joints, scales = [], [], []
    for role, path in paths.items():
        if role == "template":
            continue
        art = read_artifact(path, "animrecon.fit")
        if art.names("bone_names") != source.bone_names:
            raise AnimreconError(f"{path}: bone_names differ from those of {paths['template'].name}: fitted with "
                                 "another template")
        if "rest_vertices" in art:
            raise AnimreconError(f"{path}: a shape-model fit (--ssm); adapt from fits with per-bone scales")
        V, J = rest_shape(source, art)
        meshes.append(V)
        joints.append(J)
        scales.append(np.asarray(art["beta"]) * np.asarray(art["scale"])[None])
    V, J = torch.stack(meshes).mean(0), torch.stack(joints).mean(0)
    adapted = source.reshaped(V, J)
    write_template(out, adapted, config=f"# adapted from {len(fits)} fits\n", inputs=paths, stage_key=key)
    factors = np.exp(np.log(np.stack(scales)).mean(0))  # (B, 3) geometric mean over the fits
    spread = np.stack(scales).std(0) / np.stack(scales).mean(0) if len(fits) > 1 else np.zeros_like(factors)
    size = lambda v: float(np.linalg.norm(v.max(0) - v.min(0)))  # noqa: E731
    report = {"source": str(paths["template"]), "fits": [str(p) for r, p in paths.items() if r != "template"],
              "size_source": size(source.vertices.numpy()), "size_adapted": size(V.numpy()),
              "bone_scales": {b: [round(float(v), 4) for v in f] for b, f in zip(source.bone_names, factors)},
              "bone_scale_spread": {b: round(float(s.max()), 4) for b, s in zip(source.bone_names, spread)}}
    with atomic_path(project.path("reports") / f"{out.stem}.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    longest = sorted(zip(source.bone_names, factors.mean(1)), key=lambda kv: -kv[1])[:3]
    note(f"largest bone scales: {', '.join(f'{b} {v:.2f}' for b, v in longest)} (of the source's, size included)")
    wrote(f"{out}, {out.with_suffix('.ply').name}: {source.num_bones} bones re-proportioned from {len(fits)} fits "
          f"(size {report['size_source']:.3g} -> {report['size_adapted']:.3g} {source.units}); "
          f"reports/{out.stem}.json")
    return out

"""``animrecon build-template``: an articulated template from a CT scan or a surface mesh.

Volume (:mod:`animrecon.io.volumes`) -> crop / downsample -> surface
(:mod:`animrecon.models.surface`: decimated and isotropically remeshed) -> closed and
manifold, checked; or ``--from-mesh`` a PLY /
OBJ / STL, cleaned and checked the same way. A skeleton spec (:mod:`animrecon.io.skeleton`)
gives the bones, their bind frames, limits, locks, pairs and keypoint landmarks; skinning
weights by heat diffusion (:mod:`animrecon.models.skinning`); keypoints bound by barycentric
weights of the nearest surface point. Writes the template (``.h5`` + ``.ply``) and a report:
``reports/<stem>_histogram.png`` (volumes: the intensity histogram with the threshold),
``reports/<stem>_skeleton.png`` (the skeleton over the mesh) and ``reports/<stem>_weights.png``
(the weight fields of a few bones).

``animrecon export-skeleton TEMPLATE`` writes the spec of an existing template, to start from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml

from animrecon.console import note, wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path
from animrecon.io.skeleton import read_skeleton, spec_from_template
from animrecon.io.template import read_template, write_template
from animrecon.models.template import Template, sparse_from_coo
from animrecon.project import Project, writes
from animrecon.reports.build_template import histogram_png, report_pngs

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")


def crop_volume(vol, crop: list[int], step: int, source: str):
    if crop:
        if len(crop) != 6:
            raise AnimreconError(f"{source}: build_template.crop: expected [z0, z1, y0, y1, x0, x1], got {crop}")
        z0, z1, y0, y1, x0, x1 = crop
        vol.origin = vol.origin + vol.spacing * np.array([x0, y0, z0])
        vol.data = vol.data[z0:z1, y0:y1, x0:x1]
    if step > 1:
        vol.data = vol.data[::step, ::step, ::step]
        vol.spacing = vol.spacing * step
    return vol.check()


def surface_from(project: Project, source: Path, cfg, from_mesh: bool, stem: str):
    from animrecon.models import surface as S

    if from_mesh:
        import trimesh

        if source.suffix.lower() not in MESH_SUFFIXES:
            raise AnimreconError(f"{source}: --from-mesh expects {', '.join(MESH_SUFFIXES)}")
        try:
            raw = trimesh.load(source, process=False, force="mesh")
        except Exception as exc:  # trimesh raises many kinds on bad files
            raise AnimreconError(f"{source}: not a readable mesh ({exc})") from None
        if not len(getattr(raw, "faces", [])):
            raise AnimreconError(f"{source}: holds no triangles")
        mesh = S.clean(raw.vertices, raw.faces)
        open_edges = S.open_edges(mesh)
        if cfg.fill_holes or 0 < open_edges <= 0.01 * len(mesh.edges_unique):
            mesh = S.fill_holes(mesh)
            if open_edges and not cfg.fill_holes:
                note(f"{source.name}: closed its small holes ({open_edges} open edges, no vertex added) before the "
                     "checks; set build_template.fill_holes: true to close larger ones")
        if cfg.simplify_meshes:
            mesh = S.remesh(S.simplify(mesh, cfg.target_vertices), cfg.remesh_iterations, cfg.target_vertices)
        return mesh, {}
    from animrecon.io.volumes import read_volume

    vol = crop_volume(read_volume(source, cfg.format, cfg.voxel_size), cfg.crop, cfg.downsample, str(source))
    try:
        seg = S.segment(vol.data, cfg.iso_level, cfg.max_level, cfg.denoise_sigma, cfg.close_voxels)
    except AnimreconError as exc:
        raise AnimreconError(f"{source}: {exc}") from None
    hist = project.path("reports") / f"{stem}_histogram.png"
    histogram_png(hist, seg.smoothed, seg.level, seg.method, cfg.max_level)
    V, F = S.marching_cubes(seg.mask, vol.spacing, vol.origin, cfg.smooth_voxels)
    mesh = S.remesh(S.simplify(S.clean(V, F), cfg.target_vertices), cfg.remesh_iterations, cfg.target_vertices)
    return mesh, {"level": seg.level, "method": seg.method, "voxels": int(seg.mask.sum()),
                  "voxel_size": vol.spacing.tolist(), "histogram": hist}


def inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    return scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32)), nsamples=3).numpy() > 0.5


def build(mesh, spec, cfg, skeleton_path: Path) -> Template:
    from animrecon.models.skinning import heat_weights, keypoint_map
    from animrecon.models.surface import closest_points

    V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    body = float(np.linalg.norm(V.max(0) - V.min(0)))
    out = ~inside(V, F, spec.heads)
    if out.any():
        dist = closest_points(V, F, spec.heads[out])[1]
        far = dist > cfg.bone_tolerance * body
        if far.any():
            b = np.flatnonzero(out)[np.argmax(far)]
            raise AnimreconError(f"{skeleton_path}: bone '{spec.names[b]}' head lies outside the surface "
                                 f"({dist[np.argmax(far)]:.4g} from it; the body is {body:.4g} long)")
    W = heat_weights(V, F, spec.heads, spec.tails, cfg.max_influences, cfg.heat, deform=spec.deform)
    B = len(spec.names)
    if spec.keypoints.size:
        within = inside(V, F, spec.keypoints)
        rows, cols, vals, dist = keypoint_map(V, F, spec.keypoints, within)
        far = (dist > cfg.keypoint_max_distance * body) & ~within
        if far.any():
            k = int(np.argmax(far))
            raise AnimreconError(f"{skeleton_path}: keypoint '{spec.keypoint_names[k]}' lies {dist[k]:.4g} from the "
                                 f"mesh, outside it (over {cfg.keypoint_max_distance:g} of the body length {body:.4g})")
        deep = within & (dist > cfg.keypoint_max_distance * body)
        if deep.any():
            note(f"[yellow]note:[/] {int(deep.sum())} keypoints lie deep inside the body (joint centres?); each is "
                 f"bound to the surface on both sides of it (up to {dist[deep].max():.4g} away), so it moves with both")
    else:
        rows = cols = vals = np.zeros(0)
    A = np.tile(np.eye(4), (B, 1, 1))
    A[:, :3, :3], A[:, :3, 3] = spec.frames, spec.heads
    nz = np.nonzero(W)
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    return Template(
        vertices=f64(V), faces=torch.as_tensor(F), bone_names=list(spec.names), parents=torch.as_tensor(spec.parents),
        rest_transforms=f64(A), weights=sparse_from_coo(nz[0], nz[1], W[nz], (len(V), B), torch.float64),
        keypoint_names=list(spec.keypoint_names),
        keypoint_map=sparse_from_coo(rows, cols, vals, (len(spec.keypoint_names), len(V)), torch.float64),
        joint_limits=f64(spec.limits), locked_axes=torch.as_tensor(spec.locked), bone_pairs=torch.as_tensor(spec.pairs),
        mirror=torch.arange(len(V)), part_labels=torch.as_tensor(W.argmax(1)), part_names=list(spec.names),
        vertex_colors=f64(np.tile(np.asarray(cfg.color, float), (len(V), 1))), units=spec.units or cfg.units or "mm",
    )


@writes
def run(project: Project, source: Path, skeleton: Path, out: Path = Path("template.h5"),
        from_mesh: bool = False, fmt: str | None = None, fill_holes: bool | None = None) -> Path | None:
    """Reads a CT volume (or, ``from_mesh``, a mesh) ``source`` and the skeleton spec
    ``skeleton``; writes the template ``out`` (+ PLY) and its report PNGs (histogram,
    skeleton, weights). None when up to date."""
    cfg = project.config("build_template", format=fmt, fill_holes=fill_holes)
    source, skeleton, out = project.path(source), project.path(skeleton), project.path(out)
    for p in (source, skeleton):
        if not p.exists():
            raise AnimreconError(f"{p}: not found")
    spec = read_skeleton(skeleton)
    text = project.config_text(cfg) + f"# from mesh: {from_mesh}\n"
    key = project.start_stage("build-template", text, {"source": source, "skeleton": skeleton}, [out])
    if key is None:
        return None
    mesh, info = surface_from(project, source, cfg, from_mesh, out.stem)
    from animrecon.models.surface import check_closed

    check_closed(mesh, str(source))
    template = build(mesh, spec, cfg, skeleton)
    write_template(out, template, config=text, inputs={"source": source, "skeleton": skeleton}, stage_key=key)
    pngs = report_pngs(project, template, out.stem) + ([info["histogram"]] if info else [])
    from animrecon.models.surface import min_angles

    what = (f"threshold {info['level']:.4g} ({info['method']}), {info['voxels']} voxels, " if info else "")
    what += f"smallest angles {np.median(min_angles(mesh)):.0f} deg (median), "
    wrote(f"{out} and {out.with_suffix('.ply').name}: {what}{len(template.vertices)} vertices, "
         f"{len(template.faces)} faces, {template.num_bones} bones, {len(template.keypoint_names)} keypoints; "
         + ", ".join(str(p.relative_to(project.root)) if p.is_relative_to(project.root) else str(p) for p in pngs))
    return out


@writes
def export_skeleton(project: Project, template: Path, out: Path) -> Path:
    t = read_template(project.path(template), dtype=torch.float64)
    out = project.path(out)
    with atomic_path(out) as tmp:
        tmp.write_text(f"# skeleton spec of {template.name}: edit it, then `animrecon build-template`\n"
                       + yaml.safe_dump(spec_from_template(t), sort_keys=False, default_flow_style=None, width=120))
    wrote(f"{out}: {t.num_bones} bones, {len(t.keypoint_names)} keypoints")
    return out

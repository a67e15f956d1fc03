"""``animrecon fit --points``: the template fitted to one clean point cloud of an animal.

Reads the template, the cloud (``cloud.ply`` from ``clean-cloud``: points and normals), the
scan keypoints (``scan_keypoints.h5`` from ``scan-keypoints``, or a CSV ``name,x,y,z``)
whose names are landmarks of the template (``landmarks.vertices``), and optionally a shape
model (``--ssm ssm.h5`` from ``build-ssm``: PCA shape, pose prior, SSDR weights). The floor
plane comes from ``reports/clean_cloud.json`` when that report belongs to the cloud. The fit
is :mod:`animrecon.fitting.points`.

Writes ``fit.h5`` (``animrecon.fit``: pose, shape, losses, landmarks), the fitted mesh
(``fit.ply``, world) and the pose-normalised one (``fit_normalised.ply``: theta = 0, model
frame, what ``measure`` measures), and ``reports/fit_points.png`` (the mesh over the cloud, side
and top, the normalised mesh, the loss curve).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from animrecon.config import settings_for
from animrecon.console import note, progress, warn, wrote
from animrecon.core.measurements import landmarks_from
from animrecon.errors import AnimreconError
from animrecon.fitting.points import TERMS, PointCloudFit, PointsData, PointsSettings, add_floor_hooves, fit_quality, left_angle, mirror_ratio
from animrecon.io.artifact import write_artifact
from animrecon.io.keypoints3d import read_scan_keypoints
from animrecon.io.mesh import read_point_cloud, write_mesh
from animrecon.io.pig import builtin_landmarks
from animrecon.io.template import read_template
from animrecon.project import Project, writes
from animrecon.reports.fit_points import report_png

AXES = {"x": 0, "y": 1, "z": 2}


def settings_from(cfg) -> PointsSettings:
    return settings_for(PointsSettings, cfg, TERMS)


def rotate_axes(spec: dict, template, where: str) -> torch.Tensor:
    """``fit_points.rotate_axes`` as a (B, 3) mask."""
    mask = torch.zeros(template.num_bones, 3, dtype=torch.bool)
    for bone, axes in spec.items():
        if bone != "*" and bone not in template.bone_names:
            raise AnimreconError(f"{where}: fit_points.rotate_axes: '{bone}' is not a bone of the template")
        axes = [axes] if isinstance(axes, str) else axes
        if not isinstance(axes, list) or any(a not in AXES for a in axes):
            raise AnimreconError(f"{where}: fit_points.rotate_axes.{bone}: expected a list of x, y, z, got {axes!r}")
        rows = slice(None) if bone == "*" else template.bone_names.index(bone)
        for a in axes:
            mask[rows, AXES[a]] = True
    return mask


def map_names(names: list[str], mapping: dict, landmarks: dict, source: Path, where: str) -> list[str | None]:
    """The landmark each keypoint name stands for under ``landmarks.map`` (``{name: landmark}``,
    ``null``: none; a name that is a landmark itself needs no entry). With a map, a name it does
    not cover is an error listing them all; a landmark the template lacks is a warning."""
    if not mapping:
        return list(names)
    unmapped = [n for n in names if n not in mapping and n not in landmarks]
    if unmapped:
        raise AnimreconError(f"{where}: landmarks.map: {source.name} names {', '.join(unmapped)}, which the map does "
                             f"not cover and the template has no landmark of; map each to one of "
                             f"{', '.join(list(landmarks)[:8])} ..., or to null to leave it out")
    out = []
    for n in names:
        target = mapping.get(n, n)
        if target is not None and not isinstance(target, str):
            raise AnimreconError(f"{where}: landmarks.map.{n}: expected a landmark name or null, got {target!r}")
        if target is not None and target not in landmarks:
            warn(f"landmarks.map.{n}: '{target}' is not a landmark of the template; {n} is left out")
            target = None
        out.append(target)
    return out


def scan_targets(path: Path, landmarks: dict, template, dtype, mapping: dict | None = None, where: str = ""):
    """Targets (L, 3), weights (L,), the averaging matrix (L, N) and the names of the landmarks
    the scan keypoints name (through ``landmarks.map``: :func:`map_names`); the keypoints that
    name no landmark are reported and left out."""
    names, xyz, conf = read_scan_keypoints(path)
    mapped = map_names(names, mapping or {}, landmarks, path, where)
    names = [m if m is not None else f"{n} (mapped to null)" for n, m in zip(names, mapped)]
    use = [i for i, n in enumerate(names) if n in landmarks]
    ignored = [n for n in names if n not in landmarks]
    found = [i for i in use if np.isfinite(xyz[i]).all() and conf[i] > 0]
    if len(found) < 3:
        raise AnimreconError(f"{path}: {len(found)} keypoints name a landmark of the template and were found "
                             f"(need 3 for the similarity alignment); landmarks: {', '.join(list(landmarks)[:6])} ...")
    if ignored:
        note(f"[yellow]note:[/] {path.name}: {', '.join(ignored)} name no landmark of the template; left out")
    M = torch.zeros(len(use), template.num_vertices, dtype=dtype)
    for r, i in enumerate(use):
        idx = landmarks[names[i]]
        M[r, idx] = 1.0 / len(idx)
    w = np.where(np.isfinite(xyz[use]).all(-1), conf[use], 0.0)
    return torch.as_tensor(xyz[use], dtype=dtype), torch.as_tensor(w, dtype=dtype), M, [names[i] for i in use]


def floor_of(project: Project, cloud: Path) -> tuple[np.ndarray | None, float, np.ndarray | None]:
    """The floor plane, the cut height and the animal's left (``clean_cloud.left``, None when
    not given) from clean-cloud's report, when it made ``cloud``."""
    report = project.path("reports") / "clean_cloud.json"
    if not report.exists():
        return None, 0.0, None
    try:
        r = json.loads(report.read_text())
        if project.path(r["cloud"]).resolve() != cloud.resolve():
            return None, 0.0, None
        left = np.asarray(r["left"], float) if r.get("left") else None
        return np.asarray(r["floor_plane"], float), float(r.get("keep_above", 0.0)), left
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None, 0.0, None


def read_cloud(path: Path, max_points: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The cloud's points (P, 3) and normals (or None), evenly thinned to ``max_points`` (0: all)."""
    cloud = read_point_cloud(path)
    P = np.asarray(cloud.points)
    if len(P) < 100 or not np.isfinite(P).all():
        raise AnimreconError(f"{path}: {len(P)} points (need at least 100 finite ones)")
    normals = np.asarray(cloud.normals) if cloud.has_normals() else None
    if max_points and len(P) > max_points:
        keep = np.linspace(0, len(P) - 1, max_points).astype(int)
        P, normals = P[keep], None if normals is None else normals[keep]
    return P, normals


def fit_datasets(fitter: PointCloudFit, p, posed, total, terms: dict, history: list[float], M: torch.Tensor,
                 used: list[str], shape_model) -> dict:
    """The ``animrecon.fit`` datasets of the fitted parameters ``p`` and their posed mesh."""
    tmpl, cpu = fitter.template, lambda x: x.detach().double().cpu().numpy()  # noqa: E731
    B = tmpl.num_bones
    data_out = {
        "theta": cpu(p.pose.theta * fitter.free)[None], "beta": cpu(p.shape) if shape_model is None else np.ones((B, 3)),
        "scale": cpu(p.scale.expand(3)), "rotation": cpu(p.pose.rotation)[None], "translation": cpu(p.pose.translation)[None],
        "vertices": cpu(posed.vertices)[None], "joints": cpu(posed.joints)[None], "keypoints": cpu(posed.keypoints)[None],
        "bone_names": np.array(tmpl.bone_names, dtype=object),
        "keypoint_names": np.array(tmpl.keypoint_names, dtype=object),
        "loss": np.array([float(total)]), "terms": np.array([[float(terms.get(k, np.nan)) for k in TERMS]]),
        "term_names": np.array(TERMS, dtype=object), "weights": np.array([fitter.s.weights[k] for k in TERMS]),
        "history": np.array(history), "landmarks": cpu(M @ posed.vertices)[None],
        "landmark_names": np.array(used, dtype=object),
    }
    if shape_model is not None:
        V, J = shape_model.shape(p.shape)
        data_out |= {"rest_vertices": cpu(V), "rest_joints": cpu(J), "shape_coeffs": cpu(p.shape)}
    return data_out


@writes
def run(project: Project, points: Path, template: Path = Path("template.h5"), keypoints: Path | None = None,
        ssm: Path | None = None, out: Path = Path("fit.h5")) -> Path | None:
    """Reads the ``template``, the cloud ``points`` (clean-cloud), the scan ``keypoints`` and
    optionally a shape model ``ssm``; writes ``out`` (``animrecon.fit``, with its quality
    attributes), the fitted and pose-normalised meshes and ``reports/<out>_points.png``. None
    when up to date."""
    cfg, lcfg = project.config("fit_points"), project.config("landmarks")
    paths = {"template": project.path(template), "points": project.path(points),
             "keypoints": project.path(keypoints or "scan_keypoints.h5")}
    if ssm is not None:
        paths["ssm"] = project.path(ssm)
    project.require(paths, {"points": "make it with `animrecon clean-cloud`",
                            "keypoints": "make it with `animrecon scan-keypoints`, or pass a CSV name,x,y,z",
                            "ssm": "make it with `animrecon build-ssm`"})
    out = project.path(out)
    mesh_out, norm_out = out.with_suffix(".ply"), out.with_name(f"{out.stem}_normalised.ply")
    text = project.config_text(cfg, lcfg)
    key = project.start_stage("fit --points", text, paths, [out])
    if key is None:
        return None
    device = project.device()
    dtype = torch.float32  # a point cloud at millimetres: float32 is plenty and twice as fast
    where = str(project.config_file)
    tmpl = read_template(paths["template"], dtype=dtype, device=device)
    landmarks = landmarks_from(lcfg.vertices or builtin_landmarks(tmpl), tmpl.num_vertices, where)
    if not landmarks:
        raise AnimreconError(f"{where}: landmarks.vertices is empty and the template has no built-in landmarks; "
                             "declare the vertices the scan keypoints name")
    target, weight, M, used = scan_targets(paths["keypoints"], landmarks, tmpl, dtype, lcfg.map, where)
    P, normals = read_cloud(paths["points"], cfg.max_points)
    shape_model = None
    if ssm is not None:
        from animrecon.io.ssm import read_ssm

        shape_model = read_ssm(paths["ssm"], tmpl)
    mirror = mirror_ratio((M.double() @ tmpl.vertices.detach().double().cpu()).numpy(), target.double().numpy(),
                          weight.double().numpy())
    if mirror < 0.5:
        warn(f"{paths['keypoints'].name}: a mirror image of the template fits the keypoints {1 / mirror:.1f} times "
             "better than the template: left and right are probably swapped in their names (landmarks.map)")
    floor, cut, left = floor_of(project, paths["points"])
    if floor is not None and cfg.hooves_from_floor:
        target, weight, M, used = add_floor_hooves(P, floor, cut, landmarks, tmpl, target, weight, M, used)
    dev = lambda x: None if x is None else torch.as_tensor(x, dtype=dtype, device=device)  # noqa: E731
    data = PointsData(dev(P), dev(normals), target.to(device), weight.to(device), M.to(device), dev(floor), cut)
    fitter = PointCloudFit(tmpl, data, settings_from(cfg), shape_model, rotate_axes(cfg.rotate_axes, tmpl, where))
    t0 = time.perf_counter()
    with progress() as bar:
        task = bar.add_task(f"fit to {len(P):,} points", total=cfg.kp_iters + cfg.iters)
        p, history, switch = fitter.fit(fitter.initial(), on_iter=lambda: bar.advance(task))
        bar.update(task, completed=cfg.kp_iters + cfg.iters)
    seconds = time.perf_counter() - t0
    with torch.no_grad():
        total, terms = fitter.energy(p, fresh=True)
        posed, neutral = fitter.posed(p), fitter.posed(p, neutral=True)
    cpu = lambda x: x.detach().double().cpu().numpy()  # noqa: E731
    data_out = fit_datasets(fitter, p, posed, total, terms, history, M, used, shape_model)
    common = dict(units=tmpl.units, config=text, inputs=paths, stage_key=key)
    faces = tmpl.faces.cpu().numpy()
    quality = fit_quality(P, cpu(posed.vertices), faces, floor) | {"mirror_ratio": mirror}
    quality["left_angle_deg"] = left_angle(cpu(p.pose.rotation), left)
    if quality["left_angle_deg"] > 60:
        warn(f"the fitted animal's left is {quality['left_angle_deg']:.0f} deg from clean_cloud.left {left.round(2).tolist()}: "
             "it faces the other way than declared, or the keypoints' left and right names are swapped")
    write_mesh(mesh_out, cpu(posed.vertices), faces)
    write_mesh(norm_out, cpu(neutral.vertices), faces)
    write_artifact(out, "animrecon.fit", data_out, compress=True,
                   attrs={"data_from": switch, "seconds": seconds, "points": len(P), **quality}, **common)
    png = project.path("reports") / f"{out.stem}_points.png"
    report_png(png, P, cpu(posed.vertices), cpu(neutral.vertices), faces, history, switch, terms)
    wrote(f"{out}, {mesh_out.name}, {norm_out.name}: {len(P):,} points, {len(M)} landmarks, "
         f"{len(history)} iterations in {seconds:.1f} s; E_data {float(terms['data']):.3g}; {png}")
    return out

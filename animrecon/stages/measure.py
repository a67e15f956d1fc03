"""``animrecon measure``: body measurements of a posed template, pose-normalised and raw.

Reads a pose or fit artifact (every frame) and its template. Each frame's mesh is rebuilt
in the model frame (x tail to head, y across, z up; the global rotation and translation
dropped) twice: **normalised** (theta = 0, the individual's bone scales and global scale
kept: the standard pose measurements are defined in) and **raw** (its own joint angles, for
comparison). Measurements (:mod:`animrecon.core.measurements`) come from ``measure.specs`` in
the config, or the template's built-in set (the PIG's nine).

The subject is ``--subject`` or the project folder's name (one animal per folder, as batch
runs keep them; ``NAME/frame_XXXX`` for a sequence). Writes ``measurements.h5``
(normalised), ``measurements_raw.h5``, ``measurements.csv`` (both, one row per frame and
kind, with a ``flags`` column) and ``reports/measurements.json``.

Measurements that may be wrong are flagged (and warned of, or with ``measure.on_flag: fail``
refused): a fit whose cloud-to-mesh residuals are large for the body's size, whose lowest
point floats above (or sinks below) the floor clean-cloud found, and a measurement that
re-posing to theta = 0 changed beyond ``measure.max_pose_change`` (a collapsed section).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from animrecon.console import out as stdout, warn, wrote
from animrecon.core.measurements import landmarks_from, measure_all, named_points, specs_from
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact, write_artifact
from animrecon.io.measurements import write_measurements_csv
from animrecon.io.pig import builtin_landmarks, builtin_specs
from animrecon.io.template import individual, read_template
from animrecon.models.template import PoseParams
from animrecon.project import Project, writes


def measure_frames(template, art, specs, landmarks: dict, slab: float) -> tuple[np.ndarray, np.ndarray]:
    """(normalised, raw) values (T, M)."""
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    theta = art["theta"]
    beta = f64(art["beta"]) if "beta" in art else None
    scale = f64(art["scale"]) if "scale" in art else None
    labels, faces = template.part_labels.numpy(), template.faces.numpy()
    out = {"normalised": [], "raw": []}
    for t in range(len(theta)):
        for kind, th in (("normalised", np.zeros_like(theta[t])), ("raw", theta[t])):
            o = template(PoseParams(theta=f64(th), beta=beta, scale=scale))
            v = o.vertices.numpy()
            points = named_points(template.bone_names, o.joints.numpy(), landmarks, v)
            out[kind].append(measure_all(v, labels, points, specs, slab=slab, faces=faces))
    return np.array(out["normalised"]), np.array(out["raw"])


def quality_flags(art, names: list[str], norm: np.ndarray, raw: np.ndarray, cfg, units: str) -> tuple[list[str], list[list[str]]]:
    """Why the measurements may be wrong: flags of the whole fit (from the quality ``fit
    --points`` records: cloud-to-mesh residuals against the body size, the lowest point
    against the floor), and per measurement (T, M) where re-posing to theta = 0 changed it
    beyond ``measure.max_pose_change``. Returns (fit flags, kind -> message; per measurement,
    the messages of its flagged frames)."""
    a = art.attrs
    fit: dict[str, str] = {}  # kind -> message
    size = float(a.get("body_size", np.nan))
    p95, gap = float(a.get("residual_p95", np.nan)), float(a.get("floor_gap", np.nan))
    if np.isfinite(p95) and p95 > cfg.max_residual_share * size:
        fit["residuals"] = (f"residuals: 5% of the cloud is more than {p95:.3g} {units} from the mesh "
                            f"({p95 / size:.0%} of the body's {size:.3g} {units}; measure.max_residual_share "
                            f"{cfg.max_residual_share:.0%})")
    if np.isfinite(gap) and abs(gap) > cfg.max_floor_gap_share * size:
        where = "above" if gap > 0 else "below"
        fit["floor"] = (f"floor: the mesh's lowest point is {abs(gap):.3g} {units} {where} the floor (legs too "
                        "short or too long for this animal: heights are off by about as much)")
    mirror = float(a.get("mirror_ratio", np.nan))
    if mirror < 0.5:
        fit["mirrored"] = (f"mirrored: a mirror image of the template fits the scan keypoints {1 / mirror:.1f} times "
                           "better (left and right swapped in their names?)")
    with np.errstate(divide="ignore", invalid="ignore"):  # relative to the larger: a collapse reads near 100%
        change = np.abs(norm - raw) / np.maximum(np.abs(norm), np.abs(raw))
    per = [[f"pose: {names[m]} is {norm[t, m]:.3g} pose-normalised against {raw[t, m]:.3g} in the fitted pose"
            for t in range(len(norm)) if change[t, m] > cfg.max_pose_change] for m in range(len(names))]
    return fit, per


@writes
def run(project: Project, source: Path = Path("fit.h5"), template: Path = Path("template.h5"),
        out: Path = Path("measurements.h5"), subject: str | None = None) -> Path | None:
    """Reads the fit ``source`` and its ``template``; writes the pose-normalised measurements
    ``out``, the raw-pose ones beside it, ``measurements.csv`` (with flags) and
    ``reports/<out>.json``; ``measure.on_flag: fail`` makes a flag an error. None when up to
    date."""
    cfg, lcfg = project.config("measure"), project.config("landmarks")
    source, template_path, out = project.path(source), project.path(template), project.path(out)
    raw_out, csv = out.with_name(f"{out.stem}_raw.h5"), out.with_suffix(".csv")
    subject = subject or project.root.resolve().name
    text = project.config_text(cfg, lcfg) + f"# subject: {subject}\n"
    inputs = {"source": source, "template": template_path}
    project.require(inputs)
    key = project.start_stage("measure", text, inputs, [out, raw_out])
    if key is None:
        return None
    tmpl = read_template(template_path, dtype=torch.float64)
    art = read_artifact(source, ("animrecon.pose", "animrecon.fit"))
    if art.names("bone_names") != tmpl.bone_names:
        raise AnimreconError(f"{source}: bone_names differ from those of {template_path.name}")
    where = str(project.config_file)
    landmarks = landmarks_from(lcfg.vertices or builtin_landmarks(tmpl), tmpl.num_vertices, where)
    raw = cfg.specs or builtin_specs(tmpl)
    if not raw:
        raise AnimreconError(f"{where}: measure.specs is empty and the template has no built-in measurements; "
                             "declare them as {name, kind, points, parts, at}")
    specs = specs_from(raw, tmpl.bone_names, landmarks, tmpl.part_names, where)
    norm, raw = measure_frames(individual(tmpl, art), art, specs, landmarks, cfg.slab)
    names = np.array([s.name for s in specs], dtype=object)
    subjects = np.array([subject] if len(norm) == 1 else [f"{subject}/frame_{t:04d}" for t in range(len(norm))],
                        dtype=object)
    common = dict(units=tmpl.units, config=text, inputs=inputs, stage_key=key)
    write_artifact(out, "animrecon.measurements", {"values": norm, "names": names, "subjects": subjects}, **common)
    write_artifact(raw_out, "animrecon.measurements", {"values": raw, "names": names, "subjects": subjects}, **common)
    fit_flags, per = quality_flags(art, list(names), norm, raw, cfg, tmpl.units)
    flagged = [str(n) for n, f in zip(names, per) if f or fit_flags]
    if fit_flags or any(per):
        message = (f"{source.name}: the measurements may be wrong: "
                   + "; ".join(list(fit_flags.values()) + [f for p in per for f in p[:1]]))
        if cfg.on_flag == "fail":
            raise AnimreconError(message + " (measure.on_flag: fail)")
        warn(message)
    fit_kinds = "+".join(fit_flags)
    flag_text = lambda m: "+".join(([fit_kinds] if fit_kinds else []) + (["pose"] if per[m] else []))  # noqa: E731
    row_flags = "; ".join([f"all: {fit_kinds}"] * bool(fit_kinds) + [f"{n}: pose" for n, f in zip(names, per) if f])
    rows = [(subjects[t], kind, v) for t in range(len(norm)) for kind, v in (("normalised", norm[t]), ("raw", raw[t]))]
    write_measurements_csv(csv, [r[0] for r in rows], list(names), np.array([r[2] for r in rows]),
                           text={"pose": [r[1] for r in rows],
                                 "flags": [row_flags] * len(rows)})
    with atomic_path(project.path("reports") / f"{out.stem}.json") as tmp:
        tmp.write_text(json.dumps({"source": str(source), "units": tmpl.units, "fit_flags": list(fit_flags.values()),
                                   "measurement_flags": {str(n): f for n, f in zip(names, per)},
                                   "flagged": flagged, "quality": {k: art.attrs[k] for k in
                                   ("residual_median", "residual_p95", "body_size", "floor_gap") if k in art.attrs}},
                                  indent=2, default=float) + "\n")
    from rich.table import Table

    table = Table(title=f"{source.name}: measurements ({tmpl.units}), frame 0")
    for col in ("measurement", "normalised", "raw", "flags"):
        table.add_column(col, justify="right" if col in ("normalised", "raw") else "left")
    for i, n in enumerate(names):
        table.add_row(str(n), f"{norm[0, i]:.4g}", f"{raw[0, i]:.4g}", flag_text(i))
    stdout.print(table)
    wrote(f"{out}, {raw_out.name}, {csv.name}: {len(specs)} measurements x {len(norm)} frames")
    return out

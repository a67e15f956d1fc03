"""``animrecon measure``: body measurements of a posed template, pose-normalised and raw.

Reads a pose or fit artifact (every frame) and its template. Each frame's mesh is rebuilt
in the model frame (x tail to head, y across, z up; the global rotation and translation
dropped) twice: **normalised** (theta = 0, the individual's bone scales and global scale
kept: the standard pose measurements are defined in) and **raw** (its own joint angles, for
comparison). Measurements (:mod:`animrecon.core.measurements`) come from ``measure.specs`` in
the config, or the template's built-in set (the PIG's nine).

Writes ``measurements.h5`` (normalised; subjects ``frame_XXXX``), ``measurements_raw.h5`` and
``measurements.csv`` (both, one row per frame and kind).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from animrecon.console import note, out as stdout
from animrecon.core.measurements import MeasureSpec, measure_all
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact, write_artifact
from animrecon.io.template import read_template
from animrecon.models.template import PoseParams
from animrecon.project import Project

KINDS = ("length", "height", "depth", "width", "girth", "limb_girth")
SPEC_KEYS = {"name", "kind", "joints", "parts", "at"}


def resolve_specs(cfg, template, where: str) -> list[MeasureSpec]:
    """The configured measurements, checked against the template's bones and parts."""
    if not cfg.specs:
        from animrecon.io.pig import BONE_NAMES, pig_measurements

        if list(template.bone_names) == list(BONE_NAMES):
            return pig_measurements()
        raise AnimreconError(f"{where}: measure.specs is empty and the template has no built-in measurements; "
                             "declare them as {name, kind, joints, parts, at}")
    specs = []
    for i, s in enumerate(cfg.specs):
        at = f"{where}: measure.specs[{i}]"
        bad = set(s) - SPEC_KEYS
        if bad or "name" not in s or s.get("kind") not in KINDS:
            raise AnimreconError(f"{at}: expected {{name, kind ({', '.join(KINDS)}), joints, parts, at}}, got {s!r}")
        joints = tuple(str(j) for j in s.get("joints", []))
        need = 2 if s["kind"] in ("length", "limb_girth") else 1
        if len(joints) < need:
            raise AnimreconError(f"{at}: a {s['kind']} needs {need} joints")
        missing = [j for j in joints if j not in template.bone_names]
        if missing:
            raise AnimreconError(f"{at}: landmark joint '{missing[0]}' is not a bone of the template")
        parts = []
        for p in s.get("parts", []):
            if isinstance(p, str):
                if p not in template.part_names:
                    raise AnimreconError(f"{at}: part '{p}' is not a part of the template ({', '.join(template.part_names)})")
                p = template.part_names.index(p)
            parts.append(int(p))
        specs.append(MeasureSpec(str(s["name"]), s["kind"], joints, tuple(parts), float(s.get("at", 0.0))))
    return specs


def measure_frames(template, art, specs, slab: float) -> tuple[np.ndarray, np.ndarray]:
    """(normalised, raw) values (T, M)."""
    f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    theta = art["theta"]
    beta = f64(art["beta"]) if "beta" in art else None
    scale = f64(art["scale"]) if "scale" in art else None
    labels = template.part_labels.numpy()
    out = {"normalised": [], "raw": []}
    for t in range(len(theta)):
        for kind, th in (("normalised", np.zeros_like(theta[t])), ("raw", theta[t])):
            o = template(PoseParams(theta=f64(th), beta=beta, scale=scale))
            out[kind].append(measure_all(o.vertices.numpy(), labels, template.bone_names, o.joints.numpy(), specs,
                                         slab=slab))
    return np.array(out["normalised"]), np.array(out["raw"])


def run(project: Project, source: Path = Path("fit.h5"), template: Path = Path("template.h5"),
        out: Path = Path("measurements.h5")) -> Path | None:
    cfg = project.config("measure")
    source, template_path, out = project.path(source), project.path(template), project.path(out)
    raw_out, csv = out.with_name(f"{out.stem}_raw.h5"), out.with_suffix(".csv")
    text = project.config_text(cfg)
    inputs = {"source": source, "template": template_path}
    for p in inputs.values():
        if not p.exists():
            raise AnimreconError(f"{p}: file not found")
    key = project.start_stage("measure", text, inputs, [out, raw_out])
    if key is None:
        return None
    tmpl = read_template(template_path, dtype=torch.float64)
    art = read_artifact(source, ("animrecon.pose", "animrecon.fit"))
    if art.names("bone_names") != tmpl.bone_names:
        raise AnimreconError(f"{source}: bone_names differ from those of {template_path.name}")
    specs = resolve_specs(cfg, tmpl, str(project.config_file))
    norm, raw = measure_frames(tmpl, art, specs, cfg.slab)
    names = np.array([s.name for s in specs], dtype=object)
    subjects = np.array([f"frame_{t:04d}" for t in range(len(norm))], dtype=object)
    common = dict(units=tmpl.units, config=text, inputs=inputs, stage_key=key)
    write_artifact(out, "animrecon.measurements", {"values": norm, "names": names, "subjects": subjects}, **common)
    write_artifact(raw_out, "animrecon.measurements", {"values": raw, "names": names, "subjects": subjects}, **common)
    lines = ["subject,pose," + ",".join(names)]
    for t in range(len(norm)):
        for kind, v in (("normalised", norm[t]), ("raw", raw[t])):
            lines.append(f"{subjects[t]},{kind}," + ",".join("" if not np.isfinite(x) else f"{x:.6g}" for x in v))
    with atomic_path(csv) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    from rich.table import Table

    table = Table(title=f"{source.name}: measurements ({tmpl.units}), frame 0")
    for col in ("measurement", "normalised", "raw"):
        table.add_column(col, justify="left" if col == "measurement" else "right")
    for i, n in enumerate(names):
        table.add_row(str(n), f"{norm[0, i]:.4g}", f"{raw[0, i]:.4g}")
    stdout.print(table)
    note(f"[green]wrote[/] {out}, {raw_out.name}, {csv.name}: {len(specs)} measurements x {len(norm)} frames")
    return out

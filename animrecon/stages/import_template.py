"""``animrecon import-template``: a skinned model from a foreign format to template.h5/.ply."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from animrecon.console import wrote
from animrecon.io import gltf, pig  # noqa: F401  (register the gltf and pig-txt formats)
from animrecon.io.registry import TEMPLATE_FORMATS
from animrecon.io.template import write_template
from animrecon.project import Project, writes


@writes
def run(project: Project, source: Path, out: Path, fmt: str | None = None) -> Path | None:
    """Reads the model ``source`` (a folder or file in a known format; ``pig``: the shipped PIG);
    writes ``out`` (template.h5) and the PLY beside it. None when up to date."""
    cfg = project.config("import_template", format=fmt)
    source, out = Path(source), project.path(out)
    f = TEMPLATE_FORMATS.resolve(source, cfg.format)
    inputs = {"source": source}
    text = project.config_text(cfg)
    key = project.start_stage("import-template", text, inputs, [out, out.with_suffix(".ply")])
    if key is None:
        return None
    options = {k: v for k, v in asdict(cfg).items() if k != "format"}
    template = f.load(source, **options)
    write_template(out, template, config=text, inputs=inputs, stage_key=key)
    wrote(f"{out} and {out.with_suffix('.ply')}: {template.num_vertices} vertices, "
         f"{template.faces.shape[0]} faces, {template.num_bones} bones, "
         f"{len(template.keypoint_names)} keypoints ({f.name})")
    return out

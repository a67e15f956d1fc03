"""``animrecon import-correspondences``: dense pixel-to-vertex maps of one camera -> ``correspondences.h5``.

Reads vertex maps or CSE pixel embeddings (with the template's vertex embedding) as
:mod:`animrecon.io.correspondences` describes, for the camera (``--camera``, else the project's
only one) and the frames of ``masks.h5`` (the maps must have as many frames; only pixels on the
object's mask are kept), and keeps up to ``--max-points`` per frame. The monocular fit's L_pix
reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.cameras import one_camera
from animrecon.io.correspondences import read_correspondences
from animrecon.project import Project, writes


@writes
def run(project: Project, source: Path, out: Path = Path("correspondences.h5"), *, camera: str | None = None,
        vertex_embedding: Path | None = None, max_points: int = 2000, template: Path = Path("template.h5"),
        cameras: Path = Path("cameras.h5"), masks: Path = Path("masks.h5")) -> Path | None:
    """Reads the maps ``source`` (and ``vertex_embedding``), the ``template``'s vertex count,
    the camera's image size (``cameras``, else ``masks``) and the object's ``masks``; writes
    ``out`` (``animrecon.correspondences``). None when up to date."""
    source, out, template, masks = project.path(source), project.path(out), project.path(template), project.path(masks)
    paths = {"correspondences": source, "template": template, "masks": masks}
    if vertex_embedding is not None:
        paths["vertex_embedding"] = project.path(vertex_embedding)
    project.require(paths, {"template": "make it with `animrecon import-template` or `build-template`",
                            "masks": "the object's masks: `animrecon segment-import`"})
    name, image_size, used = one_camera(camera, project.path(cameras), masks, "the maps were made in")
    inputs = paths | used
    if max_points < 1:
        raise AnimreconError(f"--max-points {max_points}: expected at least 1")
    text = f"# import-correspondences\ncamera: {name}\nmax_points: {max_points}\n"
    key = project.start_stage("import-correspondences", text, inputs, [out])
    if key is None:
        return None
    m = read_artifact(masks, "animrecon.masks")
    cams = m.names("camera_names")
    if name not in cams:
        raise AnimreconError(f"{masks}: no masks of camera {name} ({', '.join(cams)})")
    n_vertices = len(read_artifact(template, "animrecon.template")["vertices"])
    c = read_correspondences(source, image_size, n_vertices, masks=m["masks"][cams.index(name)],
                             vertex_embedding=paths.get("vertex_embedding"), max_points=max_points,
                             seed=project.config("project").seed)
    write_artifact(out, "animrecon.correspondences", {
        "pixels": c.xy, "vertex": c.vertex, "confidence": c.confidence, "frames": np.asarray(m["frames"], np.int64),
        "camera_names": np.array([name], dtype=object)}, units="px", config=text, inputs=inputs, stage_key=key,
        compress=True)
    kept = c.vertex >= 0
    wrote(f"{out}: {kept.sum(1).mean():.0f} correspondences per frame over {kept.shape[0]} frames of {name}, "
          f"{100 * (c.confidence[kept] > 0.5).mean() if kept.any() else 0:.0f}% above confidence 0.5")
    return out

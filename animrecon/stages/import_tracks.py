"""``animrecon import-tracks``: a point tracker's output for one camera -> ``tracks.h5``.

Reads CoTracker or TAPIR / BootsTAP tracks (NPZ or HDF5; see :mod:`animrecon.io.tracks`) and
places them in the project: the camera (``--camera``, else the project's only one), its image
size (``cameras.h5``, else ``masks.h5``), and frame numbers (those of ``masks.h5`` when present,
which must have as many frames; else 0 .. T-1). The monocular fit's L_time reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.console import wrote
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.cameras import one_camera
from animrecon.io.tracks import read_tracks
from animrecon.project import Project, writes


@writes
def run(project: Project, source: Path, out: Path = Path("tracks.h5"), *, camera: str | None = None,
        layout: str = "auto", coords: str = "px", size: tuple[int, int] | None = None,
        cameras: Path = Path("cameras.h5"), masks: Path = Path("masks.h5")) -> Path | None:
    """Reads the tracker's file ``source``, the camera's image size from ``cameras`` (or
    ``masks``) and the frame numbers from ``masks`` when present; writes ``out``
    (``animrecon.tracks``). None when up to date."""
    source, out = project.path(source), project.path(out)
    project.require({"tracks": source})
    cameras, masks = project.path(cameras), project.path(masks)
    name, image_size, inputs = one_camera(camera, cameras, masks, "the tracks were made in")
    if masks.exists():
        inputs["masks"] = masks
    inputs["tracks"] = source
    text = f"# import-tracks\ncamera: {name}\nlayout: {layout}\ncoords: {coords}\nsize: {list(size) if size else None}\n"
    key = project.start_stage("import-tracks", text, inputs, [out])
    if key is None:
        return None
    numbers = read_artifact(masks, "animrecon.masks")["frames"] if masks.exists() else None
    tr = read_tracks(source, image_size, frames=None if numbers is None else len(numbers), layout=layout,
                     coords=coords, size=size)
    T = tr.xy.shape[1]
    if numbers is not None and len(numbers) != T:
        raise AnimreconError(f"{source}: tracks over {T} frames, but {masks.name} has {len(numbers)} frames "
                             f"({numbers[0]}..{numbers[-1]}): track the same frames the masks are of")
    frames = np.asarray(numbers, dtype=np.int64) if numbers is not None else np.arange(T)
    write_artifact(out, "animrecon.tracks", {"tracks": tr.xy, "visible": tr.visible, "frames": frames,
                                             "camera_names": np.array([name], dtype=object)},
                   units="px", config=text, inputs=inputs, stage_key=key, compress=True)
    wrote(f"{out}: {tr.xy.shape[0]} points over {T} frames of {name} ({image_size[0]}x{image_size[1]}), "
          f"{100 * tr.visible.mean():.0f}% visible")
    return out

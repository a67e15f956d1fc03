"""Views of an MJCF model at known joint angles: its visible geoms rendered by the hard
ray-cast renderer (:class:`animrecon.synth.render.RayRenderer`, an independent reference for
the splat tracker) into a ring of cameras; what the MJCF arm test and bench_track_gs track."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def mjcf_views(root: Path, model: Path, q: np.ndarray, cameras: int = 4, size: tuple[int, int] = (160, 120),
               distance: float = 2.0, seed: int = 0) -> None:
    """Writes ``cameras.h5`` (metres, no distortion), ``masks.h5`` and ``frames.h5`` in ``root``:
    the MJCF ``model`` at the coordinates ``q`` (T, D) (radians for hinges) seen by ``cameras``
    cameras of ``size`` (W, H) ringed ``distance`` from its first frame's centre."""
    import torch

    from animrecon.io.artifact import write_artifact
    from animrecon.io.mjcf import load_mjcf
    from animrecon.models.rig import MJCFRig
    from animrecon.synth.render import RayRenderer
    from animrecon.synth.rig import ring_rig

    rig = MJCFRig(load_mjcf(model))
    V0, F, bone, colors = rig.surface(torch.as_tensor(q[0]))
    cams = ring_rig(cameras, size, np.random.default_rng(seed), distance=distance, mm_per_px_full=0.0012,
                    target=V0.mean(0))
    cams["dist"][:] = 0
    renderer = RayRenderer(cams, F, colors, bone + 1)
    rgb, masks = [], []
    for t in range(len(q)):
        v = renderer.render(rig.surface(torch.as_tensor(q[t]))[0])
        rgb.append(v.rgb)
        masks.append(v.mask)
    names = np.array(cams["names"], dtype=object)
    T = np.arange(len(q))
    write_artifact(root / "cameras.h5", "animrecon.cameras", {**cams, "names": names}, units="m")
    write_artifact(root / "masks.h5", "animrecon.masks", {"masks": np.stack(masks, 1).astype(np.uint8),
                   "camera_names": names, "frames": T}, units="px")
    write_artifact(root / "frames.h5", "animrecon.frames", {"frames": np.stack(rgb, 1), "camera_names": names,
                   "frame_index": T}, units="px")

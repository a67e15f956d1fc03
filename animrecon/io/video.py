"""Video files: an H.264 MP4 written through imageio-ffmpeg (its own ffmpeg binary: no system
ffmpeg, and a codec that browsers, QuickTime and every player decode; OpenCV's wheels write
only MPEG-4 part 2), and the frames of ``frames.h5`` read one image at a time."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, open_h5


@contextmanager
def mp4_writer(path: Path, size: tuple[int, int], fps: float) -> Iterator[Callable[[np.ndarray], None]]:
    """A function taking RGB frames (H, W, 3) uint8 of ``size`` (W, H, both even), writing
    ``path`` atomically (nothing there until every frame is in)."""
    import imageio_ffmpeg

    W, H = size
    if W % 2 or H % 2:
        raise ValueError(f"H.264 needs an even frame size, got {W}x{H}")
    with atomic_path(Path(path)) as tmp:
        gen = imageio_ffmpeg.write_frames(str(tmp), (W, H), fps=float(fps), codec="libx264", pix_fmt_out="yuv420p",
                                          macro_block_size=2, quality=7, output_params=["-f", "mp4"])
        gen.send(None)
        try:
            yield lambda frame: gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
        finally:
            gen.close()


def footage(path: Path, cameras: list[str]) -> tuple[Callable[[int, int], np.ndarray | None], tuple[int, int]]:
    """(image(c, frame number) -> RGB (H, W, 3) uint8 or None when that frame was not imported,
    (W, H)) of the cameras ``cameras`` in ``frames.h5``; images are read as they are asked for."""
    f = open_h5(path)
    if f.attrs.get("schema") not in ("animrecon.frames", b"animrecon.frames"):
        f.close()
        raise AnimreconError(f"{path}: not a frames artifact (animrecon segment-import --frames)")
    names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["camera_names"][()]]
    missing = [c for c in cameras if c not in names]
    if missing:
        f.close()
        raise AnimreconError(f"{path}: camera_names has no {', '.join(missing)}")
    column = {int(n): i for i, n in enumerate(f["frame_index"][()])}
    data = f["frames"]
    index = [names.index(c) for c in cameras]

    def image(c: int, frame: int) -> np.ndarray | None:
        i = column.get(int(frame))
        return None if i is None else np.asarray(data[index[c], i])

    return image, (int(data.shape[3]), int(data.shape[2]))

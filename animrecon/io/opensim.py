"""OpenSim text formats: marker trajectories (``.trc``) and joint coordinates (``.mot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.io.artifact import atomic_path


def write_trc(path: Path, points: np.ndarray, names: list[str], fps: float, units: str) -> None:
    """OpenSim TRC (tab separated, frames from 1)."""
    T, K, _ = points.shape
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{fps:g}\t{fps:g}\t{T}\t{K}\t{units}\t{fps:g}\t1\t{T}",
             "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
             "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(K)), ""]
    for t in range(T):
        vals = "\t".join("" if not np.isfinite(v) else f"{v:.6f}" for v in points[t].ravel())
        lines.append(f"{t + 1}\t{t / fps:.6f}\t{vals}")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def write_mot(path: Path, values: np.ndarray, names: list[str], fps: float, in_degrees: bool = True) -> None:
    """OpenSim motion file: a header, then ``time`` and one column per coordinate (T, D)
    (angles in degrees when ``in_degrees``, translations in the model's units)."""
    T, D = values.shape
    lines = [Path(path).name, "version=1", f"nRows={T}", f"nColumns={D + 1}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "time\t" + "\t".join(names)]
    for t in range(T):
        lines.append(f"{t / fps:.6f}\t" + "\t".join("nan" if not np.isfinite(v) else f"{v:.6f}" for v in values[t]))
    with atomic_path(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")

"""OpenSim text formats: marker trajectories (``.trc``) and joint coordinates (``.mot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from animrecon.io.artifact import atomic_path


def write_trc(path: Path, points: np.ndarray, names: list[str], fps: float, units: str,
              frames: np.ndarray | None = None) -> None:
    """OpenSim TRC (tab separated): Frame# is the recorded frame number + 1 (default rows
    0 .. T-1), Time that frame number over ``fps``."""
    T, K, _ = points.shape
    frames = np.arange(T) if frames is None else np.asarray(frames)
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{fps:g}\t{fps:g}\t{T}\t{K}\t{units}\t{fps:g}\t1\t{T}",
             "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
             "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(K)), ""]
    for t in range(T):
        vals = "\t".join("" if not np.isfinite(v) else f"{v:.6f}" for v in points[t].ravel())
        lines.append(f"{frames[t] + 1}\t{frames[t] / fps:.6f}\t{vals}")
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


def read_mot(path: Path) -> tuple[list[str], np.ndarray, bool]:
    """An OpenSim motion (or storage) file: coordinate names (the columns after ``time``),
    values (T, D) and whether angles are in degrees (the header's ``inDegrees``; yes when
    absent, OpenSim's default for IK output). Raises on a file that is not one."""
    from animrecon.errors import AnimreconError

    path = Path(path)
    if not path.exists():
        raise AnimreconError(f"{path}: file not found (an OpenSim .mot motion)")
    lines = path.read_text(errors="replace").splitlines()
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise AnimreconError(f"{path}: no 'endheader' line: not an OpenSim motion file") from None
    header = {k.strip().lower(): v.strip().lower() for k, _, v in (line.partition("=") for line in lines[:end])}
    columns = lines[end + 1].split("\t") if end + 1 < len(lines) else []
    columns = [c.strip() for c in columns] if len(columns) > 1 else lines[end + 1].split()
    if not columns or columns[0].lower() != "time":
        raise AnimreconError(f"{path}: the line after 'endheader' should name the columns, 'time' first")
    rows = []
    for i, line in enumerate(lines[end + 2:], start=end + 3):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise AnimreconError(f"{path}: line {i}: not numbers") from None
        if len(values) != len(columns):
            raise AnimreconError(f"{path}: line {i}: {len(values)} values for {len(columns)} columns")
        rows.append(values)
    if not rows:
        raise AnimreconError(f"{path}: no rows of values")
    return columns[1:], np.array(rows)[:, 1:], header.get("indegrees", "yes") != "no"

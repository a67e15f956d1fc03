"""Body measurements read off a mesh in its standard (neutral) pose.

The model frame: x runs tail to head, y across, z up, and the floor is ``z = floor``. A
measurement is defined by a :class:`MeasureSpec`: its kind, the joints it refers to and the
part labels of the cross-sections it uses. Kinds:

- ``length``: distance along x between two joints;
- ``height``: highest point of the allowed parts within ``slab`` of a joint's x, above the floor;
- ``depth`` / ``width``: z / y extent of the cross-section (allowed parts) at a joint's x;
- ``girth``: perimeter of the convex hull of that cross-section (a tape around the body);
- ``limb_girth``: girth of a limb section halfway between two joints, across the limb axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull


@dataclass(frozen=True)
class MeasureSpec:
    name: str
    kind: str
    joints: tuple[str, ...]
    parts: tuple[int, ...] = ()
    at: float = 0.0  # for sections between two joints: the fraction from the first


def _section(vertices, labels, parts, x0, slab):
    keep = np.abs(vertices[:, 0] - x0) < slab
    if parts:
        keep &= np.isin(labels, parts)
    return vertices[keep]


def _perimeter(points2d: np.ndarray) -> float:
    if len(points2d) < 3:
        return float("nan")
    hull = ConvexHull(points2d)
    ring = points2d[hull.vertices]
    return float(np.linalg.norm(np.diff(np.vstack([ring, ring[:1]]), axis=0), axis=1).sum())


def measure(vertices: np.ndarray, labels: np.ndarray, joints: dict[str, np.ndarray], spec: MeasureSpec,
            floor: float, slab: float) -> float:
    """One measurement (see the module doc); NaN when its section is empty."""
    j = [np.asarray(joints[n]) for n in spec.joints]
    if spec.kind == "length":
        return float(abs(j[0][0] - j[1][0]))
    if spec.kind == "limb_girth":
        a, b = j
        axis = (b - a) / np.linalg.norm(b - a)
        centre = a + spec.at * (b - a)
        rel = vertices - centre
        keep = (np.abs(rel @ axis) < slab / 2) & np.isin(labels, spec.parts) & (np.linalg.norm(rel, axis=1) < 0.2)
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(axis, u)
        return _perimeter(np.stack([rel[keep] @ u, rel[keep] @ w], 1))
    x0 = j[0][0] if len(j) == 1 else j[0][0] + spec.at * (j[1][0] - j[0][0])
    sec = _section(vertices, labels, spec.parts, x0, slab)
    if not len(sec):
        return float("nan")
    if spec.kind == "height":
        return float(sec[:, 2].max() - floor)
    if spec.kind == "depth":
        return float(np.ptp(sec[:, 2]))
    if spec.kind == "width":
        return float(np.ptp(sec[:, 1]))
    if spec.kind == "girth":
        return _perimeter(sec[:, 1:])
    raise ValueError(f"unknown measurement kind {spec.kind!r}")


def measure_all(vertices: np.ndarray, labels: np.ndarray, joint_names: list[str], joint_positions: np.ndarray,
                specs: list[MeasureSpec], floor: float | None = None, slab: float = 0.01) -> np.ndarray:
    """Every measurement of ``specs`` (M,) for one neutral-pose mesh (N, 3) with joints (B, 3)."""
    joints = dict(zip(joint_names, joint_positions))
    floor = float(vertices[:, 2].min()) if floor is None else floor
    return np.array([measure(vertices, labels, joints, s, floor, slab) for s in specs])

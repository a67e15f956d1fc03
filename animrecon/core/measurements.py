"""Body measurements read off a mesh in its standard (neutral) pose.

The model frame: x runs tail to head, y across, z up, and the floor is ``z = floor`` (the
lowest vertex unless given). A measurement is a :class:`MeasureSpec`: its kind, the named
points it refers to (joints or landmarks: each resolves to a 3D position) and the part labels
of the cross-sections it uses. Kinds, as in the cattle measurement standard:

- ``length``: distance along the body axis (x) between two points (hip length: hook to pin);
- ``breadth``: distance across the body (y) between two points (ilium width: hook to hook);
- ``distance``: straight-line distance between two points (oblique length: shoulder to pin);
- ``height``: highest point of the cross-section (allowed parts) at a point's x, above the floor;
- ``depth`` / ``width``: z / y extent of the cross-section (allowed parts) at a point's x, or
  at the fraction ``at`` of the way between two points;

A cross-section is the exact cut of the surface by the plane x = x0 when the faces are given
(the same on a coarse mesh and a fine one, a pig and a cow 2.6 times its size), else the
vertices within ``slab`` of it.
- ``girth``: perimeter of the convex hull of that cross-section (a tape around the body);
- ``limb_girth``: girth of a limb section at ``at`` between two points, across the limb axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from animrecon.errors import AnimreconError

KINDS = ("length", "breadth", "distance", "height", "depth", "width", "girth", "limb_girth")
TWO_POINTS = ("length", "breadth", "distance", "limb_girth")
SPEC_KEYS = {"name", "kind", "points", "parts", "at"}


@dataclass(frozen=True)
class MeasureSpec:
    name: str
    kind: str
    points: tuple[str, ...]
    parts: tuple[int, ...] = ()
    at: float = 0.0  # for sections between two points: the fraction from the first


def _section(vertices, labels, parts, x0, slab, faces=None):
    """The cross-section at x = x0 of the allowed parts: with ``faces``, the exact cut of the
    surface by that plane (the points where its edges cross it, of faces whose vertices are
    all allowed), independent of how dense the mesh is; without, the vertices within ``slab``
    of it."""
    allowed = np.isin(labels, parts) if parts else np.ones(len(vertices), dtype=bool)
    if faces is None:
        return vertices[(np.abs(vertices[:, 0] - x0) < slab) & allowed]
    F = faces[allowed[faces].all(1)]
    d = vertices[:, 0] - x0
    out = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = F[:, i], F[:, j]
        cross = (d[a] < 0) != (d[b] < 0)
        a, b = a[cross], b[cross]
        w = (d[a] / (d[a] - d[b]))[:, None]
        out.append(vertices[a] + w * (vertices[b] - vertices[a]))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _perimeter(points2d: np.ndarray) -> float:
    if len(points2d) < 3:
        return float("nan")
    hull = ConvexHull(points2d)
    ring = points2d[hull.vertices]
    return float(np.linalg.norm(np.diff(np.vstack([ring, ring[:1]]), axis=0), axis=1).sum())


def measure(vertices: np.ndarray, labels: np.ndarray, points: dict[str, np.ndarray], spec: MeasureSpec,
            floor: float, slab: float, faces: np.ndarray | None = None) -> float:
    """One measurement (see the module doc); NaN when its section is empty."""
    p = [np.asarray(points[n], float) for n in spec.points]
    if spec.kind == "length":
        return float(abs(p[0][0] - p[1][0]))
    if spec.kind == "breadth":
        return float(abs(p[0][1] - p[1][1]))
    if spec.kind == "distance":
        return float(np.linalg.norm(p[0] - p[1]))
    if spec.kind == "limb_girth":
        a, b = p
        axis = (b - a) / np.linalg.norm(b - a)
        centre = a + spec.at * (b - a)
        rel = vertices - centre
        keep = (np.abs(rel @ axis) < slab / 2) & np.isin(labels, spec.parts) & (np.linalg.norm(rel, axis=1) < 0.2)
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(axis, u)
        return _perimeter(np.stack([rel[keep] @ u, rel[keep] @ w], 1))
    x0 = p[0][0] if len(p) == 1 else p[0][0] + spec.at * (p[1][0] - p[0][0])
    sec = _section(vertices, labels, spec.parts, x0, slab, faces)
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


def named_points(joint_names: list[str], joints: np.ndarray, landmarks: dict[str, list[int]],
                 vertices: np.ndarray) -> dict[str, np.ndarray]:
    """Name -> position (3,): each joint (B, 3), and each landmark as the mean of its vertices."""
    out = dict(zip(joint_names, np.asarray(joints)))
    out.update({k: np.asarray(vertices)[list(v)].mean(0) for k, v in landmarks.items()})
    return out


def measure_all(vertices: np.ndarray, labels: np.ndarray, points: dict[str, np.ndarray],
                specs: list[MeasureSpec], floor: float | None = None, slab: float = 0.01,
                faces: np.ndarray | None = None) -> np.ndarray:
    """Every measurement of ``specs`` (M,) for one neutral-pose mesh (N, 3); ``points`` from
    :func:`named_points`; with the mesh's ``faces`` (F, 3), sections are exact plane cuts."""
    floor = float(vertices[:, 2].min()) if floor is None else floor
    return np.array([measure(vertices, labels, points, s, floor, slab, faces) for s in specs])


def landmarks_from(vertices: dict, num_vertices: int, where: str) -> dict[str, list[int]]:
    """Landmark name -> vertex indices (``landmarks.vertices``), checked against a mesh of
    ``num_vertices``; ``where`` names the config in errors."""
    out = {}
    for name, idx in vertices.items():
        idx = [idx] if isinstance(idx, int) else idx
        if not isinstance(idx, list) or not idx or not all(isinstance(i, int) and not isinstance(i, bool) for i in idx):
            raise AnimreconError(f"{where}: landmarks.vertices.{name}: expected a list of vertex indices, got {idx!r}")
        bad = [i for i in idx if not 0 <= i < num_vertices]
        if bad:
            raise AnimreconError(f"{where}: landmarks.vertices.{name}: vertex {bad[0]} is not on the template mesh "
                                 f"({num_vertices} vertices); declare this template's own landmarks")
        out[str(name)] = idx
    return out


def specs_from(raw: list[dict], bones: list[str], landmarks: dict, part_names: list[str],
               where: str) -> list[MeasureSpec]:
    """Measurements as the config writes them (``{name, kind, points, parts, at}``), checked
    against the template's bones, landmarks and part names."""
    known = set(bones) | set(landmarks)
    specs = []
    for i, s in enumerate(raw):
        at = f"{where}: measure.specs[{i}]"
        bad = set(s) - SPEC_KEYS
        if bad or "name" not in s or s.get("kind") not in KINDS:
            raise AnimreconError(f"{at}: expected {{name, kind ({', '.join(KINDS)}), points, parts, at}}, got {s!r}")
        points = tuple(str(j) for j in s.get("points", []))
        need = 2 if s["kind"] in TWO_POINTS else 1
        if len(points) < need:
            raise AnimreconError(f"{at}: a {s['kind']} needs {need} points")
        missing = [j for j in points if j not in known]
        if missing:
            raise AnimreconError(f"{at}: point '{missing[0]}' is neither a bone of the template nor a declared "
                                 "landmark (landmarks.vertices)")
        parts = []
        for p in s.get("parts", []):
            if isinstance(p, str):
                if p not in part_names:
                    raise AnimreconError(f"{at}: part '{p}' is not a part of the template ({', '.join(part_names)})")
                p = part_names.index(p)
            parts.append(int(p))
        specs.append(MeasureSpec(str(s["name"]), s["kind"], points, tuple(parts), float(s.get("at", 0.0))))
    return specs

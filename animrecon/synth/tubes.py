"""Closed tubes around a centreline: the building block of procedural creatures.

A tube is a sequence of stations (centre, frame, elliptical radii), each meshed as a ring of
``n_around`` vertices, closed at both ends by an apex vertex. Meshes are outward-oriented and
watertight. Each station also carries a skinning-weight row, so weights blend smoothly along
the tube.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Tube:
    vertices: np.ndarray   # (V, 3)
    faces: np.ndarray      # (F, 3)
    weights: np.ndarray    # (V, B) dense rows summing to 1
    station: np.ndarray    # (V,) station index of each vertex (apexes: first/last station)
    rings: list[np.ndarray]  # vertex indices of each station's ring


def parallel_frames(centres: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-minimising normals (S, 3) and binormals (S, 3) along a polyline, starting from
    the component of ``up`` orthogonal to the first tangent."""
    tang = np.gradient(centres, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    n = up - (up @ tang[0]) * tang[0]
    if np.linalg.norm(n) < 1e-8:
        n = np.cross(tang[0], [1.0, 0, 0]) if abs(tang[0][0]) < 0.9 else np.cross(tang[0], [0, 1.0, 0])
    n /= np.linalg.norm(n)
    normals = [n]
    for i in range(1, len(centres)):
        n = normals[-1] - (normals[-1] @ tang[i]) * tang[i]
        n /= np.linalg.norm(n)
        normals.append(n)
    normals = np.array(normals)
    return normals, np.cross(tang, normals)


def make_tube(centres: np.ndarray, radii: np.ndarray, station_weights: np.ndarray, n_around: int,
              up: np.ndarray, cap: float = 0.6) -> Tube:
    """A closed tube.

    centres (S, 3); radii (S, 2) along (normal, binormal); station_weights (S, B); ``up``
    orients the first ring; ``cap`` is how far each apex sticks out, in end radii.
    Ring vertex k of station s sits at angle 2 pi k / n_around from the normal towards the
    binormal.
    """
    S = len(centres)
    normals, binormals = parallel_frames(centres, np.asarray(up, dtype=float))
    ang = 2 * np.pi * np.arange(n_around) / n_around
    ring = (np.cos(ang)[None, :, None] * radii[:, None, :1] * normals[:, None, :]
            + np.sin(ang)[None, :, None] * radii[:, None, 1:] * binormals[:, None, :])
    verts = (centres[:, None, :] + ring).reshape(-1, 3)
    tang0 = centres[1] - centres[0]
    tang1 = centres[-1] - centres[-2]
    apex0 = centres[0] - cap * radii[0].mean() * tang0 / np.linalg.norm(tang0)
    apex1 = centres[-1] + cap * radii[-1].mean() * tang1 / np.linalg.norm(tang1)
    verts = np.vstack([verts, apex0, apex1])
    a0, a1 = S * n_around, S * n_around + 1
    faces = []
    k = np.arange(n_around)
    k1 = (k + 1) % n_around
    for s in range(S - 1):
        i0, i1 = s * n_around + k, (s + 1) * n_around + k
        j0, j1 = s * n_around + k1, (s + 1) * n_around + k1
        faces += [np.stack([i0, j0, i1], 1), np.stack([j0, j1, i1], 1)]
    faces += [np.stack([np.full(n_around, a0), k1, k], 1),
              np.stack([np.full(n_around, a1), (S - 1) * n_around + k, (S - 1) * n_around + k1], 1)]
    faces = np.vstack(faces)
    # orient outwards: the ring runs normal -> binormal, so winding follows the tangent sign
    tri = verts[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre_of = np.repeat(np.arange(S - 1), 2 * n_around)
    outward = tri[: len(centre_of)].mean(1) - centres[centre_of]
    if (np.einsum("ij,ij->i", nrm[: len(centre_of)], outward) < 0).mean() > 0.5:
        faces = faces[:, [0, 2, 1]]
    weights = np.vstack([np.repeat(station_weights, n_around, axis=0), station_weights[:1], station_weights[-1:]])
    station = np.concatenate([np.repeat(np.arange(S), n_around), [0, S - 1]])
    rings = [s * n_around + k for s in range(S)]
    return Tube(verts, faces, weights, station, rings)


def smooth_partition(s: np.ndarray, joints: np.ndarray, width: float) -> np.ndarray:
    """Weights (S, J) of J consecutive segments along a parameter ``s`` (S,): segment j spans
    [joints[j], joints[j+1]) (the last is open-ended); neighbours blend with a smoothstep of
    half-width ``width`` around each inner joint."""
    J = len(joints)
    w = np.zeros((len(s), J))
    # cumulative "past joint j" indicators, smoothed
    past = [np.ones_like(s)]
    for j in range(1, J):
        x = np.clip((s - joints[j] + width) / (2 * width), 0, 1)
        past.append(x * x * (3 - 2 * x))
    past.append(np.zeros_like(s))
    for j in range(J):
        w[:, j] = past[j] - past[j + 1]
    return np.clip(w, 0, None) / np.clip(w, 0, None).sum(1, keepdims=True)

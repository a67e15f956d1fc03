"""Skinning weights and the keypoint mapping matrix of a built template.

Weights follow Baran & Popovic's heat diffusion ("automatic weights", as Blender computes
them): for each bone j, solve ``(L + M H) w_j = M H p_j`` over the surface, with ``L`` the
cotangent Laplacian and ``M`` the lumped mass matrix (robust-laplacian, which stays sound on
poor triangles), ``H`` a diagonal of ``c / d_v^2`` (``d_v`` the distance of vertex v to its
nearest bone segment that it can see from inside the mesh) and ``p_j`` 1 where bone j is
that nearest bone. One factorisation
serves every bone. Weights are clipped to [0, 1], at most ``k`` kept per vertex, renormalised.
"""

from __future__ import annotations

import numpy as np


def segment_distances(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """Distance (N, B) of each point (N, 3) to each bone segment head -> tail (B, 3)."""
    e = tails - heads  # (B, 3)
    rel = points[:, None] - heads[None]  # (N, B, 3)
    s = np.clip((rel * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-18), 0, 1)
    return np.linalg.norm(rel - s[..., None] * e, axis=-1)


def visible(vertices: np.ndarray, faces: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """(N, B) bool: the straight line from each vertex (nudged inward) to the nearest point of
    each bone segment stays inside the mesh (Baran & Popovic's visibility test; open3d rays)."""
    import open3d as o3d
    import trimesh

    V = np.asarray(vertices, np.float64)
    normals = trimesh.Trimesh(V, faces, process=False).vertex_normals
    e = tails - heads
    rel = V[:, None] - heads[None]
    s = np.clip((rel * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-18), 0, 1)
    q = heads[None] + s[..., None] * e[None]  # (N, B, 3) nearest segment points
    span = float(np.linalg.norm(V.max(0) - V.min(0)))
    origin = V - 1e-4 * span * normals
    d = q - origin[:, None]
    dist = np.linalg.norm(d, axis=-1)
    rays = np.concatenate([np.broadcast_to(origin[:, None], d.shape), d / np.maximum(dist[..., None], 1e-18)], -1)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32)))
    hit = scene.cast_rays(o3d.core.Tensor(rays.reshape(-1, 6).astype(np.float32)))["t_hit"].numpy().reshape(dist.shape)
    return hit >= dist * (1 - 1e-3)


def heat_weights(vertices: np.ndarray, faces: np.ndarray, heads: np.ndarray, tails: np.ndarray,
                 max_influences: int = 4, c: float = 1.0, min_weight: float = 1e-3,
                 visibility: bool = True, deform: np.ndarray | None = None) -> np.ndarray:
    """Dense weights (N, B), rows summing to 1 (see the module doc). With ``visibility``, a
    vertex is heated only by the nearest bone it can see from inside the mesh (any bone where
    it sees none). Bones with ``deform`` (B,) false get no weight."""
    import robust_laplacian
    import scipy.sparse as sp
    from scipy.sparse.linalg import factorized

    L, M = robust_laplacian.mesh_laplacian(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    d = segment_distances(vertices, heads, tails)
    if deform is not None:
        d[:, ~np.asarray(deform, bool)] = np.inf
    if visibility:
        seen = visible(vertices, faces, heads, tails) & np.isfinite(d)
        d = np.where(seen | ~seen.any(1, keepdims=True), d, np.inf)  # no deforming bone in sight: all count
    dmin = d.min(1)
    scale = np.median(dmin[dmin > 0]) if (dmin > 0).any() else 1.0
    H = c / np.maximum(dmin, 1e-3 * scale) ** 2
    nearest = d <= dmin[:, None] * (1 + 1e-6)  # ties share
    P = nearest / nearest.sum(1, keepdims=True)
    MH = sp.diags(M.diagonal() * H)
    solve = factorized((L + MH).tocsc())
    W = np.stack([solve(MH @ P[:, j]) if P[:, j].any() else np.zeros(len(P)) for j in range(len(heads))], 1)
    W = np.clip(W, 0, 1)
    if max_influences and max_influences < W.shape[1]:
        cut = np.sort(W, 1)[:, -max_influences][:, None]
        W = np.where(W >= cut, W, 0)
    W[W < min_weight] = 0
    empty = W.sum(1) == 0
    W[empty] = P[empty]
    return W / W.sum(1, keepdims=True)


def keypoint_map(vertices: np.ndarray, faces: np.ndarray, landmarks: np.ndarray, inside: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sparse M (K, N) binding each landmark (K, 3) to the surface: (rows, cols, values) and
    each landmark's distance to the surface (K,). A landmark on or outside the surface is its
    nearest surface point (its triangle's barycentric weights); one ``inside`` (K,) bool, such
    as a joint centre, lies on the segment from its nearest surface point a to the surface
    point b the ray from a through it meets on the far side: (1 - s) a + s b, which is the
    landmark itself in the rest pose and moves with both sides of the body."""
    from animrecon.models.surface import closest_points

    near, dist, tri, bary = closest_points(vertices, faces, landmarks)
    F = np.asarray(faces)
    near_w = np.array(bary, float)  # (K, 3) weights of each landmark's nearest triangle
    rows, cols, vals = [np.repeat(np.arange(len(landmarks)), 3)], [F[tri].reshape(-1)], []
    deep = np.flatnonzero(np.asarray(inside, bool) & (dist > 1e-9)) if inside is not None else np.zeros(0, int)
    if len(deep):
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)), o3d.core.Tensor(F.astype(np.uint32)))
        p = np.asarray(landmarks, float)[deep]
        direction = (p - near[deep]) / dist[deep, None]
        hit = scene.cast_rays(o3d.core.Tensor(np.hstack([p, direction]).astype(np.float32)))
        t_hit, prim = hit["t_hit"].numpy().astype(float), hit["primitive_ids"].numpy()
        uv = hit["primitive_uvs"].numpy().astype(float)
        ok = np.isfinite(t_hit)
        s = np.where(ok, dist[deep] / (dist[deep] + np.where(ok, t_hit, 1.0)), 0.0)  # |p - a| / |b - a|
        far_bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], 1)
        near_w[deep] *= (1 - s)[:, None]
        rows.append(np.repeat(deep[ok], 3))
        cols.append(F[prim[ok].astype(np.int64)].reshape(-1))
        vals.append((s[ok, None] * far_bary[ok]).reshape(-1))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate([near_w.reshape(-1)] + vals), dist

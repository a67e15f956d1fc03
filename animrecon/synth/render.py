"""Hard rendering by ray casting (open3d's RaycastingScene, Embree): exact first hits per pixel.

Each pixel's ray goes through its centre, undistorted with the camera's lens model, so the
renders agree with :func:`animrecon.core.cameras.project`. Outputs per camera: RGB (vertex
colours, Lambert shading on a background), silhouette, part labels, depth (z in the camera
frame, NaN where nothing is hit) and the vertex each pixel shows (a CSE map's truth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.cameras import project, undistort_points


@dataclass
class Views:
    rgb: np.ndarray    # (C, H, W, 3) uint8
    mask: np.ndarray   # (C, H, W) bool
    parts: np.ndarray  # (C, H, W) uint8, 0 = background
    depth: np.ndarray  # (C, H, W) float32, NaN = background
    vertex: np.ndarray  # (C, H, W) int32, the hit face's vertex nearest the hit (-1 = background)


def ray_array(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """open3d's ray layout (..., 6) float32: origin then direction, for directions (..., 3)."""
    return np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], -1).astype(np.float32)


def camera_rays(cams: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per camera (origin (3,), unit directions (H, W, 3)) in world coordinates."""
    out = []
    for K, dist, R, t, (W, H) in zip(cams["K"], cams["dist"], cams["R"], cams["t"], cams["image_size"]):
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        uv = torch.as_tensor(np.stack([u, v], -1).reshape(-1, 2))
        xy = undistort_points(uv, torch.as_tensor(K), torch.as_tensor(dist), iterations=30).numpy()
        d_cam = np.concatenate([xy, np.ones((len(xy), 1))], 1)
        d = d_cam @ R  # R^T d for each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out.append((-R.T @ t, d.reshape(int(H), int(W), 3)))
    return out


class RayRenderer:
    """Renders one mesh topology from fixed cameras, a frame at a time."""

    def __init__(self, cams: dict, faces: np.ndarray, vertex_colors: np.ndarray, part_labels: np.ndarray,
                 background=(0.86, 0.86, 0.84)):
        self.cams = cams
        self.faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self.colors = np.asarray(vertex_colors, dtype=np.float32)
        lab = np.asarray(part_labels)[faces]
        self.face_parts = np.where(lab[:, 1] == lab[:, 2], lab[:, 1], lab[:, 0]).astype(np.uint8)
        self.background = np.asarray(background, dtype=np.float32)
        self.rays = camera_rays(cams)

    def render(self, vertices: np.ndarray, rng: np.random.Generator | None = None, noise: float = 0.0) -> Views:
        """Render ``vertices`` (N, 3) in every camera; ``noise`` adds sensor noise (0..1 units)."""
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                            o3d.core.Tensor(self.faces))
        rgbs, masks, parts, depths, verts = [], [], [], [], []
        for R, (origin, dirs) in zip(self.cams["R"], self.rays):
            H, W = dirs.shape[:2]
            rays = ray_array(origin, dirs)
            hit = scene.cast_rays(o3d.core.Tensor(rays))
            t_hit = hit["t_hit"].numpy()
            mask = np.isfinite(t_hit)
            on = np.flatnonzero(mask)  # shading, parts and depth only where a ray hit the mesh
            prim = hit["primitive_ids"].numpy().reshape(-1)[on].astype(np.int64)
            uv = hit["primitive_uvs"].numpy().reshape(-1, 2)[on]
            normals = hit["primitive_normals"].numpy().reshape(-1, 3)[on]
            d = dirs.reshape(-1, 3)[on]
            f = self.faces[prim]
            bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], -1)[..., None]
            color = (self.colors[f] * bary).sum(-2)
            lambert = np.abs((normals * d).sum(-1, keepdims=True))
            shaded = color * (0.35 + 0.65 * lambert) + 0.08 * lambert ** 8  # a little sheen
            img = np.empty((H * W, 3), np.float32)
            img[:] = self.background
            img[on] = shaded
            img = img.reshape(H, W, 3)
            if noise > 0 and rng is not None:
                img = img + noise * rng.standard_normal(img.shape)
            rgbs.append((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
            masks.append(mask)
            part, depth, vert = np.zeros(H * W, np.uint8), np.full(H * W, np.nan, np.float32), np.full(H * W, -1, np.int32)
            part[on] = self.face_parts[prim]
            depth[on] = t_hit.reshape(-1)[on] * (d @ R.T)[:, 2]
            vert[on] = np.take_along_axis(f, bary[..., 0].argmax(-1)[:, None], -1)[:, 0]
            parts.append(part.reshape(H, W))
            depths.append(depth.reshape(H, W))
            verts.append(vert.reshape(H, W))
        return Views(np.stack(rgbs), np.stack(masks), np.stack(parts), np.stack(depths), np.stack(verts))


def keypoint_visibility(keypoints: np.ndarray, cams: dict, depth: np.ndarray, tolerance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project keypoints (K, 3) into every camera and test them against the rendered depth.

    depth (C, H, W); tolerance (K,) in world units, how far behind the visible surface a
    keypoint may lie (its distance to the surface it sits in). Returns pixels (C, K, 2) and
    visibility (C, K): inside the image, the pixel hits the surface, and the hit is within
    tolerance of the keypoint's depth (no other surface in front).
    """
    uv = project(torch.as_tensor(keypoints)[None], torch.as_tensor(cams["K"]), torch.as_tensor(cams["dist"]),
                 torch.as_tensor(cams["R"]), torch.as_tensor(cams["t"])).numpy()  # (C, K, 2)
    z = np.einsum("cij,kj->cki", cams["R"], keypoints)[..., 2] + cams["t"][:, None, 2]
    C, H, W = depth.shape
    px = np.round(uv).astype(int)
    inside = (px[..., 0] >= 0) & (px[..., 0] < W) & (px[..., 1] >= 0) & (px[..., 1] < H) & (z > 0)
    pxc = np.clip(px, 0, [W - 1, H - 1])
    d = depth[np.arange(C)[:, None], pxc[..., 1], pxc[..., 0]]
    pixel = z / cams["K"][:, None, 0, 0]  # one pixel's footprint at the keypoint's depth
    visible = inside & np.isfinite(d) & (z - d <= tolerance[None] + 1.5 * pixel) & (d - z <= 1.5 * pixel + tolerance[None])
    return uv, visible


def keypoint_visibility_exact(vertices: np.ndarray, faces: np.ndarray, keypoints: np.ndarray, cams: dict,
                              tolerance: np.ndarray) -> np.ndarray:
    """Visibility (C, K) by casting the ray from each camera centre through each keypoint:
    visible when the first surface hit lies within ``tolerance`` (K,) of the keypoint. Exact
    and cheap (one ray per keypoint), for long sequences where full renders are not needed."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)))
    centres = -np.einsum("cji,cj->ci", cams["R"], cams["t"])  # (C, 3)
    d = keypoints[None] - centres[:, None]  # (C, K, 3)
    dist = np.linalg.norm(d, axis=-1)
    rays = np.concatenate([np.broadcast_to(centres[:, None], d.shape), d / dist[..., None]], -1)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    z = np.einsum("cij,kj->cki", cams["R"], keypoints)[..., 2] + cams["t"][:, None, 2]
    return np.isfinite(t_hit) & (dist - t_hit <= tolerance[None]) & (z > 0)

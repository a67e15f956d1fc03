"""Differentiable soft silhouettes of triangle meshes, in pure torch (CPU and CUDA).

SoftRas semantics (Liu et al. 2019; PyTorch3D's ``SoftSilhouetteShader``): each face f gives
pixel p the probability ``D(p, f) = sigmoid(s * d(p, f)^2 / sigma)`` with ``d`` the distance
from the pixel centre to the face's projected triangle and ``s = +1`` inside, ``-1`` outside;
the silhouette is ``1 - prod_f (1 - D(p, f))``.

Units and conventions: pixel centres at integer coordinates (as in
:mod:`animrecon.core.cameras`); ``sigma`` in squared pixels. A face only reaches pixels within
``blur radius = sqrt(sigma * ln(1 / eps))`` of its triangle (``eps`` = 1e-4), so only those
(face, pixel) pairs are formed: every face's bounding box grown by that radius, enumerated
without Python loops; back faces of a closed mesh are culled (they lie behind front faces).
All faces within the radius count (a superset of PyTorch3D's ``faces_per_pixel`` nearest).
"""

from __future__ import annotations

import math

import torch

from animrecon.core.cameras import project, world_to_camera


def face_pixel_pairs(tri: torch.Tensor, keep: torch.Tensor, radius: float, W: int, H: int,
                     max_pairs: int = 50_000_000) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(face index, pixel x, pixel y) for every pixel within ``radius`` of each kept face's
    bounding box. tri (F, 3, 2) screen coordinates; keep (F,) bool."""
    with torch.no_grad():
        lo = (tri.amin(1) - radius).floor().clamp(min=0)
        hi = (tri.amax(1) + radius).ceil()
        hi = torch.minimum(hi, torch.tensor([W - 1, H - 1], dtype=tri.dtype, device=tri.device))
        size = (hi - lo + 1).clamp(min=0)
        n = (size[:, 0] * size[:, 1]).long() * keep
        total = int(n.sum())
        if total > max_pairs:
            raise MemoryError(f"{total} face-pixel pairs exceed {max_pairs}; lower sigma or render in chunks")
        face = torch.repeat_interleave(torch.arange(len(tri), device=tri.device), n)
        start = torch.cumsum(n, 0) - n
        local = torch.arange(total, device=tri.device) - start[face]
        w = size[face, 0].long()
        px = lo[face, 0].long() + local % w
        py = lo[face, 1].long() + local // w
    return face, px, py


def _signed_sq_distance(tri: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Squared distance (P,) from points p (P, 2) to triangles tri (P, 3, 2); negative inside."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d2 = None
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = (((p - u) * e).sum(-1) / (e * e).sum(-1).clamp(min=1e-12)).clamp(0, 1)
        q = u + t[:, None] * e - p
        dd = (q * q).sum(-1)
        d2 = dd if d2 is None else torch.minimum(d2, dd)
    def edge(u, v):
        return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])
    e0, e1, e2 = edge(a, b), edge(b, c), edge(c, a)
    inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
    return torch.where(inside, -d2, d2)


def soft_silhouette(vertices: torch.Tensor, faces: torch.Tensor, K: torch.Tensor, dist: torch.Tensor,
                    R: torch.Tensor, t: torch.Tensor, size: tuple[int, int], sigma: float = 1.0,
                    cull_backfaces: bool = True, eps: float = 1e-4) -> torch.Tensor:
    """Soft silhouettes (C, H, W) of a mesh in C cameras.

    vertices (N, 3) world; faces (F, 3) long, counter-clockwise seen from outside; K (C, 3, 3),
    dist (C, 5), R (C, 3, 3), t (C, 3) OpenCV cameras; size (W, H); sigma in pixels^2.
    Differentiable with respect to the vertices and the cameras.
    """
    W, H = size
    radius = math.sqrt(sigma * math.log(1 / eps))
    out = []
    for c in range(K.shape[0]):
        uv = project(vertices, K[c], dist[c], R[c], t[c])  # (N, 2)
        z = world_to_camera(vertices, R[c], t[c])[:, 2]
        tri = uv[faces]  # (F, 3, 2)
        keep = (z[faces] > 0).all(1)
        if cull_backfaces:
            area = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                    - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
            keep = keep & (area.detach() > 0)  # the silhouette of a closed mesh is that of its front faces
        face, px, py = face_pixel_pairs(tri.detach(), keep, radius, W, H)
        p = torch.stack([px, py], -1).to(tri.dtype)
        d2 = _signed_sq_distance(tri[face], p)
        near = d2.detach() < radius * radius  # pairs beyond the blur radius contribute nothing
        face, px, py, d2 = face[near], px[near], py[near], d2[near]
        prob = torch.sigmoid(-d2 / sigma)
        log_keep = torch.log1p(-prob.clamp(max=1 - 1e-7))
        acc = torch.zeros(H * W, dtype=tri.dtype, device=tri.device).index_add(0, py * W + px, log_keep)
        out.append((1 - torch.exp(acc)).reshape(H, W))
    return torch.stack(out)

"""Differentiable mesh rendering in pure torch (CPU and CUDA): soft silhouettes, soft RGB, and
hard depth / face index / barycentrics.

SoftRas semantics (Liu et al. 2019; PyTorch3D's ``SoftSilhouetteShader`` and
``SoftPhongShader`` blending): each face f gives pixel p the probability
``D(p, f) = sigmoid(s * d(p, f)^2 / sigma)`` with ``d`` the distance from the pixel centre to
the face's projected triangle and ``s = +1`` inside, ``-1`` outside;

- silhouette: ``1 - prod_f (1 - D(p, f))``;
- RGB (soft z-buffer): ``sum_f w_f c_f(p) + w_bg c_bg`` with
  ``w_f ~ D(p, f) exp(zeta_f / gamma)``, ``w_bg ~ exp(eps / gamma)``, ``zeta`` the normalised
  inverse depth (near = 1, far = 0) and ``c_f(p)`` the vertex colours interpolated at p;
- depth, face index and barycentrics: the nearest face covering each pixel's centre.

Units and conventions: pixel centres at integer coordinates (as in
:mod:`animrecon.core.cameras`); ``sigma`` in squared pixels. A face only reaches pixels within
``blur radius = sqrt(sigma * ln(1 / eps))`` of its triangle (``eps`` = 1e-4), so only those
(face, pixel) pairs are formed: every face's bounding box grown by that radius, enumerated
without Python loops; back faces (of a closed, outward-oriented mesh) are culled. All faces
within the radius count (a superset of PyTorch3D's ``faces_per_pixel`` nearest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from animrecon.core.cameras import project, world_to_camera


@dataclass
class Rendered:
    """Per camera: silhouette (C, H, W); rgb (C, H, W, 3) or None; depth (C, H, W) (inf where
    empty); face_index (C, H, W) long (-1 where empty); barycentrics (C, H, W, 3). The last
    three are None when not asked for."""

    silhouette: torch.Tensor
    rgb: torch.Tensor | None
    depth: torch.Tensor | None
    face_index: torch.Tensor | None
    barycentrics: torch.Tensor | None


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
            raise MemoryError(f"{total} face-pixel pairs exceed {max_pairs}; lower sigma or the image size")
        face = torch.repeat_interleave(torch.arange(len(tri), device=tri.device), n)
        start = torch.cumsum(n, 0) - n
        local = torch.arange(total, device=tri.device) - start[face]
        w = size[face, 0].long()
        px = lo[face, 0].long() + local % w
        py = lo[face, 1].long() + local // w
    return face, px, py


def _edge(u: torch.Tensor, v: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])


def _pair_geometry(tri: torch.Tensor, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For triangles tri (P, 3, 2) and points p (P, 2): signed squared distance (negative
    inside), inside flag, and barycentrics clamped to the triangle (P, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d2 = None
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = (((p - u) * e).sum(-1) / (e * e).sum(-1).clamp(min=1e-12)).clamp(0, 1)
        q = u + t[:, None] * e - p
        dd = (q * q).sum(-1)
        d2 = dd if d2 is None else torch.minimum(d2, dd)
    w0, w1, w2 = _edge(b, c, p), _edge(c, a, p), _edge(a, b, p)
    inside = ((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0))
    area = w0 + w1 + w2
    area = torch.where(area.abs() < 1e-12, torch.full_like(area, 1e-12), area)
    bary = (torch.stack([w0, w1, w2], -1) / area[:, None]).clamp(min=0)
    bary = bary / bary.sum(-1, keepdim=True).clamp(min=1e-12)
    return torch.where(inside, -d2, d2), inside, bary


def render_mesh(vertices: torch.Tensor, faces: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, R: torch.Tensor,
                t: torch.Tensor, size: tuple[int, int], *, colors: torch.Tensor | None = None, sigma: float = 1.0,
                gamma: float = 1e-4, background=(1.0, 1.0, 1.0), eps: float = 1e-4, buffers: bool = True) -> Rendered:
    """Render a mesh in C cameras (see the module doc).

    vertices (N, 3) world; faces (F, 3) long, counter-clockwise seen from outside; K (C, 3, 3),
    dist (C, 5), R (C, 3, 3), t (C, 3) OpenCV cameras; size (W, H); colors (N, 3) in 0..1 for
    RGB; sigma in pixels^2; gamma, the soft z-buffer's temperature. Differentiable with respect
    to vertices, colours and cameras (silhouette, RGB, depth). ``buffers=False`` skips the
    hard depth / face / barycentric buffers (a silhouette-only fit needs none of them).
    """
    W, H = size
    radius = math.sqrt(sigma * math.log(1 / eps))
    dtype, device = vertices.dtype, vertices.device
    bg = torch.as_tensor(background, dtype=dtype, device=device)
    sil, rgbs, depths, fidx, barys = [], [], [], [], []
    for c in range(K.shape[0]):
        uv = project(vertices, K[c], dist[c], R[c], t[c])  # (N, 2)
        z = world_to_camera(vertices, R[c], t[c])[:, 2]
        tri = uv[faces]  # (F, 3, 2)
        area = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
        keep = (z[faces] > 0).all(1) & (area.detach() < 0)  # in front, and facing the camera (image y is down)
        face, px, py = face_pixel_pairs(tri.detach(), keep, radius, W, H)
        p = torch.stack([px, py], -1).to(dtype)
        d2, inside, bary = _pair_geometry(tri[face], p)
        near = d2.detach() < radius * radius  # pairs beyond the blur radius contribute nothing
        face, pix, d2, inside, bary = face[near], (py * W + px)[near], d2[near], inside[near], bary[near]
        prob = torch.sigmoid(-d2 / sigma)
        log_keep = torch.log1p(-prob.clamp(max=1 - 1e-7))
        acc = torch.zeros(H * W, dtype=dtype, device=device).index_add(0, pix, log_keep)
        sil.append((1 - torch.exp(acc)).reshape(H, W))
        if not buffers and colors is None:
            continue
        # perspective-correct depth at each pair: 1/z is linear in the image
        zf = z[faces[face]]  # (P, 3)
        zp = 1 / (bary / zf).sum(-1)
        if buffers:  # the nearest covering face per pixel
            zin = torch.where(inside, zp.detach(), torch.inf)
            zmin = torch.full((H * W,), torch.inf, dtype=dtype, device=device).scatter_reduce(
                0, pix, zin, reduce="amin", include_self=True)
            win = inside & (zin == zmin[pix])
            depth = torch.full((H * W,), torch.inf, dtype=dtype, device=device).index_put((pix[win],), zp[win])
            fi = torch.full((H * W,), -1, dtype=torch.long, device=device).index_put((pix[win],), face[win])
            bw = torch.zeros(H * W, 3, dtype=dtype, device=device).index_put((pix[win],), bary[win])
            depths.append(depth.reshape(H, W))
            fidx.append(fi.reshape(H, W))
            barys.append(bw.reshape(H, W, 3))
        if colors is not None:
            znear, zfar = float(zp.detach().min()) if len(zp) else 1.0, float(zp.detach().max()) if len(zp) else 2.0
            zeta = (zfar - zp) / max(zfar - znear, 1e-12)  # near 1, far 0
            logit = zeta / gamma
            m = torch.full((H * W,), eps / gamma, dtype=dtype, device=device).scatter_reduce(
                0, pix, logit.detach(), reduce="amax", include_self=True)  # a per-pixel shift for stability
            wgt = prob * torch.exp(logit - m[pix])
            w_bg = torch.exp(eps / gamma - m)
            col = (colors[faces[face]] * bary[..., None]).sum(1)  # (P, 3)
            num = torch.zeros(H * W, 3, dtype=dtype, device=device).index_add(0, pix, wgt[:, None] * col)
            den = torch.zeros(H * W, dtype=dtype, device=device).index_add(0, pix, wgt) + w_bg
            rgbs.append(((num + w_bg[:, None] * bg) / den[:, None]).reshape(H, W, 3))
    stack = lambda xs: torch.stack(xs) if buffers else None  # noqa: E731
    return Rendered(torch.stack(sil), torch.stack(rgbs) if colors is not None else None, stack(depths),
                    stack(fidx), stack(barys))


def soft_silhouette(vertices, faces, K, dist, R, t, size, sigma: float = 1.0, eps: float = 1e-4) -> torch.Tensor:
    """Soft silhouettes (C, H, W); see :func:`render_mesh`."""
    return render_mesh(vertices, faces, K, dist, R, t, size, sigma=sigma, eps=eps, buffers=False).silhouette

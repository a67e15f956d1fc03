"""Differentiable mesh rendering in pure torch (CPU and CUDA): soft silhouettes, soft RGB, and
hard depth / face index / barycentrics.

SoftRas semantics (Liu et al. 2019; PyTorch3D's ``SoftSilhouetteShader`` and
``SoftPhongShader`` blending): each face f gives pixel p the probability
``D(p, f) = sigmoid(s * d(p, f)^2 / sigma)`` with ``d`` the distance from the pixel centre to
the face's projected triangle and ``s = +1`` inside, ``-1`` outside;

- silhouette: ``1 - prod_f (1 - D(p, f))`` where a face covers p, else the nearest face's
  ``D(p, f)`` alone (:func:`_log_uncovered`: the one-half level stays the outline on a fine mesh);
- RGB (soft z-buffer): ``sum_f w_f c_f(p) + w_bg c_bg`` with
  ``w_f ~ D(p, f) exp(zeta_f / gamma)``, ``w_bg ~ exp(eps / gamma)``, ``zeta`` the normalised
  inverse depth (near = 1, far = 0) and ``c_f(p)`` the vertex colours interpolated at p;
- depth, face index and barycentrics: the nearest face covering each pixel's centre.

Units and conventions: pixel centres at integer coordinates (as in
:mod:`animrecon.core.cameras`); ``sigma`` in squared pixels. A face only reaches pixels within
``blur radius = sqrt(sigma * ln(1 / eps))`` of its triangle (``eps`` = 1e-4), so only those
(face, pixel) pairs are formed (:func:`near_pairs`): candidates from every face's bounding box
grown by that radius, enumerated without Python loops over faces and searched in bounded
chunks without autograd; back faces (of a closed, outward-oriented mesh) are culled. Autograd
then sees only the kept pairs, through their nearest boundary point (:func:`_signed_d2`). All
faces within the radius count (a superset of PyTorch3D's ``faces_per_pixel`` nearest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.cameras import Cameras, project, world_to_camera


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


def near_pairs(tri: torch.Tensor, keep: torch.Tensor, radius: float, W: int, H: int, chunk: int = 1 << 22,
               max_pairs: int = 50_000_000) -> tuple[torch.Tensor, ...]:
    """The (face, pixel) pairs where a kept face can change a pixel's value: the pixel centre
    lies inside the projected triangle or within ``radius`` of it. tri (F, 3, 2) screen
    coordinates; keep (F,) bool. Candidates are every pixel of each face's bounding box grown by
    the radius, enumerated without Python loops over faces, in chunks of about ``chunk``
    candidates so the search's memory stays bounded. Returns (face, px, py, edge, param,
    inside) for the pairs kept, with the nearest boundary point of :func:`_nearest_edge`."""
    with torch.no_grad():
        lo = (tri.amin(1) - radius).floor().clamp(min=0)
        hi = (tri.amax(1) + radius).ceil()
        hi = torch.minimum(hi, torch.tensor([W - 1, H - 1], dtype=tri.dtype, device=tri.device))
        size = (hi - lo + 1).clamp(min=0)
        n = (size[:, 0] * size[:, 1]).long() * keep
        lo_x, lo_y, w = lo[:, 0].long(), lo[:, 1].long(), size[:, 0].long()
        ends = torch.cumsum(n, 0)
        # face ranges of about `chunk` candidates each (a face larger than a chunk is one range)
        grand = int(ends[-1]) if len(ends) else 0
        marks = torch.arange(chunk, max(grand, chunk), chunk, device=tri.device)
        cuts = torch.searchsorted(ends, marks, right=True).tolist()
        bounds = [0, *sorted(set(cuts) - {0, len(tri)}), len(tri)]
        out, kept = [], 0
        for f0, f1 in zip(bounds[:-1], bounds[1:]):
            nc = n[f0:f1]
            total = int(nc.sum())
            if total == 0:
                continue
            face = torch.repeat_interleave(torch.arange(f0, f1, device=tri.device), nc)
            # per-pair gathers of per-face values (index_select on 1-D tensors: the fast gather)
            start, wf = (ends - n).index_select(0, face), w.index_select(0, face)
            local = torch.arange(total, device=tri.device) - (start - int(ends[f0] - n[f0]))
            px = lo_x.index_select(0, face) + local % wf
            py = lo_y.index_select(0, face) + local // wf
            dist2, edge, param, inside = _nearest_edge(tri, face, px.to(tri.dtype), py.to(tri.dtype))
            sel = torch.nonzero(inside | (dist2 < radius * radius)).squeeze(1)
            kept += len(sel)
            if kept > max_pairs:
                raise MemoryError(f"more than {max_pairs} face-pixel pairs within the blur radius; "
                                  "lower sigma or the image size, or render fewer cameras at once")
            out.append([x.index_select(0, sel) for x in (face, px, py, edge, param, inside)])
        if not out:
            e = torch.zeros(0, dtype=torch.long, device=tri.device)
            return e, e, e, e, torch.zeros(0, dtype=tri.dtype, device=tri.device), e.bool()
        return tuple(torch.cat(xs) for xs in zip(*out))


def _edge(u: torch.Tensor, v: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])


def _nearest_edge(tri: torch.Tensor, face: torch.Tensor, px: torch.Tensor, py: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """No-grad search over the three edges of triangles tri[face] (tri (F, 3, 2)) for the
    points (px, py) (P,): squared distance to the triangle's boundary, the nearest edge (0: ab,
    1: bc, 2: ca), the parameter along it of the nearest point, and whether the point lies
    inside. Works on x and y rows separately: reductions over a length-2 axis are slow."""
    with torch.no_grad():
        xs = tri[..., 0].t().contiguous().index_select(1, face)  # (3, P) contiguous rows
        ys = tri[..., 1].t().contiguous().index_select(1, face)
        best = edge = param = None
        cross = []
        for k in range(3):
            ux, uy, ex, ey = xs[k], ys[k], xs[(k + 1) % 3] - xs[k], ys[(k + 1) % 3] - ys[k]
            dx, dy = px - ux, py - uy
            cross.append(ex * dy - ey * dx)
            s = ((dx * ex + dy * ey) / (ex * ex + ey * ey).clamp(min=1e-12)).clamp(0, 1)
            dd = (s * ex - dx) ** 2 + (s * ey - dy) ** 2
            if best is None:
                best, edge, param = dd, torch.zeros_like(face), s
            else:
                closer = dd < best
                best, edge, param = torch.where(closer, dd, best), torch.where(closer, k, edge), torch.where(closer, s, param)
        w0, w1, w2 = cross
        inside = ((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0))
    return best, edge, param, inside


def _signed_d2(tri: torch.Tensor, face: torch.Tensor, p: torch.Tensor, edge: torch.Tensor, param: torch.Tensor,
               inside: torch.Tensor) -> torch.Tensor:
    """Differentiable signed squared distance (negative inside) of points p (P, 2) to triangles
    tri[face], through the nearest edge point found by :func:`_nearest_edge`. Holding that
    point's edge parameter fixed gives the exact gradient of the minimum distance (the
    derivative with respect to the parameter is zero at an interior minimum; a clamped one
    does not move), and autograd sees a few operations per pair instead of the whole search."""
    flat = tri.reshape(-1, 2)
    u = flat.index_select(0, face * 3 + edge)
    v = flat.index_select(0, face * 3 + (edge + 1) % 3)
    q = u + param[:, None] * (v - u) - p
    d2 = (q * q).sum(-1)
    return torch.where(inside, -d2, d2)


def _barycentrics(tri: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Barycentrics (P, 3) of points p (P, 2) in triangles tri (P, 3, 2), clamped to the triangle."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    w = torch.stack([_edge(b, c, p), _edge(c, a, p), _edge(a, b, p)], -1)
    area = w.sum(-1)
    area = torch.where(area.abs() < 1e-12, torch.full_like(area, 1e-12), area)
    bary = (w / area[:, None]).clamp(min=0)
    return bary / bary.sum(-1, keepdim=True).clamp(min=1e-12)


def _log_uncovered(prob: torch.Tensor, inside: torch.Tensor, pix: torch.Tensor, n: int) -> torch.Tensor:
    """log(1 - silhouette) per pixel (n,) from the (face, pixel) pairs' probabilities: at a
    pixel whose centre a face covers, SoftRas's OR of every face near it (the inside fills,
    interior edges too); at any other pixel, the nearest face alone. SoftRas's OR everywhere
    treats each face as independent evidence: on a mesh whose faces are smaller than a pixel,
    the tens of faces along the outline add up outside it and the silhouette grows (at sigma
    0.5 px^2 the PIG's by about a pixel all round), so a fit shrinks the animal to match; here
    the one-half level is the outline at any mesh density."""
    log_keep = torch.log1p(-prob.clamp(max=1 - 1e-7))
    covered = torch.zeros(n, dtype=torch.bool, device=prob.device).index_fill(0, pix[inside], True).index_select(0, pix)
    acc = torch.zeros(n, dtype=prob.dtype, device=prob.device).index_add(0, pix[covered], log_keep[covered])
    near = torch.zeros(n, dtype=prob.dtype, device=prob.device).scatter_reduce(
        0, pix[~covered], prob[~covered], reduce="amax", include_self=True)
    return acc + torch.log1p(-near.clamp(max=1 - 1e-7))


def _soft_rgb(tri: torch.Tensor, zfaces: torch.Tensor, fcolors: torch.Tensor, face: torch.Tensor, p: torch.Tensor,
              pix: torch.Tensor, prob: torch.Tensor, size: tuple[int, int], gamma: float, eps: float,
              bg: torch.Tensor) -> torch.Tensor:
    """Soft z-buffer RGB (H, W, 3) from the kept pairs: tri (F, 3, 2), zfaces (F, 3) camera
    depths, fcolors (F, 3, 3) vertex colours per face; face, p, pix, prob per pair.

    A pair's weight is ``prob * exp((zeta - zeta_max) / gamma)`` relative to the pixel's
    largest; pairs below exp(-30) of it change nothing a float can hold, so the differentiable
    colour and depth are computed only for the others (at small gamma, about one face per
    pixel instead of every face within the blur radius)."""
    W, H = size
    dtype, device = tri.dtype, tri.device
    with torch.no_grad():
        zp = 1 / (_barycentrics(tri[face], p) / zfaces[face]).sum(-1)
        znear, zfar = (float(zp.min()), float(zp.max())) if len(zp) else (1.0, 2.0)
        span = max(zfar - znear, 1e-12)
        logit = (zfar - zp) / span / gamma
        m = torch.full((H * W,), eps / gamma, dtype=dtype, device=device).scatter_reduce(
            0, pix, logit, reduce="amax", include_self=True)  # a per-pixel shift for stability
        sel = torch.nonzero(logit - m.index_select(0, pix) > -30).squeeze(1)
    face, p, pix = face.index_select(0, sel), p.index_select(0, sel), pix.index_select(0, sel)
    bary = _barycentrics(tri.index_select(0, face), p)
    zp = 1 / (bary / zfaces.index_select(0, face)).sum(-1)
    wgt = prob.index_select(0, sel) * torch.exp((zfar - zp) / span / gamma - m.index_select(0, pix))
    w_bg = torch.exp(eps / gamma - m)
    col = (fcolors.index_select(0, face) * bary[..., None]).sum(1)  # (P, 3)
    num = torch.zeros(H * W, 3, dtype=dtype, device=device).index_add(0, pix, wgt[:, None] * col)
    den = torch.zeros(H * W, dtype=dtype, device=device).index_add(0, pix, wgt) + w_bg
    return ((num + w_bg[:, None] * bg) / den[:, None]).reshape(H, W, 3)


def render_mesh(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, *, colors: torch.Tensor | None = None,
                sigma: float = 1.0, gamma: float = 1e-4, background=(1.0, 1.0, 1.0), eps: float = 1e-4,
                buffers: bool = True) -> Rendered:
    """Render a mesh in C cameras (see the module doc), at their image size.

    vertices (N, 3) world; faces (F, 3) long, counter-clockwise seen from outside; colors
    (N, 3) in 0..1 for RGB; sigma in pixels^2; gamma, the soft z-buffer's temperature.
    Differentiable with respect to vertices, colours and cameras (silhouette, RGB, depth).
    ``buffers=False`` skips the hard depth / face / barycentric buffers (a silhouette-only fit
    needs none of them).
    """
    W, H = cameras.size
    K, dist, R, t = cameras.K, cameras.dist, cameras.R, cameras.t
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
        face, px, py, edge, param, inside = near_pairs(tri.detach(), keep, radius, W, H)
        p, pix = torch.stack([px, py], -1).to(dtype), py * W + px
        d2 = _signed_d2(tri, face, p, edge, param, inside)
        prob = torch.sigmoid(-d2 / sigma)
        acc = _log_uncovered(prob, inside, pix, H * W)
        sil.append((1 - torch.exp(acc)).reshape(H, W))
        zfaces = z[faces]  # (F, 3)
        if buffers:  # the nearest covering face per pixel; perspective-correct depth (1/z is linear)
            bary = _barycentrics(tri[face], p)
            zp = 1 / (bary / zfaces[face]).sum(-1)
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
            rgbs.append(_soft_rgb(tri, zfaces, colors[faces], face, p, pix, prob, (W, H), gamma, eps, bg))
    stack = lambda xs: torch.stack(xs) if buffers else None  # noqa: E731
    return Rendered(torch.stack(sil), torch.stack(rgbs) if colors is not None else None, stack(depths),
                    stack(fidx), stack(barys))


def outline_target(masks: torch.Tensor, sigma: float) -> torch.Tensor:
    """Masks (..., H, W) in 0..1 as :func:`render_mesh` draws the silhouette of a shape with
    their outline, the target its soft silhouette is compared with: 1 at a pixel whose centre
    is inside (mask >= 0.5), elsewhere the nearest face's ``sigmoid(-d^2 / sigma)`` at the
    distance d of the pixel's centre to the outline (half a pixel less than its distance to the
    nearest pixel inside; ``0.5 - m`` for a pixel of coverage m, an area-averaged mask's edge).
    Against the binary mask the silhouette's minimum lies inside the outline: its pixels inside
    are about 1 and those just outside up to 0.38 (at half a pixel, sigma 0.5 px^2), so the soft
    area exceeds the hard one by a third of a pixel along the outline, and a fit shrinks the
    animal until the two areas match (measured on the PIG at 128 px, from the truth's pose: IoU
    1.00 -> 0.92; against this target 0.98)."""
    from scipy.ndimage import distance_transform_edt

    m = masks.detach().cpu().float().numpy()
    flat = m.reshape(-1, *m.shape[-2:])
    out = np.empty_like(flat)  # float32: a long multi-view recording's masks are large
    for i, x in enumerate(flat):
        inside = x >= 0.5
        if not inside.any():
            out[i] = 0.0
            continue
        d = distance_transform_edt(~inside) - 0.5
        d = np.where(x > 0, np.minimum(d, 0.5 - x), d).clip(min=0)
        out[i] = np.where(inside, 1.0, 0.5 * (1 - np.tanh(d * d / (2 * sigma))))  # sigmoid(-d^2 / sigma), no overflow
    return torch.as_tensor(out.reshape(m.shape), dtype=masks.dtype, device=masks.device)


def soft_silhouette(vertices, faces, cameras: Cameras, sigma: float = 1.0, eps: float = 1e-4) -> torch.Tensor:
    """Soft silhouettes (C, H, W); see :func:`render_mesh`."""
    return render_mesh(vertices, faces, cameras, sigma=sigma, eps=eps, buffers=False).silhouette


def visible_vertices(face_index: torch.Tensor, faces: torch.Tensor, n_vertices: int) -> torch.Tensor:
    """Per camera, which vertices are seen: those of a face that is the nearest at some
    pixel of the face buffer (``Rendered.face_index`` (C, H, W), -1 where empty). (C, N) bool."""
    C = face_index.shape[0]
    seen = torch.zeros(C, n_vertices, dtype=torch.bool, device=face_index.device)
    for c in range(C):
        f = torch.unique(face_index[c])
        f = f[f >= 0]
        seen[c, faces[f].reshape(-1)] = True
    return seen


def hard_silhouettes(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, moving: bool = False) -> np.ndarray:
    """Silhouettes (C, T, H, W) uint8 (0 / 1) of meshes (T, N, 3) at the cameras' size: the
    pixels whose centre a front face covers (the face buffer; what ``fit`` writes to
    ``fit_masks.h5`` for ``evaluate``, and what a ray caster or a segmenter's mask holds).
    A soft silhouette thresholded at one half is no hard one: along the outline several faces
    each below one half add up above it, and the mask grows by about half a pixel (measured:
    5% of a 1,200-pixel PIG). ``moving``: ``cameras`` are one camera's pose at each frame (T
    entries), and the result is (1, T, H, W)."""
    W, H = cameras.size
    out = np.zeros((1 if moving else len(cameras), len(vertices), H, W), np.uint8)
    with torch.no_grad():
        for t in range(len(vertices)):
            cams = cameras.select([t]) if moving else cameras
            r = render_mesh(vertices[t], faces, cams, sigma=1e-3, buffers=True)
            out[:, t] = (r.face_index >= 0).cpu().numpy()
    return out


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Unit vertex normals (N, 3): the area-weighted sum of the normals of the faces about
    each vertex (outward for faces counter-clockwise seen from outside); differentiable."""
    v = vertices[faces]  # (F, 3, 3)
    fn = torch.linalg.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # twice the area, along the normal
    n = torch.zeros_like(vertices).index_add(0, faces.reshape(-1), fn.repeat_interleave(3, 0))
    return n / n.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def lambert(colors: torch.Tensor, normals: torch.Tensor, light: torch.Tensor, diffuse: torch.Tensor) -> torch.Tensor:
    """Vertex colours (N, 3) under ambient light and one directional light:
    ``colors * ((1 - diffuse) + diffuse * max(0, n . l))`` with ``normals`` (N, 3) and
    ``light`` (3,), the unit direction towards the light, in one frame, and ``diffuse`` the
    directional light's share (0: unlit, the colours as they are). A surface facing the light
    keeps its colour: the colours are the albedo in full light."""
    return colors * ((1 - diffuse) + diffuse * torch.relu(normals @ light))[:, None]


def hard_colours(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor, cameras: Cameras,
                 background=(1.0, 1.0, 1.0)) -> torch.Tensor:
    """The mesh (N, 3) in colour (C, H, W, 3) as a ray caster draws it: at each pixel whose
    centre a front face covers, that nearest face's vertex colours (N, 3) interpolated at the
    centre; the background elsewhere. What ``fit --monocular`` writes for ``evaluate``'s PSNR
    and SSIM: the soft z-buffer lends the nearest face's colour to pixels within its blur radius
    outside the outline."""
    with torch.no_grad():
        r = render_mesh(vertices, faces, cameras, sigma=1e-3, buffers=True)
        fi = r.face_index
        col = (colors[faces[fi.clamp(min=0)]] * r.barycentrics[..., None]).sum(-2)
        bg = torch.as_tensor(background, dtype=col.dtype, device=col.device)
        return torch.where((fi >= 0)[..., None], col, bg)

"""Differentiable 2D Gaussian splat rasterization (2DGS, Huang et al. 2024) in pure torch.

A splat k is a planar disc: centre ``p_k``, rotation ``R_k`` (its first two columns span the
plane, the third is its normal), scales ``(s_u, s_v)``, opacity ``o_k`` and colour ``c_k``.
A pixel's ray ``x(tau) = tau d`` (camera frame, ``d = K^-1 [x, y, 1]``) meets the plane at
``tau = (p . n) / (d . n)``; there the local coordinates are ``u = (x - p) . t_u / s_u`` and
``v = (x - p) . t_v / s_v`` and the splat's value ``G = exp(-(u^2 + v^2) / 2)``. As in 2DGS a
screen-space low-pass keeps a splat seen edge-on visible and its gradients finite:
``G_hat = max(G, exp(-|x_pix - pi(p)|^2 / (2 sigma^2)))`` with ``sigma = sqrt(2) / 2`` px, and
``|d . n|`` is kept from 0.

Compositing, front to back by the splats' centre depth (per view, as 2DGS and gsplat do):
``alpha_k = min(0.99, o_k G_hat)``, pairs with ``alpha < 1/255`` skipped,
``T_k = prod_{j<k} (1 - alpha_j)`` and weights ``w_k = alpha_k T_k``; the outputs are colour
``sum w_k c_k + T c_bg``, alpha ``1 - T``, depth ``sum w_k z_k / alpha`` (z at the ray-splat
intersection), normals ``sum w_k n_k`` (normals facing the camera) and the depth-distortion
term ``sum_{i,j} w_i w_j |z_i - z_j|`` (for the 2DGS regulariser).

Culling: each splat only reaches the pixels of its projected 3-sigma disc's bounding box (the
projections of its four corners at ``+-3 s``, plus the low-pass radius), so the work grows with
the (splat, pixel) pairs, not splats x pixels; pairs are formed without Python loops and
composited with segment cumulative sums over pixels.
Conventions: OpenCV pinhole cameras ``x_cam = R X + t`` without distortion (undistort images
first), pixel centres at integer coordinates, quaternions wxyz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import torch

from animrecon.core.cameras import Cameras
from animrecon.core.rotations import quat_wxyz_to_matrix

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
LOWPASS_SIGMA = math.sqrt(2.0) / 2.0
CUTOFF = math.sqrt(2 * math.log(255.0))  # 3.33: where alpha = opacity G falls below 1/255 at opacity 1


@dataclass
class Splats:
    """means (G, 3) world, quats (G, 4) wxyz (normalised here), scales (G, 2) > 0, opacities
    (G,) in [0, 1], colors (G, 3) in [0, 1] (or any number of channels (G, K), composited
    alike: e.g. colour and part probabilities in one pass)."""

    means: torch.Tensor
    quats: torch.Tensor
    scales: torch.Tensor
    opacities: torch.Tensor
    colors: torch.Tensor

    def _map(self, f) -> "Splats":
        return Splats(*(f(x) for x in (self.means, self.quats, self.scales, self.opacities, self.colors)))

    def to(self, device=None, dtype=None) -> "Splats":
        """A copy on ``device`` / in ``dtype``."""
        return self._map(lambda x: x.to(device=device, dtype=dtype))

    def detach(self) -> "Splats":
        return self._map(torch.Tensor.detach)

    def select(self, keep: torch.Tensor) -> "Splats":
        """The splats that ``keep`` (a bool mask or indices over G) picks."""
        return self._map(lambda x: x[keep])

    def rotations(self) -> torch.Tensor:
        q = self.quats / self.quats.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        return quat_wxyz_to_matrix(q)


@dataclass
class SplatImage:
    """Per camera: rgb (C, H, W, 3) (K channels for colors (G, K)), alpha (C, H, W), depth (C, H, W) (0 where empty), normal
    (C, H, W, 3) in the camera frame, distortion (C, H, W) (the last three None without
    ``extras``), and pairs: the (splat, pixel) pairs composited (a cost figure)."""

    rgb: torch.Tensor
    alpha: torch.Tensor
    depth: torch.Tensor | None
    normal: torch.Tensor | None
    distortion: torch.Tensor | None
    pairs: int


def _bbox(pc: torch.Tensor, tu: torch.Tensor, tv: torch.Tensor, K: torch.Tensor, near: float):
    """Pixel bounding boxes (G, 4) x0, y0, x1, y1 (unclipped) of each splat: the exact box of
    the conic its cutoff disc projects to (2DGS's AABB: the disc's points are ``M (u, v, 1)``
    with ``M = K [r t_u, r t_v, p]`` and ``u^2 + v^2 <= 1``, so the box's sides are where lines
    ``x = const`` touch that conic), joined with the low-pass disc around the centre; and
    which splats lie wholly in front of the camera. tu, tv (G, 3): the scaled tangents."""
    M = K @ torch.stack([CUTOFF * tu, CUTOFF * tv, pc], -1)  # (G, 3, 3), columns u, v, 1
    Q = torch.tensor([1.0, 1.0, -1.0], dtype=pc.dtype, device=pc.device)
    m0, m1, m2 = M[:, 0], M[:, 1], M[:, 2]
    dot = lambda a, b: (a * Q * b).sum(-1)  # noqa: E731
    f = dot(m2, m2)
    safe = torch.where(f < -1e-12, f, torch.full_like(f, -1e-12))
    xc, yc = dot(m0, m2) / safe, dot(m1, m2) / safe
    hx = torch.sqrt((xc ** 2 - dot(m0, m0) / safe).clamp(min=0))
    hy = torch.sqrt((yc ** 2 - dot(m1, m1) / safe).clamp(min=0))
    z = pc[:, 2].clamp(min=near)
    cx, cy = K[0, 0] * pc[:, 0] / z + K[0, 2], K[1, 1] * pc[:, 1] / z + K[1, 2]
    r = CUTOFF * LOWPASS_SIGMA
    box = torch.stack([torch.minimum(xc - hx, cx - r), torch.minimum(yc - hy, cy - r),
                       torch.maximum(xc + hx, cx + r), torch.maximum(yc + hy, cy + r)], 1)
    depth_extent = CUTOFF * torch.sqrt(tu[:, 2] ** 2 + tv[:, 2] ** 2)
    front = (pc[:, 2] - depth_extent > near) & (f < 0)
    return box, front


def _pairs(box: torch.Tensor, keep: torch.Tensor, size: tuple[int, int], max_side: int):
    """(splat index, pixel x, pixel y) of every pixel inside each kept splat's clipped box."""
    W, H = size
    x0 = box[:, 0].ceil().clamp(0, W - 1).long()
    y0 = box[:, 1].ceil().clamp(0, H - 1).long()
    x1 = box[:, 2].floor().clamp(0, W - 1).long()
    y1 = box[:, 3].floor().clamp(0, H - 1).long()
    keep = keep & (box[:, 2] >= 0) & (box[:, 3] >= 0) & (box[:, 0] <= W - 1) & (box[:, 1] <= H - 1)
    keep &= ((x1 - x0 + 1) <= max_side) & ((y1 - y0 + 1) <= max_side)  # a splat filling the view: cut
    idx = torch.nonzero(keep)[:, 0]
    w, h = (x1 - x0 + 1)[idx].clamp(min=0), (y1 - y0 + 1)[idx].clamp(min=0)
    n = w * h
    k = torch.repeat_interleave(idx, n)
    start = torch.cumsum(n, 0) - n
    local = torch.arange(int(n.sum()), device=box.device) - torch.repeat_interleave(start, n)
    ww = torch.repeat_interleave(w, n)
    px = x0[k] + local % ww
    py = y0[k] + torch.div(local, ww, rounding_mode="floor")
    return k, px, py


def _features(splats: Splats, Rs: torch.Tensor, Rc: torch.Tensor, tc: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Per splat in one camera, packed for a single gather per pair (G, 17 + K): centre (3), unit
    normal (3), t_u / s_u (3), t_v / s_v (3), projected centre (2), opacity (1), centre depth
    (1), plane offset p . n (1), colour (3, or K)."""
    pc = splats.means @ Rc.T + tc
    Rcam = Rc @ Rs
    n = Rcam[..., 2]
    tu = Rcam[..., 0] / splats.scales[:, :1]
    tv = Rcam[..., 1] / splats.scales[:, 1:]
    z = pc[:, 2:]
    zc = z.clamp(min=1e-6)
    centre = torch.cat([K[0, 0] * pc[:, :1] / zc + K[0, 2], K[1, 1] * pc[:, 1:2] / zc + K[1, 2]], 1)
    return torch.cat([pc, n, tu, tv, centre, splats.opacities[:, None], z, (pc * n).sum(-1, keepdim=True),
                      splats.colors], 1)


def _pair_values(f: torch.Tensor, px: torch.Tensor, py: torch.Tensor, K: torch.Tensor):
    """alpha, depth z, the unit normal and the colour of each (splat, pixel) pair from the
    gathered features f (N, 17 + K) (see :func:`_features` and the module doc)."""
    dt = f.dtype
    # one split (its backward is one concatenation; column slices would each fill a full-size zero)
    p, n, tu, tv, cxy, opacity, zc, offset, color = torch.split(f, [3, 3, 3, 3, 2, 1, 1, 1, f.shape[1] - 17], dim=1)
    pxf, pyf = px.to(dt), py.to(dt)
    d = torch.stack([(pxf - K[0, 2]) / K[0, 0], (pyf - K[1, 2]) / K[1, 1], torch.ones_like(pxf)], 1)
    dn = (d * n).sum(-1)
    dn = torch.where(dn.abs() < 1e-6, torch.where(dn < 0, -1e-6, 1e-6), dn)  # edge-on: finite
    tau = offset[:, 0] / dn
    x = tau[:, None] * d - p
    u, v = (x * tu).sum(-1), (x * tv).sum(-1)
    g3d = torch.exp(-0.5 * (u * u + v * v))
    r2 = ((torch.stack([pxf, pyf], 1) - cxy) ** 2).sum(-1)
    g2d = torch.exp(-r2 / (2 * LOWPASS_SIGMA ** 2))
    alpha = (opacity[:, 0] * torch.maximum(g3d, g2d)).clamp(max=ALPHA_MAX)
    z = torch.where(g3d >= g2d, tau, zc[:, 0])  # the low-pass fallback sits at the centre's depth
    return alpha, z, n, color


def _exclusive(vals: torch.Tensor, seg_start: torch.Tensor) -> torch.Tensor:
    """For pairs sorted by pixel (segments starting at ``seg_start``): the sum of each pair's
    predecessors in its pixel, through one running sum in float64."""
    cum = torch.cumsum(vals.double(), 0)
    before = torch.where(seg_start > 0, cum[(seg_start - 1).clamp(min=0)], torch.zeros_like(cum))
    return (cum - vals.double() - before).to(vals.dtype)


def _accumulate(vals: torch.Tensor, pix: torch.Tensor, pixels: int) -> torch.Tensor:
    """Per-pixel sums (pixels, ...) of per-pair values."""
    return torch.zeros((pixels,) + vals.shape[1:], dtype=vals.dtype, device=vals.device).index_add(0, pix, vals)


def render_splats(splats: Splats, cameras: Cameras, background: tuple[float, float, float] | torch.Tensor = (0.0, 0.0, 0.0),
                  near: float = 1e-3, max_side: int | None = None, extras: bool = True,
                  backend: str = "auto") -> SplatImage:
    """Render splats into C pinhole cameras at their image size (their distortion is not
    applied: give the cameras of undistorted images, :meth:`Cameras.undistorted`).
    ``extras`` False skips depth, normals and distortion (None then): colour and alpha only.
    ``backend``: "torch" (this module), "gsplat" (``gsplat.rasterization_2dgs``, CUDA only),
    or "auto": gsplat for splats on a CUDA device when it is installed, else torch."""
    K, R, t, size = cameras.K, cameras.R, cameras.t, cameras.size
    if backend == "gsplat" or (backend == "auto" and splats.means.is_cuda and _have_gsplat()):
        return _render_gsplat(splats, K, R, t, size, background, near, extras)
    W, H = size
    C = K.shape[0]
    dev, dt = splats.means.device, splats.means.dtype
    bg = torch.as_tensor(background, dtype=dt, device=dev)
    Rs = splats.rotations()
    scales = splats.scales
    outs = {k: [] for k in ("rgb", "alpha", "depth", "normal", "distortion")}
    pairs_total = 0
    for c in range(C):
        Kc, Rc, tc = K[c].to(dt), R[c].to(dt), t[c].to(dt)
        feat = _features(splats, Rs, Rc, tc, Kc)  # (G, 17 + K)
        with torch.no_grad():  # which pairs count, in compositing order: integers only
            Rcam = Rc @ Rs
            box, front = _bbox(feat[:, :3], Rcam[..., 0] * scales[:, :1], Rcam[..., 1] * scales[:, 1:], Kc, near)
            k, px, py = _pairs(box, front, size, max_side or max(W, H))
            rank = torch.empty(len(feat), dtype=torch.long, device=dev)
            rank[torch.argsort(feat[:, 15])] = torch.arange(len(feat), device=dev)
            pix = py * W + px
            order = torch.argsort(pix * (len(feat) + 1) + rank[k])
            k, px, py, pix = k[order], px[order], py[order], pix[order]
        fk = feat.index_select(0, k)  # (its backward, index_add, is much faster on CPU than indexing's)
        alpha, z, nk, ck = _pair_values(fk, px, py, Kc)
        with torch.no_grad():
            live = (alpha >= ALPHA_MIN) & (z > near)
        alpha = torch.where(live, alpha, torch.zeros_like(alpha))  # skipped pairs
        # exclusive transmittance per pixel: segment cumulative sums of log(1 - alpha) (in float64:
        # one running sum spans every pixel's pairs)
        with torch.no_grad():
            first = torch.ones_like(pix, dtype=torch.bool)
            first[1:] = pix[1:] != pix[:-1]
            seg_start = torch.cummax(torch.where(first, torch.arange(len(pix), device=dev), 0), 0).values

        exclusive = partial(_exclusive, seg_start=seg_start)
        acc = partial(_accumulate, pix=pix, pixels=W * H)
        w = alpha * torch.exp(exclusive(torch.log1p(-alpha)))
        A = acc(w)
        rgb = acc(w[:, None] * ck) + (1 - A)[:, None] * bg
        outs["rgb"].append(rgb.reshape(H, W, -1))
        outs["alpha"].append(A.reshape(H, W))
        if extras:
            facing = torch.where(nk[:, 2:] > 0, -nk, nk)  # normals towards the camera (it looks along +z)
            outs["normal"].append(acc(w[:, None] * facing).reshape(H, W, 3))
            outs["depth"].append((acc(w * z) / A.clamp(min=1e-10)).reshape(H, W))
            # distortion: sum_{i,j} w_i w_j |z_i - z_j| = sum_i 2 w_i (z_i W_<i - S_<i) for pairs in
            # depth order (the centres' order stands in for the intersections', as in 2DGS)
            outs["distortion"].append(acc(2 * w * (z * exclusive(w) - exclusive(w * z))).reshape(H, W))
        pairs_total += int(live.sum())
    return SplatImage(*(torch.stack(outs[k]) if outs[k] else None
                        for k in ("rgb", "alpha", "depth", "normal", "distortion")), pairs=pairs_total)


def _have_gsplat() -> bool:
    import importlib.util

    return importlib.util.find_spec("gsplat") is not None


def _render_gsplat(splats: Splats, K, R, t, size, background, near, extras) -> SplatImage:
    """The same images through gsplat's CUDA 2DGS rasterizer (its tiles, its low-pass
    ``eps2d``; its L1 depth distortion): colour channels as given, expected depth, normals
    turned back into the camera frame."""
    from gsplat import rasterization_2dgs

    W, H = size
    dt, dev = splats.means.dtype, splats.means.device
    C = K.shape[0]
    view = torch.zeros(C, 4, 4, dtype=dt, device=dev)
    view[:, :3, :3], view[:, :3, 3], view[:, 3, 3] = R.to(dt), t.to(dt), 1
    channels = splats.colors.shape[1]
    bg = torch.as_tensor(background, dtype=dt, device=dev).expand(C, channels)
    scales = torch.cat([splats.scales, torch.full_like(splats.scales[:, :1], 1e-6)], 1)
    colors, alphas, normals, _, distort, _, meta = rasterization_2dgs(
        splats.means, splats.quats, scales, splats.opacities, splats.colors, view, K.to(dt), W, H, near_plane=near,
        backgrounds=bg,  # (gsplat appends the depth channel's zero itself)
        render_mode="RGB+ED" if extras else "RGB", distloss=extras)
    alpha = alphas[..., 0]
    if not extras:
        return SplatImage(colors, alpha, None, None, None, pairs=int(meta["flatten_ids"].numel()))
    normal = torch.einsum("cij,chwj->chwi", R.to(dt), normals)
    return SplatImage(colors[..., :channels], alpha, colors[..., channels], normal, distort[..., 0],
                      pairs=int(meta["flatten_ids"].numel()))

"""GHOST: joint angles from pixels through 2D Gaussian splats rigged to a kinematic tree, no files.

1. **Reference** (:func:`fit_reference`): splats (initialised on the model's surface at the
   reference pose) fitted to that frame's masked views: L1 photometric + L1 alpha-to-mask,
   plus the 2DGS normal-consistency (rendered normals against those of the rendered depth) and
   depth-distortion regularisers; every ``relocate_every`` iterations the splats whose opacity
   fell below ``dead_opacity`` are relocated (MCMC, :func:`animrecon.models.gaussians.relocate`).
2. **Rigging**: the reference splats get frozen blend weights
   (:class:`animrecon.models.gaussians.RiggedSplats`).
3. **Tracking** (:func:`track_frames`): the tracked coordinates of each frame (or of a few
   consecutive frames together) by Adam on the L1 photometric loss plus the joint-limit hinge
   (GHOST eq. 4, ``w_limits``), from the previous frame's (extrapolated at constant velocity),
   with an anchor to the previous frame that, across a batch, is temporal smoothness;
   untracked coordinates follow a given base pose (e.g. a keypoint fit).

Images are compared masked (the animal over the render's background) and undistorted.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from animrecon.models.fit import adam
from animrecon.models.gaussians import RiggedSplats, relocate
from animrecon.render.splats import Splats, render_splats


@dataclass
class Views:
    """One frame's views at the render size: K, R, t (C, ...), size (W, H), images (C, H, W, 3)
    masked onto ``background``, masks (C, H, W) in 0..1."""

    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    size: tuple[int, int]
    images: torch.Tensor
    masks: torch.Tensor
    background: torch.Tensor


@dataclass
class TrackSettings:
    ref_iters: int = 300
    ref_lr: float = 0.01          # means in body lengths x this; orientation, scales, colours
    w_mask: float = 0.5
    w_normal: float = 0.05
    w_distortion: float = 0.0
    relocate_every: int = 50
    dead_opacity: float = 0.005
    track_iters: int = 60
    lr: float = 0.006             # joint angles (rad); root rotation lr / 2, translation lr x body / 4
    w_limits: float = 0.01
    w_anchor: float = 0.01
    patience: int = 15
    tol: float = 1e-4


def photometric(render, views: Views, w_mask: float) -> torch.Tensor:
    return (render.rgb - views.images).abs().mean() + w_mask * (render.alpha - views.masks).abs().mean()


def normal_consistency(render, views: Views) -> torch.Tensor:
    """2DGS's normal term: 1 - cos between the rendered normals and those of the rendered
    depth (finite differences in the camera frame), where the splats cover the pixel."""
    D, N, A = render.depth, render.normal, render.alpha
    C, H, W = D.shape
    K = views.K
    ys, xs = torch.meshgrid(torch.arange(H, dtype=D.dtype, device=D.device), torch.arange(W, dtype=D.dtype, device=D.device),
                            indexing="ij")
    X = (xs[None] - K[:, 0, 2, None, None]) / K[:, 0, 0, None, None] * D
    Y = (ys[None] - K[:, 1, 2, None, None]) / K[:, 1, 1, None, None] * D
    P = torch.stack([X, Y, D], -1)
    dx = P[:, 1:-1, 2:] - P[:, 1:-1, :-2]
    dy = P[:, 2:, 1:-1] - P[:, :-2, 1:-1]
    nd = torch.cross(dx, dy, dim=-1)
    nd = -nd / nd.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    n = N[:, 1:-1, 1:-1]
    n = n / n.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    w = (A[:, 1:-1, 1:-1] > 0.5).to(D.dtype)
    return (w * (1 - (n * nd).sum(-1).abs())).sum() / w.sum().clamp(min=1)


class ReferenceParams:
    """The reference splats as unconstrained parameters (log scales, logit opacities)."""

    def __init__(self, s: Splats):
        self.means = s.means.detach().clone().requires_grad_()
        self.quats = s.quats.detach().clone().requires_grad_()
        self.log_scales = s.scales.detach().clamp(min=1e-9).log().requires_grad_()
        self.logit_opacity = torch.logit(s.opacities.detach().clamp(1e-4, 1 - 1e-4)).requires_grad_()
        self.colors = s.colors.detach().clone().requires_grad_()

    def splats(self) -> Splats:
        return Splats(self.means, self.quats, self.log_scales.exp(), torch.sigmoid(self.logit_opacity),
                      self.colors.clamp(0, 1))


def fit_reference(init: Splats, views: Views, body: float, s: TrackSettings, seed: int = 0,
                  on_iter=None) -> tuple[Splats, list[float], int]:
    """The reference splats fitted to one frame's views; (splats, loss per iteration, splats
    relocated in all)."""
    p = ReferenceParams(init)
    lr = s.ref_lr
    groups = [{"params": [p.means], "lr": lr * body * 0.05}, {"params": [p.quats], "lr": lr},
              {"params": [p.log_scales], "lr": lr}, {"params": [p.logit_opacity], "lr": 5 * lr},
              {"params": [p.colors], "lr": lr}]
    history, moved = [], 0
    gen = torch.Generator(device=init.means.device).manual_seed(seed)
    extras = s.w_normal > 0 or s.w_distortion > 0
    done = 0
    while done < s.ref_iters:
        chunk = min(s.relocate_every or s.ref_iters, s.ref_iters - done)

        def loss():
            r = render_splats(p.splats(), views.K, views.R, views.t, views.size, views.background, extras=extras)
            total = photometric(r, views, s.w_mask)
            if s.w_normal > 0:
                total = total + s.w_normal * normal_consistency(r, views)
            if s.w_distortion > 0:
                total = total + s.w_distortion * r.distortion.mean() / body
            return total

        history += adam(groups, chunk, loss, 0.3 * lr, 0.0, chunk + 1, on_iter)
        done += chunk
        if done < s.ref_iters:
            with torch.no_grad():
                dead = torch.sigmoid(p.logit_opacity) < s.dead_opacity
                sp = Splats(p.means.data, p.quats.data, p.log_scales.data, torch.sigmoid(p.logit_opacity.data),
                            p.colors.data)
                n = relocate(sp, dead, gen)
                if n:
                    p.logit_opacity.data.copy_(torch.logit(sp.opacities.clamp(1e-4, 1 - 1e-4)))
                moved += n
    return p.splats().detach(), history, moved


def track_frames(rigged: RiggedSplats, rig, inv_reference: torch.Tensor, init: torch.Tensor, base: torch.Tensor,
                 tracked: torch.Tensor, limits: torch.Tensor, views: list[Views], body: float, s: TrackSettings,
                 anchor: torch.Tensor | None = None, on_iter=None) -> tuple[torch.Tensor, list[float]]:
    """Coordinates q (F, D) of F consecutive frames optimised together: the ``tracked`` (index)
    entries from ``init`` (F, D), the others from ``base`` (F, D); ``limits`` (D, 2). The
    energy is the frames' mean photometric term plus the joint-limit hinge and ``w_anchor``
    times the squared steps between consecutive frames' angles, the first from ``anchor`` (D,),
    the frame before them (with F = 1: an anchor to the previous frame; beyond, smoothness).
    Root coordinates (named root_*) take their own step sizes."""
    F = len(views)
    q0 = base.clone()
    dev = init.device
    is_root = torch.tensor([n.startswith("root_r") for n in rig.dof_names], device=dev)[tracked]
    is_trans = torch.tensor([n.startswith("root_t") for n in rig.dof_names], device=dev)[tracked]
    values = init[:, tracked].detach()
    scale = torch.where(is_trans, torch.full_like(values[0], body / 4),
                        torch.where(is_root, torch.full_like(values[0], 0.5), torch.ones_like(values[0])))
    # one Adam group, the parameters pre-scaled: step sizes lr x scale per coordinate
    z = (values / scale).clone().requires_grad_()
    lo, hi = limits[tracked, 0], limits[tracked, 1]
    finite = torch.isfinite(lo) & torch.isfinite(hi)
    angles = ~(is_trans | is_root)

    def loss():
        v = z * scale  # (F, Dt)
        q = q0.index_copy(1, tracked, v)
        motions = rig.frames(q) @ inv_reference  # (F, B, 4, 4)
        total = 0.0
        for f in range(F):
            posed = rigged.posed(motions[f]).to(dtype=views[f].images.dtype)
            r = render_splats(posed, views[f].K, views[f].R, views[f].t, views[f].size, views[f].background,
                              extras=False)
            total = total + photometric(r, views[f], s.w_mask) / F
        hinge = torch.where(finite, torch.relu(lo - v) ** 2 + torch.relu(v - hi) ** 2, torch.zeros_like(v))
        total = total + s.w_limits * hinge.sum() / F
        if anchor is not None and s.w_anchor > 0:
            chain = torch.cat([anchor[tracked][None], v])
            total = total + s.w_anchor * ((chain[1:] - chain[:-1]) ** 2 * angles).sum() / F
        return total

    history = adam([{"params": [z], "lr": s.lr}], s.track_iters, loss, 0.1 * s.lr, s.tol, s.patience, on_iter)
    return q0.index_copy(1, tracked, (z * scale).detach()), history

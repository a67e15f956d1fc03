"""The energy terms of BioMTBee's template fit (eqs. 3-5), as pure functions of tensors.

Each returns a scalar; a caller weights and sums them. Conventions:

- keypoints (..., K, 3) in world units, weights (..., K) >= 0 (0 where missing; NaN targets
  with weight 0 are ignored);
- silhouettes, masks (..., H, W) in 0..1; images (..., H, W, 3) in 0..1;
- beta (B, 3) per-bone scales; theta (..., B, 3) axis-angle; limits (B, 3, 2) (lower, upper).
"""

from __future__ import annotations

import torch


def keypoint_l1(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """E_kp: visibility-weighted L1 distance sum_k w_k |p_k - y_k|_1 / sum_k w_k, divided by
    ``scale`` (a body length, so that the term has no unit)."""
    w = weight.to(pred.dtype)
    diff = torch.where(w[..., None] > 0, pred - torch.nan_to_num(target), torch.zeros_like(pred))
    return (w * diff.abs().sum(-1)).sum() / (w.sum().clamp(min=1e-12) * scale)


def silhouette_l2(silhouette: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """E_mask: squared difference of rendered and observed silhouettes summed over pixels and
    views, divided by the observed silhouette area (so that it does not shrink with the
    animal's share of the image: a mesh one mask off scores about 1). ``weight`` (..., 1, 1)
    or broadcastable switches views/frames off (0)."""
    err = (silhouette - mask) ** 2
    w = torch.ones_like(err) if weight is None else torch.broadcast_to(weight.to(err.dtype), err.shape)
    return (w * err).sum() / (w * mask).sum().clamp(min=1.0)


def rgb_l1(rgb: torch.Tensor, image: torch.Tensor, silhouette: torch.Tensor,
           weight: torch.Tensor | None = None) -> torch.Tensor:
    """E_rgb: L1 colour error weighted by the rendered silhouette,
    sum_p S_p |I_p - R_p|_1 / sum_p S_p (per channel mean)."""
    s = silhouette if weight is None else silhouette * weight.to(silhouette.dtype)
    return (s[..., None] * (rgb - image).abs()).sum() / (3 * s.sum().clamp(min=1e-12))


def symmetry(beta: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
    """E_sym: sum over bilateral bone pairs (P, 2) of |beta_left - beta_right|^2."""
    if pairs.numel() == 0:
        return beta.sum() * 0
    return ((beta[pairs[:, 0]] - beta[pairs[:, 1]]) ** 2).sum()


def limit_hinge(values: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Elementwise squared hinge of ``values`` outside [lo, hi]: 0 inside, and 0 where either
    limit is not finite (an unlimited coordinate)."""
    h = torch.relu(lo - values) ** 2 + torch.relu(values - hi) ** 2
    return torch.where(torch.isfinite(lo) & torch.isfinite(hi), h, torch.zeros_like(h))


def joint_limits(theta: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """E_kine: squared hinge of each joint-angle component outside its limits, summed over
    bones and axes, averaged over leading (frame) dims."""
    return limit_hinge(theta, limits[..., 0], limits[..., 1]).sum((-1, -2)).mean()


def temporal(theta: torch.Tensor, previous: torch.Tensor | None = None) -> torch.Tensor:
    """E_temp: sum of squared differences of consecutive theta. theta (T, B, 3); with
    ``previous`` (B, 3), the frame before theta[0] (held fixed) counts too."""
    seq = theta if previous is None else torch.cat([previous[None], theta])
    if len(seq) < 2:
        return theta.sum() * 0
    return ((seq[1:] - seq[:-1]) ** 2).sum() / (len(seq) - 1)


def geman_mcclure(r2: torch.Tensor, sigma: float) -> torch.Tensor:
    """The Geman-McClure robust kernel of squared residuals: r2 / (r2 + sigma^2), in [0, 1)."""
    return r2 / (r2 + sigma ** 2)


def point_to_surface(points: torch.Tensor, nearest: torch.Tensor, normals: torch.Tensor, sigma: float,
                     tangent: float = 0.1, weight: torch.Tensor | None = None) -> torch.Tensor:
    """E_data, one direction: robust mean distance of points (P, 3) to their nearest surface
    samples (P, 3) with unit normals (P, 3): point-to-plane along the normal plus ``tangent``
    times the squared residual across it, through :func:`geman_mcclure` (``sigma`` in world
    units). ``weight`` (P,) >= 0, e.g. 0 where the normals disagree."""
    r = points - nearest
    along = (r * normals).sum(-1)
    across = (r * r).sum(-1) - along ** 2
    rho = geman_mcclure(along ** 2 + tangent * across.clamp(min=0), sigma)
    if weight is None:
        return rho.mean()
    return (weight * rho).sum() / weight.sum().clamp(min=1e-12)


def mahalanobis(x: torch.Tensor, mean: torch.Tensor, precision: torch.Tensor) -> torch.Tensor:
    """E_pose / E_shape (cattle SSM eqs. 5-6): (x - mu)^T P (x - mu) / D for x (D,) and a
    precision matrix P (D, D) (the inverse covariance), so that a draw from the prior scores 1."""
    d = x - mean
    return d @ precision @ d / d.numel()


def axis_rotation(theta: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    """E_rotate: sum of squared theta components (..., B, 3) where ``axes`` (B, 3) is true:
    rotations about those local axes (a spine's roll, a leg's abduction) cost."""
    return (theta ** 2 * axes.to(theta.dtype)).sum((-1, -2)).mean()

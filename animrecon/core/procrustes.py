"""Similarity alignment (Umeyama / Horn): find s, R, t with ``y ~ s R x + t``."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from animrecon.core.checks import check_shape
from animrecon.errors import ShapeError


@dataclass
class Similarity:
    """``y = scale * R @ x + t``; scale (...,), R (..., 3, 3), t (..., 3)."""

    scale: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """(..., N, 3) -> (..., N, 3)."""
        return self.scale[..., None, None] * x @ self.R.transpose(-1, -2) + self.t[..., None, :]


def umeyama(x: torch.Tensor, y: torch.Tensor, weights: torch.Tensor | None = None,
            with_scale: bool = True) -> Similarity:
    """Least-squares similarity from points x to y (Umeyama 1991), via roma.

    x, y: (..., N, 3). weights: (..., N) >= 0, optional. Points that are NaN in x or y get
    weight zero, so missing keypoints can be passed as they are. Needs 3 valid points.
    """
    n = check_shape("x", x, "... N 3")["N"]
    check_shape("y", y, f"... {n} 3")
    valid = torch.isfinite(x).all(-1) & torch.isfinite(y).all(-1)
    w = valid.to(x.dtype) if weights is None else weights * valid
    if (w > 0).sum(-1).min() < 3:
        raise ShapeError("umeyama: needs at least 3 valid (finite, weighted) point pairs")
    import roma  # lazily: it imports torch._dynamo (see core.rotations)

    x0 = torch.where(valid[..., None], x, torch.zeros_like(x))
    y0 = torch.where(valid[..., None], y, torch.zeros_like(y))
    if with_scale:
        R, t, s = roma.rigid_points_registration(x0, y0, weights=w, compute_scaling=True)
    else:
        R, t = roma.rigid_points_registration(x0, y0, weights=w)
        s = torch.ones(R.shape[:-2], dtype=R.dtype, device=R.device)
    return Similarity(s, R, t)

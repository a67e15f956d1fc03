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


def rest_pose(theta: torch.Tensor) -> torch.Tensor:
    """E_rest: the squared joint angles (rad^2) summed over bones and axes, averaged over leading
    (frame) dims: a weak pull to the rest pose that leaves the data's angles but settles those
    the data cannot tell (a leg segment's twist about its own axis), so that a fit started at
    any frame finds the same ones."""
    return (theta ** 2).sum((-1, -2)).mean()


def acceleration(x: torch.Tensor) -> torch.Tensor:
    """Smoothness of a trajectory x (T, ..., D): the mean over frames of the squared second
    difference |x_{t+1} - 2 x_t + x_{t-1}|^2 (0 for fewer than 3 frames; 0 for uniform motion)."""
    if len(x) < 3:
        return x.sum() * 0
    a = x[2:] - 2 * x[1:-1] + x[:-2]
    return (a * a).reshape(len(a), -1).sum(-1).mean()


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


# --- 4D-Animal's dense 2D cues (monocular fit). Image points are pixels (..., 2), x right and
# y down; ``scale`` (pixels) makes a term unitless, e.g. half the longer image side (the
# reference works in NDC, where that half is 1).


def chamfer_2d(points: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None,
               target_valid: torch.Tensor | None = None, scale: float = 1.0, margin: float = 0.0) -> torch.Tensor:
    """L_obj for one view: the two-way Chamfer distance of projected surface points (N, 2) and
    mask pixels (M, 2), squared distances / scale^2. The point side is a ``weight`` (N,)
    -weighted mean (4D-Animal: 1 for a visible point, 0.05 for a hidden one), the mask side a
    plain mean over ``target_valid`` (M,) (padding off). 0 when either side is empty.
    ``margin`` (pixels) is taken off each distance before it is squared (none below it): with
    0.5, a mask pixel is its square, not its centre. Without it the outline's vertices, which
    lie up to half a pixel outside the outermost pixel centres, are pulled in by that much,
    and a fit comes out small (measured: 6% of the PIG's area at 128 px, from the truth)."""
    w = torch.ones(points.shape[:-1], dtype=points.dtype, device=points.device) if weight is None else weight.to(points.dtype)
    ok = torch.ones(target.shape[:-1], dtype=torch.bool, device=target.device) if target_valid is None else target_valid
    if not bool(ok.any()) or points.shape[-2] == 0 or float(w.sum()) <= 0:
        return points.sum() * 0
    tgt = target[ok]
    d = torch.cdist(points / scale, tgt.to(points.dtype) / scale)  # (N, M'); squared after the min, not all of it
    gap = lambda x: torch.relu(x - margin / scale) ** 2  # noqa: E731
    to_mask = (w * gap(d.min(1).values)).sum() / w.sum()
    to_points = gap(d.min(0).values).mean()
    return to_mask + to_points


def part_chamfer(points: torch.Tensor, point_part: torch.Tensor, target: torch.Tensor, target_part: torch.Tensor,
                 weight: torch.Tensor | None = None, scale: float = 1.0, margin: float = 0.0) -> torch.Tensor:
    """L_part for one view: :func:`chamfer_2d` per part, between the projected vertices of a
    template region (``point_part`` (N,) labels) and the pixels sampled from that part's mask
    (``target_part`` (M,) labels; label 0 is background and ignored), averaged over the parts
    the masks show. A part the template lacks contributes nothing."""
    terms = []
    for p in torch.unique(target_part).tolist():
        sel = point_part == p
        if p == 0 or not bool(sel.any()):
            continue
        w = None if weight is None else weight[sel]
        terms.append(chamfer_2d(points[sel], target[target_part == p], w, scale=scale, margin=margin))
    return torch.stack(terms).mean() if terms else points.sum() * 0


def correspondence_l2(points: torch.Tensor, target: torch.Tensor, confidence: torch.Tensor, threshold: float = 0.5,
                      weight: torch.Tensor | None = None, scale: float = 1.0) -> torch.Tensor:
    """L_pix: mean distance / scale between each corresponding vertex's projection (N, 2) and
    its pixel (N, 2), over correspondences with ``confidence`` (N,) above ``threshold``
    (optionally ``weight``-ed (N,), e.g. 0 for a hidden vertex)."""
    w = (confidence > threshold).to(points.dtype)
    if weight is not None:
        w = w * weight.to(points.dtype)
    if float(w.sum()) <= 0:
        return points.sum() * 0
    d = torch.linalg.vector_norm((points - torch.nan_to_num(target.to(points.dtype))) / scale, dim=-1)
    return (w * d).sum() / w.sum()


def track_l2(proj_a: torch.Tensor, proj_b: torch.Tensor, visible_a: torch.Tensor, track_a: torch.Tensor,
             track_b: torch.Tensor, track_valid: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """L_time for one pair of frames a -> b: each track point at frame a (``track_a`` (N, 2))
    picks the visible vertex whose projection at a (``proj_a`` (V, 2), ``visible_a`` (V,)) is
    nearest; that vertex projected at b (``proj_b`` (V, 2)) is compared with the track at b
    (``track_b`` (N, 2)): mean distance / scale over ``track_valid`` (N,) (seen at both
    frames). The choice of vertex carries no gradient; the projection at b does."""
    ok = track_valid & visible_a.any()
    if not bool(ok.any()):
        return proj_b.sum() * 0
    with torch.no_grad():
        d = torch.cdist(track_a[ok].to(proj_a.dtype), proj_a)
        d = torch.where(visible_a[None], d, torch.full_like(d, torch.inf))
        nearest = d.argmin(1)
    return (torch.linalg.vector_norm(proj_b[nearest] - track_b[ok].to(proj_b.dtype), dim=-1) / scale).mean()


def laplacian(offsets: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Laplacian smoothness of per-vertex offsets (V, 3) over a mesh's undirected ``edges``
    (E, 2): mean over vertices with neighbours of |d_i - mean_{j~i} d_j|^2 (0 for a rigid
    shift of all vertices)."""
    V = offsets.shape[0]
    i = torch.cat([edges[:, 0], edges[:, 1]])
    j = torch.cat([edges[:, 1], edges[:, 0]])
    deg = torch.zeros(V, dtype=offsets.dtype, device=offsets.device).index_add(0, i, torch.ones_like(i, dtype=offsets.dtype))
    mean = torch.zeros_like(offsets).index_add(0, i, offsets[j]) / deg.clamp(min=1)[:, None]
    has = deg > 0
    return ((offsets - mean)[has] ** 2).sum(-1).mean() if bool(has.any()) else offsets.sum() * 0


def floor_contact(heights: torch.Tensor, tau: float = 1e-3) -> torch.Tensor:
    """L_floor: the animal rests on the floor. ``heights`` (T, N): each frame's vertices'
    heights above the floor plane; the mean over frames of the squared soft minimum
    -tau log sum exp(-h / tau), which is the lowest vertex's height to within tau log N
    below it: 0 when the lowest point touches the floor, and it grows whether the animal
    floats above it or sinks through it (a walking animal has a foot down in every frame)."""
    low = -tau * torch.logsumexp(-heights / tau, dim=-1)
    return (low ** 2).mean()

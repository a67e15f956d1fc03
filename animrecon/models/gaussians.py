"""2D Gaussian splats rigged to a kinematic tree (GHOST), no files.

- **Initialisation**: splats on the model's surface at the reference pose (area-weighted
  samples of the posed mesh, lying in its tangent plane, coloured by it), so no
  structure-from-motion is needed.
- **Reference fit** helpers: MCMC-style relocation (Kheradmand et al. 2024): splats whose
  opacity fell below a threshold are moved onto live ones drawn in proportion to opacity,
  and the opacity of the pair shared so the picture does not change.
- **Rigging** (GHOST A.2): blend weights ``softmax_b(-d(mu_k, segment_b) / tau)``, frozen.
- **Re-posing** (GHOST eqs. 2-3): means by linear blend skinning from the rig's rest frames
  (each splat's mean is first taken back to them through its blend at the reference pose, so
  a splat on the surface moves exactly as the mesh's LBS moves it; blending the motions from
  the reference pose instead drifts between bones); orientations by the weighted Markley
  average of the per-bone rotations from the reference: the unit eigenvector of
  ``sum_b w_kb q_kb q_kb^T`` with the largest eigenvalue (roma's
  ``symmatrix_to_projective_point`` of its negative, stable gradients); scales, opacities and
  colours fixed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from animrecon.models.skinning import segment_distances
from animrecon.render.splats import Splats


def markley_average(quats: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted average (..., 4) of unit quaternions (..., B, 4) wxyz with weights (..., B) >= 0
    (Markley et al. 2007): sign-invariant, exact for equal inputs. Returned with w >= 0."""
    import roma  # lazily: it imports torch._dynamo (see core.rotations)

    M = torch.einsum("...b,...bi,...bj->...ij", weights, quats, quats)
    q = roma.symmatrix_to_projective_point(-M)
    return torch.where(q[..., :1] < 0, -q, q)


def rig_weights(points: np.ndarray, heads: np.ndarray, tails: np.ndarray, tau: float,
                allowed: np.ndarray | None = None) -> np.ndarray:
    """(G, B) blend weights: softmax over bones of -distance to each bone segment / tau, over
    the ``allowed`` (G, B) bones only (e.g. those of each splat's body part; a splat with none
    allowed takes every bone)."""
    d = segment_distances(points, heads, tails)
    if allowed is not None:
        allowed = allowed | ~allowed.any(1, keepdims=True)
        d = np.where(allowed, d, np.inf)
    z = -(d - d.min(1, keepdims=True)) / tau
    w = np.exp(z)
    return w / w.sum(1, keepdims=True)


def nearest_in_part(points: np.ndarray, labels: np.ndarray, vertices: np.ndarray, vertex_parts: np.ndarray) -> np.ndarray:
    """For each point (G, 3) the index of the nearest vertex of its own part (``labels`` (G,)
    against ``vertex_parts`` (N,)); of any part where its part has no vertex."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(points), np.int64)
    for part in np.unique(labels):
        pick, own = labels == part, np.flatnonzero(vertex_parts == part)
        out[pick] = own[cKDTree(vertices[own]).query(points[pick])[1]] if len(own) else \
            cKDTree(vertices).query(points[pick])[1]
    return out


def surface_splats(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, count: int,
                   rng: np.random.Generator, opacity: float = 0.8) -> tuple[Splats, np.ndarray]:
    """``count`` splats on a mesh (float64 arrays): area-weighted samples in the faces' planes,
    sized so that together they cover the surface about twice, coloured by the vertices; and
    the face (count,) each lies on."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    f = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    means = (tri[f] * bary[..., None]).sum(1)
    normal = n[f] / np.maximum(np.linalg.norm(n[f], axis=1, keepdims=True), 1e-20)
    tu = tri[f, 1] - tri[f, 0]
    tu -= (tu * normal).sum(1, keepdims=True) * normal
    tu /= np.maximum(np.linalg.norm(tu, axis=1, keepdims=True), 1e-20)
    tv = np.cross(normal, tu)
    R = np.stack([tu, tv, normal], -1)
    radius = np.sqrt(2 * area.sum() / count / np.pi)  # discs of this radius cover the surface twice
    col = np.full((count, 3), 0.6) if colors is None else (colors[faces[f]] * bary[..., None]).sum(1)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return Splats(t(means), matrix_to_quat_wxyz(t(R)), t(np.full((count, 2), radius * 0.6)),
                  t(np.full(count, opacity)), t(np.clip(col, 0, 1))), f


def relocate(splats: Splats, dead: torch.Tensor, rng: torch.Generator, extra: tuple[torch.Tensor, ...] = ()) -> int:
    """Move the ``dead`` (G,) bool splats onto live ones drawn by opacity (in place, no grad):
    each takes its target's place, colour and orientation (and rows of the ``extra`` (G, ...)
    tensors), and both share the target's opacity as ``1 - sqrt(1 - o)`` (MCMC relocation, so
    their blend matches the one splat's). Returns how many moved."""
    n = int(dead.sum())
    live = torch.nonzero(~dead)[:, 0]
    if n == 0 or len(live) == 0:
        return 0
    with torch.no_grad():
        o = splats.opacities[live].clamp(min=1e-6)
        pick = live[torch.multinomial(o / o.sum(), n, replacement=True, generator=rng)]
        idx = torch.nonzero(dead)[:, 0]
        shared = 1 - torch.sqrt((1 - splats.opacities[pick]).clamp(min=0))
        for x in (splats.means, splats.quats, splats.scales, splats.colors, *extra):
            x[idx] = x[pick]
        splats.opacities[idx] = shared
        splats.opacities[pick] = shared
    return n


@dataclass
class RiggedSplats:
    """Reference splats (at the reference pose) and their frozen rigging: for each splat its
    ``k`` most influential bones (G, k), their renormalised weights (G, k), and its mean in
    the rig's rest frames (G, 3). ``inv_rest`` and ``inv_reference`` (B, 4, 4) are the
    inverses of the bones' rest and reference frames."""

    reference: Splats
    bones: torch.Tensor
    weights: torch.Tensor
    rest_means: torch.Tensor
    inv_rest: torch.Tensor
    inv_reference: torch.Tensor

    @classmethod
    def from_dense(cls, reference: Splats, weights: np.ndarray, frames: torch.Tensor, rest: torch.Tensor,
                   k: int = 4) -> "RiggedSplats":
        """Rig ``reference`` splats, seen with the bones at world ``frames`` (B, 4, 4), by
        dense ``weights`` (G, B); ``rest`` (B, 4, 4) are the frames the rig's skinning is
        relative to (a template's rest bones), so a splat on the surface moves as the mesh's
        linear blend skinning moves it."""
        W = torch.as_tensor(weights, dtype=reference.means.dtype, device=reference.means.device)
        vals, idx = W.topk(min(k, W.shape[1]), dim=1)
        vals = vals / vals.sum(1, keepdim=True)
        inv_rest = torch.linalg.inv(rest.to(W))
        A = _blend(frames.to(W) @ inv_rest, idx, vals)  # the reference's blended transforms (G, 4, 4)
        x = torch.cat([reference.means, torch.ones_like(reference.means[:, :1])], 1)
        rest_means = torch.linalg.solve(A, x[:, :, None])[:, :3, 0]
        return cls(reference, idx, vals, rest_means, inv_rest, torch.linalg.inv(frames.to(W)))

    def posed(self, frames: torch.Tensor) -> Splats:
        """The splats with the bones at world ``frames`` (B, 4, 4): means by linear blend
        skinning from the rest frames (GHOST eq. 2), orientations by the weighted Markley
        average of the bones' rotations from the reference (eq. 3)."""
        ref = self.reference
        W = self.weights.to(frames.dtype)
        A = _blend(frames @ self.inv_rest.to(frames), self.bones, W)
        means = (A[:, :3, :3] @ self.rest_means.to(frames)[:, :, None])[..., 0] + A[:, :3, 3]
        M = (frames @ self.inv_reference.to(frames))[self.bones, :3, :3]  # (G, k, 3, 3) rotations
        Rk = quat_wxyz_to_matrix(ref.quats / ref.quats.norm(dim=-1, keepdim=True)).to(frames)
        quats = markley_average(matrix_to_quat_wxyz(M @ Rk[:, None]), W)
        return Splats(means, quats, ref.scales, ref.opacities, ref.colors)


def _blend(motions: torch.Tensor, bones: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Per-splat blended transforms (G, 4, 4) of per-bone ``motions`` (B, 4, 4)."""
    return (weights[..., None, None] * motions[bones]).sum(1)

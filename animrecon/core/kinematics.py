"""Kinematic trees, forward kinematics and linear blend skinning (BioMTBee eq. 2).

Conventions:

- bones are in topological order: ``parents[b] < b``, the root first with parent -1;
- ``rest_transforms A_b`` (B, 4, 4) map bone b's local frame to world in the rest (bind) pose;
  the bone's joint is the frame's origin; its local axes are the frame's columns;
- ``theta_b`` (..., B, 3) is bone b's rotation relative to its rest orientation, axis-angle,
  in its own local frame (the root's theta is its rotation about its rest frame);
- ``beta_b`` (..., B, 3) scales bone b's geometry along its local axes about its joint; the
  offsets of b's children scale with it, so joints stay attached and scales do not compound
  down the chain.

Forward kinematics, with ``R0_b, o_b`` the rest rotation and offset of b in its parent's frame:

    G_b = G_parent(b) [R0_b R(theta_b) | diag(beta_parent(b)) o_b]     (rigid bone frame)
    T_b = G_b diag(beta_b, 1)                                            (bone transform)

and skinning, with global similarity scale ``s`` (3, along the model's axes), rotation ``phi``
and translation ``gamma``:

    V_i = R(phi) (s * (sum_b W_ib T_b A_b^-1 [Vbar_i; 1])_{1:3}) + gamma

(``s`` is applied in the model frame, before ``R(phi)``, so an anisotropic ``s`` scales the
animal's length, width and height whatever its heading; for a scalar ``s`` this is eq. 2.)
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from animrecon.core.checks import check_shape
from animrecon.core.rotations import rotvec_to_matrix
from animrecon.errors import ShapeError


def tree_levels(parents: Sequence[int] | torch.Tensor) -> list[torch.Tensor]:
    """Group bones by depth: ``[root indices, depth-1 indices, ...]`` (long tensors).

    Raises ShapeError unless parents are in topological order with a single root first.
    """
    p = [int(x) for x in (parents.tolist() if isinstance(parents, torch.Tensor) else parents)]
    if not p or p[0] != -1:
        raise ShapeError("parents: the first bone must be the root (parent -1)")
    depth = [0] * len(p)
    for b, par in enumerate(p[1:], start=1):
        if not 0 <= par < b:
            raise ShapeError(f"parents: bone {b} has parent {par}; expected 0 <= parent < {b} "
                             "(topological order, one root)")
        depth[b] = depth[par] + 1
    levels = [[] for _ in range(max(depth) + 1)]
    for b, d in enumerate(depth):
        levels[d].append(b)
    return [torch.tensor(lv, dtype=torch.long) for lv in levels]


def children_of(parents: Sequence[int]) -> list[list[int]]:
    """Child bone indices of each bone."""
    kids: list[list[int]] = [[] for _ in parents]
    for b, par in enumerate(parents):
        if par >= 0:
            kids[int(par)].append(b)
    return kids


def rest_local(rest_transforms: torch.Tensor, parents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rest rotation R0 (B, 3, 3) and offset o (B, 3) of each bone in its parent's frame."""
    A = rest_transforms
    par = parents.clamp(min=0)
    RA, tA = A[..., :3, :3], A[..., :3, 3]
    Rp, tp = RA[par], tA[par]
    R0 = Rp.transpose(-1, -2) @ RA
    o = ((tA - tp)[..., None, :] @ Rp)[..., 0, :]
    root = parents < 0
    R0 = torch.where(root[:, None, None], RA, R0)
    o = torch.where(root[:, None], tA, o)
    return R0, o


def ancestor_jumps(parents: Sequence[int] | torch.Tensor) -> list[torch.Tensor]:
    """Pointer tables (B + 1,) long for :func:`forward_kinematics`: table k holds each bone's
    ancestor 2^k generations up (B, an identity sentinel, past the root; the sentinel points at
    itself), as many tables as doubling needs to reach the root from the deepest bone
    (ceil(log2(depth levels))). Validates ``parents`` as :func:`tree_levels` does."""
    depth = len(tree_levels(parents))
    p = [int(x) for x in (parents.tolist() if isinstance(parents, torch.Tensor) else parents)]
    B = len(p)
    ptr = torch.tensor([q if q >= 0 else B for q in p] + [B], dtype=torch.long)
    tables = []
    while 2 ** len(tables) < depth:
        tables.append(ptr)
        ptr = ptr[ptr]
    return tables


def forward_kinematics(theta: torch.Tensor, rest_transforms: torch.Tensor, parents: torch.Tensor,
                       beta: torch.Tensor | None = None,
                       jumps: list[torch.Tensor] | None = None) -> torch.Tensor:
    """Bone transforms ``T_b`` (..., B, 4, 4) from theta (..., B, 3) and beta (..., B, 3).

    rest_transforms (B, 4, 4), parents (B,) long; ``jumps`` from :func:`ancestor_jumps`
    (computed when not given). The chain products are formed by pointer jumping: each round
    composes every bone's partial product with its ancestor's, so a tree of depth d costs
    log2(d) batched matrix products, not d.
    """
    B = check_shape("rest_transforms", rest_transforms, "B 4 4")["B"]
    check_shape("theta", theta, f"... {B} 3")
    if beta is not None:
        check_shape("beta", beta, f"... {B} 3")
    jumps = ancestor_jumps(parents) if jumps is None else jumps
    Rloc, off = joint_locals(theta, rest_transforms, parents, beta)
    shape = theta.shape if beta is None else torch.broadcast_shapes(theta.shape, beta.shape)
    local = homogeneous(Rloc.expand(shape + (3,)), off.expand(shape))  # bone in its parent's frame
    eye = torch.eye(4, dtype=local.dtype, device=local.device).expand(shape[:-2] + (1, 4, 4))
    G = torch.cat([local, eye], dim=-3)  # (..., B + 1, 4, 4): the sentinel last
    for ptr in jumps:
        G = G[..., ptr.to(theta.device), :, :] @ G
    G = G[..., :B, :, :]
    if beta is None:
        return G
    return homogeneous(G[..., :3, :3] * beta[..., None, :], G[..., :3, 3])  # R diag(beta): scale the columns


def joint_locals(theta: torch.Tensor, rest_transforms: torch.Tensor, parents: torch.Tensor,
                 beta: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Each bone's rigid frame in its parent's rigid frame: rotation ``R0_b R(theta_b)``
    (..., B, 3, 3) and offset ``diag(beta_parent(b)) o_b`` (..., B, 3) (the root's: in the model
    frame). ``G_b = G_parent(b) [R | offset]``; the bone's own scale ``beta_b`` is not in it
    (``T_b = G_b diag(beta_b)``), which is why a scene graph of these frames (glTF, USD) holds a
    bone's scale in a leaf of its own."""
    parents = parents.to(theta.device)
    R0, o = rest_local(rest_transforms.to(theta), parents)
    Rloc = R0 @ rotvec_to_matrix(theta)
    par = parents.clamp(min=0)
    off = o if beta is None else torch.where(parents[:, None] >= 0, beta[..., par, :] * o, o)
    return Rloc, off


def homogeneous(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """4x4 transforms (..., 4, 4) from rotations (..., 3, 3) and translations (..., 3)."""
    top = torch.cat([R, t[..., None]], dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def skinning_matrices(bone_transforms: torch.Tensor, rest_transforms: torch.Tensor) -> torch.Tensor:
    """``T_b A_b^-1`` (..., B, 4, 4): rest-pose world point -> posed world point, per bone."""
    A = rest_transforms.to(bone_transforms)
    RA, tA = A[..., :3, :3], A[..., :3, 3]
    A_inv = homogeneous(RA.transpose(-1, -2), -(RA.transpose(-1, -2) @ tA[..., None])[..., 0])
    return bone_transforms @ A_inv


def compute_weights(weights: torch.Tensor, max_entries: int = 2 ** 22) -> torch.Tensor:
    """Skinning weights (N, B) in the form that :func:`blend` multiplies fastest: dense when
    N x B is at most ``max_entries`` (on a CPU, torch's sparse product takes four to five times a
    dense one's time at a template's size, its backward as much), else as given."""
    if weights.layout == torch.strided or weights.shape[0] * weights.shape[1] > max_entries:
        return weights
    return weights.to_dense()


def blend(weights: torch.Tensor, per_bone: torch.Tensor) -> torch.Tensor:
    """``W @ X`` over the bone axis: weights (N, B) dense or sparse, per_bone (..., B, D) -> (..., N, D).

    Works bone-axis-first internally, so a ``per_bone`` that is a ``movedim`` view of a
    (B, ..., D) tensor needs no copy, and the result is such a view of an (N, ..., D) tensor.
    """
    first = per_bone.movedim(-2, 0)  # (B, ..., D)
    flat = first.reshape(first.shape[0], -1)
    w = weights.to(per_bone.dtype)
    out = w @ flat if weights.layout == torch.strided else torch.sparse.mm(w, flat)
    return out.reshape((weights.shape[0],) + first.shape[1:]).movedim(0, -2)


def linear_blend_skinning(rest_vertices: torch.Tensor, weights: torch.Tensor,
                          skin_mats: torch.Tensor) -> torch.Tensor:
    """Posed vertices (..., N, 3) from rest vertices (N, 3), weights W (N, B) (dense or
    sparse COO/CSR, rows summing to 1) and skinning matrices (..., B, 4, 4)."""
    N = check_shape("rest_vertices", rest_vertices, "N 3")["N"]
    B = check_shape("skin_mats", skin_mats, "... B 4 4")["B"]
    if tuple(weights.shape) != (N, B):
        raise ShapeError(f"weights: expected shape ({N}, {B}), got {tuple(weights.shape)}")
    batch = skin_mats.shape[:-3]
    per_bone = skin_mats[..., :3, :].reshape(batch + (B, 12))
    # vertex-first layout (N, ..., 3, 4): contiguous, so applying it to the vertices is cheap
    blended = blend(weights, per_bone).movedim(-2, 0).reshape((N,) + batch + (3, 4))
    v = rest_vertices.to(skin_mats).reshape((N,) + (1,) * len(batch) + (3, 1))
    posed = (blended[..., :3] @ v)[..., 0] + blended[..., 3]  # (N, ..., 3)
    return posed.movedim(0, -2)


def apply_similarity(points: torch.Tensor, scale: torch.Tensor | None, rotation: torch.Tensor | None,
                     translation: torch.Tensor | None) -> torch.Tensor:
    """``R(phi) (s * x) + gamma`` for points (..., N, 3), scale (..., 3) or (...,),
    rotation phi (..., 3) axis-angle, translation gamma (..., 3). None means identity."""
    x = points
    if scale is not None:
        s = scale if scale.shape[-1:] == (3,) else scale[..., None]
        x = x * s[..., None, :]
    if rotation is not None:
        x = x @ rotvec_to_matrix(rotation).transpose(-1, -2)
    if translation is not None:
        x = x + translation[..., None, :]
    return x


def lbs_reference(rest_vertices: np.ndarray, weights: np.ndarray, skin_mats: np.ndarray) -> np.ndarray:
    """Slow per-vertex loop of eq. 2 (no global similarity), for tests: (N, 3), dense
    (N, B), (B, 4, 4) -> (N, 3), float64."""
    out = np.zeros((len(rest_vertices), 3))
    for i, v in enumerate(np.asarray(rest_vertices, dtype=np.float64)):
        vh = np.append(v, 1.0)
        acc = np.zeros(4)
        for b in np.flatnonzero(weights[i]):
            acc += weights[i, b] * (skin_mats[b] @ vh)
        out[i] = acc[:3]
    return out

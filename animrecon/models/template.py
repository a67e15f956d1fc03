"""The skinned, articulated template: data plus a pure ``forward(params) -> Output``.

The template holds constants only (rest mesh, skeleton, weights, keypoint map, limits,
symmetry, parts, colours); whoever optimises owns the parameters and passes them in
(:class:`PoseParams`). See :mod:`animrecon.core.kinematics` for the conventions.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np
import torch

from animrecon.core.checks import check_shape
from animrecon.core.kinematics import (
    ancestor_jumps,
    apply_similarity,
    blend,
    compute_weights,
    forward_kinematics,
    linear_blend_skinning,
    skinning_matrices,
)
from animrecon.errors import ShapeError


@dataclass
class PoseParams:
    """Template parameters; None means rest/identity.

    theta (..., B, 3) axis-angle per bone; beta (..., B, 3) per-bone scale; scale (..., 3)
    global scale; rotation (..., 3) global axis-angle phi; translation (..., 3) gamma;
    offsets (N, 3) per-vertex displacements of the rest surface, skinned with it.
    """

    theta: torch.Tensor
    beta: torch.Tensor | None = None
    scale: torch.Tensor | None = None
    rotation: torch.Tensor | None = None
    translation: torch.Tensor | None = None
    offsets: torch.Tensor | None = None


@dataclass
class Poses:
    """The pose a fitter optimises, for F frames or one: theta (..., B, 3) axis-angle per bone,
    rotation (..., 3) and translation (..., 3) of the whole (the template's global
    similarity, its scale aside). :meth:`params` adds an individual's shape for
    :meth:`Template.forward`. The one pose container of the multi-view fit (frames
    batched) and of the point fit (one)."""

    theta: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor

    def params(self, beta: torch.Tensor | None = None, scale: torch.Tensor | None = None,
               free: torch.Tensor | None = None, offsets: torch.Tensor | None = None) -> PoseParams:
        """The template's parameters of this pose with per-bone scales ``beta``, global
        ``scale`` and vertex ``offsets``; theta masked by ``free`` (the template's free axes)
        when given."""
        theta = self.theta if free is None else self.theta * free
        return PoseParams(theta, beta, scale, self.rotation, self.translation, offsets)

    def select(self, index) -> "Poses":
        """Frames ``index`` (a list, or a slice) of a batched pose."""
        return Poses(self.theta[index], self.rotation[index], self.translation[index])

    def frame(self, i: int) -> "Poses":
        """Frame ``i``, keeping a frame axis of length one."""
        return self.select(slice(i, i + 1))

    def detach(self) -> "Poses":
        return Poses(*(x.detach().clone() for x in self.tensors()))

    def leaf(self) -> "Poses":
        """Detached copies that require grad: what an optimiser steps."""
        return Poses(*(x.detach().clone().requires_grad_() for x in self.tensors()))

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.theta, self.rotation, self.translation

    @staticmethod
    def cat(poses: list["Poses"]) -> "Poses":
        """Batched poses joined along the frame axis."""
        return Poses(*(torch.cat(parts) for parts in zip(*(p.tensors() for p in poses))))


@dataclass
class Output:
    """vertices (..., N, 3), joints (..., B, 3), keypoints (..., K, 3), bone_transforms
    (..., B, 4, 4) (before the global similarity)."""

    vertices: torch.Tensor
    joints: torch.Tensor
    keypoints: torch.Tensor
    bone_transforms: torch.Tensor


@dataclass
class Template:
    """A skinned template. Sparse matrices are torch sparse COO tensors.

    vertices (N, 3), faces (F, 3) long, parents (B,) long, rest_transforms (B, 4, 4),
    weights W (N, B) sparse, keypoint_map M (K, N) sparse, joint_limits (B, 3, 2) radians,
    locked_axes (B, 3) bool, bone_pairs (P, 2) long (left, right), mirror (N,) long,
    part_labels (N,) long, vertex_colors (N, 3) in 0..1.
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    bone_names: list[str]
    parents: torch.Tensor
    rest_transforms: torch.Tensor
    weights: torch.Tensor
    keypoint_names: list[str]
    keypoint_map: torch.Tensor
    joint_limits: torch.Tensor
    locked_axes: torch.Tensor
    bone_pairs: torch.Tensor
    mirror: torch.Tensor
    part_labels: torch.Tensor
    part_names: list[str]
    vertex_colors: torch.Tensor
    units: str = "m"
    _jumps: list[torch.Tensor] = field(default_factory=list, repr=False, compare=False)
    _skin: torch.Tensor | None = field(default=None, repr=False, compare=False)  # weights as blend takes them

    def __post_init__(self) -> None:
        N = check_shape("vertices", self.vertices, "N 3")["N"]
        B = check_shape("rest_transforms", self.rest_transforms, "B 4 4")["B"]
        check_shape("faces", self.faces, "F 3")
        if len(self.bone_names) != B or self.parents.shape != (B,):
            raise ShapeError(f"template: {B} rest transforms but {len(self.bone_names)} bone names "
                             f"and parents of shape {tuple(self.parents.shape)}")
        if tuple(self.weights.shape) != (N, B):
            raise ShapeError(f"weights: expected shape ({N}, {B}), got {tuple(self.weights.shape)}")
        K = len(self.keypoint_names)
        if tuple(self.keypoint_map.shape) != (K, N):
            raise ShapeError(f"keypoint_map: expected shape ({K}, {N}), got {tuple(self.keypoint_map.shape)}")
        check_shape("joint_limits", self.joint_limits, f"{B} 3 2")
        check_shape("locked_axes", self.locked_axes, f"{B} 3")
        check_shape("bone_pairs", self.bone_pairs, "P 2")
        if self.mirror.shape != (N,) or self.part_labels.shape != (N,):
            raise ShapeError(f"mirror and part_labels: expected shape ({N},)")
        check_shape("vertex_colors", self.vertex_colors, f"{N} 3")
        if self.faces.numel() and (self.faces.min() < 0 or self.faces.max() >= N):
            raise ShapeError(f"faces: vertex indices must lie in [0, {N})")
        self._jumps = ancestor_jumps(self.parents)
        self._skin = compute_weights(self.weights)

    @property
    def num_bones(self) -> int:
        return len(self.bone_names)

    @property
    def free_axes(self) -> torch.Tensor:
        """(B, 3) bool: the joint axes a pose may turn (not locked; the root's turn is the
        global rotation, so none of its own)."""
        free = ~self.locked_axes.to(torch.bool)
        free[self.parents < 0] = False
        return free

    @property
    def num_vertices(self) -> int:
        return self.vertices.shape[0]

    def rest_params(self, *batch: int) -> PoseParams:
        """Zero pose, unit scales, identity similarity, with the given batch shape."""
        like = dict(dtype=self.vertices.dtype, device=self.vertices.device)
        return PoseParams(theta=torch.zeros(*batch, self.num_bones, 3, **like),
                          beta=torch.ones(*batch, self.num_bones, 3, **like),
                          scale=torch.ones(*batch, 3, **like),
                          rotation=torch.zeros(*batch, 3, **like),
                          translation=torch.zeros(*batch, 3, **like))

    def reshaped(self, vertices: torch.Tensor, joints: torch.Tensor, weights: torch.Tensor | None = None) -> "Template":
        """The same rig with another individual's rest mesh (N, 3) and joint positions (B, 3)
        (bind frames keep their orientation), and optionally other skinning weights (N, B).
        Differentiable in ``vertices`` and ``joints``."""
        R = self.rest_transforms[:, :3, :3].to(joints.dtype)
        top = torch.cat([R, joints[:, :, None]], -1)
        rest = torch.cat([top, self.rest_transforms[:, 3:].to(joints.dtype)], 1)
        return replace(self, vertices=vertices, rest_transforms=rest,
                       weights=self.weights if weights is None else weights)

    def forward(self, params: PoseParams) -> Output:
        """Pose the template (BioMTBee eq. 2); batch dims follow ``params.theta``."""
        T = forward_kinematics(params.theta, self.rest_transforms, self.parents, params.beta,
                               jumps=self._jumps)
        skin = skinning_matrices(T, self.rest_transforms)
        rest = self.vertices if params.offsets is None else self.vertices + params.offsets
        v = linear_blend_skinning(rest, self._skin, skin)
        joints = T[..., :3, 3]
        v, joints = (apply_similarity(x, params.scale, params.rotation, params.translation)
                     for x in (v, joints))
        keypoints = apply_keypoint_map(self.keypoint_map, v)
        return Output(vertices=v, joints=joints, keypoints=keypoints, bone_transforms=T)

    __call__ = forward

    def row_weights(self, rows: torch.Tensor) -> torch.Tensor:
        """The skinning weights of vertices ``rows`` (R,) long: (R, B), for :meth:`forward_rows`."""
        return torch.index_select(self._skin, 0, rows.to(self.vertices.device))

    def forward_rows(self, params: PoseParams, rows: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """The posed vertices ``rows`` (..., R, 3) only, their weights from :meth:`row_weights`:
        what :meth:`forward` gives for those vertices, at the cost of R of them (an optimiser
        that compares a few thousand vertices of a fine mesh need not skin all of them)."""
        T = forward_kinematics(params.theta, self.rest_transforms, self.parents, params.beta,
                               jumps=self._jumps)
        rest = self.vertices[rows] if params.offsets is None else self.vertices[rows] + params.offsets[rows]
        v = linear_blend_skinning(rest, weights, skinning_matrices(T, self.rest_transforms))
        return apply_similarity(v, params.scale, params.rotation, params.translation)

    def to(self, device=None, dtype=None) -> "Template":
        """A copy with float tensors cast to ``dtype`` and everything moved to ``device``."""
        changes = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                cast = dtype if (dtype is not None and value.is_floating_point()) else None
                changes[f.name] = value.to(device=device, dtype=cast)
        changes.pop("_jumps", None)
        changes.pop("_skin", None)
        return replace(self, **changes)


def apply_keypoint_map(keypoint_map: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """``M V``: keypoint_map (K, N) sparse or dense, vertices (..., N, 3) -> (..., K, 3)."""
    return blend(keypoint_map, vertices)


def sparse_from_coo(rows, cols, values, shape, dtype=torch.float32) -> torch.Tensor:
    """A coalesced sparse COO tensor from index and value arrays."""
    idx = torch.stack([torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(cols, dtype=torch.long)])
    return torch.sparse_coo_tensor(idx, torch.as_tensor(values, dtype=dtype), shape,
                                   check_invariants=True).coalesce()


def sparse_from_dense(W, dtype=torch.float32, eps: float = 1e-6) -> torch.Tensor:
    """Sparse (N, B) weights from a dense array, entries below ``eps`` dropped and each row
    renormalised to sum to 1."""
    W = np.asarray(W, dtype=np.float64)
    r, c = np.nonzero(W > eps)
    w = W[r, c] / np.bincount(r, weights=W[r, c], minlength=len(W))[r]
    return sparse_from_coo(r, c, w, W.shape, dtype)


def rigid_keypoint_segments(template: Template, samples: int = 32, tolerance: float = 0.002,
                            seed: int = 0) -> list[tuple[int, int]]:
    """Keypoint pairs whose distance stays constant (within ``tolerance``, relative) over random
    poses inside the joint limits, reduced to a spanning forest (shortest pairs first; equal
    lengths, as of a left/right pair, by index): the segments whose lengths a triangulation may
    share across frames."""
    import numpy as np
    from scipy.sparse.csgraph import minimum_spanning_tree

    g = torch.Generator().manual_seed(seed)
    lo, hi = template.joint_limits[..., 0].double(), template.joint_limits[..., 1].double()
    u = torch.rand(samples, *lo.shape, generator=g, dtype=torch.float64)
    theta = lo + u * (hi - lo)
    theta[:, 0] = 0
    kp = template.to(dtype=torch.float64)(PoseParams(theta=theta)).keypoints  # (S, K, 3)
    d = torch.cdist(kp, kp, compute_mode="donot_use_mm_for_euclid_dist")  # (S, K, K)
    mean, spread = d.mean(0), d.std(0)
    rigid = (spread <= tolerance * mean) & (mean > 0)
    weights = torch.where(rigid, mean, torch.zeros_like(mean)).numpy()
    # to 1e-9 of the longest: a left/right pair ties exactly, and the tie goes by index, not by
    # the last bits of the forward kinematics (which change with the order of its products)
    top = weights.max(initial=0.0)
    if top > 0:
        weights = np.round(weights / top, 9) * top
    tree = minimum_spanning_tree(np.triu(weights)).tocoo()
    return sorted((int(min(a, b)), int(max(a, b))) for a, b in zip(tree.row, tree.col))

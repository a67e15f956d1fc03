"""Kinematic rigs behind one interface, for Gaussians (or anything) that follow bones.

A rig has tracked coordinates ``q`` (D,) with names and limits, and gives each bone's world
frame (..., B, 4, 4) for a ``q``: :class:`TemplateRig` for animrecon's skinned templates (the
root's rotation and translation, then the free axes of every joint's axis-angle theta),
:class:`MJCFRig` for MuJoCo models (:mod:`animrecon.models.mjcf`; its bodies are the bones).
Bone segments (head at the bone's origin, tail at its children's, or onwards for a leaf) are
what rigging weights are measured against.
"""

from __future__ import annotations

import numpy as np
import torch

from animrecon.core.kinematics import forward_kinematics, homogeneous
from animrecon.core.rotations import rotvec_to_matrix
from animrecon.errors import AnimreconError


def segments_from_frames(frames: torch.Tensor, parents: np.ndarray, min_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Bone segments (heads, tails) (B, 3): head at each frame's origin, tail at its children's
    mean origin; a leaf continues its parent's direction for half its parent's length (at least
    ``min_length``)."""
    heads = frames[:, :3, 3].detach().double().cpu().numpy()
    tails = heads.copy()
    for b in range(len(heads)):
        kids = np.flatnonzero(parents == b)
        if len(kids):
            tails[b] = heads[kids].mean(0)
        elif parents[b] >= 0:
            d = heads[b] - heads[parents[b]]
            n = np.linalg.norm(d)
            tails[b] = heads[b] + (d / n * max(0.5 * n, min_length) if n > 0 else [min_length, 0, 0])
        if np.linalg.norm(tails[b] - heads[b]) < min_length:  # keep every segment a segment
            tails[b] = heads[b] + frames[b, :3, 0].detach().double().cpu().numpy() * min_length
    return heads, tails


def template_coordinate_names(bone_names: list[str]) -> list[str]:
    """Every coordinate of a template pose: root rotation and translation, then each bone's
    theta axes (``BONE_x/y/z``); a rig tracks the free ones."""
    axes = "xyz"
    return [f"root_r{a}" for a in axes] + [f"root_t{a}" for a in axes] + [f"{b}_{a}" for b in bone_names for a in axes]


def template_angular(names: list[str]) -> np.ndarray:
    """(D,) bool: which template coordinates are angles (all but the root translation)."""
    return np.array([not n.startswith("root_t") for n in names])


class TemplateRig:
    """A skinned template's tree: q = [root rotation (3), root translation (3), theta's free
    axes]; the individual's bone and global scales are fixed (from a fit)."""

    def __init__(self, template, beta: torch.Tensor | None = None, scale: torch.Tensor | None = None):
        self.template = template
        like = dict(dtype=template.vertices.dtype, device=template.vertices.device)
        B = template.num_bones
        self.beta = torch.ones(B, 3, **like) if beta is None else beta.to(**like)
        self.scale = torch.ones(3, **like) if scale is None else scale.to(**like)
        self.free = free = template.free_axes.cpu()
        self.index = torch.nonzero(free.reshape(-1))[:, 0]
        every = template_coordinate_names(template.bone_names)
        self.dof_names = every[:6] + [every[6 + i] for i in self.index.tolist()]
        self.parents = template.parents.cpu().numpy()
        self.bone_names = list(template.bone_names)

    @property
    def num_bones(self) -> int:
        return self.template.num_bones

    def angular(self) -> np.ndarray:
        """(D,) bool: which coordinates are angles (all but the root translation)."""
        return template_angular(self.dof_names)

    def limits(self) -> np.ndarray:
        lim = self.template.joint_limits.detach().double().cpu().numpy().reshape(-1, 2)[self.index.numpy()]
        return np.concatenate([np.full((6, 2), [-np.inf, np.inf]), lim])

    def coordinates(self, theta, rotation, translation) -> torch.Tensor:
        """q (..., D) of a pose: theta (..., B, 3), rotation (..., 3), translation (..., 3)."""
        th = torch.as_tensor(theta, **self._like())
        flat = th.reshape(*th.shape[:-2], -1)[..., self.index.to(th.device)]
        return torch.cat([torch.as_tensor(rotation, **self._like()), torch.as_tensor(translation, **self._like()), flat],
                         -1)

    def pose(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(theta (..., B, 3), rotation (..., 3), translation (..., 3)) of coordinates q."""
        B = self.num_bones
        flat = torch.zeros(*q.shape[:-1], 3 * B, dtype=q.dtype, device=q.device)
        flat = flat.index_copy(-1, self.index.to(q.device), q[..., 6:])
        return flat.reshape(*q.shape[:-1], B, 3), q[..., :3], q[..., 3:6]

    def _like(self):
        return dict(dtype=self.template.vertices.dtype, device=self.template.vertices.device)

    def frames(self, q: torch.Tensor) -> torch.Tensor:
        """World bone frames (..., B, 4, 4): the template's bone transforms under theta with the
        individual's scales, then the global similarity (scale, rotation, translation)."""
        theta, rot, trans = self.pose(q)
        t = self.template
        T = forward_kinematics(theta, t.rest_transforms.to(q), t.parents, self.beta.to(q), jumps=t._jumps)
        S = rotvec_to_matrix(rot) * self.scale.to(q)  # R diag(s)
        R = S[..., None, :, :] @ T[..., :3, :3]
        p = (S[..., None, :, :] @ T[..., :3, 3:])[..., 0] + trans[..., None, :]
        return homogeneous(R, p)

    def segments(self, q: torch.Tensor, min_length: float) -> tuple[np.ndarray, np.ndarray]:
        return segments_from_frames(self.frames(q), self.parents, min_length)

    def rest_frames(self) -> torch.Tensor:
        """The frames (B, 4, 4) the template's skinning is relative to: its rest bones."""
        return self.template.rest_transforms


class MJCFRig:
    """A MuJoCo model's bodies (the world excluded) as bones; q its tracked coordinates."""

    def __init__(self, model):
        self.model = model
        self.dof_names = model.dof_names
        self.parents = np.asarray(model.parents[1:]) - 1  # world children become roots (-1)
        self.bone_names = list(model.body_names[1:])

    @property
    def num_bones(self) -> int:
        return len(self.bone_names)

    def limits(self) -> np.ndarray:
        return self.model.limits()

    def angular(self) -> np.ndarray:
        """(D,) bool: hinges are angles, slides lengths."""
        from animrecon.models.mjcf import HINGE

        return self.model.jnt_type[self.model.tracked] == HINGE

    def frames(self, q: torch.Tensor) -> torch.Tensor:
        return self._frames(self.model.expand(q))

    def _frames(self, qpos: torch.Tensor) -> torch.Tensor:
        p, R = self.model.forward(qpos)
        return homogeneous(R[..., 1:, :, :], p[..., 1:, :])

    def rest_frames(self) -> torch.Tensor:
        """The bodies' frames (B, 4, 4) at ``qpos0``."""
        return self._frames(torch.as_tensor(self.model.qpos0, dtype=torch.float64))

    def surface(self, q: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The model's visible geoms posed at q: world vertices (N, 3), faces (F, 3), the bone
        of each vertex (N,) (a body index less the world) and colours (N, 3)."""
        skin = self.model.skin
        if skin is None:
            raise AnimreconError(f"{self.model.source}: the model has no visible geom to put splats on")
        F = self.frames(q).detach().double().cpu().numpy()[skin.body - 1]  # (N, 4, 4)
        V = (F[:, :3, :3] @ skin.vertices[:, :, None])[..., 0] + F[:, :3, 3]
        return V, skin.faces, skin.body - 1, skin.colors

    def segments(self, q: torch.Tensor, min_length: float) -> tuple[np.ndarray, np.ndarray]:
        return segments_from_frames(self.frames(q), self.parents, min_length)

"""Kinematic models from MuJoCo MJCF files: forward kinematics in torch, from the compiled model.

``mujoco`` compiles the file (includes, defaults, frames, ``<replicate>``...); what forward
kinematics needs is read from the compiled ``MjModel``: each body's parent, position and
orientation in its parent, its joints (hinge, slide, ball, free) with their anchors and axes in
the body frame, ``qpos0``, joint ranges, and the active joint equalities
(``q1 - q1_0 = c0 + c1 d + c2 d^2 + c3 d^3 + c4 d^4`` with ``d = q2 - q2_0``; no ``q2``: q1 held).
:meth:`MJCFModel.forward` repeats ``mj_kinematics`` exactly (hinge and slide act by
``qpos - qpos0``, a ball by its quaternion, a free joint sets the body's world pose), batched
over bodies of equal depth and any leading batch dims, differentiable in the joint values.

The tracked coordinates are a subset of the joints (:meth:`MJCFModel.select`): the others
are held at ``qpos0`` or follow a tracked one through an equality (the model's own, or one
added in the config). Files and named models (the PyPI package ``myo-sim``: MyoArm ...) are read by
:func:`animrecon.io.mjcf.load_mjcf`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from animrecon.core.kinematics import tree_levels
from animrecon.core.rotations import quat_wxyz_to_matrix, rotvec_to_matrix
from animrecon.errors import AnimreconError

FREE, BALL, SLIDE, HINGE = 0, 1, 2, 3  # mjtJoint
QPOS_SIZE = {FREE: 7, BALL: 4, SLIDE: 1, HINGE: 1}
NAMED = ("myoarm", "myoarm_r", "myoarms", "myoelbow", "myohand", "myotorso_arms", "myotorso_arm_r")


@dataclass
class Coupling:
    """``qpos[target] - qpos0[target] = poly(qpos[source] - qpos0[source])``; source -1: held."""

    target: int
    source: int
    coef: np.ndarray  # (5,) c0 .. c4


@dataclass
class Skin:
    """A model's visible geometry as one triangle mesh, each vertex in its body's frame:
    vertices (N, 3), faces (F, 3), body (N,) (MuJoCo body index), colors (N, 3) in 0..1."""

    vertices: np.ndarray
    faces: np.ndarray
    body: np.ndarray
    colors: np.ndarray


@dataclass
class MJCFModel:
    """A compiled MJCF kinematic tree (see the module doc). Bodies are MuJoCo's, the world
    (body 0) included; joints and qpos addresses are MuJoCo's."""

    body_names: list[str]
    parents: np.ndarray        # (nb,) world: -1
    body_pos: np.ndarray       # (nb, 3)
    body_quat: np.ndarray      # (nb, 4) wxyz
    joint_names: list[str]
    jnt_type: np.ndarray       # (nj,)
    jnt_body: np.ndarray       # (nj,)
    jnt_qposadr: np.ndarray    # (nj,)
    jnt_pos: np.ndarray        # (nj, 3)
    jnt_axis: np.ndarray       # (nj, 3)
    jnt_range: np.ndarray      # (nj, 2)
    jnt_limited: np.ndarray    # (nj,)
    qpos0: np.ndarray          # (nq,)
    couplings: list[Coupling] = field(default_factory=list)
    source: str = ""
    tracked: list[int] = field(default_factory=list)  # joint ids of the tracked coordinates
    skin: Skin | None = None   # the visible geoms (what splats start on)
    _levels: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        self._levels = tree_levels(torch.as_tensor(self.parents))
        if not self.tracked:
            driven = {c.target for c in self.couplings}
            self.tracked = [j for j in range(len(self.joint_names))
                            if self.jnt_type[j] in (HINGE, SLIDE) and int(self.jnt_qposadr[j]) not in driven]

    @property
    def nq(self) -> int:
        return len(self.qpos0)

    @property
    def dof_names(self) -> list[str]:
        return [self.joint_names[j] for j in self.tracked]

    def limits(self) -> np.ndarray:
        """(D, 2) ranges of the tracked coordinates (-inf, inf where a joint is not limited)."""
        r = self.jnt_range[self.tracked].astype(np.float64).copy()
        r[~self.jnt_limited[self.tracked].astype(bool)] = [-np.inf, np.inf]
        return r

    def select(self, dofs: list[str] | None = None, couple: dict | None = None) -> "MJCFModel":
        """A copy that tracks the hinge/slide joints ``dofs`` (all free ones when None); the
        others stay at qpos0 unless an equality drives them. ``couple`` adds equalities:
        ``{joint: [source_joint, c0, c1, ...]}`` (source null: held at qpos0 + c0)."""
        from dataclasses import replace

        index = {n: j for j, n in enumerate(self.joint_names)}
        couplings = list(self.couplings)
        for target, spec in (couple or {}).items():
            if target not in index:
                raise AnimreconError(f"{self.source}: coupling names joint '{target}', which the model lacks")
            if not isinstance(spec, list) or not spec:
                raise AnimreconError(f"{self.source}: coupling of '{target}': expected [source_joint, c0, c1, ...]")
            src = spec[0]
            if src is not None and src not in index:
                raise AnimreconError(f"{self.source}: coupling of '{target}' names joint '{src}', which the model lacks")
            coef = np.zeros(5)
            coef[:len(spec) - 1] = [float(c) for c in spec[1:6]]
            t_adr = int(self.jnt_qposadr[index[target]])
            couplings = [c for c in couplings if c.target != t_adr]
            couplings.append(Coupling(t_adr, -1 if src is None else int(self.jnt_qposadr[index[src]]), coef))
        driven = {c.target for c in couplings}
        if dofs is None:
            tracked = [j for j in range(len(self.joint_names))
                       if self.jnt_type[j] in (HINGE, SLIDE) and int(self.jnt_qposadr[j]) not in driven]
        else:
            tracked = []
            for n in dofs:
                if n not in index:
                    raise AnimreconError(f"{self.source}: joint '{n}' is not in the model "
                                         f"({', '.join(self.joint_names[:6])} ...)")
                j = index[n]
                if self.jnt_type[j] not in (HINGE, SLIDE):
                    raise AnimreconError(f"{self.source}: joint '{n}' is a ball or free joint; track hinges and slides")
                if int(self.jnt_qposadr[j]) in driven:
                    raise AnimreconError(f"{self.source}: joint '{n}' is driven by an equality; track its source")
                tracked.append(j)
        return replace(self, couplings=couplings, tracked=tracked, _levels=[])

    # ----------------------------------------------------------------------------- coordinates
    def expand(self, q: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """Full qpos (..., nq) from tracked coordinates q (..., D): untracked entries from
        ``base`` (nq,) (default qpos0), then the couplings applied (in order)."""
        like = dict(dtype=q.dtype, device=q.device)
        q0 = torch.as_tensor(self.qpos0, **like)
        full = (q0 if base is None else base.to(**like)).expand(*q.shape[:-1], self.nq)
        adr = torch.as_tensor(self.jnt_qposadr[self.tracked], device=q.device, dtype=torch.long)
        full = full.index_copy(-1, adr, q) if len(adr) else full.clone()
        for c in self.couplings:
            coef = torch.as_tensor(c.coef, **like)
            if c.source < 0:
                value = q0[c.target] + coef[0]
                value = value.expand(full.shape[:-1])
            else:
                d = full[..., c.source] - q0[c.source]
                value = q0[c.target] + coef[0] + d * (coef[1] + d * (coef[2] + d * (coef[3] + d * coef[4])))
            full = full.index_copy(-1, torch.tensor([c.target], device=q.device), value[..., None])
        return full

    # ----------------------------------------------------------------------------- kinematics
    def forward(self, qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body positions (..., nb, 3) and orientations (..., nb, 3, 3) in the world for joint
        values qpos (..., nq), as ``mj_kinematics`` computes ``xpos`` and ``xmat``."""
        like = dict(dtype=qpos.dtype, device=qpos.device)
        batch = qpos.shape[:-1]
        # padded so a row's 4 (ball) or 7 (free) entries can be read for every row of a slot
        padded = torch.cat([qpos, torch.zeros(*batch, 7, **like)], -1)
        nb = len(self.body_names)
        q0 = torch.as_tensor(self.qpos0, **like)
        bpos = torch.as_tensor(self.body_pos, **like)
        brot = quat_wxyz_to_matrix(torch.as_tensor(self.body_quat, **like))
        jpos, jaxis = torch.as_tensor(self.jnt_pos, **like), torch.as_tensor(self.jnt_axis, **like)
        R = torch.eye(3, **like).expand(*batch, nb, 3, 3)
        p = torch.zeros(*batch, nb, 3, **like)
        joints_of = [[] for _ in range(nb)]
        for j, b in enumerate(self.jnt_body):
            joints_of[int(b)].append(j)
        par = torch.as_tensor(self.parents, device=qpos.device).clamp(min=0)
        for level in self._levels[1:]:
            idx = level.to(qpos.device)
            Rp, pp = R[..., par[idx], :, :], p[..., par[idx], :]
            Rb = Rp @ brot[idx]
            pb = pp + (Rp @ bpos[idx, :, None])[..., 0]
            is_world_child = torch.as_tensor(self.parents[level.numpy()] == 0, device=qpos.device)
            Rb = torch.where(is_world_child[:, None, None], brot[idx], Rb)
            pb = torch.where(is_world_child[:, None], bpos[idx], pb)
            nj = max(len(joints_of[int(b)]) for b in level)
            for k in range(nj):
                rows = [i for i, b in enumerate(level.tolist()) if len(joints_of[b]) > k]
                jid = [joints_of[level[i].item()][k] for i in rows]
                Rb, pb = self._apply(Rb, pb, rows, jid, padded, q0, jpos, jaxis)
            R = R.index_copy(-3, idx, Rb)
            p = p.index_copy(-2, idx, pb)
        return p, R

    def _apply(self, Rb, pb, rows, jid, qpos, q0, jpos, jaxis):
        """One joint slot of a level: each body in ``rows`` applies its joint ``jid`` (qpos
        padded by 7 zeros)."""
        dev = qpos.device
        rows_t = torch.as_tensor(rows, device=dev, dtype=torch.long)
        jid_a = np.asarray(jid)
        types = self.jnt_type[jid_a]
        adr = torch.as_tensor(self.jnt_qposadr[jid_a], device=dev, dtype=torch.long)
        R, p = Rb[..., rows_t, :, :], pb[..., rows_t, :]
        jp, ja = jpos[jid_a], jaxis[jid_a]
        anchor = p + (R @ jp[:, :, None])[..., 0]
        newR, newp = R, p
        hinge = torch.as_tensor(types == HINGE, device=dev)
        slide = torch.as_tensor(types == SLIDE, device=dev)
        ball = torch.as_tensor(types == BALL, device=dev)
        free = torch.as_tensor(types == FREE, device=dev)
        if hinge.any() or ball.any():
            angle = qpos[..., adr] - torch.cat([q0, q0.new_zeros(7)])[adr]
            Rloc = rotvec_to_matrix(ja * angle[..., None])
            if ball.any():
                quat = torch.stack([qpos[..., adr + i] for i in range(4)], -1)
                quat = quat / quat.norm(dim=-1, keepdim=True).clamp(min=1e-12)
                Rloc = torch.where(ball[:, None, None], quat_wxyz_to_matrix(quat), Rloc)
            rot = (hinge | ball)[:, None, None]
            R_rot = R @ Rloc
            newR = torch.where(rot, R_rot, newR)
            newp = torch.where(rot[..., 0], anchor - (R_rot @ jp[:, :, None])[..., 0], newp)
        if slide.any():
            axis_w = (R @ ja[:, :, None])[..., 0]
            d = qpos[..., adr] - torch.cat([q0, q0.new_zeros(7)])[adr]
            newp = torch.where(slide[:, None], p + axis_w * d[..., None], newp)
        if free.any():
            pos = torch.stack([qpos[..., adr + i] for i in range(3)], -1)
            quat = torch.stack([qpos[..., adr + 3 + i] for i in range(4)], -1)
            quat = quat / quat.norm(dim=-1, keepdim=True).clamp(min=1e-12)
            newR = torch.where(free[:, None, None], quat_wxyz_to_matrix(quat), newR)
            newp = torch.where(free[:, None], pos, newp)
        return Rb.index_copy(-3, rows_t, newR), pb.index_copy(-2, rows_t, newp)


def from_mujoco(m, source: str = "") -> MJCFModel:
    """An :class:`MJCFModel` of a compiled ``mujoco.MjModel``."""
    import mujoco

    name = lambda kind, i: mujoco.mj_id2name(m, kind, i) or f"{'body' if kind == mujoco.mjtObj.mjOBJ_BODY else 'joint'}{i}"  # noqa: E731
    bodies = [name(mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)]
    joints = [name(mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
    for b in range(1, m.nbody):
        if m.body_mocapid[b] >= 0:
            raise AnimreconError(f"{source}: body '{bodies[b]}' is a mocap body; animrecon tracks joints")
        nj, adr = int(m.body_jntnum[b]), int(m.body_jntadr[b])
        if nj > 1 and FREE in m.jnt_type[adr:adr + nj]:
            raise AnimreconError(f"{source}: body '{bodies[b]}' has a free joint among others")
    parents = m.body_parentid.astype(np.int64).copy()
    parents[0] = -1
    active = getattr(m, "eq_active0", np.ones(m.neq, bool))
    couplings = [Coupling(int(m.jnt_qposadr[m.eq_obj1id[i]]),
                          -1 if m.eq_obj2id[i] < 0 else int(m.jnt_qposadr[m.eq_obj2id[i]]),
                          np.array(m.eq_data[i][:5], dtype=np.float64))
                 for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT and active[i]]
    return MJCFModel(bodies, parents, m.body_pos.copy(), m.body_quat.copy(), joints, m.jnt_type.copy(),
                     m.jnt_bodyid.copy(), m.jnt_qposadr.copy(), m.jnt_pos.copy(), m.jnt_axis.copy(),
                     m.jnt_range.copy(), m.jnt_limited.copy(), m.qpos0.copy(), couplings, source,
                     skin=geom_skin(m))


def geom_skin(m) -> Skin | None:
    """The visible geoms (groups 0-2, not transparent, planes and height fields left out) of a
    compiled model as one mesh in body frames: meshes as compiled, primitives tessellated
    (trimesh). None when nothing is visible."""
    import trimesh

    PLANE, HFIELD, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, MESH = 0, 1, 2, 3, 4, 5, 7  # mjtGeom (6: box)
    parts = []
    for g in range(m.ngeom):
        kind, size = int(m.geom_type[g]), m.geom_size[g]
        if m.geom_group[g] > 2 or m.geom_rgba[g, 3] <= 0 or kind in (PLANE, HFIELD) or m.geom_bodyid[g] == 0:
            continue
        if kind == MESH:
            k = int(m.geom_dataid[g])
            v0, nv, f0, nf = m.mesh_vertadr[k], m.mesh_vertnum[k], m.mesh_faceadr[k], m.mesh_facenum[k]
            V, F = np.asarray(m.mesh_vert[v0:v0 + nv], np.float64), np.asarray(m.mesh_face[f0:f0 + nf], np.int64)
        else:
            if kind == SPHERE:
                mesh = trimesh.creation.icosphere(2, radius=size[0])
            elif kind == ELLIPSOID:
                mesh = trimesh.creation.icosphere(2, radius=1.0)
                mesh.vertices *= size[:3]
            elif kind == CAPSULE:
                mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 16])
            elif kind == CYLINDER:
                mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
            else:  # BOX
                mesh = trimesh.creation.box(extents=2 * size[:3])
            V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        R = quat_wxyz_to_matrix(torch.as_tensor(m.geom_quat[g], dtype=torch.float64)).numpy()
        parts.append((V @ R.T + m.geom_pos[g], F, int(m.geom_bodyid[g]), m.geom_rgba[g, :3]))
    if not parts:
        return None
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    return Skin(np.vstack([p[0] for p in parts]), np.vstack([p[1] + o for p, o in zip(parts, offsets)]),
                np.concatenate([np.full(len(p[0]), p[2]) for p in parts]),
                np.vstack([np.tile(np.clip(p[3], 0, 1), (len(p[0]), 1)) for p in parts]))

"""A skinned template fitted to one point cloud of an animal (cattle SSM pipeline), no files.

Parameters: joint angles theta (B, 3); shape, as whitened PCA coefficients z (C,) when a
shape model is given (:class:`animrecon.models.ssm.ShapeModel`) or else as per-bone scales
beta (B, 3); an isotropic global scale s; a global rotation and translation. Vertices follow
the template's LBS (:meth:`Template.forward`, as in the multi-view fit), after
:meth:`Template.reshaped` for a shape model.

Energy (:mod:`animrecon.core.losses`): ``w_kp E_kp + w_data E_data + w_pose E_pose + w_shape
E_shape + w_rotate E_rotate + w_kine E_kine + w_sym E_sym``:

- E_kp: landmarks of the template (vertex means) against the scan keypoints (L1 per body length);
- E_data: robust (Geman-McClure) point-to-surface distances both ways, scan -> nearest model
  vertex and model vertex -> nearest scan point, pairs whose normals disagree dropped; the
  model -> scan pairs only within ``gate`` x sigma, so that the sides no camera saw (the belly,
  the far flank of a leg) are not pulled onto what was seen, nor the hooves onto the lowest
  points the floor removal left;
- E_pose: Mahalanobis distance of theta to the pose prior (or N(0, pose_sd^2) without one);
- E_shape: Mahalanobis distance of the shape to its prior (|z|^2 / C, or beta ~ N(1, shape_sd^2));
- E_rotate: squared rotation about configured local axes; E_kine: joint-limit hinge;
  E_sym: bilateral symmetry of beta (without a shape model).

Optimisation: the global similarity starts from Umeyama between the template's rest landmarks
and the scan keypoints (eq. 1); then Adam (:func:`animrecon.fitting.adam.adam`), first on the
keypoints and priors alone (pose and similarity), then on every term. Nearest neighbours are
found without gradient every ``refresh`` iterations (scipy's cKDTree, as ICP does); the
distances to them are differentiable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from animrecon.console import note
from animrecon.core import losses as L
from animrecon.core.kinematics import compute_weights
from animrecon.core.procrustes import umeyama
from animrecon.core.rotations import matrix_to_rotvec
from animrecon.core.sampling import spread_points
from animrecon.fitting.adam import adam
from animrecon.models.template import PoseParams, Poses, Template, sparse_from_dense

TERMS = ("kp", "data", "pose", "shape", "rotate", "kine", "sym")


@dataclass
class PointsData:
    """points (P, 3) and unit normals (P, 3) or None of the scan (world); keypoints (L, 3)
    NaN where missing with weights (L,); landmarks (L, N): each row averages the template
    vertices of one landmark (rows sum to 1); the floor plane and the height below which the
    clean-up removed every point (model vertices there have no scan partner)."""

    points: torch.Tensor
    normals: torch.Tensor | None
    keypoints: torch.Tensor
    kp_weight: torch.Tensor
    landmarks: torch.Tensor
    floor: torch.Tensor | None = None  # (4,) plane a, b, c, d (unit normal up) the clean-up cut at
    floor_cut: float = 0.0             # ... this height: no scan points there by construction


@dataclass
class PointsSettings:
    """The ``fit_points`` config section's values by name (``config.settings_for``): no defaults here."""

    weights: dict[str, float]
    kp_iters: int
    iters: int
    lr: float
    patience: int
    tol: float
    sigma: float  # robust kernel scale of E_data (world units)
    sigma_start: float  # ... starts this many times wider, narrowing to sigma over half the iterations
    model_to_scan: float  # weight of the model -> scan direction in E_data
    gate: float  # ... whose pairs count only within gate x sigma (unseen sides do not)
    normal_min: float  # pairs whose normals' cosine is below this are dropped
    refresh: int  # nearest neighbours are searched again every this many iterations
    pose_sd: float  # rad: the pose prior without a pose model
    max_vertices: int  # E_data compares at most this many template vertices, spread over the surface (0: all)
    shape_sd: float  # the per-bone scale prior without a shape model


@dataclass
class PointParams:
    """What the point fit optimises: one pose (theta (B, 3), rotation (3,), translation (3,)),
    the shape (a shape model's whitened coefficients (C,), or per-bone scales (B, 3)) and the
    global scale (1,)."""

    pose: Poses
    shape: torch.Tensor
    scale: torch.Tensor

    def detach(self) -> "PointParams":
        return PointParams(self.pose.detach(), self.shape.detach().clone(), self.scale.detach().clone())

    def leaf(self) -> "PointParams":
        """Detached copies that require grad: what the optimiser steps."""
        return PointParams(self.pose.leaf(), self.shape.detach().clone().requires_grad_(),
                           self.scale.detach().clone().requires_grad_())


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals (N, 3) of a mesh."""
    v = vertices[faces]
    n = torch.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], dim=-1)
    out = torch.zeros_like(vertices).index_add_(0, faces.reshape(-1), n.repeat_interleave(3, 0))
    return out / out.norm(dim=-1, keepdim=True).clamp(min=1e-12)


class PointCloudFit:
    """The fit of one template to one scan (see the module doc)."""

    def __init__(self, template: Template, data: PointsData, settings: PointsSettings, ssm=None,
                 rotate_axes: torch.Tensor | None = None):
        from scipy.spatial import cKDTree

        self.template, self.data, self.s, self.ssm = template, data, settings, ssm
        like = dict(dtype=template.vertices.dtype, device=template.vertices.device)
        self.like = like
        B = template.num_bones
        self.free = template.free_axes.to(**like)
        self.rotate_axes = torch.zeros(B, 3, **like) if rotate_axes is None else rotate_axes.to(**like)
        rest = template.vertices
        span = rest.amax(0) - rest.amin(0)
        self.body = float(span.norm())
        self.scan_tree = cKDTree(data.points.detach().cpu().numpy())
        self.weights = None if ssm is None or ssm.weights is None else \
            compute_weights(sparse_from_dense(ssm.weights, like["dtype"]).to(like["device"]))
        if ssm is not None and ssm.pose_mean is not None:
            self.pose_mean = torch.as_tensor(ssm.pose_mean, **like).reshape(-1)
            self.pose_precision = torch.linalg.pinv(torch.as_tensor(ssm.pose_cov, **like))
        else:
            self.pose_mean = torch.zeros(3 * B, **like)
            self.pose_precision = torch.eye(3 * B, **like) / settings.pose_sd ** 2
        self.pose_keep = self.free.reshape(-1) > 0
        self._pairs, self._step = None, -1
        # the vertices each stage poses: the landmarks' alone while only E_kp and the priors
        # count; for E_data as well some thousands spread over the surface
        marks = torch.unique(torch.nonzero(data.landmarks.detach().cpu() != 0)[:, 1])
        spread = torch.as_tensor(spread_points(rest.detach().cpu().numpy(), settings.max_vertices))
        self.rows = {k: r.to(like["device"]) for k, r in (("kp", marks), ("data", torch.unique(torch.cat([spread, marks]))))}
        self.row_weights = {k: template.row_weights(r) if self.weights is None else torch.index_select(self.weights, 0, r)
                            for k, r in self.rows.items()}
        self.row_landmarks = {k: data.landmarks[:, r] for k, r in self.rows.items()}

    # ----------------------------------------------------------------------------- model
    def shaped(self, shape: torch.Tensor) -> tuple[Template, torch.Tensor | None]:
        """The template reshaped by a shape model's coefficients (and beta None), or the
        template itself with per-bone scales ``shape`` as beta."""
        if self.ssm is None:
            return self.template, shape
        V, J = self.ssm.shape(shape)
        return self.template.reshaped(V, J, self.weights), None

    def posed(self, p: PointParams, neutral: bool = False):
        """The template's Output for parameters p; ``neutral``: theta = 0 and no global
        rotation or translation (the pose-normalised individual, in the model frame)."""
        t, beta = self.shaped(p.shape)
        scale = p.scale.expand(3)
        if neutral:
            return t(PoseParams(torch.zeros_like(p.pose.theta), beta, scale))
        return t(p.pose.params(beta, scale, self.free))

    def posed_rows(self, p: PointParams, which: str) -> torch.Tensor:
        """The posed vertices of ``self.rows[which]`` (R, 3) for parameters p."""
        t, beta = self.shaped(p.shape)
        return t.forward_rows(p.pose.params(beta, p.scale.expand(3), self.free), self.rows[which], self.row_weights[which])

    # ----------------------------------------------------------------------------- set-up
    def initial(self) -> PointParams:
        """Similarity from the rest landmarks to the scan keypoints (Umeyama); theta 0, mean shape."""
        d, B = self.data, self.template.num_bones
        if self.ssm is None:
            shape = torch.ones(B, 3, **self.like)
        else:
            shape = torch.zeros(self.ssm.num_components, **self.like)
        p = PointParams(Poses(torch.zeros(B, 3, **self.like), torch.zeros(3, **self.like), torch.zeros(3, **self.like)),
                        shape, torch.ones(1, **self.like))
        with torch.no_grad():
            rest = d.landmarks @ self.posed(p, neutral=True).vertices
        sim = umeyama(rest, d.keypoints, weights=d.kp_weight)
        p.scale = sim.scale.reshape(1).clone()
        p.pose.rotation, p.pose.translation = matrix_to_rotvec(sim.R), sim.t.clone()
        return p

    # ----------------------------------------------------------------------------- energy
    def energy(self, p: PointParams, data: bool = True,
               fresh: bool = False) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The weighted total and each term. Correspondences are searched again every
        ``refresh`` calls, or now with ``fresh`` (to score a result)."""
        d, s, w = self.data, self.s, self.s.weights
        which = "data" if data else "kp"
        V = self.posed_rows(p, which)
        terms = {"kp": L.keypoint_l1((self.row_landmarks[which] @ V)[None], d.keypoints[None], d.kp_weight[None],
                                     self.body)}
        theta = p.pose.theta * self.free
        flat = theta.reshape(-1)
        terms["pose"] = L.mahalanobis(flat[self.pose_keep], self.pose_mean[self.pose_keep],
                                      self.pose_precision[self.pose_keep][:, self.pose_keep])
        if self.ssm is None:
            terms["shape"] = ((p.shape - 1) ** 2).mean() / s.shape_sd ** 2
            terms["sym"] = L.symmetry(p.shape, self.template.bone_pairs)
        else:
            terms["shape"] = (p.shape ** 2).mean()
        terms["rotate"] = L.axis_rotation(theta, self.rotate_axes)
        terms["kine"] = L.joint_limits(theta, self.template.joint_limits)
        if data:
            self._step += 1
            sigma = s.sigma if fresh else self.sigma_at(self._step)
            if fresh or self._pairs is None or self._step % self.s.refresh == 0:
                with torch.no_grad():  # normals of the whole surface, at the rows compared
                    normals = vertex_normals(self.posed(p).vertices, self.template.faces)[self.rows["data"]]
                self._pairs = self.correspondences(V, normals, sigma)
            terms["data"] = self.data_term(V, self._pairs, sigma)
        total = sum(w.get(k, 0.0) * v for k, v in terms.items())
        return total, terms

    def sigma_at(self, step: int) -> float:
        """E_data's kernel scale at data iteration ``step``: ``sigma_start`` x sigma at first,
        sigma from half the iterations on (a cosine between)."""
        s = self.s
        f = min(1.0, step / max(1.0, s.iters / 2))
        return s.sigma * (1 + (s.sigma_start - 1) * 0.5 * (1 + math.cos(math.pi * f)))

    def correspondences(self, V: torch.Tensor, n_model: torch.Tensor, sigma: float) -> dict:
        """Nearest model vertex (of V, with unit normals ``n_model``) of each scan point and
        nearest scan point of each vertex (within ``gate`` x ``sigma``), the model's normals
        there, and which pairs' normals agree (no gradient)."""
        from scipy.spatial import cKDTree

        d, s = self.data, self.s
        Vd = V.detach().cpu().numpy()
        dev = V.device
        to_model = torch.as_tensor(cKDTree(Vd).query(d.points.detach().cpu().numpy(), workers=-1)[1], device=dev)
        dist, to_scan = self.scan_tree.query(Vd, workers=-1)
        to_scan = torch.as_tensor(to_scan, device=dev)
        near = torch.as_tensor(dist < s.gate * sigma, device=dev)
        if d.floor is not None:  # the clean-up cut everything this low: no partners there
            near &= V.detach() @ d.floor[:3] + d.floor[3] > d.floor_cut + s.gate * s.sigma
        nm = n_model[to_model]
        ns = n_model if d.normals is None else d.normals[to_scan]
        ones = torch.ones(len(V), dtype=V.dtype, device=dev)
        return {"to_model": to_model, "to_scan": to_scan, "n_model": nm, "n_scan": ns,
                "w1": None if d.normals is None else ((d.normals * nm).sum(-1) > s.normal_min).to(V.dtype),
                "w2": near.to(V.dtype) * (ones if d.normals is None else ((n_model * ns).sum(-1) > s.normal_min))}

    def data_term(self, V: torch.Tensor, c: dict, sigma: float) -> torch.Tensor:
        """E_data: both directions of the robust point-to-surface distance (module doc), for
        correspondences ``c`` (:meth:`correspondences`) and kernel scale ``sigma``."""
        d, s = self.data, self.s
        e1 = L.point_to_surface(d.points, V[c["to_model"]], c["n_model"], sigma, weight=c["w1"])
        e2 = L.point_to_surface(V, d.points[c["to_scan"]], c["n_scan"], sigma, weight=c["w2"])
        return e1 + s.model_to_scan * e2

    # ----------------------------------------------------------------------------- optimise
    def fit(self, p: PointParams, on_iter=None) -> tuple[PointParams, list[float], int]:
        """Adam, keypoints first then every term; returns the result, the loss per iteration
        and the iteration at which the data term joined."""
        p = p.leaf()
        lr, s = self.s.lr, self.s
        pose = [{"params": [p.pose.theta], "lr": lr}, {"params": [p.pose.rotation], "lr": lr / 2},
                {"params": [p.pose.translation], "lr": lr * self.body / 4},
                {"params": [p.scale], "lr": lr / 4 * float(p.scale.detach())}]
        # per-bone scales step in proportion to how far their prior lets them go (shape_sd 0.05: lr / 4)
        shape = [{"params": [p.shape], "lr": lr * 2 if self.ssm is not None else lr * 5 * s.shape_sd}]
        history = adam(pose, s.kp_iters, lambda: self.energy(p, data=False)[0], 0.05, s.tol, s.patience, on_iter)
        switch = len(history)
        settle = s.iters // 2 if s.sigma_start > 1 else 0
        history += adam(pose + shape, s.iters, lambda: self.energy(p)[0], 0.05, s.tol, s.patience, on_iter, settle)
        return p.detach(), history, switch


HOOVES = ("R_front_hoof", "L_front_hoof", "R_hind_hoof", "L_hind_hoof")


def add_floor_hooves(points, floor, cut, landmarks, template, target, weight, M, used):
    """Hoof targets from the floor contact where the scan keypoints lack them (a real cattle
    project seldom labels hooves, and without them short template legs float above the floor).
    The similarity that takes the template's landmarks onto the found keypoints places its
    hooves roughly; the scan points within 4% of the body's size of the lowest ones (the feet on
    the floor) are given to the nearest of those guesses (in the floor plane, within 15% of the
    size), a few times over (k-means from the template), and each hoof is its points' centroid.
    Returns the targets, weights, averaging matrix and names with the hooves found added
    (weight 0.5)."""
    missing = [n for n in HOOVES if n in landmarks and n not in used]
    ok = (weight > 0).cpu().numpy()
    if not missing or ok.sum() < 3:
        return target, weight, M, used
    V = template.vertices.detach().double().cpu().numpy()
    sim = umeyama(torch.as_tensor((M.double().cpu().numpy() @ V)[ok]), torch.as_tensor(target.double().cpu().numpy()[ok]))
    place = lambda x: (sim.scale * (sim.R @ torch.as_tensor(x).T).T + sim.t).numpy()  # noqa: E731
    size = float(np.linalg.norm(V.max(0) - V.min(0)) * float(sim.scale))
    guess = place(np.stack([V[landmarks[n]].mean(0) for n in missing]))
    n = floor[:3]
    h = points @ n + floor[3]
    low = points[h < h.min() + 0.04 * size]
    flat = lambda x: x - np.outer(x @ n, n)  # noqa: E731  (positions in the floor plane)
    centres, found = flat(guess), {}
    for _ in range(5):
        d = np.linalg.norm(flat(low)[:, None] - centres[None], axis=-1)
        near = d.argmin(1)
        keep = d.min(1) < 0.15 * size
        for k in range(len(missing)):
            mine = low[keep & (near == k)]
            if len(mine) >= 5:
                centres[k] = flat(mine.mean(0)[None])[0]
                found[missing[k]] = mine.mean(0)
    add = [m for m in missing if m in found]
    if not add:
        note("[yellow]note:[/] no hoof keypoints, and no feet found on the floor near where the template puts them")
        return target, weight, M, used
    rows = torch.zeros(len(add), M.shape[1], dtype=M.dtype)
    for r, name in enumerate(add):
        rows[r, landmarks[name]] = 1.0 / len(landmarks[name])
    note(f"hooves from the floor contact (no hoof keypoints): {', '.join(add)}")
    return (torch.cat([target, torch.as_tensor(np.stack([found[m] for m in add]), dtype=target.dtype)]),
            torch.cat([weight, torch.full((len(add),), 0.5, dtype=weight.dtype)]), torch.cat([M, rows]), used + add)


def mirror_ratio(rest: np.ndarray, observed: np.ndarray, weights: np.ndarray) -> float:
    """How much better a mirror image of the template's landmarks (L, 3) fits the observed
    keypoints than the template itself: the weighted RMS after the best similarity that
    reflects, over that of the best rotation (Umeyama's SVD with and without its sign
    correction). Well below 1: the keypoints are mirrored, left and right swapped in their
    names. NaN with fewer than 4 keypoints."""
    ok = (weights > 0) & np.isfinite(observed).all(1)
    if ok.sum() < 4:
        return float("nan")
    w = weights[ok] / weights[ok].sum()
    x, y = rest[ok] - w @ rest[ok], observed[ok] - w @ observed[ok]
    U, S, Vt = np.linalg.svd((y * w[:, None]).T @ x)
    rms = []
    for sign in (1.0, -1.0):  # proper rotation, then reflection
        D = np.diag([1.0, 1.0, sign * np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
        scale = np.trace(np.diag(S) @ D) / (w @ (x ** 2).sum(1))
        rms.append(np.sqrt(w @ ((y - scale * x @ R.T) ** 2).sum(1)))
    return float(rms[1] / max(rms[0], 1e-12))


def left_angle(rotvec: np.ndarray, left: np.ndarray | None) -> float:
    """Degrees between the fitted animal's left (the template's +y, turned by the fit's global
    rotation, a rotation vector) and the world's left the user declared; NaN when none was."""
    if left is None:
        return float("nan")
    from animrecon.core.rotations import rotvec_to_matrix

    fitted = rotvec_to_matrix(torch.as_tensor(rotvec, dtype=torch.float64)).numpy()[:, 1]
    return float(np.degrees(np.arccos(np.clip(fitted @ left / np.linalg.norm(fitted), -1, 1))))


def fit_quality(cloud: np.ndarray, vertices: np.ndarray, faces: np.ndarray, floor: np.ndarray | None) -> dict:
    """How well the fitted mesh explains the cloud, for ``measure`` to judge: the median and
    95th percentile of the cloud-to-surface distances, the body size (the diagonal of the
    mesh's box), and how far the mesh's lowest point is above the floor plane (NaN without
    one; negative: below it)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(cloud.astype(np.float32))).numpy().astype(np.float64)
    gap = float((vertices @ floor[:3] + floor[3]).min()) if floor is not None else float("nan")
    return {"residual_median": float(np.median(d)), "residual_p95": float(np.percentile(d, 95)),
            "body_size": float(np.linalg.norm(vertices.max(0) - vertices.min(0))), "floor_gap": gap}

"""Biologically constrained multi-view template fitting (BioMTBee Secs. 3.3-3.5), no files.

Parameters ``{beta, Theta, s, phi, gamma, f}``: per-bone anisotropic scale beta (B, 3), per-frame
relative bone rotations theta_t (B, 3) axis-angle, a global scale s (3), per-frame global
rotation phi_t (3) and translation gamma_t (3), and per-vertex colours f (N, 3). Vertices
follow the template's LBS (eq. 2). Root bones do not rotate by theta (phi does that) and
locked axes stay at zero.

Energy (eqs. 3-5, :mod:`animrecon.core.losses`): ``w_kp E_kp + w_mask E_mask + w_rgb E_rgb +
w_sym E_sym + w_kine E_kine + w_temp E_temp + w_rest E_rest``
(E_rest, beyond the paper, in Stage II only: a weak pull to the rest pose, so that angles the
data cannot tell do not keep where a first frame happened to leave them); E_kp is divided by the body length so that
the weights carry no unit.

Optimisation: the global similarity starts from Umeyama on the keypoints; Stage I fits
{beta, s, f} together with the poses of a few frames (no temporal term); Stage II fits each
frame's {theta, phi, gamma} with the shape fixed, starting from the previous frame (``batch``
consecutive frames optimised together where the hardware allows), first on the keypoints
alone (no rendering, cheap), then on all terms. Adam with cosine learning-rate
decay; a stage stops early when its loss has not improved by ``tol`` (relative) for
``patience`` iterations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from animrecon.core import losses as L
from animrecon.core.cameras import Cameras
from animrecon.core.procrustes import umeyama
from animrecon.core.rotations import matrix_to_rotvec
from animrecon.core.sampling import frame_batches
from animrecon.fitting.adam import adam
from animrecon.models.template import Poses, Template
from animrecon.render.mesh import outline_target, render_mesh

TERMS = ("kp", "mask", "rgb", "sym", "kine", "temp", "rest")


@dataclass
class FitData:
    """What the template is fitted to, in template keypoint order.

    keypoints (T, K, 3) world (NaN missing), kp_weight (T, K); the cameras at the render
    resolution (:meth:`Cameras.resized`); masks (C, T, H, W) in 0..1 and images
    (C, T, H, W, 3) in 0..1 or None; view_weight (C, T): 0 where a view has no mask;
    background (3,) colour behind the animal. The renders run in the cameras' dtype (float32
    is plenty for pixels and twice as fast), the kinematics in the template's."""

    keypoints: torch.Tensor
    kp_weight: torch.Tensor
    cameras: Cameras
    masks: torch.Tensor | None = None
    images: torch.Tensor | None = None
    view_weight: torch.Tensor | None = None
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class FitSettings:
    """The ``fit`` config section's values by name (``config.settings_for``): no defaults here."""

    weights: dict[str, float]
    stage1_kp_iters: int
    stage1_iters: int
    stage2_kp_iters: int
    stage2_iters: int
    lr: float  # rotations (rad); translations use lr x body length, scales lr / 4
    patience: int
    tol: float
    sigma: float  # soft silhouette sharpness (px^2)
    gamma: float  # soft z-buffer temperature
    batch_frames: int  # Stage II: consecutive frames optimised together
    max_gap_frames: int  # Stage II: frames further apart in frame number start afresh


@dataclass
class Shape:
    """An individual's shape: beta (B, 3), scale (3), colors (N, 3) and (the monocular fit's)
    vertex offsets (N, 3) of the rest surface or None and its light (4,), the direction
    towards it and the directional share (``fit_monocular.light``), or None; Stage I's result,
    fixed in Stage II."""

    beta: torch.Tensor
    scale: torch.Tensor
    colors: torch.Tensor
    offsets: torch.Tensor | None = None
    light: torch.Tensor | None = None


def pose_datasets(template: Template, shape: Shape, poses: Poses, free: torch.Tensor, posed) -> dict:
    """The datasets every image fit writes to ``animrecon.fit``: the shape and poses (theta
    masked by the ``free`` axes), the ``posed`` meshes, joints and keypoints, names and colours."""
    return {
        "theta": (poses.theta * free).cpu(), "beta": shape.beta.cpu(), "scale": shape.scale.cpu(),
        "rotation": poses.rotation.cpu(), "translation": poses.translation.cpu(), "vertices": posed.vertices.cpu(),
        "joints": posed.joints.cpu(), "keypoints": posed.keypoints.cpu(),
        "bone_names": np.array(template.bone_names, dtype=object),
        "keypoint_names": np.array(template.keypoint_names, dtype=object), "colors": shape.colors.clamp(0, 1).cpu(),
        **({} if shape.offsets is None else {"offsets": shape.offsets.cpu()}),
        **({} if shape.light is None else {"light": shape.light.cpu()}),
    }


@dataclass
class StageResult:
    poses: Poses
    history: list[float]             # total loss per iteration
    switch: int = 0                  # iterations on the keypoints alone, before rendering began
    per_frame: list = field(default_factory=list)  # Stage II: (weighted total, unweighted terms) of each frame


class MultiViewFit:
    """The fit of one template to one recording (see the module doc)."""

    def __init__(self, template: Template, data: FitData, settings: FitSettings):
        self.template, self.data, self.s = template, data, settings
        B = template.num_bones
        like = dict(dtype=template.vertices.dtype, device=template.vertices.device)
        self.free = template.free_axes.to(**like)
        rest = template(template.rest_params()).keypoints
        ok = torch.isfinite(rest).all(-1)
        span = rest[ok].amax(0) - rest[ok].amin(0)
        self.body = float(span.norm())  # rest body length (bounding-box diagonal of the keypoints)
        self.rest_keypoints = rest
        self.like = like
        self.B = B
        # what the soft silhouette is compared with (the binary mask's least error lies inside the outline)
        self.target = None if data.masks is None else outline_target(data.masks, settings.sigma)

    # ----------------------------------------------------------------------------- set-up
    def initial_scale(self, keypoints: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """The global scale (3,): the median over frames of Umeyama's scale between the rest
        keypoints and the targets ``keypoints`` (T, K, 3) weighted by ``weight`` (T, K)."""
        sim = umeyama(self.rest_keypoints.expand(len(keypoints), -1, -1), keypoints, weights=weight)
        return sim.scale.median().expand(3).clone()

    def initial_poses(self, scale: torch.Tensor | None = None) -> tuple[torch.Tensor, Poses]:
        """Global scale (3,) (``scale``, else :meth:`initial_scale` of the data's frames) and
        per-frame rotation / translation from Umeyama between the rest keypoints and each
        frame's targets; theta at rest."""
        d = self.data
        T = d.keypoints.shape[0]
        x = self.rest_keypoints.expand(T, -1, -1)
        scale = self.initial_scale(d.keypoints, d.kp_weight) if scale is None else scale
        # with the shared scale, re-fit each frame's rotation and translation
        sim = umeyama(scale[0] * x, d.keypoints, weights=d.kp_weight, with_scale=False)
        poses = Poses(torch.zeros(T, self.B, 3, **self.like), matrix_to_rotvec(sim.R), sim.t)
        return scale, poses

    def initial_shape(self, scale: torch.Tensor) -> Shape:
        t = self.template
        return Shape(torch.ones(self.B, 3, **self.like), scale.clone(), t.vertex_colors.to(**self.like).clone())

    # ----------------------------------------------------------------------------- energy
    def energy(self, frames: list[int], poses: Poses, shape: Shape, previous: torch.Tensor | None,
               render: bool, temporal: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The weighted total and each term for ``frames`` posed by ``poses``."""
        d, w, t = self.data, self.s.weights, self.template
        params = poses.params(shape.beta, shape.scale, self.free)
        theta, out = params.theta, t(params)
        idx = torch.as_tensor(frames, device=theta.device)
        terms = {"kp": L.keypoint_l1(out.keypoints, d.keypoints[idx], d.kp_weight[idx], self.body)}
        terms["sym"] = L.symmetry(shape.beta, t.bone_pairs)
        terms["kine"] = L.joint_limits(theta, t.joint_limits)
        if temporal:  # Stage II's pose priors (in Stage I a pull on the poses would bend the shape)
            terms["temp"] = L.temporal(theta, None if previous is None else previous * self.free)
            terms["rest"] = L.rest_pose(theta)
        if render and (w.get("mask", 0) > 0 or w.get("rgb", 0) > 0) and d.masks is not None:
            mask_terms, rgb_terms = [], []
            colors = shape.colors.clamp(0, 1) if d.images is not None and w.get("rgb", 0) > 0 else None
            for i, f in enumerate(frames):
                vw = d.view_weight[:, f]
                if not (vw > 0).any():
                    continue
                dtype = d.cameras.K.dtype
                r = render_mesh(out.vertices[i].to(dtype), t.faces, d.cameras, colors=None if colors is None else colors.to(dtype),
                                sigma=self.s.sigma, gamma=self.s.gamma, background=d.background, buffers=False)
                mask_terms.append(L.silhouette_l2(r.silhouette, self.target[:, f], vw[:, None, None]))
                if colors is not None:
                    rgb_terms.append(L.rgb_l1(r.rgb, d.images[:, f], r.silhouette, vw[:, None, None]))
            if mask_terms:
                terms["mask"] = torch.stack(mask_terms).mean()
            if rgb_terms:
                terms["rgb"] = torch.stack(rgb_terms).mean()
        total = sum(w.get(k, 0.0) * v for k, v in terms.items())
        return total, terms

    # ----------------------------------------------------------------------------- optimise
    def _optimise(self, groups: list[dict], iters: int, closure, on_iter=None) -> list[float]:
        return adam(groups, iters, closure, 0.05, self.s.tol, self.s.patience, on_iter)

    def _pose_groups(self, p: Poses) -> list[dict]:
        lr = self.s.lr
        return [{"params": [p.theta], "lr": lr}, {"params": [p.rotation], "lr": lr / 2},
                {"params": [p.translation], "lr": lr * self.body / 4}]

    def stage1(self, frames: list[int], shape: Shape, poses: Poses, on_iter=None) -> tuple[Shape, StageResult]:
        """Shape {beta, s, f} with the poses of ``frames``; poses (F,) for those frames."""
        shape = Shape(*(x.detach().clone().requires_grad_() for x in (shape.beta, shape.scale, shape.colors)))
        p = poses.leaf()
        lr = self.s.lr
        shape_groups = [{"params": [shape.beta], "lr": lr / 4}, {"params": [shape.scale], "lr": lr / 4 * float(shape.scale.detach().mean())}]
        history, switch = [], 0
        for render, iters in ((False, self.s.stage1_kp_iters), (True, self.s.stage1_iters)):
            groups = self._pose_groups(p) + shape_groups
            if render:
                groups.append({"params": [shape.colors], "lr": lr})
                switch = len(history)
            history += self._optimise(groups, iters, lambda r=render: self.energy(frames, p, shape, None, r, False)[0],
                                      on_iter)
        shape = Shape(*(x.detach() for x in (shape.beta, shape.scale, shape.colors)))
        return shape, StageResult(p.detach(), history, switch)

    def stage2(self, frames: list[int], shape: Shape, init: Poses, previous: torch.Tensor | None,
               on_iter=None) -> StageResult:
        """{theta, phi, gamma} of consecutive ``frames`` optimised together (init and result:
        Poses of len(frames)), shape fixed; ``previous`` (B, 3) is the theta of the frame
        before them, for E_temp. ``per_frame`` holds each frame's (loss, terms) at the end."""
        p = init.leaf()
        history, switch = [], 0
        for render, iters in ((False, self.s.stage2_kp_iters), (True, self.s.stage2_iters)):
            switch = len(history) if render else 0
            history += self._optimise(self._pose_groups(p), iters,
                                      lambda r=render: self.energy(frames, p, shape, previous, r, True)[0], on_iter)
        p = p.detach()
        per_frame = []
        with torch.no_grad():
            for i, f in enumerate(frames):
                before = previous if i == 0 else p.theta[i - 1]
                total, terms = self.energy([f], p.frame(i), shape, before, True, True)
                per_frame.append((float(total), {k: float(v) for k, v in terms.items()}))
        return StageResult(p, history, switch, per_frame)

    def stage2_sequence(self, shape: Shape, init: Poses, numbers, done: list[dict], on_batch=None,
                        block: tuple[int, int] | None = None) -> list[dict]:
        """Stage II over the frames of ``block`` [p, q) (default: every frame): batches of
        ``batch_frames`` consecutive frames, each started from the frame before it and tied to
        it by E_temp, unless a gap of more than ``max_gap_frames`` in the frame ``numbers`` (T,)
        lies between, or it is the block's first: then from ``init``'s (Umeyama's) pose after
        the keypoint-only warm-up, tied to nothing. Appends one dict per frame (poses, terms,
        loss, history, switch, seconds) to ``done`` (a resumed fit passes the frames it has)
        and calls ``on_batch(n)`` after each batch of n frames; returns ``done``."""
        gap = self.s.max_gap_frames
        p, q = block or (0, len(numbers))
        for frames in frame_batches(numbers, range(p + len(done), q), self.s.batch_frames, gap):
            t = frames[0]
            joined = t > p and numbers[t] - numbers[t - 1] <= gap
            prev = done[-1]["poses"] if done and joined else None
            start = init.frame(t) if prev is None else prev  # every frame of the batch starts there
            start = Poses(*(x.expand(len(frames), *x.shape[1:]) for x in start.tensors()))
            t0 = time.perf_counter()
            r = self.stage2(frames, shape, start, None if prev is None else prev.theta[0])
            seconds = (time.perf_counter() - t0) / len(frames)
            for i, (loss, terms) in enumerate(r.per_frame):
                done.append({"poses": r.poses.frame(i), "terms": terms, "loss": loss, "history": r.history,
                             "switch": r.switch, "seconds": seconds})
            if on_batch is not None:
                on_batch(len(frames))
        return done

    def posed(self, shape: Shape, poses: Poses):
        """The template's Output for ``poses`` with ``shape``."""
        return self.template(poses.params(shape.beta, shape.scale, self.free))

"""GHOST: joint angles from pixels through 2D Gaussian splats rigged to a kinematic tree, no files.

1. **Reference** (:func:`fit_reference`): splats (initialised on the model's surface at the
   reference pose) fitted to that frame's masked views: L1 photometric + L1 alpha-to-mask,
   plus the 2DGS normal-consistency (rendered normals against those of the rendered depth) and
   depth-distortion regularisers, and with part-label images a cross-entropy of the splats'
   composited part probabilities (each splat's label: its likeliest part); every
   ``relocate_every`` iterations the splats whose opacity fell below ``dead_opacity`` are
   relocated (MCMC, :func:`animrecon.models.gaussians.relocate`).
2. **Rigging**: the reference splats get frozen blend weights
   (:class:`animrecon.models.gaussians.RiggedSplats`).
3. **Tracking** (:func:`track_frames`): the tracked coordinates of each frame (or of a few
   consecutive frames together) by Adam on the L1 photometric loss (over an image pyramid)
   plus the joint-limit hinge
   (GHOST eq. 4, ``w_limits``), from the previous frame's (extrapolated at constant velocity),
   with an anchor to the previous frame that, across a batch, is temporal smoothness;
   untracked coordinates follow a given base pose (e.g. a keypoint fit).

Images are compared masked (the animal over the render's background) and undistorted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core import losses as L
from animrecon.core.cameras import Cameras
from animrecon.core.sampling import frame_batches
from animrecon.errors import AnimreconError
from animrecon.fitting.adam import adam
from animrecon.models.gaussians import RiggedSplats, nearest_in_part, relocate, rig_weights, surface_splats
from animrecon.render.splats import Splats, render_splats


@dataclass
class Views:
    """One frame's views at the render size: the cameras of the (undistorted, cropped) images,
    images (C, H, W, 3) masked onto ``background``, masks (C, H, W) in 0..1, and optionally
    part labels (C, H, W) long (0: background, -1: unknown)."""

    cameras: Cameras
    images: torch.Tensor
    masks: torch.Tensor
    background: torch.Tensor
    parts: torch.Tensor | None = None


@dataclass
class Reference:
    """The fitted reference: splats, the loss per iteration, how many splats were relocated,
    and each splat's part label (G,) (0: background)."""

    splats: Splats
    history: list[float]
    relocated: int
    labels: torch.Tensor


@dataclass
class TrackSettings:
    """The ``track_gs`` config section's values by name (``config.settings_for``): no defaults here."""

    ref_iters: int
    ref_lr: float  # orientation, scales, colours; means: body lengths x this x ref_move
    ref_move: float
    w_mask: float
    w_normal: float
    w_distortion: float
    w_parts: float
    relocate_every: int
    dead_opacity: float
    track_iters: int
    lr: float  # joint angles (rad); root rotation lr / 2, translation lr x body / 4
    w_limits: float
    pyramid: int
    w_anchor: float
    patience: int
    tol: float
    batch_frames: int  # consecutive frames tracked together
    max_gap_frames: int  # frames further apart than this in frame number: tracking starts afresh
    extrapolate: bool  # start at constant velocity from the two frames before


def photometric(render, views: Views, w_mask: float, levels: int = 1) -> torch.Tensor:
    """L1 of colour plus ``w_mask`` times L1 of alpha against the mask, averaged over an image
    pyramid of ``levels`` (each level 2x2-averaged from the one before): the coarse levels
    still see a thin limb that has moved off its pixels, so tracking has a wider basin."""
    a = torch.cat([render.rgb, render.alpha[..., None]], -1).permute(0, 3, 1, 2)  # (C, 4, H, W)
    b = torch.cat([views.images, views.masks[..., None]], -1).permute(0, 3, 1, 2)
    w = torch.tensor([1.0, 1.0, 1.0, 3 * w_mask], dtype=a.dtype, device=a.device)[:, None, None]  # per channel
    total = 0.0
    for level in range(levels):
        if level:
            if min(a.shape[-2:]) < 4:
                levels = level
                break
            a, b = torch.nn.functional.avg_pool2d(a, 2, ceil_mode=True), torch.nn.functional.avg_pool2d(b, 2, ceil_mode=True)
        total = total + ((a - b).abs() * w).mean() * 4 / 3
    return total / levels


def normal_consistency(render, views: Views) -> torch.Tensor:
    """2DGS's normal term: 1 - cos between the rendered normals and those of the rendered
    depth (finite differences in the camera frame), where the splats cover the pixel."""
    D, N, A = render.depth, render.normal, render.alpha
    C, H, W = D.shape
    K = views.cameras.K
    ys, xs = torch.meshgrid(torch.arange(H, dtype=D.dtype, device=D.device), torch.arange(W, dtype=D.dtype, device=D.device),
                            indexing="ij")
    X = (xs[None] - K[:, 0, 2, None, None]) / K[:, 0, 0, None, None] * D
    Y = (ys[None] - K[:, 1, 2, None, None]) / K[:, 1, 1, None, None] * D
    P = torch.stack([X, Y, D], -1)
    dx = P[:, 1:-1, 2:] - P[:, 1:-1, :-2]
    dy = P[:, 2:, 1:-1] - P[:, :-2, 1:-1]
    nd = torch.cross(dx, dy, dim=-1)
    nd = -nd / nd.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    n = N[:, 1:-1, 1:-1]
    n = n / n.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    w = (A[:, 1:-1, 1:-1] > 0.5).to(D.dtype)
    return (w * (1 - (n * nd).sum(-1).abs())).sum() / w.sum().clamp(min=1)


class ReferenceParams:
    """The reference splats as unconstrained parameters (log scales, logit opacities) and
    part logits (G, P)."""

    def __init__(self, s: Splats, labels: torch.Tensor, parts: int):
        self.means = s.means.detach().clone().requires_grad_()
        self.quats = s.quats.detach().clone().requires_grad_()
        self.log_scales = s.scales.detach().clamp(min=1e-9).log().requires_grad_()
        self.logit_opacity = torch.logit(s.opacities.detach().clamp(1e-4, 1 - 1e-4)).requires_grad_()
        self.colors = s.colors.detach().clone().requires_grad_()
        onehot = torch.nn.functional.one_hot(labels.long(), parts).to(s.means.dtype)
        self.part_logits = (3.0 * onehot).requires_grad_()  # the model's own part, softly

    def splats(self) -> Splats:
        return Splats(self.means, self.quats, self.log_scales.exp(), torch.sigmoid(self.logit_opacity),
                      self.colors.clamp(0, 1))


def part_cross_entropy(probs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean of -log p(label) over the pixels with a label (>= 0); probs (C, H, W, P)."""
    known = labels >= 0
    p = probs.gather(-1, labels.clamp(min=0)[..., None])[..., 0]
    return -(torch.log(p.clamp(min=1e-6)) * known).sum() / known.sum().clamp(min=1)


def fit_reference(init: Splats, views: Views, body: float, s: TrackSettings, labels: torch.Tensor, parts: int,
                  seed: int = 0, on_iter=None) -> Reference:
    """The reference splats fitted to one frame's views, starting from ``init`` with part
    ``labels`` (G,) of ``parts`` (the model's part at each splat; background 0 included).
    With ``views.parts`` the part probabilities are composited like colour and fitted to the
    labels by cross-entropy (``w_parts``); each splat's label is then its likeliest part."""
    p = ReferenceParams(init, labels, parts)
    lr = s.ref_lr
    groups = [{"params": [p.means], "lr": lr * body * s.ref_move}, {"params": [p.quats], "lr": lr},
              {"params": [p.log_scales], "lr": lr}, {"params": [p.logit_opacity], "lr": 5 * lr},
              {"params": [p.colors], "lr": lr}]
    use_parts = views.parts is not None and s.w_parts > 0
    if use_parts:
        groups.append({"params": [p.part_logits], "lr": 20 * lr})
        background = torch.cat([views.background, torch.nn.functional.one_hot(torch.tensor(0), parts).to(views.background)])
    history, moved = [], 0
    gen = torch.Generator(device=init.means.device).manual_seed(seed)
    extras = s.w_normal > 0 or s.w_distortion > 0
    done = 0
    while done < s.ref_iters:
        chunk = min(s.relocate_every or s.ref_iters, s.ref_iters - done)

        def loss():
            sp = p.splats()
            if use_parts:
                sp = Splats(sp.means, sp.quats, sp.scales, sp.opacities,
                            torch.cat([sp.colors, torch.softmax(p.part_logits, -1)], 1))
            r = render_splats(sp, views.cameras, background if use_parts else views.background,
                              extras=extras)
            if use_parts:
                probs = r.rgb[..., 3:]
                r.rgb = r.rgb[..., :3]
            total = photometric(r, views, s.w_mask)
            if use_parts:
                total = total + s.w_parts * part_cross_entropy(probs, views.parts)
            if s.w_normal > 0:
                total = total + s.w_normal * normal_consistency(r, views)
            if s.w_distortion > 0:
                total = total + s.w_distortion * r.distortion.mean() / body
            return total

        history += adam(groups, chunk, loss, 0.3, 0.0, chunk + 1, on_iter)
        done += chunk
        if done < s.ref_iters:
            with torch.no_grad():
                dead = torch.sigmoid(p.logit_opacity) < s.dead_opacity
                sp = Splats(p.means.data, p.quats.data, p.log_scales.data, torch.sigmoid(p.logit_opacity.data),
                            p.colors.data)
                n = relocate(sp, dead, gen, extra=(p.part_logits.data,))
                if n:
                    p.logit_opacity.data.copy_(torch.logit(sp.opacities.clamp(1e-4, 1 - 1e-4)))
                moved += n
    return Reference(p.splats().detach(), history, moved, p.part_logits.detach().argmax(1))


def track_frames(rigged: RiggedSplats, rig, init: torch.Tensor, base: torch.Tensor,
                 tracked: torch.Tensor, limits: torch.Tensor, views: list[Views], body: float, s: TrackSettings,
                 anchor: torch.Tensor | None = None, on_iter=None) -> tuple[torch.Tensor, list[float]]:
    """Coordinates q (F, D) of F consecutive frames optimised together: the ``tracked`` (index)
    entries from ``init`` (F, D), the others from ``base`` (F, D); ``limits`` (D, 2). The
    energy is the frames' mean photometric term plus the joint-limit hinge and ``w_anchor``
    times the squared steps between consecutive frames' angles, the first from ``anchor`` (D,),
    the frame before them (with F = 1: an anchor to the previous frame; beyond, smoothness).
    Root coordinates (named root_*) take their own step sizes."""
    F = len(views)
    q0 = base.clone()
    dev = init.device
    is_root = torch.tensor([n.startswith("root_r") for n in rig.dof_names], device=dev)[tracked]
    is_trans = torch.tensor([n.startswith("root_t") for n in rig.dof_names], device=dev)[tracked]
    values = init[:, tracked].detach()
    scale = torch.where(is_trans, torch.full_like(values[0], body / 4),
                        torch.where(is_root, torch.full_like(values[0], 0.5), torch.ones_like(values[0])))
    # one Adam group, the parameters pre-scaled: step sizes lr x scale per coordinate
    z = (values / scale).clone().requires_grad_()
    lo, hi = limits[tracked, 0], limits[tracked, 1]
    angles = ~(is_trans | is_root)

    def loss():
        v = z * scale  # (F, Dt)
        q = q0.index_copy(1, tracked, v)
        frames = rig.frames(q)  # (F, B, 4, 4)
        total = 0.0
        for f in range(F):
            posed = rigged.posed(frames[f]).to(dtype=views[f].images.dtype)
            r = render_splats(posed, views[f].cameras, views[f].background,
                              extras=False)
            total = total + photometric(r, views[f], s.w_mask, s.pyramid) / F
        total = total + s.w_limits * L.limit_hinge(v, lo, hi).sum() / F  # GHOST eq. 4
        if anchor is not None and s.w_anchor > 0:
            chain = torch.cat([anchor[tracked][None], v])
            total = total + s.w_anchor * ((chain[1:] - chain[:-1]) ** 2 * angles).sum() / F
        return total

    history = adam([{"params": [z], "lr": s.lr}], s.track_iters, loss, 0.1, s.tol, s.patience, on_iter)
    return q0.index_copy(1, tracked, (z * scale).detach()), history


def part_bones(vertex_parts: np.ndarray, vertex_weights: np.ndarray, parts: int) -> np.ndarray:
    """(P, B) bool: the bones that dominate some vertex of each part."""
    out = np.zeros((parts, vertex_weights.shape[1]), bool)
    out[vertex_parts, vertex_weights.argmax(1)] = True
    return out


def rig_reference(fitted: Reference, rig, q_ref: torch.Tensor, vertices: np.ndarray, vertex_parts: np.ndarray,
                  vertex_weights: np.ndarray, parts: int, body: float, rigging: str, tau: float,
                  bones_per_splat: int) -> tuple[RiggedSplats, torch.Tensor, np.ndarray]:
    """The reference splats rigged to the model at its reference pose ``q_ref``: with
    ``rigging`` "template" each splat takes the skinning weights of the nearest vertex of its
    part, else weights from its distances to the bones that dominate its part (``tau``: the
    falloff length). Splats labelled background belong to no bone and are dropped. Returns
    the rigged splats, which splats were kept (bool), and the kept splats' parts."""
    keep = fitted.labels > 0
    part_of = fitted.labels[keep].cpu().numpy()
    ref64 = fitted.splats.select(keep).to(dtype=torch.float64)
    means = ref64.means.cpu().numpy()
    if rigging == "template":
        W = vertex_weights[nearest_in_part(means, part_of, vertices, vertex_parts)]
    else:
        heads, tails = rig.segments(q_ref, 0.02 * body)
        W = rig_weights(means, heads, tails, tau, part_bones(vertex_parts, vertex_weights, parts)[part_of])
    return RiggedSplats.from_dense(ref64, W, rig.frames(q_ref), rig.rest_frames(), bones_per_splat), keep, part_of

def windows(numbers, r0: int, batch: int, max_gap: int) -> list[list[int]]:
    """The order tracking visits the frames in: batches of up to ``batch`` consecutive frame
    indices outwards from the reference ``r0`` (forwards, then backwards), never across a gap
    of more than ``max_gap`` in the recorded frame ``numbers`` (T,)."""
    return [w for order in (range(r0 + 1, len(numbers)), range(r0 - 1, -1, -1))
            for w in frame_batches(numbers, order, batch, max_gap)]


@dataclass
class Tracked:
    """:func:`track_sequence`'s result: coordinates (T, D), and per frame the final loss, the
    iterations and seconds taken (the reference frame's left 0), and the restarts after gaps."""

    q: torch.Tensor
    losses: np.ndarray
    iterations: np.ndarray
    seconds: np.ndarray
    restarts: int


def track_sequence(rigged: RiggedSplats, rig, q_init: torch.Tensor, tracked: torch.Tensor, limits: torch.Tensor,
                   views: list[Views], body: float, s: TrackSettings, r0: int, numbers, on_window=None) -> Tracked:
    """Every frame but the reference ``r0`` tracked (:func:`track_frames`) in the
    :func:`windows` order: each window starts from the frame before it, at constant velocity
    (``s.extrapolate``) when the two before it are consecutive, and is anchored to it; after a
    gap in the frame ``numbers`` it starts afresh from ``q_init`` (T, D), tied to nothing.
    ``on_window(n)`` after each window of n frames."""
    T = len(q_init)
    near = lambda a, b: abs(int(numbers[a]) - int(numbers[b])) <= s.max_gap_frames  # noqa: E731
    q = q_init.clone()
    losses, iters, seconds = np.zeros(T), np.zeros(T, int), np.zeros(T)
    restarts = 0
    for window in windows(numbers, r0, s.batch_frames, s.max_gap_frames):
        step = 1 if window[0] > r0 else -1
        prev, before = window[0] - step, window[0] - 2 * step
        if near(window[0], prev):  # from the frame before, at constant velocity
            joined = s.extrapolate and (before - r0) * step >= 0 and near(prev, before)
            velocity = q[prev] - q[before] if joined else torch.zeros_like(q[prev])
            start = torch.stack([q[prev] + (k + 1) * velocity for k in range(len(window))])
            anchor = q[prev]
        else:  # after a gap: from the initial pose, tied to nothing before
            start, anchor = q_init[window].clone(), None
            restarts += 1
        t0 = time.perf_counter()
        q_w, hist = track_frames(rigged, rig, start, q_init[window].clone(), tracked, limits,
                                 [views[t] for t in window], body, s, anchor=anchor)
        q[window] = q_w
        for t in window:
            seconds[t], losses[t], iters[t] = (time.perf_counter() - t0) / len(window), \
                hist[-1] if hist else np.nan, len(hist)
        if on_window is not None:
            on_window(len(window))
    return Tracked(q, losses, iters, seconds, restarts)


def tracked_index(cfg_dofs: list[str], names: list[str], where: str) -> torch.Tensor:
    """The coordinates named in ``track_gs.dofs`` (names or shell patterns such as
    ``*_coxa_?``), in the model's order; every one when the list is empty."""
    if not cfg_dofs:
        return torch.arange(len(names))
    import fnmatch

    chosen = set()
    for entry in cfg_dofs:
        hits = [i for i, n in enumerate(names) if fnmatch.fnmatchcase(n, entry)]
        if not hits:
            raise AnimreconError(f"{where}: track_gs.dofs: '{entry}' is not a coordinate of the model "
                                 f"({', '.join(names[:8])} ...)")
        chosen.update(hits)
    return torch.tensor(sorted(chosen))


@dataclass
class Subject:
    """What track-gs tracks: a rig, its initial coordinates (T, D), its surface at the
    reference pose (world vertices, faces, colours, the part of each vertex (0: background)
    and the vertices' blend weights over the bones (N, B)), the number of parts, the unit of
    length, and the pose datasets to write for coordinates q."""

    rig: object
    q_init: torch.Tensor
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    vertex_parts: np.ndarray
    vertex_weights: np.ndarray
    parts: int
    units: str
    pose_data: Callable[[torch.Tensor], dict]
    fps: float | None = None  # the frame rate --init records, if it does
    frames: np.ndarray | None = None  # the frame numbers --init records, if it does (else 0 .. T-1)


def initial_splats(subject: Subject, n: int, seed: int, device) -> tuple:
    """``n`` splats sampled on the subject's surface at the reference pose (its ``vertices``,
    ``faces``, ``colors`` and ``vertex_parts``), each labelled with
    the part of the face it was sampled on (where parts overlap, as two capsules at a joint
    do, the nearest vertex may be the other part's), and the body's size (bounding-box diagonal)."""
    V = subject.vertices
    splats, face = surface_splats(V, subject.faces, subject.colors, n, np.random.default_rng(seed))
    labels = torch.as_tensor(subject.vertex_parts[subject.faces[face, 0]], device=device)
    return splats.to(device=device, dtype=torch.float32), labels, float(np.linalg.norm(V.max(0) - V.min(0)))


def frame_views(cam, paths: dict, numbers: np.ndarray, r0: int, parts: int, cfg, device) -> list[Views]:
    """Each frame's views at ``track_gs.render_px`` on the longer side (undistorted, cropped
    around the mask with ``track_gs.crop``; the part labels on the reference frame ``r0``'s)."""
    from animrecon.io.cameras import cameras_of
    from animrecon.io.views import track_views

    W, H = (int(v) for v in cam["image_size"][0])
    size = (cfg.render_px, max(1, round(cfg.render_px * H / W))) if W >= H else \
        (max(1, round(cfg.render_px * W / H)), cfg.render_px)
    images, mks, cams, labels = track_views(cameras_of(cam), paths["masks"], paths["frames"], size, numbers, cfg.crop,
                                            paths.get("parts"), parts)
    white = torch.ones(3, device=device)
    dev = lambda x: torch.as_tensor(x).float().to(device)  # noqa: E731
    views = [Views(cams[i].to(device, torch.float32), dev(images[i]), dev(mks[i]), white) for i in range(len(numbers))]
    if labels is not None:
        views[r0].parts = labels[r0].to(device)
    return views


def splat_datasets(ref, rigged, part_of: np.ndarray) -> dict[str, np.ndarray]:
    """The ``splats/*`` datasets of ``animrecon.track``: the reference splats (float64), their
    bones, skinning weights and parts."""
    ref = ref.to(device="cpu")
    return {"splats/means": ref.means.numpy(), "splats/quats": ref.quats.numpy(), "splats/scales": ref.scales.numpy(),
            "splats/opacities": ref.opacities.numpy(), "splats/colors": ref.colors.numpy(),
            "splats/bones": rigged.bones.cpu().numpy(), "splats/weights": rigged.weights.cpu().numpy(),
            "splats/parts": part_of}

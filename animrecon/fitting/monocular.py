"""4D-Animal: the template fitted to one camera's dense 2D cues, without keypoints, no files.

Parameters as in :mod:`animrecon.fitting.multiview` (shared per-bone scales beta, global scale s
and per-vertex colours f; per frame theta_t, phi_t, gamma_t: free, or from the feature network
:class:`FrameNet` with ``per_frame: network``), posed by the template's LBS and seen by one
camera (static, or moving: a pose per frame), its intrinsics at the render size.

Energy (:mod:`animrecon.core.losses`, each optional with its cue): L_obj, the two-way Chamfer
of the mask's pixels and the projected vertices (``obj_vertices`` of them; hidden vertices, by
the renderer's face buffer, weighted ``hidden_weight``); L_pix, correspondences (CSE) against their vertices'
projections; L_time, point tracks against the vertex nearest where each starts; L_part, per
part mask the Chamfer of its pixels and its template region's projected vertices; the soft
silhouette (against the masks' :func:`animrecon.render.mesh.outline_target`) and colour
terms of the multi-view fit (the colours an albedo lit by ambient light and one directional
light fixed to the camera or the world, ``light``); symmetry, joint limits and smoothness
(of the joint angles, and L_root, the root's acceleration in body lengths: one camera sees
depth least, and a free frame's wobbles along it);
with ``offsets``, per-vertex offsets of the rest surface held by L_lap (their Laplacian) and
L_offset (their size; in body lengths: a Laplacian alone lets a linear field of offsets, a
uniform growth among them, cost nothing); with ``floor``, L_floor, the lowest vertex's
height above the floor in every frame (a walking animal has a foot down), which fixes the
depth along the camera's ray that one view sees by size alone.
Lengths are in half image sides (L_obj, squared) or image sides (L_pix, L_time), so the
weights carry no unit and do not change with the render size.

Start: each frame's pose by RANSAC-PnP of its confident correspondences against the rest
template (:func:`animrecon.core.sfm.pose_from_correspondences`), or without correspondences
of its part masks' centroids against their template regions' (4 parts or more); a frame
without enough takes its nearest neighbour's; with neither, the template is centred on the
mask at the depth where it covers the mask's extent. With ``floor``, each frame is then slid
along its camera's ray until the rest template's lowest vertex rests on the floor.

One camera cannot tell a larger animal from a nearer one: the global scale stays the
template's unless ``fit_scale``, or is the one at which ``scale_keypoints`` lie
``scale_length`` apart (a length measured on the animal). The per-bone scales beta are the
template's unless ``fit_proportions`` (one view constrains them little: fitted, they drifted
3% small on the PIG fly-around), and then proportions: without ``fit_scale`` their
geometric mean is held at 1, else they would carry the size the global scale does not.

Schedule (``staged``, the paper's milestones at 3, 10, 20 and 60 % of the steps): global poses
and scale alone, then joint angles and bone scales, then colours and vertex offsets; L_obj's
weight rises 1 -> 100 -> 500 -> 800 (of 800), and the soft silhouette's with it; L_pix's falls
tenfold twice to ``pix_final`` (the paper's 5 -> 0.1 -> 0.01 of 5; by default it stays at 5:
at 0.01 the silhouette alone chose wrong poses the correspondences disagreed with); L_time's
rises from 1 % to all of it at the first milestone; L_part's falls to 1e-4 of it there; the
joints' smoothness holds a tenth of its weight until the last milestone, so that the legs
reach their swing before it is smoothed (at its full weight from the start, a fit from the
rest pose stopped short of the swing, in a minimum of its own: docs/monocular.md).
``one-step``: every parameter and the final weights
from the first step (the ablation). Each step fits a window of ``batch_frames`` consecutive
frames (Adam with cosine decay, :func:`animrecon.fitting.adam.adam`; a free frame's
parameters move only at the steps whose window holds it, its ``rows`` groups), a per-frame
term weighted by the share of a full window's frames it holds (:func:`window_shares`).

Held out (``held_out`` [15, 5], 4D-Animal's protocol): blocks of fitted frames, then frames
whose cues are never read (in the windows, the priors alone hold them); their poses then
come between the fitted ones around them (:func:`interpolated`, a cubic through two fitted
frames each side), so rendering them tests what the fit predicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from animrecon.core import losses as L
from animrecon.core.cameras import Cameras, project
from animrecon.core.rotations import matrix_to_rotvec
from animrecon.core.sfm import pose_from_correspondences
from animrecon.fitting.adam import adam
from animrecon.fitting.multiview import Shape
from animrecon.models.template import Poses, Template
from animrecon.render.mesh import lambert, outline_target, render_mesh, vertex_normals, visible_vertices

MONO_TERMS = ("obj", "pix", "time", "part", "mask", "rgb", "sym", "kine", "temp", "root", "lap", "offset", "floor")
MILESTONES = (0.03, 0.1, 0.2, 0.6)  # of the step budget: 300, 1000, 2000 and 6000 of the paper's 10,000


@dataclass
class MonoData:
    """One camera's cues at the render size: the camera (one entry, or one per frame for a
    moving camera); masks (T, h, w) in 0..1 and their
    sampled pixels (per frame (M, 2)); RGB (T, h, w, 3) or None; correspondences (pixels
    (T, P, 2), vertices (T, P) long (-1: none), confidences (T, P)) or None; tracks
    (positions (N, T, 2), visibility (N, T) bool) or None; the background colour; part-mask
    pixels with their regions, and each vertex's region, or None; per-frame image features
    (T, D) or None."""

    cameras: Cameras
    masks: torch.Tensor
    mask_points: list[torch.Tensor]
    images: torch.Tensor | None = None
    corr: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
    tracks: tuple[torch.Tensor, torch.Tensor] | None = None
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    parts: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None  # per frame part pixels (M, 2), regions (M,)
    vertex_region: torch.Tensor | None = None  # (N,) each vertex's region (:func:`part_regions`)
    features: torch.Tensor | None = None  # (T, D) per-frame image features for :class:`FrameNet`


@dataclass
class MonoSettings:
    """The ``fit_monocular`` config section's values by name (``config.settings_for``)."""

    weights: dict[str, float]
    schedule: str
    pix_final: float  # L_pix's share of its weight at the schedule's end (the paper's 0.002)
    iters: int
    batch_frames: int
    lr: float
    patience: int
    tol: float
    sigma: float
    gamma: float
    hidden_weight: float
    confidence: float
    obj_vertices: int  # vertices L_obj and L_part compare (a fixed draw; all when the template has fewer)
    fit_scale: bool  # one camera cannot tell size from depth: off, the template keeps its own size
    fit_proportions: bool  # per-bone scales too (off: the template's proportions)
    light: str  # the colours' light: fixed to the "camera", to the "world", or "none"
    scale_keypoints: list[str]  # two keypoints measured on the animal (scale_length apart): its size
    scale_length: float
    per_frame: str  # "free" or "network" (:class:`FrameNet`)
    offsets: bool  # per-vertex offsets of the rest surface, in the schedule's last phase
    held_out: list[int]  # [train, test]: 4D-Animal's blocks of fitted and held-out frames; []: none
    floor: list[float]  # [a, b, c, d]: the plane the animal stands on, in the world frame; []: none


def schedule_factors(step: int, iters: int, staged: bool, pix_final: float) -> dict[str, float]:
    """Each scheduled term's share of its weight at ``step`` of ``iters`` (the cue terms, the soft
    silhouette and the joints' smoothness ``temp``; a term not named keeps all of it; see the
    module doc); L_pix's steps down tenfold at the second and third milestones to ``pix_final``
    (the paper's 0.002; 1: it never falls)."""
    if not staged:
        return {"obj": 1.0, "mask": 1.0, "pix": pix_final, "time": 1.0, "part": 1e-4, "temp": 1.0}
    m1, m2, m3, m4 = (round(m * iters) for m in MILESTONES)
    obj = 1 / 800 if step < m1 else 100 / 800 if step < m2 else 500 / 800 if step < m4 else 1.0
    pix = 1.0 if step < m2 else min(1.0, 10 * pix_final) if step < m3 else pix_final
    return {"obj": obj, "mask": obj, "pix": pix, "time": 0.01 if step < m1 else 1.0, "part": 1.0 if step < m1 else 1e-4,
            "temp": 0.1 if step < m4 else 1.0}


def step_budget(iters: int, frames: int, batch_frames: int) -> int:
    """The steps of a fit of ``frames`` in windows of ``batch_frames``: ``iters``, or for 0
    enough for each frame to be in 32 windows, and at least 400. A frame's free parameters
    move only when a window holds it: PIG fly-around, 200 frames, 400 steps (16 windows a
    frame) held-out IoU 0.884, PSNR 23.53 dB, MPJPE 3.85%; 800 steps 0.905, 23.82, 3.47%."""
    return iters or max(400, round(32 * frames / batch_frames))


def window_shares(counts: dict[str, int], frames: int, full: int) -> dict[str, float]:
    """Each per-frame term's share of its weight in a window of ``frames`` consecutive frames
    (a full one holds ``full``): the frames (``counts``: how many a cue term has), pairs
    (``temp``) or triples (``root``) it holds over a full window's. A term is a mean over the
    window, so without this a frame's gradient is larger the shorter its window, and the
    frames at a block's ends, in windows cut to the block, get larger ones at some steps and
    smaller at others: Adam, whose step follows the gradient's running root mean square, moved
    them less (measured at 200 frames, 400 steps: a block's first and last frames covered
    their masks with 0.88 against 0.94 inside it, and the held-out frames filled from them
    0.830; with the shares 0.91 and 0.874)."""
    return {k: n / full for k, n in counts.items()} | {"temp": max(frames - 1, 0) / max(full - 1, 1),
                                                      "root": max(frames - 2, 0) / max(full - 2, 1)}


def part_regions(part_names: list[str], regions: dict[str, list[str]]) -> np.ndarray:
    """Each template part's region (P,): the parts a region lists share the lowest of their
    indices, the others keep their own (0, the background, stays 0). ValueError for a part
    name the template lacks or a part in two regions."""
    out = np.arange(len(part_names))
    seen: dict[str, str] = {}
    for region, members in regions.items():
        for m in members:
            if m not in part_names:
                raise ValueError(f"region {region}: '{m}' is not a part of the template ({', '.join(part_names)})")
            if m in seen:
                raise ValueError(f"'{m}' is in regions {seen[m]} and {region}")
            seen[m] = region
        idx = [part_names.index(m) for m in members]
        out[idx] = min(idx) if idx else 0
    return out


def doubtful_frames(terms: np.ndarray, z: float = 4.0, ratio: float = 1.5) -> tuple[np.ndarray, float]:
    """The frames whose correspondences the fit meets far worse than the sequence's typical
    frame, and their residual's median over the sequence's median: terms (T, len(MONO_TERMS))
    as :meth:`MonocularFit.frame_terms` gives them; a frame's L_pix more than ``z`` robust
    standard deviations (1.4826 MAD) and ``ratio`` times above the median. A stretch of such
    frames is a wrong pose (a leg crossed or a body turned) that the silhouette and colour
    prefer, where L_pix weighs little at the final weights (restarted from the frames around
    it, it came nearer the truth at a higher energy): measured on the PIG fly-around at 6 degrees a frame (200
    frames), frames 60-63 at 2.0-2.5 times the median had joint errors of 7-14% of the body
    (the median frame 4.2%). Without correspondences (L_pix NaN): none."""
    v = terms[:, MONO_TERMS.index("pix")]
    ok = np.isfinite(v)
    if ok.sum() < 5:
        return np.zeros(0, np.int64), 1.0
    med = float(np.median(v[ok]))
    mad = 1.4826 * float(np.median(np.abs(v[ok] - med)))
    bad = np.flatnonzero(ok & (v > med + z * mad) & (v > ratio * med))
    return bad, float(np.median(v[bad]) / max(med, 1e-12)) if len(bad) else 1.0


def floor_plane(plane: list[float]) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The floor [a, b, c, d] (a x + b y + c z + d = 0, (a, b, c) up) as its unit normal and
    offset, so that n . x + d is a point's height above it; None for []. ValueError naming
    the setting for anything else."""
    if not plane:
        return None
    p = np.asarray(plane, dtype=float)
    if p.shape != (4,) or not np.isfinite(p).all() or np.linalg.norm(p[:3]) == 0:
        raise ValueError(f"floor {list(plane)}: expected [a, b, c, d], the plane a x + b y + c z + d = 0 with "
                         "(a, b, c) pointing up, e.g. [0, 0, 1, 0]")
    p = p / np.linalg.norm(p[:3])
    return torch.as_tensor(p[:3]), torch.as_tensor(p[3])


def held_out_split(T: int, held_out: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(fitted, held-out) frame indices: :func:`animrecon.core.metrics.held_out_blocks` for
    ``held_out`` = [train, test], every frame fitted for []."""
    from animrecon.core.metrics import held_out_blocks

    if not held_out:
        return np.arange(T), np.zeros(0, np.int64)
    if len(held_out) != 2:
        raise ValueError(f"held_out {held_out}: expected [fitted, held out], e.g. [15, 5]")
    train, held = held_out_blocks(T, *held_out)
    if len(train) == 0:
        raise ValueError(f"held_out {held_out}: no frame of {T} is fitted")
    return train, held


def interpolated(poses: Poses, fitted: np.ndarray, support: int = 2) -> Poses:
    """``poses`` with the frames that were not fitted filled in from the fitted ones around
    them: per gap, a cubic in time fitted by least squares to the ``support`` fitted frames
    before it and after it (a line, two frames, meets a walking leg's swing only at its ends:
    measured from the truth, a held-out frame's IoU 0.90 -> 0.95; wider supports smooth the gait away), rotations (the root's and
    each joint's) as rotation vectors relative to the pose just before the gap, translations as
    they are. Before the first (after the last) fitted frame: its pose."""
    from animrecon.core.rotations import rotvec_to_matrix

    T = len(poses.translation)
    fitted = np.asarray(fitted)
    if len(fitted) == T:
        return poses
    theta, rot, trans = (x.detach().clone() for x in (poses.theta, poses.rotation, poses.translation))
    missing = np.setdiff1d(np.arange(T), fitted)
    after = np.searchsorted(fitted, missing)  # each missing frame's first fitted frame after it
    for gap in np.unique(after):
        frames = torch.as_tensor(missing[after == gap])
        if gap == 0 or gap == len(fitted):
            g = int(fitted[min(gap, len(fitted) - 1)])
            theta[frames], rot[frames], trans[frames] = theta[g].clone(), rot[g].clone(), trans[g].clone()
            continue
        near = fitted[max(0, gap - support):gap + support]
        at = torch.as_tensor(near)
        lo = int(fitted[gap - 1])
        span = float(near[-1] - near[0])
        x = torch.as_tensor((near - lo) / span, dtype=trans.dtype)
        xs = (frames.to(trans.dtype) - lo) / span
        deg = min(3, len(near) - 1)
        A, As = (torch.stack([v ** k for k in range(deg + 1)], 1) for v in (x, xs))

        def fill(values: torch.Tensor) -> torch.Tensor:  # (n, ...) at the support -> (m, ...) in the gap
            coef = torch.linalg.lstsq(A, values.reshape(len(near), -1)).solution
            return (As @ coef).reshape(len(frames), *values.shape[1:])

        def turned(rv: torch.Tensor) -> torch.Tensor:  # rotation vectors (T, ..., 3), relative to frame lo
            base = rotvec_to_matrix(rv[lo])
            rel = matrix_to_rotvec(base.transpose(-1, -2) @ rotvec_to_matrix(rv[at]))
            return matrix_to_rotvec(base @ rotvec_to_matrix(fill(rel)))

        theta[frames], rot[frames] = turned(theta), turned(rot)
        trans[frames] = fill(trans[at])
    return Poses(theta, rot, trans)


def frame_encoding(T: int, dims: int = 8) -> torch.Tensor:
    """4D-Animal's positional encoding of the frame index (T, dims): the sine and cosine of
    pi 2^k t / T for k < dims / 2, so the slowest pair spans the sequence once."""
    t = torch.arange(T, dtype=torch.float64)[:, None] / max(T, 1)
    w = torch.pi * 2.0 ** torch.arange(dims // 2, dtype=torch.float64)
    return torch.cat([torch.sin(t * w), torch.cos(t * w)], 1)


class FrameNet(torch.nn.Module):
    """The feature network (4D-Animal): a frame's input, its image features (z-scored over the
    sequence; any backbone) beside the 8-d :func:`frame_encoding` of its index, is reduced to
    ``width`` by a layer, goes through one hidden layer, and two output layers give the root's
    correction (rotation vector; translation in body lengths) and the joint angles'. They are
    added to the start poses (``base``), and start at zero, so the net starts at the start. A
    frame's pose is a smooth function of its index and features, so neighbouring frames (and
    held-out ones between them) are tied where free per-frame parameters are not."""

    def __init__(self, T: int, bones: int, features: torch.Tensor | None = None, width: int = 64):
        super().__init__()
        x = frame_encoding(T)
        if features is not None:
            f = features.detach().double().cpu()
            x = torch.cat([(f - f.mean(0)) / f.std(0).clamp(min=1e-8), x], 1)
        self.register_buffer("x", x)
        self.reduce, self.hidden = torch.nn.Linear(x.shape[1], width), torch.nn.Linear(width, width)
        self.root, self.joints = torch.nn.Linear(width, 6), torch.nn.Linear(width, 3 * bones)
        for layer in (self.root, self.joints):
            torch.nn.init.zeros_(layer.weight)
            torch.nn.init.zeros_(layer.bias)

    def trunk(self) -> list[torch.nn.Parameter]:
        return [*self.reduce.parameters(), *self.hidden.parameters()]

    def forward(self, base: Poses, frames: list[int], body: float) -> Poses:
        h = torch.relu(self.hidden(torch.relu(self.reduce(self.x[frames]))))
        r, j = self.root(h), self.joints(h)
        b = base.select(frames)
        return Poses(b.theta + j.reshape(b.theta.shape), b.rotation + r[:, :3], b.translation + body * r[:, 3:])


class MonocularFit:
    """The fit of one template to one camera's cues (see the module doc)."""

    def __init__(self, template: Template, data: MonoData, settings: MonoSettings, seed: int = 0):
        self.template, self.data, self.s = template, data, settings
        self.like = dict(dtype=template.vertices.dtype, device=template.vertices.device)
        self.free = template.free_axes.to(**self.like)
        self.known = self._known_length()
        self.rest = template(template.rest_params()).vertices.detach() * self._size_at_rest()
        span = self.rest.amax(0) - self.rest.amin(0)
        self.body = float(span.norm())
        W, H = data.cameras.size
        self.half, self.side = max(W, H) / 2, float(max(W, H))
        self.T = data.masks.shape[0]
        self.target = outline_target(data.masks, settings.sigma)  # what the soft silhouette is compared with
        self.train, self.held = held_out_split(self.T, settings.held_out)
        self.unread = set(self.held.tolist())  # frames whose cues are never read
        self.gen = torch.Generator().manual_seed(seed)
        N = len(self.rest)
        self.obj = torch.arange(N, device=self.rest.device) if N <= settings.obj_vertices else \
            torch.randperm(N, generator=self.gen)[:settings.obj_vertices].sort().values.to(self.rest.device)
        self.step = 0
        f = template.faces
        e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).sort(1).values
        self.edges = torch.unique(e, dim=0)  # the mesh's undirected edges, for L_lap
        self.plane = floor_plane(settings.floor)

    # ----------------------------------------------------------------------------- start
    def initial_poses(self) -> tuple[Poses, np.ndarray]:
        """Each frame's global pose from PnP of its correspondences, with theta at rest, and
        which frames PnP posed (the others, held-out frames too, copy their nearest posed
        frame, see the module doc)."""
        def at(f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            c = self.data.cameras.at_frame(f)
            return tuple(x[0].detach().cpu().double().numpy() for x in (c.K, c.R, c.t))
        rest = self.rest.cpu().numpy()
        R = np.zeros((self.T, 3, 3))
        t = np.zeros((self.T, 3))
        posed = np.zeros(self.T, bool)
        centres = None  # each template region's rest centroid, for the part-mask start
        if self.data.corr is None and self.data.vertex_region is not None:
            region = self.data.vertex_region.cpu().numpy()
            centres = {int(r): rest[region == r].mean(0) for r in np.unique(region)}
        for f in self.train:  # a held-out frame's cues are never read
            cue = self._pnp_cues(f, rest, centres)
            if cue is None:
                continue
            K, Rc, tc = at(f)
            est = pose_from_correspondences(cue[0], cue[1], K, threshold_px=cue[2], min_inliers=cue[3])
            if est is not None:
                R[f], t[f] = Rc.T @ est[0], Rc.T @ (est[1] - tc)
                posed[f] = True
        if posed.any():
            have = np.flatnonzero(posed)
            for f in np.flatnonzero(~posed):
                g = have[np.abs(have - f).argmin()]
                R[f], t[f] = R[g], t[g]
        else:
            for f in range(self.T):
                g = self.train[np.abs(self.train - f).argmin()]
                R[f], t[f] = self._centred(g, *at(g), rest)
        if self.plane is not None:
            t = self._on_floor(R, t, rest, at)
        f64 = lambda x: torch.as_tensor(x, **self.like)  # noqa: E731
        B = self.template.num_bones
        return Poses(torch.zeros(self.T, B, 3, **self.like), matrix_to_rotvec(f64(R)), f64(t)), posed

    def _on_floor(self, R: np.ndarray, t: np.ndarray, rest: np.ndarray, at) -> np.ndarray:
        """The translations ``t`` (T, 3) of the rest template posed by ``R``, ``t`` moved along
        each frame's ray from the camera (``at``: frame -> K, R, t) until its lowest vertex
        rests on the floor: PnP sees the depth by the template's size alone. A frame whose
        ray runs nearly along the floor keeps its depth."""
        n, d0 = (x.cpu().double().numpy() for x in self.plane)
        out = t.copy()
        for f in range(self.T):
            _, Rc, tc = at(f)
            ray = t[f] - (-Rc.T @ tc)  # from the camera's centre to the root
            along = float(n @ ray) / max(float(np.linalg.norm(ray)), 1e-12)
            if abs(along) < 0.05:
                continue
            low = float(((rest @ R[f].T + t[f]) @ n).min() + d0)
            out[f] = t[f] - low / along * ray / np.linalg.norm(ray)
        return out

    def _pnp_cues(self, f: int, rest: np.ndarray, centres: dict[int, np.ndarray] | None
                  ) -> tuple[np.ndarray, np.ndarray, float, int] | None:
        """Frame ``f``'s 2D-3D matches for PnP, its inlier threshold (render px) and the
        inliers it needs: the confident correspondences and their rest vertices; without
        correspondences, the centroids of the frame's part masks and of their template
        regions' rest vertices (``centres``; 4 or more regions; a centroid is rougher than a vertex, and
        a far leg's mask is only its visible part: a loose threshold). Regions whose centroids
        lie near a plane (the bee's head, thorax and abdomen in a row, its legs below) are not
        used: centroids that rough would pose them either way up. None: nothing to pose by."""
        d = self.data
        if d.corr is not None:
            xy, vid, conf = (x[f].cpu().numpy() for x in d.corr)
            ok = (vid >= 0) & (conf > self.s.confidence)
            return xy[ok], rest[vid[ok]], max(2.0, self.side / 60), 6
        if d.parts is None or centres is None:
            return None
        xy, lab = d.parts[0][f].cpu().numpy(), d.parts[1][f].cpu().numpy()
        regions = [int(r) for r in np.unique(lab) if int(r) in centres]
        if len(regions) < 4:
            return None
        pixels = np.stack([xy[lab == r].mean(0) for r in regions])
        points = np.stack([centres[r] for r in regions])
        spread = np.linalg.svd(points - points.mean(0), compute_uv=False)
        if spread[2] < 0.1 * spread[0]:
            return None
        return pixels, points, self.side / 10, 4

    def _centred(self, f: int, K, Rc, tc, rest) -> tuple[np.ndarray, np.ndarray]:
        """The rest template facing the camera's axes, its centre on the mask's centroid, at
        the depth where its size matches the mask's extent."""
        pts = self.data.mask_points[f].cpu().numpy()
        if len(pts) == 0:
            pts = np.array([[K[0, 2], K[1, 2]]])
        centre = pts.mean(0)
        extent = max(float(np.linalg.norm(pts.max(0) - pts.min(0))), 1.0)
        depth = K[0, 0] * self.body / extent
        ray = np.linalg.solve(K, np.array([centre[0], centre[1], 1.0]))
        t_cam = ray * depth - rest.mean(0)  # in the camera frame, the template's axes the camera's
        return Rc.T, Rc.T @ (t_cam - tc)

    def initial_shape(self) -> Shape:
        """The template's proportions, size (or the measured length's) and colours, and with
        ``light`` one unlit at first, from the camera (at the first frame, for a world light)."""
        B = self.template.num_bones
        light = None
        if self.s.light != "none":
            towards = torch.tensor([0.0, 0.0, -1.0], **self.like)  # from the surface to the camera, in its frame
            if self.s.light == "world":
                towards = self.data.cameras.at_frame(0).R[0].to(**self.like).T @ towards
            light = torch.cat([towards, torch.zeros(1, **self.like)])
        return Shape(torch.ones(B, 3, **self.like), torch.full((3,), self._size_at_rest(), **self.like),
                     self.template.vertex_colors.to(**self.like).clone(), light=light)

    def lit(self, colors: torch.Tensor, vertices: torch.Tensor, camera: Cameras, light: torch.Tensor | None
            ) -> torch.Tensor:
        """The colours (N, 3) of the posed ``vertices`` under ``light`` (:func:`animrecon.render.mesh.lambert`:
        its direction in the camera's frame or the world's, ``light``), as ``camera`` sees them."""
        if light is None:
            return colors
        n = vertex_normals(vertices, self.template.faces.to(vertices.device))
        if self.s.light == "camera":
            n = n @ camera.R[0].to(n).T
        light = light.to(n)
        share = light[3] - (light[3] - light[3].clamp(0, 1)).detach()  # clamped, its gradient passed: it can come back
        return lambert(colors.to(n), n, light[:3] / light[:3].norm().clamp(min=1e-12), share)

    def _known_length(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float] | None:
        """What :meth:`_size` needs of ``scale_keypoints``: the vertices (R,) the two are made of,
        their skinning weights and the two keypoints' rows (2, R) of the keypoint map, and
        ``scale_length``; None when unset; ValueError
        naming the setting for a keypoint the template lacks, a length that is not positive,
        or ``fit_scale`` beside them (the size is then known, not fitted)."""
        names, length = self.s.scale_keypoints, self.s.scale_length
        if not names and not length:
            return None
        kp = self.template.keypoint_names
        if len(names) != 2 or any(n not in kp for n in names):
            raise ValueError(f"scale_keypoints {names}: expected two keypoints of the template ({', '.join(kp)})")
        if length <= 0:
            raise ValueError(f"scale_length {length}: the measured distance of {names[0]} and {names[1]}, > 0")
        if self.s.fit_scale:
            raise ValueError("fit_scale: the size is known (scale_keypoints, scale_length), so it is not fitted")
        M = self.template.keypoint_map.to_dense()[[kp.index(n) for n in names]].to(**self.like)  # (2, N)
        rows = M.abs().sum(0).nonzero()[:, 0]
        return rows, self.template.row_weights(rows), M[:, rows], float(length)

    def _size_at_rest(self) -> float:
        """The global scale at which the rest template's ``scale_keypoints`` lie ``scale_length``
        apart (1 without them)."""
        return 1.0 if self.known is None else float(self._size(torch.ones(self.template.num_bones, 3, **self.like))[0])

    def _size(self, beta: torch.Tensor, offsets: torch.Tensor | None = None) -> torch.Tensor:
        """The global scale that makes the known length hold with these bone proportions (and
        offsets): the two keypoints' distance in the rest pose, differentiable in both; only the
        vertices they are made of are posed (this runs at every step)."""
        rows, weights, M, length = self.known
        params = self.template.rest_params()
        params.beta, params.offsets = beta, offsets
        kp = M @ self.template.forward_rows(params, rows, weights)
        return (length / (kp[0] - kp[1]).norm()).expand(3)

    # ----------------------------------------------------------------------------- energy
    def _cue_terms(self, frames: list[int], poses: Poses, shape: Shape, colours: bool):
        """Each cue term (unweighted) of each of the consecutive ``frames`` (poses: theirs), as
        {term: {frame: value}} (L_time under the later frame of each pair), and the params."""
        d, s, t = self.data, self.s, self.template
        w = s.weights
        params = self._params(shape, poses)
        out = t(params)
        dtype = d.cameras.K.dtype
        terms: dict[str, dict[int, torch.Tensor]] = {k: {} for k in ("obj", "pix", "part", "mask", "rgb", "time", "floor")}
        if self.plane is not None and w.get("floor", 0) > 0:  # a prior on every frame, held-out ones too
            n, d0 = (x.to(out.vertices) for x in self.plane)
            low = (out.vertices @ n + d0) / self.body
            terms["floor"] = {f: L.floor_contact(low[i:i + 1]) for i, f in enumerate(frames)}
        previous = None
        colors = shape.colors.clamp(0, 1).to(dtype) if colours and d.images is not None and w.get("rgb", 0) > 0 else None
        for i, f in enumerate(frames):
            if f in self.unread:  # a held-out frame: its pose feels the priors alone
                previous = None
                continue
            V = out.vertices[i].to(dtype)
            cam = d.cameras.at_frame(f)
            uv = project(V, cam.K[0], cam.dist[0], cam.R[0], cam.t[0])
            lit = None if colors is None else self.lit(colors, V, cam, shape.light)
            r = render_mesh(V, t.faces, cam, colors=lit, sigma=s.sigma, gamma=s.gamma, background=d.background)
            seen = visible_vertices(r.face_index, t.faces, len(V))[0]
            wv = torch.where(seen, 1.0, s.hidden_weight).to(dtype)
            o = self.obj
            if w.get("obj", 0) > 0:
                terms["obj"][f] = L.chamfer_2d(uv[o], d.mask_points[f].to(dtype), wv[o], scale=self.half, margin=0.5)
            if d.parts is not None and w.get("part", 0) > 0:
                terms["part"][f] = L.part_chamfer(uv[o], d.vertex_region[o], d.parts[0][f].to(dtype), d.parts[1][f],
                                                  wv[o], scale=self.half, margin=0.5)
            if w.get("mask", 0) > 0:
                terms["mask"][f] = L.silhouette_l2(r.silhouette[0], self.target[f])
            if colors is not None:
                terms["rgb"][f] = L.rgb_l1(r.rgb[0], d.images[f], r.silhouette[0])
            if d.corr is not None and w.get("pix", 0) > 0:
                xy, vid, conf = (x[f] for x in d.corr)
                ok = vid >= 0
                terms["pix"][f] = L.correspondence_l2(uv[vid[ok]], xy[ok], conf[ok], s.confidence, scale=self.side)
            if d.tracks is not None and w.get("time", 0) > 0 and previous is not None:
                g, uv_g, seen_g = previous  # the frame before, in this window
                txy, tvis = d.tracks
                terms["time"][f] = L.track_l2(uv_g, uv, seen_g, txy[:, g], txy[:, f], tvis[:, g] & tvis[:, f],
                                              scale=self.side)
            previous = (f, uv.detach(), seen)
        return terms, params

    def _priors(self, shape: Shape, theta: torch.Tensor, translation: torch.Tensor) -> dict[str, torch.Tensor]:
        t = self.template
        done = {"sym": L.symmetry(shape.beta, t.bone_pairs), "kine": L.joint_limits(theta, t.joint_limits),
                "temp": L.temporal(theta), "root": L.acceleration(translation / self.body)}
        if shape.offsets is not None:  # in body lengths: the weights carry no unit
            done["lap"] = L.laplacian(shape.offsets / self.body, self.edges)
            done["offset"] = (shape.offsets / self.body).pow(2).sum(-1).mean()
        return done

    def energy(self, frames: list[int], poses: Poses, shape: Shape, factors: dict[str, float],
               colours: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The weighted total and each (unweighted) term over the consecutive ``frames``
        (poses: theirs), the cue terms' weights scaled by ``factors``. A per-frame term (its
        mean over the window's frames, pairs or triples) counts in proportion to how many of
        a full window's it holds (:func:`window_shares`)."""
        terms, params = self._cue_terms(frames, poses, shape, colours)
        done = {k: torch.stack(list(v.values())).mean() for k, v in terms.items() if v}
        done |= self._priors(shape, params.theta, params.translation)
        share = window_shares({k: len(v) for k, v in terms.items()}, len(frames), self.s.batch_frames)
        w = self.s.weights
        return sum(w.get(k, 0.0) * factors.get(k, 1.0) * share.get(k, 1.0) * v.to(self.like["dtype"])
                   for k, v in done.items()), done

    # ----------------------------------------------------------------------------- optimise
    def _window(self) -> list[int]:
        """Up to ``batch_frames`` consecutive frames of the sequence, every frame in the same
        share of the windows (a window may start up to ``batch_frames - 1`` frames before the
        first frame and is cut to the sequence). Held-out frames are in them, their cues
        unread (:meth:`_cue_terms` skips them): they carry the smoothness priors across the
        gap, so a block's first and last frames, those the held-out frames are filled from,
        have neighbours on both sides as its middle ones do. Measured at 200 frames, 400 steps:
        windows cut to the blocks fitted those frames to 0.91 IoU against 0.94 inside; across
        the gaps to 0.93, and the held-out frames filled from them 0.874 -> 0.884."""
        n, T = self.s.batch_frames, self.T
        i = int(torch.randint(1 - min(n, T), T, (1,), generator=self.gen))
        return list(range(max(i, 0), min(i + n, T)))

    def _per_frame(self, poses: Poses) -> tuple:
        """The per-frame parameters (``per_frame``): a function of frame indices to their poses,
        the optimiser's groups of the global and of the joint parameters, and the function of
        the fitted result to every frame's poses (held-out ones included)."""
        lr = self.s.lr
        if self.s.per_frame == "network":
            net = FrameNet(self.T, self.template.num_bones, self.data.features).to(**self.like)
            base = interpolated(poses.detach(), self.train)  # held-out frames between their neighbours
            everything = list(range(self.T))
            return (lambda frames: net(base, frames, self.body), [{"params": net.trunk() + list(net.root.parameters()),
                    "lr": lr / 10}], [{"params": list(net.joints.parameters()), "lr": lr / 10}],
                    lambda: net(base, everything, self.body).detach())
        p = poses.leaf()
        return (p.select, [{"params": [p.rotation], "lr": lr / 2, "rows": True},
                           {"params": [p.translation], "lr": lr * self.body / 4, "rows": True}],
                [{"params": [p.theta], "lr": lr, "rows": True}], lambda: interpolated(p.detach(), self.train))

    def fit(self, poses: Poses, shape: Shape, on_iter=None) -> tuple[Poses, Shape, list[float]]:
        """All frames' poses and the shared shape from ``poses`` / ``shape`` (the start); the
        loss of each step."""
        select, globals_, joints, result = self._per_frame(poses)
        offsets = torch.zeros_like(self.rest) if self.s.offsets else None
        sh = Shape(*(None if x is None else x.detach().clone().requires_grad_()
                     for x in (shape.beta, shape.scale, shape.colors, offsets, shape.light)))
        lr, n = self.s.lr, self.s.iters
        staged = self.s.schedule == "staged"
        self.step = 0  # the schedule's clock
        m1, m2 = (round(m * n) for m in MILESTONES[:2])
        if self.s.fit_scale:
            globals_.append({"params": [sh.scale], "lr": lr / 4})
        if self.s.fit_proportions:
            joints.append({"params": [sh.beta], "lr": lr / 4})
        colours = [{"params": [sh.colors] + ([] if sh.light is None else [sh.light]), "lr": lr}]
        if sh.offsets is not None:  # the surface's own detail comes last, once the pose holds (4D-Animal)
            colours.append({"params": [sh.offsets], "lr": lr * self.body / 40})
        phases = [(globals_, m1, False), (globals_ + joints, m2 - m1, False), (globals_ + joints + colours, n - m2, True)] \
            if staged else [(globals_ + joints + colours, n, True)]
        history: list[float] = []

        def closure(with_colours: bool) -> torch.Tensor:
            frames = self._window()
            factors = schedule_factors(self.step, n, staged, self.s.pix_final)
            total, _ = self.energy(frames, select(frames), sh, factors, with_colours)
            self.step += 1
            return total

        for groups, steps, with_colours in phases:
            history += adam(groups, steps, lambda c=with_colours: closure(c), 0.05, self.s.tol, self.s.patience, on_iter)
        beta = self._proportions(sh.beta.detach())
        offsets = None if sh.offsets is None else sh.offsets.detach()
        scale = sh.scale.detach() if self.known is None else self._size(beta, offsets).detach()
        light = None if sh.light is None else \
            torch.cat([sh.light[:3] / sh.light[:3].norm(), sh.light[3:].clamp(0, 1)]).detach()
        return result(), Shape(beta, scale, sh.colors.detach(), offsets, light), history

    def frame_terms(self, poses: Poses, shape: Shape, window: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """Each frame's final weighted loss (T,) and unweighted terms (T, len(MONO_TERMS)) (NaN
        where a term has no cue); a frame's L_time and smoothness are those of the pair of
        frames ending there, its root acceleration that of the three. Rendered a window of
        frames at a time, windows overlapping by two frames so that every triple is in one."""
        rows = np.full((self.T, len(MONO_TERMS)), np.nan)
        col = {k: j for j, k in enumerate(MONO_TERMS)}
        with torch.no_grad():
            for a in range(0, max(self.T - 2, 1), window - 2):
                frames = list(range(a, min(a + window, self.T)))
                terms, params = self._cue_terms(frames, poses.select(frames), shape, True)
                for i, f in enumerate(frames):
                    done = {k: v[f] for k, v in terms.items() if f in v}
                    done |= self._priors(shape, params.theta[i:i + 1], params.translation[i:i + 1])  # one frame's
                    if i > 0:  # the pair ending here
                        done["temp"] = L.temporal(params.theta[i - 1:i + 1])
                    elif f > 0:  # that pair was the last window's
                        del done["temp"]
                    if i > 1:  # the triple ending here
                        done["root"] = L.acceleration(params.translation[i - 2:i + 1] / self.body)
                    elif f > 1:  # the last window's
                        del done["root"]
                    for k, v in done.items():
                        rows[f, col[k]] = float(v)
        final = self.final_weights()
        weights = np.array([final.get(k, 0.0) for k in MONO_TERMS])
        return np.nansum(rows * weights, axis=1), rows

    def posed(self, shape: Shape, poses: Poses):
        """The template's Output for ``poses`` with ``shape`` (no gradient)."""
        with torch.no_grad():
            return self.template(self._params(shape, poses))

    def final_weights(self) -> dict[str, float]:
        """Each term's weight at the schedule's last step."""
        final = schedule_factors(self.s.iters, self.s.iters, self.s.schedule == "staged", self.s.pix_final)
        return {k: w * final.get(k, 1.0) for k, w in self.s.weights.items()}

    def _params(self, shape: Shape, poses: Poses):
        """The template's parameters of ``poses`` with ``shape`` (beta as :meth:`_proportions`)."""
        beta = self._proportions(shape.beta)
        scale = shape.scale if self.known is None else self._size(beta, shape.offsets)
        return poses.params(beta, scale, self.free, shape.offsets)

    def _proportions(self, beta: torch.Tensor) -> torch.Tensor:
        """The bone scales with their geometric mean 1 unless ``fit_scale``: shrinking every
        bone and moving the animal nearer draws the same images, so without this the fit
        drifts along that valley (measured: 11% small and 3-7% near after 150 steps)."""
        return beta if self.s.fit_scale else beta / beta.log().mean().exp()

"""Rigged splats: the Markley average against an eigen-decomposition, sign invariance; GHOST's
rigging weights; re-posing with the reference angles returns the reference splats exactly; and
the template rig's bone frames are the template's own."""

import numpy as np
import torch

from animrecon.core.rotations import quat_wxyz_to_matrix, random_rotvec, rotvec_to_quat_wxyz
from animrecon.models.gaussians import RiggedSplats, markley_average, rig_weights, surface_splats
from animrecon.models.rig import TemplateRig
from animrecon.models.template import PoseParams
from animrecon.render.splats import Splats
from animrecon.synth.bee import build_bee
from tests.helpers import pinhole

f64 = dict(dtype=torch.float64)



def track_settings(**given):
    """The track_gs defaults (the config is their one source), with ``given`` changed."""
    from animrecon.config import TrackGSConfig, settings_for
    from animrecon.fitting.track import TrackSettings

    return settings_for(TrackSettings, TrackGSConfig(), **given)

def test_markley_average():
    g = torch.Generator().manual_seed(0)
    q = rotvec_to_quat_wxyz(random_rotvec(5, 3, max_angle=0.3, generator=g))  # (5, 3, 4)
    w = torch.rand(5, 3, generator=g, **f64)
    avg = markley_average(q, w)
    M = torch.einsum("gb,gbi,gbj->gij", w, q, q)
    ref = torch.linalg.eigh(M).eigenvectors[..., -1]
    ref = torch.where(ref[..., :1] < 0, -ref, ref)
    torch.testing.assert_close(avg, ref)
    flipped = q * torch.tensor([1.0, -1.0, 1.0], **f64)[None, :, None]  # q and -q: the same rotations
    torch.testing.assert_close(markley_average(flipped, w), avg)
    same = q[:, :1].expand(5, 3, 4)
    torch.testing.assert_close(quat_wxyz_to_matrix(markley_average(same, w)), quat_wxyz_to_matrix(q[:, 0]))
    avg.sum().backward() if avg.requires_grad else None


def test_rig_weights_follow_the_nearest_bone():
    heads = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    tails = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    pts = np.array([[0.2, 0.1, 0], [1.8, 0.1, 0], [1.0, 0.3, 0]])
    W = rig_weights(pts, heads, tails, tau=0.05)
    np.testing.assert_allclose(W.sum(1), 1)
    assert W[0, 0] > 0.99 and W[1, 1] > 0.99 and abs(W[2, 0] - W[2, 1]) < 1e-9  # equidistant: halves


def test_reposing_at_the_reference_returns_the_reference_and_follows_the_mesh():
    t = build_bee(16, 6).to(dtype=torch.float64)
    rig = TemplateRig(t)
    g = torch.Generator().manual_seed(1)
    theta = 0.2 * torch.randn(t.num_bones, 3, generator=g, **f64) * (~t.locked_axes)
    theta[t.parents < 0] = 0
    rot, trans = torch.tensor([0.1, -0.2, 0.3], **f64), torch.tensor([1.0, 2.0, 3.0], **f64)
    q_ref = rig.coordinates(theta, rot, trans)
    th2, r2, t2 = rig.pose(q_ref)
    torch.testing.assert_close(th2, theta * rig.free)
    out = t(PoseParams(theta, None, None, rot, trans))
    frames = rig.frames(q_ref)
    torch.testing.assert_close(frames[:, :3, 3], out.joints)  # bone origins are the template's joints
    splats, _ = surface_splats(out.vertices.numpy(), t.faces.numpy(), t.vertex_colors.numpy(), 400,
                            np.random.default_rng(0))
    nearest = ((out.vertices[None] - splats.means[:, None]) ** 2).sum(-1).argmin(1)
    W = t.weights.to_dense()[nearest].numpy()
    rigged = RiggedSplats.from_dense(splats, W, frames, rig.rest_frames(), k=4)
    same = rigged.posed(rig.frames(q_ref))
    torch.testing.assert_close(same.means, splats.means)
    torch.testing.assert_close(quat_wxyz_to_matrix(same.quats), quat_wxyz_to_matrix(splats.quats))
    # a new pose: splats on the surface stay (about) on the re-posed surface
    q_new = q_ref.clone()
    q_new[6:] += 0.1
    moved = rigged.posed(rig.frames(q_new))
    th, rr, tt = rig.pose(q_new)
    surf = t(PoseParams(th, None, None, rr, tt)).vertices
    d = ((surf[None] - moved.means[:, None]) ** 2).sum(-1).min(1).values.sqrt()
    span = float((surf.amax(0) - surf.amin(0)).norm())
    assert float(d.median()) < 0.01 * span


def test_splats_at_the_vertices_move_exactly_as_the_mesh_skinning():
    # re-posing goes through the rest frames, so it is the template's own LBS, not LBS of an
    # already-blended reference (which drifts in the blend zones between bones)
    t = build_bee(16, 6).to(dtype=torch.float64)
    beta = 1 + 0.05 * torch.randn(t.num_bones, 3, generator=torch.Generator().manual_seed(3), **f64)
    scale = torch.tensor([1.1, 1.0, 0.9], **f64)
    rig = TemplateRig(t, beta, scale)
    g = torch.Generator().manual_seed(2)

    def random_q():
        q = rig.coordinates(0.3 * torch.randn(t.num_bones, 3, generator=g, **f64), torch.randn(3, generator=g, **f64),
                            torch.randn(3, generator=g, **f64))
        return q

    def mesh(q):
        th, rr, tt = rig.pose(q)
        return t(PoseParams(th, beta, scale, rr, tt)).vertices

    q_ref, q_new = random_q(), random_q()
    V = mesh(q_ref)
    n = len(V)
    splats = Splats(V, torch.tensor([1.0, 0, 0, 0], **f64).expand(n, 4), torch.full((n, 2), 0.1, **f64),
                    torch.full((n,), 0.5, **f64), torch.full((n, 3), 0.5, **f64))
    rigged = RiggedSplats.from_dense(splats, t.weights.to_dense().numpy(), rig.frames(q_ref), rig.rest_frames(),
                                     k=t.num_bones)
    torch.testing.assert_close(rigged.posed(rig.frames(q_new)).means, mesh(q_new), atol=1e-9, rtol=0)


def test_part_cross_entropy_relabels_splats_from_part_masks():
    # two clusters of splats, all starting as part 1; the part image says the right one is part 2
    from animrecon.fitting.track import Views, fit_reference
    from animrecon.render.splats import render_splats

    g = torch.Generator().manual_seed(0)
    G = 60
    means = torch.randn(G, 3, generator=g) * 0.06
    means[:, 0] += torch.where(torch.arange(G) < G // 2, -0.3, 0.3)
    s = Splats(means, torch.tensor([1.0, 0, 0, 0]).expand(G, 4).clone(), torch.full((G, 2), 0.05), torch.full((G,), 0.8),
               torch.full((G, 3), 0.5))
    K = torch.tensor([[60.0, 0, 23.5], [0, 60.0, 23.5], [0, 0, 1]])[None]
    R, t = torch.eye(3)[None], torch.tensor([[0.0, 0, 2]])
    truth = (torch.arange(G) >= G // 2).long() + 1
    onehot = torch.nn.functional.one_hot(truth, 3).float()
    r = render_splats(Splats(s.means, s.quats, s.scales, s.opacities, torch.cat([s.colors, onehot], 1)),
                      pinhole(K, R, t, (48, 48)), torch.tensor([1.0, 1, 1, 1, 0, 0]), extras=False)
    labels = torch.where(r.alpha > 0.3, r.rgb[..., 3:].argmax(-1), torch.zeros_like(r.alpha, dtype=torch.long))
    views = Views(pinhole(K, R, t, (48, 48)), r.rgb[..., :3], r.alpha, torch.ones(3), parts=labels)
    fitted = fit_reference(s, views, 1.0, track_settings(ref_iters=60, w_normal=0.0, w_parts=1.0),
                           torch.ones(G, dtype=torch.long), 3)
    assert (fitted.labels == truth).float().mean() > 0.95
    without = fit_reference(s, Views(pinhole(K, R, t, (48, 48)), r.rgb[..., :3], r.alpha, torch.ones(3)), 1.0,
                            track_settings(ref_iters=5, w_normal=0.0), torch.ones(G, dtype=torch.long), 3)
    assert (without.labels == 1).all()  # no part masks: the model's labels stand

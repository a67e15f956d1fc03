"""Rigged splats: the Markley average against an eigen-decomposition, sign invariance; GHOST's
rigging weights; re-posing with the reference angles returns the reference splats exactly; and
the template rig's bone frames are the template's own."""

import numpy as np
import torch

from animrecon.core.rotations import quat_wxyz_to_matrix, random_rotvec, rotvec_to_quat_wxyz
from animrecon.models.gaussians import RiggedSplats, markley_average, rig_weights, surface_splats
from animrecon.models.rig import TemplateRig
from animrecon.models.template import PoseParams
from animrecon.synth.bee import build_bee

f64 = dict(dtype=torch.float64)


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
    splats = surface_splats(out.vertices.numpy(), t.faces.numpy(), t.vertex_colors.numpy(), 400,
                            np.random.default_rng(0))
    nearest = ((out.vertices[None] - splats.means[:, None]) ** 2).sum(-1).argmin(1)
    W = t.weights.to_dense()[nearest].numpy()
    rigged = RiggedSplats.from_dense(splats, W, k=4)
    inv = torch.linalg.inv(frames)
    same = rigged.posed(rig.frames(q_ref) @ inv)
    torch.testing.assert_close(same.means, splats.means)
    torch.testing.assert_close(quat_wxyz_to_matrix(same.quats), quat_wxyz_to_matrix(splats.quats))
    # a new pose: splats on the surface stay (about) on the re-posed surface
    q_new = q_ref.clone()
    q_new[6:] += 0.1
    moved = rigged.posed(rig.frames(q_new) @ inv)
    th, rr, tt = rig.pose(q_new)
    surf = t(PoseParams(th, None, None, rr, tt)).vertices
    d = ((surf[None] - moved.means[:, None]) ** 2).sum(-1).min(1).values.sqrt()
    span = float((surf.amax(0) - surf.amin(0)).norm())
    assert float(d.median()) < 0.01 * span

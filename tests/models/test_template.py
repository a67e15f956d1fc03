import numpy as np
import pytest
import torch

from animrecon.core.kinematics import lbs_reference
from animrecon.models.template import PoseParams
from tests.core.test_kinematics import naive_fk


def random_params(t, batch=(), scale=0.5, seed=0):
    g = torch.Generator().manual_seed(seed)
    p = t.rest_params(*batch)
    p.theta = scale * torch.randn(*batch, t.num_bones, 3, generator=g, dtype=torch.float64)
    return p


def test_pig_matches_per_vertex_reference(pig):
    """Done-when: random joint angles match the per-vertex loop LBS to 1e-5 (float64)."""
    p = random_params(pig, scale=0.6)
    p.beta = 0.8 + 0.4 * torch.rand(pig.num_bones, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    out = pig(p)
    T = naive_fk(p.theta, pig.rest_transforms, pig.parents, p.beta)
    S = T @ np.linalg.inv(pig.rest_transforms.numpy())
    ref = lbs_reference(pig.vertices.numpy(), pig.weights.to_dense().numpy(), S)
    assert np.abs(out.vertices.numpy() - ref).max() < 1e-5
    np.testing.assert_allclose(out.joints.numpy(), T[:, :3, 3], atol=1e-12)


def test_fully_weighted_vertices_move_rigidly(pig):
    """Done-when: vertices weighted fully to one bone move rigidly."""
    W = pig.weights.to_dense()
    out = pig(random_params(pig, scale=0.8, seed=4))
    checked = 0
    for b in range(pig.num_bones):
        idx = torch.nonzero(W[:, b] >= 1 - 1e-12).flatten()
        if len(idx) < 3:
            continue
        rest, posed = pig.vertices[idx], out.vertices[idx]
        d_rest = torch.cdist(rest, rest, compute_mode="donot_use_mm_for_euclid_dist")
        d_posed = torch.cdist(posed, posed, compute_mode="donot_use_mm_for_euclid_dist")
        assert (d_rest - d_posed).abs().max() < 1e-10
        # and they follow exactly the bone's transform
        T = out.bone_transforms[b] @ torch.linalg.inv(pig.rest_transforms[b])
        np.testing.assert_allclose(posed.numpy(), (rest @ T[:3, :3].T + T[:3, 3]).numpy(), atol=1e-10)
        checked += 1
    assert checked >= 5


def test_rest_pose_is_identity(pig):
    out = pig(pig.rest_params())
    np.testing.assert_allclose(out.vertices.numpy(), pig.vertices.numpy(), atol=1e-12)
    np.testing.assert_allclose(out.joints.numpy(), pig.rest_transforms[:, :3, 3].numpy(), atol=1e-12)


@pytest.mark.parametrize("batch", [(), (2,), (1, 2)])
def test_batch_dims(pig, batch):
    p = random_params(pig, batch)
    out = pig(p)
    assert out.vertices.shape == (*batch, pig.num_vertices, 3)
    assert out.keypoints.shape == (*batch, len(pig.keypoint_names), 3)
    assert out.joints.shape == (*batch, pig.num_bones, 3)
    single = pig(PoseParams(theta=p.theta.reshape(-1, pig.num_bones, 3)[-1]))
    np.testing.assert_allclose(out.vertices.reshape(-1, pig.num_vertices, 3)[-1].numpy(), single.vertices.numpy(), atol=1e-12)


def test_global_similarity(pig):
    p = random_params(pig)
    base = pig(p)
    p.scale = torch.tensor([2.0, 2.0, 2.0], dtype=torch.float64)
    p.rotation = torch.tensor([0.0, 0.0, 0.3], dtype=torch.float64)
    p.translation = torch.tensor([1.0, -1.0, 0.5], dtype=torch.float64)
    moved = pig(p)
    Rz = torch.tensor([[np.cos(0.3), -np.sin(0.3), 0], [np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]], dtype=torch.float64)
    np.testing.assert_allclose(moved.vertices.numpy(), (2 * base.vertices @ Rz.T + p.translation).numpy(), atol=1e-12)
    np.testing.assert_allclose(moved.keypoints.numpy(), (2 * base.keypoints @ Rz.T + p.translation).numpy(), atol=1e-12)


def test_float32_close_to_float64(pig):
    p = random_params(pig)
    ref = pig(p).vertices
    p32 = PoseParams(theta=p.theta.float())
    out = pig.to(dtype=torch.float32)(p32).vertices
    assert out.dtype == torch.float32
    assert (out.double() - ref).abs().max() < 1e-5


def test_gradients_finite_at_rest(pig):
    p = pig.rest_params()
    p.theta.requires_grad_()
    p.beta.requires_grad_()
    out = pig(p)
    (out.vertices.square().sum() + out.keypoints.sum()).backward()
    assert torch.isfinite(p.theta.grad).all() and torch.isfinite(p.beta.grad).all()
    assert p.theta.grad.abs().sum() > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(pig):
    p = random_params(pig, (3,))
    ref = pig(p).vertices
    cuda = pig.to(device="cuda")
    pc = PoseParams(**{k: (None if v is None else v.cuda()) for k, v in vars(p).items()})
    np.testing.assert_allclose(cuda(pc).vertices.cpu().numpy(), ref.numpy(), atol=1e-10)


def test_forward_rows_is_forward_at_those_rows(pig):
    """forward_rows poses only some vertices: the same as forward's, with similarity and scales."""
    p = random_params(pig, scale=0.5, seed=7)
    g = torch.Generator().manual_seed(2)
    p.beta = 0.8 + 0.4 * torch.rand(pig.num_bones, 3, generator=g, dtype=torch.float64)
    p.scale = torch.full((3,), 2.5, dtype=torch.float64)
    p.rotation = torch.tensor([0.3, -0.2, 1.0], dtype=torch.float64)
    p.translation = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    rows = torch.tensor([0, 17, 400, pig.num_vertices - 1])
    sub = pig.forward_rows(p, rows, pig.row_weights(rows))
    torch.testing.assert_close(sub, pig(p).vertices[rows], atol=1e-12, rtol=0)
    p.offsets = 0.01 * torch.randn(pig.num_vertices, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(pig.forward_rows(p, rows, pig.row_weights(rows)), pig(p).vertices[rows], atol=1e-12,
                               rtol=0)


def test_vertex_offsets_are_skinned_with_the_surface(pig):
    """Offsets displace the rest surface: at rest the vertices are rest + offsets; posed, the
    per-vertex loop LBS of the displaced surface."""
    g = torch.Generator().manual_seed(3)
    d = 0.02 * torch.randn(pig.num_vertices, 3, generator=g, dtype=torch.float64)
    rest = pig.rest_params()
    rest.offsets = d
    np.testing.assert_allclose(pig(rest).vertices.numpy(), (pig.vertices + d).numpy(), atol=1e-12)
    p = random_params(pig, scale=0.6, seed=5)
    p.offsets = d
    T = naive_fk(p.theta, pig.rest_transforms, pig.parents, np.ones((pig.num_bones, 3)))
    S = T @ np.linalg.inv(pig.rest_transforms.numpy())
    ref = lbs_reference((pig.vertices + d).numpy(), pig.weights.to_dense().numpy(), S)
    assert np.abs(pig(p).vertices.numpy() - ref).max() < 1e-5


def test_rigid_segments_do_not_depend_on_the_last_bits_of_the_kinematics():
    """The bee's left and right antenna bases lie equally far from the head's front: which of
    the two tied pairs the spanning forest keeps must not change with float noise of 1e-15 (a
    different order of the forward kinematics' products gives such noise)."""
    import dataclasses

    import torch

    from animrecon.models.template import rigid_keypoint_segments
    from animrecon.synth.bee import build_bee

    t = build_bee().to(dtype=torch.float64)
    want = rigid_keypoint_segments(t)
    for seed in range(4):
        g = torch.Generator().manual_seed(seed)
        noisy = dataclasses.replace(t, vertices=t.vertices * (1 + 1e-15 * torch.randn(t.vertices.shape, generator=g,
                                                                                          dtype=torch.float64)))
        assert rigid_keypoint_segments(noisy) == want

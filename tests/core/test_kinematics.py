import warnings

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from animrecon.core import kinematics as kin
from animrecon.errors import ShapeError
from tests.conftest import small_tree


def naive_fk(theta, A, parents, beta):
    """Per-bone loop of the documented recursion with numpy 4x4 matrices (independent reference)."""
    theta, A, beta = (np.asarray(x, dtype=np.float64) for x in (theta, A, beta))
    B = len(parents)
    G = [None] * B
    T = np.zeros((B, 4, 4))
    for b in range(B):
        p = int(parents[b])
        L = A[b] if p < 0 else np.linalg.inv(A[p]) @ A[b]
        local = np.eye(4)
        local[:3, :3] = L[:3, :3] @ Rotation.from_rotvec(theta[b]).as_matrix()
        local[:3, 3] = L[:3, 3] * (beta[p] if p >= 0 else 1.0)
        G[b] = local if p < 0 else G[p] @ local
        T[b] = G[b] @ np.diag([*beta[b], 1.0])
    return T


def test_fk_matches_naive_reference(gen):
    parents, A = small_tree()
    theta = torch.randn(5, 3, generator=gen, dtype=torch.float64)
    beta = 0.5 + torch.rand(5, 3, generator=gen, dtype=torch.float64)
    T = kin.forward_kinematics(theta, A, parents, beta)
    np.testing.assert_allclose(T.numpy(), naive_fk(theta, A, parents, beta), atol=1e-12)


def test_rest_pose_gives_rest_transforms():
    parents, A = small_tree()
    T = kin.forward_kinematics(torch.zeros(5, 3, dtype=torch.float64), A, parents)
    np.testing.assert_allclose(T.numpy(), A.numpy(), atol=1e-12)
    np.testing.assert_allclose(kin.skinning_matrices(T, A).numpy(), np.tile(np.eye(4), (5, 1, 1)), atol=1e-12)


@pytest.mark.parametrize("batch", [(), (2,), (1, 2)])
def test_fk_batch_dims(batch, gen):
    parents, A = small_tree()
    theta = torch.randn(*batch, 5, 3, generator=gen, dtype=torch.float64)
    beta = torch.ones(5, 3, dtype=torch.float64) * 1.2  # unbatched beta broadcasts
    T = kin.forward_kinematics(theta, A, parents, beta)
    assert T.shape == (*batch, 5, 4, 4)
    flat = theta.reshape(-1, 5, 3)
    for i in range(flat.shape[0]):
        np.testing.assert_allclose(T.reshape(-1, 5, 4, 4)[i].numpy(), naive_fk(flat[i], A, parents, beta), atol=1e-12)


def test_scaled_parent_keeps_child_attached(gen):
    parents, A = small_tree()
    theta = torch.randn(5, 3, generator=gen, dtype=torch.float64)
    beta = torch.ones(5, 3, dtype=torch.float64)
    beta[1] = torch.tensor([1.5, 0.7, 1.2])
    T = kin.forward_kinematics(theta, A, parents, beta)
    S = kin.skinning_matrices(T, A)
    child_rest = torch.cat([A[2, :3, 3], torch.ones(1, dtype=torch.float64)])
    # the child's rest joint, carried by the (scaled) parent, lands on the child's joint
    np.testing.assert_allclose((S[1] @ child_rest)[:3].numpy(), T[2, :3, 3].numpy(), atol=1e-12)
    # scale does not compound: the child's own frame has unit scale
    np.testing.assert_allclose(torch.linalg.svdvals(T[2, :3, :3]).numpy(), 1.0, atol=1e-12)


def random_tree(B, depth, gen):
    """A random tree of B bones, topologically ordered, whose deepest bone is at ``depth``
    (a chain of depth + 1 bones, the rest hung anywhere above it), and its rest transforms."""
    parents, level = [-1] + list(range(depth)), list(range(depth + 1))
    while len(parents) < B:
        shallower = [b for b in range(len(parents)) if level[b] < depth]
        parents.append(shallower[int(torch.randint(0, len(shallower), (1,), generator=gen))])
        level.append(level[parents[-1]] + 1)
    R = torch.as_tensor(Rotation.random(B, random_state=int(torch.randint(0, 999, (1,), generator=gen))).as_matrix())
    A = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    A[:, :3, :3], A[:, :3, 3] = R, torch.randn(B, 3, generator=gen, dtype=torch.float64)
    return torch.tensor(parents), A


@pytest.mark.parametrize("depth", [0, 1, 2, 3, 4, 7, 8, 12, 16])
def test_pointer_jumping_fk_matches_naive_on_deep_trees(depth, gen):
    """Every depth around the powers of two the doubling rounds turn at, against the per-bone loop."""
    B = depth + 1 + 6 * (depth > 0)
    parents, A = random_tree(B, depth, gen)
    assert len(kin.tree_levels(parents)) == depth + 1
    assert len(kin.ancestor_jumps(parents)) == int(np.ceil(np.log2(depth + 1)))
    theta = torch.randn(2, B, 3, generator=gen, dtype=torch.float64)
    beta = 0.5 + torch.rand(B, 3, generator=gen, dtype=torch.float64)
    T = kin.forward_kinematics(theta, A, parents, beta)
    for i in range(2):
        np.testing.assert_allclose(T[i].numpy(), naive_fk(theta[i], A, parents, beta), atol=1e-10)


def test_ancestor_jumps_tables():
    # 0 <- 1 <- 2 <- 3, 0 <- 4; the sentinel is 5
    tables = kin.ancestor_jumps([-1, 0, 1, 2, 0])
    assert [t.tolist() for t in tables] == [[5, 0, 1, 2, 0, 5], [5, 5, 0, 1, 5, 5]]
    with pytest.raises(ShapeError, match="bone 2 has parent 3"):
        kin.ancestor_jumps([-1, 0, 3, 0])


def test_tree_levels_and_errors():
    levels = kin.tree_levels([-1, 0, 1, 0, 3])
    assert [lv.tolist() for lv in levels] == [[0], [1, 3], [2, 4]]
    with pytest.raises(ShapeError, match="bone 2 has parent 3"):
        kin.tree_levels([-1, 0, 3, 0])
    with pytest.raises(ShapeError, match="first bone must be the root"):
        kin.tree_levels([0, -1])


def test_lbs_sparse_equals_dense_and_reference(gen):
    parents, A = small_tree()
    V = torch.randn(40, 3, generator=gen, dtype=torch.float64)
    W = torch.rand(40, 5, generator=gen, dtype=torch.float64) * (torch.rand(40, 5, generator=gen) > 0.5)
    W[:, 0] += 0.1
    W = W / W.sum(1, keepdim=True)
    S = kin.skinning_matrices(kin.forward_kinematics(torch.randn(3, 5, 3, generator=gen, dtype=torch.float64), A, parents), A)
    dense = kin.linear_blend_skinning(V, W, S)
    sparse = kin.linear_blend_skinning(V, W.to_sparse(), S)
    with warnings.catch_warnings():  # "CSR support is in beta"
        warnings.simplefilter("ignore")
        csr = kin.linear_blend_skinning(V, W.to_sparse_csr(), S)
    np.testing.assert_allclose(sparse.numpy(), dense.numpy(), atol=1e-12)
    np.testing.assert_allclose(csr.numpy(), dense.numpy(), atol=1e-12)
    for i in range(3):
        np.testing.assert_allclose(dense[i].numpy(), kin.lbs_reference(V.numpy(), W.numpy(), S[i].numpy()), atol=1e-12)


def test_gradcheck_fk_and_lbs():
    parents, A = small_tree()
    g = torch.Generator().manual_seed(5)
    V = torch.randn(6, 3, generator=g, dtype=torch.float64)
    W = torch.softmax(torch.randn(6, 5, generator=g, dtype=torch.float64), -1).to_sparse()
    theta = (0.3 * torch.randn(5, 3, generator=g, dtype=torch.float64)).requires_grad_()
    beta = (1 + 0.1 * torch.randn(5, 3, generator=g, dtype=torch.float64)).requires_grad_()

    def f(theta, beta):
        return kin.linear_blend_skinning(V, W, kin.skinning_matrices(kin.forward_kinematics(theta, A, parents, beta), A))

    assert torch.autograd.gradcheck(f, (theta, beta))


def test_finite_gradients_at_zero_pose():
    parents, A = small_tree()
    theta = torch.zeros(2, 5, 3, dtype=torch.float64, requires_grad=True)
    T = kin.forward_kinematics(theta, A, parents, torch.ones(5, 3, dtype=torch.float64))
    (T[..., :3, 3] ** 2).sum().backward()
    assert torch.isfinite(theta.grad).all() and theta.grad.abs().sum() > 0


def test_apply_similarity():
    x = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    out = kin.apply_similarity(x, torch.tensor([2.0, 1.0, 1.0], dtype=torch.float64),
                               torch.tensor([0, 0, np.pi / 2], dtype=torch.float64),
                               torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    np.testing.assert_allclose(out.numpy(), [[0.0, 2.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(kin.apply_similarity(x, None, None, None).numpy(), x.numpy())

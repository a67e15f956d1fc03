import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from animrecon.core import rotations as R


@pytest.mark.parametrize("batch", [(), (2,), (1, 2)])
def test_rotvec_matrix_round_trip(batch, gen):
    rv = R.random_rotvec(*batch, max_angle=3.0, generator=gen)
    back = R.matrix_to_rotvec(R.rotvec_to_matrix(rv))
    assert back.shape == (*batch, 3)
    np.testing.assert_allclose(back.numpy(), rv.numpy(), atol=1e-9)


def test_matches_scipy(gen):
    rv = R.random_rotvec(20, generator=gen)
    np.testing.assert_allclose(R.rotvec_to_matrix(rv).numpy(), Rotation.from_rotvec(rv.numpy()).as_matrix(), atol=1e-12)
    q = R.rotvec_to_quat_wxyz(rv)
    ref = Rotation.from_rotvec(rv.numpy()).as_quat(scalar_first=True)
    ref = np.where(ref[:, :1] * q[:, :1].numpy() < 0, -ref, ref)
    np.testing.assert_allclose(q.numpy(), ref, atol=1e-12)


def test_quaternion_wxyz_round_trip(gen):
    rv = R.random_rotvec(10, generator=gen)
    M = R.rotvec_to_matrix(rv)
    q = R.matrix_to_quat_wxyz(M)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(R.quat_wxyz_to_matrix(q).numpy(), M.numpy(), atol=1e-12)
    np.testing.assert_allclose(R.quat_wxyz_to_rotvec(R.rotvec_to_quat_wxyz(rv)).numpy(), rv.numpy(), atol=1e-9)
    ident = R.matrix_to_quat_wxyz(torch.eye(3, dtype=torch.float64))
    np.testing.assert_allclose(ident.numpy(), [1, 0, 0, 0])


def test_finite_gradient_at_zero_rotation():
    rv = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    (R.rotvec_to_matrix(rv) @ torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)).sum().backward()
    assert torch.isfinite(rv.grad).all()
    # d(R x)/d(rv) at zero is -[x]_x: the sum of its rows
    np.testing.assert_allclose(rv.grad.numpy(), [-1.0, 2.0, -1.0], atol=1e-12)


def test_gradcheck_rotvec_to_matrix():
    rv = torch.tensor([[0.3, -0.2, 0.1], [1e-8, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(R.rotvec_to_matrix, (rv,))


def test_rotation_angle_between(gen):
    rv = R.random_rotvec(5, max_angle=2.5, generator=gen)
    ang = R.rotation_angle_between(torch.eye(3, dtype=torch.float64).expand(5, 3, 3), R.rotvec_to_matrix(rv))
    np.testing.assert_allclose(ang.numpy(), rv.norm(dim=-1).numpy(), atol=1e-7)

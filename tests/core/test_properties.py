"""Property-based round trips (hypothesis): rotations, the camera model, forward kinematics."""

import numpy as np
import torch
from hypothesis import given, settings, strategies as st

from animrecon.core.cameras import distort, project, undistort_points
from animrecon.core.kinematics import forward_kinematics
from animrecon.core.rotations import matrix_to_rotvec, rotvec_to_matrix
from tests.conftest import small_tree

floats = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(floats, floats, floats)
SETTINGS = settings(max_examples=40, deadline=None)


@SETTINGS
@given(vec3, st.floats(0.0, 3.1))
def test_rotvec_to_matrix_and_back(axis, angle):
    a = torch.tensor(axis, dtype=torch.float64)
    if a.norm() < 1e-3:
        a = torch.tensor([1.0, 0, 0], dtype=torch.float64)
    rotvec = a / a.norm() * angle
    R = rotvec_to_matrix(rotvec)
    assert torch.allclose(R @ R.T, torch.eye(3, dtype=torch.float64), atol=1e-12)
    assert abs(float(torch.linalg.det(R)) - 1) < 1e-12
    assert torch.allclose(matrix_to_rotvec(R), rotvec, atol=1e-7)


@SETTINGS
@given(st.lists(vec3, min_size=1, max_size=6), vec3,
       st.tuples(st.floats(-0.3, 0.3), st.floats(-0.1, 0.1), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01),
                 st.floats(-0.05, 0.05)))
def test_project_then_undistort_gives_the_camera_ray(points, rvec, dist):
    """A point in front of the camera, projected with distortion, undistorts back onto its
    ray (x/z, y/z), as cv2.undistortPoints would."""
    X = torch.tensor(points, dtype=torch.float64) * 0.5 + torch.tensor([0.0, 0, 3])
    R = rotvec_to_matrix(torch.tensor(rvec, dtype=torch.float64) * 0.2)
    t = torch.tensor([0.1, -0.2, 0.5], dtype=torch.float64)
    K = torch.tensor([[800.0, 0, 320], [0, 780, 240], [0, 0, 1]], dtype=torch.float64)
    d = torch.tensor(dist, dtype=torch.float64)
    uv = project(X, K, d, R, t)
    xc = X @ R.T + t
    xy = undistort_points(uv, K, d, iterations=60)
    assert torch.allclose(xy, xc[:, :2] / xc[:, 2:], atol=1e-8)
    assert torch.allclose(distort(xy, d), distort(xc[:, :2] / xc[:, 2:], d), atol=1e-8)


@SETTINGS
@given(st.lists(vec3, min_size=5, max_size=5), vec3)
def test_kinematics_zero_pose_is_rest_and_a_root_turn_turns_everything(thetas, turn):
    parents, A = small_tree()
    rest = forward_kinematics(torch.zeros(5, 3, dtype=torch.float64), A, parents)
    assert torch.allclose(rest, A, atol=1e-12)
    theta = torch.tensor(thetas, dtype=torch.float64)
    T = forward_kinematics(theta, A, parents)
    Rg = rotvec_to_matrix(torch.tensor(turn, dtype=torch.float64))
    theta2 = theta.clone()
    theta2[0] = matrix_to_rotvec(A[0, :3, :3].T @ Rg @ A[0, :3, :3] @ rotvec_to_matrix(theta[0]))
    T2 = forward_kinematics(theta2, A, parents)
    # every bone turned by Rg about the root's joint
    c = A[0, :3, 3]
    expect_R = Rg @ T[:, :3, :3]
    expect_t = (T[:, :3, 3] - c) @ Rg.T + c
    assert torch.allclose(T2[:, :3, :3], expect_R, atol=1e-9)
    assert torch.allclose(T2[:, :3, 3], expect_t, atol=1e-9)
    assert np.isfinite(T2.numpy()).all()

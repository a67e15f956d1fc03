import cv2
import numpy as np
import pytest
import torch

from animrecon.core import cameras as C
from animrecon.core.rotations import rotvec_to_matrix
from animrecon.errors import ShapeError


def random_camera(seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[1400.0, 0.0, 720.0], [0, 1380.0, 540.0], [0, 0, 1]], dtype=dtype)
    dist = torch.tensor([-0.12, 0.05, 0.001, -0.0015, 0.01], dtype=dtype)
    rvec = torch.randn(3, generator=g, dtype=dtype) * 0.4
    tvec = torch.tensor([0.05, -0.02, 0.3], dtype=dtype)
    return K, dist, rvec, tvec


def points_in_front(n, seed=1, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 3, generator=g, dtype=dtype) - 0.5) * 0.1


def test_project_matches_opencv():
    K, dist, rvec, tvec = random_camera()
    X = points_in_front(200)
    uv = C.project(X, K, dist, rotvec_to_matrix(rvec), tvec)
    ref, _ = cv2.projectPoints(X.numpy(), rvec.numpy(), tvec.numpy(), K.numpy(), dist.numpy())
    np.testing.assert_allclose(uv.numpy(), ref[:, 0], atol=1e-8)


def test_project_float32_close_to_opencv():
    K, dist, rvec, tvec = random_camera()
    X = points_in_front(50)
    uv = C.project(X.float(), K.float(), dist.float(), rotvec_to_matrix(rvec).float(), tvec.float())
    ref, _ = cv2.projectPoints(X.numpy(), rvec.numpy(), tvec.numpy(), K.numpy(), dist.numpy())
    np.testing.assert_allclose(uv.numpy(), ref[:, 0], atol=1e-2)


def test_undistort_matches_opencv():
    K, dist, rvec, tvec = random_camera()
    uv = C.project(points_in_front(100), K, dist, rotvec_to_matrix(rvec), tvec)
    ours = C.undistort_points(uv, K, dist)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
        ref = cv2.undistortPointsIter(uv.numpy()[:, None], K.numpy(), dist.numpy(), None, None, crit)
    else:  # OpenCV 5
        ref = cv2.undistortPoints(uv.numpy()[:, None], K.numpy(), dist.numpy(), R=None, P=None, criteria=crit)
    np.testing.assert_allclose(ours.numpy(), ref[:, 0], atol=1e-9)
    default = cv2.undistortPoints(uv.numpy()[:, None], K.numpy(), dist.numpy())
    np.testing.assert_allclose(ours.numpy(), default[:, 0], atol=1e-4)


def test_skew_is_applied_and_inverted():
    # OpenCV ignores K[0, 1]; animrecon applies it (calibrations from OpenCV have it zero)
    K = torch.tensor([[1000.0, 3.0, 500.0], [0, 900.0, 400.0], [0, 0, 1]], dtype=torch.float64)
    xy = torch.tensor([[0.1, -0.2], [0.0, 0.3]], dtype=torch.float64)
    uv = C.normalized_to_pixels(xy, K)
    np.testing.assert_allclose(uv[0].numpy(), [1000 * 0.1 + 3 * -0.2 + 500, 900 * -0.2 + 400])
    np.testing.assert_allclose(C.pixels_to_normalized(uv, K).numpy(), xy.numpy(), atol=1e-12)


def test_distort_undistort_round_trip():
    _, dist, _, _ = random_camera()
    xy = (torch.rand(500, 2, dtype=torch.float64) - 0.5) * 0.8
    np.testing.assert_allclose(C.undistort_normalized(C.distort(xy, dist), dist).numpy(), xy.numpy(), atol=1e-10)


@pytest.mark.parametrize("batch", [(), (2,), (1, 2)])
def test_batch_dims(batch):
    K, dist, rvec, tvec = random_camera()
    R = rotvec_to_matrix(rvec)
    X = points_in_front(7).expand(*batch, 7, 3)
    exp = lambda a: a.expand(*batch, *a.shape)  # noqa: E731
    uv = C.project(X, exp(K), exp(dist), exp(R), exp(tvec))
    assert uv.shape == (*batch, 7, 2)
    np.testing.assert_allclose(uv.reshape(-1, 7, 2)[0].numpy(), C.project(X.reshape(-1, 7, 3)[0], K, dist, R, tvec).numpy())
    o, d = C.pixel_rays(uv, exp(K), exp(dist), exp(R), exp(tvec))
    assert o.shape == d.shape == (*batch, 7, 3)


def test_pixel_rays_pass_through_points():
    K, dist, rvec, tvec = random_camera()
    R = rotvec_to_matrix(rvec)
    X = points_in_front(30)
    o, d = C.pixel_rays(C.project(X, K, dist, R, tvec), K, dist, R, tvec)
    v = X - o
    residual = v - (v * d).sum(-1, keepdim=True) * d  # component of X - o off the ray
    assert residual.norm(dim=-1).max() < 1e-9
    np.testing.assert_allclose(d.norm(dim=-1).numpy(), 1.0)


def test_camera_centre_and_opencv_conversion():
    K, dist, rvec, tvec = random_camera()
    R, t = C.opencv_to_extrinsics(rvec, tvec)
    ref, _ = cv2.Rodrigues(rvec.numpy())
    np.testing.assert_allclose(R.numpy(), ref, atol=1e-12)
    centre = C.camera_centers(R, t)
    np.testing.assert_allclose(C.world_to_camera(centre[None], R, t).numpy(), 0, atol=1e-12)
    rv, tv = C.extrinsics_to_opencv(R, t)
    np.testing.assert_allclose(rv.numpy(), rvec.numpy(), atol=1e-10)


def test_project_gradcheck():
    K, dist, rvec, tvec = random_camera()
    X = points_in_front(4).requires_grad_()
    rv = rvec.clone().requires_grad_()
    d = dist.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda X, r, d: C.project(X, K, d, rotvec_to_matrix(r), tvec), (X, rv, d))


def test_cameras_class_projects_every_view():
    K, dist, rvec, tvec = random_camera()
    R = rotvec_to_matrix(torch.stack([rvec, -rvec]))
    cams = C.Cameras(K.expand(2, 3, 3), dist.expand(2, 5), R, tvec.expand(2, 3),
                     torch.tensor([[1440, 1080]] * 2), ["cam1", "cam2"])
    X = points_in_front(6).reshape(2, 3, 3)  # (T, K, 3)
    uv = cams.project(X)
    assert uv.shape == (2, 2, 3, 2)
    np.testing.assert_allclose(uv[1, 0].numpy(), C.project(X[0], K, dist, R[1], tvec).numpy())


def test_shape_errors_name_the_argument():
    K, dist, rvec, tvec = random_camera()
    with pytest.raises(ShapeError, match=r"dist: expected shape \(\.\.\., 5\), got \(4,\)"):
        C.project(points_in_front(3), K, dist[:4], rotvec_to_matrix(rvec), tvec)
    with pytest.raises(ShapeError, match="X: expected shape"):
        C.project(points_in_front(3)[:, :2], K, dist, rotvec_to_matrix(rvec), tvec)


def two_cameras(size=(640, 480)):
    K, dist, rvec, tvec = random_camera()
    R = rotvec_to_matrix(torch.stack([rvec, -rvec]))
    return C.Cameras(K.expand(2, 3, 3).clone(), dist.expand(2, 5).clone(), R, tvec.expand(2, 3).clone(),
                     torch.tensor([list(size)] * 2), ["cam1", "cam2"])


def test_resized_and_cropped_cameras_see_the_same_points_in_the_new_pixels():
    cams = two_cameras((640, 480))
    X = points_in_front(5)
    uv = cams.project(X)
    small = cams.resized(160)
    assert small.size == (160, 120)
    # pixel centres at integers: x' = (x + 0.5) * 160 / 640 - 0.5
    torch.testing.assert_close(small.project(X), (uv + 0.5) * 0.25 - 0.5)
    assert cams.resized(1000).size == (640, 480)  # never enlarged
    boxes = [(100, 50, 200, 100), (-20, 10, 400, 200)]
    crop = cams.cropped(boxes, (100, 50))
    for c, (x0, y0, w, h) in enumerate(boxes):
        scale = torch.tensor([100 / w, 50 / h], dtype=torch.float64)
        torch.testing.assert_close(crop.project(X)[c], (uv[c] - torch.tensor([x0, y0]) + 0.5) * scale - 0.5)
    assert crop.size == (100, 50) and crop.names == cams.names


def test_undistort_maps_are_opencvs_undistort():
    import cv2

    cams = two_cameras((64, 48))
    img = (np.random.default_rng(0).random((48, 64, 3)) * 255).astype(np.uint8)
    (mx, my), _ = cams.undistort_maps()
    K, dist = cams.K[0].numpy(), cams.dist[0].numpy()
    np.testing.assert_array_equal(cv2.remap(img, mx, my, cv2.INTER_LINEAR), cv2.undistort(img, K, dist))
    flat = cams.undistorted()
    assert (flat.dist == 0).all() and torch.equal(flat.K, cams.K)


def test_select_and_one_size():
    cams = two_cameras()
    one = cams.select([1])
    assert one.names == ["cam2"] and torch.equal(one.R[0], cams.R[1]) and len(one) == 1
    cams.image_size[1] = torch.tensor([320, 240])
    with pytest.raises(ValueError, match="image sizes differ"):
        cams.size
    # a monocular sequence's camera at a frame: the static one for every frame, or that frame's pose
    assert one.at_frame(7) is one
    assert torch.equal(cams.at_frame(1).t, cams.t[1:2])
    assert torch.equal(one.at_frames(range(3)).R, one.R.expand(3, 3, 3))  # the static one, each frame
    assert cams.at_frames([1, 0]).names == ["cam2", "cam1"]

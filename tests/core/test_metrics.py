"""Each metric on a case small enough to compute by hand."""

import math

import numpy as np
import pytest
import torch

from animrecon.core import metrics as M
from animrecon.core.rotations import rotvec_to_matrix
from animrecon.errors import ShapeError

nan = math.nan


def test_mpjpe_by_hand():
    gt = np.zeros((1, 3, 3))
    pred = np.array([[[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [nan, 0, 0]]])
    assert M.mpjpe(pred, gt) == pytest.approx((5 + 1) / 2)  # the NaN keypoint is left out


def test_pa_mpjpe_removes_similarity():
    gt = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]])
    R = rotvec_to_matrix(torch.tensor([0.2, -0.4, 0.9], dtype=torch.float64)).numpy()
    pred = 3 * gt @ R.T + np.array([1.0, 2.0, 3.0])
    assert M.mpjpe(pred, gt) > 1
    assert M.pa_mpjpe(pred, gt) == pytest.approx(0, abs=1e-9)
    # by hand (Umeyama): cross-covariance diag(1, 0.5, 0) -> R = I, scale = 1.5 / 2.5 = 0.6,
    # aligned x = (+-1.2, 0, 0), (0, +-0.6, 0): errors 0.2, 0.2, 0.4, 0.4
    square = np.array([[[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0.0]]])
    stretched = square * np.array([2.0, 1.0, 1.0])
    assert M.pa_mpjpe(stretched, square) == pytest.approx(0.3, abs=1e-9)


def test_pck_by_hand():
    gt = np.zeros((1, 4, 3))
    pred = np.array([[[0.1, 0, 0], [0.3, 0, 0], [0.5, 0, 0], [nan, 0, 0]]])
    assert M.pck(pred, gt, 0.35) == pytest.approx(2 / 3)


def test_mask_iou_by_hand():
    gt = np.zeros((2, 1, 2, 2), dtype=np.uint8)
    pred = np.zeros_like(gt)
    gt[0, 0, 0, :] = 1           # view 0: gt 2 px
    pred[0, 0, 0, 0] = 1         # pred 1 px inside: inter 1, union 2
    gt[1, 0] = 1                 # view 1: gt 4 px
    pred[1, 0, :, 0] = 1         # pred 2 px: inter 2, union 4
    res = M.mask_iou(pred, gt)
    assert res["iou"] == pytest.approx((1 + 2) / (2 + 4))
    assert res["per_view"] == pytest.approx([0.5, 0.5])
    with pytest.raises(ShapeError, match="masks"):
        M.mask_iou(pred[:1], gt)


def test_joint_violation_rates_by_hand():
    limits = np.zeros((2, 3, 2))
    limits[:, :, 0], limits[:, :, 1] = -np.deg2rad(10), np.deg2rad(10)
    theta = np.zeros((4, 2, 3))
    theta[0, 0, 1] = np.deg2rad(25)   # 15 deg over: violates at 10, not at 20
    theta[1, 0, 2] = np.deg2rad(-45)  # 35 deg over: violates at 10, 20, 30
    theta[2, 1, 0] = np.deg2rad(15)   # 5 deg over: violates none
    rates = M.joint_violation_rates(theta, limits, np.deg2rad([10, 20, 30]))
    np.testing.assert_allclose(rates.numpy(), [[2 / 4, 0], [1 / 4, 0], [1 / 4, 0]])


def test_bilateral_discrepancy_by_hand():
    # root at origin, left bone at distance 1, right bone at distance 1.5
    joints = np.array([[[0, 0, 0], [0, 1, 0], [0, -1.5, 0.0]]])
    res = M.bilateral_discrepancy(joints, [[1, 2]], [-1, 0, 0])
    assert res["abs"] == pytest.approx(0.5)
    assert res["rel"] == pytest.approx(0.5 / 1.25)


def test_measurement_errors_by_hand():
    gt = np.array([[100.0, 2.0], [200.0, 4.0]])
    pred = np.array([[110.0, 2.0], [190.0, nan]])
    res = M.measurement_errors(pred, gt)
    np.testing.assert_allclose(res["mae"], [10.0, 0.0])
    np.testing.assert_allclose(res["mape"], [100 * (0.1 + 0.05) / 2, 0.0])


def test_pearson_by_hand():
    t = np.arange(5.0)
    series = np.stack([t, -2 * t + 1, np.ones(5)], axis=1)  # (T, 3)
    gt = np.stack([t, t, t], axis=1)
    r = M.pearson(series, gt).numpy()
    assert r[0] == pytest.approx(1) and r[1] == pytest.approx(-1) and math.isnan(r[2])
    r2 = M.pearson(np.array([1.0, 2, 3, 5]), np.array([1.0, 2, 4, 4]))
    # by hand: dx = [-1.75, -.75, .25, 2.25], dy = [-1.75, -.75, 1.25, 1.25]
    cov = 1.75**2 + 0.75**2 + 0.25 * 1.25 + 2.25 * 1.25
    sx = math.sqrt(1.75**2 + 0.75**2 + 0.25**2 + 2.25**2)
    sy = math.sqrt(1.75**2 + 0.75**2 + 2 * 1.25**2)
    assert float(r2) == pytest.approx(cov / (sx * sy))


def ring_cameras(n=4, radius=2.0):
    Rs, ts = [], []
    for i in range(n):
        a = 2 * np.pi * i / n
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 0.3])
        z = -centre / np.linalg.norm(centre)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        Rs.append(R)
        ts.append(-R @ centre)
    K = np.tile(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), (n, 1, 1))
    return {"K": K, "dist": np.zeros((n, 5)), "R": np.stack(Rs), "t": np.stack(ts)}


def test_camera_errors_zero_after_similarity():
    gt = ring_cameras()
    # the same rig in another world: X' = s Q X + u  =>  R' = R Q^T, t' = s t - R' u
    Q = rotvec_to_matrix(torch.tensor([0.3, 0.2, -1.0], dtype=torch.float64)).numpy()
    s, u = 0.25, np.array([5.0, -1.0, 2.0])
    pred = dict(gt)
    pred["R"] = gt["R"] @ Q.T
    pred["t"] = s * gt["t"] - np.einsum("cij,j->ci", pred["R"], u)
    res = M.camera_errors(pred, gt)
    assert res["mean_rotation_deg"] == pytest.approx(0, abs=1e-6)
    assert res["mean_center_error"] == pytest.approx(0, abs=1e-9)
    assert res["mean_reprojection_px"] == pytest.approx(0, abs=1e-6)
    assert res["alignment_scale"] == pytest.approx(1 / s)


def test_camera_errors_by_hand():
    gt = ring_cameras()
    pred = {k: v.copy() for k, v in gt.items()}
    # rotate camera 0 by 2 degrees about its optical axis, keeping its centre
    c0 = -gt["R"][0].T @ gt["t"][0]
    Rz = rotvec_to_matrix(torch.tensor([0, 0, np.deg2rad(2.0)], dtype=torch.float64)).numpy()
    pred["R"][0] = Rz @ gt["R"][0]
    pred["t"][0] = -pred["R"][0] @ c0
    # and shift camera 1's focal length by 1%
    pred["K"][1, 0, 0] *= 1.01
    res = M.camera_errors(pred, gt)
    assert res["rotation_deg"][0] == pytest.approx(2.0, abs=1e-9)  # centres unchanged: no realignment
    assert max(res["rotation_deg"][1:]) < 1e-9
    # 1% of the points' horizontal offsets from the principal point, about 30 px here
    assert 0.1 < res["reprojection_px"][1] < 1.0
    assert max(res["reprojection_px"][2:]) < 1e-6
    two = M.camera_errors({k: v[:2] for k, v in gt.items()}, {k: v[:2] for k, v in gt.items()})
    assert two["mean_reprojection_px"] == pytest.approx(0, abs=1e-6)
    with pytest.raises(ShapeError, match="at least 2 cameras"):
        M.camera_errors({k: v[:1] for k, v in pred.items()}, {k: v[:1] for k, v in gt.items()})


def test_held_out_blocks_follow_the_15_and_5_protocol():
    from animrecon.core.metrics import held_out_blocks

    train, test = held_out_blocks(45)
    assert test.tolist() == [15, 16, 17, 18, 19, 35, 36, 37, 38, 39]
    assert len(train) == 35 and set(train) | set(test) == set(range(45)) and not set(train) & set(test)
    train, test = held_out_blocks(40)  # the last block would follow the last fitted frame: fitted
    assert test.tolist() == [15, 16, 17, 18, 19] and train.tolist() == [*range(15), *range(20, 40)]
    assert held_out_blocks(10, 2, 0)[1].size == 0


def test_image_scores_psnr_by_hand_and_ssim_of_identical_images():
    from animrecon.core.metrics import image_scores

    rng = np.random.default_rng(0)
    gt = rng.random((2, 16, 16, 3))
    pred = gt.copy()
    pred[1] = np.clip(gt[1] + 0.1, 0, 1)
    s = image_scores(pred[:1], gt[:1])
    assert s["psnr"] == np.inf and np.isclose(s["ssim"], 1.0)
    mask = np.zeros((2, 16, 16), bool)
    mask[1, 4:8, 4:8] = True
    mse = ((pred[1] - gt[1])[mask[1]] ** 2).mean()
    m = image_scores(pred[1:], gt[1:], mask[1:])
    assert np.isclose(m["psnr"], 10 * np.log10(1 / mse)) and m["ssim"] < 1
    from skimage.metrics import peak_signal_noise_ratio

    assert np.isclose(image_scores(pred[1:], gt[1:])["psnr"], peak_signal_noise_ratio(gt[1], pred[1], data_range=1.0))


def test_acceleration_error_is_zero_for_a_constant_velocity_offset_and_by_hand_for_a_jolt():
    from animrecon.core.metrics import acceleration_error

    T = np.arange(6, dtype=float)[:, None, None]
    gt = np.concatenate([T * [1.0, 0, 0], T * [0, 2.0, 0]], axis=1)  # (6, 2, 3)
    assert acceleration_error(gt + T * 0.5 + 3, gt) == 0  # drift at constant velocity is no jitter
    jolt = gt.copy()
    jolt[3, 0, 2] += 1.0  # one joint jumps 1 at frame 3: accelerations +1, -2, +1 at frames 2, 3, 4
    assert np.isclose(acceleration_error(jolt, gt), (1 + 2 + 1) / (4 * 2))

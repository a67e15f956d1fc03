"""A camera from 2D-3D correspondences (the monocular fit's camera start): against the truth of a
synthetic camera, with detector-like noise and outliers, and from a handful of part centroids."""

import cv2
import numpy as np

from animrecon.core.sfm import focal_guess, pose_from_correspondences


def scene(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3)) * [0.3, 0.1, 0.1]  # an animal-shaped cloud
    R = cv2.Rodrigues(np.array([0.3, -0.5, 0.2]))[0]
    t = np.array([0.1, -0.05, 2.0])
    K = np.array([[500.0, 0, 170], [0, 480, 110], [0, 0, 1]])  # unequal focal lengths, off-centre
    uv = (X @ R.T + t) @ K.T
    return X, uv[:, :2] / uv[:, 2:], R, t, K, rng


def angle_deg(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def test_the_pose_comes_back_through_noise_and_a_third_wrong_correspondences():
    X, uv, R, t, K, rng = scene(300)
    uv = uv + rng.normal(scale=1.0, size=uv.shape)
    bad = rng.random(len(uv)) < 0.3
    uv[bad] = rng.uniform([0, 0], [340, 220], size=(bad.sum(), 2))
    uv[5] = np.nan  # a dropped correspondence
    R2, t2, inliers = pose_from_correspondences(uv, X, K)
    assert angle_deg(R2, R) < 0.5 and np.linalg.norm(t2 - t) < 0.01 * np.linalg.norm(t)
    assert not inliers[bad].any() and inliers[~bad].mean() > 0.95 and not inliers[5]


def test_six_part_centroids_are_enough_and_three_are_not():
    X, uv, R, t, K, _ = scene(6, seed=1)
    R2, t2, _ = pose_from_correspondences(uv, X, K, min_inliers=6)
    assert angle_deg(R2, R) < 0.1 and np.linalg.norm(t2 - t) < 1e-3
    assert pose_from_correspondences(uv[:3], X[:3], K) is None


def test_the_focal_guess_is_about_a_45_degree_view_of_the_longer_side():
    f = focal_guess((1920, 1080))
    assert f == 1.2 * 1920 and 40 < np.degrees(2 * np.arctan(1920 / 2 / f)) < 50

"""core.clouds: the floor plane made repeatable."""

import numpy as np

from animrecon.core.clouds import refine_plane


def test_planes_ransac_left_apart_come_out_the_same():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, (4000, 2))
    floor = np.column_stack([xy, 0.02 * xy[:, 0] + rng.normal(0, 0.002, len(xy))])  # z = 0.02 x, 2 mm noise
    clutter = rng.uniform(-1, 1, (1000, 3)) * [1, 1, 0.5] + [0, 0, 0.3]
    P = np.vstack([floor, clutter])
    truth = np.array([-0.02, 0, 1.0, 0]) / np.linalg.norm([-0.02, 0, 1.0])
    a = refine_plane(P, truth + [0.004, -0.003, 0, 0.001], 0.01)
    b = refine_plane(P, truth + [-0.003, 0.002, 0, -0.002], 0.01)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[0], truth, atol=1e-3)
    assert set(range(len(floor))) >= set(a[1].tolist()) - set(np.flatnonzero(np.abs(clutter[:, 2] - 0.02 * clutter[:, 0]) <= 0.01) + len(floor))
    assert len(a[1]) > 0.99 * len(floor)

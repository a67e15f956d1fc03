"""The depth-reversed twin of a calibration and the handedness test that tells it apart."""

from __future__ import annotations

import numpy as np
import torch

from animrecon.core.quality import handedness
from animrecon.core.rotations import random_rotvec, rotvec_to_matrix
from animrecon.core.sfm import Adjusted, depth_reversed


def _scene(distance: float, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    X = np.random.default_rng(seed).normal(0, 1, (40, 3))
    R = {c: rotvec_to_matrix(random_rotvec(1, max_angle=0.6, generator=g)[0]).numpy() for c in range(3)}
    t = {c: np.array([0.0, 0.0, distance]) - R[c] @ np.zeros(3) for c in range(3)}
    return Adjusted(R, t, X, np.zeros(0), np.ones(3))


def _project(R, t, X):
    x = X @ R.T + t
    return x[:, :2] / x[:, 2:]


def test_the_twin_projects_alike_when_far_and_is_the_mirror_image():
    cal = _scene(distance=2000.0)
    R, t, X = depth_reversed(cal, ref=0)
    np.testing.assert_allclose(R[0], cal.R[0], atol=1e-12)  # the reference camera stays
    np.testing.assert_allclose(t[0], cal.t[0], atol=1e-9)
    for c in range(3):
        assert np.isclose(np.linalg.det(R[c]), 1)
        a, b = _project(cal.R[c], cal.t[c], cal.points), _project(R[c], t[c], X)
        assert np.abs(a - b).max() < 2e-6 * np.abs(a).max() * 2000  # equal up to depth / distance
    near = _scene(distance=8.0)
    Rn, tn, Xn = depth_reversed(near, ref=0)
    assert np.abs(_project(near.R[1], near.t[1], near.points) - _project(Rn[1], tn[1], Xn)).max() > 1e-3  # perspective tells
    proper, mirrored = handedness(X[None], cal.points)
    assert mirrored < 0.01 < proper  # a reflection of the points: fits only mirrored


def test_handedness_of_a_posed_copy():
    g = np.random.default_rng(1)
    ref = g.normal(0, 1, (20, 3))
    R = rotvec_to_matrix(torch.tensor([0.3, -1.2, 0.4], dtype=torch.float64)).numpy()
    X = 2.0 * ref @ R.T + 5 + g.normal(0, 0.05, ref.shape)  # moved, scaled, a little noise
    X[3] = np.nan
    proper, mirrored = handedness(np.stack([X, X]), ref)
    assert proper < 0.05 < 0.3 < mirrored
    assert np.isnan(handedness(np.full((2, 20, 3), np.nan), ref)[0])

import math

import numpy as np
import pytest
import torch

from animrecon.core.procrustes import umeyama
from animrecon.core.rotations import random_rotvec, rotvec_to_matrix
from animrecon.errors import ShapeError


@pytest.mark.parametrize("batch", [(), (2,), (1, 2)])
def test_recovers_known_similarity(batch, gen):
    x = torch.randn(*batch, 30, 3, generator=gen, dtype=torch.float64)
    Rt = rotvec_to_matrix(random_rotvec(*batch, generator=gen))
    s = torch.full(batch, 2.5, dtype=torch.float64)
    t = torch.randn(*batch, 3, generator=gen, dtype=torch.float64)
    y = s[..., None, None] * x @ Rt.transpose(-1, -2) + t[..., None, :]
    sim = umeyama(x, y)
    np.testing.assert_allclose(sim.R.numpy(), Rt.numpy(), atol=1e-10)
    np.testing.assert_allclose(sim.scale.numpy(), s.numpy(), atol=1e-10)
    np.testing.assert_allclose(sim.t.numpy(), t.numpy(), atol=1e-10)
    np.testing.assert_allclose(sim.apply(x).numpy(), y.numpy(), atol=1e-10)


def test_nan_points_are_ignored(gen):
    x = torch.randn(10, 3, generator=gen, dtype=torch.float64)
    y = x + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    y[2] = math.nan
    x[5, 1] = math.nan
    sim = umeyama(x, y)
    np.testing.assert_allclose(sim.t.numpy(), [1, 2, 3], atol=1e-10)
    np.testing.assert_allclose(sim.scale.numpy(), 1, atol=1e-10)


def test_without_scale(gen):
    x = torch.randn(10, 3, generator=gen, dtype=torch.float64)
    sim = umeyama(x, 3 * x, with_scale=False)
    np.testing.assert_allclose(sim.scale.numpy(), 1.0)
    np.testing.assert_allclose(sim.R.numpy(), np.eye(3), atol=1e-10)


def test_too_few_points():
    x = torch.randn(2, 3, dtype=torch.float64)
    with pytest.raises(ShapeError, match="at least 3 valid"):
        umeyama(x, x)
    with pytest.raises(ShapeError, match="y: expected shape"):
        umeyama(torch.zeros(4, 3), torch.zeros(5, 3))

import numpy as np
import pytest

from animrecon.core.boards import BoardSpec, calibrate_intrinsics, detect
from animrecon.synth.boards import board_views


@pytest.mark.parametrize("spec", [BoardSpec("checkerboard", (9, 7), 10.0), BoardSpec("charuco", (7, 5), 10.0, 7.5)])
def test_board_intrinsics_match_the_truth(spec):
    K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
    views = board_views(spec, K, (640, 480), 12, np.random.default_rng(0), distance=150.0)
    dets = [d for d in (detect(v, spec) for v in views) if d is not None]
    assert len(dets) >= 10
    res = calibrate_intrinsics(dets, (640, 480))
    np.testing.assert_allclose(res["K"][[0, 1], [0, 1]], [800, 800], rtol=0.01)
    np.testing.assert_allclose(res["K"][:2, 2], [319.5, 239.5], atol=8)
    assert res["rms_px"] < 0.5


def test_too_few_views_and_blank_images():
    spec = BoardSpec("checkerboard", (9, 7), 10.0)
    assert detect(np.full((480, 640), 128, np.uint8), spec) is None
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_intrinsics([], (640, 480))
    with pytest.raises(ValueError, match="unknown board kind"):
        detect(np.zeros((10, 10), np.uint8), BoardSpec("circles", (3, 3), 1.0))

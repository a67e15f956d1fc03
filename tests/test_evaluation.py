"""evaluate's pose-vs-pose pairing: a fit of some frames is compared with the truth's rows of
the same frame numbers, for the angles' correlation as for the joints."""

from pathlib import Path

import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.evaluation import angle_metrics
from animrecon.io.artifact import SCHEMAS, Artifact


def pose(theta, joints, frames=None, name="fit.h5") -> Artifact:
    data = {"theta": theta, "joints": joints, "bone_names": np.array(["a", "b"], dtype=object)}
    if frames is not None:
        data["frames"] = np.asarray(frames)
    return Artifact(Path(name), SCHEMAS["animrecon.fit"], "1.0", {}, data)


def truth(T=20, seed=0):
    g = np.random.default_rng(seed)
    return g.normal(size=(T, 2, 3)), g.normal(size=(T, 2, 3))


def test_a_gappy_fit_is_paired_by_frame_number():
    theta, joints = truth()
    kept = np.array([0, 1, 2, 7, 8, 9, 15, 16, 17, 18])  # a held-out gap, as fit --monocular leaves
    gt = pose(theta, joints, np.arange(20), "truth.h5")
    exact = angle_metrics(pose(theta[kept], joints[kept], kept), gt, None, [])
    assert exact["pearson_mean"] == pytest.approx(1.0)
    assert exact["joints"]["mpjpe_sequence_aligned"] == pytest.approx(0.0, abs=1e-9)
    assert exact["joints"]["acceleration_error"] == pytest.approx(0.0, abs=1e-9)
    # a frame the truth lacks is left out, not shifted onto its neighbour's row
    extra = np.append(kept, 40)
    late = angle_metrics(pose(np.concatenate([theta[kept], theta[:1]]), np.concatenate([joints[kept], joints[:1]]),
                              extra), gt, None, [])
    assert late["pearson_mean"] == pytest.approx(1.0)


def test_without_frame_numbers_the_first_rows_and_errors():
    theta, joints = truth()
    gt = pose(theta, joints, None, "truth.h5")
    assert angle_metrics(pose(theta[:5], joints[:5]), gt, None, [])["pearson_mean"] == pytest.approx(1.0)
    with pytest.raises(AnimreconError, match="fit.h5: 30 frames, truth.h5 has 20"):
        angle_metrics(pose(*truth(30)), gt, None, [])
    with pytest.raises(AnimreconError, match="fit.h5: 0 of its 3 frames are in truth.h5"):
        angle_metrics(pose(theta[:3], joints[:3], [50, 51, 52]), pose(theta, joints, np.arange(20), "truth.h5"),
                      None, [])

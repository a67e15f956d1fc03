import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.artifact import write_artifact
from animrecon.project import Project
from animrecon.stages.evaluate import evaluate, summary_rows
from tests.core.test_metrics import ring_cameras


def names(*n):
    return np.array(n, dtype=object)


def test_cameras(tmp_path):
    gt = ring_cameras()
    cams = {**gt, "names": names("cam1", "cam2", "cam3", "cam4"), "image_size": np.tile([640, 480], (4, 1))}
    write_artifact(tmp_path / "gt.h5", "animrecon.cameras", cams, units="m")
    # same cameras, stored in another order: matched by name
    order = [2, 0, 3, 1]
    write_artifact(tmp_path / "pred.h5", "animrecon.cameras", {k: v[order] for k, v in cams.items()}, units="m")
    res = evaluate(Project(tmp_path), "pred.h5", "gt.h5")
    assert res["cameras"]["mean_reprojection_px"] == pytest.approx(0, abs=1e-6)
    assert any(r[0].startswith("camera rotation") for r in summary_rows(res))


def test_masks_and_measurements(tmp_path):
    m = np.zeros((2, 3, 8, 8), np.uint8)
    m[:, :, 2:6, 2:6] = 1
    p = m.copy()
    p[:, :, 2:6, 2:4] = 0  # half of each mask
    for name, arr in (("gt", m), ("pred", p)):
        write_artifact(tmp_path / f"{name}_m.h5", "animrecon.masks",
                       {"masks": arr, "camera_names": names("a", "b"), "frames": np.arange(3)}, units="m")
    res = evaluate(Project(tmp_path), "pred_m.h5", "gt_m.h5")
    assert res["masks"]["iou"] == pytest.approx(0.5)
    for name, vals in (("gt", [[1.0, 2.0]]), ("pred", [[1.1, 2.0]])):
        write_artifact(tmp_path / f"{name}_x.h5", "animrecon.measurements",
                       {"values": np.array(vals), "names": names("height", "length"), "subjects": names("cow1")}, units="m")
    res = evaluate(Project(tmp_path), "pred_x.h5", "gt_x.h5")
    per = res["measurements"]["per_measurement"]
    assert per["height"]["mae"] == pytest.approx(0.1) and per["height"]["mape"] == pytest.approx(10.0)
    assert res["measurements"]["mape_mean"] == pytest.approx(5.0) and res["measurements"]["subjects"] == ["cow1"]


def test_keypoints_matched_by_name(tmp_path):
    kp = np.random.default_rng(0).normal(size=(4, 3, 3))
    write_artifact(tmp_path / "gt.h5", "animrecon.keypoints3d", {"keypoints": kp, "keypoint_names": names("a", "b", "c")}, units="mm")
    pred = kp[:, [2, 0]] + np.array([0.1, 0, 0])
    write_artifact(tmp_path / "pred.h5", "animrecon.keypoints3d", {"keypoints": pred, "keypoint_names": names("c", "a")}, units="mm")
    res = evaluate(Project(tmp_path), "pred.h5", "gt.h5")
    assert res["keypoints"]["keypoints_matched"] == 2
    assert res["keypoints"]["mpjpe"] == pytest.approx(0.1)
    write_artifact(tmp_path / "m.h5", "animrecon.keypoints3d", {"keypoints": kp, "keypoint_names": names("a", "b", "c")}, units="m")
    with pytest.raises(AnimreconError, match="units 'm' differ"):
        evaluate(Project(tmp_path), "m.h5", "gt.h5")
    write_artifact(tmp_path / "x.h5", "animrecon.keypoints3d", {"keypoints": kp, "keypoint_names": names("x", "y", "z")}, units="mm")
    with pytest.raises(AnimreconError, match="no keypoint names in common"):
        evaluate(Project(tmp_path), "x.h5", "gt.h5")


def test_incomparable_schemas(tmp_path):
    write_artifact(tmp_path / "x.h5", "animrecon.measurements",
                   {"values": np.ones((1, 1)), "names": names("h"), "subjects": names("s")}, units="m")
    write_artifact(tmp_path / "k.h5", "animrecon.keypoints3d", {"keypoints": np.zeros((1, 1, 3)), "keypoint_names": names("a")}, units="m")
    with pytest.raises(AnimreconError, match="cannot compare a animrecon.measurements artifact"):
        evaluate(Project(tmp_path), "x.h5", "k.h5")

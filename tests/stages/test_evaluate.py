import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.artifact import write_artifact
from animrecon.project import Project
from animrecon.reports.evaluate import summary_rows
from animrecon.stages.evaluate import evaluate
from tests.core.test_metrics import ring_cameras
from tests.helpers import set_config
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)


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


def test_the_headline_follows_how_the_cameras_were_made(tmp_path):
    """Points triangulated with cameras calibrated from keypoints alone live in an arbitrary
    frame: the sequence-aligned figures lead (table and JSON); with given cameras the raw ones."""
    rng = np.random.default_rng(1)
    kp = rng.normal(size=(5, 4, 3))
    write_artifact(tmp_path / "gt.h5", "animrecon.keypoints3d", {"keypoints": kp, "keypoint_names": names(*"abcd")},
                   units="m")
    cams = {"names": names("c0", "c1"), "image_size": np.array([[640, 480]] * 2), "K": np.tile(np.eye(3), (2, 1, 1)),
            "dist": np.zeros((2, 5)), "R": np.tile(np.eye(3), (2, 1, 1)), "t": np.zeros((2, 3))}
    moved = 2 * kp @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + 5  # another frame, same shape
    for world in ("keypoints", "given"):
        write_artifact(tmp_path / f"cams_{world}.h5", "animrecon.cameras", cams, units="m", attrs={"world": world})
        write_artifact(tmp_path / f"pred_{world}.h5", "animrecon.keypoints3d",
                       {"keypoints": moved, "keypoint_names": names(*"abcd")}, units="m",
                       inputs={"cameras": tmp_path / f"cams_{world}.h5"})
    arbitrary = evaluate(Project(tmp_path), "pred_keypoints.h5", "gt.h5")
    k = arbitrary["keypoints"]
    assert k["world"] == "keypoints" and k["headline"]["alignment"] == "one similarity for the sequence"
    assert k["headline"]["mpjpe"] == pytest.approx(0, abs=1e-9) and k["mpjpe"] > 1
    rows = summary_rows(arbitrary)
    assert rows[0][0] == "MPJPE (one similarity for the sequence)" and float(rows[0][1]) < 1e-6
    assert any("raw world frame: arbitrary, cameras from keypoints" in r[0] for r in rows)
    given = evaluate(Project(tmp_path), "pred_given.h5", "gt.h5")
    assert given["keypoints"]["world"] == "given" and given["keypoints"]["headline"]["mpjpe"] > 1
    assert summary_rows(given)[0][0] == "MPJPE (raw world frame)"


def test_incomparable_schemas(tmp_path):
    write_artifact(tmp_path / "x.h5", "animrecon.measurements",
                   {"values": np.ones((1, 1)), "names": names("h"), "subjects": names("s")}, units="m")
    write_artifact(tmp_path / "k.h5", "animrecon.keypoints3d", {"keypoints": np.zeros((1, 1, 3)), "keypoint_names": names("a")}, units="m")
    with pytest.raises(AnimreconError, match="cannot compare a animrecon.measurements artifact"):
        evaluate(Project(tmp_path), "x.h5", "k.h5")


def test_leave_one_camera_out_needs_no_truth(tiny, tmp_path):  # noqa: F811
    """cameras vs keypoints2d: each camera predicted from the others. On noisy synthetic
    detections (outliers, swaps) BPST predicts them better than plain DLT, and a wrong
    camera shows: its own score and its neighbours' grow."""
    import shutil

    from animrecon.cli import main

    root = tmp_path / "p"
    shutil.copytree(tiny, root)
    assert main(["-p", str(root), "import-keypoints"]) == 0
    shutil.copy(root / "truth" / "cameras.h5", root / "cameras.h5")
    set_config(root, "triangulate", lambda_t=0.5)  # the choice of it is tested elsewhere
    res = evaluate(Project(root), "cameras.h5", "keypoints2d.h5")["leave_one_camera_out"]
    assert set(res["bpst"]["per_camera"]) == {"cam1", "cam2", "cam3"}
    assert res["bpst"]["median_px"] < res["dlt"]["median_px"]
    assert all(v["detections"] > 0 for v in res["dlt"]["per_camera"].values())
    import h5py

    with h5py.File(root / "cameras.h5", "a") as f:  # cam2 moved sideways by 5% of its distance
        f["t"][1] = f["t"][1] + np.array([0.05, 0, 0]) * np.linalg.norm(f["t"][1])
    bad = evaluate(Project(root), "cameras.h5", "keypoints2d.h5")["leave_one_camera_out"]
    assert bad["bpst"]["per_camera"]["cam2"]["median_px"] > 3 * res["bpst"]["per_camera"]["cam2"]["median_px"]
    with pytest.raises(AnimreconError, match="leaving one out needs at least 3"):
        kp = root / "kp2.h5"
        from animrecon.io.artifact import read_artifact

        k = read_artifact(root / "keypoints2d.h5", "animrecon.keypoints2d")
        write_artifact(kp, "animrecon.keypoints2d", {"keypoints": k["keypoints"][:2], "confidence": k["confidence"][:2],
                       "camera_names": names("cam1", "cam2"), "keypoint_names": k["keypoint_names"]}, units="px")
        evaluate(Project(root), "cameras.h5", "kp2.h5")

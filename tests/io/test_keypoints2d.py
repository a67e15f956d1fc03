"""Each 2D keypoint importer on a golden file in the format's real layout."""

from pathlib import Path

import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.keypoints2d import KEYPOINT_FORMATS, camera_name, merge_cameras, natural_key

DATA = Path(__file__).resolve().parents[1] / "data" / "keypoints"


def test_detection():
    expect = {"dlc_single_cam1.csv": "dlc-csv", "dlc_multi_cam10.csv": "dlc-csv", "anipose_cam3.csv": "anipose-csv",
              "cam4DLC_resnet50_beeJun1shuffle1_100000.h5": "dlc-h5", "sleap_cam5.analysis.h5": "sleap-h5",
              "openpose_cam2": "openpose-json"}
    for name, fmt in expect.items():
        assert KEYPOINT_FORMATS.resolve(DATA / name).name == fmt, name


def test_dlc_csv_single():
    tr = KEYPOINT_FORMATS.load(DATA / "dlc_single_cam1.csv")
    assert tr.names == ["head", "tail"]
    np.testing.assert_allclose(tr.xy[0], [[10.5, 20.25], [30.0, 40.0]])
    assert np.isnan(tr.xy[1, 1]).all() and tr.confidence[1, 1] == 0
    np.testing.assert_allclose(tr.confidence[:, 0], [0.99, 0.98, 0.97])


def test_dlc_csv_multi_animal():
    tr = KEYPOINT_FORMATS.load(DATA / "dlc_multi_cam10.csv")
    np.testing.assert_allclose(tr.xy[:, 0], [[1.0, 2.0], [1.5, 2.5]])
    tr2 = KEYPOINT_FORMATS.load(DATA / "dlc_multi_cam10.csv", individual="bee2")
    np.testing.assert_allclose(tr2.xy[0, 0], [100.0, 200.0])
    with pytest.raises(AnimreconError, match="individual 'bee3' not found; the file has bee1, bee2"):
        KEYPOINT_FORMATS.load(DATA / "dlc_multi_cam10.csv", individual="bee3")


def test_dlc_h5():
    tr = KEYPOINT_FORMATS.load(DATA / "cam4DLC_resnet50_beeJun1shuffle1_100000.h5")
    assert tr.names == ["head", "tail"]
    np.testing.assert_allclose(tr.xy[1, 0], [5.0, 6.0])
    assert np.isnan(tr.xy[1, 1]).all()
    np.testing.assert_allclose(tr.confidence[0], [0.9, 0.8])


def test_sleap():
    tr = KEYPOINT_FORMATS.load(DATA / "sleap_cam5.analysis.h5")
    assert tr.names == ["head", "thorax", "tail"] and tr.xy.shape == (4, 3, 2)
    np.testing.assert_allclose(tr.xy[3, 2], [23.0, 102.0])
    assert np.isnan(tr.xy[2, 1]).all() and tr.confidence[2, 1] == 0
    np.testing.assert_allclose(tr.confidence[0, 0], 0.75)
    np.testing.assert_allclose(KEYPOINT_FORMATS.load(DATA / "sleap_cam5.analysis.h5", individual="track_1").xy[0, 0], [500, 500])


def test_openpose():
    """25 keypoints are BODY_25 or BODY_25B, whose names differ: never guessed."""
    with pytest.raises(AnimreconError, match="fit the layouts body25 and body25b.*--skeleton"):
        KEYPOINT_FORMATS.load(DATA / "openpose_cam2")
    b = KEYPOINT_FORMATS.load(DATA / "openpose_cam2", skeleton="body25b")
    assert b.names[:3] == ["Nose", "LEye", "REye"] and b.names[17:19] == ["UpperNeck", "HeadTop"]
    with pytest.raises(AnimreconError, match="layout coco17 has 17"):
        KEYPOINT_FORMATS.load(DATA / "openpose_cam2", skeleton="coco17")
    tr = KEYPOINT_FORMATS.load(DATA / "openpose_cam2", skeleton="body25")
    assert tr.names[:2] == ["Nose", "Neck"] and len(tr.names) == 25
    assert tr.xy.shape == (3, 25, 2)
    np.testing.assert_allclose(tr.xy[2, 0], [102.0, 50.0])  # the more confident person
    assert np.isnan(tr.xy[1]).all()  # nobody in frame 1
    assert np.isnan(tr.xy[0, 3]).all()  # (0, 0, 0): not detected


def test_anipose_csv():
    tr = KEYPOINT_FORMATS.load(DATA / "anipose_cam3.csv")
    assert tr.names == ["head", "tail"]
    np.testing.assert_allclose(tr.xy[1, 0], [5.5, 6.5])
    np.testing.assert_allclose(tr.confidence[:, 1], [0.2, 0.0])


def test_camera_names_and_natural_order():
    assert camera_name(Path("cam10DLC_x.h5")) == "cam10"
    assert camera_name(Path("Camera-3_video.csv")) == "Camera-3"
    assert camera_name(Path("side_view.csv"), r"(?P<cam>side|top)") == "side"
    assert camera_name(Path("other.csv")) == "other"
    assert sorted(["cam10", "cam2", "cam1"], key=natural_key) == ["cam1", "cam2", "cam10"]


def test_merge_reconciles_names_and_frames():
    a = KEYPOINT_FORMATS.load(DATA / "dlc_single_cam1.csv")  # head, tail; 3 frames
    b = KEYPOINT_FORMATS.load(DATA / "sleap_cam5.analysis.h5")  # head, thorax, tail; 4 frames
    cams, names, frames, xy, conf, notes, warnings = merge_cameras({"cam10": a, "cam2": b})
    assert cams == ["cam2", "cam10"] and names == ["head", "thorax", "tail"]
    assert xy.shape == (2, 4, 3, 2)
    np.testing.assert_allclose(xy[1, 0, 0], [10.5, 20.25])
    assert np.isnan(xy[1, :, 1]).all() and np.isnan(xy[1, 3]).all()
    assert any("no thorax" in n for n in notes) and any("3 frames of 4" in n for n in notes)
    assert not warnings


def test_merge_says_which_cameras_share_no_keypoint_name():
    from animrecon.io.keypoints2d import Track2D

    def track(names, nonfinite=0):
        return Track2D(names, np.zeros((2, len(names), 2)), np.ones((2, len(names))), nonfinite)

    with pytest.raises(AnimreconError, match=r"share no keypoint name \(cam1: a, b; cam2: x, y\)"):
        merge_cameras({"cam1": track(["a", "b"]), "cam2": track(["x", "y"])})
    *_, notes, warnings = merge_cameras({"cam1": track(["a", "b"]), "cam2": track(["a", "b"]),
                                         "cam3": track(["x", "y"], nonfinite=4)})
    assert any(w.startswith("cam3: none of its 2 keypoint names") for w in warnings)
    assert any(w.startswith("cam3: 4 detections had non-finite") for w in warnings)
    assert "cam1: no x, y (NaN)" in notes


def test_non_finite_detections_become_missing_and_are_counted(tmp_path):
    path = tmp_path / "cam1.csv"
    path.write_text("scorer,s,s,s,s,s,s\nbodyparts,a,a,a,b,b,b\ncoords,x,y,likelihood,x,y,likelihood\n"
                    "0,1,2,0.9,inf,4,0.9\n1,nan,2,0.8,3,4,nan\n2,nan,nan,nan,3,4,0.7\n")
    t = KEYPOINT_FORMATS.load(path)
    assert t.nonfinite == 3  # inf; NaN beside a likelihood; NaN likelihood beside coordinates (not: all NaN)
    assert np.isnan(t.xy[0, 1]).all() and np.isnan(t.xy[1, 0]).all() and np.isnan(t.xy[1, 1]).all()
    assert t.confidence[0, 1] == 0 and np.isfinite(t.xy[2, 1]).all()


def test_bad_files(tmp_path):
    bad = tmp_path / "cam1.csv"
    bad.write_text("scorer,a\nbodyparts,b\ncoords,z\n0,1\n")
    with pytest.raises(AnimreconError, match=r"cam1\.csv: coords level has \['z'\]"):
        KEYPOINT_FORMATS.load(bad)
    (tmp_path / "junk.txt").write_text("hello")
    with pytest.raises(AnimreconError, match="not a known 2D keypoint format"):
        KEYPOINT_FORMATS.load(tmp_path / "junk.txt")


def test_labelled_frames_keep_their_numbers(tmp_path):
    """DeepLabCut's labelled data (CollectedData: rows named labeled-data/video/imgNNN.png, as a
    MultiIndex or a path) in .csv and .h5, and OpenPose's numbered files: rows by frame number,
    and cameras merged on those numbers."""
    import pandas as pd

    from animrecon.io.keypoints2d import frame_numbers

    cols = pd.MultiIndex.from_product([["me"], ["head", "tail"], ["x", "y"]], names=["scorer", "bodyparts", "coords"])
    rows = [("labeled-data", "v1", f"img{n:03d}.png") for n in (168, 27, 72)]
    df = pd.DataFrame(np.arange(12.0).reshape(3, 4), columns=cols, index=pd.MultiIndex.from_tuples(rows))
    df.to_csv(tmp_path / "cam1.csv")
    df.to_hdf(tmp_path / "cam2.h5", key="df_with_missing", format="fixed")
    flat = df.copy()
    flat.index = ["/".join(r) for r in rows]
    flat.iloc[:2].to_hdf(tmp_path / "cam3.h5", key="df_with_missing", format="table")
    tracks = {c: KEYPOINT_FORMATS.load(tmp_path / f) for c, f in (("cam1", "cam1.csv"), ("cam2", "cam2.h5"),
                                                                ("cam3", "cam3.h5"))}
    for c in ("cam1", "cam2"):
        np.testing.assert_array_equal(tracks[c].frames, [27, 72, 168])
        np.testing.assert_array_equal(tracks[c].xy[0, 0], [4.0, 5.0])  # img027's row, sorted first
    np.testing.assert_array_equal(tracks["cam3"].frames, [27, 168])  # the rows of img168 and img027
    cams, names, frames, xy, *_ = merge_cameras(tracks)
    np.testing.assert_array_equal(frames, [27, 72, 168])
    assert np.isnan(xy[2, 1]).all() and np.isfinite(xy[2, [0, 2]]).all()

    op = tmp_path / "openpose"
    op.mkdir()
    for n in (3, 12):
        (op / f"trial_{n:012d}_keypoints.json").write_text(
            '{"people": [{"pose_keypoints_2d": ' + str([1.0, 2.0, 0.9] * 25) + "}]}")
    np.testing.assert_array_equal(KEYPOINT_FORMATS.load(op, skeleton="body25").frames, [3, 12])
    assert frame_numbers(range(5), tmp_path) is None  # plain row numbers: nothing to record
    with pytest.raises(AnimreconError, match="two rows have one frame number"):
        frame_numbers(["a/img1.png", "b/img001.png"], tmp_path)


def test_halpe26_by_its_count(tmp_path):
    from animrecon.io.keypoints2d import HALPE26

    (tmp_path / "f_000000000000_keypoints.json").write_text(
        '{"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": ' + str([5.0, 6.0, 0.8] * 26) + "}]}")
    assert KEYPOINT_FORMATS.load(tmp_path).names == HALPE26


def test_layout_segments_name_the_limbs():
    from animrecon.io.keypoints2d import LAYOUTS, layout_segments

    for name, names in LAYOUTS.items():
        segs = layout_segments(name)
        assert len(segs) >= 10 and all(a in names and b in names for a, b in segs), name
    assert ["LHip", "LKnee"] in layout_segments("body25b") and ["left_knee", "left_ankle"] in layout_segments("coco17")
    with pytest.raises(AnimreconError, match="expected one of body25"):
        layout_segments("mouse")


def test_a_session_tree_of_camera_folders(tmp_path):
    """A SLEAP / anipose session: one folder per camera (back/, mid/, top/), each with its
    analysis file and a calibration_images/ folder: the camera is the folder's name."""
    import shutil

    from animrecon.cli import main
    from animrecon.io.artifact import read_artifact

    session = tmp_path / "session"
    for cam in ("top", "back", "mid"):
        (session / cam / "calibration_images").mkdir(parents=True)
        (session / cam / "calibration_images" / "board_000.png").write_bytes(b"")
        shutil.copy(DATA / "sleap_cam5.analysis.h5", session / cam / "recording.analysis.h5")
    (tmp_path / "p").mkdir()
    assert main(["-p", str(tmp_path / "p"), "import-keypoints", str(session)]) == 0
    art = read_artifact(tmp_path / "p" / "keypoints2d.h5", "animrecon.keypoints2d")
    assert art.names("camera_names") == ["back", "mid", "top"]
    shutil.copy(DATA / "sleap_cam5.analysis.h5", session / "top" / "second.analysis.h5")
    from animrecon.stages.import_keypoints import expand_sources

    with pytest.raises(AnimreconError, match="top: 2 keypoint files"):
        expand_sources([session], "auto")


def test_skeleton_edges_from_a_dlc_config_and_a_sleap_analysis_file(tmp_path):
    from animrecon.io.keypoints2d import skeleton_edges

    assert skeleton_edges(DATA / "dlc_config.yaml") == [("head", "thorax"), ("thorax", "abdomen"), ("thorax", "L1_tip")]
    assert skeleton_edges(DATA / "sleap_cam5.analysis.h5") == [("head", "thorax")]
    bad = tmp_path / "config.yaml"
    bad.write_text("bodyparts: [a, b]\nskeleton: [a, b]\n")
    with pytest.raises(AnimreconError, match="config.yaml: field 'skeleton': expected DeepLabCut's list"):
        skeleton_edges(bad)
    with pytest.raises(AnimreconError, match="nowhere.yaml: not found.*built-in layout"):
        skeleton_edges(tmp_path / "nowhere.yaml")


def test_dlc_csv_without_its_scorer_row():
    """A DeepLabCut table with the scorer row removed (as edited by hand): bodyparts, coords."""
    tr = KEYPOINT_FORMATS.load(DATA / "cattle_left_without_scorer.csv")
    assert tr.names == ["withers_h", "hip_h", "post_ischium"] and tr.xy.shape == (1, 3, 2)
    np.testing.assert_allclose(tr.xy[0, 1], [1405.2, 352.8])
    np.testing.assert_allclose(tr.confidence[0], [0.97, 0.93, 0.41])

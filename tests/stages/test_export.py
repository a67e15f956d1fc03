"""animrecon export: glTF of a whole posed sequence against its own vertices, C3D read back
with the other library, anipose CSV against anipose's header, the overlay video re-read, and
the bad inputs."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.gltf import axes
from tests.helpers import one_line_error, shared_synth
from tests.io import gltf_reference as ref


@pytest.fixture(scope="module")
def tiny_made(tmp_path_factory) -> Path:
    root = shared_synth(tmp_path_factory, "tiny")
    shutil.copy(root / "truth" / "cameras.h5", root / "cameras.h5")
    assert main(["-q", "-p", str(root), "segment-import"]) == 0
    return root


@pytest.fixture
def tiny(tiny_made, tmp_path, monkeypatch) -> Path:
    root = tmp_path / "tiny"
    shutil.copytree(tiny_made, root)
    monkeypatch.chdir(root)
    return root


def test_gltf_of_every_frame_matches_the_pose_vertices(tiny):
    """The truth pose (Template.forward of every frame, written by synth) exported as glTF and
    evaluated by the numpy reader: the same vertices, in glTF's metres and axes, at the
    recorded times."""
    assert main(["export", "truth/pose.h5", "--to", "pose.glb", "--template", "template.h5"]) == 0
    pose = read_artifact(tiny / "truth" / "pose.h5")
    P, sigma = axes("z", "mm")
    want = sigma * pose["vertices"] @ P.T
    extent = np.ptp(want.reshape(-1, 3), 0).max()
    for t in range(len(want)):
        assert np.abs(ref.posed_vertices(tiny / "pose.glb", t) - want[t]).max() / extent < 1e-5, t
    doc, blob = ref.load(tiny / "pose.glb")
    times = ref.read(doc, blob, doc["animations"][0]["samplers"][0]["input"])[:, 0]
    np.testing.assert_allclose(times, np.arange(len(want)) / float(pose.attrs["fps"]), rtol=1e-6)
    names = pose.names("keypoint_names")[:3]
    np.testing.assert_allclose(ref.node_positions(tiny / "pose.glb", names, 4), sigma * pose["keypoints"][4, :3] @ P.T,
                               atol=1e-6 * extent)


def test_gltf_round_trip_through_import_template(tiny):
    assert main(["export", "template.h5", "--to", "t.gltf"]) == 0
    assert main(["import-template", "t.gltf", "--format", "gltf", "-o", "back.h5"]) == 0
    a, b = read_artifact(tiny / "template.h5"), read_artifact(tiny / "back.h5")
    np.testing.assert_allclose(b["vertices"], a["vertices"], atol=1e-4)  # float32 mm
    for key in ("faces", "parents", "skin/vertex", "skin/bone", "mirror", "part_labels", "bone_pairs", "locked_axes"):
        np.testing.assert_array_equal(b[key], a[key], err_msg=key)
    assert b.names("bone_names") == a.names("bone_names")
    np.testing.assert_allclose(b["skin/weight"], a["skin/weight"], atol=1e-6)
    np.testing.assert_allclose(b["rest_transforms"], a["rest_transforms"], atol=1e-4)


def _points3d(path: Path) -> dict:
    """A points3d artifact with a gap in its frame numbers, missing keypoints and errors."""
    g = np.random.default_rng(0)
    frames = np.array([10, 11, 12, 15, 16])
    P = g.normal(0, 20, (5, 3, 3))
    P[1, 2] = np.nan
    err = g.uniform(0.1, 3, (5, 3))
    views = np.full((5, 3), 3, np.int32)
    views[1, 2] = 0
    data = {"keypoints": P, "reprojection_error": err, "views": views, "flags": np.zeros((5, 3), np.int32),
            "keypoint_names": np.array(["nose", "left ear", "tail_base"], dtype=object), "frames": frames,
            "segments": np.zeros((0, 2), np.int64), "segment_lengths": np.zeros(0)}
    write_artifact(path, "animrecon.points3d", data, units="mm", attrs={"fps": 50.0})
    return data


@pytest.mark.filterwarnings("ignore:No analog data")
def test_c3d_written_with_c3d_reads_back_with_ezc3d(tmp_path, monkeypatch):
    ezc3d = pytest.importorskip("ezc3d")
    import c3d

    monkeypatch.chdir(tmp_path)
    d = _points3d(tmp_path / "points3d.h5")
    assert main(["export", "points3d.h5", "--to", "p.c3d"]) == 0
    c = ezc3d.c3d(str(tmp_path / "p.c3d"))
    assert list(c["parameters"]["POINT"]["LABELS"]["value"]) == ["nose", "left ear", "tail_base"]
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == 50.0
    assert c["parameters"]["POINT"]["UNITS"]["value"][0].strip() == "mm"
    assert c["header"]["points"]["first_frame"] == 10  # ezc3d counts from 0: C3D's frame 11 is frame number 10
    pts = c["data"]["points"][:3].transpose(2, 1, 0)  # (frames 10..16, K, 3)
    assert len(pts) == 7
    rows = d["frames"] - 10
    seen = np.isfinite(d["keypoints"]).all(-1)
    np.testing.assert_allclose(pts[rows][seen], d["keypoints"][seen], rtol=1e-6, atol=1e-4)
    assert np.isnan(pts[rows][~seen]).all() and np.isnan(pts[[3, 4]]).all()  # missing, and the gap's frames
    with open(tmp_path / "p.c3d", "rb") as h:  # residuals: the c3d reader (ezc3d decodes float files' residual word otherwise)
        got = np.array([p[:, 3] for _, p, _ in c3d.Reader(h).read_frames()])
    np.testing.assert_allclose(got[rows][seen], np.round(d["reprojection_error"][seen], 1), atol=0.051)
    assert (got[rows][~seen] == -1).all()


ANIPOSE_HEADER = ("nose_x,nose_y,nose_z,nose_error,nose_ncams,nose_score,"
                  "left ear_x,left ear_y,left ear_z,left ear_error,left ear_ncams,left ear_score,"
                  "tail_base_x,tail_base_y,tail_base_z,tail_base_error,tail_base_ncams,tail_base_score,"
                  "M_00,M_01,M_02,M_10,M_11,M_12,M_20,M_21,M_22,center_0,center_1,center_2,fnum")


def test_anipose_csv_has_anipose_columns_and_our_values(tmp_path, monkeypatch):
    import pandas as pd

    monkeypatch.chdir(tmp_path)
    d = _points3d(tmp_path / "points3d.h5")
    assert main(["export", "points3d.h5", "--to", "pose-3d.csv"]) == 0
    text = (tmp_path / "pose-3d.csv").read_text()
    assert text.splitlines()[0] == ANIPOSE_HEADER  # the layout anipose's triangulate writes
    df = pd.read_csv(tmp_path / "pose-3d.csv")
    np.testing.assert_array_equal(df["fnum"], d["frames"])
    np.testing.assert_allclose(df["nose_x"], d["keypoints"][:, 0, 0])
    np.testing.assert_allclose(df["tail_base_error"].dropna(), np.delete(d["reprojection_error"][:, 2], 1))
    assert df.loc[1, ["tail_base_x", "tail_base_error", "tail_base_ncams"]].isna().all()
    np.testing.assert_array_equal(df["left ear_ncams"], 3)
    assert (df["M_00"] == 1).all() and (df["M_01"] == 0).all()


def test_overlay_video_plays_and_outlines_the_animal(tiny):
    import cv2

    assert main(["export", "truth/pose.h5", "--to", "fit.mp4", "--template", "template.h5", "--camera", "cam1"]) == 0
    video = cv2.VideoCapture(str(tiny / "fit.mp4"))
    frames = []
    while True:
        ok, img = video.read()
        if not ok:
            break
        frames.append(img[..., ::-1])  # RGB
    masks = read_artifact(tiny / "masks.h5")["masks"][0]
    assert len(frames) == len(masks) and frames[0].shape[:2] == (4 * 96, 4 * 128)  # small footage enlarged 4x
    img = frames[5].astype(int)
    mask = cv2.resize(masks[5], (4 * 128, 4 * 96), interpolation=cv2.INTER_NEAREST)
    red = (img[..., 0] > 150) & (img[..., 0] - img[..., 1] > 60) & (img[..., 0] - img[..., 2] > 60)
    edge = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((7, 7), np.uint8)) > 0
    thin = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    assert red.sum() > 0.3 * thin.sum()  # an outline all round the animal
    assert (red & edge).sum() > 0.8 * red.sum()  # on the mask's edge


def test_export_bad_inputs_one_line_and_nothing_written(tiny, capsys):
    one_line_error(capsys, ["export", "truth/pose.h5", "--to", "p.glb"], "truth/pose.h5", "--template")
    one_line_error(capsys, ["export", "template.h5", "--to", "t.obj"], "t.obj", "unknown export format")
    one_line_error(capsys, ["export", "template.h5", "--to", "t.c3d"], "template", "no motion")
    one_line_error(capsys, ["export", "truth/pose.h5", "--to", "p.glb", "-t", "template.h5", "--frames", "5:40"],
                   "--frames 5:40", "0 to 9")
    one_line_error(capsys, ["export", "truth/pose.h5", "--to", "p.glb", "-t", "template.h5", "--frames", "a-b"], "START:STOP")
    one_line_error(capsys, ["export", "nothere.h5", "--to", "p.glb"], "nothere.h5", "not found")
    one_line_error(capsys, ["export", "masks.h5", "--to", "p.glb"], "masks.h5")
    (tiny / "afile").write_text("x")
    one_line_error(capsys, ["export", "template.h5", "--to", "afile/t.glb"], "afile")
    one_line_error(capsys, ["export", "template.h5", "--to", "t.glb", "--max-influences", "0"], "--max-influences")
    assert not list(tiny.glob("*.glb")) and not list(tiny.glob("*.c3d")) and not (tiny / "t.obj").exists()


def test_a_rate_nobody_recorded_is_asked_for(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _points3d(tmp_path / "p.h5")
    a = read_artifact(tmp_path / "p.h5")
    write_artifact(tmp_path / "points3d.h5", "animrecon.points3d", a.data, units="mm")  # no fps
    one_line_error(capsys, ["export", "points3d.h5", "--to", "p.c3d"], "no frame rate", "--fps")
    assert main(["export", "points3d.h5", "--to", "p.c3d", "--fps", "25"]) == 0
    assert main(["export", "points3d.h5", "--to", "p.csv"]) == 0  # anipose's CSV needs none


def test_a_monocular_fit_is_drawn_in_the_camera_it_fitted(tiny):
    """A fit.h5 as fit --monocular writes it (per-frame camera_K / R / t), here the truth pose
    seen by cam1 moved 5 px right each frame: the video's outline moves with it."""
    import cv2

    pose = read_artifact(tiny / "truth" / "pose.h5")
    cams = read_artifact(tiny / "cameras.h5")
    T = len(pose["theta"])
    K = np.repeat(cams["K"][:1], T, 0).copy()
    K[:, 0, 2] += 5 * np.arange(T)
    data = {k: pose[k] for k in ("theta", "beta", "scale", "rotation", "translation", "vertices", "joints", "keypoints")}
    data |= {"bone_names": np.array(pose.names("bone_names"), dtype=object),
             "keypoint_names": np.array(pose.names("keypoint_names"), dtype=object), "loss": np.zeros(T),
             "terms": np.zeros((T, 1)), "term_names": np.array(["obj"], dtype=object), "weights": np.ones(1),
             "camera_K": K, "camera_R": np.repeat(cams["R"][:1], T, 0), "camera_t": np.repeat(cams["t"][:1], T, 0)}
    write_artifact(tiny / "mono.h5", "animrecon.fit", data, units="mm", attrs={"fps": 100.0})
    assert main(["export", "mono.h5", "--to", "mono.mp4", "-t", "template.h5", "--frames", "2:8"]) == 0
    video = cv2.VideoCapture(str(tiny / "mono.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    xs = []
    for _ in range(6):
        img = video.read()[1][..., ::-1].astype(int)
        red = (img[..., 0] > 150) & (img[..., 0] - img[..., 1] > 60) & (img[..., 0] - img[..., 2] > 60)
        xs.append(np.nonzero(red)[1].mean())
    assert np.allclose(np.diff(xs), 4 * 5, atol=4)  # 5 px a frame in the 4x enlarged video


def test_gltf_of_a_pig_fit_matches_its_vertices_at_every_frame(pig, pig_h5, tmp_path, monkeypatch):
    """A fit.h5 of the PIG (per-bone and global scales, a turning, moving body, 12 frames with a
    gap in their numbers) through the CLI, evaluated by the numpy reader."""
    import torch

    from animrecon.models.template import PoseParams

    monkeypatch.chdir(tmp_path)
    g = np.random.default_rng(3)
    T, B = 12, pig.num_bones
    theta = g.normal(0, 0.3, (T, B, 3)) * pig.free_axes.numpy()
    beta, scale = g.uniform(0.9, 1.15, (B, 3)), np.array([1.05, 0.95, 1.0])
    rot, trans = g.normal(0, 0.5, (T, 3)), g.normal(0, 0.5, (T, 3)) + [0, 0, 2.5]
    f = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    out = pig(PoseParams(f(theta), f(beta), f(scale), f(rot), f(trans)))
    frames = np.r_[np.arange(6), np.arange(10, 16)]
    data = {"theta": theta, "beta": beta, "scale": scale, "rotation": rot, "translation": trans,
            "vertices": out.vertices.numpy(), "joints": out.joints.numpy(), "keypoints": out.keypoints.numpy(),
            "bone_names": np.array(pig.bone_names, dtype=object), "keypoint_names": np.array(pig.keypoint_names, dtype=object),
            "frames": frames, "loss": np.zeros(T), "terms": np.zeros((T, 1)), "term_names": np.array(["kp"], dtype=object),
            "weights": np.ones(1)}
    write_artifact(tmp_path / "fit.h5", "animrecon.fit", data, units="m", inputs={"template": pig_h5})
    assert main(["export", "fit.h5", "--to", "pig.glb", "--fps", "30"]) == 0
    P, _ = axes("z", "m")
    want = out.vertices.numpy() @ P.T
    extent = np.ptp(want.reshape(-1, 3), 0).max()
    for t in range(T):
        assert np.abs(ref.posed_vertices(tmp_path / "pig.glb", t) - want[t]).max() / extent < 1e-5, t
    doc, blob = ref.load(tmp_path / "pig.glb")
    times = ref.read(doc, blob, doc["animations"][0]["samplers"][0]["input"])[:, 0]
    np.testing.assert_allclose(times, frames / 30.0, rtol=1e-6)  # the gap is a gap in time

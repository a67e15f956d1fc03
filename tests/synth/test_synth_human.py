"""synth human: real-recording conditions (1088x1920, heavy-tailed noise, swaps, a bystander,
long occlusions), and calibration from its keypoints alone: within 1 degree, or a one-line
failure when the cameras do not all see the same person."""

import json

import h5py
import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.keypoints2d import OPENPOSE_BODY25B, associate_people, load_openpose, merge_cameras, person_tracks
from tests.helpers import one_line_error, project_copy


@pytest.fixture(scope="session")
def human(tmp_path_factory):
    out = tmp_path_factory.mktemp("human") / "data"
    assert main(["synth", "human", "--out", str(out), "--seed", "1", "--frames", "360"]) == 0
    return out


@pytest.fixture
def project(human, tmp_path, monkeypatch):
    return project_copy(human, tmp_path / "proj", monkeypatch)


def test_the_preset_is_as_rough_as_a_detector(human):
    info = json.loads((human / "synth.json").read_text())
    assert info["image_size"] == [1088, 1920] and info["units"] == "m" and len(info["cameras"]) == 4
    assert all(5 <= v <= 20 for v in info["noise_px"].values())
    assert info["swapped"] > 100 and info["wrong_person_keypoints"] > 20 and info["occluded"] > 500
    folders = sorted(p.name for p in (human / "raw" / "openpose").iterdir())
    assert folders == ["cam01_json", "cam02_json", "cam03_json", "cam04_json"]
    frame = json.loads((human / "raw" / "openpose" / "cam01_json" / "cam01_000000000000_keypoints.json").read_text())
    assert all(len(p["pose_keypoints_2d"]) == 75 for p in frame["people"])
    assert 'name = "cam_01"' in (human / "raw" / "calibration.toml").read_text()  # Pose2Sim's naming
    with h5py.File(human / "truth" / "cameras.h5") as f:
        centres = -np.einsum("cji,cj->ci", f["R"][()], f["t"][()])
    assert np.all((np.linalg.norm(centres[:, :2], axis=1) > 2.9) & (np.linalg.norm(centres[:, :2], axis=1) < 5.1))


def test_person_tracks_follow_the_subject_through_a_gap():
    """Two people listed in either order; the subject missed for 5 frames is found again."""
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(400, 600, (25, 2)), np.full(25, 0.6)])
    b = np.column_stack([rng.uniform(0, 150, (25, 2)), np.full(25, 0.9)])
    frames = []
    for t in range(40):
        sub = a + [2.0 * t, 0, 0]
        people = [b.copy()] + ([] if 10 <= t < 15 else [sub])
        frames.append(people[::-1] if t % 2 else people)
    tracks = person_tracks(frames)
    assert len(tracks) == 2 and len(tracks[0]) == 40  # the bystander: seen in every frame, more confident
    assert sorted(tracks[1]) == [t for t in range(40) if not 10 <= t < 15]
    assert np.allclose(tracks[1][30][:, 0], a[:, 0] + 60)


@pytest.mark.slow  # covered by bench/bench_human.py: calibrate on the human preset, 5 seeds
def test_calibrate_from_keypoints_alone_within_a_degree(project, capsys):
    assert main(["-p", str(project), "import-keypoints", "raw/openpose"]) == 0
    assert "the one the other cameras' detections agree with" in capsys.readouterr().err  # the bystander was seen
    kp = h5py.File(project / "keypoints2d.h5")["keypoints"][()]
    truth = h5py.File(project / "truth" / "keypoints2d.h5")["keypoints"][()]
    err = np.linalg.norm(kp - truth, axis=-1)
    assert all(np.nanmedian(err[c]) < 30 for c in range(4))  # the subject in every camera, not the bystander
    assert main(["-p", str(project), "calibrate"]) == 0
    assert "limb lengths vary by" in capsys.readouterr().err
    assert main(["-p", str(project), "-q", "evaluate", "cameras.h5", "truth/cameras.h5", "--out", "c.json"]) == 0
    cam = json.loads((project / "c.json").read_text())["cameras"]
    assert cam["mean_rotation_deg"] < 1.0
    assert 0.9 < cam["alignment_scale"] < 1.1  # metres from the shank length


def test_a_bystander_taken_for_the_subject_fails_calibration(project, capsys):
    """The most confident person of each camera, as a naive importer takes: the bystander in
    two cameras. Every camera's reprojection looks plausible; the limb lengths do not."""
    from animrecon.io.artifact import write_artifact

    tracks = {}
    for folder in sorted((project / "raw" / "openpose").iterdir()):
        tr = load_openpose(folder, skeleton="body25b")
        tracks[folder.name[:5]] = max([tr, *tr.others], key=lambda x: np.nanmean(x.confidence))
        tracks[folder.name[:5]].others = ()
    truth = h5py.File(project / "truth" / "keypoints2d.h5")["keypoints"][()]
    cams, names, frames, xy, conf, _, _ = merge_cameras(tracks)
    wrong = [np.nanmedian(np.linalg.norm(xy[c] - truth[c], axis=-1)) > 100 for c in range(4)]
    assert any(wrong), "seed 1: a bystander is the most confident person in some camera"
    write_artifact(project / "keypoints2d.h5", "animrecon.keypoints2d", {
        "keypoints": xy, "confidence": conf, "camera_names": np.array(cams, dtype=object),
        "keypoint_names": np.array(names, dtype=object), "frames": frames}, units="px")
    # fewer frames and starts than the defaults: the limbs vary as much in 100 frames as in 300
    one_line_error(capsys, ["-p", project, "-q", "--set", "calibrate.max_frames=100", "--set", "calibrate.starts=2",
                            "calibrate"], "rigid segments", "vary by", "bystander")
    assert not (project / "cameras.h5").exists()
    assert associate_people({c: t for c, t in tracks.items()})[1] == []  # nothing left to choose
    assert names == OPENPOSE_BODY25B

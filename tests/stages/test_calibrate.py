"""calibrate on synthetic data: accuracy against the truth, and every error path."""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import one_line_error, project_copy


@pytest.fixture(scope="session")
def calib_data(tmp_path_factory):
    """4 cameras at 320x240, 30 frames: enough relief for calibration from keypoints (tiny's
    3 cameras at 128x96 over 10 frames are not: a pixel there is 0.4 mm at the bee)."""
    out = tmp_path_factory.mktemp("calib") / "data"
    assert main(["synth", "tiny", "--out", str(out), "--seed", "1", "--size", "320x240", "--frames", "30",
                 "--cameras", "4"]) == 0
    return out


@pytest.fixture
def project(calib_data, tmp_path, monkeypatch):
    return project_copy(calib_data, tmp_path / "proj", monkeypatch)


def test_calibrate_triangulate_evaluate_pipeline(project, capsys):
    assert main(["-p", str(project), "calibrate"]) == 0
    out = capsys.readouterr().out
    assert "cam1" in out and "median px" in out
    cams = read_artifact(project / "cameras.h5", "animrecon.cameras")
    assert cams.names("names") == ["cam1", "cam2", "cam3", "cam4"] and cams.units == "mm"
    report = json.loads((project / "reports" / "calibration.json").read_text())
    assert all(c["registered"] and c["median_px"] < 1.5 for c in report["cameras"].values())
    assert (project / "calibration.toml").exists() and (project / "reports" / "calibration.png").exists()
    assert main(["-p", str(project), "triangulate-bpst"]) == 0
    assert main(["-p", str(project), "evaluate"]) == 0
    m = json.loads((project / "reports" / "metrics.json").read_text())["pairs"]
    cam, pts = m[0]["cameras"], m[1]["keypoints"]
    # 30 frames at 320x240 (a pixel is 0.16 mm at the bee): measured 0.98 deg, 3.0 mm of a 250 mm
    # working distance, 0.43 mm; the bench's 2,000 frames at 1000x800 give 0.02 deg and 0.03%
    assert cam["mean_rotation_deg"] < 1.5
    assert cam["mean_center_error"] < 5.0
    assert pts["sequence_aligned"]["mpjpe"] < 0.8
    assert 0.9 < cam["alignment_scale"] < 1.1  # metric from the known keypoint distance


def test_refine_from_init(project, capsys):
    assert main(["-p", str(project), "calibrate", "--init", "raw/calibration.toml", "--out", "refined.h5"]) == 0
    assert "refined from calibration.toml" in capsys.readouterr().out
    assert main(["-p", str(project), "evaluate", "refined.h5", "truth/cameras.h5", "--out", "r.json"]) == 0
    cam = json.loads((project / "r.json").read_text())["cameras"]
    assert cam["mean_rotation_deg"] < 1.0


def test_a_camera_without_detections_is_reported_and_the_others_calibrated(project, capsys):
    assert main(["-p", str(project), "import-keypoints"]) == 0
    with h5py.File(project / "keypoints2d.h5", "a") as f:
        f["confidence"][2] = 0.0
    assert main(["-p", str(project), "calibrate"]) == 0
    err = capsys.readouterr().err
    assert "cam3 cannot be registered: only 0 confident detections" in err
    assert read_artifact(project / "cameras.h5").names("names") == ["cam1", "cam2", "cam4"]



def test_errors(project, capsys):
    before = (project / "truth" / "cameras.h5").read_bytes()
    (project / "raw" / "calibration.toml").rename(project / "raw" / "moved.toml")
    one_line_error(capsys, ["-p", str(project), "-q", "calibrate"], "calibration.toml: not found", "calibrate.intrinsics")
    text = (project / "raw" / "moved.toml").read_text().replace("[cam3]", "[camX]").replace('name = "cam3"', 'name = "camX"')
    (project / "raw" / "calibration.toml").write_text(text)
    one_line_error(capsys, ["-p", str(project), "-q", "calibrate"], "calibration.toml: no camera matches camera 'cam3'")
    (project / "raw" / "moved.toml").rename(project / "raw" / "calibration.toml")
    one_line_error(capsys, ["-p", str(project), "-q", "calibrate", "--init", "nope.toml"], "nope.toml: file not found")
    cfg = (project / "animrecon.yaml").read_text()
    (project / "animrecon.yaml").write_text(cfg.replace("scale_keypoints: [", "scale_keypoints: [nose, "))
    one_line_error(capsys, ["-p", str(project), "-q", "calibrate"], "calibrate.scale_keypoints must name two keypoints")
    assert (project / "truth" / "cameras.h5").read_bytes() == before
    assert not (project / "cameras.h5").exists()


@pytest.mark.parametrize("kind", ["charuco", "checkerboard"])
def test_intrinsics_from_board_images(project, kind, capsys):
    import cv2

    from animrecon.core.boards import BoardSpec
    from animrecon.synth.boards import board_views

    truth = read_artifact(project / "truth" / "cameras.h5")
    spec = BoardSpec(kind, (7, 5), 2.0, 1.5)
    for c, name in enumerate(truth.names("names")):
        K = truth["K"][c].copy()
        for i, img in enumerate(board_views(spec, K, (320, 240), 12, np.random.default_rng(c), distance=80.0)):
            (project / "raw" / "boards" / name).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(project / "raw" / "boards" / name / f"{i:02d}.png"), img)
    cfg = (project / "animrecon.yaml").read_text()
    cfg = cfg.replace("boards: ''", "boards: raw/boards").replace("board_kind: charuco", f"board_kind: {kind}")
    cfg = cfg.replace("board_square_length: 1.0", "board_square_length: 2.0").replace("board_marker_length: 0.75", "board_marker_length: 1.5")
    (project / "animrecon.yaml").write_text(cfg)
    # one start of the extrinsics' solve: the intrinsics from the boards are what this tests
    assert main(["-p", str(project), "--set", "calibrate.starts=1", "calibrate"]) == 0
    assert "intrinsics from 12 board views" in capsys.readouterr().err
    K = read_artifact(project / "cameras.h5")["K"]
    # a 12-degree field of view at 320x240 pins the focal length to a few percent from 12 views
    np.testing.assert_allclose(K[:, 0, 0], truth["K"][:, 0, 0], rtol=0.04)
    # a camera whose board images show no board
    for f in (project / "raw" / "boards" / "cam2").iterdir():
        cv2.imwrite(str(f), np.full((240, 320), 200, np.uint8))
    one_line_error(capsys, ["-p", str(project), "-q", "--force", "calibrate"], "cam2", "0 board views detected")


def test_refine_focal(project, capsys):
    toml = project / "raw" / "calibration.toml"
    truth = read_artifact(project / "truth" / "cameras.h5")
    f2 = truth["K"][1, 0, 0]
    text = toml.read_text()
    assert repr(float(f2)) in text
    toml.write_text(text.replace(repr(float(f2)), repr(float(f2 * 1.03))))  # 3% off for cam2
    cfg = (project / "animrecon.yaml").read_text().replace("refine_focal: false", "refine_focal: true")
    (project / "animrecon.yaml").write_text(cfg)
    assert main(["-p", str(project), "-q", "calibrate"]) == 0
    K = read_artifact(project / "cameras.h5")["K"]
    # a narrow (12 degree) field of view leaves focal length and depth nearly interchangeable, so
    # the refinement is held by a prior: it must not drift (unregularised it went 65% off here)
    assert abs(K[1, 0, 0] / f2 - 1) < 0.04
    assert np.all(np.abs(K[:, 0, 0] / truth["K"][:, 0, 0] - 1) < 0.04)
    assert main(["-p", str(project), "-q", "evaluate", "cameras.h5", "truth/cameras.h5", "--out", "f.json"]) == 0
    assert json.loads((project / "f.json").read_text())["cameras"]["mean_rotation_deg"] < 1.5


def test_the_quality_gate_fails_a_camera_the_detections_disagree_with(project, capsys):
    """cam3 turned 2 degrees about its own centre and kept there (no bundle adjustment): its
    detections reproject ~50 px off against a noise of ~1.5 px measured from the tracks' jitter,
    so calibrate fails naming it (nothing written); with quality_gate: warn it writes and says so."""
    import cv2
    import yaml

    from animrecon.io.calibration_toml import read_calibration_toml, write_calibration_toml

    cams, _ = read_calibration_toml(project / "raw" / "calibration.toml")
    Q = cv2.Rodrigues(np.array([0.0, np.deg2rad(2.0), 0.0]))[0]
    cams["R"][2], cams["t"][2] = Q @ cams["R"][2], Q @ cams["t"][2]
    write_calibration_toml(project / "turned.toml", cams)
    cfg = {"calibrate": {"ba_iterations": 0}}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "import-keypoints"]) == 0
    one_line_error(capsys, ["-p", project, "calibrate", "--init", "turned.toml"], "not consistent",
                   "detections of cam3", "quality_gate")
    assert not (project / "cameras.h5").exists()
    cfg["calibrate"]["quality_gate"] = "warn"
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "calibrate", "--init", "turned.toml"]) == 0
    captured = capsys.readouterr()
    assert "INCONSISTENT" in captured.out and "warning: the calibration is not consistent" in captured.err
    report = json.loads((project / "reports" / "calibration.json").read_text())
    assert not report["cameras"]["cam3"]["consistent"] and report["cameras"]["cam1"]["consistent"]
    assert 1.0 < report["cameras"]["cam3"]["noise_px"] < 2.5  # synth's 1.5 px, from the jitter alone
    # the truth passes the same gate
    cfg["calibrate"]["quality_gate"] = "fail"
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "--force", "calibrate", "--init", "raw/calibration.toml"]) == 0


def test_segments_from_a_deeplabcut_skeleton_declared_rigid(project, capsys):
    """triangulate.skeleton names a DLC config.yaml: its edges are segments once the user says
    which keep their length (triangulate.rigid); before that, a one-line request to."""
    import yaml

    from animrecon.io.template import read_template
    from animrecon.models.template import rigid_keypoint_segments

    t = read_template(project / "template.h5")
    names = t.keypoint_names
    edges = [[names[a], names[b]] for a, b in rigid_keypoint_segments(t)][:5]
    (project / "config.yaml").write_text(yaml.safe_dump({"Task": "bee", "bodyparts": list(names), "skeleton": edges}))
    shutil.copy(project / "truth" / "cameras.h5", project / "cameras.h5")
    cfg = {"triangulate": {"skeleton": "config.yaml", "lambda_t": 0.5}}  # a fixed weight: not what this tests
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "-q", "triangulate-bpst"], "triangulate.rigid", "config.yaml's 5 edges",
                   "[all]")
    cfg["triangulate"]["rigid"] = [edges[0], ["head", "nowhere"]]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "-q", "triangulate-bpst"], "triangulate.rigid[1]", "not an edge of config.yaml")
    cfg["triangulate"]["rigid"] = ["all"]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "-q", "triangulate-bpst"]) == 0
    with h5py.File(project / "points3d.h5") as f:
        assert len(f["segments"]) == 5 and "5 rigid edges of config.yaml" in f.attrs["segments_from"]


def _relative_rotation_errors(cameras: Path, truth: Path) -> list[float]:
    from scipy.spatial.transform import Rotation

    with h5py.File(cameras) as a, h5py.File(truth) as b:
        Ra, Rb = a["R"][()], b["R"][()]
    return [float(np.degrees(Rotation.from_matrix(Ra[i] @ Ra[j].T @ (Rb[i] @ Rb[j].T).T).magnitude()))
            for i in range(len(Ra)) for j in range(i + 1, len(Ra))]


def test_a_mirror_image_calibration_is_turned_the_right_way(tmp_path_factory, tmp_path, monkeypatch, capsys):
    """synth tiny, seed 2: three distant, narrow views of a bee 128x96 px: bundle adjustment
    ends in the depth-reversed solution (every camera pair about 170 degrees off, the bee's left
    on its right, every reprojection as good). The template's handedness catches it and the
    twin is taken."""
    from tests.helpers import shared_synth

    root = project_copy(shared_synth(tmp_path_factory, "tiny", "--seed", 2), tmp_path / "tiny", monkeypatch)
    assert main(["calibrate"]) == 0
    assert "mirror image" in capsys.readouterr().err
    assert "depth-reversed" in read_artifact(root / "cameras.h5").attrs["method"]
    assert max(_relative_rotation_errors(root / "cameras.h5", root / "truth" / "cameras.h5")) < 8

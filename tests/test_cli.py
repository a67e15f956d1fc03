"""The command line as a user runs it: end to end on the PIG model, and every error path
gives one line naming the file or key, exit status 2, and leaves artifacts untouched."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import project_copy

ANGLES = """keyframes:
  - {}
  - {neck1: [0, -20, 10], RF_leg: [0, 30, 0], tail1: [0, -30, 0]}
rotation: [0, 0, 20]
"""


def run(capsys, *args):
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def posed(tmp_path_factory, pig_h5):
    """A project with the PIG template and a 5-frame pose of it, made once for the module."""
    folder = tmp_path_factory.mktemp("cli") / "proj"
    assert main(["init", str(folder)]) == 0
    shutil.copy(pig_h5, folder / "template.h5")
    (folder / "angles.yaml").write_text(ANGLES)
    assert main(["-p", str(folder), "pose", "template.h5", "--angles", "angles.yaml", "--frames", "5"]) == 0
    return folder


@pytest.fixture
def project(posed, tmp_path, monkeypatch):
    """A copy of ``posed``, made the current directory (paths given on the command line are
    the current directory's)."""
    return project_copy(posed, tmp_path / "proj", monkeypatch)


def test_help_lists_commands(capsys):
    rc, out, _ = run(capsys, "--help")
    assert rc == 0
    for cmd in ("init", "inspect", "import-template", "pose", "evaluate"):
        assert cmd in out


def test_entry_point_runs_as_a_program():
    res = subprocess.run([sys.executable, "-m", "animrecon", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("animrecon ")


def test_import_template_then_skip(tmp_path, pig_dir, capsys):
    rc, _, err = run(capsys, "-p", tmp_path, "import-template", pig_dir)
    assert rc == 0, err
    assert read_artifact(tmp_path / "template.h5", "animrecon.template").data["vertices"].shape == (11239, 3)
    assert (tmp_path / "template.ply").exists()
    before = snapshot(tmp_path)
    rc, _, err = run(capsys, "-p", tmp_path, "import-template", pig_dir)
    assert rc == 0 and "up to date" in err
    assert snapshot(tmp_path) == before
    rc, _, err = run(capsys, "-p", tmp_path, "--force", "import-template", pig_dir)
    assert rc == 0 and "wrote" in err


def test_pose_evaluate_end_to_end(project, capsys):
    pose = read_artifact(project / "pose.h5", "animrecon.pose")
    assert pose["vertices"].shape == (5, 11239, 3)
    assert len(list((project / "meshes" / "pose").glob("*.ply"))) == 5
    rc, _, err = run(capsys, "-p", project, "pose", "--angles", "angles.yaml", "--frames", 5,
                     "--random-deg", 3, "--seed", 1, "--out", "noisy.h5")
    assert rc == 0, err
    rc, out, err = run(capsys, "-p", project, "evaluate", "noisy.h5", "pose.h5", "--pck", 0.02)
    assert rc == 0, err
    assert "MPJPE" in out and "PA-MPJPE" in out and "violations" in out
    metrics = json.loads((project / "reports" / "metrics.json").read_text())
    assert 0 < metrics["keypoints"]["pa_mpjpe"] < metrics["keypoints"]["mpjpe"] < 0.05
    assert 0.5 < metrics["joint_angles"]["pearson_mean"] <= 1
    # identical inputs: zero error
    rc, _, _ = run(capsys, "-p", project, "evaluate", "pose.h5", "pose.h5", "--out", "self.json")
    same = json.loads((project / "self.json").read_text())
    assert same["keypoints"]["mpjpe"] == 0 and same["keypoints"]["pck"]["value"] == 1


def test_paths_given_are_the_current_directorys(project, tmp_path, capsys, monkeypatch):
    """A path on the command line is taken from where the command runs; one only in the
    project folder is read from there; --project's defaults stay in the project."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    rc, _, err = run(capsys, "-p", project, "evaluate", "pose.h5", "pose.h5", "--out", "self.json")
    assert rc == 0, err
    assert (elsewhere / "self.json").exists() and not (project / "self.json").exists()
    shutil.copy(project / "template.h5", elsewhere / "pose.h5")  # the current directory's wins
    rc, _, err = run(capsys, "-p", project, "inspect", "pose.h5")
    assert rc == 0 and "animrecon.template" in _ + err
    rc, out, err = run(capsys, "-p", project, "inspect", "angles.yaml")  # only in the project
    assert rc == 2 and "angles.yaml" in err  # found there (and not an artifact), not "file not found"
    assert "file not found" not in err
    (elsewhere / "angles.yaml").write_text("other: 1\n")  # in both places: the current directory's, said
    rc, out, err = run(capsys, "-p", project, "inspect", "angles.yaml")
    assert "angles.yaml is both here and in the project folder" in err


def test_inspect(project, capsys):
    rc, out, _ = run(capsys, "inspect", project / "pose.h5")
    assert rc == 0
    assert "animrecon.pose v1.2" in out and "T=5" in out and "T N 3" in out
    rc, out, _ = run(capsys, "inspect", project / "meshes" / "pose" / "frame_0000.ply")
    assert rc == 0 and "vertex: 11239" in out


def assert_user_error(capsys, project, args, *needles):
    before = snapshot(project)
    rc, out, err = run(capsys, "-p", project, *args)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    for needle in needles:
        assert needle in lines[0]
    assert snapshot(project) == before  # nothing on disk changed


def test_truncated_h5(project, capsys):
    data = (project / "template.h5").read_bytes()
    (project / "cut.h5").write_bytes(data[: len(data) // 3])
    assert_user_error(capsys, project, ["--force", "pose", "cut.h5", "--out", "pose.h5"], "cut.h5", "truncated or corrupt")
    assert_user_error(capsys, project, ["inspect", project / "cut.h5"], "cut.h5")


def test_wrong_schema(project, capsys):
    assert_user_error(capsys, project, ["--force", "pose", "pose.h5", "--out", "pose.h5"],
                      "pose.h5", "schema is animrecon.pose, expected animrecon.template")
    assert_user_error(capsys, project, ["evaluate", "template.h5", "pose.h5"], "template.h5", "schema is animrecon.template")


def test_missing_file(project, capsys):
    assert_user_error(capsys, project, ["--force", "pose", "nope.h5", "--out", "pose.h5"], "nope.h5", "file not found")
    assert_user_error(capsys, project, ["--force", "pose", "--angles", "gone.yaml"], "gone.yaml", "not found")
    assert_user_error(capsys, project, ["inspect", project / "nope.h5"], "nope.h5")
    assert_user_error(capsys, project, ["import-template", project / "nowhere"], "nowhere", "not found")


def test_unknown_config_key(project, capsys):
    (project / "animrecon.yaml").write_text("pose:\n  frame: 3\n")
    assert_user_error(capsys, project, ["--force", "pose", "--angles", "angles.yaml"],
                      "animrecon.yaml", "unknown key 'frame'", "did you mean 'frames'")
    (project / "animrecon.yaml").write_text("pose:\n  frames: -x\n")
    assert_user_error(capsys, project, ["evaluate", "pose.h5", "pose.h5"], "animrecon.yaml", "pose.frames")


def test_bad_angles_file(project, capsys):
    (project / "bad.yaml").write_text("keyframes:\n  - {nek1: [0, 1, 0]}\n")
    assert_user_error(capsys, project, ["--force", "pose", "--angles", "bad.yaml"],
                      "bad.yaml", "keyframes[0]", "unknown bone 'nek1'", "did you mean 'neck1'")
    (project / "bad.yaml").write_text("keyframes:\n  - {neck1: [0, .nan, 0]}\n")
    assert_user_error(capsys, project, ["--force", "pose", "--angles", "bad.yaml"], "keyframes[0].neck1", "3 finite numbers")
    (project / "bad.yaml").write_text("keyframe: []\n")
    assert_user_error(capsys, project, ["--force", "pose", "--angles", "bad.yaml"], "unknown key 'keyframe'")


def test_unknown_template_format(project, tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    assert_user_error(capsys, project, ["import-template", tmp_path / "junk"], "junk", "not a known template format")
    assert_user_error(capsys, project, ["import-template", tmp_path / "junk", "--format", "smal"], "unknown template format 'smal'")


def test_cuda_request_without_cuda(project, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("CUDA present")
    assert_user_error(capsys, project, ["--device", "cuda", "--force", "pose"], "no CUDA device")


def test_init_refuses_existing(project, capsys):
    assert_user_error(capsys, project, ["init", project], "animrecon.yaml", "already exists")


def test_debug_shows_traceback(project):
    from animrecon.errors import ArtifactError

    with pytest.raises(ArtifactError):
        main(["-p", str(project), "--debug", "--force", "pose", "nope.h5"])


def test_evaluate_mismatched_frames(project, capsys):
    rc, _, err = run(capsys, "-p", project, "pose", "--angles", "angles.yaml", "--frames", 3, "--out", "short.h5")
    assert rc == 0, err
    assert_user_error(capsys, project, ["evaluate", "pose.h5", "short.h5"], "pose.h5", "5 frames", "short.h5 has 3")
    # a shorter prediction (e.g. `fit --max-frames`) is scored on the first frames, and says so
    rc, _, err = run(capsys, "-p", project, "evaluate", "short.h5", "pose.h5")
    assert rc == 0 and "scored against the first 3 of pose.h5" in err


def test_import_keypoints(tmp_path, capsys):
    data = Path(__file__).resolve().parent / "data" / "keypoints"
    files = [data / "dlc_single_cam1.csv", data / "anipose_cam3.csv", data / "cam4DLC_resnet50_beeJun1shuffle1_100000.h5"]
    rc, _, err = run(capsys, "-p", tmp_path, "import-keypoints", *files)
    assert rc == 0, err
    art = read_artifact(tmp_path / "keypoints2d.h5", "animrecon.keypoints2d")
    assert art.names("camera_names") == ["cam1", "cam3", "cam4"]
    assert art["keypoints"].shape == (3, 3, 2, 2)
    before = snapshot(tmp_path)
    assert_user_error(capsys, tmp_path, ["import-keypoints", data / "dlc_single_cam1.csv", data / "dlc_single_cam1.csv"],
                      "camera 'cam1' again")
    assert_user_error(capsys, tmp_path, ["import-keypoints", tmp_path / "none"], "none: not found")
    assert_user_error(capsys, tmp_path, ["import-keypoints", *files, "--cam-regex", "(["], "not a valid regular expression")
    assert snapshot(tmp_path) == before


def test_the_shipped_pig_by_name(tmp_path, monkeypatch, capsys):
    """`import-template pig` imports the PIG model shipped in the package; `--template pig`
    (here `pose pig`) reads its template artifact, with no file of that name anywhere."""
    from animrecon.io.bundled import model_dir

    assert (model_dir("pig") / "LICENSE").read_text().startswith("MIT License")
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "import-template", "pig"]) == 0
    assert len(read_artifact(tmp_path / "template.h5", "animrecon.template")["parents"]) == 62
    assert main(["-q", "pose", "pig", "--frames", "2", "--out", "posed.h5"]) == 0
    pose = read_artifact(tmp_path / "posed.h5", "animrecon.pose")
    assert pose["vertices"].shape == (2, 11239, 3) and "pig-" in pose.inputs["template"]["path"]

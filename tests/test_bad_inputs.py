"""Every subcommand against a missing, empty, truncated and wrong-schema input: exit 2, one
line naming the file, no traceback, and every file already on disk byte-identical after."""

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import project_copy, set_config
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)

# (command line after `-p PROJECT`, the input to break, a file of another schema to put there,
#  whether the stage does without it: then a missing one is no error, and only the others are tried)
CASES = [
    (["import-keypoints", "raw/dlc"], "raw/dlc/cam1DLC_resnet50_animreconsynthshuffle1_100000.h5", "template.h5", True),
    (["calibrate"], "keypoints2d.h5", "template.h5", True),  # imported from raw/dlc when missing
    (["triangulate-bpst"], "keypoints2d.h5", "cameras.h5", True),
    (["triangulate-bpst"], "cameras.h5", "keypoints2d.h5", False),
    (["triangulate-bpst", "--template", "template.h5"], "template.h5", "cameras.h5", True),
    (["segment-import"], "raw/masks/cam2/frame_0003.png", "raw/calibration.toml", True),
    (["segment-import"], "cameras.h5", "template.h5", True),
    (["build-template", "raw/ct/scan.npy", "-s", "skeleton.yaml"], "raw/ct/scan.npy", "template.h5", False),
    (["build-template", "raw/ct/scan.npy", "-s", "skeleton.yaml"], "skeleton.yaml", "template.h5", False),
    (["export-skeleton", "template.h5"], "template.h5", "cameras.h5", False),
    (["pose", "--angles", "angles.yaml"], "angles.yaml", "template.h5", False),
    (["pose"], "template.h5", "cameras.h5", False),
    (["measure", "truth/pose.h5"], "truth/pose.h5", "cameras.h5", False),
    (["fit", "--keypoints", "truth/keypoints3d.h5"], "truth/keypoints3d.h5", "cameras.h5", False),
    (["fit", "--keypoints", "truth/keypoints3d.h5"], "masks.h5", "cameras.h5", False),
    (["fit", "--keypoints", "truth/keypoints3d.h5"], "cameras.h5", "masks.h5", False),
    (["track-gs", "--init", "truth/pose.h5"], "truth/pose.h5", "cameras.h5", False),
    (["track-gs", "--init", "truth/pose.h5"], "frames.h5", "masks.h5", False),
    (["build-ssm", "meshes/a.ply", "meshes/b.ply"], "meshes/a.ply", "template.h5", False),
    (["evaluate", "cameras.h5", "truth/cameras.h5"], "cameras.h5", "template.h5", False),
    (["import-tracks", "tracks.npz", "--camera", "cam1"], "tracks.npz", "template.h5", False),
    (["import-tracks", "tracks.npz", "--camera", "cam1"], "masks.h5", "cameras.h5", True),
    (["fit", "--monocular", "--camera", "cam1"], "masks.h5", "cameras.h5", False),
    (["fit", "--monocular", "--camera", "cam1"], "template.h5", "masks.h5", False),
    (["import-correspondences", "cse.npz", "--camera", "cam1"], "cse.npz", "template.h5", False),
    (["import-correspondences", "cse.npz", "--camera", "cam1"], "template.h5", "cameras.h5", False),
    (["inspect", "template.h5"], "template.h5", "raw/calibration.toml", False),
    (["inspect", "template.ply"], "template.ply", "template.h5", False),
]
BREAKS = ("missing", "empty", "truncated", "wrong schema")


@pytest.fixture(scope="module")
def base(tiny, tmp_path_factory):  # noqa: F811
    """The tiny project with every artifact a stage above reads, made once."""
    root = tmp_path_factory.mktemp("bad") / "proj"
    shutil.copytree(tiny, root)
    shutil.copy(root / "truth" / "cameras.h5", root / "cameras.h5")
    for args in (["import-keypoints"], ["segment-import"], ["export-skeleton"]):
        assert main(["-p", str(root), *args]) == 0
    (root / "angles.yaml").write_text("keyframes:\n  - {}\n")
    set_config(root, "triangulate", lambda_t=0.5)  # not the cross-validated choice: quick
    T = len(read_artifact(root / "masks.h5", "animrecon.masks")["frames"])
    np.savez(root / "tracks.npz", tracks=np.full((4, T, 2), 10.0), occluded=np.zeros((4, T), bool))
    H, W = read_artifact(root / "masks.h5", "animrecon.masks")["masks"].shape[-2:]
    np.savez(root / "cse.npz", vertex=np.zeros((T, H, W), np.int32))
    (root / "meshes").mkdir(exist_ok=True)
    for name in ("a.ply", "b.ply"):
        shutil.copy(root / "template.ply", root / "meshes" / name)
    return root


def snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def broken(project: Path, target: str, how: str, other: str) -> None:
    path = project / target
    if how == "missing":
        path.unlink()
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    else:
        shutil.copy(project / other, path)


@pytest.mark.parametrize("args, target, other, optional", CASES, ids=[f"{c[0][0]}:{c[1]}" for c in CASES])
def test_a_broken_input_gets_one_line_and_changes_nothing(base, tmp_path, capsys, args, target, other, optional):
    project = tmp_path / "proj"
    shutil.copytree(base, project)
    pristine = project / target
    keep = pristine.read_bytes()
    for how in BREAKS[optional:]:
        broken(project, target, how, other)
        before = snapshot(project)
        capsys.readouterr()
        code = main(["-p", str(project), "--force", *args])
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert code == 2, (how, code, captured.err[-2000:])
        assert len(lines) == 1 and lines[0].startswith("error: "), (how, lines)
        assert "Traceback" not in captured.err + captured.out
        named = {Path(target).name, Path(target).parent.name}
        assert any(n and n in lines[0] for n in named), (how, lines[0])
        assert snapshot(project) == before, how
        assert not list(project.rglob("*.tmp")) and not (project / ".animrecon.lock").exists()
        pristine.write_bytes(keep)


# -- the cases of issue 15's table, one test each ----------------------------------------------

@pytest.fixture
def project(base, tmp_path, monkeypatch):
    return project_copy(base, tmp_path / "proj", monkeypatch)


def _cameras(project, **change):
    """cameras.h5 = the true cameras with some fields changed: name -> function of the array."""
    import numpy as np

    from animrecon.io.artifact import read_artifact, write_artifact

    cam = read_artifact(project / "truth" / "cameras.h5", "animrecon.cameras")
    data = {k: cam[k].copy() for k in ("image_size", "K", "dist", "R", "t")}
    for k, f in change.items():
        data[k] = f(data[k])
    write_artifact(project / "cameras.h5", "animrecon.cameras",
                   {**data, "names": np.array(cam.names("names"), dtype=object)}, units=cam.units)


def test_a_singular_or_zero_focal_calibration_names_camera_and_field(project, capsys):
    from tests.helpers import one_line_error

    toml = project / "raw" / "calibration.toml"
    text = toml.read_text()
    first = text.index("matrix = [ [ ") + len("matrix = [ [ ")
    toml.write_text(text[:first] + "0.0" + text[text.index(",", first):])  # fx of the first camera = 0
    one_line_error(capsys, ["-p", project, "--force", "calibrate"], "calibration.toml", "camera cam1", "fx = 0")

    def singular(K):  # K upper triangular with a unit corner: singular exactly when a focal length is 0
        K[0, 1] = 0
        return K

    _cameras(project, K=singular)
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "cameras.h5", "camera cam1", "fy = 0")
    _cameras(project, R=lambda R: R * 0)
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "cameras.h5", "camera cam1",
                   "R is not a rotation")


def test_identical_cameras_have_no_baseline(project, capsys):
    from tests.helpers import one_line_error

    _cameras(project, R=lambda R: R[[0, 0, 0]], t=lambda t: t[[0, 0, 0]])
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "cameras.h5", "no baseline")


def test_pose_frames_are_bounded_before_allocating(project, capsys):
    from tests.helpers import one_line_error

    one_line_error(capsys, ["-p", project, "pose", "--frames", "100000000000"], "GiB of memory", "available")
    for n in ("0", "-5"):
        one_line_error(capsys, ["-p", project, "pose", "--frames", n], "pose.frames", ">= 1")
    assert not (project / "pose.h5").exists()


def test_keypoints_of_zero_frames(project, capsys):
    import numpy as np

    from animrecon.io.artifact import write_artifact
    from tests.helpers import one_line_error

    write_artifact(project / "keypoints2d.h5", "animrecon.keypoints2d", {
        "keypoints": np.zeros((3, 0, 41, 2)), "confidence": np.zeros((3, 0, 41)),
        "camera_names": np.array(["cam1", "cam2", "cam3"], dtype=object),
        "keypoint_names": np.array([f"k{i}" for i in range(41)], dtype=object)}, units="px")
    for cmd in ("triangulate-bpst", "calibrate"):
        one_line_error(capsys, ["-p", project, "--force", cmd], "keypoints2d.h5", "no frames")


def test_a_malformed_coco_rle_names_the_annotation(project, capsys):
    import json

    from tests.helpers import one_line_error

    coco = project / "coco"
    coco.mkdir()
    good = {"size": [96, 128], "counts": [96 * 128]}
    for cam in ("cam1", "cam2", "cam3"):
        (coco / f"{cam}.json").write_text(json.dumps({
            "images": [{"id": 1, "file_name": "frame_0000.png", "height": 96, "width": 128}],
            "annotations": [{"id": 7, "image_id": 1, "segmentation": good if cam != "cam2" else
                             {"size": [96, 128], "counts": "0"}}]}))
    one_line_error(capsys, ["-p", project, "--force", "segment-import", coco], "cam2.json", "annotation 7",
                   "RLE")
    (coco / "cam2.json").write_text(json.dumps({"images": [{"id": 1, "file_name": "f.png"}], "annotations": []}))
    one_line_error(capsys, ["-p", project, "--force", "segment-import", coco], "cam2.json", "images[0]", "height")


def test_non_finite_dlc_coordinates_are_counted_and_said(project, capsys):
    import numpy as np

    from animrecon.io.dlc import write_dlc_h5
    from animrecon.io.keypoints2d import KEYPOINT_FORMATS

    src = project / "raw" / "dlc"
    files = sorted(src.glob("*.h5"))
    t = KEYPOINT_FORMATS.load(files[0])
    xy = t.xy.copy()
    xy[0, :3, 0] = np.inf
    xy[1, 0, 1] = np.nan
    conf = t.confidence.copy()
    conf[1, 0] = 0.9
    write_dlc_h5(files[0], xy, conf, t.names, "DLC_resnet50_x")
    capsys.readouterr()
    assert main(["-p", str(project), "--force", "import-keypoints"]) == 0
    err = capsys.readouterr().err
    assert "warning: cam1: 4 detections had non-finite coordinates" in " ".join(err.split())


def test_masks_missing_or_empty_for_a_camera_are_said(project, capsys):
    import cv2
    import numpy as np

    shutil.rmtree(project / "raw" / "masks" / "cam3")
    for f in (project / "raw" / "masks" / "cam2").glob("*.png"):
        cv2.imwrite(str(f), np.zeros((96, 128), np.uint8))
    capsys.readouterr()
    assert main(["-p", str(project), "--force", "segment-import", "--frames", "raw/frames/cam1",
                 "--frames", "raw/frames/cam2"]) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "no masks for camera cam3" in err and "every mask of camera cam2 is empty" in err


def test_files_of_different_skeletons_are_refused(project, capsys):
    import numpy as np

    from animrecon.io.dlc import write_dlc_h5
    from tests.helpers import one_line_error

    other = project / "other"
    other.mkdir()
    write_dlc_h5(other / "cam1DLC.h5", np.ones((4, 2, 2)), np.ones((4, 2)), ["nose", "tail"], "DLC_a")
    write_dlc_h5(other / "cam2DLC.h5", np.ones((4, 2, 2)), np.ones((4, 2)), ["snout", "rump"], "DLC_b")
    one_line_error(capsys, ["-p", project, "import-keypoints", other, "-o", "k.h5"], "share no keypoint name",
                   "cam1: nose, tail", "cam2: snout, rump")
    assert not (project / "k.h5").exists()

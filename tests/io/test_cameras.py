"""Known calibrations in their real layouts (tests/data/calibration): anipose and Pose2Sim TOML,
OpenCV YAML and XML per camera; units; camera-name matching; the one-line errors."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact
from animrecon.io.cameras import camera_key, load_cameras, match_cameras, read_calibration
from tests.helpers import one_line_error

DATA = Path(__file__).resolve().parents[1] / "data" / "calibration"


def test_the_layouts_read_the_same_cameras():
    anipose, unit_a = read_calibration(DATA / "anipose_calibration.toml", units="mm")
    pose2sim, unit_p = read_calibration(DATA / "pose2sim_Calib_scene.toml", units="m")
    opencv, unit_o = read_calibration(DATA / "opencv", units="mm")
    assert anipose["names"] == ["A", "B", "C", "D"] and pose2sim["names"][0] == "cam_01"
    assert opencv["names"] == ["cam1", "cam2"] and (unit_a, unit_p, unit_o) == ("mm", "m", "mm")
    for key in ("K", "R", "image_size"):
        np.testing.assert_allclose(pose2sim[key], anipose[key], atol=1e-9)
        np.testing.assert_allclose(opencv[key], anipose[key][:2], atol=1e-9)
    np.testing.assert_allclose(pose2sim["t"] * 1000, anipose["t"], atol=1e-9)  # metres against millimetres
    np.testing.assert_allclose(opencv["dist"], anipose["dist"][:2], atol=1e-12)
    assert (pose2sim["dist"][:, 4] == 0).all()  # Pose2Sim's four coefficients, k3 = 0


def test_camera_names_match_across_spellings():
    assert camera_key("cam01") == camera_key("cam_01") == camera_key("Cam 1") == camera_key("cam1") == "cam1"
    order, said = match_cameras(["cam2", "cam1"], ["cam_01", "cam_02", "cam_03"], "keypoints2d.h5", "Calib.toml")
    assert order == [1, 0] and said == ["cam2 = cam_02", "cam1 = cam_01"]
    with pytest.raises(AnimreconError, match=r"Calib\.toml: no camera matches camera 'cam4' of keypoints2d\.h5"):
        match_cameras(["cam4"], ["cam_01"], "keypoints2d.h5", "Calib.toml")
    with pytest.raises(AnimreconError, match="2 cameras"):
        match_cameras(["cam1"], ["cam01", "cam_1"], "k", "c")


def test_a_file_without_units_needs_them(tmp_path):
    with pytest.raises(AnimreconError, match="does not say its length unit.*--units.*project.units"):
        read_calibration(DATA / "pose2sim_Calib_scene.toml")
    assert load_cameras(DATA / "pose2sim_Calib_scene.toml", "m").units == "m"


@pytest.fixture
def project(tmp_path, monkeypatch):
    root = tmp_path / "proj"
    assert main(["synth", "tiny", "--out", str(root), "--frames", "4", "--seed", "2"]) == 0
    assert main(["-p", str(root), "import-keypoints"]) == 0
    monkeypatch.chdir(root)  # paths given on the command line are the current directory's
    return root


def test_import_calibration_in_metres_renames_to_the_keypoints_cameras(project, capsys):
    """The synth's own calibration converted to Pose2Sim's layout (cam_01 .. in metres): the
    cameras come back as cam1 .. in metres, and triangulate-bpst reads the .toml as it is."""
    from animrecon.io.calibration_toml import read_calibration_toml

    cams, _ = read_calibration_toml(project / "raw" / "calibration.toml")
    text = []
    for i, n in enumerate(cams["names"]):
        import cv2

        rv = cv2.Rodrigues(cams["R"][i])[0].ravel()
        text += [f"[cam_{i + 1:02d}]", f'name = "cam_{i + 1:02d}"', f"size = {cams['image_size'][i].tolist()}",
                 f"matrix = {cams['K'][i].tolist()}", f"distortions = {cams['dist'][i][:4].tolist()}",
                 f"rotation = {rv.tolist()}", f"translation = {(cams['t'][i] / 1000).tolist()}", "fisheye = false", ""]
    (project / "Calib.toml").write_text("\n".join(text + ["[metadata]", "adjusted = false", "error = 0.0"]) + "\n")
    one_line_error(capsys, ["-p", project, "import-calibration", "Calib.toml"], "Calib.toml", "--units")
    assert main(["-p", str(project), "import-calibration", "Calib.toml", "--units", "m"]) == 0
    assert "cam1 = cam_01" in capsys.readouterr().err
    got = read_artifact(project / "cameras.h5", "animrecon.cameras")
    truth = read_artifact(project / "truth" / "cameras.h5", "animrecon.cameras")
    assert got.units == "m" and got.names("names") == truth.names("names")
    np.testing.assert_allclose(got["t"] * 1000, truth["t"], atol=1e-9)
    assert "units = \"m\"" in (project / "calibration.toml").read_text()
    (project / "animrecon.yaml").write_text("project:\n  units: m\n")
    assert main(["-p", str(project), "triangulate-bpst", "--cameras", "Calib.toml", "-o", "p.h5"]) == 0
    p = read_artifact(project / "p.h5", "animrecon.points3d")
    assert p.units == "m"
    assert "\tm\t" in (project / "p.trc").read_text().splitlines()[2]


def test_import_calibration_errors(project, capsys, tmp_path):
    one_line_error(capsys, ["-p", project, "import-calibration", "nope.toml"], "nope.toml", "not found")
    bad = tmp_path / "opencv"
    shutil.copytree(DATA / "opencv", bad)
    one_line_error(capsys, ["-p", project, "import-calibration", bad, "--units", "mm"], "opencv",
                   "no camera matches camera 'cam3'")
    (bad / "cam1.yml").write_text((bad / "cam1.yml").read_text().replace("camera_matrix", "other_matrix"))
    one_line_error(capsys, ["-p", project, "import-calibration", bad, "--units", "mm"], "cam1.yml", "no camera matrix")
    one_line_error(capsys, ["-p", project, "import-calibration", DATA / "opencv", "--units", "furlong"], "--units")


def test_a_camera_section_without_its_matrix_names_the_field(project, capsys, tmp_path):
    """Not "no camera cam2": the section is there, its intrinsics are not."""
    text = (DATA / "anipose_calibration.toml").read_text()
    head, rest = text.split("[cam_1]", 1)
    section, tail = rest.split("\n[", 1)
    section = "\n".join(line for line in section.splitlines() if not line.startswith("matrix"))
    (tmp_path / "calibration.toml").write_text(f"{head}[cam_1]{section}\n[{tail}")
    one_line_error(capsys, ["-p", project, "import-calibration", tmp_path / "calibration.toml", "--units", "mm"],
                   "calibration.toml", "[cam_1]", "missing key 'matrix'")


def write_colmap_text(folder: Path, cams: dict, frames: list[int], model="SIMPLE_RADIAL", skip=()) -> None:
    """A COLMAP text model (cameras.txt, images.txt, points3D.txt) of ``cams`` (the calibration
    dict) seen at ``frames``, the images in a folder per camera; (camera, frame) in ``skip``
    left out. Principal points in COLMAP's pixels (the top-left pixel's centre at 0.5, 0.5)."""
    import roma
    import torch

    folder.mkdir(parents=True, exist_ok=True)
    lines, images, n = [], [], 1
    for c, name in enumerate(cams["names"]):
        (fx, _, cx), (_, fy, cy) = cams["K"][c][0], cams["K"][c][1]
        W, H = (int(v) for v in cams["image_size"][c])
        k1 = cams["dist"][c][0]
        params = {"SIMPLE_RADIAL": [fx, cx + 0.5, cy + 0.5, k1],
                  "OPENCV": [fx, fy, cx + 0.5, cy + 0.5, *cams["dist"][c][:4]],
                  "OPENCV_FISHEYE": [fx, fy, cx + 0.5, cy + 0.5, 0, 0, 0, 0]}[model]
        lines.append(f"{c + 1} {model} {W} {H} {' '.join(map(repr, map(float, params)))}")
        x, y, z, w = roma.rotmat_to_unitquat(torch.as_tensor(cams["R"][c])).tolist()
        for f in frames:
            if (name, f) not in skip:
                images.append(f"{n} {w} {x} {y} {z} {' '.join(map(repr, map(float, cams['t'][c])))} {c + 1} "
                              f"{name}/frame_{f:06d}.png\n")
                n += 1
    (folder / "cameras.txt").write_text("\n".join(lines) + "\n")
    (folder / "images.txt").write_text("\n".join(images) + "\n")
    (folder / "points3D.txt").write_text("")


def test_a_colmap_model_projects_as_colmap_does(tmp_path):
    """synth's cameras written as a COLMAP text model: read back by frame and camera folder,
    they send 3D points to the pixels pycolmap's own projection gives, less its half pixel."""
    import pycolmap
    import torch

    from animrecon.io.cameras import cameras_of, frame_poses

    cams, _ = read_calibration(DATA / "anipose_calibration.toml", units="mm")
    model = tmp_path / "video" / "sparse" / "0"
    write_colmap_text(model, cams, [3, 5, 9], skip={("B", 5)})
    got, unit = read_calibration(tmp_path / "video", units="mm")  # found in sparse/0
    assert got["names"] == ["A", "B", "C", "D"] and unit == "mm"
    np.testing.assert_array_equal(got["frame_numbers"], [3, 5, 9])
    assert np.isnan(got["frame_t"][1, 1]).all() and np.isfinite(got["frame_t"][1, 0]).all()
    rec = pycolmap.Reconstruction(str(model))
    X = np.array([[10.0, -20.0, 30.0], [-50.0, 40.0, 0.0]])
    art = load_cameras(tmp_path / "video", "mm", moving=True)
    for image in rec.images.values():
        name, frame = image.name.split("/")[0], int(image.name[-10:-4])
        pose = image.cam_from_world
        pose = pose() if callable(pose) else pose
        want = rec.cameras[image.camera_id].img_from_cam(np.stack([pose * x for x in X])) - 0.5
        have, one = frame_poses(art, name)
        uv = one.select([list(have).index(frame)]).project(torch.as_tensor(X))[0].numpy()
        np.testing.assert_allclose(uv, want, atol=1e-6)
    assert len(cameras_of(art)) == 4


def test_colmap_models_that_cannot_be_read(tmp_path):
    cams, _ = read_calibration(DATA / "anipose_calibration.toml", units="mm")
    write_colmap_text(tmp_path / "fish", cams, [0], model="OPENCV_FISHEYE")
    with pytest.raises(AnimreconError, match="OPENCV_FISHEYE.*image_undistorter"):
        read_calibration(tmp_path / "fish", units="mm")
    write_colmap_text(tmp_path / "none", cams, [0])
    text = (tmp_path / "none" / "images.txt").read_text().replace("frame_000000", "still")
    (tmp_path / "none" / "images.txt").write_text(text)
    with pytest.raises(AnimreconError, match="'A/still.png' has no frame number"):
        read_calibration(tmp_path / "none", units="mm")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "cameras.bin").write_bytes(b"\x01\x02")
    (tmp_path / "broken" / "images.bin").write_bytes(b"\x01")
    with pytest.raises(AnimreconError, match="broken: cannot read as a COLMAP model"):
        read_calibration(tmp_path / "broken", units="mm")
    write_colmap_text(tmp_path / "video", cams, [0])
    with pytest.raises(AnimreconError, match="does not say its length unit.*COLMAP"):
        read_calibration(tmp_path / "video")


def test_a_colmap_model_imports_into_a_monocular_project(project, capsys):
    """No keypoints, masks of cam1 .. cam3: a COLMAP model whose folders say cam_01 .. is
    written as cam1 .., every camera kept, with a pose per frame."""
    from animrecon.stages.import_calibration import masks_names

    assert masks_names(["phone"], ["cam1"]) == (["phone"], ["phone = cam1 (the only camera of each)"])
    assert masks_names(["cam1"], ["cam_01", "cam_02"]) == (["cam1", "cam_02"], ["cam1 = cam_01"])
    (project / "keypoints2d.h5").unlink()
    assert main(["-p", str(project), "segment-import"]) == 0
    truth = read_artifact(project / "truth" / "cameras.h5", "animrecon.cameras")
    cams = {k: truth[k] for k in ("K", "dist", "R", "t", "image_size")}
    write_colmap_text(project / "sfm" / "sparse" / "0", {**cams, "names": ["cam_01", "cam_02", "cam_03"]}, [0, 1, 2, 3])
    capsys.readouterr()
    assert main(["-p", str(project), "import-calibration", "sfm", "--units", "mm", "-o", str(project / "moving.h5")]) == 0
    assert "cam1 = cam_01" in capsys.readouterr().err
    moved = read_artifact(project / "moving.h5", "animrecon.cameras")
    assert moved.names("names") == ["cam1", "cam2", "cam3"] and moved["frame_R"].shape == (4, 3, 3, 3)
    np.testing.assert_allclose(moved["frame_t"][2], truth["t"], atol=1e-9)
    np.testing.assert_allclose(moved["K"], truth["K"], atol=1e-9)

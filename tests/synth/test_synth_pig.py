import hashlib
import json

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.mesh import read_mesh, read_point_cloud
from tests.helpers import shared_synth


@pytest.fixture(scope="session")
def pig_synth(tmp_path_factory, pig_dir):
    return shared_synth(tmp_path_factory, "pig", "--model", pig_dir, "--seed", "2")


def test_depth_clouds_register_onto_the_animal(pig_synth):
    import open3d as o3d

    to_world = json.loads((pig_synth / "raw" / "depth" / "camera_to_world.json").read_text())["camera_to_world"]
    pose = read_artifact(pig_synth / "truth" / "pose.h5", "animrecon.pose")
    template = read_artifact(pig_synth / "template.h5", "animrecon.template")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(pose["vertices"][0].astype(np.float32)),
                        o3d.core.Tensor(template["faces"].astype(np.uint32)))
    cams = read_artifact(pig_synth / "truth" / "depth_cameras.h5", "animrecon.cameras")
    assert cams.names("names") == ["left", "right", "top"]
    for c, name in enumerate(cams.names("names")):
        pts = np.asarray(read_point_cloud(pig_synth / "raw" / "depth" / f"{name}.ply").points)
        T = np.array(to_world[name])
        np.testing.assert_allclose(T[:3, :3], cams["R"][c].T, atol=1e-12)
        world = pts @ T[:3, :3].T + T[:3, 3]
        d = scene.compute_distance(o3d.core.Tensor(world.astype(np.float32))).numpy()
        on_animal = d < 0.01
        assert on_animal.sum() > 1000, name  # the animal is seen, partially
        assert 0.01 < on_animal.mean() < 0.6  # among floor, walls and clutter
        assert np.median(d[on_animal]) < 0.004  # depth noise of a few millimetres
        assert (np.abs(world[:, 2]) < 0.01).mean() > 0.05  # the floor plane


def test_measurements_and_population(pig_synth):
    m = read_artifact(pig_synth / "truth" / "measurements.h5", "animrecon.measurements")
    names = m.names("names")
    assert len(names) == 9 and "heart_girth" in names and m.names("subjects")[0] == "pig"  # the folder
    v = m["values"]
    assert np.isfinite(v).all() and (v > 0).all()
    i = names.index
    assert v[0, i("heart_girth")] > v[0, i("chest_width")] * 2  # a girth wraps around the chest
    assert 0.2 < v[0, i("withers_height")] < 0.4
    assert v[1:, i("oblique_body_length")].std() > 0.005  # individuals differ
    assert v[0, i("hip_joint_width")] > v[0, i("ilium_width")] > v[0, i("hip_length")]
    shape = read_artifact(pig_synth / "truth" / "population_shape.h5", "animrecon.meshes")
    pose = read_artifact(pig_synth / "truth" / "population_pose.h5", "animrecon.meshes")
    assert shape["vertices"].shape == pose["vertices"].shape == (12, 11239, 3)
    assert np.abs(shape["theta"]).max() == 0 and np.ptp(pose["beta"], axis=0).max() == 0
    mesh = read_mesh(pig_synth / "raw" / "population" / "shapes" / "shape_003.ply")
    np.testing.assert_allclose(mesh.vertices, shape["vertices"][3], atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, shape["faces"])


def test_depth_pngs_and_landmarks(pig_synth):
    import cv2

    from animrecon.io.depth import read_depth_png
    from animrecon.io.keypoints2d import KEYPOINT_FORMATS
    from animrecon.io.pig import PIG_LANDMARKS

    cams = read_artifact(pig_synth / "truth" / "depth_cameras.h5", "animrecon.cameras")
    pose = read_artifact(pig_synth / "truth" / "pose.h5", "animrecon.pose")
    png = pig_synth / "raw" / "depth_png" / "left.png"
    assert cv2.imread(str(png), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    z, K = read_depth_png(png)
    np.testing.assert_allclose(K, cams["K"][0])
    ply = np.asarray(read_point_cloud(pig_synth / "raw" / "depth" / "left.ply").points)
    assert abs((z > 0).sum() - len(ply)) == 0 and abs(np.sort(z[z > 0])[len(ply) // 2] - np.median(ply[:, 2])) < 2e-3
    track = KEYPOINT_FORMATS.load(next((pig_synth / "raw" / "dlc_depth").glob("left*.h5")))
    assert track.names == list(PIG_LANDMARKS)
    seen = track.confidence[0] > 0.5
    assert 5 <= seen.sum() < len(seen)  # one side of the animal
    X = np.stack([pose["vertices"][0][PIG_LANDMARKS[n]].mean(0) for n in track.names])
    cam = X @ cams["R"][0].T + cams["t"][0]
    uv = cam[:, :2] / cam[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2]
    assert np.median(np.linalg.norm(track.xy[0][seen] - uv[seen], axis=1)) < 4  # about 1.5 px of noise


def test_pig_needs_the_model(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["synth", "pig", "--out", str(tmp_path / "p"), "--model", str(tmp_path / "empty")]) == 2
    assert "synth.pig_model must be pig (the model shipped with animrecon) or name a PIG model folder" in \
        capsys.readouterr().err


def test_pig_is_reproducible(tmp_path, pig_dir, pig_synth):
    out = tmp_path / "pig"  # the folder's name is the animal's
    assert main(["synth", "pig", "--out", str(out), "--model", str(pig_dir), "--seed", "2"]) == 0
    for rel in ("raw/depth/left.ply", "truth/measurements.h5", "raw/population/poses/pose_001.ply", "truth/pose.h5"):
        assert hashlib.sha256((out / rel).read_bytes()).digest() == hashlib.sha256((pig_synth / rel).read_bytes()).digest(), rel

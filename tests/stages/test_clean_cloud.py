"""clean-cloud on the synth pig's depth views: the animal alone comes out, registered and on
the floor plane; and the error paths (no floor, empty after clean-up, bad transforms)."""

import json
import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.mesh import read_point_cloud
from tests.helpers import one_line_error, project_copy
from tests.synth.test_synth_pig import pig_synth  # noqa: F401  (the session fixture)


@pytest.fixture
def project(pig_synth, tmp_path, monkeypatch):  # noqa: F811
    return project_copy(pig_synth, tmp_path / "pig", monkeypatch, ignore=shutil.ignore_patterns("population"))


def set_config(project, **values):
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["clean_cloud"].update(values)
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))


def test_the_animal_alone_on_the_floor(project, capsys):
    import open3d as o3d

    assert main(["-p", str(project), "clean-cloud"]) == 0
    pts = np.asarray(read_point_cloud(project / "cloud.ply").points)
    pose = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    faces = read_artifact(project / "template.h5", "animrecon.template")["faces"]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(pose["vertices"][0].astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    assert len(pts) > 2000 and np.median(d) < 0.006 and (d < 0.03).mean() > 0.99  # no floor, walls or clutter
    report = json.loads((project / "reports" / "clean_cloud.json").read_text())
    plane = np.array(report["floor_plane"])
    np.testing.assert_allclose(plane[:3], [0, 0, 1], atol=0.02)
    assert abs(plane[3]) < 0.01  # the synth floor is z = 0
    assert report["steps"]["read"] > report["steps"]["floor"] > len(pts)
    assert (project / "reports" / "clean_cloud.png").exists()
    assert len(np.asarray(read_point_cloud(project / "cloud.ply").normals)) == len(pts)


def test_no_floor(project, capsys):
    set_config(project, up=[1.0, 0.0, 0.0])  # nothing horizontal for that 'up'
    one_line_error(capsys, ["-p", project, "clean-cloud"], "no floor plane found", "clean_cloud.up")
    assert not (project / "cloud.ply").exists()


def test_empty_after_clean_up(project, capsys):
    set_config(project, crop=[5.0, 6.0, 5.0, 6.0, 0.0, 1.0])
    one_line_error(capsys, ["-p", project, "clean-cloud"], "points are left inside clean_cloud.crop")
    set_config(project, crop=[-1.4, 1.4, -0.56, 0.56, -0.1, 1.2], keep_above=2.0)
    one_line_error(capsys, ["-p", project, "clean-cloud"], "empty after clean-up")
    assert not (project / "cloud.ply").exists()


def test_bad_transforms(project, capsys):
    path = project / "raw" / "depth" / "camera_to_world.json"
    data = json.loads(path.read_text())
    data["camera_to_world"].pop("top")
    path.write_text(json.dumps(data))
    one_line_error(capsys, ["-p", project, "clean-cloud"], "camera_to_world has no view 'top'")
    path.unlink()
    one_line_error(capsys, ["-p", project, "clean-cloud"], "no pose for view", "camera_to_world.json or .toml",
                   ".txt")


def test_poses_as_text_matrices_toml_and_relative_to_another_view(project, capsys):
    """A Kinect rig's poses as they come: plain-text 4x4 matrices, side views given relative to
    the top camera (left_to_top.txt), or a TOML table; the same cloud as from the JSON."""
    from animrecon.io.depth import camera_to_world

    folder = project / "raw" / "depth"
    poses = {v: np.asarray(m) for v, m in json.loads((folder / "camera_to_world.json").read_text())["camera_to_world"].items()}
    (folder / "camera_to_world.json").unlink()
    top = poses["top"]
    (folder / "top.txt").write_text("# top camera to world (m)\n" + "\n".join(" ".join(f"{v:.12g}" for v in r) for r in top))
    for side in ("left", "right"):
        rel = np.linalg.inv(top) @ poses[side]  # side camera to top camera
        (folder / f"{side}_to_top.txt").write_text("\n".join(",".join(f"{v:.12g}" for v in r) for r in rel[:3]))
    for view, T in poses.items():
        np.testing.assert_allclose(camera_to_world(folder, view), T, atol=1e-9)
    assert main(["-p", str(project), "clean-cloud", "-o", "txt.ply"]) == 0
    (folder / "top.txt").unlink()  # the top camera is the world now: the others still relative to it
    np.testing.assert_allclose(camera_to_world(folder, "top"), np.eye(4))
    np.testing.assert_allclose(camera_to_world(folder, "left"), np.linalg.inv(top) @ poses["left"], atol=1e-9)
    (folder / "left_to_top.txt").write_text("1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n")
    one_line_error(capsys, ["-p", project, "clean-cloud", "-o", "x.ply"], "left_to_top.txt", "not a rotation")
    for f in folder.glob("*.txt"):
        f.unlink()
    (folder / "camera_to_world.toml").write_text('units = "m"\n' + "".join(
        f"[{v}]\nmatrix = {np.asarray(T).tolist()}\n" for v, T in poses.items()))
    for view, T in poses.items():
        np.testing.assert_allclose(camera_to_world(folder, view), T)


def test_depth_pngs_give_the_same_cloud(project, capsys):
    assert main(["-p", str(project), "clean-cloud", "raw/depth_png", "-o", "png.ply"]) == 0
    assert main(["-p", str(project), "clean-cloud", "-o", "ply.ply"]) == 0
    a, b = (np.asarray(read_point_cloud(project / f).points) for f in ("png.ply", "ply.ply"))
    assert abs(len(a) - len(b)) < 0.02 * len(b)  # millimetre depth steps move a few voxels
    assert np.abs(np.median(a, 0) - np.median(b, 0)).max() < 0.005  # < 1% of the 0.66 m animal (measured 2-3.2 mm)
    folder = project / "raw" / "depth_png"
    shutil.copy(project / "raw" / "depth" / "top.ply", folder / "top.ply")
    one_line_error(capsys, ["-p", project, "clean-cloud", "raw/depth_png", "-o", "x.ply"], "a second file for view 'top'")
    (folder / "top.ply").unlink()
    intr = json.loads((folder / "intrinsics.json").read_text())
    intr["K"]["left"] = [[1, 0], [0, 1]]
    (folder / "intrinsics.json").write_text(json.dumps(intr))
    one_line_error(capsys, ["-p", project, "clean-cloud", "raw/depth_png", "-o", "x.ply"], "intrinsics.json: K.left",
                   "finite 3x3")
    (folder / "intrinsics.json").unlink()
    one_line_error(capsys, ["-p", project, "clean-cloud", "raw/depth_png", "-o", "x.ply"], "intrinsics.json: not found")
    assert not (project / "x.ply").exists()


def test_the_same_views_give_the_same_cloud(project, capsys):
    """open3d's RANSAC (the floor) draws random samples: seeded from project.seed, two runs
    keep the same points and register the views alike (unseeded, a view moved 13 mm came out
    of ICP 8 to 13 mm off from run to run, as the floor's points changed)."""
    assert main(["-p", str(project), "clean-cloud", "-o", "a.ply"]) == 0
    first = json.loads((project / "reports" / "clean_cloud.json").read_text())
    assert main(["-p", str(project), "clean-cloud", "-o", "b.ply"]) == 0
    second = json.loads((project / "reports" / "clean_cloud.json").read_text())
    a, b = (np.asarray(read_point_cloud(project / name).points) for name in ("a.ply", "b.ply"))
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, atol=1e-6)  # (parallel sums in open3d: not bit for bit)
    np.testing.assert_allclose(first["floor_plane"], second["floor_plane"], atol=1e-9)
    for view, T in first["icp_refinement"].items():
        np.testing.assert_allclose(T, second["icp_refinement"][view], atol=1e-6)

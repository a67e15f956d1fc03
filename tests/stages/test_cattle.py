"""A cow as a Kinect v2 rig records it (synth cattle): depth PNGs with text-matrix poses, keypoints
on the colour images under a cattle project's names, lifted through the registered depth; the
chain from the raw files; a template adapted to cattle from fits; and the pixel-range error."""

import json
import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from tests.helpers import one_line_error, project_copy


@pytest.fixture(scope="module")
def cattle(tmp_path_factory, pig_dir):
    out = tmp_path_factory.mktemp("cattle") / "cow"
    assert main(["synth", "cattle", "--out", str(out), "--model", str(pig_dir), "--seed", "3"]) == 0
    assert main(["-p", str(out), "clean-cloud", str(out / "raw" / "depth_png")]) == 0
    assert main(["-p", str(out), "scan-keypoints", str(out / "raw" / "dlc_color"), "--depth",
                 str(out / "raw" / "depth_png")]) == 0
    return out


@pytest.fixture
def project(cattle, tmp_path, monkeypatch):
    return project_copy(cattle, tmp_path / "cow", monkeypatch, ignore=shutil.ignore_patterns("population"))


def test_the_rig_comes_as_kinect_tools_leave_it(cattle):
    raw = cattle / "raw"
    assert not (raw / "depth_png" / "camera_to_world.json").exists()  # no hand-written JSON poses
    assert sorted(p.name for p in (raw / "depth_png").glob("*.txt")) == ["left_to_top.txt", "right_to_top.txt", "top.txt"]
    intr = json.loads((raw / "depth_png" / "intrinsics.json").read_text())
    assert intr["color"]["left"]["size"] == [1920, 1080]
    header = (raw / "dlc_color" / "left.csv").read_text().splitlines()[:2]
    assert header[0].startswith("bodyparts,nose,nose,nose") and header[1].startswith("coords,x,y,likelihood")
    cfg = yaml.safe_load((cattle / "animrecon.yaml").read_text())
    assert cfg["landmarks"]["map"]["withers_h"] == "withers" and cfg["landmarks"]["map"]["girth_1"] is None


def test_colour_keypoints_lift_onto_the_cows_landmarks(cattle):
    """Keypoints in 1920x1080 colour pixels, depth at 512x424: lifted through the depth
    registered to the colour camera, they land on the true landmarks."""
    from animrecon.io.pig import PIG_LANDMARKS
    from animrecon.synth.pig_scene import CATTLE_NAMES

    kp = read_artifact(cattle / "scan_keypoints.h5", "animrecon.keypoints3d")
    V = read_artifact(cattle / "truth" / "pose.h5", "animrecon.pose")["vertices"][0]
    names = kp.names("keypoint_names")
    errors = [np.linalg.norm(kp["keypoints"][0, names.index(n)] - V[PIG_LANDMARKS[m]].mean(0))
              for n, m in CATTLE_NAMES.items() if m and np.isfinite(kp["keypoints"][0, names.index(n)]).all()]
    assert len(errors) >= 12 and np.median(errors) < 0.05, errors  # metres on a 2.5 m animal


def test_one_file_of_single_images_as_analyze_images_writes_it(project, capsys):
    """DeepLabCut's analyze_images on the rig's colour images: one CSV (scorer row and all), a
    row per image named by its view and a shared frame number; the same keypoints as a file per
    view. A file whose name and rows name no view says which names it read."""
    header, rows = None, []
    for view in ("left", "right", "top"):
        lines = (project / "raw" / "dlc_color" / f"{view}.csv").read_text().splitlines()
        header = ["scorer" + ",DLC_resnet50_cowsJan1shuffle1_50000" * (lines[0].count(","))] + lines[:2]
        rows.append(f"colour/{view}_0007.png," + lines[2].split(",", 1)[1])
    (project / "images").mkdir()
    (project / "images" / "colourDLC_resnet50.csv").write_text("\n".join(header + rows) + "\n")
    assert main(["-p", str(project), "scan-keypoints", "images", "--depth", "raw/depth_png", "-o", "one.h5"]) == 0
    one = read_artifact(project / "one.h5", "animrecon.keypoints3d")
    per_view = read_artifact(project / "scan_keypoints.h5", "animrecon.keypoints3d")
    assert one.names("keypoint_names") == per_view.names("keypoint_names")
    np.testing.assert_allclose(one["keypoints"], per_view["keypoints"], atol=1e-9)
    (project / "images" / "colourDLC_resnet50.csv").write_text(
        "\n".join(header + [r.replace("left", "cam9").replace("right", "cam8").replace("top", "cam7") for r in rows]))
    one_line_error(capsys, ["-p", project, "scan-keypoints", "images", "--depth", "raw/depth_png", "-o", "two.h5"],
                   "colourDLC_resnet50.csv", "(left, right, top)", "colour/cam9_0007.png")


def test_colour_pixels_against_the_depth_image_say_so(project, capsys):
    intr_path = project / "raw" / "depth_png" / "intrinsics.json"
    intr = json.loads(intr_path.read_text())
    intr.pop("color")
    intr_path.write_text(json.dumps(intr))
    one_line_error(capsys, ["-p", project, "scan-keypoints", "raw/dlc_color", "--depth", "raw/depth_png", "-o", "x.h5"],
                   "outside the 512x424 depth image", "colour camera in intrinsics.json")


@pytest.mark.slow  # covered by bench/bench_cattle.py: PIG vs adapted template on new cows
def test_an_adapted_template_fits_a_new_cow_better_than_the_pig(project, capsys):
    """Adapted from a free-shape fit of this cow, the template has a cow's legs: the heights of
    the PIG's fit with its tight shape prior are far off (and floating or flagged), the
    adapted template's are close."""
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit_points"] = {"shape_sd": 0.5}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "fit", "--points", "cloud.ply", "-o", "free.h5"]) == 0
    assert main(["-p", str(project), "adapt-template", "free.h5", "-o", "cattle.h5"]) == 0
    report = json.loads((project / "reports" / "cattle.json").read_text())
    assert report["size_adapted"] > 3 * report["size_source"]  # a cow is 2.6 times the PIG, legs longer
    cfg["fit_points"] = {"iters": 150}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    truth = read_artifact(project / "truth" / "measurements.h5", "animrecon.measurements")["values"][0]
    heights = {}
    for name, template in (("pig", "template.h5"), ("cattle", "cattle.h5")):
        assert main(["-p", str(project), "fit", template, "--points", "cloud.ply", "-o", f"fit_{name}.h5"]) == 0
        assert main(["-p", str(project), "measure", f"fit_{name}.h5", "--template", template, "-o", f"m_{name}.h5"]) == 0
        heights[name] = read_artifact(project / f"m_{name}.h5", "animrecon.measurements")["values"][0, 0] / truth[0] - 1
    # one scan and short fits: measured 2.2-4.4% against the PIG's 7.2-7.5% (bench_cattle: 0.7% vs 7.4%)
    assert abs(heights["cattle"]) < 0.05 and abs(heights["cattle"]) < 0.7 * abs(heights["pig"]), heights
    one_line_error(capsys, ["-p", project, "adapt-template", "m_pig.h5", "-o", "x.h5"], "m_pig.h5", "animrecon.fit")


def test_a_world_whose_up_is_another_axis_is_told_which(project, capsys):
    """The top camera's frame as the world (the side views relative to it, no top.txt): up
    there is -z (the camera looks down); clean_cloud.up's default +z puts the cameras below
    the floor, which is an error saying so, as is an up the floor's normal is far from."""
    (project / "raw" / "depth_png" / "top.txt").unlink()
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["clean_cloud"]["crop"] = []
    cfg["clean_cloud"]["statistical_neighbors"] = 3  # uncropped: the whole room goes through the outlier filter
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "--force", "clean-cloud", "raw/depth_png", "-o", "x.ply"],
                   "cameras are below the floor plane", "[0.0, 0.0, -1.0]", "y-down")
    cfg["clean_cloud"]["up"] = [0, 1, 0]  # wrong axis altogether: the error names the floor's normal
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "--force", "clean-cloud", "raw/depth_png", "-o", "x.ply"],
                   "no floor plane found", "the largest plane's normal is")


def test_hooves_from_the_floor_contact_when_the_keypoints_lack_them(project, capsys):
    """A cattle project without hoof labels: the feet on the floor stand in for them, and the
    fitted heights come closer to the truth than without (the legs no longer float as high)."""
    from animrecon.io.keypoints3d import read_scan_keypoints

    names, xyz, conf = read_scan_keypoints(project / "scan_keypoints.h5")
    rows = ["name,x,y,z,confidence"] + [f"{n},{p[0]},{p[1]},{p[2]},{c}" for n, p, c in zip(names, xyz, conf)
                                        if "hoof" not in n and np.isfinite(p).all()]
    (project / "nohooves.csv").write_text("\n".join(rows) + "\n")
    truth = read_artifact(project / "truth" / "measurements.h5", "animrecon.measurements")["values"][0]
    error = {}
    for use in (False, True):
        cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
        cfg["fit_points"] = {"iters": 80, "hooves_from_floor": use}
        (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
        assert main(["-p", str(project), "fit", "--points", "cloud.ply", "-k", "nohooves.csv", "-o", f"f{use}.h5"]) == 0
        assert ("hooves from the floor contact" in capsys.readouterr().err) == use
        assert main(["-p", str(project), "-q", "measure", f"f{use}.h5", "-o", f"m{use}.h5"]) == 0
        error[use] = abs(read_artifact(project / f"m{use}.h5", "animrecon.measurements")["values"][0, 0] / truth[0] - 1)
    assert error[True] < 0.85 * error[False], error


def test_left_and_right_swapped_in_the_names_are_caught(project, capsys):
    """A project whose left/right names are the other way round mirrors the animal: a mirror
    image of the template fits its keypoints far better than the template; fit warns, measure
    flags it."""
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    swap = {k: (v.replace("R_", "@").replace("L_", "R_").replace("@", "L_") if v else v)
            for k, v in cfg["landmarks"]["map"].items()}
    cfg["landmarks"]["map"] = swap
    cfg["fit_points"] = {"iters": 50}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "fit", "--points", "cloud.ply", "-o", "mirrored.h5"]) == 0
    assert "left and right are probably swapped" in capsys.readouterr().err
    assert main(["-p", str(project), "measure", "mirrored.h5", "-o", "m.h5"]) == 0
    report = json.loads((project / "reports" / "m.json").read_text())
    assert any(f.startswith("mirrored") for f in report["fit_flags"])


def test_the_animals_left_is_checked_against_clean_cloud_left(project, capsys):
    """clean_cloud.left (the synthetic cow faces +x: its left is +y) goes into the report; a fit
    whose animal faces the other way than declared says so, and a left along up is an error."""
    report_path = project / "reports" / "clean_cloud.json"
    report = json.loads(report_path.read_text())
    assert report["left"] == pytest.approx([0, 1, 0], abs=0.02)
    report["left"] = [0.0, -1.0, 0.0]  # as though the user had declared the other side
    report_path.write_text(json.dumps(report))
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit_points"] = {"iters": 30}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "fit", "--points", "cloud.ply", "-o", "f.h5"]) == 0
    assert "faces the other way than declared" in capsys.readouterr().err
    assert read_artifact(project / "f.h5", "animrecon.fit").attrs["left_angle_deg"] > 150
    cfg["clean_cloud"]["left"] = [0.0, 0.3, 1.0]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "--force", "clean-cloud", "raw/depth_png", "-o", "x.ply"],
                   "clean_cloud.left [0.0, 0.3, 1.0]", "out of the floor plane")


def test_mirror_ratio_against_the_truth(cattle):
    """On the true cow's landmarks: the right names fit the template better than its mirror
    image, the swapped names worse; landmarks all on the midline cannot tell (about 1)."""
    from animrecon.fitting.points import mirror_ratio
    from animrecon.io.pig import PIG_LANDMARKS
    from animrecon.io.template import read_template

    V = read_artifact(cattle / "truth" / "pose.h5", "animrecon.pose")["vertices"][0]
    T = read_template(cattle / "template.h5").vertices.numpy()
    names = list(PIG_LANDMARKS)
    at = lambda verts, n: verts[PIG_LANDMARKS[n]].mean(0)  # noqa: E731
    rest = np.stack([at(T, n) for n in names])
    seen = np.stack([at(V, n) for n in names])
    swapped = np.stack([at(V, n.replace("R_", "@").replace("L_", "R_").replace("@", "L_")) for n in names])
    w = np.ones(len(names))
    assert mirror_ratio(rest, seen, w) > 1.5 and mirror_ratio(rest, swapped, w) < 0.5
    mid = [i for i, n in enumerate(names) if not n.startswith(("R_", "L_"))]
    assert 0.5 < mirror_ratio(rest[mid], seen[mid], w[mid]) < 2.0


def test_views_are_combined_by_how_squarely_they_see_a_keypoint():
    """A keypoint seen squarely by one view and at a grazing angle by another takes mostly
    the square view's estimate (weights cos^2); of three views, one wild estimate is left out."""
    from animrecon.stages.scan_keypoints import combine_views

    truth = np.zeros(3)
    stack = np.array([[[0.001, 0.0, 0.0]], [[0.0, 0.05, 0.0]]])  # square view 1 mm off; grazing 5 cm
    kp, count = combine_views(stack, np.array([[1.0], [0.2]]), 0.03)
    assert count.tolist() == [2] and np.linalg.norm(kp[0] - truth) < 0.003  # a plain mean: 2.5 cm
    wild = np.array([[[0.002, 0, 0]], [[-0.002, 0, 0]], [[0.0, 0.4, 0]]])
    kp, _ = combine_views(wild, np.ones((3, 1)), 0.03)
    assert np.linalg.norm(kp[0]) < 1e-9
    missing = np.full((2, 1, 3), np.nan)
    kp, count = combine_views(missing, np.zeros((2, 1)), 0.03)
    assert count.tolist() == [0] and np.isnan(kp).all()


def test_view_cosines_of_a_plane_seen_square_and_tilted():
    """|cos| between the viewing ray and a plane's normal: 1 for a wall straight ahead, about
    cos 60 deg for the same wall turned 60 degrees."""
    from animrecon.io.depth import view_cosines

    K = np.array([[300.0, 0, 100], [0, 300.0, 100], [0, 0, 1]])
    v, u = np.mgrid[0:200, 0:200]
    flat = np.full((200, 200), 2.0)
    assert abs(view_cosines(np.array([[0.0, 0.0, 2.0]]), flat, K, 0.05)[0] - 1) < 1e-6
    x = (u - 100) / 300.0  # a plane z = 2 + x tan(60 deg) tilted about the y axis
    tilted = 2.0 / (1 - x * np.tan(np.radians(60)))
    tilted[tilted <= 0] = 0
    tilted[tilted > 10] = 0
    cos = view_cosines(np.array([[0.0, 0.0, 2.0]]), tilted, K, 0.05)[0]
    assert abs(cos - np.cos(np.radians(60))) < 0.02, cos

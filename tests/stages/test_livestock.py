"""The livestock chain on the synth pig's depth views: scan-keypoints lifts the landmarks onto
the animal, fit --points recovers the pose-normalised measurements within a few percent of the
truth, evaluate scores them against the CSV of "manual" measurements, build-ssm models the
population; and each step's error paths."""

import json
import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.mesh import read_mesh
from animrecon.io.pig import PIG_LANDMARKS
from tests.helpers import one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)
from tests.synth.test_synth_pig import pig_synth  # noqa: F401  (the session fixture)


@pytest.fixture(scope="module")
def cow(pig_synth, tmp_path_factory):  # noqa: F811
    """The synth pig after clean-cloud (PNG views) and scan-keypoints, (the folder is the animal)."""
    dst = tmp_path_factory.mktemp("livestock") / "pig"  # the truth names the folder
    shutil.copytree(pig_synth, dst)
    cfg = yaml.safe_load((dst / "animrecon.yaml").read_text())
    cfg["fit_points"] = {"kp_iters": 40, "iters": 100}  # shorter than the defaults
    (dst / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(dst), "clean-cloud", "raw/depth_png"]) == 0
    assert main(["-p", str(dst), "scan-keypoints"]) == 0
    return dst


@pytest.fixture
def project(cow, tmp_path, monkeypatch):
    return project_copy(cow, tmp_path / "pig", monkeypatch, ignore=shutil.ignore_patterns("population"))


def landmark_truth(project) -> dict:
    V = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")["vertices"][0]
    return {n: V[i].mean(0) for n, i in PIG_LANDMARKS.items()}


def test_scan_keypoints_lie_on_the_landmarks(cow):
    kp = read_artifact(cow / "scan_keypoints.h5", "animrecon.keypoints3d")
    truth = landmark_truth(cow)
    names = kp.names("keypoint_names")
    assert names == list(PIG_LANDMARKS)
    err = np.array([np.linalg.norm(kp["keypoints"][0, i] - truth[n]) for i, n in enumerate(names)])
    seen = np.isfinite(err)
    assert seen.sum() >= 12 and np.median(err[seen]) < 0.015  # a few pixels at 1.3 m
    assert (kp["confidence"][0][~seen] == 0).all()


def test_scan_keypoints_errors(project, capsys):
    dlc = project / "raw" / "dlc_depth"
    other = sorted(dlc.iterdir())[0]
    shutil.copy(other, dlc / f"side{other.name}")
    one_line_error(capsys, ["-p", project, "scan-keypoints", "-o", "x.h5"], f"side{other.name}",
                   "no depth view of", "begins its name")
    (dlc / f"side{other.name}").unlink()
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["scan_keypoints"] = {"min_likelihood": 1.1}  # nothing is sure enough: the keypoints are missing
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "scan-keypoints", "-o", "x.h5"], "only 0 keypoints were seen")
    one_line_error(capsys, ["-p", project, "scan-keypoints", "--depth", "nowhere", "-o", "x.h5"], "nowhere: not found")
    assert not (project / "x.h5").exists()


def test_fit_measure_evaluate(project, capsys):
    assert main(["-p", str(project), "fit", "--points", "cloud.ply"]) == 0
    fit = read_artifact(project / "fit.h5", "animrecon.fit")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    assert fit.names("term_names") == ["kp", "data", "pose", "shape", "rotate", "kine", "sym"]
    assert fit.attrs["data_from"] > 0 and len(fit["history"]) > fit.attrs["data_from"]
    err = np.linalg.norm(fit["vertices"][0] - truth["vertices"][0], axis=1)
    assert np.median(err) < 0.008  # millimetres on a 0.7 m animal seen from one side each
    assert abs(fit["scale"][0] / truth["scale"][0] - 1) < 0.03
    neutral = read_mesh(project / "fit_normalised.ply")
    assert neutral.vertices.shape == fit["vertices"][0].shape
    assert (project / "fit.ply").exists() and (project / "reports" / "fit_points.png").exists()
    # what measure judges the fit by: the residuals and the floor, both small here, so no flags
    size = fit.attrs["body_size"]
    assert fit.attrs["residual_p95"] < 0.05 * size and abs(fit.attrs["floor_gap"]) < 0.02 * size
    assert main(["-p", str(project), "measure", "fit.h5"]) == 0
    assert json.loads((project / "reports" / "measurements.json").read_text())["flagged"] == []
    assert main(["-p", str(project), "evaluate", "measurements.h5", "truth/measurements.csv"]) == 0
    m = json.loads((project / "reports" / "metrics.json").read_text())["measurements"]
    assert m["subjects"] == ["pig"] and len(m["per_measurement"]) == 9
    mape = {k: v["mape"] for k, v in m["per_measurement"].items()}
    assert m["mape_mean"] < 2.0 and max(mape.values()) < 5.0, mape
    raw = json.loads(json.dumps(m))
    assert main(["-p", str(project), "evaluate", "measurements_raw.h5", "truth/measurements.h5", "-o", "r.json"]) == 0
    raw = json.loads((project / "r.json").read_text())["measurements"]
    assert raw["mape_mean"] > m["mape_mean"]  # the walking pose distorts them: normalisation matters
    assert (project / "reports" / "measurements_mape.png").exists()


def test_fit_points_errors(project, tiny, capsys):  # noqa: F811
    one_line_error(capsys, ["-p", project, "fit", "--points", "none.ply", "-o", "x.h5"], "none.ply: file not found",
                   "clean-cloud")
    (project / "kp.csv").write_text("name,x,y,z\nwithers,0.1,0,0.3\nnose,,,\nfoo,0,0,0\n")
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "-k", "kp.csv", "-o", "x.h5"],
                   "kp.csv: 1 keypoints name a landmark of the template and were found", "need 3")
    (project / "kp.csv").write_text("label,x,y\n")
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "-k", "kp.csv", "-o", "x.h5"],
                   "expected the header name,x,y,z")
    (project / "kp.csv").write_text("name,x,y,z\nwithers,0.1,zero,0.3\n")
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "-k", "kp.csv", "-o", "x.h5"],
                   "row 2: coordinates must be numbers")
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "--ssm", str(tiny / "template.h5"),
                            "-o", "x.h5"], "schema is animrecon.template, expected animrecon.ssm")
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit_points"]["rotate_axes"] = {"spine9": ["x"]}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "-o", "x.h5"],
                   "fit_points.rotate_axes: 'spine9' is not a bone")
    one_line_error(capsys, ["-p", project, "fit", "--ssm", "ssm.h5", "-o", "x.h5"], "--ssm goes with --points")
    # a template without declared landmarks (the bee): nothing to align the scan keypoints to
    shutil.copy(tiny / "template.h5", project / "bee.h5")
    one_line_error(capsys, ["-p", project, "fit", "bee.h5", "--points", "cloud.ply", "-o", "x.h5"],
                   "landmarks.vertices is empty")
    assert not (project / "x.h5").exists()


@pytest.mark.slow  # covered by bench/bench_livestock.py: the shape-model fit and its MAPE
def test_build_ssm_and_fit_with_it(cow, tmp_path, pig_dir, capsys, monkeypatch):
    project = tmp_path / "pig"
    shutil.copytree(cow, project)
    monkeypatch.chdir(project)  # paths given on the command line are the current directory's
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["build_ssm"] = {"quality_samples": 20}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "build-ssm", "raw/population/shapes", "--poses", "truth/population_pose.h5"]) == 0
    ssm = read_artifact(project / "ssm.h5", "animrecon.ssm")
    C = len(ssm["variances"])
    assert C == 11  # 12 shapes: at most 11 components
    assert (np.diff(ssm["variances"]) <= 0).all() and ssm["explained"].sum() == pytest.approx(1.0)
    flat = ssm["components"].reshape(C, -1)
    np.testing.assert_allclose(flat @ flat.T, np.eye(C), atol=1e-8)
    gen = ssm["quality/generalization"]
    assert gen[0] > gen[9] and np.isnan(gen[10])  # leave one out: up to 10 components
    report = json.loads((project / "reports" / "build_ssm.json").read_text())
    assert report["ssdr_dominant_bone_agreement_with_template"] > 0.95 and report["ssdr_rmse"] < 1e-3
    assert ssm["weights"].shape == (ssm["mean"].shape[0], len(ssm.names("bone_names")))
    assert ssm["pose_cov"].shape == (3 * 62, 3 * 62)
    assert (project / "reports" / "build_ssm.png").exists()
    assert main(["-p", str(project), "fit", "--points", "cloud.ply", "--ssm", "ssm.h5", "-o", "fit_ssm.h5"]) == 0
    fit = read_artifact(project / "fit_ssm.h5", "animrecon.fit")
    assert fit["shape_coeffs"].shape == (C,) and fit["rest_vertices"].shape == ssm["mean"].shape
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    assert np.median(np.linalg.norm(fit["vertices"][0] - truth["vertices"][0], axis=1)) < 0.012
    assert main(["-p", str(project), "measure", "fit_ssm.h5", "-o", "m.h5"]) == 0  # reads the individual's rest mesh
    # synth draws an animal from the model: the truth carries its rest mesh, measure reads it
    other = tmp_path / "drawn"
    assert main(["init", str(other)]) == 0
    shutil.copy(project / "ssm.h5", other / "ssm.h5")
    cfg = yaml.safe_load((other / "animrecon.yaml").read_text())
    cfg["synth"]["ssm"] = "ssm.h5"
    (other / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["synth", "pig", "--out", str(other), "--model", str(pig_dir), "--seed", "4", "--population", "3"]) == 0
    drawn = read_artifact(other / "truth" / "pose.h5", "animrecon.pose")
    assert np.abs(drawn["rest_vertices"] - ssm["mean"]).max() > 1e-3 and (drawn["beta"] == 1).all()
    monkeypatch.chdir(other)
    assert main(["-p", str(other), "measure", "truth/pose.h5"]) == 0
    assert main(["-p", str(other), "evaluate", "measurements.h5", "truth/measurements.csv"]) == 0
    assert json.loads((other / "reports" / "metrics.json").read_text())["measurements"]["mape_mean"] < 1e-3


def test_build_ssm_errors(cow, tmp_path, capsys):
    project = tmp_path / "pig"
    shutil.copytree(cow, project, ignore=shutil.ignore_patterns("depth*", "dlc*"))
    shapes = project / "raw" / "population" / "shapes"
    one_line_error(capsys, ["-p", project, "build-ssm", str(shapes / "shape_000.ply"), str(shapes / "shape_001.ply")],
                   "2 registered meshes; a shape model needs at least 3")
    m = read_mesh(shapes / "shape_002.ply")
    from animrecon.io.mesh import write_mesh

    write_mesh(shapes / "shape_002.ply", m.vertices[:-1], m.faces[:10])
    one_line_error(capsys, ["-p", project, "build-ssm", "raw/population/shapes"], "shape_002.ply",
                   "a registered mesh has the template's 11239")
    one_line_error(capsys, ["-p", project, "build-ssm", "raw/population/poses", "--poses", "cloud.ply"],
                   "cloud.ply")
    assert not (project / "ssm.h5").exists()


def test_a_landmark_map_renames_a_detector_projects_keypoints(project, capsys):
    """A cattle DLC project's names (withers_h, ...) reach the PIG's landmarks through
    landmarks.map; a name the map misses is an error listing it, a landmark the template
    lacks a warning, null leaves a keypoint out."""
    from animrecon.fitting.points import HOOVES  # a hoof not seen comes from the floor contact
    from animrecon.io.keypoints3d import read_scan_keypoints

    names, xyz, conf = read_scan_keypoints(project / "scan_keypoints.h5")
    rows = ["name,x,y,z,confidence"] + [f"{n}_h,{p[0]},{p[1]},{p[2]},{c}" for n, p, c in zip(names, xyz, conf)
                                        if np.isfinite(p).all()]
    rows += ["girth_1,0,0,0,1", "ant_humerus,0,0,0,1"]
    (project / "dlc.csv").write_text("\n".join(rows) + "\n")
    mapping = {f"{n}_h": n for n in names}
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["landmarks"] = {"map": dict(mapping, girth_1=None)}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "fit", "--points", "cloud.ply", "-k", "dlc.csv", "-o", "x.h5"],
                   "landmarks.map", "names ant_humerus", "or to null")
    cfg["landmarks"]["map"]["ant_humerus"] = "humerus_front"
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "fit", "--points", "cloud.ply", "-k", "dlc.csv", "-o", "mapped.h5"]) == 0
    err = capsys.readouterr().err
    assert "landmarks.map.ant_humerus: 'humerus_front' is not a landmark of the template" in err
    fit = read_artifact(project / "mapped.h5", "animrecon.fit")
    found = {n for n, p in zip(names, xyz) if np.isfinite(p).all()}
    assert found <= set(fit.names("landmark_names")) and set(fit.names("landmark_names")) - found <= set(HOOVES)

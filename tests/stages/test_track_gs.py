"""animrecon track-gs on the tiny synth bee: from an initial pose off by a shift, the tracked
root coordinates come back towards the truth; the outputs (track.h5, .mot, PNGs); evaluate of a
track; and the error paths (an unknown coordinate, frames without masks, another template's pose)."""


import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact, write_artifact
from tests.helpers import imported_copy, one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)

QUICK = {"gaussians": 400, "ref_iters": 30, "track_iters": 15, "render_px": 64, "lr": 0.01, "overlay_frames": 1,
         "dofs": ["root_rx", "root_ry", "root_rz", "root_tx", "root_ty", "root_tz"]}
SHIFT = np.array([0.25, -0.2, 0.15])  # mm


@pytest.fixture(scope="module")
def base(tiny, tmp_path_factory):  # noqa: F811
    dst = imported_copy(tiny, tmp_path_factory.mktemp("track") / "proj", "track_gs", QUICK)
    truth = read_artifact(dst / "truth" / "pose.h5", "animrecon.pose")
    data = dict(truth.data) | {k: np.array(truth.names(k), dtype=object) for k in ("bone_names", "keypoint_names")}
    data["translation"] = truth["translation"] + np.where(np.arange(len(truth["theta"]))[:, None] > 0, SHIFT, 0)
    write_artifact(dst / "init.h5", "animrecon.pose", data, units=truth.units)
    return dst


@pytest.fixture
def project(base, tmp_path, monkeypatch):
    return project_copy(base, tmp_path / "proj", monkeypatch)


def test_track_gs_pulls_the_root_back(project):
    assert main(["-p", str(project), "track-gs", "--init", "init.h5", "--max-frames", "4"]) == 0
    tr = read_artifact(project / "track.h5", "animrecon.track")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    assert tr["q"].shape[0] == 4 and tr["tracked"].sum() == 6 and tr.names("dof_names")[:3] == ["root_rx", "root_ry", "root_rz"]
    err_init = np.linalg.norm(SHIFT)
    err = np.linalg.norm(tr["translation"][1:] - truth["translation"][1:4], axis=1)
    assert err.max() < 0.6 * err_init, err  # pixels pull the shifted root back
    np.testing.assert_allclose(tr["q_deg"][:, :3], np.degrees(tr["q"][:, :3]))
    np.testing.assert_allclose(tr["q_deg"][:, 3:6], tr["q"][:, 3:6])  # translations stay in mm
    assert tr["splats/means"].shape == (QUICK["gaussians"], 3) and np.allclose(tr["splats/weights"].sum(1), 1)
    mot = (project / "track.mot").read_text().splitlines()
    assert mot[1] == "version=1" and "inDegrees=yes" in mot and mot[6].split("\t")[:2] == ["time", "root_rx"]
    assert len(mot) == 7 + 4
    for name in ("track_reference.png", "track_angles.png", "track_overlay_0000.png"):
        assert (project / "reports" / name).exists(), name
    assert main(["-p", str(project), "evaluate", "track.h5", "truth/pose.h5", "-o", "m.json"]) == 0
    import json

    res = json.loads((project / "m.json").read_text())["track"]
    assert res["coordinates"] == 6 and res["per_coordinate"]["root_tx"]["unit"] == "world"


def test_track_gs_errors(project, tiny, capsys):  # noqa: F811
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["track_gs"]["dofs"] = ["root_rx", "wrist_x"]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "track-gs", "--init", "init.h5", "-o", "x.h5"],
                   "track_gs.dofs: 'wrist_x' is not a coordinate of the model")
    cfg["track_gs"]["dofs"] = QUICK["dofs"]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    masks = read_artifact(project / "masks.h5", "animrecon.masks")
    write_artifact(project / "masks.h5", "animrecon.masks", {"masks": masks["masks"][:, :3],
                   "camera_names": np.array(masks.names("camera_names"), dtype=object), "frames": masks["frames"][:3]},
                   units="px")
    one_line_error(capsys, ["-p", project, "track-gs", "--init", "init.h5", "-o", "x.h5"], "masks.h5",
                   "has no frame 3", "masks for every tracked frame")
    one_line_error(capsys, ["-p", project, "track-gs", "--init", "nowhere.h5", "-o", "x.h5"],
                   "nowhere.h5: file not found", "animrecon fit")
    cams = read_artifact(project / "cameras.h5", "animrecon.cameras")
    data = dict(cams.data) | {"names": np.array(cams.names("names"), dtype=object)}
    data["image_size"] = data["image_size"].copy()
    data["image_size"][1] *= 2  # the second camera claims twice the masks' size
    write_artifact(project / "cameras.h5", "animrecon.cameras", data, units=cams.units)
    one_line_error(capsys, ["-p", project, "track-gs", "--init", "init.h5", "--max-frames", "3", "-o", "x.h5"],
                   "masks.h5: masks are", f"image_size of {cams.names('names')[1]} is not")
    assert not (project / "x.h5").exists()


def test_part_masks_label_the_splats(project, capsys):
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["segment_import"] = {"labels": True, "part_map": ["1:head", "2:thorax", "3:abdomen", "4:antennae", "5:legs"]}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "segment-import", "truth/parts", "--out", "parts.h5", "--frames-out", "f2.h5"]) == 0
    assert main(["-p", str(project), "track-gs", "--init", "init.h5", "--max-frames", "2", "--parts", "parts.h5"]) == 0
    tr = read_artifact(project / "track.h5", "animrecon.track")
    labels = tr["splats/parts"]
    assert len(labels) == len(tr["splats/means"]) == QUICK["gaussians"] - tr.attrs["dropped"] and set(np.unique(labels)) <= {1, 2, 3, 4, 5}
    # the learnt labels agree with the template's part at each splat's nearest vertex
    from scipy.spatial import cKDTree

    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    from animrecon.io.template import read_template

    parts = read_template(project / "template.h5").part_labels.numpy()
    near = parts[cKDTree(truth["vertices"][0]).query(tr["splats/means"])[1]]
    assert (near == labels).mean() > 0.9
    # a label the template does not have
    p = read_artifact(project / "parts.h5", "animrecon.masks")
    bad = p["masks"].copy()
    bad[0, 0, 0, 0] = 9
    write_artifact(project / "parts.h5", "animrecon.masks", {"masks": bad, "camera_names": np.array(p.names("camera_names"), dtype=object),
                   "frames": p["frames"]}, units="px")
    one_line_error(capsys, ["-p", project, "track-gs", "--init", "init.h5", "--parts", "parts.h5", "-o", "y.h5"],
                   "parts.h5", "part label 9")
    assert not (project / "y.h5").exists()


def test_dofs_by_name_or_pattern():
    from animrecon.errors import AnimreconError
    from animrecon.fitting.track import tracked_index

    names = ["root_rx", "root_ry", "root_tx", "L1_coxa_x", "L1_coxa_z", "R1_coxa_x", "L1_tibia_y"]
    assert tracked_index(["L?_coxa_?", "root_rx"], names, "cfg").tolist() == [0, 3, 4]
    assert tracked_index([], names, "cfg").tolist() == list(range(7))
    with pytest.raises(AnimreconError, match="'*_femur_y' is not a coordinate"):
        tracked_index(["*_femur_y"], names, "cfg")


def test_frames_tracked_in_batches_and_a_gap_starts_afresh(project, capsys):
    """--init records frames 0, 1, 2, 8, 9 and track_gs.batch_frames is 2: frames 1 and 2 are
    one batch; frame 8 is not started from frame 2's result nor tied to it, but from --init's
    pose, and still tracked back towards the truth."""
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["track_gs"]["batch_frames"] = 2
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    init = read_artifact(project / "init.h5", "animrecon.pose")
    T = len(init["theta"])
    rows = np.array([0, 1, 2, 8, 9])
    data = {k: (v[rows] if getattr(v, "ndim", 0) and len(v) == T else v) for k, v in init.data.items()}
    data |= {k: np.array(init.names(k), dtype=object) for k in ("bone_names", "keypoint_names")}
    write_artifact(project / "gappy.h5", "animrecon.pose", {**data, "frames": rows}, units=init.units)
    assert main(["-p", str(project), "track-gs", "--init", "gappy.h5", "-o", "gappy_track.h5"]) == 0
    assert "1 gaps in the frame numbers" in capsys.readouterr().err
    tr = read_artifact(project / "gappy_track.h5", "animrecon.track")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    assert tr["frames"].tolist() == rows.tolist()
    err = np.linalg.norm(tr["translation"][1:] - truth["translation"][rows[1:]], axis=1)
    assert err.max() < 0.6 * np.linalg.norm(SHIFT), err
    assert tr["iterations"][1] == tr["iterations"][2]  # frames 1 and 2 were one batch


def test_track_gs_in_two_parts_merges_with_the_reference_splats_of_the_whole_run(project, capsys):
    p = str(project)
    assert main(["-p", p, "track-gs", "--init", "init.h5", "--out", "whole.h5"]) == 0
    for name, rng in (("t0.h5", "0:6"), ("t1.h5", "4:10")):  # the second part starts afresh from init's pose
        assert main(["-p", p, "track-gs", "--init", "init.h5", "--frame-range", rng, "--out", name]) == 0
    part = read_artifact(project / "t1.h5", "animrecon.track")
    assert part["frames"].tolist() == list(range(4, 10)) and part.attrs["reference_frame"] == 0
    assert main(["-p", p, "merge", "t0.h5", "t1.h5", "--out", "track.h5"]) == 0
    merged, whole = read_artifact(project / "track.h5"), read_artifact(project / "whole.h5")
    assert merged["q"].shape == whole["q"].shape and merged["frames"].tolist() == whole["frames"].tolist()
    np.testing.assert_array_equal(merged["splats/means"], whole["splats/means"])  # one reference fit
    np.testing.assert_array_equal(merged["q"][:5], whole["q"][:5])  # the first part's own frames: the whole run's
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    err = {k: np.linalg.norm(a["translation"][1:] - truth["translation"][1:], axis=1).max() for k, a in
           (("whole", whole), ("merged", merged))}
    assert err["merged"] < 0.6 * np.linalg.norm(SHIFT), err  # the fresh start pulls back too
    assert len((project / "track.mot").read_text().splitlines()) == 7 + 10
    assert main(["-p", p, "track-gs", "--init", "init.h5"]) == 0 and "up to date" in capsys.readouterr().err

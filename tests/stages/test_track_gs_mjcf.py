"""track-gs on an MJCF model: a three-joint arm (tests/data/arm_three_joints.xml) rendered
through its own visible geoms at known angles (the hard ray-cast renderer, an independent
reference); track-gs --model from an OpenSim .mot off by 5 degrees comes back towards the
truth, the forearm's turn about its long axis included; error paths."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.opensim import read_mot, write_mot
from tests.helpers import one_line_error

ARM = Path(__file__).resolve().parents[1] / "data" / "arm_three_joints.xml"
T = 4


def truth_q():
    t = np.arange(T)
    return np.stack([0.3 + 0.05 * t, 0.6 + 0.08 * t, 0.1 + 0.08 * t], 1)  # shoulder, elbow, pronation (rad)


def arm_scene(root: Path) -> Path:
    """The arm at truth_q() in 4 cameras (synth.mjcf_scene), init.mot 5 degrees off after
    frame 0, and a short track-gs schedule: what the test and bench_track_gs's part 4 track."""
    from animrecon.project import init_project
    from animrecon.synth.mjcf_scene import mjcf_views

    init_project(root)
    q = truth_q()
    mjcf_views(root, ARM, q)
    init = np.degrees(q) + np.where(np.arange(T)[:, None] > 0, 5.0, 0.0)  # off by 5 degrees after frame 0
    write_mot(root / "init.mot", init, ["shoulder", "elbow", "pronation"], 100.0)
    cfg = yaml.safe_load((root / "animrecon.yaml").read_text()) or {}
    cfg["track_gs"] = {"gaussians": 800, "ref_iters": 40, "track_iters": 30, "render_px": 80, "overlay_frames": 1}
    (root / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    return root


@pytest.fixture(scope="module")
def arm_project(tmp_path_factory):
    return arm_scene(tmp_path_factory.mktemp("arm") / "proj")


def test_mjcf_geoms_follow_mujoco(arm_project):
    import mujoco

    from animrecon.io.mjcf import load_mjcf
    from animrecon.models.rig import MJCFRig

    m = mujoco.MjModel.from_xml_path(str(ARM))
    d = mujoco.MjData(m)
    d.qpos[:] = [0.4, -0.7, 0.9]
    mujoco.mj_kinematics(m, d)
    rig = MJCFRig(load_mjcf(ARM))
    V, F, bone, colors = rig.surface(torch.as_tensor(d.qpos.copy()))
    assert set(np.unique(bone)) == {0, 1} and len(F) and colors.shape == V.shape
    # the sphere geom (the forearm's 4th) sits where MuJoCo puts it
    g = 4
    centre = V[np.isclose(colors, m.geom_rgba[g, :3]).all(1)].mean(0)
    np.testing.assert_allclose(centre, d.geom_xpos[g], atol=1e-6)
    # the transparent cylinder is no part of the skin
    assert not np.isclose(colors, 0).all(1).any()


@pytest.mark.slow  # 20-60 s; bench_track_gs.py part 4 runs it and prints its errors
def test_track_gs_follows_an_mjcf_arm(arm_project):
    root = arm_project
    assert main(["-p", str(root), "track-gs", "--model", str(ARM), "--init", "init.mot"]) == 0
    tr = read_artifact(root / "track.h5", "animrecon.track")
    assert tr.names("dof_names") == ["shoulder", "elbow", "pronation"] and tr.units == "m"
    assert tr["qpos"].shape == (T, 3) and tr.names("bone_names") == ["upper", "forearm"]
    err = np.degrees(np.abs(tr["q"][1:] - truth_q()[1:]))
    assert err.max() < 3.5, err  # from 5 degrees off, the forearm's long-axis turn included
    names, values, degrees = read_mot(root / "track.mot")
    assert names == ["shoulder", "elbow", "pronation"] and degrees
    np.testing.assert_allclose(values, tr["q_deg"], atol=1e-5)
    assert (root / "reports" / "track_overlay_0000.png").exists()
    # evaluate against the truth as an OpenSim .mot (as against an inverse-kinematics result)
    write_mot(root / "truth.mot", np.degrees(truth_q()), ["shoulder", "elbow", "pronation"], 100.0)
    assert main(["-p", str(root), "evaluate", "track.h5", "truth.mot", "-o", str(root / "m.json")]) == 0
    import json

    res = json.loads((root / "m.json").read_text())["track"]
    assert res["coordinates"] == 3 and res["rmse_deg_mean"] < 3.0
    np.testing.assert_allclose(res["per_coordinate"]["elbow"]["rmse"],
                               np.degrees(np.sqrt(np.mean((tr["q"][:, 1] - truth_q()[:, 1]) ** 2))), rtol=1e-4)


def test_mjcf_errors(arm_project, capsys):
    root = arm_project
    one_line_error(capsys, ["-p", root, "track-gs", "--model", str(ARM), "--init", "missing.mot", "-o", "x.h5"],
                   "missing.mot")
    (root / "bad.mot").write_text("not a motion file\n")
    one_line_error(capsys, ["-p", root, "track-gs", "--model", str(ARM), "--init", "bad.mot", "-o", "x.h5"],
                   "bad.mot", "endheader")
    write_mot(root / "other.mot", np.zeros((T, 1)), ["hip_flexion"], 100.0)
    one_line_error(capsys, ["-p", root, "track-gs", "--model", str(ARM), "--init", "other.mot", "-o", "x.h5"],
                   "other.mot", "no column names a joint")
    (root / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")
    one_line_error(capsys, ["-p", root, "track-gs", "--model", str(root / "broken.xml"), "--init", "init.mot",
                            "-o", "x.h5"], "broken.xml", "cannot parse as MJCF")
    cfg = yaml.safe_load((root / "animrecon.yaml").read_text())
    cfg["track_gs"]["dofs"] = ["elbow", "wrist"]
    (root / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", root, "track-gs", "--model", str(ARM), "--init", "init.mot", "-o", "x.h5"],
                   "track_gs.dofs: 'wrist' is not a coordinate")
    assert not (root / "x.h5").exists()
    one_line_error(capsys, ["-p", root, "evaluate", "masks.h5", "init.mot", "-o", "m2.json"],
                   "a .mot compares with a track artifact")


def test_the_myoarm_as_a_subject(tmp_path):
    # the named model: its bones as the skin, a .mot naming a few of its joints, couplings
    from animrecon.stages.track_gs import mjcf_subject

    write_mot(tmp_path / "ik.mot", np.array([[10.0, 80.0], [12.0, 85.0]]), ["shoulder_elv_r", "elbow_flexion_r"], 100.0)
    s = mjcf_subject("myoarm", tmp_path / "ik.mot", None, 0, {"pro_sup_r": ["elbow_flexion_r", 0.0, 0.5]}, "cpu")
    names = s.rig.dof_names
    assert "pro_sup_r" not in names  # now driven by the elbow
    np.testing.assert_allclose(np.degrees(s.q_init[:, names.index("elbow_flexion_r")].numpy()), [80.0, 85.0])
    assert len(s.vertices) > 10000 and s.vertex_parts.min() >= 1 and s.vertex_parts.max() < s.parts
    assert np.allclose(s.vertex_weights.sum(1), 1) and s.units == "m"

"""MJCF forward kinematics in torch against mujoco.mj_kinematics (float64, 1e-9): every joint
type on a small model, and the MyoArm (myo-sim) with its joint couplings; and the error paths."""

from pathlib import Path

import numpy as np
import pytest
import torch

from animrecon.errors import AnimreconError
from animrecon.io.mjcf import load_mjcf
from animrecon.models.mjcf import BALL, FREE

mujoco = pytest.importorskip("mujoco")
SMALL = Path(__file__).parents[1] / "data" / "kinematics_all_joints.xml"


def random_qpos(m, rng, sd=0.6):
    q = m.qpos0 + sd * rng.standard_normal(m.nq)
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == FREE:
            q[a + 3:a + 7] /= np.linalg.norm(q[a + 3:a + 7])
        if m.jnt_type[j] == BALL:
            q[a:a + 4] /= np.linalg.norm(q[a:a + 4])
    return q


def check_against_mujoco(model, m, trials=6):
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    qs = np.stack([random_qpos(m, rng) for _ in range(trials)])
    p, R = model.forward(torch.as_tensor(qs))  # batched
    for t, q in enumerate(qs):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(p[t].numpy(), d.xpos, atol=1e-9)
        np.testing.assert_allclose(R[t].numpy().reshape(-1, 9), d.xmat, atol=1e-9)


def test_every_joint_type_matches_mujoco():
    model = load_mjcf(SMALL)
    m = mujoco.MjModel.from_xml_path(str(SMALL))
    assert set(model.jnt_type.tolist()) == {0, 1, 2, 3}
    check_against_mujoco(model, m)
    # the equality h3 = poly(h2) drives h3: it is not a tracked coordinate
    assert model.dof_names == ["h1", "s1", "h2", "h4"]
    q = torch.tensor([0.1, 0.02, 0.4, -0.3], dtype=torch.float64, requires_grad=True)
    full = model.expand(q)
    h2 = model.jnt_qposadr[model.joint_names.index("h2")]
    d = full[h2] - model.qpos0[h2]  # h2 has ref 0.3 (degrees: MJCF's default angle unit)
    assert torch.isclose(full[model.jnt_qposadr[model.joint_names.index("h3")]], 0.1 + 0.5 * d + 0.2 * d * d)
    p, R = model.forward(full)
    (p.sum() + R.sum()).backward()
    assert torch.isfinite(q.grad).all() and (q.grad != 0).all()


def test_myoarm_matches_mujoco_with_its_couplings():
    myo_sim = pytest.importorskip("myo_sim")
    import warnings

    model = load_mjcf("myoarm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = myo_sim.load_model("myoarm")
    check_against_mujoco(model, m, trials=3)
    assert len(model.couplings) == 11 and "shoulder_elv_r" in model.dof_names
    assert "sternoclavicular_r2_r" not in model.dof_names  # follows shoulder elevation
    arm = model.select(["shoulder_elv_r", "elv_angle_r", "shoulder_rot_r", "elbow_flexion_r", "pro_sup_r",
                        "deviation_r", "flexion_r"])
    assert len(arm.dof_names) == 7 and arm.limits().shape == (7, 2)
    full = arm.expand(torch.zeros(7, dtype=torch.float64))
    np.testing.assert_allclose(full.numpy()[arm.jnt_qposadr[arm.tracked]], 0)
    coupled = arm.select([n for n in arm.dof_names if n != "pro_sup_r"],
                         couple={"pro_sup_r": ["elbow_flexion_r", 0.0, 0.5]})
    q = torch.full((6,), 0.2, dtype=torch.float64)
    full = coupled.expand(q).numpy()
    adr = {n: coupled.jnt_qposadr[coupled.joint_names.index(n)] for n in ("pro_sup_r", "elbow_flexion_r")}
    assert full[adr["pro_sup_r"]] == pytest.approx(0.5 * 0.2)
    with pytest.raises(AnimreconError, match="'pro_sup_r' is driven by an equality"):
        arm.select(arm.dof_names, couple={"pro_sup_r": ["elbow_flexion_r", 0.0, 0.5]})


def test_mjcf_errors(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='spiral'/></body></worldbody></mujoco>")
    with pytest.raises(AnimreconError, match="bad.xml: cannot parse as MJCF"):
        load_mjcf(bad)
    with pytest.raises(AnimreconError, match="file not found"):
        load_mjcf(tmp_path / "none.xml")
    model = load_mjcf(SMALL)
    with pytest.raises(AnimreconError, match="joint 'wrist' is not in the model"):
        model.select(["h1", "wrist"])
    with pytest.raises(AnimreconError, match="joint 'h3' is driven by an equality"):
        model.select(["h3"])
    with pytest.raises(AnimreconError, match="coupling names joint 'elbow', which the model lacks"):
        model.select(None, couple={"elbow": ["h1", 0.0, 1.0]})

import numpy as np
import torch
import trimesh

from animrecon.synth.bee import build_bee
from animrecon.synth.motion import bee_motion, squash_into_limits


def test_bee_anatomy():
    t = build_bee()
    assert 40 <= t.num_bones <= 70 and 2000 <= t.num_vertices <= 5000
    assert len(t.keypoint_names) == 41
    mesh = trimesh.Trimesh(t.vertices.numpy(), t.faces.numpy(), process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert all(c.volume > 0 for c in mesh.split(only_watertight=False))  # every tube faces outwards
    names = t.bone_names
    for leg in ("L1", "L2", "L3", "R1", "R2", "R3"):
        for seg in ("coxa", "trochanter", "femur", "tibia", "basitarsus", "tarsus"):
            assert f"{leg}_{seg}" in names
    assert names[0] == "thorax" and t.parents[0] == -1


def test_bee_symmetry():
    t = build_bee()
    V = t.vertices.numpy()
    m = t.mirror.numpy()
    np.testing.assert_array_equal(m[m], np.arange(len(m)))
    np.testing.assert_allclose(V[m] * [1, -1, 1], V, atol=1e-9)
    A = t.rest_transforms.numpy()
    S = np.diag([1.0, -1, 1])
    for left, right in t.bone_pairs.tolist():
        np.testing.assert_allclose(A[right, :3, 3], S @ A[left, :3, 3], atol=1e-12)
        np.testing.assert_allclose(A[right, :3, :3], S @ A[left, :3, :3] @ S, atol=1e-12)
    # a mirrored pose (-a, b, -c) on the right gives the mirrored mesh
    g = torch.Generator().manual_seed(0)
    p = t.rest_params()
    theta = 0.3 * torch.randn(t.num_bones, 3, generator=g, dtype=torch.float64)
    theta[0] = 0
    mirrored = theta.clone()
    for left, right in t.bone_pairs.tolist():
        mirrored[right] = theta[left] * torch.tensor([-1.0, 1, -1], dtype=torch.float64)
        mirrored[left] = theta[right] * torch.tensor([-1.0, 1, -1], dtype=torch.float64)
    for b in range(t.num_bones):  # midline bones mirror onto themselves
        if b not in t.bone_pairs.flatten().tolist():
            mirrored[b] = theta[b] * torch.tensor([-1.0, 1, -1], dtype=torch.float64)
    p.theta = theta
    a = t(p).vertices.numpy()
    p.theta = mirrored
    b = t(p).vertices.numpy()
    np.testing.assert_allclose(b[m] * [1, -1, 1], a, atol=1e-9)


def test_bee_weights_are_smooth_and_normalised():
    t = build_bee()
    W = t.weights.to_dense().numpy()
    np.testing.assert_allclose(W.sum(1), 1, atol=1e-12)
    blended = ((W > 0.05) & (W < 0.95)).any(1).mean()
    assert 0.05 < blended < 0.6  # vertices near joints blend, the rest follow one bone
    assert (W > 0).sum(1).max() <= 3


def test_keypoints_sit_at_joints():
    t = build_bee()
    kp = t(t.rest_params()).keypoints.numpy()
    J = t.rest_transforms[:, :3, 3].numpy()
    names = t.keypoint_names
    idx = {n: i for i, n in enumerate(t.bone_names)}
    np.testing.assert_allclose(kp[names.index("L2_FTi")], J[idx["L2_tibia"]], atol=1e-9)
    np.testing.assert_allclose(kp[names.index("R1_TiTa")], J[idx["R1_basitarsus"]], atol=1e-9)


def test_motion_is_smooth_and_inside_limits():
    t = build_bee()
    m = bee_motion(t, 200, 200.0, np.random.default_rng(3))
    lim = t.joint_limits.numpy()
    assert (m.theta >= lim[..., 0] - 1e-12).all() and (m.theta <= lim[..., 1] + 1e-12).all()
    locked = t.locked_axes.numpy()
    assert np.abs(m.theta[:, locked]).max() == 0
    assert np.abs(np.diff(m.theta, 2, axis=0)).max() < 0.5  # rad / frame^2 at 200 FPS, fast bursts included
    calm = bee_motion(t, 200, 200.0, np.random.default_rng(3), bursts=0)
    assert np.abs(np.diff(calm.theta, 2, axis=0)).max() < 0.05  # the gait alone is smooth
    assert np.abs(np.diff(m.theta, axis=0)).max() > 1e-3  # it moves
    step = np.linalg.norm(np.diff(m.translation, axis=0), axis=1)
    assert step.max() < 0.5  # mm per frame: smooth walking
    idx = {n: i for i, n in enumerate(t.bone_names)}
    a, b = (m.theta[:, idx[f"{leg}_coxa"], 2] for leg in ("L1", "L2"))
    assert np.corrcoef(a, b)[0, 1] < -0.8  # tripods in anti-phase


def test_squash_into_limits():
    lim = np.array([[[-1.0, 2.0]]])
    x = np.array([[[-100.0]], [[0.5]], [[100.0]]])[..., 0]
    y = squash_into_limits(x, lim)
    assert y.min() >= -1 and y.max() <= 2 and abs(y[1, 0] - 0.5) < 1e-12

"""glTF export: the skin and animation evaluated by an independent numpy reader match
Template.forward; the Khronos validator accepts the file; import gives the template back."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from animrecon.io.gltf import Keypoints, Motion, axes, influences, read_gltf_template, write_gltf
from animrecon.models.template import PoseParams
from tests.io import gltf_reference as ref

VALIDATOR = Path(__file__).resolve().parents[2] / ".venv" / "node" / "node_modules" / "gltf-validator"


def _bee():
    from animrecon.synth.bee import build_bee

    t = build_bee()
    return type(t)(**{**{f: getattr(t, f) for f in t.__dataclass_fields__ if not f.startswith("_")},
                      "vertices": t.vertices.double(), "rest_transforms": t.rest_transforms.double(),
                      "weights": t.weights.double(), "vertex_colors": t.vertex_colors.double()})


def _motion(template, T: int, seed: int = 0) -> Motion:
    g = np.random.default_rng(seed)
    B = template.num_bones
    size = float(np.ptp(template.vertices.numpy(), 0).max())
    theta = g.normal(0, 0.35, (T, B, 3)) * template.free_axes.numpy()
    return Motion(np.arange(T) / 25.0 + 0.2, theta, g.normal(0, 0.8, (T, 3)), g.normal(0, size, (T, 3)) + 3 * size,
                  g.uniform(0.85, 1.2, (B, 3)), g.uniform(0.9, 1.1, 3))


def _forward(template, m: Motion) -> np.ndarray:
    f = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return template(PoseParams(f(m.theta), f(m.beta), f(m.scale), f(m.rotation), f(m.translation))).vertices.numpy()


@pytest.mark.parametrize("which", ["pig", "bee"])
@pytest.mark.parametrize("up", ["z", "-y"])
def test_skin_and_animation_match_forward(which, up, pig, tmp_path):
    template = pig if which == "pig" else _bee()
    m = _motion(template, 4)
    path = tmp_path / "out.glb"
    write_gltf(path, template, m, up=up)
    P, sigma = axes(up, template.units)
    want = sigma * _forward(template, m) @ P.T  # glTF's axes and metres
    extent = np.ptp(want.reshape(-1, 3), 0).max()
    for t in range(len(m.times)):
        got = ref.posed_vertices(path, t)
        assert np.abs(got - want[t]).max() / extent < 1e-5, f"frame {t}"
    doc, _ = ref.load(path)
    times = ref.read(doc, _, doc["animations"][0]["samplers"][0]["input"])[:, 0]
    assert np.allclose(times, m.times)


def test_rest_pose_without_motion_is_the_template(pig, tmp_path):
    path = tmp_path / "pig.gltf"
    write_gltf(path, pig, binary=False)
    P, sigma = axes("z", "m")
    assert np.abs(ref.posed_vertices(path, None) - pig.vertices.numpy() @ P.T).max() < 1e-6


def test_keypoint_nodes_follow_the_points(tmp_path):
    pts = np.random.default_rng(1).normal(0, 5, (6, 3, 3))
    pts[2, 1] = np.nan
    path = tmp_path / "k.glb"
    write_gltf(path, None, None, Keypoints(["nose", "tail", "paw"], np.arange(6) / 10, pts), units="mm")
    P, sigma = axes("z", "mm")
    assert sigma == 1e-3
    np.testing.assert_allclose(ref.node_positions(path, ["nose"], 4)[0], sigma * P @ pts[4, 0], rtol=1e-6)
    doc, blob = ref.load(path)
    tail = next(ch for ch in doc["animations"][0]["channels"] if doc["nodes"][ch["target"]["node"]]["name"] == "tail")
    assert ref.read(doc, blob, doc["animations"][0]["samplers"][tail["sampler"]]["input"]).shape[0] == 5  # the NaN left out


def test_axes_take_up_to_y():
    for up in ("x", "y", "z", "-x", "-y", "-z"):
        P, _ = axes(up, "m")
        u = np.zeros(3)
        u["xyz".index(up[-1])] = -1 if up[0] == "-" else 1
        assert np.allclose(P @ u, [0, 1, 0]) and np.isclose(np.linalg.det(P), 1) and np.allclose(P @ P.T, np.eye(3))


def test_influences_keep_all_or_prune_and_renormalise(pig):
    J, W, pruned = influences(pig.weights, None)
    dense = pig.weights.to_dense().numpy()
    assert J.shape[1] % 4 == 0 and pruned == 0
    rebuilt = np.zeros_like(dense)
    np.add.at(rebuilt, (np.repeat(np.arange(len(J)), J.shape[1]), J.ravel()), W.ravel())
    np.testing.assert_allclose(rebuilt, dense / dense.sum(1, keepdims=True), atol=1e-12)
    J4, W4, pruned4 = influences(pig.weights, 4)
    assert J4.shape[1] == 4 and pruned4 == int(((dense > 0).sum(1) > 4).sum()) > 0
    np.testing.assert_allclose(W4.sum(1), 1)
    top = np.sort(dense, 1)[:, ::-1][:, :4]
    np.testing.assert_allclose(np.sort(W4, 1)[:, ::-1], top / top.sum(1, keepdims=True), atol=1e-12)


def _validate(path: Path) -> dict:
    script = ("const v = require(process.argv[1]); const fs = require('fs');"
              "v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[2])), {maxIssues: 20})"
              ".then(r => console.log(JSON.stringify(r.issues)));")
    out = subprocess.run(["node", "-e", script, str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed (the Khronos validator runs under it)")
@pytest.mark.skipif(not VALIDATOR.exists(), reason="gltf-validator not installed: npm install --prefix .venv/node gltf-validator")
@pytest.mark.parametrize("which", ["pig", "bee"])
def test_khronos_validator_finds_no_error(which, pig, tmp_path):
    template = pig if which == "pig" else _bee()
    kp = Keypoints(list(template.keypoint_names), np.arange(3) / 25.0 + 0.2, np.ones((3, len(template.keypoint_names), 3)))
    for name, binary in (("a.glb", True), ("a.gltf", False)):
        write_gltf(tmp_path / name, template, _motion(template, 3), kp, binary=binary)
    write_gltf(tmp_path / "rest.glb", template)  # no animation
    write_gltf(tmp_path / "points.glb", None, None, kp, units=template.units)  # keypoints only
    for name in ("a.glb", "a.gltf", "rest.glb", "points.glb"):
        issues = _validate(tmp_path / name)
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (name, issues["messages"])


@pytest.mark.parametrize("which", ["pig", "bee"])
def test_import_gives_the_template_back(which, pig, tmp_path):
    template = pig if which == "pig" else _bee()
    path = tmp_path / "t.glb"
    write_gltf(path, template, _motion(template, 2), up="z")
    back = read_gltf_template(path)
    np.testing.assert_allclose(back.vertices.numpy(), template.vertices.numpy(), atol=1e-6 * np.ptp(template.vertices.numpy()))
    assert torch.equal(back.faces, template.faces) and back.bone_names == template.bone_names
    assert torch.equal(back.parents, template.parents) and back.units == template.units
    np.testing.assert_allclose(back.rest_transforms.numpy(), template.rest_transforms.numpy(), atol=1e-5)
    dense = template.weights.to_dense().numpy()
    np.testing.assert_allclose(back.weights.to_dense().numpy(), dense / dense.sum(1, keepdims=True), atol=1e-6)
    for name in ("joint_limits", "locked_axes", "bone_pairs", "mirror", "part_labels"):
        assert torch.equal(getattr(back, name).to(getattr(template, name).dtype), getattr(template, name)), name
    assert back.part_names == template.part_names and back.keypoint_names == template.keypoint_names
    np.testing.assert_allclose(back.keypoint_map.to_dense().numpy(), template.keypoint_map.to_dense().numpy(), atol=1e-6)
    np.testing.assert_allclose(back.vertex_colors.numpy(), template.vertex_colors.numpy(), atol=1e-6)


def test_import_a_pruned_export_keeps_the_strongest_weights(pig, tmp_path):
    write_gltf(tmp_path / "p.glb", pig, max_influences=4)
    back = read_gltf_template(tmp_path / "p.glb").weights.to_dense().numpy()
    assert ((back > 0).sum(1) <= 4).all()
    _, W4, _ = influences(pig.weights, 4)
    np.testing.assert_allclose(np.sort(back, 1)[:, ::-1][:, :4], np.sort(W4, 1)[:, ::-1], atol=1e-6)


def test_foreign_gltf_without_our_extras_imports_with_defaults(pig, tmp_path):
    """A skinned glTF from elsewhere (here ours with the extras and custom attributes
    stripped, y-up metres): bones, weights and rest mesh come in, the rest from defaults."""
    path = tmp_path / "t.gltf"
    write_gltf(path, pig, binary=False)
    doc = json.loads(path.read_text())
    doc["skins"][0].pop("extras")
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    attrs.pop("_PART"), attrs.pop("_MIRROR")
    foreign = tmp_path / "foreign.gltf"
    foreign.write_text(json.dumps(doc))
    back = read_gltf_template(foreign)
    np.testing.assert_allclose(back.vertices.numpy(), pig.vertices.numpy(), atol=1e-6)
    assert back.bone_names == pig.bone_names and back.keypoint_names == [] and back.units == "m"
    assert torch.equal(back.mirror, torch.arange(pig.num_vertices))
    assert len(back.bone_pairs) == len(pig.bone_pairs)  # paired by their L/R names


@pytest.mark.parametrize("bad, needle", [
    (lambda d: d.pop("skins"), "no skin"),
    (lambda d: d["skins"].append(dict(d["skins"][0])), "2 skins"),
    (lambda d: d["meshes"][0]["primitives"][0].update(mode=1), "triangles"),
    (lambda d: d["meshes"][0]["primitives"][0]["attributes"].pop("WEIGHTS_0"), "WEIGHTS_0"),
    (lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=999), "accessor 999"),
    (lambda d: d["accessors"][0].update(bufferView=None), "accessors\\[0\\]"),
    (lambda d: d["skins"][0]["joints"].append(10 ** 6), "joints"),
    (lambda d: d["bufferViews"][0].update(byteOffset=10 ** 9), "past the end"),
])
def test_bad_gltf_files_give_one_line_errors(bad, needle, pig, tmp_path):
    from animrecon.errors import AnimreconError

    path = tmp_path / "t.gltf"
    write_gltf(path, pig, binary=False)
    doc = json.loads(path.read_text())
    bad(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(AnimreconError, match=needle):
        read_gltf_template(path)
    (tmp_path / "junk.glb").write_bytes(b"glTF" + os.urandom(40))
    with pytest.raises(AnimreconError, match="junk.glb"):
        read_gltf_template(tmp_path / "junk.glb")

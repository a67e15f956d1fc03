"""build-template on a small synthetic scan (a two-segment capsule) and from meshes: the
template is closed, weighted, keyed and usable; the error paths are one-line errors."""

import numpy as np
import pytest
import trimesh
import yaml

from animrecon.cli import main
from animrecon.io.template import read_template
from tests.helpers import one_line_error

SPEC = {
    "units": "mm",
    "bones": [
        {"name": "body", "head": [0.0, 0, 0], "tail": [4.0, 0, 0], "limits_deg": [[-10, 10], [-10, 10], [-10, 10]]},
        {"name": "tail", "parent": "body", "head": [4.0, 0, 0], "tail": [8.0, 0, 0], "locked": [True, False, False]},
    ],
    "keypoints": {"front": [-1.5, 0, 0], "back": [9.5, 0, 0], "top": [4.0, 0, 1.5]},
}


@pytest.fixture
def scan(tmp_path, monkeypatch):
    """A capsule from x = -1.5 to 9.5 (radius 1.5 mm) at 0.25 mm voxels, with noise."""
    voxel = 0.25
    origin = np.array([-3.0, -3.0, -3.0])
    z, y, x = np.mgrid[0:25, 0:25, 0:60] * voxel
    x, y, z = x + origin[0], y + origin[1], z + origin[2]
    d = np.sqrt(y ** 2 + z ** 2 + np.maximum(0, np.maximum(-x, x - 8.0)) ** 2)
    vol = np.where(d < 1.5, 1000.0, 100.0) + np.random.default_rng(0).normal(0, 20, d.shape)
    np.save(tmp_path / "scan.npy", vol.astype(np.float32))
    (tmp_path / "scan.json").write_text(f'{{"voxel_size": {voxel}, "origin_xyz": {origin.tolist()}}}')
    (tmp_path / "skeleton.yaml").write_text(yaml.safe_dump(SPEC))
    monkeypatch.chdir(tmp_path)  # paths given on the command line are the current directory's
    return tmp_path


def test_from_a_volume(scan, capsys):
    assert main(["-p", str(scan), "build-template", "scan.npy", "-s", "skeleton.yaml", "-o", "capsule.h5"]) == 0
    t = read_template(scan / "capsule.h5")
    m = trimesh.Trimesh(t.vertices.numpy(), t.faces.numpy(), process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert (np.degrees(m.face_angles.min(1)) < 20).mean() < 0.02  # remeshed: well-shaped triangles
    np.testing.assert_allclose(m.volume, np.pi * 1.5 ** 2 * 8 + 4 / 3 * np.pi * 1.5 ** 3, rtol=0.08)
    W = t.weights.to_dense().numpy()
    np.testing.assert_allclose(W.sum(1), 1, atol=1e-6)
    x = t.vertices[:, 0].numpy()
    assert W[x < 1, 0].mean() > 0.95 and W[x > 7, 1].mean() > 0.95  # each end follows its own bone
    mid = np.abs(x - 4) < 0.5
    assert 0.2 < W[mid, 1].mean() < 0.8  # and the joint blends
    kp = t(t.rest_params()).keypoints.numpy()
    np.testing.assert_allclose(kp, np.array([SPEC["keypoints"][n] for n in t.keypoint_names]), atol=0.25)
    assert t.locked_axes[1, 0] and np.allclose(np.rad2deg(t.joint_limits[0].numpy()), 10 * np.array([[-1, 1]] * 3))
    for png in ("capsule_histogram.png", "capsule_skeleton.png", "capsule_weights.png"):
        assert (scan / "reports" / png).exists()
    # the template exports back to a spec that builds the same skeleton
    assert main(["-p", str(scan), "export-skeleton", "capsule.h5", "-o", "again.yaml"]) == 0
    again = yaml.safe_load((scan / "again.yaml").read_text())
    assert [b["name"] for b in again["bones"]] == ["body", "tail"] and set(again["keypoints"]) == set(SPEC["keypoints"])


def test_from_a_mesh_and_an_open_mesh(scan, capsys):
    capsule = trimesh.creation.capsule(height=8.0, radius=1.5, count=[16, 16])
    capsule.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    capsule.apply_translation([4.0, 0, 0])
    capsule.export(scan / "capsule.ply")
    assert main(["-p", str(scan), "build-template", "capsule.ply", "--from-mesh", "-s", "skeleton.yaml",
                 "-o", "m.h5"]) == 0
    assert len(read_template(scan / "m.h5").vertices) == len(capsule.vertices)  # meshes are not decimated
    opened = trimesh.Trimesh(capsule.vertices, capsule.faces[:-6], process=False)
    opened.export(scan / "open.ply")
    one_line_error(capsys, ["-p", scan, "build-template", "open.ply", "--from-mesh", "-s", "skeleton.yaml", "-o", "o.h5"],
                   "open.ply", "not watertight", "open edges")
    assert not (scan / "o.h5").exists()


def test_bone_outside_and_keypoint_far(scan, capsys):
    spec = yaml.safe_load(yaml.safe_dump(SPEC))
    spec["bones"][1]["head"] = [4.0, 0, 6.0]
    (scan / "outside.yaml").write_text(yaml.safe_dump(spec))
    one_line_error(capsys, ["-p", scan, "build-template", "scan.npy", "-s", "outside.yaml", "-o", "x.h5"],
                   "outside.yaml", "bone 'tail' head lies outside the surface")
    spec = yaml.safe_load(yaml.safe_dump(SPEC))
    spec["keypoints"]["far"] = [4.0, 5.0, 0]
    (scan / "far.yaml").write_text(yaml.safe_dump(spec))
    one_line_error(capsys, ["-p", scan, "build-template", "scan.npy", "-s", "far.yaml", "-o", "x.h5"],
                   "far.yaml", "keypoint 'far' lies", "from the mesh")
    assert not (scan / "x.h5").exists()


def test_bad_specs(scan, capsys):
    for change, needle in ((lambda s: s["bones"][1].update(parent="wing"), "'wing' is not a bone listed before"),
                           (lambda s: s["bones"][0].update(colour=1), "unknown key 'colour'"),
                           (lambda s: s["bones"][0].update(head=[0, 0]), "bones[0].head: expected a list of 3"),
                           (lambda s: s.update(pairs=[["body", "leg"]]), "pairs[0]"),
                           (lambda s: s["bones"][1].update(tail="nose"), "'nose' is not one of the keypoints")):
        spec = yaml.safe_load(yaml.safe_dump(SPEC))
        change(spec)
        (scan / "bad.yaml").write_text(yaml.safe_dump(spec))
        one_line_error(capsys, ["-p", scan, "build-template", "scan.npy", "-s", "bad.yaml"], "bad.yaml", needle)


def test_helper_bones_move_no_skin(scan):
    spec = yaml.safe_load(yaml.safe_dump(SPEC))
    spec["bones"].append({"name": "eye", "parent": "tail", "head": [8.0, 0, 0.5], "tail": "back", "deform": False})
    (scan / "helper.yaml").write_text(yaml.safe_dump(spec))
    assert main(["-p", str(scan), "build-template", "scan.npy", "-s", "helper.yaml", "-o", "h.h5"]) == 0
    W = read_template(scan / "h.h5").weights.to_dense().numpy()
    assert W[:, 2].max() == 0 and W[:, :2].sum(1).min() > 0.999


@pytest.mark.parametrize("creature", ["bee", "pig"])
def test_a_templates_own_skeleton_rebuilds_it(creature, tmp_path, monkeypatch, capsys, request):
    """export-skeleton, then build-template --from-mesh template.ply -s that spec: the same
    bones, joints, frames and keypoints on the same surface. The bee is several closed parts
    (body, antennae, legs: none may be dropped as an island); the PIG's mesh has 32 open edges
    (small holes, closed with a note)."""
    from animrecon.io.template import write_template

    if creature == "bee":
        from animrecon.synth.bee import build_bee

        source = build_bee()
    else:
        source = request.getfixturevalue("pig")
    monkeypatch.chdir(tmp_path)
    write_template(tmp_path / "template.h5", source)
    assert main(["-q", "export-skeleton"]) == 0
    assert main(["build-template", "--from-mesh", "template.ply", "-s", "skeleton.yaml", "-o", "rebuilt.h5"]) == 0
    err = capsys.readouterr().err
    assert ("closed its small holes" in err) == (creature == "pig")
    rebuilt = read_template(tmp_path / "rebuilt.h5")
    assert rebuilt.bone_names == source.bone_names and rebuilt.keypoint_names == source.keypoint_names
    assert rebuilt.parents.tolist() == source.parents.tolist()
    np.testing.assert_allclose(rebuilt.rest_transforms.numpy(), source.rest_transforms.double().numpy(), atol=1e-5)
    assert len(rebuilt.vertices) == len(source.vertices)
    size = float(np.ptp(source.vertices.numpy(), 0).max())
    kp = lambda t: (t.keypoint_map.to_dense().double() @ t.vertices.double()).numpy()  # noqa: E731
    assert np.abs(kp(rebuilt) - kp(source)).max() < 5e-3 * size  # interior keypoints bound across the body (most to 1e-7)


@pytest.mark.parametrize("kind", ["constant", "noise"])
def test_a_volume_without_contrast_is_an_error(kind, scan, capsys):
    """A blank scan (constant, or noise about one value) has no body to segment: an error, not
    a box-shaped template."""
    shape = np.load(scan / "scan.npy").shape
    vol = np.full(shape, 100.0) + (np.random.default_rng(1).normal(0, 20, shape) if kind == "noise" else 0)
    np.save(scan / "scan.npy", vol.astype(np.float32))
    one_line_error(capsys, ["-p", scan, "build-template", "scan.npy", "-s", "skeleton.yaml", "-o", "x.h5"],
                   "scan.npy", "no contrast")
    assert not (scan / "x.h5").exists()

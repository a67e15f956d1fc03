import numpy as np
import pytest
import torch

from animrecon.errors import AnimreconError
from animrecon.io.pig import load_pig, pair_bones_by_name
from animrecon.io.registry import TEMPLATE_FORMATS


def test_counts(pig):
    assert pig.num_vertices == 11239 and pig.num_bones == 62
    assert pig.faces.shape == (22446, 3)
    assert len(pig.keypoint_names) == 62
    assert pig.part_names[0] == "NOT_BODY" and len(pig.part_names) == 10


def test_weights_and_regressor_normalised(pig, pig_dir):
    np.testing.assert_allclose(torch.sparse.sum(pig.weights, 1).to_dense().numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(torch.sparse.sum(pig.keypoint_map, 1).to_dense().numpy(), 1.0, atol=1e-12)
    raw = np.loadtxt(pig_dir / "skinning_weights.txt")
    dense = np.zeros((11239, 62))
    dense[raw[:, 1].astype(int), raw[:, 0].astype(int)] = raw[:, 2]
    dense /= dense.sum(1, keepdims=True)
    np.testing.assert_allclose(pig.weights.to_dense().numpy(), dense, atol=1e-12)  # nothing pruned


def test_bilateral_pairs_mirror_each_other(pig):
    J = pig.rest_transforms[:, :3, 3].numpy()
    pairs = pig.bone_pairs.numpy()
    assert len(pairs) == 22
    np.testing.assert_allclose(J[pairs[:, 0]] * [1, -1, 1], J[pairs[:, 1]], atol=1e-6)
    assert (J[pairs[:, 0], 1] > 0).all()  # left is +y
    names = pig.bone_names
    assert all(names[left].replace("L", "R", 1) == names[right] for left, right in pairs)


def test_mirror_map(pig):
    m = pig.mirror.numpy()
    np.testing.assert_array_equal(m[m], np.arange(len(m)))
    v = pig.vertices.numpy()
    np.testing.assert_allclose(v[m] * [1, -1, 1], v, atol=1e-6)


def test_pair_bones_by_name():
    assert pair_bones_by_name(["root", "L_arm", "R_arm", "LF_x", "RF_x", "L_only"]) == [(1, 2), (3, 4)]


def test_registry_detects_pig(pig_dir):
    assert TEMPLATE_FORMATS.resolve(pig_dir).name == "pig-txt"


def test_missing_file_is_named(pig_dir, tmp_path):
    import shutil

    broken = tmp_path / "pig"
    shutil.copytree(pig_dir, broken, ignore=shutil.ignore_patterns("*.jpg", "*.obj"))
    (broken / "sym.txt").unlink()
    with pytest.raises(AnimreconError, match=r"not a known template format"):
        TEMPLATE_FORMATS.resolve(broken)
    with pytest.raises(AnimreconError, match=r"sym\.txt: missing"):
        load_pig(broken)


def test_bad_rows_are_named(pig_dir, tmp_path):
    import shutil

    broken = tmp_path / "pig"
    shutil.copytree(pig_dir, broken, ignore=shutil.ignore_patterns("*.jpg", "*.obj"))
    (broken / "parents.txt").write_text("-1\n0\n")
    with pytest.raises(AnimreconError, match=r"parents\.txt: 2 entries, expected 62"):
        load_pig(broken)

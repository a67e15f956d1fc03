import numpy as np
import pytest
import torch

from animrecon.errors import ArtifactError
from animrecon.io.mesh import read_mesh
from animrecon.io.template import read_template


def test_template_round_trip(pig, pig_h5):
    t = read_template(pig_h5, dtype=torch.float64)
    np.testing.assert_array_equal(t.vertices.numpy(), pig.vertices.numpy())
    np.testing.assert_array_equal(t.faces.numpy(), pig.faces.numpy())
    assert t.bone_names == pig.bone_names and t.keypoint_names == pig.keypoint_names
    np.testing.assert_allclose(t.weights.to_dense().numpy(), pig.weights.to_dense().numpy())
    np.testing.assert_allclose(t.keypoint_map.to_dense().numpy(), pig.keypoint_map.to_dense().numpy())
    np.testing.assert_array_equal(t.bone_pairs.numpy(), pig.bone_pairs.numpy())
    assert t.part_names == pig.part_names and t.units == "m"
    g = torch.Generator().manual_seed(0)
    p = t.rest_params()
    p.theta = 0.3 * torch.randn(t.num_bones, 3, generator=g, dtype=torch.float64)
    np.testing.assert_allclose(t(p).vertices.numpy(), pig(p).vertices.numpy(), atol=1e-12)
    mesh = read_mesh(pig_h5.with_suffix(".ply"))
    np.testing.assert_allclose(mesh.vertices, pig.vertices.numpy(), atol=1e-6)
    assert len(mesh.faces) == len(pig.faces)


def test_template_float32(pig_h5):
    t = read_template(pig_h5)
    assert t.vertices.dtype == torch.float32 and t.weights.dtype == torch.float32


def test_template_bad_indices(pig_h5, tmp_path):
    import shutil

    import h5py

    bad = tmp_path / "bad.h5"
    shutil.copy(pig_h5, bad)
    with h5py.File(bad, "a") as f:
        f["skin/bone"][0] = 99
    with pytest.raises(ArtifactError, match=r"bad\.h5: dataset 'skin/bone' has indices outside \[0, 62\)"):
        read_template(bad)


def test_template_nan(pig_h5, tmp_path):
    import shutil

    import h5py

    bad = tmp_path / "nan.h5"
    shutil.copy(pig_h5, bad)
    with h5py.File(bad, "a") as f:
        f["vertices"][3, 1] = np.nan
    with pytest.raises(ArtifactError, match=r"nan\.h5: dataset 'vertices' holds NaN"):
        read_template(bad)

import numpy as np
import pytest

from animrecon.errors import ArtifactError
from animrecon.io.mesh import describe_ply, read_mesh, read_point_cloud, write_mesh, write_point_cloud

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_mesh_round_trip(tmp_path, suffix):
    path = write_mesh(tmp_path / f"m{suffix}", V, F, np.full((4, 3), 0.5))
    m = read_mesh(path)
    assert len(m.faces) == 4
    assert m.is_watertight
    np.testing.assert_allclose(np.sort(m.vertices, axis=0), np.sort(V, axis=0), atol=1e-6)


def test_point_cloud_round_trip(tmp_path):
    pts = np.random.default_rng(0).normal(size=(100, 3))
    write_point_cloud(tmp_path / "c.ply", pts, normals=pts / np.linalg.norm(pts, axis=1, keepdims=True))
    np.testing.assert_allclose(np.asarray(read_point_cloud(tmp_path / "c.ply").points), pts, atol=1e-12)
    info = describe_ply(tmp_path / "c.ply")
    assert info["elements"][0]["count"] == 100


def test_describe_mesh(tmp_path):
    info = describe_ply(write_mesh(tmp_path / "m.ply", V, F))
    assert [e["name"] for e in info["elements"]] == ["vertex", "face"]
    assert info["watertight"]


def test_errors(tmp_path):
    with pytest.raises(ArtifactError, match="unsupported mesh format"):
        write_mesh(tmp_path / "m.xyz", V, F)
    with pytest.raises(ArtifactError, match=r"m\.ply: file not found"):
        read_mesh(tmp_path / "m.ply")
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(ArtifactError, match="no end_header"):
        describe_ply(tmp_path / "bad.ply")
    (tmp_path / "notply.ply").write_text("hello\n")
    with pytest.raises(ArtifactError, match="not a PLY file"):
        describe_ply(tmp_path / "notply.ply")

import json

import h5py
import numpy as np
import pytest

from animrecon.errors import ArtifactError
from animrecon.io.artifact import atomic_path, read_artifact, read_header, sha256_file, write_artifact
from animrecon.io.schemas import SCHEMAS


def kp3d(T=4, K=3):
    return {"keypoints": np.arange(T * K * 3, dtype=float).reshape(T, K, 3),
            "keypoint_names": np.array([f"k{i}" for i in range(K)], dtype=object)}


def test_round_trip(tmp_path):
    src = tmp_path / "input.txt"
    src.write_text("hello")
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="mm",
                          config="a: 1\n", inputs={"raw": src}, stage_key="abc")
    art = read_artifact(path, "animrecon.keypoints3d")
    np.testing.assert_array_equal(art["keypoints"], kp3d()["keypoints"])
    assert art.names("keypoint_names") == ["k0", "k1", "k2"]
    assert art.units == "mm" and art.stage_key == "abc" and art.version == SCHEMAS["animrecon.keypoints3d"].version_str
    assert art.inputs["raw"]["sha256"] == sha256_file(src)
    assert art.attrs["config"] == "a: 1\n"
    with h5py.File(path) as f:
        assert json.loads(f["keypoints"].attrs["dims"]) == ["T", "K", "3"]
        assert f["keypoints"].attrs["unit"] == "mm"
        assert f.attrs["animrecon_version"] and f.attrs["created"]


def test_write_validates_shapes(tmp_path):
    bad = kp3d()
    bad["keypoint_names"] = bad["keypoint_names"][:2]
    with pytest.raises(ArtifactError, match=r"keypoint_names' axis 0 \(K\) has size 2"):
        write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", bad, units="m")
    with pytest.raises(ArtifactError, match="missing dataset 'keypoint_names'"):
        write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", {"keypoints": np.zeros((1, 2, 3))}, units="m")
    with pytest.raises(ArtifactError, match="axis 2 has size 2, expected 3"):
        write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d",
                       {"keypoints": np.zeros((1, 2, 2)), "keypoint_names": np.array(["a", "b"], dtype=object)}, units="m")
    with pytest.raises(ArtifactError, match="'extra' is not part of schema"):
        write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", {**kp3d(), "extra": np.zeros(2)}, units="m")
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="m")
    before = path.read_bytes()
    import h5py as h5

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(h5.File, "create_dataset", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_artifact(path, "animrecon.keypoints3d", kp3d(T=9), units="m")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["kp.h5"]  # no temporary left behind


def test_atomic_path_replaces_only_on_success(tmp_path):
    target = tmp_path / "x.txt"
    target.write_text("old")
    with pytest.raises(ValueError):
        with atomic_path(target) as tmp:
            tmp.write_text("new")
            raise ValueError
    assert target.read_text() == "old"
    with atomic_path(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_missing_file(tmp_path):
    with pytest.raises(ArtifactError, match=r"nope\.h5: file not found"):
        read_artifact(tmp_path / "nope.h5")


def test_truncated_file(tmp_path):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(T=500, K=20), units="m")
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactError, match=r"cut\.h5: .*truncated or corrupt"):
        read_artifact(cut)


def test_not_hdf5(tmp_path):
    (tmp_path / "x.h5").write_text("not hdf5")
    with pytest.raises(ArtifactError, match=r"x\.h5: not a readable HDF5 file"):
        read_header(tmp_path / "x.h5")


def test_wrong_schema(tmp_path):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="m")
    with pytest.raises(ArtifactError, match=r"kp\.h5: schema is animrecon.keypoints3d, expected animrecon.template"):
        read_artifact(path, "animrecon.template")


def test_no_schema_and_unknown_schema(tmp_path):
    with h5py.File(tmp_path / "plain.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(ArtifactError, match="no 'schema' attribute"):
        read_artifact(tmp_path / "plain.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["schema"] = "someone.else"
    with pytest.raises(ArtifactError, match="unknown schema someone.else"):
        read_artifact(tmp_path / "other.h5")


@pytest.mark.parametrize("version,message", [("2.0", "newer than this animrecon reads"),
                                             ("0.9", "older than this animrecon reads"),
                                             ("x", "expected 'major.minor'")])
def test_version_checks(tmp_path, version, message):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="m")
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = version
    with pytest.raises(ArtifactError, match=message):
        read_artifact(path)


def test_newer_minor_version_is_read(tmp_path):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="m")
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = "1.7"
    assert read_artifact(path).version == "1.7"


def test_reader_checks_shapes(tmp_path):
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", kp3d(), units="m")
    with h5py.File(path, "a") as f:
        del f["keypoint_names"]
        f["keypoint_names"] = np.array([b"a"])
    with pytest.raises(ArtifactError, match=r"kp\.h5: dataset 'keypoint_names' axis 0 \(K\) has size 1"):
        read_artifact(path)


def test_sha256_of_folder_changes_with_content(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "f.txt").write_text("1")
    h1 = sha256_file(tmp_path / "a")
    (tmp_path / "a" / "f.txt").write_text("2")
    assert sha256_file(tmp_path / "a") != h1


def test_corrupt_compressed_chunk(tmp_path):
    rng = np.random.default_rng(0)
    data = {"keypoints": rng.normal(size=(400, 50, 3)), "keypoint_names": np.array([f"k{i}" for i in range(50)], dtype=object)}
    path = write_artifact(tmp_path / "kp.h5", "animrecon.keypoints3d", data, units="m", compress=True)
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 2000] = bytes(2000)  # same size, garbage inside a gzip chunk
    path.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match=r"kp\.h5: .*cannot be read \(truncated or corrupt\?\)"):
        read_artifact(path)

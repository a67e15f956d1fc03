import pytest

from animrecon.errors import AnimreconError, ArtifactError
from animrecon.io.artifact import write_artifact
from animrecon.project import Project, init_project


def test_init_creates_layout_and_refuses_to_overwrite(tmp_path):
    cfg = init_project(tmp_path / "p")
    assert cfg.read_text().startswith("# animrecon project configuration")
    assert all((tmp_path / "p" / d).is_dir() for d in ("raw", "meshes", "reports"))
    cfg.write_text("pose:\n  frames: 5\n")
    with pytest.raises(AnimreconError, match="already exists; pass --force"):
        init_project(tmp_path / "p")
    assert cfg.read_text() == "pose:\n  frames: 5\n"
    init_project(tmp_path / "p", force=True)
    assert "frames: 1" in cfg.read_text()


def test_config_layers(tmp_path):
    init_project(tmp_path)
    (tmp_path / "animrecon.yaml").write_text("pose:\n  frames: 5\n  random_deg: 2\n")
    p = Project(tmp_path)
    assert p.config("pose").frames == 5
    assert p.config("pose", frames=7).frames == 7
    assert p.config("pose", frames=None).random_deg == 2.0
    other = tmp_path / "other.yaml"
    other.write_text("pose:\n  frames: 9\n")
    assert Project(tmp_path, other).config("pose").frames == 9


def test_missing_project_folder(tmp_path):
    with pytest.raises(AnimreconError, match="project folder not found"):
        Project(tmp_path / "nope")


def test_device_choice(tmp_path):
    import torch

    assert Project(tmp_path, device="cpu").device() == torch.device("cpu")
    if not torch.cuda.is_available():
        with pytest.raises(AnimreconError, match="no CUDA device"):
            Project(tmp_path, device="cuda").device()


def test_stage_key_and_up_to_date(tmp_path):
    import os

    import numpy as np

    p = Project(tmp_path)
    src = tmp_path / "in.txt"
    src.write_text("1")
    key = p.stage_key("s", "a: 1", {"in": src})
    assert key == p.stage_key("s", "a: 1", {"in": src})
    assert key != p.stage_key("s", "a: 2", {"in": src})
    out = tmp_path / "out.h5"
    assert not p.up_to_date([out], key)

    def stage():
        with p.writing():
            k = p.start_stage("s", "a: 1", {"in": src}, [out])
            if k is not None:
                write_artifact(out, "animrecon.keypoints3d", {"keypoints": np.zeros((1, 1, 3)),
                               "keypoint_names": np.array(["a"], dtype=object)}, units="m", stage_key=k)
            return k

    assert stage() == key and p.up_to_date([out], key)
    assert stage() is None  # skipped
    os.utime(out, ns=(1, 1))  # touched (or copied): the same bytes, still up to date
    assert p.up_to_date([out], key)
    out.write_bytes(out.read_bytes() + b"\0")  # changed by hand: not the recorded output
    assert not p.up_to_date([out], key)
    assert stage() == key
    src.write_text("2")
    assert not p.up_to_date([out], p.stage_key("s", "a: 1", {"in": src}))
    assert not Project(tmp_path, force=True).up_to_date([out], key)
    with pytest.raises(ArtifactError, match=r"gone\.txt: file not found \(in\)"):
        p.stage_key("s", "", {"in": tmp_path / "gone.txt"})

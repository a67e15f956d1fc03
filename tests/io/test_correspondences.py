"""Dense correspondences as vertex maps and as CSE embeddings, and import-correspondences into
a project: the vertices each pixel gets, the mask and point limits, and the one-line errors."""

import shutil

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact
from animrecon.io.correspondences import read_correspondences
from tests.helpers import one_line_error
from tests.io.test_tracks import project as tracks_project  # noqa: F401  (one camera, masks of 5 frames)

T, W, H, V, D = 5, 320, 240, 50, 8


def maps():
    rng = np.random.default_rng(0)
    vertex = rng.integers(-1, V, size=(T, H, W))
    conf = rng.random((T, H, W))
    return vertex, conf


def test_vertex_maps_keep_the_pixels_on_the_mask_up_to_the_limit(tmp_path):
    vertex, conf = maps()
    np.savez(tmp_path / "v.npz", vertex=vertex, confidence=conf)
    masks = np.zeros((T, H, W), np.uint8)
    masks[:, 100:110, 50:60] = 1  # 100 pixels on the object
    c = read_correspondences(tmp_path / "v.npz", (W, H), V, masks=masks, max_points=1000)
    for t in range(T):
        keep = c.vertex[t] >= 0
        x, y = c.xy[t, keep].astype(int).T
        assert keep.sum() == ((vertex[t] >= 0) & (masks[t] > 0)).sum()
        assert (masks[t, y, x] == 1).all() and (c.vertex[t, keep] == vertex[t, y, x]).all()
        np.testing.assert_allclose(c.confidence[t, keep], conf[t, y, x])
    few = read_correspondences(tmp_path / "v.npz", (W, H), V, masks=masks, max_points=20)
    assert few.xy.shape == (T, 20, 2) and ((few.vertex >= 0).sum(1) == 20).all()


def test_embeddings_give_the_vertex_of_the_nearest_embedding(tmp_path):
    rng = np.random.default_rng(1)
    table = rng.normal(size=(V, D)).astype(np.float32)
    vertex = rng.integers(0, V, size=(T, H, W))
    emb = table[vertex] + rng.normal(scale=0.01, size=(T, H, W, D)).astype(np.float32)  # a little noise
    np.savez(tmp_path / "cse.npz", embedding=emb, vertex_embedding=table)
    np.savez(tmp_path / "cse_first.npz", embedding=emb.transpose(0, 3, 1, 2))  # (T, D, H, W), the table apart
    np.savez(tmp_path / "table.npz", vertex_embedding=table)
    for path, extra in ((tmp_path / "cse.npz", None), (tmp_path / "cse_first.npz", tmp_path / "table.npz")):
        c = read_correspondences(path, (W, H), V, vertex_embedding=extra, max_points=300)
        x, y = c.xy[2].astype(int).T
        assert (c.vertex[2] == vertex[2, y, x]).all() and (c.confidence[2] == 1).all()


def test_bad_correspondence_files_get_one_line_errors(tmp_path):
    vertex, conf = maps()
    table = np.zeros((V, D), np.float32)
    cases = {
        "size.npz": (dict(vertex=vertex[:, :100]), "vertex maps are 320x100, the camera's images 320x240"),
        "conf.npz": (dict(vertex=vertex, confidence=conf[:2]), "confidence has shape (2, 240, 320)"),
        "range.npz": (dict(vertex=vertex + V), "but the template has 50 vertices"),
        "float.npz": (dict(vertex=vertex.astype(float)), "expected integer (T, H, W)"),
        "table.npz": (dict(embedding=np.zeros((T, H, W, D), np.float32)), "no vertex_embedding"),
        "rows.npz": (dict(embedding=np.zeros((T, H, W, D), np.float32), vertex_embedding=table[:10]), "has 10 rows"),
        "dims.npz": (dict(embedding=np.zeros((T, H, W, 3), np.float32), vertex_embedding=table), "3 channels"),
        "none.npz": (dict(labels=vertex), "neither a vertex map"),
    }
    for name, (arrays, needle) in cases.items():
        np.savez(tmp_path / name, **arrays)
        with pytest.raises(AnimreconError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            read_correspondences(tmp_path / name, (W, H), V)
    np.savez(tmp_path / "v.npz", vertex=vertex)
    with pytest.raises(AnimreconError, match="5 frames of vertex maps, but the masks have 3"):
        read_correspondences(tmp_path / "v.npz", (W, H), V, masks=np.ones((3, H, W)))


@pytest.fixture
def project(tracks_project, pig_h5):  # noqa: F811
    shutil.copy(pig_h5, tracks_project / "template.h5")
    masks = read_artifact(tracks_project / "masks.h5", "animrecon.masks")
    from animrecon.io.artifact import write_artifact

    m = masks["masks"].copy()
    m[:, :, 60:120, 100:200] = 1  # the object
    write_artifact(tracks_project / "masks.h5", "animrecon.masks", {
        "masks": m, "camera_names": np.array(["side"], dtype=object), "frames": masks["frames"]}, units="px")
    return tracks_project


def test_import_correspondences_into_the_project(project, capsys):
    vertex, conf = maps()
    np.savez(project / "cse.npz", vertex=vertex * 200, confidence=conf)  # PIG vertex numbers
    assert main(["-p", str(project), "import-correspondences", "cse.npz", "--max-points", "500"]) == 0
    art = read_artifact(project / "correspondences.h5", "animrecon.correspondences")
    assert art["pixels"].shape == (T, 500, 2) and art["frames"].tolist() == list(range(10, 15))
    x, y = art["pixels"][0].astype(int).T
    assert ((60 <= y) & (y < 120) & (100 <= x) & (x < 200)).all()
    assert (art["vertex"][0] == vertex[0, y, x] * 200).all() and art.names("camera_names") == ["side"]
    assert "correspondences per frame" in capsys.readouterr().err


def test_import_correspondences_errors_change_nothing(project, capsys):
    vertex, _ = maps()
    np.savez(project / "small.npz", vertex=vertex[:, :, :100])
    one_line_error(capsys, ["-p", project, "import-correspondences", "small.npz"], "small.npz", "100x240")
    np.savez(project / "ok.npz", vertex=vertex)
    one_line_error(capsys, ["-p", project, "import-correspondences", "ok.npz", "--camera", "top"], "--camera top")
    one_line_error(capsys, ["-p", project, "import-correspondences", "ok.npz", "--max-points", "0"], "--max-points 0")
    (project / "template.h5").unlink()
    one_line_error(capsys, ["-p", project, "import-correspondences", "ok.npz"], "template.h5: file not found")
    assert not (project / "correspondences.h5").exists()

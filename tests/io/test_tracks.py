"""Point tracks in the layouts CoTracker and tapnet (TAPIR / BootsTAP) write, and import-tracks
into a project: axes, visibility, coordinates, frame numbers, and the one-line errors."""

import numpy as np
import pytest

from animrecon.cli import main
from animrecon.errors import AnimreconError
from animrecon.io.artifact import read_artifact, write_artifact
from animrecon.io.tracks import read_tracks
from tests.helpers import one_line_error

N, T, W, H = 7, 5, 320, 240


def truth():
    rng = np.random.default_rng(0)
    xy = rng.uniform([0, 0], [W - 1, H - 1], size=(N, T, 2))
    visible = rng.random((N, T)) > 0.2
    return xy, visible


def test_cotracker_and_tapnet_layouts_read_the_same(tmp_path):
    xy, vis = truth()
    co = tmp_path / "cotracker.npz"  # the predictor's own (B, T, N, 2) and (B, T, N)
    np.savez(co, pred_tracks=xy.transpose(1, 0, 2)[None].astype(np.float32), pred_visibility=vis.T[None])
    tap = tmp_path / "tapir.npz"  # tapnet: (N, T, 2) and occluded (N, T)
    np.savez(tap, tracks=xy, occluded=~vis)
    boots = tmp_path / "bootstap.npz"  # visibles, and pixels of the 256 x 256 frames its demo runs on
    np.savez(boots, tracks=xy * [256 / W, 256 / H], visibles=vis)
    h5 = tmp_path / "tapir.h5"  # the same arrays in HDF5
    import h5py

    with h5py.File(h5, "w") as f:
        f["tracks"], f["visibles"] = xy, vis
    for path, kw in ((co, {}), (tap, {}), (boots, {"size": (256, 256)}), (h5, {})):
        tr = read_tracks(path, (W, H), **kw)
        np.testing.assert_allclose(tr.xy[tr.visible], xy[vis], atol=1e-3)
        np.testing.assert_array_equal(tr.visible, vis)


def test_axes_from_the_frame_count_or_the_layout_and_normalised_coordinates(tmp_path):
    xy, vis = truth()
    plain = tmp_path / "plain.npz"
    np.savez(plain, tracks=xy.transpose(1, 0, 2) / [W, H], visibility=vis.T.astype(np.float32))
    with pytest.raises(AnimreconError, match="cannot tell points from frames; give --layout"):
        read_tracks(plain, (W, H), coords="normalized")
    for kw in ({"frames": T}, {"layout": "TN"}):
        tr = read_tracks(plain, (W, H), coords="normalized", **kw)
        np.testing.assert_allclose(tr.xy, xy)
        np.testing.assert_array_equal(tr.visible, vis)


def test_bad_track_files_get_one_line_errors(tmp_path):
    xy, vis = truth()
    cases = {
        "shape.npz": (dict(tracks=xy[..., :1], occluded=~vis), "has shape (7, 5, 1); expected (N, T, 2)"),
        "vis.npz": (dict(tracks=xy, occluded=~vis[:, :3]), "occluded has shape (7, 3)"),
        "videos.npz": (dict(pred_tracks=np.stack([xy.transpose(1, 0, 2)] * 2)), "holds 2 videos"),
        "none.npz": (dict(positions=xy), "no point positions"),
        "norm.npz": (dict(tracks=xy / [W, H], occluded=~vis), "give --coords normalized"),
        "big.npz": (dict(tracks=xy * 3, occluded=~vis), "give --size WxH"),
    }
    for name, (arrays, needle) in cases.items():
        np.savez(tmp_path / name, **arrays)
        with pytest.raises(AnimreconError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            read_tracks(tmp_path / name, (W, H))
    np.savez(tmp_path / "object.npz", tracks=np.array([None, 1], dtype=object))
    with pytest.raises(AnimreconError, match="never unpickled"):
        read_tracks(tmp_path / "object.npz", (W, H))
    (tmp_path / "t.txt").write_text("1 2")
    with pytest.raises(AnimreconError, match="read from .npz or .h5 files"):
        read_tracks(tmp_path / "t.txt", (W, H))


@pytest.fixture
def project(tmp_path):
    """One camera (cameras.h5) and its masks of frames 10..14."""
    root = tmp_path / "proj"
    root.mkdir()
    K = np.array([[[300.0, 0, W / 2], [0, 300, H / 2], [0, 0, 1]]])
    write_artifact(root / "cameras.h5", "animrecon.cameras", {
        "names": np.array(["side"], dtype=object), "image_size": np.array([[W, H]]), "K": K, "dist": np.zeros((1, 5)),
        "R": np.eye(3)[None], "t": np.zeros((1, 3))}, units="mm")
    write_artifact(root / "masks.h5", "animrecon.masks", {
        "masks": np.zeros((1, T, H, W), np.uint8), "camera_names": np.array(["side"], dtype=object),
        "frames": np.arange(10, 10 + T)}, units="px")
    return root


def test_import_tracks_places_them_in_the_projects_camera_and_frames(project, capsys):
    xy, vis = truth()
    np.savez(project / "cotracker.npz", pred_tracks=xy.transpose(1, 0, 2)[None], pred_visibility=vis.T[None])
    assert main(["-p", str(project), "import-tracks", "cotracker.npz"]) == 0
    art = read_artifact(project / "tracks.h5", "animrecon.tracks")
    np.testing.assert_allclose(art["tracks"], xy)
    np.testing.assert_array_equal(art["visible"], vis)
    assert art["frames"].tolist() == list(range(10, 10 + T)) and art.names("camera_names") == ["side"]
    assert main(["-p", str(project), "import-tracks", "cotracker.npz"]) == 0
    assert "up to date" in capsys.readouterr().err


def test_import_tracks_errors_change_nothing(project, capsys):
    xy, vis = truth()
    np.savez(project / "long.npz", tracks=np.concatenate([xy, xy], axis=1), occluded=~np.concatenate([vis, vis], axis=1))
    one_line_error(capsys, ["-p", project, "import-tracks", "long.npz"], "long.npz", "tracks over 10 frames",
                   "masks.h5 has 5 frames")
    np.savez(project / "ok.npz", tracks=xy, occluded=~vis)
    one_line_error(capsys, ["-p", project, "import-tracks", "ok.npz", "--camera", "top"], "--camera top", "(side)")
    one_line_error(capsys, ["-p", project, "import-tracks", "missing.npz"], "missing.npz: file not found")
    assert not (project / "tracks.h5").exists()
    (project / "cameras.h5").unlink()
    (project / "masks.h5").unlink()
    one_line_error(capsys, ["-p", project, "import-tracks", "ok.npz"], "cameras.h5: file not found", "image size")

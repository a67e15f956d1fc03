"""The synthetic studio's outputs checked against independent readers and references."""

import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.io.template import read_template
from tests.helpers import shared_synth

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib


@pytest.fixture(scope="session")
def tiny(tmp_path_factory) -> Path:
    return shared_synth(tmp_path_factory, "tiny", "--seed", "7")


@pytest.fixture(scope="session")
def sharp(tmp_path_factory) -> Path:
    """tiny at 320x240: legs a few pixels wide, so pixel-level checks are meaningful."""
    out = tmp_path_factory.mktemp("synth") / "sharp"
    assert main(["synth", "tiny", "--out", str(out), "--seed", "7", "--size", "320x240", "--frames", "4"]) == 0
    return out


def png(path):
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def test_layout(tiny):
    manifest = json.loads((tiny / "synth.json").read_text())
    assert manifest["preset"] == "tiny" and manifest["cameras"] == ["cam1", "cam2", "cam3"]
    for cam in manifest["cameras"]:
        assert len(list((tiny / "raw" / "frames" / cam).glob("frame_*.png"))) == 10
        assert png(tiny / "raw" / "masks" / cam / "frame_0000.png").shape == (96, 128)
        assert png(tiny / "raw" / "frames" / cam / "frame_0000.png").shape == (96, 128, 3)
    assert (tiny / "reports" / "contact_sheet.png").stat().st_size > 10000
    assert read_template(tiny / "template.h5").units == "mm"


@pytest.mark.parametrize("which", ["tiny", "sharp"])
def test_visible_keypoints_inside_silhouette_and_parts_agree(which, request):
    tiny = request.getfixturevalue(which)
    kp2 = read_artifact(tiny / "truth" / "keypoints2d.h5", "animrecon.keypoints2d")
    template = read_template(tiny / "template.h5")
    M = template.keypoint_map.coalesce()
    parts = template.part_labels.numpy()
    allowed = [set() for _ in template.keypoint_names]
    for k, v in M.indices().T.tolist():
        allowed[k].add(int(parts[v]))
    uv, vis = kp2["keypoints"], kp2["confidence"] > 0.5
    cams = kp2.names("camera_names")
    assert 0.2 < vis.mean() < 0.95
    agree, total = 0, 0
    for c, cam in enumerate(cams):
        for t in range(uv.shape[1]):
            mask = png(tiny / "raw" / "masks" / cam / f"frame_{t:04d}.png") > 0
            part = png(tiny / "truth" / "parts" / cam / f"frame_{t:04d}.png")
            for k in np.nonzero(vis[c, t])[0]:
                x, y = np.round(uv[c, t, k]).astype(int)
                assert mask[y, x], f"{cam} frame {t}: visible keypoint {k} outside the silhouette"
                agree += int(part[y, x]) in allowed[k]
                total += 1
    # disagreements are keypoints on a part boundary (antenna bases on the head, the neck)
    # where the neighbouring part is within the depth tolerance; at 128x96 a pixel is 0.4 mm
    assert agree / total > (0.97 if which == "sharp" else 0.9)


def test_dlc_files_read_back_with_pandas(tiny):
    files = sorted((tiny / "raw" / "dlc").glob("*.h5"))
    assert [f.name[:4] for f in files] == ["cam1", "cam2", "cam3"]
    names = read_template(tiny / "template.h5").keypoint_names
    df = pd.read_hdf(files[0], key="df_with_missing")
    assert df.columns.names == ["scorer", "bodyparts", "coords"]
    scorer = df.columns.get_level_values("scorer").unique().tolist()
    assert scorer == [files[0].name[4:-3]]
    assert df.columns.get_level_values("bodyparts").unique().tolist() == names
    assert df.columns.get_level_values("coords").tolist()[:3] == ["x", "y", "likelihood"]
    assert df.shape == (10, 3 * len(names)) and df.index.tolist() == list(range(10))
    like = df.xs("likelihood", level="coords", axis=1).to_numpy()
    assert like.min() >= 0 and like.max() <= 1
    # the detections are near the truth where visible and confident
    kp2 = read_artifact(tiny / "truth" / "keypoints2d.h5")
    xy = np.stack([df.xs("x", level="coords", axis=1).to_numpy(), df.xs("y", level="coords", axis=1).to_numpy()], -1)
    err = np.linalg.norm(xy - kp2["keypoints"][0], axis=-1)
    good = (kp2["confidence"][0] > 0.5) & (like > 0.7)
    assert np.median(err[good]) < 3.0


def test_calibration_toml_reprojects_the_truth(tiny):
    data = tomllib.loads((tiny / "raw" / "calibration.toml").read_text())
    assert "metadata" in data
    kp3 = read_artifact(tiny / "truth" / "keypoints3d.h5")["keypoints"]
    kp2 = read_artifact(tiny / "truth" / "keypoints2d.h5")
    for c, cam in enumerate(kp2.names("camera_names")):
        sec = data[cam]
        assert set(sec) >= {"name", "size", "matrix", "distortions", "rotation", "translation"}
        assert sec["name"] == cam and sec["size"] == [128, 96]
        uv, _ = cv2.projectPoints(kp3.reshape(-1, 3), np.array(sec["rotation"]), np.array(sec["translation"]),
                                  np.array(sec["matrix"]), np.array(sec["distortions"]))
        err = np.abs(uv.reshape(kp3.shape[0], kp3.shape[1], 2) - kp2["keypoints"][c])
        assert err.max() < 0.01


def test_ct_surface_matches_the_template(tiny):
    import open3d as o3d
    import tifffile
    from skimage.measure import marching_cubes

    info = json.loads((tiny / "raw" / "ct" / "scan.json").read_text())
    vol = tifffile.imread(tiny / "raw" / "ct" / "scan.tif")
    np.testing.assert_array_equal(vol, np.load(tiny / "raw" / "ct" / "scan.npy"))
    v = info["voxel_size"]
    from scipy.ndimage import gaussian_filter

    smooth = gaussian_filter(vol.astype(np.float32), 1.0)  # denoise, as build-template does
    verts, _, _, _ = marching_cubes(smooth, level=info["iso_level"], spacing=(v, v, v))
    xyz = verts[:, ::-1] + np.array(info["origin_xyz"])
    pin = info["mounting_pin"]
    near_pin = (np.hypot(xyz[:, 0] - pin["x"], xyz[:, 1] - pin["y"]) < pin["radius"] + 2 * v) & (xyz[:, 2] > pin["z_from"])
    template = read_template(tiny / "template.h5")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(template.vertices.numpy()), o3d.core.Tensor(template.faces.numpy().astype(np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(xyz[~near_pin].astype(np.float32))).numpy()
    assert near_pin.sum() > 0 and len(d) > 1000
    assert d.max() < 2 * v


def test_two_runs_with_one_seed_are_byte_identical(tmp_path):
    def digest(folder):  # the files made, not the stage record beside them (it holds their mtimes)
        return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.endswith(".stage.json")}

    for name in ("a", "b"):
        assert main(["synth", "tiny", "--out", str(tmp_path / name), "--frames", "2", "--seed", "3"]) == 0
    assert digest(tmp_path / "a") == digest(tmp_path / "b")
    assert main(["synth", "tiny", "--out", str(tmp_path / "c"), "--frames", "2", "--seed", "4"]) == 0
    a, c = digest(tmp_path / "a"), digest(tmp_path / "c")
    assert a["truth/pose.h5"] != c["truth/pose.h5"]


@pytest.mark.parametrize("preset", ["fly-around", "pig-fly-around"])
def test_the_fly_around_rig_moves_and_its_masks_follow(tmp_path, preset):
    """fly-around (the bee) and pig-fly-around: a pose per frame in truth/cameras.h5 and
    raw/cameras/; the true mesh projected through the last frame's pose (core.cameras.project,
    not the ray caster that drew the masks) lands in that frame's masks, and through frame 0's
    it does not. The PIG is filmed in a coat its template lacks (the fit has to find it)."""
    import cv2
    import torch

    from animrecon.core.cameras import project

    out, last = tmp_path / "fa", 4 if preset == "fly-around" else 6
    assert main(["synth", preset, "--out", str(out), "--frames", str(last + 1), "--seed", "1"]) == 0
    cams = read_artifact(out / "truth" / "cameras.h5", "animrecon.cameras")
    V = read_artifact(out / "truth" / "pose.h5", "animrecon.pose")["vertices"][last]
    assert cams["frame_R"].shape == (last + 1, 3, 3, 3) and not (out / "raw" / "calibration.toml").exists()
    assert cams.units == ("mm" if preset == "fly-around" else "m")
    if preset == "pig-fly-around":
        colours = read_artifact(out / "template.h5", "animrecon.template")["vertex_colors"]
        assert np.ptp(colours, axis=0).max() == 0  # the template: the model's one colour
        rgb = cv2.imread(str(out / "raw" / "frames" / "cam1" / "frame_0000.png"))
        mask = cv2.imread(str(out / "raw" / "masks" / "cam1" / "frame_0000.png"), cv2.IMREAD_GRAYSCALE) > 0
        assert rgb[mask].std(0).max() > 20  # the filmed pig: spots, snout and hooves
        for name in cams.names("names"):
            assert (out / "raw" / "cse" / f"{name}.npz").exists() and (out / "raw" / "tracks" / f"{name}.npz").exists()
    inside = {}
    for f in (0, last):
        for c, name in enumerate(cams.names("names")):
            uv = project(*(torch.as_tensor(x) for x in (V, cams["K"][c], cams["dist"][c], cams["frame_R"][f, c],
                                                        cams["frame_t"][f, c]))).numpy()
            mask = cv2.imread(str(out / "raw" / "masks" / name / f"frame_{last:04d}.png"), cv2.IMREAD_GRAYSCALE) > 0
            px = np.round(uv).astype(int)
            ok = (px[:, 0] >= 0) & (px[:, 0] < mask.shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < mask.shape[0])
            inside[f, c] = np.mean(ok & mask[px[:, 1].clip(0, mask.shape[0] - 1), px[:, 0].clip(0, mask.shape[1] - 1)])
    # legs and antennae under a pixel wide leave about 15% of the vertices outside at the right pose
    assert all(inside[last, c] > 0.78 and inside[last, c] > inside[0, c] + 0.08 for c in range(3)), inside
    assert main(["-p", str(out), "import-calibration", "raw/cameras"]) == 0
    np.testing.assert_allclose(read_artifact(out / "cameras.h5")["frame_t"], cams["frame_t"])


def test_orbit_sets_how_fast_the_rig_flies_round(tmp_path, capsys):
    """--orbit: the rig turns that many degrees a frame (a fast-moving camera, for the
    monocular fit's ablations); on a preset no moving rig films, a one-line error and no folder."""
    out = tmp_path / "fast"
    assert main(["synth", "fly-around", "--out", str(out), "--frames", "2", "--orbit", "9"]) == 0
    R = read_artifact(out / "truth" / "cameras.h5", "animrecon.cameras")["frame_R"][:, 0]
    turn = np.degrees(np.arccos((np.trace(R[1] @ R[0].T) - 1) / 2))
    assert abs(turn - 9) < 1e-6, turn
    assert json.loads((out / "synth.json").read_text())["moving_cameras"].startswith("9 degrees")
    assert main(["synth", "pig", "--orbit", "5", "--out", str(tmp_path / "p")]) == 2
    assert "--orbit" in capsys.readouterr().err and not (tmp_path / "p").exists()


def test_set_reaches_synth(tmp_path):
    """--set synth.KEY=VALUE changes what synth draws (it once made its own project and dropped
    it): the RGB sensor noise, measured on the background."""
    noise = {}
    for level in (0.01, 0.2):
        out = tmp_path / str(level)
        assert main(["--set", f"synth.image_noise={level}", "synth", "tiny", "--out", str(out), "--frames", "1"]) == 0
        rgb = cv2.imread(str(out / "raw" / "frames" / "cam1" / "frame_0000.png")).astype(float) / 255
        mask = cv2.imread(str(out / "raw" / "masks" / "cam1" / "frame_0000.png"), cv2.IMREAD_GRAYSCALE) > 0
        noise[level] = rgb[~mask].std(0).mean()
    assert noise[0.01] < 0.02 and 0.12 < noise[0.2], noise


def test_synth_skips_when_up_to_date(tiny, capsys):
    before = (tiny / "truth" / "pose.h5").read_bytes()
    assert main(["synth", "tiny", "--out", str(tiny), "--seed", "7"]) == 0
    assert "up to date" in capsys.readouterr().err
    assert (tiny / "truth" / "pose.h5").read_bytes() == before


def test_list_and_errors(capsys, tmp_path):
    assert main(["synth", "--list"]) == 0
    out = capsys.readouterr().out
    assert "tiny" in out and "bee-dbs" in out and "pig" in out
    assert main(["synth", "tinny", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown preset 'tinny'" in err and "did you mean 'tiny'" in err
    assert not (tmp_path / "x").exists()
    assert main(["synth", "tiny", "--size", "big", "--out", str(tmp_path / "y")]) == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(["synth", "tiny", "--fps", "0", "--out", str(tmp_path / "z")]) == 2
    assert "--fps must be positive" in capsys.readouterr().err and not (tmp_path / "z").exists()


def test_triangulate_bpst_on_tiny(tiny, capsys):
    import shutil

    shutil.copy(tiny / "truth" / "cameras.h5", tiny / "cameras.h5")  # the true cameras
    assert main(["-p", str(tiny), "triangulate-bpst"]) == 0
    assert "importing raw/dlc" in capsys.readouterr().err
    p3 = read_artifact(tiny / "points3d.h5", "animrecon.points3d")
    assert p3["keypoints"].shape == (10, 41, 3) and len(p3["segments"]) >= 20
    assert (tiny / "points3d.trc").read_text().startswith("PathFileType\t4\t(X/Y/Z)")
    assert (tiny / "reports" / "triangulation.png").exists()
    assert main(["-p", str(tiny), "evaluate", "points3d.h5", "truth/keypoints3d.h5", "--out", str(tiny / "reports" / "tri.json")]) == 0
    m = json.loads((tiny / "reports" / "tri.json").read_text())["keypoints"]
    # 128x96 px: a pixel is about 0.4 mm at the bee; 1.5 px noise, 2% outliers and swaps
    assert m["mpjpe"] < 2.5  # measured 1.78
    # per-frame RANSAC-DLT of the same data is worse
    from animrecon.core import triangulation as tri

    kp2 = read_artifact(tiny / "keypoints2d.h5")
    cams = read_artifact(tiny / "cameras.h5")
    f = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    K, d, R, t = (f(cams[k]) for k in ("K", "dist", "R", "t"))
    xn = tri.normalized_observations(f(kp2["keypoints"]), K, d).permute(1, 2, 0, 3)
    X0, _ = tri.ransac_dlt(torch.cat([R, t[..., None]], -1), K[:, 0, 0], xn, f(kp2["confidence"]).permute(1, 2, 0))
    gt = read_artifact(tiny / "truth" / "keypoints3d.h5")["keypoints"]
    assert m["mpjpe"] < float(np.nanmean(np.linalg.norm(X0.numpy() - gt, axis=-1)))


def test_triangulate_errors(tiny, tmp_path, capsys):
    assert main(["-p", str(tmp_path), "triangulate-bpst"]) == 2
    assert "keypoints2d.h5: file not found" in capsys.readouterr().err
    import shutil

    shutil.copy(tiny / "keypoints2d.h5", tmp_path / "keypoints2d.h5") if (tiny / "keypoints2d.h5").exists() else None
    (tmp_path / "animrecon.yaml").write_text("triangulate:\n  segments: [[head_front, nose]]\n")
    shutil.copy(tiny / "truth" / "cameras.h5", tmp_path / "cameras.h5")
    if (tmp_path / "keypoints2d.h5").exists():
        assert main(["-p", str(tmp_path), "triangulate-bpst"]) == 2
        assert "triangulate.segments[0]" in capsys.readouterr().err


def test_dense_cues_agree_with_the_truth_as_a_cse_model_and_a_tracker_would(tiny):
    """raw/cse: most confident pixels name a vertex that projects within a pixel or two, some are
    wrong; raw/tracks (CoTracker's layout) drift from the true projections by about a pixel."""
    from animrecon.core.cameras import project
    from animrecon.io.correspondences import read_correspondences
    from animrecon.io.tracks import read_tracks

    pose = read_artifact(tiny / "truth" / "pose.h5", "animrecon.pose")
    cams = read_artifact(tiny / "truth" / "cameras.h5", "animrecon.cameras")
    W, H = (int(v) for v in cams["image_size"][0])
    c = read_correspondences(tiny / "raw" / "cse" / "cam1.npz", (W, H), pose["vertices"].shape[1], max_points=10**6)
    errs, confs = [], []
    for t in range(len(pose["vertices"])):
        ok = c.vertex[t] >= 0
        X = torch.as_tensor(pose["vertices"][t][c.vertex[t, ok]])[None]
        uv = project(X, *(torch.as_tensor(cams[k][:1]) for k in ("K", "dist", "R", "t"))).numpy()[0]
        errs.append(np.linalg.norm(uv - c.xy[t, ok], axis=1))
        confs.append(c.confidence[t, ok])
    err, conf = np.concatenate(errs), np.concatenate(confs)
    masks = np.stack([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) > 0 for p in sorted((tiny / "raw" / "masks" / "cam1").glob("*.png"))])
    assert 0.8 < len(err) / masks.sum() < 0.95  # about a tenth of the object's pixels dropped
    assert np.median(err) < 1.0 and 0.01 < (err > 3).mean() < 0.2  # most right, some wrong
    assert (err[conf > 0.5] > 3).mean() < (err[conf <= 0.5] > 3).mean()  # the wrong ones are less confident
    tr = read_tracks(tiny / "raw" / "tracks" / "cam2.npz", (W, H))
    truth = np.load(tiny / "truth" / "tracks" / "cam2.npz")
    drift = np.linalg.norm(tr.xy - truth["tracks"].transpose(1, 0, 2), axis=-1)
    assert tr.xy.shape[1] == len(pose["vertices"]) and 0.2 < np.median(drift) < 3
    assert 0.9 < (tr.visible == truth["visible"].T).mean() < 1.0  # a few visibility flags wrong

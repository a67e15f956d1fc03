"""animrecon fit --monocular on one camera of the tiny synth bee: its dense cues imported, the fit
and its outputs, the schedule, the start without correspondences, and the error paths."""

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact
from animrecon.project import Project
from tests.helpers import imported_copy, one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)

QUICK = {"iters": 30, "batch_frames": 2, "render_px": 64, "mask_points": 300, "overlay_frames": 1}


@pytest.fixture(scope="module")
def base(tiny, tmp_path_factory):  # noqa: F811
    """The tiny project with masks and frames imported, the true cameras, and cam1's CSE maps,
    point tracks and part masks imported."""
    root = imported_copy(tiny, tmp_path_factory.mktemp("mono") / "proj", "fit_monocular", QUICK)
    assert main(["-p", str(root), "import-correspondences", "raw/cse/cam1.npz", "--camera", "cam1"]) == 0
    assert main(["-p", str(root), "import-tracks", "raw/tracks/cam1.npz", "--camera", "cam1"]) == 0
    cfg = yaml.safe_load((root / "animrecon.yaml").read_text())
    cfg["segment_import"] = {"labels": True, "part_map": ["1:head", "2:thorax", "3:abdomen", "4:antennae", "5:legs"]}
    (root / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(root), "segment-import", str(root / "truth" / "parts"), "--out", str(root / "parts.h5"),
                 "--frames-out", str(root / "f2.h5")]) == 0
    return root


@pytest.fixture
def project(base, tmp_path, monkeypatch):
    return project_copy(base, tmp_path / "proj", monkeypatch)


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_fit_monocular_on_one_camera(project, capsys):
    assert main(["-p", str(project), "fit", "--monocular", "--camera", "cam1"]) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    sure = (np.load(project / "raw" / "cse" / "cam1.npz")["confidence"] > 0.5).reshape(len(truth["theta"]), -1).sum(1) >= 6
    assert not sure.all()  # synth blurs a frame: no correspondence confident enough to pose it by
    assert f.attrs["mode"] == "monocular" and f.attrs["camera"] == "cam1" and f.attrs["pnp_frames"] == sure.sum()
    assert f["vertices"].shape == truth["vertices"].shape and f.names("term_names")[:3] == ["obj", "pix", "time"]
    assert f.names("term_names")[3] == "part" and np.isfinite(f["terms"][1:, :4]).all()  # obj, pix, time, part
    assert np.isnan(f["terms"][0, 2])  # no track pair ends at frame 0
    assert np.allclose(f["beta"], 1.0)  # the template's proportions,
    assert f["scale"][0] == pytest.approx(truth["scale"][0], rel=0.03)  # the size from synth's measured body length
    fitted = read_artifact(project / "fit_masks.h5", "animrecon.masks")
    masks = read_artifact(project / "masks.h5", "animrecon.masks")
    assert fitted.names("camera_names") == ["cam1", "cam2", "cam3"]  # novel views too, for evaluate
    assert iou(fitted["masks"][0] > 0, masks["masks"][0] > 0) > 0.6
    out = capsys.readouterr()
    assert "overlay:" in out.out and "monocular, staged schedule" in out.err
    assert f"PnP posed {sure.sum()} of 10 frames" in " ".join(out.err.split())  # the blurred one said
    assert (project / "reports" / "fit_losses.png").exists() and len(list((project / "meshes" / "fit").glob("*.ply"))) == 10


def test_a_measured_length_sets_the_size_and_without_it_the_template_keeps_its_own(project, capsys):
    """synth writes the individual's body length (fit_monocular.scale_keypoints, scale_length):
    with fitted proportions (geometric mean 1) the size measures it in the rest pose; unset,
    the size is 1 (and light none: no light in fit.h5); a keypoint the template lacks, or
    fit_scale beside a known length, is a one-line error."""
    import torch

    from animrecon.io.template import read_template
    from animrecon.models.template import PoseParams

    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    names, length = cfg["fit_monocular"]["scale_keypoints"], cfg["fit_monocular"]["scale_length"]
    assert names == ["head_front", "abdomen_tip"] and length > 0
    assert main(["-p", str(project), "--set", "fit_monocular.iters=4", "--set", "fit_monocular.fit_proportions=true",
                 "fit", "--monocular", "--camera", "cam1"]) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    assert not np.allclose(f["beta"], 1.0) and np.exp(np.log(f["beta"]).mean()) == pytest.approx(1.0)
    t = read_template(project / "template.h5", dtype=torch.float64)
    rest = PoseParams(torch.zeros(t.num_bones, 3, dtype=torch.float64), torch.as_tensor(f["beta"]),
                      torch.as_tensor(f["scale"]))
    kp = t(rest).keypoints
    a, b = (t.keypoint_names.index(n) for n in names)
    assert float((kp[a] - kp[b]).norm()) == pytest.approx(length, rel=1e-9)
    light = f["light"]  # the default light, fixed to the camera: a unit direction and a share in 0..1
    assert f.attrs["light"] == "camera" and np.linalg.norm(light[:3]) == pytest.approx(1.0) and 0 <= light[3] <= 1
    assert main(["-p", str(project), "--set", "fit_monocular.iters=4", "--set", "fit_monocular.scale_keypoints=[]",
                 "--set", "fit_monocular.scale_length=0", "--set", "fit_monocular.light=none", "fit", "--monocular",
                 "--camera", "cam1"]) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    assert np.allclose(f["scale"], 1.0) and "light" not in f and f.attrs["light"] == "none"
    one_line_error(capsys, ["-p", project, "--set", "fit_monocular.scale_keypoints=[head_front, sting]", "fit",
                            "--monocular", "--camera", "cam1", "-o", "other.h5"], "fit_monocular.scale_keypoints",
                   "expected two keypoints of the template")
    one_line_error(capsys, ["-p", project, "--set", "fit_monocular.fit_scale=true", "fit", "--monocular", "--camera",
                            "cam1", "-o", "other.h5"], "fit_monocular.fit_scale", "the size is known")
    assert not (project / "other.h5").exists()


def test_regions_join_template_parts():
    from animrecon.fitting.monocular import part_regions

    names = ["NOT_BODY", "MAIN_BODY", "HEAD", "L_EAR", "R_EAR", "L_F_LEG", "R_F_LEG"]
    r = part_regions(names, {"head": ["HEAD", "L_EAR", "R_EAR"], "leg": ["L_F_LEG", "R_F_LEG"]})
    assert r.tolist() == [0, 1, 2, 2, 2, 5, 5]
    assert part_regions(names, {}).tolist() == list(range(7))
    with pytest.raises(ValueError, match="'TAIL' is not a part"):
        part_regions(names, {"tail": ["TAIL"]})
    with pytest.raises(ValueError, match="in regions a and b"):
        part_regions(names, {"a": ["HEAD"], "b": ["HEAD"]})


def test_the_schedule_follows_the_papers_milestones():
    from animrecon.fitting.monocular import schedule_factors

    at = lambda step: schedule_factors(step, 10_000, True, 0.002)  # noqa: E731  (the paper's L_pix)
    assert at(0) == {"obj": 1 / 800, "mask": 1 / 800, "pix": 1.0, "time": 0.01, "part": 1.0, "temp": 0.1}
    assert at(300)["obj"] == 100 / 800 and at(300)["time"] == 1.0 and at(999)["pix"] == 1.0
    assert at(300)["part"] == 1e-4
    assert at(1000) == {"obj": 500 / 800, "mask": 500 / 800, "pix": 0.02, "time": 1.0, "part": 1e-4, "temp": 0.1}
    assert at(2000)["pix"] == 0.002 and at(6000)["obj"] == at(6000)["mask"] == 1.0  # the silhouette rises with L_obj
    assert at(5999)["temp"] == 0.1 and at(6000)["temp"] == 1.0  # the joints smoothed in full from the last milestone
    assert schedule_factors(0, 10_000, False, 0.002) == at(10_000)  # one-step: the final weights throughout
    kept = lambda step: schedule_factors(step, 10_000, True, pix_final=1.0)["pix"]  # noqa: E731
    assert kept(0) == kept(1000) == kept(2000) == kept(9999) == 1.0  # animrecon's default: L_pix never falls
    assert [schedule_factors(s, 10_000, True, 0.05)["pix"] for s in (999, 1000, 2000)] == [1.0, 0.5, 0.05]
    assert schedule_factors(0, 10_000, False, 0.05)["pix"] == 0.05


def mask_fitter(project):
    """A MonocularFit of cam1's masks alone at 64 px (no correspondences, tracks or parts)."""
    import torch

    from animrecon.config import settings_for
    from animrecon.fitting.monocular import MONO_TERMS, MonocularFit, MonoSettings
    from animrecon.io.cameras import cameras_of
    from animrecon.io.template import read_template
    from animrecon.io.views import monocular_views
    from animrecon.project import Project
    from animrecon.stages.fit_monocular import data_of

    pr = Project(project)
    cfg = pr.config("fit_monocular")
    cams = cameras_of(read_artifact(project / "cameras.h5", "animrecon.cameras")).select([0]).resized(64)
    views = monocular_views("cam1", (128, 96), project / "masks.h5", None, None, None, cams.size)
    return MonocularFit(read_template(project / "template.h5", dtype=torch.float64), data_of(views, cams, cfg, 0, "cpu"),
                        settings_for(MonoSettings, cfg, weights={k: 1.0 for k in MONO_TERMS})), cams


def test_without_correspondences_the_start_is_centred_on_the_mask(project):
    """No CSE maps: each frame starts with the rest template centred on its mask's centroid."""
    fit, cams = mask_fitter(project)
    poses, pnp = fit.initial_poses()
    assert not pnp.any()
    centre = fit.posed(fit.initial_shape(), poses).vertices.mean(1)  # (T, 3)
    uv = cams.project(centre)[0].numpy()
    for t in range(len(uv)):
        mask_centre = fit.data.mask_points[t].numpy().mean(0)
        assert np.linalg.norm(uv[t] - mask_centre) < 0.1 * 64


def test_on_a_floor_each_frame_starts_and_ends_with_its_lowest_point_on_it(project, capsys):
    """synth's walking bee has its lowest point on the floor z = const in every frame, and
    writes that floor (fit_monocular.floor): the start slides each frame along its camera ray
    until the rest template's lowest vertex rests on it, and the fit keeps it there; a floor
    that is not [a, b, c, d] is a one-line error naming the setting."""
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    floor = yaml.safe_load((project / "animrecon.yaml").read_text())["fit_monocular"]["floor"]
    assert floor[:3] == [0.0, 0.0, 1.0] and np.allclose(truth["vertices"][..., 2].min(-1), -floor[3])
    fit, _ = mask_fitter(project)
    n, d = fit.plane
    low = lambda poses: (fit.posed(fit.initial_shape(), poses).vertices @ n + d).amin(-1)  # noqa: E731
    assert float(low(fit.initial_poses()[0]).abs().max()) < 1e-6 * fit.body  # float32 cameras
    fit.plane = None
    assert float(low(fit.initial_poses()[0]).abs().max()) > 0.01 * fit.body  # without it, PnP's depth (here: the mask's)
    assert main(["-p", str(project), "--set", "fit_monocular.iters=40", "fit", "--monocular", "--camera", "cam1"]) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    assert np.abs(f["vertices"][..., 2].min(-1) + floor[3]).max() < 0.02 * fit.body
    assert np.isfinite(f["terms"][:, f.names("term_names").index("floor")]).all()
    one_line_error(capsys, ["-p", project, "--set", "fit_monocular.floor=[0, 0, 1]", "fit", "--monocular", "--camera",
                            "cam1", "-o", "other.h5"], "fit_monocular.floor", "[a, b, c, d]")
    one_line_error(capsys, ["-p", project, "--set", "fit_monocular.floor=[0, 0, 0, 1]", "fit", "--monocular", "--camera",
                            "cam1", "-o", "other.h5"], "fit_monocular.floor")
    assert not (project / "other.h5").exists()


def test_the_light_starts_unlit_from_the_camera_in_its_frame_or_the_worlds(project):
    """initial_shape's light: the direction towards the camera (its -z), in the camera's frame
    or (light: world) the world's at the first frame, share 0: the colours as they are. Lit
    fully from the camera, a vertex facing it keeps its colour and one seen edge-on turns black,
    in either frame."""
    import torch

    fit, cams = mask_fitter(project)
    start = fit.initial_shape()
    assert torch.equal(start.light, torch.tensor([0.0, 0, -1, 0], dtype=torch.float64))
    V = fit.posed(start, fit.initial_poses()[0]).vertices[0]
    cam = fit.data.cameras.at_frame(0)
    assert torch.equal(fit.lit(start.colors, V, cam, start.light), start.colors)
    from animrecon.render.mesh import vertex_normals

    n_cam = vertex_normals(V, fit.template.faces) @ cam.R[0].double().T
    facing, edge_on = int(n_cam[:, 2].argmin()), int(n_cam[:, 2].abs().argmin())
    for frame in ("camera", "world"):
        fit.s.light = frame
        light = fit.initial_shape().light
        if frame == "world":
            assert torch.allclose(light[:3], cam.R[0].double().T @ torch.tensor([0.0, 0, -1], dtype=torch.float64))
        lit = fit.lit(start.colors, V, cam, torch.cat([light[:3], torch.ones(1, dtype=torch.float64)]))
        assert torch.allclose(lit[facing], start.colors[facing] * -n_cam[facing, 2])
        assert lit[edge_on].abs().max() < 0.05


def test_frame_terms_give_each_frame_its_own_priors(project):
    """fit.h5's per-frame terms: a frame's own joint limits, the joint-angle pair and the
    root triple ending there, across frame_terms' overlapping windows (frames 0-7, 6-9)."""
    import torch

    from animrecon.core import losses as L
    from animrecon.fitting.monocular import MONO_TERMS

    fit, _ = mask_fitter(project)
    poses, _ = fit.initial_poses()
    g = torch.Generator().manual_seed(0)
    poses.theta = torch.randn(poses.theta.shape, generator=g, dtype=torch.float64) * 1.5  # past the limits
    poses.translation = poses.translation + torch.randn(poses.translation.shape, generator=g, dtype=torch.float64) * 0.1 * fit.body
    shape = fit.initial_shape()
    _, rows = fit.frame_terms(poses, shape)
    params = fit._params(shape, poses)
    col = {k: MONO_TERMS.index(k) for k in ("kine", "temp", "root")}
    kine = [float(L.joint_limits(params.theta[t:t + 1], fit.template.joint_limits)) for t in range(fit.T)]
    assert len(set(np.round(kine, 9))) > 5  # frames differ: a mix of two would show
    for t in range(fit.T):
        assert rows[t, col["kine"]] == pytest.approx(kine[t])
        assert rows[t, col["temp"]] == pytest.approx(float(L.temporal(params.theta[max(t - 1, 0):t + 1])))
        assert rows[t, col["root"]] == pytest.approx(float(L.acceleration(params.translation[max(t - 2, 0):t + 1] / fit.body)))


def test_without_correspondences_part_masks_pose_the_start(project):
    """No CSE maps, part masks of regions spread in 3D (the rest template cut into six, moved
    rigidly per frame and projected): PnP of the masks' centroids against the regions' poses
    each frame within a few degrees. The bee's own parts lie near a plane: not used."""
    import roma
    import torch

    from animrecon.config import settings_for
    from animrecon.fitting.monocular import MONO_TERMS, MonocularFit, MonoData, MonoSettings
    from animrecon.io.cameras import cameras_of
    from animrecon.io.template import read_template

    cfg = Project(project).config("fit_monocular")
    tmpl = read_template(project / "template.h5", dtype=torch.float64)
    cams = cameras_of(read_artifact(project / "cameras.h5", "animrecon.cameras")).select([0]).resized(64)
    rest = tmpl.vertices.float()
    centre = rest.mean(0)
    axes = torch.linalg.svd(rest - centre).Vh  # cut along the three principal axes: six regions in 3D
    coords = (rest - centre) @ axes.T / (rest - centre).abs().max(0).values.clamp(min=1e-9)
    region = torch.argmax(torch.cat([coords, -coords], 1), 1)
    g = torch.Generator().manual_seed(0)
    T = 4
    Q = roma.rotvec_to_rotmat(torch.randn(T, 3, generator=g) * 0.6).float()
    moved = (rest - centre) @ Q.transpose(1, 2) + centre  # each frame turned about the template's centre
    uv = cams.to(dtype=torch.float32).project(moved)[0]  # (T, N, 2)
    data = MonoData(cams.to(dtype=torch.float32), torch.zeros(T, *cams.size[::-1]), [u for u in uv],
                    parts=([u for u in uv], [region] * T), vertex_region=region)
    settings = settings_for(MonoSettings, cfg, weights={k: 1.0 for k in MONO_TERMS})
    poses, pnp = MonocularFit(tmpl, data, settings).initial_poses()
    assert pnp.all()
    R = roma.rotvec_to_rotmat(poses.rotation.float())
    err = roma.rotmat_geodesic_distance(R, Q).rad2deg()
    assert (err < 5).all(), err
    # the bee's own parts (head, thorax, abdomen, antennae, legs): near a plane, not used
    own = tmpl.part_labels
    data = MonoData(cams.to(dtype=torch.float32), torch.zeros(T, *cams.size[::-1]), [u for u in uv],
                    parts=([u for u in uv], [own] * T), vertex_region=own)
    assert not MonocularFit(tmpl, data, settings).initial_poses()[1].any()


def test_without_cameras_one_is_assumed(project, capsys):
    """No cameras.h5: cam1 is assumed at the origin with COLMAP's focal guess, said aloud, and
    fit.h5 records it; the fit still covers cam1's masks."""
    (project / "cameras.h5").unlink()
    assert main(["-p", str(project), "--set", "fit_monocular.iters=15", "--set", "fit_monocular.offsets=true", "fit",
                 "--monocular", "--camera", "cam1", "--max-frames", "3"]) == 0
    err = capsys.readouterr().err
    assert "no cameras.h5: camera cam1 assumed at the world's origin, focal 154 px (1.2 x 128" in err
    assert "fit_monocular.floor, a plane in cameras.h5's world, is not used" in err
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    np.testing.assert_allclose(f["camera_R"], np.tile(np.eye(3), (3, 1, 1)))
    np.testing.assert_allclose(f["camera_K"][:, 0, 2], 63.5) and np.testing.assert_allclose(f["camera_t"], 0)
    assert f.attrs["pnp_frames"] == 3
    # with fit_monocular.offsets, the rest surface's offsets: fitted, small, their terms recorded
    body = np.linalg.norm(np.ptp(read_artifact(project / "template.h5")["vertices"], axis=0))
    size = np.linalg.norm(f["offsets"], axis=1)
    assert 0 < size.max() < 0.05 * body, (size.max(), body)
    names = f.names("term_names")
    assert np.isfinite(f["terms"][:, [names.index("lap"), names.index("offset")]]).all()
    fitted = read_artifact(project / "fit_masks.h5", "animrecon.masks")
    masks = read_artifact(project / "masks.h5", "animrecon.masks")
    assert fitted.names("camera_names") == ["cam1"]
    assert iou(fitted["masks"][0] > 0, masks["masks"][0][:3] > 0) > 0.5
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam1", "--cameras", "rig.h5"],
                   "rig.h5: file not found")


def test_fit_monocular_errors(project, capsys):
    one_line_error(capsys, ["-p", project, "fit", "--monocular"], "cameras.h5: 3 cameras", "--camera")
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam9"], "--camera cam9")
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam2"], "correspondences.h5",
                   "made in camera cam1")
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam1", "--keypoints", "points3d.h5"],
                   "--monocular", "no --points, --keypoints")
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam1", "--tracks", "nowhere.h5"],
                   "nowhere.h5: file not found")
    one_line_error(capsys, ["-p", project, "fit", "--no-pix"], "go with --monocular")
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit_monocular"]["regions"] = {"body": ["thorax", "gaster"]}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam1"], "fit_monocular.regions",
                   "'gaster' is not a part")
    cfg["fit_monocular"]["regions"] = {}
    cfg["fit_monocular"]["ablate"] = ["kp"]
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    one_line_error(capsys, ["-p", project, "fit", "--monocular", "--camera", "cam1"], "fit_monocular.ablate", "'kp'")
    assert not (project / "fit.h5").exists()


def turning(Rc, tc, centre, T, deg=6.0):
    """Per frame f, the world turned by f * deg about the vertical through ``centre`` (Q_f), and
    the pose of the static camera (Rc, tc) that sees the turned world as it saw the still one:
    R_f = Rc Q_f^T, t_f = tc + Rc c - Rc Q_f^T c."""
    from scipy.spatial.transform import Rotation

    Q = Rotation.from_euler("z", (np.arange(T) * deg)[:, None], degrees=True).as_matrix()
    R = Rc @ Q.transpose(0, 2, 1)
    t = tc + Rc @ centre - np.einsum("fij,j->fi", R, centre)
    return Q, R, t


def test_a_moving_camera_follows_the_turning_world(project, capsys):
    """The same images, the world turning under the camera (a pose per frame, imported from
    NPZ with one frame unposed): the fit follows the turned animal, in the turned world, and
    leaves the unposed frame out; a stage that takes one pose per camera refuses the file."""
    from animrecon.io.arrays import write_npz

    cams = read_artifact(project / "truth" / "cameras.h5", "animrecon.cameras")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    T = len(truth["theta"])
    centre = truth["vertices"].reshape(-1, 3).mean(0)
    Q, R, t = turning(cams["R"][0], cams["t"][0], centre, T)
    t[4] = np.nan  # the structure from motion lost frame 4
    write_npz(project / "cam1.npz", {"R": R, "t": t, "K": cams["K"][0], "image_size": cams["image_size"][0],
                                     "dist": cams["dist"][0], "frames": np.arange(T), "units": np.array(cams.units)})
    assert main(["-p", str(project), "import-calibration", "cam1.npz", "-o", str(project / "moving.h5")]) == 0
    moved = read_artifact(project / "moving.h5", "animrecon.cameras")
    assert moved["frame_R"].shape == (T, 1, 3, 3) and np.isnan(moved["frame_t"][4]).all()
    kept = [i for i in range(T) if i != 4]
    np.testing.assert_allclose(moved["frame_R"][kept, 0], R[kept])
    assert not (project / "moving.toml").exists()  # a calibration.toml cannot hold a moving camera
    capsys.readouterr()
    assert main(["-p", str(project), "fit", "--monocular", "--cameras", str(project / "moving.h5")]) == 0
    assert "1 frames of masks.h5 have no pose of cam1 in moving.h5: left out" in capsys.readouterr().err
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    np.testing.assert_array_equal(f["frames"], kept)
    # each frame's fitted mesh against the true one: the rotation between them is the world's turn
    angle = lambda A: np.degrees(np.arccos(np.clip((np.trace(A) - 1) / 2, -1, 1)))  # noqa: E731
    off, turned = [], []
    for f_, (fit_v, true_v) in zip(kept, zip(f["vertices"], truth["vertices"][kept])):
        a, b = true_v - true_v.mean(0), fit_v - fit_v.mean(0)
        U, _, Vt = np.linalg.svd(b.T @ a)
        Rf = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt  # Kabsch: b = Rf a
        off.append(angle(Rf @ Q[f_].T))
        turned.append(angle(Rf))
    # this short fit's meshes are turned off the truth by 4-10 degrees (as with the camera still);
    # the world turned by up to 54 degrees, and so did they
    assert np.median(off) < 10 and max(off) < 20, off
    assert turned[-1] > 40, turned
    fitted = read_artifact(project / "fit_masks.h5", "animrecon.masks")
    masks = read_artifact(project / "masks.h5", "animrecon.masks")
    assert iou(fitted["masks"][0] > 0, masks["masks"][0][kept] > 0) > 0.6
    assert main(["-p", str(project), "import-keypoints"]) == 0
    one_line_error(capsys, ["-p", project, "triangulate-bpst", "--cameras", "moving.h5"], "moving.h5",
                   "only `fit --monocular` follows a moving camera")


def test_moving_camera_files_that_are_wrong(project, capsys):
    from animrecon.io.arrays import write_npz

    good = {"R": np.tile(np.eye(3), (3, 1, 1)), "t": np.zeros((3, 3)), "K": np.eye(3), "image_size": np.array([64, 48])}
    for change, needle in (({"t": np.zeros((2, 3))}, "expected (T, 3, 3) and (T, 3)"),
                           ({"R": np.tile(2 * np.eye(3), (3, 1, 1))}, "is not a rotation"),
                           ({"frames": np.array([0, 0, 1])}, "3 distinct frame numbers"),
                           ({"K": np.eye(2)}, "K (2, 2)"), ({"t": np.full((3, 3), np.nan)}, "no frame has a pose")):
        write_npz(project / "bad.npz", {**good, **change})
        one_line_error(capsys, ["-p", project, "import-calibration", "bad.npz", "--units", "mm", "-o", "x.h5"],
                       "bad.npz", needle)
    assert not (project / "x.h5").exists()


def test_held_out_frames_are_never_fitted_and_come_between_their_neighbours():
    import torch

    from animrecon.core.rotations import matrix_to_rotvec, rotvec_to_matrix
    from animrecon.fitting.monocular import held_out_split, interpolated
    from animrecon.models.template import Poses

    train, held = held_out_split(23, [3, 2])
    assert train.tolist() == [0, 1, 2, 5, 6, 7, 10, 11, 12, 15, 16, 17, 20, 21, 22] and held.tolist() == [3, 4, 8, 9, 13, 14, 18, 19]
    assert held_out_split(4, [])[1].size == 0
    with pytest.raises(ValueError, match="expected \\[fitted, held out\\]"):
        held_out_split(4, [3])
    # a motion cubic in time comes back exactly in the gap (frames 4, 5), a turn across the
    # +-pi seam included; rotations as about z (root) and about x (a joint)
    T, fitted = 10, np.array([0, 1, 2, 3, 6, 7, 8, 9])
    t = torch.arange(T, dtype=torch.float64)
    angle = 2.6 + 0.15 * t + 0.01 * t ** 2 - 0.002 * t ** 3  # 2.6 -> past pi at about frame 3
    z = lambda a: torch.stack([torch.zeros_like(a), torch.zeros_like(a), a], -1)  # noqa: E731
    rot = matrix_to_rotvec(rotvec_to_matrix(z(angle)))  # wrapped into (-pi, pi]
    theta = torch.zeros(T, 2, 3, dtype=torch.float64)
    theta[:, 1, 0] = 0.5 - 0.05 * t + 0.004 * t ** 3 / 9
    trans = torch.stack([t, t ** 2, 1 - t ** 3 / 50], -1)
    given = [x.clone() for x in (theta, rot, trans)]
    for x in given:
        x[4:6] = 99  # what the optimiser left there: never used
    out = interpolated(Poses(*given), fitted)
    R = rotvec_to_matrix(out.rotation[4:6])
    np.testing.assert_allclose(torch.atan2(R[:, 1, 0], R[:, 0, 0]).numpy(),
                               ((angle[4:6] + np.pi) % (2 * np.pi) - np.pi).numpy(), atol=1e-9)
    np.testing.assert_allclose(out.theta[4:6].numpy(), theta[4:6].numpy(), atol=1e-9)
    np.testing.assert_allclose(out.translation[4:6].numpy(), trans[4:6].numpy(), atol=1e-9)
    assert torch.equal(out.rotation[fitted], rot[fitted])  # fitted frames as they were
    # after the last fitted frame: its pose
    last = interpolated(Poses(*(x[:6] for x in given)), np.arange(4))
    assert torch.equal(last.translation[5], trans[3]) and torch.equal(last.rotation[4], rot[3])


def test_windows_cover_every_frame_alike():
    """The step's windows: consecutive frames, at most batch_frames, every frame in as many as
    any other (windows drawn whole inside a block saw its ends an eighth as often), held-out
    frames too (their cues unread: the priors carry across the gap)."""
    from types import SimpleNamespace

    import torch

    from animrecon.fitting.monocular import MonocularFit

    fit = SimpleNamespace(T=40, s=SimpleNamespace(batch_frames=8), gen=torch.Generator().manual_seed(0))
    counts = np.zeros(40)
    for _ in range(6000):
        w = MonocularFit._window(fit)
        assert 1 <= len(w) <= 8 and np.all(np.diff(w) == 1) and 0 <= min(w) and max(w) < 40
        counts[w] += 1
    assert counts.min() > 0.85 * counts.max()
    short = SimpleNamespace(T=3, s=SimpleNamespace(batch_frames=8), gen=torch.Generator().manual_seed(0))
    assert all(set(MonocularFit._window(short)) <= {0, 1, 2} for _ in range(50))


def test_the_step_budget_grows_with_the_frames():
    """iters 0: 32 windows a frame, at least 400 steps; a set budget as it is."""
    from animrecon.fitting.monocular import step_budget

    assert step_budget(0, 200, 8) == 800 and step_budget(0, 40, 8) == 400 and step_budget(0, 200, 4) == 1600
    assert step_budget(150, 200, 8) == 150


def test_window_shares_weigh_a_cut_window_by_what_it_holds():
    """A term's share: its frames (pairs, triples) over a full window's, by hand."""
    from animrecon.fitting.monocular import window_shares

    assert window_shares({"obj": 8, "time": 7}, 8, 8) == {"obj": 1.0, "time": 7 / 8, "temp": 1.0, "root": 1.0}
    assert window_shares({"obj": 3, "pix": 2}, 5, 8) == {"obj": 3 / 8, "pix": 2 / 8, "temp": 4 / 7, "root": 3 / 6}
    assert window_shares({}, 1, 8) == {"temp": 0.0, "root": 0.0}
    assert window_shares({"obj": 1}, 1, 1) == {"obj": 1.0, "temp": 0.0, "root": 0.0}


def test_held_out_frames_are_scored_apart(project, monkeypatch, capsys):
    """fit_monocular.held_out [3, 2] on 10 frames: the steps read the cues of frames 0-2 and
    5-9 only (8, 9 would follow the last fitted frame: fitted; the floor, a prior, holds the
    held-out ones too), and windows span the gap;
    fit_masks.h5 and fit_frames.h5 say which were held out, and evaluate scores those apart
    (IoU; PSNR and SSIM of the colour renders against the frames)."""
    from animrecon.fitting.monocular import MonocularFit

    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit_monocular"]["held_out"] = [3, 2]
    cfg["fit_monocular"]["iters"] = 12  # which frames the steps see, not how well: a short fit
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    real, seen, floored, windows = MonocularFit._cue_terms, set(), set(), []

    def cue_terms(self, frames, *args):
        windows.append(frames)
        terms, params = real(self, frames, *args)
        seen.update(f for k, v in terms.items() if k != "floor" for f in v)  # the floor, a prior, holds every frame
        floored.update(terms["floor"])
        return terms, params

    monkeypatch.setattr(MonocularFit, "_cue_terms", cue_terms)
    assert main(["-p", str(project), "fit", "--monocular", "--camera", "cam1"]) == 0
    assert seen == {0, 1, 2, 5, 6, 7, 8, 9} and 3 in floored
    assert any(min(w) < 3 <= max(w) for w in windows)
    shots = sorted(p.name for p in (project / "reports").glob("fit_overlay_*.png"))  # what the fit predicts
    assert shots and all(n[-8:-4] in ("0003", "0004") for n in shots)
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    assert f.json_attr("held_out_frames") == [3, 4]
    rgb = read_artifact(project / "fit_frames.h5", "animrecon.frames")
    assert rgb["frames"].shape == (1, 10, 48, 64, 3) and rgb.names("camera_names") == ["cam1"]
    capsys.readouterr()
    assert main(["-p", str(project), "evaluate", "fit_masks.h5", "masks.h5", "-o", str(project / "m.json")]) == 0
    assert main(["-p", str(project), "evaluate", "fit_frames.h5", "frames.h5", "-o", str(project / "r.json")]) == 0
    printed = capsys.readouterr().out
    assert "held-out frames (2)" in printed and "PSNR / SSIM" in printed
    import json

    m = json.loads((project / "m.json").read_text())["masks"]
    r = json.loads((project / "r.json").read_text())["frames"]
    assert m["held_out"]["frames"] == 2 and m["fitted"]["frames"] == 8 and 0 < m["held_out"]["iou"] <= 1
    assert r["held_out"]["frames"] == 2 and 10 < r["psnr"] < 60 and r["size"] == [64, 48]


def test_the_frame_network_starts_at_the_start_and_ties_neighbours():
    """FrameNet: 4D-Animal's 8-d encoding of the frame index (hand values), output layers at
    zero so the poses are the start's, and a pull on some frames moves the frames between
    them too (free per-frame parameters would leave them where they were)."""
    import torch

    from animrecon.fitting.monocular import FrameNet, frame_encoding
    from animrecon.models.template import Poses

    enc = frame_encoding(10)
    assert enc.shape == (10, 8)
    np.testing.assert_allclose(enc[0], [0, 0, 0, 0, 1, 1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(enc[5, [0, 4]], [np.sin(np.pi / 2), np.cos(np.pi / 2)], atol=1e-12)  # pi t / T
    np.testing.assert_allclose(enc[1, 3], np.sin(8 * np.pi / 10), atol=1e-12)
    T, B = 10, 4
    g = torch.Generator().manual_seed(0)
    base = Poses(torch.randn(T, B, 3, generator=g, dtype=torch.float64), torch.randn(T, 3, generator=g, dtype=torch.float64),
                 torch.randn(T, 3, generator=g, dtype=torch.float64))
    features = torch.cat([torch.randn(T, 5, generator=g), torch.ones(T, 1)], 1)  # a constant column: no NaN
    net = FrameNet(T, B, features).double()
    assert net.x.shape == (T, 6 + 8) and torch.isfinite(net.x).all()
    out = net(base, list(range(T)), body=2.0)
    for a, b in zip(out.tensors(), base.tensors()):
        torch.testing.assert_close(a, b)
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    pulled = [0, 4, 8]
    for _ in range(60):
        opt.zero_grad()
        d = net(base, pulled, body=2.0).translation - base.translation[pulled]
        ((d - torch.tensor([1.0, 0, 0], dtype=torch.float64)) ** 2).sum().backward()
        opt.step()
    moved = (net(base, list(range(T)), body=2.0).translation - base.translation).detach()[:, 0]
    assert (moved[pulled] > 0.5).all() and (moved[[2, 6]] > 0.3).all(), moved


def test_features_feed_the_network_and_bad_ones_are_refused(project, capsys):
    """--features: (T, D) per-frame features by frame number; a file of the wrong shape, with
    NaN, without some frames, or holding objects is a one-line error and writes nothing; a
    good one runs the fit with the feature network."""
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(10, 16)).astype(np.float32)
    np.savez(project / "bad_shape.npz", features=feats[None])
    nan = feats.copy()
    nan[3, 2] = np.nan
    np.savez(project / "nan.npz", features=nan)
    np.savez(project / "short.npz", features=feats[:6], frames=np.arange(6))
    np.savez(project / "objects.npz", features=np.array([{"a": 1}] * 10, dtype=object))
    np.savez(project / "feats.npz", features=feats[::-1], frames=np.arange(10)[::-1])  # rows in any order
    args = ["-p", project, "fit", "--monocular", "--camera", "cam1", "--features"]
    for name, *words in (("bad_shape.npz", "shape (1, 10, 16)", "(frames, dims)"), ("nan.npz", "NaN", "1 of 10 rows"),
                         ("short.npz", "no features for 4 of the 10 frames", "0 to 5"),
                         ("objects.npz", "never unpickled")):
        one_line_error(capsys, [*args, name], name, *words)
        assert not (project / "fit.h5").exists()
    assert main(["-p", str(project), "--set", "fit_monocular.iters=6", "fit", "--monocular", "--camera", "cam1",
                 "--features", "feats.npz"]) == 0
    assert "feature network" in capsys.readouterr().err
    assert read_artifact(project / "fit.h5", "animrecon.fit").attrs["per_frame"] == "network"


def test_doubtful_frames_stand_far_above_the_median():
    """L_pix per frame: a stretch 2.5 times the median (and far outside the spread) is doubtful;
    a bump within 1.5 times, an even spread and no correspondences (NaN) are not."""
    from animrecon.fitting.monocular import MONO_TERMS, doubtful_frames

    terms = np.full((40, len(MONO_TERMS)), 0.5)
    pix = MONO_TERMS.index("pix")
    terms[:, pix] = 0.01 + 0.0005 * np.sin(np.arange(40))
    terms[[20, 21, 22], pix] = 0.025
    bad, worse = doubtful_frames(terms)
    assert bad.tolist() == [20, 21, 22] and worse == pytest.approx(0.025 / np.median(terms[:, pix]))
    terms[[20, 21, 22], pix] = 0.014  # far outside the spread, but only 1.4 times the median
    assert len(doubtful_frames(terms)[0]) == 0
    terms[:, pix] = np.nan
    assert len(doubtful_frames(terms)[0]) == 0


def test_a_frame_whose_correspondences_the_fit_cannot_meet_is_warned_of(project, capsys):
    """Frames 4 and 5's correspondences scrambled (each pixel given another's vertex): the fit
    says which frames it met far worse, fit.h5 lists them and their overlays are drawn; the untouched fit names none."""
    import h5py

    assert main(["-p", str(project), "fit", "--monocular", "--camera", "cam1", "-o", "clean.h5"]) == 0
    assert read_artifact(project / "clean.h5", "animrecon.fit").json_attr("doubtful_frames", None) == []
    assert "doubtful_frames" not in capsys.readouterr().err
    rng = np.random.default_rng(0)
    with h5py.File(project / "correspondences.h5", "r+") as f:
        rows = f["frames"][:].tolist()
        for frame in (4, 5):
            v = f["vertex"][rows.index(frame)]
            on = np.flatnonzero(v >= 0)
            v[on] = v[rng.permutation(on)]
            f["vertex"][rows.index(frame)] = v
    assert main(["-p", str(project), "fit", "--monocular", "--camera", "cam1"]) == 0
    assert read_artifact(project / "fit.h5", "animrecon.fit").json_attr("doubtful_frames", None) == [4, 5]
    err = capsys.readouterr().err
    assert "frames 4, 5 meet their correspondences" in err and "doubtful_frames" in err
    assert all((project / "reports" / f"fit_overlay_{t:04d}.png").exists() for t in (4, 5))  # drawn for the user to look
    # overlays switched off: still warned of, and the warning does not send the user to drawings that are not there
    assert main(["-p", str(project), "--set", "fit_monocular.overlay_frames=0", "fit", "--monocular", "--camera", "cam1",
                 "-o", "quiet.h5"]) == 0
    err = capsys.readouterr().err
    assert "frames 4, 5 meet their correspondences" in err and "none drawn (fit_monocular.overlay_frames 0)" in err
    assert not list((project / "reports").glob("quiet_overlay_*.png"))

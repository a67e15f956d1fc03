"""animrecon fit: a short fit on the tiny synth project, resuming, ablation switches and the
error paths (masks missing for a camera, keypoint names the template lacks, NaN keypoints)."""

import shutil

import numpy as np
import pytest
import yaml

from animrecon.cli import main
from animrecon.io.artifact import read_artifact, write_artifact
from tests.helpers import imported_copy, one_line_error, project_copy
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)

QUICK = {"stage1_frames": 2, "stage1_kp_iters": 40, "stage1_iters": 4, "stage2_kp_iters": 15, "stage2_iters": 3,
         "render_px": 64, "overlay_frames": 1, "write_meshes": True}


@pytest.fixture(scope="module")
def base(tiny, tmp_path_factory):  # noqa: F811
    """The tiny project with masks and frames imported, the true cameras and a short config."""
    return imported_copy(tiny, tmp_path_factory.mktemp("fit") / "proj", "fit", QUICK)


@pytest.fixture
def project(base, tmp_path, monkeypatch):
    return project_copy(base, tmp_path / "proj", monkeypatch)


def fit_args(project, *extra):
    return ["-p", str(project), "fit", "--keypoints", "truth/keypoints3d.h5", *extra]


def test_fit_follows_the_keypoints_and_silhouettes(project, capsys):
    assert main(fit_args(project)) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    T, K = truth["keypoints"].shape[:2]
    assert f["theta"].shape == truth["theta"].shape and f["vertices"].shape == truth["vertices"].shape
    assert f["terms"].shape == (T, 7) and f.names("term_names") == ["kp", "mask", "rgb", "sym", "kine", "temp", "rest"]
    err = np.linalg.norm(f["keypoints"] - truth["keypoints"], axis=-1).mean()
    length = np.linalg.norm(np.ptp(truth["keypoints"][0], axis=0))
    assert err < 0.03 * length, (err, length)  # even this short fit lands within 3% of the body length
    assert np.isfinite(f["terms"]).all() and (f["loss"] > 0).all()
    out = capsys.readouterr().out
    overlays = sorted((project / "reports").glob("fit_overlay_*.png"))
    assert overlays and str(overlays[0]) in out.replace("\n", "")
    assert (project / "reports" / "fit_losses.png").exists()
    assert len(list((project / "meshes" / "fit").glob("frame_*.ply"))) == T
    assert not list(project.glob(".fit.h5.resume.h5"))
    # evaluate scores the fit against the truth: mask IoU and the keypoint / angle metrics
    assert main(["-p", str(project), "evaluate"]) == 0
    printed = capsys.readouterr().out
    for row in ("multi-view mask IoU", "joint-limit violations > 10deg", "bilateral length discrepancy"):
        assert row in printed
    iou = read_artifact(project / "fit_masks.h5", "animrecon.masks")
    assert iou["masks"].shape == read_artifact(project / "masks.h5", "animrecon.masks")["masks"].shape


def test_ablation_switches_zero_their_weights(project):
    assert main(fit_args(project, "--no-kine", "--no-rgb", "--max-frames", "3")) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    w = dict(zip(f.names("term_names"), f["weights"]))
    assert w["kine"] == 0 and w["rgb"] == 0 and w["kp"] > 0 and w["mask"] > 0
    assert f["theta"].shape[0] == 3


def test_a_killed_fit_resumes_from_the_last_finished_frame(project, base, tmp_path, monkeypatch):
    from animrecon.fitting.multiview import MultiViewFit

    reference = tmp_path / "reference"
    shutil.copytree(base, reference)
    assert main(fit_args(reference, "--max-frames", "3")) == 0

    real = MultiViewFit.stage2
    calls = []

    def dies_at_frame_1(self, frames, *a, **k):
        if 1 in frames:
            raise KeyboardInterrupt
        calls.extend(frames)
        return real(self, frames, *a, **k)

    monkeypatch.setattr(MultiViewFit, "stage2", dies_at_frame_1)
    assert main(fit_args(project, "--max-frames", "3")) == 130  # interrupted
    assert calls == [0] and not (project / "fit.h5").exists()
    assert (project / ".fit.h5.resume.h5").exists()

    calls.clear()
    stage1 = []
    monkeypatch.setattr(MultiViewFit, "stage2", lambda self, frames, *a, **k: calls.extend(frames) or real(self, frames, *a, **k))
    monkeypatch.setattr(MultiViewFit, "stage1", lambda self, *a, **k: stage1.append(1))
    assert main(fit_args(project, "--max-frames", "3")) == 0
    assert calls == [1, 2] and not stage1  # Stage I and frame 0 came from the resume file
    a = read_artifact(project / "fit.h5", "animrecon.fit")
    b = read_artifact(reference / "fit.h5", "animrecon.fit")
    np.testing.assert_allclose(a["theta"], b["theta"], atol=1e-9)
    np.testing.assert_allclose(a["vertices"], b["vertices"], atol=1e-9)
    assert not (project / ".fit.h5.resume.h5").exists()


def test_a_crafted_resume_file_is_never_unpickled(project):
    """A pickle where fit keeps (or kept, as .pt) its resume state: fit reads HDF5 only, so
    the payload never runs and the fit starts afresh."""
    import pickle

    from tests.test_no_code_from_data import Payload

    marker = project / "pwned"
    for name in (".fit.h5.resume.pt", ".fit.h5.resume.h5"):
        (project / name).write_bytes(pickle.dumps(Payload(marker)))
    assert main(fit_args(project, "--max-frames", "2", "--no-rgb")) == 0
    assert not marker.exists()
    assert read_artifact(project / "fit.h5", "animrecon.fit")["theta"].shape[0] == 2


def test_a_gap_in_the_frame_numbers_starts_a_frame_afresh(project, monkeypatch):
    """Keypoints of frames 0, 1, 2, 7, 8 (a dropout): frame 7 gets no temporal term to frame 2
    and starts from its own Umeyama pose; masks are matched by frame number."""
    from animrecon.fitting.multiview import MultiViewFit

    kp = read_artifact(project / "truth" / "keypoints3d.h5", "animrecon.keypoints3d")
    rows = [0, 1, 2, 7, 8]
    write_artifact(project / "gappy.h5", "animrecon.keypoints3d", {
        "keypoints": kp["keypoints"][rows], "keypoint_names": np.array(kp.names("keypoint_names"), dtype=object),
        "frames": np.array(rows)},
        units=kp.units)
    real, seen = MultiViewFit.stage2, []

    def spy(self, frames, shape, init, previous, *a, **k):
        seen.append((frames, previous is not None))
        return real(self, frames, shape, init, previous, *a, **k)

    monkeypatch.setattr(MultiViewFit, "stage2", spy)
    assert main(["-p", str(project), "fit", "--keypoints", "gappy.h5", "--no-rgb"]) == 0
    assert seen == [([0], False), ([1], True), ([2], True), ([3], False), ([4], True)]
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    np.testing.assert_array_equal(f["frames"], rows)
    np.testing.assert_array_equal(read_artifact(project / "fit_masks.h5", "animrecon.masks")["frames"], rows)
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    err = np.linalg.norm(f["keypoints"] - truth["keypoints"][rows], axis=-1).mean()
    assert err < 0.05 * np.linalg.norm(np.ptp(truth["keypoints"][0], axis=0))


def test_masks_missing_for_a_camera(project, capsys):
    m = read_artifact(project / "masks.h5", "animrecon.masks")
    write_artifact(project / "masks.h5", "animrecon.masks", {"masks": m["masks"][:2], "frames": m["frames"],
                   "camera_names": np.array(m.names("camera_names")[:2], dtype=object)}, units="px")
    one_line_error(capsys, fit_args(project), "masks.h5", "camera_names has no cam3")
    assert not (project / "fit.h5").exists()


def keypoints3d(project, kp, names):
    write_artifact(project / "kp.h5", "animrecon.keypoints3d",
                   {"keypoints": kp, "keypoint_names": np.array(names, dtype=object)}, units="mm")
    return ["-p", str(project), "fit", "--keypoints", "kp.h5"]


def test_keypoint_names_the_template_lacks(project, capsys):
    k = read_artifact(project / "truth" / "keypoints3d.h5", "animrecon.keypoints3d")
    names = k.names("keypoint_names")
    names[1] = "left_wingtip"
    one_line_error(capsys, keypoints3d(project, k["keypoints"], names), "kp.h5", "keypoint_names left_wingtip",
                   "not keypoints of the template")


def test_nan_keypoints(project, capsys):
    k = read_artifact(project / "truth" / "keypoints3d.h5", "animrecon.keypoints3d")
    kp = k["keypoints"].copy()
    kp[2, 2:] = np.nan
    one_line_error(capsys, keypoints3d(project, kp, k.names("keypoint_names")), "kp.h5", "frame 2 has 2 finite",
                   "at least 3")
    kp[2] = np.inf
    one_line_error(capsys, keypoints3d(project, kp, k.names("keypoint_names")), "kp.h5", "infinite")


def test_missing_inputs_say_which_stage_makes_them(project, capsys):
    (project / "masks.h5").unlink()
    one_line_error(capsys, fit_args(project), "masks.h5: file not found", "segment-import", "--no-mask --no-rgb")
    assert main(fit_args(project, "--no-mask", "--no-rgb", "--max-frames", "2")) == 0


def test_batched_frames_fit_as_well(project):
    """Stage II with 3 frames optimised together lands as close to the truth as frame by frame."""
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["fit"]["batch_frames"] = 3
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(fit_args(project, "--max-frames", "6")) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    err = np.linalg.norm(f["keypoints"] - truth["keypoints"][:6], axis=-1).mean()
    length = np.linalg.norm(np.ptp(truth["keypoints"][0], axis=0))
    assert f["theta"].shape[0] == 6 and err < 0.03 * length and np.isfinite(f["terms"]).all()


def test_a_template_built_from_the_ct_scan_fits(project):
    """build-template on the tiny project's CT (with the true skeleton) gives a template that
    `fit` takes as it is and lands near the truth."""
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["build_template"] = {"iso_level": 3000, "max_level": 21000, "bone_tolerance": 0.2, "keypoint_max_distance": 0.2}
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["-p", str(project), "export-skeleton", "template.h5", "-o", "skeleton.yaml"]) == 0
    assert main(["-p", str(project), "build-template", "raw/ct/scan.tif", "-s", "skeleton.yaml", "-o", "built.h5"]) == 0
    assert main(["-p", str(project), "fit", "built.h5", "--keypoints", "truth/keypoints3d.h5", "--max-frames", "2"]) == 0
    f = read_artifact(project / "fit.h5", "animrecon.fit")
    truth = read_artifact(project / "truth" / "pose.h5", "animrecon.pose")
    err = np.linalg.norm(f["keypoints"] - truth["keypoints"][:2], axis=-1).mean()
    length = np.linalg.norm(np.ptp(truth["keypoints"][0], axis=0))
    assert err < 0.05 * length, (err, length)
